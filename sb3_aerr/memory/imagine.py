"""
Imagination (the AERR paper, figure 5): sample ``Z_{t+1} ~ p(Z_{t+1} | Z_t, A_t)`` repeatedly
from the forward prior and decode each latent's observation.

Actions come from a given array, from the agent's actor on the imagined latent (another
policy can be evaluated only with the action-conditioned prior), or, for a model with the
paper's ``p(Z_{t+1} | Z_t)``, from nowhere.
"""

from typing import Any, NamedTuple

import numpy as np
import torch as th

from sb3_aerr.memory.episodes import (
    EpisodeRecord,
    NumpyObs,
    aerr_policy,
    as_latents,
    decoded_to_numpy,
    join_parts,
    seeded,
)


class Imagination(NamedTuple):
    """``n_samples`` imagined rollouts of ``H`` steps from each of ``B`` starting latents; index 0 is the start."""

    observations: NumpyObs  # decoded O_{t+h}: uint8 channel-first frames for images [B, N, H + 1, *obs_shape]
    latents: np.ndarray  # Z_{t+h}                                              [B, N, H + 1, D]
    actions: np.ndarray  # A_{t+h} fed to the forward prior, scaled (zeros without actions) [B, N, H, A]
    first_probs: np.ndarray  # sigmoid of the decoded first-step logit           [B, N, H + 1]


#: Frames decoded in one call at the end of :func:`imagine` (bounds its memory, not its result).
DECODE_CHUNK = 2048


def _require_forward(policy: Any) -> None:
    if "forward" not in policy.aerr.priors:
        raise ValueError(
            "imagine needs the forward prior p(Z_t | Z_{t-1}, A_{t-1}), but this model's priors are "
            f"{policy.aerr.priors}: train it with 'forward' in policy_kwargs['priors']"
        )


def _recorded_actions(start: Any, at: int, horizon: int, action_dim: int) -> np.ndarray:
    """The ``horizon`` recorded actions after step ``at`` of each episode in ``start``, ``[B, H, A]``."""
    records = [start] if isinstance(start, EpisodeRecord) else start
    if not isinstance(records, list | tuple) or not all(isinstance(r, EpisodeRecord) for r in records):
        raise ValueError('actions="record" needs start to be an EpisodeRecord or a list of them')
    rows = []
    for record in records:
        first = at % record.length
        if first + horizon > record.length:
            raise ValueError(f"a recorded episode of {record.length} steps has no {horizon} actions after step {at}")
        rows.append(record.actions[first : first + horizon])
    return np.stack(rows) if rows else np.zeros((0, horizon, action_dim), np.float32)


def _start_latents(
    policy: Any, start: Any, at: int, n_starts: int, n_samples: int, sample: bool
) -> tuple[th.Tensor, int]:
    """
    The starting latents, each repeated ``n_samples`` times, ``[B * N, D]``, and the number of starts ``B``:
    ``start``'s latents (:func:`~sb3_aerr.memory.episodes.as_latents`), or for ``start=None`` ``n_starts``
    draws of ``Z_0`` from the forward prior at an episode start, ``p(Z_0 | z_init)`` (its mean if not ``sample``).
    """
    aerr, device = policy.aerr, policy.device
    if start is not None:
        latents = as_latents(policy, start, at)
        return th.as_tensor(latents, device=device).repeat_interleave(n_samples, dim=0), latents.shape[0]
    if n_starts < 1:
        raise ValueError(f"n_starts must be >= 1, got {n_starts}")
    n = n_starts * n_samples
    zeros = th.zeros((n, aerr.latent_dim), device=device)
    first = aerr.forward_prior(zeros, th.zeros(n, device=device), th.zeros((n, aerr.action_dim), device=device))
    return first.mean + (first.log_std.exp() * th.randn_like(first.mean) if sample else 0.0), n_starts


def _given_actions(actions: Any, batch: int, horizon: int, action_dim: int) -> th.Tensor:
    """Scaled actions given as ``[H, A]`` (the same for every start) or ``[B, H, A]``, as a ``[B, H, A]`` tensor."""
    array = np.asarray(actions, dtype=np.float32)
    if array.ndim == 2:
        array = np.broadcast_to(array, (batch, *array.shape)).copy()
    if array.shape != (batch, horizon, action_dim):
        raise ValueError(
            f"actions have shape {np.asarray(actions).shape}, expected ({horizon}, {action_dim}) or "
            f"({batch}, {horizon}, {action_dim}) (scaled to [-1, 1])"
        )
    return th.as_tensor(array)


