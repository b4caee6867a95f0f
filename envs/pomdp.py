"""
Partially observed versions of standard control tasks: the POMDP benchmark of pomdp-baselines.

Ni, Eysenbach and Salakhutdinov, 2022, "Recurrent Model-Free RL Can Be a Strong Baseline for Many
POMDPs" (https://arxiv.org/abs/2110.05038, code https://github.com/twni2016/pomdp-baselines) turn a
fully observed task into a POMDP by keeping only some dimensions of its state vector: ``-P``
tasks observe positions and angles only, ``-V`` tasks velocities only. The indices below are
copied from their ``envs/pomdp/__init__.py`` (commit ``28cb5dda93d8182fbe3e3055b39f839b1274aa94``):

- ``Pendulum-P-v0``: ``(cos th, sin th)``, ``Pendulum-V-v0``: ``(th_dot,)`` of ``Pendulum-v1``;
- ``LunarLanderContinuous-P-v0``: ``(x, y, angle, left leg contact, right leg contact)``,
  ``LunarLanderContinuous-V-v0``: ``(vx, vy, angular velocity, left leg, right leg)``. The same
  indices as their ``LunarLander-P/-V-v0``, which wrap the *discrete* ``LunarLander-v2``; here
  the base is Gymnasium's continuous ``LunarLanderContinuous-v3`` (needs ``pip install box2d pygame``);
- ``HopperBullet-P/-V-v0``, ``Walker2DBullet-P/-V-v0``, ``HalfCheetahBullet-P/-V-v0`` and
  ``AntBullet-P/-V-v0``: their ``HopperBLT-P/-V-v0`` etc. on pybullet-envs-gymnasium's
  ``HopperBulletEnv-v0`` etc. (needs ``pip install pybullet-envs-gymnasium``), whose state is
  ``(z - z0, sin, cos of the angle to the target, 0.3 vx, 0.3 vy, 0.3 vz, roll, pitch)``, then a
  (position, speed) pair per joint, then the feet contacts: ``-P`` keeps positions, angles and
  contacts, ``-V`` the velocities.

Unlike their wrapper this one does not rescale actions (SB3 squashes and rescales them itself) and
keeps the base observation space's bounds at the kept indices. The time limits are the bases' and
theirs (200 steps for Pendulum, 1000 for the others).

Ids are registered by :func:`register_pomdp_envs`, by entry-point string: nothing optional
(Box2D, PyBullet) is imported until an env is made. This module does not import ``sb3_aerr``.
"""

from __future__ import annotations

import dataclasses
import importlib
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

__all__ = [
    "POMDP_TASKS",
    "PomdpTask",
    "MaskedObservation",
    "make_pomdp_env",
    "register_pomdp_envs",
    "base_env_id",
    "import_base_dependency",
]

#: The pip command that installs each optional dependency (the ``pomdp`` extra has them all).
INSTALL_HINTS = {
    "box2d": "pip install box2d pygame  (or pip install 'sb3-aerr[pomdp]')",
    "pybullet_envs_gymnasium": "pip install pybullet-envs-gymnasium  (or pip install 'sb3-aerr[pomdp]')",
}


@dataclass(frozen=True)
class PomdpTask:
    """
    One partially observed task: a base env and the state dimensions it keeps.

    :param base_id: the fully observed Gymnasium id
    :param indices: the kept dimensions of the base observation, in order
    :param max_episode_steps: the time limit (the base's)
    :param requires: the optional dependency the base needs (a key of :data:`INSTALL_HINTS`), if any
    """

    base_id: str
    indices: tuple[int, ...]
    max_episode_steps: int
    requires: str | None = None


