"""Predictive targets of the AERR model: the reward head and the one-step prediction of ``O_{t+1}``."""

from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3.common.torch_layers import FlattenExtractor

from sb3_aerr import SAC
from sb3_aerr.bench.tasks import CountingImageEnv
from sb3_aerr.common.losses import aerr_loss, gaussian_nll
from sb3_aerr.common.torch_layers import AERRModel
from sb3_aerr.sac.sac import AERR_SAVE_FORMAT
from tests.test_no_bptt import assert_graph_reaches_parameters_only

OBS_SPACE = spaces.Box(-10, 10, (2,), np.float32)
ACT_SPACE = spaces.Box(-1, 1, (1,), np.float32)
SMALL = dict(
    latent_dim=4, lags=(1, 2), encoder_net_arch=[16], decoder_net_arch=[16], prior_net_arch=[16], net_arch=[16]
)


def small_model(**kwargs) -> AERRModel:
    return AERRModel(
        OBS_SPACE,
        ACT_SPACE,
        FlattenExtractor(OBS_SPACE),
        latent_dim=4,
        lags=(1, 2),
        priors=("unconditional", "forward", "associative"),
        encoder_net_arch=(16,),
        decoder_net_arch=(16,),
        prior_net_arch=(16,),
        **kwargs,
    )


def batch(size: int = 8) -> dict[str, th.Tensor]:
    gen = th.Generator().manual_seed(0)
    return dict(
        observations=th.randn(size, 2, generator=gen),
        prev_actions=th.rand(size, 1, generator=gen) * 2 - 1,
        firsts=th.zeros(size, 1),
        context=th.randn(size, 2, 4, generator=gen),
        context_mask=th.ones(size, 2),
    )


def loss_inputs(data: dict[str, th.Tensor], likelihood: str) -> dict:
    """The arguments of aerr_loss besides the model's output, for a batch()."""
    return dict(
        prev_actions=data["prev_actions"],
        firsts=data["firsts"],
        context=data["context"],
        context_known=data["context_mask"],
        lags=(1, 2),
        betas={"unconditional": 0.01},
        likelihood=likelihood,
    )


def test_the_heads_exist_only_when_asked_and_compute_their_means():
    data = batch()
    actions = th.rand(8, 1) * 2 - 1
    plain = small_model()
    out = plain(**data, actions=actions)
    assert plain.reward_head is None and out.rewards is None and out.predicted_observations is None

    model = small_model(reward_head=True, predict_next=True)
    out = model(**data, actions=actions)
    assert out.rewards is not None and out.rewards.shape == (8, 1)
    th.testing.assert_close(out.rewards, model.reward_head(th.cat([out.latents, actions], dim=1)))
    assert out.predicted_observations is not None
    # O_{t+1} is the decoded forward-prior mean of Z_{t+1} given (Z_t, A_t), Z_t the posterior sample
    next_latents = model.forward_prior(out.latents, th.ones(8, 1), actions).mean
    th.testing.assert_close(out.predicted_observations["obs"], model.decode(next_latents).observations["obs"])
    assert model(**data).rewards is None  # without A_t the heads do not run


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(reward_uses_obs=True), "reward_uses_obs=True shapes the reward head"),
        (dict(conv_dtype="auto"), "conv_dtype='auto' sets the precision of image convolutions"),
    ],
)
def test_settings_that_would_do_nothing_are_refused(kwargs, match):
    with pytest.raises(ValueError, match=match):
        small_model(**kwargs)  # no reward head; a vector observation


def test_the_reward_head_can_read_the_observation():
    data = batch()
    actions = th.rand(8, 1) * 2 - 1
    model = small_model(reward_head=True, reward_uses_obs=True)
    out = model(**data, actions=actions)
    assert out.rewards is not None
    # p(R_t | Z_t, O_t, A_t): the trunk features of O_t (here the flat observation) beside Z_t and A_t
    th.testing.assert_close(out.features, data["observations"])
    th.testing.assert_close(out.rewards, model.reward_head(th.cat([out.latents, out.features, actions], dim=1)))
    # The observation reaches the reward even where the latent does not change.
    shifted = dict(data, observations=data["observations"] + 1.0)
    inputs = [out.latents, model(**shifted, actions=actions).features, actions]
    assert not th.allclose(model.reward_head(th.cat(inputs, dim=1)), out.rewards)


