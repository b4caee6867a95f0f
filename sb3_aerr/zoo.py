"""
rl_zoo3 integration: AERR-SAC and the paper's baselines as rl_zoo3 algorithms.

rl_zoo3 has no plugin mechanism (docs/design.md, section 3): ``--algo`` choices come from
``rl_zoo3.utils.ALGOS`` and ``-optimize`` looks samplers up in
``rl_zoo3.hyperparams_opt.HYPERPARAMS_SAMPLER`` by the same name. :func:`register` extends both
dicts in place, and :func:`zoo_experiment_manager` makes ``rl_zoo3.train.train()`` build a
:class:`ZooExperimentManager`, a subclass of rl_zoo3's ``ExperimentManager`` that adds, and
only adds:

- a check of the hyperparameters (config file, ``-params``, a loaded Optuna trial) against the
  algorithm's and the policy's constructor signatures before anything is built, raising a
  :class:`ConfigError` that names the offending key;
- hyperparameter samplers that *merge* into the config's ``policy_kwargs`` (rl_zoo3's objective
  does a shallow ``dict.update``, which would replace it: the AERR settings, the features
  extractor, ...);
- the docking metrics: ``rollout/time_to_dock`` (:class:`DockingStatsCallback`, added unless the
  config lists one) and ``eval/time_to_dock`` (its ``EvalCallback`` becomes a
  :class:`DockingEvalCallback`).

Algorithms registered:

=============  =====================================================================
``aerr_sac``   :class:`sb3_aerr.SAC` (use with ``policy: AERRPolicy``)
``sac_shared`` stock ``stable_baselines3.SAC``, meant for the shared-CNN baseline policy
               :class:`sb3_aerr.sac.baseline.SharedCnnSACPolicy` (its own log folder)
``sac``        rl_zoo3's own (stock SB3 SAC, e.g. ``CnnPolicy`` with ``frame_stack: 4``)
=============  =====================================================================
"""

import contextlib
import contextvars
import difflib
import inspect
import re
import types
import typing
import warnings
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import optuna
import rl_zoo3.exp_manager
import rl_zoo3.hyperparams_opt
import rl_zoo3.train
import rl_zoo3.utils
import stable_baselines3
import yaml
from rl_zoo3.exp_manager import ExperimentManager
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import EvalCallback

from sb3_aerr.common.callbacks import DockingEvalCallback, DockingStatsCallback
from sb3_aerr.sac.sac import SAC

__all__ = [
    "ZOO_ONLY_KEYS",
    "ConfigError",
    "ZooExperimentManager",
    "convert_aerr_sac_params",
    "merging_policy_kwargs",
    "register",
    "sample_aerr_sac_params",
    "validate_hyperparameters",
    "zoo_experiment_manager",
]

Sampler = Callable[[optuna.Trial, int, int, dict], dict[str, Any]]

# Keys rl_zoo3's ExperimentManager consumes itself before it calls the algorithm's constructor.
ZOO_ONLY_KEYS = frozenset(
    {
        "n_timesteps",
        "n_envs",
        "normalize",
        "frame_stack",
        "env_wrapper",
        "vec_env_wrapper",
        "callback",
        "monitor_kwargs",
        "env_kwargs",
        "noise_type",
        "noise_std",
    }
)
# Passed by the ExperimentManager itself: a config must not set them.
_MANAGER_KEYS = frozenset({"env", "tensorboard_log", "seed", "verbose", "device"})


class ConfigError(ValueError):
    """A zoo configuration (file, ``-params`` or Optuna trial) has a bad key or value."""


def register() -> None:
    """
    Add ``aerr_sac`` and ``sac_shared`` to rl_zoo3's ``ALGOS``, their samplers to
    ``HYPERPARAMS_SAMPLER`` (and converters to ``HYPERPARAMS_CONVERTER``, for ``--trial-id``),
    and make every SAC sampler merge into the config's ``policy_kwargs``. Idempotent.
    """
    algos = rl_zoo3.utils.ALGOS
    samplers: dict[str, Any] = rl_zoo3.hyperparams_opt.HYPERPARAMS_SAMPLER
    converters: dict[str, Any] = rl_zoo3.hyperparams_opt.HYPERPARAMS_CONVERTER
    algos["aerr_sac"] = SAC
    samplers["aerr_sac"] = sample_aerr_sac_params
    converters["aerr_sac"] = convert_aerr_sac_params
    algos["sac_shared"] = stable_baselines3.SAC
    sac_sampler = rl_zoo3.hyperparams_opt.sample_sac_params
    samplers["sac_shared"] = samplers["sac"] = merging_policy_kwargs(sac_sampler)
    converters["sac_shared"] = converters["sac"]


