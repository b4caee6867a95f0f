"""Memory tools (issue 4): recall, imagine and associate on AERR models; shapes, seeding, errors."""

import importlib

import numpy as np
import pytest
import torch as th
from stable_baselines3.common.vec_env import DummyVecEnv

from sb3_aerr import SAC, AERRPolicy
from sb3_aerr.bench.tasks import BitMemoryEnv, CountingImageEnv
from sb3_aerr.memory import (
    EpisodeRecord,
    associate,
    hop_parent,
    imagine,
    recall,
    record_episodes,
)

EPISODE = 16  # CountingImageEnv frames are all distinct within 18 steps (the bar moves 2 px of 36)
TINY = dict(
    latent_dim=16,
    lags=(1, 2, 4, 8),
    features_extractor_kwargs=dict(features_dim=32, channels=(4, 8, 8)),
    image_channels=(4, 8, 8),
    encoder_net_arch=[32],
    decoder_net_arch=[32],
    prior_net_arch=[32],
    net_arch=[8],
)


def make_model(env_fn=lambda: CountingImageEnv(EPISODE), n_steps: int = 4 * EPISODE, seed: int = 0, **kwargs) -> SAC:
    """An untrained AERR-SAC model whose buffer holds a few random-action episodes."""
    model = SAC(
        AERRPolicy,
        DummyVecEnv([env_fn]),
        learning_starts=n_steps + 1,
        buffer_size=n_steps + 40,
        policy_kwargs={**TINY, **kwargs},
        seed=seed,
        device="cpu",
    )
    model.learn(n_steps)
    return model


@pytest.fixture(scope="module")
def tiny():
    th.set_num_threads(1)
    return make_model()


@pytest.fixture(scope="module")
def episodes(tiny):
    return record_episodes(tiny, CountingImageEnv(EPISODE), n_episodes=2, seed=3)


# --- recording ------------------------------------------------------------------------
def test_record_episodes_shapes_and_latents(tiny, episodes):
    record = episodes[0]
    assert isinstance(record, EpisodeRecord) and record.length == EPISODE
    assert record.observations.shape == (EPISODE, 1, 36, 36) and record.observations.dtype == np.uint8
    assert record.actions.shape == (EPISODE, 2) and np.all(np.abs(record.actions) <= 1)
    assert record.latents.shape == (EPISODE, 16) and record.latents.dtype == np.float32
    np.testing.assert_array_equal(record.prev_actions[1:], record.actions[:-1])
    # The recorded mu_t are the agent's: predict() along the same episode computes the same latents.
    env, state = CountingImageEnv(EPISODE), None
    obs, _ = env.reset(seed=3)
    for t in range(4):
        _, state = tiny.policy.predict(obs, state, np.array([t == 0]), deterministic=True)
        np.testing.assert_allclose(state.latents[0, 0], record.latents[t], rtol=1e-5, atol=1e-6)
        obs, *_ = env.step(tiny.policy.unscale_action(record.actions[t : t + 1])[0])


def test_record_episodes_is_seeded(tiny):
    a = record_episodes(tiny, CountingImageEnv(EPISODE), 1, deterministic=False, seed=5)[0]
    b = record_episodes(tiny, CountingImageEnv(EPISODE), 1, deterministic=False, seed=5)[0]
    c = record_episodes(tiny, CountingImageEnv(EPISODE), 1, deterministic=False, seed=6)[0]
    np.testing.assert_array_equal(a.actions, b.actions)
    assert not np.allclose(a.actions, c.actions)


def test_record_with_a_controller(tiny):
    record = record_episodes(tiny, CountingImageEnv(EPISODE), 1, controller=lambda obs: np.array([0.5, -0.5]))[0]
    np.testing.assert_allclose(record.actions, np.tile([0.5, -0.5], (EPISODE, 1)))


