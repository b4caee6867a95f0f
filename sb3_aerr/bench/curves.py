"""
Learning curves of the AERR paper's figure 6: time to dock against environment steps, AERR-SAC
against the two SAC baselines, for several seeds.

::

    python -m sb3_aerr.bench.curves --methods aerr_sac sac_shared sac_framestack --seeds 0 1 \\
        --steps 50000 --out runs/curves            # train (resumes from its checkpoints)
    python -m sb3_aerr.bench.curves --out runs/curves --plot   # figure and summary only

Methods, each built by rl_zoo3's ExperimentManager from its zoo config (``--scale cpu`` picks
the ``*_cpu.yml`` files, ``--scale paper`` the others), so the curves use exactly the
configurations ``python -m sb3_aerr.train`` uses:

- ``aerr_sac``: ``sb3_aerr.SAC`` with ``AERRPolicy`` (``zoo_configs/aerr_sac[_cpu].yml``);
- ``sac_shared``: SAC with one CNN shared by actor and critic, trained by the critic
  (``zoo_configs/sac_shared[_cpu].yml``);
- ``sac_framestack``: stock SB3 ``SAC("CnnPolicy")`` on 4 stacked frames (``zoo_configs/sac[_cpu].yml``);
- ``sac_drq``: DrQ-style pixel SAC, the shared CNN on 3 stacked frames, each sampled image randomly
  shifted (:class:`~sb3_aerr.common.augment.RandomShiftReplayBuffer`; ``zoo_configs/sac_drq[_cpu].yml``).

All runs advance in turns, ``--eval-freq`` steps at a time, so that at any moment they have
similar step counts. After each turn a run is evaluated (``--eval-episodes`` deterministic
episodes), one row is appended to ``OUT/METHOD/seedS/evals.csv`` and then it is checkpointed
(``model.zip`` and ``replay_buffer.pkl`` in ``OUT/METHOD/seedS/``). With one env, training stops on the first
step of a new episode, so that a checkpoint never holds half an episode (with ``n_envs`` > 1 in
``--params``, at the step count: the cut episodes are closed). Each turn starts new episodes, as a
run started again does: it continues from its checkpoint (rows past it are dropped, so a run killed
between its row and its checkpoint trains that turn again). Tensorboard
logs go to ``OUT/tb``.

A variant of a method is named by ``--tag`` and configured by ``--params`` (rl_zoo3's
``-params`` syntax; ``policy_kwargs`` are merged over the config's instead of replacing them)::

    python -m sb3_aerr.bench.curves --methods aerr_sac --seeds 0 --steps 100000 --tag critic \\
        --params policy_kwargs:"dict(critic_trains_encoder=True)"   # runs in OUT/aerr_sac+critic/

Its runs live beside the method's own (``OUT/METHOD+TAG/seedS/``), in the same figure and
summaries; its final evaluation goes to ``OUT/final_eval+TAG.csv``. A run remembers its
``--params`` (``params.txt``) and refuses to resume, or to be evaluated, with others.

Each run also keeps the checkpoint of its best evaluation so far, ``best_model.zip`` (as SB3's
``EvalCallback``; ``best_model.txt`` names its steps). ``--final-eval N`` instead loads each run's
last checkpoint (``--checkpoint best``: that one) and plays ``N`` deterministic
episodes on the same rooms for every method (``OUT/final_eval.csv``, one row per episode), split
by where the dock was at the start: roughly ahead or not (the env's ``info["dock_in_view"]``: the
docked position's bearing within half the camera's field of view, ignoring occlusion and the
dock's width). Episodes that start with the dock out of view are where memory should matter.

Measures per evaluation: ``success_rate``; ``time_to_dock`` (s, mean over docked episodes);
``time_to_dock_capped`` (s, mean over all episodes, an episode that does not dock counting its
full duration, i.e. the 50 s time limit): the figure plots the latter, so that a method which
rarely docks cannot look fast.
"""

import argparse
import csv
import math
import os
import re
import shutil
import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import rl_zoo3.utils
import torch as th
from rl_zoo3.utils import StoreDict
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import VecEnv

