"""
Networks of AERR (Auto-Encoding Recurrent Representations).

Each module models one distribution and says which in a comment. Notation: ``X_t = (O_t,
A_{t-1}, first_t)``, lags ``K``, context ``C_t = (Z_{t-k} for k in K)``. All Gaussians are
diagonal.
"""

import contextlib
import functools
import math
from collections.abc import Iterator, Sequence

import torch as th
import torch.nn.functional as F
from gymnasium import spaces
from stable_baselines3.common.preprocessing import get_flattened_obs_dim, is_image_space, preprocess_obs
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor, create_mlp
from torch import nn

from sb3_aerr.common.augment import random_shift
from sb3_aerr.common.checks import check_count, check_positive_or_none, check_weight, check_widths
from sb3_aerr.common.type_aliases import AERRDecoded, AERRForward, DiagGaussian, TensorObs

DEFAULT_LATENT_DIM = 512  # the paper: "two vectors of length 512"
DEFAULT_LAGS: tuple[int, ...] = (1, 2, 4, 8, 16, 32)
PRIOR_NAMES: tuple[str, ...] = ("unconditional", "forward", "associative")
LOG_STD_MIN, LOG_STD_MAX = -10.0, 2.0
# Key of the single observation part of a non-Dict observation space.
OBS_KEY = "obs"
# (kernel, stride) of the four conv layers of the default image trunk. The first two downsample
# early (cheap on CPU, docs/design.md section 5); see `conv_spec` for the padding of the 3x3 layers.
CONV_LAYERS: tuple[tuple[int, int], ...] = ((8, 4), (4, 2), (3, 1), (3, 1))


CONV_DTYPES: tuple[str, ...] = ("auto", "float32", "bfloat16")


@functools.cache
def native_bfloat16(device_type: str) -> bool:
    """Whether convolutions run natively in bfloat16 on this device type (CPU: AMX or AVX512-BF16)."""
    if device_type == "cuda":
        return bool(th.cuda.is_available() and th.cuda.is_bf16_supported())
    if device_type == "cpu":
        return bool(th.cpu._is_amx_tile_supported() or th.cpu._is_avx512_bf16_supported())
    return False


@contextlib.contextmanager
def conv_autocast(conv_dtype: str, device: th.device) -> Iterator[None]:
    """
    Run the image networks under bfloat16 autocast (``"bfloat16"``, or ``"auto"`` where the device
    runs it natively) or in float32. Outputs are cast back to float32 by the callers, so losses,
    latents and SAC stay in float32.
    """
    use = conv_dtype == "bfloat16" or (conv_dtype == "auto" and native_bfloat16(device.type))
    if not use:
        yield
        return
    with th.autocast(device.type, dtype=th.bfloat16):
        yield


def _increasing_integers(name: str, values: Sequence[int], positive: bool = False) -> tuple[int, ...]:
    """``values`` as a tuple, checked to be a sequence of strictly increasing (and, if asked, positive) integers."""
    if isinstance(values, (str, bytes)) or not isinstance(values, Sequence):
        raise ValueError(f"{name} must be a sequence of integers, got {values!r}")
    values = tuple(values)
    if not all(isinstance(k, int) and not isinstance(k, bool) for k in values):
        raise ValueError(f"{name} must be integers, got {values!r}")
    if positive and any(k < 1 for k in values):
        raise ValueError(f"{name} must be positive, got {values!r}")
    if any(b <= a for a, b in zip(values, values[1:], strict=False)):
        raise ValueError(f"{name} must be strictly increasing, got {values!r}")
    return values


def validate_aerr_config(
    latent_dim: int, lags: Sequence[int], priors: Sequence[str]
) -> tuple[tuple[int, ...], tuple[str, ...]]:
    """
    Check the three fixed AERR settings and return lags and priors as tuples.

    :param latent_dim: size of ``Z_t``, at least 1
    :param lags: positive, strictly increasing, starting at 1 (the decoder must predict ``Z_{t-1}``)
    :param priors: a subset of ``PRIOR_NAMES``, no repeats
    :raises ValueError: naming the bad setting
    """
    if isinstance(latent_dim, bool) or not isinstance(latent_dim, int) or latent_dim < 1:
        raise ValueError(f"latent_dim must be an integer >= 1, got {latent_dim!r}")
    lags = _increasing_integers("lags", lags, positive=True)
    if not lags:
        raise ValueError(f"lags must be a non-empty sequence of integers, got {lags!r}")
    if lags[0] != 1:
        raise ValueError(f"lags must start at 1 (the decoder reconstructs Z_(t-1), paper section 3), got {lags!r}")
    if isinstance(priors, str):
        priors = (priors,)
    priors = tuple(priors)
    unknown = [p for p in priors if p not in PRIOR_NAMES]
    if unknown:
        raise ValueError(f"unknown prior name(s) {unknown}: choose from {PRIOR_NAMES}")
    if len(set(priors)) != len(priors):
        raise ValueError(f"priors has repeats: {priors}")
    return lags, priors


def validate_obs_lags(obs_lags: Sequence[int], lags: Sequence[int], observation_space: spaces.Space) -> tuple[int, ...]:
    """
    Check ``obs_lags``, the lags at which ``Z_t`` also reconstructs the observation ``O_{t-k}``.

    :param obs_lags: a subset of ``lags`` (the buffer finds ``O_{t-k}`` where it finds ``Z_{t-k}``),
        strictly increasing; empty for none
    :param lags: the context lags
    :param observation_space: a ``Box`` (vector or uint8 channel-first image) or a ``Dict`` of them
    :raises ValueError: naming the bad setting
    """
    obs_lags = _increasing_integers("obs_lags", obs_lags)
    missing = [k for k in obs_lags if k not in lags]
    if missing:
        raise ValueError(f"obs_lags must be a subset of lags {tuple(lags)}, got {obs_lags!r} ({missing} not in lags)")
    if obs_lags:
        for key, part in observation_parts(observation_space).items():
            if not recallable(part):
                raise ValueError(
                    f"obs_lags reconstructs vector Box parts and uint8 images; part {key!r} is {part}: use obs_lags=()"
                )
    return obs_lags


def recallable(part: spaces.Space) -> bool:
    """
    Whether the recall heads (``obs_lags``) can reconstruct an observation part: a ``Box`` of at most
    two dimensions (flattened) or a uint8 image; not a 3-D ``Box`` that is no image, nor a discrete part.
    """
    if not isinstance(part, spaces.Box):
        return False
    return len(part.shape) <= 2 or is_image_space(part, check_channels=False)