# --- recall -------------------------------------------------------------------------
def test_recall_shapes_dtypes(tiny, episodes):
    out = recall(tiny, episodes, max_steps=5)
    np.testing.assert_array_equal(out.steps_back, np.arange(6))
    assert out.observations.shape == (2, 6, 1, 36, 36) and out.observations.dtype == np.uint8
    assert out.prev_actions.shape == (2, 6, 2) and out.first_probs.shape == (2, 6)
    assert out.latents.shape == (2, 6, 16) and out.latents.dtype == np.float32
    assert out.valid.dtype == bool and out.decoder_calls == 6
    np.testing.assert_array_equal(out.latents[:, 0], np.stack([e.latents[-1] for e in episodes]))
    single = recall(tiny, episodes[0].latents[-1], max_steps=2)  # a [D] latent is a batch of one
    assert single.observations.shape == (1, 3, 1, 36, 36)
    assert np.abs(single.observations[0].astype(int) - out.observations[0, :3]).max() <= 1


def test_recall_steps_walk_the_lag_1_head(tiny, episodes):
    """Step by step, Z_{T-s-1} is the lag-1 head's prediction from Z_{T-s}, and O_{T-s} its decoding."""
    out = recall(tiny, episodes[0], max_steps=3)
    z = th.as_tensor(episodes[0].latents[-1:])
    with th.no_grad():
        for s in range(4):
            decoded = tiny.policy.aerr.decode(z)
            np.testing.assert_allclose(out.latents[0, s], z[0].numpy(), rtol=1e-5, atol=1e-6)
            frame = decoded.observations["obs"][0].numpy() * 255  # rounding may differ by 1 across batch sizes
            assert np.abs(out.observations[0, s].astype(np.float32) - frame).max() <= 1.0
            z = decoded.lags[:, 0]


def test_recall_jumps_use_few_decoder_calls(tiny, episodes):
    assert hop_parent(37, (1, 2, 4, 8, 16, 32), jump=True) == (36, 1)
    assert hop_parent(36, (1, 2, 4, 8, 16, 32), jump=True) == (32, 4)
    assert hop_parent(32, (1, 2, 4, 8, 16, 32), jump=True) == (0, 32)
    assert hop_parent(5, (1, 2, 4), jump=False) == (4, 1)
    far = recall(tiny, episodes, steps_back=[0, 8, 16, 24], jump=True)
    assert far.decoder_calls == 4  # 0 -> 8 -> 16 -> 24 with the lag-8 head
    walked = recall(tiny, episodes, steps_back=[0, 8, 16, 24], jump=False)
    assert walked.decoder_calls == 25
    # Jump and step agree where the path is the same (s = 1 comes from the lag-1 head either way).
    a, b = recall(tiny, episodes, 1, jump=True), recall(tiny, episodes, 1, jump=False)
    np.testing.assert_array_equal(a.latents, b.latents)


def test_recall_sampling_is_seeded(tiny, episodes):
    a = recall(tiny, episodes, 4, sample=True, seed=1)
    b = recall(tiny, episodes, 4, sample=True, seed=1)
    c = recall(tiny, episodes, 4, sample=True, seed=2)
    mean = recall(tiny, episodes, 4)
    np.testing.assert_array_equal(a.latents, b.latents)
    assert not np.allclose(a.latents[:, 1:], c.latents[:, 1:])
    assert not np.allclose(a.latents[:, 1:], mean.latents[:, 1:])


def test_recall_stops_at_a_decoded_first_step(tiny, episodes, monkeypatch):
    aerr = tiny.policy.aerr
    decode = aerr.decode

    def first_at_two(z):  # the decoded first-step flag fires on the third latent of each walk
        out = decode(z)
        fire = th.full_like(out.first_logits, 10.0 if first_at_two.calls == 2 else -10.0)
        first_at_two.calls += 1
        return out._replace(first_logits=fire)

    first_at_two.calls = 0
    monkeypatch.setattr(aerr, "decode", first_at_two)
    out = recall(tiny, episodes, 4)
    np.testing.assert_array_equal(out.valid, np.tile([True, True, True, False, False], (2, 1)))


