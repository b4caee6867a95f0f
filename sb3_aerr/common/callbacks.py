"""
Callbacks that log the docking task's headline metric, time to dock (the AERR paper, figure 6).

The environment reports ``info["is_success"]`` at every step and ``info["time_to_dock"]``
(seconds of simulated time) on the step that docks. SB3 already logs ``rollout/success_rate``
and ``eval/success_rate`` from ``is_success``; these callbacks add the time to dock:

- :class:`DockingStatsCallback` logs ``rollout/time_to_dock``, the mean over the last
  ``window`` training episodes that docked;
- :class:`DockingEvalCallback` is SB3's ``EvalCallback`` that also logs ``eval/time_to_dock``
  (mean over the evaluation episodes that docked) and ``eval/n_docked``.

Both ignore episodes without ``time_to_dock`` (they did not dock), so a time to dock is only
meaningful next to its success rate.
"""

import os
from collections import deque
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback, EvalCallback

__all__ = ["DockingEvalCallback", "DockingStatsCallback", "episode_time_to_dock"]


def episode_time_to_dock(info: dict[str, Any]) -> float | None:
    """
    The time to dock of a finished episode, or ``None`` if it did not dock.

    :param info: the ``info`` dict of the episode's last step
    :return: ``info["time_to_dock"]`` as a float when the episode docked
    """
    value = info.get("time_to_dock")
    if value is None or not info.get("is_success", True):
        return None
    value = float(value)
    return value if np.isfinite(value) else None


class DockingStatsCallback(BaseCallback):
    """
    Log ``rollout/time_to_dock``: the mean time to dock over the last ``window`` training
    episodes that docked (SB3's ``stats_window_size`` is 100 for ``rollout/success_rate``).

    :param window: number of docked episodes averaged
    :param verbose: verbosity level
    """

    def __init__(self, window: int = 100, verbose: int = 0) -> None:
        super().__init__(verbose=verbose)
        self.window = window
        self.times: deque[float] = deque(maxlen=window)

    def _on_step(self) -> bool:
        infos = self.locals.get("infos", [])
        dones = self.locals.get("dones", [False] * len(infos))
        episode_ended = False
        for info, done in zip(infos, dones, strict=True):
            if not done:
                continue
            episode_ended = True
            t = episode_time_to_dock(info)
            if t is not None:
                self.times.append(t)
        # SB3 dumps its logs on episode ends only (every `log_interval` episodes, after this
        # callback), and a new `learn` call starts a new logger: record at every episode end.
        if episode_ended and self.times:
            self.logger.record("rollout/time_to_dock", float(np.mean(self.times)))
        return True


class DockingEvalCallback(EvalCallback):
    """
    SB3's :class:`~stable_baselines3.common.callbacks.EvalCallback` that also logs
    ``eval/time_to_dock`` (mean over the evaluation episodes that docked) and
    ``eval/n_docked``. Same parameters as ``EvalCallback``.
    """

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._time_to_dock_buffer: list[float] = []
        self.last_time_to_dock: float = float("nan")

    @classmethod
    def from_eval_callback(cls, callback: EvalCallback) -> "DockingEvalCallback":
        """
        The same evaluation, with the docking metrics (used to upgrade rl_zoo3's EvalCallback).

        :param callback: an ``EvalCallback`` that has not been initialised yet
        :return: a ``DockingEvalCallback`` with the same settings
        """
        log_path = None if callback.log_path is None else os.path.dirname(callback.log_path)
        new = cls(
            callback.eval_env,
            callback_on_new_best=callback.callback_on_new_best,
            callback_after_eval=callback.callback,
            n_eval_episodes=callback.n_eval_episodes,
            eval_freq=callback.eval_freq,
            log_path=log_path,
            best_model_save_path=callback.best_model_save_path,
            deterministic=callback.deterministic,
            render=callback.render,
            verbose=callback.verbose,
            warn=callback.warn,
        )
        assert new.log_path == callback.log_path
        return new

    def _log_success_callback(self, locals_: dict[str, Any], globals_: dict[str, Any]) -> None:
        super()._log_success_callback(locals_, globals_)
        if locals_["done"]:
            t = episode_time_to_dock(locals_["info"])
            if t is not None:
                self._time_to_dock_buffer.append(t)
            # Recorded at each docked episode so that the value is in the logger when
            # EvalCallback dumps the evaluation (it dumps before returning).
            self.logger.record("eval/n_docked", len(self._time_to_dock_buffer))
            if self._time_to_dock_buffer:
                self.last_time_to_dock = float(np.mean(self._time_to_dock_buffer))
                self.logger.record("eval/time_to_dock", self.last_time_to_dock)

    def _on_step(self) -> bool:
        if self.eval_freq > 0 and self.n_calls % self.eval_freq == 0:
            self._time_to_dock_buffer = []
            self.last_time_to_dock = float("nan")
        return super()._on_step()