def recall_image_keys(observation_space: spaces.Space) -> tuple[str, ...]:
    """
    Keys of the image parts (uint8, channel-first) among :func:`observation_parts`: with ``obs_lags``
    their ``O_{t-k}`` is drawn by the image decoder from the lag head's ``Z_{t-k}``.
    """
    return tuple(
        key
        for key, part in observation_parts(observation_space).items()
        if isinstance(part, spaces.Box) and is_image_space(part, check_channels=False)
    )


def recall_dim(observation_space: spaces.Space) -> int:
    """
    Size of an observation's vector parts, flattened and joined: the ``O_{t-k}`` targets of
    ``obs_lags`` that the recall head reconstructs (image parts excluded, see :func:`recall_image_keys`).
    """
    images = recall_image_keys(observation_space)
    return sum(
        get_flattened_obs_dim(part) for key, part in observation_parts(observation_space).items() if key not in images
    )


def conv_output_size(size: int, kernel: int, stride: int, padding: int) -> int:
    """Output side of a conv layer."""
    return (size + 2 * padding - kernel) // stride + 1


ConvLayers = Sequence[Sequence[int]]


def validate_conv_layers(conv_layers: ConvLayers) -> tuple[tuple[int, ...], ...]:
    """
    Check an image trunk's layers: each ``(kernel, stride)`` (padding by :func:`conv_spec`'s rule)
    or ``(kernel, stride, padding)``, positive kernel and stride, padding >= 0.
    """
    if isinstance(conv_layers, str) or not isinstance(conv_layers, Sequence) or not conv_layers:
        raise ValueError(f"conv_layers must be a non-empty list of [kernel, stride(, padding)], got {conv_layers!r}")
    checked = []
    for layer in conv_layers:
        if (
            isinstance(layer, str)
            or not isinstance(layer, Sequence)
            or len(layer) not in (2, 3)
            or not all(isinstance(v, int) and not isinstance(v, bool) for v in layer)
            or layer[0] < 1
            or layer[1] < 1
            or (len(layer) == 3 and layer[2] < 0)
        ):
            raise ValueError(
                f"conv_layers: each layer must be [kernel, stride] or [kernel, stride, padding] of integers "
                f"(kernel, stride >= 1, padding >= 0), got {layer!r} in {conv_layers!r}"
            )
        checked.append(tuple(int(v) for v in layer))
    return tuple(checked)


def default_channels(n_layers: int) -> tuple[int, ...]:
    """Filters of an image trunk (and of its mirrored decoder) of ``n_layers`` conv layers: 32, then 64s."""
    return (32,) + (64,) * (n_layers - 1)


def conv_spec(height: int, width: int, conv_layers: ConvLayers = CONV_LAYERS) -> list[tuple[int, int, int]]:
    """
    ``(kernel, stride, padding)`` of the trunk's conv layers for an image size. A layer given as
    ``(kernel, stride)`` is unpadded, except a 3x3 layer whose input is under 5 a side (84 px with
    the default layers: 20, 9, 7, 5), padded by 1 so that small images (36 px, SB3's floor) stay
    valid; ``(kernel, stride, padding)`` sets the padding.
    """
    spec = []
    for layer in validate_conv_layers(conv_layers):
        kernel, stride = layer[:2]
        default_padding = 1 if kernel == 3 and min(height, width) < 5 else 0
        padding = layer[2] if len(layer) == 3 else default_padding
        spec.append((kernel, stride, padding))
        height = conv_output_size(height, kernel, stride, padding)
        width = conv_output_size(width, kernel, stride, padding)
    return spec


class AERRCnnExtractor(BaseFeaturesExtractor):
    """
    Observation trunk of the AERR encoder for images (paper, section 5): conv layers with ReLU
    (``conv_layers``; the paper has four), then a fully connected layer.

    :param observation_space: a channel-first image ``Box``
    :param features_dim: size of the output features
    :param channels: filters of the conv layers, one entry a layer (``None``: :func:`default_channels`)
    :param normalized_image: whether the image is already in [0, 1] (SB3 convention)
    :param conv_layers: ``(kernel, stride)`` or ``(kernel, stride, padding)`` of each conv layer
        (default :data:`CONV_LAYERS`, NatureCNN-like; see :func:`conv_spec`)
    """

    def __init__(
        self,
        observation_space: spaces.Box,
        features_dim: int = 512,
        channels: Sequence[int] | None = None,
        normalized_image: bool = False,
        conv_layers: ConvLayers = CONV_LAYERS,
    ) -> None:
        if not is_image_space(observation_space, check_channels=False, normalized_image=normalized_image):
            raise ValueError(f"AERRCnnExtractor needs a channel-first image Box, got {observation_space}")
        conv_layers = validate_conv_layers(conv_layers)
        channels = default_channels(len(conv_layers)) if channels is None else channels
        if len(channels) != len(conv_layers):
            raise ValueError(f"channels must have {len(conv_layers)} entries (one a conv layer), got {channels!r}")
        super().__init__(observation_space, features_dim)
        n_input_channels, height, width = observation_space.shape
        layers: list[nn.Module] = []
        in_channels = n_input_channels
        spec = conv_spec(height, width, conv_layers)
        for out_channels, (kernel, stride, padding) in zip(channels, spec, strict=True):
            layers += [nn.Conv2d(in_channels, out_channels, kernel, stride, padding), nn.ReLU()]
            height = conv_output_size(height, kernel, stride, padding)
            width = conv_output_size(width, kernel, stride, padding)
            in_channels = out_channels
        if height < 1 or width < 1:
            raise ValueError(
                f"image {observation_space.shape} is too small for AERRCnnExtractor's layers {spec} "
                "(use larger images, or conv_layers that downsample less)"
            )
        self.cnn = nn.Sequential(*layers, nn.Flatten())
        self.linear = nn.Sequential(nn.Linear(in_channels * height * width, features_dim), nn.ReLU())

        # channels-last weights and inputs: oneDNN's native layout, no reorder around every conv
        self.cnn.to(memory_format=th.channels_last)  # type: ignore[call-overload]

    def forward(self, observations: th.Tensor) -> th.Tensor:
        return self.linear(self.cnn(observations.contiguous(memory_format=th.channels_last)))

    def forward_mixed(self, observations: th.Tensor, conv_dtype: str) -> th.Tensor:
        """:meth:`forward` with the conv layers under :func:`conv_autocast` and the linear layer in float32."""
        with conv_autocast(conv_dtype, observations.device):
            conv = self.cnn(observations.contiguous(memory_format=th.channels_last))
        return self.linear(conv.float())


