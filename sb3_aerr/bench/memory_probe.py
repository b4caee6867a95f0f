"""
Memory propagates forward without BPTT: the bit-memory probe.

Only the first observation of each episode of :class:`~sb3_aerr.bench.tasks.BitMemoryEnv`
carries a random bit. After training the representation alone (AERR updates on a fixed
buffer of random-action episodes), a linear probe reads the bit back from ``mu_t`` at
``t = delay``. Run ``python -m sb3_aerr.bench memory_probe`` to compare the default AERR with
refresh off, with ``lags=(1,)`` and with the posterior mean bounded (``--variants`` picks).
"""

import argparse
import time
from typing import Any

import numpy as np
import torch as th
from stable_baselines3.common.vec_env import DummyVecEnv

from sb3_aerr.bench.tasks import BitMemoryEnv
from sb3_aerr.sac.policies import AERRPolicy
from sb3_aerr.sac.sac import SAC

# Noise entries per observation: they wash the bit out of an untrained recurrent encoder, so
# reading it back at t = 16 shows propagation that training created (lags reach only 8 back).
NOISE_DIM = 2
PROBE_KWARGS: dict[str, Any] = dict(
    latent_dim=64,
    lags=(1, 2, 4, 8),
    encoder_net_arch=[64],
    decoder_net_arch=[64],
    prior_net_arch=[64],
    net_arch=[16],
)


def train_representation(
    episode_length: int = 32,
    n_episodes: int = 100,
    gradient_steps: int = 2000,
    batch_size: int = 128,
    refresh: bool = True,
    seed: int = 0,
    **policy_kwargs: Any,
) -> SAC:
    """
    Fill a buffer with random-action episodes, then train on it (SAC losses never reach the
    encoder, so the representation is trained by the AERR loss alone).
    """
    env = DummyVecEnv([lambda: BitMemoryEnv(episode_length, noise_dim=NOISE_DIM)])
    total = episode_length * n_episodes
    model = SAC(
        AERRPolicy,
        env,
        learning_starts=total + 1,  # random actions only; no update while collecting
        buffer_size=total + 10,
        batch_size=batch_size,
        learning_rate=1e-3,
        replay_buffer_kwargs=dict(refresh_latents=refresh),
        policy_kwargs={**PROBE_KWARGS, **policy_kwargs},
        seed=seed,
        device="cpu",
    )
    model.learn(total)
    for _ in range(gradient_steps // 100):
        model.train(gradient_steps=100, batch_size=batch_size)
    return model


def probe_accuracy(
    model: SAC, delays: tuple[int, ...] = (16,), n_episodes: int = 400, seed: int = 1
) -> dict[int, float]:
    """
    Held-out accuracy of a linear probe that reads the first observation's bit from ``mu_t``.

    :param model: an AERR-SAC model trained on ``BitMemoryEnv``
    :param delays: steps ``t`` after the cue at which the bit is read
    :param n_episodes: episodes to roll out (half fit the probe, half test it)
    :return: accuracy by delay
    """
    episode_length = max(delays) + 1
    n_envs = n_episodes
    env = DummyVecEnv([lambda: BitMemoryEnv(episode_length, noise_dim=NOISE_DIM) for _ in range(n_envs)])
    env.seed(seed)
    obs = env.reset()
    bits = np.array([info["bit"] for info in env.reset_infos])
    state, starts = None, np.ones(n_envs, dtype=bool)
    latents: dict[int, np.ndarray] = {}
    for t in range(episode_length):
        _, state = model.policy.predict(obs, state, starts, deterministic=True)
        if t in delays:
            latents[t] = state.latents[:, 0].copy()  # mu_t
        obs, _, dones, _ = env.step(np.zeros((n_envs, 1), dtype=np.float32))
        starts = dones
    half = n_envs // 2
    accuracy = {}
    for t, z in latents.items():
        features = np.concatenate([z, np.ones((n_envs, 1))], axis=1)
        weights, *_ = np.linalg.lstsq(features[:half], bits[:half], rcond=None)  # least-squares linear probe
        accuracy[t] = float(np.mean(np.sign(features[half:] @ weights) == bits[half:]))
    return accuracy


VARIANTS: dict[str, dict[str, Any]] = {
    "untrained encoder": dict(gradient_steps=0),
    "aerr (lags 1..8, refresh)": dict(),
    "refresh off": dict(refresh=False),
    "lags=(1,)": dict(lags=(1,)),
    "latent_bound=3": dict(latent_bound=3.0),
}


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--gradient-steps", type=int, default=2000)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0])
    parser.add_argument("--variants", nargs="+", choices=list(VARIANTS), default=list(VARIANTS))
    args = parser.parse_args(argv)
    th.set_num_threads(1)
    variants = {name: VARIANTS[name] for name in args.variants}
    delays = (1, 4, 8, 16, 24, 31)
    print(f"bit-probe accuracy (held-out) against delay t, {args.gradient_steps} gradient steps")
    print("variant".ljust(30) + "".join(f"t={d}".rjust(8) for d in delays) + "   seconds")
    for name, kwargs in variants.items():
        for seed in args.seeds:
            start = time.perf_counter()
            config: dict[str, Any] = {"gradient_steps": args.gradient_steps, **kwargs}
            model = train_representation(seed=seed, **config)
            acc = probe_accuracy(model, delays)
            row = "".join(f"{acc[d]:8.3f}" for d in delays)
            print(f"{name} s{seed}".ljust(30) + row + f"   {time.perf_counter() - start:7.1f}", flush=True)


if __name__ == "__main__":
    main()
