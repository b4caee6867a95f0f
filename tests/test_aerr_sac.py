"""AERR-SAC end to end: smoke runs, prior combinations, n_envs=2, save/load, evaluation, bad input."""

import itertools
import re

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor

import envs  # noqa: F401  (registers RoombaDock-v0)
from sb3_aerr import SAC, AERRPolicy, AERRReplayBuffer
from sb3_aerr.bench.tasks import BitMemoryEnv
from sb3_aerr.common.torch_layers import PRIOR_NAMES

TINY = dict(
    latent_dim=8,
    lags=(1, 2, 4),
    encoder_net_arch=[16],
    decoder_net_arch=[16],
    prior_net_arch=[16],
    net_arch=[16],
    image_channels=(4, 4, 4),
)
TINY_CNN = dict(TINY, features_extractor_kwargs=dict(features_dim=16, channels=(4, 4, 4)))
SMALL_DOCK = dict(image_size=36)


def tiny_model(env, policy_kwargs=None, **kwargs) -> SAC:
    defaults = dict(learning_starts=50, batch_size=16, buffer_size=1000, seed=0, device="cpu")
    return SAC(AERRPolicy, env, policy_kwargs={**TINY, **(policy_kwargs or {})}, **{**defaults, **kwargs})


PRIOR_SETS = [c for n in range(4) for c in itertools.combinations(PRIOR_NAMES, n)]


@pytest.mark.parametrize("priors", PRIOR_SETS, ids=lambda p: "+".join(p) or "none")
def test_prior_combinations_on_vector_env(priors):
    model = tiny_model(BitMemoryEnv(episode_length=10), dict(priors=priors))
    model.learn(120)
    logged = model.logger.name_to_value
    for prior in priors:
        assert np.isfinite(logged[f"aerr/kl_{prior}"])
    assert not any(k.startswith("aerr/kl_") and k[8:] not in priors for k in logged)


@pytest.mark.parametrize("priors", PRIOR_SETS, ids=lambda p: "+".join(p) or "none")
def test_learn_300_on_roomba_dock_two_envs(priors):
    env = make_vec_env("RoombaDock-v0", n_envs=2, env_kwargs=SMALL_DOCK, seed=0)
    model = tiny_model(env, dict(TINY_CNN, priors=priors), learning_starts=100, train_freq=3)
    assert isinstance(model.replay_buffer, AERRReplayBuffer)
    model.learn(300)
    assert model.num_timesteps == 300
    assert model.replay_buffer.n_adds == 150  # one row per step of the two envs
    logged = model.logger.name_to_value
    keys = ("aerr/loss", "aerr/recon_obs", "aerr/recon_lag_4", "aerr/staleness", "aerr/latent_age")
    for key in (*keys, "aerr/buffer_latent_age", "train/critic_loss", "train/actor_loss", "train/ent_coef"):
        assert np.isfinite(logged[key]), key
    # The largest latent norm of the call's batches, beside their mean: above it unless all norms are equal.
    assert logged["aerr/latent_norm_max"] > logged["aerr/latent_norm"] > 0
    env.close()


def test_string_alias_and_stock_policies_still_work():
    model = SAC("AERRPolicy", BitMemoryEnv(episode_length=10), policy_kwargs=TINY, learning_starts=20, buffer_size=500)
    assert isinstance(model.policy, AERRPolicy)
    stock = SAC("MlpPolicy", "Pendulum-v1", learning_starts=20, batch_size=16, policy_kwargs=dict(net_arch=[16]))
    assert not isinstance(stock.replay_buffer, AERRReplayBuffer)
    stock.learn(60)
    assert "train/actor_loss" in stock.logger.name_to_value


