"""n-step TD targets of AERR-SAC: the buffer's windows and returns by hand, and the update that uses them."""

import numpy as np
import pytest
import torch as th
from gymnasium import spaces

import sb3_aerr.sac.sac as sac_module
from sb3_aerr import SAC, AERRPolicy, AERRReplayBuffer
from sb3_aerr.bench.tasks import BitMemoryEnv
from tests.test_refresh import TINY

OBS_SPACE = spaces.Box(-1000, 1000, (1,), np.float32)
ACT_SPACE = spaces.Box(-10, 10, (1,), np.float32)
GAMMA = 0.5


def episodes_buffer(n_steps: int = 3, size: int = 20) -> AERRReplayBuffer:
    """
    One env, lags (1, 2, 4), adds k = 0..13: episode A is k = 0..5 and terminates at k = 5;
    episode B is k = 6..9 and is truncated at k = 9; episode C is k = 10..13, still running.
    obs = 10k, latent = 100 + k, action = k, reward = k + 1; terminal obs -1 (A) and -2 (B).
    """
    buffer = AERRReplayBuffer(
        size, OBS_SPACE, ACT_SPACE, latent_dim=1, lags=(1, 2, 4), device="cpu", n_steps=n_steps, gamma=GAMMA
    )
    for k in range(14):
        done, truncated = k in (5, 9), k == 9
        next_obs = np.array([[{5: -1.0, 9: -2.0}.get(k, 10.0 * (k + 1))]], dtype=np.float32)
        buffer.stage_latents(np.array([[100.0 + k]], dtype=np.float32))
        buffer.add(
            np.array([[10.0 * k]], dtype=np.float32),
            next_obs,
            np.array([[float(k)]]),
            np.array([k + 1.0]),
            np.array([done]),
            [{"TimeLimit.truncated": truncated}],
        )
    return buffer


def at(buffer: AERRReplayBuffer, *rows: int):
    return buffer.get_steps(np.array(rows), np.zeros(len(rows), dtype=np.int64))


def test_full_window_mid_episode():
    s = at(episodes_buffer(), 0)  # k = 0: the window is k = 0, 1, 2; the bootstrap step s = 3
    assert s.returns.item() == pytest.approx(1 + GAMMA * 2 + GAMMA**2 * 3)
    assert s.discounts.item() == pytest.approx(GAMMA**3)
    assert s.bootstrap_dones.item() == 0 and s.bootstrap_in_buffer[0] and s.bootstrap_positions[0] == 3
    assert s.bootstrap_observations.item() == 30 and s.bootstrap_prev_actions.item() == 2
    np.testing.assert_array_equal(s.bootstrap_context[0, :, 0].numpy(), [102, 101, 0])  # Z_2, Z_1, before start
    np.testing.assert_array_equal(s.bootstrap_context_mask[0].numpy(), [1, 1, 0])
    np.testing.assert_array_equal(s.bootstrap_fresh[0].numpy(), [0, 0, 0])  # m = 3 is no lag
    # the one-step fields keep their meaning: R_t, O_{t+1}, C_{t+1}
    assert s.rewards.item() == 1 and s.next_observations.item() == 10 and s.dones.item() == 0


def test_window_stops_at_a_termination():
    s = at(episodes_buffer(), 4)  # k = 4, 5 and k = 5 terminates: m = 2, no bootstrap
    assert s.returns.item() == pytest.approx(5 + GAMMA * 6)
    assert s.discounts.item() == pytest.approx(GAMMA**2)
    assert s.bootstrap_dones.item() == 1 and not s.bootstrap_in_buffer[0]
    assert s.bootstrap_observations.item() == -1  # A's terminal observation
    np.testing.assert_array_equal(s.bootstrap_fresh[0].numpy(), [0, 1, 0])  # lag 2 of s = 6 is Z_4 = Z_t
    np.testing.assert_array_equal(s.bootstrap_context[0, :, 0].numpy(), [105, 104, 102])


def test_window_stops_at_a_truncation_and_bootstraps():
    s = at(episodes_buffer(), 8)  # k = 8, 9 and k = 9 is truncated: bootstrap from B's terminal obs
    assert s.returns.item() == pytest.approx(9 + GAMMA * 10)
    assert s.bootstrap_dones.item() == 0 and not s.bootstrap_in_buffer[0]
    assert s.bootstrap_observations.item() == -2 and s.bootstrap_prev_actions.item() == 9


def test_window_stops_before_an_unstored_successor():
    buffer = episodes_buffer()
    s = at(buffer, 11)  # k = 11, 12; k = 13 is the newest add, O_14 not stored yet: m = 2
    assert s.returns.item() == pytest.approx(12 + GAMMA * 13) and s.discounts.item() == pytest.approx(GAMMA**2)
    assert s.bootstrap_observations.item() == 130 and s.bootstrap_in_buffer[0]
    np.testing.assert_array_equal(buffer.n_step_lengths(np.array([10, 11, 12]), np.zeros(3, dtype=np.int64)), [3, 2, 1])


def test_window_across_the_wraparound_and_overwritten_rows():
    buffer = episodes_buffer(size=12)  # rows 0, 1 now hold k = 12, 13
    np.testing.assert_array_equal(buffer.row_counter[:3], [12, 13, 2])
    s = at(buffer, 11)  # k = 11 at row 11: the window runs on into row 0 (k = 12)
    assert s.returns.item() == pytest.approx(12 + GAMMA * 13) and s.bootstrap_positions[0] == 1
    assert s.bootstrap_observations.item() == 130