# --------------------------------------------------------------------------------------------
# Hyperparameter optimisation


# The hyperparameters of the ExperimentManager whose objective is running (its config, after
# -params): what a sampler merges into. A context variable, since Optuna's n_jobs uses threads.
_BASE_HYPERPARAMS: contextvars.ContextVar[dict[str, Any] | None] = contextvars.ContextVar(
    "_BASE_HYPERPARAMS", default=None
)


def _merge_policy_kwargs(base: dict[str, Any], sampled: dict[str, Any], trial: optuna.Trial | None) -> dict[str, Any]:
    """Return ``sampled`` with its ``policy_kwargs`` merged over ``base["policy_kwargs"]``."""
    base_kwargs = base.get("policy_kwargs") or {}
    if isinstance(base_kwargs, str):
        base_kwargs = eval(base_kwargs, vars(rl_zoo3.exp_manager))
    merged = {**base_kwargs, **sampled.get("policy_kwargs", {})}
    if trial is not None:
        trial.set_user_attr("policy_kwargs", repr(merged))
    return {**sampled, "policy_kwargs": merged}


def merging_policy_kwargs(sampler: Sampler) -> Sampler:
    """
    Wrap an rl_zoo3 sampler so that the ``policy_kwargs`` it returns are merged over the
    config's instead of replacing them (the sampled keys win). The merged dict is stored in the
    trial's user attribute ``policy_kwargs``.

    :param sampler: an rl_zoo3 ``sample_*_params`` function
    :return: the merging sampler
    """
    if getattr(sampler, "_merges_policy_kwargs", False):
        return sampler

    def merging_sampler(trial: optuna.Trial, n_actions: int, n_envs: int, additional_args: dict) -> dict[str, Any]:
        sampled = sampler(trial, n_actions, n_envs, additional_args)
        return _merge_policy_kwargs(_BASE_HYPERPARAMS.get() or {}, sampled, trial)

    merging_sampler._merges_policy_kwargs = True  # type: ignore[attr-defined]
    merging_sampler.__doc__ = f"{sampler.__name__}, merging into the config's policy_kwargs."
    return merging_sampler


# Net sizes for the SAC heads on the latent.
_NET_ARCH = {"small": [64, 64], "medium": [256, 256], "big": [400, 300]}


def convert_aerr_sac_params(params: dict[str, Any]) -> dict[str, Any]:
    """
    Turn the raw values an Optuna trial stores for ``aerr_sac`` into hyperparameters. The
    ``policy_kwargs`` returned hold only the sampled keys: the caller merges them into the
    config's.

    :param params: ``trial.params`` of a trial sampled by :func:`sample_aerr_sac_params`
    :return: SAC keyword arguments
    """
    policy_kwargs: dict[str, Any] = {
        "latent_dim": params["latent_dim"],
        "beta": params["beta"],
        "aerr_learning_rate": params["aerr_learning_rate"],
        "critic_trains_encoder": params["critic_trains_encoder"],
        "net_arch": _NET_ARCH[params["net_arch"]],
    }
    if not params["critic_trains_encoder"]:
        # A config's critic_encoder_weight scales the critic's gradient into the encoder, which this trial cuts.
        policy_kwargs["critic_encoder_weight"] = 1.0
    return {
        "learning_rate": params["learning_rate"],
        "batch_size": 2 ** params["batch_size_pow"],
        "gamma": 1.0 - params["one_minus_gamma"],
        "tau": params["tau"],
        "policy_kwargs": policy_kwargs,
    }


