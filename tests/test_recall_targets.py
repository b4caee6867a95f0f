"""Past-observation targets (``obs_lags``) and the linear skip paths (``linear_skip``) of the AERR model."""

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from gymnasium import spaces

from sb3_aerr import SAC, AERRReplayBuffer
from sb3_aerr.common.losses import aerr_loss, gaussian_nll, lag_nll
from sb3_aerr.common.torch_layers import AERRModel, GaussianHead, validate_obs_lags
from sb3_aerr.common.type_aliases import AERRDecoded, AERRForward, DiagGaussian
from tests.test_no_bptt import assert_graph_reaches_parameters_only

OBS_SPACE = spaces.Box(-1000, 1000, (2,), np.float32)
ACT_SPACE = spaces.Box(-1, 1, (1,), np.float32)


def recall_buffer() -> AERRReplayBuffer:
    """One env, 6 rows, lags (1, 2, 4), obs_lags (1, 2); obs at add k is (k, -k); an episode ends at k = 3."""
    buffer = AERRReplayBuffer(6, OBS_SPACE, ACT_SPACE, latent_dim=1, lags=(1, 2, 4), obs_lags=(1, 2), device="cpu")
    for k in range(8):
        buffer.stage_latents(np.array([[float(k)]], dtype=np.float32))
        obs = np.array([[k, -k]], dtype=np.float32)
        buffer.add(obs, obs + 1, np.zeros((1, 1)), np.zeros(1), np.array([k == 3]), [{}])
    return buffer  # rows hold k = [6, 7, 2, 3, 4, 5]; k = 4 starts the second episode


def test_samples_carry_the_past_observations_of_the_same_episode():
    buffer = recall_buffer()
    s = buffer.get_steps(np.array([0, 4, 3]), np.array([0, 0, 0]))  # k = 6, 4 (episode start), 3
    assert s.past_observations is not None and s.past_observations_known is not None
    assert s.past_observations.shape == (3, 2, 2)
    np.testing.assert_array_equal(s.past_observations[0].numpy(), [[5, -5], [4, -4]])  # O_{t-1}, O_{t-2}
    np.testing.assert_array_equal(s.past_observations_known.numpy(), [[1, 1], [0, 0], [1, 0]])
    np.testing.assert_array_equal(s.past_observations[1].numpy(), 0)  # before the episode start: no target
    np.testing.assert_array_equal(s.past_observations[2, 0].numpy(), [2, -2])  # k = 1 was overwritten
    assert not s.past_observations.requires_grad  # data, as the context is: no BPTT


def test_no_obs_lags_no_past_observations():
    buffer = AERRReplayBuffer(6, OBS_SPACE, ACT_SPACE, latent_dim=1, lags=(1, 2), device="cpu")
    buffer.stage_latents(np.zeros((1, 1), dtype=np.float32))
    buffer.add(np.zeros((1, 2)), np.ones((1, 2)), np.zeros((1, 1)), np.zeros(1), np.array([True]), [{}])
    assert buffer.get_steps(np.array([0]), np.array([0])).past_observations is None


@pytest.mark.parametrize(
    ("obs_lags", "space", "match"),
    [
        ((3,), OBS_SPACE, "subset of lags"),
        ((2, 1), OBS_SPACE, "strictly increasing"),
        ((1.0,), OBS_SPACE, "integers"),
        ((1,), spaces.Box(0, 1, (1, 36, 36), np.float32), "vector Box parts and uint8 images"),
        ((1,), spaces.Discrete(3), "vector Box parts and uint8 images"),
    ],
)
def test_bad_obs_lags_are_refused(obs_lags, space, match):
    with pytest.raises(ValueError, match=match):
        validate_obs_lags(obs_lags, (1, 2), space)


def test_policy_refuses_obs_lags_outside_the_lags_and_saves_its_settings(tmp_path):
    with pytest.raises(ValueError, match="subset of lags"):
        SAC("AERRPolicy", "Pendulum-P-v0", buffer_size=500, policy_kwargs=dict(lags=(1, 2), obs_lags=(4,)))
    with pytest.raises(ValueError, match="linear_skip"):
        SAC("AERRPolicy", "Pendulum-P-v0", buffer_size=500, policy_kwargs=dict(linear_skip="no"))
    kwargs = dict(latent_dim=4, lags=(1, 2), obs_lags=(1, 2), linear_skip=True, likelihood="calibrated_dims")
    model = SAC("AERRPolicy", "Pendulum-P-v0", buffer_size=500, learning_starts=20, policy_kwargs=kwargs, seed=0)
    assert model.replay_buffer.obs_lags == (1, 2)
    model.learn(60)
    logged = model.logger.name_to_value
    assert {"aerr/recall_obs_1", "aerr/recall_obs_2", "aerr/recall_obs", "aerr/mse_recall"} <= set(logged)
    assert model.policy.aerr.recall_head.weight.grad is not None
    model.save(tmp_path / "recall")
    loaded = SAC.load(tmp_path / "recall", device="cpu")
    assert loaded.policy.aerr.obs_lags == (1, 2) and loaded.policy.aerr.linear_skip
    obs = np.zeros((1, 2), dtype=np.float32)
    np.testing.assert_allclose(loaded.predict(obs, deterministic=True)[0], model.predict(obs, deterministic=True)[0])