def test_save_load_same_deterministic_actions(tmp_path):
    env = make_vec_env("RoombaDock-v0", n_envs=1, env_kwargs=SMALL_DOCK, seed=1)
    model = tiny_model(env, TINY_CNN, learning_starts=40)
    model.learn(100)
    model.save(tmp_path / "aerr")
    loaded = SAC.load(tmp_path / "aerr", device="cpu")
    assert isinstance(loaded.policy, AERRPolicy)
    for a, b in zip(
        model.policy.aerr_optimizer.state_dict()["state"].values(),
        loaded.policy.aerr_optimizer.state_dict()["state"].values(),
        strict=True,
    ):
        th.testing.assert_close(a["exp_avg"], b["exp_avg"])
    obs = env.reset()
    state_a = state_b = None
    starts = np.ones(1, dtype=bool)
    for _ in range(20):  # the same observation sequence, memory carried by the state
        action_a, state_a = model.predict(obs, state_a, starts, deterministic=True)
        action_b, state_b = loaded.predict(obs, state_b, starts, deterministic=True)
        np.testing.assert_allclose(action_a, action_b, atol=1e-6)
        obs, _, dones, _ = env.step(action_a)
        starts = dones
    env.close()


def test_replay_buffer_round_trip_keeps_latents(tmp_path):
    model = tiny_model(BitMemoryEnv(episode_length=10), learning_starts=30)
    model.learn(80)
    model.save_replay_buffer(tmp_path / "buffer")
    latents = model.replay_buffer.latents.copy()
    model.load_replay_buffer(tmp_path / "buffer")
    np.testing.assert_array_equal(model.replay_buffer.latents, latents)
    assert model.replay_buffer.n_adds == 80
    model.learn(40, reset_num_timesteps=False)  # continues after loading
    assert model.replay_buffer.n_adds == 120


def test_a_checkpoint_continues_training_exactly(tmp_path):
    """Model and replay buffer saved and loaded train on as the original would: the networks, all four
    optimizers (the AERR one included) and the stored latents come back, so the same batches give the
    same parameters (a resume only starts new episodes and new random draws)."""
    model = tiny_model(BitMemoryEnv(episode_length=10), learning_starts=30)
    model.learn(150)
    model.save(tmp_path / "aerr")
    model.save_replay_buffer(tmp_path / "buffer")
    loaded = SAC.load(tmp_path / "aerr", env=BitMemoryEnv(episode_length=10), device="cpu")
    loaded.load_replay_buffer(tmp_path / "buffer")
    np.testing.assert_array_equal(loaded.replay_buffer.latents, model.replay_buffer.latents)
    params = []
    for m in (model, loaded):
        m._setup_learn(10, reset_num_timesteps=False)  # as learn() would: the loaded model resets its envs
        th.manual_seed(7)
        np.random.seed(7)
        m.train(gradient_steps=5, batch_size=16)
        params.append(m.policy.state_dict())
    assert params[0].keys() == params[1].keys()
    for key in params[0]:
        th.testing.assert_close(params[0][key], params[1][key], rtol=0, atol=0, msg=key)
    th.testing.assert_close(model.log_ent_coef, loaded.log_ent_coef, rtol=0, atol=0)
    np.testing.assert_array_equal(loaded.replay_buffer.latents, model.replay_buffer.latents)  # refreshed alike


def test_a_buffer_loaded_into_a_running_model_starts_new_episodes(tmp_path):
    """The loaded buffer ends inside an episode that the live env has left: its next step starts a new
    episode, so the buffer's last step gets no successor from another time."""
    model = tiny_model(BitMemoryEnv(episode_length=50), learning_starts=1000)
    model.learn(80)  # the buffer's last row: step 29 of the second episode
    model.save_replay_buffer(tmp_path / "buffer")
    model.learn(10, reset_num_timesteps=False)  # the env goes on to step 39
    model.load_replay_buffer(tmp_path / "buffer")
    model.learn(5, reset_num_timesteps=False)
    buffer = model.replay_buffer
    assert buffer.size() == 85
    assert buffer.episode_steps[80, 0] == 0 and buffer.episode_ids[80, 0] != buffer.episode_ids[79, 0]
    np.testing.assert_array_equal(model._rollout_memory.episode_steps, [5])


