"""rl_zoo3 integration: configs, the train / enjoy / record_video wrappers, -optimize, errors."""

import argparse
import csv
import os
import re
import subprocess
import sys
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import optuna
import pytest
import yaml
from rl_zoo3.hyperparams_opt import sample_sac_params
from stable_baselines3.common.callbacks import EvalCallback
from stable_baselines3.common.logger import configure
from stable_baselines3.common.save_util import load_from_pkl
from stable_baselines3.common.vec_env import DummyVecEnv

import envs  # noqa: F401
from sb3_aerr import SAC, AERRPolicy, zoo
from sb3_aerr.common.augment import RandomShiftNStepReplayBuffer, RandomShiftReplayBuffer
from sb3_aerr.common.callbacks import DockingEvalCallback, DockingStatsCallback
from sb3_aerr.sac.baseline import SharedCnnSACPolicy
from tests.test_cli_errors import cli_error

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = ROOT / "zoo_configs"
# Every (config file, env id) entry, with the algorithm its file is for.
ALGO_OF_FILE = {
    "aerr_sac.yml": "aerr_sac",
    "aerr_sac_cpu.yml": "aerr_sac",
    "aerr_sac_pomdp.yml": "aerr_sac",
    "sac.yml": "sac",
    "sac_cpu.yml": "sac",
    "sac_shared.yml": "sac_shared",
    "sac_shared_cpu.yml": "sac_shared",
    "sac_drq.yml": "sac_shared",
    "sac_drq_cpu.yml": "sac_shared",
}
ENTRIES = [(name, env_id) for name in sorted(ALGO_OF_FILE) for env_id in yaml.safe_load((CONFIGS / name).read_text())]


def _args(**overrides: Any) -> argparse.Namespace:
    return argparse.Namespace(env_kwargs=None, **overrides)


def _manager(config: Path, algo: str, env_id: str, folder: Path, **kwargs: Any) -> zoo.ZooExperimentManager:
    zoo.register()
    return zoo.ZooExperimentManager(
        _args(),
        algo,
        env_id,
        str(folder),
        n_timesteps=kwargs.pop("n_timesteps", 300),
        eval_freq=kwargs.pop("eval_freq", -1),
        config=str(config),
        seed=0,
        verbose=0,
        device="cpu",
        **kwargs,
    )


def test_config_files_are_all_covered() -> None:
    assert sorted(p.name for p in CONFIGS.glob("*.yml")) == sorted(ALGO_OF_FILE)


@pytest.mark.parametrize(("name", "env_id"), ENTRIES)
def test_every_config_parses_and_builds(name: str, env_id: str, tmp_path: Path) -> None:
    algo = ALGO_OF_FILE[name]
    # Everything from the file, except a small buffer (the paper-scale ones would reserve GBs).
    manager = _manager(CONFIGS / name, algo, env_id, tmp_path, hyperparams={"buffer_size": 500})
    result = manager.setup_experiment()
    assert result is not None
    model, saved = result
    try:
        raw = yaml.safe_load((CONFIGS / name).read_text())[env_id]
        assert model.gamma == raw["gamma"] and model.batch_size == raw["batch_size"]
        assert model.learning_starts == raw["learning_starts"]
        assert model.n_steps == raw.get("n_steps", 1)
        if algo == "aerr_sac":
            assert model.replay_buffer.n_steps == model.n_steps  # the AERR buffer forms the n-step returns
            assert isinstance(model, SAC)
            assert type(model.policy).__name__ == "AERRPolicy"
            if env_id == "RoombaDock-v0":
                assert tuple(model.policy_kwargs["lags"]) == (1, 2, 4, 8, 16, 32)  # the paper's
                assert set(model.policy_kwargs["priors"]) == {"unconditional", "forward", "associative"}
            else:  # the POMDP tasks: AERRPolicy's vector defaults, SAC's settings from the file
                assert model.policy.lags == (1, 2, 4, 8) and model.lr_schedule(1.0) == raw["learning_rate"]
                assert model.tau == raw["tau"] and model.buffer_size == 500
                assert model.policy.net_arch == eval(raw.get("policy_kwargs", "dict(net_arch=[256, 256])"))["net_arch"]
        if algo == "sac_shared":
            assert isinstance(model.policy, SharedCnnSACPolicy)
        if "drq" in name:
            assert isinstance(model.replay_buffer, RandomShiftReplayBuffer)
            assert model.replay_buffer.pad == eval(raw["replay_buffer_kwargs"])["pad"]
        size = raw.get("env_kwargs", {}).get("image_size", 84)
        if env_id == "RoombaDock-v0":
            channels = raw.get("frame_stack", 1)
            assert model.observation_space.shape == (channels, size, size)
        if name == "aerr_sac.yml":  # the paper scale
            assert model.policy_kwargs["latent_dim"] == 512 and size == 84
    finally:
        assert model.env is not None
        model.env.close()


