"""Policies of AERR-SAC: SAC's actor and critic on the latent of a recurrent conditional VAE."""

import copy
from collections.abc import Mapping, Sequence
from typing import Any, cast

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.policies import ContinuousCritic
from stable_baselines3.common.preprocessing import is_image_space
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor, CombinedExtractor, FlattenExtractor
from stable_baselines3.common.type_aliases import PyTorchObs, Schedule
from stable_baselines3.common.utils import get_parameters_by_name
from stable_baselines3.sac.policies import SACPolicy
from torch import nn

from sb3_aerr.common.checks import (
    check_count,
    check_observation_space,
    check_positive_or_none,
    check_unit_interval,
    check_weight,
    check_widths,
)
from sb3_aerr.common.losses import LIKELIHOODS
from sb3_aerr.common.torch_layers import (
    CONV_LAYERS,
    DEFAULT_LAGS,
    DEFAULT_LATENT_DIM,
    PRIOR_NAMES,
    AERRCnnExtractor,
    AERRModel,
    GaussianHead,
    LatentExtractor,
    default_channels,
    observation_parts,
    recall_dim,
    recallable,
    validate_aerr_config,
    validate_conv_layers,
    validate_obs_lags,
)
from sb3_aerr.common.type_aliases import AERRMemory


def _batch_size(observation: PyTorchObs) -> int:
    """Number of observations in a (possibly Dict) batch."""
    return next(iter(observation.values())).shape[0] if isinstance(observation, dict) else observation.shape[0]


# Defaults of AERRPolicy that depend on the observation space (as SB3 picks its extractor by space).
# Images: the paper's sizes, with the trunk and objective that measured best on the sharp-recall
# ablations (docs/results/recall). Vectors: a latent and MLPs sized to the observation, at most 2x
# SB3's SAC("MlpPolicy") per update (the speed issue), and the settings that measured best on the
# POMDP benchmark (docs/results/pomdp).
STRIDE2_LAYERS: tuple[tuple[int, int, int], ...] = ((4, 2, 1),) * 4
# A 4x4 stride-4 patch layer (each 4x4 block of pixels to one cell, as a ViT's patch embedding), then two
# 4x4 stride-2 layers; the decoder mirrors it and draws each block's 16 pixels from a 3x3 neighbourhood of
# cells (a sub-pixel conv). No layer runs on the full-size image.
PATCH_LAYERS: tuple[tuple[int, int, int], ...] = ((4, 4, 0), (4, 2, 1), (4, 2, 1))
IMAGE_DEFAULTS: dict[str, Any] = dict(
    latent_dim=DEFAULT_LATENT_DIM,
    lags=DEFAULT_LAGS,
    # The paper fixes the latent (512) and the lags, not these widths. Measured with the patch layers
    # (docs/bench.md, 2026-12-23): MLPs of 256 save about 5% of an 84 px update; with filters 16-32-64 as
    # well it is 0.70x SB3's CnnPolicy against about 1.0x, but the worst frame recalled with lag jumps was
    # 1.0 dB lower on two seeds, so 512 and 32-64-64 stay.
    encoder_net_arch=(512,),
    # No hidden layer in the decoder torso: the heads of p(O_t, A_{t-1}, first_t, Z_{t-k} | Z_t) read
    # tanh(Z_t) directly. Measured on held-out RoombaDock episodes (docs/results/recall, sections 8
    # and 9): at 64 px, three seeds each, every frame 21.1-21.4 against 20.4-20.6 dB with a hidden
    # layer, the worst frame recalled with lag jumps 15.7-16.9 against 14.4-14.9 dB; at 84 px, one seed
    # each, 21.2 against 20.6 dB, 15.4 against 12.4 dB, and step by step 12.4 against 7.3 dB. Until
    # 2026-12-21 this was (512,); files saved before format 1 load with it (LEGACY_IMAGE_DEFAULTS), later
    # files record their own.
    decoder_net_arch=(),
    prior_net_arch=(512,),
    # Measured on held-out RoombaDock episodes (docs/results/recall): a 4x4 stride-4 patch layer and
    # two 4x4 stride-2 layers (section 17: at 64 px and 3000 updates, three seeds, every frame 21.3-21.7
    # against 21.1-21.4 dB with four stride-2 layers, the worst frames recalled level; the 84 px update
    # about 3x cheaper, docs/bench.md; until 2026-12-23 STRIDE2_LAYERS, which kept the dock's small
    # structure that an 8x8 stride-4 first layer with 3x3 layers after it lost, +6 dB on the current
    # frame); a shared calibrated variance for the image (sigma-VAE) so that the pixels are not swamped
    # by the lag and KL terms; past frames O_{t-k} decoded from the lag head's Z_{t-k} as data targets;
    # a bounded latent, without which these fits grew it without end.
    conv_layers=PATCH_LAYERS,
    likelihood="calibrated_dims",
    lag_loss_weight=1.0,
    obs_lags="lags",
    latent_bound=3.0,
    posterior_norm="none",
    # Measured on held-out RoombaDock episodes (docs/results/recall, section 16): the past frame of an update
    # drawn at any step back up to 32 and reached from Z_t as recall reaches it ("both": half by lag jumps,
    # half step by step) lifted the worst step-by-step frame at 3000 updates (three seeds, 14.4-16.2 against
    # 13.2-13.6 dB), but a 75-minute fit with it (17 600 updates) recalled worse than the shipped one-hop fit
    # (22 200 updates) on every frame (22.5 against 24.0 dB), with jumps (15.4 against 17.1) and 1 step back
    # (19.7 against 24.9), its latent near the bound (norm 30 of 34). So one hop stays the default; this was
    # "both" for part of 2026-12-23, and files record their own (AERR save format 5; before it, "none").
    recall_chain="none",
    sac_input="latent",  # SAC reads mu_t (the paper)
    reward_loss_weight=0.0,
    predict_loss_weight=0.0,
    reward_warmup_steps=0,
)
# What image models were built with before 2026-12-15 (the paper's objective and the NatureCNN-like
# trunk): a checkpoint saved then, without these keys in its policy_kwargs, loads with them.
LEGACY_IMAGE_DEFAULTS: dict[str, Any] = {
    **IMAGE_DEFAULTS,
    "decoder_net_arch": (512,),
    "conv_layers": CONV_LAYERS,
    "likelihood": "unit",
    "lag_loss_weight": 1.0,
    "obs_lags": (),
    "latent_bound": None,
}
# Settings added later, and what a file saved before them (AERR save format < 2) was built with.
PRE_FORMAT2_DEFAULTS: dict[str, Any] = {"reward_loss_weight": 0.0, "predict_loss_weight": 0.0}
PRE_FORMAT3_DEFAULTS: dict[str, Any] = {"reward_warmup_steps": 0}
PRE_FORMAT4_DEFAULTS: dict[str, Any] = {"posterior_norm": "none"}
PRE_FORMAT5_DEFAULTS: dict[str, Any] = {"recall_chain": "none"}
PRE_FORMAT6_DEFAULTS: dict[str, Any] = {"sac_input": "latent"}
VECTOR_DEFAULTS: dict[str, Any] = dict(
    latent_dim=32,
    lags=(1, 2, 4, 8),
    encoder_net_arch=(256,),
    decoder_net_arch=(256,),
    prior_net_arch=(256,),
    # Measured on Pendulum-P (docs/results/pomdp): reconstructing the past observations themselves
    # (data targets) at every lag, per-dimension calibrated variances and lag terms weighted 0.05
    # took AERR-SAC from no better than memoryless to the full-state oracle's return.
    likelihood="calibrated_dims",
    lag_loss_weight=0.05,
    obs_lags="lags",  # the same as lags
    conv_layers=None,  # no image part
    # Measured on LunarLander-P and both Pendulum tasks (docs/results/pomdp, sections 13-15, two seeds
    # each): unbounded, one LunarLander-P latent grew through its own recurrence to a norm of 1639 and
    # the run collapsed; 10 * tanh(m / 10) held the stored norms under 16 there and scored -45 over
    # 30k-60k against -116 unbounded, level on Pendulum-V (-177 against -174 at 20k) and Pendulum-P.
    # A bound of 3 slowed Pendulum-V (-255). Until 2026-12-22 vectors were unbounded (None); files saved
    # before AERR save format 1 load so (LEGACY_VECTOR_DEFAULTS), later files record their own.
    latent_bound=10.0,
    posterior_norm="none",
    recall_chain="none",  # vector parts recall through their own head, not the lag heads
    # Measured on pomdp-baselines' tasks (docs/results/pomdp, section 23, under rule_latent_past.md, written
    # before its runs): the actor and critic read mu_t beside the decoder's recall of O_{t-1}, O_{t-2}, O_{t-4},
    # O_{t-8} from mu_t (detached; not O_t). HalfCheetahBullet-P, five seeds, mean return over 30-40k: 378.9
    # against 232.4 with mu_t alone (paired +146.5, 95% bootstrap 61.7 to 253.0), level with the 4-frame stack's
    # 411.5. Within the rule's margin (the defaults' mean less one standard deviation of their seeds) on
    # Pendulum-P (five seeds at 20k: -127.4 against -135.6), Pendulum-V (eight seeds at 30k: -214.0 against
    # -201.0), LunarLander-P (three seeds over 30-60k: -91.1 against -56.0) and LunarLander-V (82.9 against
    # 110.7), below the old means on the last three. An update costs 1.02-1.05x one with mu_t alone.
    # Until 2026-12-24 "latent" (mu_t alone, the paper); files saved before AERR save format 6 load with it.
    sac_input="latent_past",
    # Measured on Pendulum-V (docs/results/pomdp, sections 5 and 7): a reward head p(R_t | Z_t, A_t) asks
    # the latent for the unobserved angle. At 20k steps (3 seeds each) it lifted the score from 0.46 to
    # 0.58 at weight 1, to 0.82 at 10 and to 0.93 at 30 (10 and 30 are level within the evaluations'
    # noise). Pendulum-P learns later with it: 0.88 at 10k and 0.96 at 20k, against 0.99 and 0.99 at weight 1.
    # The one-step prediction of O_{t+1} did not add to it.
    reward_loss_weight=30.0,
    # Measured on both Pendulum tasks (docs/results/pomdp, section 8, 5 seeds): at full weight from the
    # first step the reward term slowed Pendulum-P's start (0.88 at 10k against 0.99 at weight 1) and
    # failed issue 11's bar; ramped in linearly over the first 10k env steps, Pendulum-P scores 0.98 at
    # 10k and 0.99 at 20k, Pendulum-V 0.56 at 10k (full weight 0.45) and 0.88 at 20k (full weight 0.93).
    reward_warmup_steps=10_000,
    predict_loss_weight=0.0,
)

