"""
Pure loss functions of AERR-SAC. Each returns its named terms so that every one can be logged.

AERR's loss for one time step (paper, equation 3, with the conditional priors of section 4):
reconstruction of ``O_t``, ``A_{t-1}``, ``first_t`` and each context latent ``Z_{t-k}``, plus
``beta_p * KL(q(Z_t | X_t, C_t) || p)`` for each enabled prior ``p``.
"""

from collections.abc import Mapping, Sequence
from typing import Literal

import torch as th
import torch.nn.functional as F

from sb3_aerr.common.type_aliases import AERRForward, DiagGaussian


def gaussian_kl(q: DiagGaussian, p: DiagGaussian | None = None) -> th.Tensor:
    """
    ``KL(q || p)`` between diagonal Gaussians, summed over the latent dimensions.

    :param q: the posterior
    :param p: the prior; ``None`` is the standard normal ``N(0, I)``
    :return: ``[B]``
    """
    if p is None:
        # KL(N(m, s^2) || N(0, 1)) = 0.5 * (s^2 + m^2 - 1) - log s
        return (0.5 * ((2 * q.log_std).exp() + q.mean.pow(2) - 1.0) - q.log_std).sum(-1)
    var_ratio = (2 * (q.log_std - p.log_std)).exp()
    mean_term = ((q.mean - p.mean) / p.log_std.exp()).pow(2)
    return (0.5 * (var_ratio + mean_term - 1.0) - (q.log_std - p.log_std)).sum(-1)


def intensity_balance_weights(images: th.Tensor, exponent: float, bins: int = 16) -> th.Tensor:
    """
    Per-pixel weights that balance an image batch's reconstruction across intensities.

    A squared-error reconstruction spends its capacity on the pixels that are common: small objects
    of a rare intensity (RoombaDock-v0's dock is about 1% of a frame, the only black pixels) are
    left out of the latent long after the walls and floor are in it. Each pixel's intensity falls in
    one of ``bins`` equal bins over [0, 1]; a bin holding a share ``f`` of the batch's pixels gives
    its pixels the weight ``f ** -exponent``, normalised to mean 1 over the batch. ``exponent=0``
    weights every pixel 1; 1 gives every occupied bin the same total weight.

    :param images: reconstruction targets in [0, 1] ``[B, C, H, W]``
    :param exponent: the balancing exponent, at least 0
    :param bins: number of intensity bins
    :return: weights ``[B, C, H, W]``, without gradient
    """
    with th.no_grad():
        index = (images * bins).long().clamp_(0, bins - 1)
        share = th.bincount(index.flatten(), minlength=bins).to(images.dtype) / index.numel()  # [bins]
        weights = share.clamp_min(1.0 / index.numel()).pow(-exponent)[index]
        return weights / weights.mean()


LIKELIHOODS: tuple[str, ...] = ("unit", "calibrated", "calibrated_dims")
Likelihood = Literal["unit", "calibrated", "calibrated_dims"]
# Floor of a calibrated variance: an error of 1% of a [0, 1] scale is as precise as the loss asks.
MIN_CALIBRATED_VARIANCE = 1e-4


def gaussian_nll(
    squared_error: th.Tensor,
    likelihood: Likelihood,
    known: th.Tensor | None = None,
    min_variance: float | th.Tensor = MIN_CALIBRATED_VARIANCE,
) -> th.Tensor:
    """
    Gaussian negative log-likelihood of a part, per sample, up to ``0.5 * log(2 pi)`` a dimension.

    ``"unit"``: unit variance, ``0.5 * sum(err^2)`` (the paper). ``"calibrated"``: one shared
    variance per part set to its optimum, the batch's mean squared error (sigma-VAE, Rybkin et
    al. 2021, https://arxiv.org/abs/2006.13202), detached and floored at
    ``MIN_CALIBRATED_VARIANCE``: ``0.5 * sum(err^2 / s2 + log s2)``. Its gradient is the unit
    one divided by ``s2``, so the loss keeps paying for precision as the error shrinks, and a
    part's weight no longer depends on its scale. ``"calibrated_dims"``: the same with one variance
    per dimension, so that a dimension of small spread (a latent direction holding a velocity)
    counts as much as a wide one; :func:`aerr_loss` uses it for vector parts and lags, and the
    shared variance for images.

    :param squared_error: ``[B, ...]``
    :param likelihood: ``"unit"``, ``"calibrated"`` or ``"calibrated_dims"``
    :param known: ``[B]`` 1 where the sample's target is known (the others count 0 and are left
        out of the variance)
    :param min_variance: floor of a calibrated variance (a scalar; at least ``MIN_CALIBRATED_VARIANCE``
        applies): the error below which the loss stops paying for precision
    :return: ``[B]``
    """
    batch = squared_error.shape[0]
    weights = th.ones(batch, 1, device=squared_error.device) if known is None else known.view(batch, 1)
    errors = squared_error.reshape(batch, 1, -1)
    return lag_nll(errors, likelihood, weights.to(squared_error.dtype), min_variance)[:, 0]