def _train(tmp_path: Path, *extra: str) -> Path:
    from sb3_aerr import train

    train.main(
        [
            "--algo", "aerr_sac", "--env", "RoombaDock-v0", "-conf", str(CONFIGS / "aerr_sac_cpu.yml"),
            "-n", "300", "--eval-freq", "150", "--eval-episodes", "1", "--save-freq", "150",
            "-f", str(tmp_path / "logs"), "-tb", str(tmp_path / "tb"), "--seed", "0", "--num-threads", "1",
            # 100-step episodes, so that 300 steps finish some (replaces the config's env_kwargs)
            "--env-kwargs", "image_size:36", "max_episode_steps:100", "--log-interval", "1",
            "-params", "learning_starts:100", "buffer_size:1000", *extra,
        ]
    )  # fmt: skip
    return tmp_path / "logs" / "aerr_sac" / "RoombaDock-v0_1"


@pytest.fixture(scope="module")
def trained_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _train(tmp_path_factory.mktemp("zoo"))


def test_train_wrapper_300_steps_with_eval_and_save(trained_run: Path) -> None:
    for name in ("RoombaDock-v0.zip", "best_model.zip", "rl_model_150_steps.zip", "rl_model_300_steps.zip"):
        assert (trained_run / name).is_file(), name
    evaluations = np.load(trained_run / "evaluations.npz")
    assert list(evaluations["timesteps"]) == [150, 300]
    assert evaluations["successes"].shape == (2, 1)
    config = yaml.load((trained_run / "RoombaDock-v0" / "config.yml").read_text(), Loader=yaml.UnsafeLoader)
    assert config["env_kwargs"] == {"image_size": 36, "max_episode_steps": 100}
    assert config["learning_starts"] == 100
    model = SAC.load(trained_run / "RoombaDock-v0.zip")
    assert model.num_timesteps == 300 and model.observation_space.shape == (1, 36, 36)

    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    (run,) = (trained_run.parents[2] / "tb" / "RoombaDock-v0").iterdir()
    events = EventAccumulator(str(run)).Reload()
    tags = set(events.Tags()["scalars"])
    assert {"rollout/success_rate", "rollout/ep_rew_mean", "eval/success_rate", "eval/mean_reward"} <= tags
    # the config's MemoryLogCallback logs at the end of training (and every 2500 steps)
    assert {"memory/recall_strip", "memory/imagine_strip"} <= set(events.Tags()["images"])
    assert "memory/recall_psnr_4" in tags
    assert "eval/n_docked" in tags  # and eval/time_to_dock, rollout/time_to_dock once something docks
    assert {"aerr/loss", "aerr/staleness", "train/critic_loss"} <= tags


def test_enjoy_loads_the_result(trained_run: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from sb3_aerr import enjoy

    folder = str(trained_run.parents[1])
    enjoy.main(["--algo", "aerr_sac", "--env", "RoombaDock-v0", "-f", folder, "--no-render", "-n", "220"])
    out = capsys.readouterr().out
    assert "RoombaDock-v0_1/RoombaDock-v0.zip" in out
    assert "Success rate:" in out and "Episode Length 100" in out


def test_record_video_uses_the_config_env_kwargs(trained_run: Path, tmp_path: Path) -> None:
    pytest.importorskip("moviepy")
    from sb3_aerr import record_video

    folder = str(trained_run.parents[1])
    record_video.main(["--algo", "aerr_sac", "--env", "RoombaDock-v0", "-f", folder, "-n", "20", "-o", str(tmp_path)])
    assert list(tmp_path.glob("*.mp4"))


# --- hyperparameter optimisation


def test_aerr_sampler_merges_into_policy_kwargs() -> None:
    zoo.register()
    base = {"policy": "AERRPolicy", "policy_kwargs": "dict(lags=(1, 2), image_channels=(8, 8, 8, 8), latent_dim=7)"}
    token = zoo._BASE_HYPERPARAMS.set(base)
    try:
        study = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=0))
        trial = study.ask()
        sampled = zoo.sample_aerr_sac_params(trial, 2, 1, {})
        sac_sampled = zoo.rl_zoo3.hyperparams_opt.HYPERPARAMS_SAMPLER["sac_shared"](
            study.ask(), 2, 1, {"using_her_replay_buffer": False}
        )
    finally:
        zoo._BASE_HYPERPARAMS.reset(token)
    kwargs = sampled["policy_kwargs"]
    assert kwargs["lags"] == (1, 2) and kwargs["image_channels"] == (8, 8, 8, 8)  # kept from the config
    assert kwargs["latent_dim"] == trial.params["latent_dim"]  # sampled wins
    assert trial.user_attrs["policy_kwargs"] == repr(kwargs)
    assert sac_sampled["policy_kwargs"]["lags"] == (1, 2) and "net_arch" in sac_sampled["policy_kwargs"]
    assert "lags" not in sample_sac_params(study.ask(), 2, 1, {"using_her_replay_buffer": False})["policy_kwargs"]
    # what the sampler produces is a valid aerr_sac configuration
    zoo.validate_hyperparameters("aerr_sac", {**sampled, "policy": "AERRPolicy", "n_timesteps": 1}, "sampled")


