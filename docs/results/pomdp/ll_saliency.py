"""
One-off diagnostic of the POMDP issue (docs/results/pomdp/README.md, section 23): on which part of its input does an
AERR-SAC actor's deterministic action depend, on the states its own policy visits?

The checkpoint drives ``--episodes`` (8) held-out episodes of ``--task`` (env seeds from 4000000, deterministic
actions, with its memory), recording every actor input. The sensitivity of input dimension ``i`` is the mean over
those states of ``|d a_j / d x_i|``, averaged over the action dimensions ``j`` and multiplied by the spread of ``x_i``
over the states (its standard deviation), so that dimensions on different scales compare; the parts' sums are
printed: ``mu_t``, the trunk features of ``O_t`` (``sac_input`` ``"latent_obs"`` and ``"latent_recall"``) and the
recall of the past observations (``"latent_recall"`` and ``"latent_past"``), beside the mean episode length (1000
on LunarLander: the lander hovered to the time limit).

    python docs/results/pomdp/ll_saliency.py runs/llrec/LunarLanderContinuous-V-v0/aerr_sac+recall/seed2/model.zip

prints one JSON line.
"""

import argparse
import json
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th

import envs  # noqa: F401  (registers the -P / -V ids)
from sb3_aerr import SAC
from sb3_aerr.sac.policies import READS_OBS, READS_RECALL


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[1], formatter_class=argparse.RawTextHelpFormatter
    )
    parser.add_argument("model", help="an AERR-SAC checkpoint (.zip)")
    parser.add_argument("--task", default="LunarLanderContinuous-V-v0")
    parser.add_argument("--episodes", type=int, default=8)
    parser.add_argument("--seed", type=int, default=4_000_000)
    args = parser.parse_args()
    th.set_num_threads(1)
    model = SAC.load(args.model, device="cpu")
    policy = model.policy
    inputs: list[th.Tensor] = []
    act_step = policy.act_step

    def recording_act_step(observation: Any, memory: Any) -> tuple[th.Tensor, th.Tensor]:
        latents, actor_input = act_step(observation, memory)
        inputs.append(actor_input.detach().clone())
        return latents, actor_input

    policy.act_step = recording_act_step  # type: ignore[method-assign]
    env = gym.make(args.task)
    lengths = []
    for episode in range(args.episodes):
        obs, _ = env.reset(seed=args.seed + episode)
        state, start, done, steps = None, True, False, 0
        while not done:
            action, state = model.predict(obs[None], state=state, episode_start=np.array([start]), deterministic=True)
            obs, _, terminated, truncated, _ = env.step(action[0])
            start, done, steps = False, terminated or truncated, steps + 1
        lengths.append(steps)
    x = th.cat(inputs).requires_grad_(True)  # [N, sac_dim]
    actions = policy.actor(x, deterministic=True)  # [N, A]
    grads = [th.autograd.grad(actions[:, j].sum(), x, retain_graph=True)[0].abs() for j in range(actions.shape[1])]
    sensitivity = (th.stack(grads).mean(0) * x.detach().std(0)).mean(0).numpy()  # [sac_dim]
    start, features_dim = policy.latent_dim, policy.aerr.trunk.features_dim
    parts = {"mu_t": sensitivity[:start].sum()}  # the input's order: mu_t, O_t's features, the recall
    if policy.sac_input in READS_OBS:
        parts["O_t"] = sensitivity[start : start + features_dim].sum()
        start += features_dim
    if policy.sac_input in READS_RECALL:
        parts["recall"] = sensitivity[start:].sum()
    row = {"model": args.model, "sac_input": policy.sac_input, "mean_length": float(np.mean(lengths))}
    print(json.dumps({**row, **{name: round(float(value), 3) for name, value in parts.items()}}))


if __name__ == "__main__":
    main()
