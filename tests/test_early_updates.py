"""SAC's early phase of denser updates (``early_train_freq``, ``early_steps``): counts, saving, bad values."""

from typing import Any

import pytest
from stable_baselines3.common.env_util import make_vec_env

from sb3_aerr import SAC
from sb3_aerr.bench.tasks import BitMemoryEnv

SMALL = dict(
    latent_dim=4, lags=(1, 2), encoder_net_arch=[16], decoder_net_arch=[16], prior_net_arch=[16], net_arch=[16]
)


def small_model(policy: str = "AERRPolicy", n_envs: int = 1, **kwargs: Any) -> SAC:
    """SAC on the bit-memory task, learning from step 20 with batches of 8."""
    env = make_vec_env(lambda: BitMemoryEnv(episode_length=10), n_envs=n_envs, seed=0)
    if policy == "AERRPolicy":
        kwargs["policy_kwargs"] = SMALL
    return SAC(policy, env, learning_starts=20, batch_size=8, seed=0, **kwargs)


@pytest.mark.parametrize("policy", ["AERRPolicy", "MlpPolicy"])
def test_updates_follow_the_early_frequency_then_train_freq(policy):
    model = small_model(policy, train_freq=4, early_train_freq=1, early_steps=60)
    model.learn(60)
    assert model._n_updates == 60 - 20  # one update a step after learning_starts
    model.learn(40, reset_num_timesteps=False)
    assert model._n_updates == 40 + 40 // 4  # then one every train_freq steps


def test_without_an_early_phase_nothing_changes():
    model = small_model(train_freq=4)
    model.learn(100)
    assert model.early_steps == 0 and model._n_updates == 80 // 4


def test_early_phase_counts_every_env_of_a_vec_env():
    model = small_model(n_envs=2, train_freq=2, early_train_freq=1, early_steps=60)
    model.learn(100)
    # num_timesteps grows by 2 a vec step: 20 updates from 20 to 60, then one every 2 vec steps
    assert model._n_updates == (60 - 20) // 2 + (100 - 60) // 2 // 2


def test_early_settings_are_saved(tmp_path):
    small_model("MlpPolicy", early_train_freq=1, early_steps=500).save(tmp_path / "m.zip")
    loaded = SAC.load(tmp_path / "m.zip")
    assert (loaded.early_train_freq, loaded.early_steps) == (1, 500)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(early_train_freq=0), "early_train_freq must be an integer >= 1"),
        (dict(early_train_freq=1.5), "early_train_freq must be an integer >= 1"),
        (dict(early_train_freq=True), "early_train_freq must be an integer >= 1"),
        (dict(early_steps=-1, early_train_freq=1), "early_steps must be an integer >= 0"),
        (dict(early_steps=100), "needs early_train_freq"),
        (dict(early_train_freq=1), "needs early_steps > 0"),
    ],
)
def test_bad_early_settings_are_refused(kwargs, message):
    with pytest.raises(ValueError, match=message):
        small_model("MlpPolicy", **kwargs)
