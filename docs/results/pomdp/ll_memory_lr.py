"""
One-off diagnostic of the POMDP issue (docs/results/pomdp/README.md, section 32): is the precision of AERR-SAC's
memory of LunarLander-P's velocities set by the step size of its optimizer?

An AERR-SAC checkpoint at 300k (section 29) and its own replay buffer (300k steps, kept fixed: no new data) train
``--updates`` more updates (``model.train`` at the run's batch size, SAC's updates included, as in the run) with the
VAE's learning rate set to ``--aerr-lr`` (the run's was SAC's, 7.3e-4). Before and after every ``--chunk`` updates
the encoder follows the tuned oracle's (section 29) exact-state episodes on the -P observation, and a least-squares
readout of (vx, vy, omega) from ``mu_t``, fitted on 10 episodes (env seeds from 5000000), is scored by its R2 on 20
others (env seeds from 4000000): section 31's open-loop readout. Adam moves every weight by about its learning rate
at each step, whatever the gradient's size, so a smaller step can settle finer; if the memory's precision is set by
the step, a smaller one lifts the readout on the same data.

With ``--buffer`` the checkpoint trains on another run's replay buffer instead (section 33: does a memory trained on
a hovering policy's data read a landing's velocities better once it trains on landings?); its stored latents, which
the other run's encoder wrote, are first re-encoded by the checkpoint's (one refresh sweep, in order of episode step).

    python docs/results/pomdp/ll_memory_lr.py runs/llzoo/LunarLanderContinuous-P-v0/aerr_sac+zoo/seed0 \
        --oracle runs/llzoo/LunarLanderContinuous-v3/sac_oracle+zoo/seed0/model.zip --aerr-lr 5e-5 --out OUT.jsonl

prints and appends one JSON line per probe.
"""

import argparse
import json
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch as th
from ll_noise_eval import FIT_SEED0, SEED0, fit_readout, play_on_memory, readout_r2
from stable_baselines3 import SAC
from stable_baselines3.common.logger import configure
from stable_baselines3.common.utils import set_random_seed

from sb3_aerr import SAC as AERRSAC
from sb3_aerr.sac.sac import eval_mode


def probe(oracle: SAC, model: AERRSAC, env: gym.Env, fits: int, episodes: int) -> list[float]:
    """The open-loop readout's R2 of (vx, vy, omega) from ``model``'s latent on the oracle's episodes."""
    with eval_mode(model.policy.aerr):  # acting's mode (model.train leaves the VAE in training mode)
        fitted = [play_on_memory(oracle, model, env, FIT_SEED0 + i, None) for i in range(fits)]
        readout = fit_readout(fitted)
        return readout_r2([play_on_memory(oracle, model, env, SEED0 + i, None) for i in range(episodes)], readout)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("run", type=Path, help="an AERR-SAC run folder with model.zip and replay_buffer.pkl")
    parser.add_argument("--oracle", type=Path, required=True, help="a full-state SAC checkpoint (model.zip)")
    parser.add_argument("--aerr-lr", type=float, required=True)
    parser.add_argument("--buffer", type=Path, help="another run's replay_buffer.pkl to train on (re-encoded first)")
    parser.add_argument("--updates", type=int, default=10_000)
    parser.add_argument("--chunk", type=int, default=2_500)
    parser.add_argument("--seed", type=int, default=0, help="the seed of the updates' sampling (torch, numpy)")
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()
    if not (np.isfinite(args.aerr_lr) and args.aerr_lr > 0):
        parser.error(f"--aerr-lr must be a positive number, got {args.aerr_lr}")
    if args.updates < 1 or args.chunk < 1:
        parser.error("--updates and --chunk must be at least 1")
    buffer = args.buffer or args.run / "replay_buffer.pkl"
    for path in (args.run / "model.zip", buffer, args.oracle):
        if not path.is_file():
            parser.error(f"no such file: {path}")
    th.set_num_threads(1)
    model = AERRSAC.load(args.run / "model.zip", device="cpu")
    model.load_replay_buffer(buffer)
    model.set_logger(configure(None, []))
    if args.buffer is not None:
        model._sweep_latents()  # the other encoder's latents, re-encoded by this one
    policy = model.policy
    policy.aerr_learning_rate = args.aerr_lr  # train() leaves a fixed VAE learning rate alone
    for group in policy.aerr_optimizer.param_groups:
        group["lr"] = args.aerr_lr
    oracle = SAC.load(args.oracle, device="cpu")
    set_random_seed(args.seed)  # after the loads, which seed torch, numpy and random with the saved models' seeds
    env = gym.make("LunarLanderContinuous-v3")
    start, done = time.perf_counter(), 0
    while True:
        line = {
            "run": str(args.run),
            "aerr_lr": args.aerr_lr,
            "buffer": str(buffer),
            "updates": done,
            "readout_r2": probe(oracle, model, env, 10, 20),
            "s": round(time.perf_counter() - start, 1),
        }
        print(json.dumps(line), flush=True)
        with args.out.open("a") as f:
            f.write(json.dumps(line) + "\n")
        if done >= args.updates:
            break
        chunk = min(args.chunk, args.updates - done)
        model.train(gradient_steps=chunk, batch_size=model.batch_size)
        done += chunk


if __name__ == "__main__":
    main()
