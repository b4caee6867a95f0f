"""
One-off diagnostic of the POMDP issue (docs/results/pomdp/README.md, section 5): how well AERR's latent
holds Pendulum's hidden state, without SAC in the loop. 20k steps of uniform random actions fill the
buffer (the encoder running at every step, as when the agent acts); then ``model.train`` runs in
chunks, and after each chunk a probe reads cos(theta), sin(theta) and the angular velocity from
``mu_t`` on 40 held-out episodes of random actions (env seeds 10000+): a ridge probe and a small MLP
probe, each fitted on 20 episodes and scored (R2) on the other 20, the MLP's also from step 20 of
each episode on (the first steps of an episode cannot know the angle yet).

    python docs/results/pomdp/probe_offline.py --task V --name reward --kwargs "dict(reward_loss_weight=1.0)"

Rows go to OUT/NAME_TASK_sSEED.jsonl (--out, default /work/notes/probe).
"""

import argparse
import json
import os
import time

import gymnasium as gym
import numpy as np
import torch as th

import envs  # noqa: F401  (registers the -P / -V ids)
from sb3_aerr import SAC
from sb3_aerr.memory.fit import collect


def held_out(model, task: str, episodes: int = 40, seed: int = 10000) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """mu_t, the true (cos th, sin th, thdot) and the step in the episode, on random-action episodes."""
    env = gym.make(f"Pendulum-{task}-v0")
    policy = model.policy
    rng = np.random.default_rng(seed)
    latents, states, steps = [], [], []
    for episode in range(episodes):
        obs, _ = env.reset(seed=seed + episode)
        memory = policy.initial_memory(1)
        done = False
        while not done:
            with th.no_grad():
                mu = policy.encode_step(th.as_tensor(obs[None], dtype=th.float32), memory).numpy()
            theta, omega = env.unwrapped.state
            latents.append(mu[0])
            states.append([np.cos(theta), np.sin(theta), omega])
            steps.append(int(memory.episode_steps[0]))  # t in the episode
            action = rng.uniform(-1, 1, (1, 1)).astype(np.float32)
            memory = policy.advance_memory(memory, mu, action)
            obs, _, terminated, truncated, _ = env.step(action[0] * 2)
            done = terminated or truncated
    return np.array(latents), np.array(states), np.array(steps)


def r2(pred: np.ndarray, target: np.ndarray) -> np.ndarray:
    return 1 - ((pred - target) ** 2).mean(0) / target.var(0)


def probes(latents: np.ndarray, states: np.ndarray, steps: np.ndarray, settled: int = 20) -> dict[str, float]:
    """R2 of a ridge and an MLP probe on the second half of the rows, and of the MLP on its rows from step ``settled`` on."""
    half = len(latents) // 2
    late = steps[half:] >= settled
    x_fit, x_test, y_fit, y_test = latents[:half], latents[half:], states[:half], states[half:]
    mean, std = x_fit.mean(0), x_fit.std(0) + 1e-6
    x_fit, x_test = (x_fit - mean) / std, (x_test - mean) / std
    design = np.c_[x_fit, np.ones(half)]
    weights = np.linalg.solve(design.T @ design + 1e-3 * np.eye(design.shape[1]), design.T @ y_fit)
    ridge = r2(np.c_[x_test, np.ones(len(x_test))] @ weights, y_test)
    th.manual_seed(0)
    net = th.nn.Sequential(th.nn.Linear(x_fit.shape[1], 128), th.nn.ReLU(), th.nn.Linear(128, 128), th.nn.ReLU(), th.nn.Linear(128, 3))
    optimizer = th.optim.Adam(net.parameters(), lr=1e-3)
    xf, yf = th.as_tensor(x_fit, dtype=th.float32), th.as_tensor(y_fit, dtype=th.float32)
    scale = yf.std(0)
    for _ in range(1500):
        index = th.randint(0, half, (256,))
        loss = ((net(xf[index]) - yf[index]) / scale).pow(2).mean()
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    with th.no_grad():
        predicted = net(th.as_tensor(x_test, dtype=th.float32)).numpy()
    mlp, mlp_late = r2(predicted, y_test), r2(predicted[late], y_test[late])
    names = ("cos", "sin", "omega")
    # The reverse probe: how much of mu_t's variance the true state explains (from step `settled` on).
    # What it leaves is history that SAC's critic must learn to ignore (past actions, past velocities).
    th.manual_seed(0)
    s_fit, s_test = th.as_tensor(y_fit, dtype=th.float32), th.as_tensor(y_test, dtype=th.float32)
    reverse = th.nn.Sequential(th.nn.Linear(3, 128), th.nn.ReLU(), th.nn.Linear(128, 128), th.nn.ReLU(), th.nn.Linear(128, xf.shape[1]))
    optimizer = th.optim.Adam(reverse.parameters(), lr=1e-3)
    fit_late = th.as_tensor(steps[:half] >= settled)
    s_late, x_late = s_fit[fit_late], xf[fit_late]
    for _ in range(1500):
        index = th.randint(0, len(s_late), (256,))
        loss = (reverse(s_late[index]) - x_late[index]).pow(2).mean()
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    with th.no_grad():
        mu_pred = reverse(s_test[late]).numpy()
    mu_true = x_test[late]
    state_explains = 1 - ((mu_pred - mu_true) ** 2).sum() / ((mu_true - mu_true.mean(0)) ** 2).sum()
    return {
        "state_explains_mu": float(state_explains),
        **{f"ridge_{n}": float(v) for n, v in zip(names, ridge)},
        **{f"mlp_{n}": float(v) for n, v in zip(names, mlp)},
        **{f"mlp_{n}_after{settled}": float(v) for n, v in zip(names, mlp_late)},
    }


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--task", default="V")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--steps", type=int, default=20000)
    parser.add_argument("--chunks", type=int, default=6)
    parser.add_argument("--chunk", type=int, default=1000)
    parser.add_argument("--kwargs", default="{}")
    parser.add_argument("--name", required=True)
    parser.add_argument("--out", default="/work/notes/probe")
    args = parser.parse_args()
    th.set_num_threads(1)
    os.makedirs(args.out, exist_ok=True)
    env = gym.make(f"Pendulum-{args.task}-v0")
    model = SAC("AERRPolicy", env, policy_kwargs=eval(args.kwargs) or None, buffer_size=args.steps, seed=args.seed, device="cpu")
    model._setup_learn(1)  # the logger and the buffer's episode bookkeeping, as learn() does
    collect(model, env, args.steps, seed=args.seed)
    path = os.path.join(args.out, f"{args.name}_{args.task}_s{args.seed}.jsonl")
    start = time.time()
    with open(path, "w") as out:
        for chunk in range(args.chunks + 1):
            if chunk:
                model.train(gradient_steps=args.chunk, batch_size=256)
            row = {"updates": chunk * args.chunk, "sec": round(time.time() - start, 1)}
            row.update(probes(*held_out(model, args.task)))
            row.update({k: v for k, v in model.logger.name_to_value.items() if k.startswith("aerr/mse") or k == "aerr/latent_norm"})
            out.write(json.dumps(row) + "\n")
            out.flush()
            print({k: round(v, 3) for k, v in row.items()}, flush=True)


if __name__ == "__main__":
    main()
