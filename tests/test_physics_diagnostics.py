"""Each diagnostic pinned on a case with a known answer."""

import math

import pytest
import torch

from sb3_convection.physics.baseline import load_baseline
from sb3_convection.physics.config import RBCConfig
from sb3_convection.physics.diagnostics import (
    HALF_HEIGHT,
    kinetic_energy,
    local_nusselt,
    nusselt,
    nusselt_bottom,
    nusselt_depth,
    nusselt_top,
    nusselt_volume,
    roll_count,
    segment_weights,
    wall_nusselt_profiles,
)
from sb3_convection.physics.grid import cell_centres_x, cell_centres_y
from sb3_convection.physics.initial_conditions import conduction_state
from sb3_convection.physics.solver import BoussinesqSolver


def test_segment_weights_are_exact_overlaps():
    weights = segment_weights(96, 10)
    torch.testing.assert_close(weights.sum(-1), torch.ones(10, dtype=torch.float64))
    # 9.6 columns a segment: the first segment holds columns 0-8 whole and 60 % of column 9
    assert weights[0, :9].tolist() == pytest.approx([1 / 9.6] * 9)
    assert weights[0, 9].item() == pytest.approx(0.6 / 9.6)
    assert weights[1, 9].item() == pytest.approx(0.4 / 9.6)


def test_local_nusselt_of_conduction_and_of_a_heated_segment():
    config = RBCConfig()
    state = conduction_state(config)
    torch.testing.assert_close(local_nusselt(state, config, 10), torch.full((1, 10), 0.5, dtype=torch.float64))
    # heating only the bottom wall under segment 0 raises its bottom Nu alone
    state.bottom_temperature[0, :9] += 0.1
    local = local_nusselt(state, config, 10, wall="bottom")
    expected_rise = 0.1 / (0.5 * config.dy) / config.delta_t * 9 / 9.6
    assert local[0, 0].item() == pytest.approx(0.5 + expected_rise)
    assert local[0, 1:].tolist() == pytest.approx([0.5] * 9)
    with pytest.raises(ValueError, match="wall must be"):
        local_nusselt(state, config, 10, wall="side")


def test_paper_nusselt_uses_the_actuated_wall_temperature():
    config = RBCConfig()
    state = conduction_state(config)
    state.bottom_temperature += 0.2 * torch.sin(cell_centres_x(config))  # zero mean
    bottom, _ = wall_nusselt_profiles(state, config)
    assert not torch.allclose(bottom, torch.full_like(bottom, 0.5))
    assert nusselt(state, config).item() == pytest.approx(0.5, abs=1e-12)


def test_wall_and_volume_nusselt_numbers_of_conduction():
    config = RBCConfig()
    state = conduction_state(config, 2)
    for function in (nusselt, nusselt_bottom, nusselt_top, nusselt_volume):
        assert function(state, config).tolist() == pytest.approx([0.5, 0.5], abs=1e-12)
    assert nusselt_depth(state, config).tolist() == pytest.approx([1.0, 1.0], abs=1e-12)
    # a bottom wall 0.1 hotter: the bottom gradient over half a cell rises, the top one is unchanged
    state.bottom_temperature[1] += 0.1
    assert nusselt_bottom(state, config)[1].item() == pytest.approx(0.5 + 0.1 / (0.5 * config.dy))
    assert nusselt_top(state, config)[1].item() == pytest.approx(0.5)


def _heat_and_moment(state, config: RBCConfig) -> tuple[float, float]:
    """The stored heat ``<T>`` and its first moment ``<y T>`` (volume means), from the temperature field alone."""
    temperature = state.temperature
    y = cell_centres_y(config)[:, None]
    return temperature.mean((-2, -1)).item(), (y * temperature).mean((-2, -1)).item()


def test_the_volume_nusselt_number_is_the_wall_one_in_a_steady_state_and_not_in_a_transient():
    config = RBCConfig()
    steady = load_baseline(config)
    wall = nusselt(steady, config).item()
    assert nusselt_bottom(steady, config).item() == pytest.approx(wall, rel=1e-7)
    assert nusselt_top(steady, config).item() == pytest.approx(wall, rel=1e-7)
    assert nusselt_volume(steady, config).item() == pytest.approx(wall, rel=1e-7)
    solver = BoussinesqSolver(config, 1, dtype=torch.float64, state=steady)
    solver.set_bottom_temperature(config.t_bottom + 0.5 * torch.sin(cell_centres_x(config)))
    h = 0.01  # the rates of change from the fields a step h either side of t = 1
    solver.advance(1.0 - h)
    before = _heat_and_moment(solver.state, config)
    solver.advance(h)  # the heat stored in the fluid changes: the three differ
    bottom, top, volume = (f(solver.state, config).item() for f in (nusselt_bottom, nusselt_top, nusselt_volume))
    solver.advance(h)
    after = _heat_and_moment(solver.state, config)
    heat_rate, moment_rate = ((later - earlier) / (2 * h) for earlier, later in zip(before, after, strict=True))
    assert abs(bottom - top) > 1e-3 and min(bottom, top) < volume < max(bottom, top)
    # what the walls let in and out is what the fluid stores: d<T>/dt ly = J_bottom - J_top
    scale = HALF_HEIGHT / (config.kappa * config.delta_t)  # a flux in Nusselt units
    assert bottom - top == pytest.approx(scale * config.ly * heat_rate, rel=1e-3)
    # and the volume mean of the flux J is the walls' mean plus the rate of change of the moment <y T>
    # (-<y dJ/dy> summed by parts), so it is not (bottom + top) / 2, nor any other mean of the walls
    assert volume - (bottom + top) / 2 == pytest.approx(scale * moment_rate, rel=1e-2)
    assert abs(scale * moment_rate) > 5e-4


def test_kinetic_energy_of_a_uniform_stream():
    config = RBCConfig(nx=16, ny=8)
    state = conduction_state(config)
    state.u += 2.0
    assert kinetic_energy(state).item() == pytest.approx(2.0)


def test_roll_count():
    config = RBCConfig()
    assert roll_count(load_baseline(config)).tolist() == [4]
    state = conduction_state(config, 2)
    assert roll_count(state).tolist() == [0, 0]
    x = cell_centres_x(config)
    state.v[0, config.ny // 2] = torch.sin(3 * x + 0.1)  # three periods: six rolls
    state.v[1, config.ny // 2] = torch.cos(x) + 0.01 * torch.sin(40 * x)  # noise near zero is not a roll
    assert roll_count(state).tolist() == [6, 2]
    assert math.isclose(float(x[0]), config.dx / 2)
