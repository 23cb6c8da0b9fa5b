import math

import numpy as np
import pytest
import torch

from sb3_convection.envs.actuation import (
    WallActuation,
    cap_amplitude,
    constrain_actions,
    segment_profile_matrix,
    smoothed_profile,
    zero_mean,
)


@pytest.fixture
def actions() -> torch.Tensor:
    return torch.from_numpy(np.random.default_rng(0).uniform(-1, 1, (64, 10)))


def test_zero_mean_removes_the_mean(actions):
    assert zero_mean(actions).mean(-1).abs().max() < 1e-15


def test_cap_scales_proportionally_only_above_the_cap():
    small = torch.tensor([[0.5, -0.5, 0.2, -0.2]], dtype=torch.float64)
    assert torch.equal(cap_amplitude(small, 0.75), small)
    large = torch.tensor([[1.5, -1.0, 0.3, -0.8]], dtype=torch.float64)
    capped = cap_amplitude(large, 0.75)
    assert capped.abs().max().item() == pytest.approx(0.75, abs=1e-15)
    assert torch.allclose(capped / large, torch.full_like(large, 0.5))


def test_constrained_actions_are_clipped_zero_mean_and_capped(actions):
    constrained = constrain_actions(3 * actions, cap=0.75)
    assert constrained.mean(-1).abs().max() < 1e-15
    assert constrained.abs().amax(-1).max() <= 0.75 + 1e-15
    # clipping happens first: scaling actions beyond [-1, 1] changes nothing further
    assert torch.allclose(constrain_actions(100 * actions.sign()), constrain_actions(actions.sign()))


@pytest.mark.parametrize(("n_columns", "n_segments"), [(96, 10), (48, 10), (96, 5), (64, 7)])
def test_profile_matrix_is_a_partition_of_unity_conserving_segment_areas(n_columns, n_segments):
    matrix = segment_profile_matrix(n_columns, n_segments)
    assert torch.allclose(matrix.sum(1), torch.ones(n_columns, dtype=torch.float64), atol=1e-14)
    assert torch.allclose(matrix.sum(0), torch.full((n_segments,), n_columns / n_segments, dtype=torch.float64), atol=1e-12)
    assert matrix.min() >= -1e-12  # round-off of differenced antiderivatives


def test_zero_net_heat_to_round_off(actions):
    actuation = WallActuation(96, 10)
    profile = actuation(actions)
    assert profile.mean(-1).abs().max() < 1e-15
    assert profile.abs().max() <= 0.75 + 1e-12


def test_constant_action_gives_no_perturbation():
    actuation = WallActuation(96, 10)
    for value in (-1.0, 0.3, 1.0):
        assert actuation(torch.full((1, 10), value, dtype=torch.float64)).abs().max() < 1e-15


def test_scale_multiplies_the_profile(actions):
    assert torch.allclose(WallActuation(96, 10, scale=0.2)(actions), 0.2 * WallActuation(96, 10)(actions))


def test_smoothed_profile_is_continuous_with_periodic_wrap():
    values = torch.tensor([0.75, -0.75, 0.5, -0.5, 0.0, 0.25, -0.25, 0.1, -0.1, 0.0], dtype=torch.float64)
    length = 2 * math.pi
    for n_points in (10_000, 100_000):
        x = torch.linspace(0.0, length, n_points + 1, dtype=torch.float64)
        profile = smoothed_profile(values, x, length)
        largest_jump = profile.diff().abs().max().item()
        # a continuous profile's increments shrink with the spacing; a step's would stay 1.5
        assert largest_jump < 1.6 * (1.5 / (0.1 * length / 10)) * (length / n_points)
        assert profile[0].item() == pytest.approx(profile[-1].item(), abs=1e-12)  # the wrap at x = Lx
    # away from the boundaries the profile is the segment's value
    centres = (torch.arange(10, dtype=torch.float64) + 0.5) * length / 10
    assert torch.allclose(smoothed_profile(values, centres, length), values)


def test_cell_averages_match_the_continuous_profile():
    values = torch.from_numpy(np.random.default_rng(1).uniform(-0.75, 0.75, 10))
    n_columns, fine = 96, 2000
    x = (torch.arange(n_columns * fine, dtype=torch.float64) + 0.5) * 2 * math.pi / (n_columns * fine)
    averaged = smoothed_profile(values, x).view(n_columns, fine).mean(-1)
    assert torch.allclose(segment_profile_matrix(n_columns, 10) @ values, averaged, atol=1e-6)


def test_bad_parameters_are_rejected():
    with pytest.raises(ValueError, match="smoothing_fraction"):
        segment_profile_matrix(96, 10, smoothing_fraction=1.0)
    with pytest.raises(ValueError, match="amplitude_cap"):
        WallActuation(96, 10, amplitude_cap=0.0)