_LOCOMOTION_INDICES: dict[str, dict[str, tuple[int, ...]]] = {
    # pomdp-baselines envs/pomdp/__init__.py: HopperBLT (15 dims, one foot), WalkerBLT (22, two feet),
    # HalfCheetahBLT (26, six feet contacts), AntBLT (28, four feet).
    "Hopper": {"P": (0, 1, 2, 6, 7, 8, 10, 12, 14), "V": (3, 4, 5, 9, 11, 13)},
    "Walker2D": {"P": (0, 1, 2, 6, 7, 8, 10, 12, 14, 16, 18, 20, 21), "V": (3, 4, 5, 9, 11, 13, 15, 17, 19)},
    "HalfCheetah": {
        "P": (0, 1, 2, 6, 7, 8, 10, 12, 14, 16, 18, 20, 21, 22, 23, 24, 25),
        "V": (3, 4, 5, 9, 11, 13, 15, 17, 19),
    },
    "Ant": {
        "P": (0, 1, 2, 6, 7, 8, 10, 12, 14, 16, 18, 20, 22, 24, 25, 26, 27),
        "V": (3, 4, 5, 9, 11, 13, 15, 17, 19, 21, 23),
    },
}

#: Every registered task, by id.
POMDP_TASKS: dict[str, PomdpTask] = {
    "Pendulum-P-v0": PomdpTask("Pendulum-v1", (0, 1), 200),  # cos th, sin th
    "Pendulum-V-v0": PomdpTask("Pendulum-v1", (2,), 200),  # th_dot
    # x, y, angle, leg contacts / vx, vy, angular velocity, leg contacts
    "LunarLanderContinuous-P-v0": PomdpTask("LunarLanderContinuous-v3", (0, 1, 4, 6, 7), 1000, "box2d"),
    "LunarLanderContinuous-V-v0": PomdpTask("LunarLanderContinuous-v3", (2, 3, 5, 6, 7), 1000, "box2d"),
    **{
        f"{robot}Bullet-{kind}-v0": PomdpTask(f"{robot}BulletEnv-v0", indices, 1000, "pybullet_envs_gymnasium")
        for robot, kinds in _LOCOMOTION_INDICES.items()
        for kind, indices in kinds.items()
    },
}


class MaskedObservation(gym.ObservationWrapper):
    """
    Observe only some dimensions of a 1-D ``Box`` observation.

    :param env: the fully observed env
    :param indices: the kept dimensions, in the order they are observed (distinct, in range)
    :raises ValueError: the observation space is not a 1-D ``Box``, or an index is out of range or repeated
    """

    def __init__(self, env: gym.Env, indices: Sequence[int]) -> None:
        super().__init__(env)
        space = env.observation_space
        if not isinstance(space, spaces.Box) or len(space.shape) != 1:
            raise ValueError(f"MaskedObservation needs a 1-D Box observation space, got {space}")
        self.indices = _check_indices(indices, space.shape[0])
        self._index_array = np.asarray(self.indices, dtype=np.int64)
        self.observation_space = spaces.Box(
            low=space.low[self._index_array], high=space.high[self._index_array], dtype=space.dtype
        )

    def observation(self, observation: np.ndarray) -> np.ndarray:
        """The kept dimensions of ``observation``, as a new array."""
        return np.asarray(observation)[self._index_array].copy()


def _check_indices(indices: Sequence[int], size: int) -> tuple[int, ...]:
    """``indices`` as a tuple of ints after checking them against a ``size``-dimensional observation."""
    try:
        items = list(indices)
    except TypeError as error:
        raise ValueError(f"indices must be a sequence of integers, got {indices!r}") from error
    if not all(isinstance(i, (int, np.integer)) and not isinstance(i, (bool, np.bool_)) for i in items):
        raise ValueError(f"indices must be integers, got {indices!r}")
    kept = tuple(int(i) for i in items)
    if not kept:
        raise ValueError("indices must keep at least one dimension")
    bad = [i for i in kept if not 0 <= i < size]
    if bad:
        raise ValueError(f"indices {bad} are out of range for a {size}-dimensional observation (0..{size - 1})")
    if len(set(kept)) != len(kept):
        raise ValueError(f"indices must be distinct, got {list(kept)}")
    return kept