# What vector models were built with before the bound: a format-0 file (no settings in its
# policy_kwargs) loads unbounded.
LEGACY_VECTOR_DEFAULTS: dict[str, Any] = {**VECTOR_DEFAULTS, "latent_bound": None}


def has_image(observation_space: spaces.Space, normalize_images: bool = True) -> bool:
    """Whether the observation space is, or holds, an image (SB3's test)."""
    parts = observation_parts(observation_space).values()
    return any(is_image_space(part, check_channels=False, normalized_image=not normalize_images) for part in parts)


def space_defaults(
    observation_space: spaces.Space, normalize_images: bool = True, legacy: bool = False
) -> dict[str, Any]:
    """
    The defaults of AERRPolicy's settings that depend on the observation space (sizes, lags, the
    image layers and the reconstruction objective): :data:`IMAGE_DEFAULTS` when it holds an image,
    else :data:`VECTOR_DEFAULTS`.

    :param legacy: :data:`LEGACY_IMAGE_DEFAULTS` or :data:`LEGACY_VECTOR_DEFAULTS` (what checkpoints
        saved before AERR save format 1 were built with)

    A space with a part the recall heads cannot reconstruct (:func:`~sb3_aerr.common.torch_layers.recallable`:
    a 3-D ``Box`` that is no image, a discrete part) gets ``obs_lags=()``, and with it ``sac_input="latent"``.
    """
    if has_image(observation_space, normalize_images):
        defaults = dict(LEGACY_IMAGE_DEFAULTS if legacy else IMAGE_DEFAULTS)
    else:
        defaults = dict(LEGACY_VECTOR_DEFAULTS if legacy else VECTOR_DEFAULTS)
    if not all(recallable(part) for part in observation_parts(observation_space).values()):
        defaults["obs_lags"] = ()  # a part the recall heads cannot draw (obs_lags would be refused)
    return defaults


def without_recall(defaults: dict[str, Any], obs_lags: Any, recall_loss_weight: float) -> dict[str, Any]:
    """
    ``defaults`` with the two settings that need a trained recall of past observations set to what works
    without one: ``recall_chain="none"`` where ``obs_lags`` is empty (no past frames to chain), and
    ``sac_input="latent"`` (``mu_t`` alone) there or where ``recall_loss_weight`` is 0 (an untrained recall
    head). AERRPolicy applies it to its defaults, SAC to the defaults it writes into ``policy_kwargs``.

    :param defaults: space defaults (:func:`space_defaults`), not changed
    :param obs_lags: the lags of the recalled observations (a sequence, or ``"lags"``)
    :param recall_loss_weight: the weight of the recall terms
    """
    defaults = dict(defaults)
    if not obs_lags:
        defaults["recall_chain"] = "none"
        defaults["sac_input"] = "latent"
    if recall_loss_weight == 0:
        defaults["sac_input"] = "latent"
    return defaults


def resolve_lags(
    observation_space: spaces.Space,
    latent_dim: int | None,
    lags: Sequence[int] | None,
    obs_lags: Sequence[int] | str | None,
    priors: Sequence[str] = PRIOR_NAMES,
    normalize_images: bool = True,
) -> tuple[int, tuple[int, ...], tuple[int, ...]]:
    """
    ``latent_dim``, ``lags`` and ``obs_lags`` as AERRPolicy uses them: ``None`` takes the space's
    default, ``obs_lags="lags"`` means every lag; each is checked.

    :param observation_space: the env's observation space (its kind sets the defaults)
    :param latent_dim: the latent's size, or ``None``
    :param lags: the context lags, or ``None``
    :param obs_lags: the recall lags, ``"lags"`` or ``None``
    :param priors: the enabled priors (checked with the lags)
    :param normalize_images: whether images are scaled to [0, 1] (SB3's ``normalize_images``)
    :return: ``(latent_dim, lags, obs_lags)``
    :raises ValueError: naming the bad setting
    """
    defaults = space_defaults(observation_space, normalize_images)
    latent_dim = defaults["latent_dim"] if latent_dim is None else latent_dim
    lags = defaults["lags"] if lags is None else lags
    lags, _ = validate_aerr_config(latent_dim, lags, priors)  # type: ignore[arg-type]
    obs_lags = defaults["obs_lags"] if obs_lags is None else obs_lags
    if obs_lags == "lags":
        obs_lags = lags
    elif isinstance(obs_lags, str):
        raise ValueError(f"obs_lags must be a sequence of lags, 'lags' or None, got {obs_lags!r}")
    return latent_dim, lags, validate_obs_lags(obs_lags, lags, observation_space)  # type: ignore[return-value]


SAC_INPUTS: tuple[str, ...] = ("latent", "latent_obs", "latent_recall", "latent_past")
# The inputs that read the trunk features of O_t, and those that read the decoded recall of O_{t-k}.
READS_OBS: tuple[str, ...] = ("latent_obs", "latent_recall")
READS_RECALL: tuple[str, ...] = ("latent_recall", "latent_past")
#: The saved ``AERRPolicy`` settings (``aerr_kwargs``) that configure its ``AERRModel``.
MODEL_KWARGS: tuple[str, ...] = (
    "latent_dim",
    "lags",
    "priors",
    "encoder_net_arch",
    "decoder_net_arch",
    "prior_net_arch",
    "forward_uses_action",
    "image_channels",
    "latent_bound",
    "posterior_norm",
    "posterior_min_std",
    "lag_net_arch",
    "conv_dtype",
    "linear_skip",
    "obs_lags",
    "conv_layers",
    "reward_uses_obs",
    "image_shift",
    "recall_chain",
)


