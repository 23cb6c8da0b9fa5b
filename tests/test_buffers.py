import numpy as np
import pytest
import torch
from gymnasium import spaces

from sb3_convection.common.buffers import (
    AgentBlockReplayBuffer,
    AgentBlockSequenceReplayBuffer,
    SequenceReplayBuffer,
    window_starts,
)


def filled_buffer(size: int = 20, n_envs: int = 3, steps: int = 27, episode_length: int = 7) -> SequenceReplayBuffer:
    """Observations encode (time, env) so that samples can be traced back."""
    buffer = SequenceReplayBuffer(
        size * n_envs, spaces.Box(-np.inf, np.inf, (2,)), spaces.Box(-1, 1, (1,)), "cpu", n_envs, hidden_size=4, seed=0
    )
    for t in range(steps):
        obs = np.stack([[t, env] for env in range(n_envs)]).astype(np.float32)
        starts = np.full(n_envs, float(t % episode_length == 0))
        buffer.set_recurrent_inputs(np.full((n_envs, 4), t, np.float32), np.full((n_envs, 4), -t, np.float32), starts)
        done = np.full(n_envs, (t + 1) % episode_length == 0)
        buffer.add(
            obs,
            obs + np.array([0.5, 0.0], np.float32),
            np.zeros((n_envs, 1)),
            np.full(n_envs, t, np.float32),
            done,
            [{}] * n_envs,
        )
    return buffer


def test_windows_are_contiguous_single_env_and_never_cross_the_write_position():
    buffer = filled_buffer()  # full and wrapped: write position 7, oldest stored time 7
    assert buffer.full and buffer.pos == 7
    samples = buffer.sample_sequences(500, 6)
    times, envs = samples.observations[..., 0], samples.observations[..., 1]
    assert samples.observations.shape == (6, 500, 2)
    assert torch.all(times.diff(dim=0) == 1)  # consecutive recorded steps, no jump over the write position
    assert torch.all(envs == envs[0])  # one environment per window
    assert times.min() >= 7 and times.max() <= 26  # only stored times
    assert torch.equal(samples.actor_states[:, 0], times[0]) and torch.equal(samples.critic_states[:, 0], -times[0])
    assert torch.equal(samples.episode_starts, (times % 7 == 0).float())
    assert torch.equal(samples.rewards[..., 0], times)
    assert torch.equal(samples.next_observations[..., 0], times + 0.5)


def test_window_sampling_before_the_buffer_is_full():
    starts, envs = window_starts(10, False, 50, 2, 4, 1000, np.random.default_rng(0))
    assert starts.min() >= 0 and starts.max() <= 6 and set(envs.tolist()) == {0, 1}
    with pytest.raises(ValueError, match="fewer than one window"):
        window_starts(3, False, 50, 2, 4, 1, np.random.default_rng(0))


def test_add_needs_the_recurrent_inputs():
    buffer = SequenceReplayBuffer(10, spaces.Box(-1, 1, (2,)), spaces.Box(-1, 1, (1,)), "cpu", 1, hidden_size=4)
    with pytest.raises(RuntimeError, match="set_recurrent_inputs"):
        buffer.add(np.zeros((1, 2)), np.zeros((1, 2)), np.zeros((1, 1)), np.zeros(1), np.zeros(1), [{}])


def fill_blocks(buffer, steps: int, episode_length: int = 5) -> None:
    """Observations encode (time, flow, agent) and global states (time, flow), so samples can be traced back."""
    n_flows, n_agents = buffer.n_flows, buffer.n_agents
    for t in range(steps):
        flows, agents = np.divmod(np.arange(n_flows * n_agents), n_agents)
        obs = np.stack([np.full(n_flows * n_agents, t), flows, agents], axis=1).astype(np.float32)
        states = np.stack([np.full(n_flows, t), np.arange(n_flows)], axis=1).astype(np.float32)
        buffer.set_global_states(states, states + 0.5)
        if isinstance(buffer, AgentBlockSequenceReplayBuffer):
            starts = np.full(n_flows * n_agents, float(t % episode_length == 0))
            hidden = obs[:, :1] * 10 + obs[:, 2:] + np.zeros((1, buffer.hidden_size), np.float32)
            buffer.set_recurrent_inputs(hidden, np.zeros((n_flows * n_agents, 0), np.float32), starts)
        done = np.full(n_flows * n_agents, (t + 1) % episode_length == 0)
        buffer.add(obs, obs + 0.5, obs[:, 2:] / 10, obs[:, 0] + obs[:, 2] / 100, done, [{}] * len(done))


