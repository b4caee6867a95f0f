"""
The README's main job: a short AERR-SAC run on RoombaDock-v0, then its memory figures.

    python -m sb3_aerr.demo --out runs/demo [--steps 4000]

1. trains AERR-SAC with the CPU-scale rl-zoo configuration (``zoo_configs/aerr_sac_cpu.yml``,
   36 px camera) through :mod:`sb3_aerr.train` (rl_zoo3's ExperimentManager), with tensorboard
   logs, evaluations and checkpoints;
2. writes the memory figures and metrics of the trained model (:mod:`sb3_aerr.memory`):
   recalled episodes (the paper's figure 1), imagined ones (figure 5), associative recall;
3. prints where everything is.

A few minutes of training only shows that everything runs end to end; the agent does not dock
yet (see the README for the learning curves).
"""

import argparse
import glob
import os
import time

from sb3_aerr import train
from sb3_aerr.memory import __main__ as memory_cli

REPO_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DEFAULT_CONFIG = os.path.join(REPO_ROOT, "zoo_configs", "aerr_sac_cpu.yml")


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", default="runs/demo", help="output folder")
    parser.add_argument("--steps", type=int, default=4000, help="environment steps of training")
    parser.add_argument("--config", default=DEFAULT_CONFIG, help="rl-zoo hyperparameter file")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--episodes", type=int, default=4, help="episodes recorded for the memory figures")
    args = parser.parse_args(argv)
    if not os.path.isfile(args.config):
        raise SystemExit(f"config file not found: {args.config} (run from the repository root or pass --config)")
    start = time.perf_counter()
    logs, tensorboard = os.path.join(args.out, "logs"), os.path.join(args.out, "tensorboard")
    train.main(
        ["--algo", "aerr_sac", "--env", "RoombaDock-v0", "-conf", args.config, "-n", str(args.steps),
         "-f", logs, "-tb", tensorboard, "--seed", str(args.seed), "--eval-freq", str(max(args.steps // 2, 1)),
         "--eval-episodes", "3", "--save-freq", str(max(args.steps // 2, 1)), "--save-replay-buffer",
         "--num-threads", "1"]
    )  # fmt: skip
    runs = sorted(glob.glob(os.path.join(logs, "aerr_sac", "RoombaDock-v0_*")), key=os.path.getmtime)
    if not runs:
        raise SystemExit(f"training wrote no run under {logs}")
    run = runs[-1]
    model, buffer = os.path.join(run, "RoombaDock-v0.zip"), os.path.join(run, "replay_buffer.pkl")
    figures = os.path.join(args.out, "memory")
    memory_argv = ["--model", model, "--env", "RoombaDock-v0", "--env-kwargs", '{"image_size": 36}',
                   "--episodes", str(args.episodes), "--max-episode-steps", "120", "--out", figures]  # fmt: skip
    if os.path.isfile(buffer):
        memory_argv += ["--buffer", buffer]
    memory_cli.main(memory_argv)
    print(f"\ndemo done in {time.perf_counter() - start:.0f} s")
    print(f"  tensorboard logs: {tensorboard}   (tensorboard --logdir {tensorboard})")
    print(f"  model checkpoint: {model} (and checkpoints in {run})")
    print(f"  memory figures:   {figures}/ (recall_*.png, imagine_*.png, associate.png, metrics.json)")


if __name__ == "__main__":
    main()
