"""
Memory figures and metrics of a trained AERR-SAC model (the AERR paper, figures 1 and 5).

    python -m sb3_aerr.memory --model MODEL.zip --env RoombaDock-v0 --episodes 20 --out DIR

records ``--episodes`` episodes with the agent (or ``--policy scripted`` / ``random`` for the
``envs.scripted`` controllers), and writes to ``DIR``:

- ``recall_<i>.png``: true (top) and recalled (bottom) frames of episode ``i``, from ``Z_T``
  (figure 1); ``recall_jump_<i>.png`` the same with lag jumps;
- ``imagine_<i>.png``: imagination with the true actions (top row: the truth), and
  ``imagine_free.png``: episodes sampled from the forward prior from an episode start (figure 5);
- ``associate.png``: latents sampled from ``p(Z | O)`` for a frame, recalled and imagined;
- ``recall_errors.png`` and ``imagine_errors.png``: plots of the metrics;
- ``metrics.json`` (everything), ``recall_errors.csv``, ``recall_errors_jump.csv``, ``imagine_errors.csv``.
"""

import argparse
import glob
import json
import os
import shutil
import sys
import tempfile
import time
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
from stable_baselines3.common.preprocessing import is_image_space

from sb3_aerr.common.cli import UsageError, load_replay_buffer, load_sac, require_at_least
from sb3_aerr.memory.associate import associate
from sb3_aerr.memory.callbacks import named_controller
from sb3_aerr.memory.episodes import observation_parts, record_episodes
from sb3_aerr.memory.figures import (
    associate_figure,
    image_part,
    imagine_strip,
    plot_imagine_errors,
    plot_recall_errors,
    recall_strip,
    save_png,
)
from sb3_aerr.memory.imagine import imagine
from sb3_aerr.memory.metrics import associate_errors, imagine_errors, recall_errors, summarize_recall, write_csv
from sb3_aerr.memory.recall import recall


def _controller(name: str, seed: int) -> Any:
    """``--policy``: ``"model"`` (the agent acts) or a controller name of :func:`named_controller`."""
    return named_controller("agent" if name == "model" else name, seed)


def _spaces_match(model_space: gym.Space, env_space: gym.Space) -> bool:
    """Whether an env's observation space fits a model's, channel-last images counting as their transpose."""
    model_parts, env_parts = observation_parts(model_space), observation_parts(env_space)
    if set(model_parts) != set(env_parts):
        return False
    for key, part in model_parts.items():
        shape, env_shape = tuple(part.shape or ()), tuple(env_parts[key].shape or ())
        if shape != env_shape and not (len(shape) == 3 and env_shape == (shape[1], shape[2], shape[0])):
            return False
    return True


def load_checked(model_path: str, env_id: str, env_kwargs: dict[str, Any], device: str) -> Any:
    """
    Load an AERR-SAC model and check it against the env before anything is recorded.

    :raises UsageError: a missing file, a file that is not an SB3 model, a model without an
        ``AERRPolicy``, an unknown env id, or an env whose spaces differ from the model's
    """
    from sb3_aerr.sac.policies import AERRPolicy

    model = load_sac(model_path, device)
    if not isinstance(model.policy, AERRPolicy):
        raise UsageError(
            f"--model {model_path}: the memory tools need an AERR model (SAC with AERRPolicy), "
            f"got {type(model.policy).__name__}"
        )
    try:
        spec = gym.spec(env_id)
    except gym.error.Error as error:
        raise UsageError(f"--env {env_id}: {error}") from None
    try:
        env = gym.make(spec, **env_kwargs)
    except Exception as error:  # e.g. a keyword argument the env does not take
        raise UsageError(f"--env {env_id} with --env-kwargs {env_kwargs}: {type(error).__name__}: {error}") from None
    try:
        if not _spaces_match(model.policy.aerr.observation_space, env.observation_space):
            raise UsageError(
                f"--env {env_id} does not fit --model {model_path}: the env observes {env.observation_space}, "
                f"the model {model.policy.aerr.observation_space}"
            )
        if env.action_space.shape != model.action_space.shape:
            raise UsageError(
                f"--env {env_id} does not fit --model {model_path}: the env's actions are {env.action_space}, "
                f"the model's {model.action_space}"
            )
    finally:
        env.close()
    parts = observation_parts(model.policy.aerr.observation_space).values()
    if not any(isinstance(part, gym.spaces.Box) and is_image_space(part, check_channels=False) for part in parts):
        raise UsageError(
            f"--model {model_path} observes no image ({model.policy.aerr.observation_space}): the memory figures "
            "draw frames; for a vector memory use sb3_aerr.memory.recall_errors in Python"
        )
    return model


