"""Tests of the RoombaDock environments (registry scan, determinism, rewards, limits, resources)."""

from __future__ import annotations

import math
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.preprocessing import is_image_space
from stable_baselines3.common.vec_env import SubprocVecEnv

import envs
from envs.roomba_dock import STATE_DIM, RoombaDockEnv, potential, reward_terms
from envs.scene import DOCKED_WALL_DISTANCE, ROBOT_RADIUS, sample_layout


def make_base(env_id: str = "RoombaDockState-v0", **kwargs: object) -> RoombaDockEnv:
    env = gym.make(env_id, **kwargs).unwrapped
    assert isinstance(env, RoombaDockEnv)
    return env


def test_registered_ids() -> None:
    assert set(envs.ENV_IDS) == {"RoombaDock-v0", "RoombaDock64-v0", "RoombaDockSparse-v0", "RoombaDockState-v0"}
    for env_id in envs.ENV_IDS:
        spec = gym.spec(env_id)
        assert spec.max_episode_steps == 500
        assert spec.entry_point == "envs.roomba_dock:RoombaDockEnv"


@pytest.mark.parametrize("env_id", envs.ENV_IDS)
def test_check_env(env_id: str) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the checkers must not warn either
        env = gym.make(env_id, render_mode="rgb_array")
        gym_check_env(env.unwrapped)
        env.close()
        env = gym.make(env_id)
        sb3_check_env(env)
        camera = env.unwrapped.obs_mode == "camera"  # type: ignore[attr-defined]
        assert is_image_space(env.observation_space) == camera
        env.close()


def test_spaces() -> None:
    cam = make_base("RoombaDock-v0")
    assert cam.observation_space == gym.spaces.Box(0, 255, (84, 84, 1), np.uint8)
    assert cam.action_space == gym.spaces.Box(-1, 1, (2,), np.float32)
    obs, _ = cam.reset(seed=0)
    assert obs.shape == (84, 84, 1) and obs.dtype == np.uint8
    cam.close()
    small = make_base("RoombaDock64-v0")
    assert small.reset(seed=0)[0].shape == (64, 64, 1)
    small.close()
    tiny = RoombaDockEnv(image_size=36)
    assert tiny.reset(seed=0)[0].shape == (36, 36, 1)
    tiny.close()
    state = make_base()
    obs, _ = state.reset(seed=0)
    assert obs.shape == (STATE_DIM,) and obs.dtype == np.float32
    state.close()


def _rollout(env: gym.Env, seed: int, n: int = 60) -> tuple[list[np.ndarray], list[float], list[dict]]:
    obs, info = env.reset(seed=seed)
    rng = np.random.default_rng(123)
    observations, rewards, infos = [obs], [], [info]
    for _ in range(n):
        obs, reward, terminated, truncated, info = env.step(rng.uniform(-1, 1, 2).astype(np.float32))
        observations.append(obs)
        rewards.append(float(reward))
        infos.append(info)
        if terminated or truncated:
            break
    return observations, rewards, infos


@pytest.mark.parametrize("env_id", ["RoombaDock-v0", "RoombaDockState-v0"])
def test_same_seed_same_episode(env_id: str) -> None:
    a, b = gym.make(env_id), gym.make(env_id)
    b.reset(seed=99)  # a different history must not matter
    b.step(np.ones(2, np.float32))
    obs_a, rew_a, info_a = _rollout(a, seed=7)
    obs_b, rew_b, info_b = _rollout(b, seed=7)
    assert len(obs_a) == len(obs_b)
    for x, y in zip(obs_a, obs_b, strict=True):
        np.testing.assert_array_equal(x, y)
    assert rew_a == rew_b
    assert [i["distance_to_dock"] for i in info_a] == [i["distance_to_dock"] for i in info_b]
    obs_c, _, _ = _rollout(a, seed=8)
    assert not np.array_equal(obs_a[0], obs_c[0])
    a.close()
    b.close()


def test_seed_fixes_layout() -> None:
    env = make_base()
    env.reset(seed=3)
    first = env.layout
    env.reset(seed=4)
    assert env.layout != first
    env.reset(seed=3)
    assert env.layout == first
    env.close()