LATENT_NORMS: tuple[str, ...] = ("none", "batch", "layer")
POSTERIOR_NORMS: tuple[str, ...] = ("none", "layer")
# How a past frame's recall target is reached from Z_t in an update (AERRModel(recall_chain=...)).
RECALL_CHAINS: tuple[str, ...] = ("none", "jump", "step", "both")


class LatentExtractor(BaseFeaturesExtractor):
    """
    What SAC's actor and critic read of the latent ``mu_t``: the latent itself (``"none"``), each
    dimension standardised by batch statistics (``"batch"``: ``BatchNorm1d`` without affine
    parameters; running statistics when acting), or SAC-AE's ``tanh(LayerNorm(mu_t))``
    (``"layer"``). A representation trained by reconstruction alone can hold what the task needs
    (a velocity, a remembered bearing) in directions of small variance; standardising every
    dimension puts them on the scale of the others.

    :param observation_space: the latent ``Box`` ``[D]``
    :param norm: ``"none"``, ``"batch"`` or ``"layer"``
    """

    def __init__(self, observation_space: spaces.Box, norm: str = "none") -> None:
        if norm not in LATENT_NORMS:
            raise ValueError(f"latent_norm must be one of {LATENT_NORMS}, got {norm!r}")
        latent_dim = int(observation_space.shape[0])
        super().__init__(observation_space, latent_dim)
        self.norm: nn.Module
        if norm == "batch":
            self.norm = nn.BatchNorm1d(latent_dim, affine=False, momentum=0.01)
        elif norm == "layer":
            self.norm = nn.Sequential(nn.LayerNorm(latent_dim), nn.Tanh())
        else:
            self.norm = nn.Identity()

    def forward(self, observations: th.Tensor) -> th.Tensor:
        return self.norm(observations.flatten(1))