def _finite_or_none(value: Any) -> Any:
    """``metrics.json`` as strict JSON: non-finite numbers (the current frame's PSNR is infinite) become null."""
    if isinstance(value, dict):
        return {key: _finite_or_none(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite_or_none(item) for item in value]
    if isinstance(value, (float, np.floating)):
        return float(value) if np.isfinite(value) else None
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.ndarray):
        return _finite_or_none(value.tolist())
    return value


#: The names of what :func:`run` writes into ``--out``.
OUTPUT_PATTERNS: tuple[str, ...] = (
    "recall_errors.csv",
    "recall_errors_jump.csv",
    "recall_errors.png",
    "recall_[0-9]*.png",
    "recall_jump_[0-9]*.png",
    "imagine_errors.csv",
    "imagine_errors.png",
    "imagine_[0-9]*.png",
    "imagine_free.png",
    "associate.png",
    "metrics.json",
)


def run(args: argparse.Namespace) -> dict[str, Any]:
    """
    Record the episodes, write the figures and the metrics; returns the metrics. Everything is written into a
    staging folder beside ``args.out`` and moved into it at the end, so a run that fails leaves ``args.out`` as
    it was (no new files beside an earlier run's); one that succeeds replaces an earlier run's outputs whole
    (:data:`OUTPUT_PATTERNS`), other files in the folder are kept.
    """
    start = time.perf_counter()
    env_kwargs = json.loads(args.env_kwargs) if args.env_kwargs else {}
    model = load_checked(args.model, args.env, env_kwargs, args.device)
    if args.buffer:  # the references (mean frame, random latents) come from the training buffer
        load_replay_buffer(model, args.buffer)
    out = os.path.abspath(args.out)
    os.makedirs(os.path.dirname(out), exist_ok=True)
    staging = tempfile.mkdtemp(prefix=f".{os.path.basename(out)}.", dir=os.path.dirname(out))
    try:
        metrics = _write_outputs(model, argparse.Namespace(**{**vars(args), "out": staging}), env_kwargs, start)
        os.makedirs(out, exist_ok=True)
        # An earlier run's outputs go first (more strips, or a prior this model lacks, would stay beside
        # the new ones); other files in the folder are left alone.
        for pattern in OUTPUT_PATTERNS:
            for stale in glob.glob(os.path.join(glob.escape(out), pattern)):
                os.remove(stale)
        for name in sorted(os.listdir(staging)):
            os.replace(os.path.join(staging, name), os.path.join(out, name))
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return metrics