def loss_inputs(batch: int, latent_dim: int) -> dict:
    """The other inputs of ``aerr_loss``: one lag, zero actions, known zero context, no KL."""
    return dict(
        prev_actions=th.zeros(batch, 1),
        firsts=th.zeros(batch, 1),
        context=th.zeros(batch, 1, latent_dim),
        context_known=th.ones(batch, 1),
        lags=(1,),
        betas={},
    )


def test_recall_term_is_the_lag_nll_of_the_past_observations():
    batch, latent_dim = 3, 2
    targets = th.tensor([[[1.0, 2.0]], [[0.0, 1.0]], [[5.0, 5.0]]])  # [B, Lo=1, O=2]
    recalled = targets + th.tensor([[[0.1, 0.0]], [[0.0, -0.2]], [[9.0, 9.0]]])
    known = th.tensor([[1.0], [1.0], [0.0]])  # the third is before the episode start
    decoded = AERRDecoded(
        {"obs": th.zeros(batch, 2)}, th.zeros(batch, 1), th.zeros(batch, 1), th.zeros(batch, 1, latent_dim), recalled
    )
    posterior = DiagGaussian(th.zeros(batch, latent_dim), th.zeros(batch, latent_dim))
    forward = AERRForward({"obs": th.zeros(batch, 2)}, th.zeros(batch, 2), posterior, th.zeros(batch, 2), decoded, {})
    common = loss_inputs(batch, latent_dim)
    for likelihood in ("unit", "calibrated_dims"):
        terms = aerr_loss(
            forward, **common, likelihood=likelihood, past_observations=targets, past_known=known, obs_lags=(1,)
        )
        expected = lag_nll((recalled - targets).pow(2), likelihood, known).mean()  # type: ignore[arg-type]
        th.testing.assert_close(terms["recall_obs_1"], expected)
        without = aerr_loss(forward, **common, likelihood=likelihood)
        th.testing.assert_close(terms["loss"] - without["loss"], expected)
    assert float(
        aerr_loss(forward, **common, past_observations=targets, past_known=known, obs_lags=(1,))["recall_obs"]
    ) == (pytest.approx(0.5 * (0.01 + 0.04) / 3))  # the unknown third sample counts 0
    with pytest.raises(ValueError, match="past observations"):
        aerr_loss(forward, **common, obs_lags=(1,))


def test_linear_skip_starts_at_zero_and_can_copy_exactly():
    th.manual_seed(0)
    plain, skipped = GaussianHead(3, [8], 2), GaussianHead(3, [8], 2, linear_skip=True)
    skipped.net.load_state_dict(plain.net.state_dict())
    inputs = th.randn(5, 3)
    th.testing.assert_close(skipped(inputs).mean, plain(inputs).mean)  # the skip is zero at first
    with th.no_grad():  # an MLP of zero output plus the skip copies inputs 0 and 2 exactly
        skipped.net[-1].weight.zero_()
        skipped.net[-1].bias.zero_()
        skipped.skip.weight.copy_(th.tensor([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]))
    th.testing.assert_close(skipped(inputs).mean, inputs[:, [0, 2]])
    th.testing.assert_close(skipped.mean(inputs), inputs[:, [0, 2]])


def test_model_skips_reach_every_vector_head():
    env = gym.make("Pendulum-P-v0")
    model = AERRModel(
        env.observation_space,
        env.action_space,
        _flatten(env.observation_space),
        latent_dim=4,
        lags=(1, 2),
        priors=("unconditional", "forward", "associative"),
        linear_skip=True,
        obs_lags=(1,),
    )
    assert set(model.decoder_skips) == {"obs_obs", "action", "lags", "recall"}
    assert model.posterior.skip is not None and model.forward_prior_net.skip is not None
    assert model.associative_prior_net.skip is not None
    decoded = model.decode(th.randn(3, 4))
    assert decoded.past_observations is not None and decoded.past_observations.shape == (3, 1, 2)