def test_a_loaded_model_restarts_the_episodes_it_has_no_memory_of(tmp_path):
    """After SAC.load with force_reset=False, the env is mid-episode but the model has no acting memory of it:
    the env restarts at learn(), instead of the next step being stored as a first step with an empty context."""
    model = tiny_model(BitMemoryEnv(episode_length=50), learning_starts=1000)
    model.learn(30)
    model.save(tmp_path / "model")
    env = model.get_env()
    loaded = SAC.load(tmp_path / "model", env=env, force_reset=False, device="cpu")
    loaded.learn(5, reset_num_timesteps=False)
    assert env.get_attr("t") == [5]  # a fresh episode: without the restart it would be at step 35
    np.testing.assert_array_equal(loaded._rollout_memory.episode_steps, [5])
    assert loaded.replay_buffer.episode_steps[0, 0] == 0 and loaded.replay_buffer.episode_steps[4, 0] == 4


class StopAfter(BaseCallback):
    """Stops training once ``n`` env steps have been taken (before the last one is stored)."""

    def __init__(self, n: int) -> None:
        super().__init__()
        self.n = n

    def _on_step(self) -> bool:
        return self.num_timesteps < self.n


def test_a_step_lost_to_a_stopping_callback_does_not_join_episodes():
    """SB3 drops the step at which a callback stops training; the next learn() restarts the envs, so the
    acting memory and the buffer agree again and no stored step follows the lost one."""
    model = tiny_model(BitMemoryEnv(episode_length=10), learning_starts=1000)
    model.learn(100, callback=StopAfter(7))
    buffer = model.replay_buffer
    assert buffer.size() == 6 and buffer.has_staged_step
    model.learn(3, reset_num_timesteps=False)
    assert buffer.size() == 9 and not buffer.has_staged_step
    assert buffer.episode_steps[6, 0] == 0 and buffer.episode_ids[6, 0] != buffer.episode_ids[5, 0]
    np.testing.assert_array_equal(model._rollout_memory.episode_steps, [3])


def test_the_policy_device_is_read_again_after_a_move():
    policy = tiny_model(BitMemoryEnv()).policy
    assert policy.device == th.device("cpu")  # read once, then kept
    policy.to("meta")
    assert policy.device == th.device("meta")


def test_memory_state_is_carried_by_evaluate_policy():
    env = make_vec_env(lambda: BitMemoryEnv(episode_length=10), n_envs=2, seed=0)
    model = tiny_model(env)
    calls = []
    original = model.policy.predict

    def spy(obs, state=None, episode_start=None, deterministic=False):
        calls.append((state, episode_start.copy()))
        return original(obs, state, episode_start, deterministic)

    model.policy.predict = spy  # type: ignore[method-assign]
    mean_reward, _ = evaluate_policy(model, env, n_eval_episodes=4)
    assert np.isfinite(mean_reward)
    assert calls[0][0] is None and calls[1][0] is not None  # the memory comes back in
    steps = [state.episode_steps.copy() for state, _ in calls[1:3]]
    np.testing.assert_array_equal(steps[0], [1, 1])
    np.testing.assert_array_equal(steps[1], [2, 2])


def test_predict_resets_memory_at_episode_start():
    model = tiny_model(BitMemoryEnv())
    obs = np.zeros((2, 3), dtype=np.float32)
    _, state = model.predict(obs, None, np.ones(2, bool))
    _, state = model.predict(obs, state, np.zeros(2, bool))
    _, state = model.predict(obs, state, np.array([True, False]))
    np.testing.assert_array_equal(state.episode_steps, [1, 3])
    assert np.all(state.latents[0, 1:] == 0) and np.any(state.latents[1, 1:] != 0)
    with pytest.raises(ValueError, match="expected"):
        model.predict(np.zeros((3, 3), np.float32), state)


