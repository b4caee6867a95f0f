"""AERRPolicy settings: defaults by observation space, the latent the actor and critic read, conv precision."""

import contextlib
from collections.abc import Iterator
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import torch as th

from sb3_aerr import SAC, AERRPolicy
from sb3_aerr.bench.tasks import BitMemoryEnv, CountingImageEnv
from sb3_aerr.common.torch_layers import LatentExtractor, conv_autocast, native_bfloat16
from sb3_aerr.sac.policies import IMAGE_DEFAULTS, VECTOR_DEFAULTS, space_defaults

TINY_IMAGE = dict(
    latent_dim=8,
    lags=(1, 2),
    features_extractor_kwargs=dict(features_dim=16, channels=(4, 4, 4)),
    image_channels=(4, 4, 4),
    encoder_net_arch=[16],
    decoder_net_arch=[16],
    prior_net_arch=[16],
    net_arch=[8],
)


def tiny_image_model(**policy_kwargs) -> SAC:
    """A small AERR-SAC on the counting image task, ready to learn a few updates."""
    return SAC(
        AERRPolicy,
        CountingImageEnv(12),
        learning_starts=30,
        batch_size=8,
        policy_kwargs={**TINY_IMAGE, **policy_kwargs},
        seed=0,
        device="cpu",
    )


def test_defaults_depend_on_the_observation_space():
    image = gym.spaces.Box(0, 255, (1, 36, 36), np.uint8)
    vector = gym.spaces.Box(-1, 1, (3,), np.float32)
    assert space_defaults(image) == IMAGE_DEFAULTS
    assert space_defaults(vector) == VECTOR_DEFAULTS
    assert space_defaults(gym.spaces.Dict({"cam": image, "vec": vector})) == IMAGE_DEFAULTS
    assert IMAGE_DEFAULTS["latent_dim"] == 512 and IMAGE_DEFAULTS["lags"] == (1, 2, 4, 8, 16, 32)  # the paper


def test_vector_model_uses_the_vector_defaults_and_saves_them(tmp_path):
    model = SAC("AERRPolicy", "Pendulum-P-v0", buffer_size=500, device="cpu")
    policy = model.policy
    assert policy.latent_dim == VECTOR_DEFAULTS["latent_dim"] and policy.lags == VECTOR_DEFAULTS["lags"]
    assert model.replay_buffer.latent_dim == VECTOR_DEFAULTS["latent_dim"]
    assert tuple(model.replay_buffer.lags) == VECTOR_DEFAULTS["lags"]
    model.save(tmp_path / "vector")
    loaded = SAC.load(tmp_path / "vector", device="cpu")
    assert loaded.policy.latent_dim == VECTOR_DEFAULTS["latent_dim"]
    assert loaded.policy.aerr_kwargs["encoder_net_arch"] == VECTOR_DEFAULTS["encoder_net_arch"]


def test_objective_defaults_by_space():
    vector = SAC("AERRPolicy", "Pendulum-P-v0", buffer_size=500, device="cpu").policy
    assert vector.likelihood == "calibrated_dims" and vector.loss_weights["lag_loss_weight"] == 0.05
    assert vector.obs_lags == vector.lags == (1, 2, 4, 8) and vector.aerr.latent_bound == 10.0
    assert vector.loss_weights["reward_loss_weight"] == 30.0 and vector.aerr.reward_head is not None
    assert vector.reward_warmup_steps == 10_000 and vector.reward_warmup(5_000) == 0.5
    assert vector.loss_weights["predict_loss_weight"] == 0.0 and not vector.aerr.predict_next
    image = SAC("AERRPolicy", CountingImageEnv(), buffer_size=500, device="cpu", policy_kwargs=TINY_IMAGE).policy
    assert image.likelihood == "calibrated_dims" and image.loss_weights["lag_loss_weight"] == 1.0
    assert image.obs_lags == image.lags and image.aerr.recall_image_keys == ("obs",)
    assert image.aerr.latent_bound == 3.0
    assert image.aerr.reward_head is None and not image.aerr.predict_next
    assert image.reward_warmup_steps == 0
    convs = [m for m in image.aerr.trunk.cnn if isinstance(m, th.nn.Conv2d)]
    assert [(c.kernel_size[0], c.stride[0], c.padding[0]) for c in convs] == [(4, 4, 0), (4, 2, 1), (4, 2, 1)]
    # "lags" follows custom lags; an explicit setting wins over the default
    custom = SAC("AERRPolicy", "Pendulum-P-v0", buffer_size=500, policy_kwargs=dict(lags=(1, 3))).policy
    assert custom.obs_lags == (1, 3) and custom.aerr.obs_lags == (1, 3)
    paper = dict(likelihood="unit", lag_loss_weight=1.0, obs_lags=())
    model = SAC("AERRPolicy", "Pendulum-P-v0", buffer_size=500, policy_kwargs=paper)
    assert model.policy.obs_lags == () and model.replay_buffer.obs_lags == () and model.policy.likelihood == "unit"
    with pytest.raises(ValueError, match="obs_lags"):
        SAC("AERRPolicy", "Pendulum-P-v0", buffer_size=500, policy_kwargs=dict(obs_lags="all"))


