"""The shared-CNN SAC baseline: the critic trains the CNN, the actor sees it detached."""

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3 import SAC

from sb3_aerr.sac.baseline import DetachedFeaturesActor, SharedCnnSACPolicy

TINY = {"net_arch": [8], "features_extractor_kwargs": {"features_dim": 8}}


class TinyImageEnv(gym.Env):
    """36x36x1 uint8 noise images (SB3's NatureCNN needs at least 36 px), 2-D action."""

    observation_space = spaces.Box(0, 255, (36, 36, 1), np.uint8)
    action_space = spaces.Box(-1.0, 1.0, (2,), np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self._t = 0
        return self.observation_space.sample(), {}

    def step(self, action):
        self._t += 1
        obs = self.np_random.integers(0, 256, (36, 36, 1), dtype=np.uint8)
        return obs, float(-np.sum(np.square(action))), False, self._t >= 20, {}


def _params(module: th.nn.Module) -> list[th.Tensor]:
    return [p.detach().clone() for p in module.parameters()]


def _changed(before: list[th.Tensor], module: th.nn.Module) -> bool:
    return any(not th.equal(a, b) for a, b in zip(before, module.parameters(), strict=True))


@pytest.fixture
def model() -> SAC:
    th.manual_seed(0)
    model = SAC(
        SharedCnnSACPolicy, TinyImageEnv(), buffer_size=200, learning_starts=0, batch_size=8, policy_kwargs=TINY, seed=0
    )
    model.learn(40)  # fills the buffer, and runs a few stock SAC.train updates
    return model


def test_one_cnn_owned_by_critic(model: SAC) -> None:
    policy = model.policy
    assert isinstance(policy, SharedCnnSACPolicy)
    assert isinstance(policy.actor, DetachedFeaturesActor)
    cnn = policy.shared_features_extractor
    assert policy.actor.features_extractor is cnn is policy.critic.features_extractor
    assert policy.critic_target.features_extractor is not cnn
    cnn_ids = {id(p) for p in cnn.parameters()}
    actor_opt_ids = {id(p) for g in policy.actor.optimizer.param_groups for p in g["params"]}
    critic_opt_ids = {id(p) for g in policy.critic.optimizer.param_groups for p in g["params"]}
    assert cnn_ids <= critic_opt_ids
    assert not cnn_ids & actor_opt_ids
    # the actor optimizer holds every other actor parameter
    own = {id(p) for n, p in policy.actor.named_parameters() if not n.startswith("features_extractor.")}
    assert own == actor_opt_ids


def test_actor_loss_leaves_cnn_unchanged_critic_loss_changes_it(model: SAC) -> None:
    policy = model.policy
    cnn = policy.shared_features_extractor
    data = model.replay_buffer.sample(8)  # type: ignore[union-attr]

    # Actor step, exactly as SAC.train does it.
    before_cnn, before_actor = _params(cnn), _params(policy.actor.mu)
    actions_pi, log_prob = policy.actor.action_log_prob(data.observations)
    q_pi = th.cat(policy.critic(data.observations, actions_pi), dim=1)
    actor_loss = (0.1 * log_prob.reshape(-1, 1) - q_pi.min(dim=1, keepdim=True).values).mean()
    policy.actor.optimizer.zero_grad()
    actor_loss.backward()
    policy.actor.optimizer.step()
    assert _changed(before_actor, policy.actor.mu), "the actor loss must train the actor heads"
    assert not _changed(before_cnn, cnn), "the actor loss must leave the shared CNN unchanged"

    # The actor's own features carry no gradient into the CNN.
    policy.critic.optimizer.zero_grad()
    _, log_prob = policy.actor.action_log_prob(data.observations)
    assert not policy.actor.extract_features(data.observations, cnn).requires_grad
    log_prob.sum().backward()
    assert all(p.grad is None for p in cnn.parameters())

    # Critic step: the TD loss trains the CNN.
    before_cnn = _params(cnn)
    q = policy.critic(data.observations, data.actions)
    critic_loss = sum(th.nn.functional.mse_loss(qi, data.rewards) for qi in q)
    policy.critic.optimizer.zero_grad()
    critic_loss.backward()  # type: ignore[union-attr]
    assert all(p.grad is not None for p in cnn.parameters())
    policy.critic.optimizer.step()
    assert _changed(before_cnn, cnn), "the critic loss must train the shared CNN"


def test_stock_sb3_sharing_is_the_reverse() -> None:
    """What the baseline must not be: SB3's share_features_extractor=True (actor-trained CNN)."""
    model = SAC("CnnPolicy", TinyImageEnv(), buffer_size=100, policy_kwargs={**TINY, "share_features_extractor": True})
    cnn_ids = {id(p) for p in model.policy.actor.features_extractor.parameters()}
    critic_opt_ids = {id(p) for g in model.policy.critic.optimizer.param_groups for p in g["params"]}
    actor_opt_ids = {id(p) for g in model.policy.actor.optimizer.param_groups for p in g["params"]}
    assert cnn_ids <= actor_opt_ids and not cnn_ids & critic_opt_ids


def test_full_sac_train_updates_cnn_and_save_load(model: SAC, tmp_path) -> None:
    cnn = model.policy.shared_features_extractor
    before = _params(cnn)
    model.train(gradient_steps=2, batch_size=8)
    assert _changed(before, cnn)
    model.save(tmp_path / "shared")
    loaded = SAC.load(tmp_path / "shared")
    assert isinstance(loaded.policy, SharedCnnSACPolicy)
    assert loaded.policy.actor.features_extractor is loaded.policy.critic.features_extractor
    obs = model.observation_space.sample()[None]
    a1, _ = model.predict(obs, deterministic=True)
    a2, _ = loaded.predict(obs, deterministic=True)
    np.testing.assert_allclose(a1, a2, atol=1e-6)