def test_one_step_fields_when_n_is_one():
    buffer = episodes_buffer(n_steps=1)
    s = at(buffer, 0, 4, 5, 8)
    np.testing.assert_array_equal(s.returns.numpy(), s.rewards.numpy())
    np.testing.assert_array_equal(s.bootstrap_dones.numpy(), s.dones.numpy())
    np.testing.assert_allclose(s.discounts.numpy(), GAMMA)
    np.testing.assert_array_equal(s.bootstrap_context.numpy(), s.next_context.numpy())
    np.testing.assert_array_equal(s.bootstrap_fresh.numpy()[:, 0], 1)  # lag 1 of t + 1 is Z_t
    np.testing.assert_array_equal(s.bootstrap_positions, (s.positions + 1) % buffer.buffer_size)


def test_update_latents_writes_the_bootstrap_step():
    buffer = episodes_buffer()
    s = at(buffer, 0, 4)
    buffer.update_latents(s, np.array([[7.0], [8.0]]), np.array([[9.0], [10.0]]))
    assert buffer.latents[0, 0, 0] == 7 and buffer.latents[4, 0, 0] == 8
    assert buffer.latents[3, 0, 0] == 9  # s = t + 3 of k = 0
    assert buffer.latents[6, 0, 0] == 106  # k = 4's window ended A: k = 6 is another episode, untouched


def test_bad_settings():
    with pytest.raises(ValueError, match="n_steps"):
        AERRReplayBuffer(20, OBS_SPACE, ACT_SPACE, latent_dim=1, lags=(1,), n_steps=0)
    with pytest.raises(ValueError, match="gamma"):
        AERRReplayBuffer(20, OBS_SPACE, ACT_SPACE, latent_dim=1, lags=(1,), gamma=1.5)
    env = BitMemoryEnv(episode_length=12)
    with pytest.raises(ValueError, match="n_steps"):
        SAC(AERRPolicy, env, n_steps=0, buffer_size=500, device="cpu")
    with pytest.raises(ValueError, match="n_steps"):
        SAC(AERRPolicy, env, n_steps=3, replay_buffer_kwargs=dict(n_steps=2), buffer_size=500, device="cpu")


def test_update_uses_the_n_step_target(monkeypatch, recwarn):
    """A target critic that outputs the constant c and no entropy term: the target is G + (1 - d) gamma^m c."""
    model = SAC(
        AERRPolicy,
        BitMemoryEnv(episode_length=12),
        n_steps=3,
        gamma=0.9,
        ent_coef=0.0,
        learning_starts=100,
        buffer_size=1000,
        seed=1,
        policy_kwargs=dict(TINY, aerr_learning_rate=1e-30),
        device="cpu",
    )
    assert not [w for w in recwarn if "n_steps" in str(w.message)]  # SB3's custom-buffer warning is silenced
    assert model.replay_buffer.n_steps == 3 and model.replay_buffer.gamma == 0.9
    model.learn(100)
    c = 2.5
    for q_net in model.critic_target.q_networks:
        last = q_net[-1]
        th.nn.init.zeros_(last.weight)
        th.nn.init.constant_(last.bias, c)
    captured: dict[str, th.Tensor] = {}
    critic_loss = sac_module.sac_critic_loss

    def capturing_loss(q_values: tuple[th.Tensor, ...], target: th.Tensor) -> th.Tensor:
        captured["target"] = target
        return critic_loss(q_values, target)

    monkeypatch.setattr(sac_module, "sac_critic_loss", capturing_loss)
    samples = []
    get_steps = model.replay_buffer.get_steps
    model.replay_buffer.get_steps = lambda *a, **k: samples.append(get_steps(*a, **k)) or samples[-1]
    model.train(gradient_steps=1, batch_size=64)
    data = samples[0]
    expected = data.returns + (1 - data.bootstrap_dones) * data.discounts * c
    th.testing.assert_close(captured["target"], expected)
    assert (data.discounts < 0.9 - 1e-6).any()  # windows of more than one step were drawn
    # the bootstrap latents written back are the posterior of s with the fresh mu_t at lag m
    aerr = model.policy.aerr
    with th.no_grad():
        mu_t = aerr.encode(data.observations, data.prev_actions, data.firsts, data.context, data.context_mask).mean
        fresh = data.bootstrap_fresh.unsqueeze(-1)
        context = fresh * mu_t.unsqueeze(1) + (1 - fresh) * data.bootstrap_context
        zeros = th.zeros_like(data.firsts)
        mu_s = aerr.encode(
            data.bootstrap_observations, data.bootstrap_prev_actions, zeros, context, data.bootstrap_context_mask
        ).mean
    rows, envs, keep = data.bootstrap_positions, data.env_indices, data.bootstrap_in_buffer
    sampled = set(zip(data.positions.tolist(), envs.tolist(), strict=True))
    targets = list(zip(rows[keep].tolist(), envs[keep].tolist(), strict=True))
    once = {slot for slot in targets if targets.count(slot) == 1}  # written by one sample only
    check = [i for i in np.flatnonzero(keep) if (rows[i], envs[i]) in once - sampled]
    assert check
    written = model.replay_buffer.latents[rows[check], envs[check]]
    np.testing.assert_allclose(written, mu_s.numpy()[check], rtol=1e-5, atol=1e-5)