def test_the_reward_variance_floor_stops_paying_for_precision():
    data = batch()
    actions = th.rand(8, 1)
    model = small_model(reward_head=True)
    with th.no_grad():
        model.reward_head[-1].weight.mul_(1000.0)  # predictions of a wide spread
    out = model(**data, actions=actions)
    assert out.rewards is not None
    common = loss_inputs(data, "calibrated_dims")
    # Rewards the head nearly predicts: an error of 0.01 on each
    rewards = out.rewards.detach() + th.where(th.arange(8) % 2 == 0, 0.01, -0.01).view(8, 1)
    error = (out.rewards - rewards).pow(2)  # [8, 1], 1e-4 each
    floor = 0.5 * rewards.var(correction=0)
    assert floor > 100 * error.mean()  # the rewards spread far wider than the error
    plain = aerr_loss(out, **common, rewards=rewards)["recon_reward"]
    th.testing.assert_close(plain, gaussian_nll(error, "calibrated_dims").mean())
    floored = aerr_loss(out, **common, rewards=rewards, reward_variance_floor=0.5)["recon_reward"]
    th.testing.assert_close(floored, (0.5 * (error / floor + floor.log())).mean())  # the floor's variance
    # Below the floor the gradient is the unit one divided by the floor, not by the (tiny) error.
    grad_plain = th.autograd.grad(plain, out.rewards, retain_graph=True)[0]
    grad_floored = th.autograd.grad(floored, out.rewards, retain_graph=True)[0]
    assert grad_floored.abs().max() < grad_plain.abs().max() / 100
    # A floor under the error changes nothing.
    tiny = aerr_loss(out, **common, rewards=rewards, reward_variance_floor=1e-9)["recon_reward"]
    th.testing.assert_close(tiny, plain)


@pytest.mark.parametrize("likelihood", ["unit", "calibrated_dims"])
def test_loss_terms_are_the_likelihoods_of_the_targets_and_weighted_into_the_total(likelihood):
    data = batch()
    actions, rewards, next_obs = th.rand(8, 1), th.randn(8, 1), th.randn(8, 2)
    model = small_model(reward_head=True, predict_next=True)
    out = model(**data, actions=actions)
    common = loss_inputs(data, likelihood)
    terms = aerr_loss(out, **common, rewards=rewards, next_observations={"obs": next_obs})
    assert out.rewards is not None and out.predicted_observations is not None
    expected_reward = gaussian_nll((out.rewards - rewards).pow(2), likelihood).mean()
    expected_predict = gaussian_nll((out.predicted_observations["obs"] - next_obs).pow(2), likelihood).mean()
    th.testing.assert_close(terms["recon_reward"], expected_reward)
    th.testing.assert_close(terms["predict_obs"], expected_predict)
    weighted = aerr_loss(
        out, **common, rewards=rewards, reward_weight=3.0, next_observations={"obs": next_obs}, predict_weight=0.5
    )
    th.testing.assert_close(weighted["loss"] - terms["loss"], 2.0 * expected_reward - 0.5 * expected_predict)
    if likelihood != "unit":
        th.testing.assert_close(terms["mse_reward"], (out.rewards - rewards).pow(2).mean().detach())
    with pytest.raises(ValueError, match="no rewards"):
        aerr_loss(out, **common, next_observations={"obs": next_obs})
    with pytest.raises(ValueError, match="no next observations"):
        aerr_loss(out, **common, rewards=rewards)


def test_the_prediction_trains_the_encoder_and_the_forward_prior_but_not_through_time():
    data = batch()
    model = small_model(predict_next=True)
    out = model(**data, actions=th.rand(8, 1))
    assert out.predicted_observations is not None
    assert_graph_reaches_parameters_only(out.predicted_observations["obs"], model)  # replay data: no BPTT
    out.predicted_observations["obs"].sum().backward()
    assert model.posterior.net[0].weight.grad is not None and model.posterior.net[0].weight.grad.abs().sum() > 0
    assert model.forward_prior_net.net[0].weight.grad.abs().sum() > 0


