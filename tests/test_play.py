"""``python -m sb3_aerr.play``: a RoombaDock agent played in held-out rooms, its video, and its one-line errors."""

import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import VecFrameStack

from sb3_aerr import SAC, AERRPolicy
from sb3_aerr.play import RenderRecorder, UsageError, camera_of, load_agent, main, play
from sb3_aerr.sac.baseline import SharedCnnSACPolicy
from tests.test_baseline import TINY as TINY_CNN
from tests.test_cli_errors import TINY, cli_error

ROOT = Path(__file__).resolve().parents[1]


class CountdownEnv(gym.Env):
    """Episodes of 3 steps; ``render`` draws the step count, so that the recorded frames can be read back."""

    observation_space = gym.spaces.Box(0, 1, (1,), np.float32)
    action_space = gym.spaces.Box(-1, 1, (1,), np.float32)
    render_mode = "rgb_array"

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return np.zeros(1, np.float32), {}

    def step(self, action):
        self.t += 1
        return np.zeros(1, np.float32), 0.0, self.t == 3, False, {}

    def render(self):
        return np.full((2, 4, 3), self.t, np.uint8)


def test_render_recorder_keeps_every_frame_of_the_first_episodes_only():
    env = RenderRecorder(CountdownEnv(), max_episodes=2)
    for _ in range(3):
        env.reset()
        done = False
        while not done:
            _, _, done, _, _ = env.step(env.action_space.sample())
    assert len(env.episodes) == 2  # the third episode is played without rendering
    for frames in env.episodes:
        assert [int(f[0, 0, 0]) for f in frames] == [0, 1, 2, 3]  # the reset's frame, then each step's, the end kept


@pytest.fixture(scope="module")
def aerr_agent(tmp_path_factory) -> str:
    env = make_vec_env("RoombaDock-v0", n_envs=1, env_kwargs={"image_size": 36})
    path = str(tmp_path_factory.mktemp("agent") / "aerr")
    SAC(AERRPolicy, env, buffer_size=100, policy_kwargs=TINY, seed=0, device="cpu").save(path)
    return path


def test_play_uses_the_models_camera_and_records_the_first_rooms(aerr_agent, tmp_path):
    model = load_agent(aerr_agent)
    assert camera_of(model) == (36, 1)
    result = play(model, rooms=2, seed=3, video_rooms=1, render_size=32)
    assert len(result.episodes) == 2 and 0 <= result.docked <= 2
    assert len(result.frames) == 1 and len(result.frames[0]) > 1
    assert result.frames[0][0].shape == (32, 64, 3)  # the overhead view beside the camera
    assert "rooms" in result.summary()
    again = play(model, rooms=2, seed=3)
    assert [r["reward"] for r in again.episodes] == [r["reward"] for r in result.episodes]  # the seed fixes the rooms
    sampled = play(model, rooms=2, seed=3, deterministic=False)
    assert [r["reward"] for r in sampled.episodes] != [r["reward"] for r in result.episodes]  # --stochastic samples


def test_play_cli_writes_the_video_and_the_strip(aerr_agent, tmp_path, capsys):
    video, strip = tmp_path / "v" / "docking.gif", tmp_path / "strip.png"
    result = main(
        ["--model", aerr_agent, "--rooms", "1", "--seed", "3", "--video", str(video), "--strip", str(strip),
         "--video-rooms", "1", "--render-size", "32"]
    )  # fmt: skip
    import imageio.v3 as iio

    frames = iio.imread(video)
    # Pillow's GIF writer merges identical consecutive frames (a robot at rest), so no more frames than recorded.
    assert 1 < frames.shape[0] <= len(result.frames[0]) and frames.shape[1:3] == (32, 64)
    assert iio.imread(strip).shape[0] == 32
    assert "docked" in capsys.readouterr().out


def test_play_stacks_frames_for_a_frame_stacked_baseline(tmp_path):
    env = VecFrameStack(make_vec_env("RoombaDock-v0", n_envs=1, env_kwargs={"image_size": 36}), 3)
    path = tmp_path / "drq"
    SAC(SharedCnnSACPolicy, env, buffer_size=100, policy_kwargs=TINY_CNN, seed=0, device="cpu").save(path)
    model = load_agent(str(path))
    assert camera_of(model) == (36, 3)
    assert len(play(model, rooms=1, seed=0).episodes) == 1


