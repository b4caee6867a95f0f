"""
The README's main job: a short AERR-SAC run on RoombaDock-v0, then its memory figures.

    python -m sb3_aerr.demo --out runs/demo [--steps 4000]

1. trains AERR-SAC with the CPU-scale rl-zoo configuration (``zoo_configs/aerr_sac_cpu.yml``,
   36 px camera) through :mod:`sb3_aerr.train` (rl_zoo3's ExperimentManager), with tensorboard
   logs, evaluations and checkpoints;
2. writes the memory figures and metrics of the trained model (:mod:`sb3_aerr.memory`):
   recalled episodes (the paper's figure 1), imagined ones (figure 5), associative recall;
3. loads the shipped agent (``--agent``, by default ``pretrained/aerr_sac_RoombaDock-v0.zip``;
   see ``pretrained/README.md``), plays ``--agent-rooms`` rooms with it (:mod:`sb3_aerr.play`),
   prints its success rate, and writes a GIF of its first rooms (overhead view beside the camera)
   and the memory figures of its own latent;
4. prints where everything is.

A few minutes of training only shows that everything runs end to end; the agent it trains does
not dock yet (see the README for the learning curves). The shipped agent is what a longer run
gives.
"""

import argparse
import glob
import os
import time

from sb3_aerr import play, train, zoo
from sb3_aerr.common.cli import require_at_least
from sb3_aerr.memory import __main__ as memory_cli

REPO_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DEFAULT_CONFIG = os.path.join(REPO_ROOT, "zoo_configs", "aerr_sac_cpu.yml")
DEFAULT_AGENT = os.path.join(REPO_ROOT, "pretrained", "aerr_sac_RoombaDock-v0.zip")


def show_agent(agent: str, out: str, rooms: int, seed: int, video_rooms: int = 2) -> play.PlayResult:
    """
    Play the shipped agent: success rate, a GIF and a strip of its first rooms, its memory figures.

    :param agent: the saved AERR-SAC agent
    :param out: output folder (``docking.gif``, ``docking.png``, ``memory/``)
    :param rooms: rooms played
    :param seed: env seed of the rooms
    :param video_rooms: rooms in the GIF
    """
    model = play.load_agent(agent)
    result = play.play(model, rooms, seed, video_rooms=min(video_rooms, rooms))
    print(f"\nshipped agent {agent}, {rooms} rooms (env seed {seed}):\n{result.summary()}", flush=True)
    play.write_video(result.frames, os.path.join(out, "docking.gif"))
    play.write_strip(result.frames[0], os.path.join(out, "docking.png"))
    image_size, _ = play.camera_of(model)
    memory_cli.main(
        ["--model", agent, "--env", "RoombaDock-v0", "--env-kwargs", f'{{"image_size": {image_size}}}',
         "--episodes", "2", "--max-episode-steps", "120", "--seed", str(seed), "--out", os.path.join(out, "memory")]
    )  # fmt: skip
    return result


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", default="runs/demo", help="output folder")
    parser.add_argument("--steps", type=int, default=4000, help="environment steps of training")
    parser.add_argument("--config", default=DEFAULT_CONFIG, help="rl-zoo hyperparameter file")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--episodes", type=int, default=4, help="episodes recorded for the memory figures")
    parser.add_argument(
        "--agent", default=None, help=f"a trained agent to play after the run (default: {DEFAULT_AGENT}; '' skips it)"
    )
    parser.add_argument("--agent-rooms", type=int, default=10, help="rooms the trained agent plays")
    parser.add_argument("--agent-seed", type=int, default=2_000_000, help="env seed of those rooms")
    args = parser.parse_args(argv)
    if args.agent is None:  # the shipped agent, where this checkout has it
        args.agent = DEFAULT_AGENT if os.path.isfile(DEFAULT_AGENT) else ""
        if not args.agent:
            print(f"no shipped agent at {DEFAULT_AGENT}: the demo trains and shows its own run only")
    elif args.agent and not os.path.isfile(args.agent):
        parser.error(f"--agent {args.agent}: no such file (pass --agent '' to skip the trained agent)")
    # --steps: rl_zoo3 reads -n 0 as "the config's n_timesteps"
    require_at_least(
        parser, ("--steps", args.steps, 1), ("--episodes", args.episodes, 1), ("--agent-rooms", args.agent_rooms, 1)
    )
    if args.seed < 0 or args.agent_seed < 0:
        parser.error(f"--seed and --agent-seed must be >= 0, got {args.seed} and {args.agent_seed}")
    if not os.path.isfile(args.config):
        parser.error(
            f"--config {args.config}: no such file (the default is the repository's zoo_configs/, which an install "
            "from a checkout with `pip install -e .` keeps; pass --config FILE otherwise)"
        )
    start = time.perf_counter()
    logs, tensorboard = os.path.join(args.out, "logs"), os.path.join(args.out, "tensorboard")
    try:
        train.main(
            ["--algo", "aerr_sac", "--env", "RoombaDock-v0", "-conf", args.config, "-n", str(args.steps),
             "-f", logs, "-tb", tensorboard, "--seed", str(args.seed), "--eval-freq", str(max(args.steps // 2, 1)),
             "--eval-episodes", "3", "--save-freq", str(max(args.steps // 2, 1)), "--save-replay-buffer",
             "--num-threads", "1"]
        )  # fmt: skip
    except zoo.ConfigError as error:  # a bad --config: one line naming the key, as the train command
        parser.error(str(error))
    runs = sorted(glob.glob(os.path.join(logs, "aerr_sac", "RoombaDock-v0_*")), key=os.path.getmtime)
    if not runs:
        raise SystemExit(f"training wrote no run under {logs}")
    run = runs[-1]
    model, buffer = os.path.join(run, "RoombaDock-v0.zip"), os.path.join(run, "replay_buffer.pkl")
    figures = os.path.join(args.out, "memory")
    image_size, _ = play.camera_of(play.load_agent(model))  # the config's camera (36 px for the CPU config)
    memory_argv = ["--model", model, "--env", "RoombaDock-v0", "--env-kwargs", f'{{"image_size": {image_size}}}',
                   "--episodes", str(args.episodes), "--max-episode-steps", "120", "--out", figures]  # fmt: skip
    if os.path.isfile(buffer):
        memory_argv += ["--buffer", buffer]
    memory_cli.main(memory_argv)
    agent_out = os.path.join(args.out, "agent")
    if args.agent:
        show_agent(args.agent, agent_out, args.agent_rooms, args.agent_seed)
    print(f"\ndemo done in {time.perf_counter() - start:.0f} s")
    print(f"  tensorboard logs: {tensorboard}   (tensorboard --logdir {tensorboard})")
    print(f"  model checkpoint: {model} (and checkpoints in {run})")
    print(f"  memory figures:   {figures}/ (recall_*.png, imagine_*.png, associate.png, metrics.json)")
    if args.agent:
        print(f"  shipped agent:    {agent_out}/docking.gif, docking.png and memory/ ({args.agent})")


if __name__ == "__main__":
    main()
