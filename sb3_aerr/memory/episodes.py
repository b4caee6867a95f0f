"""
Recorded episodes and observation handling shared by the memory tools.

An :class:`EpisodeRecord` holds what an AERR agent saw and did in one episode, with the
posterior mean ``mu_t`` it computed at each step: the "true" latents against which recall,
imagination and association are measured.
"""

import contextlib
from collections.abc import Callable, Iterator, Sequence
from typing import Any, NamedTuple, Protocol, TypeAlias

import gymnasium as gym
import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.preprocessing import is_image_space
from stable_baselines3.common.vec_env import VecEnv

from sb3_aerr.common.buffers import AERRReplayBuffer
from sb3_aerr.common.torch_layers import OBS_KEY
from sb3_aerr.sac.policies import AERRPolicy

# Observations on the numpy side: an array, or a dict of arrays for ``spaces.Dict``.
NumpyObs: TypeAlias = np.ndarray | dict[str, np.ndarray]


class EpisodeRecord(NamedTuple):
    """
    One recorded episode of ``T`` steps, as the agent saw it (``O_0 .. O_{T-1}``).

    Images are channel-first, in the model's observation space (as the replay buffer stores them).
    """

    observations: NumpyObs  # O_t                                   [T, *obs_shape]
    actions: np.ndarray  # A_t taken after O_t, scaled to [-1, 1]       [T, A]
    latents: np.ndarray  # mu_t, the mean of q(Z_t | X_t, C_t)          [T, D]
    rewards: np.ndarray  # R_t                                         [T]

    @property
    def length(self) -> int:
        """Number of steps ``T``."""
        return int(self.latents.shape[0])

    @property
    def prev_actions(self) -> np.ndarray:
        """``A_{t-1}`` of each step, zeros at the first ``[T, A]``."""
        return np.concatenate([np.zeros_like(self.actions[:1]), self.actions[:-1]], axis=0)


class Controller(Protocol):
    """A scripted controller in the form of ``envs.scripted``: ``reset(env)`` then ``act(obs, env)``."""

    def reset(self, env: Any) -> None: ...

    def act(self, obs: np.ndarray, env: Any) -> np.ndarray: ...


def aerr_policy(model: Any) -> AERRPolicy:
    """The :class:`AERRPolicy` of a model (an AERR-SAC model or the policy itself)."""
    policy = getattr(model, "policy", model)
    if not isinstance(policy, AERRPolicy):
        raise TypeError(f"the memory tools need an AERR model (SAC with AERRPolicy), got {type(policy).__name__}")
    return policy


@contextlib.contextmanager
def seeded(seed: int | None) -> Iterator[None]:
    """
    Run a block under a torch seed without disturbing the global RNGs (``None``: no seeding): the CPU's and, where
    CUDA is in use, each CUDA device's, which are saved and restored around the block. (``th.manual_seed``
    alone would seed every CUDA device for good, so that training replayed the same noise after each memory log.)
    """
    if seed is None:
        yield
        return
    cuda = th.cuda.is_available() and th.cuda.is_initialized()
    devices = list(range(th.cuda.device_count())) if cuda else []
    with th.random.fork_rng(devices=devices):
        th.random.default_generator.manual_seed(seed)
        if cuda:
            th.cuda.manual_seed_all(seed)
        yield


def observation_parts(space: spaces.Space) -> dict[str, spaces.Space]:
    """The parts of an observation space by key (``"obs"`` for a non-Dict space), as the decoder names them."""
    if isinstance(space, spaces.Dict):
        return dict(space.spaces)
    return {OBS_KEY: space}


def is_image_part(policy: AERRPolicy, part: spaces.Space) -> bool:
    """Whether a (channel-first) observation part is an image that the decoder squashes to [0, 1]."""
    return is_image_space(part, check_channels=False, normalized_image=not policy.aerr.normalize_images)


def _as_part(array: Any, part: spaces.Space, name: str) -> np.ndarray:
    """One observation part as a channel-first batch ``[B, *shape]``, or a clear error."""
    array = np.asarray(array)
    shape = tuple(part.shape)  # type: ignore[arg-type]
    channel_last = (*shape[1:], shape[0]) if len(shape) == 3 else None
    for candidate, batched in ((array.shape, False), (array.shape[1:], True)):
        if not batched or array.ndim == len(shape) + 1:
            if tuple(candidate) == shape:
                return array if batched else array[None]
            if channel_last is not None and tuple(candidate) == channel_last:
                moved = np.moveaxis(array, -1, -3)
                return moved if batched else moved[None]
    expected = f"{shape}" + (f" (channel-first) or {channel_last} (channel-last)" if channel_last else "")
    raise ValueError(
        f"{name} has shape {array.shape}, but the model expects {expected}, optionally with a leading batch axis"
    )