from sb3_aerr import zoo
from sb3_aerr.bench.runs import check_checkpoint_pair, check_params, require_buffer_file, save_checkpoint, write_csv
from sb3_aerr.common.buffers import AERRReplayBuffer
from sb3_aerr.common.callbacks import DockingStatsCallback
from sb3_aerr.common.evaluation import evaluate_episodes

ROOT = Path(__file__).resolve().parents[2]
# method -> (rl_zoo3 algorithm, config file stem)
METHODS = {
    "aerr_sac": ("aerr_sac", "aerr_sac"),
    "sac_shared": ("sac_shared", "sac_shared"),
    "sac_framestack": ("sac", "sac"),
    "sac_drq": ("sac_shared", "sac_drq"),
}
LABELS = {
    "aerr_sac": "AERR-SAC",
    "sac_shared": "SAC, shared CNN (critic-trained)",
    "sac_framestack": "SAC CnnPolicy, 4 frames",
    "sac_drq": "SAC, DrQ-style (random shift, 3 frames)",
}
FIELDS = [
    "method",
    "seed",
    "steps",
    "wall_s",
    "episodes",
    "success_rate",
    "time_to_dock",
    "time_to_dock_capped",
    "mean_reward",
    "rollout_success_rate",
]


class StopAtNewEpisode(BaseCallback):
    """
    Stop ``learn`` once ``target`` steps are reached: with one env on the first step of a new
    episode, with several envs at once (their episodes end at different steps, so some are cut).

    Returning False drops the step's transition (SB3 stores it after the callback), and the envs
    are then one step ahead of the algorithm's last observation: :func:`advance` restarts them
    before the next ``learn`` (the AERR buffer closes cut episodes then, their last stored step
    never sampled).
    """

    def __init__(self, target: int) -> None:
        super().__init__()
        self.target = target
        self._episode_ended = False

    def _on_step(self) -> bool:
        dones = self.locals["dones"]
        if self.num_timesteps > self.target and (self._episode_ended or len(dones) > 1):
            return False
        self._episode_ended = bool(np.all(dones))
        return True


@dataclass
class Run:
    """One method and seed: its model, evaluation env and files."""

    method: str
    seed: int
    directory: Path
    model: BaseAlgorithm
    eval_env: VecEnv
    wall_s: float = 0.0
    rows: list[dict[str, Any]] = field(default_factory=list)

    @property
    def steps(self) -> int:
        return int(self.model.num_timesteps)


INTEGER_FIELDS = ("seed", "steps", "episodes")


def _parse(key: str, value: str) -> Any:
    if key == "method":
        return value
    if value in ("", "nan"):
        return math.nan
    return int(float(value)) if key in INTEGER_FIELDS else float(value)


def _read_rows(path: Path) -> list[dict[str, Any]]:
    if not path.is_file():
        return []
    with path.open() as f:
        return [{k: _parse(k, v) for k, v in row.items()} for row in csv.DictReader(f)]


def _write_rows(path: Path, rows: list[dict[str, Any]], fields: Sequence[str] = tuple(FIELDS)) -> None:
    """Write ``rows`` as CSV, keeping the old file if interrupted (:func:`~sb3_aerr.bench.runs.write_csv`)."""
    write_csv(path, rows, fields)


def run_name(method: str, tag: str | None = None) -> str:
    """The name of a method's runs (folder, CSV ``method`` column): ``METHOD`` or ``METHOD+TAG``."""
    return f"{method}+{tag}" if tag else method


CHECKPOINTS = {"last": "model.zip", "best": "best_model.zip"}


def checkpoint_path(out: Path, name: str, seed: int, which: str = "last") -> Path:
    """
    A run's checkpoint: ``OUT/NAME/seedS/model.zip`` (``NAME``: see :func:`run_name`), or with
    ``which="best"`` ``best_model.zip``, the checkpoint of its best evaluation so far (the first of equals).
    """
    return out / name / f"seed{seed}" / CHECKPOINTS[which]


def label(name: str) -> str:
    """The figure's label of a run name."""
    method, _, tag = name.partition("+")
    return LABELS.get(method, method) + (f" [{tag}]" if tag else "")