# --- imagine ------------------------------------------------------------------------
def test_imagine_shapes_and_seeding(tiny, episodes):
    out = imagine(tiny, episodes, horizon=4, n_samples=3, actions="record", at=2)
    assert out.observations.shape == (2, 3, 5, 1, 36, 36) and out.observations.dtype == np.uint8
    assert out.latents.shape == (2, 3, 5, 16) and out.actions.shape == (2, 3, 4, 2)
    np.testing.assert_array_equal(out.actions[1, 0], episodes[1].actions[2:6])
    np.testing.assert_array_equal(
        out.latents[:, :, 0], np.repeat(np.stack([e.latents[2] for e in episodes])[:, None], 3, 1)
    )
    again = imagine(tiny, episodes, horizon=4, n_samples=3, actions="record", at=2)
    np.testing.assert_array_equal(out.latents, again.latents)
    other = imagine(tiny, episodes, horizon=4, n_samples=3, actions="record", at=2, seed=1)
    assert not np.allclose(out.latents[:, :, 1:], other.latents[:, :, 1:])
    assert not np.allclose(out.latents[:, 0, 1:], out.latents[:, 1, 1:])  # samples differ
    mean = imagine(tiny, episodes, horizon=4, n_samples=2, actions="record", sample=False)
    np.testing.assert_array_equal(mean.latents[:, 0], mean.latents[:, 1])
    free = imagine(tiny, None, horizon=3, n_samples=2, actions="policy", n_starts=2)
    assert free.observations.shape == (2, 2, 4, 1, 36, 36)
    given = imagine(tiny, episodes[0].latents[0], horizon=3, actions=np.zeros((3, 2)))
    assert given.latents.shape == (1, 1, 4, 16)


def test_imagine_follows_the_forward_prior(tiny, episodes):
    out = imagine(tiny, episodes[0], horizon=2, actions="record", sample=False)
    aerr = tiny.policy.aerr
    with th.no_grad():
        z = th.as_tensor(episodes[0].latents[:1])
        for h in range(2):
            z = aerr.forward_prior(z, th.ones(1), th.as_tensor(episodes[0].actions[h : h + 1])).mean
            np.testing.assert_allclose(out.latents[0, 0, h + 1], z[0].numpy(), rtol=1e-5, atol=1e-6)


def test_imagine_without_actions_in_the_papers_form():
    model = make_model(forward_uses_action=False)
    out = imagine(model, None, horizon=3, n_samples=2, actions=None)
    assert out.observations.shape == (1, 2, 4, 1, 36, 36)


# --- associate ----------------------------------------------------------------------
def test_associate_shapes_seeding_and_channel_last(tiny, episodes):
    frames = episodes[0].observations[:3]  # channel-first, as stored
    out = associate(tiny, frames, n_samples=4)
    assert out.latents.shape == (3, 4, 16) and out.mean.shape == (3, 16) and out.std.shape == (3, 16)
    np.testing.assert_array_equal(out.latents, associate(tiny, frames, n_samples=4).latents)
    assert not np.allclose(out.latents, associate(tiny, frames, n_samples=4, seed=9).latents)
    channel_last = associate(tiny, np.moveaxis(frames, 1, -1), n_samples=4)
    np.testing.assert_array_equal(out.latents, channel_last.latents)
    one = associate(tiny, frames[0, :, :, :].transpose(1, 2, 0), n_samples=2, sample=False)
    np.testing.assert_allclose(one.latents[0, 0], out.mean[0], rtol=1e-5, atol=1e-6)
    back = recall(tiny, out.latents.reshape(-1, 16), max_steps=2)  # recall from the associated latents
    assert back.observations.shape == (12, 3, 1, 36, 36)