def sample_aerr_sac_params(trial: optuna.Trial, n_actions: int, n_envs: int, additional_args: dict) -> dict[str, Any]:
    """
    Sampler for AERR-SAC. Ranges: SAC's around SB3's defaults and rl_zoo3's SAC sampler, with
    batch sizes capped at 256 for CPU budgets; ``beta`` (the KL weight) spans three decades
    around the VAE's 1; ``latent_dim`` up to the paper's 512. The ``policy_kwargs`` are merged
    into the config's (``lags``, ``priors``, the extractor, ... are kept).

    :param trial: the Optuna trial
    :param n_actions: size of the action space (unused)
    :param n_envs: number of environments (unused)
    :param additional_args: rl_zoo3's extra arguments (unused)
    :return: hyperparameters for ``sb3_aerr.SAC``
    """
    params = {
        "learning_rate": trial.suggest_float("learning_rate", 1e-4, 2e-3, log=True),
        "batch_size_pow": trial.suggest_int("batch_size_pow", 5, 8),
        "one_minus_gamma": trial.suggest_float("one_minus_gamma", 0.002, 0.05, log=True),
        "tau": trial.suggest_float("tau", 0.002, 0.05, log=True),
        "latent_dim": trial.suggest_categorical("latent_dim", [64, 128, 256, 512]),
        "beta": trial.suggest_float("beta", 1e-3, 1.0, log=True),
        "aerr_learning_rate": trial.suggest_float("aerr_learning_rate", 1e-4, 2e-3, log=True),
        "critic_trains_encoder": trial.suggest_categorical("critic_trains_encoder", [False, True]),
        "net_arch": trial.suggest_categorical("net_arch", list(_NET_ARCH)),
    }
    return _merge_policy_kwargs(_BASE_HYPERPARAMS.get() or {}, convert_aerr_sac_params(params), trial)


# --------------------------------------------------------------------------------------------
# Validation


def _init_parameters(cls: type) -> tuple[dict[str, inspect.Parameter], bool]:
    """Constructor parameters of ``cls`` through its ``**kwargs``-forwarding ancestors."""
    params: dict[str, inspect.Parameter] = {}
    for klass in cls.__mro__:
        if "__init__" not in vars(klass) or klass is object:
            continue
        signature = inspect.signature(klass.__init__)  # type: ignore[misc]
        var_kw = False
        for name, param in signature.parameters.items():
            if param.kind is param.VAR_KEYWORD:
                var_kw = True
            elif param.kind is not param.VAR_POSITIONAL and name != "self" and not name.startswith("_"):
                params.setdefault(name, param)
        if not var_kw:
            return params, False
    return params, True


def _annotation_kinds(annotation: Any) -> list[Any]:
    if annotation is inspect.Parameter.empty:
        return []
    origin = typing.get_origin(annotation)
    if origin is typing.Union or isinstance(annotation, types.UnionType):
        return [k for arg in typing.get_args(annotation) for k in _annotation_kinds(arg)]
    return [origin or annotation]


_FLOAT_RE = re.compile(r"^[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?$")


def _check_value(where: str, key: str, value: Any, param: inspect.Parameter) -> None:
    kinds = _annotation_kinds(param.annotation)
    if not kinds or value is None:
        return
    unknown = any(isinstance(k, str | typing.ForwardRef) for k in kinds)
    if isinstance(value, str) and str not in kinds and not unknown:
        if key == "learning_rate" and re.match(r"^lin_", value):
            return  # rl_zoo3's linear schedule
        hint = ""
        if _FLOAT_RE.match(value.strip()):
            hint = f" (PyYAML reads {value} as a string: write !!float {value}, or an integer)"
        raise ConfigError(f"{where}: '{key}' must be {_kinds_text(kinds)}, got the string {value!r}{hint}")
    simple = {k for k in kinds if k in (bool, int, float, str)}
    if isinstance(value, float) and int in simple and float not in simple:
        raise ConfigError(
            f"{where}: '{key}' must be an int, got {value!r}; write {int(value)}"
            if value.is_integer()
            else f"{where}: '{key}' must be an int, got {value!r}"
        )
    if kinds == [bool] and not isinstance(value, bool):
        raise ConfigError(f"{where}: '{key}' must be true or false, got {value!r}")
    if kinds == [float] and (isinstance(value, bool) or not isinstance(value, int | float)):
        raise ConfigError(f"{where}: '{key}' must be a number, got {value!r}")