def _manager(
    name: str,
    seed: int,
    log_folder: str,
    scale: str,
    env_id: str,
    device: str,
    params: dict[str, Any] | None = None,
    **kwargs: Any,
) -> zoo.ZooExperimentManager:
    """rl_zoo3's ExperimentManager for a run name, with its method's zoo config at ``scale`` and ``params``."""
    algo, stem = METHODS[name.partition("+")[0]]
    custom = dict(params or {})
    overrides = custom.pop("policy_kwargs", None)
    zoo.register()
    return zoo.ZooExperimentManager(
        argparse.Namespace(env_kwargs=None, method=name, seed=seed),
        algo,
        env_id,
        log_folder,
        eval_freq=-1,
        hyperparams=custom or None,
        config=str(ROOT / "zoo_configs" / f"{stem}{'_cpu' if scale == 'cpu' else ''}.yml"),
        seed=seed,
        verbose=0,
        device=device,
        policy_kwargs_overrides=overrides,
        **kwargs,
    )


def make_run(
    name: str, seed: int, out: Path, scale: str, env_id: str, device: str, params: dict[str, Any] | None = None
) -> Run:
    """
    Build (or reload from its checkpoint) one run through rl_zoo3's ExperimentManager.

    :param name: a key of :data:`METHODS`, or a variant's :func:`run_name`
    :param seed: random seed
    :param out: output folder of the benchmark
    :param scale: ``cpu`` or ``paper`` (which zoo config files)
    :param env_id: environment id
    :param device: torch device
    :param params: hyperparameters over the config's (``policy_kwargs`` merged)
    :return: the run
    """
    n_envs = (params or {}).get("n_envs", 1)
    if isinstance(n_envs, bool) or not isinstance(n_envs, int) or n_envs < 1:
        raise ValueError(f"{name}: n_envs must be an integer of at least 1, got {n_envs!r}")
    checkpoint = checkpoint_path(out, name, seed)
    directory = checkpoint.parent
    check_params(directory, params or {})
    if checkpoint.is_file():  # rl_zoo3 would start an empty buffer where the file is missing
        require_buffer_file(directory)
    manager = _manager(
        name,
        seed,
        str(directory / "zoo"),
        scale,
        env_id,
        device,
        params,
        tensorboard_log=str(out / "tb" / f"{name}_seed{seed}"),
        trained_agent=str(checkpoint) if checkpoint.is_file() else "",
    )
    result = manager.setup_experiment()
    assert result is not None
    model, _ = result
    if checkpoint.is_file():  # rl_zoo3 loaded the model and, beside it, its replay buffer
        check_checkpoint_pair(model, directory)
    if model.n_envs > 1 and getattr(model, "n_steps", 1) > 1 and not isinstance(model.replay_buffer, AERRReplayBuffer):
        # Turns cut the envs' episodes (StopAtNewEpisode); SB3's n-step windows stop at episode ends only.
        raise ValueError(
            f"{name}: n_envs={model.n_envs} with n_steps={model.n_steps} needs the AERR replay buffer, "
            f"whose n-step windows stop where a turn cut an episode; got {type(model.replay_buffer).__name__}"
        )
    eval_env = manager.create_envs(1, eval_env=True)
    eval_env.seed(10_000 + seed)
    rows = [row for row in _read_rows(directory / "evals.csv") if row["steps"] <= model.num_timesteps]
    run = Run(name, seed, directory, model, eval_env, wall_s=rows[-1]["wall_s"] if rows else 0.0, rows=rows)
    config_name = Path(manager.config).name
    print(f"{name} seed {seed}: {'resumed at' if checkpoint.is_file() else 'new,'} {run.steps} steps ({config_name})")
    return run


EPISODE_FIELDS = [
    "method",
    "seed",
    "steps",
    "episode",
    "docked",
    "time_to_dock_capped",
    "start_in_view",
    "in_view_fraction",
    "reward",
    "collisions",
]


