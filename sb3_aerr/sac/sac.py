"""SAC with an AERR memory: the agent acts on, and learns from, a latent that needs no BPTT."""

import contextlib
import inspect
import warnings
from collections import defaultdict
from collections.abc import Iterator
from typing import Any, ClassVar, TypeVar

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3 import SAC as SB3SAC
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.noise import ActionNoise
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback, RolloutReturn, TrainFreq, TrainFrequencyUnit
from stable_baselines3.common.utils import polyak_update
from stable_baselines3.common.vec_env import VecEnv
from torch import nn

from sb3_aerr.common.buffers import AERRReplayBuffer
from sb3_aerr.common.checks import check_count
from sb3_aerr.common.losses import aerr_loss, sac_actor_loss, sac_critic_loss, scale_gradient
from sb3_aerr.common.torch_layers import PRIOR_NAMES
from sb3_aerr.common.type_aliases import AERRForward, AERRMemory, AERRReplayBufferSamples
from sb3_aerr.sac.baseline import SharedCnnSACPolicy
from sb3_aerr.sac.policies import (
    PRE_FORMAT2_DEFAULTS,
    PRE_FORMAT3_DEFAULTS,
    PRE_FORMAT4_DEFAULTS,
    PRE_FORMAT5_DEFAULTS,
    PRE_FORMAT6_DEFAULTS,
    AERRPolicy,
    resolve_lags,
    space_defaults,
    without_recall,
)

SelfSAC = TypeVar("SelfSAC", bound="SAC")


def _init_default(cls: type, name: str) -> Any:
    """
    The default of ``cls(..., name=...)``: from the first ``__init__`` along the MRO that names it, so that a
    subclass's own default counts and one that passes ``**kwargs`` on reads its parent's.
    """
    for klass in cls.__mro__:
        parameters = inspect.signature(klass.__init__).parameters  # type: ignore[misc]
        if name in parameters:
            return parameters[name].default
    raise KeyError(f"{cls.__name__}.__init__ has no parameter {name!r}")


@contextlib.contextmanager
def eval_mode(module: nn.Module) -> Iterator[None]:
    """Hold ``module`` in eval mode within the block, then give it back the mode it had."""
    was_training = module.training
    module.train(False)
    try:
        yield
    finally:
        module.train(was_training)


def _takes_default(key: str, value: Any) -> bool:
    """Whether AERRPolicy reads ``value`` of setting ``key`` as "the default": None, except for
    ``latent_bound`` (None: unbounded), whose default is ``"auto"``."""
    if key == "latent_bound":
        return isinstance(value, str) and value == "auto"
    return value is None


# Settings of AERRPolicy whose defaults depend on the observation space (and changed over time):
# a model writes their resolved values into its policy_kwargs, so that a saved file rebuilds the
# same networks whatever the defaults of a later version.
SPACE_DEFAULT_KEYS: tuple[str, ...] = (
    "latent_dim",
    "lags",
    "encoder_net_arch",
    "decoder_net_arch",
    "prior_net_arch",
    "likelihood",
    "lag_loss_weight",
    "obs_lags",
    "conv_layers",
    "latent_bound",
    "reward_loss_weight",
    "predict_loss_weight",
    "reward_warmup_steps",
    "posterior_norm",
    "recall_chain",
    "sac_input",
)
# 6: the policy_kwargs hold every space default, sac_input included;
# 5: all but sac_input, which was "latent" (policies.PRE_FORMAT6_DEFAULTS);
# 4: all but recall_chain, which was "none" (policies.PRE_FORMAT5_DEFAULTS);
# 3: all but posterior_norm, which was "none" (policies.PRE_FORMAT4_DEFAULTS);
# 2: all but the warm-up, which was 0 (policies.PRE_FORMAT3_DEFAULTS);
# 1: all but those two, which were 0 (policies.PRE_FORMAT2_DEFAULTS);
# 0: before, when a model's missing settings meant the defaults of then
# (policies.LEGACY_IMAGE_DEFAULTS and LEGACY_VECTOR_DEFAULTS, through space_defaults(legacy=True)).
AERR_SAVE_FORMAT = 6


def reduced_by_max(name: str) -> bool:
    """Whether a logged scalar is reduced by its largest value (a name ending in ``_max``), not its mean."""
    return name.endswith("_max")


