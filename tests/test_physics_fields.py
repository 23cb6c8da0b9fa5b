"""Users' own initial fields and walls: the grid coordinates and FlowState.from_fields."""

import math

import pytest
import torch

from sb3_convection.physics import (
    BoussinesqSolver,
    FlowState,
    RBCConfig,
    cell_centres_x,
    cell_centres_y,
    face_positions_x,
    face_positions_y,
    max_divergence,
    nusselt,
)
from sb3_convection.physics.initial_conditions import conduction_state, perturbed_conduction_state


def test_grid_coordinates(small_config):
    config = small_config
    assert cell_centres_x(config)[0].item() == pytest.approx(config.dx / 2)
    assert cell_centres_y(config)[0].item() == pytest.approx(-config.ly / 2 + config.dy / 2)
    assert face_positions_x(config)[:2].tolist() == pytest.approx([0.0, config.dx])
    walls = face_positions_y(config)
    assert len(walls) == config.ny + 1 and walls[0].item() == -1.0 and walls[-1].item() == pytest.approx(1.0)
    # the centres are midway between the faces
    torch.testing.assert_close(cell_centres_y(config), 0.5 * (walls[1:] + walls[:-1]))


def test_callables_are_evaluated_at_each_fields_own_positions(small_config):
    config = small_config
    state = FlowState.from_fields(
        config,
        T=lambda x, y: 1.5 - 0.5 * y + 0.1 * torch.cos(x),
        u=lambda x, y: torch.sin(x) * torch.cos(math.pi * y / 2),
        v=lambda x, y: 1.0 + x * y,  # non-zero at the walls: set to zero there
        bottom_temperature=lambda x: 2.0 + 0.3 * torch.sin(x),
    )
    xc, yc, xf, yf = cell_centres_x(config), cell_centres_y(config), face_positions_x(config), face_positions_y(config)
    torch.testing.assert_close(state.temperature[0], 1.5 - 0.5 * yc[:, None] + 0.1 * torch.cos(xc)[None, :])
    torch.testing.assert_close(state.u[0], torch.sin(xf)[None, :] * torch.cos(math.pi * yc / 2)[:, None])
    torch.testing.assert_close(state.v[0, 1:-1], 1.0 + xc[None, :] * yf[1:-1, None])
    assert state.v[0, [0, -1]].abs().max() == 0
    torch.testing.assert_close(state.bottom_temperature[0], 2.0 + 0.3 * torch.sin(xc))
    assert state.batch_size == 1 and state.time.tolist() == [0.0] and state.previous_dt is None
    state.check_shapes(config)


def test_missing_fields_are_the_conduction_states_and_arrays_set_the_batch(small_config):
    config = small_config
    conduction = conduction_state(config)
    assert torch.equal(FlowState.from_fields(config).scalars, conduction.scalars)
    perturbed = perturbed_conduction_state(config, batch_size=1)
    two = torch.stack((perturbed.temperature[0], conduction.temperature[0]))
    state = FlowState.from_fields(config, T=two, u=0.25)
    assert state.batch_size == 2
    assert torch.equal(state.temperature, two)
    assert (state.u == 0.25).all() and (state.v == 0).all()
    assert torch.equal(state.bottom_temperature, torch.full((2, config.nx), config.t_bottom, dtype=torch.float64))


def test_bad_fields_name_the_problem(small_config):
    config = small_config
    with pytest.raises(ValueError, match=r"field 'u' must have shape \(32, 48\)"):
        FlowState.from_fields(config, u=torch.zeros(33, 48))
    with pytest.raises(ValueError, match="v must be zero at the walls"):
        FlowState.from_fields(config, v=torch.ones(33, 48))
    with pytest.raises(ValueError, match="NaN"):
        FlowState.from_fields(config, T=lambda x, y: x * math.nan)
    with pytest.raises(ValueError, match=r"unknown scalar\(s\) \['S'\]"):
        FlowState.from_fields(config, scalars={"S": 0.0})
    with pytest.raises(ValueError, match="different numbers of environments"):
        FlowState.from_fields(config, T=torch.ones(2, 32, 48), u=torch.zeros(3, 32, 48))
    with pytest.raises(ValueError, match=r"field 'bottom_temperature' must have shape \(48,\)"):
        FlowState.from_fields(config, bottom_temperature=torch.ones(47))


def test_a_custom_state_runs_and_its_velocity_is_projected():
    config = RBCConfig(nx=48, ny=32)

    # a divergent initial velocity: the first step's projection removes its divergent part
    def temperature(x, y):
        return 1.5 - 0.5 * y + 0.05 * torch.cos(2 * x) * torch.cos(math.pi * y / 2)

    state = FlowState.from_fields(config, T=temperature, u=lambda x, y: 0.1 * (1 - y**2))
    assert max_divergence(state, config).item() == 0.0  # a uniform-in-x u has no divergence ...
    state.u += 0.05 * torch.sin(face_positions_x(config))[None, None, :]  # ... this one has
    assert max_divergence(state, config).item() > 1e-3
    solver = BoussinesqSolver(config, 1, dtype=torch.float64, state=state)
    solver.set_bottom_temperature(config.t_bottom + 0.2 * torch.cos(cell_centres_x(config)))  # (nx,) for B = 1
    solver.advance(1.0)
    assert max_divergence(solver.state, config).item() < 1e-10
    assert 0.4 < nusselt(solver.state, config).item() < 5.0