def _kinds_text(kinds: list[Any]) -> str:
    return " or ".join(getattr(k, "__name__", str(k)) for k in kinds)


def _unknown(where: str, key: str, known: set[str], what: str) -> ConfigError:
    close = difflib.get_close_matches(key, sorted(known), n=1)
    hint = f"; did you mean '{close[0]}'?" if close else ""
    return ConfigError(f"{where}: unknown {what} '{key}'{hint} (known: {', '.join(sorted(known))})")


def _resolve_policy(algo_class: type[BaseAlgorithm], policy: Any, where: str) -> type | None:
    if isinstance(policy, type):
        return policy
    if not isinstance(policy, str):
        raise ConfigError(f"{where}: 'policy' must be a policy name or class, got {policy!r}")
    if policy in algo_class.policy_aliases:
        return algo_class.policy_aliases[policy]
    if "." in policy:
        try:
            return rl_zoo3.utils.get_class_by_name(policy)
        except (ImportError, AttributeError) as error:
            raise ConfigError(f"{where}: 'policy' {policy!r} cannot be imported: {error}") from error
    raise _unknown(where, policy, set(algo_class.policy_aliases), f"policy for {algo_class.__name__}")


def validate_hyperparameters(
    algo: str, hyperparams: dict[str, Any], where: str, n_timesteps_given: bool = False
) -> dict[str, Any]:
    """
    Check zoo hyperparameters before rl_zoo3 builds anything, so that a typo or a YAML string
    fails at once with a message naming the key, not deep inside SB3.

    Checks: every key is an rl_zoo3 key or a constructor parameter of ``ALGOS[algo]``;
    ``policy`` resolves; every ``policy_kwargs`` key is a constructor parameter of the policy
    (and of its features extractor for ``features_extractor_kwargs``); values of simple
    annotated types (int, float, bool, str) have that type (``'1e6'`` is a string in YAML).

    :param algo: rl_zoo3 algorithm name (a key of ``ALGOS``)
    :param hyperparams: one environment's hyperparameters, as rl_zoo3 read them
    :param where: what to name in errors (config file and environment id)
    :param n_timesteps_given: whether ``-n`` overrides ``n_timesteps``
    :return: the evaluated ``policy_kwargs`` (a dict)
    """
    algo_class = rl_zoo3.utils.ALGOS[algo]
    params, any_kw = _init_parameters(algo_class)
    params.pop("policy", None)
    for key in _MANAGER_KEYS:
        params.pop(key, None)
    if "policy" not in hyperparams:
        raise ConfigError(f"{where}: missing 'policy'")
    if "n_timesteps" not in hyperparams and not n_timesteps_given:
        raise ConfigError(f"{where}: missing 'n_timesteps' (or pass -n)")
    for key, value in hyperparams.items():
        if key in ZOO_ONLY_KEYS or key == "policy":
            continue
        if key in _MANAGER_KEYS:
            raise ConfigError(f"{where}: '{key}' is set by rl_zoo3 (command line), not by the config")
        if key not in params:
            if any_kw:
                continue
            raise _unknown(where, key, set(params) | set(ZOO_ONLY_KEYS) | {"policy"}, f"hyperparameter for {algo}")
        if key not in ("policy_kwargs", "replay_buffer_kwargs", "replay_buffer_class"):
            _check_value(where, key, value, params[key])
    for key in ("n_timesteps", "n_envs", "frame_stack"):
        value = hyperparams.get(key)
        if value is None:
            continue
        # n_timesteps may be a float, as in rl-zoo's configs (!!float 1e6); the others are counts
        whole = isinstance(value, int) or (key == "n_timesteps" and isinstance(value, float) and value.is_integer())
        if isinstance(value, bool) or not whole or value < 1:
            kind = "a whole number" if key == "n_timesteps" else "an int"
            raise ConfigError(f"{where}: '{key}' must be {kind} >= 1, got {value!r}")

    policy_class = _resolve_policy(algo_class, hyperparams["policy"], where)
    policy_kwargs = hyperparams.get("policy_kwargs") or {}
    if isinstance(policy_kwargs, str):
        try:
            policy_kwargs = eval(policy_kwargs, vars(rl_zoo3.exp_manager))
        except Exception as error:
            raise ConfigError(f"{where}: 'policy_kwargs' cannot be evaluated: {error!r}") from error
    if not isinstance(policy_kwargs, dict):
        raise ConfigError(f"{where}: 'policy_kwargs' must be a dict, got {policy_kwargs!r}")
    assert policy_class is not None
    policy_params, policy_any_kw = _init_parameters(policy_class)
    for key in ("observation_space", "action_space", "lr_schedule"):
        policy_params.pop(key, None)
    pwhere = f"{where}: policy_kwargs of {policy_class.__name__}"
    for key, value in policy_kwargs.items():
        if key not in policy_params:
            if policy_any_kw:
                continue
            raise _unknown(where, key, set(policy_params), f"policy_kwargs key for {policy_class.__name__}")
        _check_value(pwhere, key, value, policy_params[key])
    extractor = policy_kwargs.get("features_extractor_class") or policy_params.get("features_extractor_class")
    extractor_class = extractor.default if isinstance(extractor, inspect.Parameter) else extractor
    extractor_kwargs = policy_kwargs.get("features_extractor_kwargs") or {}
    if isinstance(extractor_class, type) and isinstance(extractor_kwargs, dict):
        extractor_params, extractor_any_kw = _init_parameters(extractor_class)
        extractor_params.pop("observation_space", None)
        for key, value in extractor_kwargs.items():
            if key not in extractor_params:
                if extractor_any_kw:
                    continue
                raise _unknown(
                    where, key, set(extractor_params), f"features_extractor_kwargs key for {extractor_class.__name__}"
                )
            _check_value(
                f"{where}: features_extractor_kwargs of {extractor_class.__name__}", key, value, extractor_params[key]
            )
    return policy_kwargs


