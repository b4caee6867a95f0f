"""The dock probe benchmark: the ridge probe on known features, and recording from both kinds of agent."""

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import VecTransposeImage

import envs  # noqa: F401  (registers RoombaDock-v0)
from sb3_aerr import SAC, AERRPolicy
from sb3_aerr.bench import dock_probe
from sb3_aerr.sac.baseline import SharedCnnSACPolicy
from tests.test_cli_errors import cli_error

TINY = dict(
    latent_dim=8,
    lags=(1, 2),
    encoder_net_arch=[16],
    decoder_net_arch=[16],
    prior_net_arch=[16],
    net_arch=[16],
    image_channels=(4, 4, 4),
    features_extractor_kwargs=dict(features_dim=16, channels=(4, 4, 4)),
)


def synthetic(n_episodes: int = 20, steps: int = 50, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    bearing = rng.uniform(-np.pi, np.pi, n_episodes * steps)
    distance = rng.uniform(0.2, 4.0, bearing.size)
    in_view = (np.abs(bearing) <= np.radians(37.5)).astype(float)
    targets = np.c_[np.cos(bearing), np.sin(bearing), distance, in_view]
    return targets, np.repeat(np.arange(n_episodes), steps)


def test_probe_reads_informative_features_and_not_noise() -> None:
    targets, episodes = synthetic()
    rng = np.random.default_rng(1)
    informative = np.c_[
        targets[:, :3] + 0.01 * rng.standard_normal((len(targets), 3)), rng.standard_normal((len(targets), 5))
    ]
    good = dock_probe.probe(informative, targets, episodes)
    assert good["bearing_err_in_view"] < 2.0 and good["bearing_err_out_of_view"] < 2.0
    assert good["distance_r2_in_view"] > 0.99 and good["distance_r2_out_of_view"] > 0.99
    noise = dock_probe.probe(rng.standard_normal((len(targets), 8)), targets, episodes)
    assert noise["bearing_err_out_of_view"] > 45.0 and noise["distance_r2_out_of_view"] < 0.05
    # the constant guess is the no-information reference, whatever the features
    assert noise["bearing_err_const_out_of_view"] == pytest.approx(good["bearing_err_const_out_of_view"])
    assert good["n_in_view"] + good["n_out_of_view"] == (episodes >= 10).sum()  # the held-out half


@pytest.mark.parametrize("policy", [AERRPolicy, SharedCnnSACPolicy], ids=["aerr", "shared_cnn"])
def test_record_from_either_agent(policy: type) -> None:
    env = VecTransposeImage(make_vec_env("RoombaDock-v0", n_envs=1, env_kwargs=dict(image_size=36)))
    kwargs = TINY if policy is AERRPolicy else dict(net_arch=[16], features_extractor_kwargs=dict(features_dim=16))
    model = SAC(policy, env, policy_kwargs=kwargs, buffer_size=100, seed=0, device="cpu")
    features, targets, episodes = dock_probe.record(model, env, n_episodes=2, random_share=0.2)
    assert features.shape == (len(targets), 8 if policy is AERRPolicy else 16)
    assert np.all(np.isfinite(features)) and set(episodes) == {0, 1}
    np.testing.assert_allclose(targets[:, 0] ** 2 + targets[:, 1] ** 2, 1.0, rtol=1e-6)
    assert set(targets[:, 3]) <= {0.0, 1.0} and targets[:, 2].min() >= 0.0
    env.close()
    # the first episode is the held-out probe room, not the room a seed-0 run trains in first
    probe_room = gym.make("RoombaDock-v0", image_size=36)
    start = probe_room.reset(seed=dock_probe.PROBE_ENV_SEED)[1]["distance_to_dock"]
    assert targets[0, 2] == pytest.approx(start)
    assert start != pytest.approx(probe_room.reset(seed=0)[1]["distance_to_dock"])
    probe_room.close()


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--episodes", "1"], "--episodes must be at least 2"),
        (["--params", "learning_starts:5"], "--params makes a variant: name it with --tag"),
        (["--tag", "a b"], "--tag must be letters, digits"),
    ],
)
def test_bad_arguments(capsys: pytest.CaptureFixture[str], argv: list[str], message: str) -> None:
    assert message in cli_error(capsys, dock_probe.main, argv)
