"""Seeding: two AERR-SAC runs with the same seed on one machine are the same run, bit for bit."""

import numpy as np
import torch as th

from sb3_aerr import SAC, AERRPolicy
from sb3_aerr.bench.tasks import CountingImageEnv
from tests.test_settings import TINY_IMAGE

# Every random part of an image update at once: the DrQ shift inside AERR, the recalled past frames,
# n-step windows, the target encoder, the critic's gradient into the encoder and refresh sweeps.
TINY_CPU_CONFIG = dict(
    TINY_IMAGE,
    lags=(1, 2, 4),
    image_shift=2,
    critic_trains_encoder=True,
    target_encoder_tau=0.05,
    refresh_sweep_every=20,
    refresh_run=2,
)


def learned(seed: int, policy_kwargs: dict, env: object, steps: int) -> SAC:
    model = SAC(
        AERRPolicy,
        env,
        learning_starts=30,
        batch_size=8,
        n_steps=3,
        policy_kwargs=policy_kwargs,
        seed=seed,
        device="cpu",
    )
    return model.learn(steps)


def same_run(a: SAC, b: SAC) -> bool:
    weights = zip(a.policy.parameters(), b.policy.parameters(), strict=True)
    same_weights = all(th.equal(x, y) for x, y in weights)
    size = a.replay_buffer.size()
    same_buffer = np.array_equal(a.replay_buffer.latents[:size], b.replay_buffer.latents[:size]) and np.array_equal(
        a.replay_buffer.actions[:size], b.replay_buffer.actions[:size]
    )
    return same_weights and same_buffer


def test_same_seed_same_image_run_and_another_seed_another():
    runs = [learned(seed, TINY_CPU_CONFIG, CountingImageEnv(12), 90) for seed in (0, 0, 1)]
    assert runs[0]._n_updates > 40  # the sweep (every 20 updates) ran too
    assert same_run(runs[0], runs[1])
    assert not same_run(runs[0], runs[2])


def test_same_seed_same_vector_run():
    runs = [learned(seed, {}, "Pendulum-P-v0", 120) for seed in (3, 3)]
    assert same_run(*runs)
