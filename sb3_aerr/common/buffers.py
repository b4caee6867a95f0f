"""Replay buffer of AERR: single time steps with stored latents that updates refresh (paper, section 4)."""

from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.buffers import BaseBuffer, ReplayBuffer
from stable_baselines3.common.vec_env import VecNormalize

from sb3_aerr.common.checks import check_n_step_returns
from sb3_aerr.common.torch_layers import OBS_KEY, recall_dim, recall_image_keys, validate_obs_lags
from sb3_aerr.common.type_aliases import AERREncoderInputs, AERRReplayBufferSamples, TensorObs

# Row counter of a row never written: far from any real counter minus a lag.
_UNWRITTEN = np.iinfo(np.int64).min // 2
RECALL_DRAWS: tuple[str, ...] = ("lags", "steps")


class _OneStep(NamedTuple):
    """The one-step fields of sampled steps, as tensors: what the TD target reads with ``n_steps=1``."""

    rewards: th.Tensor  # R_t [B, 1]
    dones: th.Tensor  # terminated at t [B, 1]
    next_observations: TensorObs  # O_{t+1}
    actions: th.Tensor  # A_t [B, A], the previous action of t + 1
    next_context: th.Tensor  # Z_{t+1-k} [B, L, D]
    next_context_mask: th.Tensor  # [B, L]
    next_in_buffer: np.ndarray  # whether t + 1 is a stored row [B]


