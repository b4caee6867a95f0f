"""Tiny tasks for tests and benchmarks: cheap, seeded, and each needing memory in a known way."""

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces


class BitMemoryEnv(gym.Env[np.ndarray, np.ndarray]):
    """
    Only the first observation of an episode carries a random bit; later ones carry none.

    Observation ``[cue, first, noise_1..noise_n]``: ``cue`` is ``+1`` or ``-1`` at the first step and ``0``
    afterwards. With ``reward_at_end`` the reward at each step after the first is
    ``-(a_t - cue / 2)^2``: an agent without memory can do no better than ``a_t = 0`` (reward
    ``-0.25`` a step), one that remembers the cue gets 0 (the target lies inside the action
    bounds, where SAC's squashed Gaussian reaches it).

    :param episode_length: steps per episode (the episode is then truncated)
    :param reward_at_end: give the memory-dependent reward (otherwise the reward is 0)
    :param cue_always: show the cue at every step (a Markov control task, for reference)
    :param noise_dim: uniform noise entries in each observation (they wash the cue out of an
        untrained recurrent encoder)
    """

    metadata: dict[str, Any] = {"render_modes": []}

    def __init__(
        self, episode_length: int = 24, reward_at_end: bool = False, noise_dim: int = 1, cue_always: bool = False
    ) -> None:
        self.observation_space = spaces.Box(-2.0, 2.0, (2 + noise_dim,), np.float32)
        self.noise_dim = noise_dim
        self.cue_always = cue_always
        self.action_space = spaces.Box(-1.0, 1.0, (1,), np.float32)
        self.episode_length = episode_length
        self.reward_at_end = reward_at_end
        self.bit = 1.0
        self.t = 0

    def _obs(self) -> np.ndarray:
        first = self.t == 0
        noise = self.np_random.uniform(-1, 1, self.noise_dim)
        cue = self.bit if first or self.cue_always else 0.0
        return np.array([cue, float(first), *noise], dtype=np.float32)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        self.bit = float(self.np_random.choice([-1.0, 1.0]))
        self.t = 0
        return self._obs(), {"bit": self.bit}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        reward = 0.0
        if self.reward_at_end and self.t > 0:
            reward = -float((np.clip(action[0], -1, 1) - self.bit / 2) ** 2)
        self.t += 1
        truncated = self.t >= self.episode_length
        return self._obs(), reward, False, truncated, {"bit": self.bit}


class CountingImageEnv(gym.Env[np.ndarray, np.ndarray]):
    """
    A deterministic 36x36 image env: a bright bar whose position is the step count, so that
    every frame of an episode differs and recall can be checked pixel by pixel.

    :param episode_length: steps per episode
    """

    metadata: dict[str, Any] = {"render_modes": []}

    def __init__(self, episode_length: int = 20) -> None:
        self.observation_space = spaces.Box(0, 255, (36, 36, 1), np.uint8)
        self.action_space = spaces.Box(-1.0, 1.0, (2,), np.float32)
        self.episode_length = episode_length
        self.t = 0
        self.offset = 0

    def _obs(self) -> np.ndarray:
        image = np.full((36, 36, 1), 30, dtype=np.uint8)
        column = (self.offset + 2 * self.t) % 36
        image[:, column : column + 2] = 220
        return image

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        self.t = 0
        self.offset = int(self.np_random.integers(0, 4)) * 9
        return self._obs(), {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        self.t += 1
        return self._obs(), 0.0, False, self.t >= self.episode_length, {}
