"""PyBullet scene of the docking task: room layout sampling, body building and cameras.

Everything here is independent of Gymnasium. :func:`sample_layout` draws a :class:`RoomLayout` from a
NumPy generator (so one seed fixes a room), and :class:`DockScene` owns one PyBullet client and turns a
layout into bodies, drives the robot kinematically and renders its cameras.

World frame: the room is centred on the origin, ``x`` in ``[-width / 2, width / 2]``, ``y`` in
``[-depth / 2, depth / 2]``, ``z`` up, yaw measured from ``+x`` counter-clockwise.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pybullet as p

# Robot: a cylinder 0.34 m across and 0.09 m tall.
ROBOT_RADIUS = 0.17
ROBOT_HEIGHT = 0.09
ROBOT_Z = ROBOT_HEIGHT / 2 + 0.002  # centre height; gravity is off, the floor has no collision shape
# Dock: a dark block against a wall with a bright stripe, and a dark back plate with a bright band above it.
DOCK_WIDTH = 0.44
DOCK_DEPTH = 0.12  # how far the dock block stands out of the wall
DOCK_HEIGHT = 0.14
DOCK_PLATE_HEIGHT = 0.6
DOCK_GAP = 0.01  # gap between the docked robot's front and the dock block
# Distance from the wall's inner face to the robot centre when docked.
DOCKED_WALL_DISTANCE = DOCK_DEPTH + ROBOT_RADIUS + DOCK_GAP
WALL_THICKNESS = 0.1
WALL_HEIGHT = 1.2
# Obstacles keep this much free space between each other, the walls and the dock corridor, which is more
# than the robot's diameter, so the free space stays connected.
OBSTACLE_GAP = 0.45
CORRIDOR_LENGTH = 1.3  # clear corridor in front of the dock, measured from the wall
CORRIDOR_HALF_WIDTH = 0.45
DOCK_CORNER_MARGIN = 0.6  # dock centre at least this far from a corner

CAMERA_HEIGHT = 0.08
CAMERA_PITCH = math.atan(0.1)  # about 5.7 degrees up

# Simulation: 6 substeps of 1/60 s make one 10 Hz control step.
SUBSTEP = 1.0 / 60.0
SUBSTEPS = 6
CONTROL_DT = SUBSTEP * SUBSTEPS

_FLOOR_RGBA = (0.55, 0.5, 0.45, 1.0)
_DOCK_RGBA = (0.08, 0.08, 0.1, 1.0)
_STRIPE_RGBA = (1.0, 1.0, 1.0, 1.0)
_ROBOT_RGBA = (0.25, 0.27, 0.3, 1.0)
_BUMPER_RGBA = (0.9, 0.2, 0.15, 1.0)
_LIGHT_DIRECTION = (0.3, 0.2, 1.0)
# Mostly ambient light, so that a wall shows its own gray whichever way it faces.
_AMBIENT = 0.75
_DIFFUSE = 0.3
_LIGHT = {
    "lightDirection": _LIGHT_DIRECTION,
    "lightAmbientCoeff": _AMBIENT,
    "lightDiffuseCoeff": _DIFFUSE,
    "lightSpecularCoeff": 0.0,
}


def wrap_angle(angle: float) -> float:
    """Wrap an angle to ``[-pi, pi)``.

    :param angle: angle in radians
    :return: the same angle in ``[-pi, pi)``
    """
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


@dataclass(frozen=True)
class Obstacle:
    """A static box or cylinder standing on the floor.

    :param kind: ``"box"`` or ``"cylinder"``
    :param x: centre x (m)
    :param y: centre y (m)
    :param yaw: rotation about z (rad), boxes only
    :param size: half extents ``(hx, hy)`` of a box, or ``(radius, radius)`` of a cylinder (m)
    :param height: height (m)
    :param rgba: colour
    """

    kind: str
    x: float
    y: float
    yaw: float
    size: tuple[float, float]
    height: float
    rgba: tuple[float, float, float, float]

    @property
    def bounding_radius(self) -> float:
        """Radius of the vertical cylinder that contains the obstacle (m)."""
        return math.hypot(*self.size) if self.kind == "box" else self.size[0]


@dataclass(frozen=True)
class RoomLayout:
    """Everything that one seed draws for an episode.

    :param width: room extent along x (m)
    :param depth: room extent along y (m)
    :param wall_grays: gray level of the walls at ``+x``, ``-x``, ``+y``, ``-y`` (0 black, 1 white)
    :param dock_wall: index of the dock's wall (0: ``+x``, 1: ``-x``, 2: ``+y``, 3: ``-y``)
    :param dock_offset: position of the dock centre along its wall (m, from the wall's middle)
    :param obstacles: the obstacles
    :param start_pose: the robot's start pose ``(x, y, yaw)``
    """

    width: float
    depth: float
    wall_grays: tuple[float, float, float, float]
    dock_wall: int
    dock_offset: float
    obstacles: tuple[Obstacle, ...] = field(default_factory=tuple)
    start_pose: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def wall_normal(self) -> tuple[float, float]:
        """Unit vector from the room centre towards the dock's wall."""
        return ((1.0, 0.0), (-1.0, 0.0), (0.0, 1.0), (0.0, -1.0))[self.dock_wall]

    def dock_center(self) -> tuple[float, float]:
        """Point of the dock wall's inner face behind the dock centre ``(x, y)``."""
        nx, ny = self.wall_normal()
        half = self.width / 2 if nx != 0.0 else self.depth / 2
        # Tangent is the normal turned by +90 degrees.
        return nx * half - ny * self.dock_offset, ny * half + nx * self.dock_offset

    def docked_pose(self) -> tuple[float, float, float]:
        """Pose ``(x, y, yaw)`` of the robot when docked: facing the dock, just in front of it."""
        nx, ny = self.wall_normal()
        cx, cy = self.dock_center()
        return cx - nx * DOCKED_WALL_DISTANCE, cy - ny * DOCKED_WALL_DISTANCE, math.atan2(ny, nx)

    def distance_to_walls(self, x: float, y: float) -> float:
        """Distance from a point inside the room to the nearest wall face (m)."""
        return min(self.width / 2 - abs(x), self.depth / 2 - abs(y))


def _corridor_distance(layout: RoomLayout, x: float, y: float) -> float:
    """Distance from a point to the clear rectangle in front of the dock (0 inside it)."""
    nx, ny = layout.wall_normal()
    cx, cy = layout.dock_center()
    dx, dy = x - cx, y - cy
    along = -(dx * nx + dy * ny)  # distance from the wall into the room
    across = -dx * ny + dy * nx
    ex = max(0.0, along - CORRIDOR_LENGTH, -along)
    ey = max(0.0, abs(across) - CORRIDOR_HALF_WIDTH)
    return math.hypot(ex, ey)


def _random_gray_levels(rng: np.random.Generator, n: int, low: float, high: float, min_diff: float) -> list[float]:
    """``n`` gray levels in ``[low, high]`` that differ pairwise by at least ``min_diff`` (in random order)."""
    span = high - low - (n - 1) * min_diff
    # Sorted uniform draws in the reduced span, spread apart by min_diff, then shuffled.
    base = np.sort(rng.uniform(0.0, span, size=n))
    levels = [float(low + b + i * min_diff) for i, b in enumerate(base)]
    order = rng.permutation(n)
    return [levels[i] for i in order]


def sample_layout(
    rng: np.random.Generator,
    min_room_size: float = 3.0,
    max_room_size: float = 5.0,
    min_obstacles: int = 0,
    max_obstacles: int = 6,
    min_start_distance: float = 1.0,
    max_tries: int = 200,
) -> RoomLayout:
    """Draw a room, its dock, its obstacles (by rejection sampling) and a free start pose.

    Obstacles keep :data:`OBSTACLE_GAP` between each other and from the walls, and stay out of the dock's
    corridor, so every free pose can reach the dock. An obstacle that finds no place in ``max_tries`` draws
    is dropped, so crowded small rooms may hold fewer than the drawn count.

    :param rng: random generator (the env's ``np_random``)
    :param min_room_size: smallest side (m)
    :param max_room_size: largest side (m)
    :param min_obstacles: fewest obstacles drawn
    :param max_obstacles: most obstacles drawn
    :param min_start_distance: least distance from the start position to the docked position (m)
    :param max_tries: rejection-sampling draws per obstacle and for the start pose
    :return: the layout
    """
    width = float(rng.uniform(min_room_size, max_room_size))
    depth = float(rng.uniform(min_room_size, max_room_size))
    grays = _random_gray_levels(rng, 4, 0.3, 0.95, 0.12)
    dock_wall = int(rng.integers(4))
    side = depth if dock_wall < 2 else width
    dock_offset = float(rng.uniform(-1.0, 1.0) * (side / 2 - DOCK_CORNER_MARGIN))
    layout = RoomLayout(width, depth, (grays[0], grays[1], grays[2], grays[3]), dock_wall, dock_offset)

    n_obstacles = int(rng.integers(min_obstacles, max_obstacles + 1))
    obstacles: list[Obstacle] = []
    for _ in range(n_obstacles):
        for _ in range(max_tries):
            if rng.uniform() < 0.5:
                size = (float(rng.uniform(0.08, 0.3)), float(rng.uniform(0.08, 0.3)))
                kind, yaw = "box", float(rng.uniform(-math.pi, math.pi))
            else:
                r = float(rng.uniform(0.08, 0.25))
                size, kind, yaw = (r, r), "cylinder", 0.0
            height = float(rng.uniform(0.15, 0.8))
            tint = rng.uniform(0.15, 0.85, size=3)
            rgba = (float(tint[0]), float(tint[1]), float(tint[2]), 1.0)
            x = float(rng.uniform(-width / 2, width / 2))
            y = float(rng.uniform(-depth / 2, depth / 2))
            ob = Obstacle(kind, x, y, yaw, size, height, rgba)
            rb = ob.bounding_radius
            if layout.distance_to_walls(x, y) < rb + OBSTACLE_GAP:
                continue
            if _corridor_distance(layout, x, y) < rb + 0.05:
                continue
            if any(math.hypot(x - o.x, y - o.y) < rb + o.bounding_radius + OBSTACLE_GAP for o in obstacles):
                continue
            obstacles.append(ob)
            break

    dx, dy, _ = layout.docked_pose()
    start = (0.0, 0.0, 0.0)
    margin = ROBOT_RADIUS + 0.1
    for _ in range(max_tries * 5):
        x = float(rng.uniform(-width / 2 + margin, width / 2 - margin))
        y = float(rng.uniform(-depth / 2 + margin, depth / 2 - margin))
        yaw = float(rng.uniform(-math.pi, math.pi))
        if math.hypot(x - dx, y - dy) < min_start_distance:
            continue
        if any(math.hypot(x - o.x, y - o.y) < o.bounding_radius + margin for o in obstacles):
            continue
        start = (x, y, yaw)
        break
    else:  # pragma: no cover - the room centre is always free enough in practice
        raise RuntimeError("no free start pose found")
    return RoomLayout(width, depth, layout.wall_grays, dock_wall, dock_offset, tuple(obstacles), start)


class DockScene:
    """One PyBullet client (DIRECT mode) holding the room of one episode.

    The robot is driven kinematically: gravity is off, each substep sets the base velocity from the
    commanded speed and turn rate, steps the solver (walls, obstacles and the dock block it) and then puts
    the base back on the floor plane with only its yaw kept. The floor has no collision shape.

    :param image_size: side of the front camera image (pixels)
    :param camera_fov_deg: vertical (and horizontal) field of view of the front camera (degrees)
    :param render_size: side of the overhead colour view (pixels)
    """

    def __init__(self, image_size: int = 84, camera_fov_deg: float = 75.0, render_size: int = 256) -> None:
        self.image_size = image_size
        self.render_size = render_size
        self.client = p.connect(p.DIRECT)
        self._projection = p.computeProjectionMatrixFOV(camera_fov_deg, 1.0, 0.03, 12.0, physicsClientId=self.client)
        self.robot = -1
        self.dock = -1
        self.floor = -1
        self.layout: RoomLayout | None = None
        self._blocking: set[int] = set()
        # Robot pose, kept in Python so that a step needs one query per substep.
        self.x = 0.0
        self.y = 0.0
        self.yaw = 0.0
        self._luma = np.array([77, 150, 29], dtype=np.uint16)
        # Floor below the horizon, white above it, for pixels where nothing is drawn. Row r's centre looks
        # atan(ndc_r * tan(fov / 2)) above the optical axis, which is pitched up by CAMERA_PITCH.
        ndc = 1.0 - (2.0 * np.arange(image_size) + 1.0) / image_size
        elevation = np.arctan(ndc * math.tan(math.radians(camera_fov_deg) / 2)) + CAMERA_PITCH
        light = np.asarray(_LIGHT_DIRECTION) / np.linalg.norm(_LIGHT_DIRECTION)
        shade = _AMBIENT + _DIFFUSE * float(light[2])
        floor_rgb = np.minimum(255.0, 255.0 * np.asarray(_FLOOR_RGBA[:3]) * shade)
        floor_gray = int(floor_rgb @ (self._luma / 256.0))
        rows = np.where(elevation < 0.0, floor_gray, 255).astype(np.uint8)
        self._background = np.repeat(rows[:, None], image_size, axis=1)

    # ------------------------------------------------------------------ building
    def _box(
        self,
        half: tuple[float, float, float],
        pos: tuple[float, float, float],
        rgba: tuple[float, float, float, float],
        yaw: float = 0.0,
        collide: bool = True,
    ) -> int:
        cid = self.client
        col = p.createCollisionShape(p.GEOM_BOX, halfExtents=half, physicsClientId=cid) if collide else -1
        vis = p.createVisualShape(p.GEOM_BOX, halfExtents=half, rgbaColor=rgba, physicsClientId=cid)
        orn = p.getQuaternionFromEuler((0.0, 0.0, yaw))
        return int(p.createMultiBody(0.0, col, vis, pos, orn, physicsClientId=cid))

    def build(self, layout: RoomLayout) -> None:
        """Replace the current scene by ``layout`` (about 3 ms; memory stays flat across rebuilds).

        :param layout: the room to build; the robot is put at ``layout.start_pose``
        """
        cid = self.client
        p.resetSimulation(physicsClientId=cid)
        p.setGravity(0.0, 0.0, 0.0, physicsClientId=cid)
        p.setTimeStep(SUBSTEP, physicsClientId=cid)
        self.layout = layout
        hw, hd, t = layout.width / 2, layout.depth / 2, WALL_THICKNESS
        # Floor (visual only). The front camera does not draw it (TinyRenderer spends a third of a frame on
        # its two large faces); its pixels are painted in afterwards, see render_camera_gray.
        self.floor = self._box((hw + t, hd + t, 0.005), (0.0, 0.0, -0.005), _FLOOR_RGBA, collide=False)
        p.changeVisualShape(self.floor, -1, rgbaColor=(0.0, 0.0, 0.0, 0.0), physicsClientId=cid)
        blocking = []
        # Walls at +x, -x, +y, -y; each spans the corners so that no gap shows.
        for i, (pos, half) in enumerate(
            (
                ((hw + t / 2, 0.0, WALL_HEIGHT / 2), (t / 2, hd + t, WALL_HEIGHT / 2)),
                ((-hw - t / 2, 0.0, WALL_HEIGHT / 2), (t / 2, hd + t, WALL_HEIGHT / 2)),
                ((0.0, hd + t / 2, WALL_HEIGHT / 2), (hw + t, t / 2, WALL_HEIGHT / 2)),
                ((0.0, -hd - t / 2, WALL_HEIGHT / 2), (hw + t, t / 2, WALL_HEIGHT / 2)),
            )
        ):
            g = layout.wall_grays[i]
            blocking.append(self._box(half, pos, (g, g, g, 1.0)))
        # Obstacles.
        for ob in layout.obstacles:
            if ob.kind == "box":
                half3 = (ob.size[0], ob.size[1], ob.height / 2)
                blocking.append(self._box(half3, (ob.x, ob.y, ob.height / 2), ob.rgba, yaw=ob.yaw))
            else:
                col = p.createCollisionShape(p.GEOM_CYLINDER, radius=ob.size[0], height=ob.height, physicsClientId=cid)
                vis = p.createVisualShape(
                    p.GEOM_CYLINDER, radius=ob.size[0], length=ob.height, rgbaColor=ob.rgba, physicsClientId=cid
                )
                blocking.append(int(p.createMultiBody(0.0, col, vis, (ob.x, ob.y, ob.height / 2), physicsClientId=cid)))
        self._blocking = set(blocking)
        # Dock: block + stripe on its front, back plate on the wall with a bright band. Built in the dock's
        # own frame (x out of the wall into the room, y along the wall), then placed.
        nx, ny = layout.wall_normal()
        cx, cy = layout.dock_center()
        yaw_out = math.atan2(-ny, -nx)  # dock frame x points into the room
        hwid = DOCK_WIDTH / 2
        parts = [  # (half extents, centre in dock frame, colour, collides)
            ((DOCK_DEPTH / 2, hwid, DOCK_HEIGHT / 2), (DOCK_DEPTH / 2, 0.0, DOCK_HEIGHT / 2), _DOCK_RGBA, True),
            ((0.004, hwid, 0.02), (DOCK_DEPTH + 0.004, 0.0, 0.075), _STRIPE_RGBA, False),
            ((0.01, hwid, DOCK_PLATE_HEIGHT / 2), (0.01, 0.0, DOCK_PLATE_HEIGHT / 2), _DOCK_RGBA, False),
            ((0.012, hwid, 0.05), (0.012, 0.0, DOCK_PLATE_HEIGHT - 0.15), _STRIPE_RGBA, False),
            ((0.012, 0.04, 0.14), (0.012, 0.0, DOCK_PLATE_HEIGHT - 0.15), _STRIPE_RGBA, False),
        ]
        vis = p.createVisualShapeArray(
            shapeTypes=[p.GEOM_BOX] * len(parts),
            halfExtents=[list(pt[0]) for pt in parts],
            visualFramePositions=[list(pt[1]) for pt in parts],
            rgbaColors=[list(pt[2]) for pt in parts],
            physicsClientId=cid,
        )
        col = p.createCollisionShape(
            p.GEOM_BOX, halfExtents=parts[0][0], collisionFramePosition=parts[0][1], physicsClientId=cid
        )
        orn = p.getQuaternionFromEuler((0.0, 0.0, yaw_out))
        self.dock = int(p.createMultiBody(0.0, col, vis, (cx, cy, 0.0), orn, physicsClientId=cid))
        # Robot: dark cylinder with a red bumper marker on top at the front (for the overhead view).
        vis = p.createVisualShapeArray(
            shapeTypes=[p.GEOM_CYLINDER, p.GEOM_BOX],
            radii=[ROBOT_RADIUS, 0.0],
            lengths=[ROBOT_HEIGHT, 0.0],
            halfExtents=[[0.0, 0.0, 0.0], [0.03, 0.12, 0.006]],
            visualFramePositions=[[0.0, 0.0, 0.0], [0.11, 0.0, ROBOT_HEIGHT / 2]],
            rgbaColors=[list(_ROBOT_RGBA), list(_BUMPER_RGBA)],
            physicsClientId=cid,
        )
        col = p.createCollisionShape(p.GEOM_CYLINDER, radius=ROBOT_RADIUS, height=ROBOT_HEIGHT, physicsClientId=cid)
        self.robot = int(p.createMultiBody(1.0, col, vis, (0.0, 0.0, ROBOT_Z), physicsClientId=cid))
        p.changeDynamics(
            self.robot, -1, lateralFriction=0.1, linearDamping=0.0, angularDamping=0.0, physicsClientId=cid
        )
        self.set_robot_pose(*layout.start_pose)

    # ------------------------------------------------------------------ robot
    def set_robot_pose(self, x: float, y: float, yaw: float) -> None:
        """Teleport the robot (no collision check).

        :param x: x (m)
        :param y: y (m)
        :param yaw: heading (rad)
        """
        self.x, self.y, self.yaw = float(x), float(y), wrap_angle(float(yaw))
        h = self.yaw / 2
        p.resetBasePositionAndOrientation(
            self.robot, (self.x, self.y, ROBOT_Z), (0.0, 0.0, math.sin(h), math.cos(h)), physicsClientId=self.client
        )
        p.resetBaseVelocity(self.robot, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), physicsClientId=self.client)

    def substep(self, vx: float, vy: float, wz: float) -> bool:
        """Advance 1/60 s with a world-frame planar velocity; return whether the robot touches a wall or obstacle.

        :param vx: velocity along x (m/s)
        :param vy: velocity along y (m/s)
        :param wz: turn rate (rad/s)
        :return: ``True`` if a wall or an obstacle is in contact after the substep (the dock does not count)
        """
        cid, robot = self.client, self.robot
        p.resetBaseVelocity(robot, (vx, vy, 0.0), (0.0, 0.0, wz), physicsClientId=cid)
        p.stepSimulation(physicsClientId=cid)
        pos, q = p.getBasePositionAndOrientation(robot, physicsClientId=cid)
        qx, qy, qz, qw = q
        self.x, self.y = pos[0], pos[1]
        self.yaw = math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
        h = self.yaw / 2
        p.resetBasePositionAndOrientation(
            robot, (self.x, self.y, ROBOT_Z), (0.0, 0.0, math.sin(h), math.cos(h)), physicsClientId=cid
        )
        contacts = p.getContactPoints(bodyA=robot, physicsClientId=cid)
        if not contacts:
            return False
        blocking = self._blocking
        return any(c[2] in blocking for c in contacts)

    def range_readings(self, n_rays: int, max_range: float) -> list[float]:
        """Distances from the robot's rim to the nearest wall, obstacle or dock along ``n_rays`` directions.

        Ray ``i`` points at ``yaw + 2 pi i / n_rays``; readings are scaled to ``[0, 1]`` by ``max_range``.

        :param n_rays: number of rays
        :param max_range: range beyond the rim that reads 1 (m)
        :return: the scaled readings
        """
        starts, ends = [], []
        for i in range(n_rays):
            a = self.yaw + 2.0 * math.pi * i / n_rays
            c, s = math.cos(a), math.sin(a)
            r0 = ROBOT_RADIUS + 0.002
            starts.append((self.x + c * r0, self.y + s * r0, ROBOT_Z))
            ends.append((self.x + c * (r0 + max_range), self.y + s * (r0 + max_range), ROBOT_Z))
        hits = p.rayTestBatch(starts, ends, physicsClientId=self.client)
        return [h[2] if h[0] >= 0 else 1.0 for h in hits]

    # ------------------------------------------------------------------ cameras
    def camera_view_matrix(self) -> tuple[float, ...]:
        """View matrix of the front camera: at the front rim, 8 cm high, pitched up by about 6 degrees."""
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        ex, ey, ez = self.x + c * (ROBOT_RADIUS + 0.005), self.y + s * (ROBOT_RADIUS + 0.005), CAMERA_HEIGHT
        up = math.tan(CAMERA_PITCH)
        return tuple(
            p.computeViewMatrix((ex, ey, ez), (ex + c, ey + s, ez + up), (0.0, 0.0, 1.0), physicsClientId=self.client)
        )

    def render_camera_rgba(self) -> np.ndarray:
        """Front camera, TinyRenderer without shadows, floor not drawn: ``(S, S, 4)`` uint8 RGBA."""
        return self._camera_image()[0]

    def _camera_image(self) -> tuple[np.ndarray, np.ndarray]:
        s = self.image_size
        _, _, rgba, depth, _ = p.getCameraImage(
            s,
            s,
            self.camera_view_matrix(),
            self._projection,
            **_LIGHT,
            shadow=0,
            renderer=p.ER_TINY_RENDERER,
            flags=p.ER_NO_SEGMENTATION_MASK,
            physicsClientId=self.client,
        )
        return np.asarray(rgba, dtype=np.uint8).reshape(s, s, 4), np.asarray(depth).reshape(s, s)

    def render_camera_gray(self) -> np.ndarray:
        """Front camera as luminance: ``(S, S, 1)`` uint8.

        Pixels where nothing was drawn (depth at the far plane) show the floor below the horizon and the
        renderer's white background above it: inside the closed room every ray below the horizon meets the
        floor unless something else is in front of it, so this equals drawing the floor, for a third less.
        """
        rgba, depth = self._camera_image()
        rgba16 = rgba.astype(np.uint16)
        luma = self._luma
        gray = ((rgba16[:, :, 0] * luma[0] + rgba16[:, :, 1] * luma[1] + rgba16[:, :, 2] * luma[2]) >> 8).astype(
            np.uint8
        )
        empty = depth >= 1.0
        gray[empty] = self._background[empty]
        return gray[:, :, None]

    def render_overhead(self) -> np.ndarray:
        """Colour view from above the room centre: ``(R, R, 3)`` uint8 (R is ``render_size``)."""
        assert self.layout is not None, "build a layout first"
        r = self.render_size
        extent = max(self.layout.width, self.layout.depth) / 2 + 0.3
        height = 8.0
        fov = math.degrees(2.0 * math.atan(extent / height))
        cid = self.client
        p.changeVisualShape(self.floor, -1, rgbaColor=_FLOOR_RGBA, physicsClientId=cid)
        view = p.computeViewMatrix((0.0, 0.0, height), (0.0, 0.0, 0.0), (0.0, 1.0, 0.0), physicsClientId=cid)
        proj = p.computeProjectionMatrixFOV(fov, 1.0, 1.0, 20.0, physicsClientId=cid)
        _, _, rgba, _, _ = p.getCameraImage(
            r,
            r,
            view,
            proj,
            **_LIGHT,
            shadow=0,
            renderer=p.ER_TINY_RENDERER,
            flags=p.ER_NO_SEGMENTATION_MASK,
            physicsClientId=cid,
        )
        p.changeVisualShape(self.floor, -1, rgbaColor=(0.0, 0.0, 0.0, 0.0), physicsClientId=cid)
        return np.asarray(rgba, dtype=np.uint8).reshape(r, r, 4)[:, :, :3].copy()

    # ------------------------------------------------------------------ teardown
    def close(self) -> None:
        """Disconnect the client; calling it again does nothing."""
        if self.client >= 0:
            try:
                p.disconnect(physicsClientId=self.client)
            finally:
                self.client = -1
