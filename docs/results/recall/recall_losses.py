"""
Where a memory file's recall loses fidelity (docs/results/recall/README.md, section 20), on scripted episodes:

1. ``one_hop``: one hop of each lag head, ``decode(lag_k(mu_t))`` against ``O_{t-k}``, at every step of the 20
   held-out episodes (seeds 5000-5019), at the last step only (where recall starts), over the last 10 steps and
   over each episode's first half (``k = 0`` is the current frame, ``decode(mu_t)``);
2. ``hop_orders``: lag-jump recall from the last step with the hops of each step back in every order, largest
   lags first (what ``recall(jump=True)`` does), smallest first, the best order per step back, and the
   average of the frames of all orders;
3. ``rooms``: ``recall_errors`` on 20 episodes in rooms the file was trained on (env seeds 0-19) against the
   held-out rooms.

    python docs/results/recall/recall_losses.py --model pretrained/aerr_memory_RoombaDock64-v0.zip \
        --out docs/results/recall/probe/recall_losses.json
"""

import argparse
import itertools
import json
import os

import numpy as np
import torch as th

import sb3_aerr
from sb3_aerr.memory.callbacks import named_controller
from sb3_aerr.memory.episodes import EpisodeRecord, aerr_policy, record_episodes, split_obs
from sb3_aerr.memory.metrics import psnr, recall_errors
from sb3_aerr.memory.recall import hop_parent

HELD_OUT_SEED, TRAINED_SEED, N_EPISODES = 5000, 0, 20


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--model", default="pretrained/aerr_memory_RoombaDock64-v0.zip")
    parser.add_argument("--env", default="RoombaDock64-v0")
    parser.add_argument("--out", required=True, help="JSON of the three tables")
    args = parser.parse_args()
    th.set_num_threads(1)
    model = sb3_aerr.SAC.load(args.model, device="cpu")
    policy = aerr_policy(model)
    aerr = policy.aerr
    policy.set_training_mode(False)
    (key,) = aerr.image_keys

    def record(seed: int) -> list[EpisodeRecord]:
        return record_episodes(model, args.env, N_EPISODES, controller=named_controller("scripted", seed), seed=seed)

    def frames(episode: EpisodeRecord) -> th.Tensor:  # [T, C, H, W] in [0, 1]
        return th.tensor(split_obs(policy, episode.observations)[key].astype(np.float32) / 255.0)

    held_out = record(HELD_OUT_SEED)
    held_out_frames = [frames(episode) for episode in held_out]
    result: dict[str, dict] = {"one_hop": {}, "hop_orders": {}, "rooms": {}}
    with th.no_grad():
        for k in (0, *aerr.lags):
            errors: dict[str, list[float]] = {"all_steps": [], "last_step": [], "last_10_steps": [], "first_half": []}
            for episode, episode_frames in zip(held_out, held_out_frames, strict=True):
                latents = th.tensor(episode.latents)  # mu_t [T, D]
                decoded = aerr.decode_images(latents if k == 0 else aerr.lag_mean(latents, k))[key]  # [T, C, H, W]
                steps = np.arange(k, episode.length)
                per_step = (decoded[steps] - episode_frames[steps - k]).pow(2).flatten(1).mean(1).tolist()
                errors["all_steps"] += per_step
                errors["last_step"].append(per_step[-1])
                errors["last_10_steps"] += per_step[-10:]
                errors["first_half"] += per_step[: len(per_step) // 2]
            result["one_hop"][k] = {name: psnr(float(np.mean(values))) for name, values in errors.items()}
            print("one hop", k, {name: round(value, 2) for name, value in result["one_hop"][k].items()}, flush=True)
        for s in range(33):
            chosen = [i for i, e in enumerate(held_out) if e.length > s]
            start = th.tensor(np.stack([held_out[i].latents[-1] for i in chosen]))  # Z_T [n, D]
            true = th.stack([held_out_frames[i][held_out[i].length - 1 - s] for i in chosen])
            hops, rest = [], s  # recall's own split of s into lags, largest first
            while rest > 0:
                rest, lag = hop_parent(rest, aerr.lags, jump=True)
                hops.insert(0, lag)
            recalled = {}
            for order in sorted(set(itertools.permutations(hops))):
                latents = start
                for lag in order:
                    latents = aerr.lag_mean(latents, lag)
                recalled[order] = aerr.decode_images(latents)[key]

            def score(frame: th.Tensor, target: th.Tensor = true) -> float:
                return psnr(float((frame - target).pow(2).mean()))

            result["hop_orders"][s] = dict(
                hops=len(hops),
                orders=len(recalled),
                largest_first=score(recalled[tuple(hops)]),
                smallest_first=score(recalled[tuple(reversed(hops))]),
                best_order=max(score(frame) for frame in recalled.values()),
                average_of_orders=score(th.stack(list(recalled.values())).mean(0)),
            )
        for name in ("largest_first", "smallest_first", "best_order", "average_of_orders"):
            print("hop orders, minimum over 0-32:", name, round(min(r[name] for r in result["hop_orders"].values()), 2))
    for name, episodes in (("trained_rooms", record(TRAINED_SEED)), ("held_out_rooms", held_out)):
        jump = recall_errors(model, episodes, max_steps_back=32, jump=True)
        step = recall_errors(model, episodes, max_steps_back=32, jump=False)
        result["rooms"][name] = dict(
            jump=jump["psnr"], step=step["psnr"], jump_min=min(jump["psnr"]), step_min=min(step["psnr"])
        )
        print(name, "jump min", round(min(jump["psnr"]), 2), "step min", round(min(step["psnr"]), 2), flush=True)
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    with open(args.out, "w") as handle:
        json.dump(dict(model=args.model, **result), handle, indent=1)


if __name__ == "__main__":
    main()