@pytest.mark.parametrize(
    "policy_kwargs, match",
    [
        (dict(lags=(1, 2, 2)), "strictly increasing"),
        (dict(lags=(0, 1)), "positive"),
        (dict(lags=(2, 4)), "start at 1"),
        (dict(latent_dim=0), "latent_dim"),
        (dict(priors=("unconditional", "lateral")), "unknown prior"),
        (dict(beta=-1.0), "beta"),
        (dict(priors=("unconditional", "forward"), beta={"forward": 0.01}), "missing \\['unconditional'\\]"),
        (dict(obs_loss_weight=float("nan")), "obs_loss_weight"),
        (dict(latent_bound=0.0), "latent_bound"),
        (dict(latent_bound=float("inf")), "latent_bound"),
        (dict(posterior_norm="batch"), "posterior_norm"),
        (dict(posterior_norm=True), "posterior_norm"),
        (dict(posterior_min_std=-0.1), "posterior_min_std"),
        (dict(posterior_min_std=float("nan")), "posterior_min_std"),
        (dict(posterior_min_std="0.1"), "posterior_min_std"),
        (dict(lag_net_arch=64), "lag_net_arch"),
        (dict(lag_net_arch="64"), "lag_net_arch"),
        (dict(lag_net_arch=[0]), "lag_net_arch"),
        (dict(lag_net_arch=[32.5]), "lag_net_arch"),
        (dict(critic_trains_encoder="False"), "critic_trains_encoder must be True or False"),
        (dict(forward_uses_action=1), "forward_uses_action must be True or False"),
        (dict(aerr_learning_rate=True), "aerr_learning_rate"),
        (dict(latent_bound=True), "latent_bound"),
        (dict(likelihood="unit", reward_variance_floor=0.1), "likelihood='unit' has none"),
        (dict(reward_loss_weight=0.0, reward_uses_obs=True), "reward_uses_obs=True shapes the reward term"),
        (dict(reward_loss_weight=0.0, reward_variance_floor=0.1), "reward_variance_floor=0.1 shapes the reward term"),
        (dict(recall_fraction=0.5), "recall_fraction=0.5 thins the recall of past image frames"),
        (dict(conv_dtype="bfloat16"), "conv_dtype='bfloat16' sets the precision of image convolutions"),
    ],
)
def test_bad_policy_kwargs(policy_kwargs, match):
    with pytest.raises(ValueError, match=match):
        tiny_model(BitMemoryEnv(), policy_kwargs)


def test_latent_bound_keeps_posterior_means_inside(tmp_path):
    bound = 0.02  # below what this tiny model's unbounded means reach (checked on its twin below)
    model = tiny_model(BitMemoryEnv(episode_length=10), dict(latent_bound=bound), learning_starts=30)
    posterior = model.policy.aerr.posterior
    inputs = 100.0 * th.randn(64, posterior.net[0].in_features)
    raw_mean = posterior.net(inputs)[:, : posterior.latent_dim]
    mean = posterior(inputs).mean
    th.testing.assert_close(mean, bound * th.tanh(raw_mean / bound))
    assert mean.abs().max() <= bound and raw_mean.abs().max() > 1.0  # the bound acted (float32 tanh reaches 1)
    model.learn(80)
    assert np.abs(model.replay_buffer.latents).max() <= bound  # what acting and refreshing stored
    twin = tiny_model(BitMemoryEnv(episode_length=10), learning_starts=30)
    twin.learn(80)
    assert np.abs(twin.replay_buffer.latents).max() > bound
    model.save(tmp_path / "bounded")
    assert SAC.load(tmp_path / "bounded", device="cpu").policy.aerr.latent_bound == bound


