"""
Play a trained RoombaDock agent in held-out rooms: success rate, time to dock and a video.

    python -m sb3_aerr.play --model pretrained/aerr_sac_RoombaDock-v0.zip --rooms 50 --seed 7 \
        --video runs/play/docking.gif --video-rooms 2

The env's camera size is the one the model's observation space says (36 px for the CPU config),
and a model trained on ``k`` stacked frames (``C = k`` channels of a gray camera) gets
``VecFrameStack(k)``, so AERR-SAC and the pixel baselines play the same rooms. Rooms come from
``--seed``: the env is seeded once and each episode's auto-reset draws the next room, as in the
final evaluations of ``python -m sb3_aerr.bench.curves``. Episodes are deterministic (the
policy's mode; ``--stochastic`` samples the actions) and, for AERR-SAC, act with the recurrent
memory (SB3's ``evaluate_policy``).

``--video`` writes the first ``--video-rooms`` episodes as a GIF (or MP4, by the suffix) of the
env's ``rgb_array`` view, the overhead view beside the front camera, and ``--strip`` a PNG of a
few frames of the first one. A missing file, a model that is not a RoombaDock pixel agent, or a bad
argument is reported in one line with exit code 2.
"""

import argparse
import functools
import math
import os
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import VecEnv, VecFrameStack, VecTransposeImage

from sb3_aerr.common.cli import UsageError, load_sac, require_at_least
from sb3_aerr.common.evaluation import evaluate_episodes

ENV_ID = "RoombaDock-v0"


class RenderRecorder(gym.Wrapper):
    """
    Keeps the ``rgb_array`` render after the reset and after every step of the first ``max_episodes``
    episodes (inside the VecEnv, so that an episode's last frame is kept before the auto-reset).

    :param env: an env made with ``render_mode="rgb_array"``
    :param max_episodes: number of episodes recorded; later ones are played without rendering
    """

    def __init__(self, env: gym.Env, max_episodes: int) -> None:
        super().__init__(env)
        self.max_episodes = max_episodes
        self.episodes: list[list[np.ndarray]] = []  # each [T + 1] of (R, 2 R, 3) uint8

    def reset(self, **kwargs: Any) -> tuple[Any, dict[str, Any]]:
        obs, info = self.env.reset(**kwargs)
        self._episode_done = False
        if len(self.episodes) < self.max_episodes:
            self.episodes.append([self.env.render()])  # type: ignore[list-item]
        else:
            self._episode_done = True  # past the recorded episodes
        return obs, info

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        if not self._episode_done:
            self.episodes[-1].append(self.env.render())  # type: ignore[arg-type]
            self._episode_done = terminated or truncated
        return obs, float(reward), terminated, truncated, info


@dataclass
class PlayResult:
    """What :func:`play` measured: a record per room (:func:`~sb3_aerr.common.evaluation.evaluate_episodes`), videos."""

    episodes: list[dict[str, Any]]
    frames: list[list[np.ndarray]]  # the recorded episodes' rgb_array frames

    @property
    def docked(self) -> int:
        return sum(bool(r["docked"]) for r in self.episodes)

    @property
    def time_to_dock(self) -> float:
        """Mean time to dock (s) of the rooms where it docked; NaN if none."""
        times = [r["time_to_dock_capped"] for r in self.episodes if r["docked"]]
        return float(np.mean(times)) if times else math.nan

    def summary(self) -> str:
        n = len(self.episodes)
        out_view = [r for r in self.episodes if not r["start_in_view"]]
        lines = [
            f"docked {self.docked}/{n} rooms ({self.docked / max(n, 1):.2f}), "
            f"mean time to dock {self.time_to_dock:.1f} s where docked",
            f"  dock out of view at the start: {sum(bool(r['docked']) for r in out_view)}/{len(out_view)}",
        ]
        return "\n".join(lines)


def camera_of(model: BaseAlgorithm) -> tuple[int, int]:
    """
    The camera size and the number of stacked frames a model was trained on, from its observation space.

    :raises UsageError: the space is not a channel-first image (``[k, S, S]``, uint8)
    """
    space = model.observation_space
    if (
        not isinstance(space, spaces.Box)
        or space.dtype != np.uint8
        or len(space.shape) != 3
        or space.shape[1] != space.shape[2]
    ):
        raise UsageError(f"the model does not observe a square camera image [k, S, S] (uint8): it observes {space}")
    return int(space.shape[1]), int(space.shape[0])


def load_agent(path: str, device: str = "cpu") -> BaseAlgorithm:
    """
    Load a SAC agent (AERR-SAC or an SB3 SAC baseline) saved by SB3.

    :raises UsageError: a missing file or one that SB3 cannot load as SAC
    """
    model = load_sac(path, device)
    camera_of(model)
    return model


def make_play_env(image_size: int, n_stack: int, seed: int, video_rooms: int = 0, render_size: int = 160) -> VecEnv:
    """A one-env VecEnv of ``RoombaDock-v0`` as the model saw it (size, frame stack, channel first)."""
    import envs  # noqa: F401  (registers RoombaDock-v0)

    env_kwargs: dict[str, Any] = {"image_size": image_size}
    if video_rooms:
        env_kwargs.update(render_mode="rgb_array", render_size=render_size)
    env: VecEnv = make_vec_env(
        ENV_ID,
        n_envs=1,
        seed=seed,
        env_kwargs=env_kwargs,
        wrapper_class=functools.partial(RenderRecorder, max_episodes=video_rooms) if video_rooms else None,
    )
    if n_stack > 1:
        env = VecFrameStack(env, n_stack)
    return VecTransposeImage(env)


