"""
One-off diagnostic of the POMDP issue (docs/results/pomdp/README.md, section 29): is a memory as imprecise as
AERR-SAC's latent on LunarLander-P (probe R2 0.74-0.94 on the hidden velocities) enough to make SAC hover or crash?

Full-state SAC with the settings of section 29's oracle (rl-baselines3-zoo's for LunarLanderContinuous: learning
rate 7.3e-4 constant, tau 0.01, 10k random steps, layers 400-300; SB3's defaults otherwise, the buffer holding every
step) on ``LunarLanderContinuous-v3`` whose observed velocities (vx, vy, angular velocity: indices 2, 3, 5) carry
Gaussian noise of standard deviations ``--sd`` (the observation's units), in training and in evaluation: an AR(1)
process per velocity, ``e_t = rho e_{t-1} + sqrt(1 - rho^2) eps_t`` with ``--rho`` (0, the default, is i.i.d.), drawn
from its stationary distribution at each reset. The sizes to use are the probe's residuals, ``hidden_sd * sqrt(1 -
R2)`` from ``ll_probe.py``'s output, and the correlations its error's lag-1 autocorrelations (section 31: 0.7-0.96).
It says whether an error of that size and time scale alone costs the landing of a policy trained with it, as section 5
asked of Pendulum's angle.

Every ``--eval-freq`` steps: 10 deterministic episodes on env seeds from 1000000 (the benchmark's held-out seeds;
the noise drawn from its own generator, seeded per episode), a row of ``OUT/evals.csv``, then a checkpoint
(``model.zip``, ``replay_buffer.pkl``). A rerun resumes from the checkpoint; its training env and noise restart from
the run's seed (not bitwise the run that was not stopped).

    python docs/results/pomdp/ll_noisy_velocity.py --sd SD_VX SD_VY SD_OMEGA --rho R_VX R_VY R_OMEGA --seed S \
        --out runs/llnoise/seedS
"""

import argparse
import csv
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
from stable_baselines3 import SAC
from stable_baselines3.common.env_util import make_vec_env

from sb3_aerr.bench.pomdp import EVAL_SEED, evaluate

BASE = "LunarLanderContinuous-v3"
VELOCITIES = (2, 3, 5)  # vx, vy, angular velocity of the base state
TUNED: dict[str, Any] = dict(
    learning_rate=7.3e-4, tau=0.01, learning_starts=10_000, policy_kwargs=dict(net_arch=[400, 300])
)
FIELDS = ("num_timesteps", "mean_return", "std_return", "episodes", "elapsed_s")


class NoisyVelocity(gym.ObservationWrapper):
    """
    The base state with AR(1) Gaussian noise of marginal N(0, sd^2) on the velocities (``rho = 0``: i.i.d.). The
    noise generator is seeded at each seeded reset (``seed + NOISE_OFFSET``), so evaluations on fixed env seeds see
    fixed noise; at every reset the error is drawn from the stationary distribution.

    :param env: ``LunarLanderContinuous-v3``
    :param sd: the noise's standard deviation of vx, vy and the angular velocity
    :param rho: the noise's step-to-step correlation of each, in [0, 1)
    """

    NOISE_OFFSET = 7_000_000

    def __init__(
        self, env: gym.Env, sd: tuple[float, float, float], rho: tuple[float, float, float] = (0.0, 0.0, 0.0)
    ) -> None:
        super().__init__(env)
        self.sd = np.asarray(sd, dtype=np.float64)
        self.rho = np.asarray(rho, dtype=np.float64)
        self.rng = np.random.default_rng(self.NOISE_OFFSET)
        self.error: np.ndarray | None = None

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Any, dict[str, Any]]:
        if seed is not None:
            self.rng = np.random.default_rng(seed + self.NOISE_OFFSET)
        self.error = None
        return super().reset(seed=seed, options=options)

    def observation(self, observation: np.ndarray) -> np.ndarray:
        innovation = self.rng.normal(0.0, self.sd)
        if self.error is None:  # the first step of an episode: the stationary distribution
            self.error = innovation
        else:
            self.error = self.rho * self.error + np.sqrt(1.0 - self.rho**2) * innovation
        noisy = observation.astype(np.float64)
        noisy[list(VELOCITIES)] += self.error
        return noisy.astype(np.float32)


