"""Latent refresh: after an update the sampled slots hold the current encoder's means."""

import numpy as np
import torch as th

from sb3_aerr import SAC, AERRPolicy
from sb3_aerr.bench.tasks import BitMemoryEnv

TINY = dict(
    latent_dim=6, lags=(1, 2, 4), encoder_net_arch=[16], decoder_net_arch=[16], prior_net_arch=[16], net_arch=[16]
)


def frozen_encoder_model(refresh: bool = True) -> SAC:
    """A filled buffer and an encoder whose learning rate is so small that it does not move."""
    model = SAC(
        AERRPolicy,
        BitMemoryEnv(episode_length=12),
        learning_starts=150,
        buffer_size=1000,
        seed=3,
        replay_buffer_kwargs=dict(refresh_latents=refresh),
        policy_kwargs=dict(TINY, aerr_learning_rate=1e-30),
        device="cpu",
    )
    model.learn(150)
    return model


def test_sampled_slots_hold_current_means():
    model = frozen_encoder_model()
    buffer = model.replay_buffer
    rng = np.random.default_rng(0)
    buffer.latents[: buffer.size()] = rng.normal(size=buffer.latents[: buffer.size()].shape)  # stale on purpose
    before = buffer.latents.copy()
    captured = []
    get_steps = buffer.get_steps
    buffer.get_steps = lambda *a, **k: captured.append(get_steps(*a, **k)) or captured[-1]
    model.train(gradient_steps=1, batch_size=24)
    data = captured[0]
    aerr = model.policy.aerr
    with th.no_grad():
        expected = aerr.encode(data.observations, data.prev_actions, data.firsts, data.context, data.context_mask).mean
        next_context = th.cat([expected[:, None], data.next_context[:, 1:]], dim=1)
        zeros = th.zeros_like(data.firsts)
        expected_next = aerr.encode(
            data.next_observations, data.actions, zeros, next_context, data.next_context_mask
        ).mean
    rows, envs = data.positions, data.env_indices
    has_next = data.next_in_buffer
    # a slot that is both a sampled t and another sample's t+1 gets mu_{t+1} (written last,
    # with the fresher context); check the others
    successors = set(zip(((rows[has_next] + 1) % buffer.buffer_size).tolist(), envs[has_next].tolist(), strict=True))
    only_t = [i for i in range(len(rows)) if (rows[i], envs[i]) not in successors]
    assert only_t
    np.testing.assert_allclose(
        buffer.latents[rows[only_t], envs[only_t]], expected.numpy()[only_t], rtol=1e-5, atol=1e-5
    )
    sampled = set(zip(rows.tolist(), envs.tolist(), strict=True))
    check = [i for i in np.flatnonzero(has_next) if ((rows[i] + 1) % buffer.buffer_size, envs[i]) not in sampled]
    assert check
    next_rows = (rows[check] + 1) % buffer.buffer_size
    np.testing.assert_allclose(
        buffer.latents[next_rows, envs[check]], expected_next.numpy()[check], rtol=1e-5, atol=1e-5
    )
    assert np.any(buffer.latents[rows, envs] != before[rows, envs])
    # slots neither sampled nor successors keep their values
    touched = np.zeros(buffer.latents.shape[:2], dtype=bool)
    touched[rows, envs] = True
    touched[(rows[has_next] + 1) % buffer.buffer_size, envs[has_next]] = True
    np.testing.assert_array_equal(buffer.latents[~touched], before[~touched])
    assert model.logger.name_to_value["aerr/staleness"] > 0.1  # the random latents were far from the means


def make_stale(buffer, seed: int) -> np.ndarray:
    """Overwrite the stored latents with noise (far from any encoder's means) and return a copy of all latents."""
    size = buffer.size()
    buffer.latents[:size] = np.random.default_rng(seed).normal(size=buffer.latents[:size].shape)
    return buffer.latents.copy()