def test_explicit_settings_override_the_defaults():
    model = SAC("AERRPolicy", "Pendulum-P-v0", buffer_size=500, policy_kwargs=dict(latent_dim=5, lags=(1, 3)))
    assert model.policy.latent_dim == 5 and model.replay_buffer.latent_dim == 5
    with pytest.raises(ValueError, match="latent_dim"):
        SAC("AERRPolicy", "Pendulum-P-v0", buffer_size=500, policy_kwargs=dict(latent_dim=0))


@pytest.mark.parametrize("norm", ["none", "batch", "layer"])
def test_latent_extractor(norm):
    extractor = LatentExtractor(gym.spaces.Box(-np.inf, np.inf, (4,), np.float32), norm)
    latents = th.randn(64, 4) * th.tensor([0.1, 1.0, 10.0, 100.0]) + 5.0
    out = extractor(latents)
    assert out.shape == (64, 4) and extractor.features_dim == 4
    if norm == "none":
        th.testing.assert_close(out, latents)
    elif norm == "batch":  # every dimension standardised by the batch
        th.testing.assert_close(out.mean(0), th.zeros(4), atol=1e-4, rtol=0)
        th.testing.assert_close(out.std(0, unbiased=False), th.ones(4), atol=1e-2, rtol=0)
    else:
        assert out.abs().max() <= 1.0
    with pytest.raises(ValueError, match="latent_norm"):
        LatentExtractor(gym.spaces.Box(-1, 1, (4,), np.float32), "group")


def test_latent_norm_reaches_actor_and_critic_and_trains():
    model = SAC(
        "AERRPolicy",
        BitMemoryEnv(),
        learning_starts=50,
        batch_size=16,
        policy_kwargs=dict(latent_dim=6, lags=(1, 2), latent_norm="batch", net_arch=[8]),
        seed=0,
        device="cpu",
    )
    for net in (model.actor, model.critic, model.critic_target):
        assert isinstance(net.features_extractor.norm, th.nn.BatchNorm1d)
    model.learn(80)
    assert model.policy.actor.features_extractor.norm.num_batches_tracked > 0
    with pytest.raises(ValueError, match="latent_norm"):
        SAC("AERRPolicy", BitMemoryEnv(), policy_kwargs=dict(latent_norm="group"))


def test_conv_autocast_modes():
    cpu = th.device("cpu")
    conv = th.nn.Conv2d(1, 2, 3)
    x = th.rand(2, 1, 8, 8)
    with conv_autocast("bfloat16", cpu):
        assert conv(x).dtype == th.bfloat16
    with conv_autocast("float32", cpu):
        assert conv(x).dtype == th.float32
    with conv_autocast("auto", cpu):
        assert conv(x).dtype == (th.bfloat16 if native_bfloat16("cpu") else th.float32)