def lag_nll(
    squared_error: th.Tensor,
    likelihood: Likelihood,
    known: th.Tensor,
    min_variance: float | th.Tensor = MIN_CALIBRATED_VARIANCE,
) -> th.Tensor:
    """
    :func:`gaussian_nll` of several parts at once, each lag's latent a part of its own (the one
    implementation: :func:`gaussian_nll` is the case of one part).

    :param squared_error: ``[B, L, D]``
    :param likelihood: as in :func:`gaussian_nll`
    :param known: ``[B, L]``, 1 where the lag's target is known
    :param min_variance: as in :func:`gaussian_nll`
    :return: ``[B, L]``, 0 where the target is unknown
    """
    if likelihood == "unit":
        return 0.5 * squared_error.sum(-1) * known
    if likelihood not in LIKELIHOODS:
        raise ValueError(f"likelihood must be one of {LIKELIHOODS}, got {likelihood!r}")
    dims = squared_error.shape[-1]
    with th.no_grad():
        weighted = squared_error * known.unsqueeze(-1)  # [B, L, D]
        n_known = known.sum(0).clamp_min(1.0)  # [L]
        if likelihood == "calibrated":  # one variance per lag [L, 1]
            variance = (weighted.sum((0, 2)) / (n_known * dims)).unsqueeze(-1)
        else:  # one per lag and dimension [L, D]
            variance = weighted.sum(0) / n_known.unsqueeze(-1)
        floor = th.as_tensor(min_variance, dtype=variance.dtype, device=variance.device).clamp_min(
            MIN_CALIBRATED_VARIANCE
        )
        variance = th.maximum(variance, floor).expand(-1, dims)  # [L, D]
    nll = 0.5 * ((squared_error / variance).sum(-1) + variance.log().sum(-1))  # [B, L]
    return nll * known


def _image_likelihood(likelihood: Likelihood) -> Likelihood:
    """An image part's likelihood: ``"calibrated_dims"`` means one shared variance for the image."""
    return "calibrated" if likelihood == "calibrated_dims" else likelihood


def _known_mean(squared_error: th.Tensor, known: th.Tensor) -> th.Tensor:
    """Mean squared error a dimension over the known targets: ``squared_error`` ``[B, L, D]``, ``known`` ``[B, L]``."""
    n_known = (known.sum() * squared_error.shape[-1]).clamp_min(1.0)
    return (squared_error.detach() * known.unsqueeze(-1)).sum() / n_known


def _observation_nll(
    targets: Mapping[str, th.Tensor],
    reconstructions: Mapping[str, th.Tensor],
    likelihood: Likelihood,
    obs_balance: float,
) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
    """
    The observation term of :func:`aerr_loss`, summed over the parts.

    :param targets: the preprocessed ``O_t`` by part (images [B, C, H, W] on the decoder's scale)
    :param reconstructions: the decoder's means by part (vector parts flattened, [B, O])
    :param likelihood: as in :func:`aerr_loss` (an image part gets one shared variance)
    :param obs_balance: exponent of :func:`intensity_balance_weights` for image parts (0: none)
    :return: the (balanced) NLL, the plain NLL and the mean squared error, each a batch mean
    """
    device = next(iter(targets.values())).device
    recon_obs, recon_obs_plain, mse_obs = (th.zeros((), device=device) for _ in range(3))
    for key, target in targets.items():
        # The image decoder draws [B, C, H, W]; a vector head gives its part flattened, [B, O] (a Box
        # of shape (2, n) is 2n numbers, as is a 3-D Box that is no image).
        image = reconstructions[key].dim() == 4
        if not image:
            target = target.reshape(target.shape[0], -1)
        squared_error = (reconstructions[key] - target.float()).pow(2)
        part_likelihood = _image_likelihood(likelihood) if image else likelihood
        plain = gaussian_nll(squared_error, part_likelihood).mean()
        recon_obs_plain = recon_obs_plain + plain
        mse_obs = mse_obs + squared_error.detach().mean()
        if obs_balance > 0 and image:
            balanced = squared_error * intensity_balance_weights(target.float(), obs_balance)
            recon_obs = recon_obs + gaussian_nll(balanced, part_likelihood).mean()
        else:
            recon_obs = recon_obs + plain
    return recon_obs, recon_obs_plain, mse_obs


