"""Bad input and diverging simulations give clear errors and lose nothing."""

import math
import pickle

import pytest
import torch
from conftest import assert_compiled_whole

from sb3_convection.physics.baseline import load_baseline
from sb3_convection.physics.config import RBCConfig, SchemeConfig
from sb3_convection.physics.solver import BOUNDS_TOLERANCE, BoussinesqSolver
from sb3_convection.physics.state import FlowState, SimulationDiverged


def test_unknown_scheme_is_rejected():
    with pytest.raises(ValueError, match="unknown time scheme 'rk4'"):
        BoussinesqSolver(RBCConfig(nx=16, ny=8), 1, "rk4")
    with pytest.raises(ValueError, match="unknown time scheme"):
        SchemeConfig(name="euler")  # type: ignore[arg-type]


def test_bad_config_values_are_rejected():
    with pytest.raises(ValueError, match="even ny"):
        RBCConfig(ny=63)
    with pytest.raises(ValueError, match="unknown RBCConfig keys"):
        RBCConfig.from_dict({"nx": 96, "raleigh": 1e4})


def test_bad_bottom_temperature_is_rejected(small_config):
    solver = BoussinesqSolver(small_config, 2)
    with pytest.raises(ValueError, match=r"shape \(2, 48\)"):
        solver.set_bottom_temperature(torch.full((48,), 2.0))  # (nx,) is one environment's profile
    bad = torch.full((2, 48), 2.0)
    bad[1, 3] = math.nan
    with pytest.raises(ValueError, match="NaN"):
        solver.set_bottom_temperature(bad)
    with pytest.raises(ValueError, match="duration"):
        solver.advance(-1.0)


def test_nan_state_raises_with_env_index_and_time(small_config):
    solver = BoussinesqSolver(small_config, 3, dtype=torch.float64, state=load_baseline(small_config))
    solver.advance(1.0)
    before = solver.state
    broken = before.map(torch.clone)
    broken.u[2, 5, 5] = math.nan
    solver.state = broken
    with pytest.raises(SimulationDiverged) as info:
        solver.advance(1.0)
    assert info.value.env_indices == [2]
    assert info.value.times == pytest.approx([1.0])
    assert "env 2 at t=1.0000" in str(info.value)
    assert solver.state is broken  # the state before the failed advance is kept


def test_nan_scalar_is_detected(small_config):
    solver = BoussinesqSolver(small_config, 2, dtype=torch.float64, state=load_baseline(small_config))
    solver.state.scalars[1, 0, 3, 3] = math.inf
    with pytest.raises(SimulationDiverged) as info:
        solver.advance(0.5)
    assert info.value.env_indices == [1]


def test_one_environment_takes_a_profile_of_shape_nx(small_config):
    solver = BoussinesqSolver(small_config, 1)
    solver.set_bottom_temperature(torch.full((48,), 2.5))
    assert tuple(solver.state.bottom_temperature.shape) == (1, 48)
    assert solver.scalar_bounds[0, 0].tolist() == [1.0, 2.5]  # the wall widens the temperature's bounds


def test_a_scalar_beyond_its_bounds_raises_with_env_time_and_field(small_config):
    solver = BoussinesqSolver(small_config, 3, dtype=torch.float64, state=load_baseline(small_config))
    solver.advance(1.0)
    low, high = solver.scalar_bounds[1, 0].tolist()
    assert (low, high) == pytest.approx((1.0, 2.0))  # the walls hold the baseline's temperature
    before = solver.state
    broken = before.map(torch.clone)
    broken.scalars[1, 0, 10, 7] = high + 0.2 * (high - low)  # a hot spot no flux from the walls can make
    solver.state = broken
    with pytest.raises(SimulationDiverged, match="maximum-principle bounds") as info:
        solver.advance(1.0)
    assert info.value.env_indices == [1]
    assert info.value.fields == ["T"]
    assert info.value.times == pytest.approx([1.0])
    assert "env 1 at t=1.0000 (field T)" in str(info.value)
    assert solver.state is broken


def test_overshoots_within_the_tolerance_pass_and_the_wall_widens_the_bounds(small_config):
    solver = BoussinesqSolver(small_config, 1, dtype=torch.float64, state=load_baseline(small_config))
    # central differences overshoot a little where the cell Peclet number is above 2: allowed
    solver.state.scalars[0, 0, 10, 7] = 2.0 + 0.5 * BOUNDS_TOLERANCE
    solver.advance(0.5)
    # a hotter wall raises the upper bound: a temperature that would be beyond the old bounds is fine now
    solver.set_bottom_temperature(torch.full((1, 48), 2.75))
    solver.state.scalars[0, 0, 0, :] = 2.5
    solver.advance(0.5)
    low, high = solver.guard_bounds()[0, 0].tolist()
    assert low == pytest.approx(1.0 - BOUNDS_TOLERANCE * 1.75) and high == pytest.approx(2.75 + BOUNDS_TOLERANCE * 1.75)
    solver.reset(load_baseline(small_config))  # a reset forgets the hot wall
    assert solver.scalar_bounds[0, 0].tolist() == pytest.approx([1.0, 2.0])


