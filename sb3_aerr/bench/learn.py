"""
Environment steps per second of ``learn()``, AERR-SAC against SB3's SAC, measured in one run.

``python -m sb3_aerr.bench learn`` prints, for each suite, the median rate of ``learn()`` chunks
timed in alternation (the machines are noisy: ratios in one run, not absolute figures):

- ``pixels``: AERR-SAC with the CPU config (``zoo_configs/aerr_sac_cpu.yml``, RoombaDock-v0 at
  36 px) against stock SB3 ``SAC("CnnPolicy")`` on 4 stacked frames with the same batch size,
  updates per env step, gradient_steps, heads and image size (``zoo_configs/sac_cpu.yml``: one env and
  an update every 2 steps; the AERR config: two envs and an update a vector step), both built by
  rl_zoo3's ExperimentManager as ``python -m sb3_aerr.train`` builds them;
- ``vector``: ``SAC("AERRPolicy", env)`` with its defaults against SB3 ``SAC("MlpPolicy", env)``
  with its defaults on ``Pendulum-P-v0`` (the velocity hidden; ``envs.pomdp``).

Each model first runs its warm-up (``learning_starts`` steps, then a few updates), so that every
timed chunk holds an update every ``train_freq`` steps, as in a long run.
"""

import argparse
import functools
import tempfile
import time
from collections.abc import Callable, Sequence

import numpy as np
import torch as th
from stable_baselines3 import SAC as SB3SAC
from stable_baselines3.common.base_class import BaseAlgorithm

from sb3_aerr.sac.sac import SAC

SUITES = ("pixels", "vector")


def zoo_model(method: str, folder: str, seed: int = 0) -> BaseAlgorithm:
    """A CPU-config model of a ``bench.curves`` method, built by rl_zoo3's ExperimentManager."""
    from sb3_aerr.bench.curves import _manager

    manager = _manager(method, seed, folder, "cpu", "RoombaDock-v0", "cpu")
    result = manager.setup_experiment()
    assert result is not None
    return result[0]


def pixel_models(folder: str, seed: int = 0) -> dict[str, BaseAlgorithm]:
    """AERR-SAC with the CPU config and SB3 ``SAC("CnnPolicy")`` on 4 stacked frames with the same settings."""
    return {"aerr": zoo_model("aerr_sac", folder, seed), "sb3": zoo_model("sac_framestack", folder, seed)}


def vector_models(seed: int = 0) -> dict[str, BaseAlgorithm]:
    """AERR-SAC and SB3 SAC, each with its defaults, on Pendulum-P-v0."""
    import envs  # noqa: F401  (registers Pendulum-P-v0)

    return {
        "aerr": SAC("AERRPolicy", "Pendulum-P-v0", seed=seed, device="cpu"),
        "sb3": SB3SAC("MlpPolicy", "Pendulum-P-v0", seed=seed, device="cpu"),
    }


def chunk_rates(models: dict[str, BaseAlgorithm], chunk: int, rounds: int) -> dict[str, list[float]]:
    """Steps per second of ``rounds`` chunks of ``chunk`` steps per model, in alternation."""
    rates: dict[str, list[float]] = {name: [] for name in models}
    for _ in range(rounds):
        for name, model in models.items():
            start = time.perf_counter()
            model.learn(chunk, reset_num_timesteps=False)
            rates[name].append(chunk / (time.perf_counter() - start))
    return rates


def warm_up(model: BaseAlgorithm, updates: int = 20) -> None:
    """Fill the buffer to ``learning_starts`` and run a few updates, untimed."""
    train_freq = model.train_freq.frequency  # type: ignore[attr-defined]
    model.learn(int(model.learning_starts) + updates * train_freq)  # type: ignore[attr-defined]


def compare(build: Callable[[], dict[str, BaseAlgorithm]], chunk: int, rounds: int, title: str) -> float:
    models = build()
    for model in models.values():
        warm_up(model)
    rates = chunk_rates(models, chunk, rounds)
    medians = {name: float(np.median(values)) for name, values in rates.items()}
    ratio = medians["aerr"] / medians["sb3"]
    settings = {
        name: f"batch {model.batch_size}, train_freq {model.train_freq.frequency}"  # type: ignore[attr-defined]
        for name, model in models.items()
    }
    print(f"\n== {title}")
    for name, model in models.items():
        spread = f"{min(rates[name]):.0f}-{max(rates[name]):.0f}"
        print(f"{name:5s} {type(model.policy).__name__:16s} {settings[name]}: {medians[name]:7.1f} steps/s ({spread})")
    print(f"AERR / SB3 steps per second: {ratio:.2f}  ({rounds} chunks of {chunk} steps each, medians)")
    return ratio


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--suites", nargs="+", choices=SUITES, default=list(SUITES))
    parser.add_argument("--chunk", type=int, default=500, help="steps per timed learn() chunk")
    parser.add_argument("--rounds", type=int, default=5, help="timed chunks per model")
    parser.add_argument("--threads", type=int, default=1, help="torch threads (1 keeps shared machines comparable)")
    args = parser.parse_args(argv)
    if args.chunk < 1 or args.rounds < 1:
        parser.error("--chunk and --rounds must be at least 1")
    th.set_num_threads(args.threads)
    print(f"torch threads: {th.get_num_threads()}")
    if "pixels" in args.suites:
        with tempfile.TemporaryDirectory() as folder:
            build = functools.partial(pixel_models, folder)
            compare(build, args.chunk, args.rounds, "pixels: CPU configs on RoombaDock-v0 at 36 px")
    if "vector" in args.suites:
        compare(vector_models, args.chunk, args.rounds, "vector: defaults on Pendulum-P-v0")


if __name__ == "__main__":
    main()
