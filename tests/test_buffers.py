"""AERRReplayBuffer against hand-computed numbers: lags, masks, wraparound, n_envs=2, episode ends."""

import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3.common.buffers import DictReplayBuffer, ReplayBuffer

from sb3_aerr import AERRReplayBuffer
from sb3_aerr.common.buffers import grow_replay_buffer

OBS_SPACE = spaces.Box(-1000, 1000, (1,), np.float32)
ACT_SPACE = spaces.Box(-10, 10, (1,), np.float32)


def add_steps(buffer, ks) -> None:
    """The adds ``k`` of :func:`filled_buffer` (SB3's buffers too, which take no latents)."""
    for k in ks:
        obs = np.array([[10 * k], [10 * k + 1]], dtype=np.float32)
        done = np.array([k == 2, k == 3])
        next_obs = np.array([[10 * (k + 1)], [10 * (k + 1) + 1]], dtype=np.float32)
        next_obs[done] = np.array([[-1.0], [-2.0]], dtype=np.float32)[done]
        infos = [{}, {"TimeLimit.truncated": k == 3}]
        if isinstance(buffer, AERRReplayBuffer):
            buffer.stage_latents(np.array([[100 + 10 * k], [101 + 10 * k]], dtype=np.float32))
        if isinstance(buffer, DictReplayBuffer):
            obs, next_obs = {"x": obs}, {"x": next_obs}
        buffer.add(obs, next_obs, np.array([[k], [k + 0.1]]), np.array([k, k]), done, infos)


def filled_buffer() -> AERRReplayBuffer:
    """
    5 rows, 2 envs, lags (1, 2), 7 adds (k = 0..6), so rows 0 and 1 were overwritten by k = 5, 6.
    obs = 10k + e, latent = 100 + 10k + e, action = k + 0.1e, reward = k.
    env 0 terminates at k = 2; env 1 is truncated (time limit) at k = 3. Terminal obs = -1 - e.
    Rows now hold k = [5, 6, 2, 3, 4].
    """
    buffer = AERRReplayBuffer(10, OBS_SPACE, ACT_SPACE, latent_dim=1, lags=(1, 2), device="cpu", n_envs=2)
    add_steps(buffer, range(7))
    return buffer


def step(buffer: AERRReplayBuffer, row: int, env: int):
    return buffer.get_steps(np.array([row]), np.array([env]))


def test_layout_after_wraparound():
    buffer = filled_buffer()
    assert buffer.pos == 2 and buffer.full
    np.testing.assert_array_equal(buffer.row_counter, [5, 6, 2, 3, 4])
    np.testing.assert_array_equal(buffer.episode_steps[:, 0], [2, 3, 2, 0, 1])
    np.testing.assert_array_equal(buffer.episode_steps[:, 1], [1, 2, 2, 3, 0])
    # terminal observations of rows 0 and 1 were dropped with their rows; k = 2 and 3 keep theirs
    assert set(buffer.terminal_observations) == {(2, 0), (3, 1)}


def test_mid_episode_lag_before_start():
    s = step(filled_buffer(), row=4, env=0)  # k = 4, second step of env 0's episode
    assert s.observations.item() == 40 and s.next_observations.item() == 50
    np.testing.assert_array_equal(s.context[0, :, 0].numpy(), [130, 0])  # lag 1 -> k = 3; lag 2 before start
    np.testing.assert_array_equal(s.context_mask[0].numpy(), [1, 0])
    np.testing.assert_array_equal(s.context_known[0].numpy(), [1, 1])  # before the start: target z_init
    np.testing.assert_array_equal(s.next_context[0, :, 0].numpy(), [140, 130])
    np.testing.assert_array_equal(s.next_context_mask[0].numpy(), [1, 1])
    assert s.prev_actions.item() == pytest.approx(3.0) and s.actions.item() == pytest.approx(4.0)
    assert s.firsts.item() == 0 and s.dones.item() == 0 and s.next_in_buffer[0]