class AERRReplayBuffer(ReplayBuffer):
    """
    Replay buffer for AERR-SAC, the paper's "fixed replay buffer" case (section 4).

    Each step ``t`` stores ``O_t`` once (the successor ``O_{t+1}`` is read from step ``t + 1``;
    only an episode's terminal observation gets a slot of its own), ``A_t``, ``A_{t-1}``,
    ``R_t``, whether the episode terminated or ended at ``t``, the step's index in its episode,
    its episode id, and the latent mean ``mu_t`` the agent computed when it acted. Sampling
    ``t`` returns the stored context latents ``Z_{t-k}`` of ``t``, ``t + 1`` and the TD target's
    bootstrap step with masks; an update writes the recomputed ``mu_t`` and the bootstrap step's
    ``mu`` back with :meth:`update_latents`.

    A lag is absent when it reaches before the episode start (its target is ``z_init = 0``) or
    when the circular buffer has overwritten it (its target is unknown). The second case is
    detected with a global row counter, not position arithmetic, so it stays right after
    wraparound.

    Arrays are ``[buffer_size // n_envs, n_envs, ...]`` as in SB3's ``ReplayBuffer``, which it
    subclasses for SB3's type checks (``load_replay_buffer``) without allocating its arrays.
    Before each :meth:`add`, the agent calls :meth:`stage_latents` with the step's ``mu_t``.

    :param buffer_size: maximum number of stored steps (over all envs)
    :param observation_space: observation space (channel-first for images)
    :param action_space: action space (a ``Box``)
    :param latent_dim: size of ``Z_t``
    :param lags: the context lags, positive and strictly increasing
    :param device: PyTorch device of the sampled tensors
    :param n_envs: number of parallel environments
    :param optimize_memory_usage: accepted for SB3 compatibility; observations are always stored once
    :param handle_timeout_termination: must be True (SB3's default): truncation is always told apart
        from termination (truncated episodes bootstrap from their terminal observation); False is refused
    :param refresh_latents: write recomputed latents back (the AERR method); False is an
        ablation that keeps the latents the agent acted on
    :param obs_lags: lags (a subset of ``lags``) at which samples also carry the past observations
        ``O_{t-k}``, the recall targets of ``AERRPolicy(obs_lags=...)``: the vector parts at every
        such lag, and one frame of each image part a sample, drawn as ``recall_draw`` says among the
        steps stored in the same episode
    :param recall_draw: how the past frame of image parts is drawn: ``"lags"``, at a lag of ``obs_lags``
        stored in the same episode; ``"steps"``, at any step back from 1 to the longest obs lag stored in the
        same episode (``AERRPolicy(recall_chain=...)``), uniformly. Samples carry the step back in
        ``past_image_steps``
    :param n_steps: length of the n-step return of the TD target (as SB3's ``NStepReplayBuffer``):
        samples carry ``sum_{i<m} gamma^i R_{t+i}``, ``gamma^m`` and the bootstrap step ``t + m``,
        where the window of ``m <= n_steps`` steps stops at an episode end and before a step whose
        successor is not stored yet; 1 is the one-step target
    :param gamma: discount of the n-step return
    """

    observations: dict[str, np.ndarray]  # type: ignore[assignment]

    def __init__(
        self,
        buffer_size: int,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        latent_dim: int,
        lags: Sequence[int],
        device: th.device | str = "auto",
        n_envs: int = 1,
        optimize_memory_usage: bool = False,
        handle_timeout_termination: bool = True,
        refresh_latents: bool = True,
        obs_lags: Sequence[int] = (),
        n_steps: int = 1,
        gamma: float = 0.99,
        recall_draw: str = "lags",
    ) -> None:
        # BaseBuffer's set-up only: ReplayBuffer's would allocate a second observation array.
        BaseBuffer.__init__(self, buffer_size, observation_space, action_space, device, n_envs=n_envs)
        if not isinstance(action_space, spaces.Box):
            raise ValueError(f"AERRReplayBuffer needs a Box action space, got {action_space}")
        self.lags = np.asarray(tuple(lags), dtype=np.int64)
        if self.lags.size == 0 or np.any(self.lags < 1) or np.any(np.diff(self.lags) <= 0):
            raise ValueError(f"lags must be positive and strictly increasing, got {tuple(lags)}")
        self.obs_lags = validate_obs_lags(obs_lags, tuple(int(k) for k in self.lags), observation_space)
        self._obs_lag_index = np.array([list(self.lags).index(k) for k in self.obs_lags], dtype=np.int64)
        self._recall_images = recall_image_keys(observation_space) if self.obs_lags else ()
        self._recall_vectors = bool(self.obs_lags) and recall_dim(observation_space) > 0
        if recall_draw not in RECALL_DRAWS:
            raise ValueError(f"recall_draw must be one of {RECALL_DRAWS}, got {recall_draw!r}")
        self.recall_draw = recall_draw
        self.buffer_size = max(buffer_size // n_envs, 1)
        max_lag = int(self.lags[-1])
        if self.buffer_size < max_lag + 2:
            raise ValueError(
                f"buffer_size={buffer_size} gives {self.buffer_size} rows for n_envs={n_envs}: too small for the "
                f"longest lag {max_lag}; it needs at least {(max_lag + 2) * n_envs}"
            )
        self.n_steps, self.gamma = check_n_step_returns(n_steps, gamma)
        self.latent_dim = latent_dim
        if not handle_timeout_termination:
            raise ValueError(
                "AERRReplayBuffer always keeps time-limit truncation apart from termination "
                "(handle_timeout_termination=True): the episode's end and its bootstrap are stored separately"
            )
        self.optimize_memory_usage = False  # observations are always stored once (memory-optimal already)
        self.handle_timeout_termination = True
        self.refresh_latents = refresh_latents
        rows, envs = self.buffer_size, n_envs
        obs_parts = observation_space.spaces if isinstance(observation_space, spaces.Dict) else {"": observation_space}
        self.observations = {
            key: np.zeros((rows, envs, *part.shape), dtype=part.dtype)  # type: ignore[misc]
            for key, part in obs_parts.items()
        }
        self.actions = np.zeros((rows, envs, self.action_dim), dtype=np.float32)
        self.prev_actions = np.zeros((rows, envs, self.action_dim), dtype=np.float32)
        self.rewards = np.zeros((rows, envs), dtype=np.float32)
        self.terminated = np.zeros((rows, envs), dtype=bool)
        self.episode_ends = np.zeros((rows, envs), dtype=bool)  # terminated or truncated at t
        self.episode_steps = np.zeros((rows, envs), dtype=np.int32)  # t within its episode
        self.episode_ids = np.full((rows, envs), -1, dtype=np.int64)
        self.latents = np.zeros((rows, envs, latent_dim), dtype=np.float32)
        self.latent_written_at = np.zeros((rows, envs), dtype=np.int64)  # row counter when mu_t was written
        self.row_counter = np.full(rows, _UNWRITTEN, dtype=np.int64)  # global index of the add that wrote the row
        # Terminal observations O_{T+1}, keyed by (row, env); dropped when the row is overwritten.
        self.terminal_observations: dict[tuple[int, int], dict[str, np.ndarray]] = {}
        self.n_adds = 0
        self._env_episode_step = np.zeros(envs, dtype=np.int32)
        self._env_prev_action = np.zeros((envs, self.action_dim), dtype=np.float32)
        self._env_episode_id = np.arange(envs, dtype=np.int64)
        self._next_episode_id: int = envs
        self._staged_latents: np.ndarray | None = None

    def __setstate__(self, state: dict[str, Any]) -> None:
        # Buffers pickled before image recall: their obs_lags were vector parts only.
        state.setdefault("_recall_images", ())
        state.setdefault("_recall_vectors", bool(state.get("obs_lags", ())))
        state.setdefault("recall_draw", "lags")  # buffers pickled before recall chains
        state.setdefault("n_steps", 1)  # buffers pickled before n-step returns
        state.setdefault("gamma", 0.99)
        self.__dict__.update(state)

    # --- writing ----------------------------------------------------------------------
    def stage_latents(self, latents: np.ndarray) -> None:
        """
        Hand over ``mu_t`` of the step that the next :meth:`add` stores.

        :param latents: ``[n_envs, latent_dim]``, finite
        """
        latents = np.asarray(latents, dtype=np.float32)
        if latents.shape != (self.n_envs, self.latent_dim):
            raise ValueError(f"latents must have shape {(self.n_envs, self.latent_dim)}, got {latents.shape}")
        if not np.all(np.isfinite(latents)):
            raise ValueError("latents to store are not finite")
        self._staged_latents = latents

    @property
    def has_staged_step(self) -> bool:
        """Whether latents were staged for a step that no :meth:`add` has stored yet."""
        return getattr(self, "_staged_latents", None) is not None

    def discard_staged_step(self) -> None:
        """Drop the latents of a step that will not be stored (its env step was lost or its envs reset)."""
        self._staged_latents = None

    def add(
        self,
        obs: np.ndarray | dict[str, np.ndarray],
        next_obs: np.ndarray | dict[str, np.ndarray],
        action: np.ndarray,
        reward: np.ndarray,
        done: np.ndarray,
        infos: list[dict[str, Any]],
    ) -> None:
        """
        Store one step of every env. ``next_obs`` is kept only where the episode ends (it is
        then the terminal observation); elsewhere the next add stores it as ``O_{t+1}``.

        :param obs: ``O_t`` of every env, [n_envs, *obs_shape] (a dict of such arrays for a Dict space)
        :param next_obs: ``O_{t+1}`` of every env, as SB3 passes it (the terminal observation where
            the episode ended)
        :param action: ``A_t`` of every env, [n_envs, action_dim]
        :param reward: ``R_t``, the reward of ``A_t``, [n_envs]
        :param done: whether the episode ended at this step (terminated or truncated), [n_envs]
        :param infos: the envs' infos; ``"TimeLimit.truncated"`` tells a truncation from a termination
        """
        if self._staged_latents is None:
            raise RuntimeError("AERRReplayBuffer.add needs the step's latents: call stage_latents() first")
        row, envs = self.pos, self.n_envs
        done = np.asarray(done, dtype=bool).reshape(envs)
        timeouts = np.array([info.get("TimeLimit.truncated", False) for info in infos], dtype=bool)
        for env_idx in range(envs):  # overwriting a row drops the terminal observations it held
            self.terminal_observations.pop((row, env_idx), None)
        for key, part in self._split(obs).items():
            self.observations[key][row] = np.asarray(part).reshape(self.observations[key].shape[1:])
        self.actions[row] = np.asarray(action).reshape(envs, self.action_dim)
        self.prev_actions[row] = self._env_prev_action
        self.rewards[row] = np.asarray(reward).reshape(envs)
        self.terminated[row] = done & ~timeouts
        self.episode_ends[row] = done
        self.episode_steps[row] = self._env_episode_step
        self.episode_ids[row] = self._env_episode_id
        self.latents[row] = self._staged_latents
        self.latent_written_at[row] = self.n_adds
        self.row_counter[row] = self.n_adds
        next_parts = self._split(next_obs)
        for env_idx in np.flatnonzero(done).tolist():
            self.terminal_observations[(row, env_idx)] = {
                key: np.array(part[env_idx]).reshape(self.observations[key].shape[2:])
                for key, part in next_parts.items()
            }
        # per-env bookkeeping of the step that comes next
        self._env_prev_action = self.actions[row].copy()
        self._env_episode_step += 1
        self._restart(done)
        self._staged_latents = None
        self.n_adds += 1
        self.pos += 1
        if self.pos == self.buffer_size:
            self.full = True
            self.pos = 0

    def start_new_episodes(self) -> None:
        """
        Mark that every env starts a new episode at the next add (the algorithm reset the envs
        without an episode end). The interrupted episode's last step has no successor and is
        never sampled.
        """
        self._restart(np.ones(self.n_envs, dtype=bool))

    def _restart(self, mask: np.ndarray) -> None:
        n_new = int(mask.sum())
        self._env_episode_step[mask] = 0
        self._env_prev_action[mask] = 0.0
        self._env_episode_id[mask] = self._next_episode_id + np.arange(n_new)
        self._next_episode_id += n_new

    def reset(self) -> None:
        super().reset()
        self.row_counter[:] = _UNWRITTEN
        self.terminal_observations.clear()

    # --- reading ----------------------------------------------------------------------
    def _split(self, obs: np.ndarray | dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        return dict(obs) if isinstance(obs, dict) else {"": obs}

    def _join(self, parts: dict[str, np.ndarray]) -> np.ndarray | dict[str, np.ndarray]:
        return parts.get("", parts)

    def _has_successor(self, rows: np.ndarray, envs: np.ndarray) -> np.ndarray:
        """Whether ``O_{t+1}`` is stored: an episode end, or the same episode's next step in the next row."""
        next_rows = (rows + 1) % self.buffer_size
        follows = (self.row_counter[next_rows] == self.row_counter[rows] + 1) & (
            self.episode_ids[next_rows, envs] == self.episode_ids[rows, envs]
        )
        return self.episode_ends[rows, envs] | follows

    def valid_count(self) -> int:
        """Number of stored steps that can be sampled (their successor is known)."""
        rows, envs = np.meshgrid(np.arange(self.size()), np.arange(self.n_envs), indexing="ij")
        return int(self._has_successor(rows.ravel(), envs.ravel()).sum())

    def sample(self, batch_size: int, env: VecNormalize | None = None) -> AERRReplayBufferSamples:  # type: ignore[override]
        """
        Sample ``batch_size`` single steps uniformly among those whose successor is stored.

        :param batch_size: number of steps
        :param env: a ``VecNormalize`` to normalise observations and rewards with, if any
        """
        return self.get_steps(*self.sample_steps(batch_size), env)

    def sample_steps(self, batch_size: int) -> tuple[np.ndarray, np.ndarray]:
        """
        Rows and env columns of ``batch_size`` steps drawn as :meth:`sample` draws them.

        :return: rows ``[B]`` and env columns ``[B]``
        """
        n_rows = self.size()
        if n_rows == 0:
            raise RuntimeError("the AERR replay buffer is empty")
        rows = np.random.randint(0, n_rows, size=batch_size)
        envs = np.random.randint(0, self.n_envs, size=batch_size)
        for _ in range(100):  # reject the few steps whose successor is not stored yet
            bad = ~self._has_successor(rows, envs)
            if not bad.any():
                break
            rows[bad] = np.random.randint(0, n_rows, size=int(bad.sum()))
            envs[bad] = np.random.randint(0, self.n_envs, size=int(bad.sum()))
        else:
            raise RuntimeError(
                "could not sample steps with a known successor from the AERR replay buffer "
                f"({n_rows} rows stored): a step is sampled once its successor is stored (learning_starts >= n_envs)"
            )
        return rows, envs

    def preceding_steps(self, rows: np.ndarray, envs: np.ndarray, back: int) -> tuple[np.ndarray, np.ndarray]:
        """
        The distinct steps ``t - back`` of the given steps ``t`` that are stored in the same episode.

        :param rows: rows of ``t`` ``[B]``
        :param envs: env columns ``[B]``
        :param back: how many steps back, ``>= 1``
        :return: rows ``[N]`` and env columns ``[N]``, ``N <= B``, each step once
        """
        if back < 1:
            raise ValueError(f"back must be >= 1, got {back}")
        rows, envs = np.asarray(rows, dtype=np.int64), np.asarray(envs, dtype=np.int64)
        earlier = (rows - back) % self.buffer_size
        stored = (self.episode_steps[rows, envs] >= back) & (self.row_counter[earlier] == self.row_counter[rows] - back)
        keys = np.unique(earlier[stored] * self.n_envs + envs[stored])
        return keys // self.n_envs, keys % self.n_envs

    def steps_by_episode_step(self) -> tuple[np.ndarray, np.ndarray, list[np.ndarray]]:
        """
        Every stored step, grouped by its step within its episode, in increasing order: a step's
        context lies in earlier groups (the order of a sweep that re-encodes the buffer).

        :return: rows ``[N]`` and env columns ``[N]`` of all ``N`` stored steps, and one array of
            indices into them per episode step
        """
        n_rows = self.size()
        rows = np.repeat(np.arange(n_rows), self.n_envs)  # [N], N = rows x envs
        envs = np.tile(np.arange(self.n_envs), n_rows)  # [N]
        episode_steps = self.episode_steps[rows, envs]
        order = np.argsort(episode_steps, kind="stable")
        groups = np.split(order, np.flatnonzero(np.diff(episode_steps[order])) + 1)  # one per episode step
        return rows, envs, groups

    def n_step_lengths(self, rows: np.ndarray, envs: np.ndarray) -> np.ndarray:
        """
        Length ``m`` of each step's n-step window ``t, ..., t + m - 1``: up to ``n_steps`` steps of
        its episode, stopping after an episode end and before a step that is not stored or whose
        successor is not stored yet. The given steps must have a stored successor.

        :param rows: rows of ``t`` ``[B]``
        :param envs: env columns ``[B]``
        :return: ``m`` ``[B]``, in ``[1, n_steps]``
        """
        rows, envs = np.asarray(rows, dtype=np.int64), np.asarray(envs, dtype=np.int64)
        lengths = np.ones(len(rows), dtype=np.int64)
        open_ = np.ones(len(rows), dtype=bool)
        for i in range(1, self.n_steps):
            previous, current = (rows + i - 1) % self.buffer_size, (rows + i) % self.buffer_size
            open_ &= (
                ~self.episode_ends[previous, envs]
                & (self.row_counter[current] == self.row_counter[rows] + i)
                & (self.episode_ids[current, envs] == self.episode_ids[rows, envs])
                & self._has_successor(current, envs)
            )
            lengths += open_
        return lengths

    def encoder_inputs(self, rows: np.ndarray, envs: np.ndarray, env: VecNormalize | None = None) -> AERREncoderInputs:
        """What the posterior reads for the given stored steps: ``O_t``, ``A_{t-1}``, ``first_t`` and ``C_t``."""
        rows, envs = np.asarray(rows, dtype=np.int64), np.asarray(envs, dtype=np.int64)
        context, mask, _ = self.context(rows, envs, 0)
        firsts = (self.episode_steps[rows, envs] == 0).astype(np.float32)
        return AERREncoderInputs(
            observations=self._obs_to_torch(self._normalize_obs(self.observations_at(rows, envs), env)),
            prev_actions=self.to_torch(self.prev_actions[rows, envs]),
            firsts=self.to_torch(firsts.reshape(-1, 1)),
            context=self.to_torch(context),
            context_mask=self.to_torch(mask.astype(np.float32)),
        )

    def write_latents(self, rows: np.ndarray, envs: np.ndarray, latents: np.ndarray) -> None:
        """
        Write recomputed latents ``mu_t`` of the given stored steps (a refresh; nothing with
        ``refresh_latents=False``).

        :param latents: ``[N, D]``, finite
        """
        self._store_latents(rows, envs, self._checked_latents(latents, len(rows)))

    def _checked_latents(self, latents: np.ndarray, count: int) -> np.ndarray:
        """``latents`` as float32 ``[count, D]``, refused (ValueError) if another shape or not finite."""
        latents = np.asarray(latents, dtype=np.float32)
        if latents.shape != (count, self.latent_dim):
            raise ValueError(f"latents must have shape {(count, self.latent_dim)}, got {latents.shape}")
        if not np.all(np.isfinite(latents)):
            raise ValueError("refusing to write non-finite latents into the replay buffer")
        return latents

    def _store_latents(self, rows: np.ndarray, envs: np.ndarray, latents: np.ndarray) -> None:
        """Write checked latents at the given steps, stamped now (nothing with ``refresh_latents=False``)."""
        if not self.refresh_latents:
            return
        self.latents[rows, envs] = latents
        self.latent_written_at[rows, envs] = self.n_adds - 1

    def context(
        self, rows: np.ndarray, envs: np.ndarray, step_offset: int = 0
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """
        Stored context ``Z_{s-k}`` of the steps ``s = t + step_offset`` for each lag ``k``.

        :param rows: rows of ``t`` ``[B]``
        :param envs: env columns ``[B]``
        :param step_offset: 0 for ``C_t``, 1 for ``C_{t+1}``
        :return: latents ``[B, L, D]`` (zeros where absent), mask ``[B, L]`` (stored) and known
            ``[B, L]`` (stored, or before the episode start where the target is ``z_init``)
        """
        lag_rows, in_episode, present = self._steps_back(rows, envs, self.lags, step_offset)
        latents = self.latents[lag_rows, envs[:, None]] * present[..., None]  # [B, L, D]
        known = present | ~in_episode
        return latents, present, known

    def _steps_back(
        self, rows: np.ndarray, envs: np.ndarray, back: np.ndarray, step_offset: int = 0
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """
        Where the steps ``s - k`` lie, ``s = t + step_offset``, for each ``k`` of ``back`` ``[K]``: their rows
        ``[B, K]``, whether they are in ``s``'s episode ``[B, K]``, and whether they are stored there ``[B, K]``.
        """
        offsets = step_offset - back  # [K]: row offsets of s - k relative to t
        lag_rows = (rows[:, None] + offsets[None, :]) % self.buffer_size  # [B, K]
        in_episode = (self.episode_steps[rows, envs][:, None] + step_offset) >= back[None, :]  # [B, K]
        present = in_episode & (self.row_counter[lag_rows] == self.row_counter[rows][:, None] + offsets[None, :])
        return lag_rows, in_episode, present

    def observations_at(self, rows: np.ndarray, envs: np.ndarray) -> np.ndarray | dict[str, np.ndarray]:
        """Stored ``O_t`` of the given steps."""
        return self._join({key: array[rows, envs] for key, array in self.observations.items()})

    def next_observations_at(self, rows: np.ndarray, envs: np.ndarray) -> np.ndarray | dict[str, np.ndarray]:
        """``O_{t+1}`` of the given steps: the next row, or the terminal observation at an episode end."""
        next_rows = (rows + 1) % self.buffer_size
        parts = {key: array[next_rows, envs] for key, array in self.observations.items()}
        for i in np.flatnonzero(self.episode_ends[rows, envs]):
            terminal = self.terminal_observations[(int(rows[i]), int(envs[i]))]
            for key in parts:
                parts[key][i] = terminal[key]
        return self._join(parts)

    def get_steps(self, rows: np.ndarray, envs: np.ndarray, env: VecNormalize | None = None) -> AERRReplayBufferSamples:
        """
        The samples of given steps (rows and env columns), each with a known successor: the step's
        observation, action and reward, its stored context (the latents ``Z_{t-k}`` at the lags,
        with masks of the ones stored in the same episode and not overwritten), the next step's
        context and the bootstrap step's (the TD target's; the same with one-step targets), and the
        past observations the recall terms draw.

        :param rows: buffer rows of the steps, [B]
        :param envs: env columns of the steps, [B]
        :param env: a ``VecNormalize`` whose statistics normalise observations and rewards, or ``None``
        :return: the samples, whose ``positions`` and ``env_indices`` are where refreshed latents go back
        """
        rows, envs = np.asarray(rows, dtype=np.int64), np.asarray(envs, dtype=np.int64)
        if not np.all(self._has_successor(rows, envs)):
            raise ValueError("some requested steps have no stored successor")
        context, mask, known = self.context(rows, envs, 0)
        next_context, next_mask, _ = self.context(rows, envs, 1)
        past_known = mask[:, self._obs_lag_index]  # [B, Lo]: O_{t-k} stored in the same episode
        past_obs, past_obs_known = self._past_vector_targets(rows, envs, past_known, env)
        past_images, past_image_lags, past_image_steps, past_images_known = self._past_image_targets(
            rows, envs, past_known, env
        )
        obs = self._normalize_obs(self.observations_at(rows, envs), env)
        next_obs = self._normalize_obs(self.next_observations_at(rows, envs), env)
        firsts = (self.episode_steps[rows, envs] == 0).astype(np.float32)
        ages = (self.n_adds - 1 - self.latent_written_at[rows, envs]).astype(np.float32)
        rewards = np.asarray(self._normalize_reward(self.rewards[rows, envs].reshape(-1, 1), env), dtype=np.float32)
        one_step = _OneStep(
            rewards=self.to_torch(rewards),
            dones=self.to_torch(self.terminated[rows, envs].astype(np.float32).reshape(-1, 1)),
            next_observations=self._obs_to_torch(next_obs),
            actions=self.to_torch(self.actions[rows, envs]),
            next_context=self.to_torch(next_context),
            next_context_mask=self.to_torch(next_mask.astype(np.float32)),
            next_in_buffer=~self.episode_ends[rows, envs],
        )
        boot = self._bootstrap_fields(rows, envs, one_step, env)
        return AERRReplayBufferSamples(
            observations=self._obs_to_torch(obs),
            prev_actions=self.to_torch(self.prev_actions[rows, envs]),
            firsts=self.to_torch(firsts.reshape(-1, 1)),
            context=self.to_torch(context),
            context_mask=self.to_torch(mask.astype(np.float32)),
            context_known=self.to_torch(known.astype(np.float32)),
            latents=self.to_torch(self.latents[rows, envs]),
            actions=one_step.actions,
            rewards=one_step.rewards,
            dones=one_step.dones,
            next_observations=one_step.next_observations,
            next_context=one_step.next_context,
            next_context_mask=one_step.next_context_mask,
            latent_ages=self.to_torch(ages),
            positions=rows,
            env_indices=envs,
            next_in_buffer=one_step.next_in_buffer,
            past_observations=past_obs,
            past_observations_known=past_obs_known,
            past_images=past_images,
            past_image_lags=past_image_lags,
            past_image_steps=past_image_steps,
            past_images_known=past_images_known,
            **boot,
        )

    def _past_vector_targets(
        self, rows: np.ndarray, envs: np.ndarray, past_known: np.ndarray, env: VecNormalize | None
    ) -> tuple[th.Tensor | None, th.Tensor | None]:
        """
        The recall terms' vector targets: the vector parts of ``O_{t-k}`` at each of ``obs_lags``, zero where
        not stored in the same episode, and that mask (``None, None`` without vector recall).

        :param rows: buffer rows of the steps, [B]
        :param envs: env columns of the steps, [B]
        :param past_known: ``[B, Lo]`` whether ``O_{t-k}`` is stored in the same episode
        :param env: a ``VecNormalize`` for the observations, or ``None``
        :return: ``[B, Lo, O]`` and ``[B, Lo]``
        """
        if not self._recall_vectors:
            return None, None
        lag_rows = (rows[:, None] - self.lags[self._obs_lag_index][None, :]) % self.buffer_size  # [B, Lo]
        past = self._normalize_obs(self.observations_at(lag_rows.ravel(), np.repeat(envs, len(self.obs_lags))), env)
        flat = np.concatenate(
            [
                part.reshape(len(rows), len(self.obs_lags), -1)
                for key, part in self._split(past).items()
                if (key or OBS_KEY) not in self._recall_images
            ],
            axis=-1,
        )  # [B, Lo, O]
        return (
            self.to_torch((flat * past_known[..., None]).astype(np.float32)),
            self.to_torch(past_known.astype(np.float32)),
        )

    def _past_image_targets(
        self, rows: np.ndarray, envs: np.ndarray, past_known: np.ndarray, env: VecNormalize | None
    ) -> tuple[dict[str, th.Tensor] | None, th.Tensor | None, th.Tensor | None, th.Tensor | None]:
        """
        The recall terms' image targets: one past frame of each image part a sample, drawn as ``recall_draw``
        says, zero where none is stored in the same episode (all ``None`` without image recall).

        :param rows: buffer rows of the steps, [B]
        :param envs: env columns of the steps, [B]
        :param past_known: ``[B, Lo]`` whether ``O_{t-k}`` is stored in the same episode, at each of ``obs_lags``
        :param env: a ``VecNormalize`` for the observations, or ``None``
        :return: the frames by key ``[B, ...]``, the drawn position in ``obs_lags`` ``[B]`` (0 with
            ``recall_draw="steps"``), the steps back ``[B]``, and whether a frame was drawn ``[B]``
        """
        if not self._recall_images:
            return None, None, None, None
        if self.recall_draw == "lags":  # one stored lag a sample, uniformly among those in the same episode
            n_stored = past_known.sum(1)  # [B]
            draw = np.floor(np.random.random(len(rows)) * n_stored)  # [B], in [0, n_stored)
            choice = np.argmax(np.cumsum(past_known, 1) > draw[:, None], axis=1)  # [B], position in obs_lags
            drawn = n_stored > 0
            choice[~drawn] = 0
            steps = self.lags[self._obs_lag_index][choice]  # [B]
        else:  # one step back s a sample, uniformly in 1 .. the longest obs lag, stored in the same episode
            back = np.arange(1, max(self.obs_lags) + 1)  # 1 .. the longest obs lag [S]
            stored = np.cumprod(self._steps_back(rows, envs, back)[2], axis=1).sum(1)  # [B], back to a gap
            steps = 1 + np.floor(np.random.random(len(rows)) * stored).astype(np.int64)  # [B], in [1, stored]
            drawn = stored > 0
            steps[~drawn] = 1
            choice = np.zeros(len(rows), dtype=np.int64)
        frame_rows = (rows - steps) % self.buffer_size  # [B]
        frames = self._split(self._normalize_obs(self.observations_at(frame_rows, envs), env))
        images = {
            key or OBS_KEY: self.to_torch(value * drawn.reshape(-1, *([1] * (value.ndim - 1))).astype(value.dtype))
            for key, value in frames.items()
            if (key or OBS_KEY) in self._recall_images
        }
        return (
            images,
            th.as_tensor(choice, dtype=th.long, device=self.device),
            th.as_tensor(steps, dtype=th.long, device=self.device),
            self.to_torch(drawn.astype(np.float32)),
        )

    def _bootstrap_fields(
        self, rows: np.ndarray, envs: np.ndarray, one_step: _OneStep, env: VecNormalize | None
    ) -> dict[str, Any]:
        """
        The TD target's fields (``AERRReplayBufferSamples``' ``returns`` to ``bootstrap_in_buffer``): the
        ``n_steps``-step return up to the bootstrap step ``s`` (the window stops at the episode's end) and
        ``s``'s observation, previous action and context. With one-step targets, ``s = t + 1``: the one-step fields.

        :param rows: buffer rows of the steps, [B]
        :param envs: env columns of the steps, [B]
        :param one_step: the step's one-step fields
        :param env: a ``VecNormalize`` for observations and rewards, or ``None``
        """
        if self.n_steps == 1:  # the bootstrap step is t + 1: the one-step fields
            lengths = np.ones(len(rows), dtype=np.int64)
            fields = dict(
                returns=one_step.rewards,
                bootstrap_dones=one_step.dones,
                bootstrap_observations=one_step.next_observations,
                bootstrap_prev_actions=one_step.actions,
                bootstrap_context=one_step.next_context,
                bootstrap_context_mask=one_step.next_context_mask,
                bootstrap_in_buffer=one_step.next_in_buffer,
            )
        else:
            lengths = self.n_step_lengths(rows, envs)  # m [B]
            window = (rows[:, None] + np.arange(self.n_steps)[None, :]) % self.buffer_size  # [B, n]
            in_window = np.arange(self.n_steps)[None, :] < lengths[:, None]  # [B, n]
            window_rewards = np.asarray(self._normalize_reward(self.rewards[window, envs[:, None]], env))  # [B, n]
            weights = (self.gamma ** np.arange(self.n_steps))[None, :] * in_window  # [B, n]
            last = (rows + lengths - 1) % self.buffer_size  # the window's last step s - 1 [B]
            context_s, mask_s, _ = self.context(last, envs, 1)
            fields = dict(
                returns=self.to_torch((window_rewards * weights).sum(1, keepdims=True).astype(np.float32)),
                bootstrap_dones=self.to_torch(self.terminated[last, envs].astype(np.float32).reshape(-1, 1)),
                bootstrap_observations=self._obs_to_torch(
                    self._normalize_obs(self.next_observations_at(last, envs), env)
                ),
                bootstrap_prev_actions=self.to_torch(self.actions[last, envs]),
                bootstrap_context=self.to_torch(context_s),
                bootstrap_context_mask=self.to_torch(mask_s.astype(np.float32)),
                bootstrap_in_buffer=~self.episode_ends[last, envs],
            )
        fields["discounts"] = self.to_torch((self.gamma**lengths).astype(np.float32).reshape(-1, 1))
        fields["bootstrap_fresh"] = self.to_torch((self.lags[None, :] == lengths[:, None]).astype(np.float32))  # [B, L]
        fields["bootstrap_positions"] = (rows + lengths) % self.buffer_size
        return fields

    def _get_samples(self, batch_inds: np.ndarray, env: VecNormalize | None = None) -> AERRReplayBufferSamples:  # type: ignore[override]
        envs = np.random.randint(0, self.n_envs, size=len(batch_inds))
        return self.get_steps(batch_inds, envs, env)

    def _obs_to_torch(self, obs: np.ndarray | dict[str, np.ndarray]) -> TensorObs:
        if isinstance(obs, dict):
            return {key: self.to_torch(value) for key, value in obs.items()}
        return self.to_torch(obs)

    # --- refresh ----------------------------------------------------------------------
    def update_latents(self, samples: AERRReplayBufferSamples, latents: np.ndarray, next_latents: np.ndarray) -> None:
        """
        Write the recomputed ``mu_t`` back at ``t``, and the bootstrap step's ``mu_s`` at ``s``
        (``t + 1`` with one-step targets, ``t + m`` with n-step ones) where that step is stored
        (not after an episode end). Where a slot is both a sampled ``t`` and another sample's
        ``s``, the ``mu_s`` write (made with the fresher context) wins.

        :param samples: the batch the latents were computed for
        :param latents: ``mu_t`` ``[B, D]``, finite
        :param next_latents: ``mu_s`` ``[B, D]``, finite
        """
        # Both are checked before either is written, so a refused call leaves the buffer as it was.
        latents = self._checked_latents(latents, len(samples.positions))
        next_latents = self._checked_latents(next_latents, len(samples.positions))
        rows, envs = samples.positions, samples.env_indices
        next_rows, has_next = samples.bootstrap_positions, samples.bootstrap_in_buffer
        self._store_latents(rows, envs, latents)
        self._store_latents(next_rows[has_next], envs[has_next], next_latents[has_next])

    def mean_latent_age(self) -> float:
        """Mean number of env steps since each stored latent was written, over the whole buffer."""
        n_rows = self.size()
        if n_rows == 0:
            return 0.0
        return float((self.n_adds - 1 - self.latent_written_at[:n_rows]).mean())

    def nbytes_per_step(self) -> float:
        """Bytes the buffer holds per stored step (all arrays, terminal observations included)."""
        arrays = [*self.observations.values(), self.actions, self.prev_actions, self.rewards, self.terminated]
        arrays += [self.episode_ends, self.episode_steps, self.episode_ids, self.latents, self.latent_written_at]
        total = sum(a.nbytes for a in arrays) + self.row_counter.nbytes
        total += sum(part.nbytes for obs in self.terminal_observations.values() for part in obs.values())
        return total / (self.buffer_size * self.n_envs)


def _grown(array: np.ndarray, rows: int, fill: Any = 0) -> np.ndarray:
    """``array`` ``[old_rows, ...]`` followed by rows of ``fill`` up to ``[rows, ...]``."""
    extra = np.full((rows - len(array), *array.shape[1:]), fill, dtype=array.dtype)
    return np.concatenate([array, extra])


def grow_replay_buffer(buffer: ReplayBuffer, buffer_size: int) -> bool:
    """
    Enlarge a replay buffer in place to ``buffer_size`` steps (over all envs), keeping every stored step
    where it is: the new rows are empty, as a new buffer's, and the next add goes to the first of them.
    Works for SB3's ``ReplayBuffer`` and ``DictReplayBuffer`` and for :class:`AERRReplayBuffer`; a run
    resumed to a larger budget then evicts nothing, as if it had been started with that budget.

    :param buffer: the buffer; its steps must be in row order (not wrapped past its end, or wrapped
        exactly to row 0). A buffer that has evicted steps grows too, but then it no longer holds one row
        per step taken: a caller that counts on that (``bench.pomdp``'s checkpoints) must refuse it first
    :param buffer_size: the new size; no larger than the present one leaves the buffer as it is
    :return: whether the buffer grew
    :raises ValueError: the buffer has wrapped to a row other than 0, or stores observations once
        (``optimize_memory_usage``), where the order of its rows cannot be kept
    """
    rows = max(buffer_size // buffer.n_envs, 1)
    if rows <= buffer.buffer_size:
        return False
    if buffer.full and buffer.pos != 0:
        raise ValueError(
            f"the replay buffer has wrapped (next row {buffer.pos} of {buffer.buffer_size}): its oldest steps are "
            "not at row 0, so it cannot grow in place"
        )
    if buffer.optimize_memory_usage and not isinstance(buffer, AERRReplayBuffer):
        raise ValueError("a replay buffer with optimize_memory_usage=True cannot grow in place")
    # Every public array of a row per stored step, [rows, n_envs, ...] (and AERR's row counter, [rows]),
    # grows; private ones are per-env bookkeeping. The new rows hold what a new buffer's do: zeros, but
    # no episode and never written.
    fills: dict[str, Any] = {"episode_ids": -1, "row_counter": _UNWRITTEN}
    per_row = (buffer.buffer_size, buffer.n_envs)
    for name, value in list(vars(buffer).items()):
        if name.startswith("_"):
            continue
        if isinstance(value, dict) and name in ("observations", "next_observations"):
            setattr(buffer, name, {key: _grown(part, rows) for key, part in value.items()})
        elif isinstance(value, np.ndarray) and (
            value.shape[:2] == per_row or (name, value.shape) == ("row_counter", per_row[:1])
        ):
            setattr(buffer, name, _grown(value, rows, fills.get(name, 0)))
    if buffer.full:
        buffer.pos = buffer.buffer_size
    buffer.full = False
    buffer.buffer_size = rows
    return True
