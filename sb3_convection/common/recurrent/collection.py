"""Collection with a recurrent policy: the GRU states carried through an off-policy algorithm's rollouts.

SB3's off-policy collection is feed-forward; this mixin (placed before SB3's algorithm class) makes it
carry the actor's state, and the critic's where the critic is recurrent, through collection, the random
warm-up included (the states follow the observations whatever acts). States are reset at episode starts
and whenever SB3 resets the environments, and stored with every transition
(:meth:`~sb3_convection.common.buffers.SequenceReplayBuffer.set_recurrent_inputs`), so that an update's
window starts from the states its first step was collected with. They are not saved with the model: a
loaded model starts from reset environments, as SB3's ``RecurrentPPO`` does with its LSTM states.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from gymnasium import spaces
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.noise import ActionNoise
from stable_baselines3.common.utils import obs_as_tensor

from sb3_convection.common.internals.sb3 import setup_learn_resets_env
from sb3_convection.common.recurrent.policies import RecurrentCritic, RecurrentTD3Policy

RECURRENT_STATE_ATTRIBUTES = ("_actor_hidden", "_critic_hidden", "_recurrent_episode_starts")


class RecurrentCollectionMixin:
    """Carries recurrent states through an SB3 off-policy algorithm's collection (module docstring).

    A no-op unless the policy is a :class:`RecurrentTD3Policy`. The algorithm calls
    :meth:`_reset_recurrent_states` at the end of its ``_setup_model``; :meth:`_on_environment_reset` is
    the hook for whatever else must follow a reset of the environments.
    """

    # provided by SB3's OffPolicyAlgorithm
    policy: Any
    policy_class: type
    actor: Any
    critic: Any
    replay_buffer: Any
    action_space: spaces.Space
    device: torch.device
    n_envs: int
    num_timesteps: int
    _last_obs: Any

    @property
    def recurrent(self) -> bool:
        """Whether the policy is recurrent."""
        return issubclass(self.policy_class, RecurrentTD3Policy)

    @property
    def _carries_critic_state(self) -> bool:
        # a feed-forward critic (MADDPG's centralised one) has a state of width 0
        return isinstance(self.critic, RecurrentCritic)

    def _reset_recurrent_states(self) -> None:
        if not self.recurrent:
            return
        width = self.policy.hidden_size
        self._actor_hidden = np.zeros((self.n_envs, width), dtype=np.float32)
        self._critic_hidden = np.zeros((self.n_envs, width if self._carries_critic_state else 0), dtype=np.float32)
        self._recurrent_episode_starts = np.ones(self.n_envs, dtype=np.float32)

    def _on_environment_reset(self) -> None:
        """Called by ``_setup_learn`` when SB3 has reset the environments."""
        self._reset_recurrent_states()

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), *RECURRENT_STATE_ATTRIBUTES]  # type: ignore[misc]

    def _setup_learn(
        self,
        total_timesteps: int,
        callback: Any = None,
        reset_num_timesteps: bool = True,
        tb_log_name: str = "run",
        progress_bar: bool = False,
    ) -> tuple[int, Any]:
        resets_env = setup_learn_resets_env(self, reset_num_timesteps)
        result = super()._setup_learn(total_timesteps, callback, reset_num_timesteps, tb_log_name, progress_bar)  # type: ignore[misc]
        if resets_env:
            self._on_environment_reset()
        return result

    def _sample_action(
        self, learning_starts: int, action_noise: ActionNoise | None = None, n_envs: int = 1
    ) -> tuple[np.ndarray, np.ndarray]:
        if not self.recurrent:
            return super()._sample_action(learning_starts, action_noise, n_envs)  # type: ignore[misc]
        assert self._last_obs is not None and isinstance(self.action_space, spaces.Box)
        observations = obs_as_tensor(self._last_obs, self.device)
        keep = torch.as_tensor(1.0 - self._recurrent_episode_starts, device=self.device)[:, None]
        actor_in = torch.as_tensor(self._actor_hidden, device=self.device) * keep
        critic_in = torch.as_tensor(self._critic_hidden, device=self.device) * keep
        self.policy.set_training_mode(False)
        with torch.no_grad():
            policy_actions, actor_out = self.actor(observations, actor_in)
            critic_out = self.critic.encode_step(observations, critic_in) if self._carries_critic_state else critic_in
        self.replay_buffer.set_recurrent_inputs(
            actor_in.cpu().numpy(), critic_in.cpu().numpy(), self._recurrent_episode_starts
        )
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
        super()._store_transition(replay_buffer, buffer_action, new_obs, reward, dones, infos)  # type: ignore[misc]
        if self.recurrent:
            self._recurrent_episode_starts = np.asarray(dones, dtype=np.float32)


__all__ = ["RECURRENT_STATE_ATTRIBUTES", "RecurrentCollectionMixin"]
