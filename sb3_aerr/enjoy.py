"""
Watch or evaluate a trained agent with rl_zoo3::

    python -m sb3_aerr.enjoy --algo aerr_sac --env RoombaDock-v0 -f logs --no-render -n 2000

This imports ``envs``, registers the sb3_aerr algorithms and calls ``rl_zoo3.enjoy.enjoy()``
(which passes ``state`` and ``episode_start`` to ``predict``, as AERR-SAC's memory needs).

rl_zoo3 2.9.2's ``enjoy`` module imports ``rl_zoo3.load_from_hub``, which needs ``requests``,
a package rl_zoo3 does not require; that module is only used to download agents from the
Hugging Face hub (``-f rl-trained-agents``). Without ``requests`` it is replaced by a stub that
says so when called.
"""

import sys
import types
from typing import Any, NoReturn

from sb3_aerr import zoo


def _import_enjoy() -> Any:
    try:
        import rl_zoo3.load_from_hub  # noqa: F401
    except ModuleNotFoundError as error:
        if error.name != "requests":
            raise
        stub = types.ModuleType("rl_zoo3.load_from_hub")

        def download_from_hub(*args: Any, **kwargs: Any) -> NoReturn:
            raise ImportError("downloading agents from the Hugging Face hub needs `pip install requests`")

        stub.download_from_hub = download_from_hub  # type: ignore[attr-defined]
        sys.modules["rl_zoo3.load_from_hub"] = stub
    import rl_zoo3.enjoy

    return rl_zoo3.enjoy


def main(argv: list[str] | None = None) -> None:
    """
    Run rl_zoo3's ``enjoy()``.

    :param argv: command-line arguments (``sys.argv[1:]`` by default)
    """
    import envs  # noqa: F401  (registers RoombaDock-v0 and RoombaDockState-v0)

    enjoy = _import_enjoy().enjoy
    zoo.register()
    old_argv = sys.argv
    if argv is not None:
        sys.argv = [old_argv[0], *argv]
    try:
        enjoy()
    finally:
        sys.argv = old_argv


if __name__ == "__main__":
    main()