def test_aerr_sampler_cuts_the_configs_critic_weight_with_the_critics_gradient() -> None:
    """A config with critic_encoder_weight (the CPU config) stays valid when a trial cuts the critic's gradient."""
    base = {"policy": "AERRPolicy", "policy_kwargs": "dict(critic_trains_encoder=True, critic_encoder_weight=1000.0)"}
    params = {"learning_rate": 3e-4, "batch_size_pow": 5, "one_minus_gamma": 0.01, "tau": 0.005, "latent_dim": 64,
              "beta": 0.01, "aerr_learning_rate": 1e-3, "net_arch": "small"}  # fmt: skip
    for trains in (False, True):
        merged = zoo._merge_policy_kwargs(
            base, zoo.convert_aerr_sac_params({**params, "critic_trains_encoder": trains}), None
        )
        assert merged["policy_kwargs"]["critic_encoder_weight"] == (1000.0 if trains else 1.0)
        AERRPolicy(
            gym.spaces.Box(-1, 1, (3,), np.float32), gym.spaces.Box(-1, 1, (1,), np.float32), lambda _: 3e-4,
            **{k: v for k, v in merged["policy_kwargs"].items() if k != "net_arch"},
        )  # fmt: skip


def test_optimize_two_workers_share_one_sqlite_study(tmp_path: Path) -> None:
    storage = f"sqlite:///{tmp_path / 'study.db'}"
    optuna.create_study(storage=storage, study_name="aerr", direction="maximize")  # as an operator would
    command = [
        sys.executable, "-m", "sb3_aerr.train", "--algo", "aerr_sac", "--env", "RoombaDock-v0",
        "-conf", str(CONFIGS / "aerr_sac_cpu.yml"), "-optimize", "--storage", storage, "--study-name", "aerr",
        "--n-trials", "1", "-n", "150", "--n-evaluations", "1", "--eval-episodes", "1", "--sampler", "random",
        "--pruner", "none", "--no-optim-plots", "--num-threads", "1", "--verbose", "0",
        "-params", "learning_starts:100", "buffer_size:1000",
    ]  # fmt: skip
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(ROOT)}
    workers = []
    for i in range(2):
        log = tmp_path / f"worker{i}.log"
        workers.append((subprocess.Popen([*command, "-f", str(tmp_path / f"logs{i}"), "--seed", str(i)], cwd=tmp_path,
                                         env=env, stdout=log.open("w"), stderr=subprocess.STDOUT), log))  # fmt: skip
    for process, log in workers:
        assert process.wait(timeout=300) == 0, log.read_text()[-3000:]
    study = optuna.load_study(storage=storage, study_name="aerr")
    trials = study.get_trials(states=[optuna.trial.TrialState.COMPLETE])
    assert len(trials) == 2
    for trial in trials:
        kwargs = eval(trial.user_attrs["policy_kwargs"])
        assert kwargs["lags"] == (1, 2, 4, 8, 16, 32) and kwargs["image_channels"] == (16, 32, 32, 32)  # config
        assert kwargs["latent_dim"] == trial.params["latent_dim"]  # sampled


# --- clear errors for bad configs


def _bad_config(tmp_path: Path, **changes: Any) -> Path:
    entry = yaml.safe_load((CONFIGS / "aerr_sac_cpu.yml").read_text())["RoombaDock-v0"]
    entry.update(changes)
    path = tmp_path / "bad.yml"
    path.write_text(yaml.safe_dump({"RoombaDock-v0": entry}))
    return path


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"learnig_rate": 0.001}, "unknown hyperparameter for aerr_sac 'learnig_rate'; did you mean 'learning_rate'?"),
        ({"buffer_size": "1e6"}, "'buffer_size' must be int, got the string '1e6' (PyYAML reads 1e6 as a string"),
        ({"learning_starts": 100.5}, "'learning_starts' must be an int, got 100.5"),
        ({"policy": "AERRPolcy"}, "unknown policy for SAC 'AERRPolcy'; did you mean 'AERRPolicy'?"),
        ({"policy_kwargs": "dict(latnt_dim=8)"}, "unknown policy_kwargs key for AERRPolicy 'latnt_dim'"),
        ({"policy_kwargs": "dict(latent_dim='big')"}, "policy_kwargs of AERRPolicy: 'latent_dim' must be int"),
        ({"policy_kwargs": "dict(critic_trains_encoder=1)"}, "'critic_trains_encoder' must be true or false"),
        ({"policy_kwargs": "dict(features_extractor_kwargs=dict(feature_dim=8))"}, "'feature_dim'"),
        ({"policy_kwargs": "dict(priors=('unconditional', 'bogus'))"}, "bogus"),
        ({"seed": 3}, "'seed' is set by rl_zoo3 (command line)"),
        (
            {"replay_buffer_class": "sb3_aerr.common.augment.NoSuchBuffer"},
            "replay_buffer_class 'sb3_aerr.common.augment.NoSuchBuffer' not found",
        ),
    ],
)
def test_bad_config_key_or_value_names_it(tmp_path: Path, changes: dict[str, Any], message: str) -> None:
    manager = _manager(_bad_config(tmp_path, **changes), "aerr_sac", "RoombaDock-v0", tmp_path)
    with pytest.raises(zoo.ConfigError) as error:
        manager.setup_experiment()
    assert message in str(error.value)
    assert "bad.yml [RoombaDock-v0]" in str(error.value)


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"n_envs": 2.0}, "'n_envs' must be an int >= 1, got 2.0"),
        ({"n_envs": 0}, "'n_envs' must be an int >= 1, got 0"),
        ({"frame_stack": 0}, "'frame_stack' must be an int >= 1, got 0"),
        ({"n_timesteps": 0}, "'n_timesteps' must be a whole number >= 1, got 0"),
        ({"n_timesteps": 1.5e3 + 0.5}, "'n_timesteps' must be a whole number >= 1, got 1500.5"),
    ],
)
def test_bad_counts_are_named(tmp_path: Path, changes: dict[str, Any], message: str) -> None:
    manager = _manager(_bad_config(tmp_path, **changes), "aerr_sac", "RoombaDock-v0", tmp_path, n_timesteps=0)
    with pytest.raises(zoo.ConfigError, match=re.escape(message)):
        manager.setup_experiment()


