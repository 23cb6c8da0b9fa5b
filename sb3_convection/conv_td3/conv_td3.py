"""ConvTD3: SB3's TD3 with convolutional and GRU-recurrent policies and auxiliary action losses.

Differences from SB3's ``TD3`` (paper, sections 3.1 and 3.3-3.6):

* the actor's objective adds the weighted action losses of :mod:`sb3_convection.common.action_losses`
  (zero mean, spatial and temporal smoothness, energy), each logged as ``train/<name>_loss``; for
  feed-forward policies the temporal pair is the policy's action on a transition's observation and on its
  next observation, for recurrent ones consecutive actions of a window; with ``preactivation_coef`` (not the
  paper's) a loss on the values before the actor's tanh as well, and ``train/saturated_fraction`` logs the
  share of the actor's outputs beyond ±0.99 in its updates;
* gradients of actor and critic are clipped to ``max_grad_norm`` (0.75 in the paper);
* with a recurrent policy (``CnnGruPolicy``, ``MlpGruPolicy``) the GRU states of actor and critic are
  carried through collection, the random warm-up included, reset only at episode starts and stored with
  every transition (:class:`~sb3_convection.common.buffers.SequenceReplayBuffer`). Each update samples
  windows of ``sequence_length`` steps of one environment that never cross the buffer's write position;
  the networks start from the stored states and reset at episode starts inside the window; the first
  ``burn_in`` steps only warm the states up, without gradient and without loss (R2D2). The target actor
  and critic run over the same window from the same stored states, then one step further on each next
  observation, so target actions come from the target actor's own recurrent state, not a zero state.
"""

from __future__ import annotations

from collections import defaultdict
from typing import Any, ClassVar, TypeVar

import numpy as np
import torch
import torch.nn.functional as F
from stable_baselines3 import TD3
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.noise import ActionNoise
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv, Schedule
from stable_baselines3.common.utils import polyak_update
from torch import nn
from torch.profiler import record_function

from sb3_convection.common.action_losses import SATURATED, ActionPenalties, recorded_preactivations, squashing_layer
from sb3_convection.common.buffers import SequenceReplayBuffer
from sb3_convection.common.recurrent.collection import RecurrentCollectionMixin
from sb3_convection.common.recurrent.windows import burn_in_actor, temporal_pair_mask, window_features
from sb3_convection.conv_td3.policies import CnnGruPolicy, CnnPolicy, MlpGruPolicy, MlpPolicy

Tensor = torch.Tensor
SelfConvTD3 = TypeVar("SelfConvTD3", bound="ConvTD3")


