r"""
Train an AERR representation on controller data, for the memory tools' figures.

The representation does not need SAC: AERR's loss alone trains it (SAC's losses never reach
the encoder by default). This fills an AERR-SAC model's replay buffer with episodes of a
controller (``envs.scripted``'s scripted docking controller, or uniform random actions; in
Python, :func:`collect` takes any controller), the encoder running at every step as when the
agent acts, then runs
``model.train`` for a wall-clock budget and saves the model (and its buffer).

    python -m sb3_aerr.memory.fit --env RoombaDock64-v0 --controller scripted --steps 20000 \
        --minutes 30 --out bench_out/memory/roomba64.zip
"""

import argparse
import json
import os
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
from stable_baselines3.common.logger import configure

from sb3_aerr.common.cli import require_at_least
from sb3_aerr.memory.episodes import Controller, aerr_policy, as_model_obs, parts_to_tensor, seeded

# A CPU-sized configuration for 64 px images (the paper's is 512-d with 32-64 filters); the
# objective and the conv layers (a 4x4 stride-4 patch layer, two stride-2 layers) are AERRPolicy's
# image defaults. Measured in docs/results/recall: about 195 ms an update at batch 64 on one thread
# here. Until 2026-12-23, four stride-2 layers of 16-32-64-128 filters (section 17); the shipped
# memory file records its own.
SMALL_IMAGE_KWARGS: dict[str, Any] = dict(
    latent_dim=128,
    features_extractor_kwargs=dict(features_dim=256, channels=(64, 64, 128)),
    image_channels=(64, 64, 128),
    encoder_net_arch=[256],
    # No hidden layer in the decoder torso: the heads of p(O_t, A_{t-1}, first_t, Z_{t-k} | Z_t) read
    # tanh(Z_t) directly (docs/results/recall, section 8: at 3000 updates, three seeds each, every
    # held-out frame 21.1-21.4 against 20.4-20.6 dB, the worst lag-jump recalled frame 15.7-16.9
    # against 14.4-14.9 and the worst step-by-step one 13.2-13.6 against 11.3-12.0 with a 256-wide
    # torso). Until 2026-12-21 this was [256]; the shipped memory file is trained without it (section 3).
    decoder_net_arch=[],
    prior_net_arch=[256],
    net_arch=[64, 64],
)


def collect(
    model: Any,
    env: gym.Env,
    n_steps: int,
    controller: Controller | None = None,
    action_noise: float = 0.0,
    seed: int = 0,
) -> int:
    """
    Add ``n_steps`` steps of ``controller`` (``None``: uniform random actions) to the model's
    replay buffer, with the encoder's ``mu_t`` of each step.

    :param model: an AERR-SAC model
    :param env: a Gymnasium env (episode ``i`` resets with ``seed + i``)
    :param n_steps: steps to add
    :param controller: ``reset(env)`` / ``act(obs, env)``, given the unwrapped env
    :param action_noise: standard deviation of Gaussian noise added to the scaled actions
    :param seed: seed of the resets and the noise
    :return: the number of episodes begun
    """
    policy = aerr_policy(model)
    buffer = model.replay_buffer
    rng = np.random.default_rng(seed)
    policy.set_training_mode(False)
    buffer.start_new_episodes()
    episode, done, added = 0, True, 0
    obs: Any = None
    memory = policy.initial_memory(1)
    with seeded(seed), th.no_grad():
        while added < n_steps:
            if done:
                obs, _ = env.reset(seed=seed + episode)
                episode += 1
                if controller is not None:
                    controller.reset(env.unwrapped)
                memory = policy.initial_memory(1)
            parts = as_model_obs(policy, obs)
            mu = policy.encode_step(parts_to_tensor(policy, parts), memory).cpu().numpy()  # mu_t [1, D]
            if controller is None:
                scaled = rng.uniform(-1, 1, (1, policy.aerr.action_dim))
            else:
                scaled = policy.scale_action(np.asarray(controller.act(obs, env.unwrapped), np.float32).reshape(1, -1))
            scaled = np.clip(scaled + action_noise * rng.standard_normal(scaled.shape), -1, 1).astype(np.float32)
            next_obs, reward, terminated, truncated, _ = env.step(policy.unscale_action(scaled)[0])
            done = bool(terminated or truncated)
            buffer.stage_latents(mu)
            stored = dict(parts)
            next_parts = as_model_obs(policy, next_obs)
            join = (lambda p: p) if isinstance(obs, dict) else (lambda p: p["obs"])
            buffer.add(
                join(stored),
                join(next_parts),
                scaled,
                np.array([reward], dtype=np.float32),
                np.array([done]),
                [{"TimeLimit.truncated": bool(truncated and not terminated)}],
            )
            memory = policy.advance_memory(memory, mu, scaled)
            obs = next_obs
            added += 1
    buffer.start_new_episodes()
    return episode


