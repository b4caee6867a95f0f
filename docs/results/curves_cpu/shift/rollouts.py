"""
Training-style rollouts of a saved RoombaDock agent, frozen or learning, on a fixed room sequence.

    python docs/results/curves_cpu/shift/rollouts.py --model runs/dock/aerr_sac+X/seed2/model.zip \
        --seed 555 --steps 9000                                    # frozen: no update
    python docs/results/curves_cpu/shift/rollouts.py --model .../model.zip \
        --buffer .../replay_buffer.pkl --seed 555 --steps 9000     # learning on, from its buffer

Both go through SB3's ``collect_rollouts`` (sampled actions, the acting memory) on the env of
``python -m sb3_aerr.play --seed SEED`` (frame-stacked for the baselines), whose resets draw the
same rooms in the same order;
they differ only in whether the weights are updated (the model's own ``train_freq`` and
``gradient_steps``). Prints the docked (1) / not docked (0) sequence of the episodes played.
"""

from __future__ import annotations

import argparse

import numpy as np
import torch as th

from sb3_aerr.play import camera_of, load_agent, make_play_env


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--model", required=True)
    parser.add_argument("--buffer", default=None, help="its replay buffer: learn while playing (default: frozen)")
    parser.add_argument("--seed", type=int, default=555)
    parser.add_argument("--steps", type=int, default=9000)
    parser.add_argument("--save", default=None, help="where to save the model after a learning run")
    args = parser.parse_args()
    th.set_num_threads(1)
    model = load_agent(args.model)  # AERR-SAC or a frame-stacked pixel baseline
    model.set_env(make_play_env(*camera_of(model), seed=args.seed))  # the rooms of `play --seed`
    if args.buffer:
        model.load_replay_buffer(args.buffer)
    else:
        model.gradient_steps = 0  # SB3 skips train() when there are no gradient steps
        model.learning_starts = 0  # act by the policy from the first step
    # SB3 makes new episode buffers of this size in learn() when ep_info_buffer is None.
    model._stats_window_size = 100_000
    model.ep_info_buffer = None
    model.learn(args.steps, reset_num_timesteps=not args.buffer, log_interval=None)
    docked = list(model.ep_success_buffer)
    mode = "learning" if args.buffer else "frozen"
    print("sequence:", "".join("1" if d else "0" for d in docked))
    print(f"{mode}: docked {sum(docked)}/{len(docked)} = {np.mean(docked):.2f}")
    if args.save:
        model.save(args.save)


if __name__ == "__main__":
    main()
