"""DrQ's random shift and the replay buffer that applies it to sampled batches."""

import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3 import SAC
from stable_baselines3.common.vec_env import DummyVecEnv, VecFrameStack

from sb3_aerr.common.augment import RandomShiftReplayBuffer, random_shift
from sb3_aerr.sac.baseline import SharedCnnSACPolicy
from tests.test_baseline import TINY, TinyImageEnv

IMAGE_SPACE = spaces.Box(0, 255, (2, 12, 10), np.uint8)
ACTION_SPACE = spaces.Box(-1.0, 1.0, (2,), np.float32)


def _shifted(image: np.ndarray, dy: int, dx: int, pad: int) -> np.ndarray:
    """Reference: replicate-pad a [C, H, W] image by pad and crop it back at offset (pad + dy, pad + dx)."""
    padded = np.pad(image, ((0, 0), (pad, pad), (pad, pad)), mode="edge")
    height, width = image.shape[1:]
    return padded[:, pad + dy : pad + dy + height, pad + dx : pad + dx + width]


def _offset_of(original: np.ndarray, shifted: np.ndarray, pad: int) -> tuple[int, int]:
    matches = [
        (dy, dx)
        for dy in range(-pad, pad + 1)
        for dx in range(-pad, pad + 1)
        if np.array_equal(_shifted(original, dy, dx, pad), shifted)
    ]
    assert len(matches) == 1, matches  # distinct random pixels: one offset explains the result
    return matches[0]


def test_random_shift_is_a_replicate_padded_crop() -> None:
    rng = np.random.default_rng(0)
    images = rng.integers(0, 256, (64, 2, 12, 10), dtype=np.uint8)
    generator = th.Generator().manual_seed(0)
    shifted = random_shift(th.as_tensor(images), pad=3, generator=generator)
    assert shifted.dtype == th.uint8 and shifted.shape == images.shape
    offsets = [_offset_of(image, out, pad=3) for image, out in zip(images, shifted.numpy(), strict=True)]
    # Every sample drew its own offset, within [-pad, pad] on each axis, and both axes move.
    assert len(set(offsets)) > 10
    assert {dy for dy, _ in offsets} <= set(range(-3, 4)) and len({dy for dy, _ in offsets}) > 3
    assert len({dx for _, dx in offsets}) > 3


def test_random_shift_seeded_and_pad_zero() -> None:
    images = th.randint(0, 256, (8, 1, 9, 9), dtype=th.uint8)
    first = random_shift(images, 2, th.Generator().manual_seed(5))
    again = random_shift(images, 2, th.Generator().manual_seed(5))
    assert th.equal(first, again)
    assert th.equal(random_shift(images, 0), images)
    floats = images.float() / 255
    assert random_shift(floats, 2).dtype == th.float32


@pytest.mark.parametrize("pad", [-1, 1.5, True, "4"])
def test_random_shift_rejects_bad_pad(pad) -> None:
    with pytest.raises(ValueError, match="pad must be an integer >= 0"):
        random_shift(th.zeros(2, 1, 8, 8), pad)


def test_random_shift_rejects_wrong_shape() -> None:
    with pytest.raises(ValueError, match=r"\[B, C, H, W\]"):
        random_shift(th.zeros(1, 8, 8), 2)


def test_buffer_shifts_samples_and_keeps_stored_data() -> None:
    buffer = RandomShiftReplayBuffer(32, IMAGE_SPACE, ACTION_SPACE, device="cpu", pad=2)
    rng = np.random.default_rng(1)
    stored = []
    for _ in range(32):
        obs = rng.integers(0, 256, (1, *IMAGE_SPACE.shape), dtype=np.uint8)
        next_obs = rng.integers(0, 256, (1, *IMAGE_SPACE.shape), dtype=np.uint8)
        buffer.add(obs, next_obs, np.zeros((1, 2), np.float32), np.zeros(1), np.zeros(1), [{}])
        stored.append((obs[0], next_obs[0]))
    before = buffer.observations.copy()
    th.manual_seed(0)
    batch_inds = np.arange(32)
    data = buffer._get_samples(batch_inds)
    assert np.array_equal(buffer.observations, before)
    obs_offsets = [_offset_of(stored[i][0], data.observations[i].numpy(), 2) for i in batch_inds]
    next_offsets = [_offset_of(stored[i][1], data.next_observations[i].numpy(), 2) for i in batch_inds]
    assert obs_offsets != next_offsets  # drawn independently
    assert any(offset != (0, 0) for offset in obs_offsets)


def test_buffer_rejects_bad_input() -> None:
    with pytest.raises(ValueError, match="channel-first image observation space"):
        RandomShiftReplayBuffer(8, spaces.Box(-1, 1, (4,), np.float32), ACTION_SPACE)
    with pytest.raises(ValueError, match="channel-first image observation space"):
        RandomShiftReplayBuffer(8, spaces.Box(0, 255, (12, 10, 2), np.uint8), ACTION_SPACE)
    with pytest.raises(ValueError, match="pad must be an integer"):
        RandomShiftReplayBuffer(8, IMAGE_SPACE, ACTION_SPACE, pad=-2)
    with pytest.raises(ValueError, match="too large"):
        RandomShiftReplayBuffer(8, IMAGE_SPACE, ACTION_SPACE, pad=5)


def test_stock_sac_trains_on_shifted_stacked_frames() -> None:
    env = VecFrameStack(DummyVecEnv([TinyImageEnv]), n_stack=3)
    model = SAC(
        SharedCnnSACPolicy,
        env,
        buffer_size=200,
        learning_starts=0,
        batch_size=8,
        policy_kwargs=TINY,
        replay_buffer_class=RandomShiftReplayBuffer,
        replay_buffer_kwargs={"pad": 2},
        seed=0,
    )
    assert isinstance(model.replay_buffer, RandomShiftReplayBuffer)
    assert model.replay_buffer.observations.shape[2:] == (3, 36, 36)  # transposed, 3 frames
    before = [p.detach().clone() for p in model.policy.critic.features_extractor.parameters()]
    model.learn(30)
    after = model.policy.critic.features_extractor.parameters()
    assert any(not th.equal(a, b) for a, b in zip(before, after, strict=True))
