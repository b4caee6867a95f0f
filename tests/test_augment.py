"""DrQ's random shift: the function, the replay buffer that applies it to sampled batches, and AERR's own shift."""

import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3 import SAC
from stable_baselines3.common.vec_env import DummyVecEnv, VecFrameStack

from sb3_aerr.common.augment import RandomShiftNStepReplayBuffer, RandomShiftReplayBuffer, random_shift
from sb3_aerr.sac.baseline import SharedCnnSACPolicy
from tests.test_baseline import TINY, TinyImageEnv
from tests.test_recall_targets import image_recall_model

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


def test_n_step_buffer_shifts_samples_and_sums_rewards() -> None:
    buffer = RandomShiftNStepReplayBuffer(32, IMAGE_SPACE, ACTION_SPACE, device="cpu", pad=2, n_steps=3, gamma=0.5)
    rng = np.random.default_rng(2)
    stored = []
    for k in range(10):
        obs = rng.integers(0, 256, (1, *IMAGE_SPACE.shape), dtype=np.uint8)
        next_obs = rng.integers(0, 256, (1, *IMAGE_SPACE.shape), dtype=np.uint8)
        done = np.array([k == 4])  # an episode of 5 steps, then one still running
        buffer.add(obs, next_obs, np.zeros((1, 2), np.float32), np.array([k + 1.0]), done, [{}])
        stored.append(obs[0])
    th.manual_seed(0)
    data = buffer._get_samples(np.array([0, 3, 6]))
    # k = 0: 1 + 0.5 * 2 + 0.25 * 3; k = 3: 4 + 0.5 * 5, ended by the termination at k = 4; k = 6: 7 + 4 + 2.25
    np.testing.assert_allclose(data.rewards[:, 0].numpy(), [2.75, 6.5, 13.25])
    np.testing.assert_allclose(data.discounts[:, 0].numpy(), [0.125, 0.25, 0.125])
    np.testing.assert_array_equal(data.dones[:, 0].numpy(), [0, 1, 0])
    for i, k in enumerate((0, 3, 6)):
        _offset_of(stored[k], data.observations[i].numpy(), 2)  # asserts: a shifted copy of the stored frame


@pytest.mark.parametrize(
    ("kwargs", "match"), [({"n_steps": 0}, "n_steps"), ({"n_steps": 2.5}, "n_steps"), ({"gamma": 1.5}, "gamma")]
)
def test_n_step_buffer_rejects_bad_settings(kwargs, match) -> None:
    with pytest.raises(ValueError, match=match):
        RandomShiftNStepReplayBuffer(8, IMAGE_SPACE, ACTION_SPACE, pad=2, **kwargs)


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


# --- the random shift inside AERR (AERRPolicy(image_shift=...)) ----------------------------------


def test_aerr_trunk_reads_shifted_frames_in_training_and_reconstructs_the_clean_ones() -> None:
    model = image_recall_model(image_shift=3)
    seen: list[th.Tensor] = []
    model.trunk.register_forward_hook(lambda module, inputs, output: seen.append(inputs[0].detach().clone()))
    obs = th.randint(0, 256, (16, 1, 36, 36), dtype=th.uint8)
    args = (th.zeros(16, 1), th.zeros(16, 1), th.zeros(16, 3, 3), th.ones(16, 3))
    clean = obs.float() / 255

    out = model.train()(obs, *args)
    th.testing.assert_close(out.observations["obs"], clean)  # the decoder's target: the frame as stored
    offsets = [_offset_of(o.numpy(), s.numpy(), pad=3) for o, s in zip(clean, seen[-1], strict=True)]
    assert len(set(offsets)) > 4  # each sample shifted by its own offset, within +-3 px

    model.eval()(obs, *args)
    th.testing.assert_close(seen[-1], clean)  # acting and the memory tools: no shift
    model.train()
    assert model.augment({"obs": clean})["obs"].shape == clean.shape


def test_aerr_sac_update_shifts_o_t_and_o_t1_and_saves_the_setting(tmp_path, monkeypatch) -> None:
    import sb3_aerr.common.torch_layers as torch_layers
    from sb3_aerr import SAC as AERRSAC
    from tests.test_settings import tiny_image_model

    model = tiny_image_model(image_shift=2)
    model.learn(40)
    calls: list[tuple[int, int]] = []

    def counting_shift(images: th.Tensor, pad: int, generator: th.Generator | None = None) -> th.Tensor:
        calls.append((len(images), pad))
        return random_shift(images, pad, generator)

    monkeypatch.setattr(torch_layers, "random_shift", counting_shift)
    model.train(gradient_steps=1, batch_size=8)
    assert calls == [(8, 2), (8, 2)]  # O_t for the encoder, O_{t+1} for the TD target; no other pass
    calls.clear()
    model.predict(model.env.reset(), state=None, episode_start=np.ones(1, dtype=bool))
    assert calls == []  # acting reads the frame as it is
    model.save(tmp_path / "m")
    assert AERRSAC.load(tmp_path / "m", device="cpu").policy.aerr.image_shift == 2
    assert tiny_image_model().policy.aerr.image_shift == 0  # off by default


@pytest.mark.parametrize("bad", [-1, 1.5, True, "2"])
def test_aerr_image_shift_rejects_bad_values(bad) -> None:
    from tests.test_settings import tiny_image_model

    with pytest.raises(ValueError, match="image_shift"):
        tiny_image_model(image_shift=bad)


def test_aerr_image_shift_needs_an_image() -> None:
    from sb3_aerr import SAC as AERRSAC

    with pytest.raises(ValueError, match="image_shift=2 shifts images"):
        AERRSAC("AERRPolicy", "Pendulum-P-v0", buffer_size=100, policy_kwargs=dict(image_shift=2), device="cpu")