class SubPixelUpsample(nn.Module):
    """
    A strided transposed conv done as a sub-pixel conv (Shi et al., 2016): a 3x3 conv to
    ``scale**2 * out_channels`` channels on a padded grid, a pixel shuffle, and a centre crop
    to the exact output size. For the image layer (1 channel, stride 4) it is about 1.5 times
    faster than ``ConvTranspose2d`` on CPU here.

    :param in_channels: input channels
    :param out_channels: output channels
    :param scale: upsampling factor (the stride it replaces)
    :param in_size: input ``(h, w)``
    :param out_size: output ``(H, W)``, at most ``scale * (in + 2)`` a side
    """

    def __init__(
        self, in_channels: int, out_channels: int, scale: int, in_size: tuple[int, int], out_size: tuple[int, int]
    ) -> None:
        super().__init__()
        grid = [-(-o // scale) for o in out_size]  # ceil(out / scale) cells a side
        pads = [g - i + 2 for g, i in zip(grid, in_size, strict=True)]  # 3x3 conv: out = in + pad - 2
        if min(pads) < 0:
            raise ValueError(f"cannot upsample {in_size} to {out_size} by {scale}")
        # F.pad order: (left, right, top, bottom)
        self.padding = (pads[1] // 2, pads[1] - pads[1] // 2, pads[0] // 2, pads[0] - pads[0] // 2)
        self.conv = nn.Conv2d(in_channels, out_channels * scale**2, 3)
        self.shuffle = nn.PixelShuffle(scale)
        self.crop = [(g * scale - o) // 2 for g, o in zip(grid, out_size, strict=True)]
        self.out_size = out_size

    def forward(self, x: th.Tensor) -> th.Tensor:
        x = self.shuffle(self.conv(nn.functional.pad(x, self.padding)))  # [B, C, scale * grid_h, scale * grid_w]
        top, left = self.crop
        return x[:, :, top : top + self.out_size[0], left : left + self.out_size[1]]


class ImageDecoder(nn.Module):
    """
    Mean of ``p(O_t | Z_t)`` for an image part: a fully connected layer and upsampling convs
    that mirror :class:`AERRCnnExtractor` (transposed convs, then a sub-pixel conv for the
    image layer), ending exactly at the image size.

    :param input_dim: size of the decoder torso output
    :param image_shape: channel-first ``(C, H, W)``
    :param channels: filters, as in the trunk (reversed here; ``None``: :func:`default_channels`)
    :param bounded: squash the mean into [0, 1] (images normalised by SB3's preprocessing)
    :param conv_layers: the trunk's conv layers, mirrored (see :class:`AERRCnnExtractor`)
    """

    def __init__(
        self,
        input_dim: int,
        image_shape: tuple[int, ...],
        channels: Sequence[int] | None = None,
        bounded: bool = True,
        conv_layers: ConvLayers = CONV_LAYERS,
    ) -> None:
        super().__init__()
        n_channels, height, width = image_shape
        sizes = [(height, width)]
        spec = conv_spec(height, width, conv_layers)
        channels = default_channels(len(spec)) if channels is None else channels
        if len(channels) != len(spec):
            raise ValueError(f"image_channels must have {len(spec)} entries (one a conv layer), got {channels!r}")
        for kernel, stride, padding in spec:
            h, w = sizes[-1]
            sizes.append((conv_output_size(h, kernel, stride, padding), conv_output_size(w, kernel, stride, padding)))
        self.start_shape = (channels[-1], *sizes[-1])
        self.linear = nn.Sequential(nn.Linear(input_dim, channels[-1] * sizes[-1][0] * sizes[-1][1]), nn.ReLU())
        layers: list[nn.Module] = []
        out_channels_list = [n_channels, *channels[:-1]]
        for i in reversed(range(len(spec))):
            kernel, stride, padding = spec[i]
            (h_in, w_in), (h_out, w_out) = sizes[i + 1], sizes[i]
            # [B, c, h_in, w_in] -> [B, c', h_out, w_out]
            if i > 0:  # hidden layers: transposed convs, output_padding recovers the rows a strided conv dropped
                pad_h = h_out - ((h_in - 1) * stride - 2 * padding + kernel)
                pad_w = w_out - ((w_in - 1) * stride - 2 * padding + kernel)
                layers.append(
                    nn.ConvTranspose2d(channels[i], out_channels_list[i], kernel, stride, padding, (pad_h, pad_w))
                )
            else:  # the image layer: a sub-pixel conv, faster than a transposed conv to few channels
                layers.append(SubPixelUpsample(channels[i], out_channels_list[i], stride, (h_in, w_in), (h_out, w_out)))
            if i > 0:
                layers.append(nn.ReLU())
        if bounded:
            layers.append(nn.Sigmoid())
        self.deconv = nn.Sequential(*layers).to(memory_format=th.channels_last)  # type: ignore[call-overload]
        self.image_shape = tuple(image_shape)

    def forward(self, hidden: th.Tensor, conv_dtype: str = "float32") -> th.Tensor:
        x = self.linear(hidden).view(-1, *self.start_shape)  # [B, c, h, w], float32
        x = x.contiguous(memory_format=th.channels_last)
        with conv_autocast(conv_dtype, x.device):  # the upsampling convs, in bfloat16 where asked
            out = self.deconv(x)  # [B, C, H, W]
        assert out.shape[1:] == self.image_shape, (out.shape, self.image_shape)
        return out.float()


def zero_linear(in_features: int, out_features: int) -> nn.Linear:
    """A bias-free linear map that starts at zero: a skip path that leaves the network as it was at first."""
    layer = nn.Linear(in_features, out_features, bias=False)
    nn.init.zeros_(layer.weight)
    return layer


class GaussianHead(nn.Module):
    """
    An MLP that outputs a diagonal Gaussian over ``Z`` (used for the posterior and the priors).

    :param input_dim: input size
    :param net_arch: hidden layer sizes
    :param latent_dim: size of ``Z``
    :param activation_fn: activation between hidden layers
    :param mean_bound: if given, the mean is ``b * tanh(m / b)``: within ``[-b, b]`` and close to ``m``
        for ``|m|`` well below ``b``
    :param linear_skip: add a linear map of the inputs to the mean (zero at initialisation), so that the
        head can copy or shift its inputs exactly, which an MLP only approximates
    :param mean_norm: layer-normalise the mean's pre-activation (no gain or bias) before the bound:
        each sample's ``m`` has zero mean and unit variance over its dimensions, so that
        ``b * tanh(m / b)`` stays in its graded range instead of saturating at ``+-b``
    :param min_std: floor of the standard deviation (``0``: only the numerical clamp ``exp(LOG_STD_MIN)``)
    """

    def __init__(
        self,
        input_dim: int,
        net_arch: Sequence[int],
        latent_dim: int,
        activation_fn: type[nn.Module] = nn.ReLU,
        mean_bound: float | None = None,
        linear_skip: bool = False,
        mean_norm: bool = False,
        min_std: float = 0.0,
    ) -> None:
        super().__init__()
        self.net = nn.Sequential(*create_mlp(input_dim, 2 * latent_dim, list(net_arch), activation_fn))
        self.min_log_std = max(LOG_STD_MIN, math.log(min_std)) if min_std > 0 else LOG_STD_MIN
        self.latent_dim = latent_dim
        self.mean_bound = mean_bound
        self.mean_norm = mean_norm
        self.skip = zero_linear(input_dim, latent_dim) if linear_skip else None

    def forward(self, inputs: th.Tensor) -> DiagGaussian:
        mean, log_std = self.net(inputs).split(self.latent_dim, dim=-1)  # [B, D] each
        if self.skip is not None:
            mean = mean + self.skip(inputs)
        return DiagGaussian(self._bounded(mean), log_std.clamp(self.min_log_std, LOG_STD_MAX))

    def mean(self, inputs: th.Tensor) -> th.Tensor:
        """The mean alone: the last layer's log-std rows are skipped (acting reads no more)."""
        *hidden_layers, last = self.net
        assert isinstance(last, nn.Linear)
        hidden = inputs
        for layer in hidden_layers:
            hidden = layer(hidden)
        mean = F.linear(hidden, last.weight[: self.latent_dim], last.bias[: self.latent_dim])
        if self.skip is not None:
            mean = mean + self.skip(inputs)
        return self._bounded(mean)

    def _bounded(self, mean: th.Tensor) -> th.Tensor:
        if self.mean_norm:
            mean = F.layer_norm(mean, (self.latent_dim,))
        return mean if self.mean_bound is None else self.mean_bound * th.tanh(mean / self.mean_bound)


def observation_parts(observation_space: spaces.Space) -> dict[str, spaces.Space]:
    """The parts of an observation space that the decoder reconstructs, by key."""
    if isinstance(observation_space, spaces.Dict):
        return dict(observation_space.spaces)
    return {OBS_KEY: observation_space}


class AERRModel(nn.Module):
    """
    The recurrent conditional VAE of AERR: an observation trunk, the posterior, the decoder and
    the learned priors. See :class:`~sb3_aerr.sac.policies.AERRPolicy` for the parameters.

    :param observation_space: the (channel-first) observation space
    :param action_space: a continuous ``Box``
    :param features_extractor: the observation trunk, any SB3 features extractor
    :param latent_dim: size of ``Z_t``
    :param lags: the lags ``K`` of the context
    :param priors: enabled priors, a subset of ``PRIOR_NAMES``
    :param encoder_net_arch: hidden layers of the posterior MLP
    :param decoder_net_arch: hidden layers of the decoder torso
    :param lag_net_arch: hidden layers of the lag heads alone, after the decoder torso (``()``: each lag head
        is one linear map of the torso's output); see ``AERRPolicy``
    :param prior_net_arch: hidden layers of the learned priors
    :param forward_uses_action: the forward prior models ``p(Z_t | Z_{t-1}, A_{t-1})`` (True) or
        the paper's ``p(Z_t | Z_{t-1})`` (False)
    :param normalize_images: divide images by 255 (SB3 convention)
    :param image_channels: filters of the image decoder's upsampling convs (``None``: :func:`default_channels`)
    :param conv_layers: the image trunk's conv layers, which the image decoder mirrors
    :param activation_fn: activation of the MLPs
    :param latent_bound: bound of the posterior mean (``None``: unbounded); see ``AERRPolicy``
    :param posterior_norm: ``"layer"``: the posterior mean's pre-activation is layer-normalised before
        the bound (``"none"``: not); see ``AERRPolicy``
    :param posterior_min_std: floor of the posterior's standard deviation (``0``: none); see ``AERRPolicy``
    :param linear_skip: give the posterior, the priors and the decoder's vector heads a linear path beside
        their MLPs (zero at initialisation; see ``AERRPolicy``)
    :param obs_lags: lags ``k`` (a subset of ``lags``) at which the decoder also reconstructs the vector
        observation ``O_{t-k}`` itself (see ``AERRPolicy``)
    :param conv_dtype: precision of an image trunk and of the image decoders in training mode:
        ``"float32"``, ``"bfloat16"`` (autocast) or ``"auto"`` (bfloat16 where the device runs it
        natively). In eval mode (acting, the memory tools) they run in float32, which is faster for
        one observation at a time
    :param reward_head: model ``p(R_t | Z_t, A_t)`` (see ``AERRPolicy(reward_loss_weight=...)``)
    :param reward_uses_obs: the reward head models ``p(R_t | Z_t, O_t, A_t)`` instead, reading the trunk
        features of ``O_t`` too (see ``AERRPolicy``)
    :param predict_next: decode the forward prior's mean of ``Z_{t+1}`` given ``(Z_t, A_t)`` into
        ``O_{t+1}`` (vector parts; see ``AERRPolicy(predict_loss_weight=...)``); needs the forward prior
        with the action
    :param recall_chain: how the past frame ``O_{t-s}`` that an update recalls (image parts with ``obs_lags``)
        is reached from ``Z_t``: ``"none"``, one hop of the lag-``k`` head for a drawn lag ``k`` (``s = k``);
        ``"jump"``, any step back ``s`` up to the longest obs lag through the lag heads' means, largest lags
        first, as :func:`~sb3_aerr.memory.recall.recall` reaches it with ``jump=True``; ``"step"``, ``s`` hops
        of the lag-1 head, as ``recall`` walks step by step; ``"both"``: the first half of the recalled
        samples jump, the others step. The gradient runs back along the hops into ``Z_t`` (within the one
        time step: no BPTT through the encoder). See :meth:`recall_chain_latents`
    :param image_shift: in training mode, the trunk reads each image part shifted by a random whole
        number of pixels in ``[-image_shift, image_shift]`` per sample and axis (DrQ's random shift,
        :func:`~sb3_aerr.common.augment.random_shift`), while the decoder's targets stay the unshifted
        frames; 0: no shift. In eval mode (acting, the memory tools) the trunk reads the frame as it is
    """

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Box,
        features_extractor: BaseFeaturesExtractor,
        latent_dim: int,
        lags: Sequence[int],
        priors: Sequence[str],
        encoder_net_arch: Sequence[int] = (512,),
        decoder_net_arch: Sequence[int] = (512,),
        prior_net_arch: Sequence[int] = (512,),
        forward_uses_action: bool = True,
        normalize_images: bool = True,
        image_channels: Sequence[int] | None = None,
        activation_fn: type[nn.Module] = nn.ReLU,
        latent_bound: float | None = None,
        conv_dtype: str = "float32",
        linear_skip: bool = False,
        obs_lags: Sequence[int] = (),
        conv_layers: ConvLayers = CONV_LAYERS,
        reward_head: bool = False,
        predict_next: bool = False,
        reward_uses_obs: bool = False,
        image_shift: int = 0,
        posterior_norm: str = "none",
        recall_chain: str = "none",
        posterior_min_std: float = 0.0,
        lag_net_arch: Sequence[int] = (),
    ) -> None:
        super().__init__()
        self.lag_net_arch = check_widths("lag_net_arch", lag_net_arch)
        self.posterior_min_std = check_weight("posterior_min_std", posterior_min_std)
        if recall_chain not in RECALL_CHAINS:
            raise ValueError(f"recall_chain must be one of {RECALL_CHAINS}, got {recall_chain!r}")
        self.recall_chain = recall_chain
        lags, priors = validate_aerr_config(latent_dim, lags, priors)
        if posterior_norm not in POSTERIOR_NORMS:
            raise ValueError(f"posterior_norm must be one of {POSTERIOR_NORMS}, got {posterior_norm!r}")
        self.posterior_norm = posterior_norm
        if predict_next and not ("forward" in priors and forward_uses_action):
            raise ValueError(
                "predict_next rolls the forward prior p(Z_{t+1} | Z_t, A_t) one step: it needs 'forward' in priors "
                f"and forward_uses_action=True (got priors={tuple(priors)}, forward_uses_action={forward_uses_action})"
            )
        self.obs_lags = validate_obs_lags(obs_lags, lags, observation_space)
        if conv_dtype not in CONV_DTYPES:
            raise ValueError(f"conv_dtype must be one of {CONV_DTYPES}, got {conv_dtype!r}")
        self.conv_dtype = conv_dtype
        self.latent_bound = check_positive_or_none("latent_bound", latent_bound)
        self.observation_space = observation_space
        self.latent_dim = latent_dim
        self.lags = lags
        self.priors = priors
        self.forward_uses_action = forward_uses_action
        self.normalize_images = normalize_images
        self.action_dim = int(action_space.shape[0])
        n_lags = len(lags)
        # Observation trunk: features of O_t, shared by the posterior and the associative prior.
        self.trunk = features_extractor
        features_dim = features_extractor.features_dim
        # q(Z_t | O_t, A_{t-1}, first_t, Z_{t-k} for k in K)
        posterior_in = features_dim + self.action_dim + 1 + n_lags * latent_dim + n_lags
        self.linear_skip = linear_skip
        self.posterior = GaussianHead(
            posterior_in,
            encoder_net_arch,
            latent_dim,
            activation_fn,
            latent_bound,
            linear_skip,
            mean_norm=posterior_norm == "layer",
            min_std=self.posterior_min_std,
        )
        # p(X_t, C_t | Z_t): a torso, then one head per part
        self.decoder_torso = nn.Sequential(*create_mlp(latent_dim, -1, list(decoder_net_arch), activation_fn, True))
        hidden = decoder_net_arch[-1] if decoder_net_arch else latent_dim
        observation_heads: dict[str, nn.Module] = {}
        self.image_keys: tuple[str, ...] = tuple(
            key
            for key, part in observation_parts(observation_space).items()
            if is_image_space(part, check_channels=False, normalized_image=not normalize_images)
        )
        check_count("image_shift", image_shift)
        if image_shift and not self.image_keys:
            raise ValueError(f"image_shift={image_shift} shifts images, and this observation space has none")
        if conv_dtype != "float32" and not self.image_keys:
            raise ValueError(
                f"conv_dtype={conv_dtype!r} sets the precision of image convolutions, "
                "and this observation space has none"
            )
        self.image_shift = int(image_shift)
        for key, part in observation_parts(observation_space).items():
            if key in self.image_keys:
                assert isinstance(part, spaces.Box)
                observation_heads[key] = ImageDecoder(
                    hidden, part.shape, image_channels, bounded=normalize_images, conv_layers=conv_layers
                )
            else:  # a vector (or one-hot) part, flattened
                observation_heads[key] = nn.Linear(hidden, get_flattened_obs_dim(part))
        self.observation_heads = nn.ModuleDict(observation_heads)  # p(O_t | Z_t)
        self.action_head = nn.Linear(hidden, self.action_dim)  # p(A_{t-1} | Z_t)
        self.first_head = nn.Linear(hidden, 1)  # p(first_t | Z_t), Bernoulli logit
        # p(Z_{t-k} | Z_t): the lag heads' own hidden layers (none by default), then one output slice per lag
        self.lag_torso = nn.Sequential(*create_mlp(hidden, -1, list(self.lag_net_arch), activation_fn))
        self.lag_head = nn.Linear(self.lag_net_arch[-1] if self.lag_net_arch else hidden, n_lags * latent_dim)
        self.recall_dim = recall_dim(observation_space) if self.obs_lags else 0
        # Image parts recalled through the lag head and the image decoder: p(O_{t-k} | Z_{t-k}), Z_{t-k} ~ p(. | Z_t)
        self.recall_image_keys = recall_image_keys(observation_space) if self.obs_lags else ()
        if recall_chain != "none" and not self.recall_image_keys:
            raise ValueError(
                f"recall_chain={recall_chain!r} chains the recall of past frames: it needs an image part and obs_lags"
            )
        self._obs_lag_positions = [lags.index(k) for k in self.obs_lags]  # where each obs lag sits in lags
        if self.recall_dim:  # p(O_{t-k} | Z_t) for k in obs_lags, the vector parts flattened and joined
            self.recall_head = nn.Linear(hidden, len(self.obs_lags) * self.recall_dim)
        # Linear paths Z_t -> the means of the vector parts: a delay line of recent values is then exact.
        self.decoder_skips = nn.ModuleDict(
            {name: zero_linear(latent_dim, size) for name, size in self._skip_sizes().items()} if linear_skip else {}
        )
        # p(R_t | Z_t, A_t), or p(R_t | Z_t, O_t, A_t), a Gaussian: the reward of the step, which depends
        # on the state the latent must hold (with O_t given, on the part of it that O_t does not show)
        if reward_uses_obs and not reward_head:
            raise ValueError(
                "reward_uses_obs=True shapes the reward head, which this model has not (reward_head=False)"
            )
        self.reward_uses_obs = reward_uses_obs
        reward_in = latent_dim + self.action_dim + (features_dim if reward_uses_obs else 0)
        self.reward_head = (
            nn.Sequential(*create_mlp(reward_in, 1, list(decoder_net_arch), activation_fn)) if reward_head else None
        )
        if predict_next and len(self.image_keys) == len(self.observation_heads):
            raise ValueError("predict_next predicts the vector parts of O_{t+1}, and this observation space has none")
        self.predict_next = predict_next
        # Learned priors (the unconditional one, N(0, I), has no parameters)
        if "forward" in priors:
            # p(Z_t | Z_{t-1}, A_{t-1}) or, without the action, the paper's p(Z_t | Z_{t-1})
            forward_in = latent_dim + 1 + (self.action_dim if forward_uses_action else 0)
            self.forward_prior_net = GaussianHead(
                forward_in, prior_net_arch, latent_dim, activation_fn, linear_skip=linear_skip
            )
        if "associative" in priors:
            # p(Z_t | O_t)
            self.associative_prior_net = GaussianHead(
                features_dim, prior_net_arch, latent_dim, activation_fn, linear_skip=linear_skip
            )

    def _skip_sizes(self) -> dict[str, int]:
        """The output size of each linear path of ``linear_skip``: vector parts, action, lags, recall."""
        sizes = {
            f"obs_{key}": get_flattened_obs_dim(part)
            for key, part in observation_parts(self.observation_space).items()
            if key not in self.image_keys
        }
        sizes.update(action=self.action_dim, lags=len(self.lags) * self.latent_dim)
        if self.recall_dim:
            sizes["recall"] = len(self.obs_lags) * self.recall_dim
        return sizes

    # --- observations -----------------------------------------------------------------
    def preprocess(self, observations: TensorObs) -> dict[str, th.Tensor]:
        """SB3's preprocessing (images to [0, 1], one-hot), split into the decoder's parts."""
        processed = preprocess_obs(observations, self.observation_space, normalize_images=self.normalize_images)
        if isinstance(processed, dict):
            return processed
        return {OBS_KEY: processed}

    def augment(self, parts: dict[str, th.Tensor]) -> dict[str, th.Tensor]:
        """The parts the trunk reads in an update: images randomly shifted (``image_shift``, training mode only)."""
        if not (self.training and self.image_shift):
            return parts
        return {
            key: random_shift(value, self.image_shift) if key in self.image_keys else value
            for key, value in parts.items()
        }

    def trunk_input(self, parts: dict[str, th.Tensor]) -> TensorObs:
        """What the trunk reads of the preprocessed observation parts: the dict, or its one part."""
        return parts if isinstance(self.observation_space, spaces.Dict) else parts[OBS_KEY]

    def extract_features(self, parts: dict[str, th.Tensor]) -> th.Tensor:
        """Trunk features of the preprocessed observation parts ``[B, F]``."""
        trunk_input = self.trunk_input(parts)
        conv_dtype = self.conv_dtype if self.training else "float32"
        if not self.image_keys or conv_dtype == "float32":
            return self.trunk(trunk_input)
        if isinstance(self.trunk, AERRCnnExtractor):
            return self.trunk.forward_mixed(trunk_input, conv_dtype)  # type: ignore[arg-type]
        with conv_autocast(conv_dtype, next(iter(parts.values())).device):
            return self.trunk(trunk_input).float()

    # --- the distributions ------------------------------------------------------------
    def posterior_from_features(
        self,
        features: th.Tensor,
        prev_actions: th.Tensor,
        firsts: th.Tensor,
        context: th.Tensor,
        context_mask: th.Tensor,
    ) -> DiagGaussian:
        """
        ``q(Z_t | X_t, C_t)``; absent context latents are zeroed (``z_init``) and flagged.

        :param features: trunk features of ``O_t`` ``[B, F]``
        :param prev_actions: ``A_{t-1}``, scaled to [-1, 1] ``[B, A]``
        :param firsts: ``first_t``, 1 at an episode's first step ``[B, 1]``
        :param context: the stored latents ``Z_{t-k}`` at each lag ``[B, L, D]``
        :param context_mask: 1 where ``Z_{t-k}`` is in the episode ``[B, L]``
        :return: the diagonal Gaussian ``q``
        """
        return self.posterior(self._posterior_inputs(features, prev_actions, firsts, context, context_mask))

    def posterior_mean_from_features(
        self,
        features: th.Tensor,
        prev_actions: th.Tensor,
        firsts: th.Tensor,
        context: th.Tensor,
        context_mask: th.Tensor,
    ) -> th.Tensor:
        """The mean of :meth:`posterior_from_features` alone, ``mu_t`` ``[B, D]`` (cheaper: for acting)."""
        return self.posterior.mean(self._posterior_inputs(features, prev_actions, firsts, context, context_mask))

    def _posterior_inputs(
        self,
        features: th.Tensor,
        prev_actions: th.Tensor,
        firsts: th.Tensor,
        context: th.Tensor,
        context_mask: th.Tensor,
    ) -> th.Tensor:
        batch = features.shape[0]
        assert context.shape == (batch, len(self.lags), self.latent_dim), context.shape
        assert context_mask.shape == (batch, len(self.lags)), context_mask.shape
        masked = (context * context_mask.unsqueeze(-1)).flatten(1)  # [B, L * D]
        return th.cat([features, prev_actions, firsts.view(batch, 1), masked, context_mask], dim=1)

    def encode(
        self,
        observations: TensorObs,
        prev_actions: th.Tensor,
        firsts: th.Tensor,
        context: th.Tensor,
        context_mask: th.Tensor,
    ) -> DiagGaussian:
        """
        ``q(Z_t | X_t, C_t)`` from raw observations: :meth:`posterior_from_features` of their trunk features.

        :param observations: the raw observations, as tensors by part (uint8 images)
        :param prev_actions: ``A_{t-1}``, scaled to [-1, 1] ``[B, A]``
        :param firsts: ``first_t`` ``[B, 1]``
        :param context: the stored latents ``Z_{t-k}`` at each lag ``[B, L, D]``
        :param context_mask: 1 where ``Z_{t-k}`` is in the episode ``[B, L]``
        :return: the diagonal Gaussian ``q``
        """
        features = self.extract_features(self.preprocess(observations))
        return self.posterior_from_features(features, prev_actions, firsts, context, context_mask)

    def decode(self, latents: th.Tensor) -> AERRDecoded:
        """Means (and the first-step logit) of ``p(X_t, C_t | Z_t)``."""
        hidden = self.decoder_torso(latents)  # [B, H]
        parts = {**self._image_means(hidden), **self._vector_means(hidden, latents)}
        observations = {key: parts[key] for key in self.observation_heads}  # in the heads' order
        lag_means = self.lag_head(self.lag_torso(hidden))  # [B, L * D]
        lags = self._skip("lags", lag_means, latents).view(-1, len(self.lags), self.latent_dim)  # [B, L, D]
        actions = self._skip("action", self.action_head(hidden), latents)
        recalled = self._recall_means(hidden, latents) if self.recall_dim else None
        return AERRDecoded(observations, actions, self.first_head(hidden), lags, recalled)

    def decode_past_observations(self, latents: th.Tensor) -> th.Tensor:
        """
        Means of ``p(O_{t-k} | Z_t)`` of the vector parts at each of ``obs_lags`` alone (the recall head of
        :meth:`decode`, without the other heads), ``[B, Lo, O]``.
        """
        if not self.recall_dim:
            raise ValueError("this model recalls no past vector observations (obs_lags empty or no vector part)")
        return self._recall_means(self.decoder_torso(latents), latents)

    def _recall_means(self, hidden: th.Tensor, latents: th.Tensor) -> th.Tensor:
        """The recall head (with its linear path) on the decoder torso's output ``[B, H]``: ``[B, Lo, O]``."""
        recalled = self._skip("recall", self.recall_head(hidden), latents)
        return recalled.view(-1, len(self.obs_lags), self.recall_dim)  # [B, Lo, O]

    def lag_mean(self, latents: th.Tensor, lag: int) -> th.Tensor:
        """The mean of ``p(Z_{t-k} | Z_t)`` for one lag ``k`` alone (one hop of recall), ``[B, D]``."""
        rows = slice(self.lags.index(lag) * self.latent_dim, (self.lags.index(lag) + 1) * self.latent_dim)
        hidden = self.lag_torso(self.decoder_torso(latents))
        mean = F.linear(hidden, self.lag_head.weight[rows], self.lag_head.bias[rows])
        if "lags" in self.decoder_skips:
            skip = self.decoder_skips["lags"]
            assert isinstance(skip, nn.Linear)
            mean = mean + F.linear(latents, skip.weight[rows], None if skip.bias is None else skip.bias[rows])
        return mean

    def recall_chain_latents(self, latents: th.Tensor, steps: th.Tensor, jump: th.Tensor) -> th.Tensor:
        """
        ``Z_{t-s}`` reached from ``Z_t`` by hops of the lag heads' means, each sample its own ``s``:
        where ``jump`` is set, the largest lags first (``37 = 32 + 4 + 1``, the path of
        :func:`~sb3_aerr.memory.recall.recall` with ``jump=True``), elsewhere ``s`` hops of the lag-1 head
        (``jump=False``). The graph runs along the hops.

        :param latents: ``Z_t`` ``[n, D]``
        :param steps: steps back ``s >= 0`` ``[n]`` (long)
        :param jump: ``[n]`` (bool)
        :return: ``[n, D]``
        """
        assert steps.shape == jump.shape == latents.shape[:1], (steps.shape, jump.shape, latents.shape)
        rest, counts = steps.clone(), {}
        for lag in sorted(self.lags, reverse=True):  # hops of each lag, per sample [n]
            counts[lag] = th.where(jump, rest // lag, rest if lag == 1 else th.zeros_like(rest))
            rest = rest - counts[lag] * lag
        most = th.stack([counts[lag].max() for lag in counts]).tolist()  # one host sync: the hops to run
        for (lag, count), hops in zip(counts.items(), most, strict=True):
            for hop in range(int(hops)):
                latents = th.where((count > hop).unsqueeze(1), self.lag_mean(latents, lag), latents)
        return latents

    def _skip(self, name: str, mean: th.Tensor, latents: th.Tensor) -> th.Tensor:
        """A decoder mean plus its linear path from ``Z_t``, where there is one."""
        return mean + self.decoder_skips[name](latents) if name in self.decoder_skips else mean

    def forward_prior(self, prev_latents: th.Tensor, prev_mask: th.Tensor, prev_actions: th.Tensor) -> DiagGaussian:
        """
        ``p(Z_t | Z_{t-1}, A_{t-1})`` (or ``p(Z_t | Z_{t-1})`` without ``forward_uses_action``).

        :param prev_latents: ``Z_{t-1}`` ``[B, D]``
        :param prev_mask: 0 at an episode start (``Z_{t-1}`` absent), else 1 ``[B, 1]`` or ``[B]``
        :param prev_actions: ``A_{t-1}`` ``[B, A]`` (read only with ``forward_uses_action``)
        :return: the diagonal Gaussian prior
        :raises ValueError: the model has no forward prior
        """
        if "forward" not in self.priors:
            raise ValueError(f"this model has no forward prior (priors={self.priors}); enable 'forward' to imagine")
        prev_mask = prev_mask.view(-1, 1)
        inputs = [prev_latents * prev_mask, prev_mask]
        if self.forward_uses_action:
            inputs.append(prev_actions)
        return self.forward_prior_net(th.cat(inputs, dim=1))

    def associative_prior(self, features: th.Tensor) -> DiagGaussian:
        """``p(Z_t | O_t)`` from trunk features."""
        if "associative" not in self.priors:
            raise ValueError(f"this model has no associative prior (priors={self.priors}); enable 'associative'")
        return self.associative_prior_net(features)

    def forward(
        self,
        observations: TensorObs,
        prev_actions: th.Tensor,
        firsts: th.Tensor,
        context: th.Tensor,
        context_mask: th.Tensor,
        recall_lags: th.Tensor | None = None,
        actions: th.Tensor | None = None,
        recall_steps: th.Tensor | None = None,
    ) -> AERRForward:
        """
        One AERR step on a batch of single time steps: encode, sample ``Z_t`` by the
        reparameterisation trick, decode, and evaluate the learned priors.
        The context is data: it must not require grad (no backpropagation through time).

        :param recall_lags: for image parts with ``obs_lags``: the position in ``obs_lags`` of the lag
            ``k`` whose frame ``O_{t-k}`` each of the first ``n <= B`` samples recalls ``[n]`` (long); the lag
            head's mean of ``Z_{t-k}`` is decoded by the image decoders into ``AERRForward.recalled_images``
            ``[n, C, H, W]``
        :param recall_steps: with ``recall_chain`` other than ``"none"``: the step back ``s`` of the frame
            ``O_{t-s}`` that each of the first ``n`` samples recalls ``[n]`` (long), in place of ``recall_lags``;
            ``Z_{t-s}`` is :meth:`recall_chain_latents` of the sampled ``Z_t``
        :param actions: ``A_t`` ``[B, A]``, for the reward head and the one-step prediction (where enabled)
        """
        assert not context.requires_grad, "the context C_t is replay data; it must not carry a graph"
        parts = self.preprocess(observations)  # the decoder's targets, unshifted
        features = self.extract_features(self.augment(parts))
        posterior = self.posterior_from_features(features, prev_actions, firsts, context, context_mask)
        latents = posterior.mean + posterior.log_std.exp() * th.randn_like(posterior.mean)  # Z_t ~ q
        priors: dict[str, DiagGaussian] = {}
        if "forward" in self.priors:
            priors["forward"] = self.forward_prior(context[:, 0], context_mask[:, 0], prev_actions)
        if "associative" in self.priors:
            priors["associative"] = self.associative_prior(features)
        decoded = self.decode(latents)
        recalled_images = None
        chained = bool(self.recall_image_keys) and self.recall_chain != "none"
        if chained and recall_steps is not None:
            assert recall_steps.dim() == 1 and len(recall_steps) <= len(latents), recall_steps.shape
            n = len(recall_steps)
            index = th.arange(n, device=latents.device)
            jump = (
                index < (n + 1) // 2
                if self.recall_chain == "both"
                else th.full_like(index, self.recall_chain == "jump", dtype=th.bool)
            )
            past_latents = self.recall_chain_latents(latents[:n], recall_steps, jump)  # Z_{t-s} [n, D]
            recalled_images = self.decode_images(past_latents)  # means of O_{t-s}, [n, C, H, W] by key
        elif chained and recall_lags is not None:
            raise ValueError(
                f"recall_chain={self.recall_chain!r} recalls O_{{t-s}} by its step back: pass recall_steps"
            )
        elif self.recall_image_keys and recall_lags is not None:
            assert recall_lags.dim() == 1 and len(recall_lags) <= len(latents), recall_lags.shape
            positions = th.as_tensor(self._obs_lag_positions, device=latents.device)[recall_lags]  # [n]
            lag_latents = decoded.lags[th.arange(len(positions), device=latents.device), positions]  # Z_{t-k} [n, D]
            recalled_images = self.decode_images(lag_latents)
        rewards, predicted = None, None
        if actions is not None and self.reward_head is not None:
            reward_inputs = [latents, features, actions] if self.reward_uses_obs else [latents, actions]
            rewards = self.reward_head(th.cat(reward_inputs, dim=1))  # [B, 1]
        if actions is not None and self.predict_next:
            ones = th.ones_like(latents[:, :1])
            next_latents = self.forward_prior(latents, ones, actions).mean  # mean of p(Z_{t+1} | Z_t, A_t) [B, D]
            predicted = self.decode_vectors(next_latents)
        return AERRForward(parts, features, posterior, latents, decoded, priors, recalled_images, rewards, predicted)

    def decode_vectors(self, latents: th.Tensor) -> dict[str, th.Tensor]:
        """Means of ``p(O | Z)`` for the vector parts only, by key (flattened)."""
        return self._vector_means(self.decoder_torso(latents), latents)

    def _vector_means(self, hidden: th.Tensor, latents: th.Tensor) -> dict[str, th.Tensor]:
        """The vector heads (with their linear paths) on the decoder torso's output ``[B, H]``."""
        return {
            key: self._skip(f"obs_{key}", head(hidden), latents)
            for key, head in self.observation_heads.items()
            if key not in self.image_keys
        }

    def decode_images(self, latents: th.Tensor) -> dict[str, th.Tensor]:
        """Means of ``p(O | Z)`` for the image parts only (the recall of past frames), ``[B, C, H, W]`` each."""
        return self._image_means(self.decoder_torso(latents))

    def _image_means(self, hidden: th.Tensor) -> dict[str, th.Tensor]:
        """The image heads on the decoder torso's output ``[B, H]`` (float32 when not training)."""
        conv_dtype = self.conv_dtype if self.training else "float32"
        return {key: self.observation_heads[key](hidden, conv_dtype) for key in self.image_keys}

    def preprocess_images(self, images: dict[str, th.Tensor]) -> dict[str, th.Tensor]:
        """Stored image parts on the decoder's scale, by SB3's preprocessing (as :meth:`preprocess`)."""
        parts = observation_parts(self.observation_space)
        return {
            key: preprocess_obs(value, parts[key], normalize_images=self.normalize_images).float()  # type: ignore[union-attr]
            for key, value in images.items()
        }
