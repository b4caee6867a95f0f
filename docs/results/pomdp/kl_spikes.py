"""
One-off diagnostic of the POMDP issue (docs/results/pomdp/README.md, section 13): which stored steps of a
LunarLander-P run give the forward prior's KL and the reward term their spikes.

Loads a checkpoint and its replay buffer (``bench pomdp`` writes both), runs AERR's forward pass on every
stored step in batches, and prints the quantiles of the per-step forward KL and reward error, then the
steps with the largest KL: reward, first/last step of the episode, and the observation.

    python docs/results/pomdp/kl_spikes.py runs/ll/LunarLanderContinuous-P-v0/aerr_sac+tenc/seed1
"""

import argparse
from pathlib import Path

import numpy as np
import torch as th

import envs  # noqa: F401  (registers the -P / -V ids)
from sb3_aerr import SAC
from sb3_aerr.common.losses import gaussian_kl


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("run", type=Path, help="a folder with model.zip and replay_buffer.pkl")
    parser.add_argument("--batch", type=int, default=2048)
    parser.add_argument("--top", type=int, default=15)
    args = parser.parse_args()
    th.set_num_threads(1)
    model = SAC.load(args.run / "model.zip", device="cpu")
    model.load_replay_buffer(args.run / "replay_buffer.pkl")
    buffer, aerr = model.replay_buffer, model.policy.aerr
    if buffer.n_envs != 1:  # the rows below are read from env column 0 only
        raise SystemExit(f"kl_spikes.py reads a one-env buffer; {args.run} has {buffer.n_envs} env columns")
    rows_all = np.arange(buffer.size())
    rows_all = rows_all[buffer._has_successor(rows_all, np.zeros_like(rows_all))]  # the steps sample_steps can draw
    size = len(rows_all)
    kl_forward, kl_assoc, reward_error, rewards, firsts, dones = [], [], [], [], [], []
    with th.no_grad():
        for start in range(0, size, args.batch):
            rows = rows_all[start : start + args.batch]
            envs_ = np.zeros_like(rows)
            data = buffer.get_steps(rows, envs_)
            out = aerr(
                data.observations,
                data.prev_actions,
                data.firsts,
                data.context,
                data.context_mask,
                None,
                actions=data.actions,
            )
            kl_forward.append(gaussian_kl(out.posterior, out.priors["forward"]).numpy())
            kl_assoc.append(gaussian_kl(out.posterior, out.priors["associative"]).numpy())
            reward_error.append((out.rewards - data.rewards.view(-1, 1)).pow(2)[:, 0].numpy())
            rewards.append(data.rewards.view(-1).numpy())
            firsts.append(data.firsts.view(-1).numpy())
            dones.append(data.dones.view(-1).numpy())
    kl_forward, kl_assoc, reward_error = map(np.concatenate, (kl_forward, kl_assoc, reward_error))
    rewards, firsts, dones = map(np.concatenate, (rewards, firsts, dones))
    quantiles = (0.5, 0.9, 0.99, 0.999, 1.0)
    for name, values in (
        ("kl_forward", kl_forward),
        ("kl_associative", kl_assoc),
        ("reward squared error", reward_error),
    ):
        print(
            f"{name:22s} mean {values.mean():10.4g}  "
            + "  ".join(f"q{q}: {np.quantile(values, q):.4g}" for q in quantiles)
        )
    spikes = kl_forward > 10 * np.median(kl_forward)
    print(
        f"steps with kl_forward > 10x its median: {spikes.sum()} of {size}; their share of the summed KL: "
        f"{kl_forward[spikes].sum() / kl_forward.sum():.3f}"
    )
    print(
        f"  of those: last steps of an episode {dones[spikes].mean():.2f} (all steps {dones.mean():.3f}), "
        f"first steps {firsts[spikes].mean():.2f}, |reward| > 50 {(np.abs(rewards[spikes]) > 50).mean():.2f} "
        f"(all steps {(np.abs(rewards) > 50).mean():.4f})"
    )
    print("largest kl_forward: row, kl_forward, kl_associative, reward, reward squared error, first, done, observation")
    latent_norms = np.linalg.norm(buffer.latents[rows_all, 0], axis=1)  # the stored mu_t
    print("stored latent norm: " + "  ".join(f"q{q}: {np.quantile(latent_norms, q):.4g}" for q in quantiles))
    stored = buffer.observations  # [rows, envs, ...], or a dict of them (the AERR buffer keeps parts by key)
    observations = next(iter(stored.values())) if isinstance(stored, dict) else stored
    for row in np.argsort(-kl_forward)[: args.top]:
        obs = np.array2string(observations[row, 0].reshape(-1), precision=3, suppress_small=True)
        print(
            f"  {row:6d} {kl_forward[row]:12.4g} {kl_assoc[row]:10.4g} {rewards[row]:8.2f} {reward_error[row]:10.4g} "
            f"{firsts[row]:.0f} {dones[row]:.0f} {obs}"
        )


if __name__ == "__main__":
    main()
