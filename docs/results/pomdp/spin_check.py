"""One-off (docs/results/pomdp/README.md, section 5): what a trained AERR-SAC agent does on Pendulum-V.
8 deterministic episodes on the benchmark's evaluation seeds (1000000+): the return, the first step
near the top (cos th > 0.95), the share of steps there, the mean reward of the last 100 steps, and
for the first episode the turns over the last 100 steps.

    python docs/results/pomdp/spin_check.py MODEL.zip
"""

import sys

import gymnasium as gym
import numpy as np

import envs  # noqa: F401  (registers the -P / -V ids)
from sb3_aerr import SAC

model = SAC.load(sys.argv[1], device="cpu")
env = gym.make("Pendulum-V-v0")
for episode in range(8):
    obs, _ = env.reset(seed=1000000 + episode)
    state, start, total, cosines, rewards, angles = None, True, 0.0, [], [], []
    for _ in range(200):
        action, state = model.predict(obs, state, episode_start=np.array([start]), deterministic=True)
        start = False
        obs, reward, _, _, _ = env.step(action)
        total += reward
        theta = env.unwrapped.state[0]
        cosines.append(np.cos(theta))
        rewards.append(reward)
        angles.append(theta)
    cosines = np.array(cosines)
    up = np.where(cosines > 0.95)[0]
    line = (
        f"episode {episode}: return {total:.0f}, first near the top at step {up[0] if len(up) else None}, "
        f"share near the top {np.mean(cosines > 0.95):.2f}, mean reward of the last 100 steps {np.mean(rewards[100:]):.2f}"
    )
    if episode == 0:
        unwrapped = np.unwrap(np.array(angles))
        line += f", turns in the last 100 steps {(unwrapped[-1] - unwrapped[100]) / (2 * np.pi):.2f}"
    print(line)
