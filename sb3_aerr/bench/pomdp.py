"""
The POMDP benchmark of pomdp-baselines (Ni et al., 2022, https://arxiv.org/abs/2110.05038): control
tasks observed through positions only (``-P``) or velocities only (``-V``), see :mod:`envs.pomdp`.

::

    python -m sb3_aerr.bench pomdp                       # 4 tasks x 5 methods x 3 seeds (resumes)
    python -m sb3_aerr.bench pomdp --tasks Pendulum-P-v0 --methods sac_oracle sac_masked aerr_sac \\
        --seeds 0 --steps 20000 --jobs 2                 # two runs at a time, one process each
    python -m sb3_aerr.bench pomdp --plot                # table and figures only

Methods (stock settings: SB3's defaults, AERR-SAC's own defaults):

- ``aerr_sac``: ``sb3_aerr.SAC("AERRPolicy", env)`` on the masked observation;
- ``sac_oracle``: SB3 ``SAC("MlpPolicy")`` on the fully observed base env (e.g. ``Pendulum-v1``);
  its runs live in ``OUT/BASE_ID/`` and serve every task of that base (``-P`` and ``-V``);
- ``sac_masked``: SB3 ``SAC("MlpPolicy")`` on the masked observation (no memory);
- ``sac_stack4``: SB3 ``SAC("MlpPolicy")`` on the last 4 masked observations (``VecFrameStack``);
- ``recurrent_ppo``: sb3-contrib's ``RecurrentPPO("MlpLstmPolicy")`` (an LSTM trained by BPTT).

The only change to the defaults: off-policy methods get ``buffer_size = min(1e6, max(budget,
the task's default budget))``, which evicts nothing within the budget, as SB3's 1e6 would not,
but keeps checkpoints small. A run resumed to a larger ``--steps`` grows its buffer to the new
budget's buffer size (the formula above), its stored steps kept in place, so it trains as a run
started with that budget; unless ``--params`` set ``buffer_size``, or the buffer has evicted steps
already (a run past its buffer's size), which keeps its size.

Each run, a (task, method, seed), trains in chunks of ``--eval-freq`` steps (``learn(...,
reset_num_timesteps=False)``). After each chunk it plays ``--eval-episodes`` deterministic
episodes with SB3's ``evaluate_policy`` (which carries the recurrent state of RecurrentPPO and
AERRPolicy) on held-out env seeds (from 1000000, the same for every method, seed and
evaluation; training seeds must be below), appends a row to ``OUT/TASK/METHOD[+TAG]/seedS/evals.csv``
and then checkpoints ``model.zip`` (and ``replay_buffer.pkl`` for off-policy methods). The row holds
the chunk's ``target`` budget, ``num_timesteps``, ``mean_return``, ``std_return``, ``elapsed_s``
(training and evaluation so far), ``train_s`` and ``steps_per_s`` (env steps per second of the
chunk's training, gradient steps included) and, for AERR-SAC, the chunk's mean of each ``aerr/*``
scalar of its logger (``aerr/staleness``, ``aerr/latent_norm``, the loss terms...). A run started
again continues from its checkpoint (rows past it are dropped, so a run killed between its row and its
checkpoint trains that chunk again); its envs start new episodes. A model
whose replay buffer is missing or from another checkpoint is refused, naming the folder.

The returns of uniformly random actions (20 episodes, env seeds from 2000000) are cached in
``OUT/TASK/random.csv``. ``OUT/summary.md`` gets the normalised scores ``(R - R_random) /
(R_oracle - R_random)`` at half and all of each task's budget (R: one seed's mean evaluation
return; R_oracle: the mean over ``sac_oracle`` seeds at the same budget, those of ``sac_oracle+TAG`` for a
variant ``METHOD+TAG`` where they ran), each seed's score,
env steps per second, AERR's scalars and pomdp-baselines' published figures for the same tasks;
``OUT/TASK.png`` the learning curves (thin: each seed; bold: mean over seeds).

A variant is named by ``--tag`` and configured by ``--params KEY:VALUE ...``: hyperparameters of
the algorithm's constructor (e.g. ``learning_starts:50``, ``policy_kwargs:"dict(latent_dim=32)"``);
``METHOD.KEY:VALUE`` applies to one method only. Its runs are ``OUT/TASK/METHOD+TAG/``; a run
records its parameters (``params.txt``) and refuses to resume with others, and what its model was built
with (``settings.txt``: the policy kwargs as resolved, space defaults included; ``summary.md`` flags the seeds of
one method built differently, e.g. under an older version's defaults). ``--steps`` and
``--eval-freq`` take one number for every task or ``TASK=N`` items (e.g. ``--steps 5000
LunarLanderContinuous-P-v0=50000``); the defaults depend on the task (Pendulum: 20000 steps,
evaluations every 2000; LunarLander and locomotion: 100000, every 5000 and 10000).
"""

from __future__ import annotations

import argparse
import ast
import copy
import csv
import math
import multiprocessing
import re
import time
import traceback
from collections import defaultdict
from collections.abc import Iterable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
from stable_baselines3 import SAC as SB3SAC
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.vec_env import VecEnv, VecFrameStack

from envs.pomdp import POMDP_TASKS, base_env_id, import_base_dependency, register_pomdp_envs
from sb3_aerr import SAC as AERRSAC
from sb3_aerr.bench.runs import canonical, check_params, load_checkpoint, save_checkpoint, write_csv
from sb3_aerr.common.buffers import grow_replay_buffer
from sb3_aerr.sac.sac import reduced_by_max

