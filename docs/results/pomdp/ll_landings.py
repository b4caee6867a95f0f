"""
One-off diagnostic of the POMDP issue (docs/results/pomdp/README.md, section 24): does a LunarLander checkpoint land
or hover? Drives it for N episodes (deterministic actions, env seeds from 3000000, never used by the benchmark) and
prints the mean return, the episode lengths and how many episodes ended with the lander at rest (the env's final
reward of +100).

    python docs/results/pomdp/ll_landings.py runs/ll300/LunarLanderContinuous-P-v0/aerr_sac/seed0/model.zip \
        LunarLanderContinuous-P-v0 10
    python docs/results/pomdp/ll_landings.py runs/ll300/LunarLanderContinuous-v3/sac_oracle/seed0/model.zip \
        LunarLanderContinuous-v3 10

A path with ``aerr`` in it loads as AERR-SAC (acting with memory), any other as SB3's SAC.
"""

import sys

import gymnasium as gym
import numpy as np
import torch as th
from stable_baselines3 import SAC as SB3SAC

from envs.pomdp import register_pomdp_envs
from sb3_aerr import SAC


def main() -> None:
    th.set_num_threads(1)
    register_pomdp_envs()
    path, task = sys.argv[1], sys.argv[2]
    episodes = int(sys.argv[3]) if len(sys.argv) > 3 else 10
    aerr = "aerr" in path
    model = (SAC if aerr else SB3SAC).load(path, device="cpu")
    env = gym.make(task)
    returns, lengths, landed = [], [], 0
    for episode in range(episodes):
        obs, _ = env.reset(seed=3_000_000 + episode)
        state, start, total, steps, done = None, np.ones(1, dtype=bool), 0.0, 0, False
        while not done:
            action, state = (
                model.predict(obs, state, start, deterministic=True) if aerr else model.predict(obs, deterministic=True)
            )
            start = np.zeros(1, dtype=bool)
            obs, reward, terminated, truncated, _ = env.step(action)
            total, steps, done = total + float(reward), steps + 1, terminated or truncated
        returns.append(total)
        lengths.append(steps)
        landed += int(terminated and reward >= 100)  # LunarLander's +100 for coming to rest
    print(
        f"{path}: return {np.mean(returns):.1f} +- {np.std(returns):.1f}, length {np.mean(lengths):.0f} "
        f"(min {min(lengths)}, max {max(lengths)}), ended at rest with +100: {landed}/{episodes}"
    )


if __name__ == "__main__":
    main()
