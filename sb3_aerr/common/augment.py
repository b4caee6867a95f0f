"""
Image augmentation for pixel SAC baselines: DrQ's random shift.

DrQ (Kostrikov et al., 2020, https://arxiv.org/abs/2004.13649) and DrQ-v2 (Yarats et al., 2021,
https://arxiv.org/abs/2107.09645) pad each image by ``pad`` pixels, repeating its border, and crop
it back to its size at a random offset: a shift of up to ``pad`` pixels each way. DrQ used
``pad=4`` at 84x84. The observation and the next observation of a transition are shifted
independently, as DrQ-v2 does (DrQ's K = M = 1).

:class:`RandomShiftReplayBuffer` applies it to every sampled batch, so that stock SB3 ``SAC``
trains on shifted images with its unchanged ``train()``:

.. code-block:: python

    from stable_baselines3 import SAC
    from sb3_aerr.common.augment import RandomShiftReplayBuffer
    from sb3_aerr.sac.baseline import SharedCnnSACPolicy

    model = SAC(SharedCnnSACPolicy, env, replay_buffer_class=RandomShiftReplayBuffer,
                replay_buffer_kwargs=dict(pad=4))

:class:`RandomShiftNStepReplayBuffer` does the same over SB3's ``NStepReplayBuffer`` (DrQ-v2's
3-step returns): ``replay_buffer_kwargs=dict(pad=4, n_steps=3, gamma=0.99)``.
"""

from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.buffers import NStepReplayBuffer, ReplayBuffer
from stable_baselines3.common.preprocessing import is_image_space, is_image_space_channels_first
from stable_baselines3.common.type_aliases import ReplayBufferSamples
from stable_baselines3.common.vec_env import VecNormalize

from sb3_aerr.common.checks import check_count, check_n_step_returns

__all__ = ["RandomShiftNStepReplayBuffer", "RandomShiftReplayBuffer", "random_shift"]


def random_shift(images: th.Tensor, pad: int, generator: th.Generator | None = None) -> th.Tensor:
    """
    Shift each image of a batch by a random whole number of pixels in ``[-pad, pad]`` along each
    axis, the pixels shifted in repeating the border (replicate padding, then a random crop).

    Works on any dtype (``uint8`` included), since it only gathers pixels.

    :param images: ``[B, C, H, W]``, channel first
    :param pad: largest shift in pixels, ``>= 0`` (0: the images unchanged)
    :param generator: random generator of the shifts (``None``: torch's global one)
    :return: ``[B, C, H, W]``, same dtype and device
    """
    if images.dim() != 4:
        raise ValueError(f"random_shift expects a [B, C, H, W] batch, got shape {tuple(images.shape)}")
    pad = check_count("pad", pad)
    if pad == 0:
        return images
    batch, _, height, width = images.shape
    device = images.device
    # Offsets in [0, 2 pad], drawn on the CPU so that a seeded generator gives the same shifts on any device.
    offsets = th.randint(0, 2 * pad + 1, (batch, 2), generator=generator).to(device) - pad  # [B, 2]
    rows = (th.arange(height, device=device)[None, :] + offsets[:, :1]).clamp(0, height - 1)  # [B, H]
    cols = (th.arange(width, device=device)[None, :] + offsets[:, 1:]).clamp(0, width - 1)  # [B, W]
    index = th.arange(batch, device=device)[:, None, None]  # [B, 1, 1]
    # Advanced indices around a slice put their broadcast shape first: [B, H, W, C].
    shifted = images[index, :, rows[:, :, None], cols[:, None, :]]
    return shifted.permute(0, 3, 1, 2).contiguous()  # [B, C, H, W]


class RandomShiftReplayBuffer(ReplayBuffer):
    """
    SB3 replay buffer whose sampled observations and next observations are randomly shifted
    images (:func:`random_shift`, each independently). The stored data stay unchanged.

    Same parameters as :class:`stable_baselines3.common.buffers.ReplayBuffer`, and:

    :param pad: largest shift in pixels (DrQ: 4 at 84x84); 0 turns the augmentation off
    """

    def __init__(
        self,
        buffer_size: int,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        device: th.device | str = "auto",
        n_envs: int = 1,
        optimize_memory_usage: bool = False,
        handle_timeout_termination: bool = True,
        pad: int = 4,
        **kwargs: Any,
    ) -> None:
        is_image = isinstance(observation_space, spaces.Box) and is_image_space(observation_space, check_channels=False)
        if not (is_image and is_image_space_channels_first(observation_space)):  # type: ignore[arg-type]
            raise ValueError(
                "RandomShiftReplayBuffer needs a channel-first image observation space (uint8 Box [C, H, W] in "
                f"[0, 255], as SB3's VecTransposeImage gives), got {observation_space}"
            )
        pad = check_count("pad", pad)
        assert isinstance(observation_space, spaces.Box)
        height, width = observation_space.shape[1:]
        if 2 * pad >= min(height, width):
            raise ValueError(
                f"pad={pad} is too large for {height}x{width} images (at most {min(height, width) // 2 - 1})"
            )
        super().__init__(
            buffer_size,
            observation_space,
            action_space,
            device=device,
            n_envs=n_envs,
            optimize_memory_usage=optimize_memory_usage,
            handle_timeout_termination=handle_timeout_termination,
            **kwargs,
        )
        self.pad = int(pad)

    def _get_samples(self, batch_inds: np.ndarray, env: VecNormalize | None = None) -> ReplayBufferSamples:
        data = super()._get_samples(batch_inds, env)
        return data._replace(
            observations=random_shift(data.observations, self.pad),
            next_observations=random_shift(data.next_observations, self.pad),
        )


class RandomShiftNStepReplayBuffer(RandomShiftReplayBuffer, NStepReplayBuffer):
    """
    :class:`RandomShiftReplayBuffer` over SB3's ``NStepReplayBuffer``: n-step returns (their
    ``discounts`` read by SB3's ``SAC.train``) and randomly shifted images, as DrQ-v2 trains.

    Same parameters as :class:`RandomShiftReplayBuffer`, and ``n_steps`` and ``gamma`` as SB3's
    ``NStepReplayBuffer`` (give them in ``replay_buffer_kwargs``: SB3 sets up n-step returns by
    itself only without a custom buffer class).
    """

    def __init__(self, *args: Any, n_steps: int = 3, gamma: float = 0.99, **kwargs: Any) -> None:
        n_steps, gamma = check_n_step_returns(n_steps, gamma)
        super().__init__(*args, n_steps=n_steps, gamma=gamma, **kwargs)