def _past_frame_nll(
    recalled_images: Mapping[str, th.Tensor],
    past_images: Mapping[str, th.Tensor],
    known: th.Tensor,
    likelihood: Likelihood,
) -> tuple[th.Tensor, th.Tensor]:
    """
    The past-frame recall term of :func:`aerr_loss`, summed over the image parts.

    :param recalled_images: the decoded past frames ``O_{t-k}`` (``O_{t-s}`` with ``recall_chain``), [n, C, H, W]
    :param past_images: the stored past frames by part (the decoder's scale), [n, C, H, W]
    :param known: 1 where a past frame was drawn, [n]
    :param likelihood: as in :func:`aerr_loss` (one shared variance an image)
    :return: the NLL (a batch mean) and the mean squared error over the drawn frames
    """
    nll_sum = th.zeros((), device=known.device)
    mse = th.zeros((), device=known.device)
    for key, recalled in recalled_images.items():
        assert recalled.shape == past_images[key].shape, (recalled.shape, past_images[key].shape)
        frame_error = (recalled - past_images[key].float()).pow(2)  # [n, C, H, W]
        nll_sum = nll_sum + gaussian_nll(frame_error, _image_likelihood(likelihood), known).mean()
        mse = mse + _known_mean(frame_error.flatten(1).unsqueeze(1), known.view(-1, 1))  # [n, 1, CHW], [n, 1]
    return nll_sum, mse


