"""
One-off diagnostic of the POMDP issue (docs/results/pomdp/README.md, section 31): how much does a landing policy
trained on the exact LunarLander state lose when its velocities carry an error of the size of AERR-SAC's memory?

The cheap half of ``ll_noisy_velocity.py``'s question. That script trains full-state SAC on noisy velocities (about
three core-hours a seed); this one takes trained full-state SAC checkpoints (the tuned oracle of sections 28-29) and
only evaluates them, with Gaussian noise added to the observed vx, vy and angular velocity (indices 2, 3, 5) at test
time. The noise is ``scale * sd`` per velocity, either i.i.d. from step to step or an AR(1) process
``e_t = rho e_{t-1} + sqrt(1 - rho^2) eps_t`` of the same marginal sd (a memory's error is correlated in time). A
policy trained on exact velocities may be more fragile to the error than one trained with it, so a loss here is an
upper bound on what training with the error would cost, and no loss here says the error alone does not crash a
landing.

With ``--memory AERR_MODEL.zip`` (AERR-SAC checkpoints on LunarLander-P) each checkpoint also plays with its
velocities replaced by a linear readout of an AERR-SAC latent: the AERR encoder follows the episode (it reads the
observed positions, angle and legs and the oracle's actions, as it would its own) and a least-squares probe
from ``mu_t`` (fitted on ``--fit-episodes`` episodes that the oracle drives on the exact state, env seeds from 5000000)
gives vx, vy and the angular velocity. That is the oracle's policy with the memory's own error, correlated as it is,
in place of the velocities.

Every checkpoint plays ``--episodes`` deterministic episodes on env seeds from 4000000 (never used by the benchmark
or the probes) at each noise setting; the noise generator is seeded per episode, so every setting plays the same
starts. Prints one JSON line per (checkpoint, setting): the mean return, the share of episodes scoring 150
or more (``landed``), the share that end with the lander at rest (``at_rest``: LunarLander's +100, which an episode
cut off at the 1000-step limit never gets) and the share that run to that limit (``at_limit``).

    python docs/results/pomdp/ll_noise_eval.py runs/llzoo/LunarLanderContinuous-v3/sac_oracle+zoo/seed*/model.zip \
        --sd 0.060 0.049 0.032 --scales 0 0.5 1 2 --rhos 0 0.95
"""

import argparse
import json
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch as th
from stable_baselines3 import SAC

import envs  # noqa: F401  (registers the -P ids)
from envs.pomdp import POMDP_TASKS
from sb3_aerr import SAC as AERRSAC

BASE = "LunarLanderContinuous-v3"
VELOCITIES = (2, 3, 5)  # vx, vy, angular velocity of the base state
SEED0 = 4_000_000  # env seeds of the episodes
FIT_SEED0 = 5_000_000  # env seeds of the episodes the memory's readout is fitted on
NOISE_OFFSET = 9_000_000  # the noise generator's seed is the env seed plus this
LANDED = 150.0  # a return at or above this (the readings of sections 28-29)
REST_REWARD = 100.0  # LunarLander's last reward when the lander comes to rest (at -100 it crashed or flew off)


def play(model: SAC, env: gym.Env, seed: int, sd: np.ndarray, rho: float) -> tuple[float, int, bool]:
    """
    One deterministic episode with AR(1) noise (``rho = 0``: i.i.d.) of marginal sd ``sd`` on the velocities.

    :return: the return, the episode's length and whether it ended at rest (LunarLander's +100 for a lander that
        stops moving, the last reward of such an episode)
    """
    rng = np.random.default_rng(seed + NOISE_OFFSET)
    obs, _ = env.reset(seed=seed)
    error = rng.normal(0.0, sd)  # the stationary distribution at the first step
    total, length, done = 0.0, 0, False
    while not done:
        noisy = obs.astype(np.float64)
        noisy[list(VELOCITIES)] += error
        action, _ = model.predict(noisy.astype(np.float32), deterministic=True)
        obs, reward, terminated, truncated, _ = env.step(action)
        total += float(reward)
        length += 1
        done = terminated or truncated
        error = rho * error + np.sqrt(1.0 - rho**2) * rng.normal(0.0, sd)
    return total, length, bool(terminated and reward == REST_REWARD)


def play_on_memory(
    model: SAC, memory_model: AERRSAC, env: gym.Env, seed: int, readout: np.ndarray | None
) -> tuple[float, int, bool, np.ndarray, np.ndarray]:
    """
    One deterministic episode of the oracle while an AERR encoder follows it on the -P observation. With
    ``readout`` (``[D + 1, 3]``, a linear map from ``(mu_t, 1)``) the oracle reads the velocities from the latent;
    without, the exact ones.

    :return: the return, the length, whether it ended at rest, ``mu_t`` of every step ``[T, D]`` and the true
        velocities ``[T, 3]``
    """
    policy = memory_model.policy
    kept = list(POMDP_TASKS["LunarLanderContinuous-P-v0"].indices)
    obs, _ = env.reset(seed=seed)
    memory = policy.initial_memory(1)
    total, length, done = 0.0, 0, False
    latents, velocities = [], []
    while not done:
        with th.no_grad():
            mu = policy.encode_step(th.as_tensor(obs[kept][None].astype(np.float32)), memory).numpy()  # [1, D]
        state = obs.astype(np.float64)
        if readout is not None:
            state[list(VELOCITIES)] = np.r_[mu[0].astype(np.float64), 1.0] @ readout
        action, _ = model.predict(state.astype(np.float32), deterministic=True)
        memory = policy.advance_memory(memory, mu, action[None])  # the action space is [-1, 1]: scaled = raw
        latents.append(mu[0])
        velocities.append(obs[list(VELOCITIES)])
        obs, reward, terminated, truncated, _ = env.step(action)
        total += float(reward)
        length += 1
        done = terminated or truncated
    return total, length, bool(terminated and reward == REST_REWARD), np.array(latents), np.array(velocities)


