"""
Record a video of a trained agent with rl_zoo3::

    python -m sb3_aerr.record_video --algo aerr_sac --env RoombaDock-v0 -f logs -n 500 -o videos

This imports ``envs``, registers the sb3_aerr algorithms and runs rl_zoo3's
``rl_zoo3.record_video`` script (it has no function to call, so it is run as ``__main__``).
The environment must accept ``render_mode="rgb_array"``; the video needs moviepy.

One fix on the way: rl_zoo3 2.9.2's ``record_video`` ignores the ``env_kwargs`` of the saved
config (``enjoy`` applies them), so an agent trained by a config with ``env_kwargs`` (say
``image_size: 36``) would meet an 84 px env. Here its test env gets them, under any
``--env-kwargs`` given.
"""

import contextlib
import functools
import runpy
import sys
from collections.abc import Iterator
from typing import Any

import rl_zoo3.utils

from sb3_aerr import zoo


@contextlib.contextmanager
def _config_env_kwargs() -> Iterator[None]:
    original = rl_zoo3.utils.create_test_env

    @functools.wraps(original)
    def create_test_env(*args: Any, **kwargs: Any) -> Any:
        hyperparams = kwargs.get("hyperparams") or {}
        kwargs["env_kwargs"] = {**(hyperparams.get("env_kwargs") or {}), **(kwargs.get("env_kwargs") or {})}
        return original(*args, **kwargs)

    rl_zoo3.utils.create_test_env = create_test_env
    try:
        yield
    finally:
        rl_zoo3.utils.create_test_env = original


def main(argv: list[str] | None = None) -> None:
    """
    Run rl_zoo3's ``record_video`` script.

    :param argv: command-line arguments (``sys.argv[1:]`` by default)
    """
    import envs  # noqa: F401  (registers RoombaDock-v0 and RoombaDockState-v0)

    zoo.register()
    old_argv = sys.argv
    if argv is not None:
        sys.argv = [old_argv[0], *argv]
    try:
        with _config_env_kwargs():
            runpy.run_module("rl_zoo3.record_video", run_name="__main__", alter_sys=True)
    finally:
        sys.argv = old_argv


if __name__ == "__main__":
    main()