def test_refresh_off_keeps_latents():
    model = frozen_encoder_model(refresh=False)
    before = make_stale(model.replay_buffer, 5)  # a write-back would now change them visibly
    model.train(gradient_steps=2, batch_size=24)
    np.testing.assert_array_equal(model.replay_buffer.latents, before)


def test_warm_up_latents_match_the_encoder():
    """During warm-up the encoder runs: stored mu_t equal the encoder's means on the stored context."""
    model = frozen_encoder_model()
    buffer = model.replay_buffer
    data = buffer.get_steps(np.arange(0, 100), np.zeros(100, dtype=np.int64))
    with th.no_grad():
        mu = model.policy.aerr.encode(
            data.observations, data.prev_actions, data.firsts, data.context, data.context_mask
        )
    np.testing.assert_allclose(data.latents.numpy(), mu.mean.numpy(), rtol=1e-5, atol=1e-5)


def episode_start_rows(buffer, length: int) -> np.ndarray:
    """Rows where a stored episode of env 0 starts and runs ``length`` steps in order."""
    starts = []
    for row in np.flatnonzero(buffer.episode_steps[: buffer.size(), 0] == 0):
        rows = row + np.arange(length)
        if rows[-1] < buffer.size() and np.array_equal(buffer.episode_steps[rows, 0], np.arange(length)):
            starts.append(row)
    return np.array(starts)


def recurrent_means(model: SAC, rows: np.ndarray) -> np.ndarray:
    """mu_t of env 0 along stored steps from an episode start, by the acting memory (a fresh recurrent pass)."""
    buffer, policy = model.replay_buffer, model.policy
    memory, means = policy.initial_memory(1), []
    with th.no_grad():
        for row in rows:
            mu = policy.encode_step(th.as_tensor(buffer.observations[""][row, :1]), memory).numpy()
            memory = policy.advance_memory(memory, mu, buffer.actions[row, :1])
            means.append(mu[0])
    return np.stack(means)


def test_refresh_run_makes_the_context_the_current_encoders():
    """Re-encoding a whole episode prefix in order gives what the acting memory computes from scratch."""
    model = frozen_encoder_model()
    buffer = model.replay_buffer
    rng = np.random.default_rng(1)
    buffer.latents[: buffer.size()] = rng.normal(size=buffer.latents[: buffer.size()].shape)  # stale on purpose
    start = episode_start_rows(buffer, 12)[0]
    t = start + 10  # step 10 of its episode
    before = buffer.latents.copy()
    model._refresh_run(np.array([t]), np.array([0]), length=10)
    expected = recurrent_means(model, start + np.arange(10))
    np.testing.assert_allclose(buffer.latents[start : start + 10, 0], expected, rtol=1e-5, atol=1e-5)
    touched = np.zeros(buffer.latents.shape[:2], dtype=bool)
    touched[start : start + 10, 0] = True
    np.testing.assert_array_equal(buffer.latents[~touched], before[~touched])  # t itself and the rest untouched

    # a shorter run rewrites only the last `length` steps before t, starting from the stored context
    buffer.latents[: buffer.size()] = before[: buffer.size()]
    model._refresh_run(np.array([t]), np.array([0]), length=3)
    changed = np.flatnonzero(np.any(buffer.latents[:, 0] != before[:, 0], axis=1))
    np.testing.assert_array_equal(changed, t - np.arange(3, 0, -1))
    # the run never reaches back past its episode start
    buffer.latents[: buffer.size()] = before[: buffer.size()]
    model._refresh_run(np.array([start + 2]), np.array([0]), length=8)
    changed = np.flatnonzero(np.any(buffer.latents[:, 0] != before[:, 0], axis=1))
    np.testing.assert_array_equal(changed, [start, start + 1])