def test_a_growing_grid_scale_mode_is_caught_by_the_bounds():
    # the former limit's failure: a checkerboard mode (kx dx = pi) grows under y-advection with explicit
    # x-diffusion; here at a step the analysis forbids (Courant 2), with the stable-step check bypassed
    class Unchecked(BoussinesqSolver):
        def step_limits(self, max_velocity, stable_dt):
            return super().step_limits(max_velocity, torch.full_like(stable_dt, math.inf))

    config = RBCConfig()
    scheme = SchemeConfig(cfl=2.0, cfl_limit=10.0, dt_max=1.0, velocity_limit=1e6)
    solver = Unchecked(config, 1, scheme, dtype=torch.float64, state=load_baseline(config))
    checkerboard = torch.tensor([(-1.0) ** i for i in range(config.nx)], dtype=torch.float64)
    solver.state.scalars[0, 0] += 1e-3 * checkerboard
    with pytest.raises(SimulationDiverged, match="maximum-principle bounds") as info:
        for _ in range(10):
            solver.advance(1.5)
    assert info.value.fields == ["T"]
    assert solver.max_velocity().max() < 1.0  # long before the velocity would give it away


def test_exploding_velocity_raises(small_config):
    solver = BoussinesqSolver(small_config, 1, dtype=torch.float64, state=load_baseline(small_config))
    solver.state.u = solver.state.u * 1e3
    with pytest.raises(SimulationDiverged, match="velocity"):
        solver.advance(0.5)


def test_fixed_step_beyond_the_courant_limit_raises(small_config):
    scheme = SchemeConfig.preset("paper", fixed_dt=0.5)
    solver = BoussinesqSolver(small_config, 1, scheme, dtype=torch.float64, state=load_baseline(small_config))
    with pytest.raises(SimulationDiverged, match="Courant"):
        solver.advance(1.0)


def test_state_round_trip_and_config_check(tmp_path, small_config):
    solver = BoussinesqSolver(small_config, 2, dtype=torch.float64, state=load_baseline(small_config))
    solver.advance(1.0)
    path = tmp_path / "state.pt"
    solver.state.save(path, small_config)
    loaded, config = FlowState.load(path, small_config)
    assert config == small_config
    for name in ("u", "v", "scalars", "pressure", "time", "explicit_u", "previous_dt"):
        assert torch.equal(getattr(loaded, name), getattr(solver.state, name))
    # restarting from the file continues the same trajectory, history included
    restarted = BoussinesqSolver(small_config, 2, dtype=torch.float64, state=loaded)
    solver.advance(1.0)
    restarted.advance(1.0)
    assert torch.equal(restarted.state.scalars, solver.state.scalars)
    with pytest.raises(ValueError, match="was written for"):
        FlowState.load(path, RBCConfig(nx=48, ny=32, ra=2e4))


def test_missing_and_corrupt_state_files(tmp_path, small_config):
    with pytest.raises(FileNotFoundError, match="does not exist"):
        FlowState.load(tmp_path / "nothing.pt")
    corrupt = tmp_path / "corrupt.pt"
    corrupt.write_bytes(b"not a torch file")
    with pytest.raises(ValueError, match="corrupt"):
        FlowState.load(corrupt)
    foreign = tmp_path / "foreign.pt"
    torch.save({"weights": torch.zeros(3)}, foreign)
    with pytest.raises(ValueError, match=r"not a sb3_convection\.flow_state"):
        FlowState.load(foreign)


def test_missing_baseline_names_the_command():
    with pytest.raises(FileNotFoundError, match=r"python -m sb3_convection\.physics\.baseline"):
        load_baseline(RBCConfig(nx=40, ny=20))


def test_wrong_state_shape_is_rejected(small_config):
    state = load_baseline(RBCConfig())
    with pytest.raises(ValueError, match="has shape"):
        BoussinesqSolver(small_config, 1, state=state)


@pytest.mark.filterwarnings("error:torch.compile failed")  # the solver's fallback to eager fails the test
def test_a_compiled_solver_pickles_and_keeps_stepping(small_config, compile_counters):
    solver = BoussinesqSolver(small_config, 2, compile=True, state=load_baseline(small_config))
    copy = pickle.loads(pickle.dumps(solver))
    assert copy.compiled
    # the copy steps first: the graphs counted are those of the step functions it rebuilt for itself
    copy.advance(0.5)
    assert_compiled_whole(compile_counters, graphs=2)
    solver.advance(0.5)
    assert copy.compiled and solver.compiled
    assert torch.equal(copy.state.u, solver.state.u)
