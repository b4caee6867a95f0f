"""Gradient norms on the encoder (trunk and posterior) from AERR's loss and from the critic's loss, one update each."""
import sys, torch as th, numpy as np
th.set_num_threads(1)
import envs  # noqa
from sb3_aerr import SAC
import sb3_aerr.sac.sac as sacmod
run = sys.argv[1]
model = SAC.load(f"{run}/model.zip", device="cpu", custom_objects={"learning_starts": 0})
model.policy.critic_trains_encoder = True  # measure the critic's gradient even where the run did not use it
model.load_replay_buffer(f"{run}/replay_buffer.pkl")
from stable_baselines3.common.logger import configure
model.set_logger(configure(None, []))
aerr = model.policy.aerr
params = {"trunk": [p for p in aerr.trunk.parameters()], "posterior": [p for p in aerr.posterior.parameters()]}
rec = {}
orig_aerr, orig_critic = sacmod.aerr_loss, sacmod.sac_critic_loss
def norms(loss):
    out = {}
    for k, ps in params.items():
        g = th.autograd.grad(loss, ps, retain_graph=True, allow_unused=True)
        out[k] = float(th.sqrt(sum((x.pow(2).sum() for x in g if x is not None), th.tensor(0.0))))
    return out
def aerr_loss(*a, **k):
    terms = orig_aerr(*a, **k); rec.setdefault("aerr", []).append(norms(terms["loss"])); return terms
def critic_loss(*a, **k):
    loss = orig_critic(*a, **k); rec.setdefault("critic", []).append(norms(loss)); return loss
sacmod.aerr_loss, sacmod.sac_critic_loss = aerr_loss, critic_loss
model.train(gradient_steps=5, batch_size=32)
for k, v in rec.items():
    print(run, k, {n: f"{np.mean([x[n] for x in v]):.3g}" for n in params})
