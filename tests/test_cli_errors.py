"""Registration by ``import sb3_aerr`` and the memory CLI's one-line errors (the speed issue's usability part)."""

import os
import subprocess
import sys
import textwrap

import gymnasium as gym
import pytest
from stable_baselines3.common.vec_env import DummyVecEnv

from sb3_aerr import SAC, AERRPolicy
from sb3_aerr.bench.tasks import CountingImageEnv
from sb3_aerr.memory.__main__ import main as memory_main

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TINY = dict(
    latent_dim=8,
    lags=(1, 2),
    features_extractor_kwargs=dict(features_dim=16, channels=(4, 4, 4)),
    image_channels=(4, 4, 4),
    encoder_net_arch=[16],
    decoder_net_arch=[16],
    prior_net_arch=[16],
    net_arch=[8],
)


def run_python(code: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-c", textwrap.dedent(code)], cwd=ROOT, capture_output=True, text=True, timeout=300
    )


def test_import_sb3_aerr_registers_the_ids_without_pybullet():
    result = run_python(
        """
        import sys
        import gymnasium as gym
        import sb3_aerr
        assert "pybullet" not in sys.modules, "import sb3_aerr imported pybullet"
        assert "envs.roomba_dock" not in sys.modules
        for env_id in ("RoombaDock-v0", "RoombaDock64-v0", "RoombaDockSparse-v0", "RoombaDockState-v0"):
            assert gym.spec(env_id).entry_point == "envs.roomba_dock:RoombaDockEnv", env_id
        from sb3_aerr import SAC, AERRPolicy
        model = SAC(AERRPolicy, "RoombaDock-v0", buffer_size=2000)
        assert model.observation_space.shape == (1, 84, 84), model.observation_space
        assert "pybullet" in sys.modules
        print("ok")
        """
    )
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip().endswith("ok")


def test_envs_keeps_registering_and_exports_the_env_lazily():
    result = run_python(
        """
        import sys
        import envs
        assert "pybullet" not in sys.modules
        assert envs.RoombaDockEnv.__name__ == "RoombaDockEnv"
        assert "pybullet" in sys.modules
        import gymnasium as gym
        assert "RoombaDock-v0" in gym.registry
        try:
            envs.NoSuchThing
        except AttributeError as error:
            assert "NoSuchThing" in str(error)
        else:
            raise AssertionError("no AttributeError")
        print("ok")
        """
    )
    assert result.returncode == 0, result.stderr


