"""The step limit from the von Neumann analysis of AB2/CN, and the solver's use of it."""

import math

import numpy as np
import pytest
import torch

from sb3_convection.envs.actuation import WallActuation
from sb3_convection.physics.baseline import load_baseline
from sb3_convection.physics.config import DDCConfig, RBCConfig, SchemeConfig
from sb3_convection.physics.solver import BoussinesqSolver
from sb3_convection.physics.stability import StabilityTable, amplification, max_amplification, stable_fourier_number
from sb3_convection.physics.state import SimulationDiverged

ASPECT = RBCConfig().dx / RBCConfig().dy  # the same for every grid of the paper's channel with nx : ny = 3 : 2
DDC_ASPECT = DDCConfig().dx / DDCConfig().dy  # the double-diffusive cavity's 128x512 grid (4/3)


def coefficients(peclet_x: float, peclet_y: float, fourier_x: float, aspect: float = ASPECT) -> tuple[float, ...]:
    """``(c_x, c_y, f_x, f_y)`` of the analysis for cell Peclet numbers and an x-Fourier number."""
    return fourier_x * peclet_x, fourier_x * aspect**2 * peclet_y, fourier_x, fourier_x * aspect**2


def test_known_limits_of_the_characteristic_equation():
    theta = np.linspace(0.0, math.pi, 65)
    # pure diffusion in x with AB2: stable exactly up to f_x = 1/4 (the theta_x = pi mode reaches z = -1)
    assert amplification(0.0, 0.0, 0.25, 0.0, theta, 0.0).max() == pytest.approx(1.0, abs=1e-12)
    assert amplification(0.0, 0.0, 0.26, 0.0, math.pi, 0.0) > 1.0
    # Crank-Nicolson in y is unconditionally stable; the explicit scheme stops at f_x + f_y = 1/4
    assert amplification(0.0, 0.0, 0.0, 100.0, 0.0, theta).max() <= 1.0 + 1e-12
    assert amplification(0.0, 0.0, 0.1, 0.16, math.pi, math.pi, implicit_y=False) > 1.0
    # AB2 on the imaginary axis (advection without diffusion) is weakly unstable: |z| = 1 + c^4 / 4 + ...
    assert amplification(0.1, 0.0, 0.0, 0.0, math.pi / 2, 0.0) == pytest.approx(1 + 0.1**4 / 4, rel=1e-6)


def test_the_unstable_case_of_the_former_limit_is_excluded():
    # 192x128 at the former default: Fo_x = 0.18 under the 0.2 cap, with y-advection at Courant 0.9
    config = RBCConfig(nx=192, ny=128)
    aspect = config.dx / config.dy
    assert max_amplification(0.0, 0.9, 0.18, 0.18 * aspect**2) > 1.1  # the grid-scale mode kx dx = pi grows
    # the velocity that gives Courant 0.9 at that step; the analysis allows it a smaller step only
    dt = 0.18 * config.dx**2 / config.kappa
    speed = 0.9 * config.dy / dt
    peclet_y = speed * config.dy / config.kappa
    stable = StabilityTable(aspect, True, torch.float64, "cpu").stable_fourier(torch.zeros(1), torch.tensor([peclet_y])).item()
    assert stable < 0.9 * 0.18
    assert max_amplification(*coefficients(0.0, peclet_y, stable, aspect)) <= 1.0 + 1e-9


@pytest.mark.parametrize("implicit_y", [True, False])
def test_the_tabulated_step_is_stable_on_a_fine_grid_of_wavenumbers(implicit_y):
    table = StabilityTable(ASPECT, implicit_y, torch.float64, "cpu")
    rng = np.random.default_rng(0)
    # the table's range, and below it (no advection); above 1e6 it extrapolates, far past what centred differences resolve
    log_peclet = np.concatenate((rng.uniform(-3, 6, size=(24, 2)), [[-9, -9], [0, 3], [3, 0], [6, 6]]))
    peclet = 10.0**log_peclet
    fourier = table.stable_fourier(torch.tensor(peclet[:, 0]), torch.tensor(peclet[:, 1])).numpy()
    for (px, py), f in zip(peclet, fourier, strict=True):
        for fraction in (0.25, 0.5, 1.0):  # stable all the way up to the limit, not only at it
            growth = max_amplification(*coefficients(px, py, fraction * f), implicit_y=implicit_y, n_wavenumbers=201)
            assert growth <= 1.0 + 1e-9, (px, py, fraction)