def test_layout_properties() -> None:
    rng = np.random.default_rng(0)
    counts = []
    for _ in range(200):
        lay = sample_layout(rng)
        assert 3.0 <= lay.width <= 5.0 and 3.0 <= lay.depth <= 5.0
        grays = sorted(lay.wall_grays)
        assert min(b - a for a, b in zip(grays, grays[1:], strict=False)) >= 0.12 - 1e-9
        x, y, _ = lay.start_pose
        dx, dy, _ = lay.docked_pose()
        assert math.hypot(x - dx, y - dy) >= 1.0
        assert lay.distance_to_walls(x, y) > ROBOT_RADIUS
        assert lay.distance_to_walls(dx, dy) == pytest.approx(DOCKED_WALL_DISTANCE)
        for ob in lay.obstacles:
            assert math.hypot(x - ob.x, y - ob.y) > ob.bounding_radius + ROBOT_RADIUS
        counts.append(len(lay.obstacles))
    assert min(counts) == 0 and max(counts) == 6


def test_time_limit_truncates_at_500() -> None:
    env = gym.make("RoombaDockState-v0")
    env.reset(seed=0)
    steps, terminated, truncated = 0, False, False
    while not (terminated or truncated):
        _, _, terminated, truncated, info = env.step(np.zeros(2, np.float32))  # standing still never docks
        steps += 1
    assert steps == 500 and truncated and not terminated
    assert not info["is_success"] and "time_to_dock" not in info
    assert info["sim_time"] == pytest.approx(50.0)
    env.close()


def test_docking_terminates_with_success() -> None:
    env = make_base()
    env.reset(seed=1)
    env.reset(seed=1, options={"robot_pose": env.dock_frame_to_world(-0.15, 0.03, 0.4)})
    for step in range(1, 40):  # noqa: B007 - step is used after the loop
        _, reward, terminated, truncated, info = env.step(np.zeros(2, np.float32))  # the dock's guidance pulls in
        if terminated:
            break
    assert terminated and not truncated
    assert info["is_success"] is True
    assert info["time_to_dock"] == pytest.approx(0.1 * step)
    assert info["distance_to_dock"] <= 0.05 and abs(info["heading_error"]) <= math.radians(20)
    assert info["reward_terms"]["success"] == 10.0
    assert float(reward) == pytest.approx(sum(info["reward_terms"].values()))
    env.close()


def test_no_guidance_outside_funnel_or_when_off() -> None:
    env = make_base()
    env.reset(seed=1, options={"robot_pose": (0.0, 0.0, 0.0)})
    env.set_robot_pose(*env.dock_frame_to_world(-0.15, 0.0, math.radians(60)))  # outside the 45 degree funnel
    before = env.robot_pose
    env.step(np.zeros(2, np.float32))
    assert env.robot_pose == pytest.approx(before, abs=1e-9)
    off = make_base(dock_guidance=False)
    off.reset(seed=1)
    off.set_robot_pose(*off.dock_frame_to_world(-0.15, 0.0, 0.0))
    before = off.robot_pose
    off.step(np.zeros(2, np.float32))
    assert off.robot_pose == pytest.approx(before, abs=1e-9)
    env.close()
    off.close()


def test_reward_terms_function() -> None:
    t = reward_terms(-1.0, -0.9, False, True, "shaped", 0.99, 0.01, 10.0, 0.02)
    assert t == pytest.approx({"step": -0.01, "success": 0.0, "progress": 0.99 * -0.9 + 1.0, "contact": -0.02})
    t = reward_terms(-0.04, -0.01, True, False, "shaped")
    assert t == pytest.approx({"step": -0.05, "success": 10.0, "progress": 0.04, "contact": 0.0})
    t = reward_terms(-1.0, -0.9, False, True, "sparse")
    assert t == {"step": -0.05, "success": 0.0, "progress": 0.0, "contact": 0.0}
    assert potential(0.5, 0.3) == pytest.approx(-10.0 * (0.5 + 0.3 * 0.5 * 0.3))
    assert potential(2.0, 3.0) == pytest.approx(-20.0)
    assert potential(0.0, -0.2, heading_weight=1.0, scale=1.0) == pytest.approx(-0.2)


