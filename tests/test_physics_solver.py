"""The solver against known answers: conduction, onset, the 4-roll steady state, grid convergence."""

import dataclasses

import pytest
import torch
from conftest import assert_compiled_whole

from sb3_convection.physics.baseline import load_baseline
from sb3_convection.physics.config import RBCConfig, SchemeConfig
from sb3_convection.physics.diagnostics import (
    kinetic_energy,
    max_divergence,
    nusselt,
    nusselt_bottom,
    nusselt_depth,
    nusselt_top,
    roll_count,
)
from sb3_convection.physics.grid import cell_centres_x
from sb3_convection.physics.initial_conditions import conduction_state, perturbed_conduction_state
from sb3_convection.physics.solver import BoussinesqSolver

SCHEMES = ["ab2cn", "paper"]
FD_NU_96x64 = 4.9724  # staggered 2nd-order finite differences, an independent reference solver (README, "Two Nusselt numbers")
FD_NU_192x128 = 4.9422
NU_192x128 = 4.94216  # this solver's converged 192x128 value (README), at smaller steps than the default
SPECTRAL_NU = 4.93211


@pytest.mark.parametrize("scheme", SCHEMES)
def test_conduction_is_a_fixed_point(scheme):
    config = RBCConfig()
    solver = BoussinesqSolver(config, 2, scheme, dtype=torch.float64)
    start = conduction_state(config, 2)
    assert nusselt(solver.state, config).tolist() == pytest.approx([0.5, 0.5], abs=1e-13)
    assert nusselt_depth(solver.state, config).tolist() == pytest.approx([1.0, 1.0], abs=1e-13)
    solver.advance(3.0)
    state = solver.state
    assert nusselt(state, config).tolist() == pytest.approx([0.5, 0.5], abs=1e-12)
    assert nusselt_depth(state, config).tolist() == pytest.approx([1.0, 1.0], abs=1e-12)
    torch.testing.assert_close(state.scalars, start.scalars, rtol=0, atol=1e-12)
    assert state.u.abs().max() < 1e-12 and state.v.abs().max() < 1e-12
    assert state.time.tolist() == pytest.approx([3.0, 3.0])


@pytest.mark.parametrize("scheme", SCHEMES)
def test_projection_leaves_a_divergence_free_field(scheme):
    config = RBCConfig()
    solver = BoussinesqSolver(config, 1, scheme, dtype=torch.float64, state=perturbed_conduction_state(config, amplitude=0.5))
    solver.advance(2.0)
    assert kinetic_energy(solver.state).item() > 1e-6  # a flow to project, not a fluid at rest
    assert max_divergence(solver.state, config).item() < 1e-10


def _growth_of_kinetic_energy(ra_full_depth: float) -> float:
    config = RBCConfig(nx=48, ny=32, ra=ra_full_depth / 8)  # Ra on H = Ra on the depth 2H over 2^3
    state = perturbed_conduction_state(config, n_rolls=4, amplitude=1e-3)
    solver = BoussinesqSolver(config, 1, dtype=torch.float64, state=state)
    solver.advance(10.0)  # let the perturbation settle on its least stable mode
    first = kinetic_energy(solver.state).item()
    solver.advance(20.0)
    return kinetic_energy(solver.state).item() / first


def test_small_perturbation_decays_below_onset():
    assert _growth_of_kinetic_energy(1500.0) < 0.5  # rigid-rigid onset is at 1707.76


def test_small_perturbation_grows_above_onset():
    assert _growth_of_kinetic_energy(3000.0) > 10.0


@pytest.mark.parametrize("scheme", SCHEMES)
def test_four_roll_steady_state_96x64(scheme):
    config = RBCConfig()
    solver = BoussinesqSolver(config, 1, scheme, dtype=torch.float64, state=load_baseline(config))
    solver.advance(6.0)
    nu_depth = nusselt_depth(solver.state, config).item()
    assert nu_depth == pytest.approx(FD_NU_96x64, rel=1e-3)
    assert nusselt(solver.state, config).item() == pytest.approx(FD_NU_96x64 / 2, rel=1e-3)
    assert nu_depth == pytest.approx(nusselt_depth(load_baseline(config), config).item(), rel=1e-7)  # steady
    assert roll_count(solver.state).tolist() == [4]


