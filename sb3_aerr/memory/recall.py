"""
Recall (the AERR paper, figure 1): decode ``Z_T`` into ``(O_T, A_{T-1}, first_T, Z_{T-k})`` and
repeat from the decoded ``Z_{T-k}``, reconstructing the history backwards.

Step by step, the lag-1 head walks ``Z_T -> Z_{T-1} -> Z_{T-2} -> ...``. With ``jump=True``
each step back ``s`` is reached by the largest lags first (``Z_T -> Z_{T-32} -> Z_{T-36} ->
Z_{T-37}`` for ``s = 37`` with lags ``1, 2, 4, ..., 32``), so a frame far back costs few decoder
calls and few compounding hops.
"""

from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np
import torch as th

from sb3_aerr.common.type_aliases import AERRDecoded
from sb3_aerr.memory.episodes import NumpyObs, aerr_policy, as_latents, decoded_to_numpy, join_parts, seeded


class Recollection(NamedTuple):
    """
    What :func:`recall` reconstructs, for ``B`` starting latents and ``S`` steps back
    (``steps_back[0] == 0`` is ``Z_T`` itself when it is asked for).
    """

    steps_back: np.ndarray  # s, ascending                                        [S]
    observations: NumpyObs  # decoded O_{T-s}: uint8 channel-first frames for images [B, S, *obs_shape]
    prev_actions: np.ndarray  # decoded A_{T-s-1}, scaled to [-1, 1]              [B, S, A]
    first_probs: np.ndarray  # sigmoid of the decoded first-step logit at T-s      [B, S]
    latents: np.ndarray  # Z_{T-s} that was decoded                               [B, S, D]
    valid: np.ndarray  # False after a decoded first step (the recalled episode start) [B, S]
    decoder_calls: int  # batched decoder calls made


def hop_parent(step: int, lags: Sequence[int], jump: bool) -> tuple[int, int]:
    """
    The step back that ``step`` is decoded from, and the lag that does it.

    Step by step: ``(step - 1, 1)``. Jumping: ``step`` is split greedily into lags, largest
    first, and the last part is the hop (so ``37 -> (36, 1)``, ``36 -> (32, 4)``, ``32 -> (0, 32)``).
    """
    if step < 1:
        raise ValueError(f"step must be at least 1, got {step}")
    if not jump:
        return step - 1, 1
    rest, last = step, 1
    for lag in sorted(lags, reverse=True):
        while rest >= lag:
            rest -= lag
            last = lag
    return step - last, last


def recall(
    model: Any,
    source: Any,
    max_steps: int = 32,
    steps_back: Sequence[int] | None = None,
    jump: bool = False,
    at: int = -1,
    stop_at_first: bool = True,
    sample: bool = False,
    temperature: float = 1.0,
    seed: int | None = 0,
) -> Recollection:
    """
    Reconstruct the history behind latents, one batched decoder call per step back.

    :param model: an AERR-SAC model (or its policy)
    :param source: latents ``Z_T`` (``[D]`` or ``[B, D]``), or an :class:`~sb3_aerr.memory.episodes.EpisodeRecord`
        or a list of them, whose latent at step ``at`` is used
    :param max_steps: recall steps back ``0 .. max_steps`` (ignored when ``steps_back`` is given)
    :param steps_back: the steps back to decode, e.g. ``[0, 32, 64]``; intermediate latents
        are computed as the hops need them
    :param jump: reach far steps through the largest lags first (few decoder calls); otherwise
        walk the lag-1 head step by step
    :param at: the step of each recorded episode to start from (default: its last)
    :param stop_at_first: mark steps beyond a decoded first step (``sigmoid(logit) > 0.5``) as
        not valid; with ``steps_back`` sparse, only the decoded steps are checked
    :param sample: draw each hop's latent from ``N(mean, temperature^2 I)`` around the lag head's mean
        instead of taking the mean: isotropic noise of a fixed scale, not the lag term's variances (which
        ``likelihood`` may calibrate during training and the model does not store)
    :param temperature: standard deviation of the sampled hops
    :param seed: torch seed of the sampling (``None``: the global RNG)
    :return: a :class:`Recollection`
    """
    policy = aerr_policy(model)
    aerr = policy.aerr
    latents = as_latents(policy, source, at)
    if steps_back is None:
        if max_steps < 0:
            raise ValueError(f"max_steps must be >= 0, got {max_steps}")
        targets = list(range(max_steps + 1))
    else:
        targets = sorted({int(s) for s in steps_back})
        if not targets or targets[0] < 0:
            raise ValueError(f"steps_back must be non-empty and >= 0, got {steps_back!r}")
    lag_index = {lag: i for i, lag in enumerate(aerr.lags)}
    policy.set_training_mode(False)
    known: dict[int, th.Tensor] = {0: th.as_tensor(latents, device=policy.device)}  # Z_{T-s} [B, D]
    decoded: dict[int, AERRDecoded] = {}

    def decode(step: int) -> AERRDecoded:
        if step not in decoded:
            decoded[step] = aerr.decode(latent(step))
        return decoded[step]

    def latent(step: int) -> th.Tensor:
        # Iterative (not recursive) so that thousands of steps back do not hit the recursion limit.
        chain, ancestor = [], step
        while ancestor not in known:
            chain.append(ancestor)
            ancestor = hop_parent(ancestor, aerr.lags, jump)[0]
        for child in reversed(chain):
            parent, lag = hop_parent(child, aerr.lags, jump)
            mean = decode(parent).lags[:, lag_index[lag]]  # predicted Z_{T-parent-lag} [B, D]
            if sample:
                mean = mean + temperature * th.randn_like(mean)
            known[child] = mean
        return known[step]

    with seeded(seed), th.no_grad():
        outputs = [decode(step) for step in targets]
    observations = {
        key: np.stack([part[key] for part in (decoded_to_numpy(policy, out.observations) for out in outputs)], axis=1)
        for key in outputs[0].observations
    }  # [B, S, *shape] each
    first_probs = np.stack([th.sigmoid(out.first_logits[:, 0]).cpu().numpy() for out in outputs], axis=1)  # [B, S]
    valid = np.ones_like(first_probs, dtype=bool)
    if stop_at_first:
        started = np.cumsum(first_probs > 0.5, axis=1)  # decoded first steps at or before each s
        valid = (started - (first_probs > 0.5)) == 0  # no first step strictly before s
    return Recollection(
        steps_back=np.asarray(targets, dtype=np.int64),
        observations=join_parts(policy, observations),
        prev_actions=np.stack([out.prev_actions.cpu().numpy() for out in outputs], axis=1),
        first_probs=first_probs.astype(np.float32),
        latents=np.stack([known[step].cpu().numpy() for step in targets], axis=1).astype(np.float32),
        valid=valid,
        decoder_calls=len(decoded),
    )
