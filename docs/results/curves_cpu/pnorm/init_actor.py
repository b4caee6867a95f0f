"""The initial (untrained) actor of each training seed, the CPU config with one env and posterior_norm='layer' (as the
layer-norm runs): its deterministic actions along one fixed random walk. Usage: python init_actor.py SEED [SEED ...]"""
import sys, tempfile, numpy as np, torch as th, gymnasium as gym
th.set_num_threads(1)
import envs  # noqa
from sb3_aerr.bench import curves
env = gym.make("RoombaDock-v0", image_size=36)
rng = np.random.default_rng(0)
obs_seq = []
for ep in range(3):
    o, _ = env.reset(seed=777 + ep)
    for t in range(150):
        obs_seq.append((o, t == 0))
        o, r, term, trunc, _ = env.step(rng.uniform(-1, 1, 2).astype(np.float32))
for seed in [int(s) for s in sys.argv[1:]]:
    with tempfile.TemporaryDirectory() as d:
        params = {"n_envs": 1, "train_freq": 2, "policy_kwargs": {"posterior_norm": "layer"}}
        m = curves._manager("aerr_sac", seed, d, "cpu", "RoombaDock-v0", "cpu", params)
        model, _ = m.setup_experiment()
        state, acts = None, []
        for o, start in obs_seq:
            a, state = model.predict(o[None], state=state, episode_start=np.array([start]), deterministic=True)
            acts.append(a[0])
        acts = np.array(acts)
        print(f"seed {seed}: forward mean {acts[:, 0].mean():+.2f} (sd {acts[:, 0].std():.2f}), "
              f"turn mean {acts[:, 1].mean():+.2f} (sd {acts[:, 1].std():.2f}), |turn| {np.abs(acts[:, 1]).mean():.2f}", flush=True)