def test_termination_with_overwritten_lags():
    s = step(filled_buffer(), row=2, env=0)  # k = 2, terminal step; k = 0, 1 were overwritten
    assert s.next_observations.item() == -1  # the terminal observation
    assert s.dones.item() == 1 and not s.next_in_buffer[0]
    np.testing.assert_array_equal(s.context_mask[0].numpy(), [0, 0])
    np.testing.assert_array_equal(s.context_known[0].numpy(), [0, 0])  # lost, not before the start
    np.testing.assert_array_equal(s.context[0, :, 0].numpy(), [0, 0])
    np.testing.assert_array_equal(s.next_context[0, :, 0].numpy(), [120, 0])
    np.testing.assert_array_equal(s.next_context_mask[0].numpy(), [1, 0])


def test_truncation_is_not_termination():
    s = step(filled_buffer(), row=3, env=1)  # k = 3, env 1 truncated by the time limit
    assert s.dones.item() == 0 and not s.next_in_buffer[0]
    assert s.next_observations.item() == -2
    np.testing.assert_array_equal(s.context[0, :, 0].numpy(), [121, 0])
    np.testing.assert_array_equal(s.context_known[0].numpy(), [1, 0])  # lag 2 -> k = 1, overwritten


def test_episode_start_after_done():
    buffer = filled_buffer()
    s = step(buffer, row=4, env=1)  # k = 4, first step after env 1's truncation
    assert s.firsts.item() == 1 and s.prev_actions.item() == 0
    np.testing.assert_array_equal(s.context_mask[0].numpy(), [0, 0])
    np.testing.assert_array_equal(s.context_known[0].numpy(), [1, 1])
    s = step(buffer, row=0, env=1)  # k = 5
    assert s.prev_actions.item() == pytest.approx(4.1) and s.next_observations.item() == 61
    np.testing.assert_array_equal(s.context[0, :, 0].numpy(), [141, 0])


def test_latest_row_is_never_sampled():
    buffer = filled_buffer()
    with pytest.raises(ValueError, match="successor"):
        step(buffer, row=1, env=0)  # k = 6: O_7 is not stored yet
    np.random.seed(0)
    samples = buffer.sample(500)
    assert not np.any(samples.positions == 1)
    # every sampled next observation is the true successor: obs + 10, or a terminal observation
    obs, next_obs = samples.observations[:, 0].numpy(), samples.next_observations[:, 0].numpy()
    assert np.all((next_obs == obs + 10) | (next_obs < 0))
    assert buffer.valid_count() == 8


def test_update_latents_writes_t_and_t_plus_one():
    buffer = filled_buffer()
    s = buffer.get_steps(np.array([4, 2]), np.array([0, 0]))  # k = 4 (mid-episode) and k = 2 (terminal)
    buffer.update_latents(s, np.array([[7.0], [8.0]]), np.array([[9.0], [10.0]]))
    assert buffer.latents[4, 0, 0] == 7 and buffer.latents[2, 0, 0] == 8
    assert buffer.latents[0, 0, 0] == 9  # t + 1 of k = 4 is k = 5 in row 0
    assert buffer.latents[3, 0, 0] == 130  # k = 2 ended its episode: k = 3 is another episode, untouched
    assert buffer.latent_written_at[4, 0] == 6 and buffer.latent_written_at[3, 0] == 3
    with pytest.raises(ValueError, match="non-finite"):
        buffer.update_latents(s, np.array([[np.nan], [1.0]]), np.array([[1.0], [1.0]]))
    assert buffer.latents[4, 0, 0] == 7  # nothing written


def test_ages_and_staleness_inputs():
    buffer = filled_buffer()
    s = step(buffer, row=3, env=0)  # k = 3, written at add 3; the latest add is 6
    assert s.latent_ages.item() == 3
    assert s.latents.item() == 130
    assert buffer.mean_latent_age() == pytest.approx(np.mean(6 - np.array([5, 6, 2, 3, 4])))