@contextlib.contextmanager
def conv_output_dtypes(module: th.nn.Module) -> Iterator[list[th.dtype]]:
    """The output dtype of every conv and transposed conv of ``module`` run within the block, in call order."""
    dtypes: list[th.dtype] = []
    hooks = [
        layer.register_forward_hook(lambda _module, _inputs, output: dtypes.append(output.dtype))
        for layer in module.modules()
        if isinstance(layer, th.nn.Conv2d | th.nn.ConvTranspose2d)
    ]
    try:
        yield dtypes
    finally:
        for hook in hooks:
            hook.remove()


@pytest.mark.parametrize("conv_dtype", ["float32", "bfloat16"])
def test_image_model_trains_in_each_precision_with_float32_outputs(conv_dtype):
    model = tiny_image_model(conv_dtype=conv_dtype)
    model.learn(50)
    with conv_output_dtypes(model.policy.aerr) as dtypes:
        model.train(gradient_steps=1, batch_size=8)
    assert dtypes and set(dtypes) == {getattr(th, conv_dtype)}  # an update's convs run in the precision asked
    data = model.replay_buffer.sample(4)
    aerr = model.policy.aerr
    out = aerr(data.observations, data.prev_actions, data.firsts, data.context, data.context_mask)
    assert out.features.dtype == th.float32 and out.decoded.observations["obs"].dtype == th.float32
    assert np.isfinite(model.logger.name_to_value["aerr/recon_obs"])
    with pytest.raises(ValueError, match="conv_dtype"):
        SAC(AERRPolicy, CountingImageEnv(12), policy_kwargs={**TINY_IMAGE, "conv_dtype": "float16"})


def test_sac_input_latent_obs_feeds_the_features_beside_the_latent(tmp_path):
    from sb3_aerr.memory import imagine, record_episodes

    model = tiny_image_model(sac_input="latent_obs", priors=("unconditional", "forward"))
    features_dim = model.policy.aerr.trunk.features_dim
    assert model.actor.features_dim == 8 + features_dim
    # the actor reads [mu_t, trunk features of O_t], the features detached (SAC's losses stay out of the trunk)
    latents, features = th.randn(3, 8, requires_grad=True), th.randn(3, features_dim, requires_grad=True)
    actor_input = model.policy.actor_input(latents, features)
    assert th.equal(actor_input, th.cat([latents, features], dim=1))
    actor_input.sum().backward()
    assert features.grad is None and th.equal(latents.grad, th.ones_like(latents))
    model.learn(50)
    obs = model.env.reset()
    action, state = model.predict(obs, None, np.ones(1, dtype=bool))
    assert action.shape == (1, *model.action_space.shape) and state.latents.shape == (1, 2, 8)
    records = record_episodes(model, CountingImageEnv(12), 1, max_steps=5)
    imagined = imagine(model, records[0], 3, actions="policy")
    assert np.isfinite(imagined.latents).all()
    model.save(tmp_path / "latent_obs")
    assert SAC.load(tmp_path / "latent_obs", device="cpu").policy.sac_input == "latent_obs"
    with pytest.raises(ValueError, match="sac_input"):
        SAC(AERRPolicy, CountingImageEnv(12), policy_kwargs={**TINY_IMAGE, "sac_input": "obs"})


SMALL_VECTOR = dict(latent_dim=8, lags=(1, 2), encoder_net_arch=[16], decoder_net_arch=[16], prior_net_arch=[16])


def small_vector_model(env: gym.Env, **policy_kwargs: Any) -> SAC:
    """A small AERR-SAC on a vector task, SAC's heads of 8, learning from step 30 at batch 8."""
    kwargs = {**SMALL_VECTOR, "net_arch": [8], **policy_kwargs}
    return SAC(AERRPolicy, env, learning_starts=30, batch_size=8, policy_kwargs=kwargs, seed=0, device="cpu")


