import numpy as np
import pytest
import torch
from gymnasium import spaces

from sb3_convection.common.buffers import SequenceReplayBuffer, window_starts
from sb3_convection.common.torch_layers import GruCore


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


def test_gru_core_resets_at_episode_starts_inside_a_window():
    torch.manual_seed(0)
    core = GruCore(3, 5)
    features = torch.randn(6, 2, 3)
    hidden = torch.randn(2, 5)
    starts = torch.zeros(6, 2)
    starts[3, 1] = 1.0
    outputs = core(features, hidden, starts)
    fresh = core(features[3:, 1:], torch.zeros(1, 5), torch.zeros(3, 1))
    assert torch.allclose(outputs[3:, 1:], fresh, atol=1e-6)
    uninterrupted = core(features[:, :1], hidden[:1], torch.zeros(6, 1))
    assert torch.allclose(outputs[:, :1], uninterrupted, atol=1e-6)
    stepped = core.step(features[0], hidden)
    assert torch.allclose(stepped, outputs[0], atol=1e-6)
