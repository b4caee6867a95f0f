"""
Memory metrics (issue 4) on a small AERR model trained inside the test on a tiny deterministic
image env: recall beats both trivial references, imagination with the true actions beats "the
last frame stays", associated latents are closer than random ones; and the CLI and callback.
"""

import json
import os

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from stable_baselines3.common.logger import configure
from stable_baselines3.common.vec_env import DummyVecEnv

from sb3_aerr import SAC, AERRPolicy
from sb3_aerr.bench.tasks import CountingImageEnv
from sb3_aerr.memory import MemoryLogCallback, associate_errors, imagine_errors, recall_errors, record_episodes
from sb3_aerr.memory.__main__ import main as memory_main
from sb3_aerr.memory.figures import imagine_strip, recall_strip
from sb3_aerr.memory.imagine import imagine
from sb3_aerr.memory.recall import recall

EPISODE = 10
GRADIENT_STEPS = 1500


class WideBarEnv(CountingImageEnv):
    """CountingImageEnv with a 6 px bar: a small conv decoder leaves the mean-frame plateau sooner."""

    def _obs(self) -> np.ndarray:
        image = np.full((36, 36, 1), 30, dtype=np.uint8)
        column = (self.offset + 2 * self.t) % 36
        image[:, column : column + 6] = 220
        return image


