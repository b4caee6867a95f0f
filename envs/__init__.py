"""Environments of sb3-aerr; importing this package registers them with Gymnasium.

Registered ids (all with a 500-step time limit at 10 Hz, i.e. 50 s; see :class:`envs.roomba_dock.RoombaDockEnv`):

- ``RoombaDock-v0``: 84x84 grayscale front camera, shaped reward;
- ``RoombaDock64-v0``: 64x64 grayscale front camera, shaped reward (cheaper on CPU);
- ``RoombaDockSparse-v0``: 84x84 camera, sparse reward (step cost and docking bonus only);
- ``RoombaDockState-v0``: privileged state vector (``obs_mode="state"``), shaped reward, no rendering.

This package does not import ``sb3_aerr``.
"""

import gymnasium as gym

from envs.roomba_dock import RoombaDockEnv

__all__ = ["RoombaDockEnv", "ENV_IDS"]

MAX_EPISODE_STEPS = 500

_VARIANTS: dict[str, dict[str, object]] = {
    "RoombaDock-v0": {},
    "RoombaDock64-v0": {"image_size": 64},
    "RoombaDockSparse-v0": {"reward_mode": "sparse"},
    "RoombaDockState-v0": {"obs_mode": "state"},
}
ENV_IDS = tuple(_VARIANTS)

for _env_id, _kwargs in _VARIANTS.items():
    if _env_id not in gym.registry:
        gym.register(
            id=_env_id,
            entry_point="envs.roomba_dock:RoombaDockEnv",
            max_episode_steps=MAX_EPISODE_STEPS,
            kwargs=_kwargs,
        )
