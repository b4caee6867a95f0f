"""Reference controllers for ``RoombaDock`` and their evaluation.

- :class:`ScriptedDockingController` is privileged: it reads the true room, obstacles and pose from the
  env (not the observation), plans a grid path to a point in front of the dock and follows it, then
  drives straight in. It is a reference for what is achievable, not a learner.
- :class:`RandomController` draws uniform random actions, the floor.

:func:`evaluate_controller` runs either over seeded episodes and reports success rate and mean time to
dock. ``python -m envs.scripted`` prints both references; ``--frames strip.png`` also writes camera
frames of one scripted episode.
"""

from __future__ import annotations

import argparse
import heapq
import math
from typing import Any, Protocol

import gymnasium as gym
import numpy as np

from envs.roomba_dock import V_MAX, W_MAX, RoombaDockEnv
from envs.scene import DOCK_DEPTH, DOCK_WIDTH, ROBOT_RADIUS, RoomLayout, wrap_angle


class Controller(Protocol):
    """What :func:`evaluate_controller` drives: ``reset`` after each ``env.reset``, then ``act`` each step."""

    def reset(self, env: RoombaDockEnv) -> None:
        """Prepare for a new episode of ``env`` (the unwrapped env, already reset)."""

    def act(self, obs: np.ndarray, env: RoombaDockEnv) -> np.ndarray:
        """Return an action in ``[-1, 1]^2`` for ``obs``."""


class RandomController:
    """Uniform random actions in ``[-1, 1]^2``.

    :param seed: seed of the action generator
    """

    def __init__(self, seed: int | None = None) -> None:
        self.rng = np.random.default_rng(seed)

    def reset(self, env: RoombaDockEnv) -> None:
        """Nothing to prepare.

        :param env: the unwrapped env
        """

    def act(self, obs: np.ndarray, env: RoombaDockEnv) -> np.ndarray:
        """A uniform random action.

        :param obs: ignored
        :param env: ignored
        :return: the action
        """
        return self.rng.uniform(-1.0, 1.0, size=2).astype(np.float32)


class PolicyController:
    """Adapter for anything with SB3's ``predict(obs, state, episode_start, deterministic)`` (recurrent or not).

    :param model: an SB3 model or policy
    :param deterministic: whether to act deterministically
    """

    def __init__(self, model: Any, deterministic: bool = True) -> None:
        self.model = model
        self.deterministic = deterministic
        self._state: Any = None
        self._start = True

    def reset(self, env: RoombaDockEnv) -> None:
        """Forget the recurrent state.

        :param env: the unwrapped env
        """
        self._state = None
        self._start = True

    def act(self, obs: np.ndarray, env: RoombaDockEnv) -> np.ndarray:
        """The model's action for ``obs``.

        :param obs: the observation
        :param env: ignored
        :return: the action
        """
        action, self._state = self.model.predict(
            obs, state=self._state, episode_start=np.array([self._start]), deterministic=self.deterministic
        )
        self._start = False
        return np.asarray(action, dtype=np.float32)