def as_model_obs(policy: AERRPolicy, observations: Any) -> dict[str, np.ndarray]:
    """
    Observations as channel-first batches by part (``"obs"`` for a non-Dict space).

    :param policy: the AERR policy
    :param observations: one observation or a batch, channel-last or channel-first
    :raises ValueError: naming the given and the expected shapes
    """
    parts = observation_parts(policy.aerr.observation_space)
    if isinstance(observations, dict):
        missing = set(parts) - set(observations)
        if missing:
            raise ValueError(f"observation dict lacks the key(s) {sorted(missing)}; expected {sorted(parts)}")
        out = {key: _as_part(observations[key], part, f"observation[{key!r}]") for key, part in parts.items()}
    else:
        if isinstance(policy.aerr.observation_space, spaces.Dict):
            raise ValueError(f"the model expects a dict observation with keys {sorted(parts)}")
        out = {OBS_KEY: _as_part(observations, parts[OBS_KEY], "observation")}
    sizes = {value.shape[0] for value in out.values()}
    if len(sizes) != 1:
        raise ValueError(f"observation parts have different batch sizes {sorted(sizes)}")
    return out


def join_parts(policy: AERRPolicy, parts: dict[str, np.ndarray]) -> NumpyObs:
    """The inverse of the split by part: an array for a non-Dict space."""
    if isinstance(policy.aerr.observation_space, spaces.Dict):
        return parts
    return parts[OBS_KEY]


def parts_to_tensor(policy: AERRPolicy, parts: dict[str, np.ndarray]) -> th.Tensor | dict[str, th.Tensor]:
    """Raw observation parts as the tensors that ``AERRModel.encode`` takes."""
    tensors = {key: th.as_tensor(value, device=policy.device) for key, value in parts.items()}
    if isinstance(policy.aerr.observation_space, spaces.Dict):
        return tensors
    return tensors[OBS_KEY]


def decoded_to_numpy(policy: AERRPolicy, decoded: dict[str, th.Tensor]) -> dict[str, np.ndarray]:
    """
    Decoded observation means as numpy, in the observation's own dtype and scale: uint8 frames for uint8
    images (scaled back from [0, 1] when the policy normalises them), floats for float images and vectors.
    """
    parts = observation_parts(policy.aerr.observation_space)
    out = {}
    for key, value in decoded.items():
        array = value.detach().cpu().numpy()
        if is_image_part(policy, parts[key]) and parts[key].dtype == np.uint8:
            scale = 255.0 if policy.aerr.normalize_images else 1.0
            array = np.clip(np.rint(array * scale), 0, 255).astype(np.uint8)
        out[key] = array
    return out


def to_unit_scale(policy: AERRPolicy, key: str, array: np.ndarray) -> np.ndarray:
    """Observation part in the scale errors are measured in: images in [0, 1], vectors as floats."""
    part = observation_parts(policy.aerr.observation_space)[key]
    array = np.asarray(array)
    if is_image_part(policy, part) and array.dtype == np.uint8:
        return array.astype(np.float32) / 255.0
    return array.astype(np.float32)


def split_obs(policy: AERRPolicy, observations: NumpyObs) -> dict[str, np.ndarray]:
    """Split stored observations (array or dict) into parts by key, without any shape change."""
    if isinstance(observations, dict):
        return dict(observations)
    return {OBS_KEY: observations}


def _scaled_action(policy: AERRPolicy, action: np.ndarray) -> np.ndarray:
    scaled = policy.scale_action(np.asarray(action, dtype=np.float32).reshape(1, -1))
    return np.clip(scaled, -1.0, 1.0).astype(np.float32)


