"""
Train with rl_zoo3, AERR-SAC and the baselines included::

    python -m sb3_aerr.train --algo aerr_sac --env RoombaDock-v0 -conf zoo_configs/aerr_sac.yml

Every rl_zoo3 option works (``--eval-freq``, ``--save-freq``, ``-tb``, ``--env-kwargs``,
``-params``, ``-optimize`` with ``--storage`` / ``--study-name``, ...): this imports ``envs``
(registering RoombaDock-v0), registers the sb3_aerr algorithms (:mod:`sb3_aerr.zoo`) and calls
``rl_zoo3.train.train()``. A bad config key or value is reported in one line naming it (exit code 2).
"""

import sys

import rl_zoo3.train

from sb3_aerr import zoo


def main(argv: list[str] | None = None) -> None:
    """
    Run rl_zoo3's ``train()``.

    :param argv: command-line arguments (``sys.argv[1:]`` by default)
    """
    import envs  # noqa: F401  (registers RoombaDock-v0 and RoombaDockState-v0)

    old_argv = sys.argv
    if argv is not None:
        sys.argv = [old_argv[0], *argv]
    try:
        with zoo.zoo_experiment_manager():
            rl_zoo3.train.train()
    finally:
        sys.argv = old_argv


if __name__ == "__main__":
    try:
        main()
    except zoo.ConfigError as error:  # a bad config key or value: one line naming it, as argparse does
        print(f"python -m sb3_aerr.train: error: {error}", file=sys.stderr)
        raise SystemExit(2) from None
