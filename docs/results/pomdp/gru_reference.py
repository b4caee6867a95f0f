"""One-off (docs/results/pomdp/README.md, section 5): an upper reference for reading Pendulum's angle from
the velocity history. A GRU over (thdot_t, a_{t-1}, first_t), trained by BPTT on the true (cos th, sin th)
of 100 random-action episodes, scored (R2) on 20 held-out ones, over all steps and from step 20 on."""
import numpy as np, torch as th, gymnasium as gym
th.set_num_threads(1)
def episodes(n, seed):
    env = gym.make("Pendulum-v1"); X, Y = [], []
    for ep in range(n):
        env.reset(seed=seed+ep); rng = np.random.default_rng(seed+ep); a_prev = 0.0; xs, ys = [], []
        for t in range(200):
            th_, om = env.unwrapped.state
            xs.append([om, a_prev, float(t == 0)]); ys.append([np.cos(th_), np.sin(th_)])
            a = rng.uniform(-1, 1); env.step([2*a]); a_prev = a
        X.append(xs); Y.append(ys)
    return th.tensor(X, dtype=th.float32), th.tensor(Y, dtype=th.float32)
Xtr, Ytr = episodes(100, 0); Xte, Yte = episodes(20, 10000)
gru = th.nn.GRU(3, 128, batch_first=True); head = th.nn.Sequential(th.nn.Linear(128,128), th.nn.ReLU(), th.nn.Linear(128,2))
opt = th.optim.Adam([*gru.parameters(), *head.parameters()], lr=1e-3)
for it in range(1500):
    i = th.randint(0, 100, (16,)); out, _ = gru(Xtr[i]); loss = (head(out) - Ytr[i]).pow(2).mean()
    opt.zero_grad(); loss.backward(); opt.step()
    if it % 300 == 299:
        with th.no_grad():
            p = head(gru(Xte)[0]); r2 = 1 - (p - Yte).pow(2).mean((0,1)) / Yte.reshape(-1,2).var(0)
            r2late = 1 - (p[:,20:] - Yte[:,20:]).pow(2).mean((0,1)) / Yte[:,20:].reshape(-1,2).var(0)
        print(it, loss.item(), r2.numpy().round(3), 'after step 20:', r2late.numpy().round(3), flush=True)