#: Method name -> label in tables and figures.
METHODS: dict[str, str] = {
    "aerr_sac": "AERR-SAC (AERRPolicy)",
    "sac_oracle": "SAC, full state (oracle)",
    "sac_masked": "SAC, masked obs (no memory)",
    "sac_stack4": "SAC, 4 stacked obs",
    "recurrent_ppo": "RecurrentPPO (LSTM)",
}
ORACLE = "sac_oracle"
DEFAULT_TASKS = ("Pendulum-P-v0", "Pendulum-V-v0", "LunarLanderContinuous-P-v0", "LunarLanderContinuous-V-v0")
#: Task family (id prefix) -> (default budget, default evaluation interval), in env steps.
FAMILY_DEFAULTS: dict[str, tuple[int, int]] = {
    "Pendulum": (20_000, 2_000),
    "LunarLander": (100_000, 5_000),
    "Bullet": (100_000, 10_000),
}
EVAL_SEED = 1_000_000  # env seed of the evaluation episodes (held out: training seeds are below)
RANDOM_SEED = 2_000_000  # env seeds of the random-policy episodes
RANDOM_EPISODES = 20
STACK = 4
MAX_BUFFER = 1_000_000  # SB3's default buffer_size
BASE_FIELDS = [
    "target",
    "num_timesteps",
    "mean_return",
    "std_return",
    "episodes",
    "elapsed_s",
    "train_s",
    "steps_per_s",
]

# --------------------------------------------------------------------------------------------
# pomdp-baselines' published figures

#: Where the figures of :data:`PUBLISHED` come from: https://github.com/twni2016/pomdp-baselines at this commit.
PUBLISHED_REPO = "https://github.com/twni2016/pomdp-baselines"
PUBLISHED_COMMIT = "28cb5dda93d8182fbe3e3055b39f839b1274aa94"
_CONSTANTS = "scripts/constants.py (table_results)"
_LOCOMOTION_NOTE = (
    "horizontal reference lines of their 1.5M-step figures; their recurrent SAC/TD3's own returns are "
    "only in the data.zip of their readme (Google Drive), not in the repository"
)


def _reference(oracle: float, markovian: float, random: float) -> list[dict[str, Any]]:
    """The three reference figures pomdp-baselines gives for a locomotion task."""
    return [
        {
            "method": "Oracle: SAC on the full state (their readme: Table 1 of arXiv:2005.05719)",
            "return": oracle,
            "steps": 1_500_000,
            "source": _CONSTANTS,
            "note": _LOCOMOTION_NOTE,
        },
        {
            "method": "Markovian: memoryless policy on the masked observation",
            "return": markovian,
            "steps": 1_500_000,
            "source": _CONSTANTS,
            "note": _LOCOMOTION_NOTE,
        },
        {"method": "Random", "return": random, "steps": 0, "source": _CONSTANTS, "note": ""},
    ]


#: pomdp-baselines' published returns for our task ids (their ``Hopper-P`` is ``HopperBullet-P-v0``...).
#: The recurrent SAC/TD3 of Ni et al. trains an LSTM/GRU by backpropagation through time over
#: sampled sequences (64 steps, or whole episodes). Their repository publishes a number for their
#: recurrent agent itself only for Pendulum-V (the example notebook); for the locomotion tasks it
#: gives the Oracle, Markovian and Random reference lines of their figures. Nothing is published
#: for Pendulum-P or LunarLander (their LunarLander-P/-V wrap the discrete ``LunarLander-v2``).
PUBLISHED: dict[str, list[dict[str, Any]]] = {
    "Pendulum-V-v0": [
        {
            "method": "their recurrent TD3 (LSTM, context 64, gamma 0.9; BPTT), 1 seed",
            "return": -183.5,
            "steps": 31_000,
            "source": "example.ipynb (cell 10 output)",
            "note": "mean of 10 deterministic episodes at the last evaluation; -181.7 averaged over its "
            "last 10 evaluations (22k-31k steps); -1688.9 at 2k steps",
        }
    ],
    "AntBullet-P-v0": _reference(3394, 1132.946, 372.6779),
    "AntBullet-V-v0": _reference(3394, 645.05, 372.6779),
    "HalfCheetahBullet-P-v0": _reference(2994, 870.48, -1256.6604),
    "HalfCheetahBullet-V-v0": _reference(2994, 517.946, -1256.6604),
    "HopperBullet-P-v0": _reference(2434, 477.911, 19.9634),
    "HopperBullet-V-v0": _reference(2434, 228.366, 19.9634),
    "Walker2DBullet-P-v0": _reference(2225, 471.815, 16.5319),
    "Walker2DBullet-V-v0": _reference(2225, 214.45, 16.5319),
}


# --------------------------------------------------------------------------------------------
# Runs


def family(task: str) -> str:
    """The key of :data:`FAMILY_DEFAULTS` a task belongs to."""
    if task.startswith("Pendulum"):
        return "Pendulum"
    if task.startswith("LunarLander"):
        return "LunarLander"
    return "Bullet"


def run_name(method: str, tag: str | None = None) -> str:
    """The name of a method's runs (folder, table row): ``METHOD`` or ``METHOD+TAG``."""
    return f"{method}+{tag}" if tag else method


def label(name: str) -> str:
    """The label of a run name in tables and figures."""
    method, _, tag = name.partition("+")
    return METHODS.get(method, method) + (f" [{tag}]" if tag else "")


def task_folder(out: Path, task: str, method: str) -> Path:
    """``OUT/TASK`` for a method's runs on ``task``; ``OUT/BASE_ID`` for the oracle, shared by the base's tasks."""
    return out / (base_env_id(task) if method == ORACLE else task)


@dataclass(frozen=True)
class RunSpec:
    """
    One run: a method on a task with one seed, and how to train and evaluate it.

    :param task: the partially observed task id (the oracle trains on its base env)
    :param method: a key of :data:`METHODS`
    :param seed: the training seed (of the algorithm and of the training env)
    :param steps: the budget, in env steps
    :param eval_freq: env steps between evaluations and checkpoints
    :param eval_episodes: deterministic episodes per evaluation
    :param out: the benchmark's output folder
    :param tag: the variant's name, if any
    :param params: constructor keyword arguments over the method's defaults
    :param threads: torch CPU threads
    :param device: torch device
    :param tensorboard: log to ``OUT/tb``
    """

    task: str
    method: str
    seed: int
    steps: int
    eval_freq: int
    eval_episodes: int
    out: Path
    tag: str | None = None
    params: dict[str, Any] = field(default_factory=dict)
    threads: int = 1
    device: str = "auto"
    tensorboard: bool = False

    @property
    def name(self) -> str:
        """The run name (see :func:`run_name`)."""
        return run_name(self.method, self.tag)

    @property
    def env_id(self) -> str:
        """The id the run trains and is evaluated on."""
        return base_env_id(self.task) if self.method == ORACLE else self.task

    @property
    def directory(self) -> Path:
        """``OUT/TASK/NAME/seedS`` (``OUT/BASE_ID/...`` for the oracle)."""
        return task_folder(self.out, self.task, self.method) / self.name / f"seed{self.seed}"


