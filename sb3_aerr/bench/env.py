"""Benchmarks of the ``RoombaDock`` environments.

``python -m sb3_aerr.bench env`` (or ``python -m sb3_aerr.bench.env``) prints, for the 84 px, 64 px and
state variants, env steps per second in one process and beside them the lower bound: the cost of
rendering the same camera at the same poses alone plus the physics (6 solver substeps).

``--learn-state`` instead trains stock SB3 ``SAC("MlpPolicy")`` on ``RoombaDockState-v0`` and prints
(and writes as CSV) its learning curve: success rate and mean time to dock over fixed evaluation
episodes at a few checkpoints. This is the learnability reference of the pixel agents.
"""

from __future__ import annotations

import argparse
import ast
import csv
import math
import os
import time
from typing import Any

import gymnasium as gym
import numpy as np
import pybullet as p

import envs
from envs.roomba_dock import RoombaDockEnv
from envs.scene import SUBSTEPS
from envs.scripted import PolicyController, evaluate_controller


def measure_speed(env_id: str, n_steps: int = 2000, seed: int = 0, repeats: int = 5) -> dict[str, float]:
    """Steps per second of ``env_id`` under random actions, and its render + physics lower bound.

    The bound replays the poses of the timed steps: it renders the camera at each (camera variants) and
    runs ``SUBSTEPS`` solver steps, with none of the env's Python around them. The machine is shared and
    noisy, so steps and bound are timed in ``repeats`` interleaved blocks and each keeps its fastest block.

    :param env_id: a registered id
    :param n_steps: steps timed in all
    :param seed: seed of the episodes and actions
    :param repeats: interleaved blocks
    :return: ``steps_per_s``, ``step_ms``, ``render_ms``, ``physics_ms``, ``bound_ms`` and ``ratio``
        (step time over bound)
    """
    env = gym.make(env_id)
    base = env.unwrapped
    assert isinstance(base, RoombaDockEnv)
    scene = base._scene
    rng = np.random.default_rng(seed)
    block = max(1, n_steps // repeats)
    actions = rng.uniform(-1.0, 1.0, size=(block, 2)).astype(np.float32)
    env.reset(seed=seed)
    for a in actions[:100]:  # warm-up
        env.step(a)
    step_s = render_s = physics_s = math.inf
    for rep in range(repeats):
        env.reset(seed=seed + rep)
        t0 = time.perf_counter()
        for a in actions:
            _, _, terminated, truncated, _ = env.step(a)
            if terminated or truncated:
                env.reset()
        step_s = min(step_s, time.perf_counter() - t0)
        # The same poses again, untimed, then the camera alone at each of them.
        env.reset(seed=seed + rep)
        poses = []
        for a in actions:
            _, _, terminated, truncated, _ = env.step(a)
            poses.append(base.robot_pose)
            if terminated or truncated:
                env.reset()
        if base.obs_mode == "camera":
            t0 = time.perf_counter()
            for x, y, yaw in poses:
                scene.set_robot_pose(x, y, yaw)  # two pybullet calls, a few microseconds
                scene.render_camera_rgba()
            render_s = min(render_s, time.perf_counter() - t0)
        else:
            render_s = 0.0
        cid = scene.client
        t0 = time.perf_counter()
        for _ in range(block * SUBSTEPS):
            p.stepSimulation(physicsClientId=cid)
        physics_s = min(physics_s, time.perf_counter() - t0)
    env.close()
    bound = render_s + physics_s
    return {
        "steps_per_s": block / step_s,
        "step_ms": 1e3 * step_s / block,
        "render_ms": 1e3 * render_s / block,
        "physics_ms": 1e3 * physics_s / block,
        "bound_ms": 1e3 * bound / block,
        "ratio": step_s / bound,
    }


def learn_state_curve(
    total_steps: int = 30_000,
    eval_every: int = 5_000,
    n_eval: int = 10,
    seed: int = 0,
    csv_path: str | None = "bench_out/state_curve.csv",
    eval_seed: int = 10_000,
    env_kwargs: dict[str, Any] | None = None,
    verbose: bool = True,
    save_path: str | None = None,
) -> list[dict[str, float]]:
    """Train stock ``SAC("MlpPolicy")`` (default hyperparameters) on ``RoombaDockState-v0``; evaluate as it learns.

    Every ``eval_every`` steps the deterministic policy runs the same ``n_eval`` episodes (seeds
    ``eval_seed``, ``eval_seed + 1``, ...).

    :param total_steps: training steps
    :param eval_every: steps between evaluations
    :param n_eval: evaluation episodes per checkpoint
    :param seed: seed of SAC and of the training env
    :param csv_path: where to write the curve (``None``: nowhere)
    :param eval_seed: seed of the first evaluation episode
    :param env_kwargs: extra keyword arguments of the env
    :param verbose: print each checkpoint
    :param save_path: where to save the trained model (``None``: nowhere)
    :return: one dict per checkpoint: ``steps``, ``success_rate``, ``mean_time_to_dock`` (evaluation),
        ``train_success_rate`` (last 20 training episodes), ``train_episodes`` and ``wall_s``
    """
    import torch
    from stable_baselines3 import SAC
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.monitor import Monitor

    torch.set_num_threads(1)
    kwargs = env_kwargs or {}
    train_env = Monitor(gym.make("RoombaDockState-v0", **kwargs))
    train_env.reset(seed=seed)
    eval_env = gym.make("RoombaDockState-v0", **kwargs)
    model = SAC("MlpPolicy", train_env, seed=seed, verbose=0)
    rows: list[dict[str, float]] = []
    start = time.perf_counter()

    train_episodes: list[bool] = []

    class _Eval(BaseCallback):
        def _on_step(self) -> bool:
            for done, info in zip(self.locals["dones"], self.locals["infos"], strict=True):
                if done:
                    train_episodes.append(bool(info.get("is_success", False)))
            if self.num_timesteps % eval_every == 0:
                recent = train_episodes[-20:]
                res = evaluate_controller(eval_env, PolicyController(model), n_eval, eval_seed)
                row = {
                    "steps": float(self.num_timesteps),
                    "success_rate": res["success_rate"],
                    "mean_time_to_dock": res["mean_time_to_dock"],
                    "train_success_rate": float(np.mean(recent)) if recent else float("nan"),
                    "train_episodes": float(len(train_episodes)),
                    "wall_s": time.perf_counter() - start,
                }
                rows.append(row)
                if verbose:
                    print(
                        f"steps={self.num_timesteps} success_rate={row['success_rate']:.2f} "
                        f"mean_time_to_dock={row['mean_time_to_dock']:.2f}s "
                        f"train_success_rate(last 20)={row['train_success_rate']:.2f} "
                        f"train_episodes={len(train_episodes)} wall={row['wall_s']:.0f}s",
                        flush=True,
                    )
            return True

    model.learn(total_steps, callback=_Eval())
    if save_path:
        model.save(save_path)
    train_env.close()
    eval_env.close()
    if csv_path:
        os.makedirs(os.path.dirname(csv_path) or ".", exist_ok=True)
        with open(csv_path, "w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=list(rows[0]) if rows else ["steps"])
            writer.writeheader()
            writer.writerows(rows)
        if verbose:
            print(f"wrote {csv_path}")
    return rows


def main(argv: list[str] | None = None) -> None:
    """Print the env speed figures, or with ``--learn-state`` the state-SAC learning curve.

    :param argv: command line (default ``sys.argv[1:]``)
    """
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=2000, help="env steps timed per variant")
    parser.add_argument("--learn-state", action="store_true", help="train SAC on the state variant instead")
    parser.add_argument("--total-steps", type=int, default=30_000)
    parser.add_argument("--eval-every", type=int, default=5_000)
    parser.add_argument("--n-eval", type=int, default=10)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default="bench_out/state_curve.csv", help="CSV of the learning curve")
    parser.add_argument("--save", default=None, help="save the trained SAC model here")
    parser.add_argument(
        "--env-kwargs", default="{}", help="env kwargs as a Python dict literal, e.g. \"{'gamma': 1.0}\""
    )
    args = parser.parse_args(argv)
    if args.learn_state:
        kwargs = ast.literal_eval(args.env_kwargs)
        learn_state_curve(
            args.total_steps, args.eval_every, args.n_eval, args.seed, args.out, env_kwargs=kwargs, save_path=args.save
        )
        return
    print(f"{'variant':22s} {'steps/s':>8s} {'step ms':>8s} {'render ms':>9s} {'phys ms':>8s} {'bound ms':>8s} ratio")
    for env_id in ("RoombaDock-v0", "RoombaDock64-v0", "RoombaDockState-v0"):
        r = measure_speed(env_id, args.steps, args.seed)
        print(
            f"{env_id:22s} {r['steps_per_s']:8.0f} {r['step_ms']:8.3f} {r['render_ms']:9.3f} "
            f"{r['physics_ms']:8.3f} {r['bound_ms']:8.3f} {r['ratio']:5.2f}"
            + ("" if math.isfinite(r["ratio"]) else " (no camera)")
        )
    print(f"(one process, {args.steps} random-action steps each; registered ids: {', '.join(envs.ENV_IDS)})")


if __name__ == "__main__":
    main()