def train_model() -> SAC:
    """AERR on 40 random-action episodes, trained by the AERR loss alone (about 1 minute on one core)."""
    n_steps = 40 * EPISODE
    model = SAC(
        AERRPolicy,
        DummyVecEnv([lambda: WideBarEnv(EPISODE)]),
        learning_starts=n_steps + 1,  # warm-up only: random actions fill the buffer
        buffer_size=n_steps + 40,
        learning_rate=3e-3,
        policy_kwargs=dict(
            latent_dim=32,
            lags=(1, 2, 4, 8),
            features_extractor_kwargs=dict(features_dim=64, channels=(8, 16, 16, 16)),
            image_channels=(8, 16, 16, 16),
            encoder_net_arch=[64],
            decoder_net_arch=[64],
            prior_net_arch=[64],
            net_arch=[8],
            lag_loss_weight=0.1,
            # the objective and trunk this tiny task was tuned on (the image defaults before 2026-12-15):
            # with the new ones the decoded first-step flag stays under 0.5 at the episode start here
            likelihood="unit",
            obs_lags=(),
            latent_bound=None,
            conv_layers=[[8, 4], [4, 2], [3, 1], [3, 1]],
        ),
        seed=1,
        device="cpu",
    )
    model.learn(n_steps)
    for _ in range(GRADIENT_STEPS // 250):
        model.train(gradient_steps=250, batch_size=64)
    return model


@pytest.fixture(scope="module")
def trained():
    th.set_num_threads(1)
    return train_model()


@pytest.fixture(scope="module")
def held_out(trained):
    return record_episodes(trained, WideBarEnv(EPISODE), n_episodes=8, seed=100)


def test_recall_beats_both_references(trained, held_out):
    for jump in (False, True):
        table = recall_errors(trained, held_out, max_steps_back=EPISODE - 1, jump=jump)
        assert table["steps_back"] == list(range(EPISODE))
        mse, mean_frame, current = (np.array(table[k]) for k in ("mse", "mse_mean_frame", "mse_current_frame"))
        assert np.all(mse < mean_frame), (jump, mse, mean_frame)
        assert np.all(mse[1:] < current[1:]), (jump, mse, current)  # s = 0: the current frame is the truth
        assert np.all(np.array(table["psnr"]) > np.array(table["psnr_mean_frame"]))
    assert table["first_prob"][-1] > 0.5 > max(table["first_prob"][:-1])  # the episode start is recalled


def test_imagine_with_true_actions_beats_the_last_frame(trained, held_out):
    table = imagine_errors(trained, held_out, horizon=4, stride=2)
    assert table["k"] == [0, 1, 2, 3, 4]
    for k in (1, 2, 3):
        assert table["mse"][k] < table["mse_last_frame"][k], table
        assert table["mse_sampled"][k] < table["mse_last_frame"][k], table


def test_associated_latents_are_closer_than_random_ones(trained, held_out):
    out = associate_errors(trained, held_out, n_samples=4, stride=2, max_steps_back=4)
    assert out["distance_mean"] < out["distance_sampled"] < out["distance_random"], out
    recall_table = out["recall"]
    assert np.all(np.array(recall_table["mse_associated"][:2]) < np.array(recall_table["mse_mean_frame"][:2]))


def test_strips(trained, held_out):
    recollection = recall(trained, held_out[:2], EPISODE - 1)
    strip = recall_strip(held_out[0], recollection, scale=2)
    assert strip.dtype == np.uint8 and strip.shape == (2 * (72 + 2) + 2, EPISODE * (72 + 2) + 2, 3)
    imagined = imagine(trained, held_out[0], 4, n_samples=2, actions="record")
    strip = imagine_strip(imagined, true_frames=held_out[0].observations[:5], scale=1)
    assert strip.shape == (3 * 38 + 2, 5 * 38 + 2, 3)


def test_callback_logs_strips_and_scalars(trained, tmp_path):
    trained.set_logger(configure(str(tmp_path), ["tensorboard"]))
    callback = MemoryLogCallback(WideBarEnv(EPISODE), every_n_steps=1, n_episodes=1, max_steps_back=4, horizon=3)
    callback.init_callback(trained)
    tables = callback.log_memory()
    values = trained.logger.name_to_value
    assert values["memory/recall_mse_4"] == pytest.approx(tables["recall"]["mse"][4])
    assert "memory/imagine_mse_3" in values and "memory/last_frame_mse_1" in values
    trained.logger.dump(0)
    assert any(name.startswith("events.out.tfevents") for name in os.listdir(tmp_path))
    env = callback.eval_env
    callback.on_training_end()
    assert callback.eval_env is env  # an env passed in is its owner's to close
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(str(tmp_path))
    events.Reload()
    assert {"memory/recall_strip", "memory/imagine_strip", "memory/recall_errors"} <= set(events.Tags()["images"])


def test_cli_writes_figures_and_metrics(trained, tmp_path):
    if "WideBar-v0" not in gym.registry:
        gym.register("WideBar-v0", entry_point=lambda **kw: WideBarEnv(EPISODE))
    path = str(tmp_path / "model.zip")
    trained.save(path)
    out = tmp_path / "out"
    memory_main(
        ["--model", path, "--env", "WideBar-v0", "--episodes", "3", "--out", str(out), "--max-steps-back", "12"]
        + ["--horizon", "4", "--strip-steps", "9"]
    )
    for name in ("recall_0.png", "recall_jump_1.png", "imagine_0.png", "imagine_free.png", "associate.png"):
        assert (out / name).stat().st_size > 0, name
    for name in ("recall_errors.png", "imagine_errors.png", "recall_errors.csv", "imagine_errors.csv"):
        assert (out / name).stat().st_size > 0, name

    def strict(constant: str) -> None:
        raise AssertionError(f"metrics.json holds {constant}")

    metrics = json.loads((out / "metrics.json").read_text(), parse_constant=strict)  # strict JSON: no Infinity, NaN
    assert metrics["recall"]["psnr_current_frame"][0] is None  # the current frame against itself: infinite
    assert metrics["recall"]["steps_back"] == list(range(EPISODE))
    assert metrics["recall_summary"]["beats_mean_frame"]
    assert {"distance_mean", "distance_random"} <= set(metrics["associate"])
    header = (out / "recall_errors.csv").read_text().splitlines()[0]
    assert header.startswith("steps_back,n,mse,psnr,mse_mean_frame")
    # Run again with fewer strips: the earlier run's outputs are replaced whole, a file of the user's stays.
    (out / "notes.txt").write_text("mine")
    memory_main(
        ["--model", path, "--env", "WideBar-v0", "--episodes", "2", "--out", str(out), "--max-steps-back", "4"]
        + ["--horizon", "2", "--strip-steps", "3", "--strips", "1"]
    )
    assert (out / "recall_0.png").is_file() and not (out / "recall_1.png").exists()
    assert not (out / "recall_jump_1.png").exists() and not (out / "imagine_1.png").exists()
    assert (out / "notes.txt").read_text() == "mine"
    assert json.loads((out / "metrics.json").read_text())["episodes"] == 2


class DictCountingEnv(gym.ObservationWrapper):
    """CountingImageEnv observed as a Dict: the frame beside the step count."""

    def __init__(self) -> None:
        super().__init__(CountingImageEnv(EPISODE))
        self.observation_space = gym.spaces.Dict(
            {"image": self.env.observation_space, "tick": gym.spaces.Box(0.0, 1.0, (1,), np.float32)}
        )

    def observation(self, observation: np.ndarray) -> dict[str, np.ndarray]:
        return {"image": observation, "tick": np.array([self.env.unwrapped.t / EPISODE], dtype=np.float32)}


def test_cli_on_dict_observations_with_every_prior(tmp_path):
    # The associative figure was given the bare frame of a Dict observation, and failed after the recall.
    from tests.test_memory_tools import TINY

    if "DictCounting-v0" not in gym.registry:
        gym.register("DictCounting-v0", entry_point=DictCountingEnv)
    kwargs = {**TINY, "features_extractor_kwargs": dict(cnn_output_dim=32)}  # SB3's CombinedExtractor for a Dict
    model = SAC(AERRPolicy, DummyVecEnv([DictCountingEnv]), learning_starts=100, policy_kwargs=kwargs, device="cpu")
    model.learn(40)
    model.save(tmp_path / "dict_model.zip")
    out = tmp_path / "out"
    memory_main(
        ["--model", str(tmp_path / "dict_model.zip"), "--env", "DictCounting-v0", "--episodes", "1"]
        + ["--out", str(out), "--max-steps-back", "3", "--horizon", "2", "--strip-steps", "2", "--strips", "1"]
    )
    assert (out / "associate.png").stat().st_size > 0 and (out / "imagine_0.png").is_file()


def test_callback_copies_the_training_env_and_logs_at_the_end(tmp_path, monkeypatch):
    from sb3_aerr.memory import callbacks as memory_callbacks
    from tests.test_settings import TINY_IMAGE

    model = SAC(
        AERRPolicy,
        gym.make("RoombaDock-v0", image_size=36),
        learning_starts=20,
        batch_size=8,
        buffer_size=500,
        policy_kwargs=TINY_IMAGE,
        seed=0,
        device="cpu",
    )
    model.set_logger(configure(str(tmp_path), ["tensorboard"]))
    callback = MemoryLogCallback(
        every_n_steps=1000, n_episodes=1, max_steps_back=4, horizon=2, controller="scripted", max_episode_steps=12
    )
    made: list[gym.Env] = []
    original_make = gym.make

    def make(*args, **kwargs):
        made.append(original_make(*args, **kwargs))
        return made[-1]

    monkeypatch.setattr(memory_callbacks.gym, "make", make)
    model.learn(30, callback=callback)
    assert len(made) == 1 and made[0].observation_space.shape == (36, 36, 1)  # the kwargs
    assert callback.eval_env is None  # the env it made is closed at the end of training
    with pytest.raises(RuntimeError, match="closed"):
        made[0].reset()
    model.learn(10, callback=callback, reset_num_timesteps=False)  # made again
    assert len(made) == 2 and callback.eval_env is None

    def closed(*args, **kwargs):  # as a closed SubprocVecEnv answers (rl-zoo closes the env after training)
        raise EOFError

    monkeypatch.setattr(model.env, "get_attr", closed)
    assert "recall" in callback.log_memory()  # after training: the spec read at the first learn()
    assert len(made) == 3 and made[2].observation_space.shape == (36, 36, 1)
    monkeypatch.undo()  # the next training reads its env's spec again, and makes the env anew from it
    model.set_env(gym.make("RoombaDock-v0", image_size=36, max_episode_steps=40))
    monkeypatch.setattr(memory_callbacks.gym, "make", make)
    model.learn(10, callback=callback, reset_num_timesteps=False)
    with pytest.raises(RuntimeError, match="closed"):
        made[2].reset()
    assert len(made) == 4 and made[3].spec is not None and made[3].spec.max_episode_steps == 40
    callback.log_memory()  # after training again (made anew from the spec), then closed by hand
    assert len(made) == 5
    callback.close()
    assert callback.eval_env is None
    with pytest.raises(RuntimeError, match="closed"):
        made[4].reset()
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(str(tmp_path))
    events.Reload()
    assert {"memory/recall_strip", "memory/imagine_strip"} <= set(
        events.Tags()["images"]
    )  # from the end-of-training log


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        (dict(controller="expert"), "controller must be one of"),
        (dict(every_n_steps=0), "every_n_steps"),
        (dict(n_episodes=0), "n_episodes"),
        (dict(env_kwargs={"image_size": 36}), "env id only"),
    ],
)
def test_callback_refuses_bad_settings(kwargs, match):
    with pytest.raises(ValueError, match=match):
        MemoryLogCallback(**kwargs)


def test_a_failed_cli_run_leaves_the_folder_as_it_was(trained, tmp_path, monkeypatch):
    from sb3_aerr.memory import __main__ as memory_cli

    if "WideBar-v0" not in gym.registry:
        gym.register("WideBar-v0", entry_point=lambda **kw: WideBarEnv(EPISODE))
    path = str(tmp_path / "model.zip")
    trained.save(path)
    out = tmp_path / "out"
    out.mkdir()
    (out / "metrics.json").write_text("{}")  # an earlier run's

    def fail(*args, **kwargs):
        raise RuntimeError("failed half-way")

    monkeypatch.setattr(memory_cli, "imagine_errors", fail)  # after the recall figures are written
    with pytest.raises(RuntimeError, match="half-way"):
        memory_main(["--model", path, "--env", "WideBar-v0", "--episodes", "2", "--out", str(out), "--horizon", "2"])
    assert sorted(p.name for p in out.iterdir()) == ["metrics.json"] and (out / "metrics.json").read_text() == "{}"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["model.zip", "out"]  # no staging folder left
