"""Replay of contiguous windows for recurrent policies (R2D2, Kapturowski et al. 2019).

SB3's ``ReplayBuffer`` draws an independent environment and time for every sample, which destroys the
temporal order a recurrent network needs. :class:`SequenceReplayBuffer` keeps SB3's storage layout
(``(buffer_size, n_envs, ...)``, one column per environment) and adds, per transition, the recurrent
states the networks had *before* the step and whether the step began an episode. It samples windows of
``L`` consecutive steps of one environment that never cross the write position, so every window is a
piece of one recorded stream; windows may contain episode starts, where the networks reset their state.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np
import torch
from gymnasium import spaces
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.vec_env import VecNormalize

Tensor = torch.Tensor


def window_starts(
    position: int, full: bool, buffer_size: int, n_envs: int, length: int, batch_size: int, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """Random ``(start, env)`` pairs of windows of ``length`` steps that do not cross ``position``.

    The oldest entry of a full circular buffer sits at ``position``, so a window ``[s, s + length)`` is a
    contiguous piece of the recording when ``(s - position) mod buffer_size <= buffer_size - length``.
    """
    available = buffer_size if full else position
    if available < length:
        raise ValueError(f"the buffer holds {available} steps per environment, fewer than one window of {length}")
    offsets = rng.integers(0, available - length + 1, size=batch_size)
    starts = (offsets + position) % buffer_size if full else offsets
    return starts, rng.integers(0, n_envs, size=batch_size)


def gather_windows(array: np.ndarray, starts: np.ndarray, envs: np.ndarray, length: int) -> np.ndarray:
    """``array[(start + t) % size, env]`` for ``t < length``: ``(length, batch, ...)``."""
    times = (starts[None, :] + np.arange(length)[:, None]) % array.shape[0]
    return array[times, envs[None, :]]


class SequenceSamples(NamedTuple):
    """Windows of ``L`` steps for ``B`` sequences, time first.

    :param observations: ``(L, B, *obs_shape)``.
    :param actions: ``(L, B, action_dim)``.
    :param next_observations: ``(L, B, *obs_shape)``.
    :param dones: ``(L, B, 1)``, true terminations only (time limits are not terminations).
    :param rewards: ``(L, B, 1)``.
    :param episode_starts: ``(L, B)``, 1 where the step began an episode.
    :param actor_states: ``(B, hidden)``, the actor's stored state before the window's first step.
    :param critic_states: ``(B, hidden)``, the critic's stored state before the window's first step.
    """

    observations: Tensor
    actions: Tensor
    next_observations: Tensor
    dones: Tensor
    rewards: Tensor
    episode_starts: Tensor
    actor_states: Tensor
    critic_states: Tensor


class SequenceReplayBuffer(ReplayBuffer):
    """SB3 replay buffer that also stores recurrent states and samples windows (module docstring).

    Before each :meth:`add`, :meth:`set_recurrent_inputs` gives the states the actor and the critic had
    before the step, and the episode-start flags; the algorithm calls both.

    :param buffer_size: transitions over all environments (as in SB3).
    :param observation_space: of one environment.
    :param action_space: of one environment.
    :param device: torch device of the samples.
    :param n_envs: environments of the VecEnv.
    :param optimize_memory_usage: not supported (the window layout needs ``next_observations``).
    :param handle_timeout_termination: time limits are not terminations (SB3's default).
    :param hidden_size: width of the stored recurrent states.
    :param seed: seed of the window sampler.
    """

    def __init__(
        self,
        buffer_size: int,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        device: torch.device | str = "auto",
        n_envs: int = 1,
        optimize_memory_usage: bool = False,
        handle_timeout_termination: bool = True,
        hidden_size: int = 64,
        seed: int | None = None,
    ) -> None:
        if optimize_memory_usage:
            raise ValueError("SequenceReplayBuffer does not support optimize_memory_usage")
        super().__init__(buffer_size, observation_space, action_space, device, n_envs, False, handle_timeout_termination)
        self.hidden_size = hidden_size
        self.actor_states = np.zeros((self.buffer_size, self.n_envs, hidden_size), dtype=np.float32)
        self.critic_states = np.zeros((self.buffer_size, self.n_envs, hidden_size), dtype=np.float32)
        self.episode_starts = np.zeros((self.buffer_size, self.n_envs), dtype=np.float32)
        self.rng = np.random.default_rng(seed)
        self._pending: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None

    def set_recurrent_inputs(self, actor_states: np.ndarray, critic_states: np.ndarray, episode_starts: np.ndarray) -> None:
        """The states ``(n_envs, hidden)`` before the step about to be added, and its episode starts ``(n_envs,)``."""
        self._pending = (np.asarray(actor_states), np.asarray(critic_states), np.asarray(episode_starts))

    def add(
        self,
        obs: np.ndarray,
        next_obs: np.ndarray,
        action: np.ndarray,
        reward: np.ndarray,
        done: np.ndarray,
        infos: list[dict[str, Any]],
    ) -> None:
        if self._pending is None:
            raise RuntimeError("set_recurrent_inputs() must be called before each add()")
        self.actor_states[self.pos], self.critic_states[self.pos], self.episode_starts[self.pos] = self._pending
        self._pending = None
        super().add(obs, next_obs, action, reward, done, infos)

    def sample_sequences(self, batch_size: int, length: int, env: VecNormalize | None = None) -> SequenceSamples:
        """``batch_size`` windows of ``length`` consecutive steps, each from one environment."""
        starts, envs = window_starts(self.pos, self.full, self.buffer_size, self.n_envs, length, batch_size, self.rng)

        def window(array: np.ndarray) -> np.ndarray:
            return gather_windows(array, starts, envs, length)

        dones = window(self.dones) * (1 - window(self.timeouts))
        data = (
            self._normalize_obs(window(self.observations), env),
            window(self.actions),
            self._normalize_obs(window(self.next_observations), env),
            dones[..., None],
            self._normalize_reward(window(self.rewards)[..., None], env),
            window(self.episode_starts),
            self.actor_states[starts, envs],
            self.critic_states[starts, envs],
        )
        return SequenceSamples(*(self.to_torch(item) for item in data))


__all__ = ["SequenceReplayBuffer", "SequenceSamples", "gather_windows", "window_starts"]
