"""
How a saved RoombaDock AERR agent steers: how often its turn command changes sign from one step to
the next, and how much of that comes straight from the previous action it reads.

    python docs/results/curves_cpu/shift/steering.py --model pretrained/aerr_sac_RoombaDock-v0.zip \
        --seed 555 --rooms 8

Deterministic episodes with the recurrent memory, on the rooms of ``python -m sb3_aerr.play --seed``.
One line per episode (speed and turn statistics, ``(speed, turn)`` in ``[-1, 1]``), then, over all
steps after the first of an episode, the action recomputed from the same observation and context
latents with the memory's previous action ``A_{t-1}`` altered (turn negated, speed negated, both
zeroed): if the policy's sign flips came from ``A_{t-1}`` itself, negating its turn would flip them.
"""

from __future__ import annotations

import argparse
from typing import cast

import numpy as np
import torch as th

from sb3_aerr.play import camera_of, load_agent, make_play_env
from sb3_aerr.sac.policies import AERRMemory, AERRPolicy

ALTERATIONS = {
    "turn negated": np.array([1.0, -1.0], dtype=np.float32),
    "speed negated": np.array([-1.0, 1.0], dtype=np.float32),
    "both zeroed": np.array([0.0, 0.0], dtype=np.float32),
}


def flip_rate(values: np.ndarray) -> float:
    """Share of consecutive steps whose values have opposite signs."""
    return float(np.mean(np.sign(values[1:]) != np.sign(values[:-1]))) if len(values) > 1 else float("nan")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--model", required=True)
    parser.add_argument("--seed", type=int, default=555)
    parser.add_argument("--rooms", type=int, default=8)
    args = parser.parse_args()
    th.set_num_threads(1)
    model = load_agent(args.model)
    policy = cast(AERRPolicy, model.policy)
    env = make_play_env(*camera_of(model), seed=args.seed)

    def mean_action(obs_tensor: th.Tensor | dict[str, th.Tensor], memory: AERRMemory) -> np.ndarray:
        with th.no_grad():
            _, actor_input = policy.act_step(obs_tensor, memory)
            return policy.actor(actor_input, deterministic=True).cpu().numpy()[0]  # scaled, [2]

    obs, state, start = env.reset(), None, np.ones(1, dtype=bool)
    actions: list[np.ndarray] = []  # this episode's (speed, turn)
    previous: list[np.ndarray] = []  # over all steps but the first of an episode
    base: list[np.ndarray] = []
    altered: dict[str, list[np.ndarray]] = {name: [] for name in ALTERATIONS}
    episode = 0
    while episode < args.rooms:
        memory = policy.reset_memory(policy.initial_memory(1) if state is None else AERRMemory(*state), start)
        action, state = model.predict(obs, state=state, episode_start=start, deterministic=True)  # type: ignore[arg-type]
        actions.append(np.clip(action[0], -1.0, 1.0))
        if memory.episode_steps[0] > 0:
            obs_tensor, _ = policy.obs_to_tensor(obs)  # type: ignore[arg-type]
            previous.append(memory.prev_actions[0].copy())
            base.append(mean_action(obs_tensor, memory))
            for name, factor in ALTERATIONS.items():
                changed = AERRMemory(memory.latents, memory.prev_actions * factor, memory.episode_steps)
                altered[name].append(mean_action(obs_tensor, changed))
        obs, _, start, infos = env.step(action)
        if not start[0]:
            continue
        a = np.array(actions)  # [T, 2]
        print(
            f"episode {episode}: docked {bool(infos[0].get('is_success'))}, {len(a)} steps, speed mean "
            f"{a[:, 0].mean():+.2f}, turn |mean| {np.abs(a[:, 1]).mean():.2f}, turn sign flips "
            f"{flip_rate(a[:, 1]):.2f} of steps"
        )
        episode += 1
        actions = []

    prev, mean = np.array(previous), np.array(base)  # [N, 2]
    print(f"{len(mean)} steps: correlation of turn_t with turn_(t-1) {np.corrcoef(mean[:, 1], prev[:, 1])[0, 1]:+.2f}")
    for name, values in altered.items():
        change = np.abs(mean - np.array(values)).mean(axis=0)
        flips = np.mean(np.sign(mean[:, 1]) != np.sign(np.array(values)[:, 1]))
        print(
            f"A_(t-1) {name}: mean |change| of speed {change[0]:.3f}, of turn {change[1]:.3f}; "
            f"turn sign changes {flips:.3f}"
        )


if __name__ == "__main__":
    main()
