"""Environments of sb3-aerr; importing this package registers them with Gymnasium.

Registered ids (all with a 500-step time limit at 10 Hz, i.e. 50 s; see :class:`envs.roomba_dock.RoombaDockEnv`):

- ``RoombaDock-v0``: 84x84 grayscale front camera, shaped reward;
- ``RoombaDock64-v0``: 64x64 grayscale front camera, shaped reward (cheaper on CPU);
- ``RoombaDockSparse-v0``: 84x84 camera, sparse reward (step cost and docking bonus only);
- ``RoombaDockState-v0``: privileged state vector (``obs_mode="state"``), shaped reward, no rendering;
- the POMDP benchmark's masked tasks, ``Pendulum-P-v0``, ``Pendulum-V-v0``,
  ``LunarLanderContinuous-P/-V-v0`` and ``{Hopper,Walker2D,HalfCheetah,Ant}Bullet-P/-V-v0``
  (:mod:`envs.pomdp`).

Registration is by entry-point string: importing this package is cheap and does not import
PyBullet, which loads when an env is first made (``gym.make``) or when ``RoombaDockEnv`` is
first read from this package. ``import sb3_aerr`` imports this package too, so the ids work in
``SAC(AERRPolicy, "RoombaDock-v0")`` and in ``SubprocVecEnv`` workers started by spawn or
forkserver from a script (each worker imports the script, and with it this package). Where the
workers cannot import the caller (a notebook, an interactive session), name the module in the id:
``gym.make("envs:RoombaDock-v0")``, which makes Gymnasium import this package first.

This package does not import ``sb3_aerr``.
"""

from typing import Any

import gymnasium as gym

from envs.pomdp import register_pomdp_envs

__all__ = ["RoombaDockEnv", "ENV_IDS", "register_envs"]

MAX_EPISODE_STEPS = 500

_VARIANTS: dict[str, dict[str, object]] = {
    "RoombaDock-v0": {},
    "RoombaDock64-v0": {"image_size": 64},
    "RoombaDockSparse-v0": {"reward_mode": "sparse"},
    "RoombaDockState-v0": {"obs_mode": "state"},
}
ENV_IDS = tuple(_VARIANTS)


def register_envs() -> None:
    """Register the RoombaDock ids with Gymnasium (ids already registered are left as they are)."""
    for env_id, kwargs in _VARIANTS.items():
        if env_id not in gym.registry:
            gym.register(
                id=env_id,
                entry_point="envs.roomba_dock:RoombaDockEnv",
                max_episode_steps=MAX_EPISODE_STEPS,
                kwargs=kwargs,
            )


def __getattr__(name: str) -> Any:
    # ``envs.RoombaDockEnv`` imports the simulator on first use only (PEP 562).
    if name == "RoombaDockEnv":
        from envs.roomba_dock import RoombaDockEnv

        return RoombaDockEnv
    raise AttributeError(f"module 'envs' has no attribute {name!r}")


register_envs()
register_pomdp_envs()
