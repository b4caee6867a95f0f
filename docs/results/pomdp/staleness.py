"""One-off (docs/results/pomdp/README.md, section 6): how stale are the latents AERR-SAC trains on? Trains
AERR-SAC (the defaults) on Pendulum-V for STEPS steps (seed 0; skipped if DIR already holds model.zip and
buffer.pkl), then compares, on every complete episode of its buffer, the stored latents and the one-step
latents an update computes from the stored context (with and without a refresh run of N steps first)
with a fresh recurrent pass of the current encoder over the whole episode (what acting computes).

    python docs/results/pomdp/staleness.py DIR [STEPS]
"""
import os
import sys

import numpy as np
import torch as th

import envs  # noqa: F401
from sb3_aerr import SAC

th.set_num_threads(1)
d = sys.argv[1]
steps = int(sys.argv[2]) if len(sys.argv) > 2 else 10000
if not (os.path.exists(d + "/model.zip") and os.path.exists(d + "/buffer.pkl")):
    os.makedirs(d, exist_ok=True)
    trained = SAC("AERRPolicy", "Pendulum-V-v0", seed=0)
    trained.learn(steps)
    trained.save(d + "/model")
    trained.save_replay_buffer(d + "/buffer")
model = SAC.load(d + "/model", device="cpu")
model.load_replay_buffer(d + "/buffer")
buf, policy, aerr = model.replay_buffer, model.policy, model.policy.aerr
n = buf.size()
starts = [r for r in np.flatnonzero(buf.episode_steps[:n, 0] == 0) if r + 200 <= n and buf.episode_steps[r + 199, 0] == 199]
starts = np.array(starts)
print("episodes", len(starts))
T = 200
fresh = np.zeros((len(starts), T, policy.latent_dim), np.float32)
memory = policy.initial_memory(len(starts))
with th.no_grad():
    for s in range(T):
        rows = starts + s
        mu = policy.encode_step(th.as_tensor(buf.observations[""][rows, 0]), memory).numpy()
        memory = policy.advance_memory(memory, mu, buf.actions[rows, 0])
        fresh[:, s] = mu
stored = np.stack([buf.latents[starts + s, 0] for s in range(T)], 1)
def one_step(rows):
    inp = buf.encoder_inputs(rows, np.zeros_like(rows))
    with th.no_grad():
        f = aerr.extract_features(aerr.preprocess(inp.observations))
        return aerr.posterior_mean_from_features(f, inp.prev_actions, inp.firsts, inp.context, inp.context_mask).numpy()
train = np.stack([one_step(starts + s) for s in range(T)], 1)
scale = np.linalg.norm(fresh, axis=-1).mean()
def rel(a):
    e = np.linalg.norm(a - fresh, axis=-1) / scale
    return " ".join(f"{e[:, b:b+40].mean():.3f}" for b in range(0, T, 40)) + f" | all {e.mean():.3f}"
print("mean |mu| fresh", scale)
print("steps 0-39 40-79 ... : relative distance to the fresh recurrent latents")
print("stored           ", rel(stored))
print("one-step (train) ", rel(train))
for L in (4, 8, 16):
    saved = buf.latents.copy()

    # emulate: for every step t, run L steps before it then recompute t (done per t from the stored buffer)
    res = np.zeros_like(train)
    for s in range(T):
        buf.latents[:] = saved
        rows = starts + s
        model._refresh_run(rows, np.zeros_like(rows), L)
        res[:, s] = one_step(rows)
    buf.latents[:] = saved
    print(f"run {L:2d} then step ", rel(res))
