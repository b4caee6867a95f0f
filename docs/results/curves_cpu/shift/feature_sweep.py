"""
Could a cheaper sweep do? The sweep's cost is the trunk's convolutions on every stored frame (about
80% of it). This measures what a sweep that keeps the trunk's features from an earlier sweep and
re-runs only the posterior's recursion (in episode-step order) would give, against a full sweep.

    python docs/results/curves_cpu/shift/feature_sweep.py --model runs/dock/aerr_sac+X/seed2/model.zip \
        --buffer runs/dock/aerr_sac+X/seed2/replay_buffer.pkl --updates 100 250

Sweeps the buffer fully (latents ``L_0``, features ``F_0``), then for each N in ``--updates`` runs
updates up to N in all, and compares, with a full sweep of the updated encoder as reference:
the latents as they were (``L_0``), a recursion of the updated posterior over the old features
``F_0``, and a recursion over fresh features (the full sweep itself). Prints relative latent
distances, the actor's mean-action difference and the time of each sweep (one thread).
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch as th
from drift import load_run  # this folder's script

from sb3_aerr import SAC


def sweep(model: SAC, features_cache: np.ndarray | None, store_features: bool) -> tuple[np.ndarray | None, float]:
    """
    One sweep in episode-step order, as ``SAC._sweep_latents``; with ``features_cache`` the trunk is
    not run and the cached features are used. Returns the features computed (when asked) and the time.
    """
    aerr, buffer = model.policy.aerr, model.replay_buffer
    rows, envs, groups = buffer.steps_by_episode_step()
    stored: np.ndarray | None = None
    start = time.perf_counter()
    with th.no_grad():
        for group in groups:
            for lo in range(0, len(group), 1024):
                chunk = group[lo : lo + 1024]
                inputs = buffer.encoder_inputs(rows[chunk], envs[chunk], env=None)
                if features_cache is None:
                    features = aerr.extract_features(aerr.preprocess(inputs.observations))  # [n, F]
                else:
                    features = th.as_tensor(features_cache[chunk])
                if store_features:
                    if stored is None:
                        stored = np.zeros((len(rows), features.shape[1]), dtype=np.float32)
                    stored[chunk] = features.numpy()
                latents = aerr.posterior_mean_from_features(
                    features, inputs.prev_actions, inputs.firsts, inputs.context, inputs.context_mask
                )  # mu [n, D]
                buffer.write_latents(rows[chunk], envs[chunk], latents.numpy())
    return stored, time.perf_counter() - start


def relative(a: np.ndarray, reference: np.ndarray) -> float:
    return float((np.linalg.norm(a - reference, axis=-1) / (np.linalg.norm(reference, axis=-1) + 1e-8)).mean())


def mean_actions(model: SAC, latents: np.ndarray, index: np.ndarray) -> np.ndarray:
    policy = model.policy
    with th.no_grad():
        z = th.as_tensor(latents[index])
        return policy.actor(policy.actor_input(z, None), deterministic=True).numpy()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--model", required=True)
    parser.add_argument("--buffer", required=True)
    parser.add_argument("--updates", type=int, nargs="+", default=[100, 250])
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    model = load_run(args.model, args.buffer, args.seed)
    model.policy.refresh_sweep_every = 0  # no sweep of its own inside the updates measured
    buffer = model.replay_buffer
    n = buffer.size()
    features_0, seconds = sweep(model, None, store_features=True)
    assert features_0 is not None
    latents_0 = buffer.latents[:n].reshape(-1, buffer.latents.shape[-1]).copy()
    print(f"full sweep of {n} steps: {seconds:.1f} s; features {features_0.shape[1]}-d")
    index = np.random.default_rng(args.seed).choice(len(latents_0), size=min(4096, len(latents_0)), replace=False)
    done = 0
    for total in sorted(args.updates):
        model.train(gradient_steps=total - done, batch_size=model.batch_size)
        done = total
        saved = buffer.latents[:n].copy()  # what training left in the buffer
        _, seconds_old = sweep(model, features_0, store_features=False)
        latents_old_features = buffer.latents[:n].reshape(-1, buffer.latents.shape[-1]).copy()
        buffer.latents[:n] = saved
        _, seconds_full = sweep(model, None, store_features=False)
        latents_full = buffer.latents[:n].reshape(-1, buffer.latents.shape[-1]).copy()
        buffer.latents[:n] = saved  # training goes on from the buffer it had
        actions_full = mean_actions(model, latents_full, index)
        for name, latents in (("no sweep (L_0)", latents_0), ("posterior over F_0", latents_old_features)):
            gap = np.abs(mean_actions(model, latents, index) - actions_full).mean()
            print(
                f"{total} updates, {name}: latents {relative(latents, latents_full):.3f} of the full sweep's norm, "
                f"actor's mean action {gap:.3f}"
            )
        print(f"{total} updates: sweep times, posterior over F_0 {seconds_old:.1f} s, full {seconds_full:.1f} s")


if __name__ == "__main__":
    main()
