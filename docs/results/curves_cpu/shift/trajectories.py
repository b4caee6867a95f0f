"""
Where a saved RoombaDock agent drives in each episode: path length, displacement and turning.

    python docs/results/curves_cpu/shift/trajectories.py --model runs/dock/aerr_sac+X/seed2/model.zip \
        --seed 555 --rooms 10

Deterministic episodes with the recurrent memory, on the rooms of ``python -m sb3_aerr.play --seed``;
the robot's pose is read every step from the env (``robot_pose``). One line per episode.
"""

from __future__ import annotations

import argparse

import numpy as np
import torch as th

from sb3_aerr.play import camera_of, load_agent, make_play_env


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--model", required=True)
    parser.add_argument("--seed", type=int, default=555)
    parser.add_argument("--rooms", type=int, default=10)
    args = parser.parse_args()
    th.set_num_threads(1)
    model = load_agent(args.model)
    env = make_play_env(*camera_of(model), seed=args.seed)
    robot = env.unwrapped.envs[0].unwrapped  # type: ignore[attr-defined]
    obs, state, start = env.reset(), None, np.ones(1, dtype=bool)
    poses, episode = [robot.robot_pose], 0
    while episode < args.rooms:
        action, state = model.predict(obs, state=state, episode_start=start, deterministic=True)  # type: ignore[arg-type]
        obs, _, start, infos = env.step(action)
        if not start[0]:
            poses.append(robot.robot_pose)
            continue
        pose = np.array(poses)  # [T, 3]: x, y, yaw
        path = np.linalg.norm(np.diff(pose[:, :2], axis=0), axis=1).sum()
        yaw = np.unwrap(pose[:, 2])
        print(
            f"episode {episode}: docked {bool(infos[0].get('is_success'))}, {len(pose)} steps, path {path:.2f} m, "
            f"displacement {np.linalg.norm(pose[-1, :2] - pose[0, :2]):.2f} m, turned "
            f"{np.degrees(np.abs(np.diff(yaw)).sum()):.0f} deg (net {np.degrees(abs(yaw[-1] - yaw[0])):.0f})"
        )
        episode += 1
        poses = [robot.robot_pose]  # the auto-reset's pose


if __name__ == "__main__":
    main()