def fit_readout(fitted: list[tuple[float, int, bool, np.ndarray, np.ndarray]]) -> np.ndarray:
    """The least-squares map ``[D + 1, 3]`` from ``(mu_t, 1)`` to the velocities on the steps of ``fitted``."""
    x = np.concatenate([np.c_[f[3].astype(np.float64), np.ones(len(f[3]))] for f in fitted])
    return np.linalg.lstsq(x, np.concatenate([f[4] for f in fitted]).astype(np.float64), rcond=None)[0]


def readout_r2(played: list[tuple[float, int, bool, np.ndarray, np.ndarray]], readout: np.ndarray) -> list[float]:
    """R2 per velocity of the linear readout on the steps of ``played`` (episodes of :func:`play_on_memory`)."""
    x = np.concatenate([np.c_[p[3].astype(np.float64), np.ones(len(p[3]))] for p in played])
    y = np.concatenate([p[4] for p in played]).astype(np.float64)
    return [round(float(v), 3) for v in 1 - ((x @ readout - y) ** 2).mean(0) / y.var(0)]


def memory_lines(model: SAC, path: Path, memory_path: Path, env: gym.Env, episodes: int, fits: int) -> dict:
    """The oracle ``model`` on an AERR latent's readout of the velocities (``--memory``): one result line."""
    memory_model = AERRSAC.load(memory_path, device="cpu")
    fitted = [play_on_memory(model, memory_model, env, FIT_SEED0 + i, None) for i in range(fits)]
    readout = fit_readout(fitted)
    exact = [play_on_memory(model, memory_model, env, SEED0 + i, None) for i in range(episodes)]
    played = [play_on_memory(model, memory_model, env, SEED0 + i, readout) for i in range(episodes)]
    returns = np.array([p[0] for p in played])
    lengths = np.array([p[1] for p in played])
    return {
        "model": str(path),
        "memory": str(memory_path),
        "mean_return": round(float(returns.mean()), 1),
        "landed": round(float((returns >= LANDED).mean()), 2),
        "at_rest": round(float(np.mean([p[2] for p in played])), 2),
        "at_limit": round(float((lengths >= 1000).mean()), 2),
        # the readout's R2 per velocity on the same starts: driven by the exact state (open loop), and by itself
        "readout_r2_open_loop": readout_r2(exact, readout),
        "readout_r2_closed_loop": readout_r2(played, readout),
        "episodes": episodes,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("models", nargs="+", type=Path, help="full-state SAC checkpoints (model.zip)")
    parser.add_argument("--sd", nargs=3, type=float, metavar=("VX", "VY", "OMEGA"), help="needed with --scales")
    parser.add_argument("--scales", nargs="*", type=float, default=[], help="noise sizes, in units of --sd")
    parser.add_argument("--rhos", nargs="+", type=float, default=[0.0])
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--memory", nargs="*", type=Path, default=[], help="AERR-SAC checkpoints on LunarLander-P")
    parser.add_argument("--fit-episodes", type=int, default=10)
    args = parser.parse_args()
    if args.scales and args.sd is None:
        parser.error("--scales needs --sd")
    if any(not (np.isfinite(s) and s >= 0) for s in [*(args.sd or []), *args.scales]):
        parser.error("--sd and --scales must be finite numbers >= 0")
    if any(not (0 <= rho < 1) for rho in args.rhos):
        parser.error(f"--rhos must lie in [0, 1), got {args.rhos}")
    if args.episodes < 1 or args.fit_episodes < 1:
        parser.error("--episodes and --fit-episodes must be at least 1")
    missing = [str(path) for path in [*args.models, *args.memory] if not path.is_file()]
    if missing:
        parser.error(f"no such checkpoint: {', '.join(missing)}")
    th.set_num_threads(1)
    env = gym.make(BASE)
    for path in args.models:
        model = SAC.load(path, device="cpu")
        for memory_path in args.memory:
            print(json.dumps(memory_lines(model, path, memory_path, env, args.episodes, args.fit_episodes)), flush=True)
        for rho in args.rhos:
            for scale in args.scales:
                if scale == 0 and rho != args.rhos[0]:
                    continue  # no noise: the same episodes whatever rho
                sd = scale * np.asarray(args.sd, dtype=np.float64)
                played = [play(model, env, SEED0 + i, sd, rho) for i in range(args.episodes)]
                returns = np.array([p[0] for p in played])
                lengths = np.array([p[1] for p in played])
                line = {
                    "model": str(path),
                    "scale": scale,
                    "rho": rho if scale > 0 else None,
                    "mean_return": round(float(returns.mean()), 1),
                    "landed": round(float((returns >= LANDED).mean()), 2),
                    "at_rest": round(float(np.mean([p[2] for p in played])), 2),
                    "at_limit": round(float((lengths >= 1000).mean()), 2),
                    "episodes": args.episodes,
                }
                print(json.dumps(line), flush=True)


if __name__ == "__main__":
    main()
