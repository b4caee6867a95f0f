"""Tests of the POMDP tasks (envs.pomdp) and of their benchmark (``python -m sb3_aerr.bench pomdp``)."""

from __future__ import annotations

import csv
import dataclasses
import math
import subprocess
import sys
import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

from envs.pomdp import POMDP_TASKS, MaskedObservation, base_env_id, make_pomdp_env, register_pomdp_envs
from sb3_aerr.bench import __main__ as dispatcher
from sb3_aerr.bench import pomdp as bench

register_pomdp_envs()

# pomdp-baselines, envs/pomdp/__init__.py at commit 28cb5dda93d8182fbe3e3055b39f839b1274aa94
THEIR_INDICES = {
    "Pendulum-P-v0": [0, 1],
    "Pendulum-V-v0": [2],
    "LunarLanderContinuous-P-v0": [0, 1, 4, 6, 7],
    "LunarLanderContinuous-V-v0": [2, 3, 5, 6, 7],
    "HopperBullet-P-v0": [0, 1, 2, 6, 7, 8, 10, 12, 14],
    "HopperBullet-V-v0": [3, 4, 5, 9, 11, 13],
    "Walker2DBullet-P-v0": [0, 1, 2, 6, 7, 8, 10, 12, 14, 16, 18, 20, 21],
    "Walker2DBullet-V-v0": [3, 4, 5, 9, 11, 13, 15, 17, 19],
    "HalfCheetahBullet-P-v0": [0, 1, 2, 6, 7, 8, 10, 12, 14, 16, 18, 20, 21, 22, 23, 24, 25],
    "HalfCheetahBullet-V-v0": [3, 4, 5, 9, 11, 13, 15, 17, 19],
    "AntBullet-P-v0": [0, 1, 2, 6, 7, 8, 10, 12, 14, 16, 18, 20, 22, 24, 25, 26, 27],
    "AntBullet-V-v0": [3, 4, 5, 9, 11, 13, 15, 17, 19, 21, 23],
}
# Tasks whose base is always installed, then those that need an optional dependency.
CORE_TASKS = ["Pendulum-P-v0", "Pendulum-V-v0"]
OPTIONAL_TASKS = [
    pytest.param("LunarLanderContinuous-P-v0", id="LunarLander-P"),
    pytest.param("LunarLanderContinuous-V-v0", id="LunarLander-V"),
    pytest.param("HopperBullet-P-v0", id="Hopper-P"),
    pytest.param("AntBullet-V-v0", id="Ant-V"),
]
TINY_AERR = (
    "aerr_sac.policy_kwargs:dict(latent_dim=8, lags=(1, 2), encoder_net_arch=(32,), decoder_net_arch=(32,), "
    "prior_net_arch=(32,), net_arch=[32])"
)


def _needs(task: str) -> None:
    """Skip a test whose task needs an optional dependency that is not installed."""
    requires = POMDP_TASKS[task].requires
    if requires == "box2d":
        pytest.importorskip("Box2D")
        pytest.importorskip("pygame")
    elif requires is not None:
        pytest.importorskip(requires)


# --------------------------------------------------------------------------------------------
# The tasks


def test_registered_ids() -> None:
    ids = register_pomdp_envs()
    assert ids == list(POMDP_TASKS)
    assert register_pomdp_envs() == ids  # a second call is harmless
    for name in ("Pendulum-P-v0", "Pendulum-V-v0", "LunarLanderContinuous-P-v0", "LunarLanderContinuous-V-v0"):
        assert name in ids
    for task_id, task in POMDP_TASKS.items():
        spec = gym.spec(task_id)
        assert spec.entry_point == "envs.pomdp:make_pomdp_env"
        assert spec.kwargs == {"env_id": task.base_id, "indices": list(task.indices)}
        assert spec.max_episode_steps == task.max_episode_steps == (200 if task_id.startswith("Pendulum") else 1000)
        assert base_env_id(task_id) == task.base_id


