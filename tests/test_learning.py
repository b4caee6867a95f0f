"""Slow learning checks (``pytest -m slow``): AERR-SAC must beat memoryless SAC where memory matters."""

import numpy as np
import pytest
from stable_baselines3 import SAC as SB3SAC
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.evaluation import evaluate_policy

from sb3_aerr import SAC, AERRPolicy
from sb3_aerr.bench.tasks import BitMemoryEnv

EPISODE = 10  # 9 rewarded steps: memoryless optimum -0.25 each (-2.25), perfect memory 0
STEPS = 6000


def make_env():
    return BitMemoryEnv(episode_length=EPISODE, reward_at_end=True)


@pytest.mark.slow
@pytest.mark.timeout(1800)
def test_aerr_sac_beats_memoryless_sac_on_bit_memory():
    aerr = SAC(
        AERRPolicy,
        make_vec_env(make_env, n_envs=1, seed=0),
        learning_starts=500,
        learning_rate=1e-3,
        batch_size=128,
        seed=0,
        policy_kwargs=dict(
            latent_dim=64,  # 32 was too small: the bit was only weakly decodable and SAC did not use it
            lags=(1, 2, 4, 8),
            encoder_net_arch=[128],
            decoder_net_arch=[128],
            prior_net_arch=[128],
            net_arch=[64, 64],
        ),
    ).learn(STEPS)
    memoryless = SB3SAC(
        "MlpPolicy",
        make_vec_env(make_env, n_envs=1, seed=0),
        learning_starts=500,
        learning_rate=1e-3,
        batch_size=128,
        seed=0,
        policy_kwargs=dict(net_arch=[64, 64]),
    ).learn(STEPS)
    eval_env = make_vec_env(make_env, n_envs=4, seed=123)
    aerr_return, _ = evaluate_policy(aerr, eval_env, n_eval_episodes=40, deterministic=True)
    memoryless_return, _ = evaluate_policy(memoryless, eval_env, n_eval_episodes=40, deterministic=True)
    print(f"mean return over 40 episodes: AERR-SAC {aerr_return:.3f}, memoryless SAC {memoryless_return:.3f}")
    assert memoryless_return < -1.8  # it cannot know the bit: -2.25 at best
    assert aerr_return > -0.75, aerr_return
    assert aerr_return > memoryless_return + 1.0
    assert np.isfinite(aerr.logger.name_to_value["aerr/loss"])


@pytest.mark.slow
@pytest.mark.timeout(1800)
def test_aerr_sac_defaults_learn_pendulum_p():
    """Issue 11's bar: the stock call on Pendulum observed as (cos, sin) only, 20k steps, one seed."""
    import envs  # noqa: F401  (registers Pendulum-P-v0)

    model = SAC("AERRPolicy", "Pendulum-P-v0", seed=0).learn(20_000)
    eval_env = make_vec_env("Pendulum-P-v0", n_envs=1, seed=1_000_000)
    mean_return, _ = evaluate_policy(model, eval_env, n_eval_episodes=10, deterministic=True)
    print(f"AERR-SAC on Pendulum-P-v0 after 20k steps: {mean_return:.1f} over 10 episodes")
    assert mean_return >= -350, mean_return  # full state about -150, memoryless about -1100