def _recurrent_ppo() -> type[BaseAlgorithm]:
    try:
        from sb3_contrib import RecurrentPPO
    except ImportError as error:
        raise ImportError(
            f"recurrent_ppo needs sb3-contrib ({error}): pip install 'sb3-contrib>=2.9,<3.0' "
            "(or pip install 'sb3-aerr[pomdp]')"
        ) from error
    return RecurrentPPO


def algorithm_class(method: str) -> type[BaseAlgorithm]:
    """The algorithm class of a method."""
    if method == "aerr_sac":
        return AERRSAC
    if method == "recurrent_ppo":
        return _recurrent_ppo()
    if method in METHODS:
        return SB3SAC
    raise ValueError(f"unknown method {method!r}; choose from {', '.join(METHODS)}")


def make_env(spec: RunSpec, seed: int | None) -> VecEnv:
    """
    The one-env VecEnv a run trains (``seed``: the run's) or is evaluated on (``seed=None``, seeded
    before each evaluation): the task, its base env for the oracle, 4 stacked observations for ``sac_stack4``.
    """
    import_base_dependency(spec.env_id)  # the oracle's base (e.g. HalfCheetahBulletEnv-v0) is registered on import
    env = make_vec_env(spec.env_id, n_envs=1, seed=seed)
    if spec.method == "sac_stack4":
        env = VecFrameStack(env, STACK)
    return env


def buffer_size(spec: RunSpec) -> int:
    """The replay buffer size of an off-policy run: its budget or its task's default budget, at most SB3's 1e6."""
    return min(MAX_BUFFER, max(spec.steps, FAMILY_DEFAULTS[family(spec.task)][0]))


def grow_buffer(model: BaseAlgorithm, spec: RunSpec) -> str | None:
    """
    Grow a resumed off-policy run's replay buffer to :func:`buffer_size` of a larger ``--steps`` (unless
    ``--params`` set ``buffer_size``), so that it evicts nothing within the new budget either.

    :return: what was done, to print; ``None`` if nothing was to do
    """
    if not isinstance(model, OffPolicyAlgorithm) or "buffer_size" in spec.params or model.replay_buffer is None:
        return None
    size, buffer = buffer_size(spec), model.replay_buffer
    if size <= buffer.buffer_size * model.n_envs:
        return None
    if buffer.size() != model.num_timesteps // model.n_envs:  # grown, its rows would no longer follow the steps
        return (
            f"replay buffer keeps its {buffer.buffer_size * model.n_envs} steps (it has evicted "
            f"{model.num_timesteps - buffer.size() * model.n_envs} of the {model.num_timesteps} steps taken)"
        )
    try:
        grown = grow_replay_buffer(buffer, size)
    except ValueError as error:
        return f"replay buffer keeps its {buffer.buffer_size * model.n_envs} steps ({error})"
    if not grown:
        return None
    model.buffer_size = size
    return f"replay buffer grown to {size} steps"


def build_model(spec: RunSpec, env: VecEnv) -> BaseAlgorithm:
    """
    A new model of ``spec.method`` on ``env``: the method's defaults, ``spec.params`` over them.

    :param spec: the run
    :param env: its training env
    :return: the model
    """
    kwargs: dict[str, Any] = {
        "seed": spec.seed,
        "device": spec.device,
        "verbose": 0,
        "tensorboard_log": str(spec.out / "tb") if spec.tensorboard else None,
    }
    cls = algorithm_class(spec.method)
    if issubclass(cls, OffPolicyAlgorithm):
        kwargs["buffer_size"] = buffer_size(spec)
    kwargs.update(copy.deepcopy(spec.params))  # SB3 fills in policy_kwargs: the next seed's spec must not see it
    policy = {"aerr_sac": "AERRPolicy", "recurrent_ppo": "MlpLstmPolicy"}.get(spec.method, "MlpPolicy")
    return cls(policy, env, **kwargs)


class LoggerScalars(BaseCallback):
    """
    Collect the logger's scalars named ``PREFIX*`` after each ``train()`` call of a learn chunk
    (the logger keeps the last recorded values until it dumps them): call :meth:`collect` once
    more after ``learn`` returns, then :meth:`means`.

    :param prefix: the names to collect
    """

    def __init__(self, prefix: str = "aerr/") -> None:
        super().__init__()
        self.prefix = prefix
        self.values: dict[str, list[float]] = defaultdict(list)
        self._n_updates: int | None = None

    def _on_training_start(self) -> None:
        self._n_updates = getattr(self.model, "_n_updates", 0)

    def _on_step(self) -> bool:
        self.collect()
        return True

    def collect(self) -> None:
        """Record the prefixed scalars if the model trained since the last call."""
        n_updates = getattr(self.model, "_n_updates", 0)
        if n_updates == self._n_updates:
            return
        self._n_updates = n_updates
        for key, value in self.model.logger.name_to_value.items():
            if key.startswith(self.prefix):
                self.values[key].append(float(value))

    def means(self) -> dict[str, float]:
        """The mean of each collected scalar, or its largest value where SAC reduces it so (``reduced_by_max``)."""
        return {
            key: float(np.max(values) if reduced_by_max(key) else np.mean(values))
            for key, values in sorted(self.values.items())
        }