def test_rewards_on_constructed_poses() -> None:
    env = make_base(max_obstacles=0, gamma=0.99)
    env.reset(seed=2)
    x0, y0, e0 = -0.6, 0.1, 0.3
    env.set_robot_pose(*env.dock_frame_to_world(x0, y0, e0))
    d0 = math.hypot(x0, y0)
    phi0 = -10.0 * (d0 + 0.3 * (1 - d0 / 1.0) * e0)
    # Standing still: only the discounting of the potential and the step cost.
    obs, reward, _, _, info = env.step(np.zeros(2, np.float32))
    assert info["reward_terms"]["progress"] == pytest.approx(0.99 * phi0 - phi0, abs=1e-9)
    assert float(reward) == pytest.approx(-0.05 + 0.99 * phi0 - phi0, abs=1e-9)
    assert info["distance_to_dock"] == pytest.approx(d0, abs=1e-9)
    # Full speed ahead for 0.1 s: 3 cm along the heading, which is e0 off the dock axis.
    _, reward, _, _, info = env.step(np.array([1.0, 0.0], np.float32))
    x1, y1 = x0 + 0.03 * math.cos(e0), y0 + 0.03 * math.sin(e0)
    d1 = math.hypot(x1, y1)
    phi1 = -10.0 * (d1 + 0.3 * (1 - d1 / 1.0) * e0)
    assert info["distance_to_dock"] == pytest.approx(d1, abs=1e-6)
    assert info["reward_terms"]["progress"] == pytest.approx(0.99 * phi1 - phi0, abs=1e-5)
    assert float(reward) == pytest.approx(-0.05 + 0.99 * phi1 - phi0, abs=1e-5)
    # State observation of the constructed pose (dock frame, heading error, distance, bearing).
    bearing = math.atan2(-y1, -x1) - e0
    expected = [x1, y1, math.cos(e0), math.sin(e0), d1, math.cos(bearing), math.sin(bearing)]
    np.testing.assert_allclose(env._observation(d1, e0)[:7], expected, atol=1e-5)
    # Turning at full rate: 0.15 rad in 0.1 s.
    _, _, _, _, info = env.step(np.array([0.0, 1.0], np.float32))
    assert info["heading_error"] == pytest.approx(e0 + 0.15, abs=1e-6)
    # Reversing at full rate: 1 cm back.
    before = env.robot_pose
    env.step(np.array([-1.0, 0.0], np.float32))
    assert math.dist(before[:2], env.robot_pose[:2]) == pytest.approx(0.01, abs=1e-6)
    env.close()


def test_default_shaping_telescopes() -> None:
    env = make_base(max_obstacles=0)
    assert env.gamma == 1.0
    env.reset(seed=2)
    env.set_robot_pose(*env.dock_frame_to_world(-0.8, 0.0, 0.0))
    phi0 = env._phi
    _, reward, _, _, info = env.step(np.zeros(2, np.float32))
    assert info["reward_terms"]["progress"] == 0.0 and float(reward) == pytest.approx(-0.05)
    total = 0.0
    for _ in range(10):  # straight at the dock, 3 cm a step, outside the guidance funnel
        _, _, _, _, info = env.step(np.array([1.0, 0.0], np.float32))
        total += info["reward_terms"]["progress"]
    assert total == pytest.approx(env._phi - phi0) and total == pytest.approx(10.0 * 0.3, abs=1e-5)
    env.close()


def test_sparse_reward_and_contact_cost() -> None:
    sparse = make_base(reward_mode="sparse", max_obstacles=0)
    sparse.reset(seed=2)
    _, reward, _, _, _ = sparse.step(np.array([1.0, 0.0], np.float32))
    assert float(reward) == pytest.approx(-0.05)
    sparse.close()
    env = make_base(max_obstacles=0, gamma=0.99)
    env.reset(seed=2)
    half = env.layout.width / 2
    # Facing the +x wall, 1 cm from it, well away from the dock.
    env.set_robot_pose(half - ROBOT_RADIUS - 0.01, 0.0, 0.0)
    if math.dist(env.robot_pose[:2], env.docked_pose[:2]) < 0.6:
        env.set_robot_pose(-half + ROBOT_RADIUS + 0.01, 0.0, math.pi)
    phi0 = env._phi
    _, reward, _, _, info = env.step(np.array([1.0, 0.0], np.float32))
    assert info["in_contact"] and info["collisions"] == 1
    assert info["reward_terms"]["contact"] == pytest.approx(-0.1)
    terms = info["reward_terms"]
    assert float(reward) == pytest.approx(-0.05 - 0.1 + terms["progress"])
    assert terms["progress"] == pytest.approx(0.99 * env._phi - phi0)
    # The wall blocks: the robot moved less than 3 cm and did not leave the room.
    assert env.layout.distance_to_walls(*env.robot_pose[:2]) >= ROBOT_RADIUS - 0.01
    env.step(np.array([1.0, 0.0], np.float32))  # still pushing: the same collision
    _, _, _, _, info = env.step(np.array([-1.0, 0.0], np.float32))
    env.step(np.array([-1.0, 0.0], np.float32))
    _, _, _, _, info = env.step(np.array([1.0, 0.0], np.float32))
    _, _, _, _, info = env.step(np.array([1.0, 0.0], np.float32))
    assert info["collisions"] == 2
    env.close()