# --- clear errors --------------------------------------------------------------------
def test_missing_priors_are_named(episodes):
    no_forward = make_model(priors=("unconditional", "associative"))
    with pytest.raises(ValueError, match="forward prior"):
        imagine(no_forward, episodes[0], horizon=2, actions="record")
    no_assoc = make_model(priors=("unconditional", "forward"))
    with pytest.raises(ValueError, match="associative prior"):
        associate(no_assoc, episodes[0].observations[:1])


def test_wrong_shapes_name_both_shapes(tiny, episodes):
    with pytest.raises(ValueError, match=r"\(30, 30, 1\).*\(1, 36, 36\).*\(36, 36, 1\)"):
        associate(tiny, np.zeros((30, 30, 1), dtype=np.uint8))
    with pytest.raises(ValueError, match=r"\(5, 2\).*\(3, 2\)"):
        imagine(tiny, episodes[0].latents[0], horizon=3, actions=np.zeros((5, 2)))
    with pytest.raises(ValueError, match=r"\(1, 7\).*16"):
        recall(tiny, np.zeros((1, 7), dtype=np.float32))
    with pytest.raises(ValueError, match="needs actions"):
        imagine(tiny, episodes[0], horizon=2, actions=None)
    with pytest.raises(TypeError, match="AERR model"):
        recall(SAC("MlpPolicy", BitMemoryEnv(), device="cpu"), np.zeros(16))


def test_bad_inputs_of_the_episode_tools_are_named(tiny, episodes):
    from sb3_aerr.memory import buffer_episodes, encode_episode

    with pytest.raises(ValueError, match="max_steps must be at least 1"):
        record_episodes(tiny, CountingImageEnv(EPISODE), n_episodes=1, max_steps=0)
    with pytest.raises(ValueError, match="not a VecEnv"):
        record_episodes(tiny, DummyVecEnv([lambda: CountingImageEnv(EPISODE)]), n_episodes=1)
    record = episodes[0]
    with pytest.raises(
        ValueError, match=rf"actions have shape \({record.length - 1}, 2\), expected \[{record.length}, 2\]"
    ):
        encode_episode(tiny, record.observations, record.actions[1:])
    with pytest.raises(ValueError, match=r"scaled to \[-1, 1\]"):
        encode_episode(tiny, record.observations, 3 * np.ones_like(record.actions))
    with pytest.raises(ValueError, match="max_episodes must be at least 1"):
        buffer_episodes(tiny, max_episodes=0)  # episodes[-0:] was every episode
    from sb3_aerr.memory import associate_errors, imagine_errors

    with pytest.raises(ValueError, match="stride must be at least 1, got 0"):
        imagine_errors(tiny, episodes, horizon=2, stride=0)
    with pytest.raises(ValueError, match="stride must be at least 1, got 0"):
        associate_errors(tiny, episodes, stride=0)
    with pytest.raises(ValueError, match="pass the model, not its policy"):
        buffer_episodes(tiny.policy)
    with pytest.raises(ValueError, match="holds no steps"):
        buffer_episodes(SAC(AERRPolicy, DummyVecEnv([lambda: CountingImageEnv(EPISODE)]), policy_kwargs=TINY))


def test_imagine_decodes_in_chunks_alike(tiny, episodes, monkeypatch):
    imagine_module = importlib.import_module("sb3_aerr.memory.imagine")  # the package's name is the function

    whole = imagine(tiny, episodes, horizon=4, n_samples=3, actions="record", seed=1)  # 2 x 3 x 5 = 30 frames
    monkeypatch.setattr(imagine_module, "DECODE_CHUNK", 7)
    chunked = imagine(tiny, episodes, horizon=4, n_samples=3, actions="record", seed=1)
    np.testing.assert_array_equal(chunked.latents, whole.latents)
    difference = np.abs(chunked.observations.astype(int) - whole.observations.astype(int))
    assert difference.max() <= 1  # rounding of the same means, decoded in other batches
    np.testing.assert_allclose(chunked.first_probs, whole.first_probs, rtol=1e-5, atol=1e-6)


