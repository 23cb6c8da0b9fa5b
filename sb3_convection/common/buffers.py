"""Replay of contiguous windows for recurrent policies (R2D2, Kapturowski et al. 2019).

SB3's ``ReplayBuffer`` draws an independent environment and time for every sample, which destroys the
temporal order a recurrent network needs. :class:`SequenceReplayBuffer` keeps SB3's storage layout
(``(buffer_size, n_envs, ...)``, one column per environment) and adds, per transition, the recurrent
states the networks had *before* the step and whether the step began an episode. It samples windows of
``L`` consecutive steps of one environment that never cross the write position, so every window is a
piece of one recorded stream; windows may contain episode starts, where the networks reset their state.

Multi-agent replay (MADDPG). A multi-agent VecEnv has one row per agent, row ``i`` being agent ``i % N`` of
flow ``i // N``, so SB3's layout already stores each flow's ``N`` agents side by side at every step.
:class:`AgentBlockReplayBuffer` adds the flow's global state before and after each step and samples whole
*agent blocks*: all ``N`` agents of one flow at one time step, which a centralised critic needs (its
input is the state and the joint action). :class:`AgentBlockSequenceReplayBuffer` is the recurrent
variant: it stores the actors' GRU states as :class:`SequenceReplayBuffer` does and samples windows of
whole blocks, ``L`` consecutive steps of all ``N`` agents of one flow.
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


class AgentBlockSamples(NamedTuple):
    """``B`` agent blocks of ``N`` agents; every field has a leading ``(L,)`` when sampled as windows.

    :param observations: ``(B, N, *obs_shape)``, agent ``j``'s observation in column ``j``.
    :param actions: ``(B, N, 1)``.
    :param next_observations: ``(B, N, *obs_shape)``; with n-step returns, where the return is bootstrapped.
    :param dones: ``(B, N)``, true terminations only (time limits are not terminations); with n-step returns,
        at the bootstrap step.
    :param rewards: ``(B, N)``, each agent's own reward; with n-step returns, its discounted sum over the steps.
    :param states: ``(B, *state_shape)``, the flow's global state before the step.
    :param next_states: ``(B, *state_shape)``, after the step (the terminal state where the episode ended);
        with n-step returns, where the return is bootstrapped.
    :param episode_starts: ``(L, B, N)`` for windows, 1 where the step began an episode; ``None`` otherwise.
    :param actor_states: ``(B, N, hidden)`` for windows, each actor's stored state before the window's
        first step; ``None`` otherwise.
    :param discounts: ``(B, 1)`` with n-step returns, the bootstrap's discount ``gamma ** m`` after the ``m``
        steps summed (fewer than ``n`` where the episode or the recording ended); ``None`` otherwise.
    :param following_observations: ``(B, N, *obs_shape)`` with n-step returns, the observations one step
        after ``observations`` (the temporal-smoothness partner); ``None`` otherwise (``next_observations``).
    """

    observations: Tensor
    actions: Tensor
    next_observations: Tensor
    dones: Tensor
    rewards: Tensor
    states: Tensor
    next_states: Tensor
    episode_starts: Tensor | None = None
    actor_states: Tensor | None = None
    discounts: Tensor | None = None
    following_observations: Tensor | None = None


class AgentBlockStorage:
    """Global states per flow and block gathering, mixed into an SB3 ``ReplayBuffer`` (module docstring).

    Before each ``add``, :meth:`set_global_states` gives the flows' global states before and after the
    step; the algorithm calls both.
    """

    # provided by the ReplayBuffer it is mixed into
    buffer_size: int
    n_envs: int
    pos: int
    full: bool
    observations: np.ndarray
    next_observations: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    dones: np.ndarray
    timeouts: np.ndarray

    def _setup_agent_blocks(self, n_agents: int, state_space: spaces.Box) -> None:
        if n_agents < 1 or self.n_envs % n_agents:
            raise ValueError(f"{self.n_envs} VecEnv rows are not whole blocks of n_agents={n_agents}")
        self.n_agents = n_agents
        self.n_flows = self.n_envs // n_agents
        shape = (self.buffer_size, self.n_flows, *state_space.shape)
        self.states = np.zeros(shape, dtype=state_space.dtype)
        self.next_states = np.zeros(shape, dtype=state_space.dtype)
        self._pending_states: tuple[np.ndarray, np.ndarray] | None = None

    def set_global_states(self, states: np.ndarray, next_states: np.ndarray) -> None:
        """The flows' global states ``(n_flows, *state_shape)`` before and after the step about to be added."""
        self._pending_states = (np.asarray(states), np.asarray(next_states))

    def add(
        self,
        obs: np.ndarray,
        next_obs: np.ndarray,
        action: np.ndarray,
        reward: np.ndarray,
        done: np.ndarray,
        infos: list[dict[str, Any]],
    ) -> None:
        if self._pending_states is None:
            raise RuntimeError("set_global_states() must be called before each add()")
        self.states[self.pos], self.next_states[self.pos] = self._pending_states
        self._pending_states = None
        super().add(obs, next_obs, action, reward, done, infos)  # type: ignore[misc]

    def _by_flow(self, array: np.ndarray) -> np.ndarray:
        """A row-indexed array ``(buffer_size, n_envs, ...)`` viewed as ``(buffer_size, n_flows, N, ...)``."""
        return array.reshape(self.buffer_size, self.n_flows, self.n_agents, *array.shape[2:])

    def _block_windows(
        self, batch_size: int, length: int, rng: np.random.Generator, env: VecNormalize | None
    ) -> tuple[np.ndarray, np.ndarray, dict[str, np.ndarray]]:
        """Window starts, flows and the windows ``(length, B, ...)`` of the fields every block sample has."""
        assert isinstance(self, ReplayBuffer)
        starts, flows = window_starts(self.pos, self.full, self.buffer_size, self.n_flows, length, batch_size, rng)

        def blocks(array: np.ndarray) -> np.ndarray:
            return gather_windows(self._by_flow(array), starts, flows, length)

        fields = {
            "observations": blocks(self.observations),
            "actions": blocks(self.actions),
            "next_observations": blocks(self.next_observations),
            "dones": blocks(self.dones) * (1 - blocks(self.timeouts)),
            "rewards": self._normalize_reward(blocks(self.rewards), env),
            "states": gather_windows(self.states, starts, flows, length),
            "next_states": gather_windows(self.next_states, starts, flows, length),
        }
        return starts, flows, fields

    def _to_samples(self, fields: dict[str, np.ndarray], env: VecNormalize | None) -> AgentBlockSamples:
        assert isinstance(self, ReplayBuffer)
        for name in ("observations", "next_observations", "following_observations"):
            if name in fields:
                fields[name] = self._normalize_obs(fields[name], env)
        return AgentBlockSamples(**{name: self.to_torch(value) for name, value in fields.items()})


