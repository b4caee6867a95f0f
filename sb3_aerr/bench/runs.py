"""Bookkeeping shared by the resumable benchmarks (``bench.curves``, ``bench.pomdp``): parameters, checkpoints, CSVs."""

import ast
import contextlib
import csv
import os
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm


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
    Checkpoint ``model.zip`` (and, off-policy, ``replay_buffer.pkl``) in ``directory``, each written
    whole to a temporary file and then moved in place, so that a run killed mid-save keeps its last one.
    """
    model.save(directory / "model.tmp.zip")
    os.replace(directory / "model.tmp.zip", directory / "model.zip")
    if isinstance(model, OffPolicyAlgorithm):
        model.save_replay_buffer(directory / "replay_buffer.tmp.pkl")
        os.replace(directory / "replay_buffer.tmp.pkl", directory / "replay_buffer.pkl")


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