def test_float_n_timesteps_as_in_rl_zoo_configs_is_accepted(tmp_path: Path) -> None:
    hyperparams = yaml.safe_load((CONFIGS / "aerr_sac_cpu.yml").read_text())["RoombaDock-v0"]
    zoo.validate_hyperparameters("aerr_sac", {**hyperparams, "n_timesteps": 1e5}, "here")


@pytest.mark.parametrize(
    ("content", "message"),
    [
        (None, "not found (sb3_aerr's algorithms have no rl_zoo3 default: pass -conf"),
        ("", "must map env ids to hyperparameters, got NoneType"),
        ("RoombaDock-v0: [1, 2]", "the entry must be a mapping of hyperparameters, got [1, 2]"),
        ("RoombaDock-v0: {policy: [", "cannot be read"),
    ],
)
def test_missing_or_misshapen_config_file_is_named(tmp_path: Path, content: str | None, message: str) -> None:
    path = tmp_path / "conf.yml"
    if content is not None:
        path.write_text(content)
    with pytest.raises(zoo.ConfigError, match=re.escape(message)):
        _manager(path, "aerr_sac", "RoombaDock-v0", tmp_path).setup_experiment()


def test_n_from_the_command_line_stands_in_for_a_missing_n_timesteps(tmp_path: Path) -> None:
    entry = yaml.safe_load((CONFIGS / "aerr_sac_cpu.yml").read_text())["RoombaDock-v0"]
    del entry["n_timesteps"]
    path = tmp_path / "no_n.yml"
    path.write_text(yaml.safe_dump({"RoombaDock-v0": entry}))
    manager = _manager(path, "aerr_sac", "RoombaDock-v0", tmp_path, n_timesteps=123)
    model, _ = manager.setup_experiment()  # rl_zoo3 alone deletes the missing key: KeyError
    assert manager.n_timesteps == 123
    assert model.env is not None
    model.env.close()


def test_bad_params_override_names_it(tmp_path: Path) -> None:
    with pytest.raises(zoo.ConfigError, match="'batch_size' must be an int, got 32.5"):
        _train(tmp_path, "batch_size:32.5")


# --- docking metrics


def test_docking_stats_callback_logs_time_to_dock(tmp_path: Path) -> None:
    callback = DockingStatsCallback(window=2)
    logger = configure(str(tmp_path), ["csv"])
    callback.model = argparse.Namespace(logger=logger, num_timesteps=0)  # type: ignore[assignment]
    steps = [
        ([{"is_success": False}, {"is_success": False}], [False, False]),
        ([{"is_success": True, "time_to_dock": 10.0}, {"is_success": False}], [True, True]),
        ([{"is_success": True, "time_to_dock": 20.0}, {"is_success": True, "time_to_dock": 40.0}], [True, True]),
        ([{"is_success": False}, {"is_success": False}], [True, False]),  # a failed end re-records the mean
    ]
    values = []
    for infos, dones in steps:
        callback.locals = {"infos": infos, "dones": np.array(dones)}
        callback.on_step()
        values.append(logger.name_to_value.get("rollout/time_to_dock"))
        logger.dump()  # as SB3 does at some episode ends
    assert values == [None, 10.0, 30.0, 30.0]  # the window keeps the last 2 docked episodes


def test_docking_eval_callback_keeps_rl_zoo3_settings(tmp_path: Path) -> None:
    env = DummyVecEnv([lambda: __import__("gymnasium").make("Pendulum-v1")])
    original = EvalCallback(env, n_eval_episodes=3, eval_freq=7, log_path=str(tmp_path), deterministic=False)
    upgraded = DockingEvalCallback.from_eval_callback(original)
    assert (upgraded.n_eval_episodes, upgraded.eval_freq, upgraded.deterministic) == (3, 7, False)
    assert upgraded.log_path == original.log_path and upgraded.eval_env is env


# --- the learning-curve benchmark (its figure and summary; training is what the tests above cover)


