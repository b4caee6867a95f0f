"""
Train with rl_zoo3, AERR-SAC and the baselines included::

    python -m sb3_aerr.train --algo aerr_sac --env RoombaDock-v0 -conf zoo_configs/aerr_sac.yml

Every rl_zoo3 option works (``--eval-freq``, ``--save-freq``, ``-tb``, ``--env-kwargs``,
``-params``, ``-optimize`` with ``--storage`` / ``--study-name``, ...): this imports ``envs``
(registering RoombaDock-v0), registers the sb3_aerr algorithms (:mod:`sb3_aerr.zoo`) and calls
``rl_zoo3.train.train()``. A bad config key or value, or an ``--env`` that no package registered, is reported
in one line naming it (exit code 2).
"""

import difflib
import sys

import rl_zoo3.train

from sb3_aerr import zoo


def main(argv: list[str] | None = None) -> None:
    """
    Run rl_zoo3's ``train()``.

    :param argv: command-line arguments (``sys.argv[1:]`` by default)
    """
    import envs  # noqa: F401  (registers the RoombaDock ids and the POMDP ids)

    old_argv = sys.argv
    if argv is not None:
        sys.argv = [old_argv[0], *argv]
    try:
        with zoo.zoo_experiment_manager():
            rl_zoo3.train.train()
    except ValueError as error:  # rl_zoo3's check of --env, before any config is read
        if " not found in gym registry" not in str(error):
            raise
        raise zoo.ConfigError(unknown_env_message(str(error).split(" not found in gym registry")[0])) from None
    finally:
        sys.argv = old_argv


def unknown_env_message(env_id: str) -> str:
    """The one line for an ``--env`` that is not a registered Gymnasium id, with the closest ids if any."""
    import gymnasium as gym

    close = difflib.get_close_matches(env_id, list(gym.registry), n=3)
    hint = f" (closest: {', '.join(close)})" if close else ""
    return (
        f"--env {env_id!r} is not a registered Gymnasium id{hint}; envs registers the RoombaDock ids "
        "(RoombaDock-v0, RoombaDock64-v0, RoombaDockSparse-v0, RoombaDockState-v0) and the POMDP ids"
    )


if __name__ == "__main__":
    try:
        main()
    except zoo.ConfigError as error:  # a bad config key or value: one line naming it, as argparse does
        print(f"python -m sb3_aerr.train: error: {error}", file=sys.stderr)
        raise SystemExit(2) from None