def _write_outputs(model: Any, args: argparse.Namespace, env_kwargs: dict[str, Any], start: float) -> dict[str, Any]:
    priors = model.policy.aerr.priors
    records = record_episodes(
        model,
        args.env,
        args.episodes,
        _controller(args.policy, args.seed),
        deterministic=not args.stochastic,
        seed=args.seed,
        max_steps=args.max_episode_steps,
        env_kwargs=env_kwargs,
    )
    lengths = [r.length for r in records]
    side = image_part(records[0].observations).shape[-1]
    scale = args.scale if args.scale is not None else (2 if side < 48 else 1)
    print(f"recorded {len(records)} episodes of {min(lengths)}-{max(lengths)} steps ({args.policy})", flush=True)
    metrics: dict[str, Any] = {
        "model": args.model,
        "env": args.env,
        "policy": args.policy,
        "episodes": len(records),
        "episode_lengths": lengths,
        "priors": list(priors),
        "lags": list(model.policy.aerr.lags),
    }
    table = recall_errors(model, records, args.max_steps_back)
    jump_table = recall_errors(model, records, args.max_steps_back, jump=True)
    write_csv(table, os.path.join(args.out, "recall_errors.csv"))
    write_csv(jump_table, os.path.join(args.out, "recall_errors_jump.csv"))
    metrics["recall"] = table
    metrics["recall_jump"] = jump_table
    metrics["recall_summary"] = summarize_recall(table, 32)
    metrics["recall_jump_summary"] = summarize_recall(jump_table, 32)
    figure = plot_recall_errors(table, f"recall error against steps back, {args.env}", jump=jump_table)
    figure.savefig(os.path.join(args.out, "recall_errors.png"), dpi=100)
    for i in range(min(args.strips, len(records))):
        steps = min(args.strip_steps, records[i].length - 1)
        save_png(
            recall_strip(records[i], recall(model, records[i], steps), every=args.every, scale=scale),
            os.path.join(args.out, f"recall_{i}.png"),
        )
        jumped = recall(model, records[i], steps, jump=True)
        save_png(
            recall_strip(records[i], jumped, every=args.every, scale=scale),
            os.path.join(args.out, f"recall_jump_{i}.png"),
        )
    if "forward" in priors:
        # The table takes every episode longer than the horizon (imagine_errors skips the others); each
        # strip is cut to its own episode.
        horizon = min(args.horizon, max(lengths) - 1)
        imagined_table = imagine_errors(model, records, horizon, seed=args.seed)
        write_csv(imagined_table, os.path.join(args.out, "imagine_errors.csv"))
        metrics["imagine"] = imagined_table
        plot_imagine_errors(imagined_table).savefig(os.path.join(args.out, "imagine_errors.png"), dpi=100)
        for i in range(min(args.strips, len(records))):
            steps = min(horizon, records[i].length - 1)
            imagined = imagine(model, records[i], steps, n_samples=3, actions="record", seed=args.seed)
            true = image_part(records[i].observations)[: steps + 1]
            save_png(imagine_strip(imagined, true_frames=true, scale=scale), os.path.join(args.out, f"imagine_{i}.png"))
        actions: Any = None  # the paper's p(Z_t | Z_{t-1}) needs none
        if model.policy.aerr.forward_uses_action:  # the agent's actions, or a scripted episode's
            actions = "policy" if args.policy == "model" else records[0].actions[:horizon]
        free_steps = min(horizon, len(actions)) if isinstance(actions, np.ndarray) else horizon  # recorded: as many
        free = imagine(model, None, free_steps, n_samples=4, actions=actions, seed=args.seed)
        save_png(imagine_strip(free, scale=scale), os.path.join(args.out, "imagine_free.png"))
    if "associative" in priors:
        metrics["associate"] = associate_errors(
            model, records, max_steps_back=min(16, args.max_steps_back), seed=args.seed
        )
        middle = records[0].length // 2
        query = image_part(records[0].observations)[middle]  # the frame drawn
        observations = records[0].observations  # the observation associated: every part of a Dict one
        step = {key: value[middle] for key, value in observations.items()} if isinstance(observations, dict) else query
        assoc = associate(model, step, n_samples=3, seed=args.seed)
        past = recall(model, assoc.latents[0], min(8, args.strip_steps))
        ahead = min(8, records[0].length - 1 - middle)
        # imagined with the recorded actions that followed the query frame
        future_actions = records[0].actions[middle : middle + ahead][None].repeat(3, axis=0)
        future = imagine(model, assoc.latents[0], ahead, actions=future_actions) if "forward" in priors else None
        frames = image_part(records[0].observations)
        truth = (frames[max(0, middle - past.steps_back[-1]) : middle + 1], frames[middle + 1 : middle + 1 + ahead])
        figure_path = os.path.join(args.out, "associate.png")
        save_png(associate_figure(query, assoc, past, future, scale=scale, truth=truth), figure_path)
    metrics["seconds"] = time.perf_counter() - start
    with open(os.path.join(args.out, "metrics.json"), "w") as handle:
        json.dump(_finite_or_none(metrics), handle, indent=1, allow_nan=False)
    return metrics