def test_decoded_float_images_stay_floats():
    from gymnasium import spaces

    from sb3_aerr.memory.episodes import decoded_to_numpy
    from sb3_aerr.memory.metrics import psnr

    space = spaces.Box(0.0, 1.0, (1, 36, 36), np.float32)
    policy = AERRPolicy(space, spaces.Box(-1, 1, (2,), np.float32), lambda _: 1e-3, normalize_images=False, **TINY)
    means = th.rand(2, 1, 36, 36)
    decoded = decoded_to_numpy(policy, {"obs": means})["obs"]
    assert decoded.dtype == np.float32  # was rounded to uint8 0 and 1
    np.testing.assert_array_equal(decoded, means.numpy())
    assert np.isnan(psnr(float("nan")))  # a diverged model's error is not a perfect score


# --- fitting helpers ----------------------------------------------------------------
def test_refresh_all_latents_matches_acting():
    """After a full refresh, each stored mu_t is what the agent's memory computes along the stored episode."""
    from sb3_aerr.memory.fit import refresh_all_latents

    model = make_model(n_steps=2 * EPISODE)
    buffer = model.replay_buffer
    with th.no_grad():
        for p in model.policy.aerr.posterior.parameters():  # a different encoder than the one that acted
            p.add_(0.1)
    refresh_all_latents(model)
    policy, memory = model.policy, model.policy.initial_memory(1)
    for row in range(2 * EPISODE):
        if buffer.episode_steps[row, 0] == 0:
            memory = policy.initial_memory(1)
        obs = th.as_tensor(buffer.observations[""][row])
        mu = policy.encode_step(obs, memory).detach().numpy()
        np.testing.assert_allclose(buffer.latents[row, 0], mu[0], rtol=1e-4, atol=1e-5)
        memory = policy.advance_memory(memory, mu, buffer.actions[row])


def test_encode_episode_reproduces_the_recorded_latents(tiny, episodes):
    from sb3_aerr.memory import encode_episode

    record = episodes[1]
    again = encode_episode(tiny, np.moveaxis(record.observations, 1, -1), record.actions)  # channel-last frames
    np.testing.assert_allclose(again.latents, record.latents, rtol=1e-4, atol=1e-5)
    np.testing.assert_array_equal(again.observations, record.observations)


def test_buffer_episodes_walk_the_rows_in_order():
    from sb3_aerr.memory import buffer_episodes

    model = make_model(n_steps=5 * EPISODE + 3)  # the last episode is incomplete
    buffer = model.replay_buffer
    records = buffer_episodes(model)
    assert [r.length for r in records] == [EPISODE] * 5
    np.testing.assert_array_equal(records[2].observations, buffer.observations[""][2 * EPISODE : 3 * EPISODE, 0])
    np.testing.assert_array_equal(records[2].actions, buffer.actions[2 * EPISODE : 3 * EPISODE, 0])
    stored = buffer_episodes(model, max_episodes=2, stored_latents=True)
    assert len(stored) == 2
    np.testing.assert_array_equal(stored[1].latents, buffer.latents[4 * EPISODE : 5 * EPISODE, 0])
    # Recomputed latents follow the agent's memory along the stored episode (the buffer's came from acting).
    np.testing.assert_allclose(records[4].latents, stored[1].latents, rtol=1e-4, atol=1e-5)
    # With another encoder than the one that acted, they are the new encoder's, not the stored ones.
    from sb3_aerr.memory import encode_episode

    with th.no_grad():
        for p in model.policy.aerr.posterior.parameters():
            p.add_(0.1)
    moved = buffer_episodes(model, max_episodes=2)[1]
    assert not np.allclose(moved.latents, stored[1].latents, atol=1e-3)
    again = encode_episode(model, np.moveaxis(moved.observations, 1, -1), moved.actions)
    np.testing.assert_allclose(moved.latents, again.latents, rtol=1e-4, atol=1e-5)