def test_info_keys() -> None:
    env = gym.make("RoombaDockState-v0")
    _, info = env.reset(seed=0)
    keys = {"is_success", "distance_to_dock", "heading_error", "dock_bearing", "dock_in_view", "sim_time"}
    keys |= {"collisions", "in_contact"}
    assert keys <= set(info) and info["is_success"] is False and info["sim_time"] == 0.0
    _, _, _, _, info = env.step(env.action_space.sample())
    assert keys | {"reward_terms"} <= set(info) and "time_to_dock" not in info
    assert info["sim_time"] == pytest.approx(0.1)
    env.close()


@pytest.mark.parametrize(
    ("x", "y", "heading", "bearing", "in_view"),
    [
        (-1.0, 0.0, 0.0, 0.0, True),  # in front of the dock, facing it
        (-1.0, 0.0, math.pi, -math.pi, False),  # facing away
        (-1.0, 0.0, math.radians(30), math.radians(-30), True),  # inside the 37.5 degree half field of view
        (-1.0, 0.0, math.radians(-45), math.radians(45), False),  # outside it
        (0.0, -1.0, 0.0, math.pi / 2, False),  # beside the docked pose: the dock is to the left
    ],
)
def test_dock_bearing_in_info(x: float, y: float, heading: float, bearing: float, in_view: bool) -> None:
    env = make_base("RoombaDock-v0", max_obstacles=0)
    env.reset(seed=0)
    env.set_robot_pose(*env.dock_frame_to_world(x, y, heading))
    info = env._info(*env._dock_error(), False)
    assert math.isclose(math.cos(info["dock_bearing"]), math.cos(bearing), abs_tol=1e-6)
    assert math.isclose(math.sin(info["dock_bearing"]), math.sin(bearing), abs_tol=1e-6)
    assert info["dock_in_view"] is in_view
    env.close()


def test_dock_visible_in_camera() -> None:
    env = make_base("RoombaDock-v0", max_obstacles=0)
    for seed in range(3):
        env.reset(seed=seed)
        env.set_robot_pose(*env.dock_frame_to_world(-2.3, 0.0, 0.0))  # across the room, facing the dock
        img = env._observation(2.3, 0.0)[:, :, 0].astype(int)
        centre = img[:, 38:46]
        assert centre.min() < 40, "the dark dock should show in the middle"
        assert centre.max() > 180, "the bright stripe should show in the middle"
        # Facing away, the middle shows no dock.
        env.set_robot_pose(*env.dock_frame_to_world(-2.3, 0.0, math.pi))
        away = env._observation(2.3, math.pi)[:, :, 0].astype(int)[:, 38:46]
        assert away.min() >= 40 or away.max() <= 180
    env.close()


def test_render_rgb_array() -> None:
    env = gym.make("RoombaDockState-v0", render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert isinstance(frame, np.ndarray) and frame.shape == (256, 512, 3) and frame.dtype == np.uint8
    assert frame.std() > 10
    env.close()
    quiet = make_base()
    quiet.reset(seed=0)
    with pytest.warns(UserWarning, match="render_mode"):
        assert quiet.render() is None
    quiet.close()


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"image_size": 35}, "image_size"),
        ({"image_size": 84.0}, "image_size"),
        ({"min_obstacles": -1}, "min_obstacles"),
        ({"max_obstacles": -2}, "max_obstacles"),
        ({"min_obstacles": 3, "max_obstacles": 2}, "max_obstacles"),
        ({"reward_mode": "dense"}, "reward_mode"),
        ({"obs_mode": "rgb"}, "obs_mode"),
        ({"render_mode": "human"}, "render_mode"),
        ({"max_room_size": 2.5}, "max_room_size"),
        ({"gamma": 1.5}, "gamma"),
        ({"success_distance": 0.0}, "success_distance"),
        ({"step_cost": -1.0}, "step_cost"),
    ],
)
def test_bad_kwargs(kwargs: dict, name: str) -> None:
    with pytest.raises(ValueError, match=name):
        RoombaDockEnv(**kwargs)


def test_reset_options_are_checked() -> None:
    env = make_base()
    env.reset(seed=0, options={"robot_pose": (0.0, 0.0, 0.5)})
    assert env.robot_pose[:2] == pytest.approx((0.0, 0.0), abs=1e-9)
    cases = {
        "unknown reset options \\['pose'\\]": {"pose": (0.0, 0.0, 0.0)},
        "must be three finite numbers": {"robot_pose": (math.nan, 0.0, 0.0)},
        "three finite numbers \\(x, y, yaw\\), got \\(0.0, 0.0\\)": {"robot_pose": (0.0, 0.0)},
        "is outside this room": {"robot_pose": (100.0, 0.0, 0.0)},
    }
    layout = env.layout
    for message, options in cases.items():
        with pytest.raises(ValueError, match=message):
            env.reset(seed=0, options=options)
        assert env.layout is layout  # refused before the room was rebuilt
    env.close()