@pytest.mark.parametrize(
    ("make", "message"),
    [
        (lambda tmp: str(tmp / "missing.zip"), "no such file"),
        (lambda tmp: (tmp / "junk.zip").write_text("not a zip") and str(tmp / "junk.zip"), "not a loadable SAC model"),
        (
            lambda tmp: (
                SAC("AERRPolicy", "Pendulum-P-v0", buffer_size=100, device="cpu").save(tmp / "pend")
                or str(tmp / "pend")
            ),
            "does not observe a square camera image",
        ),
    ],
)
def test_play_cli_reports_bad_models_in_one_line(make, message, tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["--model", make(tmp_path), "--rooms", "1"])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1 and "Traceback" not in err


def test_play_refuses_bad_counts(aerr_agent, capsys):
    assert "--rooms must be >= 1, got 0" in cli_error(capsys, main, ["--model", aerr_agent, "--rooms", "0"])
    assert "--video-rooms" in cli_error(capsys, main, ["--model", aerr_agent, "--video", "x.gif", "--video-rooms", "0"])
    with pytest.raises(UsageError):
        play(load_agent(aerr_agent), rooms=0, seed=0)


@pytest.mark.parametrize(
    "extra, expected",
    [
        (["--seed", "-1"], "--seed must be >= 0"),
        (["--render-size", "0"], "--render-size must be >= 16"),
        (["--video", "v.txt"], "the suffix must be .gif or .mp4"),
        (["--strip", "s.jpg"], "the suffix must be .png"),
    ],
)
def test_play_refuses_bad_arguments_before_playing(aerr_agent, capsys, extra, expected):
    assert expected in cli_error(capsys, main, ["--model", aerr_agent, *extra])


@pytest.mark.parametrize("flag", ["--steps", "--episodes"])
def test_demo_refuses_counts_below_one_before_training(tmp_path, capsys, flag):
    from sb3_aerr.demo import main as demo_main

    assert f"{flag} must be >= 1" in cli_error(capsys, demo_main, ["--out", str(tmp_path), "--agent", "", flag, "0"])
    assert not any(tmp_path.iterdir())


def test_demo_shows_the_agent_it_is_given(aerr_agent, tmp_path, capsys):
    from sb3_aerr.demo import show_agent

    result = show_agent(aerr_agent, str(tmp_path / "agent"), rooms=1, seed=0, video_rooms=1)
    assert len(result.episodes) == 1
    for name in ("docking.gif", "docking.png", "memory/metrics.json", "memory/recall_0.png"):
        assert (tmp_path / "agent" / name).is_file(), name
    assert "shipped agent" in capsys.readouterr().out


def test_play_runs_without_the_zoo_extra(aerr_agent):
    # rl_zoo3 and optuna come with the `zoo` extra only: playing an agent must not need them
    code = (
        "import sys\n"
        "sys.modules['rl_zoo3'] = sys.modules['optuna'] = None  # import fails, as when not installed\n"
        "from sb3_aerr.play import load_agent, play\n"
        f"result = play(load_agent({aerr_agent!r}), rooms=1, seed=0)\n"
        "assert len(result.episodes) == 1\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT, timeout=300)


def test_demo_names_a_missing_config_before_training(tmp_path, capsys):
    from sb3_aerr.demo import main as demo_main

    missing = str(tmp_path / "nope.yml")
    assert "--config " + missing + ": no such file" in cli_error(
        capsys, demo_main, ["--out", str(tmp_path / "out"), "--agent", "", "--config", missing]
    )
    assert not (tmp_path / "out").exists()


def test_demo_refuses_a_missing_agent_before_training(tmp_path, capsys):
    from sb3_aerr.demo import main as demo_main

    with pytest.raises(SystemExit) as exit_info:
        demo_main(["--out", str(tmp_path), "--agent", str(tmp_path / "missing.zip")])
    assert exit_info.value.code == 2 and "no such file" in capsys.readouterr().err
    assert "--agent-rooms must be >= 1" in cli_error(
        capsys, demo_main, ["--out", str(tmp_path), "--agent", "", "--agent-rooms", "0"]
    )
    assert not any(tmp_path.iterdir())  # nothing was trained or written
