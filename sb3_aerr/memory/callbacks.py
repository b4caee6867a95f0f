"""A training callback that logs the memory tools' strips and metrics to tensorboard."""

import dataclasses
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.logger import Figure, Image

from sb3_aerr.memory.episodes import Controller, aerr_policy, record_episodes
from sb3_aerr.memory.figures import image_part, imagine_strip, plot_recall_errors, recall_strip
from sb3_aerr.memory.imagine import imagine
from sb3_aerr.memory.metrics import imagine_errors, recall_errors
from sb3_aerr.memory.recall import recall

# Only tensorboard can show images and figures.
_IMAGE_EXCLUDE = ("stdout", "log", "json", "csv")


CONTROLLER_NAMES: tuple[str, ...] = ("agent", "scripted", "random")


def named_controller(name: str, seed: int = 0) -> Controller | None:
    """``"agent"``: ``None`` (the model acts); ``"scripted"`` / ``"random"``: ``envs.scripted``'s controllers."""
    if name not in CONTROLLER_NAMES:
        raise ValueError(f"controller must be one of {CONTROLLER_NAMES} or a controller object, got {name!r}")
    if name == "agent":
        return None
    from envs.scripted import RandomController, ScriptedDockingController

    return ScriptedDockingController() if name == "scripted" else RandomController(seed)