def record_episodes(
    model: Any,
    env: gym.Env | str,
    n_episodes: int = 1,
    controller: Controller | Callable[[np.ndarray], np.ndarray] | None = None,
    deterministic: bool = True,
    seed: int = 0,
    max_steps: int | None = None,
    env_kwargs: dict[str, Any] | None = None,
) -> list[EpisodeRecord]:
    """
    Roll episodes with the agent's recurrent memory and keep frames, actions and ``mu_t``.

    The encoder runs at every step as when the agent acts (:meth:`AERRPolicy.encode_step`,
    then :meth:`AERRPolicy.advance_memory`), whoever chooses the action.

    :param model: an AERR-SAC model (or its policy)
    :param env: a Gymnasium env (not a VecEnv) or a registered id
    :param n_episodes: number of episodes; episode ``i`` resets with ``seed + i``
    :param controller: who acts: ``None`` for the model's actor, an object with ``reset(env)``
        and ``act(obs, env)`` (``envs.scripted``'s controllers, given the unwrapped env), or a
        callable ``obs -> action``. Actions are in the env's action space
    :param deterministic: use the actor's mean action (when the model acts)
    :param seed: seed of the env resets and of the actor's sampling
    :param max_steps: cut episodes after this many steps (``None``: the env's own end)
    :param env_kwargs: keyword arguments of ``gym.make`` when ``env`` is an id
    :return: one :class:`EpisodeRecord` per episode
    """
    if n_episodes < 1:
        raise ValueError(f"n_episodes must be at least 1, got {n_episodes!r}")
    if max_steps is not None and max_steps < 1:
        raise ValueError(f"max_steps must be at least 1 (or None: the env's own end), got {max_steps!r}")
    if isinstance(env, VecEnv):
        raise ValueError(
            "record_episodes plays one Gymnasium env (or a registered id), not a VecEnv: pass e.g. "
            "gym.make(env_id), or vec_env.envs[0] of a DummyVecEnv"
        )
    policy = aerr_policy(model)
    policy.set_training_mode(False)
    own_env = isinstance(env, str)
    gym_env = gym.make(env, **(env_kwargs or {})) if isinstance(env, str) else env
    records = []
    try:
        with seeded(seed), th.no_grad():
            for episode in range(n_episodes):
                obs, _ = gym_env.reset(seed=seed + episode)
                if controller is not None and hasattr(controller, "reset"):
                    controller.reset(gym_env.unwrapped)
                memory = policy.initial_memory(1)
                frames: list[dict[str, np.ndarray]] = []
                actions: list[np.ndarray] = []
                latents: list[np.ndarray] = []
                rewards: list[float] = []
                done = False
                while not done and (max_steps is None or len(latents) < max_steps):
                    parts = as_model_obs(policy, obs)
                    mu, actor_input = policy.act_step(parts_to_tensor(policy, parts), memory)  # mu_t [1, D]
                    if controller is None:
                        scaled = policy.actor(actor_input, deterministic=deterministic).cpu().numpy().astype(np.float32)
                        env_action = policy.unscale_action(scaled)[0]
                    else:
                        act = controller.act if hasattr(controller, "act") else None
                        raw = act(obs, gym_env.unwrapped) if act is not None else controller(obs)  # type: ignore[operator]
                        scaled = _scaled_action(policy, raw)
                        env_action = np.asarray(raw, dtype=np.float32)
                    memory = policy.advance_memory(memory, mu.cpu().numpy(), scaled)
                    frames.append({key: value[0] for key, value in parts.items()})
                    actions.append(scaled[0])
                    latents.append(mu.cpu().numpy()[0])
                    obs, reward, terminated, truncated, _ = gym_env.step(env_action)
                    rewards.append(float(reward))
                    done = bool(terminated or truncated)
                stacked = {key: np.stack([f[key] for f in frames]) for key in frames[0]}
                records.append(
                    EpisodeRecord(
                        observations=join_parts(policy, stacked),
                        actions=np.stack(actions),
                        latents=np.stack(latents).astype(np.float32),
                        rewards=np.asarray(rewards, dtype=np.float32),
                    )
                )
    finally:
        if own_env:
            gym_env.close()
    return records


def as_latents(policy: AERRPolicy, source: Any, at: int) -> np.ndarray:
    """
    Latents ``[B, D]`` from an array (``[D]`` or ``[B, D]``), an :class:`EpisodeRecord` or a
    sequence of them (the latent at step ``at`` of each, negative counting from the end).
    """
    if isinstance(source, EpisodeRecord):
        source = [source]
    if (
        isinstance(source, Sequence)
        and not isinstance(source, np.ndarray)
        and source
        and isinstance(source[0], EpisodeRecord)
    ):
        rows = []
        for record in source:
            if not -record.length <= at < record.length:
                raise ValueError(f"step {at} is outside an episode of {record.length} steps")
            rows.append(record.latents[at])
        latents = np.stack(rows)
    else:
        latents = np.asarray(source, dtype=np.float32)
        if latents.ndim == 1:
            latents = latents[None]
    if latents.ndim != 2 or latents.shape[1] != policy.latent_dim:
        raise ValueError(
            f"latents have shape {latents.shape}, expected [batch, {policy.latent_dim}] (or [{policy.latent_dim}])"
        )
    return latents.astype(np.float32)


