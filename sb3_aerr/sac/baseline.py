"""
The paper's SAC baseline (figure 6): one CNN shared by the actor and the critic.

"In the baseline approach, we modified the network to use a convolution network shared
between the actor and critic networks" (AERR paper, section 5). The paper does not say which
loss trains that CNN. This module follows SAC-AE (Yarats et al., 2019,
https://arxiv.org/abs/1910.01741) and DrQ (Kostrikov et al., 2020,
https://arxiv.org/abs/2004.13649): the **critic** loss trains the shared CNN and the actor sees
its features **detached**.

This is the reverse of Stable-Baselines3's own ``share_features_extractor=True``, where the CNN
sits in the actor's optimizer, is trained by the actor loss only, and
``ContinuousCritic.forward`` runs it under ``th.set_grad_enabled(not share_features_extractor)``
so that the critic loss never reaches it.

Here:

- the CNN belongs to the critic (``policy.critic.features_extractor``) and is in
  ``policy.critic.optimizer``; the critic runs it with gradients;
- ``policy.actor.features_extractor`` is the same module object, but the actor computes its
  features under ``th.no_grad()`` and its optimizer holds only the actor's MLP and heads;
- the target critic keeps its own copy of the CNN, updated by Polyak averaging with the rest of
  the critic (SB3's ``SAC.train`` averages ``critic.parameters()``, which include the CNN).

The policy works with stock ``stable_baselines3.SAC`` and its unchanged ``train()``:

.. code-block:: python

    from stable_baselines3 import SAC
    from sb3_aerr.sac.baseline import SharedCnnSACPolicy

    model = SAC(SharedCnnSACPolicy, "RoombaDock-v0", buffer_size=100_000)

Cost note: ``SAC.train`` computes the actor loss through ``critic(obs, actions_pi)``, so the
actor's backward pass still runs through the CNN; the gradient it leaves there is discarded,
since the actor optimizer does not hold the CNN and the critic optimizer zeroes its gradients
before each critic update. The actor's own forward pass through the CNN costs no backward.
"""

from typing import Any

import torch as th
from gymnasium import spaces
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor, NatureCNN
from stable_baselines3.common.type_aliases import PyTorchObs, Schedule
from stable_baselines3.sac.policies import Actor, SACPolicy
from torch import nn

__all__ = ["DetachedFeaturesActor", "SharedCnnSACPolicy"]


class DetachedFeaturesActor(Actor):
    """
    SAC actor whose features extractor is owned, and trained, by someone else (the critic).

    Features are computed without gradient, so the actor loss cannot reach the extractor.
    Same constructor as :class:`stable_baselines3.sac.policies.Actor`.
    """

    def extract_features(self, obs: PyTorchObs, features_extractor: BaseFeaturesExtractor) -> th.Tensor:  # type: ignore[override]
        with th.no_grad():
            features = super().extract_features(obs, features_extractor)
        assert not features.requires_grad
        return features


class SharedCnnSACPolicy(SACPolicy):
    """
    SAC policy with one features extractor (a CNN by default) shared by actor and critic,
    trained by the critic loss and detached for the actor (SAC-AE / DrQ convention).

    It is the baseline of the AERR paper's figure 6. Same parameters as
    :class:`stable_baselines3.sac.policies.CnnPolicy`, except ``share_features_extractor``,
    which this class fixes (shared, critic-trained).

    :param observation_space: Observation space
    :param action_space: Action space
    :param lr_schedule: Learning rate schedule (could be constant)
    :param net_arch: The specification of the policy and value networks (on the CNN features).
    :param activation_fn: Activation function
    :param use_sde: Whether to use State Dependent Exploration or not
    :param log_std_init: Initial value for the log standard deviation
    :param use_expln: Use ``expln()`` function instead of ``exp()`` when using gSDE
    :param clip_mean: Clip the mean output when using gSDE to avoid numerical instability.
    :param features_extractor_class: Features extractor to use (``NatureCNN`` by default).
    :param features_extractor_kwargs: Keyword arguments to pass to the features extractor.
    :param normalize_images: Whether to normalize images or not, dividing by 255.0
    :param optimizer_class: The optimizer to use, ``th.optim.Adam`` by default
    :param optimizer_kwargs: Additional keyword arguments, excluding the learning rate,
        to pass to the optimizer
    :param n_critics: Number of critic networks to create.
    """

    actor: DetachedFeaturesActor

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Box,
        lr_schedule: Schedule,
        net_arch: list[int] | dict[str, list[int]] | None = None,
        activation_fn: type[nn.Module] = nn.ReLU,
        use_sde: bool = False,
        log_std_init: float = -3,
        use_expln: bool = False,
        clip_mean: float = 2.0,
        features_extractor_class: type[BaseFeaturesExtractor] = NatureCNN,
        features_extractor_kwargs: dict[str, Any] | None = None,
        normalize_images: bool = True,
        optimizer_class: type[th.optim.Optimizer] = th.optim.Adam,
        optimizer_kwargs: dict[str, Any] | None = None,
        n_critics: int = 2,
    ):
        super().__init__(
            observation_space,
            action_space,
            lr_schedule,
            net_arch=net_arch,
            activation_fn=activation_fn,
            use_sde=use_sde,
            log_std_init=log_std_init,
            use_expln=use_expln,
            clip_mean=clip_mean,
            features_extractor_class=features_extractor_class,
            features_extractor_kwargs=features_extractor_kwargs,
            normalize_images=normalize_images,
            optimizer_class=optimizer_class,
            optimizer_kwargs=optimizer_kwargs,
            n_critics=n_critics,
            # The critic must run the extractor WITH gradients (ContinuousCritic.forward uses
            # `th.set_grad_enabled(not share_features_extractor)`), so it is told "not shared".
            share_features_extractor=False,
        )
        self.share_features_extractor = True  # for readers: it is shared, the critic trains it

    def _build(self, lr_schedule: Schedule) -> None:
        # The critic owns the CNN and trains it with the TD loss.
        self.critic = self.make_critic(features_extractor=None)
        self.critic.optimizer = self.optimizer_class(
            self.critic.parameters(),
            lr=lr_schedule(1),  # type: ignore[call-arg]
            **self.optimizer_kwargs,
        )
        # The actor reuses that module, detached; its optimizer holds only its own MLP and heads.
        self.actor = self.make_actor(features_extractor=self.critic.features_extractor)
        actor_parameters = [
            p for name, p in self.actor.named_parameters() if not name.startswith("features_extractor.")
        ]
        self.actor.optimizer = self.optimizer_class(
            actor_parameters,
            lr=lr_schedule(1),  # type: ignore[call-arg]
            **self.optimizer_kwargs,
        )
        # The target critic has its own copy of the CNN (Polyak-averaged with the critic).
        self.critic_target = self.make_critic(features_extractor=None)
        self.critic_target.load_state_dict(self.critic.state_dict())
        self.critic_target.set_training_mode(False)

    def make_actor(self, features_extractor: BaseFeaturesExtractor | None = None) -> DetachedFeaturesActor:
        actor_kwargs = self._update_features_extractor(self.actor_kwargs, features_extractor)
        return DetachedFeaturesActor(**actor_kwargs).to(self.device)

    @property
    def shared_features_extractor(self) -> BaseFeaturesExtractor:
        """The CNN shared by actor and critic (trained by the critic)."""
        assert self.actor.features_extractor is self.critic.features_extractor
        return self.critic.features_extractor

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.pop("share_features_extractor", None)
        return data
