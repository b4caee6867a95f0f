"""One-off (docs/results/pomdp/README.md, section 5): probes of a trained AERR-SAC agent's mu_t on 40 of its own
stochastic Pendulum-V episodes (env seeds 20000+), with probe_offline.probes. Run from the repository root:

    python docs/results/pomdp/onpolicy_probe.py MODEL.zip
"""
import sys, numpy as np, gymnasium as gym, torch as th, envs
sys.path.insert(0, "docs/results/pomdp")
from probe_offline import probes
from sb3_aerr import SAC
th.set_num_threads(1)
m = SAC.load(sys.argv[1], device="cpu"); pol = m.policy
env = gym.make("Pendulum-V-v0"); L, S, T = [], [], []
for ep in range(40):
    obs, _ = env.reset(seed=20000 + ep); mem = pol.initial_memory(1)
    for t in range(200):
        with th.no_grad():
            mu, inp = pol.act_step(th.as_tensor(obs[None]), mem)
            a = m.actor(inp, deterministic=False).numpy()
        L.append(mu.numpy()[0]); s = env.unwrapped.state; S.append([np.cos(s[0]), np.sin(s[0]), s[1]]); T.append(t)
        mem = pol.advance_memory(mem, mu.numpy(), a)
        obs, *_ = env.step(pol.unscale_action(a)[0])
L, S, T = np.array(L), np.array(S), np.array(T)
print({k: round(v, 4) for k, v in probes(L, S, T).items()})
up = S[:, 0] > 0.9
print("frac of steps near top", up.mean())
