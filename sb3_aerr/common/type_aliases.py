"""Common data structures of AERR: replay samples, acting memory and network outputs."""

from typing import NamedTuple

import numpy as np
import torch as th

# Observations as the torch side sees them: a tensor, or a dict of tensors for ``spaces.Dict``.
TensorObs = th.Tensor | dict[str, th.Tensor]


class DiagGaussian(NamedTuple):
    """Parameters of a diagonal Gaussian ``N(mean, exp(log_std)^2)``, each ``[batch, latent_dim]``."""

    mean: th.Tensor
    log_std: th.Tensor


class AERRReplayBufferSamples(NamedTuple):
    """
    One batch of single time steps ``t`` from :class:`~sb3_aerr.common.buffers.AERRReplayBuffer`.

    ``L`` is the number of lags, ``D`` the latent size, ``A`` the action size, ``B`` the batch size.
    Context tensors are replay data: they never require grad, so no update backpropagates
    through time.
    """

    observations: TensorObs  # O_t                        [B, *obs_shape]
    prev_actions: th.Tensor  # A_{t-1}, zeros at a start  [B, A]
    firsts: th.Tensor  # first_t as 0/1                   [B, 1]
    context: th.Tensor  # C_t = Z_{t-k} (zeros if absent) [B, L, D]
    context_mask: th.Tensor  # 1 where Z_{t-k} is stored  [B, L]
    context_known: th.Tensor  # 1 where the target of lag k is known: stored, or z_init before the start [B, L]
    latents: th.Tensor  # the stored mu_t (before refresh) [B, D]
    actions: th.Tensor  # A_t                             [B, A]
    rewards: th.Tensor  # R_t                             [B, 1]
    dones: th.Tensor  # terminated (not truncated)        [B, 1]
    next_observations: TensorObs  # O_{t+1}, the terminal observation at an episode end
    next_context: th.Tensor  # C_{t+1} from stored latents; lag 1 is the stored mu_t [B, L, D]
    next_context_mask: th.Tensor  # [B, L]
    latent_ages: th.Tensor  # env steps since mu_t was last written [B]
    positions: np.ndarray  # buffer rows of t             [B]
    env_indices: np.ndarray  # env columns of t           [B]
    next_in_buffer: np.ndarray  # True where t+1 is a stored step (t is no episode end) [B]
    # The TD target's bootstrap step s = t + m, m = the n-step window's length in [1, n_steps] (the
    # window stops at an episode end and before a step whose successor is not stored yet). With
    # n_steps=1 these are the one-step fields above: s = t + 1, the return R_t, discount gamma.
    returns: th.Tensor  # sum_{i<m} gamma^i R_{t+i}                          [B, 1]
    discounts: th.Tensor  # gamma^m                                          [B, 1]
    bootstrap_dones: th.Tensor  # the window ends in a termination          [B, 1]
    bootstrap_observations: TensorObs  # O_s (a terminal observation at an episode end)
    bootstrap_prev_actions: th.Tensor  # A_{s-1}                             [B, A]
    bootstrap_context: th.Tensor  # C_s from stored latents                 [B, L, D]
    bootstrap_context_mask: th.Tensor  # [B, L]
    bootstrap_fresh: th.Tensor  # 1 at the lag k = m, whose Z_{s-k} is Z_t  [B, L]
    bootstrap_positions: np.ndarray  # buffer rows of s                      [B]
    bootstrap_in_buffer: np.ndarray  # True where s is a stored step         [B]
    # O_{t-k} for k in obs_lags, the vector parts flattened and joined; None without obs_lags [B, Lo, O]
    past_observations: th.Tensor | None = None
    past_observations_known: th.Tensor | None = None  # 1 where O_{t-k} is stored in the episode [B, Lo]
    # Image parts with obs_lags: one stored past frame O_{t-k} a sample (uint8), k drawn uniformly
    # among the lags stored in the same episode (or, with recall_draw="steps", among all steps back up
    # to the longest obs lag); zeros where none is                               [B, C, H, W]
    past_images: dict[str, th.Tensor] | None = None
    past_image_lags: th.Tensor | None = None  # position of the drawn k in obs_lags (long; 0 if steps) [B]
    past_image_steps: th.Tensor | None = None  # the drawn frame's step back s, O_{t-s} (long)     [B]
    past_images_known: th.Tensor | None = None  # 1 where a past frame was drawn          [B]


class AERREncoderInputs(NamedTuple):
    """What the posterior ``q(Z_t | O_t, A_{t-1}, first_t, C_t)`` reads for stored steps (replay data)."""

    observations: TensorObs  # O_t                        [B, *obs_shape]
    prev_actions: th.Tensor  # A_{t-1}, zeros at a start  [B, A]
    firsts: th.Tensor  # first_t as 0/1                   [B, 1]
    context: th.Tensor  # C_t = Z_{t-k} (zeros if absent) [B, L, D]
    context_mask: th.Tensor  # 1 where Z_{t-k} is stored  [B, L]


class AERRMemory(NamedTuple):
    """
    Recurrent acting state of an AERR agent, one row per environment.

    It is what ``predict(obs, state, episode_start)`` takes and returns, in the form of
    sb3-contrib's RecurrentPPO, so that ``evaluate_policy`` and ``EvalCallback`` carry it.
    """

    latents: np.ndarray  # Z_{t-1}, Z_{t-2}, ..., Z_{t-H}: index j holds Z_{t-1-j}  [n_envs, H, D]
    prev_actions: np.ndarray  # A_{t-1}, scaled to [-1, 1]; zeros at a start       [n_envs, A]
    episode_steps: np.ndarray  # t, the step of the next observation in its episode [n_envs]


class AERRDecoded(NamedTuple):
    """Outputs of the decoder ``p(X_t, C_t | Z_t)``."""

    observations: dict[str, th.Tensor]  # mean of each observation part (preprocessed scale)
    prev_actions: th.Tensor  # mean of A_{t-1}  [B, A]
    first_logits: th.Tensor  # logit of first_t [B, 1]
    lags: th.Tensor  # mean of Z_{t-k} for each lag k [B, L, D]
    past_observations: th.Tensor | None = None  # mean of O_{t-k} for k in obs_lags [B, Lo, O]


class AERRForward(NamedTuple):
    """Everything one AERR step computes for the loss."""

    observations: dict[str, th.Tensor]  # the preprocessed O_t, split in parts: the reconstruction targets
    features: th.Tensor  # trunk features of O_t [B, F]
    posterior: DiagGaussian  # q(Z_t | X_t, C_t)
    latents: th.Tensor  # Z_t ~ q, reparameterised [B, D]
    decoded: AERRDecoded  # p(X_t, C_t | Z_t)
    priors: dict[str, DiagGaussian]  # each enabled learned prior; "unconditional" is N(0, I) and absent here
    # mean of O_{t-k} (or O_{t-s} with recall_chain) for image parts, decoded from the lag head's Z_{t-k} (or the
    # chain's Z_{t-s}), drawn per sample [n, C, H, W]
    recalled_images: dict[str, th.Tensor] | None = None
    # with the actions A_t given (AERRModel.forward(actions=...)) and the heads enabled:
    rewards: th.Tensor | None = None  # mean of p(R_t | Z_t, A_t), or of p(R_t | Z_t, O_t, A_t) [B, 1]
    # means of p(O_{t+1} | Z_{t+1}) for the vector parts, Z_{t+1} the forward prior's mean given (Z_t, A_t)
    predicted_observations: dict[str, th.Tensor] | None = None