@pytest.mark.slow
@pytest.mark.parametrize("scheme", SCHEMES)
def test_spin_up_reaches_the_four_roll_state(scheme):
    config = RBCConfig()
    solver = BoussinesqSolver(config, 1, scheme, dtype=torch.float64, state=perturbed_conduction_state(config))
    solver.advance(200.0)
    assert nusselt_depth(solver.state, config).item() == pytest.approx(FD_NU_96x64, rel=1e-3)
    assert roll_count(solver.state).tolist() == [4]


@pytest.mark.slow
def test_the_192x128_four_roll_state_at_the_default_settings(fine_baseline):
    # the former default limit grew a grid-scale mode on this grid and split the walls by 1.6e-4
    config = RBCConfig(nx=192, ny=128)
    bottom, top = nusselt_bottom(fine_baseline, config).item(), nusselt_top(fine_baseline, config).item()
    assert abs(bottom - top) < 1e-5
    assert nusselt_depth(fine_baseline, config).item() == pytest.approx(NU_192x128, abs=2e-4)
    assert nusselt_depth(fine_baseline, config).item() == pytest.approx(FD_NU_192x128, rel=1e-4)
    assert roll_count(fine_baseline).tolist() == [4]
    assert 1.0 <= fine_baseline.temperature.min() and fine_baseline.temperature.max() <= 2.0


@pytest.mark.slow
def test_grid_convergence_to_the_spectral_nusselt_number(fine_baseline):
    coarse, fine = RBCConfig(), RBCConfig(nx=192, ny=128)
    nu_coarse = nusselt_depth(load_baseline(coarse), coarse).item()
    nu_fine = nusselt_depth(fine_baseline, fine).item()
    richardson = (4 * nu_fine - nu_coarse) / 3  # second order: the error falls by 4 per halving of h
    assert richardson == pytest.approx(SPECTRAL_NU, abs=1e-4)


def test_environments_of_a_batch_are_independent(small_config):
    config = small_config
    base = load_baseline(config)
    alone = BoussinesqSolver(config, 1, dtype=torch.float64, state=base)
    batch = BoussinesqSolver(config, 3, dtype=torch.float64, state=base)
    x = cell_centres_x(config)
    profiles = torch.stack([torch.full_like(x, 2.0), 2.0 + 0.7 * torch.sin(x), 2.0 - 0.7 * torch.cos(3 * x)])
    for _ in range(4):  # the other environments speed up and take other steps; env 0 must not notice
        batch.set_bottom_temperature(profiles)
        alone.set_bottom_temperature(profiles[:1])
        batch.advance(1.5)
        alone.advance(1.5)
    for name in ("u", "v", "scalars", "pressure"):
        torch.testing.assert_close(getattr(batch.state, name)[:1], getattr(alone.state, name), rtol=0, atol=1e-12)
    assert not torch.allclose(batch.state.scalars[1], batch.state.scalars[0])


def test_float32_and_float64_agree_on_steady_nusselt(small_config):
    config = small_config
    results = []
    for dtype in (torch.float32, torch.float64):
        solver = BoussinesqSolver(config, 1, dtype=dtype, state=load_baseline(config))
        solver.advance(15.0)
        results.append(nusselt(solver.state, config).double().item())
    assert results[0] == pytest.approx(results[1], rel=1e-3)


@pytest.mark.filterwarnings("error:torch.compile failed")  # the solver's fallback to eager fails the test
def test_compiled_step_matches_eager(small_config, compile_counters):
    config = small_config
    state = load_baseline(config)
    eager = BoussinesqSolver(config, 2, dtype=torch.float32, state=state)
    compiled = BoussinesqSolver(config, 2, dtype=torch.float32, state=state, compile=True)
    profile = 2.0 + 0.5 * torch.sin(cell_centres_x(config, torch.float32)).expand(2, -1)
    for solver in (eager, compiled):
        solver.set_bottom_temperature(profile)
        solver.advance(1.5)
    torch.testing.assert_close(compiled.state.scalars, eager.state.scalars, rtol=0, atol=1e-5)
    # the match says nothing where the compiled solver ran eagerly: it ran two graphs, the plan and the step
    assert compiled.compiled
    assert_compiled_whole(compile_counters, graphs=2)