def refresh_all_latents(model: Any, batch_rows: int = 1) -> None:
    """
    Recompute every stored ``mu_t`` with the current encoder, walking the buffer in the order
    the steps were added, so that each context holds latents already refreshed (for instance
    after loading a buffer collected by an earlier encoder).

    :param model: an AERR-SAC model with an :class:`~sb3_aerr.common.buffers.AERRReplayBuffer`
    :param batch_rows: rows encoded together (1 is exact; more is faster but a row's context
        then holds the older latents of the rows in the same batch)
    """
    policy = aerr_policy(model)
    buffer = model.replay_buffer
    size = buffer.size()
    order = np.argsort(buffer.row_counter[:size])
    envs = np.arange(buffer.n_envs)
    policy.set_training_mode(False)
    with th.no_grad():
        for start in range(0, size, batch_rows):
            rows = np.repeat(order[start : start + batch_rows], buffer.n_envs)
            cols = np.tile(envs, len(rows) // buffer.n_envs)
            context, mask, _ = buffer.context(rows, cols, 0)
            obs = buffer.observations_at(rows, cols)
            obs_tensor = buffer._obs_to_torch(obs)
            firsts = th.as_tensor((buffer.episode_steps[rows, cols] == 0).astype(np.float32)).view(-1, 1)
            mu = policy.aerr.encode(
                obs_tensor,
                buffer.to_torch(buffer.prev_actions[rows, cols]),
                firsts.to(policy.device),
                buffer.to_torch(context),
                buffer.to_torch(mask.astype(np.float32)),
            ).mean
            buffer.latents[rows, cols] = mu.cpu().numpy()
            buffer.latent_written_at[rows, cols] = buffer.n_adds - 1


def fit(
    model: Any,
    minutes: float,
    batch_size: int = 64,
    chunk: int = 100,
    log: Any = print,
    save_path: str | None = None,
    save_minutes: float = 10.0,
    max_updates: int | None = None,
) -> int:
    """
    Run ``model.train`` in chunks of ``chunk`` gradient steps for ``minutes`` (or until
    ``max_updates`` gradient steps, whichever comes first); returns the steps made.

    :param save_path: save the model there every ``save_minutes`` (``None``: never)
    :param max_updates: stop after this many gradient steps (``None``: the time budget alone);
        a fixed count compares settings fairly on a shared machine, where time is noisy
    """
    now = time.monotonic()
    deadline, next_save = now + 60 * minutes, now + 60 * save_minutes
    steps = 0
    while time.monotonic() < deadline and (max_updates is None or steps < max_updates):
        if max_updates is not None:
            chunk = min(chunk, max_updates - steps)
        if save_path is not None and time.monotonic() > next_save:
            replace_atomically(model.save, save_path)
            next_save += 60 * save_minutes
        model.train(gradient_steps=chunk, batch_size=batch_size)
        steps += chunk
        values = model.logger.name_to_value
        log(
            f"{steps} steps: "
            + " ".join(
                f"{k.split('/')[1]}={values[k]:.3f}"
                for k in sorted(values)
                if k.startswith("aerr/") and "lag_" not in k
            )
        )
        model.logger.dump(steps)
    return steps


def save_release(model: Any, path: str) -> None:
    """
    Save ``model`` for sharing (``pretrained/``): the same zip as ``model.save``, loadable by
    ``SAC.load``, with every optimizer's moment estimates dropped (Adam's state, twice the
    parameters' size, is rebuilt from zero if training goes on). Call it last: it clears them in
    ``model`` too.
    """
    optimizers = [model.policy.aerr_optimizer, model.actor.optimizer, model.critic.optimizer]
    if getattr(model, "ent_coef_optimizer", None) is not None:
        optimizers.append(model.ent_coef_optimizer)
    for optimizer in optimizers:
        optimizer.state.clear()
    replace_atomically(model.save, path)


DEFAULT_LEARNING_RATE = 1e-3


def replace_atomically(write: Callable[[str], Any], path: str) -> None:
    """
    Write ``path`` through ``write(temporary)`` into a temporary file beside it (same suffix), then move
    that in place: a run killed mid-write keeps the file it had (SB3's ``save`` writes in place).
    """
    suffix = os.path.splitext(path)[1]
    final = path if suffix else path + ".zip"  # as SB3's save names a path without a suffix
    folder = os.path.dirname(final) or "."
    os.makedirs(folder, exist_ok=True)  # as SB3's save makes it
    handle, temporary = tempfile.mkstemp(prefix=".tmp_", suffix=suffix or ".zip", dir=folder)
    os.close(handle)
    umask = os.umask(0)
    os.umask(umask)
    try:
        write(temporary)
        os.chmod(temporary, 0o666 & ~umask)  # a plain file's mode, not mkstemp's 0600
        os.replace(temporary, final)
    finally:
        if os.path.exists(temporary):
            os.remove(temporary)


def resumed_model(parser: argparse.ArgumentParser, path: str, env: gym.Env) -> Any:
    """The AERR-SAC model saved at ``path``, set on ``env``, or one line (``parser.error``) naming the problem."""
    from sb3_aerr.common.cli import UsageError, load_sac
    from sb3_aerr.sac.policies import AERRPolicy

    try:
        model = load_sac(path, flag="--resume")
    except UsageError as error:
        parser.error(str(error))
    if not isinstance(model.policy, AERRPolicy):
        parser.error(f"--resume {path}: a {type(model.policy).__name__} model, not an AERR-SAC one")
    try:
        model.set_env(env)
    except ValueError as error:
        parser.error(f"--resume {path}: does not fit --env ({error})")
    return model


def build_parser() -> argparse.ArgumentParser:
    """The command line of ``python -m sb3_aerr.memory.fit``."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default="RoombaDock64-v0")
    parser.add_argument("--controller", choices=("scripted", "random"), default="scripted")
    parser.add_argument("--steps", type=int, default=20_000, help="environment steps collected")
    parser.add_argument("--action-noise", type=float, default=0.1)
    parser.add_argument("--minutes", type=float, default=30.0, help="wall-clock training budget")
    parser.add_argument("--updates", type=int, default=None, help="stop after this many updates (default: --minutes)")
    parser.add_argument("--batch-size", type=int, default=64)
    parser.add_argument(
        "--learning-rate", type=float, default=None, help="Adam's step size (default 1e-3; with --resume, the model's)"
    )
    parser.add_argument("--policy-kwargs", default=None, help="JSON, merged over SMALL_IMAGE_KWARGS")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", required=True, help="model path (.zip)")
    parser.add_argument("--save-buffer", action="store_true", help="save the collected buffer (OUT_buffer.pkl)")
    parser.add_argument("--buffer", default=None, help="train on a saved buffer instead of collecting")
    parser.add_argument("--resume", default=None, help="go on training this saved model (with --buffer)")
    parser.add_argument(
        "--release", default=None, help="also save a copy without optimizer state here, for sharing (see save_release)"
    )
    return parser


def parse_args(parser: argparse.ArgumentParser, argv: list[str] | None) -> tuple[argparse.Namespace, dict[str, Any]]:
    """
    The checked arguments, and the ``--policy-kwargs`` object (exits through ``parser.error`` with one
    line naming a bad value or a missing file).
    """
    args = parser.parse_args(argv)
    if not args.minutes > 0:
        parser.error(f"--minutes must be positive, got {args.minutes}")
    require_at_least(
        parser,
        ("--updates", args.updates, 1),
        ("--steps", args.steps, 1),
        ("--batch-size", args.batch_size, 1),
        ("--seed", args.seed, 0),
    )
    if not (np.isfinite(args.action_noise) and args.action_noise >= 0):
        parser.error(f"--action-noise must be a finite number >= 0, got {args.action_noise}")
    if args.learning_rate is not None and not (np.isfinite(args.learning_rate) and args.learning_rate > 0):
        parser.error(f"--learning-rate must be a finite number > 0, got {args.learning_rate}")
    if args.resume:  # the saved model brings its settings, and its data comes from --buffer
        if not args.buffer:
            parser.error("--resume goes on training on the data it was fitted on: give that data as --buffer")
        for flag, value in (("--policy-kwargs", args.policy_kwargs), ("--learning-rate", args.learning_rate)):
            if value is not None:
                parser.error(f"{flag} does not apply with --resume: the saved model keeps its own settings")
    for flag, path in (("--buffer", args.buffer), ("--resume", args.resume)):
        if path and not os.path.isfile(path):
            parser.error(f"{flag} {path}: no such file")
    try:
        extra = json.loads(args.policy_kwargs) if args.policy_kwargs else {}
    except ValueError as error:
        parser.error(f"--policy-kwargs is not JSON ({error})")
    if not isinstance(extra, dict):
        parser.error(f"--policy-kwargs must be a JSON object, got {args.policy_kwargs}")
    return args, extra


def write_summary(
    model: Any, args: argparse.Namespace, updates: int, train_seconds: float, episodes: int | None = None
) -> dict[str, Any]:
    """
    Write ``OUT_fit.json``, what the fit was and cost (for its README), and return it.

    :param episodes: the episodes collected (their env seeds are ``--seed`` on, one each, so that
        held-out episodes can keep away from them); ``None`` for data from ``--buffer``
    """
    summary = dict(
        env=args.env,
        controller=args.controller,
        env_seeds=None if episodes is None else [args.seed, args.seed + episodes - 1],
        steps_collected=model.replay_buffer.size(),
        updates=updates,
        batch_size=args.batch_size,
        train_seconds=round(train_seconds, 1),
        ms_per_update=round(1000 * train_seconds / max(updates, 1), 1),
        policy_kwargs=model.policy_kwargs,
        resumed_from=args.resume,
        torch_threads=th.get_num_threads(),
    )
    replace_atomically(
        lambda path: Path(path).write_text(json.dumps(summary, indent=1, default=str)),
        os.path.splitext(args.out)[0] + "_fit.json",
    )
    return summary


def main(argv: list[str] | None = None) -> None:
    parser = build_parser()
    args, extra = parse_args(parser, argv)
    th.set_num_threads(1)
    import envs  # noqa: F401 - registers the env ids
    from envs.scripted import ScriptedDockingController
    from sb3_aerr.common.buffers import AERRReplayBuffer
    from sb3_aerr.common.cli import UsageError, load_replay_buffer
    from sb3_aerr.sac.policies import AERRPolicy
    from sb3_aerr.sac.sac import SAC

    kwargs = {**SMALL_IMAGE_KWARGS, **extra}
    try:
        env = gym.make(args.env)
    except gym.error.Error as error:
        parser.error(f"--env {args.env}: {error}")
    if args.resume:  # go on training a saved model (its optimizer state included)
        model = resumed_model(parser, args.resume, env)
    else:
        model = SAC(
            AERRPolicy,
            env,
            buffer_size=args.steps + 100,
            learning_starts=0,
            learning_rate=DEFAULT_LEARNING_RATE if args.learning_rate is None else args.learning_rate,
            policy_kwargs=kwargs,
            seed=args.seed,
            device="cpu",
        )
    folder = os.path.splitext(args.out)[0] + "_log"
    model.set_logger(configure(folder, ["csv", "tensorboard"]))
    start = time.perf_counter()
    controller = ScriptedDockingController() if args.controller == "scripted" else None
    episodes = None
    if args.buffer:  # reuse collected data (its stored latents get refreshed by the updates)
        try:
            load_replay_buffer(model, args.buffer)
        except UsageError as error:
            parser.error(str(error))
        if not isinstance(model.replay_buffer, AERRReplayBuffer):
            parser.error(f"--buffer {args.buffer}: a {type(model.replay_buffer).__name__}, not an AERRReplayBuffer")
        print(f"loaded {model.replay_buffer.size()} steps from {args.buffer}", flush=True)
    else:
        episodes = collect(model, env, args.steps, controller, args.action_noise, args.seed)
        print(f"collected {args.steps} steps in {episodes} episodes in {time.perf_counter() - start:.0f} s", flush=True)
    if args.resume:
        refresh_start = time.perf_counter()
        refresh_all_latents(model)
        print(f"refreshed all stored latents in {time.perf_counter() - refresh_start:.0f} s", flush=True)
    if args.save_buffer and not args.buffer:  # the observations, for the references of the memory metrics
        replace_atomically(model.save_replay_buffer, os.path.splitext(args.out)[0] + "_buffer.pkl")
    train_start = time.perf_counter()
    steps = fit(
        model,
        args.minutes,
        args.batch_size,
        log=lambda line: print(line, flush=True),
        save_path=args.out,
        max_updates=args.updates,
    )
    train_seconds = time.perf_counter() - train_start
    replace_atomically(model.save, args.out)
    if args.save_buffer:  # with its refreshed latents, to resume from
        replace_atomically(model.save_replay_buffer, os.path.splitext(args.out)[0] + "_buffer.pkl")
    summary = write_summary(model, args, steps, train_seconds, episodes)
    if args.release:
        save_release(model, args.release)
    print(
        f"trained {steps} gradient steps in {train_seconds:.0f} s ({summary['ms_per_update']:.0f} ms an update; "
        f"{time.perf_counter() - start:.0f} s in all); saved {args.out}"
    )


if __name__ == "__main__":
    main()
