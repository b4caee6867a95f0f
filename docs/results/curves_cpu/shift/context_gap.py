"""
How much the stale contexts of training change what the policy does: stored steps of a run's replay
buffer encoded with the contexts the buffer holds (as an update reads them) and with contexts
re-encoded by the current encoder along the 32 steps before (as acting computes them).

    python docs/results/curves_cpu/shift/context_gap.py --model runs/dock/aerr_sac+X/seed2/model.zip \
        --buffer runs/dock/aerr_sac+X/seed2/replay_buffer.pkl

Prints, over a random batch of stored steps, the relative distance between the two ``mu_t``, the
mean absolute difference of the actor's mean actions (actions in [-1, 1]) and of the critic's
first Q-value.
"""

from __future__ import annotations

import argparse

import numpy as np
import torch as th

from sb3_aerr import SAC


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--model", required=True)
    parser.add_argument("--buffer", required=True)
    parser.add_argument("--batch", type=int, default=512)
    parser.add_argument("--run", type=int, default=32, help="steps re-encoded before each sampled step")
    parser.add_argument("--partial", type=int, nargs="*", default=[1, 4, 8], help="shorter runs to compare")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    th.set_num_threads(1)
    np.random.seed(args.seed)
    model = SAC.load(args.model, device="cpu")
    model.load_replay_buffer(args.buffer)
    policy, buffer = model.policy, model.replay_buffer
    policy.set_training_mode(False)
    rows, envs = buffer.sample_steps(args.batch)

    def encode() -> tuple[th.Tensor, th.Tensor, th.Tensor]:
        data = buffer.get_steps(rows, envs)
        with th.no_grad():
            features = policy.aerr.extract_features(policy.aerr.preprocess(data.observations))
            mu = policy.aerr.posterior_mean_from_features(
                features, data.prev_actions, data.firsts, data.context, data.context_mask
            )  # [B, D]
            actor_input = policy.actor_input(mu, features)
            action = policy.actor(actor_input, deterministic=True)  # [B, A]
            q = policy.critic(actor_input, data.actions)[0]  # [B, 1]
        return mu, action, q

    mu_stale, action_stale, q_stale = encode()
    partial = []
    for run in args.partial:  # shorter re-encoded runs, as refresh_run=k gives an update
        model._refresh_run(rows, envs, run)
        partial.append((run, *encode()))
    model._refresh_run(rows, envs, args.run)
    mu_fresh, action_fresh, q_fresh = encode()
    for run, mu, action, _q in partial:
        distance = ((mu - mu_fresh).norm(dim=1) / (mu_fresh.norm(dim=1) + 1e-8)).mean().item()
        gap = (action - action_fresh).abs().mean()
        print(f"run {run}: mu_t {distance:.3f} from fresh, action mean |difference| {gap:.3f}")
    relative = ((mu_stale - mu_fresh).norm(dim=1) / (mu_fresh.norm(dim=1) + 1e-8)).mean().item()
    print(f"steps {args.batch}, re-encoded run {args.run}")
    print(f"mu_t: relative distance stale vs fresh contexts {relative:.3f} (|mu| {mu_fresh.norm(dim=1).mean():.2f})")
    print(f"actor mean action: mean |difference| {(action_stale - action_fresh).abs().mean():.3f}")
    print(f"critic Q1: mean |difference| {(q_stale - q_fresh).abs().mean():.3f} (mean |Q| {q_fresh.abs().mean():.2f})")


if __name__ == "__main__":
    main()