def evaluate(model: BaseAlgorithm, env: VecEnv, n_episodes: int) -> dict[str, float]:
    """
    Deterministic evaluation episodes (with recurrent state, as SB3's ``evaluate_policy``), summed up.

    :param model: the agent
    :param env: a one-environment VecEnv
    :param n_episodes: number of episodes
    :return: success rate, time to dock (docked episodes), capped time to dock (all episodes), mean return
    """
    records = evaluate_episodes(model, env, n_episodes)
    docked = [r["time_to_dock_capped"] for r in records if r["docked"]]
    return {
        "episodes": len(records),
        "success_rate": float(np.mean([r["docked"] for r in records])),
        "time_to_dock": float(np.mean(docked)) if docked else math.nan,
        "time_to_dock_capped": float(np.mean([r["time_to_dock_capped"] for r in records])),
        "mean_reward": float(np.mean([r["reward"] for r in records])),
    }


def load_for_evaluation(
    name: str,
    seed: int,
    out: Path,
    scale: str,
    env_id: str,
    device: str,
    params: dict[str, Any] | None = None,
    which: str = "last",
) -> tuple[BaseAlgorithm, VecEnv]:
    """
    A run's checkpoint (``which``: see :func:`checkpoint_path`) and an evaluation env built as in
    training, without its replay buffer (1 GB for the frame-stack baseline at 100k steps) and without
    a new zoo log folder.

    :return: the model and a one-environment evaluation VecEnv
    """
    check_params(checkpoint_path(out, name, seed).parent, params or {}, record=False)
    with tempfile.TemporaryDirectory() as log_folder:
        manager = _manager(name, seed, log_folder, scale, env_id, device, params)
        # rl_zoo3's own set-up steps up to the env (frame stack, wrappers, env kwargs), no model
        unprocessed, _ = manager.read_hyperparameters()
        _, manager.env_wrapper, _, manager.vec_env_wrapper = manager._preprocess_hyperparams(unprocessed)
        eval_env = manager.create_envs(1, eval_env=True)
    model = rl_zoo3.utils.ALGOS[manager.algo].load(checkpoint_path(out, name, seed, which), env=eval_env, device=device)
    return model, eval_env


def final_evaluation(args: argparse.Namespace) -> Path:
    """
    Play ``args.final_eval`` episodes with each run's last checkpoint (``--checkpoint best``: its
    best one); write ``OUT/final_eval.csv`` (``OUT/final_eval+TAG.csv`` for a variant, so that it does
    not replace the methods' own; ``..._best.csv`` for the best checkpoints). Rows of runs not played
    in this call stay in the file.
    """
    names = [run_name(method, args.tag) for method in args.methods]
    missing = [
        f"{name} seed {seed}"
        for name in names
        for seed in args.seeds
        if not checkpoint_path(args.out, name, seed, args.checkpoint).is_file()
    ]
    if missing:
        raise FileNotFoundError(f"no {args.checkpoint} checkpoint for {', '.join(missing)} under {args.out}")
    suffix = "_best" if args.checkpoint == "best" else ""
    path = args.out / f"{run_name('final_eval', args.tag)}{suffix}.csv"
    # Rows of other runs already in the file are kept; this call's runs replace their own.
    evaluated = {(name, str(seed)) for name in names for seed in args.seeds}
    rows: list[dict[str, Any]] = []
    if path.is_file():
        with path.open() as f:
            rows = [r for r in csv.DictReader(f) if (r["method"], r["seed"]) not in evaluated]
    for name in names:
        for seed in args.seeds:
            model, eval_env = load_for_evaluation(
                name, seed, args.out, args.scale, args.env, args.device, args.params, args.checkpoint
            )
            eval_env.seed(args.final_eval_seed)  # the same rooms for every method and seed
            for record in evaluate_episodes(model, eval_env, args.final_eval):
                rows.append({"method": name, "seed": seed, "steps": model.num_timesteps, **record})
            eval_env.close()
            _write_rows(path, rows, EPISODE_FIELDS)  # after each run: an interruption keeps what was played
            print(f"{name} seed {seed}: {args.final_eval} episodes played", flush=True)
    return path


def _docked_and_time(episodes: list[dict[str, str]]) -> tuple[float, float]:
    """Success rate and mean capped time to dock of ``final_eval.csv`` rows."""
    return (
        float(np.mean([r["docked"] == "True" for r in episodes])),
        float(np.mean([float(r["time_to_dock_capped"]) for r in episodes])),
    )