def read_rows(path: Path) -> list[dict[str, str]]:
    """The evaluations written so far (none for a new run)."""
    if not path.is_file():
        return []
    with path.open() as f:
        return list(csv.DictReader(f))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sd", nargs=3, type=float, required=True, metavar=("VX", "VY", "OMEGA"))
    parser.add_argument("--rho", nargs=3, type=float, default=[0.0, 0.0, 0.0], metavar=("VX", "VY", "OMEGA"))
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--steps", type=int, default=300_000)
    parser.add_argument("--eval-freq", type=int, default=10_000)
    parser.add_argument("--eval-episodes", type=int, default=10)
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()
    if any(not (np.isfinite(sd) and sd >= 0) for sd in args.sd):
        parser.error(f"--sd must be three finite numbers >= 0, got {args.sd}")
    if any(not (0 <= rho < 1) for rho in args.rho):
        parser.error(f"--rho must be three numbers in [0, 1), got {args.rho}")
    if args.steps < 1 or args.eval_freq < 1 or args.eval_episodes < 1:
        parser.error("--steps, --eval-freq and --eval-episodes must be at least 1")
    th.set_num_threads(1)
    sd, rho = tuple(args.sd), tuple(args.rho)

    def make() -> gym.Env:
        return NoisyVelocity(gym.make(BASE), sd, rho)

    args.out.mkdir(parents=True, exist_ok=True)
    settings = f"sd={list(sd)} rho={list(rho)} seed={args.seed} tuned={TUNED}\n"
    settings_path = args.out / "settings.txt"
    if settings_path.is_file() and settings_path.read_text() != settings:
        parser.error(f"{args.out} holds a run with other settings: {settings_path.read_text().strip()}")
    env = make_vec_env(make, n_envs=1, seed=args.seed)
    eval_env = make_vec_env(make, n_envs=1, seed=EVAL_SEED)
    rows_path, model_path, buffer_path = args.out / "evals.csv", args.out / "model.zip", args.out / "replay_buffer.pkl"
    rows = read_rows(rows_path)
    if model_path.is_file():
        model = SAC.load(model_path, env=env, device="cpu")
        model.load_replay_buffer(buffer_path)
        # rows past the checkpoint (a stop between a row and its checkpoint): that chunk is trained again
        kept = [row for row in rows if int(row["num_timesteps"]) <= model.num_timesteps]
        if len(kept) < len(rows):
            with rows_path.open("w", newline="") as f:
                writer = csv.DictWriter(f, FIELDS)
                writer.writeheader()
                writer.writerows(kept)
            rows = kept
        print(f"resumed at {model.num_timesteps} steps", flush=True)
    else:
        settings_path.write_text(settings)
        model = SAC("MlpPolicy", env, buffer_size=args.steps, seed=args.seed, device="cpu", verbose=0, **TUNED)
    elapsed = float(rows[-1]["elapsed_s"]) if rows else 0.0
    while model.num_timesteps < args.steps:
        start = time.perf_counter()
        chunk = min(args.eval_freq, args.steps - model.num_timesteps)
        model.learn(chunk, reset_num_timesteps=False)
        elapsed += time.perf_counter() - start
        returns = evaluate(model, eval_env, args.eval_episodes)
        row = [model.num_timesteps, np.mean(returns), np.std(returns), len(returns), round(elapsed, 2)]
        new = not rows_path.is_file()
        with rows_path.open("a", newline="") as f:  # the row first, then the checkpoint (as bench.pomdp)
            writer = csv.writer(f)
            if new:
                writer.writerow(FIELDS)
            writer.writerow(row)
        model.save(model_path)
        model.save_replay_buffer(buffer_path)
        print(f"{model.num_timesteps:7d} steps  return {row[1]:8.1f} +- {row[2]:6.1f}  {elapsed:7.0f} s", flush=True)


if __name__ == "__main__":
    main()
