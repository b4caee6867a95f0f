"""
One-off diagnostic of the POMDP issue (docs/results/pomdp/README.md, section 20): how precisely a fresh AERR
latent holds HalfCheetahBullet-P's hidden velocities on the states a trained policy visits, under settings given
as policy kwargs, without SAC's returns in the loop.

A trained AERR-SAC checkpoint (``--driver``, by default section 18's seed 1 at 40k) drives both data sets with its
deterministic policy (reading only the observed dimensions, with its own memory):

- training data: ``--steps`` steps of ``HalfCheetahBullet-P-v0`` (env seeds from ``--seed``), N(0, ``--noise``)
  noise on the scaled actions, added to a fresh model's replay buffer with its encoder running at every step
  (:func:`sb3_aerr.memory.fit.collect`); the fresh model's step counter is then set past the reward warm-up;
- held-out episodes: ``--episodes`` episodes of the full-state ``HalfCheetahBulletEnv-v0`` (env seeds from 3000000,
  no noise), recording the observed dimensions, the scaled actions and the nine hidden velocities.

``model.train`` then runs in chunks of ``--chunk`` updates at batch 256 (SAC's updates included, as in a run), and
after each chunk the fresh encoder is run along the held-out episodes (their own observations and actions) and
linear probes of the velocities from ``mu_t`` are fitted on the first half of the episodes and scored (R2) on the
second, beside the same probe on the 4-frame stack's input ``o_t .. o_{t-3}``.

    python docs/results/pomdp/hcp_offline.py --name defaults
    python docs/results/pomdp/hcp_offline.py --name lag0 --kwargs "dict(lag_loss_weight=0.0)"

Rows go to OUT/NAME_sSEED.jsonl (--out, default /work/notes/hcprobe).
"""

import time
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
from ll_probe import SETTLED, linear_r2, push_frame, stacked
from ll_probe_offline import fresh_model, offline_parser, train_in_chunks

import envs  # noqa: F401  (registers the -P / -V ids)
from envs.pomdp import POMDP_TASKS, import_base_dependency
from sb3_aerr import SAC
from sb3_aerr.memory.fit import collect

TASK = "HalfCheetahBullet-P-v0"
DRIVER = "runs/hcp_bound/HalfCheetahBullet-P-v0/aerr_sac/seed1/model.zip"
JOINTS = slice(3, 9)  # of the nine hidden velocities: body vx, vy (constant: planar), vz, the six joint speeds


class CheckpointController:
    """A trained model's deterministic policy, with its memory, as a :func:`collect` controller."""

    def __init__(self, model: SAC) -> None:
        self.model = model
        self.state: Any = None
        self.start = True

    def reset(self, env: gym.Env) -> None:
        self.state, self.start = None, True

    def act(self, obs: np.ndarray, env: gym.Env) -> np.ndarray:
        obs = obs[-1] if obs.ndim > 1 else obs  # the newest observation of a stack
        action, self.state = self.model.predict(
            obs[None], state=self.state, episode_start=np.array([self.start]), deterministic=True
        )
        self.start = False
        return action[0]


def held_out(driver: SAC, episodes: int, seed: int) -> list[dict[str, np.ndarray]]:
    """Per episode: observed dimensions [T, 17], scaled actions [T, 6], hidden velocities [T, 9]."""
    kept = list(POMDP_TASKS[TASK].indices)
    import_base_dependency(POMDP_TASKS[TASK].base_id)
    env = gym.make(POMDP_TASKS[TASK].base_id)
    hidden_dims = [i for i in range(env.observation_space.shape[0]) if i not in kept]
    controller = CheckpointController(driver)
    data = []
    for episode in range(episodes):
        full, _ = env.reset(seed=seed + episode)
        controller.reset(env)
        obs, actions, hidden, done = [], [], [], False
        while not done:
            o = full[kept].astype(np.float32)
            action = controller.act(o, env)
            obs.append(o)
            actions.append(driver.policy.scale_action(action[None])[0])
            hidden.append(full[hidden_dims])
            full, _, terminated, truncated, _ = env.step(action)
            done = terminated or truncated
        data.append({"obs": np.array(obs), "actions": np.array(actions, np.float32), "hidden": np.array(hidden)})
    return data


def encode(model: SAC, episode: dict[str, np.ndarray], frames: int = 1) -> np.ndarray:
    """
    ``mu_t`` [T, D] of the model's encoder along the episode's own observations and actions; with
    ``frames > 1`` it reads the last ``frames`` observations, oldest first, the first one repeated at the
    start (Gymnasium's ``FrameStackObservation``).
    """
    policy = model.policy
    policy.set_training_mode(False)
    memory = policy.initial_memory(1)
    latents = []
    history: list[np.ndarray] = []
    with th.no_grad():
        for o, a in zip(episode["obs"], episode["actions"], strict=True):
            history, model_obs = push_frame(history, o, frames)
            mu = policy.encode_step(th.as_tensor(model_obs[None]), memory).numpy()  # mu_t [1, D]
            latents.append(mu[0])
            memory = policy.advance_memory(memory, mu, a[None])
    return np.array(latents)


def scores(model: SAC, data: list[dict[str, np.ndarray]], frames: int = 1) -> dict[str, Any]:
    """Linear R2 of the hidden velocities from mu_t and from o_t..o_t-3 (train on the first half)."""
    half = len(data) // 2
    latents = [encode(model, e, frames)[SETTLED:] for e in data]
    stacks = [stacked(e["obs"], 4)[SETTLED:] for e in data]
    hidden = [e["hidden"][SETTLED:] for e in data]
    y_train, y_test = np.concatenate(hidden[:half]), np.concatenate(hidden[half:])
    result = {}
    for name, xs in (("mu_t", latents), ("o_t..o_t-3", stacks)):
        r2 = linear_r2(np.concatenate(xs[:half]), y_train, np.concatenate(xs[half:]), y_test)
        result[name] = {"vx": r2[0], "vz": r2[2], "joints": round(float(np.mean(r2[JOINTS])), 3)}
    result["latent_norm"] = round(float(np.linalg.norm(np.concatenate(latents), axis=1).mean()), 3)
    return result


def main() -> None:
    parser = offline_parser(__doc__ or "", chunks=3, chunk=2000, out="/work/notes/hcprobe")
    parser.add_argument("--driver", default=DRIVER)
    parser.add_argument("--noise", type=float, default=0.2)
    parser.add_argument("--episodes", type=int, default=8)
    args = parser.parse_args()
    th.set_num_threads(1)
    driver = SAC.load(args.driver, device="cpu")
    start = time.time()
    data = held_out(driver, args.episodes, 3_000_000)
    model, env = fresh_model(TASK, args)
    collect(model, env, args.steps, CheckpointController(driver), action_noise=args.noise, seed=args.seed)
    model.num_timesteps = args.steps  # past the reward term's warm-up, as in a run at this many steps
    print(f"data in {time.time() - start:.0f} s", flush=True)
    train_in_chunks(
        model, args, lambda: scores(model, data, args.frames), logged=("aerr/latent_norm", "aerr/reward_weight")
    )


if __name__ == "__main__":
    main()
