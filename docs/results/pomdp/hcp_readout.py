"""
One-off diagnostic of the POMDP issue (docs/results/pomdp/README.md, section 20): is HalfCheetahBullet-P's joint
motion in AERR-SAC's latent, and in what form?

The checkpoint's deterministic policy drives ``--episodes`` held-out episodes of the full-state env (env seeds from
3000000, :func:`hcp_offline.held_out`); along each, its encoder gives ``mu_t`` and its decoder, from ``mu_t`` alone,
the mean of ``O_t`` and of the recalled ``O_{t-k}`` (``k`` in ``obs_lags``). Printed as one JSON line:

- ``decoder``: per joint angle, the MSE of the decoded ``O_t`` and of the recalled ``O_{t-1}``, the variance of the
  true one-step change ``O_t - O_{t-1}`` and the R2 of that change as the decoder gives it (decoded ``O_t`` minus
  recalled ``O_{t-1}``): how much of the joints' motion the latent holds, read its own way;
- ``linear``: R2 of least-squares probes of the hidden velocities (fitted on the first half of the episodes, scored
  on the second) from ``mu_t``; from ``O_t`` beside the recall (what ``sac_input="latent_recall"`` adds to
  ``mu_t``); from all three; and from the 4-frame stack's input ``o_t .. o_{t-3}``.

    python docs/results/pomdp/hcp_readout.py runs/hcp_bound/HalfCheetahBullet-P-v0/aerr_sac/seed1/model.zip
"""

import argparse
import json

import numpy as np
import torch as th
from hcp_offline import JOINTS, encode, held_out
from ll_probe import SETTLED, linear_r2, stacked

from sb3_aerr import SAC

JOINT_ANGLES = [5, 6, 7, 8, 9, 10]  # of HalfCheetahBullet-P's 17 observed dimensions


def decoded(model: SAC, latents: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The decoder's mean of ``O_t`` [T, 17] and of the recalled ``O_{t-k}`` [T, Lo, 17] from ``mu_t`` [T, D]."""
    with th.no_grad():
        out = model.policy.aerr.decode(th.as_tensor(latents))
    assert out.past_observations is not None, "the model has no obs_lags: nothing is recalled"
    current = th.cat([part.flatten(1) for part in out.observations.values()], dim=1)
    return current.numpy(), out.past_observations.numpy()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("model")
    parser.add_argument("--episodes", type=int, default=8)
    args = parser.parse_args()
    th.set_num_threads(1)
    model = SAC.load(args.model, device="cpu")
    if tuple(model.policy.obs_lags)[:1] != (1,):
        raise SystemExit(f"{args.model}: obs_lags {tuple(model.policy.obs_lags)} do not start at 1 (O_t-1 is read)")
    data = held_out(model, args.episodes, 3_000_000)
    inputs: dict[str, list[np.ndarray]] = {"mu_t": [], "o_t + recall": [], "mu_t + o_t + recall": [], "o_t..o_t-3": []}
    change, change_decoded, errors_now, errors_back = [], [], [], []
    for episode in data:
        latents = encode(model, episode)
        current, past = decoded(model, latents)
        obs = episode["obs"]
        recall = past.reshape(len(obs), -1)
        inputs["mu_t"].append(latents[SETTLED:])
        inputs["o_t + recall"].append(np.c_[obs, recall][SETTLED:])
        inputs["mu_t + o_t + recall"].append(np.c_[latents, obs, recall][SETTLED:])
        inputs["o_t..o_t-3"].append(stacked(obs, 4)[SETTLED:])
        change.append((obs[1:] - obs[:-1])[:, JOINT_ANGLES])
        change_decoded.append((current[1:] - past[1:, 0])[:, JOINT_ANGLES])  # past[:, 0]: the recall at lag 1
        errors_now.append((current - obs)[1:, JOINT_ANGLES])
        errors_back.append((past[1:, 0] - obs[:-1])[:, JOINT_ANGLES])
    true, read = np.concatenate(change).astype(np.float64), np.concatenate(change_decoded).astype(np.float64)
    now, back = np.concatenate(errors_now).astype(np.float64), np.concatenate(errors_back).astype(np.float64)
    decoder = {
        "mse O_t": np.round((now**2).mean(0), 5).tolist(),
        "mse recalled O_t-1": np.round((back**2).mean(0), 5).tolist(),
        "var of O_t - O_t-1": np.round(true.var(0), 5).tolist(),
        "r2 of O_t - O_t-1 as decoded": np.round(1 - ((read - true) ** 2).mean(0) / true.var(0), 3).tolist(),
    }
    half = len(data) // 2
    hidden = [e["hidden"][SETTLED:] for e in data]
    y_train, y_test = np.concatenate(hidden[:half]), np.concatenate(hidden[half:])
    linear = {}
    for name, xs in inputs.items():
        r2 = linear_r2(np.concatenate(xs[:half]), y_train, np.concatenate(xs[half:]), y_test)
        linear[name] = {
            "vx": r2[0],
            "vz": r2[2],
            "joints": r2[JOINTS],
            "joints mean": round(float(np.mean(r2[JOINTS])), 3),
        }
    print(
        json.dumps(
            {"model": args.model, "num_timesteps": int(model.num_timesteps), "decoder": decoder, "linear": linear}
        )
    )


if __name__ == "__main__":
    main()
