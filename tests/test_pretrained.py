"""The shipped artifacts in ``pretrained/``: listed in its README, at most 25 MB, loadable, and as good as stated."""

from pathlib import Path

import pytest
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.evaluation import evaluate_policy

from sb3_aerr import SAC

PRETRAINED = Path(__file__).resolve().parents[1] / "pretrained"
FILES = sorted(PRETRAINED.glob("*.zip"))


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
