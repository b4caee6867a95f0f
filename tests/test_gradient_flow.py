"""Which losses train the encoder: the AERR loss always, the critic only when asked, the actor never."""

import pytest
import torch as th

from sb3_aerr import SAC, AERRPolicy
from sb3_aerr.bench.tasks import BitMemoryEnv

TINY = dict(latent_dim=8, lags=(1, 2), encoder_net_arch=[16], decoder_net_arch=[16], prior_net_arch=[16], net_arch=[16])
# AERR loss switched off, so that any change of the encoder comes from SAC's losses
NO_AERR_LOSS = dict(
    beta=0.0,
    obs_loss_weight=0.0,
    action_loss_weight=0.0,
    first_loss_weight=0.0,
    lag_loss_weight=0.0,
    recall_loss_weight=0.0,
    reward_loss_weight=0.0,
    predict_loss_weight=0.0,
)


def model_with(**policy_kwargs) -> SAC:
    model = SAC(
        AERRPolicy,
        BitMemoryEnv(episode_length=12),
        learning_starts=100,
        buffer_size=500,
        batch_size=32,
        seed=0,
        policy_kwargs={**TINY, **policy_kwargs},
        device="cpu",
    )
    model.learn(100)
    return model


def posterior_params(model: SAC) -> list[th.Tensor]:
    return [p.detach().clone() for p in model.policy.aerr.posterior.parameters()]


@pytest.mark.parametrize("critic_trains_encoder", [False, True])
def test_critic_reaches_the_encoder_only_when_asked(critic_trains_encoder):
    model = model_with(critic_trains_encoder=critic_trains_encoder, **NO_AERR_LOSS)
    before = posterior_params(model)
    model.train(gradient_steps=3, batch_size=32)
    changed = any(not th.equal(a, b) for a, b in zip(before, posterior_params(model), strict=True))
    assert changed == critic_trains_encoder


def test_default_aerr_loss_trains_the_encoder():
    model = model_with()
    before = posterior_params(model)
    model.train(gradient_steps=1, batch_size=32)
    assert any(not th.equal(a, b) for a, b in zip(before, posterior_params(model), strict=True))


@pytest.mark.parametrize("critic_trains_encoder", [False, True])
def test_actor_never_sees_a_graph_into_the_encoder(critic_trains_encoder):
    model = model_with(critic_trains_encoder=critic_trains_encoder)
    seen = []
    original = model.actor.action_log_prob

    def spy(latents):
        seen.append(latents.requires_grad)
        return original(latents)

    model.actor.action_log_prob = spy
    model.train(gradient_steps=2, batch_size=32)
    assert seen == [False] * 4  # mu_t and mu_{t+1} for each step, both detached
