"""One-off (docs/results/pomdp/README.md, section 6): how much does not knowing the angle at the start of an
episode cost on Pendulum-V, for a perfect memory? SB3 SAC on Pendulum's full state, with (cos th, sin th)
zeroed for the first K steps of each episode (a flag says when they are), 10 evaluation episodes every 2500
steps on env seed 10000. A memory that needs K steps to infer the angle can do no better than this. With
HIDE=cos only cos th is zeroed for those K steps, sin th shows from step 2 on (what one velocity change
tells: Pendulum-V's memories read sin th at R2 0.93-0.98 from step 1-4 on, cos th only from step 10-20).

    python docs/results/pomdp/masked_start.py K [STEPS] [HIDE: angle (default) or cos] [SEED (default 0)]
"""

import sys

import gymnasium as gym
import numpy as np
import torch as th
from stable_baselines3 import SAC
from stable_baselines3.common.evaluation import evaluate_policy

th.set_num_threads(1)
K = int(sys.argv[1])
STEPS = int(sys.argv[2]) if len(sys.argv) > 2 else 10000
HIDE = sys.argv[3] if len(sys.argv) > 3 else "angle"
assert HIDE in ("angle", "cos"), HIDE
SEED = int(sys.argv[4]) if len(sys.argv) > 4 else 0


class MaskedStart(gym.Wrapper):
    """Full state, the angle zeroed (and flagged) for the first K steps."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (4,), np.float32)

    def _mask(self, obs: np.ndarray) -> np.ndarray:
        hidden = self.t < K
        angle = obs[:2].copy()
        if hidden and HIDE == "angle":
            angle[:] = 0.0
        elif hidden:  # cos th hidden; sin th from step 2 on
            angle[0] = 0.0
            angle[1] = angle[1] if self.t >= 2 else 0.0
        return np.r_[angle, obs[2], float(hidden)].astype(np.float32)

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self.t = 0
        return self._mask(obs), info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        self.t += 1
        return self._mask(obs), reward, terminated, truncated, info


model = SAC("MlpPolicy", MaskedStart(gym.make("Pendulum-v1")), seed=SEED)
for _ in range(STEPS // 2500):
    model.learn(2500, reset_num_timesteps=False)
    eval_env = MaskedStart(gym.make("Pendulum-v1"))
    eval_env.reset(seed=10000)
    mean_return, std_return = evaluate_policy(model, eval_env, n_eval_episodes=10, warn=False)
    print(f"K={K} hide={HIDE} seed={SEED} {model.num_timesteps} steps: {mean_return:.1f} +- {std_return:.1f}", flush=True)