@pytest.mark.filterwarnings("error:torch.compile failed")
def test_compiled_step_outlives_dynamos_global_recompile_limit(small_config, compile_counters):
    # every solver shares one cache of graphs per compiled method: a sweep over configurations must not pass
    # dynamo's global limit (8 by default, 1 here), past which the step would run eagerly (only a warning is logged)
    with torch._dynamo.config.patch(recompile_limit=1):
        for nx, ny in ((48, 32), (32, 16)):
            config = dataclasses.replace(small_config, nx=nx, ny=ny)
            state = perturbed_conduction_state(config)
            solver = BoussinesqSolver(config, 1, dtype=torch.float32, state=state, compile=True)
            solver.advance(0.2)
            assert solver.compiled
    assert_compiled_whole(compile_counters, graphs=4)


def test_fixed_step_takes_the_paper_substeps(small_config):
    solver = BoussinesqSolver(
        small_config, 1, SchemeConfig.preset("paper", fixed_dt=0.002), dtype=torch.float64, state=load_baseline(small_config)
    )
    assert solver.advance(1.5) == 750
    assert solver.state.time.item() == pytest.approx(1.5)


def test_resetting_one_environment_leaves_the_others(small_config):
    config = small_config
    base = load_baseline(config)
    batch = BoussinesqSolver(config, 2, dtype=torch.float64, state=base)
    profile = 2.0 + 0.5 * torch.sin(cell_centres_x(config))
    batch.set_bottom_temperature(profile.expand(2, -1))
    batch.advance(3.0)
    untouched = batch.state.scalars[0].clone()
    batch.reset_envs([1], base)
    assert torch.equal(batch.state.scalars[0], untouched)
    assert torch.equal(batch.state.scalars[1], base.scalars[0])
    assert batch.state.time.tolist() == [3.0, 0.0]
    fresh = BoussinesqSolver(config, 1, dtype=torch.float64, state=base)
    batch.set_bottom_temperature(profile.expand(2, -1))
    fresh.set_bottom_temperature(profile[None])
    batch.advance(1.5)
    fresh.advance(1.5)  # the reset environment starts afresh, with an Euler first step
    torch.testing.assert_close(batch.state.scalars[1:], fresh.state.scalars, rtol=0, atol=1e-12)


def test_a_state_taken_in_the_middle_of_a_run_restarts_a_float32_batch(small_config):
    # a saved mid-run state carries its Adams-Bashforth history, whose float64 step must stay float64
    running = BoussinesqSolver(small_config, 1, state=load_baseline(small_config))
    running.advance(1.5)
    assert running.state.previous_dt.dtype == torch.float64
    batch = BoussinesqSolver(small_config, 2, state=load_baseline(small_config))
    batch.reset_envs([1], running.state)
    assert batch.state.previous_dt.dtype == torch.float64 and batch.state.u.dtype == torch.float32
    assert torch.equal(batch.state.scalars[1], running.state.scalars[0])
    restarted = BoussinesqSolver(small_config, 1, state=running.state.to(dtype=torch.float64))
    assert restarted.state.previous_dt.dtype == torch.float64
    batch.advance(1.5)
    running.advance(1.5)
    torch.testing.assert_close(batch.state.scalars[1:], running.state.scalars, rtol=0, atol=1e-6)


def test_inductor_notes_are_silenced_only_inside_the_compiled_step(small_config):
    import logging
    import warnings

    solver = BoussinesqSolver(small_config, 1, compile=True, state=load_baseline(small_config))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        solver.advance(0.5)  # compiles both graphs
        solver.advance(0.5)  # runs them, unsilenced
    assert not any("complex operators" in str(warning.message) for warning in caught)
    assert solver.compiled and len(solver._compiled_specialisations) == 2
    assert not any("complex operators" in str(getattr(entry[1], "pattern", entry[1])) for entry in warnings.filters)
    assert logging.getLogger("torch._inductor.ir").filters == []
