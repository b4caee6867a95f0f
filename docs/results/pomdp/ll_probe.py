"""
One-off diagnostic of the POMDP issue (docs/results/pomdp/README.md, section 12): does AERR-SAC's acting
latent hold LunarLander-P's hidden velocities on the states its own policy visits?

The checkpoint's policy drives ``--episodes`` (20) episodes of the full-state ``LunarLanderContinuous-v3``
(deterministic actions, env seeds from 3000000, never used by the benchmark), reading only the
observed dimensions ``(x, y, angle, left leg, right leg)``. At every step it records ``mu_t`` (the
latent the actor and critic read) and the hidden ``(vx, vy, angular velocity)``. Probes, fitted on
the first half of the episodes and scored (R2 per velocity) on the second half, from step ``SETTLED`` of
each episode on (before it the stack is zero-padded), read the velocities from:

- ``mu_t``, the AERR latent;
- ``o_t`` alone (what memoryless SAC has);
- ``o_t .. o_{t-3}``, the 4-frame stack's input (zeros before the episode's start);

each by a linear probe (least squares); ``mu_t`` also by an MLP probe (two hidden layers of 128; on the
stacked positions an MLP does worse than the linear probe, since consecutive positions differ by a few
thousandths of their spread).

    python docs/results/pomdp/ll_probe.py runs/ll/LunarLanderContinuous-P-v0/aerr_sac/seed1/model.zip

prints one JSON line: per input, the R2 of each hidden dimension of the full state, in its order
(LunarLander-P: vx, vy, angular velocity; ``--task Pendulum-P-v0``: the angular velocity).
"""

import argparse
import json

import gymnasium as gym
import numpy as np
import torch as th

import envs  # noqa: F401  (registers the -P / -V ids)
from envs.pomdp import POMDP_TASKS, import_base_dependency
from sb3_aerr import SAC

TASK = "LunarLanderContinuous-P-v0"
SETTLED = 3  # steps of each episode left out of the probes: o_t..o_{t-3} is complete from step 3 on


def rollouts(
    model: SAC, episodes: int, seed: int, random_actions: bool = False, frames: int = 1, task: str = TASK
) -> tuple[list[np.ndarray], list[np.ndarray], list[np.ndarray]]:
    """
    Per episode: mu_t [T, D], the observed dimensions [T, 5] and the velocities [T, 3], under the
    model's deterministic policy, or under uniform random actions (``random_actions``). With
    ``frames > 1`` the model reads the last ``frames`` observations, oldest first, the first one
    repeated at the start (Gymnasium's ``FrameStackObservation``).
    """
    kept = list(POMDP_TASKS[task].indices)
    import_base_dependency(POMDP_TASKS[task].base_id)  # pybullet_envs_gymnasium registers the Bullet bases
    env = gym.make(POMDP_TASKS[task].base_id)
    velocities = [i for i in range(env.observation_space.shape[0]) if i not in kept]  # the hidden dimensions
    policy = model.policy
    rng = np.random.default_rng(seed)
    latents, observed, hidden = [], [], []
    for episode in range(episodes):
        full, _ = env.reset(seed=seed + episode)
        memory, start = None, np.ones(1, dtype=bool)
        mus, obs, vel = [], [], []
        done = False
        history: list[np.ndarray] = []
        while not done:
            o = full[kept].astype(np.float32)
            history, model_obs = push_frame(history, o, frames)
            if random_actions:
                memory = policy.initial_memory(1) if memory is None else memory
                with th.no_grad():
                    mu = policy.encode_step(th.as_tensor(model_obs[None]), memory).numpy()  # mu_t [1, D]
                action = rng.uniform(-1, 1, (1, *env.action_space.shape)).astype(np.float32)
                memory = policy.advance_memory(memory, mu, action)
            else:
                with th.no_grad():
                    action, memory = model.predict(
                        model_obs[None], state=memory, episode_start=start, deterministic=True
                    )
                start = np.zeros(1, dtype=bool)
            mus.append(memory.latents[0, 0].copy())  # mu_t, pushed onto the history
            obs.append(o)
            vel.append(full[velocities])
            low, high = env.action_space.low, env.action_space.high
            full, _, terminated, truncated, _ = env.step(
                low + (action[0] + 1) * (high - low) / 2 if random_actions else action[0]
            )
            done = terminated or truncated
        latents.append(np.array(mus))
        observed.append(np.array(obs))
        hidden.append(np.array(vel))
    return latents, observed, hidden


def push_frame(history: list[np.ndarray], o: np.ndarray, frames: int) -> tuple[list[np.ndarray], np.ndarray]:
    """
    The last ``frames`` observations with ``o`` appended, oldest first, the first one repeated at an episode's
    start (Gymnasium's ``FrameStackObservation``), and what the model reads: that stack, or ``o`` for one frame.
    """
    history = (history or [o] * frames)[1:] + [o]
    return history, np.stack(history) if frames > 1 else o


def stacked(observed: np.ndarray, frames: int) -> np.ndarray:
    """[T, frames * d]: o_t, o_{t-1}, ..., zeros before the start."""
    padded = np.concatenate([np.zeros((frames - 1, observed.shape[1]), observed.dtype), observed])
    return np.concatenate([padded[frames - 1 - k : len(padded) - k] for k in range(frames)], axis=1)


