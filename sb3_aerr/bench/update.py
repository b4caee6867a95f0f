"""
Cost of AERR-SAC against SB3's SAC, measured in one run (ratios; the machines are noisy).

``python -m sb3_aerr.bench update`` prints:

- one AERR-SAC gradient step against one SB3 ``SAC("CnnPolicy")`` step on the same 84 px images,
  at batch 64 and 256 (interleaved repetitions, medians);
- the AERR update with ``lags=(1,)``, the default lags and lags up to 128 (flat: nothing is
  unrolled), beside the same encoder trained by BPTT over the same horizon;
- replay memory per stored step against one observation plus one latent;
- one acting step (``predict`` with memory) against SB3 ``CnnPolicy``'s;
- on vector observations (``Pendulum-P-v0``), one ``SAC("AERRPolicy", env)`` update with its
  defaults against one SB3 ``SAC("MlpPolicy", env)`` update (batch 256, SB3's default);
- ``--sections cpu``: one update of the CPU config (``zoo_configs/aerr_sac_cpu.yml``, RoombaDock-v0
  at 36 px) against one of SB3 ``SAC("CnnPolicy")`` on 4 stacked frames at the same size, batch and
  heads (``zoo_configs/sac_cpu.yml``), both built as ``python -m sb3_aerr.bench learn`` builds them;
- with ``--profile``, where the time of one AERR update goes (``torch.profiler``, by operator),
  at the first batch size.
"""

import argparse
import functools
import tempfile
import time
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3 import SAC as SB3SAC

from sb3_aerr.common.losses import aerr_loss
from sb3_aerr.common.type_aliases import AERRForward
from sb3_aerr.sac.policies import AERRPolicy
from sb3_aerr.sac.sac import SAC