def test_refuses_bad_configuration():
    with pytest.raises(ValueError, match="too small for the longest lag 32"):
        AERRReplayBuffer(33, OBS_SPACE, ACT_SPACE, latent_dim=4, lags=(1, 2, 4, 8, 16, 32))
    with pytest.raises(ValueError, match="strictly increasing"):
        AERRReplayBuffer(100, OBS_SPACE, ACT_SPACE, latent_dim=4, lags=(1, 4, 2))
    with pytest.raises(ValueError, match="handle_timeout_termination"):
        AERRReplayBuffer(100, OBS_SPACE, ACT_SPACE, latent_dim=4, lags=(1,), handle_timeout_termination=False)
    buffer = AERRReplayBuffer(100, OBS_SPACE, ACT_SPACE, latent_dim=2, lags=(1,))
    with pytest.raises(RuntimeError, match="stage_latents"):
        buffer.add(np.zeros((1, 1)), np.zeros((1, 1)), np.zeros((1, 1)), np.zeros(1), np.zeros(1), [{}])
    with pytest.raises(ValueError, match="not finite"):
        buffer.stage_latents(np.array([[np.inf, 0.0]]))
    with pytest.raises(ValueError, match="shape"):
        buffer.stage_latents(np.zeros((2, 2)))


def test_images_stored_once_memory_per_step():
    """An 84x84 image and a 512-d latent per step: at most 1.1 times their bytes (issue 3)."""
    image = spaces.Box(0, 255, (1, 84, 84), np.uint8)
    buffer = AERRReplayBuffer(2000, image, spaces.Box(-1, 1, (2,)), latent_dim=512, lags=(1, 2, 4, 8, 16, 32))
    assert buffer.nbytes_per_step() <= 1.1 * (84 * 84 + 512 * 4)
    assert not hasattr(buffer, "next_observations")


def test_dict_observations():
    space = spaces.Dict({"image": spaces.Box(0, 255, (1, 36, 36), np.uint8), "vec": spaces.Box(-1, 1, (3,))})
    buffer = AERRReplayBuffer(20, space, ACT_SPACE, latent_dim=2, lags=(1, 2), n_envs=1)
    for k in range(4):
        obs = {"image": np.full((1, 1, 36, 36), k, np.uint8), "vec": np.full((1, 3), k, np.float32)}
        nxt = {"image": np.full((1, 1, 36, 36), k + 1, np.uint8), "vec": np.full((1, 3), k + 1, np.float32)}
        buffer.stage_latents(np.zeros((1, 2)))
        buffer.add(obs, nxt, np.zeros((1, 1)), np.zeros(1), np.array([k == 3]), [{}])
    s = buffer.get_steps(np.array([1, 3]), np.array([0, 0]))
    assert isinstance(s.observations, dict) and s.observations["image"].dtype == th.uint8
    np.testing.assert_array_equal(s.next_observations["vec"][:, 0].numpy(), [2, 4])
    np.testing.assert_array_equal(s.next_observations["image"][:, 0, 0, 0].numpy(), [2, 4])


def test_preceding_steps_stay_in_the_episode_and_the_buffer():
    buffer = filled_buffer()  # rows hold k = [5, 6, 2, 3, 4]
    # env 0: k = 3 starts an episode (row 3), k = 4..6 follow (rows 4, 0, 1)
    rows, envs = buffer.preceding_steps(np.array([1, 1, 0, 4]), np.zeros(4, dtype=np.int64), back=1)
    np.testing.assert_array_equal(rows, [0, 3, 4])  # distinct steps k = 5, 3, 4, across the wraparound
    np.testing.assert_array_equal(envs, [0, 0, 0])
    rows, _ = buffer.preceding_steps(np.array([1]), np.array([0]), back=3)
    np.testing.assert_array_equal(rows, [3])  # k = 6 - 3 = 3, the episode start
    rows, _ = buffer.preceding_steps(np.array([1, 3]), np.array([0, 0]), back=4)
    assert rows.size == 0  # before the episode start
    rows, _ = buffer.preceding_steps(np.array([2]), np.array([0]), back=1)
    assert rows.size == 0  # k = 1 was overwritten
    with pytest.raises(ValueError, match="back must be >= 1"):
        buffer.preceding_steps(np.array([1]), np.array([0]), back=0)