def evaluate(model: BaseAlgorithm, env: VecEnv, n_episodes: int) -> list[float]:
    """
    Returns of ``n_episodes`` deterministic episodes on the held-out env seeds (the same for every call).

    :param model: the agent
    :param env: its one-env evaluation VecEnv
    :param n_episodes: number of episodes
    :return: the episode returns
    """
    env.seed(EVAL_SEED)
    returns, _ = evaluate_policy(
        model, env, n_eval_episodes=n_episodes, deterministic=True, return_episode_rewards=True
    )
    return [float(r) for r in returns]  # type: ignore[union-attr]


SETTINGS_FILE = "settings.txt"


def settings_text(model: BaseAlgorithm) -> str:
    """
    What a new run was built with beyond its ``--params``: the policy kwargs as the algorithm resolved them
    (AERR-SAC writes its space defaults there) and AERR's save format, so that seeds of one method started
    under different package defaults can be told apart (:func:`settings_warning`).
    """
    settings = {"policy_kwargs": model.policy_kwargs, "aerr_save_format": getattr(model, "aerr_save_format", None)}
    return repr(canonical(settings))


def settings_warning(folder: Path, name: str) -> str | None:
    """
    A warning when the seeds of run name ``name`` in ``folder`` (``OUT/TASK``) were built with different
    settings (their ``settings.txt``; runs from before the file have none and are not compared).
    """
    found = {
        int(path.parent.name.removeprefix("seed")): path.read_text().strip()
        for path in sorted((folder / name).glob(f"seed*/{SETTINGS_FILE}"))
    }
    groups: dict[str, list[int]] = defaultdict(list)
    for seed, text in sorted(found.items()):
        groups[text].append(seed)
    if len(groups) < 2:
        return None
    seeds = " against ".join("seeds " + ", ".join(map(str, group)) for group in groups.values())
    return (
        f"**Warning**: the seeds of `{name}` were built with different settings ({seeds}; see their {SETTINGS_FILE})."
    )


def read_rows(path: Path) -> list[dict[str, float]]:
    """The rows of a CSV file of numbers (empty cells: nan); ``[]`` if there is none."""
    if not path.is_file():
        return []
    with path.open() as f:
        return [
            {k: float(v) if v not in ("", "nan") else math.nan for k, v in row.items()} for row in csv.DictReader(f)
        ]


INTEGER_FIELDS = ("target", "num_timesteps", "episodes", "episode", "env_seed", "length")


def write_rows(path: Path, rows: Iterable[dict[str, Any]], fields: Sequence[str]) -> None:
    """
    Write ``rows`` as CSV, keeping the old file if interrupted (:func:`~sb3_aerr.bench.runs.write_csv`);
    counts, read back as floats, are written as integers.
    """
    write_csv(
        path,
        (
            {
                k: int(v) if k in INTEGER_FIELDS and isinstance(v, float) and v.is_integer() else v
                for k, v in row.items()
            }
            for row in rows
        ),
        fields,
    )


def _fields(rows: Sequence[dict[str, Any]]) -> list[str]:
    extra = sorted({key for row in rows for key in row} - set(BASE_FIELDS))
    return BASE_FIELDS + extra


def _targets(steps: int, eval_freq: int) -> list[int]:
    """The budgets a run is evaluated at: every ``eval_freq`` steps, and ``steps``."""
    return sorted({*range(eval_freq, steps + 1, eval_freq), steps})


def run_one(spec: RunSpec) -> str:
    """
    Train one run to its budget, resuming from its checkpoint: the worker of ``--jobs``.

    :param spec: the run
    :return: a line describing where it ended
    """
    th.set_num_threads(spec.threads)
    register_pomdp_envs()
    directory = spec.directory
    check_params(directory, spec.params)
    cls = algorithm_class(spec.method)
    env = make_env(spec, spec.seed)
    eval_env = make_env(spec, None)
    checkpoint = directory / "model.zip"
    prefix = f"{spec.task if spec.method != ORACLE else spec.env_id} {spec.name} seed {spec.seed}"
    if checkpoint.is_file():
        model = load_checkpoint(cls, directory, env, spec.device)
        print(f"{prefix}: resumed at {model.num_timesteps} steps", flush=True)
        if grew := grow_buffer(model, spec):
            print(f"{prefix}: {grew}", flush=True)
    else:
        model = build_model(spec, env)
        (directory / SETTINGS_FILE).write_text(settings_text(model) + "\n")
    rows: list[dict[str, Any]] = [
        r for r in read_rows(directory / "evals.csv") if r["num_timesteps"] <= model.num_timesteps
    ]
    done = {int(r["target"]) for r in rows}
    elapsed = rows[-1]["elapsed_s"] if rows else 0.0
    try:
        for target in _targets(spec.steps, spec.eval_freq):
            if target in done or (rows and model.num_timesteps >= target and rows[-1]["num_timesteps"] >= target):
                continue  # evaluated already (RecurrentPPO overshoots a target by up to one rollout)
            start, steps_before = time.time(), model.num_timesteps
            scalars = LoggerScalars()
            if model.num_timesteps < target:
                model.learn(
                    target - model.num_timesteps,
                    callback=scalars,
                    reset_num_timesteps=False,
                    tb_log_name=f"{spec.env_id}_{spec.name}_seed{spec.seed}",
                )
                scalars.collect()
            train_s = time.time() - start
            returns = evaluate(model, eval_env, spec.eval_episodes)
            elapsed += time.time() - start
            trained = model.num_timesteps - steps_before
            row = {
                "target": target,
                "num_timesteps": model.num_timesteps,
                "mean_return": float(np.mean(returns)),
                "std_return": float(np.std(returns)),
                "episodes": len(returns),
                "elapsed_s": round(elapsed, 2),
                "train_s": round(train_s, 3),
                "steps_per_s": round(trained / train_s, 1) if trained and train_s > 0 else math.nan,
                **scalars.means(),
            }
            rows.append(row)
            # The row first: a run killed before its checkpoint drops the row on resume (it is past the
            # checkpoint) and trains the chunk again, instead of keeping the checkpoint without its row.
            write_rows(directory / "evals.csv", rows, _fields(rows))
            save_checkpoint(model, directory)
            print(
                f"{prefix}: {model.num_timesteps:7d} steps  return {row['mean_return']:9.1f} "
                f"+- {row['std_return']:7.1f}  {row['steps_per_s']:7.1f} steps/s  {elapsed:7.0f} s",
                flush=True,
            )
    finally:
        env.close()
        eval_env.close()
    return f"{prefix}: {model.num_timesteps} steps"


