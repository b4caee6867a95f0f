"""Bookkeeping shared by the resumable benchmarks (``bench.curves``, ``bench.pomdp``): parameters, checkpoints, CSVs."""

import ast
import contextlib
import csv
import os
import uuid
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.vec_env import VecEnv


def canonical(value: Any) -> Any:
    """``value`` with every dict's keys sorted, at any depth (so that key order does not matter)."""
    if isinstance(value, dict):
        return {key: canonical(value[key]) for key in sorted(value)}
    return value


def check_params(directory: Path, params: dict[str, Any], record: bool = True) -> None:
    """
    Make sure a run folder belongs to ``params``: record them in a new run (``params.txt``), compare
    them in an existing one (a run from before ``--params`` has none).

    :param directory: the run's folder
    :param params: the run's parameters over its method's defaults
    :param record: write ``params.txt`` for a new run; ``False`` (evaluation) never writes
    :raises ValueError: the run was started with other ``--params``
    """
    given = repr(canonical(params))
    path = directory / "params.txt"
    if path.is_file():
        saved = path.read_text().strip()
        # Re-sorted (files from before nested keys were sorted); values that are not literals
        # (classes, functions) compare as written.
        with contextlib.suppress(ValueError, SyntaxError):
            saved = repr(canonical(ast.literal_eval(saved)))
    elif (directory / "model.zip").is_file() or not record:
        saved = repr({})
    else:
        directory.mkdir(parents=True, exist_ok=True)
        path.write_text(given + "\n")
        return
    if saved != given:
        raise ValueError(f"{directory} was started with --params {saved}, not {given}: give the same, or a new --tag")


def save_checkpoint(model: BaseAlgorithm, directory: Path) -> None:
    """
    Checkpoint ``model.zip`` (and, off-policy, ``replay_buffer.pkl``) in ``directory``: both are written
    whole to temporary files first and then moved in place one after the other, so that a run killed
    mid-save keeps its last pair (:func:`load_checkpoint` refuses the rare pair a kill splits between the moves).
    """
    moves = [("model.tmp.zip", "model.zip")]
    # One token in both files (a model attribute is saved in model.zip's data, the buffer's in its pickle),
    # so that a resume can tell a pair split by a kill between the moves (check_checkpoint_pair).
    model.checkpoint_id = uuid.uuid4().hex  # type: ignore[attr-defined]
    if isinstance(model, OffPolicyAlgorithm) and model.replay_buffer is not None:
        model.replay_buffer.checkpoint_id = model.checkpoint_id  # type: ignore[attr-defined]
    model.save(directory / moves[0][0])
    if isinstance(model, OffPolicyAlgorithm):
        moves.append(("replay_buffer.tmp.pkl", "replay_buffer.pkl"))
        model.save_replay_buffer(directory / moves[1][0])
    for temporary, final in moves:
        os.replace(directory / temporary, directory / final)


def require_buffer_file(directory: Path) -> Path:
    """
    The ``replay_buffer.pkl`` beside an off-policy run's ``model.zip`` in ``directory``.

    :raises ValueError: it is missing (a run killed while it saved its first checkpoint)
    """
    path = directory / "replay_buffer.pkl"
    if not path.is_file():
        raise ValueError(
            f"{directory} has model.zip but no replay_buffer.pkl (a run killed while it saved): resuming would train "
            "on an empty buffer; remove the folder to start the run again"
        )
    return path


def check_checkpoint_pair(model: BaseAlgorithm, directory: Path) -> None:
    """
    Make sure an off-policy model resumed from ``directory`` holds the replay buffer saved with it: both
    carry the token :func:`save_checkpoint` wrote (a model saved before the tokens has none and passes; a model
    with one needs its own buffer's).

    :raises ValueError: the two are from different checkpoints (a run killed while it saved)
    """
    if not isinstance(model, OffPolicyAlgorithm) or model.replay_buffer is None:
        return
    saved, loaded = getattr(model, "checkpoint_id", None), getattr(model.replay_buffer, "checkpoint_id", None)
    if saved is not None and loaded != saved:  # another checkpoint's buffer, or one from before the tokens
        raise ValueError(
            f"{directory}: model.zip and replay_buffer.pkl are from different checkpoints (a run killed while it "
            "saved); remove the folder to start the run again"
        )


def load_checkpoint(cls: type[BaseAlgorithm], directory: Path, env: VecEnv, device: str) -> BaseAlgorithm:
    """
    The model of :func:`save_checkpoint` in ``directory`` and, off-policy, its replay buffer, which must
    hold one row per env step the model has taken (a run trained with ``learn`` stores every step).

    :param cls: the algorithm
    :param directory: the run's folder, with ``model.zip``
    :param env: the env to train on
    :param device: torch device
    :raises ValueError: the buffer is missing or from another checkpoint than the model
    """
    model = cls.load(directory / "model.zip", env=env, device=device)
    if isinstance(model, OffPolicyAlgorithm):
        path = require_buffer_file(directory)
        model.load_replay_buffer(path)
        check_checkpoint_pair(model, directory)
        buffer = model.replay_buffer
        assert buffer is not None
        rows = model.num_timesteps // model.n_envs
        if buffer.pos != rows % buffer.buffer_size or buffer.full != (rows >= buffer.buffer_size):
            stored = buffer.buffer_size if buffer.full else buffer.pos
            raise ValueError(
                f"{directory}: replay_buffer.pkl holds {stored} rows (position {buffer.pos}), model.zip has taken "
                f"{model.num_timesteps} steps: they are from different checkpoints (a run killed while it saved); "
                "remove the folder to start the run again"
            )
    return model


def write_csv(path: Path, rows: Iterable[dict[str, Any]], fields: Sequence[str]) -> None:
    """
    Write ``rows`` as CSV with the columns ``fields`` (missing values empty) through a temporary file
    of this process, then moved in place: an interrupted write keeps the old file, and runs that share a
    folder (seeds of one method) never write the same temporary file.
    """
    tmp = path.with_name(f"{path.stem}.{os.getpid()}.tmp")
    try:
        with tmp.open("w", newline="") as f:
            writer = csv.DictWriter(f, list(fields), restval="")
            writer.writeheader()
            writer.writerows(rows)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
