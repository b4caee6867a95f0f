"""
What each method's representation knows about the dock: a linear probe on learning-curve checkpoints.

::

    python -m sb3_aerr.bench.dock_probe --out runs/curves --episodes 40
    python -m sb3_aerr.bench.dock_probe --methods aerr_sac --tag critic \\
        --params policy_kwargs:"dict(critic_trains_encoder=True)"      # a variant's runs

For each run of ``python -m sb3_aerr.bench.curves`` (its last checkpoint), episodes are played by
the privileged scripted controller with a share of random actions (so the dock comes in and out of
view), in the run's own evaluation env (frame stack and image size as in training). At every step
the representation the agent's critic reads is recorded beside the true dock bearing and distance:

- AERR-SAC: ``mu_t``, with its memory carried through the controller's actions;
- the SAC baselines: the output of the critic's CNN (the shared, critic-trained one, or stock SB3's
  critic extractor on 4 stacked frames).

A ridge probe is fitted on the first half of the episodes and tested on the rest. Printed: the
median error of the probed dock bearing (degrees; a constant guess gets about 90 when the dock is
out of view) and the R2 of the probed distance, for steps with the dock in view and out of view.
"""

import argparse
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch as th
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.preprocessing import preprocess_obs
from stable_baselines3.common.vec_env import VecEnv

from envs.scripted import ScriptedDockingController
from sb3_aerr.bench.curves import (
    METHODS,
    add_variant_arguments,
    check_variant_arguments,
    checkpoint_path,
    load_for_evaluation,
    run_name,
)
from sb3_aerr.sac.policies import AERRPolicy

# Env seed of the probe's first room. Held out: the curves' training envs are seeded with the run's seed
# and their evaluation envs with 10_000 + seed, so these rooms are none that a run trained or was scored on.
PROBE_ENV_SEED = 20_000