def test_bad_settings_are_refused():
    with pytest.raises(ValueError, match="needs 'forward' in priors and forward_uses_action=True"):
        small_model(predict_next=True, forward_uses_action=False)
    with pytest.raises(ValueError, match="reward_loss_weight"):
        SAC("AERRPolicy", gym.make("Pendulum-v1"), policy_kwargs=dict(reward_loss_weight=-1.0), device="cpu")
    with pytest.raises(ValueError, match="predict_loss_weight"):
        SAC("AERRPolicy", gym.make("Pendulum-v1"), policy_kwargs=dict(predict_loss_weight=float("nan")), device="cpu")
    with pytest.raises(ValueError, match="reward_uses_obs must be True or False"):
        SAC("AERRPolicy", gym.make("Pendulum-v1"), policy_kwargs=dict(reward_uses_obs="yes"), device="cpu")
    for steps in (-1, 2.5, True):
        with pytest.raises(ValueError, match="reward_warmup_steps must be an integer >= 0"):
            SAC("AERRPolicy", gym.make("Pendulum-v1"), policy_kwargs=dict(reward_warmup_steps=steps), device="cpu")
    for floor in (-0.1, 1.0, float("nan"), True):
        with pytest.raises(ValueError, match="reward_variance_floor must be a number in"):
            SAC("AERRPolicy", gym.make("Pendulum-v1"), policy_kwargs=dict(reward_variance_floor=floor), device="cpu")
    with pytest.raises(ValueError, match="needs 'forward' in priors"):
        SAC(
            "AERRPolicy",
            gym.make("Pendulum-v1"),
            policy_kwargs=dict(predict_loss_weight=1.0, priors=("unconditional",)),
            device="cpu",
        )
    with pytest.raises(ValueError, match="vector parts"):
        SAC(
            "AERRPolicy",
            CountingImageEnv(),
            buffer_size=100,
            policy_kwargs=dict(
                predict_loss_weight=1.0,
                features_extractor_kwargs=dict(features_dim=16, channels=(4, 4, 4)),
                image_channels=(4, 4, 4),
                **SMALL,
            ),
            device="cpu",
        )


def test_the_reward_weight_warms_up_over_env_steps(monkeypatch):
    policy_kwargs = dict(SMALL, reward_loss_weight=8.0, reward_warmup_steps=200)
    model = SAC("AERRPolicy", gym.make("Pendulum-v1"), learning_starts=50, batch_size=16, policy_kwargs=policy_kwargs)
    policy = model.policy
    assert [policy.reward_warmup(t) for t in (0, 50, 100, 200, 10_000)] == [0.0, 0.25, 0.5, 1.0, 1.0]
    seen = []
    real_loss = aerr_loss

    def recording_loss(*args, **kwargs):
        seen.append((model.num_timesteps, kwargs["reward_weight"]))
        return real_loss(*args, **kwargs)

    monkeypatch.setattr("sb3_aerr.sac.sac.aerr_loss", recording_loss)
    model.learn(300)
    assert seen and all(weight == pytest.approx(8.0 * min(1.0, t / 200)) for t, weight in seen)
    assert seen[0][1] < 4.0 and seen[-1][1] == 8.0
    assert model.logger.name_to_value["aerr/reward_weight"] == 8.0
    # Without a warm-up the weight is the full one from the start.
    kwargs = dict(SMALL, reward_loss_weight=8.0, reward_warmup_steps=0)
    assert SAC("AERRPolicy", gym.make("Pendulum-v1"), policy_kwargs=kwargs).policy.reward_warmup(0) == 1.0


def test_sac_learns_the_reward_and_the_next_observation_and_logs_them():
    model = SAC(
        "AERRPolicy",
        gym.make("Pendulum-v1"),
        learning_starts=100,
        batch_size=64,
        policy_kwargs=dict(reward_loss_weight=1.0, predict_loss_weight=1.0),
        seed=0,
        device="cpu",
    )
    model.learn(101)  # fills the buffer with warm-up steps, one update
    names = ("mse_reward", "mse_predict")
    model.train(gradient_steps=100, batch_size=64)
    first = {name: model.logger.name_to_value[f"aerr/{name}"] for name in names}
    model.train(gradient_steps=300, batch_size=64)
    model.train(gradient_steps=50, batch_size=64)
    last = {name: model.logger.name_to_value[f"aerr/{name}"] for name in names}
    # Measured: the reward error 12.7 -> 0.6, the prediction's 4.0 -> 0.06 (Pendulum's reward spans 16).
    assert last["mse_reward"] < first["mse_reward"] / 5 and last["mse_predict"] < first["mse_predict"] / 5


def as_older_format(
    saved: Path, out: Path, save_format: int, missing: tuple[str, ...], buffer_missing: tuple[str, ...] = ()
) -> Path:
    """
    Rewrite a saved model as a file of an older AERR save format: its number, without the given policy
    kwargs (and replay buffer kwargs).
    """
    from stable_baselines3.common.save_util import load_from_zip_file, save_to_zip_file

    data, params, variables = load_from_zip_file(saved)
    assert data is not None
    data["aerr_save_format"] = save_format
    for key in missing:
        data["policy_kwargs"].pop(key)
    for key in buffer_missing:
        data["replay_buffer_kwargs"].pop(key)
    save_to_zip_file(out, data=data, params=params, pytorch_variables=variables)
    return out