def resolve_betas(beta: float | Mapping[str, float], priors: Sequence[str]) -> dict[str, float]:
    """
    KL weight of each enabled prior, from one number or a dict by prior name.

    :param beta: one weight for every prior, or a dict naming every enabled prior
    :param priors: the enabled priors
    :return: the weight of each, by name
    :raises ValueError: a negative or non-finite weight, or a dict naming other priors or leaving one out
    """
    if isinstance(beta, Mapping):
        unknown = set(beta) - set(priors)
        if unknown:
            raise ValueError(f"beta names priors that are not enabled: {sorted(unknown)} (priors={tuple(priors)})")
        missing = [name for name in priors if name not in beta]
        if missing:
            raise ValueError(
                f"beta must give a weight for every enabled prior; missing {missing} (priors={tuple(priors)})"
            )
        return {name: check_weight(f"beta[{name!r}]", beta[name]) for name in priors}
    value = check_weight("beta", beta)
    return dict.fromkeys(priors, value)


def trunk_settings(
    observation_space: spaces.Space,
    normalize_images: bool,
    features_extractor_class: type[BaseFeaturesExtractor] | None,
    features_extractor_kwargs: dict[str, Any] | None,
    conv_layers: Sequence[Sequence[int]] | None,
    default_conv_layers: Sequence[Sequence[int]],
) -> tuple[type[BaseFeaturesExtractor], dict[str, Any], tuple[tuple[int, ...], ...]]:
    """
    The trunk's class and kwargs, and the conv layers that the trunk (when it is
    :class:`AERRCnnExtractor` or a subclass) and the mirrored image decoder share.

    :param observation_space: the env's observation space
    :param normalize_images: as in SB3's policies
    :param features_extractor_class: the trunk's class, or ``None``: :class:`AERRCnnExtractor` for an
        image, SB3's ``CombinedExtractor`` for a Dict space, ``FlattenExtractor`` for a vector
    :param features_extractor_kwargs: the trunk's kwargs (may name ``conv_layers`` for :class:`AERRCnnExtractor`
        and its subclasses)
    :param conv_layers: the policy's ``conv_layers``, or ``None``: the trunk kwargs' or ``default_conv_layers``
    :param default_conv_layers: the space's default conv layers
    :return: the trunk's class, its kwargs, the validated conv layers
    """
    if features_extractor_class is None:
        if is_image_space(observation_space, check_channels=False, normalized_image=not normalize_images):
            features_extractor_class = AERRCnnExtractor
        elif isinstance(observation_space, spaces.Dict):
            features_extractor_class = CombinedExtractor
        else:
            features_extractor_class = FlattenExtractor
    trunk_kwargs = dict(features_extractor_kwargs or {})
    if issubclass(features_extractor_class, AERRCnnExtractor):
        trunk_kwargs.setdefault("normalized_image", not normalize_images)
        given_twice = conv_layers is not None and "conv_layers" in trunk_kwargs
        if given_twice and validate_conv_layers(trunk_kwargs["conv_layers"]) != validate_conv_layers(conv_layers):  # type: ignore[arg-type]
            raise ValueError(
                f"AERRPolicy: conv_layers={conv_layers!r} and features_extractor_kwargs['conv_layers']="
                f"{trunk_kwargs['conv_layers']!r} differ; give them once, as conv_layers"
            )
        if conv_layers is None:
            conv_layers = trunk_kwargs.get("conv_layers")
    layers = validate_conv_layers(default_conv_layers if conv_layers is None else conv_layers)
    if issubclass(features_extractor_class, AERRCnnExtractor):
        trunk_kwargs["conv_layers"] = [list(layer) for layer in layers]
    return features_extractor_class, trunk_kwargs, layers


def sac_input_spaces(
    observation_space: spaces.Space,
    latent_dim: int,
    features_dim: int,
    obs_lags: Sequence[int],
    inputs: Mapping[str, str],
    recall_loss_weight: float,
) -> dict[str, spaces.Box]:
    """
    The space of each input that SAC's actor or critic reads (a kind of :data:`SAC_INPUTS`): ``mu_t``
    ``[latent_dim]``, beside the trunk features of ``O_t`` ``[features_dim]`` for :data:`READS_OBS`, and
    beside the recalled vector parts of each ``O_{t-k}`` of ``obs_lags`` for :data:`READS_RECALL`.

    :param inputs: the argument name (for errors) -> the kind it asks for
    :param recall_loss_weight: the recall term's weight, which must train the recall an input reads
    :return: kind -> its space, one entry (one object) per kind asked for
    :raises ValueError: an input reads a recall that is not there or not trained
    """
    recalled_dim = recall_dim(observation_space)  # vector dims of O_{t-k}
    for name, kind in inputs.items():
        if kind not in READS_RECALL:
            continue
        if not obs_lags or recalled_dim == 0:
            raise ValueError(
                f"{name}={kind!r} reads the recall of past vector observations: it needs obs_lags "
                f"and a vector observation part (obs_lags={tuple(obs_lags)})"
            )
        if recall_loss_weight == 0:
            raise ValueError(f"{name}={kind!r} reads the recall head, which recall_loss_weight=0 leaves untrained")
    found: dict[str, spaces.Box] = {}
    for kind in inputs.values():
        dim = latent_dim + (features_dim if kind in READS_OBS else 0)
        dim += len(obs_lags) * recalled_dim if kind in READS_RECALL else 0
        found.setdefault(kind, spaces.Box(-np.inf, np.inf, (dim,), np.float32))
    return found