class AgentBlockReplayBuffer(AgentBlockStorage, ReplayBuffer):
    """SB3 replay buffer over a multi-agent VecEnv that samples whole agent blocks (module docstring).

    :param buffer_size: transitions over all VecEnv rows (agents), as in SB3; each flow keeps
        ``buffer_size // n_envs`` steps.
    :param observation_space: of one agent.
    :param action_space: of one agent.
    :param device: torch device of the samples.
    :param n_envs: VecEnv rows, ``n_flows * n_agents``.
    :param optimize_memory_usage: not supported (blocks need ``next_observations``).
    :param handle_timeout_termination: time limits are not terminations (SB3's default).
    :param n_agents: agents per flow.
    :param state_space: the space of one flow's global state.
    :param seed: seed of the block sampler.
    :param n_steps: n-step returns when above 1 (the arguments of SB3's ``NStepReplayBuffer``).
    :param gamma: their discount, the algorithm's.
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
        *,
        n_agents: int,
        state_space: spaces.Box,
        seed: int | None = None,
        n_steps: int = 1,
        gamma: float = 0.99,
    ) -> None:
        if optimize_memory_usage:
            raise ValueError("AgentBlockReplayBuffer does not support optimize_memory_usage")
        if n_steps < 1:
            raise ValueError(f"n_steps must be at least 1, got {n_steps}")
        super().__init__(buffer_size, observation_space, action_space, device, n_envs, False, handle_timeout_termination)
        self._setup_agent_blocks(n_agents, state_space)
        self.rng = np.random.default_rng(seed)
        self.n_steps, self.gamma = n_steps, gamma

    def sample_blocks(self, batch_size: int, env: VecNormalize | None = None) -> AgentBlockSamples:
        """``batch_size`` agent blocks, each all ``N`` agents of one flow at one stored step.

        With ``n_steps > 1`` (as SB3's ``NStepReplayBuffer``) a block's rewards are each agent's discounted sum
        over up to ``n_steps`` steps from it, and ``next_observations``, ``next_states`` and ``dones`` are those of
        the last step summed. The sum stops at the step that ends the flow's episode (a termination or a time
        limit) and at the newest stored step, so it never runs into another episode or into the oldest entries
        of a full buffer; ``discounts`` is ``gamma`` to the number of steps summed.
        """
        starts, flows, windows = self._block_windows(batch_size, 1, self.rng, env)
        fields = {name: value[0] for name, value in windows.items()}
        if self.n_steps > 1:
            fields["following_observations"] = fields["next_observations"]
            fields.update(self._n_step_fields(starts, flows, env))
        return self._to_samples(fields, env)

    def _n_step_fields(self, starts: np.ndarray, flows: np.ndarray, env: VecNormalize | None) -> dict[str, np.ndarray]:
        """The fields an n-step sum replaces in the blocks at ``starts`` of ``flows`` (:meth:`sample_blocks`)."""
        offsets = np.arange(self.n_steps)
        times = (starts[None, :] + offsets[:, None]) % self.buffer_size  # (n, B)

        def at(array: np.ndarray, steps: np.ndarray) -> np.ndarray:
            return self._by_flow(array)[steps, flows]

        dones, timeouts = at(self.dones, times), at(self.timeouts, times)  # (n, B, N)
        ends = np.logical_or(dones, timeouts)[..., 0]  # a flow's agents end together
        ends |= offsets[:, None] >= (self.pos - 1 - starts) % self.buffer_size  # the newest stored step
        ends[-1] = True
        last = ends.argmax(axis=0)  # the first step that closes the sum
        weights = (self.gamma ** offsets[:, None]) * (offsets[:, None] <= last)
        rewards = self._normalize_reward(at(self.rewards, times), env)
        columns = np.arange(len(starts))
        last_times = times[last, columns]
        return {
            "next_observations": at(self.next_observations, last_times),
            "dones": (dones * (1 - timeouts))[last, columns],
            "rewards": (rewards * weights[..., None]).sum(axis=0).astype(np.float32),
            "next_states": self.next_states[last_times, flows],
            "discounts": (self.gamma ** (last + 1.0))[:, None].astype(np.float32),
        }


class AgentBlockSequenceReplayBuffer(AgentBlockStorage, SequenceReplayBuffer):
    """:class:`SequenceReplayBuffer` over a multi-agent VecEnv that samples windows of whole agent blocks.

    It stores every actor's GRU state before each step (``set_recurrent_inputs``). The centralised critic
    is feed-forward on the global state, so its stored state is empty: pass ``critic_states`` of width 0.

    :param buffer_size: transitions over all VecEnv rows (agents), as in SB3.
    :param observation_space: of one agent.
    :param action_space: of one agent.
    :param device: torch device of the samples.
    :param n_envs: VecEnv rows, ``n_flows * n_agents``.
    :param optimize_memory_usage: not supported.
    :param handle_timeout_termination: time limits are not terminations (SB3's default).
    :param hidden_size: width of the actors' stored GRU states.
    :param seed: seed of the window sampler.
    :param n_agents: agents per flow.
    :param state_space: the space of one flow's global state.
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
        *,
        n_agents: int,
        state_space: spaces.Box,
    ) -> None:
        super().__init__(
            buffer_size,
            observation_space,
            action_space,
            device,
            n_envs,
            optimize_memory_usage,
            handle_timeout_termination,
            hidden_size,
            seed,
        )
        self.critic_states = np.zeros((self.buffer_size, self.n_envs, 0), dtype=np.float32)
        self._setup_agent_blocks(n_agents, state_space)

    def sample_block_windows(self, batch_size: int, length: int, env: VecNormalize | None = None) -> AgentBlockSamples:
        """``batch_size`` windows of ``length`` consecutive steps of all ``N`` agents of one flow."""
        starts, flows, fields = self._block_windows(batch_size, length, self.rng, env)
        fields["episode_starts"] = gather_windows(self._by_flow(self.episode_starts), starts, flows, length)
        fields["actor_states"] = self._by_flow(self.actor_states)[starts, flows]
        return self._to_samples(fields, env)


__all__ = [
    "AgentBlockReplayBuffer",
    "AgentBlockSamples",
    "AgentBlockSequenceReplayBuffer",
    "AgentBlockStorage",
    "SequenceReplayBuffer",
    "SequenceSamples",
    "gather_windows",
    "window_starts",
]