def test_sac_input_latent_recall_feeds_the_recalled_past_observations(tmp_path):
    env, kwargs = BitMemoryEnv(), SMALL_VECTOR
    model = small_vector_model(env, sac_input="latent_recall")
    policy, obs_dim = model.policy, env.observation_space.shape[0]
    assert model.actor.features_dim == 8 + obs_dim + 2 * obs_dim  # mu_t, O_t, the recall of O_{t-1} and O_{t-2}
    latents = th.randn(3, 8)
    features = th.randn(3, obs_dim)
    actor_input = policy.actor_input(latents, features)
    recalled = policy.aerr.decode(latents).past_observations
    assert th.equal(actor_input[:, :8], latents) and th.equal(actor_input[:, 8 : 8 + obs_dim], features)
    assert th.allclose(actor_input[:, 8 + obs_dim :], recalled.flatten(1))
    assert th.allclose(policy.recall_input(latents), recalled.flatten(1))  # the recall head alone, as decode has it
    # SAC's losses reach neither the decoder nor the encoder's features through this input; mu_t keeps its graph.
    latents.requires_grad_(True)
    features.requires_grad_(True)
    policy.aerr.zero_grad(set_to_none=True)
    policy.actor_input(latents, features).sum().backward()
    assert all(p.grad is None for p in policy.aerr.parameters()) and features.grad is None
    assert latents.grad is not None and th.equal(latents.grad, th.ones_like(latents))
    model.learn(50)
    model.save(tmp_path / "latent_recall")
    loaded = SAC.load(tmp_path / "latent_recall", device="cpu")
    assert loaded.policy.sac_input == "latent_recall"
    obs = np.stack([env.observation_space.sample() for _ in range(2)])
    actions, state = model.predict(obs, deterministic=True)
    loaded_actions, loaded_state = loaded.predict(obs, deterministic=True)
    np.testing.assert_allclose(loaded_actions, actions, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(loaded_state.latents, state.latents, rtol=1e-5, atol=1e-6)
    with pytest.raises(ValueError, match="latent_recall.*obs_lags"):
        SAC(AERRPolicy, env, policy_kwargs={**kwargs, "sac_input": "latent_recall", "obs_lags": ()})
    with pytest.raises(ValueError, match=r"vector observation part \(obs_lags=\(1,\)\)"):  # images: the lag heads
        tiny_image_model(sac_input="latent_recall", obs_lags=(1,))
    with pytest.raises(ValueError, match="recall_loss_weight=0 leaves untrained"):
        SAC(AERRPolicy, env, policy_kwargs={**kwargs, "sac_input": "latent_recall", "recall_loss_weight": 0.0})
    # With a target encoder the target critic reads the same composition, of the target encoder's mu.
    small_vector_model(env, sac_input="latent_recall", target_encoder_tau=0.05).learn(40)


def test_sac_input_latent_past_feeds_the_recall_without_the_observation(tmp_path):
    env, kwargs = BitMemoryEnv(), SMALL_VECTOR
    model = small_vector_model(env, sac_input="latent_past")
    policy, obs_dim = model.policy, env.observation_space.shape[0]
    assert model.actor.features_dim == 8 + 2 * obs_dim  # mu_t and the recall of O_{t-1} and O_{t-2}
    latents = th.randn(3, 8, requires_grad=True)
    actor_input = policy.actor_input(latents, None)  # O_t is not read
    assert th.equal(actor_input[:, :8], latents) and th.allclose(actor_input[:, 8:], policy.recall_input(latents))
    policy.aerr.zero_grad(set_to_none=True)
    actor_input.sum().backward()
    assert all(p.grad is None for p in policy.aerr.parameters()) and th.equal(latents.grad, th.ones_like(latents))
    model.learn(50)
    model.save(tmp_path / "latent_past")
    loaded = SAC.load(tmp_path / "latent_past", device="cpu")
    obs = np.stack([env.observation_space.sample() for _ in range(2)])
    np.testing.assert_allclose(
        loaded.predict(obs, deterministic=True)[0], model.predict(obs, deterministic=True)[0], rtol=1e-5, atol=1e-6
    )
    with pytest.raises(ValueError, match="sac_input='latent_past' reads the recall.*obs_lags"):
        SAC(AERRPolicy, env, policy_kwargs={**kwargs, "sac_input": "latent_past", "obs_lags": ()})


def test_critic_input_feeds_the_critic_alone(tmp_path):
    env, kwargs = BitMemoryEnv(), SMALL_VECTOR
    model = small_vector_model(env, sac_input="latent", critic_input="latent_recall")
    policy, obs_dim = model.policy, env.observation_space.shape[0]
    critic_dim = 8 + obs_dim + 2 * obs_dim  # mu_t, O_t, the recall of O_{t-1} and O_{t-2}
    assert policy.sac_input == "latent" and model.actor.features_dim == 8  # the actor acts on mu_t alone
    assert model.critic.features_extractor.features_dim == model.critic_target.features_extractor.features_dim
    assert model.critic.features_extractor.features_dim == critic_dim
    assert model.critic.q_networks[0][0].in_features == critic_dim + model.action_space.shape[0]
    latents, features = th.randn(3, 8), th.randn(3, obs_dim)
    assert th.equal(policy.actor_input(latents, features), latents)
    th.testing.assert_close(
        policy.critic_view(latents, features), th.cat([latents, features, policy.recall_input(latents)], dim=1)
    )
    model.learn(50)
    model.save(tmp_path / "critic_input")
    loaded = SAC.load(tmp_path / "critic_input", device="cpu")
    assert (loaded.policy.sac_input, loaded.policy.critic_input) == ("latent", "latent_recall")
    th.testing.assert_close(loaded.critic.state_dict(), model.critic.state_dict())
    # None (the default) is the actor's input, as before the option existed.
    same = SAC(AERRPolicy, env, policy_kwargs={**kwargs, "sac_input": "latent_obs"}, device="cpu")
    assert same.policy.critic_input == "latent_obs"
    assert same.critic.features_extractor.features_dim == same.actor.features_dim
    with pytest.raises(ValueError, match="critic_input must be one of"):
        SAC(AERRPolicy, env, policy_kwargs={**kwargs, "critic_input": "recall"})
    with pytest.raises(ValueError, match="critic_input='latent_recall' reads the recall.*obs_lags"):
        SAC(AERRPolicy, env, policy_kwargs={**kwargs, "critic_input": "latent_recall", "obs_lags": ()})
    # With a target encoder the target critic reads the critic's composition, of the target encoder's mu.
    small_vector_model(env, critic_input="latent_recall", target_encoder_tau=0.05).learn(40)


def test_acting_runs_the_image_networks_in_float32():
    model = SAC(AERRPolicy, CountingImageEnv(12), policy_kwargs={**TINY_IMAGE, "conv_dtype": "bfloat16"}, seed=0)
    policy = model.policy
    policy.set_training_mode(False)
    obs = th.as_tensor(CountingImageEnv(12).reset(seed=0)[0]).permute(2, 0, 1)[None]
    with conv_output_dtypes(policy.aerr) as dtypes:
        latents, actor_input = policy.act_step(obs, policy.initial_memory(1))
    assert dtypes and set(dtypes) == {th.float32}  # the trunk's convs, in eval mode
    policy.set_training_mode(True)
    with conv_output_dtypes(policy.aerr) as dtypes:
        policy.aerr.extract_features(policy.aerr.preprocess(obs.float()))
    assert set(dtypes) == {th.bfloat16}  # while in training mode they run in bfloat16
    policy.set_training_mode(False)
    action_dim = model.action_space.shape[0]
    reference = policy.aerr.encode(obs, th.zeros(1, action_dim), th.ones(1, 1), th.zeros(1, 2, 8), th.zeros(1, 2)).mean
    th.testing.assert_close(latents, reference.detach())
    assert latents.dtype == th.float32 and actor_input is latents


def test_posterior_mean_alone_matches_the_full_posterior():
    model = SAC(AERRPolicy, CountingImageEnv(12), policy_kwargs={**TINY_IMAGE, "latent_bound": 2.0}, seed=0)
    aerr = model.policy.aerr
    features = th.randn(3, aerr.trunk.features_dim)
    args = (features, th.zeros(3, aerr.action_dim), th.ones(3, 1), th.randn(3, 2, 8), th.ones(3, 2))
    th.testing.assert_close(aerr.posterior_mean_from_features(*args), aerr.posterior_from_features(*args).mean)


def test_a_model_saves_its_resolved_defaults_and_old_image_files_load_as_built(tmp_path):
    from stable_baselines3.common.save_util import load_from_zip_file, save_to_zip_file

    from sb3_aerr.common.torch_layers import validate_conv_layers
    from sb3_aerr.sac.policies import LEGACY_IMAGE_DEFAULTS
    from sb3_aerr.sac.sac import AERR_SAVE_FORMAT, SPACE_DEFAULT_KEYS

    model = SAC("AERRPolicy", CountingImageEnv(), buffer_size=500, device="cpu", policy_kwargs=TINY_IMAGE)
    assert set(SPACE_DEFAULT_KEYS) <= set(model.policy_kwargs) and model.aerr_save_format == AERR_SAVE_FORMAT
    assert TINY_IMAGE.keys().isdisjoint({"likelihood", "conv_layers"})  # the caller's dict is not changed
    # A file as saved before the image defaults changed: the paper's objective, trunk and decoder torso,
    # and policy kwargs without the space defaults (and no aerr_save_format).
    objective = ("conv_layers", "likelihood", "lag_loss_weight", "obs_lags", "latent_bound", "decoder_net_arch")
    legacy = {k: LEGACY_IMAGE_DEFAULTS[k] for k in objective}
    assert legacy["decoder_net_arch"] == (512,) != model.policy_kwargs["decoder_net_arch"] == [16]
    # the old trunk has four layers, so four filters each
    tiny4 = {
        **TINY_IMAGE,
        "features_extractor_kwargs": dict(features_dim=16, channels=(4,) * 4),
        "image_channels": (4,) * 4,
    }
    old = SAC("AERRPolicy", CountingImageEnv(), buffer_size=500, device="cpu", policy_kwargs={**tiny4, **legacy})
    old.save(tmp_path / "old.zip")
    data, params, variables = load_from_zip_file(tmp_path / "old.zip")
    assert data is not None
    data.pop("aerr_save_format")
    data["policy_kwargs"] = {k: v for k, v in tiny4.items() if k != "decoder_net_arch"}
    save_to_zip_file(tmp_path / "legacy.zip", data=data, params=params, pytorch_variables=variables)
    loaded = SAC.load(tmp_path / "legacy.zip", device="cpu")
    assert (
        loaded.policy.likelihood == "unit" and loaded.policy.obs_lags == () and loaded.policy.aerr.latent_bound is None
    )
    for a, b in zip(loaded.policy.parameters(), old.policy.parameters(), strict=True):
        assert th.equal(a, b)
    torso_widths = [m.out_features for m in loaded.policy.aerr.decoder_torso if isinstance(m, th.nn.Linear)]
    assert torso_widths == [512]  # the old file's decoder torso; a new image model has none by default
    new_kwargs = {k: v for k, v in TINY_IMAGE.items() if k != "decoder_net_arch"}
    new = SAC("AERRPolicy", CountingImageEnv(), buffer_size=500, device="cpu", policy_kwargs=new_kwargs)
    assert not any(isinstance(m, th.nn.Linear) for m in new.policy.aerr.decoder_torso)
    loaded.save(tmp_path / "again.zip")  # saved again, it records its settings in full
    again = SAC.load(tmp_path / "again.zip", device="cpu").policy_kwargs["conv_layers"]
    assert validate_conv_layers(again) == validate_conv_layers(LEGACY_IMAGE_DEFAULTS["conv_layers"])


def test_old_vector_files_load_unbounded_as_built(tmp_path):
    from sb3_aerr.sac.policies import LEGACY_VECTOR_DEFAULTS
    from sb3_aerr.sac.sac import SPACE_DEFAULT_KEYS
    from tests.test_predictive_targets import as_older_format

    assert LEGACY_VECTOR_DEFAULTS["latent_bound"] is None != VECTOR_DEFAULTS["latent_bound"]
    # A format-0 file (pretrained/aerr_sac_Pendulum-P-v0.zip is one): built unbounded, without the heads
    # (later settings), and saved with none of the settings in its policy kwargs ({"use_sde": False} left).
    built = dict(latent_bound=None, reward_loss_weight=0.0, reward_warmup_steps=0, sac_input="latent")
    old = SAC("AERRPolicy", "Pendulum-P-v0", buffer_size=200, device="cpu", policy_kwargs=built, seed=0)
    old.save(tmp_path / "old.zip")
    as_older_format(tmp_path / "old.zip", tmp_path / "format0.zip", 0, SPACE_DEFAULT_KEYS)
    loaded = SAC.load(tmp_path / "format0.zip", device="cpu")
    assert loaded.policy.aerr.latent_bound is None and loaded.policy_kwargs["latent_bound"] is None
    for a, b in zip(loaded.policy.parameters(), old.policy.parameters(), strict=True):
        assert th.equal(a, b)
    obs = np.random.default_rng(0).uniform(-1, 1, (5, 2)).astype(np.float32) * 40  # large, where the bound acts
    state_old = state_new = None
    for ob in obs:
        action_old, state_old = old.predict(ob[None], state=state_old, deterministic=True)
        action_new, state_new = loaded.predict(ob[None], state=state_new, deterministic=True)
        np.testing.assert_array_equal(action_old, action_new)
    # A new vector model is bounded.
    assert SAC("AERRPolicy", "Pendulum-P-v0", buffer_size=200, device="cpu").policy.aerr.latent_bound == 10.0


@pytest.mark.parametrize("name", ["refresh_run", "refresh_sweep_every"])
def test_refresh_settings_train_save_and_check_their_values(tmp_path, name):
    # refresh_run=2: each update re-encodes up to 2 stored frames before each sampled step;
    # refresh_sweep_every=2: a sweep of the whole buffer before every 2nd update
    model = tiny_image_model(**{name: 2})
    assert getattr(model.policy, name) == 2
    model.learn(40)  # 10 updates
    assert np.isfinite(model.replay_buffer.latents).all()
    model.save(tmp_path / "run")
    assert getattr(SAC.load(tmp_path / "run", device="cpu").policy, name) == 2
    for bad in (-1, 1.5, True, "2"):
        with pytest.raises(ValueError, match=name):
            tiny_image_model(**{name: bad})


@pytest.mark.parametrize("name", ["refresh_run", "refresh_sweep_every"])
def test_refresh_passes_need_the_buffer_to_take_their_latents(name):
    with pytest.raises(ValueError, match=f"{name}=2 re-encodes stored steps"):
        SAC(
            AERRPolicy,
            CountingImageEnv(12),
            policy_kwargs={**TINY_IMAGE, name: 2},
            replay_buffer_kwargs=dict(refresh_latents=False),
            device="cpu",
        )


def test_refresh_passes_encode_in_eval_mode_and_keep_the_training_mode():
    # a sweep re-encodes what acting would: no shift, float32 convs (a custom trunk's running stats untouched)
    model = tiny_image_model(refresh_sweep_every=2, image_shift=2)
    model.learn(40)
    modes: list[bool] = []
    encode = model._encode_stored

    def spy(rows, envs):
        modes.append(model.policy.aerr.training)
        return encode(rows, envs)

    model._encode_stored = spy  # type: ignore[method-assign]
    model.policy.set_training_mode(True)
    model._sweep_latents()
    assert modes and not any(modes) and model.policy.aerr.training


def test_vector_models_read_the_recall_by_default_and_older_files_keep_mu_t(tmp_path):
    from sb3_aerr.sac.sac import AERR_SAVE_FORMAT
    from tests.test_predictive_targets import as_older_format

    assert VECTOR_DEFAULTS["sac_input"] == "latent_past" and IMAGE_DEFAULTS["sac_input"] == "latent"
    env = BitMemoryEnv()
    model = small_vector_model(env)
    assert model.policy.sac_input == model.policy.critic_input == "latent_past"
    assert model.policy_kwargs["sac_input"] == "latent_past" and model.aerr_save_format == AERR_SAVE_FORMAT
    assert tiny_image_model().policy.sac_input == "latent"
    # Nothing to recall, or an untrained recall head: SAC reads mu_t.
    assert small_vector_model(env, obs_lags=()).policy.sac_input == "latent"
    assert small_vector_model(env, obs_lags=None).policy_kwargs["sac_input"] == "latent_past"  # None: the default lags
    assert small_vector_model(env, recall_loss_weight=0.0).policy.sac_input == "latent"
    # A file of AERR save format 5 has no sac_input in its policy_kwargs: it was built reading mu_t.
    before = small_vector_model(env, sac_input="latent")
    before.learn(40)
    before.save(tmp_path / "new.zip")
    as_older_format(tmp_path / "new.zip", tmp_path / "format5.zip", 5, ("sac_input",))
    old = SAC.load(tmp_path / "format5.zip", device="cpu")
    assert old.policy.sac_input == "latent" and old.policy_kwargs["sac_input"] == "latent"
    assert old.actor.features_dim == 8
    params = dict(before.policy.named_parameters())
    for name, value in old.policy.named_parameters():
        th.testing.assert_close(value, params[name])


class _NoRecallByDefault(AERRPolicy):
    """A user's subclass that changes one default and passes the rest on through ``**kwargs``."""

    def __init__(self, *args: Any, recall_loss_weight: float = 0.0, **kwargs: Any) -> None:
        super().__init__(*args, recall_loss_weight=recall_loss_weight, **kwargs)


class _PassThrough(AERRPolicy):
    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)