class MemoryLogCallback(BaseCallback):
    """
    Every ``every_n_steps`` environment steps (and at the end of training), record ``n_episodes``
    episodes of ``env``, then log to tensorboard:

    - ``memory/recall_strip`` (true over recalled frames, figure 1) and, with the forward prior,
      ``memory/imagine_strip`` (true over imagined frames with the true actions, figure 5), as images;
    - ``memory/recall_errors`` (the plot of error against steps back) as a figure;
    - scalars ``memory/recall_mse_<s>``, ``memory/recall_psnr_<s>`` and the references
      ``memory/mean_frame_mse_<s>`` and ``memory/current_frame_mse_<s>`` for each ``s`` in
      ``log_steps_back``, and ``memory/imagine_mse_<k>`` with ``memory/last_frame_mse_<k>``.

    Images go through SB3's ``logger.Image`` (no moviepy needed). In an rl-zoo config::

        callback:
          - sb3_aerr.memory.callbacks.MemoryLogCallback:
              every_n_steps: 10000
              controller: scripted

    :param env: an evaluation env (a Gymnasium env, not a VecEnv), a registered id, or ``None``:
        a new env made from the training env's spec (its id and kwargs, e.g. the image size; read when
        training starts, so ``log_memory()`` after training still works once the training env is closed). An env
        the callback makes (from an id or the spec) is closed when training ends and made again by
        the next ``learn()`` or ``log_memory()`` (SB3's ``EventCallback`` does not pass on the end of
        training, so under ``EveryNTimesteps`` it stays open; :meth:`close` closes it, as after a
        ``log_memory()`` call past training); an env passed in is left to its owner to close
    :param every_n_steps: environment steps between two logs
    :param n_episodes: episodes recorded each time
    :param max_steps_back: steps back recalled
    :param horizon: steps imagined (0: no imagination)
    :param log_steps_back: steps back logged as scalars
    :param controller: who acts in the recorded episodes: ``None`` or ``"agent"`` (the agent,
        deterministic), ``"scripted"`` (the scripted docking controller: episodes that show the dock
        before the agent can find it), ``"random"``, or a controller object
    :param max_episode_steps: cut recorded episodes after this many steps
    :param seed: env seed of the first recorded episode (then +1 each), and seed of the sampling: by default
        1000, as the memory CLI's, away from the seeds that a training run (``seed=0, 1, ...``) and
        ``memory.fit`` reset their envs with, so that the logged episodes are held out
    :param env_kwargs: keyword arguments of ``gym.make`` when ``env`` is an id
    :param log_at_end: log once more when training ends
    :param verbose: verbosity level
    """

    def __init__(
        self,
        env: gym.Env | str | None = None,
        every_n_steps: int = 10_000,
        n_episodes: int = 2,
        max_steps_back: int = 32,
        horizon: int = 8,
        log_steps_back: Sequence[int] = (1, 4, 16, 32),
        controller: Controller | str | None = None,
        max_episode_steps: int | None = None,
        seed: int = 1000,
        env_kwargs: dict[str, Any] | None = None,
        log_at_end: bool = True,
        verbose: int = 0,
    ) -> None:
        super().__init__(verbose=verbose)
        if not (isinstance(every_n_steps, int) and every_n_steps >= 1):
            raise ValueError(f"every_n_steps must be an integer of at least 1, got {every_n_steps!r}")
        if not (isinstance(n_episodes, int) and n_episodes >= 1):
            raise ValueError(f"n_episodes must be an integer of at least 1, got {n_episodes!r}")
        if env_kwargs and not isinstance(env, str):
            raise ValueError("env_kwargs applies to an env id only")
        self._env_id = env if isinstance(env, str) else None
        self._env_kwargs = dict(env_kwargs or {})
        self.eval_env: gym.Env | None = None if isinstance(env, str) else env
        self._owns_env = self.eval_env is None  # made here: closed at the end of training
        self._spec: gym.envs.registration.EnvSpec | None = None  # the training env's, once read
        self.every_n_steps = every_n_steps
        self.n_episodes = n_episodes
        self.max_steps_back = max_steps_back
        self.horizon = horizon
        self.log_steps_back = tuple(log_steps_back)
        self.controller = named_controller(controller, seed) if isinstance(controller, str) else controller
        self.max_episode_steps = max_episode_steps
        self.seed = seed
        self.log_at_end = log_at_end
        self._last_log = 0

    def _init_callback(self) -> None:
        aerr_policy(self.model)  # a clear error for a model without AERR
        self._spec = None  # read again from this training env (the model may be another, or its env set anew)
        if self._owns_env and self._env_id is None and self.eval_env is not None:
            self.eval_env.close()  # made by log_memory() after an earlier training, from that training env's spec
            self.eval_env = None
        self._make_env()

    def _make_env(self) -> gym.Env:
        """The evaluation env, made from the id or the training env's spec if there is none now."""
        if self.eval_env is None:
            if self._env_id is not None:
                self.eval_env = gym.make(self._env_id, **self._env_kwargs)
            else:
                if self._spec is None:  # kept: log_memory() after training may find the training env closed
                    spec = self.training_env.get_attr("spec", [0])[0]
                    if spec is None:
                        raise ValueError("MemoryLogCallback: the training env has no spec to copy; pass env=")
                    # the registered env with its kwargs, without the wrappers added after gym.make (Monitor)
                    self._spec = dataclasses.replace(spec, additional_wrappers=())
                self.eval_env = gym.make(self._spec)
        return self.eval_env

    def _on_step(self) -> bool:
        if self.num_timesteps - self._last_log >= self.every_n_steps:
            self._last_log = self.num_timesteps
            self.log_memory()
        return True

    def _on_training_end(self) -> None:
        if self.log_at_end and self.num_timesteps > self._last_log:
            self._last_log = self.num_timesteps
            self.log_memory()
            self.logger.dump(self.num_timesteps)
        self.close()

    def close(self) -> None:
        """Close the evaluation env if the callback made it (``log_memory()`` after training makes one)."""
        if self._owns_env and self.eval_env is not None:
            self.eval_env.close()
            self.eval_env = None

    def log_memory(self) -> dict[str, Any]:
        """Record episodes and log the strips and metrics now; returns the metric tables."""
        assert hasattr(self, "model"), "the callback is not initialised (call it through learn() or init_callback())"
        model = self.model
        records = record_episodes(
            model, self._make_env(), self.n_episodes, self.controller, seed=self.seed, max_steps=self.max_episode_steps
        )
        table = recall_errors(model, records, self.max_steps_back)
        for s in self.log_steps_back:
            if s < len(table["steps_back"]):
                self.logger.record(f"memory/recall_mse_{s}", table["mse"][s])
                self.logger.record(f"memory/recall_psnr_{s}", table["psnr"][s])
                self.logger.record(f"memory/mean_frame_mse_{s}", table["mse_mean_frame"][s])
                self.logger.record(f"memory/current_frame_mse_{s}", table["mse_current_frame"][s])
        strip = recall_strip(records[0], recall(model, records[0], self.max_steps_back), scale=1)
        self.logger.record("memory/recall_strip", Image(strip, "HWC"), exclude=_IMAGE_EXCLUDE)
        figure = plot_recall_errors(table)
        self.logger.record("memory/recall_errors", Figure(figure, close=True), exclude=_IMAGE_EXCLUDE)
        out: dict[str, Any] = {"recall": table}
        priors = aerr_policy(model).aerr.priors
        horizon = min(self.horizon, records[0].length - 1)
        if "forward" in priors and horizon > 0:
            imagined = imagine(model, records[0], horizon, n_samples=2, actions="record")
            strip = imagine_strip(imagined, true_frames=image_part(records[0].observations)[: horizon + 1], scale=1)
            self.logger.record("memory/imagine_strip", Image(strip, "HWC"), exclude=_IMAGE_EXCLUDE)
            errors = imagine_errors(model, records, horizon, stride=max(1, horizon // 2), n_samples=1)
            for k in (1, horizon):
                self.logger.record(f"memory/imagine_mse_{k}", errors["mse"][k])
                self.logger.record(f"memory/last_frame_mse_{k}", errors["mse_last_frame"][k])
            out["imagine"] = errors
        return out
