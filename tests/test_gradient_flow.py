"""Which losses train the encoder: the AERR loss always, the critic only when asked, the actor never."""

import numpy as np
import pytest
import torch as th
from stable_baselines3.common.logger import configure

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


def _critic_gradient_on_the_posterior(model: SAC, monkeypatch: pytest.MonkeyPatch) -> float:
    """Norm of the critic loss's gradient on the posterior's parameters in one update (fixed batch and noise)."""
    import sb3_aerr.sac.sac as sac_module
    from sb3_aerr.common.losses import sac_critic_loss as original

    norms: list[float] = []

    def recording(*args, **kwargs):
        loss = original(*args, **kwargs)
        params = list(model.policy.aerr.posterior.parameters())
        grads = th.autograd.grad(loss, params, retain_graph=True, allow_unused=True)  # log_std: not read by SAC
        norms.append(float(th.sqrt(sum(g.pow(2).sum() for g in grads if g is not None))))
        return loss

    monkeypatch.setattr(sac_module, "sac_critic_loss", recording)
    th.manual_seed(1)
    np.random.seed(1)
    model.train(gradient_steps=1, batch_size=32)
    return norms[0]


def test_critic_encoder_weight_scales_the_critics_gradient_into_the_encoder(tmp_path, monkeypatch):
    model = model_with(critic_trains_encoder=True)
    model.save(tmp_path / "m")
    model.save_replay_buffer(tmp_path / "buffer")
    norms = {}
    for weight in (1.0, 10.0):
        copy = SAC.load(tmp_path / "m", device="cpu")
        copy.load_replay_buffer(tmp_path / "buffer")
        copy.policy.critic_encoder_weight = weight
        copy.set_logger(configure(None, []))
        norms[weight] = _critic_gradient_on_the_posterior(copy, monkeypatch)
    assert norms[1.0] > 0
    assert norms[10.0] == pytest.approx(10 * norms[1.0], rel=1e-4)


def test_critic_encoder_weight_is_saved_and_checked(tmp_path):
    from sb3_aerr.common.losses import scale_gradient

    x = th.tensor([1.0, -2.0], requires_grad=True)
    y = scale_gradient(x, 3.0)
    y.sum().backward()
    assert th.equal(y.detach(), x.detach()) and th.equal(x.grad, th.full((2,), 3.0))
    model = model_with(critic_trains_encoder=True, critic_encoder_weight=1000.0)
    model.save(tmp_path / "m")
    assert SAC.load(tmp_path / "m", device="cpu").policy.critic_encoder_weight == 1000.0
    with pytest.raises(ValueError, match="only has with critic_trains_encoder=True"):
        model_with(critic_encoder_weight=10.0)
    with pytest.raises(ValueError, match="critic_encoder_weight must be a finite number >= 0"):
        model_with(critic_trains_encoder=True, critic_encoder_weight=-1.0)
