"""ConvTD3: SB3's TD3 with convolutional and GRU-recurrent policies and auxiliary action losses.

Differences from SB3's ``TD3`` (paper, sections 3.1 and 3.3-3.6):

* the actor's objective adds the weighted action losses of :mod:`sb3_convection.common.action_losses`
  (zero mean, spatial and temporal smoothness, energy), each logged as ``train/<name>_loss``; for
  feed-forward policies the temporal pair is the policy's action on a transition's observation and on its
  next observation, for recurrent ones consecutive actions of a window;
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
from gymnasium import spaces
from stable_baselines3 import TD3
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.noise import ActionNoise
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv, Schedule
from stable_baselines3.common.utils import obs_as_tensor, polyak_update
from torch import nn
from torch.profiler import record_function

from sb3_convection.common.action_losses import ActionPenalties
from sb3_convection.common.buffers import SequenceReplayBuffer, SequenceSamples
from sb3_convection.conv_td3.policies import (
    CnnGruPolicy,
    CnnPolicy,
    MlpGruPolicy,
    MlpPolicy,
    RecurrentActor,
    RecurrentCritic,
    RecurrentTD3Policy,
)

Tensor = torch.Tensor
SelfConvTD3 = TypeVar("SelfConvTD3", bound="ConvTD3")


class ConvTD3(TD3):
    """Twin Delayed DDPG for flow control (module docstring); SB3's ``TD3`` API and arguments, and:

    :param zero_mean_coef: weight of the zero-mean action loss (paper: 2.0).
    :param spatial_smoothness_coef: weight of the spatial smoothness loss (paper: 0.02).
    :param temporal_smoothness_coef: weight of the temporal smoothness loss (paper: 0.025).
    :param energy_coef: weight of the action energy loss (paper: 0.1).
    :param periodic_smoothness: include the wrap-around neighbours (last and first segment) in the spatial loss.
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
        policy_delay: int = 2,
        target_policy_noise: float = 0.2,
        target_noise_clip: float = 0.5,
        zero_mean_coef: float = 2.0,
        spatial_smoothness_coef: float = 0.02,
        temporal_smoothness_coef: float = 0.025,
        energy_coef: float = 0.1,
        periodic_smoothness: bool = True,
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
            zero_mean_coef, spatial_smoothness_coef, temporal_smoothness_coef, energy_coef, periodic_smoothness
        )
        self.max_grad_norm = max_grad_norm
        self.sequence_length = sequence_length
        self.burn_in = burn_in
        if _init_setup_model:
            self._setup_model()

    @property
    def recurrent(self) -> bool:
        return issubclass(self.policy_class, RecurrentTD3Policy)

    def _setup_model(self) -> None:
        if self.recurrent:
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
        if self.recurrent:
            self._reset_recurrent_states()

    def _reset_recurrent_states(self) -> None:
        hidden = (self.n_envs, self.policy.hidden_size)
        self._actor_hidden = np.zeros(hidden, dtype=np.float32)
        self._critic_hidden = np.zeros(hidden, dtype=np.float32)
        self._last_episode_starts = np.ones(self.n_envs, dtype=np.float32)

    def _setup_learn(
        self,
        total_timesteps: int,
        callback: Any = None,
        reset_num_timesteps: bool = True,
        tb_log_name: str = "run",
        progress_bar: bool = False,
    ) -> tuple[int, Any]:
        resets_env = reset_num_timesteps or self._last_obs is None  # the condition under which SB3 resets the env
        result = super()._setup_learn(total_timesteps, callback, reset_num_timesteps, tb_log_name, progress_bar)
        if self.recurrent and resets_env:
            self._reset_recurrent_states()
        return result

    # ----------------------------------------------------------------------------------------------
    # collection
    def _sample_action(
        self, learning_starts: int, action_noise: ActionNoise | None = None, n_envs: int = 1
    ) -> tuple[np.ndarray, np.ndarray]:
        if not self.recurrent:
            return super()._sample_action(learning_starts, action_noise, n_envs)
        assert self._last_obs is not None and isinstance(self.action_space, spaces.Box)
        observations = obs_as_tensor(self._last_obs, self.device)
        keep = torch.as_tensor(1.0 - self._last_episode_starts, device=self.device)[:, None]
        actor_in = torch.as_tensor(self._actor_hidden, device=self.device) * keep
        critic_in = torch.as_tensor(self._critic_hidden, device=self.device) * keep
        self.policy.set_training_mode(False)
        with torch.no_grad():
            policy_actions, actor_out = self.actor(observations, actor_in)
            critic_out = self.critic.encode_step(observations, critic_in)
        self.replay_buffer.set_recurrent_inputs(actor_in.cpu().numpy(), critic_in.cpu().numpy(), self._last_episode_starts)
        self._actor_hidden, self._critic_hidden = actor_out.cpu().numpy(), critic_out.cpu().numpy()
        if self.num_timesteps < learning_starts:
            # random warm-up actions, but the states above still followed the observations
            scaled = self.policy.scale_action(np.array([self.action_space.sample() for _ in range(n_envs)]))
        else:
            scaled = policy_actions.cpu().numpy()
        if action_noise is not None:
            scaled = np.clip(scaled + action_noise(), -1, 1)
        return self.policy.unscale_action(scaled), scaled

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
        if self.recurrent:
            self._last_episode_starts = np.asarray(dones, dtype=np.float32)

    # ----------------------------------------------------------------------------------------------
    # updates
    def _optimize(self, module: nn.Module, loss: Tensor) -> None:
        module.optimizer.zero_grad()
        loss.backward()
        if self.max_grad_norm is not None:
            nn.utils.clip_grad_norm_(module.parameters(), self.max_grad_norm)
        module.optimizer.step()

    def _update_targets(self) -> None:
        polyak_update(self.critic.parameters(), self.critic_target.parameters(), self.tau)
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
        self, q_values: Tensor, actions: Tensor, previous_actions: Tensor, mask: Tensor | None = None
    ) -> tuple[Tensor, dict[str, float]]:
        penalty, parts = self.action_penalties(actions, previous_actions, mask)
        objective = -q_values.mean()
        logs = {"actor_loss": float(objective.detach()), **{f"{name}_loss": value for name, value in parts.items()}}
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
                actions, next_policy_actions = self.actor(torch.cat((data.observations, data.next_observations))).chunk(2)
                loss, actor_logs = self._actor_loss(
                    self.critic.q1_forward(data.observations, actions), actions, next_policy_actions
                )
                self._optimize(self.actor, loss)
            self._update_targets()
            logs.update(actor_logs)
        return logs

    @staticmethod
    def _window_features(network: RecurrentActor | RecurrentCritic, data: SequenceSamples) -> tuple[Tensor, Tensor]:
        """Features of a window's observations and of its next observations, ``(L, B, F)`` each.

        A next observation is the following step's observation unless an episode ended in between, so
        only the window's last step and those episode ends go through the extractor again (the
        convolutions are most of an update's cost).
        """
        features = network.encode(data.observations)
        fresh = torch.zeros_like(data.episode_starts, dtype=torch.bool)
        fresh[-1] = True
        fresh[:-1] = data.episode_starts[1:] > 0
        next_features = torch.empty_like(features)
        next_features[:-1] = features[1:]
        next_features[fresh] = network.encode(data.next_observations[fresh])
        return features, next_features

    def _train_on_windows(self, batch_size: int, update_actor: bool) -> dict[str, float]:
        data = self.replay_buffer.sample_sequences(batch_size, self.sequence_length, env=self._vec_normalize_env)
        observations, starts, burn = data.observations, data.episode_starts, self.burn_in
        with torch.no_grad(), record_function("update/targets"):
            # the targets run over the window from the stored states, then one step further on each next
            # observation from the state after the step it follows
            actor_features, next_actor_features = self._window_features(self.actor_target, data)
            target_actor_states = self.actor_target.core(actor_features, data.actor_states, starts)
            next_actor_states = self.actor_target.core.step(
                next_actor_features.flatten(0, 1), target_actor_states.flatten(0, 1)
            )
            next_actions = self._smoothed_target_actions(self.actor_target.mu(next_actor_states))
            critic_features, next_critic_features = self._window_features(self.critic_target, data)
            target_critic_states = self.critic_target.core(critic_features, data.critic_states, starts)
            next_critic_states = self.critic_target.core.step(
                next_critic_features.flatten(0, 1), target_critic_states.flatten(0, 1)
            )
            next_q = torch.cat(self.critic_target(next_critic_states, next_actions), dim=1).amin(dim=1, keepdim=True)
            target_q = data.rewards[burn:] + (1 - data.dones[burn:]) * self.gamma * next_q.view_as(data.rewards)[burn:]
        with record_function("update/critic"):
            critic_start = data.critic_states
            if burn:
                with torch.no_grad():
                    critic_start = self.critic.encode_sequence(observations[:burn], critic_start, starts[:burn])[-1]
            critic_states = self.critic.encode_sequence(observations[burn:], critic_start, starts[burn:])
            critic_loss = sum(F.mse_loss(q, target_q) for q in self.critic(critic_states, data.actions[burn:]))
            self._optimize(self.critic, critic_loss)
        logs = {"critic_loss": float(critic_loss.detach())}
        if update_actor:
            with record_function("update/actor"):
                actor_start, previous = data.actor_states, torch.zeros_like(data.actions[0])
                if burn:
                    with torch.no_grad():
                        burn_actions, burn_states = self.actor.forward_sequence(
                            observations[:burn], actor_start, starts[:burn]
                        )
                    actor_start, previous = burn_states[-1], burn_actions[-1]
                actions, _ = self.actor.forward_sequence(observations[burn:], actor_start, starts[burn:])
                previous_actions = torch.cat((previous[None], actions[:-1]))
                # a pair is valid unless its step begins an episode (and, without burn-in, the window's first step)
                mask = 1.0 - starts[burn:]
                if not burn:
                    mask = torch.cat((torch.zeros_like(mask[:1]), mask[1:]))
                # the critic's states of the window from before its step: the actor's objective reads the
                # heads as updated, on the states the critic loss was computed on
                q_values = self.critic.q1_forward(critic_states.detach(), actions)
                loss, actor_logs = self._actor_loss(q_values, actions, previous_actions, mask)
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
        return super().learn(total_timesteps, callback, log_interval, tb_log_name, reset_num_timesteps, progress_bar)
