"""One-off (docs/results/pomdp/README.md, section 6): SB3 SAC on a 3-d state decoded from a trained AERR
model's frozen latent, against SB3 SAC on that 32-d latent itself (frozen_latent.py). An MLP probe is
fitted on random-action episodes (the true angle read from the env) to map mu_t to (cos th, sin th);
the wrapper feeds SAC (probe cos, probe sin, observed thdot). If SAC learns here and not on mu_t, the
latent holds the angle well enough and what stops SAC is the form of the code.

    python docs/results/pomdp/decoded_state.py MODEL.zip [--mask-steps K]

``--mask-steps K``: the probe's angle is replaced by zeros and a flag for the first K steps of each
episode, as masked_start.py hides the true angle, so that the two differ only in the angle after step K.
"""

import sys

import gymnasium as gym
import numpy as np
import torch as th
from stable_baselines3 import SAC as SB3SAC
from stable_baselines3.common.evaluation import evaluate_policy

import envs  # noqa: F401  (registers the -P / -V ids)
from sb3_aerr import SAC

th.set_num_threads(1)
MASK_STEPS = int(sys.argv[sys.argv.index("--mask-steps") + 1]) if "--mask-steps" in sys.argv else None
policy = SAC.load(sys.argv[1], device="cpu").policy
policy.set_training_mode(False)


def encode(obs: np.ndarray, memory):
    with th.no_grad():
        return policy.encode_step(th.as_tensor(obs[None], dtype=th.float32), memory).numpy()


# 1. The probe: 40 random-action episodes (env seeds 20000+), rows from step 20 on.
env = gym.make("Pendulum-V-v0")
rng = np.random.default_rng(0)
xs, ys = [], []
for episode in range(40):
    obs, _ = env.reset(seed=20000 + episode)
    memory = policy.initial_memory(1)
    for step in range(200):
        mu = encode(obs, memory)
        theta = env.unwrapped.state[0]
        if step >= 20:
            xs.append(mu[0])
            ys.append([np.cos(theta), np.sin(theta)])
        action = rng.uniform(-1, 1, (1, 1)).astype(np.float32)
        memory = policy.advance_memory(memory, mu, action)
        obs, *_ = env.step(action[0] * 2)
x, y = th.as_tensor(np.array(xs), dtype=th.float32), th.as_tensor(np.array(ys), dtype=th.float32)
mean, std = x.mean(0), x.std(0) + 1e-6
th.manual_seed(0)
probe = th.nn.Sequential(
    th.nn.Linear(x.shape[1], 128), th.nn.ReLU(), th.nn.Linear(128, 128), th.nn.ReLU(), th.nn.Linear(128, 2)
)
optimizer = th.optim.Adam(probe.parameters(), lr=1e-3)
half = len(x) // 2
for _ in range(3000):
    index = th.randint(0, half, (256,))
    loss = (probe((x[index] - mean) / std) - y[index]).pow(2).mean()
    optimizer.zero_grad()
    loss.backward()
    optimizer.step()
with th.no_grad():
    pred = probe((x[half:] - mean) / std)
r2 = 1 - ((pred - y[half:]) ** 2).mean(0) / y[half:].var(0)
print("probe R2 (cos, sin), held-out half:", r2.numpy().round(3), flush=True)


class DecodedState(gym.Wrapper):
    """Observations replaced by (probe cos th, probe sin th, thdot) of the frozen encoder's mu_t."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        size = 3 if MASK_STEPS is None else 4  # (cos, sin, thdot) and, when masking, the flag "hidden"
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (size,), np.float32)

    def _decode(self, obs: np.ndarray) -> np.ndarray:
        self.mu = encode(obs, self.memory)
        with th.no_grad():
            angle = probe((th.as_tensor(self.mu) - mean) / std).numpy()[0]
        if MASK_STEPS is None:
            return np.r_[angle, obs].astype(np.float32)
        hidden = self.t < MASK_STEPS
        return np.r_[angle * (not hidden), obs, float(hidden)].astype(np.float32)

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self.memory = policy.initial_memory(1)
        self.t = 0
        return self._decode(obs), info

    def step(self, action):
        self.memory = policy.advance_memory(self.memory, self.mu, policy.scale_action(np.asarray(action)[None]))
        obs, reward, terminated, truncated, info = self.env.step(action)
        self.t += 1
        return self._decode(obs), reward, terminated, truncated, info


model = SB3SAC("MlpPolicy", DecodedState(gym.make("Pendulum-V-v0")), seed=0)
for _ in range(4):
    model.learn(2500, reset_num_timesteps=False)
    eval_env = DecodedState(gym.make("Pendulum-V-v0"))
    eval_env.reset(seed=10000)
    mean_return, std_return = evaluate_policy(model, eval_env, n_eval_episodes=10)
    print(f"{model.num_timesteps} steps: {mean_return:.1f} +- {std_return:.1f}", flush=True)
