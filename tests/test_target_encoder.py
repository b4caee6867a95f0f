"""The target encoder (``target_encoder_tau``): what the target critic reads, its Polyak update, saving."""

import copy

import numpy as np
import pytest
import torch as th
from torch import nn

from sb3_aerr import SAC, AERRPolicy
from sb3_aerr.bench.tasks import BitMemoryEnv
from tests.test_refresh import TINY


class RecordingCritic(nn.Module):
    """The target critic, recording what it reads (its parameters are the wrapped critic's)."""

    def __init__(self, critic: nn.Module) -> None:
        super().__init__()
        self.critic = critic
        self.inputs: list[th.Tensor] = []

    def forward(self, obs: th.Tensor, actions: th.Tensor) -> tuple[th.Tensor, ...]:
        self.inputs.append(obs.clone())
        return self.critic(obs, actions)


def model_with_target(tau: float = 0.5, **kwargs) -> SAC:
    return SAC(
        AERRPolicy,
        BitMemoryEnv(episode_length=12),
        learning_starts=100,
        buffer_size=1000,
        seed=2,
        policy_kwargs=dict(TINY, target_encoder_tau=tau, **kwargs),
        device="cpu",
    )


def test_off_by_default_and_bad_values():
    model = SAC(AERRPolicy, BitMemoryEnv(episode_length=12), buffer_size=500, policy_kwargs=TINY, device="cpu")
    assert model.policy.target_encoder is None
    for bad in (-0.1, 1.5, True, "0.05"):
        with pytest.raises(ValueError, match="target_encoder_tau"):
            model_with_target(tau=bad)


def test_target_critic_reads_the_target_encoder_and_it_follows_by_polyak():
    model = model_with_target(tau=0.5, aerr_learning_rate=1e-30)  # the online encoder stands still
    policy = model.policy
    online = policy.online_encoder_parameters()
    target = list(policy.target_encoder.parameters())
    assert all(not p.requires_grad for p in target)
    for p, q in zip(online, target, strict=True):
        assert th.equal(p, q)  # a copy at the start
    model.learn(100)
    with th.no_grad():
        for p in target:
            p.add_(th.randn_like(p) * 0.3)  # a target that differs from the online encoder
    before = copy.deepcopy(policy.target_encoder)
    recorder = RecordingCritic(model.critic_target)
    model.critic_target = recorder
    samples = []
    get_steps = model.replay_buffer.get_steps
    model.replay_buffer.get_steps = lambda *a, **k: samples.append(get_steps(*a, **k)) or samples[-1]
    model.train(gradient_steps=1, batch_size=32)
    data = samples[0]
    aerr = policy.aerr
    with th.no_grad():
        mu_t = aerr.encode(data.observations, data.prev_actions, data.firsts, data.context, data.context_mask).mean
        fresh = data.bootstrap_fresh.unsqueeze(-1)
        context = fresh * mu_t.unsqueeze(1) + (1 - fresh) * data.bootstrap_context
        zeros = th.zeros_like(data.firsts)
        parts = aerr.preprocess(data.bootstrap_observations)
        online_next = aerr.encode(
            data.bootstrap_observations, data.bootstrap_prev_actions, zeros, context, data.bootstrap_context_mask
        ).mean
        after = policy.target_encoder
        policy.target_encoder = before
        expected = policy.target_latents(
            parts, data.bootstrap_prev_actions, zeros, context, data.bootstrap_context_mask
        )
        policy.target_encoder = after
    assert len(recorder.inputs) == 1
    th.testing.assert_close(recorder.inputs[0], expected)
    latents = recorder.inputs[0][:, : policy.latent_dim]  # the vector defaults' recall follows mu
    assert not th.allclose(latents, online_next, atol=1e-3)  # not the online encoder's latent
    # Polyak: target <- (1 - tau) target + tau online
    for p, q_before, q_after in zip(online, before.parameters(), after.parameters(), strict=True):
        th.testing.assert_close(q_after, 0.5 * q_before + 0.5 * p)


def test_saved_and_loaded(tmp_path):
    model = model_with_target(tau=0.05)
    model.learn(150)
    with th.no_grad():
        for p in model.policy.target_encoder.parameters():
            p.add_(1.0)
    model.save(tmp_path / "model.zip")
    loaded = SAC.load(tmp_path / "model.zip", device="cpu")
    assert loaded.policy.target_encoder_tau == 0.05
    for p, q in zip(model.policy.target_encoder.parameters(), loaded.policy.target_encoder.parameters(), strict=True):
        np.testing.assert_array_equal(p.detach().numpy(), q.detach().numpy())


def test_running_statistics_are_copied_to_the_target():
    """Normalisation buffers of the trunk (none in the built-in layers; a custom trunk may have them) are
    copied into the target encoder, as SB3 copies the critic's."""
    model = model_with_target(tau=0.05)
    policy = model.policy
    policy.aerr.trunk.add_module("stats", nn.BatchNorm1d(3))
    policy.target_encoder["trunk"].add_module("stats", nn.BatchNorm1d(3))
    policy.aerr.trunk.stats.running_mean.fill_(2.0)
    model.encoder_stats = policy.encoder_running_stats()  # paired at set-up, as a custom trunk's would be
    model.learn(110)  # updates from step 100
    th.testing.assert_close(policy.target_encoder["trunk"].stats.running_mean, th.full((3,), 2.0))