def random_returns(task: str, out: Path, episodes: int = RANDOM_EPISODES) -> list[float]:
    """
    Returns of uniformly random actions on ``task`` (env seeds ``RANDOM_SEED + i``), cached in ``OUT/TASK/random.csv``.

    :param task: a task id
    :param out: the benchmark's output folder
    :param episodes: number of episodes
    :return: the episode returns
    """
    path = out / task / "random.csv"
    rows = read_rows(path)
    if len(rows) >= episodes:
        return [r["return"] for r in rows[:episodes]]
    env = gym.make(task)
    env.action_space.seed(RANDOM_SEED)
    records = []
    for episode in range(episodes):
        env.reset(seed=RANDOM_SEED + episode)
        total, length, finished = 0.0, 0, False
        while not finished:
            _, reward, terminated, truncated, _ = env.step(env.action_space.sample())
            total, length, finished = total + float(reward), length + 1, terminated or truncated
        records.append({"episode": episode, "env_seed": RANDOM_SEED + episode, "return": total, "length": length})
    env.close()
    path.parent.mkdir(parents=True, exist_ok=True)
    write_rows(path, records, ["episode", "env_seed", "return", "length"])
    return [r["return"] for r in records]


# --------------------------------------------------------------------------------------------
# Table and figures

Curves = dict[str, dict[int, list[dict[str, float]]]]  # run name -> seed -> evals.csv rows


def load_curves(out: Path, task: str) -> Curves:
    """Every run of ``task`` on disk (the oracle's from ``OUT/BASE_ID``), in the order of :data:`METHODS`."""
    found: Curves = {}
    for folder in (out / task, out / base_env_id(task)):
        for path in sorted(folder.glob("*/seed*/evals.csv")):
            rows = read_rows(path)
            name = path.parent.parent.name
            if rows and (name.partition("+")[0] == ORACLE) == (folder.name != task):
                found.setdefault(name, {})[int(path.parent.name.removeprefix("seed"))] = rows
    order = list(METHODS)
    return dict(sorted(found.items(), key=lambda kv: (order.index(kv[0].partition("+")[0]), kv[0])))


def row_at(rows: Sequence[dict[str, float]], budget: int) -> dict[str, float] | None:
    """The evaluation row of a run at ``budget`` (its ``target``), if it got there."""
    return next((r for r in reversed(rows) if int(r["target"]) == budget), None)


def returns_at(seeds: dict[int, list[dict[str, float]]], budget: int) -> dict[int, float]:
    """Each seed's mean evaluation return at ``budget`` (seeds that got there)."""
    found = {seed: row_at(rows, budget) for seed, rows in seeds.items()}
    return {seed: row["mean_return"] for seed, row in sorted(found.items()) if row is not None}


def normalised(value: float, random: float, oracle: float) -> float:
    """``(value - random) / (oracle - random)`` (nan without an oracle, or if it is no better than random)."""
    if not math.isfinite(oracle) or oracle <= random:
        return math.nan
    return (value - random) / (oracle - random)


def steps_per_second(runs: Sequence[Sequence[dict[str, float]]]) -> float:
    """
    Env steps per second of training of a method: all its runs' steps over all their training time, so that a
    run still in its update-free first ``learning_starts`` steps does not count as one fast run among slow ones.

    :param runs: each run's rows (``evals.csv``)
    """
    steps = sum(rows[-1]["num_timesteps"] for rows in runs if rows)
    train_s = sum(r["train_s"] for rows in runs for r in rows if math.isfinite(r["train_s"]))
    return steps / train_s if train_s > 0 else math.nan


def _fmt(value: float, digits: int = 2) -> str:
    return f"{value:.{digits}f}" if math.isfinite(value) else "n/a"