def test_curves_summary_and_plot_from_csv(tmp_path: Path) -> None:
    from sb3_aerr.bench import curves

    for seed, rates in ((0, [0.0, 0.6, 0.8, 1.0]), (1, [0.2, 0.8, 1.0])):  # seed 1 a turn behind
        rows = [
            {
                "method": "aerr_sac", "seed": seed, "steps": 1000 * (i + 1) + seed, "wall_s": 10.0 * i,
                "episodes": 5, "success_rate": rate, "time_to_dock": 20.0 - i,
                "time_to_dock_capped": 50.0 - 30.0 * rate, "mean_reward": 0.0, "rollout_success_rate": rate,
            }
            for i, rate in enumerate(rates)
        ]  # fmt: skip
        (tmp_path / "aerr_sac" / f"seed{seed}").mkdir(parents=True)
        curves._write_rows(tmp_path / "aerr_sac" / f"seed{seed}" / "evals.csv", rows)
    loaded = curves.load_curves(tmp_path)
    assert curves.steps_to(loaded["aerr_sac"][0]) == 3000 and curves.steps_to(loaded["aerr_sac"][1]) == 2001
    text = curves.summary(loaded)
    assert "mean steps to 80% (mean curve): 3000" in text  # mean success 0.7 at ~2000, 0.9 at ~3000
    assert curves.plot(tmp_path).stat().st_size > 10_000


def test_policy_kwargs_overrides_merge_over_the_config(tmp_path: Path) -> None:
    config = CONFIGS / "aerr_sac_cpu.yml"
    overrides = {"critic_trains_encoder": True}
    hyperparams, _ = _manager(
        config, "aerr_sac", "RoombaDock-v0", tmp_path, policy_kwargs_overrides=overrides
    ).read_hyperparameters()
    kwargs = hyperparams["policy_kwargs"]
    assert kwargs["critic_trains_encoder"] is True
    assert kwargs["latent_dim"] == 64 and kwargs["latent_bound"] == 3.0  # the config's other keys stay
    bad = _manager(config, "aerr_sac", "RoombaDock-v0", tmp_path, policy_kwargs_overrides={"latnt_dim": 8})
    with pytest.raises(zoo.ConfigError, match="unknown policy_kwargs key for AERRPolicy 'latnt_dim'"):
        bad.read_hyperparameters()


