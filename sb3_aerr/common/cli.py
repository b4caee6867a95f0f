"""What the command-line tools share: their one-line usage errors and loading a saved SAC model."""

import argparse
import os
from typing import Any

__all__ = ["UsageError", "load_sac", "require_at_least"]


def require_at_least(parser: argparse.ArgumentParser, *checks: tuple[str, float | None, float]) -> None:
    """
    ``parser.error`` (one line, exit code 2) for the first ``(flag, value, minimum)`` whose value is below its
    minimum; a ``None`` value (an option not given) passes.
    """
    for flag, value, minimum in checks:
        if value is not None and value < minimum:
            parser.error(f"{flag} must be >= {minimum}, got {value}")


class UsageError(Exception):
    """A bad argument of the command line: reported in one line, exit code 2."""


def load_sac(path: str, device: str = "cpu", flag: str = "--model") -> Any:
    """
    Load a model saved by SB3's (or sb3_aerr's) ``SAC``, the ``.zip`` suffix optional.

    :param path: the file
    :param device: torch device of the loaded model
    :param flag: the command-line option that named the file, for the error messages
    :return: the ``sb3_aerr.SAC`` model (stock SB3 policies included)
    :raises UsageError: a missing file, or one that SB3 cannot load as SAC
    """
    from sb3_aerr.sac.sac import SAC

    file = path if os.path.isfile(path) or path.endswith(".zip") else path + ".zip"
    if not os.path.isfile(file):
        raise UsageError(f"{flag} {path}: no such file")
    try:
        return SAC.load(file, device=device)
    except Exception as error:  # a zip that SB3 cannot read, or a model of another algorithm
        raise UsageError(f"{flag} {path}: not a loadable SAC model ({type(error).__name__}: {error})") from None


def load_replay_buffer(model: Any, path: str, flag: str = "--buffer") -> None:
    """
    Load a replay buffer saved by ``save_replay_buffer`` into ``model``.

    :param model: the model it belongs to
    :param path: the file
    :param flag: the command-line option that named the file, for the error message
    :raises UsageError: a file SB3 cannot load as a replay buffer (not a pickle, or not a buffer)
    """
    try:
        model.load_replay_buffer(path)
    except Exception as error:
        raise UsageError(f"{flag} {path}: not a loadable replay buffer ({type(error).__name__}: {error})") from None