class SAC(SB3SAC):
    """
    Soft Actor-Critic with Auto-Encoding Recurrent Representations (AERR).

    With :class:`~sb3_aerr.sac.policies.AERRPolicy` (alias ``"AERRPolicy"``) the agent keeps a
    recurrent memory per environment, stores the latent mean ``mu_t`` it acted on in an
    :class:`~sb3_aerr.common.buffers.AERRReplayBuffer`, and each gradient step trains the
    recurrent VAE on single time steps, refreshes the sampled latents in the buffer, and
    trains SAC's actor and critic on the refreshed latents. With SB3's own policies, and with
    the paper's baseline :class:`~sb3_aerr.sac.baseline.SharedCnnSACPolicy` (alias
    ``"SharedCnnPolicy"``: one CNN trained by the critic, detached for the actor), it is
    stock SAC. The constructor takes SB3's SAC's parameters and two of its own (``early_train_freq``,
    ``early_steps``, below); AERR settings go in ``policy_kwargs``.
    ``n_steps > 1`` gives n-step TD targets with AERR too: the AERR buffer sums the rewards of the
    window and the bootstrap latent is encoded at its end (one trunk pass, as with one-step targets).

    Two parameters are added to SB3's, for any policy: ``early_train_freq`` and ``early_steps``.
    During the first ``early_steps`` environment steps the model trains every ``early_train_freq``
    steps (unit: steps) instead of every ``train_freq``, with the same ``gradient_steps``; after
    them, every ``train_freq``. So ``train_freq=2, early_train_freq=1, early_steps=25_000`` makes
    one update per environment step while the agent starts learning, and one every two steps after.
    Off by default (``early_steps=0``); each of the two needs the other.

    :param policy: the policy: ``"AERRPolicy"`` (or the class), or any of SB3's SAC policies
    :param env: the environment (an instance or a registered id)
    :param early_train_freq: train every this many env steps during the first ``early_steps`` (None: no early phase)
    :param early_steps: env steps of the early phase
    :param args: SB3 ``SAC``'s positional arguments
    :param kwargs: SB3 ``SAC``'s keyword arguments (``n_steps`` included)

    Papers: "Auto-Encoding Recurrent Representations" (AERR) and Haarnoja et al., 2018 (SAC,
    https://arxiv.org/abs/1801.01290).
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {
        **SB3SAC.policy_aliases,
        "AERRPolicy": AERRPolicy,
        "SharedCnnPolicy": SharedCnnSACPolicy,
    }
    policy: Any  # SACPolicy or AERRPolicy
    replay_buffer: Any

    @staticmethod
    def _wrap_env(env: GymEnv, verbose: int = 0, monitor_wrapper: bool = True) -> VecEnv:
        if not isinstance(env.action_space, spaces.Box):
            raise ValueError(f"SAC needs a continuous Box action space, got {env.action_space}")
        return SB3SAC._wrap_env(env, verbose, monitor_wrapper)

    @property
    def uses_aerr(self) -> bool:
        """Whether the policy is an AERR policy."""
        return isinstance(self.policy_class, type) and issubclass(self.policy_class, AERRPolicy)

    def __init__(
        self,
        policy: Any,
        env: GymEnv | str | None,
        *args: Any,
        early_train_freq: int | None = None,
        early_steps: int = 0,
        _init_setup_model: bool = True,
        **kwargs: Any,
    ) -> None:
        if early_train_freq is not None:
            early_train_freq = check_count("early_train_freq", early_train_freq, minimum=1)
        early_steps = check_count("early_steps", early_steps)
        if early_steps > 0 and early_train_freq is None:
            raise ValueError(f"early_steps={early_steps} needs early_train_freq (how often to train during them)")
        if early_train_freq is not None and early_steps == 0:
            raise ValueError(
                f"early_train_freq={early_train_freq} needs early_steps > 0 (how long the early phase lasts)"
            )
        self.early_train_freq = early_train_freq
        self.early_steps = early_steps
        # A new model records its settings in full (_setup_model). SB3's load builds the model with
        # _init_setup_model=False and then restores the saved attributes, this one among them where
        # the file has it: a file without it predates the format.
        self.aerr_save_format = AERR_SAVE_FORMAT if _init_setup_model else 0
        super().__init__(policy, env, *args, _init_setup_model=_init_setup_model, **kwargs)  # type: ignore[arg-type, misc]

    # --- set-up -----------------------------------------------------------------------
    def _setup_model(self) -> None:
        if self.uses_aerr:
            save_format = getattr(self, "aerr_save_format", 0)
            defaults = space_defaults(
                self.observation_space, self.policy_kwargs.get("normalize_images", True), legacy=save_format < 1
            )
            if save_format < 2:
                defaults.update(PRE_FORMAT2_DEFAULTS)
            if save_format < 3:
                defaults.update(PRE_FORMAT3_DEFAULTS)
            if save_format < 4:
                defaults.update(PRE_FORMAT4_DEFAULTS)
            if save_format < 5:
                defaults.update(PRE_FORMAT5_DEFAULTS)
            if save_format < 6:
                defaults.update(PRE_FORMAT6_DEFAULTS)
            # The settings given: None (and latent_bound="auto") takes the space's default, as in AERRPolicy,
            # so the file records the value used, not None, which a later version would resolve anew.
            given = {key: value for key, value in self.policy_kwargs.items() if not _takes_default(key, value)}
            defaults = without_recall(
                defaults,
                given.get("obs_lags", defaults["obs_lags"]),
                given.get("recall_loss_weight", _init_default(self.policy_class, "recall_loss_weight")),
            )
            trunk_layers = (self.policy_kwargs.get("features_extractor_kwargs") or {}).get("conv_layers")
            if trunk_layers is not None:  # the extractor's layers are the policy's (AERRPolicy, conv_layers)
                defaults["conv_layers"] = trunk_layers
            self.policy_kwargs = {
                **self.policy_kwargs,
                **{key: defaults[key] for key in SPACE_DEFAULT_KEYS if key not in given},
            }
            self.aerr_save_format = AERR_SAVE_FORMAT
            kwargs = self.policy_kwargs
            latent_dim, lags, obs_lags = resolve_lags(
                self.observation_space,
                kwargs.get("latent_dim"),
                kwargs.get("lags"),
                kwargs.get("obs_lags"),
                kwargs.get("priors", PRIOR_NAMES),
                kwargs.get("normalize_images", True),
            )
            if self.replay_buffer_class is None:
                self.replay_buffer_class = AERRReplayBuffer  # type: ignore[assignment]
            if not issubclass(self.replay_buffer_class, AERRReplayBuffer):  # type: ignore[arg-type]
                raise ValueError(
                    f"AERRPolicy needs an AERRReplayBuffer, got replay_buffer_class={self.replay_buffer_class}"
                )
            buffer_kwargs: dict[str, Any] = {
                "latent_dim": latent_dim,
                "lags": lags,
                "obs_lags": obs_lags,
                # A chained recall reaches any step back, so the buffer draws the past frame at any one.
                "recall_draw": "lags" if kwargs["recall_chain"] == "none" else "steps",
            }
            for key, value in buffer_kwargs.items():
                given_value = self.replay_buffer_kwargs.get(key, value)
                if tuple(np.atleast_1d(given_value)) != tuple(np.atleast_1d(value)):
                    raise ValueError(
                        f"replay_buffer_kwargs[{key!r}]={given_value!r} differs from the policy's {value!r}"
                    )
            if not self.replay_buffer_kwargs.get("refresh_latents", True):
                for key in ("refresh_run", "refresh_sweep_every"):
                    if kwargs.get(key):
                        raise ValueError(
                            f"policy_kwargs {key}={kwargs[key]!r} re-encodes stored steps to write their latents "
                            "back, which replay_buffer_kwargs refresh_latents=False turns off: set one of them"
                        )
            # n-step returns (SB3's n_steps): the buffer computes (and checks) them, with the algorithm's gamma.
            for key, value in (("n_steps", self.n_steps), ("gamma", self.gamma)):
                given_value = self.replay_buffer_kwargs.get(key, value)
                if given_value != value:
                    raise ValueError(
                        f"replay_buffer_kwargs[{key!r}]={given_value!r} differs from the algorithm's {key}={value!r}"
                    )
                buffer_kwargs[key] = value
            self.replay_buffer_kwargs = {**self.replay_buffer_kwargs, **buffer_kwargs}
        with warnings.catch_warnings():
            if self.uses_aerr:  # SB3 warns that n_steps is ignored with a custom buffer: the AERR buffer has it
                warnings.filterwarnings("ignore", message=r"`n_steps=\d+` is ignored", category=UserWarning)
            super()._setup_model()
        self._rollout_memory: AERRMemory | None = None
        # The target encoder's running statistics, paired once as SB3 pairs the critic's (batch_norm_stats).
        self.encoder_stats: tuple[list[th.Tensor], list[th.Tensor]] = (
            self.policy.encoder_running_stats()
            if self.uses_aerr and self.policy.target_encoder is not None
            else ([], [])
        )

    def _setup_learn(
        self,
        total_timesteps: int,
        callback: MaybeCallback = None,
        reset_num_timesteps: bool = True,
        tb_log_name: str = "run",
        progress_bar: bool = False,
    ) -> tuple[int, BaseCallback]:
        if isinstance(self.replay_buffer, AERRReplayBuffer) and self.replay_buffer.has_staged_step:
            # A callback stopped the last learn() between acting and storing: that step is lost (as in SB3)
            # and the acting memory is a step ahead of the buffer. The envs restart instead of joining the
            # lost step's episode (or, if it ended, the next one) to the stored one.
            self._last_obs = None
            self.replay_buffer.discard_staged_step()
        if self.uses_aerr and self._rollout_memory is None:
            # No acting memory (a loaded model): the envs' current episodes have no history here. They restart,
            # even after set_env(env, force_reset=False), instead of going on as if a step mid-episode were a first.
            self._last_obs = None
        envs_reset = reset_num_timesteps or self._last_obs is None
        result = super()._setup_learn(total_timesteps, callback, reset_num_timesteps, tb_log_name, progress_bar)
        if self.uses_aerr and (envs_reset or self._rollout_memory is None):
            # The envs restart their episodes: so do the acting memory and the buffer's bookkeeping.
            self._rollout_memory = self.policy.initial_memory(self.n_envs)
            self.replay_buffer.start_new_episodes()
        return result

    def load_replay_buffer(self, path: Any, truncate_last_traj: bool = True) -> None:
        """
        Load a replay buffer (SB3's ``load_replay_buffer``). An AERR buffer continues the episodes it was
        saved in, which the live envs are not in: the envs start new episodes at the next ``learn()``, as
        they do after ``SAC.load`` (``truncate_last_traj`` concerns SB3's ``HerReplayBuffer`` only).
        """
        super().load_replay_buffer(path, truncate_last_traj)
        if self.uses_aerr and isinstance(self.replay_buffer, AERRReplayBuffer):
            # The buffer stores one-step rewards and forms n-step returns when sampled: it takes the
            # algorithm's n_steps and gamma (a buffer pickled before n-step returns has 1 and 0.99).
            self.replay_buffer.n_steps, self.replay_buffer.gamma = int(self.n_steps), float(self.gamma)
            self.replay_buffer.discard_staged_step()
            self._last_obs = None  # the next learn() resets the envs, the acting memory and the buffer's episodes

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "_rollout_memory", "encoder_stats"]

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        state_dicts, variables = super()._get_torch_save_params()
        if self.uses_aerr:
            state_dicts = [*state_dicts, "policy.aerr_optimizer"]
        return state_dicts, variables

    def collect_rollouts(
        self,
        env: VecEnv,
        callback: BaseCallback,
        train_freq: TrainFreq,
        replay_buffer: ReplayBuffer,
        action_noise: ActionNoise | None = None,
        learning_starts: int = 0,
        log_interval: int | None = None,
    ) -> RolloutReturn:
        if self.early_train_freq is not None and self.num_timesteps < self.early_steps:
            # The early phase: train every early_train_freq steps (SB3 trains after each collection).
            train_freq = TrainFreq(self.early_train_freq, TrainFrequencyUnit.STEP)
        return super().collect_rollouts(
            env, callback, train_freq, replay_buffer, action_noise, learning_starts, log_interval
        )

    # --- acting with memory -----------------------------------------------------------
    def _sample_action(
        self, learning_starts: int, action_noise: ActionNoise | None = None, n_envs: int = 1
    ) -> tuple[np.ndarray, np.ndarray]:
        if not self.uses_aerr:
            return super()._sample_action(learning_starts, action_noise, n_envs)
        assert self._last_obs is not None and self._rollout_memory is not None
        # The encoder runs during warm-up too, so the stored latents are valid from the first step.
        obs_tensor, _ = self.policy.obs_to_tensor(self._last_obs)
        with th.no_grad():
            latents, actor_input = self.policy.act_step(obs_tensor, self._rollout_memory)  # mu_t [n_envs, D]
            if self.num_timesteps < learning_starts and not (self.use_sde and self.use_sde_at_warmup):
                scaled_action = self.policy.scale_action(np.array([self.action_space.sample() for _ in range(n_envs)]))
            else:
                scaled_action = self.actor(actor_input, deterministic=False).cpu().numpy()
        if action_noise is not None:
            scaled_action = np.clip(scaled_action + action_noise(), -1, 1)
        buffer_action = scaled_action.astype(np.float32)
        latents_np = latents.cpu().numpy()
        self.replay_buffer.stage_latents(latents_np)
        self._rollout_memory = self.policy.advance_memory(self._rollout_memory, latents_np, buffer_action)
        return self.policy.unscale_action(scaled_action), buffer_action

    def _store_transition(
        self,
        replay_buffer: ReplayBuffer,
        buffer_action: np.ndarray,
        new_obs: np.ndarray | dict[str, np.ndarray],
        reward: np.ndarray,
        dones: np.ndarray,
        infos: list[dict[str, Any]],
    ) -> None:
        super()._store_transition(replay_buffer, buffer_action, new_obs, reward, dones, infos)
        if self.uses_aerr and self._rollout_memory is not None:
            self._rollout_memory = self.policy.reset_memory(self._rollout_memory, dones)

    # --- learning ---------------------------------------------------------------------
    def train(self, gradient_steps: int, batch_size: int = 64) -> None:
        if not self.uses_aerr:
            return super().train(gradient_steps, batch_size)
        policy: AERRPolicy = self.policy
        policy.set_training_mode(True)
        optimizers = [self.actor.optimizer, self.critic.optimizer]
        if self.ent_coef_optimizer is not None:
            optimizers.append(self.ent_coef_optimizer)
        if policy.aerr_learning_rate is None:
            optimizers.append(policy.aerr_optimizer)
        self._update_learning_rate(optimizers)
        reward_weight = policy.loss_weights["reward_loss_weight"] * policy.reward_warmup(self.num_timesteps)
        logs: dict[str, list[th.Tensor]] = defaultdict(list)

        for gradient_step in range(gradient_steps):
            update = self._n_updates + gradient_step
            if policy.refresh_sweep_every and update > 0 and update % policy.refresh_sweep_every == 0:
                self._sweep_latents()
            rows, env_indices = self.replay_buffer.sample_steps(batch_size)
            if policy.refresh_run > 0:
                self._refresh_run(rows, env_indices, policy.refresh_run)
            data = self.replay_buffer.get_steps(rows, env_indices, env=self._vec_normalize_env)

            # 1. Representation: one time step of the recurrent CVAE. C_t is replay data, not graph.
            out, terms, next_parts = self._representation_step(data, batch_size, reward_weight)
            latents = out.posterior.mean  # mu_t with the current encoder [B, D]

            # 2. The bootstrap latent mu_s = q(O_s, A_{s-1}, C_s), s = t + m (m = 1 with one-step targets).
            next_latents, next_input, target_input = self._bootstrap_step(data, latents, next_parts)
            with th.no_grad():
                stale = (data.latents - latents).norm(dim=1) / (latents.norm(dim=1) + 1e-8)  # [B]

            # 3. SAC on the latent. The actor never trains the encoder; the critic only if asked.
            recalled = policy.recall_input(latents) if policy.reads_recall else None  # decoded once
            critic_latents = policy.critic_view(
                scale_gradient(latents, policy.critic_encoder_weight)
                if policy.critic_trains_encoder
                else latents.detach(),
                out.features,
                recalled,
            )
            actor_latents = policy.actor_input(latents.detach(), out.features, recalled)
            # What the critic reads of the same step for the actor's loss: detached, as the actor's input is.
            critic_of_actor = (
                actor_latents
                if policy.critic_input == policy.sac_input
                else policy.critic_view(latents.detach(), out.features, recalled)
            )
            if self.use_sde:
                self.actor.reset_noise()
            actions_pi, log_prob = self.actor.action_log_prob(actor_latents)
            log_prob = log_prob.reshape(-1, 1)
            ent_coef = self._entropy_step(log_prob, logs)
            target_q = self._td_target(data, next_input, target_input, ent_coef)
            critic_loss = sac_critic_loss(self.critic(critic_latents, data.actions), target_q)

            self._check_finite({**{f"aerr/{k}": v for k, v in terms.items()}, "train/critic_loss": critic_loss})
            policy.aerr_optimizer.zero_grad()
            self.critic.optimizer.zero_grad()
            (terms["loss"] + critic_loss).backward()
            policy.aerr_optimizer.step()
            self.critic.optimizer.step()

            min_q_pi = th.cat(self.critic(critic_of_actor, actions_pi), dim=1).min(dim=1, keepdim=True)[0]
            actor_loss = sac_actor_loss(log_prob, min_q_pi, ent_coef)
            self._check_finite({"train/actor_loss": actor_loss})
            self.actor.optimizer.zero_grad()
            actor_loss.backward()
            self.actor.optimizer.step()
            if gradient_step % self.target_update_interval == 0:
                self._update_targets()

            # 4. Refresh: the buffer gets the recomputed mu_t at t and mu_s at the bootstrap step s.
            self.replay_buffer.update_latents(data, latents.detach().cpu().numpy(), next_latents.cpu().numpy())

            # Logged values stay tensors until the end of train(): one host sync per call, not per value.
            for name, value in terms.items():
                logs[f"aerr/{name}"].append(value.detach())
            logs["aerr/staleness"].append(stale.mean())
            logs["aerr/latent_age"].append(data.latent_ages.float().mean())
            latent_norms = latents.detach().norm(dim=1)  # [B]
            logs["aerr/latent_norm"].append(latent_norms.mean())
            # The largest in the call (reduced_by_max): an unbounded latent that explodes on
            # a few rare states (docs/results/pomdp, section 13) hardly moves the mean.
            logs["aerr/latent_norm_max"].append(latent_norms.max())
            logs["aerr/posterior_std"].append(out.posterior.log_std.detach().exp().mean())
            logs["train/critic_loss"].append(critic_loss.detach())
            logs["train/actor_loss"].append(actor_loss.detach())
            logs["train/ent_coef"].append(ent_coef.detach().reshape(()))

        self._n_updates += gradient_steps
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self.logger.record("aerr/buffer_latent_age", self.replay_buffer.mean_latent_age())
        if policy.reward_warmup_steps > 0:
            self.logger.record("aerr/reward_weight", reward_weight)
        stacked = {name: th.stack(values).float() for name, values in logs.items()}
        reduced = th.stack(
            [values.max() if reduced_by_max(name) else values.mean() for name, values in stacked.items()]
        ).tolist()  # one sync
        for name, value in zip(stacked, reduced, strict=True):
            self.logger.record(name, value)

    def _representation_step(
        self, data: AERRReplayBufferSamples, batch_size: int, reward_weight: float
    ) -> tuple[AERRForward, dict[str, th.Tensor], dict[str, th.Tensor]]:
        """
        One time step of the recurrent CVAE on sampled steps: the posterior, the decoders and the
        loss terms (:func:`~sb3_aerr.common.losses.aerr_loss`). The contexts are replay data.

        :param data: the sampled steps
        :param batch_size: their number (the recall targets are the first ``recall_fraction`` of them)
        :param reward_weight: the reward term's weight now (after its warm-up)
        :return: the model's outputs, the loss terms (``"loss"`` their weighted sum) and the
            preprocessed ``O_{t+1}`` (which the bootstrap step reuses with one-step targets)
        """
        policy: AERRPolicy = self.policy
        aerr = policy.aerr
        weights = policy.loss_weights
        # The past-frame recall targets of the first n samples only (the batch is a random draw);
        # the buffer gives the frames, their lags and their mask together, or none of them.
        past_images, recall_lags, recall_steps, past_images_known = None, None, None, None
        if data.past_images is not None:
            assert data.past_image_lags is not None and data.past_image_steps is not None
            assert data.past_images_known is not None
            recall = slice(0, max(1, round(policy.recall_fraction * batch_size)))
            past_images = aerr.preprocess_images({key: value[recall] for key, value in data.past_images.items()})
            recall_lags, past_images_known = data.past_image_lags[recall], data.past_images_known[recall]
            if aerr.recall_chain != "none":
                recall_steps = data.past_image_steps[recall]
        out = aerr(
            data.observations,
            data.prev_actions,
            data.firsts,
            data.context,
            data.context_mask,
            recall_lags,
            actions=data.actions,
            recall_steps=recall_steps,
        )
        next_parts = aerr.preprocess(data.next_observations)
        terms = aerr_loss(
            out,
            data.prev_actions,
            data.firsts,
            data.context,
            data.context_known,
            policy.lags,
            policy.betas,
            obs_weight=weights["obs_loss_weight"],
            action_weight=weights["action_loss_weight"],
            first_weight=weights["first_loss_weight"],
            lag_weight=weights["lag_loss_weight"],
            obs_balance=policy.obs_balance,
            likelihood=policy.likelihood,  # type: ignore[arg-type]
            past_observations=data.past_observations,
            past_known=data.past_observations_known,
            obs_lags=aerr.obs_lags,
            recall_weight=weights["recall_loss_weight"],
            past_images=past_images,
            past_images_known=past_images_known,
            rewards=data.rewards,
            reward_weight=reward_weight,
            reward_variance_floor=policy.reward_variance_floor,
            next_observations=next_parts,
            predict_weight=weights["predict_loss_weight"],
        )
        return out, terms, next_parts

    def _bootstrap_step(
        self, data: AERRReplayBufferSamples, latents: th.Tensor, next_parts: dict[str, th.Tensor]
    ) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
        """
        The bootstrap step's latent ``mu_s = q(O_s, A_{s-1}, C_s)``, gradient-free, with ``C_s`` from
        stored latents except its lag ``k = m``, ``Z_t``, which is the fresh ``mu_t``.

        :param data: the sampled steps
        :param latents: the fresh ``mu_t``, [B, D]
        :param next_parts: the preprocessed ``O_{t+1}``
        :return: ``mu_s`` [B, D], the actor's input at ``s`` and the target critic's input at ``s``
            (through the target encoder, if there is one)
        """
        policy: AERRPolicy = self.policy
        aerr = policy.aerr
        with th.no_grad():
            fresh = data.bootstrap_fresh.unsqueeze(-1)  # [B, L, 1]
            next_context = fresh * latents.detach().unsqueeze(1) + (1 - fresh) * data.bootstrap_context  # [B, L, D]
            not_first = th.zeros_like(data.firsts)
            boot_parts = next_parts if self.n_steps == 1 else aerr.preprocess(data.bootstrap_observations)
            boot_parts = aerr.augment(boot_parts)  # shifted as O_t is (DrQ)
            next_features = aerr.extract_features(boot_parts)
            next_latents = aerr.posterior_from_features(
                next_features, data.bootstrap_prev_actions, not_first, next_context, data.bootstrap_context_mask
            ).mean
            next_recall = policy.recall_input(next_latents) if policy.reads_recall else None  # decoded once
            next_input = policy.actor_input(next_latents, next_features, next_recall)
            target_input = (
                policy.critic_view(next_latents, next_features, next_recall)
                if policy.target_encoder is None
                else policy.target_latents(
                    boot_parts, data.bootstrap_prev_actions, not_first, next_context, data.bootstrap_context_mask
                )
            )
        return next_latents, next_input, target_input

    def _entropy_step(self, log_prob: th.Tensor, logs: dict[str, list[th.Tensor]]) -> th.Tensor:
        """
        SB3's entropy-coefficient step (with ``ent_coef="auto"``), before the critic's.

        :param log_prob: ``log pi(a|z)`` of the actor's sampled actions, [B, 1]
        :param logs: the update's logged values, which get ``train/ent_coef_loss``
        :return: the coefficient ``alpha`` to use in this update (detached)
        """
        if self.ent_coef_optimizer is None or self.log_ent_coef is None:
            return self.ent_coef_tensor
        ent_coef = th.exp(self.log_ent_coef.detach())
        ent_coef_loss = -(self.log_ent_coef * (log_prob + float(self.target_entropy)).detach()).mean()
        logs["train/ent_coef_loss"].append(ent_coef_loss.detach())
        self.ent_coef_optimizer.zero_grad()
        ent_coef_loss.backward()
        self.ent_coef_optimizer.step()
        return ent_coef

    def _td_target(
        self, data: AERRReplayBufferSamples, next_input: th.Tensor, target_input: th.Tensor, ent_coef: th.Tensor
    ) -> th.Tensor:
        """
        SAC's soft TD target ``R_t^(m) + gamma^m (1 - d) (min_i Q'_i(s, a') - alpha log pi(a'|s))``, ``a' ~ pi(.|s)``,
        with the n-step return ``R_t^(m) = sum_{i<m} gamma^i R_{t+i}`` (``m = 1``: the reward ``R_t``).

        :param data: the sampled steps (the n-step returns, discounts and terminations)
        :param next_input: the actor's input at the bootstrap step ``s``
        :param target_input: the target critic's input at ``s``
        :param ent_coef: ``alpha``
        :return: the target, [B, 1], without gradient
        """
        with th.no_grad():
            next_actions, next_log_prob = self.actor.action_log_prob(next_input)
            next_q = th.cat(self.critic_target(target_input, next_actions), dim=1).min(dim=1, keepdim=True)[0]
            next_q = next_q - ent_coef * next_log_prob.reshape(-1, 1)
            return data.returns + (1 - data.bootstrap_dones) * data.discounts * next_q

    def _update_targets(self) -> None:
        """Polyak-average the target critic (and the target encoder, if any); copy running statistics, as SB3 does."""
        policy: AERRPolicy = self.policy
        polyak_update(self.critic.parameters(), self.critic_target.parameters(), self.tau)
        polyak_update(self.batch_norm_stats, self.batch_norm_stats_target, 1.0)
        if policy.target_encoder is not None:
            polyak_update(
                policy.online_encoder_parameters(), policy.target_encoder.parameters(), policy.target_encoder_tau
            )
            polyak_update(*self.encoder_stats, 1.0)

    def _refresh_run(self, rows: np.ndarray, env_indices: np.ndarray, length: int) -> None:
        """
        Re-encode the ``length`` stored steps before each sampled step, oldest first, and write each
        ``mu`` back, so that the sampled steps' contexts hold latents of the current encoder (the
        policy's ``refresh_run``). Gradient-free: each step reads the latents just written as replay data.
        """
        with eval_mode(self.policy.aerr):
            for back in range(length, 0, -1):
                run_rows, run_envs = self.replay_buffer.preceding_steps(rows, env_indices, back)
                if run_rows.size == 0:
                    continue
                self.replay_buffer.write_latents(run_rows, run_envs, self._encode_stored(run_rows, run_envs))

    def _sweep_latents(self, chunk_size: int = 1024) -> None:
        """
        Re-encode every stored step with the current encoder, in order of episode step, and write each
        ``mu`` back (the policy's ``refresh_sweep_every``). A step's context lies at smaller episode
        steps of its own episode, so it is written before the step reads it. Gradient-free.

        :param chunk_size: most steps encoded in one posterior pass
        """
        buffer = self.replay_buffer
        rows, envs, groups = buffer.steps_by_episode_step()  # [N], [N], one group per episode step
        with eval_mode(self.policy.aerr):
            for group in groups:
                for start in range(0, len(group), chunk_size):
                    chunk = group[start : start + chunk_size]
                    buffer.write_latents(rows[chunk], envs[chunk], self._encode_stored(rows[chunk], envs[chunk]))

    def _encode_stored(self, rows: np.ndarray, envs: np.ndarray) -> np.ndarray:
        """
        ``mu`` of stored steps with the current encoder, their contexts read from the buffer now. Gradient-free;
        the callers hold the encoder in eval mode (float32 convs, a custom trunk's running statistics left alone),
        as acting encodes.

        :param rows: buffer rows, [N]
        :param envs: env columns, [N]
        :return: the posterior means, [N, D]
        """
        aerr = self.policy.aerr
        inputs = self.replay_buffer.encoder_inputs(rows, envs, env=self._vec_normalize_env)
        with th.no_grad():
            features = aerr.extract_features(aerr.preprocess(inputs.observations))
            latents = aerr.posterior_mean_from_features(
                features, inputs.prev_actions, inputs.firsts, inputs.context, inputs.context_mask
            )  # mu [N, D]
        return latents.cpu().numpy()

    @staticmethod
    def _check_finite(terms: dict[str, th.Tensor]) -> None:
        """
        Stop training on a non-finite loss term, before the optimizers it feeds step and before the buffer is
        written (the entropy coefficient, updated first as in SB3, has stepped by the time the AERR and critic terms
        are checked, and those by the time the actor's is).
        """
        if bool(th.isfinite(th.stack([value.detach().float().reshape(()) for value in terms.values()])).all()):
            return  # one host sync for all the terms
        for name, value in terms.items():
            if not th.isfinite(value).all():
                raise FloatingPointError(
                    f"non-finite loss term {name}={value.item()}: training stopped, buffer untouched"
                )

    def learn(
        self: SelfSAC,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int = 4,
        tb_log_name: str = "SAC",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfSAC:
        if self.uses_aerr and self.learning_starts < self.n_envs and self.replay_buffer.size() == 0:
            # SB3 first trains once num_timesteps > learning_starts, which grows by n_envs a step.
            raise ValueError(
                f"learning_starts={self.learning_starts} with {self.n_envs} env(s) and an empty buffer: AERR-SAC "
                "trains on a step once its successor is stored, so the first update needs two steps of each env; "
                f"use learning_starts >= {self.n_envs}"
            )
        return super().learn(
            total_timesteps=total_timesteps,
            callback=callback,
            log_interval=log_interval,
            tb_log_name=tb_log_name,
            reset_num_timesteps=reset_num_timesteps,
            progress_bar=progress_bar,
        )
