"""
Associative memory (the AERR paper, section 4 and use 4): sample latents ``Z ~ p(Z | O)`` for
an observation, the histories it is likely to have come from. :func:`~sb3_aerr.memory.recall.recall`
unrolls them backwards and :func:`~sb3_aerr.memory.imagine.imagine` forwards.
"""

from typing import Any, NamedTuple

import numpy as np
import torch as th

from sb3_aerr.memory.episodes import aerr_policy, as_model_obs, parts_to_tensor, seeded


class Association(NamedTuple):
    """Latents associated with ``B`` observations by ``p(Z | O)``."""

    latents: np.ndarray  # samples Z ~ p(Z | O) (the mean if not sampled) [B, N, D]
    mean: np.ndarray  # mean of p(Z | O)                                     [B, D]
    std: np.ndarray  # standard deviation of p(Z | O)                        [B, D]


def _require_associative(policy: Any) -> None:
    if "associative" not in policy.aerr.priors:
        raise ValueError(
            "associate needs the associative prior p(Z_t | O_t), but this model's priors are "
            f"{policy.aerr.priors}: train it with 'associative' in policy_kwargs['priors']"
        )


def associate(
    model: Any,
    observations: Any,
    n_samples: int = 8,
    sample: bool = True,
    seed: int | None = 0,
) -> Association:
    """
    Latents that the associative prior ``p(Z_t | O_t)`` gives an observation.

    :param model: an AERR-SAC model (or its policy) with the ``"associative"`` prior
    :param observations: one observation or a batch, as the env gives them (channel-last
        images are accepted) or as the replay buffer stores them
    :param n_samples: latents drawn per observation
    :param sample: draw from the prior; False repeats its mean
    :param seed: torch seed of the sampling (``None``: the global RNG)
    :return: an :class:`Association`; flatten its ``latents`` to ``[B * N, D]`` to recall or imagine from them
    :raises ValueError: without the associative prior, or for an observation of the wrong shape
    """
    policy = aerr_policy(model)
    aerr = policy.aerr
    _require_associative(policy)
    if n_samples < 1:
        raise ValueError(f"n_samples must be >= 1, got {n_samples}")
    parts = as_model_obs(policy, observations)
    policy.set_training_mode(False)
    with seeded(seed), th.no_grad():
        obs = parts_to_tensor(policy, parts)
        prior = aerr.associative_prior(aerr.extract_features(aerr.preprocess(obs)))  # p(Z | O) [B, D]
        mean, std = prior.mean, prior.log_std.exp()
        noise = th.randn((mean.shape[0], n_samples, mean.shape[1]), device=mean.device) if sample else 0.0
        latents = mean.unsqueeze(1) + std.unsqueeze(1) * noise  # [B, N, D]
        if not sample:
            latents = latents.expand(-1, n_samples, -1)
    return Association(
        latents=latents.cpu().numpy().astype(np.float32),
        mean=mean.cpu().numpy().astype(np.float32),
        std=std.cpu().numpy().astype(np.float32),
    )