def aerr_loss(
    forward: AERRForward,
    prev_actions: th.Tensor,
    firsts: th.Tensor,
    context: th.Tensor,
    context_known: th.Tensor,
    lags: Sequence[int],
    betas: Mapping[str, float],
    obs_weight: float = 1.0,
    action_weight: float = 1.0,
    first_weight: float = 1.0,
    lag_weight: float = 1.0,
    obs_balance: float = 0.0,
    likelihood: Likelihood = "unit",
    past_observations: th.Tensor | None = None,
    past_known: th.Tensor | None = None,
    obs_lags: Sequence[int] = (),
    recall_weight: float = 1.0,
    past_images: Mapping[str, th.Tensor] | None = None,
    past_images_known: th.Tensor | None = None,
    rewards: th.Tensor | None = None,
    reward_weight: float = 1.0,
    reward_variance_floor: float = 0.0,
    next_observations: Mapping[str, th.Tensor] | None = None,
    predict_weight: float = 1.0,
) -> dict[str, th.Tensor]:
    """
    The AERR loss of a batch of single time steps, as named terms (each a scalar mean over the batch).

    Reconstruction terms are Gaussian negative log-likelihoods (:func:`gaussian_nll`: unit
    variance, half the summed squared error; a calibrated shared variance per part; or, with
    ``"calibrated_dims"``, one calibrated variance per dimension of vector parts and lags) for each
    observation part, the previous action and each lag's latent, and the binary cross-entropy
    for ``first_t``. A lag whose target is unknown (overwritten in the replay buffer) is left out;
    a lag before the episode start has the target ``z_init = 0``.

    :param forward: the output of :meth:`AERRModel.forward`
    :param prev_actions: ``A_{t-1}`` ``[B, A]``
    :param firsts: ``first_t`` ``[B, 1]``
    :param context: stored ``Z_{t-k}``, zeros where absent ``[B, L, D]``
    :param context_known: 1 where the lag target is known ``[B, L]``
    :param lags: the lags, for the term names
    :param betas: KL weight of each enabled prior, by name (``unconditional`` is ``N(0, I)``)
    :param obs_weight: weight of the observation term
    :param action_weight: weight of the previous-action term
    :param first_weight: weight of the first-step term
    :param lag_weight: weight of each lag term
    :param obs_balance: exponent of :func:`intensity_balance_weights` for image parts (0: plain
        squared error); ``recon_obs`` is then the balanced term and ``recon_obs_plain`` the plain one
    :param likelihood: ``"unit"`` (the paper), ``"calibrated"`` or ``"calibrated_dims"`` variances, see
        :func:`gaussian_nll`. Under a calibrated likelihood the mean squared errors a dimension (the
        calibrated variances) are returned too: ``mse_obs``, ``mse_action``, ``mse_lags`` and, where those
        terms ran, ``mse_reward``, ``mse_predict``, ``mse_recall`` and ``mse_recall_image``
    :param past_observations: the stored ``O_{t-k}`` for ``k`` in ``obs_lags`` ``[B, Lo, O]`` (zeros where
        unknown), when the model reconstructs them (``AERRModel(obs_lags=...)``)
    :param past_known: 1 where ``O_{t-k}`` is stored in the same episode ``[B, Lo]``
    :param obs_lags: the lags of ``past_observations``, for the term names
    :param recall_weight: weight of each past-observation term (and of the past-frame term)
    :param past_images: for image parts with ``obs_lags``: one stored past frame ``O_{t-k}`` for each of
        the first ``n <= B`` samples (the decoder's scale, e.g. [0, 1]), the target of
        ``forward.recalled_images`` ``[n, C, H, W]``
    :param past_images_known: 1 where a past frame was drawn ``[n]``
    :param rewards: ``R_t`` ``[B, 1]``, the target of ``forward.rewards`` (the reward head)
    :param reward_weight: weight of the reward term
    :param reward_variance_floor: with a calibrated likelihood, the reward's calibrated variance is at
        least this fraction of the variance of the batch's rewards: the term stops paying for precision
        once the head explains ``1 - reward_variance_floor`` of it (0: the plain calibrated variance)
    :param next_observations: the preprocessed ``O_{t+1}`` by part, the targets of
        ``forward.predicted_observations`` (the one-step prediction)
    :param predict_weight: weight of the one-step prediction term
    :return: ``loss`` (the total), ``recon_obs``, ``recon_action``, ``recon_first``, ``recon_lag_<k>``
        for each lag, ``recon_lags`` (their sum), with ``obs_lags`` ``recall_obs_<k>`` for each and
        ``recall_obs`` (their sum) for vector parts and ``recall_image`` (the image NLL of the drawn
        past frame, an estimate of the mean over the stored lags) for image parts, ``recon_reward``
        and ``predict_obs`` where those heads ran, ``recon_obs_plain`` with ``obs_balance``, the ``mse_*``
        terms of a calibrated likelihood, and ``kl_<prior>`` for each prior
    """
    decoded = forward.decoded
    batch = prev_actions.shape[0]
    terms: dict[str, th.Tensor] = {}
    recon_obs, recon_obs_plain, mse_obs = _observation_nll(
        forward.observations, decoded.observations, likelihood, obs_balance
    )
    terms["recon_obs"] = recon_obs
    if obs_balance > 0:
        terms["recon_obs_plain"] = recon_obs_plain
    action_error = (decoded.prev_actions - prev_actions).pow(2)  # [B, A]
    terms["recon_action"] = gaussian_nll(action_error, likelihood).mean()
    terms["recon_first"] = F.binary_cross_entropy_with_logits(decoded.first_logits, firsts.view(batch, 1))
    lag_squared_errors = (decoded.lags - context).pow(2)  # [B, L, D]
    lag_errors = lag_nll(lag_squared_errors, likelihood, context_known)  # [B, L]
    for i, lag in enumerate(lags):
        terms[f"recon_lag_{lag}"] = lag_errors[:, i].mean()
    terms["recon_lags"] = lag_errors.sum(1).mean()
    recall_squared_errors = None
    if obs_lags and decoded.past_observations is not None:  # vector parts (image parts: recalled_images)
        if past_observations is None or past_known is None:
            raise ValueError("the decoder recalls past observations (obs_lags), but the batch has none")
        recall_squared_errors = (decoded.past_observations - past_observations).pow(2)  # [B, Lo, O]
        recall_errors = lag_nll(recall_squared_errors, likelihood, past_known)  # [B, Lo]
        for i, lag in enumerate(obs_lags):
            terms[f"recall_obs_{lag}"] = recall_errors[:, i].mean()
        terms["recall_obs"] = recall_errors.sum(1).mean()
    recall_image_mse = None
    if forward.recalled_images is not None:
        if past_images is None or past_images_known is None:
            raise ValueError("the forward pass recalled past frames, but the batch has no past_images")
        terms["recall_image"], recall_image_mse = _past_frame_nll(
            forward.recalled_images, past_images, past_images_known, likelihood
        )
    reward_error = None
    if forward.rewards is not None:
        if rewards is None:
            raise ValueError("the model predicted the rewards (reward head), but no rewards were given")
        reward_error = (forward.rewards - rewards.view(batch, 1)).pow(2)  # [B, 1]
        floor = reward_variance_floor * rewards.detach().float().var(correction=0) if reward_variance_floor > 0 else 0.0
        terms["recon_reward"] = gaussian_nll(reward_error, likelihood, min_variance=floor).mean()
    predict_error = None
    if forward.predicted_observations is not None:
        if next_observations is None:
            raise ValueError("the model predicted O_{t+1} (predict_next), but no next observations were given")
        terms["predict_obs"] = th.zeros((), device=prev_actions.device)
        predict_error = th.zeros((), device=prev_actions.device)
        for key, predicted in forward.predicted_observations.items():
            error = (predicted - next_observations[key].float().reshape(batch, -1)).pow(2)  # [B, O]
            terms["predict_obs"] = terms["predict_obs"] + gaussian_nll(error, likelihood).mean()
            predict_error = predict_error + error.detach().mean()
    if likelihood != "unit":
        with th.no_grad():
            if reward_error is not None:
                terms["mse_reward"] = reward_error.detach().mean()
            if predict_error is not None:
                terms["mse_predict"] = predict_error
            terms["mse_obs"] = mse_obs
            terms["mse_action"] = action_error.detach().mean()
            terms["mse_lags"] = _known_mean(lag_squared_errors, context_known)
            if recall_squared_errors is not None and past_known is not None:
                terms["mse_recall"] = _known_mean(recall_squared_errors, past_known)
            if recall_image_mse is not None:
                terms["mse_recall_image"] = recall_image_mse
    total = (
        obs_weight * terms["recon_obs"]
        + action_weight * terms["recon_action"]
        + first_weight * terms["recon_first"]
        + lag_weight * terms["recon_lags"]
    )
    if "recall_obs" in terms:
        total = total + recall_weight * terms["recall_obs"]
    if "recall_image" in terms:
        total = total + recall_weight * terms["recall_image"]
    if "recon_reward" in terms:
        total = total + reward_weight * terms["recon_reward"]
    if "predict_obs" in terms:
        total = total + predict_weight * terms["predict_obs"]
    for name, beta in betas.items():
        prior = None if name == "unconditional" else forward.priors[name]
        terms[f"kl_{name}"] = gaussian_kl(forward.posterior, prior).mean()
        total = total + beta * terms[f"kl_{name}"]
    terms["loss"] = total
    return terms