def imagine(
    model: Any,
    start: Any = None,
    horizon: int = 16,
    n_samples: int = 1,
    actions: Any = None,
    sample: bool = True,
    at: int = 0,
    n_starts: int = 1,
    deterministic_actions: bool = False,
    seed: int | None = 0,
) -> Imagination:
    """
    Roll the forward prior from latents and decode every imagined observation.

    :param model: an AERR-SAC model (or its policy) with the ``"forward"`` prior
    :param start: starting latents ``Z_t`` (``[D]`` or ``[B, D]``), an :class:`~sb3_aerr.memory.episodes.EpisodeRecord`
        or a list of them (their latent at step ``at``), or ``None``: ``Z_0`` is sampled from
        the forward prior at an episode start, ``p(Z_0 | z_init)`` (the paper's figure 5)
    :param horizon: number of imagined steps ``H``
    :param n_samples: rollouts per starting latent
    :param actions: ``[H, A]`` or ``[B, H, A]`` scaled actions ``A_t .. A_{t+H-1}``; ``"policy"``:
        the agent's actor on each imagined latent; a callable: another policy, given the decoded
        observations of all rollouts (``[B * N, *obs_shape]``, uint8 frames for images) and
        returning scaled actions ``[B * N, A]``; ``"record"``: the recorded actions after
        ``at`` (``start`` must be records); ``None``: no actions, only for a model whose forward
        prior is the paper's ``p(Z_{t+1} | Z_t)`` (``forward_uses_action=False``)
    :param sample: sample each ``Z_{t+1}`` from the prior (the paper); False follows its mean
    :param at: the step of each recorded episode to start from
    :param n_starts: number of starts when ``start`` is ``None``
    :param deterministic_actions: the actor's mean action with ``actions="policy"``
    :param seed: torch seed of all sampling (``None``: the global RNG)
    :return: an :class:`Imagination`
    """
    policy = aerr_policy(model)
    aerr = policy.aerr
    _require_forward(policy)
    if horizon < 0 or n_samples < 1:
        raise ValueError(f"horizon must be >= 0 and n_samples >= 1, got {horizon} and {n_samples}")
    action_dim = aerr.action_dim
    policy.set_training_mode(False)
    use_policy = isinstance(actions, str) and actions == "policy"
    observer = actions if callable(actions) else None  # a policy on the imagined observations
    if isinstance(actions, str) and actions == "record":
        actions = _recorded_actions(start, at, horizon, action_dim)
    elif isinstance(actions, str) and not use_policy:
        raise ValueError(f'actions must be an array, "policy", "record" or None, got {actions!r}')
    if actions is None and aerr.forward_uses_action:
        raise ValueError(
            "this model's forward prior p(Z_t | Z_{t-1}, A_{t-1}) needs actions: pass an array, "
            'actions="policy" or actions="record" (only a model with forward_uses_action=False imagines without)'
        )
    with seeded(seed), th.no_grad():
        device = policy.device
        z, batch = _start_latents(policy, start, at, n_starts, n_samples, sample)  # Z_t [B * N, D]
        given: th.Tensor | None = None
        if actions is not None and not use_policy and observer is None:
            given = _given_actions(actions, batch, horizon, action_dim).to(device)
            given = given.repeat_interleave(n_samples, dim=0)  # [B * N, H, A]
        ones = th.ones(z.shape[0], device=device)
        path, taken = [z], []
        for h in range(horizon):
            if use_policy:
                action = policy.actor(policy.actor_input_from_latent(z), deterministic=deterministic_actions)
            elif observer is not None:
                seen = join_parts(policy, decoded_to_numpy(policy, aerr.decode(z).observations))
                chosen = np.asarray(observer(seen), dtype=np.float32).reshape(z.shape[0], action_dim)
                action = th.as_tensor(np.clip(chosen, -1.0, 1.0), device=device)
            elif given is not None:
                action = given[:, h]
            else:
                action = th.zeros((z.shape[0], action_dim), device=device)
            prior = aerr.forward_prior(z, ones, action)  # p(Z_{t+h+1} | Z_{t+h}, A_{t+h})
            z = prior.mean + (prior.log_std.exp() * th.randn_like(prior.mean) if sample else 0.0)
            path.append(z)
            taken.append(action)
        stacked = th.stack(path, dim=1)  # [B * N, H + 1, D]
        # Decoded in chunks of DECODE_CHUNK frames, so that many starts (imagine_errors) fit in memory.
        chunks = [aerr.decode(z_chunk) for z_chunk in stacked.flatten(0, 1).split(DECODE_CHUNK)]
        frames = [decoded_to_numpy(policy, chunk.observations) for chunk in chunks]
        observations = {
            key: np.concatenate([f[key] for f in frames]).reshape(
                batch, n_samples, horizon + 1, *frames[0][key].shape[1:]
            )
            for key in frames[0]
        }
        first_logits = th.cat([chunk.first_logits.reshape(-1) for chunk in chunks])
        first_probs = th.sigmoid(first_logits).view(batch, n_samples, horizon + 1).cpu().numpy()
        acts = (
            th.stack(taken, dim=1).cpu().numpy()
            if taken
            else np.zeros((batch * n_samples, 0, action_dim), dtype=np.float32)
        )
    return Imagination(
        observations=join_parts(policy, observations),
        latents=stacked.cpu().numpy().reshape(batch, n_samples, horizon + 1, -1).astype(np.float32),
        actions=np.asarray(acts, dtype=np.float32).reshape(batch, n_samples, horizon, action_dim),
        first_probs=first_probs.astype(np.float32),
    )