def test_the_env_refuses_to_be_copied_or_pickled() -> None:
    # A copy would drive the same PyBullet client, and its garbage collection disconnect the original's.
    import copy
    import pickle

    env = make_base()
    for duplicate in (copy.deepcopy, pickle.dumps):
        with pytest.raises(TypeError, match="cannot be pickled or copied: make the env in each process"):
            duplicate(env)
    env.reset(seed=0)  # still connected
    env.close()


def test_close_idempotent() -> None:
    env = gym.make("RoombaDock-v0")
    env.reset(seed=0)
    env.close()
    env.close()
    assert env.unwrapped._scene.client == -1  # type: ignore[attr-defined]
    for call in (lambda: env.unwrapped.reset(seed=0), lambda: env.unwrapped.step(np.zeros(2))):
        with pytest.raises(RuntimeError, match="the env is closed"):
            call()


def test_bad_actions_are_refused_and_large_ones_clipped() -> None:
    env = RoombaDockEnv(obs_mode="state")
    env.reset(seed=0)
    wrong_shapes = ([0.0, 0.0, 0.0], [0.0], [[0.0, 0.0]], [[0.0], [0.0]])  # (1, 2) and (2, 1) are not reshaped
    for action, message in [([np.nan, 0.0], "NaN"), *((a, r"shape \(2,\)") for a in wrong_shapes)]:
        with pytest.raises(ValueError, match=message):
            env.step(np.array(action))
    twin = RoombaDockEnv(obs_mode="state")
    twin.reset(seed=0)
    clipped, *_ = env.step(np.array([5.0, -np.inf]))
    reference, *_ = twin.step(np.array([1.0, -1.0]))
    np.testing.assert_array_equal(clipped, reference)
    env.close()
    twin.close()


def test_state_bounds_hold_large_rooms() -> None:
    env = RoombaDockEnv(obs_mode="state", min_room_size=8.0, max_room_size=9.0)
    assert env.observation_space.high[0] == 9.5 and env.observation_space.high[4] > 9.0 * np.sqrt(2)
    for seed in range(10):
        obs, info = env.reset(seed=seed)
        assert env.observation_space.contains(obs)
        assert obs[4] == pytest.approx(info["distance_to_dock"], abs=1e-4)  # not clipped at the old 8 m
    env.close()
    default = RoombaDockEnv(obs_mode="state")
    assert (default.observation_space.high[0], default.observation_space.high[4]) == (6.0, 8.0)  # unchanged
    default.close()


def _rss_mb() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * 4096 / 2**20


def test_memory_bounded_over_200_envs() -> None:
    rss = []
    for i in range(200):
        env = gym.make("RoombaDock-v0")
        env.reset(seed=i)
        env.step(env.action_space.sample())
        env.close()
        rss.append(_rss_mb())
    growth = rss[-1] - rss[49]
    assert growth < 20.0, f"RSS grew {growth:.1f} MB between env 50 and env 200"


@pytest.mark.parametrize("start_method", ["fork", "forkserver"])
def test_subproc_vec_env(start_method: str) -> None:
    vec = make_vec_env(
        "envs:RoombaDock-v0", n_envs=2, seed=5, vec_env_cls=SubprocVecEnv, vec_env_kwargs={"start_method": start_method}
    )
    obs = vec.reset()
    assert obs.shape == (2, 84, 84, 1) and obs.dtype == np.uint8
    assert not np.array_equal(obs[0], obs[1])  # seeds 5 and 6
    for _ in range(5):
        obs, rewards, dones, infos = vec.step(np.zeros((2, 2), np.float32))
    assert rewards.shape == (2,) and len(infos) == 2 and "distance_to_dock" in infos[0]
    # Same seed, same first observation as in this process.
    local = gym.make("RoombaDock-v0")
    np.testing.assert_array_equal(vec.env_method("reset", seed=5)[0][0], local.reset(seed=5)[0])
    local.close()
    vec.close()


@pytest.mark.slow
def test_state_sac_learns_to_dock() -> None:
    """Stock SAC("MlpPolicy") on the state variant docks in >= 80% of 10 evaluation episodes within 30k steps."""
    from sb3_aerr.bench.env import learn_state_curve

    rows = learn_state_curve(total_steps=30_000, eval_every=5_000, n_eval=10, seed=0, csv_path=None, verbose=False)
    assert max(r["success_rate"] for r in rows[-2:]) >= 0.8, rows