def _view_column(episodes: list[dict[str, str]]) -> str:
    """``n=..  success  time`` for one start-view group of a method."""
    if not episodes:
        return "   n/a"
    docked, ttd = _docked_and_time(episodes)
    return f"n={len(episodes):3d} {docked:5.2f} {ttd:5.1f}s"


def final_summary(path: Path) -> str:
    """Success and capped time to dock per method (mean over seeds' episodes), split by the start view."""
    with path.open() as f:
        rows = list(csv.DictReader(f))
    lines = [
        f"{'method':15s} {'episodes':>8s} {'success':>7s} {'ttd_s':>6s} | {'dock out of view at start':>27s} | "
        f"{'in view at start':>18s}"
    ]
    for method in dict.fromkeys(r["method"] for r in rows):
        mine = [r for r in rows if r["method"] == method]
        out_view = _view_column([r for r in mine if r["start_in_view"] == "False"])
        in_view = _view_column([r for r in mine if r["start_in_view"] == "True"])
        docked, ttd = _docked_and_time(mine)
        lines.append(f"{method:15s} {len(mine):8d} {docked:7.2f} {ttd:6.1f} | {out_view:>27s} | {in_view:>18s}")
    return "\n".join(lines)


def advance(run: Run, target: int, eval_episodes: int) -> None:
    """Train ``run`` to ``target`` steps (to the next episode start), evaluate, checkpoint."""
    start = time.time()
    if run.steps < target:
        stats = DockingStatsCallback()
        run.model.learn(
            target - run.steps + 2_000,  # the stop callback ends it at the next episode start
            callback=[stats, StopAtNewEpisode(target)],
            reset_num_timesteps=False,
            tb_log_name=run.method,
            log_interval=10,
        )
        # The stop dropped a step the envs took: start fresh episodes next time, as a resumed run does.
        run.model._last_obs = None
    result = evaluate(run.model, run.eval_env, eval_episodes)
    run.wall_s += time.time() - start
    success_buffer: Sequence[bool] = run.model.ep_success_buffer or []
    row = {
        "method": run.method,
        "seed": run.seed,
        "steps": run.steps,
        "wall_s": round(run.wall_s, 1),
        "rollout_success_rate": float(np.mean(success_buffer)) if len(success_buffer) else math.nan,
        **result,
    }
    run.rows.append(row)
    # The row first: a run killed before its checkpoint drops the row on resume (it is past the checkpoint)
    # and trains the turn again, instead of keeping the checkpoint without its row.
    _write_rows(run.directory / "evals.csv", run.rows)
    save_checkpoint(run.model, run.directory)
    if all(row["success_rate"] > earlier["success_rate"] for earlier in run.rows[:-1]):
        # As SB3's EvalCallback keeps best_model.zip; its evaluation is the row with these steps.
        shutil.copyfile(run.directory / "model.zip", run.directory / "best_model.tmp.zip")
        os.replace(run.directory / "best_model.tmp.zip", run.directory / "best_model.zip")
        (run.directory / "best_model.txt").write_text(f"steps={run.steps} success_rate={row['success_rate']}\n")
    print(
        f"{run.method:15s} seed {run.seed} steps {run.steps:7d} wall {run.wall_s:7.0f}s  success "
        f"{row['success_rate']:.2f}  time to dock {row['time_to_dock']:.1f}s "
        f"(capped {row['time_to_dock_capped']:.1f}s)",
        flush=True,
    )