def _import_dependency(name: str, env_id: str) -> None:
    """Import an optional dependency of ``env_id``, with an ``ImportError`` naming the pip command."""
    modules = ("Box2D", "pygame") if name == "box2d" else (name,)
    for module in modules:
        try:
            importlib.import_module(module)
        except ImportError as error:
            raise ImportError(
                f"{env_id} needs the optional dependency {module!r} ({error}): {INSTALL_HINTS[name]}"
            ) from error


def _dependency_of(env_id: str) -> str | None:
    """The optional dependency a base id needs, if known."""
    for task in POMDP_TASKS.values():
        if task.base_id == env_id:
            return task.requires
    if env_id.startswith(("LunarLander", "BipedalWalker", "CarRacing")):
        return "box2d"
    if "BulletEnv-" in env_id:
        return "pybullet_envs_gymnasium"
    return None


def import_base_dependency(env_id: str) -> None:
    """
    Import the optional module that registers a base id (``pybullet_envs_gymnasium`` for
    ``HopperBulletEnv-v0`` etc., Box2D for LunarLander), so that ``gym.make(env_id)`` of the fully
    observed base works as it does for the tasks. Nothing happens for ids that need nothing.

    :param env_id: a Gymnasium id, e.g. a :attr:`PomdpTask.base_id`
    :raises ImportError: the dependency is not installed (names the ``pip install``)
    """
    requires = _dependency_of(env_id)
    if requires is not None:
        _import_dependency(requires, env_id)


def make_pomdp_env(env_id: str, indices: Sequence[int], render_mode: str | None = None, **kwargs: Any) -> gym.Env:
    """
    The base env ``env_id``, observed through :class:`MaskedObservation`. This is the entry point
    of every id of :data:`POMDP_TASKS`; the base is made without its time limit, order enforcing
    and checker, which ``gym.make`` of the partially observed id adds around the mask.

    :param env_id: the base Gymnasium id (imports its optional dependency first)
    :param indices: the kept dimensions of the base observation
    :param render_mode: passed to the base env
    :param kwargs: extra keyword arguments of the base env
    :return: the partially observed env
    :raises ImportError: the base needs an optional dependency that is not installed (names the ``pip install``)
    :raises ValueError: ``env_id`` is not registered, or ``indices`` do not fit its observation
    """
    import_base_dependency(env_id)
    if env_id not in gym.registry:
        similar = [name for name in gym.registry if name.split("-")[0] == env_id.split("-")[0]]
        hint = f" (registered: {', '.join(similar)})" if similar else ""
        raise ValueError(f"unknown base env id {env_id!r}{hint}")
    spec = dataclasses.replace(gym.spec(env_id), max_episode_steps=None, order_enforce=False, disable_env_checker=True)
    env = gym.make(spec, render_mode=render_mode, **kwargs)
    try:
        return MaskedObservation(env, indices)
    except ValueError:
        env.close()
        raise


def base_env_id(task_id: str) -> str:
    """
    The fully observed id of a partially observed task.

    :param task_id: a key of :data:`POMDP_TASKS`
    :return: its base id, e.g. ``Pendulum-v1`` for ``Pendulum-P-v0``
    :raises ValueError: ``task_id`` is not a task of :data:`POMDP_TASKS`
    """
    if task_id not in POMDP_TASKS:
        raise ValueError(f"unknown POMDP task {task_id!r}; choose from {', '.join(POMDP_TASKS)}")
    return POMDP_TASKS[task_id].base_id


def register_pomdp_envs() -> list[str]:
    """
    Register every task of :data:`POMDP_TASKS` with Gymnasium (an id already registered is left
    as it is). Imports nothing optional.

    :return: the ids of :data:`POMDP_TASKS`
    """
    for task_id, task in POMDP_TASKS.items():
        if task_id not in gym.registry:
            gym.register(
                id=task_id,
                entry_point="envs.pomdp:make_pomdp_env",
                max_episode_steps=task.max_episode_steps,
                kwargs={"env_id": task.base_id, "indices": list(task.indices)},
            )
    return list(POMDP_TASKS)