class _HelpFormatter(argparse.RawDescriptionHelpFormatter, argparse.ArgumentDefaultsHelpFormatter):
    """The module docstring as written, and each option's default."""


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=_HelpFormatter)
    parser.add_argument("--model", required=True, help="a saved AERR-SAC model (.zip)")
    parser.add_argument("--env", required=True, help="a registered env id, e.g. RoombaDock-v0")
    parser.add_argument(
        "--env-kwargs", default=None, help="JSON keyword arguments of gym.make, e.g. '{\"image_size\": 64}'"
    )
    parser.add_argument("--buffer", default=None, help="the model's saved replay buffer (.pkl), for the references")
    parser.add_argument("--episodes", type=int, default=20, help="episodes recorded")
    parser.add_argument("--out", required=True, help="output folder")
    parser.add_argument("--policy", choices=("model", "scripted", "random"), default="model", help="who acts")
    parser.add_argument("--stochastic", action="store_true", help="sample the model's actions")
    parser.add_argument("--max-episode-steps", type=int, default=None, help="cut recorded episodes")
    parser.add_argument("--max-steps-back", type=int, default=64, help="steps back scored by the recall metrics")
    parser.add_argument("--horizon", type=int, default=16, help="steps imagined")
    parser.add_argument("--strips", type=int, default=2, help="episodes drawn as strips")
    parser.add_argument("--strip-steps", type=int, default=32, help="steps back drawn in a strip")
    parser.add_argument("--every", type=int, default=1, help="draw one step in EVERY")
    parser.add_argument("--scale", type=int, default=None, help="frame upscaling in strips (default: 2 below 48 px)")
    parser.add_argument(
        "--seed",
        type=int,
        default=1000,
        help="env seed of the first episode (then +1 each; memory.fit trains on seeds 0, 1, ...: keep them apart), "
        "and seed of the sampling",
    )
    parser.add_argument("--device", default="cpu", help="torch device")
    args = parser.parse_args(argv)
    require_at_least(
        parser,
        ("--episodes", args.episodes, 1),
        ("--max-steps-back", args.max_steps_back, 0),
        ("--max-episode-steps", args.max_episode_steps, 2),
        ("--horizon", args.horizon, 1),
        ("--strips", args.strips, 0),
        ("--strip-steps", args.strip_steps, 0),
        ("--every", args.every, 1),
        ("--scale", args.scale, 1),
        ("--seed", args.seed, 0),
    )
    if os.path.exists(args.out) and not os.path.isdir(args.out):
        parser.error(f"--out {args.out} is a file, not a folder")
    if args.env_kwargs:
        try:
            if not isinstance(json.loads(args.env_kwargs), dict):
                raise ValueError("not a JSON object")
        except ValueError as error:
            parser.error(f"--env-kwargs {args.env_kwargs!r} is not a JSON object ({error})")
    if args.buffer and not os.path.isfile(args.buffer):
        parser.error(f"--buffer {args.buffer}: no such file")
    th.set_num_threads(max(1, int(os.environ.get("OMP_NUM_THREADS", "1"))))
    try:
        metrics = run(args)
    except UsageError as error:
        print(f"python -m sb3_aerr.memory: error: {error}", file=sys.stderr)
        raise SystemExit(2) from None
    table, jump = metrics["recall"], metrics["recall_jump"]
    print("steps_back   n  recall_mse  psnr  jump_mse  psnr  mean_frame_mse  current_frame_mse")
    for i, s in enumerate(table["steps_back"]):
        if s in (0, 1, 2, 4, 8, 16, 24, 32, 48, 64) or i == len(table["steps_back"]) - 1:
            print(
                f"{s:10d} {table['n'][i]:3d} {table['mse'][i]:11.5f} {table['psnr'][i]:5.1f} "
                f"{jump['mse'][i]:9.5f} {jump['psnr'][i]:5.1f} "
                f"{table['mse_mean_frame'][i]:15.5f} {table['mse_current_frame'][i]:18.5f}"
            )
    print("recall summary (step by step):", metrics["recall_summary"])
    print("recall summary (lag jumps):   ", metrics["recall_jump_summary"])
    if "imagine" in metrics:
        print("imagine k-step mse:", np.round(metrics["imagine"]["mse"], 5).tolist())
        print("last frame stays:  ", np.round(metrics["imagine"]["mse_last_frame"], 5).tolist())
    if "associate" in metrics:
        print("associate:", {k: v for k, v in metrics["associate"].items() if k != "recall"})
    print(f"wrote {args.out} in {metrics['seconds']:.0f} s")


if __name__ == "__main__":
    main()
