"""The shipped artifacts in ``pretrained/``: listed in its README, at most 25 MB, loadable, and as good as stated."""

from pathlib import Path

import pytest
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.evaluation import evaluate_policy

from sb3_aerr import SAC

PRETRAINED = Path(__file__).resolve().parents[1] / "pretrained"
FILES = sorted(PRETRAINED.glob("*.zip"))
# What pretrained/README.md states for the memory files (PSNR in dB, 20 held-out episodes, seeds 5000-5019):
# the current frame (0 steps back), and the minimum over 0-32 steps back with lag jumps and step by step.
STATED_MEMORY = {"aerr_memory_RoombaDock64-v0.zip": {"current": 26.6, "jump_min": 17.12, "step_min": 13.32}}


# The files the README and its figures quote: each test below is parametrised over what the folder holds, so a
# file renamed or dropped would skip its test rather than fail it; this list makes that a failure.
SHIPPED = (
    "aerr_memory_RoombaDock64-v0.zip",
    "aerr_sac_LunarLanderContinuous-P-v0.zip",
    "aerr_sac_Pendulum-P-v0.zip",
    "aerr_sac_RoombaDock-v0.zip",
)


def test_every_quoted_file_is_shipped():
    assert [path.name for path in FILES] == sorted(SHIPPED)


def test_every_file_is_listed_and_small():
    readme = (PRETRAINED / "README.md").read_text()
    assert FILES, "pretrained/ ships no model"
    for path in FILES:
        assert f"`{path.name}`" in readme, f"{path.name} is not listed in pretrained/README.md"
        assert path.stat().st_size <= 25 * 2**20, f"{path.name} is over 25 MB"


@pytest.mark.parametrize("path", [p for p in FILES if "Pendulum-P" in p.name], ids=lambda p: p.name)
def test_pendulum_p_model_scores_as_stated(path: Path):
    import envs  # noqa: F401  (registers Pendulum-P-v0)

    model = SAC.load(path, device="cpu")
    env = make_vec_env("Pendulum-P-v0", n_envs=1, seed=1_000_000)  # the benchmark's evaluation seeds
    mean_return, _ = evaluate_policy(model, env, n_eval_episodes=10, deterministic=True)
    assert mean_return >= -350, mean_return  # the bar; README: -122.6 on this machine


@pytest.mark.parametrize("path", [p for p in FILES if "LunarLanderContinuous-P" in p.name], ids=lambda p: p.name)
def test_lunar_lander_p_model_lands_as_stated(path: Path):
    pytest.importorskip("Box2D")  # LunarLander comes with the pomdp extra
    pytest.importorskip("pygame")
    import envs  # noqa: F401  (registers LunarLanderContinuous-P-v0)

    model = SAC.load(path, device="cpu")
    env = make_vec_env("LunarLanderContinuous-P-v0", n_envs=1, seed=1_000_000)  # the benchmark's evaluation seeds
    mean_return, _ = evaluate_policy(model, env, n_eval_episodes=5, deterministic=True)
    # README: 266.8 over 10 episodes (264 over these 5) on this machine; 200 is where LunarLander counts as
    # solved, and a policy that hovers scores below 0 (full-state SAC with SB3's settings: about -20).
    assert mean_return >= 200, mean_return


@pytest.mark.parametrize("path", [p for p in FILES if p.name.startswith("aerr_memory_")], ids=lambda p: p.name)
def test_memory_model_recalls_as_stated(path: Path):
    """Recall from the last step of held-out scripted episodes, lag jumps and step by step (README: the table)."""
    import gymnasium as gym

    import envs  # noqa: F401
    from envs.scripted import ScriptedDockingController
    from sb3_aerr.memory import recall_errors, record_episodes

    model = SAC.load(path, device="cpu")
    env_id = "RoombaDock64-v0" if model.observation_space.shape[-1] == 64 else "RoombaDock-v0"
    episodes = record_episodes(model, gym.make(env_id), 4, ScriptedDockingController(), seed=9000)  # never trained on
    jump = recall_errors(model, episodes, max_steps_back=32, jump=True)
    step = recall_errors(model, episodes, max_steps_back=32, jump=False)
    # Stated in pretrained/README.md for 20 episodes (seeds 5000-5019); these floors leave 2 dB for
    # the smaller sample. They are not the bar (25 and 22 dB), which the file does not meet.
    assert jump["psnr"][0] >= STATED_MEMORY[path.name]["current"] - 2.0, jump["psnr"][0]
    assert min(jump["psnr"]) >= STATED_MEMORY[path.name]["jump_min"] - 2.0, jump["psnr"]
    assert min(step["psnr"]) >= STATED_MEMORY[path.name]["step_min"] - 2.0, step["psnr"]
    assert all(p > m for p, m in zip(jump["psnr"], jump["psnr_mean_frame"], strict=True))  # beats the mean frame


@pytest.mark.parametrize("path", [p for p in FILES if p.name.startswith("aerr_memory_")], ids=lambda p: p.name)
def test_memory_cli_loads_the_memory_model(path: Path, tmp_path: Path):
    import json

    from sb3_aerr.memory.__main__ import main as memory_main

    memory_main(
        ["--model", str(path), "--env", "RoombaDock64-v0", "--policy", "scripted", "--episodes", "1", "--seed", "9100"]
        + ["--max-steps-back", "8", "--horizon", "2", "--strips", "1", "--out", str(tmp_path)]
    )
    assert json.loads((tmp_path / "metrics.json").read_text())["recall"]["steps_back"][:3] == [0, 1, 2]
    assert (tmp_path / "recall_jump_0.png").stat().st_size > 0


@pytest.mark.parametrize("path", [p for p in FILES if p.name.startswith("aerr_sac_RoombaDock")], ids=lambda p: p.name)
def test_docking_agent_docks_as_stated(path: Path):
    """The shipped agent in the 10 rooms `make demo` plays (pretrained/README.md: 10 of 10; 48-50 of 50 elsewhere)."""
    from sb3_aerr.play import camera_of, load_agent, play

    model = load_agent(str(path))
    assert camera_of(model) == (36, 1)  # the CPU config's camera, no frame stack: the memory is the latent
    result = play(model, rooms=10, seed=2_000_000)
    # 2 rooms and 2 s of slack for another machine's arithmetic (stated: 10 of 10, 11.0 s)
    assert result.docked >= 8 and result.time_to_dock <= 13.0, result.summary()
