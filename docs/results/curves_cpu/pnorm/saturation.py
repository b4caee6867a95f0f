"""
How saturated a bounded AERR latent is: the share of latent entries with ``|mu_i| > 0.99 b`` and
quantiles of ``|mu_i| / b`` (``b``: the model's ``latent_bound``).

    python docs/results/curves_cpu/pnorm/saturation.py --model runs/dock/aerr_sac+pnorm/seed0/model.zip \
        --image-size 36                  # the acting latent on 3 episodes the agent drives (env seeds 5000-5002)
    python docs/results/curves_cpu/pnorm/saturation.py --buffer runs/dock/aerr_sac+early25k/seed0/replay_buffer.pkl
                                                         # the stored latents of the last 20k steps
"""

import argparse

import gymnasium as gym
import numpy as np


def report(name: str, latents: np.ndarray, bound: float) -> None:
    ratio = np.abs(latents) / bound
    print(
        f"{name}: {latents.shape[0]} latents, norm {np.linalg.norm(latents, axis=1).mean():.2f}, "
        f"above 0.99 b {(ratio > 0.99).mean():.3f}, |mu| / b quantiles 10/25/50/75/90% "
        f"{np.quantile(ratio, [0.1, 0.25, 0.5, 0.75, 0.9]).round(4)}"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--model", help="a saved AERR-SAC model: its acting latent on 3 episodes it drives")
    parser.add_argument("--env", default="RoombaDock-v0")
    parser.add_argument("--image-size", type=int, default=None)
    parser.add_argument("--buffer", help="a saved AERR replay buffer: its stored latents")
    parser.add_argument("--bound", type=float, default=3.0, help="the bound, for --buffer")
    parser.add_argument("--last", type=int, default=20_000, help="stored steps read, for --buffer")
    args = parser.parse_args()
    if args.buffer:
        from stable_baselines3.common.save_util import load_from_pkl

        buffer = load_from_pkl(args.buffer)
        stored = buffer.latents[: buffer.buffer_size if buffer.full else buffer.pos]
        report(args.buffer, stored.reshape(-1, stored.shape[-1])[-args.last :], args.bound)
    if args.model:
        import envs  # noqa: F401
        from sb3_aerr import SAC

        model = SAC.load(args.model, device="cpu")
        aerr = model.policy.aerr
        env = gym.make(args.env, **({} if args.image_size is None else {"image_size": args.image_size}))
        latents = []
        for episode in range(3):
            obs, _ = env.reset(seed=5000 + episode)
            state, start = None, np.array([True])
            for _ in range(150):
                action, state = model.predict(obs, state=state, episode_start=start, deterministic=True)
                start = np.array([False])
                latents.append(
                    np.asarray(state[0] if isinstance(state, tuple) else state).reshape(-1)[: aerr.latent_dim]
                )
                obs, _, terminated, truncated, _ = env.step(action)
                if terminated or truncated:
                    break
        report(args.model, np.array(latents), aerr.latent_bound)


if __name__ == "__main__":
    main()