def budgets(steps: int, eval_freq: int) -> list[int]:
    """The budgets of the table: half the run's (on its evaluation grid) and all of it."""
    half = (steps // 2) // eval_freq * eval_freq
    return [b for b in dict.fromkeys((half, steps)) if b > 0]


def task_table(task: str, out: Path, steps: int, eval_freq: int) -> tuple[list[str], dict[str, float]]:
    """
    The markdown section of one task, and each run name's mean normalised score at the full budget.

    :param task: the task id
    :param out: the benchmark's output folder
    :param steps: the task's budget
    :param eval_freq: the task's evaluation interval
    """
    curves = load_curves(out, task)
    random_path = out / task / "random.csv"
    random = float(np.mean([r["return"] for r in read_rows(random_path)])) if random_path.is_file() else math.nan
    spec = POMDP_TASKS[task]
    lines = [f"## {task}", "", f"Base `{spec.base_id}`, observed dimensions `{list(spec.indices)}`."]
    at = budgets(steps, eval_freq)
    # Each run is normalised by the oracle of its own variant (sac_oracle+TAG for METHOD+TAG) where that ran,
    # else by the plain oracle, else by the first variant's (e.g. a run of every method with one --tag).
    used = {name: oracle_of(name, curves) for name in curves} or {ORACLE: ORACLE}
    oracles = {
        o: {b: float(np.mean(list(returns_at(curves.get(o, {}), b).values()) or [math.nan])) for b in at}
        for o in dict.fromkeys(used.values())
    }
    for index, (o, values) in enumerate(oracles.items()):
        counts = ", ".join(f"{len(returns_at(curves.get(o, {}), b))} at {b}" for b in at)
        normalises = ", ".join(f"`{label(n)}`" for n, m in used.items() if m == o) or "-"
        lines.append(
            (f"R_random = {_fmt(random, 1)}; R_oracle = " if index == 0 else "R_oracle = ")
            + ", ".join(f"{_fmt(values[b], 1)} at {b}" for b in at)
            + f" steps (mean over the `{o}` seeds; seeds: {counts}), for {normalises}."
        )
    finals: dict[str, float] = {}
    if not curves:
        return [*lines, "", "No runs yet.", *_published_lines(task), ""], finals
    header = ["method"]
    for b in at:
        header += [f"score @ {b}", f"seeds @ {b}"]
    header += [f"return @ {at[-1]} (mean +- sd over seeds)", "env steps/s", "steps reached"]
    lines += ["", "| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for name, seeds in curves.items():
        cells = [label(name)]
        for b in at:
            scores = {s: normalised(r, random, oracles[used[name]][b]) for s, r in returns_at(seeds, b).items()}
            mean = float(np.mean(list(scores.values()))) if scores else math.nan
            cells += [_fmt(mean), ", ".join(f"s{s} {_fmt(v)}" for s, v in scores.items()) or "-"]
            if b == at[-1]:
                finals[name] = mean
        final_returns = list(returns_at(seeds, at[-1]).values())
        cells.append(f"{np.mean(final_returns):.1f} +- {np.std(final_returns):.1f}" if final_returns else "n/a")
        cells.append(_fmt(steps_per_second(list(seeds.values())), 0))
        reached = ", ".join(f"s{s} {int(rows[-1]['num_timesteps'])}" for s, rows in sorted(seeds.items()))
        cells.append(reached)
        lines.append("| " + " | ".join(cells) + " |")
    warnings = [settings_warning(task_folder(out, task, name.partition("+")[0]), name) for name in curves]
    lines += ["", *(w for w in warnings if w)] if any(warnings) else []
    lines += _aerr_lines(curves, at[-1])
    lines += _published_lines(task)
    return [*lines, "", f"![{task}]({task}.png)", ""], finals


def oracle_of(name: str, curves: Curves) -> str:
    """The oracle run that normalises run ``name``: ``sac_oracle+TAG`` for ``METHOD+TAG`` where it ran, else
    ``sac_oracle``, else the first oracle variant on disk."""
    tag = name.partition("+")[2]
    if tag and f"{ORACLE}+{tag}" in curves:
        return f"{ORACLE}+{tag}"
    if ORACLE in curves:
        return ORACLE
    return next((n for n in curves if n.partition("+")[0] == ORACLE), ORACLE)


def _aerr_lines(curves: Curves, budget: int) -> list[str]:
    """AERR's logger scalars at ``budget``: mean over seeds, for each run that logged them."""
    lines: list[str] = []
    for name, seeds in curves.items():
        rows = [row for row in (row_at(r, budget) for r in seeds.values()) if row is not None]
        keys = sorted({k for row in rows for k in row if k.startswith("aerr/")})
        if not keys:
            continue
        if not lines:
            lines += ["", f"AERR's scalars over the last chunk before {budget} steps (mean over seeds):", ""]
        values = ", ".join(f"`{k}` {_fmt(float(np.nanmean([row.get(k, math.nan) for row in rows])), 3)}" for k in keys)
        lines.append(f"- {label(name)}: {values}")
    return lines


def _published_lines(task: str) -> list[str]:
    """pomdp-baselines' figures for ``task``, with their normalised score where they give an oracle and random."""
    published = PUBLISHED.get(task)
    if not published:
        return ["", f"pomdp-baselines publishes no figure for {task}."]
    ref = {entry["method"].split(":")[0]: entry["return"] for entry in published}
    lines = [
        "",
        f"pomdp-baselines' published figures ({PUBLISHED_REPO}, commit {PUBLISHED_COMMIT[:10]}):",
        "",
        "| their method | return | steps | their normalised score | source | note |",
        "|---|---|---|---|---|---|",
    ]
    for entry in published:
        score = normalised(entry["return"], ref.get("Random", math.nan), ref.get("Oracle", math.nan))
        lines.append(
            f"| {entry['method']} | {entry['return']} | {entry['steps']} | {_fmt(score)} | "
            f"`{entry['source']}` | {entry['note']} |"
        )
    return lines


LINE_STYLES: tuple[str, ...] = ("-", "--", ":", "-.")


def curve_style(index: int) -> tuple[int, str]:
    """
    Colour (an index into matplotlib's 10-colour ``tab10``) and line style of the ``index``-th method
    of a figure: the colours first, then the same colours dashed, dotted and dash-dotted, so that up
    to 40 methods look different.
    """
    return index % 10, LINE_STYLES[(index // 10) % len(LINE_STYLES)]


def plot_task(task: str, out: Path) -> Path | None:
    """
    Write ``OUT/TASK.png``: evaluation return against env steps, each seed thin, the mean over
    seeds (at the budgets all seeds reached) bold, and the random policy's return dashed.

    :return: the figure's path, ``None`` if the task has no run
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    curves = load_curves(out, task)
    if not curves:
        return None
    many = len(curves) > 6  # the legend then goes beside the axes
    fig, ax = plt.subplots(figsize=(11.5 if many else 8, 5))
    palette = [plt.get_cmap("tab10")(i) for i in range(10)]
    for index, (name, seeds) in enumerate(curves.items()):
        color_index, style = curve_style(index)
        common = sorted(set.intersection(*({int(r["target"]) for r in rows} for rows in seeds.values())))
        picked = [[row_at(rows, b) for rows in seeds.values()] for b in common]
        x = [np.mean([r["num_timesteps"] for r in at if r]) for at in picked]
        y = [np.mean([r["mean_return"] for r in at if r]) for at in picked]
        text = f"{label(name)} ({len(seeds)} seed{'s' if len(seeds) > 1 else ''})"
        color = palette[color_index]
        ax.plot(x, y, lw=2.2, ls=style, marker="o", ms=3, color=color, label=text)
        for rows in seeds.values():
            ax.plot(
                [r["num_timesteps"] for r in rows],
                [r["mean_return"] for r in rows],
                color=color,
                ls=style,
                lw=0.8,
                alpha=0.5,
            )
    random_rows = read_rows(out / task / "random.csv")
    if random_rows:
        ax.axhline(
            float(np.mean([r["return"] for r in random_rows])), color="gray", ls="--", lw=1, label="random policy"
        )
    ax.set(
        xlabel="environment steps",
        ylabel="evaluation return (deterministic)",
        title=f"{task} (bold: mean over seeds; thin: each seed)",
    )
    ax.grid(alpha=0.3)
    if many:
        ax.legend(fontsize=8, loc="center left", bbox_to_anchor=(1.01, 0.5))
    else:
        ax.legend(fontsize=8)
    fig.tight_layout()
    path = out / f"{task}.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def write_summary(
    out: Path, tasks: Sequence[str], steps: dict[str, int], eval_freq: dict[str, int], eval_episodes: int
) -> Path:
    """
    Write ``OUT/summary.md`` and the tasks' figures; print the overview table.

    :param out: the benchmark's output folder
    :param tasks: the tasks to summarise
    :param steps: each task's budget
    :param eval_freq: each task's evaluation interval
    :param eval_episodes: episodes per evaluation (for the text)
    :return: the summary's path
    """
    sections: list[str] = []
    finals: dict[str, dict[str, float]] = {}
    for task in tasks:
        lines, finals[task] = task_table(task, out, steps[task], eval_freq[task])
        sections += lines
        plot_task(task, out)
    names = list(dict.fromkeys(name for scores in finals.values() for name in scores))
    overview = ["| task | " + " | ".join(label(n) for n in names) + " |", "|" + "---|" * (len(names) + 1)]
    for task in tasks:
        overview.append(
            f"| {task} ({steps[task]} steps) | " + " | ".join(_fmt(finals[task].get(n, math.nan)) for n in names) + " |"
        )
    text = [
        "# POMDP benchmark: pomdp-baselines' tasks",
        "",
        "Written by `python -m sb3_aerr.bench pomdp` (see its `--help`). Normalised score: "
        "(R - R_random) / (R_oracle - R_random), with R one seed's mean return over its deterministic "
        f"evaluation episodes ({eval_episodes} unless the runs were made otherwise; env seeds from {EVAL_SEED}, "
        "the same for every method), R_oracle the mean over the `sac_oracle` seeds at the same budget (SB3 SAC on "
        f"the full state), R_random the mean return of random actions ({RANDOM_EPISODES} episodes, `TASK/random.csv`); "
        "n/a where a run has not reached the budget or the oracle is not above random there. "
        "Env steps/s: training throughput, gradient steps included, on this machine (shared: compare within one run).",
        "",
        "Mean normalised score at each task's full budget:",
        "",
        *overview,
        "",
        *sections,
    ]
    path = out / "summary.md"
    out.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(text) + "\n")
    print("\n".join(overview))
    return path


# --------------------------------------------------------------------------------------------
# Command line


def parse_params(items: Sequence[str]) -> dict[str, Any]:
    """
    ``KEY:VALUE`` items as a dict (``VALUE`` a Python literal, or an expression over ``dict``,
    ``list``, ``tuple``, ``nn``, ``th`` and ``np``; ``KEY`` may be ``METHOD.KEY``; a ``*_kwargs`` value must be a dict).

    :raises ValueError: an item is not ``KEY:VALUE``, its value cannot be read, or its method is unknown
    """
    namespace = {"dict": dict, "list": list, "tuple": tuple, "nn": th.nn, "th": th, "np": np}
    params: dict[str, Any] = {}
    for item in items:
        key, colon, text = item.partition(":")
        if not key or not colon:
            raise ValueError(f"--params takes KEY:VALUE items, got {item!r}")
        method, dot, _ = key.partition(".")
        if dot and method not in METHODS:
            raise ValueError(f"--params item {item!r}: unknown method {method!r}; choose from {', '.join(METHODS)}")
        try:
            params[key] = ast.literal_eval(text)
        except (ValueError, SyntaxError):
            try:
                params[key] = eval(text, {"__builtins__": {}}, namespace)  # the user's own command line
            except Exception as error:
                raise ValueError(
                    f"--params: cannot read the value of {item!r} ({type(error).__name__}: {error})"
                ) from error
        if key.rpartition(".")[2].endswith("_kwargs") and not isinstance(params[key], dict):
            # e.g. policy_kwargs:'"dict(...)"' quoted twice reads as a string, which SB3 only refuses mid-run
            raise ValueError(f"--params item {item!r}: {key} must be a dict, got {type(params[key]).__name__}")
    return params


def params_for(method: str, params: dict[str, Any]) -> dict[str, Any]:
    """The parameters of ``method``: the unscoped ones, and ``METHOD.KEY`` ones over them."""
    mine = {k: v for k, v in params.items() if "." not in k}
    mine.update({k.partition(".")[2]: v for k, v in params.items() if k.partition(".")[0] == method})
    return mine


def per_task(items: Sequence[str] | None, tasks: Sequence[str], default: dict[str, int], option: str) -> dict[str, int]:
    """
    ``N`` (every task) and ``TASK=N`` items of ``--steps`` / ``--eval-freq`` over per-task defaults.

    :raises ValueError: an item is not a positive number or names no task of :data:`POMDP_TASKS`
    """
    result = dict(default)
    for item in items or []:
        task, equals, number = item.rpartition("=")
        if equals and task not in POMDP_TASKS:
            raise ValueError(f"{option} {item!r}: unknown task {task!r}")
        if not number.isdigit() or int(number) <= 0:
            raise ValueError(f"{option} takes N or TASK=N with N a positive integer, got {item!r}")
        for name in [task] if equals else tasks:
            result[name] = int(number)
    return {task: result[task] for task in tasks}


def plan(args: argparse.Namespace) -> list[RunSpec]:
    """Every run of the command line, oracles once per base env (with the largest budget of its tasks)."""
    specs: dict[Path, RunSpec] = {}
    for task in args.tasks:
        for method in args.methods:
            for seed in args.seeds:
                spec = RunSpec(
                    task=task,
                    method=method,
                    seed=seed,
                    steps=args.steps[task],
                    eval_freq=args.eval_freq[task],
                    eval_episodes=args.eval_episodes,
                    out=args.out,
                    tag=args.tag,
                    params=params_for(method, args.params),
                    threads=args.threads,
                    device=args.device,
                    tensorboard=args.tensorboard,
                )
                known = specs.get(spec.directory)
                if known is None or known.steps < spec.steps:
                    specs[spec.directory] = spec
    return list(specs.values())


def train(specs: Sequence[RunSpec], jobs: int) -> list[str]:
    """
    Run ``specs`` (``jobs`` processes at a time; ``1``: one after the other in this process).

    :return: the runs that failed, each with its error (their tracebacks are printed)
    """
    failed: list[str] = []
    if jobs == 1:
        for spec in specs:
            try:
                run_one(spec)
            except Exception as error:
                traceback.print_exc()
                failed.append(f"{spec.directory}: {type(error).__name__}: {error}")
        return failed
    with ProcessPoolExecutor(max_workers=jobs, mp_context=multiprocessing.get_context("spawn")) as pool:
        futures = {pool.submit(run_one, spec): spec for spec in specs}
        for future in as_completed(futures):
            try:
                print(f"done: {future.result()}", flush=True)
            except Exception as error:
                print(f"failed: {futures[future].directory}: {error!r}", flush=True)
                failed.append(f"{futures[future].directory}: {type(error).__name__}: {error}")
    return failed


def build_parser() -> argparse.ArgumentParser:
    """The command line's parser."""
    parser = argparse.ArgumentParser(
        prog="python -m sb3_aerr.bench pomdp",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="tasks: " + ", ".join(POMDP_TASKS),
    )
    parser.add_argument(
        "--tasks",
        nargs="+",
        choices=list(POMDP_TASKS),
        default=list(DEFAULT_TASKS),
        metavar="TASK",
        help="partially observed tasks, listed below (default: the 4 Pendulum and LunarLander tasks)",
    )
    parser.add_argument(
        "--methods", nargs="+", choices=list(METHODS), default=list(METHODS), help="methods, see above (default: all)"
    )
    parser.add_argument(
        "--seeds", nargs="+", type=int, default=[0, 1, 2], help="training seeds, below 1000000 (default: 0 1 2)"
    )
    parser.add_argument(
        "--steps", nargs="+", metavar="N|TASK=N", help="budget in env steps (default: per task, see above)"
    )
    parser.add_argument(
        "--eval-freq",
        nargs="+",
        metavar="N|TASK=N",
        help="env steps between evaluations and checkpoints (default: per task, see above)",
    )
    parser.add_argument(
        "--eval-episodes", type=int, default=10, help="deterministic episodes per evaluation (default: 10)"
    )
    parser.add_argument("--out", type=Path, default=Path("runs/pomdp"), help="output folder (default: runs/pomdp)")
    parser.add_argument("--tag", help="name of a variant: its runs are OUT/TASK/METHOD+TAG/")
    parser.add_argument(
        "--params", nargs="+", default=[], metavar="KEY:VALUE", help="a variant's constructor arguments, see above"
    )
    parser.add_argument("--threads", type=int, default=1, help="torch CPU threads per run (default: 1)")
    parser.add_argument(
        "--jobs",
        type=int,
        default=1,
        help="runs trained at once, one process each (default: 1: one after the other, in this process)",
    )
    parser.add_argument("--device", default="auto", help="torch device (default: auto)")
    parser.add_argument("--tensorboard", action="store_true", help="log to OUT/tb")
    parser.add_argument("--plot", action="store_true", help="only write OUT/summary.md and the figures")
    return parser


def main(argv: Sequence[str] | None = None) -> None:
    """Command line: see the module docstring."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        args.params = parse_params(args.params)
        defaults = {task: FAMILY_DEFAULTS[family(task)] for task in POMDP_TASKS}
        args.steps = per_task(args.steps, args.tasks, {t: d[0] for t, d in defaults.items()}, "--steps")
        args.eval_freq = per_task(args.eval_freq, args.tasks, {t: d[1] for t, d in defaults.items()}, "--eval-freq")
    except ValueError as error:
        parser.error(str(error))
    if args.params and not args.tag:
        parser.error("--params makes a variant: name it with --tag")
    if args.tag is not None and not re.fullmatch(r"[A-Za-z0-9_.-]+", args.tag):
        parser.error(f"--tag must be letters, digits, '_', '.' or '-', got {args.tag!r}")
    if any(not 0 <= seed < EVAL_SEED for seed in args.seeds):
        parser.error(f"--seeds must be in [0, {EVAL_SEED}): the evaluation's env seeds start there")
    for option, value in (("--eval-episodes", args.eval_episodes), ("--threads", args.threads), ("--jobs", args.jobs)):
        if value < 1:
            parser.error(f"{option} must be at least 1, got {value}")

    register_pomdp_envs()
    th.set_num_threads(args.threads)
    if not args.plot:
        try:
            if "recurrent_ppo" in args.methods:
                _recurrent_ppo()  # a missing sb3-contrib is said before any training
            for task in args.tasks:  # also says which optional dependency a task misses
                random = random_returns(task, args.out)
                print(f"{task}: random policy {np.mean(random):.1f} +- {np.std(random):.1f} ({len(random)} episodes)")
        except ImportError as error:
            raise SystemExit(str(error)) from error
        specs = plan(args)
        try:
            for spec in specs:
                check_params(spec.directory, spec.params)
        except ValueError as error:
            raise SystemExit(str(error)) from error
        failed = train(specs, args.jobs)
    path = write_summary(args.out, args.tasks, args.steps, args.eval_freq, args.eval_episodes)
    print(f"summary: {path}")
    if not args.plot and failed:
        raise SystemExit("failed runs:\n" + "\n".join(failed))


if __name__ == "__main__":
    # Through the importable module, so that --jobs' worker processes can unpickle its objects.
    from sb3_aerr.bench.pomdp import main as _main

    _main()