def test_refresh_run_in_training_and_off_switch():
    model = frozen_encoder_model()
    model.policy.refresh_run = 4
    buffer = model.replay_buffer
    before = make_stale(buffer, 3)
    captured = []
    get_steps = buffer.get_steps
    buffer.get_steps = lambda *a, **k: captured.append(get_steps(*a, **k)) or captured[-1]
    model.train(gradient_steps=1, batch_size=8)
    # each sampled step's 4 predecessors in its episode (fewer near its start) were rewritten
    rows, envs = captured[0].positions, captured[0].env_indices
    run = {(row - back, env) for row, env in zip(rows, envs, strict=True) for back in range(1, 5)
           if back <= buffer.episode_steps[row, env]}  # fmt: skip
    assert run
    assert all(np.all(buffer.latents[row, env] != before[row, env]) for row, env in run)
    # up to 8 sampled steps, 8 successors and 4 x 8 run steps were written
    n_changed = int(np.any(buffer.latents != before, axis=-1).sum())
    assert len(run) < n_changed <= 8 * (2 + 4)

    frozen = frozen_encoder_model(refresh=False)
    frozen.policy.refresh_run = 4
    before = make_stale(frozen.replay_buffer, 4)
    frozen.train(gradient_steps=2, batch_size=8)
    np.testing.assert_array_equal(frozen.replay_buffer.latents, before)


def test_sweep_rewrites_every_stored_step_as_acting_computes_it():
    """After a sweep each stored episode holds the acting memory's means from its start: no stale context."""
    model = frozen_encoder_model()
    buffer = model.replay_buffer
    rng = np.random.default_rng(2)
    buffer.latents[: buffer.size()] = rng.normal(size=buffer.latents[: buffer.size()].shape)  # stale on purpose
    unwritten = buffer.latents[buffer.size() :].copy()
    model._sweep_latents(chunk_size=5)  # small chunks: a group of one episode step spans several passes
    starts = episode_start_rows(buffer, 12)
    assert len(starts) >= 10
    for start in starts:
        expected = recurrent_means(model, start + np.arange(12))
        np.testing.assert_allclose(buffer.latents[start : start + 12, 0], expected, rtol=1e-5, atol=1e-5)
    np.testing.assert_array_equal(buffer.latents[buffer.size() :], unwritten)  # rows not stored yet


def test_sweep_order_covers_every_stored_step_once_by_episode_step():
    """The sweep's groups hold each stored step once, one episode step per group, in increasing order."""
    buffer = frozen_encoder_model().replay_buffer
    rows, envs, groups = buffer.steps_by_episode_step()
    assert len(rows) == buffer.size() * buffer.n_envs
    np.testing.assert_array_equal(np.sort(np.concatenate(groups)), np.arange(len(rows)))
    group_steps = [np.unique(buffer.episode_steps[rows[g], envs[g]]) for g in groups]
    assert all(len(steps) == 1 for steps in group_steps)
    assert np.all(np.diff([steps[0] for steps in group_steps]) > 0)


def test_sweep_runs_every_n_updates_and_respects_the_off_switch(monkeypatch):
    model = frozen_encoder_model()
    model.policy.refresh_sweep_every = 3
    samples, calls = [], []  # the updates sampled so far in this train() call, when each sweep runs
    sample_steps = model.replay_buffer.sample_steps
    monkeypatch.setattr(model.replay_buffer, "sample_steps", lambda *a: samples.append(1) or sample_steps(*a))
    monkeypatch.setattr(model, "_sweep_latents", lambda: calls.append(model._n_updates + len(samples)))
    n_updates = model._n_updates
    model.train(gradient_steps=7, batch_size=8)
    # before the updates numbered 3, 6, ... (counted over the model's life; 0 is never one)
    expected = [u for u in range(n_updates, n_updates + 7) if u > 0 and u % 3 == 0]
    assert calls == expected and len(expected) >= 2

    frozen = frozen_encoder_model(refresh=False)
    frozen.policy.refresh_sweep_every = 1
    before = make_stale(frozen.replay_buffer, 6)
    frozen.train(gradient_steps=2, batch_size=8)
    np.testing.assert_array_equal(frozen.replay_buffer.latents, before)
