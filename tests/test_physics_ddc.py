"""Double-diffusive convection: the config, the bounded salinity advection, the diagnostics, the salt layers."""

import dataclasses
import itertools
import math

import pytest
import torch

from sb3_convection.physics.baseline import load_baseline
from sb3_convection.physics.config import DDCConfig, RBCConfig, SchemeConfig, WallCondition, config_from_dict
from sb3_convection.physics.diagnostics import (
    kinetic_energy,
    max_divergence,
    nusselt,
    nusselt_depth,
    nusselt_volume,
    scalar_flux_profile,
    scalar_variance,
    sherwood_dissipation,
    sherwood_midplane,
    sherwood_volume,
)
from sb3_convection.physics.grid import cell_centres_x, cell_centres_y, face_positions_x, face_positions_y
from sb3_convection.physics.initial_conditions import conduction_state, perturbed_conduction_state, two_layer_salinity
from sb3_convection.physics.operators import divergence, pad_scalar_rows, tvd_advect_scalar
from sb3_convection.physics.solver import BoussinesqSolver
from sb3_convection.physics.state import FlowState, SimulationDiverged

NU_48x32 = 2.54640  # the paper Nusselt number of the shipped 48x32 baseline


def stirred_state(config: DDCConfig, amplitude: float = 0.3, batch_size: int = 1) -> FlowState:
    """Two salt layers in a discretely divergence-free flow of two counter-rotating cells with no-slip-like walls."""
    xf, yf = face_positions_x(config), face_positions_y(config)
    # the streamfunction at the cell corners, zero at both walls: u = dpsi/dy at the u faces, v = -dpsi/dx at the v faces
    height = (yf + 0.5 * config.ly) / config.ly
    psi = (
        amplitude
        * config.ly
        / math.pi
        * torch.sin(2 * math.pi * xf / config.lx)[None, :]
        * torch.sin(math.pi * height)[:, None] ** 2
    )
    psi[[0, -1]] = 0.0
    u = (psi[1:] - psi[:-1]) / config.dy
    v = -(torch.cat((psi[:, 1:], psi[:, :1]), dim=-1) - psi) / config.dx
    state = two_layer_salinity(config, FlowState.from_fields(config, u=u, v=v, batch_size=batch_size))
    assert max_divergence(state, config).item() < 1e-10
    return state


# ------------------------------------------------------------------------------------------------------
# config
def test_ddc_config_defaults_and_height_units():
    config = DDCConfig()
    assert (config.nx, config.ny, config.ly, config.lx) == (128, 512, 1.0, pytest.approx(1 / 3))
    assert config.viscosity == pytest.approx(math.sqrt(7 / 7e6))
    assert config.kappa == pytest.approx(1 / math.sqrt(7e6 * 7))
    assert config.salt_diffusivity == pytest.approx(1 / (100 * math.sqrt(7e6 * 7)))  # 1.43e-6
    temperature, salinity = config.scalars
    assert (temperature.bottom.kind, temperature.bottom.value, temperature.top.value) == ("dirichlet", 1.0, 0.0)
    assert temperature.advection == "central" and temperature.buoyancy == 1.0
    assert salinity.name == "S" and salinity.buoyancy == pytest.approx(-0.167) and salinity.advection == "tvd"
    no_flux = WallCondition("neumann", 0.0)
    assert salinity.bottom == no_flux and salinity.top == no_flux
    half = DDCConfig(height_unit="half")
    assert (half.ly, half.lx, half.dy) == (2.0, pytest.approx(2 / 3), pytest.approx(2 / 512))
    assert half.viscosity == config.viscosity and half.ra_full_depth == pytest.approx(8 * 7e6)  # Ra on H = ly / 2
    with pytest.raises(ValueError, match="height unit"):
        DDCConfig(height_unit="quarter")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="even ny"):
        DDCConfig(ny=63)