def train(args: argparse.Namespace) -> None:
    runs = [
        make_run(run_name(m, args.tag), s, args.out, args.scale, args.env, args.device, args.params)
        for m in args.methods
        for s in args.seeds
    ]
    target = args.eval_freq * (min(run.steps for run in runs) // args.eval_freq + 1)
    while target <= args.steps:
        for run in runs:
            if run.steps < target:
                advance(run, target, args.eval_episodes)
        target += args.eval_freq
    for run in runs:
        run.eval_env.close()
        assert run.model.env is not None
        run.model.env.close()


# --------------------------------------------------------------------------------------------
# Figure and summary


def load_curves(out: Path) -> dict[str, dict[int, list[dict[str, Any]]]]:
    """``{method: {seed: rows}}`` from every ``OUT/METHOD/seedS/evals.csv``."""
    curves: dict[str, dict[int, list[dict[str, Any]]]] = {}
    for path in sorted(out.glob("*/seed*/evals.csv")):
        rows = _read_rows(path)
        if rows:
            curves.setdefault(str(rows[0]["method"]), {})[int(rows[0]["seed"])] = rows
    return curves


def _on_grid(seeds: dict[int, list[dict[str, Any]]], key: str) -> tuple[np.ndarray, np.ndarray]:
    """Rows of all seeds on a common step grid (eval points differ by < one episode)."""
    n = min(len(rows) for rows in seeds.values())
    steps = np.array([np.mean([rows[i]["steps"] for rows in seeds.values()]) for i in range(n)])
    values = np.array([[rows[i][key] for i in range(n)] for rows in seeds.values()], dtype=float)
    return steps, values


def steps_to(rows: Sequence[dict[str, Any]], success: float = 0.8) -> float:
    """First evaluated step count with a success rate of at least ``success`` (nan if none)."""
    return next((float(r["steps"]) for r in rows if r["success_rate"] >= success), math.nan)


def summary(curves: dict[str, dict[int, list[dict[str, Any]]]]) -> str:
    """A text table: steps to 80% success and the final figures, per method and seed."""
    lines = [
        f"{'method':15s} {'seed':>4s} {'steps':>7s} {'wall_s':>7s} {'to 80%':>7s} {'success':>7s} "
        f"{'ttd_s':>6s} {'capped':>6s} {'rollout':>7s}"
    ]
    for method, seeds in curves.items():
        for seed, rows in sorted(seeds.items()):
            last = rows[-1]
            lines.append(
                f"{method:15s} {seed:4d} {int(last['steps']):7d} {last['wall_s']:7.0f} {steps_to(rows):7.0f} "
                f"{last['success_rate']:7.2f} {last['time_to_dock']:6.1f} {last['time_to_dock_capped']:6.1f} "
                f"{last['rollout_success_rate']:7.2f}"
            )
        steps, success = _on_grid(seeds, "success_rate")
        mean = success.mean(axis=0)
        reached = np.flatnonzero(mean >= 0.8)
        lines.append(
            f"{method:15s} mean steps to 80% (mean curve): {steps[reached[0]] if reached.size else math.nan:.0f}"
        )
    return "\n".join(lines)


def plot(out: Path) -> Path:
    """
    Write ``OUT/figure6.png``: time to dock, success rate and return against steps. Each seed is
    a thin line; the bold line is the mean over seeds, up to where the shortest seed ends.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    curves = load_curves(out)
    fig, (ax_time, ax_success, ax_return) = plt.subplots(1, 3, figsize=(16, 4.8))
    for method, seeds in curves.items():
        text = f"{label(method)} ({len(seeds)} seed{'s' if len(seeds) > 1 else ''})"
        for ax, key in ((ax_time, "time_to_dock_capped"), (ax_success, "success_rate"), (ax_return, "mean_reward")):
            steps, values = _on_grid(seeds, key)
            (line,) = ax.plot(steps, values.mean(axis=0), marker="o", ms=3, lw=2, label=text)
            for rows in seeds.values():
                ax.plot([r["steps"] for r in rows], [r[key] for r in rows], color=line.get_color(), lw=0.8, alpha=0.5)
    ax_time.set(
        xlabel="environment steps", ylabel="time to dock (s; failures count 50 s)", title="Time to dock", ylim=(0, 52)
    )
    ax_success.set(xlabel="environment steps", ylabel="docking success rate", title="Success", ylim=(-0.05, 1.05))
    ax_return.set(xlabel="environment steps", ylabel="episode return (shaped)", title="Evaluation return")
    for ax in (ax_time, ax_success, ax_return):
        ax.grid(alpha=0.3)
    handles, labels = ax_success.get_legend_handles_labels()
    legend_rows = -(-len(labels) // 4)  # four entries a row
    if handles:  # below the axes, where it hides no curve
        fig.legend(handles, labels, loc="lower center", ncol=min(4, len(labels)), fontsize=8, frameon=False)
    fig.suptitle("RoombaDock-v0: AERR-SAC and SAC baselines (bold: mean over seeds; thin: each seed)")
    fig.tight_layout(rect=(0, 0.05 * legend_rows, 1, 1))
    path = out / "figure6.png"
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


class _StoreParams(StoreDict):
    """rl_zoo3's ``StoreDict`` (``KEY:PYTHON_VALUE`` items), with an argparse error naming a bad item."""

    def __call__(
        self, parser: argparse.ArgumentParser, namespace: argparse.Namespace, values: Any, option_string: Any = None
    ) -> None:
        params: dict[str, Any] = {}
        for item in values:
            key, colon, _ = item.partition(":")
            if not key or not colon:
                parser.error(f"{option_string} takes KEY:VALUE items, got {item!r}")
            try:
                super().__call__(parser, namespace, [item], option_string)
            except Exception as error:  # eval of the value: any error is the item's
                parser.error(f"{option_string}: cannot read the value of {item!r} ({type(error).__name__}: {error})")
            params.update(getattr(namespace, self.dest))
        setattr(namespace, self.dest, params)


def add_variant_arguments(parser: argparse.ArgumentParser) -> None:
    """``--tag`` and ``--params``: which variant of the methods (see the module docstring)."""
    parser.add_argument("--tag", help="name of a variant: its runs are OUT/METHOD+TAG/")
    parser.add_argument(
        "--params",
        nargs="+",
        action=_StoreParams,
        default={},
        help="a variant's hyperparameters over the config's, as rl_zoo3's -params; policy_kwargs are merged",
    )


def check_variant_arguments(parser: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """Refuse ``--params`` without ``--tag`` (it would mix two configurations in one run) and odd tags."""
    if args.params and not args.tag:
        parser.error("--params makes a variant: name it with --tag")
    if args.tag is not None and not re.fullmatch(r"[A-Za-z0-9_.-]+", args.tag):
        parser.error(f"--tag must be letters, digits, '_', '.' or '-', got {args.tag!r}")


def main(argv: Sequence[str] | None = None) -> None:
    """Command line: see the module docstring."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--methods", nargs="+", default=list(METHODS), choices=list(METHODS))
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1])
    parser.add_argument("--steps", type=int, default=50_000, help="environment steps per run")
    parser.add_argument("--out", type=Path, default=Path("runs/curves"))
    parser.add_argument("--scale", choices=["cpu", "paper"], default="cpu", help="zoo config files to use")
    parser.add_argument("--env", default="RoombaDock-v0")
    parser.add_argument("--eval-freq", type=int, default=5_000, help="steps between evaluations and checkpoints")
    parser.add_argument("--eval-episodes", type=int, default=10)
    parser.add_argument("--device", default="auto")
    parser.add_argument(
        "--threads", type=int, default=1, help="torch CPU threads (1: one process per core, e.g. one per seed)"
    )
    parser.add_argument("--plot", action="store_true", help="only write the figure and print the summary")
    parser.add_argument(
        "--final-eval", type=int, default=0, metavar="N", help="only play N episodes with each last checkpoint"
    )
    parser.add_argument("--final-eval-seed", type=int, default=123, help="seed of the final evaluation's rooms")
    parser.add_argument(
        "--checkpoint",
        choices=tuple(CHECKPOINTS),
        default="last",
        help="which checkpoint --final-eval plays: the last, or the one of each run's best evaluation",
    )
    add_variant_arguments(parser)
    args = parser.parse_args(argv)
    check_variant_arguments(parser, args)
    if args.final_eval < 0:
        parser.error(f"--final-eval must be a number of episodes (0: off), got {args.final_eval}")
    if args.final_eval and args.plot:
        parser.error("--final-eval and --plot are separate runs: give one of them")
    if args.threads < 1:
        parser.error(f"--threads must be at least 1, got {args.threads}")

    import envs  # noqa: F401  (registers RoombaDock-v0)

    th.set_num_threads(args.threads)

    if args.final_eval:
        path = final_evaluation(args)
        print(final_summary(path))
        print(f"episodes: {path}")
        return
    if not args.plot:
        train(args)
    curves = load_curves(args.out)
    if curves:
        print(summary(curves))
        print(f"figure: {plot(args.out)}")


if __name__ == "__main__":
    main()
