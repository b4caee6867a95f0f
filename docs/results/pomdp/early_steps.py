"""One-off (docs/results/pomdp/README.md, section 6): how fast does a trained AERR-SAC latent find Pendulum-V's
hidden angle within an episode? An MLP probe maps mu_t to (cos th, sin th); it is fitted on 40 random-action
episodes (env seeds 20000+) and scored (R2 of cos th, of sin th) on 40 others (seeds 30000+) by the step t of
the episode. Compare masked_start.py: a perfect memory that needs K steps.

    python docs/results/pomdp/early_steps.py MODEL.zip
"""

import sys

import gymnasium as gym
import numpy as np
import torch as th

import envs  # noqa: F401  (registers the -P / -V ids)
from sb3_aerr import SAC

th.set_num_threads(1)
policy = SAC.load(sys.argv[1], device="cpu").policy
policy.set_training_mode(False)
BUCKETS = ((0, 1), (1, 3), (3, 5), (5, 10), (10, 20), (20, 200))


def episodes(seed: int, n: int = 40) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    env = gym.make("Pendulum-V-v0")
    rng = np.random.default_rng(seed)
    xs, ys, steps = [], [], []
    for episode in range(n):
        obs, _ = env.reset(seed=seed + episode)
        memory = policy.initial_memory(1)
        for step in range(200):
            with th.no_grad():
                mu = policy.encode_step(th.as_tensor(obs[None], dtype=th.float32), memory).numpy()
            theta = env.unwrapped.state[0]
            xs.append(mu[0])
            ys.append([np.cos(theta), np.sin(theta)])
            steps.append(step)
            action = rng.uniform(-1, 1, (1, 1)).astype(np.float32)
            memory = policy.advance_memory(memory, mu, action)
            obs, *_ = env.step(action[0] * 2)
    return np.array(xs, np.float32), np.array(ys, np.float32), np.array(steps)


x_fit, y_fit, _ = episodes(20000)
x_test, y_test, steps = episodes(30000)
mean, std = x_fit.mean(0), x_fit.std(0) + 1e-6
th.manual_seed(0)
probe = th.nn.Sequential(th.nn.Linear(x_fit.shape[1], 128), th.nn.ReLU(), th.nn.Linear(128, 128), th.nn.ReLU(), th.nn.Linear(128, 2))
optimizer = th.optim.Adam(probe.parameters(), lr=1e-3)
xf, yf = th.as_tensor((x_fit - mean) / std), th.as_tensor(y_fit)
for _ in range(3000):
    index = th.randint(0, len(xf), (256,))
    loss = (probe(xf[index]) - yf[index]).pow(2).mean()
    optimizer.zero_grad()
    loss.backward()
    optimizer.step()
with th.no_grad():
    pred = probe(th.as_tensor((x_test - mean) / std)).numpy()
var = y_test.var(0)  # R2 against the variance over all steps
for lo, hi in BUCKETS:
    rows = (steps >= lo) & (steps < hi)
    r2 = 1 - ((pred[rows] - y_test[rows]) ** 2).mean(0) / var
    print(f"steps {lo:3d}-{hi - 1:3d}: R2 cos {r2[0]:.3f}  sin {r2[1]:.3f}")