def test_indices_are_pomdp_baselines() -> None:
    assert {task_id: list(task.indices) for task_id, task in POMDP_TASKS.items()} == THEIR_INDICES


def test_registration_imports_nothing_optional() -> None:
    code = (
        "import sys, envs.pomdp; envs.pomdp.register_pomdp_envs(); "
        "print([m for m in ('Box2D', 'pygame', 'pybullet', 'pybullet_envs_gymnasium', 'sb3_aerr') if m in sys.modules])"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=300)
    assert out.stdout.strip() == "[]"


def _compare_with_base(task: str, n_steps: int, seed: int = 3) -> None:
    """The masked env and its base, stepped with the same seed and actions, differ only by the mask."""
    masked, full = gym.make(task), gym.make(base_env_id(task))
    indices = list(POMDP_TASKS[task].indices)
    rng = np.random.default_rng(seed)
    obs, _ = masked.reset(seed=seed)
    full_obs, _ = full.reset(seed=seed)
    np.testing.assert_array_equal(obs, full_obs[indices])
    episodes = 0
    for _ in range(n_steps):
        action = rng.uniform(full.action_space.low, full.action_space.high).astype(np.float32)
        obs, reward, terminated, truncated, _ = masked.step(action)
        full_obs, full_reward, full_terminated, full_truncated, _ = full.step(action)
        assert obs.shape == (len(indices),) and obs.dtype == full_obs.dtype
        np.testing.assert_array_equal(obs, full_obs[indices])
        assert (reward, terminated, truncated) == (full_reward, full_terminated, full_truncated)
        if terminated or truncated:
            episodes += 1
            obs, _ = masked.reset()
            full_obs, _ = full.reset()
            np.testing.assert_array_equal(obs, full_obs[indices])
    masked.close()
    full.close()
    assert episodes >= 1  # the comparison went through an episode end and an auto-seeded reset


@pytest.mark.parametrize("task", CORE_TASKS)
def test_masking_matches_full_env(task: str) -> None:
    _compare_with_base(task, 250)


@pytest.mark.parametrize("task", OPTIONAL_TASKS)
def test_masking_matches_full_env_optional(task: str) -> None:
    _needs(task)
    # LunarLander episodes end in a few hundred random steps, Hopper's in tens, Ant's at the time limit
    _compare_with_base(task, {"Lunar": 1100, "Hoppe": 150}.get(task[:5], 1001))


@pytest.mark.parametrize("task", [*CORE_TASKS, *OPTIONAL_TASKS])
def test_spaces(task: str) -> None:
    _needs(task)
    masked, full = gym.make(task), gym.make(base_env_id(task))
    indices = list(POMDP_TASKS[task].indices)
    space, base = masked.observation_space, full.observation_space
    assert isinstance(space, gym.spaces.Box) and isinstance(base, gym.spaces.Box)
    assert space.shape == (len(indices),) and space.dtype == base.dtype
    np.testing.assert_array_equal(space.low, base.low[indices])
    np.testing.assert_array_equal(space.high, base.high[indices])
    assert masked.action_space == full.action_space
    assert masked.unwrapped.spec is not None and masked.unwrapped.spec.id == task
    masked.close()
    full.close()


@pytest.mark.parametrize("task", [*CORE_TASKS, OPTIONAL_TASKS[0], OPTIONAL_TASKS[2]])
def test_check_env(task: str) -> None:
    _needs(task)
    with warnings.catch_warnings():
        # The bases' own traits warn (Pendulum's actions in [-2, 2], Bullet's infinite bounds): not errors.
        warnings.simplefilter("ignore", UserWarning)
        env = gym.make(task)
        gym_check_env(env.unwrapped, skip_render_check=True)  # "human" would open a window (PyBullet: hangs)
        sb3_check_env(env)
        env.close()


