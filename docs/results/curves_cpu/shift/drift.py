"""
How fast the encoder's latents move under training: sweep the buffer (every stored step re-encoded
in order), run N updates, sweep again, and compare the two sets of latents.

    python docs/results/curves_cpu/shift/drift.py --model runs/dock/aerr_sac+X/seed2/model.zip \
        --buffer runs/dock/aerr_sac+X/seed2/replay_buffer.pkl --updates 400 \
        [--aerr-lr 3e-4] [--critic-encoder-weight 1]

Prints the mean relative distance between the latents of the same stored steps before and after.
"""

from __future__ import annotations

import argparse

import numpy as np
import torch as th
from stable_baselines3.common.logger import configure

from sb3_aerr import SAC


def load_run(model_path: str, buffer_path: str, seed: int) -> SAC:
    """A run's checkpoint with its replay buffer, on one CPU thread, seeded, logging nowhere."""
    th.set_num_threads(1)
    th.manual_seed(seed)
    np.random.seed(seed)
    model = SAC.load(model_path, device="cpu")
    model.load_replay_buffer(buffer_path)
    model.set_logger(configure(None, []))
    return model


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--model", required=True)
    parser.add_argument("--buffer", required=True)
    parser.add_argument("--updates", type=int, default=400)
    parser.add_argument("--aerr-lr", type=float, default=None, help="the AERR optimizer's rate (default: saved)")
    parser.add_argument("--critic-encoder-weight", type=float, default=None)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    model = load_run(args.model, args.buffer, args.seed)
    policy = model.policy
    if args.aerr_lr is not None:
        policy.aerr_learning_rate = args.aerr_lr
        for group in policy.aerr_optimizer.param_groups:
            group["lr"] = args.aerr_lr
    if args.critic_encoder_weight is not None:
        policy.critic_encoder_weight = args.critic_encoder_weight
    buffer = model.replay_buffer
    n = buffer.size()
    model._sweep_latents()
    before = buffer.latents[:n].copy()
    model.train(gradient_steps=args.updates, batch_size=model.batch_size)
    model._sweep_latents()
    after = buffer.latents[:n]
    relative = np.linalg.norm(after - before, axis=-1) / (np.linalg.norm(after, axis=-1) + 1e-8)
    steps = buffer.episode_steps[:n].reshape(-1)
    relative_by_step = relative.reshape(-1)
    bins = [(0, 1), (1, 4), (4, 16), (16, 64), (64, 256), (256, 10_000)]
    print(
        "by episode step: "
        + ", ".join(
            f"{lo}-{hi - 1}: {relative_by_step[(steps >= lo) & (steps < hi)].mean():.3f}"
            for lo, hi in bins
            if np.any((steps >= lo) & (steps < hi))
        )
    )
    lr = policy.aerr_optimizer.param_groups[0]["lr"]
    print(
        f"{args.updates} updates (aerr lr {lr:g}, critic_encoder_weight {policy.critic_encoder_weight:g}): "
        f"latents moved by {relative.mean():.3f} of their norm (median {np.median(relative):.3f})"
    )


if __name__ == "__main__":
    main()
