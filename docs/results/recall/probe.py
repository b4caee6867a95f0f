"""
Is the past in the latent? A probe of the sharp-recall issue (docs/results/recall/README.md, section 20).

A fresh decoder, of the model's own image-decoder architecture behind a two-layer MLP, is trained on the
frozen acting latents ``mu_t`` of scripted episodes to draw ``O_{t-k}`` (``k`` given one-hot), then scored
on the 20 held-out episodes (seeds 5000-5019) beside the model's own recall through its lag heads:

    python docs/results/recall/probe.py --model pretrained/aerr_memory_RoombaDock64-v0.zip \
        --out docs/results/recall/probe/shipped_fresh.json
    python docs/results/recall/probe.py --init model --out docs/results/recall/probe/shipped_model.json

``--init model`` starts the probe's image decoder from the model's trained one instead of fresh weights.
``probe_last`` decodes from ``Z_T`` at the last step (as recall starts), ``probe_all`` from every step of the
held-out episodes that has a ``k``-th predecessor; ``model_jump`` and ``model_step`` are
``recall_errors``' PSNR at ``k`` with and without lag jumps.
"""

import argparse
import copy
import json
import os
import time

import numpy as np
import torch as th
from torch import nn

import sb3_aerr
from sb3_aerr.memory.callbacks import named_controller
from sb3_aerr.memory.episodes import EpisodeRecord, aerr_policy, record_episodes, split_obs
from sb3_aerr.memory.metrics import psnr, recall_errors

TRAIN_SEED, HELD_OUT_SEED, N_HELD_OUT = 2000, 5000, 20


class Probe(nn.Module):
    """Mean of ``p(O_{t-k} | mu_t, k)``: an MLP on the standardised latent and a one-hot ``k``, then a decoder."""

    def __init__(self, latent_dim: int, n_lags: int, decoder: nn.Module) -> None:
        super().__init__()
        width = decoder.linear[0].in_features
        self.n_lags = n_lags
        self.torso = nn.Sequential(nn.Linear(latent_dim + n_lags, width), nn.ReLU(), nn.Linear(width, width), nn.ReLU())
        self.decoder = decoder

    def forward(self, latents: th.Tensor, lag_index: th.Tensor) -> th.Tensor:
        one_hot = nn.functional.one_hot(lag_index, self.n_lags).float()  # [B, L]
        return self.decoder(self.torso(th.cat([latents, one_hot], 1)))  # [B, C, H, W]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--model", default="pretrained/aerr_memory_RoombaDock64-v0.zip")
    parser.add_argument("--env", default="RoombaDock64-v0")
    parser.add_argument("--train-episodes", type=int, default=120)
    parser.add_argument("--updates", type=int, default=10_000)
    parser.add_argument("--lags", default="0,1,2,4,8,16,32", help="steps back k, comma-separated")
    parser.add_argument("--init", choices=("fresh", "model"), default="fresh", help="the probe decoder's start")
    parser.add_argument("--out", required=True, help="JSON of the rows")
    args = parser.parse_args()
    th.set_num_threads(1)
    th.manual_seed(0)
    lags = [int(x) for x in args.lags.split(",")]
    start = time.perf_counter()
    model = sb3_aerr.SAC.load(args.model, device="cpu")
    policy = aerr_policy(model)

    def record(n: int, seed: int) -> list[EpisodeRecord]:
        return record_episodes(model, args.env, n, controller=named_controller("scripted", seed), seed=seed)

    train, held_out = record(args.train_episodes, TRAIN_SEED), record(N_HELD_OUT, HELD_OUT_SEED)
    (key,) = policy.aerr.image_keys

    def frames(episode: EpisodeRecord) -> np.ndarray:  # [T, C, H, W] in [0, 1]
        return split_obs(policy, episode.observations)[key].astype(np.float32) / 255.0

    def pairs(episodes: list[EpisodeRecord]) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
        latents, lag_index, targets = [], [], []
        for episode in episodes:
            episode_frames = frames(episode)
            for i, k in enumerate(lags):
                steps = np.arange(k, episode.length)
                latents.append(episode.latents[steps])
                lag_index.append(np.full(len(steps), i))
                targets.append(episode_frames[steps - k])
        return (
            th.tensor(np.concatenate(latents)),
            th.tensor(np.concatenate(lag_index)),
            th.tensor(np.concatenate(targets)),
        )

    latents, lag_index, targets = pairs(train)
    center, scale = latents.mean(0), latents.std(0) + 1e-6
    decoder = copy.deepcopy(policy.aerr.observation_heads[key])
    if args.init == "fresh":
        for module in decoder.modules():
            if module is not decoder and hasattr(module, "reset_parameters"):
                module.reset_parameters()
    probe = Probe(latents.shape[1], len(lags), decoder)
    optimizer = th.optim.Adam(probe.parameters(), 1e-3)
    generator = th.Generator().manual_seed(0)
    for update in range(args.updates):
        batch = th.randint(len(latents), (64,), generator=generator)
        loss = (probe((latents[batch] - center) / scale, lag_index[batch]) - targets[batch]).pow(2).mean()
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        if update % 1000 == 0:
            print(f"update {update}: train MSE {loss.item():.4f} ({time.perf_counter() - start:.0f} s)", flush=True)
    probe.eval()
    jump = recall_errors(model, held_out, max_steps_back=max(lags), jump=True)
    step = recall_errors(model, held_out, max_steps_back=max(lags), jump=False)
    held_latents, held_index, held_targets = pairs(held_out)
    held_frames = [frames(e) for e in held_out]
    rows = []
    with th.no_grad():
        for i, k in enumerate(lags):
            last = [(e, f) for e, f in zip(held_out, held_frames, strict=True) if e.length > k]
            z_last = th.tensor(np.stack([e.latents[-1] for e, _ in last]))
            o_last = th.tensor(np.stack([f[e.length - 1 - k] for e, f in last]))
            index = th.full((len(last),), i)
            mse_last = (probe((z_last - center) / scale, index) - o_last).pow(2).mean().item()
            chosen = held_index == i
            predicted = probe((held_latents[chosen] - center) / scale, held_index[chosen])
            mse_all = (predicted - held_targets[chosen]).pow(2).mean().item()
            row = dict(
                k=k,
                probe_last=psnr(mse_last),
                probe_all=psnr(mse_all),
                model_jump=jump["psnr"][k],
                model_step=step["psnr"][k],
                last_frame_stays=jump["psnr_current_frame"][k],
                mean_frame=jump["psnr_mean_frame"][k],
            )
            rows.append(row)
            print(f"k={k}", " ".join(f"{name}={value:.2f}" for name, value in row.items() if name != "k"), flush=True)
    result = dict(
        model=args.model,
        init=args.init,
        updates=args.updates,
        train_episodes=args.train_episodes,
        train_steps=int(sum(e.length for e in train)),
        rows=rows,
        seconds=round(time.perf_counter() - start),
    )
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    with open(args.out, "w") as handle:
        json.dump(result, handle, indent=1)


if __name__ == "__main__":
    main()