def test_seeding() -> None:
    def rollout(seed: int) -> np.ndarray:
        env = gym.make("Pendulum-V-v0")
        env.action_space.seed(seed)
        obs = [env.reset(seed=seed)[0]]
        obs += [env.step(env.action_space.sample())[0] for _ in range(20)]
        env.close()
        return np.array(obs)

    np.testing.assert_array_equal(rollout(5), rollout(5))
    assert not np.array_equal(rollout(5), rollout(6))


def test_bad_indices_and_ids() -> None:
    for indices, message in (
        ([0, 3], "out of range"),
        ([-1], "out of range"),
        ([], "at least one"),
        ([1, 1], "distinct"),
        ([0.5], "integers"),
        ([1.0], "integers"),
        ([True], "integers"),
        ("ab", "integers"),
    ):
        with pytest.raises(ValueError, match=message):
            make_pomdp_env("Pendulum-v1", indices)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="unknown base env id 'Pendulum-v9'.*Pendulum-v1"):
        make_pomdp_env("Pendulum-v9", [0])
    with pytest.raises(ValueError, match="1-D Box"):
        make_pomdp_env("FrozenLake-v1", [0])
    with pytest.raises(ValueError, match="1-D Box"):
        MaskedObservation(gym.make("FrozenLake-v1"), [0])
    with pytest.raises(ValueError, match="unknown POMDP task"):
        base_env_id("Pendulum-X-v0")
    env = make_pomdp_env("CartPole-v1", np.array([0, 2]))  # any 1-D Box env; numpy indices too
    assert env.observation_space.shape == (2,)
    env.close()