def linear_r2(x_train: np.ndarray, y_train: np.ndarray, x_test: np.ndarray, y_test: np.ndarray) -> list[float | None]:
    """
    R2 per target of a least-squares linear probe with intercept, in float64. Not ridge: consecutive
    positions differ by a few thousandths of their spread, and a ridge penalty of a usual size removes
    that difference, which is the velocity.
    """
    a = np.c_[x_train.astype(np.float64), np.ones(len(x_train))]
    b = np.c_[x_test.astype(np.float64), np.ones(len(x_test))]
    w = np.linalg.lstsq(a, y_train.astype(np.float64), rcond=None)[0]
    residual = ((b @ w - y_test) ** 2).mean(0)
    return r2_list(residual, y_test.var(0))


def residual_autocorrelation(
    x_train: np.ndarray, y_train: np.ndarray, x_test: list[np.ndarray], y_test: list[np.ndarray], lags: tuple[int, ...]
) -> dict[str, list[float]]:
    """
    The autocorrelation of the linear probe's error along the scored episodes, per target and lag: how a memory's
    error of the velocity carries from one step to the next (i.i.d. noise: 0; a slowly drifting error: near 1).
    """
    a = np.c_[x_train.astype(np.float64), np.ones(len(x_train))]
    w = np.linalg.lstsq(a, y_train.astype(np.float64), rcond=None)[0]
    errors = [np.c_[x.astype(np.float64), np.ones(len(x))] @ w - y for x, y in zip(x_test, y_test, strict=True)]
    centred = [e - np.concatenate(errors).mean(0) for e in errors]
    variance = np.concatenate(centred).var(0)
    return {
        str(lag): [
            round(float(v), 3)
            for v in np.concatenate([e[lag:] * e[:-lag] for e in centred if len(e) > lag]).mean(0) / variance
        ]
        for lag in lags
    }


def r2_list(residual: np.ndarray, variance: np.ndarray) -> list[float | None]:
    """1 - residual / variance per target, rounded; None for a target that is constant on the test set."""
    return [round(float(1 - r / v), 3) if v > 0 else None for r, v in zip(residual, variance, strict=True)]


def mlp_r2(
    x_train: np.ndarray, y_train: np.ndarray, x_test: np.ndarray, y_test: np.ndarray, updates: int = 3000
) -> list[float | None]:
    """R2 per target of an MLP probe (two hidden layers of 128, standardised inputs and targets, Adam)."""
    th.manual_seed(0)
    mean, std = x_train.mean(0), x_train.std(0) + 1e-6
    y_mean, y_std = y_train.mean(0), y_train.std(0)
    y_std = np.where(y_std > 0, y_std, 1.0)  # a constant target (HalfCheetah's vertical body speed in 2D) stays 0
    xf = th.as_tensor((x_train - mean) / std, dtype=th.float32)
    yf = th.as_tensor((y_train - y_mean) / y_std, dtype=th.float32)
    net = th.nn.Sequential(
        th.nn.Linear(xf.shape[1], 128),
        th.nn.ReLU(),
        th.nn.Linear(128, 128),
        th.nn.ReLU(),
        th.nn.Linear(128, yf.shape[1]),
    )
    optimizer = th.optim.Adam(net.parameters(), lr=1e-3)
    for _ in range(updates):
        index = th.randint(0, len(xf), (256,))
        loss = (net(xf[index]) - yf[index]).pow(2).mean()
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    with th.no_grad():
        predicted = net(th.as_tensor((x_test - mean) / std, dtype=th.float32)).numpy() * y_std + y_mean
    return r2_list(((predicted - y_test) ** 2).mean(0), y_test.var(0))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("model")
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--seed", type=int, default=3_000_000)
    parser.add_argument(
        "--task",
        default=TASK,
        help="the -P task (Pendulum-P-v0: the hidden dimension is the angular velocity; HalfCheetahBullet-P-v0: "
        "the body's and the joints' velocities)",
    )
    args = parser.parse_args()
    th.set_num_threads(1)
    model = SAC.load(args.model, device="cpu")
    print(
        json.dumps(
            {
                "model": args.model,
                "num_timesteps": int(model.num_timesteps),
                "task": args.task,
                **probe(model, args.episodes, args.seed, task=args.task),
            }
        )
    )


def probe(
    model: SAC, episodes: int, seed: int, random_actions: bool = False, frames: int = 1, task: str = TASK
) -> dict:
    """The probes' R2 on ``episodes`` episodes (fitted on the first half, scored on the second)."""
    latents, observed, hidden = rollouts(model, episodes, seed, random_actions, frames, task)
    half = episodes // 2
    inputs = {
        "mu_t": latents,
        "o_t": observed,
        "o_t..o_t-3": [stacked(o, 4) for o in observed],
    }
    inputs = {name: [x[SETTLED:] for x in xs] for name, xs in inputs.items()}
    hidden = [h[SETTLED:] for h in hidden]
    y_train, y_test = np.concatenate(hidden[:half]), np.concatenate(hidden[half:])
    return {
        "episode_lengths": [len(h) + SETTLED for h in hidden],
        "linear r2": {
            name: linear_r2(np.concatenate(x[:half]), y_train, np.concatenate(x[half:]), y_test)
            for name, x in inputs.items()
        },
        "mlp r2 of mu_t": mlp_r2(
            np.concatenate(inputs["mu_t"][:half]), y_train, np.concatenate(inputs["mu_t"][half:]), y_test
        ),
        "linear error autocorrelation of mu_t, by lag": residual_autocorrelation(
            np.concatenate(inputs["mu_t"][:half]), y_train, inputs["mu_t"][half:], hidden[half:], (1, 5, 20)
        ),
        "latent_norm": round(float(np.linalg.norm(np.concatenate(latents), axis=1).mean()), 3),
        # each hidden dimension's spread on the scored episodes: a probe's residual sd is sd * sqrt(1 - R2)
        "hidden_sd": [round(float(sd), 4) for sd in y_test.std(0)],
    }


if __name__ == "__main__":
    main()
