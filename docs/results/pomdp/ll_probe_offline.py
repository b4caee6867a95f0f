"""
One-off diagnostic of the POMDP issue (docs/results/pomdp/README.md, section 12): how well AERR's latent
holds LunarLander-P's hidden velocities without SAC in the loop, under settings given as policy kwargs.

``--steps`` steps of uniform random actions on ``LunarLanderContinuous-P-v0`` (env seeds from the
training seed) fill the buffer, the encoder running at every step; then ``model.train`` runs in
chunks of ``--chunk`` updates at batch 256 (SAC's updates included, as in a run; the actor does not
act here), and after each chunk ``ll_probe.probe`` scores linear and MLP probes of ``(vx, vy, angular
velocity)`` from ``mu_t`` on 40 held-out random-action episodes (env seeds from 3000000).

    python docs/results/pomdp/ll_probe_offline.py --name defaults
    python docs/results/pomdp/ll_probe_offline.py --name beta01 --kwargs "dict(beta=0.1)"
    python docs/results/pomdp/ll_probe_offline.py --name floor1e-7 --min-variance 1e-7

Rows go to OUT/NAME_sSEED.jsonl (--out, default /work/notes/llprobe).
"""

import argparse
import json
import os
import time
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import torch as th
from ll_probe import TASK, probe

import envs  # noqa: F401  (registers the -P / -V ids)
from sb3_aerr import SAC
from sb3_aerr.common import losses
from sb3_aerr.memory.fit import collect


def set_variance_floor(floor: float) -> None:
    """Patch the calibrated variances' floor: the constant and the defaults it was bound to."""
    losses.MIN_CALIBRATED_VARIANCE = floor
    for function in (losses.gaussian_nll, losses.lag_nll):
        function.__defaults__ = (*function.__defaults__[:-1], floor)


def offline_parser(description: str, chunks: int, chunk: int, out: str) -> argparse.ArgumentParser:
    """The arguments the offline studies share: a named setting's kwargs, its data and its update chunks."""
    parser = argparse.ArgumentParser(description=description, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--name", required=True)
    parser.add_argument("--kwargs", default="{}", help='policy kwargs as a dict literal, e.g. "dict(beta=0.1)"')
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--steps", type=int, default=20000)
    parser.add_argument("--chunks", type=int, default=chunks)
    parser.add_argument("--chunk", type=int, default=chunk)
    parser.add_argument("--frames", type=int, default=1, help="observations stacked as the model's input")
    parser.add_argument("--out", default=out)
    return parser


def fresh_model(task: str, args: argparse.Namespace) -> tuple[SAC, gym.Env]:
    """A fresh AERR-SAC model with ``args.kwargs`` on ``task`` (``args.frames`` stacked), ready for ``collect``."""
    env = gym.make(task)
    if args.frames > 1:
        env = gym.wrappers.FrameStackObservation(env, args.frames)
    kwargs = eval(args.kwargs)  # a dict literal given on the command line
    model = SAC("AERRPolicy", env, policy_kwargs=kwargs or None, buffer_size=args.steps, seed=args.seed, device="cpu")
    model._setup_learn(1)  # the logger and the buffer's episode bookkeeping, as learn() does
    return model, env


def train_in_chunks(
    model: SAC, args: argparse.Namespace, measure: Callable[[], dict[str, Any]], logged: tuple[str, ...]
) -> None:
    """
    ``model.train`` in ``args.chunks`` chunks of ``args.chunk`` updates at batch 256, one JSON row before the first
    and after each: the setting, ``measure()``, the seconds since the first chunk began (the probes' time included)
    and the last logged training values of ``aerr/mse*`` and of ``logged``, under their logger names (so that a
    training ``aerr/latent_norm`` stays apart from a probe's ``latent_norm``), to OUT/NAME_sSEED.jsonl and stdout.
    """
    os.makedirs(args.out, exist_ok=True)
    path = os.path.join(args.out, f"{args.name}_s{args.seed}.jsonl")
    start = time.time()
    with open(path, "w") as out:
        for chunk in range(args.chunks + 1):
            if chunk:
                model.train(gradient_steps=args.chunk, batch_size=256)
            row: dict[str, Any] = {"name": args.name, "kwargs": args.kwargs, "updates": chunk * args.chunk}
            row.update(measure())
            row["sec"] = round(time.time() - start, 1)
            row.update(
                {
                    k: round(v, 5)
                    for k, v in model.logger.name_to_value.items()
                    if k.startswith("aerr/mse") or k in logged
                }
            )
            out.write(json.dumps(row) + "\n")
            out.flush()
            print(json.dumps(row), flush=True)


def main() -> None:
    parser = offline_parser(__doc__ or "", chunks=4, chunk=1500, out="/work/notes/llprobe")
    parser.add_argument(
        "--min-variance",
        type=float,
        default=None,
        help="patch the floor of every calibrated variance (losses.MIN_CALIBRATED_VARIANCE, 1e-4) for this run",
    )
    args = parser.parse_args()
    th.set_num_threads(1)
    if args.min_variance is not None:
        set_variance_floor(args.min_variance)
    model, env = fresh_model(TASK, args)
    collect(model, env, args.steps, seed=args.seed)

    def measure() -> dict[str, Any]:
        result = probe(model, 40, 3_000_000, random_actions=True, frames=args.frames)
        result.pop("episode_lengths")
        return {"min_variance": args.min_variance, **result}

    train_in_chunks(model, args, measure, logged=("aerr/latent_norm",))


if __name__ == "__main__":
    main()