def test_posterior_norm_keeps_the_bounded_mean_graded(tmp_path):
    bound = 3.0
    model = tiny_model(BitMemoryEnv(episode_length=10), dict(latent_bound=bound, posterior_norm="layer"))
    posterior = model.policy.aerr.posterior
    inputs = 100.0 * th.randn(64, posterior.net[0].in_features)  # raw means far past the bound
    raw_mean = posterior.net(inputs)[:, : posterior.latent_dim]
    assert (raw_mean.abs() > 3 * bound).float().mean() > 0.5
    normalised = (raw_mean - raw_mean.mean(1, keepdim=True)) / raw_mean.std(1, correction=0, keepdim=True)
    expected = bound * th.tanh(normalised / bound)
    th.testing.assert_close(posterior(inputs).mean, expected, atol=1e-4, rtol=1e-4)
    th.testing.assert_close(posterior.mean(inputs), expected, atol=1e-4, rtol=1e-4)  # the acting path too
    # Unit variance over the dimensions: most of the latent stays where tanh has slope.
    assert (expected.abs() < 0.9 * bound).float().mean() > 0.9
    model.save(tmp_path / "normed")
    assert SAC.load(tmp_path / "normed", device="cpu").policy.aerr.posterior.mean_norm
    assert not tiny_model(BitMemoryEnv(episode_length=10)).policy.aerr.posterior.mean_norm


def test_posterior_min_std_floors_the_posterior_only(tmp_path):
    floor = 0.1
    model = tiny_model(BitMemoryEnv(episode_length=10), dict(posterior_min_std=floor))
    aerr = model.policy.aerr
    inputs = th.randn(64, aerr.posterior.net[0].in_features)
    with th.no_grad():  # push the log-std rows far down: without the floor they would give exp(-10)
        last = aerr.posterior.net[-1]
        last.bias[aerr.latent_dim :] = -50.0
    std = aerr.posterior(inputs).log_std.exp()
    th.testing.assert_close(std, th.full_like(std, floor))
    twin = tiny_model(BitMemoryEnv(episode_length=10))
    with th.no_grad():
        twin.policy.aerr.posterior.net[-1].bias[twin.policy.aerr.latent_dim :] = -50.0
    assert twin.policy.aerr.posterior(inputs).log_std.exp().max() < 1e-4  # the default keeps no floor
    prior = aerr.forward_prior_net  # the priors keep theirs: only Z_t ~ q is held off its mean
    assert prior.min_log_std == twin.policy.aerr.forward_prior_net.min_log_std
    model.learn(40)
    model.save(tmp_path / "floored")
    loaded = SAC.load(tmp_path / "floored", device="cpu")
    assert loaded.policy.aerr.posterior_min_std == floor


def test_lag_net_arch_adds_hidden_layers_to_the_lag_heads_only(tmp_path):
    model = tiny_model(BitMemoryEnv(episode_length=10), dict(lag_net_arch=[12, 6]))
    aerr = model.policy.aerr
    widths = [layer.out_features for layer in aerr.lag_torso if isinstance(layer, th.nn.Linear)]
    assert widths == [12, 6] and aerr.lag_head.in_features == 6
    assert aerr.lag_head.out_features == len(model.policy.lags) * aerr.latent_dim
    model.learn(60)  # trains through the lag torso
    latents = th.randn(5, aerr.latent_dim)
    with th.no_grad():
        decoded = aerr.decode(latents)
        for i, lag in enumerate(model.policy.lags):  # one hop of recall is the same slice of the lag heads
            th.testing.assert_close(aerr.lag_mean(latents, lag), decoded.lags[:, i])
    # The other heads read the torso as before: their input widths do not change.
    twin = tiny_model(BitMemoryEnv(episode_length=10)).policy.aerr
    assert len(twin.lag_torso) == 0 and twin.lag_head.in_features == aerr.action_head.in_features
    assert aerr.action_head.in_features == twin.action_head.in_features
    model.save(tmp_path / "lag_mlp")
    loaded = SAC.load(tmp_path / "lag_mlp", device="cpu").policy.aerr
    assert loaded.lag_net_arch == (12, 6)
    with th.no_grad():
        th.testing.assert_close(loaded.decode(latents).lags, decoded.lags)


