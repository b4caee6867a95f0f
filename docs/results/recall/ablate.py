"""
Ablations of the sharp-recall issue (docs/results/recall/README.md): one AERR representation fit on
fixed scripted data at a fixed number of updates (time is noisy on a shared machine: the row gives the
measured cost an update, so that budgets can be compared in CPU time too), scored on fixed held-out episodes.

    python docs/results/recall/ablate.py --name s2_recall --updates 4000 \
        --kwargs '{"conv_layers": [[4, 2, 1], [4, 2, 1], [4, 2, 1], [4, 2, 1]], "obs_lags": "lags"}'

1. ``python -m sb3_aerr.memory.fit``: 20k steps of the scripted controller with N(0, 0.1) action
   noise (episode seeds 0-200), ``--updates`` updates at batch 64 on one thread; the policy
   kwargs are merged over ``sb3_aerr.memory.fit``'s defaults;
2. ``python -m sb3_aerr.memory``: 20 held-out scripted episodes (seeds 5000-5019), recall from the
   last step 0-32 steps back, step by step and with lag jumps, imagination, strips;
3. the reconstruction of every held-out step from its own latent (all frames, the last frame, the
   pixels darker than 0.15, i.e. the dock), and the dark-pixel error of the frames recalled with
   lag jumps 0-32 steps back;

and writes one row, ``docs/results/recall/ablations/NAME.json``. The model and figures go to
``--work/NAME`` (not committed). ``--score-only`` re-scores a fit that is already there.
"""

import argparse
import csv
import json
import os
import time

import gymnasium as gym
import numpy as np
import torch as th

HERE = os.path.dirname(os.path.abspath(__file__))
HELD_OUT_SEED, N_HELD_OUT = 5000, 20


def frame_scores(model_path: str, env_id: str) -> dict[str, float]:
    """PSNR of decode(mu_t) against O_t over every step of the held-out episodes."""
    import envs  # noqa: F401
    from envs.scripted import ScriptedDockingController
    from sb3_aerr import SAC
    from sb3_aerr.memory.episodes import aerr_policy, record_episodes
    from sb3_aerr.memory.metrics import psnr
    from sb3_aerr.memory.recall import recall

    model = SAC.load(model_path, device="cpu")
    policy = aerr_policy(model)
    records = record_episodes(model, gym.make(env_id), N_HELD_OUT, ScriptedDockingController(), seed=HELD_OUT_SEED)
    errors, last, dark = [], [], []
    for record in records:
        with th.no_grad():
            decoded = policy.aerr.decode(th.as_tensor(record.latents)).observations["obs"].numpy()  # [T, 1, H, W]
        true = record.observations.astype(np.float32) / 255.0  # the model's channel-first frames [T, 1, H, W]
        squared = (decoded - true) ** 2
        errors.append(squared.reshape(len(squared), -1).mean(1))
        last.append(errors[-1][-1])
        dark.append(squared[true < 0.15])
    recalled = recall(model, records, max_steps=32, jump=True, stop_at_first=False)
    frames = recalled.observations.astype(np.float32) / 255.0  # [B, S, 1, H, W]
    recall_dark = []
    for i, record in enumerate(records):
        for s in recalled.steps_back:
            if s < record.length:
                true = record.observations[record.length - 1 - s].astype(np.float32) / 255.0
                recall_dark.append(((frames[i, s] - true) ** 2)[true < 0.15])
    return {
        "recall_jump_mse_dark_pixels": round(float(np.concatenate(recall_dark).mean()), 4),
        "psnr_all_frames": round(psnr(float(np.concatenate(errors).mean())), 2),
        "psnr_last_frame": round(psnr(float(np.mean(last))), 2),
        "mse_dark_pixels": round(float(np.concatenate(dark).mean()), 4),
    }


def recall_scores(folder: str) -> dict[str, object]:
    """Minimum and selected PSNRs of the memory CLI's recall tables, and imagination against the last frame."""
    out: dict[str, object] = {}
    for name in ("recall_errors", "recall_errors_jump"):
        with open(os.path.join(folder, f"{name}.csv")) as handle:
            rows = list(csv.DictReader(handle))
        values = {int(r["steps_back"]): float(r["psnr"]) for r in rows}
        key = "jump" if name.endswith("jump") else "step"
        out[f"{key}_min"] = round(min(values.values()), 2)
        out[key] = {s: round(values[s], 2) for s in (0, 1, 2, 4, 8, 16, 32) if s in values}
    with open(os.path.join(folder, "metrics.json")) as handle:
        imagine = json.load(handle).get("imagine")  # absent for a model without the forward prior
    if imagine is not None:
        out["imagine_mse"] = [round(v, 4) for v in imagine["mse"][1:5]]
        out["last_frame_mse"] = [round(v, 4) for v in imagine["mse_last_frame"][1:5]]
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--name", required=True)
    parser.add_argument("--minutes", type=float, default=120.0, help="wall-clock cap of the fit")
    parser.add_argument("--updates", type=int, default=4000, help="updates of the fit (the compared budget)")
    parser.add_argument("--kwargs", default="{}", help="JSON policy kwargs, merged over memory.fit's defaults")
    parser.add_argument("--env", default="RoombaDock64-v0")
    parser.add_argument("--steps", type=int, default=20_000)
    parser.add_argument("--work", default="/work/notes/recall")
    parser.add_argument("--seed", type=int, default=0, help="seed of the fit (its data and its model)")
    parser.add_argument("--score-only", action="store_true")
    args = parser.parse_args()
    th.set_num_threads(1)
    from sb3_aerr.memory import __main__ as memory_cli
    from sb3_aerr.memory import fit

    folder = os.path.join(args.work, args.name)
    model = os.path.join(folder, "model.zip")
    os.makedirs(folder, exist_ok=True)
    start = time.time()
    if not args.score_only:
        fit.main(
            ["--env", args.env, "--controller", "scripted", "--steps", str(args.steps), "--minutes", str(args.minutes),
             "--updates", str(args.updates), "--policy-kwargs", args.kwargs, "--seed", str(args.seed),
             "--out", model]
        )  # fmt: skip
    memory = os.path.join(folder, "mem")
    memory_cli.main(
        ["--model", model, "--env", args.env, "--policy", "scripted", "--episodes", str(N_HELD_OUT),
         "--seed", str(HELD_OUT_SEED), "--max-steps-back", "32", "--strips", "2", "--out", memory]
    )  # fmt: skip
    with open(os.path.join(folder, "model_log", "progress.csv")) as handle:
        progress = list(csv.DictReader(handle))
    with open(os.path.join(folder, "model_fit.json")) as handle:
        cost = json.load(handle)
    row = {
        "name": args.name,
        "ms_per_update": cost["ms_per_update"],
        "env": args.env,
        "kwargs": json.loads(args.kwargs),
        "seed": args.seed,
        "updates": int(float(progress[-1]["train/n_updates"])),
        "train_mse_obs": round(float(progress[-1].get("aerr/mse_obs") or "nan"), 4),
        **frame_scores(model, args.env),
        **recall_scores(memory),
        "seconds": round(time.time() - start),
    }
    os.makedirs(os.path.join(HERE, "ablations"), exist_ok=True)
    with open(os.path.join(HERE, "ablations", f"{args.name}.json"), "w") as handle:
        json.dump(row, handle, indent=1)
    print(json.dumps(row))


if __name__ == "__main__":
    main()