def test_config_dicts_round_trip_and_rbc_dicts_are_unchanged():
    config = DDCConfig(nx=32, ny=128, height_unit="half", n_rho=0.2)
    data = config.to_dict()
    assert data["type"] == "DDCConfig" and DDCConfig.from_dict(data) == config
    assert config_from_dict(data) == config
    rbc = RBCConfig()
    expected = {"type": "RBCConfig", "lx": 2 * math.pi, "ly": 2.0, "nx": 96, "ny": 64, "ra": 1e4, "pr": 0.71}
    assert rbc.to_dict() == {**expected, "t_bottom": 2.0, "t_top": 1.0}
    assert config_from_dict(rbc.to_dict()) == rbc
    with pytest.raises(ValueError, match="cannot be read as RBCConfig"):
        RBCConfig.from_dict(data)
    with pytest.raises(ValueError, match="unknown DDCConfig keys"):
        DDCConfig.from_dict({"lewis": 100})


def test_ddc_state_file_round_trip(tmp_path):
    config = DDCConfig(nx=8, ny=16)
    state = two_layer_salinity(config)
    path = tmp_path / "ddc.pt"
    state.save(path, config)
    loaded, stored = FlowState.load(path, config)
    assert stored == config and torch.equal(loaded.scalars, state.scalars)
    with pytest.raises(ValueError, match="was written for"):
        FlowState.load(path, DDCConfig(nx=8, ny=16, height_unit="half"))


def test_implicit_x_needs_the_implicit_y_scheme_and_the_temperature_central_advection():
    with pytest.raises(ValueError, match="implicit_x needs"):
        SchemeConfig.preset("paper", implicit_x=True)

    class TVDTemperature(DDCConfig):
        @property
        def scalars(self):
            temperature, salinity = super().scalars
            return dataclasses.replace(temperature, advection="tvd"), salinity

    with pytest.raises(ValueError, match="needs central advection"):
        BoussinesqSolver(TVDTemperature(nx=8, ny=16))
    with pytest.raises(ValueError, match="unknown advection scheme"):
        dataclasses.replace(DDCConfig().scalars[1], advection="upwind")
    with pytest.raises(ValueError, match="finite cfl_limit"):
        BoussinesqSolver(DDCConfig(nx=8, ny=16), scheme=SchemeConfig(cfl_limit=math.inf))


