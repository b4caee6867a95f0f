"""One-off (docs/results/pomdp/README.md, section 5): SB3 SAC on the latent mu_t of a trained AERR-SAC
model's frozen encoder, run recurrently inside an observation wrapper; 10 evaluation episodes every
2500 steps on env seed 10000 (the diagnostic protocol). Does SAC learn on that latent once it stops
moving?

    python docs/results/pomdp/frozen_latent.py MODEL.zip [TASK_ID] [--standardize]

With ``--standardize`` (section 6) each dimension of mu_t is standardised by its mean and standard deviation
over 20 random-action episodes (env seeds 20000+), as the probes' inputs are. With ``--belief`` SAC reads the
posterior's log standard deviation beside its mean (a belief state: what the memory does not know yet).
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
aerr_model = SAC.load(sys.argv[1], device="cpu")
policy = aerr_model.policy
policy.set_training_mode(False)
STANDARDIZE = "--standardize" in sys.argv
BELIEF = "--belief" in sys.argv
args = [arg for arg in sys.argv[1:] if arg not in ("--standardize", "--belief")]
task = args[1] if len(args) > 1 else "Pendulum-V-v0"
WIDTH = policy.latent_dim * (2 if BELIEF else 1)
SHIFT, SCALE = np.zeros(WIDTH, np.float32), np.ones(WIDTH, np.float32)


def posterior_step(observation: th.Tensor, memory) -> tuple[np.ndarray, np.ndarray]:
    """Mean and log standard deviation of q(Z_t | O_t, A_{t-1}, first_t, C_t), as encode_step computes the mean."""
    lags = np.asarray(policy.lags)
    context = th.as_tensor(memory.latents[:, lags - 1])
    mask = th.as_tensor(memory.episode_steps[:, None] >= lags[None]).float()
    firsts = th.as_tensor(memory.episode_steps == 0).float().view(-1, 1)
    features = policy.aerr.extract_features(policy.aerr.preprocess(observation))
    posterior = policy.aerr.posterior_from_features(features, th.as_tensor(memory.prev_actions), firsts, context, mask)
    return posterior.mean.numpy(), posterior.log_std.numpy()


class FrozenLatent(gym.Wrapper):
    """Observations replaced by the frozen encoder's mu_t, the acting memory carried along."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (WIDTH,), np.float32)
        self.memory = policy.initial_memory(1)
        self.mu = np.zeros((1, policy.latent_dim), np.float32)

    def _encode(self, observation: np.ndarray) -> np.ndarray:
        with th.no_grad():
            self.mu, log_std = posterior_step(th.as_tensor(observation[None], dtype=th.float32), self.memory)
        read = np.concatenate([self.mu[0], log_std[0]]) if BELIEF else self.mu[0]
        return (read - SHIFT) / SCALE

    def reset(self, **kwargs):
        observation, info = self.env.reset(**kwargs)
        self.memory = policy.initial_memory(1)
        return self._encode(observation), info

    def step(self, action):
        self.memory = policy.advance_memory(self.memory, self.mu, policy.scale_action(np.asarray(action)[None]))
        observation, reward, terminated, truncated, info = self.env.step(action)
        return self._encode(observation), reward, terminated, truncated, info


def make() -> gym.Env:
    return FrozenLatent(gym.make(task))


if STANDARDIZE:
    probe_env, rows = make(), []
    probe_env.action_space.seed(0)
    for episode in range(20):
        latent, _ = probe_env.reset(seed=20000 + episode)
        done = False
        while not done:
            rows.append(latent)
            latent, _, terminated, truncated, _ = probe_env.step(probe_env.action_space.sample())
            done = terminated or truncated
    SHIFT, SCALE = np.mean(rows, 0), np.std(rows, 0) + 1e-6


model = SB3SAC("MlpPolicy", make(), seed=0)
for _ in range(4):
    model.learn(2500, reset_num_timesteps=False)
    env = make()
    env.reset(seed=10000)
    print(task, model.num_timesteps, evaluate_policy(model, env, 10)[0], flush=True)