def play(
    model: BaseAlgorithm,
    rooms: int,
    seed: int,
    video_rooms: int = 0,
    render_size: int = 160,
    deterministic: bool = True,
) -> PlayResult:
    """
    Play ``rooms`` episodes in the rooms of ``seed``; record the first ``video_rooms``.

    :param model: a RoombaDock pixel agent (:func:`load_agent`)
    :param rooms: number of episodes, ``>= 1``
    :param seed: seed of the env, which draws the rooms
    :param video_rooms: number of episodes whose ``rgb_array`` frames are kept
    :param render_size: side of each half of the rendered view (pixels)
    :param deterministic: act by the policy's mode (the default, as every evaluation here), or sample
    """
    if rooms < 1 or video_rooms < 0:
        raise UsageError(f"rooms must be >= 1 and video rooms >= 0, got {rooms} and {video_rooms}")
    image_size, n_stack = camera_of(model)
    env = make_play_env(image_size, n_stack, seed, min(video_rooms, rooms), render_size)
    try:
        episodes = evaluate_episodes(model, env, rooms, deterministic)
        recorders = env.get_attr("episodes") if video_rooms else [[]]
    finally:
        env.close()
    return PlayResult(episodes, [list(frames) for frames in recorders[0]])


def write_video(frames: Sequence[Sequence[np.ndarray]], path: str, fps: int = 10) -> str:
    """The episodes one after the other as a GIF or MP4 (by the suffix; MP4 needs imageio-ffmpeg)."""
    import imageio.v3 as iio

    flat = [frame for episode in frames for frame in episode]
    if not flat:
        raise UsageError("no frames were recorded (--video-rooms 0?)")
    os.makedirs(os.path.dirname(path) or ".", exist_ok=True)
    if path.lower().endswith(".gif"):
        iio.imwrite(path, np.stack(flat), duration=1000 / fps, loop=0)
    else:
        iio.imwrite(path, np.stack(flat), fps=fps)
    return path


def write_strip(frames: Sequence[np.ndarray], path: str, n: int = 5) -> str:
    """``n`` frames of one episode, evenly spaced from its start to its end, side by side (PNG), 4 px apart."""
    import imageio.v3 as iio

    picks = np.linspace(0, len(frames) - 1, num=min(n, len(frames))).round().astype(int)
    gap = np.full((frames[0].shape[0], 4, 3), 255, np.uint8)
    row = [part for i in picks for part in (frames[i], gap)][:-1]
    os.makedirs(os.path.dirname(path) or ".", exist_ok=True)
    iio.imwrite(path, np.concatenate(row, axis=1))
    return path


def main(argv: list[str] | None = None) -> PlayResult:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument(
        "--model", required=True, help="a saved SAC agent (.zip), e.g. pretrained/aerr_sac_RoombaDock-v0.zip"
    )
    parser.add_argument("--rooms", type=int, default=50, help="episodes played (one room each)")
    parser.add_argument("--seed", type=int, default=1_000_000, help="env seed, which draws the rooms")
    parser.add_argument("--video", default=None, help="write the first --video-rooms episodes here (.gif or .mp4)")
    parser.add_argument("--video-rooms", type=int, default=2)
    parser.add_argument("--strip", default=None, help="write frames of the first recorded episode here (.png)")
    parser.add_argument("--render-size", type=int, default=160, help="side of each half of the rendered view")
    parser.add_argument("--stochastic", action="store_true", help="sample the actions (default: the policy's mode)")
    parser.add_argument("--device", default="cpu")
    args = parser.parse_args(argv)
    require_at_least(
        parser, ("--rooms", args.rooms, 1), ("--seed", args.seed, 0), ("--render-size", args.render_size, 16)
    )
    if args.video_rooms < 0 or ((args.video or args.strip) and args.video_rooms < 1):
        parser.error(f"--video-rooms must be >= 1 with --video or --strip, got {args.video_rooms}")
    if args.video and os.path.splitext(args.video)[1].lower() not in (".gif", ".mp4"):
        parser.error(f"--video {args.video}: the suffix must be .gif or .mp4")
    if args.strip and os.path.splitext(args.strip)[1].lower() != ".png":
        parser.error(f"--strip {args.strip}: the suffix must be .png")
    th.set_num_threads(max(1, int(os.environ.get("OMP_NUM_THREADS", "1"))))
    recorded = args.video_rooms if args.video or args.strip else 0
    try:
        model = load_agent(args.model, args.device)
        result = play(model, args.rooms, args.seed, recorded, args.render_size, not args.stochastic)
        print(result.summary())
        if args.video:
            print(f"video: {write_video(result.frames, args.video)}")
        if args.strip:
            print(f"strip: {write_strip(result.frames[0], args.strip)}")
    except UsageError as error:
        print(f"python -m sb3_aerr.play: error: {error}", file=sys.stderr)
        raise SystemExit(2) from None
    return result


if __name__ == "__main__":
    main()