def test_imagine_with_a_policy_on_the_imagined_frames(tiny, episodes):
    seen = []

    def bright_left(frames):  # a policy on the decoded frames: steer by the bright side
        seen.append(frames.shape)
        left = frames[..., :18].mean(axis=(1, 2, 3)) > frames[..., 18:].mean(axis=(1, 2, 3))
        return np.stack([np.where(left, 1.0, -1.0), np.zeros(len(frames))], axis=1)

    out = imagine(tiny, episodes, horizon=3, n_samples=2, actions=bright_left)
    assert seen == [(4, 1, 36, 36)] * 3
    assert set(np.unique(out.actions[..., 0])) <= {-1.0, 1.0}


def test_fit_cli_stops_at_the_update_count_and_writes_its_cost(tmp_path):
    import json

    from sb3_aerr.memory import fit

    tiny = dict(
        latent_dim=4,
        lags=[1, 2],
        features_extractor_kwargs=dict(features_dim=8, channels=[2, 2, 2]),
        image_channels=[2, 2, 2],
        encoder_net_arch=[8],
        decoder_net_arch=[8],
        prior_net_arch=[8],
        net_arch=[8],
    )
    out = tmp_path / "m.zip"
    fit.main(
        ["--env", "RoombaDock64-v0", "--steps", "60", "--updates", "7", "--minutes", "5", "--batch-size", "4"]
        + ["--policy-kwargs", json.dumps(tiny), "--out", str(out), "--release", str(tmp_path / "r.zip")]
        + ["--save-buffer", "--seed", "3"]
    )
    written = sorted(p.name for p in tmp_path.iterdir() if p.is_file())
    assert written == ["m.zip", "m_buffer.pkl", "m_fit.json", "r.zip"]  # no temporary file left
    release = SAC.load(tmp_path / "r.zip", device="cpu")  # smaller: no Adam moments, same weights
    assert (tmp_path / "r.zip").stat().st_size < out.stat().st_size
    for a, b in zip(release.policy.parameters(), SAC.load(out, device="cpu").policy.parameters(), strict=True):
        assert th.equal(a, b)
    cost = json.loads((tmp_path / "m_fit.json").read_text())
    assert cost["updates"] == 7 and cost["steps_collected"] == 60 and cost["ms_per_update"] > 0
    first, last = cost["env_seeds"]  # the collected episodes' env seeds, for held-out ones to keep away from
    assert first == 3 and last >= first
    # Resumed on its buffer: trains on, and records no collected seeds.
    fit.main(["--resume", str(out), "--buffer", str(tmp_path / "m_buffer.pkl"), "--updates", "2", "--out", str(out)])
    resumed = json.loads((tmp_path / "m_fit.json").read_text())
    assert resumed["updates"] == 2 and resumed["env_seeds"] is None and resumed["resumed_from"] == str(out)
    model = SAC.load(out, device="cpu")
    assert model.policy.latent_dim == 4 and model.observation_space.shape == (1, 64, 64)
    with pytest.raises(SystemExit) as error:
        fit.main(["--updates", "0", "--out", str(tmp_path / "x.zip")])
    assert error.value.code == 2


def test_fit_writes_files_whole_into_new_folders(tmp_path):
    import os
    import stat
    from pathlib import Path

    from sb3_aerr.memory.fit import replace_atomically

    target = tmp_path / "new" / "deeper" / "x.json"
    replace_atomically(lambda path: Path(path).write_text("{}"), str(target))  # SB3's save makes folders too
    assert target.read_text() == "{}" and os.listdir(target.parent) == ["x.json"]
    umask = os.umask(0)
    os.umask(umask)
    assert stat.S_IMODE(target.stat().st_mode) == 0o666 & ~umask  # a plain file's mode, not mkstemp's 0600

    def killed(path):
        Path(path).write_text("half")
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        replace_atomically(killed, str(target))
    assert target.read_text() == "{}" and os.listdir(target.parent) == ["x.json"]  # the old file, no temporary
