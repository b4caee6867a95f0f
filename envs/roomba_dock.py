"""``RoombaDock``: a robot vacuum must find its charging dock with a front camera and drive onto it."""

from __future__ import annotations

import contextlib
import math
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from envs.scene import (
    CONTROL_DT,
    SUBSTEPS,
    DockScene,
    RoomLayout,
    sample_layout,
    wrap_angle,
)

V_MAX = 0.3  # forward speed at action[0] = 1 (m/s)
V_MIN = -0.1  # reverse speed at action[0] = -1 (m/s)
W_MAX = 1.5  # turn rate at |action[1]| = 1 (rad/s)
STATE_RAYS = 8
STATE_RAY_RANGE = 2.0
STATE_DIM = 7 + STATE_RAYS

OBS_MODES = ("camera", "state")
REWARD_MODES = ("shaped", "sparse")


def potential(
    distance: float,
    heading_error: float,
    heading_weight: float = 0.3,
    heading_radius: float = 1.0,
    scale: float = 10.0,
) -> float:
    """Shaping potential ``phi(s)`` of a pose.

    ``phi = -scale * (d + heading_weight * max(0, 1 - d / heading_radius) * |e|)``, with ``d`` the distance
    to the docked position (m) and ``e`` the heading error (rad): closer is better everywhere, and facing
    the dock counts more the nearer the robot is.

    :param distance: distance from the robot centre to the docked position (m)
    :param heading_error: robot heading minus docked heading, wrapped to ``[-pi, pi)`` (rad)
    :param heading_weight: metres of distance that a radian of heading error is worth at the dock
    :param heading_radius: distance beyond which the heading does not count (m)
    :param scale: potential units per metre
    :return: the potential (at most 0, 0 when docked exactly)
    """
    near = max(0.0, 1.0 - distance / heading_radius)
    return -scale * (distance + heading_weight * near * abs(heading_error))


def reward_terms(
    phi_before: float,
    phi_after: float,
    success: bool,
    in_contact: bool,
    reward_mode: str = "shaped",
    gamma: float = 1.0,
    step_cost: float = 0.05,
    success_bonus: float = 10.0,
    contact_cost: float = 0.1,
) -> dict[str, float]:
    """Named reward terms of one step; the reward is their sum.

    - ``step``: ``-step_cost`` every step (both modes);
    - ``success``: ``success_bonus`` on the docking step (both modes);
    - ``progress``: ``gamma * phi_after - phi_before`` (shaped only; ``phi_after`` is taken as 0 on the
      docking step, the terminal state, so the shaping stays potential-based);
    - ``contact``: ``-contact_cost`` if a wall or an obstacle touches the robot during the step (in any of
      its 6 physics substeps; shaped only).

    :param phi_before: potential of the pose before the step
    :param phi_after: potential of the pose after the step
    :param success: whether the step docked
    :param in_contact: whether a wall or an obstacle touched the robot during the step
    :param reward_mode: ``"shaped"`` or ``"sparse"``
    :param gamma: discount of the shaping term
    :param step_cost: cost of each step
    :param success_bonus: bonus for docking
    :param contact_cost: cost of a step with contact
    :return: a dict with keys ``step``, ``success``, ``progress`` and ``contact``
    """
    terms = {"step": -step_cost, "success": success_bonus if success else 0.0, "progress": 0.0, "contact": 0.0}
    if reward_mode == "shaped":
        terms["progress"] = gamma * (0.0 if success else phi_after) - phi_before
        terms["contact"] = -contact_cost if in_contact else 0.0
    return terms


def _check_positive(name: str, value: float) -> None:
    if not value > 0:
        raise ValueError(f"{name} must be positive, got {value!r}")