def test_files_saved_before_the_predictive_targets_load_without_them(tmp_path, monkeypatch):
    from sb3_aerr.sac import policies

    new = SAC("AERRPolicy", gym.make("Pendulum-v1"), buffer_size=200, device="cpu", policy_kwargs=dict(SMALL))
    assert new.policy_kwargs["reward_loss_weight"] == policies.VECTOR_DEFAULTS["reward_loss_weight"] == 30.0
    # A format-1 file: built without the heads, and the two weights absent from its policy_kwargs,
    # which then meant no heads, whatever a later version's defaults are.
    kwargs = dict(SMALL, reward_loss_weight=0.0, predict_loss_weight=0.0)
    old = SAC("AERRPolicy", gym.make("Pendulum-v1"), buffer_size=200, device="cpu", policy_kwargs=kwargs)
    old.save(tmp_path / "old.zip")
    as_older_format(tmp_path / "old.zip", tmp_path / "format1.zip", 1, ("reward_loss_weight", "predict_loss_weight"))
    monkeypatch.setitem(policies.VECTOR_DEFAULTS, "predict_loss_weight", 1.0)
    loaded = SAC.load(tmp_path / "format1.zip", device="cpu")
    assert loaded.policy.aerr.reward_head is None and not loaded.policy.aerr.predict_next
    assert loaded.policy.loss_weights["reward_loss_weight"] == 0.0
    for a, b in zip(loaded.policy.parameters(), old.policy.parameters(), strict=True):
        assert th.equal(a, b)
    loaded.save(tmp_path / "again.zip")  # saved again, it records the two weights
    assert SAC.load(tmp_path / "again.zip", device="cpu").policy_kwargs["reward_loss_weight"] == 0.0


def test_files_saved_before_the_reward_warmup_load_without_it(tmp_path):
    new = SAC("AERRPolicy", gym.make("Pendulum-v1"), buffer_size=200, device="cpu", policy_kwargs=dict(SMALL))
    assert new.policy_kwargs["reward_warmup_steps"] == 10_000 and new.aerr_save_format == AERR_SAVE_FORMAT
    # A format-2 file: the full reward weight from the first step, no warm-up key in its policy_kwargs.
    old = SAC("AERRPolicy", gym.make("Pendulum-v1"), buffer_size=200, device="cpu", policy_kwargs=dict(SMALL))
    old.save(tmp_path / "old.zip")
    as_older_format(tmp_path / "old.zip", tmp_path / "format2.zip", 2, ("reward_warmup_steps",))
    loaded = SAC.load(tmp_path / "format2.zip", device="cpu")
    assert loaded.policy.reward_warmup_steps == 0 and loaded.policy.reward_warmup(0) == 1.0
    loaded.save(tmp_path / "again.zip")  # saved again, it records the warm-up it was built with
    assert SAC.load(tmp_path / "again.zip", device="cpu").policy_kwargs["reward_warmup_steps"] == 0


def test_files_saved_before_posterior_norm_load_without_it(tmp_path, monkeypatch):
    from sb3_aerr.sac import policies

    old = SAC("AERRPolicy", gym.make("Pendulum-v1"), buffer_size=200, device="cpu", policy_kwargs=dict(SMALL))
    assert old.policy_kwargs["posterior_norm"] == "none" and old.aerr_save_format == AERR_SAVE_FORMAT
    old.save(tmp_path / "old.zip")
    # A format-3 file: no posterior_norm key, built without the norm.
    as_older_format(tmp_path / "old.zip", tmp_path / "format3.zip", 3, ("posterior_norm",))
    monkeypatch.setitem(policies.VECTOR_DEFAULTS, "posterior_norm", "layer")  # a later version's default
    loaded = SAC.load(tmp_path / "format3.zip", device="cpu")
    assert not loaded.policy.aerr.posterior.mean_norm
    assert SAC.load(tmp_path / "old.zip", device="cpu").policy_kwargs["posterior_norm"] == "none"  # recorded
    # A new model under that default records it.
    assert SAC(
        "AERRPolicy", gym.make("Pendulum-v1"), buffer_size=200, device="cpu", policy_kwargs=dict(SMALL)
    ).policy.aerr.posterior.mean_norm