class ConvTD3(RecurrentCollectionMixin, TD3):
    """Twin Delayed DDPG for flow control (module docstring); SB3's ``TD3`` API and arguments, and:

    :param n_steps: n-step returns, as SB3's ``TD3`` (feed-forward policies only). SB3's ``NStepReplayBuffer``
        returns only the observation the return bootstraps from, so the temporal-smoothness pair then spans the
        steps summed (up to ``n_steps``), not one step; MADDPG's agent-block buffer keeps the one-step pair.

    :param zero_mean_coef: weight of the zero-mean action loss (paper: 2.0).
    :param spatial_smoothness_coef: weight of the spatial smoothness loss (paper: 0.02).
    :param temporal_smoothness_coef: weight of the temporal smoothness loss (paper: 0.025).
    :param energy_coef: weight of the action energy loss (paper: 0.1).
    :param periodic_smoothness: include the wrap-around neighbours (last and first segment) in the spatial loss.
    :param preactivation_coef: weight of the loss ``<z^2>`` on the actor's values before its tanh
        (:mod:`sb3_convection.common.action_losses`). Not the paper's; off (0) by default. It keeps the actor's
        outputs off saturation, where the critic's gradient and the energy loss's vanish.
    :param max_grad_norm: gradient clipping of actor and critic (paper: 0.75); ``None`` disables it.
    :param sequence_length: window length ``L`` of recurrent updates (paper: 16).
    :param burn_in: steps at the start of each window without gradient (paper: 4).
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {
        "MlpPolicy": MlpPolicy,
        "CnnPolicy": CnnPolicy,
        "CnnGruPolicy": CnnGruPolicy,
        "MlpGruPolicy": MlpGruPolicy,
    }

    def __init__(
        self,
        policy: str | type[BasePolicy],
        env: GymEnv | str,
        learning_rate: float | Schedule = 1e-3,
        buffer_size: int = 1_000_000,
        learning_starts: int = 100,
        batch_size: int = 64,
        tau: float = 0.005,
        gamma: float = 0.99,
        train_freq: int | tuple[int, str] = 1,
        gradient_steps: int = 1,
        action_noise: ActionNoise | None = None,
        replay_buffer_class: type[ReplayBuffer] | None = None,
        replay_buffer_kwargs: dict[str, Any] | None = None,
        optimize_memory_usage: bool = False,
        n_steps: int = 1,
        policy_delay: int = 2,
        target_policy_noise: float = 0.2,
        target_noise_clip: float = 0.5,
        zero_mean_coef: float = 2.0,
        spatial_smoothness_coef: float = 0.02,
        temporal_smoothness_coef: float = 0.025,
        energy_coef: float = 0.1,
        periodic_smoothness: bool = True,
        preactivation_coef: float = 0.0,
        max_grad_norm: float | None = 0.75,
        sequence_length: int = 16,
        burn_in: int = 4,
        stats_window_size: int = 100,
        tensorboard_log: str | None = None,
        policy_kwargs: dict[str, Any] | None = None,
        verbose: int = 0,
        seed: int | None = None,
        device: torch.device | str = "auto",
        _init_setup_model: bool = True,
    ) -> None:
        super().__init__(
            policy,
            env,
            learning_rate=learning_rate,
            buffer_size=buffer_size,
            learning_starts=learning_starts,
            batch_size=batch_size,
            tau=tau,
            gamma=gamma,
            train_freq=train_freq,
            gradient_steps=gradient_steps,
            action_noise=action_noise,
            replay_buffer_class=replay_buffer_class,
            replay_buffer_kwargs=replay_buffer_kwargs,
            optimize_memory_usage=optimize_memory_usage,
            n_steps=n_steps,
            policy_delay=policy_delay,
            target_policy_noise=target_policy_noise,
            target_noise_clip=target_noise_clip,
            stats_window_size=stats_window_size,
            tensorboard_log=tensorboard_log,
            policy_kwargs=policy_kwargs,
            verbose=verbose,
            seed=seed,
            device=device,
            _init_setup_model=False,
        )
        self.action_penalties = ActionPenalties(
            zero_mean_coef,
            spatial_smoothness_coef,
            temporal_smoothness_coef,
            energy_coef,
            periodic_smoothness,
            preactivation_coef,
        )
        self.max_grad_norm = max_grad_norm
        self.sequence_length = sequence_length
        self.burn_in = burn_in
        if _init_setup_model:
            self._setup_model()

    def _setup_model(self) -> None:
        if self.recurrent:
            if self.n_steps > 1:
                raise ValueError(
                    f"n_steps={self.n_steps}: n-step returns are for feed-forward policies; "
                    "recurrent windows use one-step targets"
                )
            if not 0 <= self.burn_in < self.sequence_length:
                raise ValueError(f"burn_in must be in [0, sequence_length), got {self.burn_in} and {self.sequence_length}")
            if self.replay_buffer_class is None:
                self.replay_buffer_class = SequenceReplayBuffer
            if not issubclass(self.replay_buffer_class, SequenceReplayBuffer):
                raise ValueError(f"recurrent policies need a SequenceReplayBuffer, got {self.replay_buffer_class.__name__}")
            hidden_size = self.policy_kwargs.get("hidden_size", 64)
            self.replay_buffer_kwargs = {"hidden_size": hidden_size, "seed": self.seed, **self.replay_buffer_kwargs}
            per_env = self.buffer_size // self.n_envs
            if per_env < self.sequence_length:
                raise ValueError(f"buffer_size / n_envs = {per_env} steps cannot hold one window of {self.sequence_length}")
            if self.learning_starts < self.sequence_length * self.n_envs:
                raise ValueError(
                    f"learning_starts={self.learning_starts} must be at least sequence_length * n_envs = "
                    f"{self.sequence_length * self.n_envs}, so that every update finds whole windows"
                )
        super()._setup_model()
        if self._penalises_preactivations:
            squashing_layer(self.actor)  # fails here, not at the first update, for an actor without a tanh head
        self._reset_recurrent_states()

    # ----------------------------------------------------------------------------------------------
    # updates
    def _optimize(self, module: nn.Module, loss: Tensor) -> None:
        module.optimizer.zero_grad()
        loss.backward()
        if self.max_grad_norm is not None:
            nn.utils.clip_grad_norm_(module.parameters(), self.max_grad_norm)
        module.optimizer.step()

    @property
    def _penalises_preactivations(self) -> bool:
        return self.action_penalties.preactivation > 0

    @property
    def _shares_encoder(self) -> bool:
        """A recurrent policy whose actor reads the critic's encoder (``share_features_extractor``)."""
        return self.recurrent and self.policy.share_features_extractor

    def _update_targets(self) -> None:
        polyak_update(self.critic.parameters(), self.critic_target.parameters(), self.tau)
        if self._shares_encoder:  # the shared encoder moved with the critic's parameters
            polyak_update(self.actor.own_parameters(), self.actor_target.own_parameters(), self.tau)
        else:
            polyak_update(self.actor.parameters(), self.actor_target.parameters(), self.tau)
        polyak_update(self.critic_batch_norm_stats, self.critic_batch_norm_stats_target, 1.0)
        polyak_update(self.actor_batch_norm_stats, self.actor_batch_norm_stats_target, 1.0)

    def _smoothed_target_actions(self, actions: Tensor) -> Tensor:
        noise = torch.randn_like(actions) * self.target_policy_noise
        return (actions + noise.clamp(-self.target_noise_clip, self.target_noise_clip)).clamp(-1, 1)

    def train(self, gradient_steps: int, batch_size: int = 64) -> None:
        self.policy.set_training_mode(True)
        self._update_learning_rate([self.actor.optimizer, self.critic.optimizer])
        logs: dict[str, list[float]] = defaultdict(list)
        update = self._train_on_windows if self.recurrent else self._train_on_transitions
        for _ in range(gradient_steps):
            self._n_updates += 1
            for name, value in update(batch_size, self._n_updates % self.policy_delay == 0).items():
                logs[name].append(value)
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        for name, values in logs.items():
            self.logger.record(f"train/{name}", float(np.mean(values)))

    def _actor_loss(
        self,
        q_values: Tensor,
        actions: Tensor,
        previous_actions: Tensor,
        mask: Tensor | None = None,
        preactivations: list[Tensor] | None = None,
    ) -> tuple[Tensor, dict[str, float]]:
        penalty, parts = self.action_penalties(actions, previous_actions, mask, preactivations)
        objective = -q_values.mean()
        logs = {"actor_loss": float(objective.detach()), **{f"{name}_loss": value for name, value in parts.items()}}
        logs["saturated_fraction"] = float((actions.detach().abs() > SATURATED).float().mean())
        return objective + penalty, logs

    def _train_on_transitions(self, batch_size: int, update_actor: bool) -> dict[str, float]:
        data = self.replay_buffer.sample(batch_size, env=self._vec_normalize_env)
        discounts = data.discounts if data.discounts is not None else self.gamma
        with torch.no_grad(), record_function("update/targets"):
            next_actions = self._smoothed_target_actions(self.actor_target(data.next_observations))
            next_q = torch.cat(self.critic_target(data.next_observations, next_actions), dim=1).amin(dim=1, keepdim=True)
            target_q = data.rewards + (1 - data.dones) * discounts * next_q
        with record_function("update/critic"):
            critic_loss = sum(F.mse_loss(q, target_q) for q in self.critic(data.observations, data.actions))
            self._optimize(self.critic, critic_loss)
        logs = {"critic_loss": float(critic_loss.detach())}
        if update_actor:
            with record_function("update/actor"):
                # one forward for both: the action on the next observation is the temporal-smoothness partner
                with recorded_preactivations(self.actor, self._penalises_preactivations) as preactivations:
                    both = self.actor(torch.cat((data.observations, data.next_observations)))
                actions, next_policy_actions = both.chunk(2)
                # SB3's q1_forward keeps the gradient through the critic's own trunk, a backward pass whose
                # gradients the actor's optimizer never reads and the critic's next step zeroes
                with torch.no_grad():
                    critic_features = self.critic.extract_features(data.observations, self.critic.features_extractor)
                q_values = self.critic.q_networks[0](torch.cat((critic_features, actions), dim=1))
                loss, actor_logs = self._actor_loss(q_values, actions, next_policy_actions, None, preactivations)
                self._optimize(self.actor, loss)
            self._update_targets()
            logs.update(actor_logs)
        return logs

    def _train_on_windows(self, batch_size: int, update_actor: bool) -> dict[str, float]:
        data = self.replay_buffer.sample_sequences(batch_size, self.sequence_length, env=self._vec_normalize_env)
        observations, starts, burn, shared = data.observations, data.episode_starts, self.burn_in, self._shares_encoder
        with torch.no_grad(), record_function("update/targets"):
            # the targets run over the window from the stored states, then one step further on each next
            # observation from the state after the step it follows
            if shared:  # one encoder for the target pair
                critic_features, next_critic_features = window_features(self.critic_target, data)
                actor_features, next_actor_features = critic_features, next_critic_features
            else:
                actor_features, next_actor_features = window_features(self.actor_target, data)
            target_actor_states = self.actor_target.core(actor_features, data.actor_states, starts)
            next_actor_states = self.actor_target.core.step(
                next_actor_features.flatten(0, 1), target_actor_states.flatten(0, 1)
            )
            next_actions = self._smoothed_target_actions(self.actor_target.mu(next_actor_states))
            if not shared:
                critic_features, next_critic_features = window_features(self.critic_target, data)
            target_critic_states = self.critic_target.core(critic_features, data.critic_states, starts)
            next_critic_states = self.critic_target.core.step(
                next_critic_features.flatten(0, 1), target_critic_states.flatten(0, 1)
            )
            next_q = torch.cat(self.critic_target(next_critic_states, next_actions), dim=1).amin(dim=1, keepdim=True)
            target_q = data.rewards[burn:] + (1 - data.dones[burn:]) * self.gamma * next_q.view_as(data.rewards)[burn:]
        with record_function("update/critic"):
            critic_start = data.critic_states
            burn_features = None
            if burn:
                with torch.no_grad():
                    burn_features = self.critic.encode(observations[:burn])
                    critic_start = self.critic.core(burn_features, critic_start, starts[:burn])[-1]
            features = self.critic.encode(observations[burn:])
            critic_states = self.critic.core(features, critic_start, starts[burn:])
            critic_loss = sum(F.mse_loss(q, target_q) for q in self.critic(critic_states, data.actions[burn:]))
            self._optimize(self.critic, critic_loss)
        logs = {"critic_loss": float(critic_loss.detach())}
        if update_actor:
            with record_function("update/actor"):
                # a shared encoder's features of the window, from before the critic's step, serve the actor
                window = None
                if shared:
                    window = features.detach() if burn_features is None else torch.cat((burn_features, features.detach()))
                actor_start, previous = burn_in_actor(self.actor, observations, data.actor_states, starts, burn, window)
                with recorded_preactivations(self.actor, self._penalises_preactivations) as preactivations:
                    if shared:
                        actions, _ = self.actor.act_on_features(window[burn:], actor_start, starts[burn:])
                    else:
                        actions, _ = self.actor.forward_sequence(observations[burn:], actor_start, starts[burn:])
                previous_actions = torch.cat((previous[None], actions[:-1]))
                mask = temporal_pair_mask(starts, burn)
                # the critic's states of the window from before its step: the actor's objective reads the
                # heads as updated, on the states the critic loss was computed on
                q_values = self.critic.q1_forward(critic_states.detach(), actions)
                loss, actor_logs = self._actor_loss(q_values, actions, previous_actions, mask, preactivations)
                self._optimize(self.actor, loss)
            self._update_targets()
            logs.update(actor_logs)
        return logs

    def learn(
        self: SelfConvTD3,
        total_timesteps: int,
        callback: Any = None,
        log_interval: int = 4,
        tb_log_name: str = "ConvTD3",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfConvTD3:
        return super().learn(
            total_timesteps=total_timesteps,
            callback=callback,
            log_interval=log_interval,
            tb_log_name=tb_log_name,
            reset_num_timesteps=reset_num_timesteps,
            progress_bar=progress_bar,
        )