def test_a_subclass_default_decides_what_sac_reads():
    env, kwargs = BitMemoryEnv(), {**SMALL_VECTOR, "net_arch": [8]}
    # Its own recall_loss_weight=0 leaves the recall head untrained: SAC reads mu_t (policy and saved kwargs).
    model = SAC(_NoRecallByDefault, env, policy_kwargs=kwargs, seed=0, device="cpu")
    assert model.policy.sac_input == "latent" and model.policy_kwargs["sac_input"] == "latent"
    # A subclass with **kwargs only reads AERRPolicy's default.
    model = SAC(_PassThrough, env, policy_kwargs=kwargs, seed=0, device="cpu")
    assert model.policy.sac_input == "latent_past" and model.policy_kwargs["sac_input"] == "latent_past"


def test_explicit_none_takes_the_default_and_is_saved_as_the_value_used(tmp_path):
    from sb3_aerr.sac.sac import SPACE_DEFAULT_KEYS

    env = BitMemoryEnv()
    omitted = small_vector_model(env)
    # None means "the space's default" in AERRPolicy (latent_bound: "auto"; its None is unbounded).
    nones = {key: "auto" if key == "latent_bound" else None for key in SPACE_DEFAULT_KEYS if key not in SMALL_VECTOR}
    explicit = small_vector_model(env, **nones)
    for key in SPACE_DEFAULT_KEYS:
        assert explicit.policy_kwargs[key] == omitted.policy_kwargs[key], key
        assert explicit.policy_kwargs[key] is not None or key == "conv_layers", key  # vectors have no image layers
    # The buffer draws the past observations as the policy recalls them (recall_chain=None is "none" here).
    assert explicit.policy_kwargs["recall_chain"] == "none"
    assert explicit.replay_buffer.recall_draw == omitted.replay_buffer.recall_draw == "lags"
    assert explicit.policy.sac_input == omitted.policy.sac_input == "latent_past"
    explicit.save(tmp_path / "explicit.zip")
    loaded = SAC.load(tmp_path / "explicit.zip", device="cpu")
    assert loaded.policy_kwargs["sac_input"] == "latent_past" and loaded.policy_kwargs["latent_bound"] == 10.0
    # latent_bound=None stays: unbounded.
    assert small_vector_model(env, latent_bound=None).policy.aerr.latent_bound is None