def test_every_sampled_block_holds_the_agents_of_one_flow_and_step():
    observation_space, action_space = spaces.Box(-np.inf, np.inf, (3,)), spaces.Box(-1, 1, (1,))
    state_space = spaces.Box(-np.inf, np.inf, (2,))
    buffer = AgentBlockReplayBuffer(
        20 * 12, observation_space, action_space, "cpu", n_envs=12, n_agents=4, state_space=state_space, seed=0
    )
    fill_blocks(buffer, 27)  # full and wrapped
    data = buffer.sample_blocks(400)
    assert data.observations.shape == (400, 4, 3) and data.states.shape == (400, 2) and data.rewards.shape == (400, 4)
    times, flows, agents = data.observations.unbind(-1)
    assert torch.all(times == times[:, :1]) and torch.all(flows == flows[:, :1])  # one flow, one step per block
    assert torch.equal(agents, torch.arange(4.0).expand(400, 4))  # all agents, in order
    assert torch.equal(data.states, data.observations[:, 0, :2]) and torch.equal(data.next_states, data.states + 0.5)
    assert torch.equal(data.actions[..., 0], agents / 10) and torch.allclose(data.rewards, times + agents / 100)
    assert torch.equal(data.next_observations, data.observations + 0.5)
    assert set(times.unique().tolist()) == set(range(7, 27)) and set(flows.unique().tolist()) == {0, 1, 2}
    with pytest.raises(RuntimeError, match="set_global_states"):
        buffer.add(np.zeros((12, 3)), np.zeros((12, 3)), np.zeros((12, 1)), np.zeros(12), np.zeros(12), [{}] * 12)
    with pytest.raises(ValueError, match="whole blocks"):
        AgentBlockReplayBuffer(100, observation_space, action_space, "cpu", n_envs=10, n_agents=4, state_space=state_space)


def test_n_step_blocks_sum_each_agents_rewards_to_the_episode_end_and_the_newest_step():
    observation_space, action_space = spaces.Box(-np.inf, np.inf, (3,)), spaces.Box(-1, 1, (1,))
    buffer = AgentBlockReplayBuffer(
        20 * 6,
        observation_space,
        action_space,
        "cpu",
        6,
        n_agents=3,
        state_space=spaces.Box(-1, 1, (2,)),
        seed=0,
        n_steps=3,
        gamma=0.5,
    )
    fill_blocks(buffer, 27)  # full and wrapped: steps 7-26 stored, episodes end after t = 9, 14, ...
    data = buffer.sample_blocks(600)
    times, flows, agents = data.observations.unbind(-1)
    start = times[:, 0]
    assert torch.all(times == start[:, None]) and torch.all(flows == flows[:, :1])  # blocks of one flow and step
    assert set(start.unique().tolist()) == set(range(7, 27))  # every stored step starts a sum, the newest too
    summed = torch.minimum(torch.minimum(torch.full_like(start, 3), 5 - start % 5), 27 - start)
    expected = sum((0.5**k) * (start[:, None] + k + agents / 100) * (k < summed[:, None]) for k in range(3))
    assert torch.allclose(data.rewards, expected)
    assert torch.equal(data.discounts[:, 0], 0.5**summed)
    last = start + summed - 1
    assert torch.equal(data.next_observations[..., 0], last[:, None].expand(-1, 3) + 0.5)
    assert torch.equal(data.next_states[:, 0], last + 0.5) and torch.equal(data.states[:, 0], start)
    assert torch.equal(data.dones, ((last + 1) % 5 == 0).float()[:, None].expand(-1, 3))  # terminations, not the cut
    assert torch.equal(data.following_observations, data.observations + 0.5)
    one_step = AgentBlockReplayBuffer(
        20 * 6, observation_space, action_space, "cpu", 6, n_agents=3, state_space=spaces.Box(-1, 1, (2,)), seed=0
    )
    fill_blocks(one_step, 27)
    assert one_step.sample_blocks(5).discounts is None
    with pytest.raises(ValueError, match="n_steps"):
        AgentBlockReplayBuffer(
            120, observation_space, action_space, "cpu", 6, n_agents=3, state_space=spaces.Box(-1, 1, (2,)), n_steps=0
        )


def test_recurrent_buffer_samples_windows_of_whole_blocks():
    observation_space, action_space = spaces.Box(-np.inf, np.inf, (3,)), spaces.Box(-1, 1, (1,))
    buffer = AgentBlockSequenceReplayBuffer(
        20 * 6, observation_space, action_space, "cpu", 6, hidden_size=4, n_agents=3, state_space=spaces.Box(-1, 1, (2,))
    )
    fill_blocks(buffer, 27)
    data = buffer.sample_block_windows(300, 6)
    assert data.observations.shape == (6, 300, 3, 3) and data.actor_states.shape == (300, 3, 4)
    times, flows, agents = data.observations.unbind(-1)
    assert torch.all(times.diff(dim=0) == 1)  # consecutive steps, never across the write position (7)
    assert times.min() >= 7 and times.max() <= 26
    assert torch.all(flows == flows[:1, :, :1]) and torch.equal(agents, torch.arange(3.0).expand(6, 300, 3))
    assert torch.equal(data.states, data.observations[:, :, 0, :2])
    assert torch.equal(data.episode_starts, (times % 5 == 0).float())
    assert torch.equal(data.actor_states[..., 0], times[0] * 10 + agents[0])  # each agent's state at the window start
    assert buffer.critic_states.shape[-1] == 0  # the centralised critic is feed-forward