def test_encoder_inputs_match_the_samples_and_write_latents_checks():
    buffer = filled_buffer()
    rows, envs = np.array([4, 3, 0]), np.array([0, 1, 0])
    inputs = buffer.encoder_inputs(rows, envs)
    data = buffer.get_steps(rows, envs)
    for name in ("observations", "prev_actions", "firsts", "context", "context_mask"):
        th.testing.assert_close(getattr(inputs, name), getattr(data, name))
    buffer.write_latents(rows, envs, np.full((3, 1), 7.0))
    np.testing.assert_array_equal(buffer.latents[rows, envs, 0], [7, 7, 7])
    np.testing.assert_array_equal(buffer.latent_written_at[rows, envs], [6, 6, 6])
    with pytest.raises(ValueError, match="non-finite"):
        buffer.write_latents(rows, envs, np.full((3, 1), np.nan))
    with pytest.raises(ValueError, match="shape"):
        buffer.write_latents(rows, envs, np.zeros((2, 1)))
    np.testing.assert_array_equal(buffer.latents[rows, envs, 0], [7, 7, 7])  # unchanged by the refusals


def _make(kind: str, buffer_size: int):
    if kind == "aerr":
        return AERRReplayBuffer(buffer_size, OBS_SPACE, ACT_SPACE, latent_dim=1, lags=(1, 2), device="cpu", n_envs=2)
    if kind == "dict":
        return DictReplayBuffer(buffer_size, spaces.Dict({"x": OBS_SPACE}), ACT_SPACE, device="cpu", n_envs=2)
    return ReplayBuffer(buffer_size, OBS_SPACE, ACT_SPACE, device="cpu", n_envs=2)


def _assert_same_state(grown, made) -> None:
    state, expected = vars(grown), vars(made)
    assert state.keys() == expected.keys()
    for name, value in expected.items():
        if isinstance(value, dict) and value and all(isinstance(v, np.ndarray) for v in value.values()):
            assert value.keys() == state[name].keys(), name
            for key in value:
                np.testing.assert_array_equal(state[name][key], value[key], err_msg=f"{name}[{key!r}]")
        elif isinstance(value, np.ndarray):
            np.testing.assert_array_equal(state[name], value, err_msg=name)
        elif not isinstance(value, th.device):
            assert state[name] == value, name


@pytest.mark.parametrize("kind", ["aerr", "replay", "dict"])
@pytest.mark.parametrize("stored", [5, 3])  # full, wrapped exactly to row 0; not full
def test_grown_buffer_is_the_one_made_at_the_larger_size(kind, stored):
    grown, made = _make(kind, 10), _make(kind, 16)  # 5 and 8 rows of 2 envs
    add_steps(grown, range(stored))
    add_steps(made, range(stored))
    assert grow_replay_buffer(grown, 16)
    _assert_same_state(grown, made)
    add_steps(grown, range(stored, 11))  # past the new end: wraps as the larger buffer does
    add_steps(made, range(stored, 11))
    _assert_same_state(grown, made)
    if kind == "aerr":
        rows, envs = np.meshgrid(np.arange(8), np.arange(2), indexing="ij")
        rows, envs = rows.ravel(), envs.ravel()
        valid = grown._has_successor(rows, envs)
        a, b = grown.get_steps(rows[valid], envs[valid]), made.get_steps(rows[valid], envs[valid])
        for field, value in b._asdict().items():
            other = a._asdict()[field]
            if isinstance(value, th.Tensor):
                assert th.equal(other, value), field
            else:
                np.testing.assert_array_equal(other, value, err_msg=field)


def test_grow_refuses_a_wrapped_buffer_and_keeps_a_smaller_size():
    buffer = filled_buffer()  # wrapped to row 2
    with pytest.raises(ValueError, match="has wrapped"):
        grow_replay_buffer(buffer, 20)
    assert buffer.buffer_size == 5 and buffer.pos == 2 and buffer.full  # untouched
    fresh = _make("aerr", 10)
    add_steps(fresh, range(3))
    assert not grow_replay_buffer(fresh, 10) and not grow_replay_buffer(fresh, 4)
    assert fresh.buffer_size == 5 and fresh.pos == 3
    memory_optimised = ReplayBuffer(
        10, OBS_SPACE, ACT_SPACE, device="cpu", optimize_memory_usage=True, handle_timeout_termination=False
    )
    with pytest.raises(ValueError, match="optimize_memory_usage"):
        grow_replay_buffer(memory_optimised, 20)