def scale_gradient(x: th.Tensor, scale: float) -> th.Tensor:
    """
    ``x`` unchanged in the forward pass, its gradient multiplied by ``scale`` in the backward pass.

    :param x: any tensor
    :param scale: the gradient's factor (0: ``x`` detached, 1: ``x`` itself)
    """
    if scale == 1.0:
        return x
    return x * scale + x.detach() * (1.0 - scale)


def sac_critic_loss(current_q_values: Sequence[th.Tensor], target_q_values: th.Tensor) -> th.Tensor:
    """
    SAC's critic loss: half the summed MSE of each Q-network against the (detached) TD target.

    :param current_q_values: ``Q_i(x_t, a_t)`` of each critic on what it reads of step ``t``
        (``critic_input``: the latent, maybe beside the features), each [B, 1]
    :param target_q_values: the TD target ``R_t^(m) + gamma^m (1 - d) (min_i Q'_i(x_s, a') - alpha log pi(a'|x_s))``,
        ``s = t + m`` (``m = 1`` with one-step targets), [B, 1]
    """
    return 0.5 * sum(F.mse_loss(q, target_q_values) for q in current_q_values)  # type: ignore[return-value]


def sac_actor_loss(log_prob: th.Tensor, min_q_pi: th.Tensor, ent_coef: th.Tensor) -> th.Tensor:
    """
    SAC's actor loss ``E[alpha * log pi(a|z) - min_i Q_i(z, a)]``.

    :param log_prob: ``log pi(a|z)`` of actions sampled from the policy, [B, 1] or [B]
    :param min_q_pi: ``min_i Q_i(z, a)`` of the same actions, the same shape
    :param ent_coef: the entropy coefficient ``alpha`` (detached), one value ([1] with ``ent_coef="auto"``)
    """
    return (ent_coef * log_prob - min_q_pi).mean()