def _flatten(space: spaces.Space):
    from stable_baselines3.common.torch_layers import FlattenExtractor

    return FlattenExtractor(space)


IMAGE_SPACE = spaces.Box(0, 255, (1, 36, 36), np.uint8)


def image_recall_buffer() -> AERRReplayBuffer:
    """One env, 40 rows, lags (1, 2, 4), obs_lags (2, 4); the frame of add k is filled with k; one episode."""
    buffer = AERRReplayBuffer(40, IMAGE_SPACE, ACT_SPACE, latent_dim=1, lags=(1, 2, 4), obs_lags=(2, 4), device="cpu")
    for k in range(10):
        buffer.stage_latents(np.zeros((1, 1), dtype=np.float32))
        frame = np.full((1, 1, 36, 36), k, dtype=np.uint8)
        buffer.add(frame, frame + 1, np.zeros((1, 1)), np.zeros(1), np.array([k == 9]), [{}])
    return buffer


def test_image_samples_carry_one_stored_past_frame_a_sample():
    buffer = image_recall_buffer()
    np.random.seed(0)
    rows = np.repeat(np.array([0, 1, 3, 8]), 50)  # t = 0 (no past frame), 1 (none: lag 2 > t), 3 (lag 2 only), 8
    s = buffer.get_steps(rows, np.zeros_like(rows))
    assert s.past_observations is None  # no vector part
    assert s.past_images is not None and s.past_image_lags is not None and s.past_images_known is not None
    frames = s.past_images["obs"]
    assert frames.shape == (len(rows), 1, 36, 36) and frames.dtype == th.uint8 and not frames.requires_grad
    lags = np.array((2, 4))[s.past_image_lags.numpy()]
    known = s.past_images_known.numpy()
    np.testing.assert_array_equal(known, rows >= 2)
    drawn = known == 1
    np.testing.assert_array_equal(frames[:, 0, 0, 0].numpy()[drawn], (rows - lags)[drawn])  # the frame of t - k
    np.testing.assert_array_equal(frames.numpy()[~drawn], 0)
    np.testing.assert_array_equal(lags[rows == 3], 2)  # only lag 2 is stored at t = 3
    assert set(lags[rows == 8]) == {2, 4}  # both drawn at t = 8


def test_recall_image_term_is_the_calibrated_nll_of_the_drawn_frame():
    batch, latent_dim = 3, 2
    target = th.rand(batch, 1, 4, 4)
    recalled = target + 0.1 * th.randn(batch, 1, 4, 4)
    known = th.tensor([1.0, 1.0, 0.0])
    decoded = AERRDecoded(
        {"obs": th.zeros(batch, 1, 4, 4)}, th.zeros(batch, 1), th.zeros(batch, 1), th.zeros(batch, 1, 2)
    )
    posterior = DiagGaussian(th.zeros(batch, latent_dim), th.zeros(batch, latent_dim))
    parts = {"obs": th.zeros(batch, 1, 4, 4)}
    forward = AERRForward(parts, th.zeros(batch, 2), posterior, th.zeros(batch, 2), decoded, {}, {"obs": recalled})
    common = loss_inputs(batch, latent_dim)
    terms = aerr_loss(
        forward, **common, likelihood="calibrated_dims", past_images={"obs": target}, past_images_known=known
    )
    error = (recalled - target).pow(2)
    expected = gaussian_nll(error, "calibrated", known).mean()  # one shared variance for the image
    th.testing.assert_close(terms["recall_image"], expected)
    th.testing.assert_close(terms["mse_recall_image"], error[:2].mean())  # the unknown third is left out
    plain = AERRForward(parts, th.zeros(batch, 2), posterior, th.zeros(batch, 2), decoded, {})
    without = aerr_loss(plain, **common, likelihood="calibrated_dims")
    th.testing.assert_close(terms["loss"] - without["loss"], expected)
    with pytest.raises(ValueError, match="past_images"):
        aerr_loss(forward, **common)


def image_recall_model(**overrides) -> AERRModel:
    """A tiny image model with lags (1, 2, 4) that recalls the frames 2 and 4 steps back; ``overrides``: more kwargs."""
    from sb3_aerr.common.torch_layers import AERRCnnExtractor

    th.manual_seed(0)
    return AERRModel(
        IMAGE_SPACE,
        ACT_SPACE,
        AERRCnnExtractor(IMAGE_SPACE, features_dim=16, channels=(4, 4, 4, 4)),
        latent_dim=3,
        lags=(1, 2, 4),
        priors=("unconditional",),
        encoder_net_arch=(8,),
        decoder_net_arch=(8,),
        image_channels=(4, 4, 4, 4),
        **{"obs_lags": (2, 4), **overrides},
    )