@pytest.mark.parametrize(
    ("task", "module", "command"),
    [
        ("LunarLanderContinuous-P-v0", "Box2D", "pip install box2d pygame"),
        ("LunarLanderContinuous-V-v0", "pygame", "pip install box2d pygame"),
        ("HopperBullet-P-v0", "pybullet_envs_gymnasium", "pip install pybullet-envs-gymnasium"),
    ],
)
def test_missing_dependency_says_what_to_install(
    task: str, module: str, command: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setitem(sys.modules, module, None)  # makes `import module` fail
    with pytest.raises(ImportError, match=f"{task.split('-')[0]}.*{module}.*{command}"):
        gym.make(task)


# --------------------------------------------------------------------------------------------
# The benchmark


def test_command_line_helpers() -> None:
    tasks = ["Pendulum-P-v0", "LunarLanderContinuous-V-v0"]
    defaults = {"Pendulum-P-v0": 20_000, "LunarLanderContinuous-V-v0": 100_000}
    assert bench.per_task(None, tasks, defaults, "--steps") == defaults
    assert bench.per_task(["500"], tasks, defaults, "--steps") == dict.fromkeys(tasks, 500)
    assert bench.per_task(["500", "Pendulum-P-v0=300"], tasks, defaults, "--steps") == {
        "Pendulum-P-v0": 300,
        "LunarLanderContinuous-V-v0": 500,
    }
    for bad, message in ((["0"], "a positive integer, got '0'"), (["x"], "got 'x'"), (["Nope-v0=5"], "unknown task")):
        with pytest.raises(ValueError, match=message):
            bench.per_task(bad, tasks, defaults, "--steps")
    params = bench.parse_params(["learning_starts:50", "aerr_sac.policy_kwargs:dict(latent_dim=8)"])
    assert params == {"learning_starts": 50, "aerr_sac.policy_kwargs": {"latent_dim": 8}}
    assert bench.params_for("aerr_sac", params) == {"learning_starts": 50, "policy_kwargs": {"latent_dim": 8}}
    assert bench.params_for("sac_masked", params) == {"learning_starts": 50}
    assert (
        bench.parse_params(["policy_kwargs:dict(activation_fn=nn.Tanh)"])["policy_kwargs"]["activation_fn"].__name__
        == "Tanh"
    )
    for bad_item, message in (
        ("nocolon", "takes KEY:VALUE items"),
        ("x.y:1", "unknown method 'x'"),
        ("a:undefined_name", "cannot read the value of 'a:undefined_name'"),
    ):
        with pytest.raises(ValueError, match=message):
            bench.parse_params([bad_item])
    # Quoted twice on a shell line, a dict expression reads as a string: refused before any run starts.
    for bad_item in ('policy_kwargs:"dict(latent_dim=8)"', "aerr_sac.replay_buffer_kwargs:[1]"):
        with pytest.raises(ValueError, match="must be a dict"):
            bench.parse_params([bad_item])
    assert bench.normalised(-500.0, -1000.0, 0.0) == 0.5
    assert np.isnan(bench.normalised(-500.0, -1000.0, -1000.0))
    assert bench.budgets(20_000, 2_000) == [10_000, 20_000]
    assert bench.budgets(300, 100) == [100, 300]
    assert bench._targets(250, 100) == [100, 200, 250]


def test_run_envs(tmp_path: Path) -> None:
    def spec(method: str, task: str = "Pendulum-P-v0") -> bench.RunSpec:
        return bench.RunSpec(task, method, 0, 100, 100, 1, tmp_path)

    shapes = {"sac_masked": (2,), "sac_stack4": (8,), "sac_oracle": (3,), "aerr_sac": (2,)}
    for method, shape in shapes.items():
        env = bench.make_env(spec(method), seed=0)
        assert env.observation_space.shape == shape
        env.close()
    assert spec("sac_oracle").directory == tmp_path / "Pendulum-v1" / "sac_oracle" / "seed0"
    assert spec("sac_oracle", "Pendulum-V-v0").directory == spec("sac_oracle").directory  # shared by -P and -V
    assert spec("sac_masked").directory == tmp_path / "Pendulum-P-v0" / "sac_masked" / "seed0"


def test_oracle_env_of_a_locomotion_task_in_a_fresh_process() -> None:
    # The oracle trains on the base id, HalfCheetahBulletEnv-v0, which only pybullet_envs_gymnasium's import
    # registers; the masked tasks import it themselves, the oracle's env did not (NameNotFound, seen 2026-12-21).
    pytest.importorskip("pybullet_envs_gymnasium")
    code = (
        "from pathlib import Path; from sb3_aerr.bench import pomdp as bench; "
        "env = bench.make_env(bench.RunSpec('HalfCheetahBullet-P-v0', 'sac_oracle', 0, 100, 100, 1, Path('.')), 0); "
        "print(env.observation_space.shape); env.close()"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=300)
    assert out.stdout.strip().splitlines()[-1] == "(26,)"


def test_build_model_leaves_the_specs_params_alone(tmp_path: Path) -> None:
    # Seeds of one --params share its nested dicts; SB3's SAC adds use_sde to policy_kwargs, and a later
    # seed's run then failed the params check against its params.txt (seen with --jobs 1).
    params = {"policy_kwargs": {"reward_warmup_steps": 10}}
    for seed in (0, 1):
        spec = bench.RunSpec("Pendulum-P-v0", "aerr_sac", seed, 100, 100, 1, tmp_path, tag="t", params=params)
        env = bench.make_env(spec, seed=seed)
        bench.build_model(spec, env)
        env.close()
        assert params == {"policy_kwargs": {"reward_warmup_steps": 10}}


def test_help() -> None:
    with pytest.raises(SystemExit) as exit_info:
        dispatcher.main(["pomdp", "--help"])
    assert exit_info.value.code == 0
    assert "pomdp" in dispatcher.BENCHMARKS and "pomdp" in dispatcher.NEEDS_CURVES


def _read(path: Path) -> list[dict[str, str]]:
    with path.open() as f:
        return list(csv.DictReader(f))


def test_evals_csv_writes_counts_as_integers_and_survives_a_failed_write(tmp_path: Path) -> None:
    path = tmp_path / "evals.csv"
    fields = ["target", "mean_return", "note"]
    bench.write_rows(path, [{"target": 2500.0, "mean_return": -120.5}], fields)
    assert _read(path) == [{"target": "2500", "mean_return": "-120.5", "note": ""}]

    def failing_rows():
        yield {"target": 5000.0, "mean_return": -110.0}
        raise RuntimeError("interrupted")

    with pytest.raises(RuntimeError, match="interrupted"):
        bench.write_rows(path, failing_rows(), fields)
    assert _read(path) == [{"target": "2500", "mean_return": "-120.5", "note": ""}]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["evals.csv"]  # no temporary file left


def test_a_checkpoint_resumes_only_with_its_own_buffer(tmp_path: Path) -> None:
    from stable_baselines3 import SAC as SB3SAC

    from sb3_aerr.bench.runs import load_checkpoint, save_checkpoint

    def env():
        return bench.make_env(bench.RunSpec("Pendulum-P-v0", "sac_masked", 0, 100, 100, 1, tmp_path), seed=0)

    model = SB3SAC("MlpPolicy", env(), buffer_size=80, learning_starts=10, policy_kwargs=dict(net_arch=[8]), seed=0)
    model.learn(60)
    save_checkpoint(model, tmp_path)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["model.zip", "replay_buffer.pkl"]
    loaded = load_checkpoint(SB3SAC, tmp_path, env(), "cpu")
    assert loaded.num_timesteps == 60 and loaded.replay_buffer.pos == 60
    model.learn(40, reset_num_timesteps=False)  # 100 steps: the 80-row buffer wrapped
    save_checkpoint(model, tmp_path)
    assert load_checkpoint(SB3SAC, tmp_path, env(), "cpu").replay_buffer.full
    # A kill between the two moves: the model of a later evaluation beside the buffer of this one.
    model.learn(30, reset_num_timesteps=False)
    model.save(tmp_path / "model.zip")
    with pytest.raises(ValueError, match="different checkpoints"):
        load_checkpoint(SB3SAC, tmp_path, env(), "cpu")
    # A split pair whose row counts agree (two checkpoints at the same step): told apart by their token.
    save_checkpoint(model, tmp_path)
    earlier = (tmp_path / "replay_buffer.pkl").read_bytes()
    save_checkpoint(model, tmp_path)
    assert load_checkpoint(SB3SAC, tmp_path, env(), "cpu").num_timesteps == 130
    (tmp_path / "replay_buffer.pkl").write_bytes(earlier)
    with pytest.raises(ValueError, match="model.zip and replay_buffer.pkl are from different checkpoints"):
        load_checkpoint(SB3SAC, tmp_path, env(), "cpu")
    (tmp_path / "replay_buffer.pkl").unlink()
    with pytest.raises(ValueError, match="no replay_buffer.pkl"):
        load_checkpoint(SB3SAC, tmp_path, env(), "cpu")


def test_seeds_built_with_different_settings_are_flagged(tmp_path: Path) -> None:
    folder = tmp_path / "Pendulum-P-v0"
    for seed, sac_input in ((0, "latent"), (1, "latent_past"), (2, "latent_past"), (3, None)):
        directory = folder / "aerr_sac" / f"seed{seed}"
        directory.mkdir(parents=True)
        if sac_input is not None:  # seed 3: a run from before settings.txt
            spec = bench.RunSpec("Pendulum-P-v0", "aerr_sac", seed, 100, 100, 1, tmp_path, params=_tiny(sac_input))
            model = bench.build_model(spec, bench.make_env(spec, seed=seed))
            (directory / bench.SETTINGS_FILE).write_text(bench.settings_text(model) + "\n")
    warning = bench.settings_warning(folder, "aerr_sac")
    assert warning is not None and "seeds 0 against seeds 1, 2" in warning
    (folder / "aerr_sac" / "seed0" / bench.SETTINGS_FILE).unlink()
    assert bench.settings_warning(folder, "aerr_sac") is None
    assert bench.settings_warning(folder, "sac_masked") is None  # no runs


def _tiny(sac_input: str) -> dict:
    return {"policy_kwargs": {"latent_dim": 4, "lags": (1, 2), "net_arch": [8], "sac_input": sac_input}}


def test_a_variant_is_normalised_by_its_own_oracle(tmp_path: Path) -> None:
    task, base = "Pendulum-P-v0", "Pendulum-v1"
    runs = {(base, "sac_oracle"): -100.0, (base, "sac_oracle+zoo"): -50.0, (task, "aerr_sac"): -100.0}
    runs[(task, "aerr_sac+zoo")] = -50.0
    for (folder, name), value in runs.items():
        rows = [dict(target=t, num_timesteps=t, mean_return=value, std_return=0.0, train_s=1.0) for t in (100, 200)]
        (tmp_path / folder / name / "seed0").mkdir(parents=True)
        bench.write_rows(tmp_path / folder / name / "seed0" / "evals.csv", rows, list(rows[0]))
    bench.write_rows(tmp_path / task / "random.csv", [dict(episode=0, env_seed=0, length=200, **{"return": -1100.0})],
                     ["episode", "env_seed", "length", "return"])  # fmt: skip
    lines, finals = bench.task_table(task, tmp_path, 200, 100)
    assert finals["aerr_sac"] == pytest.approx(1.0) and finals["aerr_sac+zoo"] == pytest.approx(1.0)
    assert finals["sac_oracle+zoo"] == pytest.approx(1.0)  # not (-50 + 1100) / (-100 + 1100)
    text = "\n".join(lines)
    assert "mean over the `sac_oracle+zoo` seeds; seeds: 1 at 100, 1 at 200" in text


def test_logged_scalars_reduce_a_max_by_max() -> None:
    scalars = bench.LoggerScalars()
    scalars.values["aerr/latent_norm"] = [1.0, 3.0]
    scalars.values["aerr/latent_norm_max"] = [2.0, 9.0, 4.0]  # each train() call's largest
    assert scalars.means() == {"aerr/latent_norm": 2.0, "aerr/latent_norm_max": 9.0}


def test_a_methods_steps_per_second_pools_its_runs() -> None:
    slow = [{"num_timesteps": 10_000, "train_s": 400.0}, {"num_timesteps": 20_000, "train_s": 400.0}]  # 25 steps/s
    warming_up = [{"num_timesteps": 10_000, "train_s": 5.0}]  # before learning_starts: no updates, 2000 steps/s
    assert bench.steps_per_second([slow]) == pytest.approx(25.0)
    assert bench.steps_per_second([slow, warming_up]) == pytest.approx(30_000 / 805)  # not the mean of 25 and 2000
    assert np.isnan(bench.steps_per_second([]))


@pytest.mark.parametrize("method", ["sac_masked", "aerr_sac"])
def test_a_run_resumed_to_a_larger_budget_grows_its_buffer(tmp_path: Path, method: str) -> None:
    from sb3_aerr.bench.runs import load_checkpoint, save_checkpoint

    params: dict = {"learning_starts": 1000}
    if method == "aerr_sac":
        params["policy_kwargs"] = dict(latent_dim=8, lags=(1, 2), encoder_net_arch=(32,), net_arch=[32])
    spec = bench.RunSpec("Pendulum-P-v0", method, 0, 100, 100, 1, tmp_path, params=params)
    model = bench.build_model(spec, bench.make_env(spec, seed=0))
    assert model.replay_buffer.buffer_size == 20000  # the task's default budget
    model.learn(50)
    assert bench.grow_buffer(model, spec) is None  # the same budget: nothing to do
    larger = dataclasses.replace(spec, steps=30000)
    assert bench.grow_buffer(model, larger) == "replay buffer grown to 30000 steps"
    assert model.buffer_size == 30000 and model.replay_buffer.buffer_size == 30000
    assert model.replay_buffer.pos == 50 and not model.replay_buffer.full
    save_checkpoint(model, tmp_path)
    loaded = load_checkpoint(type(model), tmp_path, bench.make_env(spec, seed=0), "cpu")
    assert loaded.buffer_size == 30000 and loaded.replay_buffer.buffer_size == 30000
    assert loaded.replay_buffer.pos == 50
    loaded.learning_starts = 60
    loaded.learn(30, reset_num_timesteps=False)  # trains on the grown buffer (updates from step 60)
    assert loaded.replay_buffer.pos == 80 and loaded.num_timesteps == 80 and loaded._n_updates > 0
    save_checkpoint(loaded, tmp_path)  # and the next resume accepts the pair
    assert load_checkpoint(type(model), tmp_path, bench.make_env(spec, seed=0), "cpu").replay_buffer.pos == 80
    assert (
        bench.grow_buffer(loaded, dataclasses.replace(spec, steps=40000, params={**params, "buffer_size": 80})) is None
    )


def test_a_buffer_that_evicted_steps_keeps_its_size_on_resume(tmp_path: Path) -> None:
    spec = bench.RunSpec("Pendulum-P-v0", "sac_masked", 0, 100, 100, 1, tmp_path, params={"buffer_size": 80})
    model = bench.build_model(spec, bench.make_env(spec, seed=0))
    model.learn(100)  # the 80-row buffer wrapped to row 20
    larger = dataclasses.replace(spec, params={})
    assert (
        bench.grow_buffer(model, larger)
        == "replay buffer keeps its 80 steps (it has evicted 20 of the 100 steps taken)"
    )
    assert model.replay_buffer.buffer_size == 80 and model.replay_buffer.pos == 20
    # Wrapped exactly to row 0 after evicting: grown, its rows would not follow the steps, and the checkpoint
    # check of the next resume (row position = steps % size) would refuse the run.
    model.learn(60, reset_num_timesteps=False)
    assert model.replay_buffer.pos == 0 and model.replay_buffer.full
    assert (
        bench.grow_buffer(model, larger)
        == "replay buffer keeps its 80 steps (it has evicted 80 of the 160 steps taken)"
    )
    assert model.replay_buffer.buffer_size == 80


def test_end_to_end_resume_and_plot(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "pomdp"
    common = ["--tasks", "Pendulum-P-v0", "--seeds", "0", "--eval-freq", "100", "--eval-episodes", "1"]
    common += ["--out", str(out), "--tag", "tiny"]
    params = ["--params", "learning_starts:50", "batch_size:32", TINY_AERR]
    methods = ["--methods", "sac_masked", "aerr_sac"]
    bench.main([*common, *methods, "--steps", "200", *params])

    random_rows = _read(out / "Pendulum-P-v0" / "random.csv")
    assert len(random_rows) == bench.RANDOM_EPISODES
    assert {int(r["env_seed"]) for r in random_rows} == set(range(bench.RANDOM_SEED, bench.RANDOM_SEED + 20))
    runs = {m: out / "Pendulum-P-v0" / f"{m}+tiny" / "seed0" for m in ("sac_masked", "aerr_sac")}
    for method, directory in runs.items():
        rows = _read(directory / "evals.csv")
        assert [(r["target"], r["num_timesteps"]) for r in rows] == [("100", "100"), ("200", "200")]
        assert all(float(r["steps_per_s"]) > 0 and float(r["elapsed_s"]) > 0 for r in rows)
        for name in ("model.zip", "replay_buffer.pkl", "params.txt", "settings.txt"):
            assert (directory / name).is_file()
        aerr_columns = {k for k in rows[0] if k.startswith("aerr/")}
        if method == "aerr_sac":
            assert {"aerr/staleness", "aerr/latent_norm", "aerr/latent_norm_max"} <= aerr_columns
            assert all(np.isfinite(float(r["aerr/latent_norm"])) for r in rows)
            assert all(float(r["aerr/latent_norm_max"]) > float(r["aerr/latent_norm"]) for r in rows)
        else:
            assert not aerr_columns
    first = _read(runs["sac_masked"] / "evals.csv")

    # A row past the checkpoint (as an interruption could leave) is dropped on resume.
    with (runs["sac_masked"] / "evals.csv").open("a") as f:
        f.write("300,999,0.0,0.0,1,9.0,1.0,100.0\n")
    bench.main([*common, *methods, "--steps", "300", *params])
    rows = _read(runs["sac_masked"] / "evals.csv")
    assert [r["num_timesteps"] for r in rows] == ["100", "200", "300"]
    assert rows[:2] == first  # resumed from its checkpoint, not trained again
    assert "resumed at 200 steps" in capsys.readouterr().out

    with pytest.raises(SystemExit, match="started with --params"):
        bench.main([*common, "--methods", "sac_masked", "--steps", "300", "--params", "learning_starts:60"])

    bench.main([*common, "--plot", "--steps", "300"])
    summary = (out / "summary.md").read_text()
    assert "## Pendulum-P-v0" in summary and "score @ 300" in summary and "score @ 100" in summary
    assert "SAC, masked obs (no memory) [tiny]" in summary and "AERR-SAC (AERRPolicy) [tiny]" in summary
    assert "aerr/staleness" in summary and "pomdp-baselines publishes no figure for Pendulum-P-v0" in summary
    assert (out / "Pendulum-P-v0.png").stat().st_size > 0


def test_recurrent_ppo_run(tmp_path: Path) -> None:
    pytest.importorskip("sb3_contrib")
    spec = bench.RunSpec(
        "Pendulum-V-v0", "recurrent_ppo", 0, 100, 50, 1, tmp_path, tag="t", params={"n_steps": 64, "batch_size": 32}
    )
    bench.run_one(spec)
    rows = bench.read_rows(spec.directory / "evals.csv")
    # A rollout is 64 steps: the 50-step target ends at 64, the 100-step one at 128.
    assert [(int(r["target"]), int(r["num_timesteps"])) for r in rows] == [(50, 64), (100, 128)]
    assert not (spec.directory / "replay_buffer.pkl").exists()


def test_curve_styles_differ_for_many_methods() -> None:
    styles = [bench.curve_style(i) for i in range(40)]
    assert len(set(styles)) == 40  # every method of a figure looks different
    assert styles[:10] == [(i, "-") for i in range(10)]  # the first ten: plain colours, solid
    assert styles[10] == (0, "--")


class _Killed(Exception):
    """Stands for the process being killed."""


def _killed_on_call(monkeypatch: pytest.MonkeyPatch, name: str, call: int) -> None:
    """Make ``bench.<name>`` raise on its ``call``-th call (the first is 1), as a kill there would stop the run."""
    original, calls = getattr(bench, name), [0]

    def wrapped(*args, **kwargs):
        calls[0] += 1
        if calls[0] == call:
            raise _Killed(name)
        return original(*args, **kwargs)

    monkeypatch.setattr(bench, name, wrapped)


@pytest.mark.parametrize("name", ["write_rows", "save_checkpoint"])
def test_a_run_killed_at_the_end_of_a_chunk_trains_it_again(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, name: str
) -> None:
    # Killed while writing the second row, or after it and before the second checkpoint: either way the
    # resumed run starts from the first checkpoint and trains the second chunk again. The first case tells
    # the orders apart (checkpointing first left a checkpoint without its row, evaluated again on resume with
    # no training time: steps_per_s nan); the second checks that a row past the checkpoint is dropped.
    spec = bench.RunSpec("Pendulum-P-v0", "sac_masked", 0, 200, 100, 1, tmp_path, params={"learning_starts": 50})
    with monkeypatch.context() as patch:
        _killed_on_call(patch, name, 2)
        with pytest.raises(_Killed):
            bench.run_one(spec)
    assert bench.run_one(spec) == "Pendulum-P-v0 sac_masked seed 0: 200 steps"
    rows = bench.read_rows(spec.directory / "evals.csv")
    assert [(int(r["target"]), int(r["num_timesteps"])) for r in rows] == [(100, 100), (200, 200)]
    assert math.isfinite(rows[1]["steps_per_s"])  # the chunk was trained, not only evaluated again