def record(
    model: BaseAlgorithm,
    env: VecEnv,
    n_episodes: int,
    random_share: float = 0.4,
    seed: int = 0,
    env_seed: int = PROBE_ENV_SEED,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """
    Play ``n_episodes`` with the scripted controller (a ``random_share`` of its actions replaced by
    uniform ones) and record the representation at every step.

    :param seed: seed of the random actions
    :param env_seed: env seed of the first episode (the env draws the later rooms from it)

    :return: representations ``[N, F]``, targets ``[N, 4]`` (cos and sin of the dock bearing,
        distance, in view) and the episode index of each step ``[N]``
    """
    if env.num_envs != 1:
        raise ValueError(f"record needs a one-environment VecEnv, got {env.num_envs} envs")
    base = env.unwrapped.envs[0].unwrapped  # type: ignore[attr-defined]
    policy = model.policy
    rng = np.random.default_rng(seed)
    controller = ScriptedDockingController()
    features: list[np.ndarray] = []
    targets: list[tuple[float, float, float, float]] = []
    episodes: list[int] = []
    env.seed(env_seed)
    obs = env.reset()
    assert isinstance(obs, np.ndarray), "the docking envs have Box observations"
    for episode in range(n_episodes):
        controller.reset(base)
        memory = policy.initial_memory(1) if isinstance(policy, AERRPolicy) else None
        info = env.unwrapped.reset_infos[0]  # this episode's start (wrappers keep no reset_infos)
        done = False
        while not done:
            bearing = info["dock_bearing"]
            targets.append((np.cos(bearing), np.sin(bearing), info["distance_to_dock"], float(info["dock_in_view"])))
            episodes.append(episode)
            action = controller.act(obs, base)  # privileged: reads the true pose, not obs
            if rng.random() < random_share:
                action = rng.uniform(-1.0, 1.0, size=2).astype(np.float32)
            obs_tensor, _ = policy.obs_to_tensor(obs)
            with th.no_grad():
                if isinstance(policy, AERRPolicy):
                    assert memory is not None
                    mu = policy.encode_step(obs_tensor, memory)  # mu_t [1, D]
                    scaled = policy.scale_action(np.asarray(action, dtype=np.float32)[None])
                    memory = policy.advance_memory(memory, mu.cpu().numpy(), scaled.astype(np.float32))
                    features.append(mu.cpu().numpy()[0])
                else:
                    extractor: th.nn.Module = policy.critic.features_extractor  # type: ignore[union-attr,assignment]
                    pre = preprocess_obs(obs_tensor, policy.observation_space, policy.normalize_images)
                    features.append(extractor(pre).cpu().numpy()[0])
            obs, _, dones, infos = env.step(np.asarray(action, dtype=np.float32)[None])
            assert isinstance(obs, np.ndarray)
            done, info = bool(dones[0]), infos[0]
    return np.asarray(features, dtype=np.float64), np.asarray(targets), np.asarray(episodes)


def probe(features: np.ndarray, targets: np.ndarray, episodes: np.ndarray, ridge: float = 1.0) -> dict[str, float]:
    """
    Fit a ridge regression from features to (cos, sin, distance) on the first half of the episodes
    and score it on the second half, separately for steps with the dock in view and out of view.

    :return: ``bearing_err_<view>`` (median degrees), ``bearing_err_const_<view>`` (the same for the
        training mean bearing, the no-information reference), ``distance_r2_<view>`` and ``n_<view>``
    """
    train = episodes < np.median(np.unique(episodes))
    mean, std = features[train].mean(0), features[train].std(0) + 1e-6

    def design(x: np.ndarray) -> np.ndarray:
        return np.c_[(x - mean) / std, np.ones(len(x))]

    x_train = design(features[train])
    weights = np.linalg.solve(x_train.T @ x_train + ridge * np.eye(x_train.shape[1]), x_train.T @ targets[train, :3])
    predicted = design(features[~train]) @ weights
    truth = targets[~train]
    result: dict[str, float] = {}
    for view, mask in (("in_view", truth[:, 3] > 0.5), ("out_of_view", truth[:, 3] < 0.5)):
        angle_predicted = np.arctan2(predicted[mask, 1], predicted[mask, 0])
        error = np.angle(np.exp(1j * (angle_predicted - np.arctan2(truth[mask, 1], truth[mask, 0]))))  # wrapped
        residual = ((predicted[mask, 2] - truth[mask, 2]) ** 2).mean()
        const = np.angle(
            np.exp(1j * (np.arctan2(*targets[train, 1::-1].mean(0)) - np.arctan2(truth[mask, 1], truth[mask, 0])))
        )
        result[f"bearing_err_const_{view}"] = (
            float(np.degrees(np.median(np.abs(const)))) if mask.any() else float("nan")
        )
        result[f"n_{view}"] = float(mask.sum())
        result[f"bearing_err_{view}"] = float(np.degrees(np.median(np.abs(error)))) if mask.any() else float("nan")
        result[f"distance_r2_{view}"] = float(1.0 - residual / truth[mask, 2].var()) if mask.sum() > 1 else float("nan")
    return result


def main(argv: Sequence[str] | None = None) -> None:
    """Command line: see the module docstring."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, default=Path("runs/curves"), help="the curves benchmark's folder")
    parser.add_argument("--methods", nargs="+", default=list(METHODS), choices=list(METHODS))
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1])
    parser.add_argument("--episodes", type=int, default=40)
    parser.add_argument("--scale", choices=["cpu", "paper"], default="cpu")
    parser.add_argument("--env", default="RoombaDock-v0")
    parser.add_argument("--device", default="cpu")
    parser.add_argument(
        "--env-seed", type=int, default=PROBE_ENV_SEED, help="env seed of the first probe episode (held out by default)"
    )
    add_variant_arguments(parser)
    args = parser.parse_args(argv)
    check_variant_arguments(parser, args)
    if args.episodes < 2:
        parser.error(f"--episodes must be at least 2 (half fit the probe, half test it), got {args.episodes}")
    th.set_num_threads(1)
    import envs  # noqa: F401  (registers RoombaDock-v0)

    print(
        f"{'method':15s} {'seed':>4s} {'steps':>7s} | bearing err (deg) in view / out (constant guess) "
        "| distance R2 in / out"
    )
    for method in (run_name(m, args.tag) for m in args.methods):
        for seed in args.seeds:
            if not checkpoint_path(args.out, method, seed).is_file():
                print(f"{method:15s} {seed:4d}  no checkpoint under {args.out}")
                continue
            model, env = load_for_evaluation(method, seed, args.out, args.scale, args.env, args.device, args.params)
            scores: dict[str, Any] = probe(*record(model, env, args.episodes, env_seed=args.env_seed))
            env.close()
            print(
                f"{method:15s} {seed:4d} {model.num_timesteps:7d} | {scores['bearing_err_in_view']:6.1f} / "
                f"{scores['bearing_err_out_of_view']:6.1f} ({scores['bearing_err_const_in_view']:.1f} / "
                f"{scores['bearing_err_const_out_of_view']:.1f}; n={scores['n_in_view']:.0f}/"
                f"{scores['n_out_of_view']:.0f}) | {scores['distance_r2_in_view']:5.2f} / "
                f"{scores['distance_r2_out_of_view']:5.2f}",
                flush=True,
            )


if __name__ == "__main__":
    main()