def test_image_recall_decodes_the_lag_heads_latent_and_trains_it_without_bptt():
    model = image_recall_model()
    assert model.recall_image_keys == ("obs",) and model.recall_dim == 0 and not hasattr(model, "recall_head")
    model.eval()  # no sampling noise in what we compare; the decoder is deterministic either way
    obs = th.randint(0, 256, (2, 1, 36, 36), dtype=th.uint8)
    context = th.randn(2, 3, 3)
    out = model(obs, th.zeros(2, 1), th.zeros(2, 1), context, th.ones(2, 3), th.tensor([0, 1]))
    assert out.recalled_images is not None
    lag_latents = th.stack([out.decoded.lags[0, 1], out.decoded.lags[1, 2]])  # Z_{t-2} of sample 0, Z_{t-4} of 1
    th.testing.assert_close(out.recalled_images["obs"], model.decode_images(lag_latents)["obs"])
    assert_graph_reaches_parameters_only(out.recalled_images["obs"], model)  # the context stays data: no BPTT
    out.recalled_images["obs"].sum().backward()
    assert model.lag_head.weight.grad is not None and model.lag_head.weight.grad.abs().sum() > 0
    assert model.trunk.linear[0].weight.grad is not None and model.trunk.linear[0].weight.grad.abs().sum() > 0
    assert model(obs, th.zeros(2, 1), th.zeros(2, 1), context, th.ones(2, 3)).recalled_images is None


def test_image_obs_lags_train_and_log_the_recall_term():
    from tests.test_settings import tiny_image_model

    model = tiny_image_model(obs_lags="lags", likelihood="calibrated_dims")
    model.learn(60)
    values = model.logger.name_to_value
    assert "aerr/recall_image" in values and np.isfinite(values["aerr/mse_recall_image"])


def test_image_recall_of_a_batch_prefix_decodes_those_samples_only():
    model = image_recall_model().eval()
    obs = th.randint(0, 256, (3, 1, 36, 36), dtype=th.uint8)
    out = model(obs, th.zeros(3, 1), th.zeros(3, 1), th.randn(3, 3, 3), th.ones(3, 3), th.tensor([1]))
    assert out.recalled_images is not None and out.recalled_images["obs"].shape == (1, 1, 36, 36)
    th.testing.assert_close(out.recalled_images["obs"], model.decode_images(out.decoded.lags[:1, 2])["obs"])
    with pytest.raises(AssertionError, match=r"torch.Size\(\[4\]\)"):  # more steps than samples
        model(obs, th.zeros(3, 1), th.zeros(3, 1), th.randn(3, 3, 3), th.ones(3, 3), th.zeros(4, dtype=th.long))


@pytest.mark.parametrize(("fraction", "decoded"), [(1.0, 8), (0.25, 2), (0.01, 1)])
def test_recall_fraction_sets_how_many_past_frames_an_update_decodes(fraction, decoded, tmp_path):
    from tests.test_settings import tiny_image_model

    model = tiny_image_model(obs_lags="lags", likelihood="calibrated_dims", recall_fraction=fraction)
    model.learn(30)  # the warm-up fills the buffer
    sizes = []
    heads = model.policy.aerr.observation_heads["obs"]
    hook = heads.register_forward_hook(lambda module, inputs, output: sizes.append(len(output)))
    model.train(1, batch_size=8)
    hook.remove()
    assert sorted(sizes) == sorted([8, decoded])  # the current frames, then the recalled ones
    assert np.isfinite(model.logger.name_to_value["aerr/recall_image"])
    model.save(tmp_path / "m")
    assert SAC.load(tmp_path / "m", device="cpu").policy.recall_fraction == fraction


@pytest.mark.parametrize("bad", [0, 0.0, -0.5, 1.5, float("nan"), True, "0.5", None])
def test_bad_recall_fraction_is_refused(bad):
    from tests.test_settings import tiny_image_model

    with pytest.raises(ValueError, match="recall_fraction"):
        tiny_image_model(obs_lags="lags", recall_fraction=bad)


def test_recall_fraction_without_past_frames_to_recall_is_refused():
    from tests.test_settings import tiny_image_model

    with pytest.raises(ValueError, match="recall_fraction=0.5 thins the recall of past image frames"):
        tiny_image_model(obs_lags=(), recall_fraction=0.5)
