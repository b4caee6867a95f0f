"""
Evaluation episodes on RoombaDock that record what the docking benchmarks report, beside SB3's
``evaluate_policy`` (which they call). Imports neither rl_zoo3 nor the benchmarks, so that
``python -m sb3_aerr.play`` runs on the package's core dependencies alone.
"""

import math
from typing import Any

import numpy as np
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.vec_env import VecEnv

from sb3_aerr.common.callbacks import episode_time_to_dock

__all__ = ["evaluate_episodes"]


def evaluate_episodes(
    model: BaseAlgorithm, env: VecEnv, n_episodes: int, deterministic: bool = True
) -> list[dict[str, Any]]:
    """
    Episodes (deterministic unless asked), one record each: docked, capped time to dock, return, whether the dock was
    in the camera's field of view at the start (the reset's ``info["dock_in_view"]``) and in which
    fraction of the observations the agent acted on.

    :param model: the agent
    :param env: a one-environment VecEnv over a ``RoombaDock`` env, seeded by the caller
    :param n_episodes: number of episodes
    :param deterministic: act by the policy's mode (False: sample the actions)
    :return: one dict per episode, in the order played
    """
    if env.num_envs != 1:
        raise ValueError(f"evaluate_episodes needs a one-environment VecEnv, got {env.num_envs} envs")
    records: list[dict[str, Any]] = []
    in_view: list[bool] = []  # dock_in_view of each observation acted on in this episode
    base_env = env.unwrapped  # wrappers (frame stack, transpose) keep no reset_infos of their own

    def on_step(locals_: dict[str, Any], _globals: dict[str, Any]) -> None:
        # SB3 calls this after each step: the reset info (this episode's start, from the reset or the
        # previous episode's auto-reset) has to be read from the VecEnv.
        if not in_view:
            in_view.append(bool(base_env.reset_infos[0].get("dock_in_view", False)))
        info = locals_["info"]
        if not locals_["done"]:
            in_view.append(bool(info.get("dock_in_view", False)))
            return
        if locals_["is_monitor_wrapped"] and "episode" not in info:
            return  # evaluate_policy does not count this end either (an inner wrapper's reset)
        t = episode_time_to_dock(info)
        reward = info["episode"]["r"] if "episode" in info else locals_["current_rewards"][0]
        records.append(
            {
                "episode": len(records),
                "docked": t is not None,
                "time_to_dock_capped": t if t is not None else float(info.get("sim_time", math.nan)),
                "start_in_view": in_view[0],
                "in_view_fraction": float(np.mean(in_view)),
                "reward": float(reward),
                "collisions": int(info.get("collisions", 0)),
            }
        )
        in_view.clear()

    evaluate_policy(model, env, n_eval_episodes=n_episodes, deterministic=deterministic, callback=on_step)
    return records