class AERRPolicy(SACPolicy):
    """
    Policy of AERR-SAC (the paper "Auto-Encoding Recurrent Representations"). A recurrent
    conditional VAE (:class:`~sb3_aerr.common.torch_layers.AERRModel`) compresses the history
    into the latent ``Z_t``; SAC's actor and critic are MLPs on its mean ``mu_t``. The VAE is
    trained one time step at a time on replayed context latents, never by backpropagation
    through time.

    Acting is recurrent: :meth:`predict` takes and returns an :class:`~sb3_aerr.common.type_aliases.AERRMemory`
    state in the form of sb3-contrib's RecurrentPPO, so ``evaluate_policy`` and ``EvalCallback`` work.

    :param observation_space: Observation space (channel-first for images)
    :param action_space: Action space, a ``Box``
    :param lr_schedule: Learning rate schedule (could be constant)
    :param net_arch: Hidden layers of SAC's actor and critic on the latent (SB3 format)
    :param activation_fn: Activation of the actor and critic
    :param use_sde: Whether to use State Dependent Exploration
    :param log_std_init: Initial value of the actor's log standard deviation
    :param use_expln: Use ``expln()`` instead of ``exp()`` with gSDE
    :param clip_mean: Clip the actor's mean output when using gSDE
    :param features_extractor_class: The observation trunk of the encoder. ``None`` chooses
        :class:`~sb3_aerr.common.torch_layers.AERRCnnExtractor` for images, ``FlattenExtractor``
        for vectors and ``CombinedExtractor`` for Dict spaces; any SB3 extractor works
    :param features_extractor_kwargs: Keyword arguments of the trunk
    :param normalize_images: Divide images by 255
    :param optimizer_class: Optimizer of all networks
    :param optimizer_kwargs: Extra keyword arguments of the optimizer, learning rate excluded
    :param n_critics: Number of critic networks
    :param share_features_extractor: Must stay False: actor and critic read the latent directly
    :param latent_dim: Size of ``Z_t``; ``None``: by space (:func:`space_defaults`: 512 for images, the
        paper; 32 for vectors)
    :param lags: Lags ``K`` of the context ``C_t = (Z_{t-k})``, positive, strictly increasing and
        starting at 1; ``None``: by space (images: 1, 2, 4, ..., 32, the paper; vectors: 1, 2, 4, 8)
    :param priors: Enabled priors, any of ``"unconditional"`` (``N(0, I)``), ``"forward"``
        (``p(Z_t | Z_{t-1}, A_{t-1})``) and ``"associative"`` (``p(Z_t | O_t)``); all three is the
        paper's combined system
    :param beta: KL weight of each prior: one number, or a dict naming every enabled prior
    :param obs_loss_weight: Weight of the observation reconstruction term
    :param action_loss_weight: Weight of the previous-action reconstruction term
    :param first_loss_weight: Weight of the first-step reconstruction term
    :param lag_loss_weight: Weight of each context-latent reconstruction term (``None``: by space,
        1 for images, 0.05 for vectors)
    :param obs_balance: Exponent of the intensity-balanced image reconstruction
        (:func:`~sb3_aerr.common.losses.intensity_balance_weights`): 0 is the plain squared error;
        above 0, pixels of rare intensities (a small dark dock) weigh more. Not in the paper
    :param likelihood: Variances of the Gaussian reconstruction terms: ``"unit"`` (the paper: half
        the summed squared error), ``"calibrated"`` (one variance per part, set to the batch's mean
        squared error as in sigma-VAE, so that the loss keeps paying for precision) or
        ``"calibrated_dims"`` (one per dimension for vector parts and lags); see
        :func:`~sb3_aerr.common.losses.gaussian_nll`. ``None``: by space, ``"calibrated_dims"`` for
        both (images before 2026-12-15: ``"unit"``)
    :param forward_uses_action: The forward prior conditions on ``A_{t-1}`` (needed to imagine
        under another policy); False gives the paper's ``p(Z_t | Z_{t-1})``
    :param critic_trains_encoder: Let the critic's loss reach the encoder (SAC-AE / DrQ
        convention); by default SAC leaves the representation task-independent. The actor's
        gradient never reaches it. Experimental: on the bit-memory task the critic loss
        diverged within about 1500 updates, with or without a Polyak-averaged target encoder.
        Under a calibrated likelihood the reconstruction's gradient on the encoder dwarfs the critic's
        (RoombaDock, 36 px: about 1000x on the trunk), so scale the latter with ``critic_encoder_weight``
    :param critic_encoder_weight: With ``critic_trains_encoder``, the factor on the critic loss's gradient
        into the encoder (the critic's own update is unchanged). Not in the paper
    :param encoder_net_arch: Hidden layers of the posterior MLP (``None``: by space, 512 for images, 256 for vectors)
    :param decoder_net_arch: Hidden layers of the decoder torso (``None``: by space, none for images, 256 for vectors)
    :param prior_net_arch: Hidden layers of the learned priors (``None``: by space)
    :param image_channels: Filters of the image decoder's upsampling convs, one entry a conv layer (``None``:
        :func:`~sb3_aerr.common.torch_layers.default_channels`, 32 then 64s, as the trunk's)
    :param aerr_learning_rate: Learning rate of the VAE; ``None`` follows ``lr_schedule``
    :param latent_bound: Bound ``b`` of the posterior mean, ``mu = b * tanh(m / b)``; ``None`` leaves it
        unbounded; ``"auto"``: by space (3 for images, 10 for vectors). Refreshed latents are
        written back and read again as context and lag targets, and nothing but the KL terms limits
        their scale, so they can grow update after update (with a calibrated likelihood the KL weighs
        little: unbounded image fits grew the latent norm past 130, and a LunarLander-P latent exploded
        through its own recurrence to 1639)
    :param posterior_norm: ``"layer"``: layer-normalise the posterior mean's pre-activation ``m`` (no
        gain or bias) before the bound, so that each sample's ``m`` has unit variance over its
        dimensions and ``b * tanh(m / b)`` keeps its slope; ``"none"``: the mean as the MLP gives it;
        ``None``: by space. Not in the paper. Without it, the CPU config's bounded 64-d latent
        saturated at ``+-b``, with or without the critic's gradient (docs/results/curves_cpu)
    :param conv_dtype: Precision of the image trunk and image decoder in updates: ``"float32"`` (default),
        ``"bfloat16"`` (autocast; losses, latents and SAC stay float32) or ``"auto"`` (bfloat16 where the
        device runs it natively: CUDA with bf16, or a CPU with AMX or AVX512-BF16; else float32). Acting,
        the memory tools and the refresh passes (eval mode) run in float32; the ``mu_t`` an update writes
        back is the update's own. No effect on vector observations. Experimental:
        at 84 px bfloat16 made an update about 20% cheaper, but four bfloat16 fits recalled held-out
        frames at 8-14 dB against 15.5-16.4 dB for two float32 fits (docs/bench.md)
    :param latent_norm: What the actor and critic read of ``mu_t``: ``"none"`` (the latent, the paper),
        ``"batch"`` (each dimension standardised, :class:`~sb3_aerr.common.torch_layers.LatentExtractor`)
        or ``"layer"`` (SAC-AE's ``tanh(LayerNorm(mu_t))``)
    :param sac_input: What the actor is fed (and the critic, unless ``critic_input`` says otherwise):
        ``"latent"`` (``mu_t``, the paper), ``"latent_obs"`` (``mu_t`` beside the trunk features of ``O_t``,
        detached: SAC reads the current observation directly and the memory for what it lacks),
        ``"latent_recall"`` (``"latent_obs"`` and the decoder's recall of the past observations ``O_{t-k}``,
        ``k`` in ``obs_lags``, from ``mu_t``, detached: a stack of the recent observations read out of the
        memory; vector parts, needs ``obs_lags``) or ``"latent_past"`` (``mu_t`` beside that recall, without
        ``O_t``). ``None``: by space (:func:`space_defaults`): ``"latent_past"`` for vector observations,
        ``"latent"`` for images and wherever ``obs_lags`` is empty or ``recall_loss_weight`` is 0 (nothing
        trained to recall)
    :param critic_input: What the critic (and its target) is fed, one of the ``sac_input`` values; ``None``: the
        same as ``sac_input``. An asymmetric actor-critic: the critic's input exists only in training, so it may read
        more than the actor acts on (e.g. ``sac_input="latent", critic_input="latent_recall"``)
    :param linear_skip: Give the posterior, the priors and the decoder's vector heads a linear path beside
        their MLPs, zero at initialisation. A delay line of recent observations is then exactly
        representable, which a ReLU MLP only approximates
    :param obs_lags: Lags ``k``, a subset of ``lags``, at which the decoder also reconstructs the observation
        ``O_{t-k}`` itself from ``Z_t``. The lag terms reconstruct ``Z_{t-k}``, the model's own earlier
        codes, whose precision the loss can trade away; these targets are data (replay, no BPTT).
        Vector parts: a recall head, every such lag. Image parts: the image decoder draws ``O_{t-k}``
        from the lag head's ``Z_{t-k}`` (the path that recall takes), one lag a sample drawn among those
        stored in the episode (with ``recall_chain``, a step back reached by its chain of hops), so one extra
        decoder pass an update. ``None``: by space (:func:`space_defaults`)
    :param recall_loss_weight: Weight of each ``O_{t-k}`` term of ``obs_lags`` (and of the past-frame term)
    :param conv_layers: ``[kernel, stride]`` or ``[kernel, stride, padding]`` of each conv layer of
        the image trunk (:class:`~sb3_aerr.common.torch_layers.AERRCnnExtractor`), mirrored by the
        image decoder (one entry of ``channels`` and ``image_channels`` a layer). ``None``: the
        extractor's ``conv_layers`` if ``features_extractor_kwargs`` gives them, else by space: for
        images a 4x4 stride-4 patch layer and two 4x4 stride-2 layers (:data:`PATCH_LAYERS`; from
        2026-12-15 to 2026-12-23 four 4x4 stride-2 layers, :data:`STRIDE2_LAYERS`; before,
        :data:`~sb3_aerr.common.torch_layers.CONV_LAYERS`, NatureCNN-like, 8x8 stride 4 first). The
        filters (``channels``, ``image_channels``) default to 32, then 64 in each later layer
    :param reward_loss_weight: Weight of a reward term: a head models ``p(R_t | Z_t, A_t)`` (as the world
        models PlaNet and Dreamer do), so that the latent pays for the part of the state the reward
        depends on, which reconstructing observations never asks for when it is unobserved. 0: no
        head. Not in the paper. ``None``: by space (:func:`space_defaults`: 30 for vectors, 0 for images)
    :param predict_loss_weight: Weight of a one-step prediction term: the forward prior's mean of
        ``Z_{t+1}`` given ``(Z_t, A_t)`` is decoded into the vector parts of ``O_{t+1}`` (replay data), so
        that the latent pays for what the dynamics need and the world model of imagination is trained
        on observations. Needs the forward prior with ``forward_uses_action``. 0: off. Not in the paper.
        ``None``: by space (0 for both)
    :param refresh_run: Number of stored steps before each sampled step ``t`` that an update first
        re-encodes, oldest first, each from the latents just written before it, and writes back
        (no gradient: still no BPTT). ``t``'s context then holds latents of the current encoder up
        to ``refresh_run`` steps back, where the paper's refresh (0) moves freshness one step back
        per sample. Costs ``refresh_run`` gradient-free posterior passes (the trunk included) per
        update. Not in the paper
    :param recall_fraction: Fraction of each batch, in (0, 1], whose drawn past frame ``O_{t-k}`` is
        decoded as a recall target (image parts with ``obs_lags``); the term is the mean over those
        samples, so its expected gradient is the same and only its variance grows. The extra decoder
        pass then costs that fraction of a full one
    :param recall_chain: How the past frame that an update recalls (image parts with ``obs_lags``) is
        reached from ``Z_t``: ``"none"``, one hop of the lag-``k`` head for a drawn lag ``k``; ``"jump"``, any
        step back ``s`` up to the longest obs lag through the lag heads, largest lags first, the path the memory
        tools' recall with lag jumps takes; ``"step"``, ``s`` hops of the lag-1 head, the path of step-by-step
        recall; ``"both"``, half the recalled samples each way. The loss then trains the recall as it is
        evaluated; the gradient runs back along the hops into ``Z_t`` (one time step: still no BPTT through
        the encoder). ``None``: by space (:func:`space_defaults`: ``"none"`` for both; see ``IMAGE_DEFAULTS``
        for what "both" measured). Not in the paper
    :param reward_variance_floor: With a calibrated likelihood, the reward term's variance is floored at
        this fraction of the batch's reward variance, so that the term stops paying for precision once
        the head explains ``1 - reward_variance_floor`` of the reward's variance; a heavy reward term then
        gives way to the others on a task whose reward the latent already predicts. 0: no floor. Not in
        the paper
    :param posterior_min_std: Floor of the posterior's standard deviation, so that the sampled
        ``Z_t ~ q`` the decoder, the lag heads and the priors train on stays at least this far around each
        mean (0: no floor beyond the numerical clamp). A posterior whose deviation collapses leaves a
        decoder that has only seen the means, which the small error of each recall hop then leaves. Not in
        the paper; docs/results/recall, section 19
    :param lag_net_arch: Hidden layers of the lag heads ``p(Z_{t-k} | Z_t)`` alone, between the decoder
        torso and the lag heads' output layer (shared by the lags, one output slice each). ``()``: each lag
        head is one linear map of the torso's output, so that every recalled ``Z_{t-k}`` is linear in the
        current code. The observation, action and first-step heads are not affected. Not in the paper;
        docs/results/recall, section 20
    :param reward_warmup_steps: The reward term's weight rises linearly from 0 to ``reward_loss_weight``
        over the first ``reward_warmup_steps`` env steps (the model's ``num_timesteps``), so that the
        latent first organises around the observations and their recall. 0: the full weight from the
        start. ``None``: by space (:func:`space_defaults`: 10000 for vectors, 0 for images). Not in the paper
    :param reward_uses_obs: The reward head (``reward_loss_weight > 0``) models ``p(R_t | Z_t, O_t, A_t)``,
        reading the trunk features of ``O_t`` beside the latent, so that the term asks the latent only for
        the part of the state the reward depends on that ``O_t`` does not show. Not in the paper
    :param image_shift: DrQ's augmentation inside AERR: in updates the trunk reads ``O_t`` and
        ``O_{t+1}`` each randomly shifted by up to ``image_shift`` pixels per axis (replicate padding and
        a random crop, :func:`~sb3_aerr.common.augment.random_shift`), while the decoder reconstructs the
        unshifted frames; acting, the memory tools and the refresh passes (``refresh_run``,
        ``refresh_sweep_every``) read the frame as it is. The ``mu_t`` an update writes back to the buffer
        is the update's own, so it is encoded from the shifted frame. 0: no shift. Image observations
        only. Not in the paper
    :param refresh_sweep_every: Every ``refresh_sweep_every`` updates, re-encode every stored step of
        the replay buffer with the current encoder, in order of episode step (each step's context from
        the latents just written before it; no gradient, still no BPTT), and write the ``mu`` back, so
        that the contexts updates read are what acting would compute today. Between sweeps the
        paper's refresh goes on. Costs one gradient-free posterior pass (the trunk included) per stored
        step per sweep. 0: never. Not in the paper
    :param target_encoder_tau: With a value in (0, 1], a Polyak-averaged copy of the trunk and the
        posterior (SAC-AE's and DrQ's target encoder) encodes the bootstrap step's latent that the target
        critic reads in the TD target, updated with this coefficient whenever the target critic is;
        the next action, the refresh and acting keep the current encoder. It costs one more
        gradient-free trunk pass on the batch per update. SAC-AE uses 0.05, DrQ 0.01. 0: the TD target
        reads the current encoder. Not in the paper
    """

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        lr_schedule: Schedule,
        net_arch: list[int] | dict[str, list[int]] | None = None,
        activation_fn: type[nn.Module] = nn.ReLU,
        use_sde: bool = False,
        log_std_init: float = -3,
        use_expln: bool = False,
        clip_mean: float = 2.0,
        features_extractor_class: type[BaseFeaturesExtractor] | None = None,
        features_extractor_kwargs: dict[str, Any] | None = None,
        normalize_images: bool = True,
        optimizer_class: type[th.optim.Optimizer] = th.optim.Adam,
        optimizer_kwargs: dict[str, Any] | None = None,
        n_critics: int = 2,
        share_features_extractor: bool = False,
        latent_dim: int | None = None,
        lags: Sequence[int] | None = None,
        priors: Sequence[str] = PRIOR_NAMES,
        beta: float | Mapping[str, float] = 0.01,
        obs_loss_weight: float = 1.0,
        action_loss_weight: float = 1.0,
        first_loss_weight: float = 1.0,
        lag_loss_weight: float | None = None,
        obs_balance: float = 0.0,
        likelihood: str | None = None,
        forward_uses_action: bool = True,
        critic_trains_encoder: bool = False,
        critic_encoder_weight: float = 1.0,
        encoder_net_arch: Sequence[int] | None = None,
        decoder_net_arch: Sequence[int] | None = None,
        prior_net_arch: Sequence[int] | None = None,
        image_channels: Sequence[int] | None = None,
        aerr_learning_rate: float | None = None,
        latent_bound: float | str | None = "auto",
        conv_dtype: str = "float32",
        latent_norm: str = "none",
        sac_input: str | None = None,
        critic_input: str | None = None,
        linear_skip: bool = False,
        obs_lags: Sequence[int] | str | None = None,
        recall_loss_weight: float = 1.0,
        conv_layers: Sequence[Sequence[int]] | None = None,
        reward_loss_weight: float | None = None,
        predict_loss_weight: float | None = None,
        refresh_run: int = 0,
        recall_fraction: float = 1.0,
        reward_uses_obs: bool = False,
        reward_variance_floor: float = 0.0,
        posterior_min_std: float = 0.0,
        lag_net_arch: Sequence[int] = (),
        reward_warmup_steps: int | None = None,
        image_shift: int = 0,
        refresh_sweep_every: int = 0,
        target_encoder_tau: float = 0.0,
        posterior_norm: str | None = None,
        recall_chain: str | None = None,
    ) -> None:
        if not isinstance(action_space, spaces.Box):
            raise ValueError(f"AERRPolicy needs a continuous Box action space, got {action_space}")
        check_observation_space(observation_space)
        defaults = space_defaults(observation_space, normalize_images)
        latent_dim, lags, obs_lags = resolve_lags(
            observation_space, latent_dim, lags, obs_lags, priors, normalize_images
        )
        likelihood = defaults["likelihood"] if likelihood is None else likelihood
        lag_loss_weight = defaults["lag_loss_weight"] if lag_loss_weight is None else lag_loss_weight
        reward_loss_weight = defaults["reward_loss_weight"] if reward_loss_weight is None else reward_loss_weight
        predict_loss_weight = defaults["predict_loss_weight"] if predict_loss_weight is None else predict_loss_weight
        encoder_net_arch = defaults["encoder_net_arch"] if encoder_net_arch is None else encoder_net_arch
        decoder_net_arch = defaults["decoder_net_arch"] if decoder_net_arch is None else decoder_net_arch
        prior_net_arch = defaults["prior_net_arch"] if prior_net_arch is None else prior_net_arch
        lag_net_arch = check_widths("lag_net_arch", lag_net_arch)
        if isinstance(latent_bound, str):
            if latent_bound != "auto":
                raise ValueError(f"latent_bound must be a positive number, None or 'auto', got {latent_bound!r}")
            latent_bound = defaults["latent_bound"]
        assert latent_bound is None or isinstance(latent_bound, (int, float)), latent_bound
        posterior_norm = defaults["posterior_norm"] if posterior_norm is None else posterior_norm  # AERRModel checks it
        defaults = without_recall(defaults, obs_lags, recall_loss_weight)
        recall_chain = defaults["recall_chain"] if recall_chain is None else recall_chain  # AERRModel checks it
        lags, priors = validate_aerr_config(latent_dim, lags, priors)
        if share_features_extractor:
            raise ValueError("AERRPolicy: share_features_extractor does not apply, actor and critic read the latent")
        self.betas = resolve_betas(beta, priors)
        self.loss_weights = {
            name: check_weight(name, value)
            for name, value in (
                ("obs_loss_weight", obs_loss_weight),
                ("action_loss_weight", action_loss_weight),
                ("first_loss_weight", first_loss_weight),
                ("lag_loss_weight", lag_loss_weight),
                ("recall_loss_weight", recall_loss_weight),
                ("reward_loss_weight", reward_loss_weight),
                ("predict_loss_weight", predict_loss_weight),
            )
        }
        self.obs_balance = check_weight("obs_balance", obs_balance)
        if likelihood not in LIKELIHOODS:
            raise ValueError(f"likelihood must be one of {LIKELIHOODS}, got {likelihood!r}")
        self.likelihood = likelihood
        check_positive_or_none("aerr_learning_rate", aerr_learning_rate)
        for name, flag in (
            ("linear_skip", linear_skip),
            ("critic_trains_encoder", critic_trains_encoder),
            ("forward_uses_action", forward_uses_action),
            ("reward_uses_obs", reward_uses_obs),
        ):
            if not isinstance(flag, bool):  # a string "False" from a config would read as true
                raise ValueError(f"{name} must be True or False, got {flag!r}")
        sac_input = defaults["sac_input"] if sac_input is None else sac_input
        if sac_input not in SAC_INPUTS:
            raise ValueError(f"sac_input must be one of {SAC_INPUTS} or None, got {sac_input!r}")
        self.sac_input = sac_input
        if critic_input is not None and critic_input not in SAC_INPUTS:
            raise ValueError(f"critic_input must be one of {SAC_INPUTS} or None, got {critic_input!r}")
        self.critic_input = sac_input if critic_input is None else critic_input
        self.refresh_run = check_count("refresh_run", refresh_run)
        self.refresh_sweep_every = check_count("refresh_sweep_every", refresh_sweep_every)
        self.target_encoder_tau = check_unit_interval("target_encoder_tau", target_encoder_tau)
        self.critic_encoder_weight = check_weight("critic_encoder_weight", critic_encoder_weight)
        if self.critic_encoder_weight != 1.0 and not critic_trains_encoder:
            raise ValueError(
                f"critic_encoder_weight={critic_encoder_weight!r} scales the critic's gradient into the encoder, "
                "which it only has with critic_trains_encoder=True"
            )
        self.recall_fraction = check_unit_interval("recall_fraction", recall_fraction, low_open=True)
        self.reward_variance_floor = check_unit_interval("reward_variance_floor", reward_variance_floor, high_open=True)
        if self.reward_variance_floor > 0 and likelihood == "unit":
            raise ValueError(
                f"reward_variance_floor={reward_variance_floor!r} floors a calibrated variance; "
                "likelihood='unit' has none (use likelihood='calibrated')"
            )
        if self.loss_weights["reward_loss_weight"] == 0:
            for name, value, off in (
                ("reward_uses_obs", reward_uses_obs, False),
                ("reward_variance_floor", self.reward_variance_floor, 0.0),
            ):
                if value != off:
                    raise ValueError(
                        f"{name}={value!r} shapes the reward term, which reward_loss_weight=0 turns off "
                        "(the default for images)"
                    )
        self.reward_warmup_steps = check_count(
            "reward_warmup_steps",
            defaults["reward_warmup_steps"] if reward_warmup_steps is None else reward_warmup_steps,
        )
        features_extractor_class, trunk_kwargs, conv_layers = trunk_settings(
            observation_space,
            normalize_images,
            features_extractor_class,
            features_extractor_kwargs,
            conv_layers,
            defaults["conv_layers"] or CONV_LAYERS,
        )
        image_channels = default_channels(len(conv_layers)) if image_channels is None else tuple(image_channels)
        trunk = features_extractor_class(observation_space, **trunk_kwargs)
        self.latent_space = spaces.Box(-np.inf, np.inf, (latent_dim,), np.float32)
        # What SAC's actor and critic read: mu_t, or mu_t beside the trunk features of O_t (and the recall).
        inputs = {"sac_input": sac_input, "critic_input": self.critic_input}
        spaces_by_kind = sac_input_spaces(
            observation_space, latent_dim, trunk.features_dim, obs_lags, inputs, self.loss_weights["recall_loss_weight"]
        )
        self.sac_space = spaces_by_kind[sac_input]
        self.critic_space = spaces_by_kind[self.critic_input]
        optimizer_kwargs = dict(optimizer_kwargs or {})
        if optimizer_class in (th.optim.Adam, th.optim.AdamW) and not {"fused", "foreach"} & set(optimizer_kwargs):
            # The fused kernel is about 7.6x faster than the default on CPU (11M parameters: 22 ms vs 167 ms).
            optimizer_kwargs["fused"] = True
        # SAC's actor is built on sac_space, its critics on critic_space (make_critic): the latent, beside the
        # features and the recall (sac_input, critic_input).
        super().__init__(
            self.sac_space,
            action_space,
            lr_schedule,
            net_arch=net_arch,
            activation_fn=activation_fn,
            use_sde=use_sde,
            log_std_init=log_std_init,
            use_expln=use_expln,
            clip_mean=clip_mean,
            features_extractor_class=LatentExtractor,
            features_extractor_kwargs=dict(norm=latent_norm),
            normalize_images=normalize_images,
            optimizer_class=optimizer_class,
            optimizer_kwargs=optimizer_kwargs,
            n_critics=n_critics,
            share_features_extractor=False,
        )
        # From here on, observation_space is the environment's (BasePolicy.obs_to_tensor needs it).
        self.observation_space = observation_space
        self.trunk_class = features_extractor_class
        self.trunk_kwargs = trunk_kwargs
        self.aerr_kwargs: dict[str, Any] = dict(
            latent_dim=latent_dim,
            lags=lags,
            priors=priors,
            beta=dict(self.betas),
            **self.loss_weights,
            obs_balance=self.obs_balance,
            likelihood=likelihood,
            forward_uses_action=forward_uses_action,
            critic_trains_encoder=critic_trains_encoder,
            critic_encoder_weight=self.critic_encoder_weight,
            encoder_net_arch=tuple(encoder_net_arch),
            decoder_net_arch=tuple(decoder_net_arch),
            prior_net_arch=tuple(prior_net_arch),
            image_channels=image_channels,
            aerr_learning_rate=aerr_learning_rate,
            latent_bound=latent_bound,
            posterior_norm=posterior_norm,
            conv_dtype=conv_dtype,
            latent_norm=latent_norm,
            sac_input=sac_input,
            critic_input=critic_input,
            linear_skip=linear_skip,
            obs_lags=obs_lags,
            conv_layers=[list(layer) for layer in conv_layers],
            refresh_run=self.refresh_run,
            refresh_sweep_every=self.refresh_sweep_every,
            target_encoder_tau=self.target_encoder_tau,
            recall_fraction=self.recall_fraction,
            reward_uses_obs=reward_uses_obs,
            reward_variance_floor=self.reward_variance_floor,
            posterior_min_std=posterior_min_std,
            lag_net_arch=lag_net_arch,
            reward_warmup_steps=self.reward_warmup_steps,
            image_shift=image_shift,
            recall_chain=recall_chain,
        )
        self.obs_lags = obs_lags
        self.latent_dim = latent_dim
        self.lags = lags
        self.priors = priors
        self.critic_trains_encoder = critic_trains_encoder
        self.aerr_learning_rate = aerr_learning_rate
        self.aerr = AERRModel(
            observation_space,
            action_space,
            trunk,
            normalize_images=normalize_images,
            reward_head=self.loss_weights["reward_loss_weight"] > 0,
            predict_next=self.loss_weights["predict_loss_weight"] > 0,
            **{key: self.aerr_kwargs[key] for key in MODEL_KWARGS},
        )
        if self.recall_fraction < 1 and not self.aerr.recall_image_keys:
            raise ValueError(
                f"recall_fraction={recall_fraction!r} thins the recall of past image frames, which this policy has not "
                "(it needs an image part and obs_lags)"
            )
        self.target_encoder: nn.ModuleDict | None = self._make_target_encoder() if self.target_encoder_tau > 0 else None
        lr = aerr_learning_rate if aerr_learning_rate is not None else lr_schedule(1)
        self.aerr_optimizer = self.optimizer_class(self.aerr.parameters(), lr=lr, **self.optimizer_kwargs)  # type: ignore[call-arg]

    def _make_target_encoder(self) -> nn.ModuleDict:
        """The target encoder, q_target(Z_s | O_s, A_{s-1}, C_s): a Polyak average of the trunk and posterior."""
        target = nn.ModuleDict(
            {"trunk": copy.deepcopy(self.aerr.trunk), "posterior": copy.deepcopy(self.aerr.posterior)}
        )
        target.requires_grad_(False)
        target.train(False)
        return target

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(
            observation_space=self.observation_space,
            features_extractor_class=self.trunk_class,
            features_extractor_kwargs=self.trunk_kwargs,
            **self.aerr_kwargs,
        )
        data.pop("share_features_extractor", None)
        return data

    def reward_warmup(self, num_timesteps: int) -> float:
        """The factor, in [0, 1], of ``reward_loss_weight`` after ``num_timesteps`` env steps."""
        if self.reward_warmup_steps == 0:
            return 1.0
        return min(1.0, max(0, num_timesteps) / self.reward_warmup_steps)

    def set_training_mode(self, mode: bool) -> None:
        targets_in_eval = self.target_encoder is None or not self.target_encoder.training
        if targets_in_eval and all(module.training == mode for module in (self, self.actor, self.critic, self.aerr)):
            return  # predict() calls this every step; walking every submodule cost 0.9 ms of a 2.2 ms step
        super().set_training_mode(mode)
        self.aerr.train(mode)
        if self.target_encoder is not None:
            self.target_encoder.train(False)

    def online_encoder_parameters(self) -> list[nn.Parameter]:
        """The parameters that :attr:`target_encoder` averages, in its order: the trunk's, then the posterior's."""
        return [*self.aerr.trunk.parameters(), *self.aerr.posterior.parameters()]

    def encoder_running_stats(self) -> tuple[list[th.Tensor], list[th.Tensor]]:
        """
        The running statistics (normalisation buffers) of the trunk and posterior, and of :attr:`target_encoder`
        in the same order, which copies them (the built-in layers have none; a custom trunk may).
        """
        assert self.target_encoder is not None, "no target encoder (target_encoder_tau=0)"
        online = [self.aerr.trunk, self.aerr.posterior]
        target = [self.target_encoder["trunk"], self.target_encoder["posterior"]]
        return (
            [stat for module in online for stat in get_parameters_by_name(module, ["running_"])],
            [stat for module in target for stat in get_parameters_by_name(module, ["running_"])],
        )

    def target_latents(
        self,
        parts: dict[str, th.Tensor],
        prev_actions: th.Tensor,
        firsts: th.Tensor,
        context: th.Tensor,
        context_mask: th.Tensor,
    ) -> th.Tensor:
        """
        What the target critic reads of a step, from the target encoder (``target_encoder_tau > 0``).

        :param parts: the preprocessed (and augmented) observation parts of the step
        :return: :meth:`critic_view` of the target encoder's ``mu`` ``[B, critic_dim]`` (where it reads the recall,
            ``"latent_recall"`` or ``"latent_past"``, that is the online decoder's reading of that ``mu``)
        """
        assert self.target_encoder is not None, "target_latents needs target_encoder_tau > 0"
        features = self.target_encoder["trunk"](self.aerr.trunk_input(parts))
        inputs = self.aerr._posterior_inputs(features, prev_actions, firsts, context, context_mask)
        posterior = cast(GaussianHead, self.target_encoder["posterior"])
        return self.critic_view(posterior.mean(inputs), features)

    # --- recurrent acting -------------------------------------------------------------
    @property
    def history_length(self) -> int:
        """Number of past latents the acting memory keeps: the longest lag."""
        return int(self.lags[-1])

    @property
    def device(self) -> th.device:
        """
        The device of the policy's parameters (SB3's, read from the first one), kept once read: acting reads it
        every step, and finding the first parameter walks the modules (about 5% of an acting step at 84 px).
        Moving the policy (``to``, ``cuda``, ``cpu``, ...) forgets it.
        """
        device = self.__dict__.get("_device")
        if device is None:
            device = super().device
            if next(self.parameters(), None) is not None:  # not the fallback of a policy without parameters
                self.__dict__["_device"] = device
        return device

    def _apply(self, fn: Any, *args: Any, **kwargs: Any) -> "AERRPolicy":
        self.__dict__.pop("_device", None)
        return super()._apply(fn, *args, **kwargs)

    def initial_memory(self, n_envs: int) -> AERRMemory:
        """
        The memory before the first step of an episode: zero latents and previous actions, step 0.

        :param n_envs: the number of environments
        """
        action_dim = int(np.prod(self.action_space.shape))  # type: ignore[arg-type]
        return AERRMemory(
            latents=np.zeros((n_envs, self.history_length, self.latent_dim), dtype=np.float32),
            prev_actions=np.zeros((n_envs, action_dim), dtype=np.float32),
            episode_steps=np.zeros(n_envs, dtype=np.int64),
        )

    def reset_memory(self, memory: AERRMemory, episode_start: np.ndarray) -> AERRMemory:
        """Reset the rows of envs whose next observation starts an episode."""
        episode_start = np.asarray(episode_start, dtype=bool).reshape(-1)
        if not episode_start.any():
            return memory
        latents, prev_actions, steps = memory.latents.copy(), memory.prev_actions.copy(), memory.episode_steps.copy()
        latents[episode_start] = 0.0
        prev_actions[episode_start] = 0.0
        steps[episode_start] = 0
        return AERRMemory(latents, prev_actions, steps)

    def encode_step(self, observation: PyTorchObs, memory: AERRMemory, features: th.Tensor | None = None) -> th.Tensor:
        """
        ``mu_t``, the mean of ``q(Z_t | O_t, A_{t-1}, first_t, C_t)``, from the acting memory.

        :param observation: a batch of raw observations as tensors, one per env
        :param memory: the memory of those envs
        :param features: the trunk features of ``observation``, if already computed
        :return: ``[n_envs, latent_dim]``
        """
        device = self.device
        lags = np.asarray(self.lags)
        context = th.as_tensor(memory.latents[:, lags - 1], device=device)  # [n, L, D]
        mask = th.as_tensor(memory.episode_steps[:, None] >= lags[None], device=device).float()
        prev_actions = th.as_tensor(memory.prev_actions, device=device)
        firsts = th.as_tensor(memory.episode_steps == 0, device=device).float().view(-1, 1)
        if features is None:
            features = self.aerr.extract_features(self.aerr.preprocess(observation))
        return self.aerr.posterior_mean_from_features(features, prev_actions, firsts, context, mask)

    def act_step(self, observation: PyTorchObs, memory: AERRMemory) -> tuple[th.Tensor, th.Tensor]:
        """
        ``mu_t`` (:meth:`encode_step`) and what the actor reads at this step (:meth:`actor_input`).

        :return: ``[n_envs, latent_dim]`` and ``[n_envs, sac_dim]``
        """
        features = self.aerr.extract_features(self.aerr.preprocess(observation))
        latents = self.encode_step(observation, memory, features)
        return latents, self.actor_input(latents, features)

    def recall_input(self, latents: th.Tensor) -> th.Tensor:
        """
        The decoder's recall of the past vector observations from ``mu_t``, as ``"latent_recall"`` reads it:
        the mean of ``p(O_{t-k} | Z_t)`` at each of ``obs_lags``, detached.

        :param latents: ``mu_t`` ``[B, D]``
        :return: ``[B, len(obs_lags) * O]``
        """
        with th.no_grad():
            past = self.aerr.decode_past_observations(latents.detach())  # mean of O_{t-k} [B, Lo, O]
        return past.flatten(1)

    def sac_view(
        self, kind: str, latents: th.Tensor, features: th.Tensor | None, recall: th.Tensor | None = None
    ) -> th.Tensor:
        """
        One of the inputs SAC can read (``SAC_INPUTS``): ``mu_t``, or ``mu_t`` beside the trunk features
        (``"latent_obs"``), the decoded past observations (``"latent_past"``) or both (``"latent_recall"``).

        :param kind: ``"latent"``, ``"latent_obs"``, ``"latent_recall"`` or ``"latent_past"``
        :param latents: ``mu_t`` ``[B, D]``
        :param features: trunk features of ``O_t`` ``[B, F]`` (detached here); read for ``"latent_obs"`` and
            ``"latent_recall"``
        :param recall: for ``"latent_recall"`` and ``"latent_past"``: :meth:`recall_input` of these latents, if
            already computed (one update reads it up to three times, for the critic and the actor); computed here
            when ``None``
        """
        parts = [latents]
        if kind in READS_OBS:
            assert features is not None, f"{kind!r} needs the trunk features of O_t"
            parts.append(features.detach())
        if kind in READS_RECALL:
            parts.append(self.recall_input(latents) if recall is None else recall)
        return latents if len(parts) == 1 else th.cat(parts, dim=1)

    def actor_input(self, latents: th.Tensor, features: th.Tensor | None, recall: th.Tensor | None = None) -> th.Tensor:
        """What the actor reads (``sac_input``), :meth:`sac_view` ``[B, sac_dim]``."""
        return self.sac_view(self.sac_input, latents, features, recall)

    def critic_view(self, latents: th.Tensor, features: th.Tensor | None, recall: th.Tensor | None = None) -> th.Tensor:
        """What the critic and its target read (``critic_input``), :meth:`sac_view` ``[B, critic_dim]``."""
        return self.sac_view(self.critic_input, latents, features, recall)

    @property
    def reads_recall(self) -> bool:
        """Whether the actor or the critic reads the decoded recall (``"latent_recall"``, ``"latent_past"``)."""
        return self.sac_input in READS_RECALL or self.critic_input in READS_RECALL

    def make_critic(self, features_extractor: BaseFeaturesExtractor | None = None) -> ContinuousCritic:
        """SB3's critic, built on :attr:`critic_space` (what ``critic_input`` feeds it) instead of the actor's."""
        if self.critic_space is self.sac_space:
            return super().make_critic(features_extractor)
        assert features_extractor is None, "the critic never shares the actor's extractor"
        extractor = self.features_extractor_class(self.critic_space, **self.features_extractor_kwargs)
        critic_kwargs: dict[str, Any] = dict(self.critic_kwargs, observation_space=self.critic_space)
        critic_kwargs.update(features_extractor=extractor, features_dim=extractor.features_dim)
        return ContinuousCritic(**critic_kwargs).to(self.device)

    def actor_input_from_latent(self, latents: th.Tensor) -> th.Tensor:
        """
        :meth:`actor_input` for a latent alone (imagination): the trunk features of its decoded ``O_t`` where the
        actor reads them (``READS_OBS``), its decoded recall where it reads that.
        """
        if self.sac_input == "latent":
            return latents
        decoded = self.aerr.decode(latents)
        recalled = None if decoded.past_observations is None else decoded.past_observations.detach().flatten(1)
        features = self.aerr.extract_features(decoded.observations) if self.sac_input in READS_OBS else None
        return self.actor_input(latents, features, recalled)

    def advance_memory(self, memory: AERRMemory, latents: np.ndarray, scaled_actions: np.ndarray) -> AERRMemory:
        """The memory after acting: ``mu_t`` pushed onto the history, ``A_t`` (scaled) as the previous action."""
        latents = np.asarray(latents, dtype=np.float32)
        history = np.concatenate([latents[:, None], memory.latents[:, :-1]], axis=1)  # [n, H, D]
        actions = np.asarray(scaled_actions, dtype=np.float32).reshape(memory.prev_actions.shape)
        return AERRMemory(history, actions, memory.episode_steps + 1)

    def _check_memory(self, memory: AERRMemory, n_envs: int) -> AERRMemory:
        if not isinstance(memory, tuple) or len(memory) != 3:
            raise ValueError("state must be the AERRMemory that a previous predict() call returned, or None")
        memory = AERRMemory(*memory)
        expected = (n_envs, self.history_length, self.latent_dim)
        if memory.latents.shape != expected:
            raise ValueError(
                f"state latents have shape {memory.latents.shape}, expected {expected} for {n_envs} env(s)"
            )
        return memory

    def predict(  # type: ignore[override]
        self,
        observation: np.ndarray | dict[str, np.ndarray],
        state: tuple[np.ndarray, ...] | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = False,
    ) -> tuple[np.ndarray, AERRMemory]:
        """
        Act with memory, in the form of sb3-contrib's RecurrentPPO.

        :param observation: the observation(s)
        :param state: the memory returned by the previous call; ``None`` starts new episodes
        :param episode_start: flags of envs whose observation is the first of an episode
        :param deterministic: use the mean action
        :return: the action(s) and the new memory
        """
        self.set_training_mode(False)
        if isinstance(observation, tuple) and len(observation) == 2 and isinstance(observation[1], dict):
            raise ValueError("predict() got an (obs, info) tuple: pass the observation alone (VecEnv API)")
        obs_tensor, vectorized = self.obs_to_tensor(observation)
        n_envs = _batch_size(obs_tensor)
        memory = self.initial_memory(n_envs) if state is None else self._check_memory(state, n_envs)  # type: ignore[arg-type]
        if episode_start is not None:
            memory = self.reset_memory(memory, episode_start)
        with th.no_grad():
            latents, actor_input = self.act_step(obs_tensor, memory)
            scaled = self.actor(actor_input, deterministic=deterministic)
        scaled_np = scaled.cpu().numpy().reshape((-1, *self.action_space.shape))  # type: ignore[misc]
        memory = self.advance_memory(memory, latents.cpu().numpy(), scaled_np)
        actions = self.unscale_action(scaled_np)
        if not vectorized:
            actions = actions.squeeze(axis=0)
        return actions, memory

    def _predict(self, observation: PyTorchObs, deterministic: bool = False) -> th.Tensor:
        """Memoryless action: every observation is treated as the first of an episode."""
        n_envs = _batch_size(observation)
        return self.actor(self.act_step(observation, self.initial_memory(n_envs))[1], deterministic)