def encode_episode(
    model: Any, observations: Any, actions: np.ndarray, rewards: np.ndarray | None = None
) -> EpisodeRecord:
    """
    Compute the agent's latents ``mu_t`` along a given episode (frames and scaled actions
    from any source: a dataset, the replay buffer, another agent).

    :param model: an AERR-SAC model (or its policy)
    :param observations: ``O_0 .. O_{T-1}``, channel-first or channel-last (a dict for Dict spaces)
    :param actions: ``A_0 .. A_{T-1}`` scaled to [-1, 1] ``[T, A]``
    :param rewards: ``[T]`` (zeros if not given)
    :return: the :class:`EpisodeRecord` with the recomputed latents
    """
    policy = aerr_policy(model)
    parts = as_model_obs(policy, observations)
    length = next(iter(parts.values())).shape[0]
    actions = np.asarray(actions, dtype=np.float32)
    action_dim = policy.aerr.action_dim
    if actions.shape != (length, action_dim) and not (action_dim == 1 and actions.shape == (length,)):
        raise ValueError(
            f"actions have shape {actions.shape}, expected [{length}, {action_dim}]: one action A_t of each of the "
            f"{length} observations"
        )
    actions = actions.reshape(length, action_dim)
    if not np.all(np.isfinite(actions)):
        raise ValueError("actions are not finite")
    if np.any(np.abs(actions) > 1.0 + 1e-6):
        raise ValueError(
            "actions must be scaled to [-1, 1], as the replay buffer stores them (policy.scale_action), got values "
            f"in [{actions.min():.3g}, {actions.max():.3g}]"
        )
    policy.set_training_mode(False)
    memory = policy.initial_memory(1)
    latents = np.zeros((length, policy.latent_dim), dtype=np.float32)
    with th.no_grad():
        for t in range(length):
            step = {key: value[t : t + 1] for key, value in parts.items()}
            mu = policy.encode_step(parts_to_tensor(policy, step), memory).cpu().numpy()  # [1, D]
            latents[t] = mu[0]
            memory = policy.advance_memory(memory, mu, actions[t : t + 1])
    return EpisodeRecord(
        observations=join_parts(policy, parts),
        actions=actions,
        latents=latents,
        rewards=np.zeros(length, np.float32) if rewards is None else np.asarray(rewards, np.float32),
    )


def buffer_episodes(
    model: Any, max_episodes: int | None = None, stored_latents: bool = False, newest: bool = True
) -> list[EpisodeRecord]:
    """
    The complete episodes (first step to episode end) held in the model's replay buffer.

    Rows are walked in the order they were added (the buffer's global row counter), so this
    stays right after the circular buffer wrapped around.

    :param model: an AERR-SAC model with an :class:`~sb3_aerr.common.buffers.AERRReplayBuffer`
    :param max_episodes: most episodes returned (``None``: all)
    :param stored_latents: keep the buffer's (refreshed) latents instead of recomputing them
        with the current encoder along each episode
    :param newest: with ``max_episodes``, the most recent episodes (otherwise the oldest)
    """
    policy = aerr_policy(model)
    if max_episodes is not None and max_episodes < 1:
        raise ValueError(f"max_episodes must be at least 1 (or None: all), got {max_episodes!r}")
    if not hasattr(model, "replay_buffer"):
        raise ValueError("buffer_episodes reads the model's replay buffer: pass the model, not its policy")
    buffer = model.replay_buffer
    if not isinstance(buffer, AERRReplayBuffer):
        raise ValueError(f"buffer_episodes reads an AERRReplayBuffer, the model has {type(buffer).__name__}")
    size = buffer.size()
    if size == 0:
        raise ValueError(
            "the model's replay buffer holds no steps (loaded without its buffer? model.load_replay_buffer(path))"
        )
    order = np.argsort(buffer.row_counter[:size])  # rows in add order
    episodes = []
    for env in range(buffer.n_envs):
        ids = buffer.episode_ids[order, env]
        for episode_id in dict.fromkeys(ids.tolist()):
            rows = order[ids == episode_id]
            steps = buffer.episode_steps[rows, env]
            complete = steps[0] == 0 and bool(buffer.episode_ends[rows[-1], env])
            contiguous = np.all(np.diff(buffer.row_counter[rows]) == 1)
            if complete and contiguous:
                episodes.append((int(buffer.row_counter[rows[0]]), env, rows))
    episodes.sort(key=lambda item: item[0])
    if max_episodes is not None:
        episodes = episodes[-max_episodes:] if newest else episodes[:max_episodes]
    records = []
    for _, env, rows in episodes:
        obs = {key or OBS_KEY: array[rows, env] for key, array in buffer.observations.items()}
        observations = join_parts(policy, obs)
        if stored_latents:
            records.append(
                EpisodeRecord(
                    observations, buffer.actions[rows, env], buffer.latents[rows, env], buffer.rewards[rows, env]
                )
            )
        else:
            records.append(encode_episode(model, observations, buffer.actions[rows, env], buffer.rewards[rows, env]))
    return records