def free_space_grid(
    layout: RoomLayout, resolution: float, clearance: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Cells where the robot centre keeps ``clearance`` from walls, obstacles and the dock block.

    :param layout: the room
    :param resolution: cell side (m)
    :param clearance: free distance kept beyond the robot's radius (m)
    :return: ``(free, xs, ys)``: boolean grid ``[len(xs), len(ys)]`` and the cell centre coordinates
    """
    xs = np.arange(-layout.width / 2 + resolution / 2, layout.width / 2, resolution)
    ys = np.arange(-layout.depth / 2 + resolution / 2, layout.depth / 2, resolution)
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    inflate = ROBOT_RADIUS + clearance
    free = (np.abs(gx) <= layout.width / 2 - inflate) & (np.abs(gy) <= layout.depth / 2 - inflate)

    def rectangle_distance(cx: float, cy: float, yaw: float, hx: float, hy: float) -> np.ndarray:
        c, s = math.cos(yaw), math.sin(yaw)
        lx = c * (gx - cx) + s * (gy - cy)
        ly = -s * (gx - cx) + c * (gy - cy)
        return np.hypot(np.maximum(np.abs(lx) - hx, 0.0), np.maximum(np.abs(ly) - hy, 0.0))

    for ob in layout.obstacles:
        if ob.kind == "box":
            dist = rectangle_distance(ob.x, ob.y, ob.yaw, ob.size[0], ob.size[1])
        else:
            dist = np.hypot(gx - ob.x, gy - ob.y) - ob.size[0]
        free &= dist > inflate
    nx, ny = layout.wall_normal()
    cx, cy = layout.dock_center()
    dock_yaw = math.atan2(ny, nx)
    dist = rectangle_distance(
        cx - nx * DOCK_DEPTH / 2, cy - ny * DOCK_DEPTH / 2, dock_yaw, DOCK_DEPTH / 2, DOCK_WIDTH / 2
    )
    free &= dist > inflate
    return free, xs, ys


def plan_path(free: np.ndarray, start: tuple[int, int], goal: tuple[int, int]) -> list[tuple[int, int]]:
    """Shortest 8-connected path on a grid by Dijkstra's algorithm (from the nearest free cells).

    :param free: boolean grid of free cells
    :param start: start cell
    :param goal: goal cell
    :return: cells from start to goal; ``[start]`` if the goal cannot be reached
    """

    def nearest_free(cell: tuple[int, int]) -> tuple[int, int]:
        if free[cell]:
            return cell
        idx = np.argwhere(free)
        if len(idx) == 0:
            return cell
        k = int(np.argmin(((idx - np.array(cell)) ** 2).sum(axis=1)))
        return int(idx[k, 0]), int(idx[k, 1])

    start, goal = nearest_free(start), nearest_free(goal)
    nx, ny = free.shape
    dist = {start: 0.0}
    parent: dict[tuple[int, int], tuple[int, int]] = {}
    heap = [(0.0, start)]
    steps = [(1, 0, 1.0), (-1, 0, 1.0), (0, 1, 1.0), (0, -1, 1.0)]
    steps += [(dx, dy, math.sqrt(2.0)) for dx in (-1, 1) for dy in (-1, 1)]
    while heap:
        d, cell = heapq.heappop(heap)
        if cell == goal:
            break
        if d > dist[cell]:
            continue
        for dx, dy, w in steps:
            n = (cell[0] + dx, cell[1] + dy)
            if 0 <= n[0] < nx and 0 <= n[1] < ny and free[n] and d + w < dist.get(n, math.inf):
                dist[n] = d + w
                parent[n] = cell
                heapq.heappush(heap, (d + w, n))
    if goal not in dist:
        return [start]
    path = [goal]
    while path[-1] != start:
        path.append(parent[path[-1]])
    return path[::-1]


class ScriptedDockingController:
    """Privileged docking controller: grid path to a point in front of the dock, then straight in.

    At ``reset`` it plans on a grid of the true room (robot inflated by ``clearance``) to the point
    ``approach_distance`` in front of the docked pose; ``act`` follows the path with a pursuit point
    ``lookahead`` ahead, turning in place when the bearing is off by more than 40 degrees, then drives
    along the dock's axis and lets the dock's guidance finish.

    :param resolution: planning grid cell (m)
    :param clearance: free distance kept beyond the robot's radius when planning (m)
    :param lookahead: distance of the pursuit point along the path (m)
    :param approach_distance: distance in front of the docked pose where the final approach starts (m)
    """

    def __init__(
        self,
        resolution: float = 0.05,
        clearance: float = 0.06,
        lookahead: float = 0.3,
        approach_distance: float = 0.5,
    ) -> None:
        if resolution <= 0:
            raise ValueError(f"resolution must be positive, got {resolution!r}")
        if clearance < 0:
            raise ValueError(f"clearance must be non-negative, got {clearance!r}")
        if lookahead <= 0:
            raise ValueError(f"lookahead must be positive, got {lookahead!r}")
        if approach_distance <= 0:
            raise ValueError(f"approach_distance must be positive, got {approach_distance!r}")
        self.resolution = resolution
        self.clearance = clearance
        self.lookahead = lookahead
        self.approach_distance = approach_distance
        self.path: list[tuple[float, float]] = []
        self._index = 0
        self._final = False
        self._layout: Any = None  # the room the path was planned in

    def reset(self, env: RoombaDockEnv) -> None:
        """Plan the path of the new episode.

        :param env: the unwrapped env, already reset
        """
        layout = env.layout
        self._layout = layout  # act() checks that the env is still in this episode's room
        free, xs, ys = free_space_grid(layout, self.resolution, self.clearance)
        gx, gy, _ = env.dock_frame_to_world(-self.approach_distance, 0.0, 0.0)
        x, y, _ = env.robot_pose

        def cell(px: float, py: float) -> tuple[int, int]:
            i = round((px - xs[0]) / self.resolution)
            j = round((py - ys[0]) / self.resolution)
            return min(max(i, 0), len(xs) - 1), min(max(j, 0), len(ys) - 1)

        cells = plan_path(free, cell(x, y), cell(gx, gy))
        self.path = [(float(xs[i]), float(ys[j])) for i, j in cells] + [(gx, gy)]
        self._index = 0
        self._final = False

    def _steer(self, env: RoombaDockEnv, tx: float, ty: float, max_speed: float) -> np.ndarray:
        x, y, yaw = env.robot_pose
        err = wrap_angle(math.atan2(ty - y, tx - x) - yaw)
        turn = float(np.clip(3.0 * err / W_MAX, -1.0, 1.0))
        speed = 0.0 if abs(err) > math.radians(40) else max_speed * math.cos(err)
        return np.array([speed / V_MAX, turn], dtype=np.float32)

    def act(self, obs: np.ndarray, env: RoombaDockEnv) -> np.ndarray:
        """The action for the current true pose (``obs`` is not used).

        :param obs: ignored
        :param env: the unwrapped env
        :return: the action
        :raises RuntimeError: before :meth:`reset`, or in a room :meth:`reset` did not plan for
        """
        if self._layout is None or env.layout is not self._layout:
            raise RuntimeError("ScriptedDockingController: call reset(env) after each env.reset(), before act()")
        x, y, yaw = env.robot_pose
        if not self._final:
            # Advance the pursuit point along the path.
            while self._index < len(self.path) - 1 and math.dist(self.path[self._index], (x, y)) < self.lookahead:
                self._index += 1
            if self._index == len(self.path) - 1 and math.dist(self.path[-1], (x, y)) < 0.1:
                self._final = True
            else:
                tx, ty = self.path[self._index]
                return self._steer(env, tx, ty, V_MAX)
        # Final approach along the dock axis: aim at a point on the axis 0.2 m ahead of the robot's projection.
        dx, dy, dyaw = env.docked_pose
        c, s = math.cos(dyaw), math.sin(dyaw)
        along = c * (x - dx) + s * (y - dy)  # negative in front of the dock
        if along > -0.12:
            # Close in: face the docked heading and creep; the dock's guidance pulls the robot in.
            err = wrap_angle(dyaw - yaw)
            return np.array(
                [0.3 if abs(err) < math.radians(30) else 0.0, np.clip(3.0 * err / W_MAX, -1, 1)], np.float32
            )
        aim = min(along + 0.2, 0.0)
        return self._steer(env, dx + c * aim, dy + s * aim, 0.2 if along > -0.3 else V_MAX)


def evaluate_controller(
    env_id_or_env: str | gym.Env,
    controller: Controller,
    n_episodes: int = 20,
    seed: int = 0,
    env_kwargs: dict[str, Any] | None = None,
    max_steps: int | None = None,
) -> dict[str, float]:
    """Run ``controller`` for ``n_episodes`` seeded episodes (episode ``i`` resets with ``seed + i``).

    :param env_id_or_env: a registered id (made with ``gym.make``, so with its time limit) or an env
    :param controller: the controller
    :param n_episodes: number of episodes
    :param seed: seed of the first episode
    :param env_kwargs: keyword arguments for ``gym.make`` when an id is given
    :param max_steps: end an episode after this many steps; ``None``: the env's own time limit
        (``env.spec.max_episode_steps``), else 500, the registered ids' (a bare ``RoombaDockEnv`` has none, and a
        controller that never docks would run forever)
    :return: ``success_rate``, ``mean_time_to_dock`` (s, over docked episodes; NaN if none),
        ``mean_episode_steps``, ``mean_return``, ``mean_collisions`` and ``n_episodes``
    """
    if n_episodes < 1:
        raise ValueError(f"n_episodes must be at least 1, got {n_episodes!r}")
    if max_steps is not None and max_steps < 1:
        raise ValueError(f"max_steps must be at least 1, got {max_steps!r}")
    own = isinstance(env_id_or_env, str)
    if env_kwargs and not own:
        raise ValueError("env_kwargs apply to an env id; an env passed in is used as it is")
    env = gym.make(env_id_or_env, **(env_kwargs or {})) if isinstance(env_id_or_env, str) else env_id_or_env
    successes, times, lengths, returns, collisions = 0, [], [], [], []
    try:
        base = env.unwrapped
        if not isinstance(base, RoombaDockEnv):
            raise ValueError(f"evaluate_controller needs a RoombaDockEnv, got {type(base).__name__}")
        if max_steps is None:
            limit = env.spec.max_episode_steps if env.spec is not None else None
            max_steps = limit or 500
        for i in range(n_episodes):
            obs, info = env.reset(seed=seed + i)
            controller.reset(base)
            done, steps, ret = False, 0, 0.0
            while not done and steps < max_steps:  # the registered ids' time limit, for a bare env too
                obs, reward, terminated, truncated, info = env.step(controller.act(obs, base))
                ret += float(reward)
                steps += 1
                done = terminated or truncated
            if info["is_success"]:
                successes += 1
                times.append(info["time_to_dock"])
            lengths.append(steps)
            returns.append(ret)
            collisions.append(info["collisions"])
    finally:
        if own:
            env.close()
    return {
        "success_rate": successes / n_episodes,
        "mean_time_to_dock": float(np.mean(times)) if times else float("nan"),
        "mean_episode_steps": float(np.mean(lengths)),
        "mean_return": float(np.mean(returns)),
        "mean_collisions": float(np.mean(collisions)),
        "n_episodes": float(n_episodes),
    }


def scripted_frames(env_id: str = "RoombaDock-v0", seed: int = 0, every: int = 5, max_frames: int = 24) -> np.ndarray:
    """Camera frames of one scripted episode, every ``every`` steps, tiled in rows of 8 (uint8 gray).

    :param env_id: a camera env id
    :param seed: the episode's seed
    :param every: keep one frame in ``every``
    :param max_frames: most frames kept
    :return: ``(rows * S, 8 * S)`` uint8 image
    """
    env = gym.make(env_id)
    base = env.unwrapped
    assert isinstance(base, RoombaDockEnv)
    ctrl = ScriptedDockingController()
    obs, _ = env.reset(seed=seed)
    ctrl.reset(base)
    frames, t, done = [obs[:, :, 0]], 0, False
    while not done:
        obs, _, terminated, truncated, _ = env.step(ctrl.act(obs, base))
        t += 1
        done = terminated or truncated
        if (t % every == 0 or done) and len(frames) < max_frames:
            frames.append(obs[:, :, 0])
    env.close()
    while len(frames) % 8:
        frames.append(np.zeros_like(frames[0]))
    rows = [np.concatenate(frames[i : i + 8], axis=1) for i in range(0, len(frames), 8)]
    return np.concatenate(rows, axis=0)


def main(argv: list[str] | None = None) -> None:
    """Print the scripted and random references; optionally write a frame strip.

    :param argv: command line (default ``sys.argv[1:]``)
    """
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default="RoombaDockState-v0", help="registered env id")
    parser.add_argument("--episodes", type=int, default=50)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--frames", default=None, help="write camera frames of a scripted RoombaDock-v0 episode")
    args = parser.parse_args(argv)
    import envs  # noqa: F401 - registers the ids

    for name, ctrl in (("scripted", ScriptedDockingController()), ("random", RandomController(args.seed))):
        res = evaluate_controller(args.env, ctrl, args.episodes, args.seed)
        print(
            f"{name:8s} {args.env}: success_rate={res['success_rate']:.3f} "
            f"mean_time_to_dock={res['mean_time_to_dock']:.2f}s mean_steps={res['mean_episode_steps']:.1f} "
            f"mean_return={res['mean_return']:.2f} mean_collisions={res['mean_collisions']:.2f} "
            f"(n={args.episodes}, seeds {args.seed}..{args.seed + args.episodes - 1})"
        )
    if args.frames:
        import imageio.v2 as imageio

        imageio.imwrite(args.frames, scripted_frames(seed=args.seed))
        print(f"wrote {args.frames}")


if __name__ == "__main__":
    main()
