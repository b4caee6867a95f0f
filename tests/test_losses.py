"""The AERR loss's observation term: plain squared error, and the intensity-balanced one (obs_balance)."""

import gymnasium as gym
import numpy as np
import pytest
import torch as th

import envs  # noqa: F401  (registers RoombaDock-v0)
from sb3_aerr import SAC, AERRPolicy
from sb3_aerr.bench.tasks import BitMemoryEnv
from sb3_aerr.common.losses import aerr_loss, intensity_balance_weights
from sb3_aerr.common.type_aliases import AERRDecoded, AERRForward, DiagGaussian

LAGS = (1, 2)


def dock_images(batch: int = 4) -> th.Tensor:
    """Grey frames (0.5) with a 2x2 black 'dock' in the corner: 4 of 64 pixels [B, 1, 8, 8]."""
    images = th.full((batch, 1, 8, 8), 0.5)
    images[:, :, :2, :2] = 0.0
    return images


def forward_for(targets: dict[str, th.Tensor], decoded: dict[str, th.Tensor], latent_dim: int = 3) -> AERRForward:
    batch = next(iter(targets.values())).shape[0]
    zeros = th.zeros(batch, latent_dim)
    out = AERRDecoded(decoded, th.zeros(batch, 1), th.zeros(batch, 1), th.zeros(batch, len(LAGS), latent_dim))
    return AERRForward(targets, zeros, DiagGaussian(zeros, zeros), zeros, out, {})


def loss_terms(forward: AERRForward, obs_balance: float) -> dict[str, th.Tensor]:
    batch = forward.latents.shape[0]
    return aerr_loss(
        forward,
        prev_actions=th.zeros(batch, 1),
        firsts=th.zeros(batch, 1),
        context=th.zeros(batch, len(LAGS), 3),
        context_known=th.ones(batch, len(LAGS)),
        lags=LAGS,
        betas={},
        obs_balance=obs_balance,
    )


def test_balance_weights_mean_one_and_rare_pixels_heavier():
    images = dock_images()
    weights = intensity_balance_weights(images, 0.5)
    assert weights.shape == images.shape and not weights.requires_grad
    th.testing.assert_close(weights.mean(), th.tensor(1.0))
    dock, grey = weights[:, :, :2, :2], weights[:, :, 2:, 2:]
    # shares 1/16 and 15/16: the weight ratio is (15/16 / 1/16) ** 0.5 = sqrt(15)
    th.testing.assert_close(dock.max() / grey.max(), th.tensor(15.0**0.5))
    assert th.all(intensity_balance_weights(images, 0.0) == 1.0)


def test_balance_exponent_one_gives_each_intensity_the_same_total_weight():
    images = dock_images()
    weights = intensity_balance_weights(images, 1.0)
    th.testing.assert_close(weights[images == 0.0].sum(), weights[images == 0.5].sum())


def test_plain_observation_term_is_half_the_summed_squared_error():
    targets = dock_images()
    decoded = th.full_like(targets, 0.5)  # the dock is missed: error 0.5 on 4 pixels per frame
    terms = loss_terms(forward_for({"obs": targets}, {"obs": decoded}), obs_balance=0.0)
    th.testing.assert_close(terms["recon_obs"], th.tensor(0.5 * 4 * 0.25))
    assert "recon_obs_plain" not in terms


def test_balanced_term_weighs_a_missed_dock_more_and_logs_the_plain_one():
    targets = dock_images()
    missed_dock = forward_for({"obs": targets}, {"obs": th.full_like(targets, 0.5)})
    missed_wall = targets.clone()
    missed_wall[:, :, 4:6, 4:6] = 0.0  # the same summed squared error, on 4 grey pixels
    plain = loss_terms(missed_dock, 0.0)["recon_obs"]
    balanced = loss_terms(missed_dock, 0.5)
    th.testing.assert_close(balanced["recon_obs_plain"], plain)
    assert balanced["recon_obs"] > 2 * plain
    on_wall = loss_terms(forward_for({"obs": targets}, {"obs": missed_wall}), 0.5)
    th.testing.assert_close(on_wall["recon_obs_plain"], plain)
    assert on_wall["recon_obs"] < plain


def test_balance_leaves_vector_parts_alone():
    targets = {"vec": th.zeros(4, 5)}
    forward = forward_for(targets, {"vec": th.ones(4, 5)})
    th.testing.assert_close(loss_terms(forward, 1.0)["recon_obs"], loss_terms(forward, 0.0)["recon_obs"])


@pytest.mark.parametrize("value", [-0.5, float("nan"), True])
def test_bad_obs_balance_is_refused(value):
    with pytest.raises(ValueError, match="obs_balance"):
        SAC(AERRPolicy, BitMemoryEnv(), policy_kwargs=dict(obs_balance=value), device="cpu")