class RandomImageEnv(gym.Env[np.ndarray, np.ndarray]):
    """Random 84x84x1 uint8 frames with RoombaDock-v0's spaces; no simulator cost in the way."""

    def __init__(self, size: int = 84, episode_length: int = 500) -> None:
        self.observation_space = spaces.Box(0, 255, (size, size, 1), np.uint8)
        self.action_space = spaces.Box(-1.0, 1.0, (2,), np.float32)
        self.episode_length = episode_length
        self.t = 0

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        self.t = 0
        return self.observation_space.sample(), {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        self.t += 1
        return self.observation_space.sample(), 0.0, False, self.t >= self.episode_length, {}


def filled(model: Any, n_steps: int) -> Any:
    model.learn(n_steps)  # learning_starts > n_steps: warm-up steps only, the buffer fills
    return model


def aerr_model(n_steps: int, **policy_kwargs: Any) -> SAC:
    return filled(
        SAC(
            AERRPolicy,
            RandomImageEnv(),
            learning_starts=n_steps + 1,
            buffer_size=n_steps + 10,
            policy_kwargs=policy_kwargs,
            device="cpu",
            seed=0,
        ),
        n_steps,
    )


def sb3_model(n_steps: int) -> SB3SAC:
    return filled(
        SB3SAC(
            "CnnPolicy", RandomImageEnv(), learning_starts=n_steps + 1, buffer_size=n_steps + 10, device="cpu", seed=0
        ),
        n_steps,
    )


def median_time(fn: Callable[[], Any], repeats: int) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return float(np.median(times))


def interleaved(fns: dict[Any, Callable[[], Any]], repeats: int) -> dict[Any, float]:
    """Median seconds of each function, timed in alternation so that load changes hit all alike."""
    for fn in fns.values():  # warm-up
        fn()
    times: dict[Any, list[float]] = {name: [] for name in fns}
    for _ in range(repeats):
        for name, fn in fns.items():
            start = time.perf_counter()
            fn()
            times[name].append(time.perf_counter() - start)
    return {name: float(np.median(values)) for name, values in times.items()}


def bptt_step(model: SAC, horizon: int, batch_size: int) -> Callable[[], None]:
    """One update of the same encoder trained by BPTT: unroll ``horizon`` steps with grad, then backprop."""
    policy: AERRPolicy = model.policy
    aerr = policy.aerr
    lags = policy.lags
    obs = th.randint(0, 256, (horizon, batch_size, 1, 84, 84), dtype=th.uint8)
    actions = th.rand(horizon, batch_size, 2) * 2 - 1

    def step() -> None:
        history: list[th.Tensor] = []
        total = th.zeros(())
        for t in range(horizon):
            context = th.stack(
                [history[-k] if k <= len(history) else th.zeros(batch_size, policy.latent_dim) for k in lags], dim=1
            )  # [B, L, D], with grad through earlier steps
            mask = th.tensor([float(k <= len(history)) for k in lags]).expand(batch_size, -1)
            firsts = th.full((batch_size, 1), float(t == 0))
            prev = actions[t - 1] if t else th.zeros(batch_size, 2)
            parts = aerr.preprocess(obs[t])
            features = aerr.extract_features(parts)
            posterior = aerr.posterior_from_features(features, prev, firsts, context, mask)
            z = posterior.mean + posterior.log_std.exp() * th.randn_like(posterior.mean)
            out = AERRForward(parts, features, posterior, z, aerr.decode(z), {})
            terms = aerr_loss(
                out, prev, firsts, context.detach(), mask, lags, {"unconditional": policy.betas["unconditional"]}
            )
            total = total + terms["loss"]
            history.append(posterior.mean)
        policy.aerr_optimizer.zero_grad()
        total.backward()
        policy.aerr_optimizer.step()

    return step


SECTIONS = ("pixels", "vector", "cpu")


def profile_table(model: SAC, batch_size: int, rows: int = 15) -> str:
    """Where the time of three AERR updates goes, by operator (``torch.profiler``, self CPU time)."""
    from torch.profiler import ProfilerActivity, profile

    model.train(1, batch_size)  # warm-up
    with profile(activities=[ProfilerActivity.CPU]) as prof:
        model.train(3, batch_size)
    return prof.key_averages().table(sort_by="self_cpu_time_total", row_limit=rows)


def vector_update(repeats: int) -> None:
    """
    One update of ``SAC("AERRPolicy", env)`` against SB3 ``SAC("MlpPolicy", env)``, both with their defaults (AERR's
    actor and critic read ``mu_t`` and the recalled past observations, ``sac_input="latent_past"``), and of AERR with
    ``sac_input="latent"`` (``mu_t`` alone, the paper's readout).
    """
    import envs  # noqa: F401  (registers Pendulum-P-v0)

    n_fill = 1000
    aerr, latent = (
        filled(
            SAC(
                "AERRPolicy",
                "Pendulum-P-v0",
                learning_starts=n_fill + 1,
                policy_kwargs=policy_kwargs,
                device="cpu",
                seed=0,
            ),
            n_fill,
        )
        for policy_kwargs in (None, {"sac_input": "latent"})
    )
    sb3 = filled(SB3SAC("MlpPolicy", "Pendulum-P-v0", learning_starts=n_fill + 1, device="cpu", seed=0), n_fill)
    batch = sb3.batch_size
    steps: dict[str, Callable[[], Any]] = {
        "aerr": functools.partial(aerr.train, 3, batch),
        "latent": functools.partial(latent.train, 3, batch),
        "sb3": functools.partial(sb3.train, 3, batch),
    }
    t = interleaved(steps, 3 * repeats)
    print(f"\n== vector observations (Pendulum-P-v0), defaults, batch {batch}, 3 gradient steps a call")
    print(
        f"AERR {t['aerr'] / 3 * 1e3:6.2f} ms  SB3 MlpPolicy {t['sb3'] / 3 * 1e3:6.2f} ms  "
        f"ratio {t['aerr'] / t['sb3']:.2f}  (AERR: latent {aerr.policy.latent_dim}, lags {aerr.policy.lags}, "
        f"sac_input={aerr.policy.sac_input!r})"
    )
    print(
        f"AERR, sac_input='latent' {t['latent'] / 3 * 1e3:6.2f} ms  ratio {t['latent'] / t['sb3']:.2f} "
        f"to SB3, {t['latent'] / t['aerr']:.2f} to the defaults"
    )


def cpu_config_update(repeats: int) -> None:
    """One update of the CPU config against SB3 ``SAC("CnnPolicy")`` on 4 stacked 36 px frames, same batch."""
    from sb3_aerr.bench.learn import pixel_models, warm_up

    with tempfile.TemporaryDirectory() as folder:
        models: dict[str, Any] = pixel_models(folder)
        for model in models.values():
            warm_up(model)
        batch = models["aerr"].batch_size
        if models["sb3"].batch_size != batch:
            raise RuntimeError(f"the CPU configs' batch sizes differ: {batch} and {models['sb3'].batch_size}")
        t = interleaved({name: functools.partial(model.train, 3, batch) for name, model in models.items()}, repeats)
    policy: AERRPolicy = models["aerr"].policy
    print(f"\n== CPU configs on RoombaDock-v0 at 36 px, batch {batch}, 3 gradient steps a call")
    print(
        f"AERR {t['aerr'] / 3 * 1e3:6.2f} ms  SB3 CnnPolicy (4 frames) {t['sb3'] / 3 * 1e3:6.2f} ms  "
        f"ratio {t['aerr'] / t['sb3']:.2f}  (AERR: latent {policy.latent_dim}, lags {policy.lags}; "
        f"a refresh sweep every {policy.refresh_sweep_every} updates is not in the timed calls)"
    )


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--threads", type=int, default=1, help="torch threads (1 keeps shared machines comparable)")
    parser.add_argument("--batch-sizes", type=int, nargs="+", default=[64, 256])
    parser.add_argument("--skip-bptt", action="store_true")
    parser.add_argument("--profile", action="store_true", help="print a torch.profiler table of one AERR update")
    parser.add_argument("--sections", nargs="+", default=list(SECTIONS), choices=SECTIONS, help="what to measure")
    args = parser.parse_args(argv)
    th.set_num_threads(args.threads)
    n_fill = 1200
    print(f"torch threads: {th.get_num_threads()}, repeats: {args.repeats} (medians), images 84x84x1")
    if "vector" in args.sections:
        vector_update(args.repeats)
    if "cpu" in args.sections:
        cpu_config_update(args.repeats)
    if "pixels" not in args.sections:
        return
    aerr = aerr_model(n_fill)
    sb3 = sb3_model(n_fill)
    print("\n== gradient step: AERR-SAC (paper scale: latent 512, lags 1..32, 3 priors) vs SB3 SAC CnnPolicy")
    if args.profile:
        print(profile_table(aerr, args.batch_sizes[0]))
    for batch in args.batch_sizes:
        steps: dict[str, Callable[[], Any]] = {
            "aerr": functools.partial(aerr.train, 1, batch),
            "sb3": functools.partial(sb3.train, 1, batch),
        }
        t = interleaved(steps, args.repeats)
        print(
            f"batch {batch:4d}: AERR {t['aerr'] * 1e3:7.1f} ms  SB3 {t['sb3'] * 1e3:7.1f} ms  "
            f"ratio {t['aerr'] / t['sb3']:.2f}"
        )

    print("\n== update cost against the longest lag (batch 64): AERR (no BPTT) vs the same encoder by BPTT")
    lag_sets = {1: (1,), 32: (1, 2, 4, 8, 16, 32), 128: (1, 2, 4, 8, 16, 32, 64, 128)}
    models = {horizon: aerr_model(max(n_fill, 2 * horizon + 10), lags=lags) for horizon, lags in lag_sets.items()}
    update_times = interleaved({h: functools.partial(m.train, 1, 64) for h, m in models.items()}, args.repeats)
    for horizon, lags in lag_sets.items():
        aerr_t = update_times[horizon]
        line = f"longest lag {horizon:4d} ({len(lags)} lags): AERR update {aerr_t * 1e3:7.1f} ms"
        if not args.skip_bptt:
            bptt_t = median_time(bptt_step(models[horizon], horizon, 64), 1 if horizon > 32 else 3)
            line += f"   BPTT over {horizon:4d} steps {bptt_t * 1e3:9.1f} ms  ({bptt_t / aerr_t:.1f}x)"
        print(line, flush=True)

    print("\n== replay memory per stored step (84x84 uint8 image, latent 512 float32)")
    per_step = aerr.replay_buffer.nbytes_per_step()
    reference = 84 * 84 + 512 * 4
    print(
        f"AERRReplayBuffer {per_step:.0f} B/step, observation + latent {reference} B: ratio {per_step / reference:.3f}"
    )
    sb3_buffer: Any = sb3.replay_buffer
    sb3_per_step = sum(
        getattr(sb3_buffer, name).nbytes
        for name in ("observations", "next_observations", "actions", "rewards", "dones", "timeouts")
    ) / (sb3_buffer.buffer_size * sb3_buffer.n_envs)
    print(f"(SB3 ReplayBuffer without latents: {sb3_per_step:.0f} B/step)")

    print("\n== acting: one predict step, single env")
    obs = RandomImageEnv().observation_space.sample()
    state: Any = None

    def aerr_predict() -> None:
        nonlocal state
        _, state = aerr.predict(obs, state, np.zeros(1, dtype=bool), deterministic=False)

    t = interleaved({"aerr": aerr_predict, "sb3": lambda: sb3.predict(obs, deterministic=False)}, 50)
    print(
        f"AERR predict {t['aerr'] * 1e3:.2f} ms  SB3 CnnPolicy predict {t['sb3'] * 1e3:.2f} ms  "
        f"ratio {t['aerr'] / t['sb3']:.2f}"
    )


if __name__ == "__main__":
    main()
