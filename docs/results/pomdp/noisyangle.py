"""One-off (docs/results/pomdp/README.md, section 5): SB3 SAC on Pendulum's full state with i.i.d. Gaussian
noise of standard deviations SD_COS and SD_SIN on the observed (cos th, sin th), 10 evaluation episodes
every 2500 steps on env seed 10000 (the diagnostic protocol).

    python docs/results/pomdp/noisyangle.py SD_COS SD_SIN
"""

import sys

import gymnasium as gym
import numpy as np
import torch as th
from stable_baselines3 import SAC
from stable_baselines3.common.evaluation import evaluate_policy

th.set_num_threads(1)
sd_cos, sd_sin = float(sys.argv[1]), float(sys.argv[2])


class NoisyAngle(gym.ObservationWrapper):
    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self.rng = np.random.default_rng(0)

    def observation(self, observation: np.ndarray) -> np.ndarray:
        noisy = observation.copy()
        noisy[:2] += self.rng.normal(0, (sd_cos, sd_sin))
        return noisy


def make() -> gym.Env:
    return NoisyAngle(gym.make("Pendulum-v1"))


model = SAC("MlpPolicy", make(), seed=0)
for _ in range(4):
    model.learn(2500, reset_num_timesteps=False)
    env = make()
    env.reset(seed=10000)
    print(sd_cos, sd_sin, model.num_timesteps, evaluate_policy(model, env, 10)[0], flush=True)
