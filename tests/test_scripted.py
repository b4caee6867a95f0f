"""Tests of the reference controllers and their evaluation."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import envs  # noqa: F401 - registers the ids
from envs.roomba_dock import RoombaDockEnv
from envs.scene import ROBOT_RADIUS
from envs.scripted import (
    PolicyController,
    RandomController,
    ScriptedDockingController,
    evaluate_controller,
    free_space_grid,
    plan_path,
    scripted_frames,
)


def test_scripted_controller_docks() -> None:
    res = evaluate_controller("RoombaDockState-v0", ScriptedDockingController(), n_episodes=40, seed=0)
    assert res["success_rate"] >= 0.95, res
    assert 2.0 < res["mean_time_to_dock"] < 30.0, res
    assert res["n_episodes"] == 40


def test_scripted_controller_docks_camera_env() -> None:
    env = gym.make("RoombaDock-v0")
    res = evaluate_controller(env, ScriptedDockingController(), n_episodes=3, seed=100)
    assert res["success_rate"] == 1.0, res
    env.close()


def test_random_controller_does_not_dock() -> None:
    res = evaluate_controller("RoombaDockState-v0", RandomController(0), n_episodes=5, seed=0)
    assert res["success_rate"] == 0.0
    assert math.isnan(res["mean_time_to_dock"])
    assert res["mean_episode_steps"] == 500.0


def test_evaluation_is_seeded() -> None:
    a = evaluate_controller("RoombaDockState-v0", ScriptedDockingController(), n_episodes=3, seed=11)
    b = evaluate_controller("RoombaDockState-v0", ScriptedDockingController(), n_episodes=3, seed=11)
    assert a == b


def test_planned_path_is_free_and_connected() -> None:
    env = gym.make("RoombaDockState-v0", min_obstacles=6).unwrapped
    assert isinstance(env, RoombaDockEnv)
    for seed in range(5):
        env.reset(seed=seed)
        free, xs, ys = free_space_grid(env.layout, 0.05, 0.06)
        assert free.any() and not free.all()
        ctrl = ScriptedDockingController()
        ctrl.reset(env)
        assert len(ctrl.path) > 2
        for (ax, ay), (bx, by) in zip(ctrl.path[1:-2], ctrl.path[2:-1], strict=True):
            assert math.hypot(bx - ax, by - ay) <= 0.05 * math.sqrt(2) + 1e-9
        for px, py in ctrl.path[1:-1]:
            assert env.layout.distance_to_walls(px, py) > ROBOT_RADIUS
            for ob in env.layout.obstacles:
                assert math.hypot(px - ob.x, py - ob.y) > ROBOT_RADIUS + min(ob.size)
    env.close()


def test_plan_path_unreachable() -> None:
    free = np.ones((10, 10), dtype=bool)
    free[5, :] = False
    assert plan_path(free, (0, 0), (9, 9)) == [(0, 0)]
    path = plan_path(np.ones((10, 10), dtype=bool), (0, 0), (9, 9))
    assert len(path) == 10 and path[0] == (0, 0) and path[-1] == (9, 9)


def test_policy_controller_passes_state() -> None:
    class Recurrent:
        def __init__(self) -> None:
            self.calls: list[tuple[object, bool]] = []

        def predict(self, obs, state=None, episode_start=None, deterministic=False):  # noqa: ANN001, ANN202
            self.calls.append((state, bool(episode_start[0])))
            return np.array([0.0, 0.5], np.float32), (0 if state is None else state + 1)

    model = Recurrent()
    res = evaluate_controller("RoombaDockState-v0", PolicyController(model), n_episodes=2, seed=0)
    assert res["success_rate"] == 0.0
    assert model.calls[0] == (None, True) and model.calls[1] == (0, False) and model.calls[2] == (1, False)
    assert model.calls[500] == (None, True)  # reset at the second episode
    assert len(model.calls) == 1000


def test_bad_arguments() -> None:
    with pytest.raises(ValueError, match="n_episodes"):
        evaluate_controller("RoombaDockState-v0", RandomController(0), n_episodes=0)
    with pytest.raises(ValueError, match="lookahead"):
        ScriptedDockingController(lookahead=0.0)
    with pytest.raises(ValueError, match="needs a RoombaDockEnv, got PendulumEnv"):
        evaluate_controller("Pendulum-v1", RandomController(0), n_episodes=1)
    bare = RoombaDockEnv(obs_mode="state")
    with pytest.raises(ValueError, match="env_kwargs apply to an env id"):
        evaluate_controller(bare, RandomController(0), n_episodes=1, env_kwargs={"image_size": 64})
    # A bare env has no time limit: max_steps ends the episodes a controller that never docks would not.
    result = evaluate_controller(bare, RandomController(0), n_episodes=2, max_steps=30)
    assert result["mean_episode_steps"] == 30.0 and result["success_rate"] == 0.0
    bare.close()
    # By default an env's own time limit, not 500 (a longer one is kept, a shorter one ends the episodes).
    limited = evaluate_controller(
        "RoombaDockState-v0", RandomController(0), n_episodes=1, env_kwargs={"max_episode_steps": 40}
    )
    assert limited["mean_episode_steps"] == 40.0


def test_the_scripted_controller_refuses_a_room_it_did_not_plan() -> None:
    env = gym.make("RoombaDockState-v0")
    base = env.unwrapped
    controller = ScriptedDockingController()
    obs, _ = env.reset(seed=4)
    with pytest.raises(RuntimeError, match=r"call reset\(env\) after each env.reset\(\)"):
        controller.act(obs, base)  # no path planned yet
    controller.reset(base)
    controller.act(obs, base)
    obs, _ = env.reset(seed=5)  # a new room, the old path
    with pytest.raises(RuntimeError, match="call reset"):
        controller.act(obs, base)
    env.close()


def test_scripted_frames_strip() -> None:
    strip = scripted_frames(seed=0, every=10, max_frames=8)
    assert strip.shape == (84, 8 * 84) and strip.dtype == np.uint8
    assert strip.std() > 10