def test_the_table_is_close_to_the_analysis_and_decreases_with_the_peclet_numbers():
    table = StabilityTable(ASPECT, True, torch.float64, "cpu")
    n = table.n_nodes
    log_fourier = table.log_table.view(n, n)
    assert (log_fourier[1:] <= log_fourier[:-1] + 1e-12).all()  # the binning of cells relies on this
    assert (log_fourier[:, 1:] <= log_fourier[:, :-1] + 1e-12).all()
    peclet = torch.tensor([0.5, 4.0, 30.0, 700.0], dtype=torch.float64)
    looked_up = table.stable_fourier(peclet, peclet.flip(0)).numpy()
    exact = stable_fourier_number(peclet.numpy(), peclet.flip(0).numpy(), ASPECT, n_wavenumbers=129)
    assert (looked_up <= exact).all()  # safe, and it gives away little of the stable step
    assert (looked_up >= 0.96 * exact).all()


def _actuated_solver(config: RBCConfig, scheme: str = "ab2cn") -> BoussinesqSolver:
    solver = BoussinesqSolver(config, 4, scheme, dtype=torch.float64, state=load_baseline(config))
    actions = torch.rand(4, 10, generator=torch.Generator().manual_seed(0), dtype=torch.float64) * 2 - 1
    solver.set_bottom_temperature(config.t_bottom + WallActuation(config.nx, 10)(actions))
    solver.advance(3.0)
    return solver


def test_the_binned_stable_step_is_below_the_cell_by_cell_one(small_config):
    solver = _actuated_solver(small_config)
    state, config = solver.state, small_config
    u_cells = (0.5 * (state.u + state.u.roll(-1, -1))).abs()
    v_cells = (0.5 * (state.v[:, 1:] + state.v[:, :-1])).abs()
    table = StabilityTable(config.dx / config.dy, True, torch.float64, "cpu")
    per_cell = []
    for diffusivity in (config.viscosity, config.kappa):
        fourier = table.stable_fourier(u_cells * config.dx / diffusivity, v_cells * config.dy / diffusivity)
        per_cell.append((fourier * config.dx**2 / diffusivity).amin(dim=(-2, -1)))
    exact = torch.minimum(*per_cell)
    binned = solver.stable_step()
    assert (binned <= exact * (1 + 1e-12)).all()
    assert (binned >= 0.95 * exact).all()  # the bins cost little


def test_planned_steps_stay_within_the_stable_step(small_config):
    solver = _actuated_solver(small_config)
    taken = []
    original = solver._implicit_inverses

    def record(dt, replan, inverses):
        taken.append((dt.clone(), solver.stable_step()))
        return original(dt, replan, inverses)

    solver._implicit_inverses = record
    solver.advance(6.0)
    for dt, _ in taken:
        assert (dt > 0).all()
    dt, stable = taken[0]
    assert (dt <= stable).all()
    max_velocity = solver.max_velocity().double()
    planned, keep = solver.step_limits(max_velocity, solver.stable_step())
    assert (planned <= keep).all() and (keep <= solver.stable_step()).all()


def test_the_explicit_scheme_limit_matches_its_measured_threshold():
    # explicit AB2 on the 96x64 baseline: measured stable at dt = 0.016 and unstable at 0.018 (diffusion-limited)
    config = RBCConfig()
    solver = BoussinesqSolver(config, 1, "paper", dtype=torch.float64, state=load_baseline(config))
    assert 0.0155 < solver.stable_step().item() < 0.0168
    stable = BoussinesqSolver(
        config, 1, SchemeConfig.preset("paper", fixed_dt=0.0155), dtype=torch.float64, state=load_baseline(config)
    )
    stable.advance(0.31)
    unstable = BoussinesqSolver(
        config, 1, SchemeConfig.preset("paper", fixed_dt=0.018), dtype=torch.float64, state=load_baseline(config)
    )
    with pytest.raises(SimulationDiverged, match="fixed step beyond the stable step"):
        unstable.advance(0.36)


def test_implicit_x_diffusion_moves_the_x_term_into_the_implicit_part():
    theta = np.linspace(0.0, math.pi, 65)
    # pure diffusion with Crank-Nicolson in both directions: stable at any Fourier number
    for fourier in (0.25, 10.0, 1e4):
        assert amplification(0.0, 0.0, fourier, fourier, theta[:, None], theta[None, :], implicit_x=True).max() <= 1.0 + 1e-12
    # the explicit x-diffusion's limit f_x = 1/4 is gone, and the same mode is damped
    assert amplification(0.0, 0.0, 0.26, 0.0, math.pi, 0.0) > 1.0
    assert amplification(0.0, 0.0, 0.26, 0.0, math.pi, 0.0, implicit_x=True) < 1.0
    # advection alone is the same weakly unstable AB2
    assert amplification(0.1, 0.0, 0.0, 0.0, math.pi / 2, 0.0, implicit_x=True) == pytest.approx(1 + 0.1**4 / 4, rel=1e-6)
    with pytest.raises(ValueError, match="implicit y-diffusion"):
        amplification(0.0, 0.0, 0.1, 0.1, theta, theta, implicit_y=False, implicit_x=True)


