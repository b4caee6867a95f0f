"""One-off (docs/results/pomdp/README.md, section 6): a compact readout of AERR's latent found without the
true angle. On a trained agent's replay buffer (fresh recurrent latents mu_t of its frozen encoder), a linear
map P: mu_t -> K dims is trained with two MLP heads on (P mu_t, A_t) that predict the reward R_t and the next
observation O_{t+1} (both replay data, standardised). SB3 SAC then learns on P mu_t (standardised), as
decoded_state.py does on a probe of the true angle, 10 evaluation episodes every 2500 steps on env seed 10000.

    python docs/results/pomdp/reward_readout.py DIR [K] [--delta]   # DIR: model.zip and buffer.pkl (staleness.py)

With ``--delta`` the heads predict the change O_{t+1} - O_t instead of O_{t+1} (on Pendulum-V it is
linear in sin th, which O_{t+1} itself, dominated by O_t, hardly weighs).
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
DELTA = "--delta" in sys.argv
args = [arg for arg in sys.argv[1:] if arg != "--delta"]
directory = args[0]
K = int(args[1]) if len(args) > 1 else 4
model = SAC.load(directory + "/model", device="cpu")
model.load_replay_buffer(directory + "/buffer")
buffer, policy = model.replay_buffer, model.policy
policy.set_training_mode(False)

# Fresh recurrent latents over every complete stored episode (env 0), with A_t, R_t and O_{t+1}.
n = buffer.size()
starts = np.array([r for r in np.flatnonzero(buffer.episode_steps[:n, 0] == 0) if r + 200 <= n])
memory = policy.initial_memory(len(starts))
latents, actions, rewards, next_obs = [], [], [], []
with th.no_grad():
    for step in range(200):
        rows = starts + step
        mu = policy.encode_step(th.as_tensor(buffer.observations[""][rows, 0]), memory).numpy()
        memory = policy.advance_memory(memory, mu, buffer.actions[rows, 0])
        latents.append(mu)
        actions.append(buffer.actions[rows, 0])
        rewards.append(buffer.rewards[rows, 0, None])
        if step < 199:
            following = buffer.observations[""][rows + 1, 0]
        else:
            following = np.stack([buffer.terminal_observations[(int(r), 0)][""] for r in rows])
        next_obs.append(following - buffer.observations[""][rows, 0] if DELTA else following)
x = th.as_tensor(np.concatenate(latents))
a = th.as_tensor(np.concatenate(actions))
y = th.as_tensor(np.concatenate([np.concatenate(rewards), np.concatenate(next_obs)], 1))
x_mean, x_std = x.mean(0), x.std(0) + 1e-6
y = (y - y.mean(0)) / (y.std(0) + 1e-6)
th.manual_seed(0)
readout = th.nn.Linear(x.shape[1], K)
heads = th.nn.Sequential(th.nn.Linear(K + a.shape[1], 256), th.nn.ReLU(), th.nn.Linear(256, 256), th.nn.ReLU(), th.nn.Linear(256, y.shape[1]))
optimizer = th.optim.Adam([*readout.parameters(), *heads.parameters()], lr=1e-3)
for it in range(4000):
    index = th.randint(0, len(x), (256,))
    loss = (heads(th.cat([readout((x[index] - x_mean) / x_std), a[index]], 1)) - y[index]).pow(2).mean(0)
    optimizer.zero_grad()
    loss.sum().backward()
    optimizer.step()
print(f"K={K} delta={DELTA}: {len(x)} rows; final MSE (standardised) reward {loss[0]:.3f}, next obs {loss[1]:.3f}", flush=True)
with th.no_grad():
    r = readout((x - x_mean) / x_std)
r_mean, r_std = r.mean(0), r.std(0) + 1e-6


class Readout(gym.Wrapper):
    """Observations replaced by the standardised readout P mu_t of the frozen encoder's latent."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (K,), np.float32)

    def _read(self, obs: np.ndarray) -> np.ndarray:
        with th.no_grad():
            self.mu = policy.encode_step(th.as_tensor(obs[None], dtype=th.float32), self.memory).numpy()
            return ((readout((th.as_tensor(self.mu) - x_mean) / x_std) - r_mean) / r_std).numpy()[0]

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self.memory = policy.initial_memory(1)
        return self._read(obs), info

    def step(self, action):
        self.memory = policy.advance_memory(self.memory, self.mu, policy.scale_action(np.asarray(action)[None]))
        obs, reward, terminated, truncated, info = self.env.step(action)
        return self._read(obs), reward, terminated, truncated, info


agent = SB3SAC("MlpPolicy", Readout(gym.make("Pendulum-V-v0")), seed=0)
for _ in range(4):
    agent.learn(2500, reset_num_timesteps=False)
    eval_env = Readout(gym.make("Pendulum-V-v0"))
    eval_env.reset(seed=10000)
    mean_return, std_return = evaluate_policy(agent, eval_env, n_eval_episodes=10, warn=False)
    print(f"K={K} delta={DELTA} {agent.num_timesteps} steps: {mean_return:.1f} +- {std_return:.1f}", flush=True)