# ------------------------------------------------------------------------------------------------------
# the initial salt layers
def test_two_layer_salinity_is_a_salty_bottom_step_in_the_given_flow():
    config = DDCConfig(nx=8, ny=16)
    flow = stirred_state(config)
    flow = dataclasses.replace(flow, pressure=torch.randn_like(flow.pressure), time=torch.tensor([17.0], dtype=torch.float64))
    layered = two_layer_salinity(config, flow)
    salinity = layered.scalars[0, 1]
    assert torch.equal(salinity[: config.ny // 2], torch.ones(config.ny // 2, config.nx, dtype=torch.float64))
    assert torch.equal(salinity[config.ny // 2 :], torch.zeros(config.ny // 2, config.nx, dtype=torch.float64))
    for name in ("u", "v", "pressure", "bottom_temperature", "time"):
        assert torch.equal(getattr(layered, name), getattr(flow, name))
    assert torch.equal(layered.temperature, flow.temperature) and layered.previous_dt is None
    smooth = two_layer_salinity(config, flow, width=config.dy).scalars[0, 1, :, 0]
    assert (smooth[1:] < smooth[:-1]).all() and 0 < smooth.min() and smooth.max() < 1
    assert smooth[config.ny // 2 - 1] + smooth[config.ny // 2] == pytest.approx(1.0)  # symmetric about the interface
    # an interface inside a cell: the cell holds the step's average
    offset = two_layer_salinity(config, interface=0.25 * config.dy).scalars[0, 1, config.ny // 2, 0]
    assert offset.item() == pytest.approx(0.25)
    with pytest.raises(ValueError, match="no scalar 'C'"):
        two_layer_salinity(config, name="C")


# ------------------------------------------------------------------------------------------------------
# the TVD advection
def test_tvd_fluxes_conserve_and_keep_a_constant():
    config = DDCConfig(nx=8, ny=16)
    state = stirred_state(config)
    one = torch.ones(())
    field = torch.rand(1, 2, config.ny, config.nx, dtype=torch.float64, generator=torch.Generator().manual_seed(0))
    rows = pad_scalar_rows(field, one, torch.zeros(()), one, torch.zeros(()))
    rate = tvd_advect_scalar(state.u, state.v, rows, config.dx, config.dy)
    assert rate.sum(dim=(-2, -1)).abs().max() < 1e-12  # flux form, periodic in x, no flux through the walls
    constant = torch.full_like(rows, 0.7)
    assert tvd_advect_scalar(state.u, state.v, constant, config.dx, config.dy).abs().max() < 1e-12  # div u = 0
    assert divergence(state.u, state.v, config.dx, config.dy).abs().max() < 1e-10


@pytest.mark.parametrize("implicit_x", [False, True])
def test_salinity_is_conserved_and_stays_within_its_layers_values(implicit_x):
    # a vigorous flow at a salt cell Peclet number of about 400, where central differences overshoot
    config = DDCConfig(nx=16, ny=64, ra=1e5)
    solver = BoussinesqSolver(config, 2, SchemeConfig(implicit_x=implicit_x), dtype=torch.float64, state=stirred_state(config))
    peclet = solver.max_velocity()[0, 1].item() * config.dy / config.salt_diffusivity
    assert peclet > 300
    start = solver.state.scalars[:, 1].sum(dim=(-2, -1))
    assert solver.scalar_bounds[0, 1].tolist() == [0.0, 1.0]
    for _ in range(3):
        solver.advance(1.0)
        salinity = solver.state.scalars[:, 1]
        torch.testing.assert_close(salinity.sum(dim=(-2, -1)), start, rtol=1e-14, atol=0)
        assert salinity.min() >= -1e-14 and salinity.max() <= 1 + 1e-14
    assert scalar_variance(solver.state, config).max() < 0.249  # it has mixed: 0.25 for the two layers


def test_central_advection_of_the_same_salinity_leaves_its_bounds():
    class CentralSalinity(DDCConfig):
        @property
        def scalars(self):
            temperature, salinity = super().scalars
            return temperature, dataclasses.replace(salinity, advection="central")

    config = CentralSalinity(nx=16, ny=64, ra=1e5)
    solver = BoussinesqSolver(config, 1, SchemeConfig(implicit_x=True), dtype=torch.float64, state=stirred_state(config))
    with pytest.raises(SimulationDiverged, match="maximum-principle bounds") as info:
        for _ in range(3):
            solver.advance(1.0)
    assert info.value.fields == ["S"]


def test_the_salinity_step_is_bounded_in_float32():
    config = DDCConfig(nx=16, ny=64, ra=1e5)
    solver = BoussinesqSolver(config, 1, SchemeConfig(implicit_x=True), dtype=torch.float32, state=stirred_state(config))
    solver.advance(2.0)
    salinity = solver.state.scalars[:, 1]
    assert salinity.min() >= -1e-6 and salinity.max() <= 1 + 1e-6
    assert salinity.double().sum().item() == pytest.approx(config.nx * config.ny / 2, rel=1e-6)


@pytest.mark.parametrize(("direction", "implicit_x"), [("y", False), ("y", True), ("x", False), ("x", True)])
def test_pure_diffusion_of_a_salinity_mode_decays_as_the_analytic_solution(direction, implicit_x):
    # at rest, below onset and with no salt buoyancy, a cosine mode of S (no flux through the walls) decays as
    # exp(-D k^2 t); the grid's own mode decays with the 3-point eigenvalue -4 sin^2(k h / 2) / h^2
    ra, pr = 1e3, 7.0
    kappa = 1 / math.sqrt(ra * pr)
    wanted = 0.1 if direction == "y" else 0.003  # D, for D k^2 t of order 1
    config = DDCConfig(nx=16, ny=64, ra=ra, pr=pr, le=kappa / wanted, n_rho=0.0)
    x, y = cell_centres_x(config), cell_centres_y(config)
    if direction == "y":
        k, h = math.pi / config.ly, config.dy
        mode = torch.cos(k * (y + 0.5 * config.ly))[:, None].expand(config.ny, config.nx)
    else:
        k, h = 2 * math.pi / config.lx, config.dx
        mode = torch.cos(k * x)[None, :].expand(config.ny, config.nx)
    state = FlowState.from_fields(config, scalars={"S": 0.5 + 0.1 * mode})
    # Crank-Nicolson is second order in time, the explicit x-diffusion of the split step first order
    crank_nicolson = implicit_x or direction == "y"
    dt = 0.01 if crank_nicolson else 0.001
    solver = BoussinesqSolver(config, 1, SchemeConfig(implicit_x=implicit_x, dt_max=dt), dtype=torch.float64, state=state)
    duration = 1.0
    solver.advance(duration)
    assert solver.state.u.abs().max() < 1e-13 and solver.state.v.abs().max() < 1e-13
    amplitude = ((solver.state.scalars[0, 1] - 0.5) * mode).sum() / (0.1 * mode.square().sum())
    diffusivity = config.salt_diffusivity
    discrete = math.exp(-diffusivity * 4 * math.sin(k * h / 2) ** 2 / h**2 * duration)
    exact = math.exp(-diffusivity * k**2 * duration)
    decay = config.salt_diffusivity * k**2 * duration
    time_error = decay**3 * (dt / duration) ** 2 / 12 if crank_nicolson else decay**2 * (dt / duration) / 2
    assert amplitude.item() == pytest.approx(discrete, rel=2 * time_error + 1e-12)
    assert amplitude.item() == pytest.approx(exact, rel=2 * (k * h) ** 2 / 12)  # second order in space
    assert solver.state.scalars[0, 1].mean().item() == pytest.approx(0.5, abs=1e-12)  # conserved


# ------------------------------------------------------------------------------------------------------
# the buoyancy
def _layers_with_a_wavy_interface(config: DDCConfig, salty_bottom: bool) -> FlowState:
    def salinity(x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
        below = (y < 0.02 * torch.cos(2 * math.pi * x / config.lx)).double()
        return below if salty_bottom else 1 - below

    return FlowState.from_fields(config, scalars={"S": salinity})


def test_salty_bottom_layers_stay_at_rest_below_the_thermal_onset():
    # Ra = 1500 on the full height is below the rigid-rigid onset 1708: heat conducts, and salt at the bottom is heavy
    config = DDCConfig(nx=16, ny=32, ra=1500, aspect=1.0)
    solver = BoussinesqSolver(config, 1, SchemeConfig(implicit_x=True), dtype=torch.float64, state=two_layer_salinity(config))
    solver.advance(3.0)
    assert kinetic_energy(solver.state).item() < 1e-24
    torch.testing.assert_close(solver.state.temperature, conduction_state(config).temperature, rtol=0, atol=1e-12)
    assert nusselt(solver.state, config).item() == pytest.approx(1.0, abs=1e-12)  # H = ly: conduction is 1

    energies = {}
    for salty_bottom in (True, False):
        state = _layers_with_a_wavy_interface(config, salty_bottom)
        solver = BoussinesqSolver(config, 1, SchemeConfig(implicit_x=True), dtype=torch.float64, state=state)
        energies[salty_bottom] = []
        for _ in range(6):
            solver.advance(1.0)
            energies[salty_bottom].append(kinetic_energy(solver.state).item())
    stable, unstable = energies[True], energies[False]
    # the displaced heavy bottom layer sloshes back and its motion dies away; a heavy top layer sinks
    assert stable[-1] < 0.75 * max(stable) and stable[-1] < 1e-6
    assert all(b > a for a, b in itertools.pairwise(unstable)) and unstable[-1] > 4 * unstable[0]


# ------------------------------------------------------------------------------------------------------
# diagnostics
def test_salinity_diagnostics_of_a_linear_profile():
    config = DDCConfig(nx=8, ny=16)
    y = cell_centres_y(config)
    lapse = 0.5 - y / config.ly  # S from 1 at the bottom to 0 at the top, dS/dy = -1 / ly
    state = FlowState.from_fields(config, scalars={"S": lapse[:, None].expand(config.ny, config.nx)})
    diffusivity = config.salt_diffusivity
    assert sherwood_midplane(state, config).item() == pytest.approx(1.0, rel=1e-12)  # H / ly = 1
    # the walls let no salt through: of the depth, half a cell at each wall carries none
    assert sherwood_volume(state, config).item() == pytest.approx(1.0 - config.dy / config.ly, rel=1e-12)
    assert sherwood_dissipation(state, config).item() == pytest.approx(1.0 - 1.0 / config.ny, rel=1e-12)
    assert scalar_variance(state, config).item() == pytest.approx((1 - 1 / config.ny**2) / 12, rel=1e-12)
    # an upward velocity at the mid-plane carries the mid-plane salinity 0.5 (the limited face value of a linear
    # profile is its interpolation)
    v = torch.zeros(1, config.ny + 1, config.nx, dtype=torch.float64)
    v[:, config.ny // 2] = 1e-3
    moving = dataclasses.replace(state, v=v)
    expected = (1e-3 * 0.5 + diffusivity / config.ly) / diffusivity
    assert sherwood_midplane(moving, config).item() == pytest.approx(expected, rel=1e-12)
    half = DDCConfig(nx=8, ny=16, height_unit="half")
    state = FlowState.from_fields(half, scalars={"S": (0.5 - cell_centres_y(half) / half.ly)[:, None].expand(16, 8)})
    assert sherwood_midplane(state, half).item() == pytest.approx(0.5)  # H / ly, as Nu
    with pytest.raises(ValueError, match="no scalar 'C'"):
        sherwood_volume(state, half, "C")


def test_two_layers_and_nusselt_normalisations():
    config = DDCConfig(nx=8, ny=16)
    state = two_layer_salinity(config)
    assert scalar_variance(state, config).item() == pytest.approx(0.25)
    # one face between 1 and 0 over dy: <|grad S|^2> = (1 / dy)^2 dy / ly
    assert sherwood_dissipation(state, config).item() == pytest.approx(1 / config.dy)
    assert nusselt(state, config).item() == pytest.approx(1.0) and nusselt_depth(state, config).item() == pytest.approx(1.0)
    half = DDCConfig(nx=8, ny=16, height_unit="half")
    assert nusselt(two_layer_salinity(half), half).item() == pytest.approx(0.5)


def test_scalar_flux_of_the_temperature_is_the_volume_nusselt_number(small_config):
    state = load_baseline(small_config)
    assert sherwood_volume(state, small_config, "T").item() == pytest.approx(
        nusselt_volume(state, small_config).item(), rel=1e-12
    )
    assert scalar_flux_profile(state, small_config, "T").shape == (1, small_config.ny + 1, small_config.nx)


# ------------------------------------------------------------------------------------------------------
# RBC unchanged, and the implicit x-diffusion
def test_rbc_has_no_tvd_scalar_and_keeps_its_steady_state(small_config):
    baseline = load_baseline(small_config)
    reference = nusselt(baseline, small_config).item()
    assert reference == pytest.approx(NU_48x32, abs=1e-5)
    for implicit_x in (False, True):
        # the steady state of the discrete equations does not depend on the time scheme
        solver = BoussinesqSolver(small_config, 1, SchemeConfig(implicit_x=implicit_x), dtype=torch.float64, state=baseline)
        assert not solver._has_tvd
        solver.advance(3.0)
        assert nusselt(solver.state, small_config).item() == pytest.approx(reference, rel=1e-7)
        torch.testing.assert_close(solver.state.scalars, baseline.scalars, rtol=0, atol=1e-6)


def test_implicit_x_diffusion_lifts_the_viscous_step_limit():
    # on the paper's 128x512 grid, Pr = 7: the explicit x-viscosity limits the step, f_x = nu dt / dx^2 below 1/4
    config = DDCConfig()
    state = stirred_state(config, amplitude=0.05)  # |v| up to 0.3, as in the developed flow
    explicit = BoussinesqSolver(config, 1, "ab2cn", dtype=torch.float64, state=state)
    implicit = BoussinesqSolver(config, 1, SchemeConfig(implicit_x=True), dtype=torch.float64, state=state)
    viscous_limit = 0.25 * config.dx**2 / config.viscosity
    assert viscous_limit == pytest.approx(1.7e-3, rel=0.01)
    assert explicit.stable_step().item() < viscous_limit
    assert implicit.stable_step().item() > 2 * explicit.stable_step().item()


def test_implicit_and_explicit_x_diffusion_give_the_same_flow():
    config = DDCConfig(nx=32, ny=128)
    state = stirred_state(config, amplitude=0.1)
    explicit = BoussinesqSolver(config, 1, "ab2cn", dtype=torch.float64, state=state)
    implicit = BoussinesqSolver(config, 1, SchemeConfig(implicit_x=True), dtype=torch.float64, state=state)
    explicit.advance(0.2)
    implicit.advance(0.2)
    # the same flow, to the schemes' time errors
    torch.testing.assert_close(implicit.state.u, explicit.state.u, rtol=0, atol=2e-4 * state.u.abs().max().item())


def test_environments_of_a_ddc_batch_are_independent():
    config = DDCConfig(nx=16, ny=64, ra=1e5)
    stirred = stirred_state(config)
    alone = BoussinesqSolver(config, 1, SchemeConfig(implicit_x=True), dtype=torch.float64, state=stirred)
    batch = BoussinesqSolver(config, 2, SchemeConfig(implicit_x=True), dtype=torch.float64, state=stirred)
    batch.reset_envs([1], stirred_state(config, amplitude=0.6))
    for _ in range(2):
        alone.advance(0.5)
        batch.advance(0.5)
    torch.testing.assert_close(batch.state.scalars[:1], alone.state.scalars, rtol=0, atol=1e-12)
    assert not torch.allclose(batch.state.scalars[1], batch.state.scalars[0])


def test_rbc_with_perturbation_under_implicit_x_stays_divergence_free(small_config):
    solver = BoussinesqSolver(
        small_config,
        1,
        SchemeConfig(implicit_x=True),
        dtype=torch.float64,
        state=perturbed_conduction_state(small_config, amplitude=0.5),
    )
    solver.advance(2.0)
    assert kinetic_energy(solver.state).item() > 1e-6
    assert max_divergence(solver.state, small_config).item() < 1e-10


@pytest.mark.slow
@pytest.mark.filterwarnings("error:torch.compile failed")
def test_compiled_ddc_step_matches_eager():
    config = DDCConfig(nx=16, ny=32, ra=1500, aspect=1.0)
    state = _layers_with_a_wavy_interface(config, salty_bottom=False)
    eager = BoussinesqSolver(config, 2, SchemeConfig(implicit_x=True), dtype=torch.float32, state=state)
    compiled = BoussinesqSolver(config, 2, SchemeConfig(implicit_x=True), dtype=torch.float32, state=state, compile=True)
    for solver in (eager, compiled):
        solver.advance(1.0)
    assert compiled.compiled
    torch.testing.assert_close(compiled.state.scalars, eager.state.scalars, rtol=0, atol=1e-5)