@pytest.mark.parametrize(
    "log_peclet", [(-2.0, -2.0), (-0.3, -0.4), (0.6, 0.5), (1.5, 1.5), (3.0, 3.0), (6.0, 6.0), (1.0, -2.0)]
)
def test_the_implicit_x_stable_set_is_an_interval_found_by_the_bisection(log_peclet):
    aspect = DDC_ASPECT
    px, py = 10.0 ** np.array(log_peclet)
    limit = stable_fourier_number(px, py, aspect, n_wavenumbers=33, implicit_x=True).item()
    # a fine scan of f_x from the bisection's lower bound: stable up to the limit, unstable just above it
    scan = np.exp(np.linspace(math.log(1e-9), math.log(limit), 120))
    for fourier in scan[::7]:
        theta = np.linspace(0.0, math.pi, 33)
        coefficients_ = coefficients(px, py, fourier, aspect)
        modulus = amplification(*coefficients_, theta[:, None], theta[None, :], implicit_x=True).max()
        assert modulus <= 1.0 + 1e-12, fourier
    assert max_amplification(*coefficients(px, py, 1.05 * limit, aspect), n_wavenumbers=33, implicit_x=True) > 1.0


def test_the_implicit_x_table_is_stable_on_a_fine_grid_of_wavenumbers_and_decreasing():
    table = StabilityTable(DDC_ASPECT, True, torch.float64, "cpu", implicit_x=True)
    n = table.n_nodes
    log_fourier = table.log_table.view(n, n)
    assert (log_fourier[1:] <= log_fourier[:-1] + 1e-12).all()  # the binning of cells relies on this
    assert (log_fourier[:, 1:] <= log_fourier[:, :-1] + 1e-12).all()
    rng = np.random.default_rng(1)
    log_peclet = np.concatenate((rng.uniform(-3, 6, size=(16, 2)), [[-9, -9], [0, 3], [3, 0], [6, 6]]))
    peclet = 10.0**log_peclet
    fourier = table.stable_fourier(torch.tensor(peclet[:, 0]), torch.tensor(peclet[:, 1])).numpy()
    explicit = StabilityTable(DDC_ASPECT, True, torch.float64, "cpu").stable_fourier(
        torch.tensor(peclet[:, 0]), torch.tensor(peclet[:, 1])
    )
    for (px, py), f in zip(peclet, fourier, strict=True):
        for fraction in (0.25, 1.0):
            growth = max_amplification(*coefficients(px, py, fraction * f, DDC_ASPECT), n_wavenumbers=201, implicit_x=True)
            assert growth <= 1.0 + 1e-9, (px, py, fraction)
    # where advection limits the step, about the same as with explicit x-diffusion (whose damping of AB2's
    # advective growth is a little stronger at some Peclet numbers); where diffusion limits it, far more
    assert (fourier >= 0.9 * explicit.numpy()).all()
    assert fourier[-4] > 100 * explicit[-4].item()


def test_the_solver_uses_the_implicit_x_table(small_config):
    solver = BoussinesqSolver(
        small_config, 1, SchemeConfig(implicit_x=True), dtype=torch.float64, state=load_baseline(small_config)
    )
    state, config = solver.state, small_config
    u_cells = (0.5 * (state.u + state.u.roll(-1, -1))).abs()
    v_cells = (0.5 * (state.v[:, 1:] + state.v[:, :-1])).abs()
    table = StabilityTable(config.dx / config.dy, True, torch.float64, "cpu", implicit_x=True)
    per_cell = []
    for diffusivity in (config.viscosity, config.kappa):
        fourier = table.stable_fourier(u_cells * config.dx / diffusivity, v_cells * config.dy / diffusivity)
        per_cell.append((fourier * config.dx**2 / diffusivity).amin(dim=(-2, -1)))
    exact = torch.minimum(*per_cell)
    binned = solver.stable_step()
    assert (binned <= exact * (1 + 1e-12)).all() and (binned >= 0.95 * exact).all()