class RoombaDockEnv(gym.Env[np.ndarray, np.ndarray]):
    """A robot vacuum in a walled room must find its charging dock with a front camera and drive onto it.

    **Description.** A cylinder 0.34 m across and 0.09 m tall with a kinematic differential drive moves in a
    room whose sides are drawn per episode from ``[min_room_size, max_room_size]`` (3 to 5 m). Each wall has
    its own random gray (pairwise at least 0.12 apart), and ``min_obstacles`` to ``max_obstacles`` box and
    cylinder obstacles are placed by rejection sampling (at least 0.45 m apart and from the walls, so all
    free space is connected; an obstacle that finds no room is dropped). The dock, a dark block with a
    bright stripe in front of a dark back plate with a bright band and bar, stands on a random wall with a
    clear corridor 1.3 m long and 0.9 m wide in front of it. The robot starts at a random free pose at
    least ``min_start_distance`` (1 m) from the docked pose with a uniformly random heading, so the dock
    is mostly out of view: finding it and remembering where it is matters. PyBullet runs in DIRECT mode,
    one client per env, 6 substeps of 1/60 s per 10 Hz control step.

    **Action space.** ``Box(-1, 1, (2,), float32)``: ``action[0]`` sets the linear speed, ``0.3 * a`` m/s
    for ``a >= 0`` and ``0.1 * a`` m/s below (so -0.1 to 0.3 m/s, 0 stops); ``action[1]`` the turn rate,
    ``1.5 * a`` rad/s (positive turns left). Actions are clipped to the box.

    **Observation space.**

    - ``obs_mode="camera"`` (default): the front camera, ``Box(0, 255, (S, S, 1), uint8)`` with
      ``S = image_size``, luminance of TinyRenderer's image without shadows, channel-last (SB3 sees an
      image and wraps the env in ``VecTransposeImage``). The camera sits at the robot's front rim, 8 cm up,
      pitched up by about 6 degrees, with a 75 degree field of view.
    - ``obs_mode="state"``: a privileged ``float32`` vector of 15 (no rendering, for fast tests and as a
      reference learner's input). Dock frame: origin at the docked robot centre, ``x`` along the docked
      heading (into the dock), ``y`` to its left; ``e`` = heading minus docked heading; ``b`` = bearing
      of the docked position seen from the robot, relative to its heading.

      ======  ===============================================================
      index   value
      ======  ===============================================================
      0, 1    robot ``x``, ``y`` in the dock frame (m; ``x < 0`` in front)
      2, 3    ``cos e``, ``sin e``
      4       distance to the docked position (m)
      5, 6    ``cos b``, ``sin b``
      7-14    range readings along 8 rays from the robot's rim at
              ``yaw + i * 45`` degrees, ``i = 0..7``, scaled to ``[0, 1]``
              by 2 m (1 = nothing within 2 m); walls, obstacles and dock
      ======  ===============================================================

    **Rewards** (see :func:`reward_terms` and :func:`potential`; each step's terms are in
    ``info["reward_terms"]``), with ``d`` the distance to the docked position and ``e`` the heading error:

    - ``reward_mode="sparse"``: ``r = -step_cost + success_bonus * [docked]`` (defaults 0.05 and 10);
    - ``reward_mode="shaped"`` (default): sparse plus ``gamma * phi(s') - phi(s)`` (``phi(s') = 0`` on
      docking) minus ``contact_cost`` (0.1) for a step that touches a wall or obstacle (in any of its substeps), where
      ``phi(s) = -potential_scale * (d + heading_weight * max(0, 1 - d / heading_radius) * |e|)``
      (defaults 10 per metre, 0.3 m per radian and 1 m). Driving straight at the dock at full speed
      earns about 0.3 a step; a reward of this size keeps SAC's entropy bonus from drowning the shaping.

      ``gamma`` defaults to 1, which makes the shaping telescope to ``phi(s_T) - phi(s_0)`` over an
      episode. With the learner's discount (``gamma=0.99``) the shaping is exactly potential-based for
      that learner, but each step then also pays ``(1 - gamma) * |phi(s')|``, up to 0.5 a step far from
      the dock: standing still far away outearns going round an obstacle, and the docking margin that
      remains is only the discounted bonus. Measured with stock SAC on ``RoombaDockState-v0`` (seed 0,
      10 evaluation episodes): ``gamma=0.99`` docked in 40/0/50/60/70/70% after 5k..30k steps,
      ``gamma=1`` in 40/10/30/90/90/100%. For a ``gamma = 0.99`` learner, ``gamma=1`` equals
      potential-based shaping plus a cost of ``0.01 * |phi(s')|`` a step, which also favours docking.

    **Dock guidance.** Like a real dock's contacts and beams, with ``dock_guidance=True`` (default) the dock
    pulls a robot in once it is within ``guidance_radius`` (0.2 m) of the docked position and within
    ``guidance_angle_deg`` (45 degrees) of the docked heading: each substep adds a velocity of ``2/s``
    times the offset (at most 0.2 m/s) and a turn rate of ``2/s`` times the heading error (at most
    0.5 rad/s) towards the docked pose. The robot's own command still applies, so it can drive away.

    **Episode end.** The episode terminates with ``info["is_success"] = True`` when the robot is within
    ``success_distance`` (5 cm) and ``success_angle_deg`` (20 degrees) of the docked pose. Registered ids
    truncate after 500 steps (50 s). Collisions do not end an episode.

    **Info** (every ``reset`` and ``step``): ``is_success`` (bool), ``distance_to_dock`` (m),
    ``heading_error`` (rad, signed, in ``[-pi, pi)``), ``dock_bearing`` (rad, the docked position's
    bearing from the robot relative to its heading, in ``[-pi, pi)``), ``dock_in_view`` (bool: that bearing
    is within half the camera's field of view; occlusion by obstacles is not checked), ``sim_time`` (s since
    reset), ``collisions`` (number of contact onsets with walls or obstacles so far), ``in_contact`` (bool);
    ``step`` adds ``reward_terms`` (dict), and ``time_to_dock`` (s) only on the docking step.

    **Registered ids** (``import envs``; 500-step time limit, 10 Hz):

    - ``RoombaDock-v0``: 84 px camera, shaped reward;
    - ``RoombaDock64-v0``: 64 px camera, shaped reward;
    - ``RoombaDockSparse-v0``: 84 px camera, sparse reward;
    - ``RoombaDockState-v0``: ``obs_mode="state"``, shaped reward.

    **Testing hooks.** ``reset(options={"robot_pose": (x, y, yaw)})`` starts at a given world pose,
    :meth:`set_robot_pose` teleports the robot, :attr:`docked_pose` and :attr:`robot_pose` read poses,
    :meth:`dock_frame_to_world` converts a dock-frame pose, and :attr:`layout` holds the episode's room.

    :param obs_mode: ``"camera"`` (image) or ``"state"`` (privileged vector)
    :param image_size: side of the camera image in pixels, at least 36 (SB3's default CNN's limit)
    :param reward_mode: ``"shaped"`` or ``"sparse"``
    :param render_mode: ``None`` or ``"rgb_array"``: :meth:`render` returns an overhead colour view of
        the room beside the front camera, ``(render_size, 2 * render_size, 3)`` uint8
    :param min_room_size: smallest room side (m)
    :param max_room_size: largest room side (m)
    :param min_obstacles: fewest obstacles drawn per episode
    :param max_obstacles: most obstacles drawn per episode
    :param min_start_distance: least distance from the start position to the docked position (m)
    :param success_distance: docking tolerance on the position (m)
    :param success_angle_deg: docking tolerance on the heading (degrees)
    :param dock_guidance: whether the dock pulls a nearby, roughly aligned robot in
    :param guidance_radius: distance to the docked position within which guidance acts (m)
    :param guidance_angle_deg: heading error within which guidance acts (degrees)
    :param gamma: discount of the shaping term ``gamma * phi(s') - phi(s)``; 1 by default, see Rewards
    :param step_cost: cost of each step
    :param success_bonus: bonus for docking
    :param contact_cost: cost of a step with contact with a wall or obstacle, in any of its substeps (shaped only)
    :param heading_weight: metres of distance a radian of heading error is worth in the potential at the dock
    :param heading_radius: distance within which the heading error counts in the potential (m)
    :param potential_scale: potential units per metre
    :param camera_fov_deg: field of view of the front camera (degrees)
    :param render_size: side of each half of the ``rgb_array`` render (pixels)
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(
        self,
        obs_mode: str = "camera",
        image_size: int = 84,
        reward_mode: str = "shaped",
        render_mode: str | None = None,
        min_room_size: float = 3.0,
        max_room_size: float = 5.0,
        min_obstacles: int = 0,
        max_obstacles: int = 6,
        min_start_distance: float = 1.0,
        success_distance: float = 0.05,
        success_angle_deg: float = 20.0,
        dock_guidance: bool = True,
        guidance_radius: float = 0.2,
        guidance_angle_deg: float = 45.0,
        gamma: float = 1.0,
        step_cost: float = 0.05,
        success_bonus: float = 10.0,
        contact_cost: float = 0.1,
        heading_weight: float = 0.3,
        heading_radius: float = 1.0,
        potential_scale: float = 10.0,
        camera_fov_deg: float = 75.0,
        render_size: int = 256,
    ) -> None:
        if obs_mode not in OBS_MODES:
            raise ValueError(f"obs_mode must be one of {OBS_MODES}, got {obs_mode!r}")
        if reward_mode not in REWARD_MODES:
            raise ValueError(f"reward_mode must be one of {REWARD_MODES}, got {reward_mode!r}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        if not isinstance(image_size, (int, np.integer)) or image_size < 36:
            raise ValueError(f"image_size must be an int of at least 36 (SB3's CNN limit), got {image_size!r}")
        if not isinstance(render_size, (int, np.integer)) or render_size < 16:
            raise ValueError(f"render_size must be an int of at least 16, got {render_size!r}")
        if min_obstacles < 0:
            raise ValueError(f"min_obstacles must be non-negative, got {min_obstacles!r}")
        if max_obstacles < 0:
            raise ValueError(f"max_obstacles must be non-negative, got {max_obstacles!r}")
        if max_obstacles < min_obstacles:
            raise ValueError(f"max_obstacles ({max_obstacles}) must be at least min_obstacles ({min_obstacles})")
        if min_room_size < 2.0:
            raise ValueError(f"min_room_size must be at least 2 m, got {min_room_size!r}")
        if max_room_size < min_room_size:
            raise ValueError(f"max_room_size ({max_room_size}) must be at least min_room_size ({min_room_size})")
        if min_start_distance < 0:
            raise ValueError(f"min_start_distance must be non-negative, got {min_start_distance!r}")
        if min_start_distance > min_room_size - 0.6:
            raise ValueError(f"min_start_distance must be below min_room_size - 0.6 m, got {min_start_distance!r}")
        for name, value in (
            ("success_distance", success_distance),
            ("success_angle_deg", success_angle_deg),
            ("guidance_radius", guidance_radius),
            ("guidance_angle_deg", guidance_angle_deg),
            ("heading_radius", heading_radius),
            ("camera_fov_deg", camera_fov_deg),
        ):
            _check_positive(name, value)
        if not 0.0 < gamma <= 1.0:
            raise ValueError(f"gamma must be in (0, 1], got {gamma!r}")
        for name, value in (
            ("step_cost", step_cost),
            ("success_bonus", success_bonus),
            ("contact_cost", contact_cost),
            ("heading_weight", heading_weight),
            ("potential_scale", potential_scale),
        ):
            if value < 0:
                raise ValueError(f"{name} must be non-negative, got {value!r}")

        self.obs_mode = obs_mode
        self.image_size = int(image_size)
        self.reward_mode = reward_mode
        self.render_mode = render_mode
        self.min_room_size = float(min_room_size)
        self.max_room_size = float(max_room_size)
        self.min_obstacles = int(min_obstacles)
        self.max_obstacles = int(max_obstacles)
        self.min_start_distance = float(min_start_distance)
        self.success_distance = float(success_distance)
        self.success_angle = math.radians(success_angle_deg)
        self.dock_guidance = bool(dock_guidance)
        self.guidance_radius = float(guidance_radius)
        self.guidance_angle = math.radians(guidance_angle_deg)
        self.gamma = float(gamma)
        self.step_cost = float(step_cost)
        self.success_bonus = float(success_bonus)
        self.contact_cost = float(contact_cost)
        self.heading_weight = float(heading_weight)
        self.heading_radius = float(heading_radius)
        self.potential_scale = float(potential_scale)

        # Bounds of the dock-frame position and of the distance: 6 m and 8 m hold the default rooms (up to 5 m a
        # side, 7.1 m across); larger rooms widen them, so that no state saturates.
        reach = max(6.0, float(max_room_size) + 0.5)
        across = max(8.0, math.sqrt(2.0) * float(max_room_size) + 0.5)
        self._state_low = np.array([-reach, -reach, -1.0, -1.0, 0.0, -1.0, -1.0] + [0.0] * STATE_RAYS, dtype=np.float32)
        self._state_high = np.array([reach, reach, 1.0, 1.0, across, 1.0, 1.0] + [1.0] * STATE_RAYS, dtype=np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, (2,), dtype=np.float32)
        if obs_mode == "camera":
            self.observation_space = spaces.Box(0, 255, (self.image_size, self.image_size, 1), dtype=np.uint8)
        else:
            self.observation_space = spaces.Box(self._state_low, self._state_high, dtype=np.float32)

        self._scene = DockScene(self.image_size, camera_fov_deg, int(render_size))
        self._half_fov = math.radians(camera_fov_deg) / 2.0
        self._docked = (0.0, 0.0, 0.0)
        self._steps = 0
        self._collisions = 0
        self._in_contact = False
        self._phi = 0.0

    # ------------------------------------------------------------------ poses
    @property
    def layout(self) -> RoomLayout:
        """The current episode's room (after :meth:`reset`)."""
        if self._scene.layout is None:
            raise RuntimeError("call reset() first")
        return self._scene.layout

    @property
    def docked_pose(self) -> tuple[float, float, float]:
        """World pose ``(x, y, yaw)`` of a docked robot."""
        return self._docked

    @property
    def robot_pose(self) -> tuple[float, float, float]:
        """World pose ``(x, y, yaw)`` of the robot."""
        s = self._scene
        return s.x, s.y, s.yaw

    @property
    def sim_time(self) -> float:
        """Simulated time since reset (s)."""
        return round(self._steps * CONTROL_DT, 9)  # 10.6, not 10.600000000000001

    def dock_frame_to_world(self, x: float, y: float, heading_error: float) -> tuple[float, float, float]:
        """World pose of a robot at ``(x, y)`` in the dock frame with the given heading error.

        :param x: position along the docked heading (m; negative in front of the dock)
        :param y: position to the left of the docked heading (m)
        :param heading_error: robot heading minus docked heading (rad)
        :return: world pose ``(x, y, yaw)``
        """
        dx, dy, dyaw = self._docked
        c, s = math.cos(dyaw), math.sin(dyaw)
        return dx + c * x - s * y, dy + s * x + c * y, wrap_angle(dyaw + heading_error)

    def set_robot_pose(self, x: float, y: float, yaw: float) -> None:
        """Teleport the robot to a world pose (no collision check); shaping continues from the new pose.

        :param x: x (m)
        :param y: y (m)
        :param yaw: heading (rad)
        """
        self._scene.set_robot_pose(x, y, yaw)
        d, e = self._dock_error()
        self._phi = self._potential(d, e)

    def _dock_error(self) -> tuple[float, float]:
        s = self._scene
        dx, dy, dyaw = self._docked
        return math.hypot(s.x - dx, s.y - dy), wrap_angle(s.yaw - dyaw)

    def _potential(self, distance: float, heading_error: float) -> float:
        return potential(distance, heading_error, self.heading_weight, self.heading_radius, self.potential_scale)

    # ------------------------------------------------------------------ gym API
    def _observation(self, distance: float, heading_error: float) -> np.ndarray:
        s = self._scene
        if self.obs_mode == "camera":
            return s.render_camera_gray()
        dx, dy, dyaw = self._docked
        c, sn = math.cos(dyaw), math.sin(dyaw)
        rx, ry = s.x - dx, s.y - dy
        bearing = self._dock_bearing()
        obs = [c * rx + sn * ry, -sn * rx + c * ry, math.cos(heading_error), math.sin(heading_error), distance]
        obs += [math.cos(bearing), math.sin(bearing)]
        obs += s.range_readings(STATE_RAYS, STATE_RAY_RANGE)
        return np.clip(np.array(obs, dtype=np.float32), self._state_low, self._state_high)

    def _dock_bearing(self) -> float:
        """Bearing of the docked position seen from the robot, relative to its heading (rad)."""
        s = self._scene
        dx, dy, _ = self._docked
        return wrap_angle(math.atan2(dy - s.y, dx - s.x) - s.yaw)

    def _info(self, distance: float, heading_error: float, success: bool) -> dict[str, Any]:
        bearing = self._dock_bearing()
        return {
            "is_success": success,
            "distance_to_dock": distance,
            "heading_error": heading_error,
            "dock_bearing": bearing,
            "dock_in_view": bool(abs(bearing) <= self._half_fov),
            "sim_time": self.sim_time,
            "collisions": self._collisions,
            "in_contact": self._in_contact,
        }

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict]:
        """Draw a new room from ``self.np_random`` and start an episode.

        :param seed: seeds ``np_random``; the seed alone fixes room, obstacles, dock and start pose
        :param options: ``{"robot_pose": (x, y, yaw)}`` starts the robot at that world pose instead (finite,
            with ``(x, y)`` inside the room; nothing checks obstacles, as a testing hook may want contact)
        :return: observation and info
        :raises ValueError: an unknown option, or a pose that is not three finite numbers or lies outside the room
        """
        self._check_open()
        pose = self._checked_pose_option(options)
        super().reset(seed=seed)
        layout = sample_layout(
            self.np_random,
            self.min_room_size,
            self.max_room_size,
            self.min_obstacles,
            self.max_obstacles,
            self.min_start_distance,
        )
        if pose is not None and layout.distance_to_walls(pose[0], pose[1]) <= 0:  # before anything changes
            raise ValueError(
                f"options['robot_pose'] = {pose}: (x, y) is outside this room "
                f"(|x| < {layout.width / 2:.3f}, |y| < {layout.depth / 2:.3f})"
            )
        self._scene.build(layout)
        self._docked = layout.docked_pose()
        if pose is not None:
            self._scene.set_robot_pose(*pose)
        self._steps = 0
        self._collisions = 0
        self._in_contact = False
        d, e = self._dock_error()
        self._phi = self._potential(d, e)
        return self._observation(d, e), self._info(d, e, False)

    @staticmethod
    def _checked_pose_option(options: dict[str, Any] | None) -> tuple[float, float, float] | None:
        """The ``robot_pose`` of ``reset``'s options, checked (``None`` if not given)."""
        unknown = set(options or {}) - {"robot_pose"}
        if unknown:
            raise ValueError(f"unknown reset options {sorted(unknown)}: RoombaDockEnv takes 'robot_pose' only")
        if not options or "robot_pose" not in options:
            return None
        pose = np.asarray(options["robot_pose"], dtype=np.float64)
        if pose.shape != (3,) or not np.all(np.isfinite(pose)):
            raise ValueError(
                f"options['robot_pose'] must be three finite numbers (x, y, yaw), got {options['robot_pose']!r}"
            )
        x, y, yaw = (float(v) for v in pose)
        return x, y, yaw

    def __getstate__(self) -> dict[str, Any]:
        raise TypeError(
            "RoombaDockEnv holds a PyBullet connection and cannot be pickled or copied: make the env in each process "
            "instead, e.g. SubprocVecEnv([lambda: gym.make('RoombaDock-v0')] * n)"
        )

    def step(self, action: np.ndarray) -> tuple[np.ndarray, SupportsFloat, bool, bool, dict[str, Any]]:
        """Drive for 0.1 s (6 substeps of 1/60 s).

        :param action: ``(speed, turn)`` in ``[-1, 1]``
        :return: observation, reward, terminated, truncated (always ``False``; the time limit truncates)
            and info
        """
        self._check_open()
        if self._scene.layout is None:
            raise RuntimeError("call reset() before step()")
        values = np.asarray(action, dtype=np.float64)
        if values.shape != (2,):
            raise ValueError(f"action must be (speed, turn), shape (2,), got shape {values.shape}")
        if np.isnan(values).any():
            raise ValueError(f"action contains NaN: {values.tolist()}")
        a0, a1 = (float(v) for v in np.clip(values, -1.0, 1.0))
        speed = a0 * (V_MAX if a0 >= 0.0 else -V_MIN)
        turn = a1 * W_MAX
        s = self._scene
        dx, dy, dyaw = self._docked
        contact = False
        guide = self.dock_guidance
        for _ in range(SUBSTEPS):
            c, sn = math.cos(s.yaw), math.sin(s.yaw)
            vx, vy, wz = speed * c, speed * sn, turn
            if guide:
                ox, oy = dx - s.x, dy - s.y
                dist = math.hypot(ox, oy)
                err = wrap_angle(s.yaw - dyaw)
                if dist < self.guidance_radius and abs(err) < self.guidance_angle:
                    k = min(2.0, 0.2 / max(dist, 1e-9))
                    vx += k * ox
                    vy += k * oy
                    wz -= max(-0.5, min(0.5, 2.0 * err))
            contact = s.substep(vx, vy, wz) or contact
        self._steps += 1
        if contact and not self._in_contact:
            self._collisions += 1
        self._in_contact = contact
        d, e = self._dock_error()
        success = d <= self.success_distance and abs(e) <= self.success_angle
        phi = self._potential(d, e)
        terms = reward_terms(
            self._phi,
            phi,
            success,
            contact,
            self.reward_mode,
            self.gamma,
            self.step_cost,
            self.success_bonus,
            self.contact_cost,
        )
        self._phi = phi
        info = self._info(d, e, success)
        info["reward_terms"] = terms
        if success:
            info["time_to_dock"] = self.sim_time
        reward = terms["step"] + terms["success"] + terms["progress"] + terms["contact"]
        return self._observation(d, e), reward, success, False, info

    def render(self) -> np.ndarray | None:  # type: ignore[override]
        """Overhead colour view beside the front camera, ``(R, 2 R, 3)`` uint8, when ``render_mode="rgb_array"``."""
        if self.render_mode is None:
            gym.logger.warn("render() called without render_mode; pass render_mode='rgb_array' to gym.make")
            return None
        self._check_open()
        s = self._scene
        if s.layout is None:
            raise RuntimeError("call reset() before render()")
        top = s.render_overhead()
        r = top.shape[0]
        cam = s.render_camera_gray()[:, :, 0]
        idx = np.arange(r) * cam.shape[0] // r
        cam_big = cam[idx][:, idx]
        return np.concatenate([top, np.repeat(cam_big[:, :, None], 3, axis=2)], axis=1)

    def close(self) -> None:
        """Disconnect the PyBullet client; idempotent."""
        self._scene.close()

    def _check_open(self) -> None:
        if self._scene.client < 0:
            raise RuntimeError("the env is closed: make a new one")

    def __del__(self) -> None:
        with contextlib.suppress(Exception):  # interpreter shutdown may have torn pybullet down
            self._scene.close()