@pytest.mark.parametrize("start_method", ["spawn", "forkserver"])
def test_subproc_vec_env_with_the_plain_id(tmp_path, start_method):
    script = tmp_path / "subproc.py"
    script.write_text(
        textwrap.dedent(
            f"""
            import sb3_aerr  # noqa: F401
            from stable_baselines3.common.env_util import make_vec_env
            from stable_baselines3.common.vec_env import SubprocVecEnv

            if __name__ == "__main__":
                venv = make_vec_env("RoombaDockState-v0", n_envs=2, vec_env_cls=SubprocVecEnv,
                                    vec_env_kwargs=dict(start_method="{start_method}"))
                print(venv.reset().shape)
                venv.close()
            """
        )
    )
    result = subprocess.run([sys.executable, str(script)], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip().startswith("(2,")


@pytest.fixture(scope="module")
def saved_models(tmp_path_factory):
    folder = tmp_path_factory.mktemp("models")
    if "Counting36-v0" not in gym.registry:
        gym.register("Counting36-v0", entry_point=lambda **kw: CountingImageEnv(12))
    aerr = SAC(AERRPolicy, DummyVecEnv([lambda: CountingImageEnv(12)]), buffer_size=100, policy_kwargs=TINY)
    aerr.save(folder / "aerr.zip")
    cnn = SAC("CnnPolicy", DummyVecEnv([lambda: CountingImageEnv(12)]), buffer_size=100)
    cnn.save(folder / "cnn.zip")
    (folder / "junk.zip").write_bytes(b"not a zip file")
    return folder


def cli_error(capsys, main, argv: list[str]) -> str:
    """The last line a command-line ``main`` prints when it refuses ``argv`` (exit code 2, no traceback)."""
    with pytest.raises(SystemExit) as exit_info:
        main(argv)
    assert exit_info.value.code == 2
    err = capsys.readouterr().err.strip()
    assert "Traceback" not in err
    return err.splitlines()[-1]


def memory_cli_error(capsys, argv: list[str]) -> str:
    return cli_error(capsys, memory_main, argv)


@pytest.mark.parametrize(
    "model, env, expected",
    [
        ("missing.zip", "Counting36-v0", "missing.zip: no such file"),
        ("missing", "Counting36-v0", "missing: no such file"),
        ("junk.zip", "Counting36-v0", "not a loadable SAC model"),
        ("cnn.zip", "Counting36-v0", "need an AERR model (SAC with AERRPolicy), got CnnPolicy"),
        ("aerr.zip", "NoSuchEnv-v0", "--env NoSuchEnv-v0"),
        ("aerr.zip", "RoombaDockState-v0", "does not fit --model"),
    ],
)
def test_memory_cli_answers_bad_input_in_one_line(saved_models, capsys, tmp_path, model, env, expected):
    path = model if model.startswith("missing") else str(saved_models / model)
    line = memory_cli_error(capsys, ["--model", path, "--env", env, "--out", str(tmp_path / "out")])
    assert line.startswith("python -m sb3_aerr.memory: error:") or "error:" in line
    assert expected in line, line


def test_memory_cli_refuses_bad_env_kwargs_and_buffer(saved_models, capsys, tmp_path):
    model = str(saved_models / "aerr.zip")
    out = ["--out", str(tmp_path / "out")]
    line = memory_cli_error(capsys, ["--model", model, "--env", "Counting36-v0", "--env-kwargs", "[1]", *out])
    assert "--env-kwargs" in line
    line = memory_cli_error(capsys, ["--model", model, "--env", "Counting36-v0", "--buffer", "nope.pkl", *out])
    assert "--buffer nope.pkl: no such file" in line


@pytest.mark.parametrize(
    "extra, expected",
    [
        (["--episodes", "0"], "--episodes must be >= 1, got 0"),
        (["--max-steps-back", "-1"], "--max-steps-back must be >= 0"),
        (["--max-episode-steps", "0"], "--max-episode-steps must be >= 2"),
        (["--horizon", "-3"], "--horizon must be >= 1"),
        (["--every", "0"], "--every must be >= 1"),
        (["--seed", "-1"], "--seed must be >= 0"),
        (["--env", "RoombaDock-v0", "--env-kwargs", '{"bogus": 1}'], "--env-kwargs {'bogus': 1}: TypeError"),
    ],
)
def test_memory_cli_refuses_bad_arguments_in_one_line(saved_models, capsys, tmp_path, extra, expected):
    argv = ["--model", str(saved_models / "aerr.zip"), "--env", "Counting36-v0", "--out", str(tmp_path / "out")]
    line = memory_cli_error(capsys, [*argv, *extra])  # a second --env wins
    assert expected in line, line
    assert not (tmp_path / "out").exists()  # nothing written for a refused call


def test_memory_cli_refuses_a_bad_buffer_a_file_as_out_and_a_vector_model(saved_models, capsys, tmp_path):
    model = str(saved_models / "aerr.zip")
    junk = tmp_path / "buffer.pkl"
    junk.write_text("not a pickle")
    argv = ["--model", model, "--env", "Counting36-v0"]
    line = memory_cli_error(capsys, [*argv, "--buffer", str(junk), "--out", str(tmp_path / "out")])
    assert "not a loadable replay buffer" in line
    line = memory_cli_error(capsys, [*argv, "--out", model])
    assert "is a file, not a folder" in line
    vector = SAC(AERRPolicy, "Pendulum-P-v0", buffer_size=100, policy_kwargs=dict(latent_dim=4, lags=(1, 2)))
    vector.save(tmp_path / "vector.zip")
    line = memory_cli_error(
        capsys, ["--model", str(tmp_path / "vector.zip"), "--env", "Pendulum-P-v0", "--out", str(tmp_path / "o")]
    )
    assert "observes no image" in line


def test_train_cli_reports_a_bad_config_in_one_line(tmp_path):
    config = tmp_path / "bad.yml"
    config.write_text("RoombaDock-v0:\n  n_timesteps: 100\n  policy: AERRPolicy\n  batch_szie: 32\n")
    result = subprocess.run(
        [sys.executable, "-m", "sb3_aerr.train", "--algo", "aerr_sac", "--env", "RoombaDock-v0", "-conf", str(config),
         "-f", str(tmp_path / "logs")],
        cwd=ROOT, capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert result.returncode == 2, result.stderr
    assert "Traceback" not in result.stderr and "unknown hyperparameter for aerr_sac 'batch_szie'" in result.stderr


def test_train_cli_names_an_unknown_env_in_one_line(tmp_path):
    result = subprocess.run(
        [sys.executable, "-m", "sb3_aerr.train", "--algo", "aerr_sac", "--env", "RoombaDok-v0",
         "-conf", "zoo_configs/aerr_sac.yml", "-f", str(tmp_path / "logs")],
        cwd=ROOT, capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert result.returncode == 2, result.stderr
    assert "Traceback" not in result.stderr
    assert "--env 'RoombaDok-v0' is not a registered Gymnasium id (closest: RoombaDock-v0" in result.stderr
    assert not (tmp_path / "logs").exists()


@pytest.mark.parametrize(
    "argv, expected",
    [
        (["--steps", "1", "--batch-size", "0"], "--batch-size must be >= 1"),
        (["--steps", "0"], "--steps must be >= 1"),
        (["--action-noise", "nan"], "--action-noise must be a finite number >= 0"),
        (["--env", "NoSuchEnv-v0"], "--env NoSuchEnv-v0"),
        (["--policy-kwargs", "[1]"], "--policy-kwargs must be a JSON object"),
        (["--buffer", "missing.pkl"], "--buffer missing.pkl: no such file"),
    ],
)
def test_fit_cli_refuses_bad_arguments(capsys, tmp_path, argv, expected):
    from sb3_aerr.memory.fit import main as fit_main

    assert expected in cli_error(capsys, fit_main, [*argv, "--out", str(tmp_path / "m.zip")])


def test_fit_cli_refuses_a_bad_resume_or_buffer(capsys, tmp_path):
    from sb3_aerr.memory.fit import main as fit_main

    junk = tmp_path / "junk.zip"
    junk.write_bytes(b"not a zip")
    buffer = tmp_path / "junk.pkl"
    buffer.write_bytes(b"not a pickle")
    out = ["--out", str(tmp_path / "m.zip")]
    cases = {
        "--resume goes on training on the data it was fitted on: give that data as --buffer": ["--resume", str(junk)],
        "--policy-kwargs does not apply with --resume": ["--resume", str(junk), "--buffer", str(buffer)]
        + ["--policy-kwargs", "{}"],
        "--learning-rate does not apply with --resume": ["--resume", str(junk), "--buffer", str(buffer)]
        + ["--learning-rate", "1e-4"],
        f"--resume {junk}: not a loadable SAC model": ["--resume", str(junk), "--buffer", str(buffer)],
        f"--buffer {buffer}: not a loadable replay buffer": ["--buffer", str(buffer), "--steps", "1"],
    }
    for expected, argv in cases.items():
        assert expected in cli_error(capsys, fit_main, [*argv, *out]), expected
    assert not (tmp_path / "m.zip").exists()


def test_a_foreign_envs_package_is_named(tmp_path):
    # `envs` is a common top-level name (pomdp-baselines has one): run from beside another, sb3_aerr says so.
    (tmp_path / "envs").mkdir()
    (tmp_path / "envs" / "__init__.py").write_text("")
    result = subprocess.run(
        [sys.executable, "-c", "import sb3_aerr"], cwd=tmp_path, capture_output=True, text=True, timeout=300
    )
    assert result.returncode != 0
    assert "sb3_aerr needs its own `envs` package, but `import envs` found" in result.stderr
    assert str(tmp_path / "envs") in result.stderr
