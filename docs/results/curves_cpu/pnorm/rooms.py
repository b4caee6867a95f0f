"""Training rooms of env seeds 0-4 (the k-th reset of the training env): start distance, dock in view, obstacles, scripted time to dock. Usage: python rooms.py [N_RESETS]"""
import sys, numpy as np, gymnasium as gym
import envs  # noqa
from envs.scripted import ScriptedDockingController as ScriptedController
n = int(sys.argv[1]) if len(sys.argv) > 1 else 60
for seed in range(5):
    env = gym.make("RoombaDock-v0", image_size=36).unwrapped
    ctrl = ScriptedController()
    d, view, ttd, obst = [], [], [], []
    for k in range(n):
        obs, info = env.reset(seed=seed if k == 0 else None)
        d.append(info["distance_to_dock"]); view.append(info["dock_in_view"])
        obst.append(len(env.layout.obstacles))
        ctrl.reset(env); t = None
        for _ in range(500):
            obs, r, term, trunc, info = env.step(ctrl.act(obs, env))
            if term or trunc:
                t = info.get("time_to_dock"); break
        ttd.append(np.nan if t is None else t)
    ttd = np.array(ttd)
    for lo, hi in [(0, 20), (20, 40), (40, n)]:
        sl = slice(lo, hi)
        print(f"seed {seed} rooms {lo:3d}-{hi:3d}: dist {np.mean(d[sl]):.2f} in_view {np.mean(view[sl]):.2f} "
              f"scripted docked {np.mean(~np.isnan(ttd[sl])):.2f} ttd {np.nanmean(ttd[sl]):.1f}s obst {np.mean(obst[sl]):.1f}")