def test_bad_env_and_buffer():
    with pytest.raises(ValueError, match="Box action space"):
        SAC(AERRPolicy, gym.make("CartPole-v1"))
    nothing_seen = BitMemoryEnv()
    nothing_seen.observation_space = spaces.Dict({})
    with pytest.raises(ValueError, match="empty Dict observation space"):
        SAC(AERRPolicy, nothing_seen)
    box = spaces.Box(-1, 1, (2,), np.float32)
    refused = {
        "the observation space has no elements (shape (0,))": spaces.Box(-1, 1, (0,), np.float32),
        "observation part 'b' has no elements (shape (3, 0))": spaces.Dict(
            {"a": box, "b": spaces.Box(-1, 1, (3, 0), np.float32)}
        ),
        "Dict observation key: '' cannot be one": spaces.Dict({"": box}),
        "Dict observation key: 'a.b' cannot be one": spaces.Dict({"a": box, "a.b": box}),
        "Dict observation key: 'keys' cannot be one": spaces.Dict({"keys": box}),
    }
    for message, space in refused.items():
        with pytest.raises(ValueError, match=re.escape(message)):
            AERRPolicy(space, spaces.Box(-1, 1, (1,), np.float32), lambda _: 1e-3)
    with pytest.raises(ValueError, match="too small for the longest lag"):
        SAC(AERRPolicy, BitMemoryEnv(), buffer_size=20, policy_kwargs=dict(TINY, lags=(1, 8, 32)))
    model = SAC(AERRPolicy, BitMemoryEnv(), learning_starts=0, policy_kwargs=TINY)  # fine for a buffer filled first
    with pytest.raises(ValueError, match=r"learning_starts=0 with 1 env\(s\) and an empty buffer: .* >= 1"):
        model.learn(10)
    two_envs = make_vec_env(lambda: BitMemoryEnv(), n_envs=2)
    model = SAC(AERRPolicy, two_envs, learning_starts=1, policy_kwargs=TINY)
    with pytest.raises(ValueError, match=r"learning_starts=1 with 2 env\(s\) .* use learning_starts >= 2"):
        model.learn(10)
    SAC(AERRPolicy, two_envs, learning_starts=2, batch_size=4, policy_kwargs=TINY).learn(6)  # trains from step 2


def test_non_finite_loss_stops_before_buffer_write():
    model = tiny_model(BitMemoryEnv(episode_length=10), learning_starts=30)
    model.learn(60)
    before = model.replay_buffer.latents.copy()
    with th.no_grad():
        model.policy.aerr.action_head.weight.fill_(float("nan"))
    with pytest.raises(FloatingPointError, match="aerr/recon_action"):
        model.train(gradient_steps=1, batch_size=8)
    np.testing.assert_array_equal(model.replay_buffer.latents, before)


class DictObservation(gym.ObservationWrapper):
    """BitMemoryEnv's vector beside a small image, as a Dict observation."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self.observation_space = gym.spaces.Dict(
            {"vec": env.observation_space, "image": gym.spaces.Box(0, 255, (36, 36, 1), np.uint8)}
        )

    def observation(self, observation: np.ndarray) -> dict:
        image = np.full((36, 36, 1), int(127 + 100 * observation[0]), dtype=np.uint8)
        return {"vec": observation, "image": image}


def test_learn_300_on_dict_observations():
    env = make_vec_env(lambda: DictObservation(BitMemoryEnv(episode_length=10)), n_envs=2, seed=0)
    model = tiny_model(env, dict(features_extractor_kwargs=dict(cnn_output_dim=16)), learning_starts=100)
    model.learn(300)
    assert set(model.policy.aerr.observation_heads) == {"vec", "image"}
    assert np.isfinite(model.logger.name_to_value["aerr/recon_obs"])
    obs = env.reset()
    actions, state = model.predict(obs, None, np.ones(2, dtype=bool), deterministic=True)
    assert actions.shape == (2, 1) and state.latents.shape == (2, 4, 8)


class FramesExtractor(BaseFeaturesExtractor):
    """An extractor that needs its Box's shape (frames, n), as a 1D convolution over frames would."""

    def __init__(self, observation_space: gym.spaces.Box) -> None:
        super().__init__(observation_space, features_dim=8)
        self.linear = th.nn.Linear(int(np.prod(observation_space.shape)), 8)

    def forward(self, observations: th.Tensor) -> th.Tensor:
        assert observations.shape[1:] == self._observation_space.shape, observations.shape
        return self.linear(observations.flatten(1))