def test_balanced_training_logs_both_terms_and_saves_the_setting(tmp_path):
    policy_kwargs = dict(
        latent_dim=8,
        lags=LAGS,
        encoder_net_arch=[16],
        decoder_net_arch=[16],
        prior_net_arch=[16],
        net_arch=[16],
        image_channels=(4, 4, 4),
        features_extractor_kwargs=dict(features_dim=16, channels=(4, 4, 4)),
        obs_balance=0.5,
    )
    env = gym.make("RoombaDock-v0", image_size=36)
    model = SAC(AERRPolicy, env, policy_kwargs=policy_kwargs, learning_starts=40, batch_size=8, seed=0, device="cpu")
    model.learn(60)
    logged = model.logger.name_to_value
    assert np.isfinite(logged["aerr/recon_obs"]) and np.isfinite(logged["aerr/recon_obs_plain"])
    assert logged["aerr/recon_obs"] != logged["aerr/recon_obs_plain"]  # the balance acted on the trained term
    model.save(tmp_path / "balanced")
    assert SAC.load(tmp_path / "balanced", device="cpu").policy.obs_balance == 0.5


def test_calibrated_likelihood_is_the_sigma_vae_optimum():
    from sb3_aerr.common.losses import MIN_CALIBRATED_VARIANCE, gaussian_nll

    error = th.tensor([[0.1, -0.3], [0.2, 0.0]])
    squared = error.pow(2)
    variance = squared.mean()
    expected = 0.5 * (squared.sum(1) / variance + 2 * variance.log())
    th.testing.assert_close(gaussian_nll(squared, "calibrated"), expected)
    th.testing.assert_close(gaussian_nll(squared, "unit"), 0.5 * squared.sum(1))
    # the gradient is the unit one divided by the variance (the variance itself is detached)
    prediction = th.zeros(2, 2, requires_grad=True)
    gaussian_nll((prediction - error).pow(2), "calibrated").sum().backward()
    th.testing.assert_close(prediction.grad, -error / variance)
    # a perfect reconstruction is floored, not infinite
    floored = gaussian_nll(th.zeros(2, 3), "calibrated")
    th.testing.assert_close(floored, th.full((2,), 0.5 * 3 * float(np.log(MIN_CALIBRATED_VARIANCE))))
    with pytest.raises(ValueError, match="likelihood"):
        gaussian_nll(squared, "laplace")  # type: ignore[arg-type]


def test_calibrated_lag_variance_ignores_unknown_targets():
    from sb3_aerr.common.losses import gaussian_nll

    squared = th.tensor([[0.04, 0.04], [100.0, 100.0]])  # the second target is unknown (overwritten)
    known = th.tensor([1.0, 0.0])
    nll = gaussian_nll(squared, "calibrated", known)
    th.testing.assert_close(nll, th.tensor([0.5 * (2 + 2 * np.log(0.04)), 0.0], dtype=th.float32))


def test_calibrated_terms_are_scale_free_and_logged():
    targets = dock_images()
    small_miss = forward_for({"obs": targets}, {"obs": targets + 0.01})
    large_miss = forward_for({"obs": targets}, {"obs": targets + 0.1})
    batch = targets.shape[0]
    kwargs = dict(
        prev_actions=th.zeros(batch, 1),
        firsts=th.zeros(batch, 1),
        context=th.zeros(batch, len(LAGS), 3),
        context_known=th.ones(batch, len(LAGS)),
        lags=LAGS,
        betas={},
        likelihood="calibrated",
    )
    small, large = aerr_loss(small_miss, **kwargs), aerr_loss(large_miss, **kwargs)
    # calibrated: the error's scale moves the term by 0.5 * N * log(100), not by a factor 100
    th.testing.assert_close(large["recon_obs"] - small["recon_obs"], th.tensor(0.5 * 64 * float(np.log(100.0))))
    th.testing.assert_close(small["mse_obs"], th.tensor(1e-4))
    assert {"mse_action", "mse_lags"} <= set(small)


def test_bad_likelihood_is_refused():
    with pytest.raises(ValueError, match="likelihood"):
        SAC(AERRPolicy, BitMemoryEnv(), policy_kwargs=dict(likelihood="laplace"), device="cpu")


@pytest.mark.parametrize("likelihood", ["unit", "calibrated", "calibrated_dims"])
def test_lag_nll_matches_the_per_lag_part_nll(likelihood):
    from sb3_aerr.common.losses import gaussian_nll, lag_nll

    generator = th.Generator().manual_seed(0)
    squared = th.rand(5, 3, 4, generator=generator) * th.tensor([0.01, 1.0, 3.0, 0.1])
    known = th.tensor([[1.0, 1, 0], [1, 0, 0], [1, 1, 1], [0, 1, 1], [1, 1, 1]])
    expected = th.stack([gaussian_nll(squared[:, i], likelihood, known[:, i]) for i in range(3)], dim=1)
    th.testing.assert_close(lag_nll(squared, likelihood, known), expected)