def test_curves_variant_names_and_params(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from sb3_aerr.bench import curves

    assert curves.run_name("aerr_sac", "critic") == "aerr_sac+critic" and curves.run_name("aerr_sac") == "aerr_sac"
    assert curves.label("aerr_sac+critic") == "AERR-SAC [critic]"
    params = {"learning_starts": 50, "policy_kwargs": {"critic_trains_encoder": True}}
    manager = curves._manager("aerr_sac+critic", 0, str(tmp_path / "zoo"), "cpu", "RoombaDock-v0", "cpu", params)
    hyperparams, _ = manager.read_hyperparameters()
    assert hyperparams["learning_starts"] == 50 and hyperparams["policy_kwargs"]["critic_trains_encoder"] is True
    assert hyperparams["policy_kwargs"]["latent_dim"] == 64

    run = tmp_path / "aerr_sac+critic" / "seed0"
    curves.check_params(run, params)  # a new run records them
    curves.check_params(run, dict(reversed(params.items())))  # the same, in another order
    nested = {"policy_kwargs": {"b": 1, "a": 2}}
    curves.check_params(tmp_path / "nested", nested)
    curves.check_params(tmp_path / "nested", {"policy_kwargs": {"a": 2, "b": 1}})
    (tmp_path / "nested" / "params.txt").write_text(
        "{'policy_kwargs': {'b': 1, 'a': 2}}\n"
    )  # unsorted, as once written
    curves.check_params(tmp_path / "nested", nested)
    with pytest.raises(ValueError, match="was started with --params"):
        curves.check_params(tmp_path / "nested", {"policy_kwargs": {"a": 2, "b": 3}})
    with pytest.raises(ValueError, match="was started with --params .*'learning_starts': 50.*not \\{\\}"):
        curves.check_params(run, {})
    old = tmp_path / "aerr_sac" / "seed0"  # a run from before --params: a checkpoint, no params.txt
    old.mkdir(parents=True)
    (old / "model.zip").write_bytes(b"")
    curves.check_params(old, {})
    with pytest.raises(ValueError, match="was started with --params \\{\\}"):
        curves.check_params(old, params)
    assert not (old / "params.txt").exists()
    absent = tmp_path / "absent" / "seed0"  # evaluation of a run that does not exist writes nothing
    with pytest.raises(ValueError, match="was started with --params \\{\\}"):
        curves.check_params(absent, params, record=False)
    assert not absent.parent.exists()

    for argv, message in (
        (["--params", "learning_starts:50"], "--params makes a variant: name it with --tag"),
        (["--tag", "a/b"], "--tag must be letters, digits"),
        (["--tag", ""], "--tag must be letters, digits"),
        (["--threads", "0"], "--threads must be at least 1, got 0"),
    ):
        assert message in cli_error(capsys, curves.main, ["--out", str(tmp_path), "--plot", *argv])
    parser = argparse.ArgumentParser()
    curves.add_variant_arguments(parser)
    assert parser.parse_args(["--params", "gamma:0.9", "policy_kwargs:dict(a=1)"]).params == {
        "gamma": 0.9,
        "policy_kwargs": {"a": 1},
    }
    for item, message in (
        ("gamma", "takes KEY:VALUE items, got 'gamma'"),
        ("policy_kwargs:dict(", "'policy_kwargs:dict('"),
    ):
        with pytest.raises(SystemExit):
            parser.parse_args(["--tag", "t", "--params", item])
        assert message in capsys.readouterr().err


def test_curves_train_resume_and_final_eval(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from sb3_aerr.bench import curves

    # learning_starts is 1000 in the CPU configs, so these steps only act: the run, its checkpoint,
    # the resume and the final evaluation are what is tested, not learning.
    common = ["--methods", "sac_shared", "--seeds", "0", "--eval-episodes", "1", "--out", str(tmp_path)]
    curves.main([*common, "--steps", "300", "--eval-freq", "300"])
    rows = curves.load_curves(tmp_path)["sac_shared"][0]
    assert len(rows) == 1 and rows[0]["steps"] == 501  # stopped on the first step of episode 2
    curves.main([*common, "--steps", "600", "--eval-freq", "300"])  # resumes from the checkpoint
    rows = curves.load_curves(tmp_path)["sac_shared"][0]
    # 501 counts the dropped first step of episode 2; episode 2 then runs steps 502-1001
    assert [row["steps"] for row in rows] == [501, 1002] and rows[1]["wall_s"] > rows[0]["wall_s"]
    run_dir = tmp_path / "sac_shared" / "seed0"  # checkpoints are moved in place whole, no temporary left
    assert (run_dir / "model.zip").exists() and not list(run_dir.glob("*.tmp*"))
    with (run_dir / "evals.csv").open() as f:  # rewritten on resume, still integers
        assert [(r["seed"], r["steps"], r["episodes"]) for r in csv.DictReader(f)] == [
            ("0", "501", "1"),
            ("0", "1002", "1"),
        ]

    n_folders = len(list((tmp_path / "sac_shared" / "seed0" / "zoo").rglob("RoombaDock-v0_*")))
    curves.main([*common, "--final-eval", "3", "--final-eval-seed", "6"])
    with (tmp_path / "final_eval.csv").open() as f:
        episodes = list(csv.DictReader(f))
    assert [int(e["episode"]) for e in episodes] == [0, 1, 2]
    assert {e["method"] for e in episodes} == {"sac_shared"} and {e["steps"] for e in episodes} == {"1002"}
    # The start flags are the resets' own: a plain env's rooms for seed 6, then unseeded (in view: no, yes, no).
    plain = gym.make("RoombaDock-v0", image_size=36)
    starts = [
        plain.reset(seed=6)[1]["dock_in_view"],
        plain.reset()[1]["dock_in_view"],
        plain.reset()[1]["dock_in_view"],
    ]
    plain.close()
    assert [e["start_in_view"] for e in episodes] == [str(flag) for flag in starts]
    for e in episodes:
        assert 0.0 <= float(e["in_view_fraction"]) <= 1.0 and float(e["reward"]) < 0.0
        assert e["docked"] == "False" and float(e["time_to_dock_capped"]) == pytest.approx(50.0)  # untrained
    assert "dock out of view at start" in capsys.readouterr().out
    assert len(list((tmp_path / "sac_shared" / "seed0" / "zoo").rglob("RoombaDock-v0_*"))) == n_folders

    # The best evaluation's checkpoint: both scored 0, so the first of equals (501 steps) is kept.
    assert (tmp_path / "sac_shared" / "seed0" / "best_model.txt").read_text() == "steps=501 success_rate=0.0\n"
    curves.main([*common, "--final-eval", "1", "--final-eval-seed", "6", "--checkpoint", "best"])
    with (tmp_path / "final_eval_best.csv").open() as f:
        assert [e["steps"] for e in csv.DictReader(f)] == ["501"]
    # Another run's rows already in the file are kept; the run played again replaces its own.
    with (tmp_path / "final_eval_best.csv").open("a") as f:
        f.write("sac_shared,1," + ",".join(["0"] * (len(curves.EPISODE_FIELDS) - 2)) + "\n")
    curves.main([*common, "--final-eval", "2", "--final-eval-seed", "6", "--checkpoint", "best"])
    with (tmp_path / "final_eval_best.csv").open() as f:
        assert [(e["seed"], e["episode"]) for e in csv.DictReader(f)] == [("1", "0"), ("0", "0"), ("0", "1")]

    with pytest.raises(FileNotFoundError, match="no last checkpoint for aerr_sac seed 0"):
        curves.main(["--methods", "aerr_sac", "--seeds", "0", "--out", str(tmp_path), "--final-eval", "1"])
    assert "--final-eval must be a number of episodes" in cli_error(
        capsys, curves.main, [*common, "--final-eval", "-1"]
    )
    assert "--final-eval and --plot are separate runs" in cli_error(
        capsys, curves.main, [*common, "--final-eval", "1", "--plot"]
    )


@pytest.mark.parametrize("name", ["_write_rows", "save_checkpoint"])
def test_curves_run_killed_before_its_checkpoint_trains_the_turn_again(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str], name: str
) -> None:
    # Killed as it writes the second turn's row (checkpointing first, the old order, lost that row for
    # good), or after the row and before the checkpoint (the row, past the checkpoint, is dropped on resume).
    from sb3_aerr.bench import curves

    common = ["--methods", "sac_shared", "--seeds", "0", "--eval-episodes", "1", "--out", str(tmp_path)]
    curves.main([*common, "--steps", "300", "--eval-freq", "300"])
    original = getattr(curves, name)

    def killed(*args, **kwargs):
        raise KeyboardInterrupt

    with monkeypatch.context() as patch:
        patch.setattr(curves, name, killed)
        with pytest.raises(KeyboardInterrupt):
            curves.main([*common, "--steps", "600", "--eval-freq", "300"])
    assert getattr(curves, name) is original
    if name == "save_checkpoint":
        assert [row["steps"] for row in curves.load_curves(tmp_path)["sac_shared"][0]] == [501, 1002]  # on disk
    capsys.readouterr()
    curves.main([*common, "--steps", "600", "--eval-freq", "300"])  # from the first checkpoint: trains turn 2 again
    rows = curves.load_curves(tmp_path)["sac_shared"][0]
    assert [row["steps"] for row in rows] == [501, 1002]  # every turn with its row, none past the checkpoint
    assert "sac_shared seed 0: resumed at 501 steps" in capsys.readouterr().out


def test_curves_stop_rule_one_env_and_several() -> None:
    from sb3_aerr.bench import curves

    def steps(stop: curves.StopAtNewEpisode, dones: list[list[bool]], start: int, n_envs: int) -> list[bool]:
        out = []
        for i, done in enumerate(dones):
            stop.num_timesteps = start + (i + 1) * n_envs
            stop.locals = {"dones": np.array(done)}
            out.append(stop._on_step())
        return out

    # One env: past the target, it goes on to the end of the episode and stops on the next step.
    one = curves.StopAtNewEpisode(target=10)
    assert steps(one, [[False], [False], [True], [False]], start=9, n_envs=1) == [True, True, True, False]
    # Several envs: at the first step past the target, whatever their episodes.
    two = curves.StopAtNewEpisode(target=10)
    assert steps(two, [[False, True], [False, False]], start=8, n_envs=2) == [True, False]


def test_curves_several_envs_start_fresh_episodes_each_turn(tmp_path: Path) -> None:
    from sb3_aerr.bench import curves

    # learning_starts is 1000 in the CPU config: these steps only act (the turns and the buffer are tested).
    common = ["--seeds", "0", "--eval-episodes", "1", "--out", str(tmp_path), "--tag", "two"]
    curves.main(
        [
            "--methods",
            "aerr_sac",
            *common,
            "--steps",
            "60",
            "--eval-freq",
            "30",
            "--params",
            "n_envs:2",
            "buffer_size:2000",
        ]
    )
    rows = curves.load_curves(tmp_path)["aerr_sac+two"][0]
    assert [row["steps"] for row in rows] == [32, 62]  # the first count past each target, 2 steps at a time
    buffer = load_from_pkl(tmp_path / "aerr_sac+two" / "seed0" / "replay_buffer.pkl")
    assert buffer.n_envs == 2 and buffer.pos == (62 - 2 * 2) // 2  # the step dropped by each stop
    # Turn 1 stored episodes 2 and 3 (the first learn restarts 0 and 1), turn 2 the new episodes 4 and 5.
    assert buffer.episode_ids[:15].tolist() == [[2, 3]] * 15 and buffer.episode_ids[15:29].tolist() == [[4, 5]] * 14
    for bad in ("0", "1.5"):
        with pytest.raises(ValueError, match=f"n_envs must be an integer of at least 1, got {bad}"):
            curves.main(["--methods", "aerr_sac", *common, "--steps", "30", "--params", f"n_envs:{bad}"])
    with pytest.raises(ValueError, match="n_envs=2 with n_steps=3 needs the AERR replay buffer"):
        curves.main(["--methods", "sac_shared", *common, "--steps", "30", "--params", "n_envs:2", "n_steps:3"])


def test_curves_drq_trains_on_shifted_stacked_frames(tmp_path: Path) -> None:
    from sb3_aerr.bench import curves

    common = ["--methods", "sac_drq", "--seeds", "0", "--eval-episodes", "1", "--out", str(tmp_path)]
    curves.main([*common, "--steps", "300", "--eval-freq", "300", "--tag", "s", "--params", "learning_starts:100"])
    path = curves.checkpoint_path(tmp_path, "sac_drq+s", 0)
    model = curves.rl_zoo3.utils.ALGOS["sac_shared"].load(path)
    assert isinstance(model.policy, SharedCnnSACPolicy)
    assert model.observation_space.shape == (3, 36, 36)  # 3 frames of the CPU config's 36 px camera
    assert model.num_timesteps > 100 and model._n_updates > 0  # it trained, on sampled (shifted) batches
    model.load_replay_buffer(path.with_name("replay_buffer.pkl"))
    assert isinstance(model.replay_buffer, RandomShiftReplayBuffer) and model.replay_buffer.pad == 2


def test_curves_drq_with_n_step_returns(tmp_path: Path) -> None:
    from sb3_aerr.bench import curves

    params = [
        "learning_starts:100",
        "replay_buffer_class:'sb3_aerr.common.augment.RandomShiftNStepReplayBuffer'",
        "replay_buffer_kwargs:dict(pad=2, n_steps=3, gamma=0.99)",
    ]
    common = ["--methods", "sac_drq", "--seeds", "0", "--eval-episodes", "1", "--out", str(tmp_path)]
    curves.main([*common, "--steps", "300", "--eval-freq", "300", "--tag", "n3", "--params", *params])
    path = curves.checkpoint_path(tmp_path, "sac_drq+n3", 0)
    model = curves.rl_zoo3.utils.ALGOS["sac_shared"].load(path)
    assert model._n_updates > 0
    model.load_replay_buffer(path.with_name("replay_buffer.pkl"))
    buffer = model.replay_buffer
    assert isinstance(buffer, RandomShiftNStepReplayBuffer) and (buffer.pad, buffer.n_steps) == (2, 3)
    assert buffer.sample(16).discounts is not None


def test_curves_variant_trains_beside_its_method(tmp_path: Path) -> None:
    from sb3_aerr.bench import curves

    variant = ["--methods", "sac_shared", "--seeds", "0", "--out", str(tmp_path), "--tag", "g9"]
    params = ["--params", "gamma:0.9", "policy_kwargs:dict(net_arch=[32])"]
    curves.main([*variant, *params, "--steps", "300", "--eval-freq", "300", "--eval-episodes", "1"])
    model = curves.rl_zoo3.utils.ALGOS["sac_shared"].load(curves.checkpoint_path(tmp_path, "sac_shared+g9", 0))
    assert model.gamma == 0.9 and model.policy_kwargs["net_arch"] == [32]
    assert model.policy_kwargs["features_extractor_kwargs"] == {"features_dim": 128}  # the config's, merged
    assert list(curves.load_curves(tmp_path)) == ["sac_shared+g9"]
    assert not (tmp_path / "sac_shared").exists()
    with pytest.raises(ValueError, match="was started with --params"):
        curves.main([*variant, "--params", "gamma:0.8", "--steps", "600", "--eval-freq", "300"])
    with pytest.raises(ValueError, match="was started with --params"):
        curves.main([*variant, "--final-eval", "1"])
    curves.main([*variant, *params, "--final-eval", "1"])
    with (tmp_path / "final_eval+g9.csv").open() as f:
        assert [row["method"] for row in csv.DictReader(f)] == ["sac_shared+g9"]


def test_curves_final_summary_splits_by_start_view(tmp_path: Path) -> None:
    from sb3_aerr.bench import curves

    path = tmp_path / "final_eval.csv"
    episodes = [
        ("aerr_sac", True, 10.0, "False"), ("aerr_sac", False, 50.0, "False"), ("aerr_sac", True, 5.0, "True"),
        ("sac_shared", False, 50.0, "False"), ("sac_shared", True, 8.0, "True"),
    ]  # fmt: skip
    with path.open("w", newline="") as f:
        writer = csv.DictWriter(f, curves.EPISODE_FIELDS)
        writer.writeheader()
        for i, (method, docked, ttd, in_view) in enumerate(episodes):
            writer.writerow(
                {"method": method, "seed": 0, "steps": 100, "episode": i, "docked": docked,
                 "time_to_dock_capped": ttd, "start_in_view": in_view, "in_view_fraction": 0.5, "reward": 0.0,
                 "collisions": 0}
            )  # fmt: skip
    lines = curves.final_summary(path).splitlines()
    aerr = next(line for line in lines if line.startswith("aerr_sac"))
    shared = next(line for line in lines if line.startswith("sac_shared"))
    assert "0.67" in aerr and "21.7" in aerr  # all: 2 of 3 docked, (10 + 50 + 5) / 3 s
    assert "n=  2  0.50  30.0s" in aerr and "n=  1  1.00   5.0s" in aerr  # out of view / in view
    assert "n=  1  0.00  50.0s" in shared and "n=  1  1.00   8.0s" in shared


def test_curves_refuses_a_model_beside_another_checkpoints_buffer(tmp_path: Path) -> None:
    # A kill between the two moves of a checkpoint leaves the new model.zip beside the old buffer; with
    # rl_zoo3 loading the pair, the row counts cannot tell (turns drop steps), the checkpoint token does.
    from sb3_aerr.bench import curves

    common = ["--methods", "sac_shared", "--seeds", "0", "--eval-episodes", "1", "--out", str(tmp_path)]
    curves.main([*common, "--steps", "300", "--eval-freq", "300"])
    run = tmp_path / "sac_shared" / "seed0"
    earlier = (run / "replay_buffer.pkl").read_bytes()
    curves.main([*common, "--steps", "600", "--eval-freq", "300"])
    (run / "replay_buffer.pkl").write_bytes(earlier)
    with pytest.raises(ValueError, match="from different checkpoints"):
        curves.main([*common, "--steps", "900", "--eval-freq", "300"])
    (run / "replay_buffer.pkl").unlink()  # killed before the first buffer move: rl_zoo3 would start an empty one
    with pytest.raises(ValueError, match="has model.zip but no replay_buffer.pkl"):
        curves.main([*common, "--steps", "900", "--eval-freq", "300"])