@pytest.mark.parametrize("extractor", [None, FramesExtractor], ids=["default", "custom"])
def test_learn_300_on_a_multidimensional_box(extractor):
    # A Box of shape (2, n) (here two stacked observations): the decoder's head gives 2n numbers, as
    # SB3's MlpPolicy reads them, while the trunk gets the Box's own shape. The reconstruction used to
    # compare [B, 2n] heads with [B, 2, n] targets.
    env = make_vec_env(lambda: gym.wrappers.FrameStackObservation(BitMemoryEnv(episode_length=10), 2), n_envs=2, seed=0)
    assert len(env.observation_space.shape) == 2
    model = tiny_model(env, dict(features_extractor_class=extractor), learning_starts=100)
    model.learn(300)
    assert model.policy.obs_lags == (1, 2, 4)  # the past observations are targets too
    for name in ("aerr/recon_obs", "aerr/recall_obs"):
        assert np.isfinite(model.logger.name_to_value[name])
    obs = env.reset()
    actions, state = model.predict(obs, None, np.ones(2, dtype=bool), deterministic=True)
    assert actions.shape == (2, 1) and state.latents.shape == (2, 4, 8)


class CubeObservation(gym.ObservationWrapper):
    """BitMemoryEnv's vector spread over a float Box of shape (2, 3, n): three dimensions, no image."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        n = env.observation_space.shape[0]
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (2, 3, n), np.float32)

    def observation(self, observation: np.ndarray) -> np.ndarray:
        return np.broadcast_to(observation, self.observation_space.shape).astype(np.float32)


def test_learn_300_on_a_three_dimensional_box_that_is_no_image():
    # The loss told images by the target's dimension, so a (2, 3, n) float Box compared its head's
    # [B, 6n] with [B, 2, 3, n]; and the default obs_lags were refused for it (no recall head for 3-D parts).
    env = make_vec_env(lambda: CubeObservation(BitMemoryEnv(episode_length=10)), n_envs=2, seed=0)
    model = tiny_model(env, learning_starts=100)
    model.learn(300)
    assert model.policy.obs_lags == () and model.policy.sac_input == "latent"  # the space's defaults
    assert not model.policy.aerr.image_keys
    assert np.isfinite(model.logger.name_to_value["aerr/recon_obs"])
    with pytest.raises(ValueError, match="obs_lags reconstructs vector Box parts"):
        tiny_model(env, dict(obs_lags=(1, 2)))


def test_policy_save_and_load_alone(tmp_path):
    model = tiny_model(BitMemoryEnv(episode_length=10), learning_starts=30)
    model.learn(60)
    model.policy.save(tmp_path / "policy.pth")
    policy = AERRPolicy.load(tmp_path / "policy.pth", device="cpu")
    assert policy.lags == (1, 2, 4) and policy.latent_dim == 8
    obs = np.random.default_rng(0).normal(size=(3, 3)).astype(np.float32)
    state_a = state_b = None
    for _ in range(3):
        action_a, state_a = model.policy.predict(obs, state_a, deterministic=True)
        action_b, state_b = policy.predict(obs, state_b, deterministic=True)
        np.testing.assert_allclose(action_a, action_b, atol=1e-6)