# --------------------------------------------------------------------------------------------
# The experiment manager


class ZooExperimentManager(ExperimentManager):
    """
    rl_zoo3's ``ExperimentManager`` with hyperparameter validation, ``policy_kwargs``-merging
    optimisation and the docking metrics (see the module docstring). Everything else, from
    the environments to ``--eval-freq``, ``--save-freq``, ``-tb``, ``--storage`` and
    ``--study-name``, is rl_zoo3's.
    """

    def __init__(self, *args: Any, policy_kwargs_overrides: dict[str, Any] | None = None, **kwargs: Any) -> None:
        """
        :param policy_kwargs_overrides: ``policy_kwargs`` keys merged over the config's (the given
            keys win), unlike ``-params policy_kwargs:...``, which replaces the config's dict as in
            rl_zoo3. Like every ``policy_kwargs``, they only shape a new model: a loaded agent
            keeps its own.
        """
        super().__init__(*args, **kwargs)
        self.policy_kwargs_overrides = policy_kwargs_overrides

    def _where(self) -> str:
        return f"{self.config} [{self.env_name.gym_id}]"

    def _check_config_file(self) -> None:
        """Name a missing, unreadable or misshapen YAML config (rl_zoo3 fails with a traceback)."""
        if not self.config.endswith((".yml", ".yaml")):
            return  # a Python file or module: rl_zoo3's own loading
        path = Path(self.config)
        if not path.is_file():
            hint = " (sb3_aerr's algorithms have no rl_zoo3 default: pass -conf, e.g. zoo_configs/aerr_sac.yml)"
            raise ConfigError(f"config file {self.config!r} not found" + ("" if self.algo == "sac" else hint))
        try:
            content = yaml.safe_load(path.read_text())
        except (OSError, yaml.YAMLError) as error:
            raise ConfigError(f"config file {self.config!r} cannot be read: {error}") from error
        if not isinstance(content, dict):
            raise ConfigError(
                f"config file {self.config!r} must map env ids to hyperparameters, got {type(content).__name__}"
            )
        entry = content.get(self.env_name.gym_id, content.get("default"))
        if entry is not None and not isinstance(entry, dict):
            raise ConfigError(f"{self._where()}: the entry must be a mapping of hyperparameters, got {entry!r}")

    def read_hyperparameters(self) -> tuple[dict[str, Any], dict[str, Any]]:
        self._check_config_file()
        # rl_zoo3 would shallow-update the config with a loaded trial (replacing policy_kwargs),
        # so load it here instead, merged. (rl_zoo3 also skips --trial-id 0.)
        trial_id, self.trial_id = self.trial_id, None
        try:
            hyperparams, saved = super().read_hyperparameters()
        finally:
            self.trial_id = trial_id
        if self.storage and self.study_name and trial_id is not None:
            print(f"Loading trial {trial_id} of study {self.study_name}, merged into policy_kwargs")
            study_hyperparams = self.load_trial(self.storage, self.study_name, trial_id)
            merged = _merge_policy_kwargs(hyperparams, study_hyperparams, None)
            hyperparams.update(merged)
            if self.custom_hyperparams is not None:
                hyperparams.update(self.custom_hyperparams)
            saved = dict(sorted(hyperparams.items()))
        if self.policy_kwargs_overrides:
            hyperparams.update(_merge_policy_kwargs(hyperparams, {"policy_kwargs": self.policy_kwargs_overrides}, None))
            saved = dict(sorted(hyperparams.items()))
        validate_hyperparameters(self.algo, hyperparams, self._where(), n_timesteps_given=self.n_timesteps > 0)
        return hyperparams, saved

    def _preprocess_hyperparams(self, hyperparams: dict[str, Any]) -> Any:
        # rl_zoo3 evals a string `replay_buffer_class` in its own namespace, where only its imports
        # exist; a dotted path ("sb3_aerr.common.augment.RandomShiftReplayBuffer") is imported, as
        # rl_zoo3 does for `policy`.
        buffer_class = hyperparams.get("replay_buffer_class")
        if isinstance(buffer_class, str) and "." in buffer_class:
            try:
                hyperparams["replay_buffer_class"] = rl_zoo3.utils.get_class_by_name(buffer_class)
            except (ImportError, AttributeError) as error:
                raise ConfigError(
                    f"{self._where()}: replay_buffer_class {buffer_class!r} not found: {error}"
                ) from error
        if self.n_timesteps > 0:
            hyperparams.setdefault("n_timesteps", self.n_timesteps)  # -n without the key: rl_zoo3 deletes it
        result = super()._preprocess_hyperparams(hyperparams)
        # rl_zoo3 2.9.2 gives a config's `env_kwargs` to the training env only (the eval env gets
        # them only when --env-kwargs is also passed): evaluate on the same env unless
        # --eval-env-kwargs says otherwise.
        if self._eval_env_kwargs_args is None:
            self.eval_env_kwargs = self.env_kwargs
        return result

    def setup_experiment(self) -> Any:
        try:
            return super().setup_experiment()
        except (TypeError, ValueError) as error:
            if isinstance(error, ConfigError):
                raise
            raise ConfigError(f"{self._where()}: building {self.algo} failed: {error}") from error

    def create_callbacks(self) -> None:
        super().create_callbacks()
        self.callbacks = [
            DockingEvalCallback.from_eval_callback(cb) if type(cb) is EvalCallback else cb for cb in self.callbacks
        ]
        if not any(isinstance(cb, DockingStatsCallback) for cb in self.callbacks):
            self.callbacks.append(DockingStatsCallback())

    def hyperparameters_optimization(self) -> None:
        try:
            super().hyperparameters_optimization()
        except ImportError as error:
            # rl_zoo3 writes its end-of-run report with pandas, which neither it nor Optuna
            # requires; the trials are already in the study (and in --storage).
            if "pandas" not in str(error):
                raise
            warnings.warn(f"optimisation finished, report not written ({error}); the trials are in the study")

    def objective(self, trial: optuna.Trial) -> float:
        token = _BASE_HYPERPARAMS.set(self._hyperparams)
        try:
            return super().objective(trial)
        finally:
            _BASE_HYPERPARAMS.reset(token)


@contextlib.contextmanager
def zoo_experiment_manager() -> Iterator[None]:
    """
    Within the block, ``rl_zoo3.train.train()`` builds a :class:`ZooExperimentManager`
    (and the sb3_aerr algorithms are registered).
    """
    register()
    original = rl_zoo3.train.ExperimentManager
    rl_zoo3.train.ExperimentManager = ZooExperimentManager  # type: ignore[misc]
    try:
        yield
    finally:
        rl_zoo3.train.ExperimentManager = original  # type: ignore[misc]
