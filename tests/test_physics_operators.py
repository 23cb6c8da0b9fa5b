"""Operators and direct solvers pinned on manufactured fields."""

import math

import pytest
import torch

from sb3_convection.physics.config import RBCConfig
from sb3_convection.physics.linear_solvers import (
    ImplicitXYDiffusion,
    ImplicitYDiffusion,
    MirrorHalves,
    PoissonSolver,
    cell_centred_second_difference,
    face_second_difference,
)
from sb3_convection.physics.operators import (
    d2x,
    divergence,
    gradient_x,
    gradient_y,
    pad_scalar_rows,
    pad_u,
    pad_x,
    tvd_advect_scalar,
)


def test_poisson_solver_inverts_the_projection_laplacian():
    config = RBCConfig(nx=24, ny=16)
    generator = torch.Generator().manual_seed(0)
    psi = torch.randn(3, config.ny, config.nx, dtype=torch.float64, generator=generator)
    psi -= psi.mean(dim=(-2, -1), keepdim=True)
    # div(grad psi) with zero wall-normal gradient, exactly the operator a projection applies
    zero = torch.zeros(3, 1, config.nx, dtype=torch.float64)
    grad_v = torch.cat((zero, gradient_y(psi, config.dy), zero), dim=-2)
    laplacian = divergence(gradient_x(psi, config.dx), grad_v, config.dx, config.dy)
    solver = PoissonSolver(config.nx, config.ny, config.dx, config.dy, torch.float64, "cpu")
    torch.testing.assert_close(solver.solve(laplacian), psi, rtol=0, atol=1e-11)


def test_mirror_halves_are_an_orthonormal_block_diagonalisation():
    mirror = MirrorHalves(8)
    x = torch.randn(3, 8, 5, dtype=torch.float64)
    halves = mirror.split(x)
    assert halves.shape == (3, 2, 4, 5)
    torch.testing.assert_close(mirror.merge(halves), x, rtol=0, atol=1e-14)
    torch.testing.assert_close(halves.square().sum(), x.square().sum())  # orthonormal: norms are kept
    matrix = cell_centred_second_difference(8, 0.25, 1.0, 1.0)
    # the blocks act on the halves as the matrix acts on the rows
    torch.testing.assert_close(mirror.merge(mirror.blocks(matrix) @ halves), matrix @ x, rtol=0, atol=1e-12)
    with pytest.raises(ValueError, match="reflection"):
        mirror.blocks(cell_centred_second_difference(8, 0.25, -1.0, 1.0))
    with pytest.raises(ValueError, match="even"):
        MirrorHalves(7)


@pytest.mark.parametrize("signs", [(-1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)])
def test_implicit_y_diffusion_solves_its_system(signs):
    matrix = cell_centred_second_difference(16, 0.1, *signs)
    solver = ImplicitYDiffusion(matrix, torch.float64, "cpu")
    rhs = torch.randn(4, 16, 8, dtype=torch.float64)
    a = torch.tensor([0.0, 1e-3, 0.1, 2.0], dtype=torch.float64).view(-1, 1, 1)
    x = solver.solve(rhs, solver.factor(a))
    residual = x - a * torch.matmul(matrix, x) - rhs
    assert residual.abs().max() < 1e-11


def test_second_differences_match_the_matrices():
    matrix = face_second_difference(5, 0.5)
    assert torch.equal(torch.diag(matrix), torch.full((5,), -8.0, dtype=torch.float64))
    dirichlet = cell_centred_second_difference(5, 1.0, -1.0, -1.0)
    assert dirichlet[0, 0] == -3 and dirichlet[-1, -1] == -3


def test_periodic_second_difference_of_a_sine():
    nx, lx = 64, 2 * math.pi
    dx = lx / nx
    x = torch.arange(nx, dtype=torch.float64) * dx
    u = torch.sin(3 * x).expand(1, 4, nx)
    exact = -4 * math.sin(1.5 * dx) ** 2 / dx**2 * torch.sin(3 * x)
    torch.testing.assert_close(d2x(pad_u(u), dx)[0, 1], exact, rtol=0, atol=1e-10)
    assert pad_x(u).shape == (1, 4, nx + 2)


@pytest.mark.parametrize("signs", [(-1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)])
def test_implicit_xy_diffusion_solves_its_system(signs):
    nx, dx = 12, 0.3
    matrix = cell_centred_second_difference(16, 0.1, *signs)
    solver = ImplicitXYDiffusion(matrix, nx, dx, torch.float64, "cpu")
    rhs = torch.randn(4, 16, nx, dtype=torch.float64, generator=torch.Generator().manual_seed(1))
    a = torch.tensor([0.0, 1e-3, 0.1, 2.0], dtype=torch.float64).view(-1, 1, 1)
    x = solver.solve(rhs, solver.factor(a))
    padded = torch.cat((x[..., -1:], x, x[..., :1]), dim=-1)
    d2x_x = (padded[..., 2:] - 2 * x + padded[..., :-2]) / dx**2
    residual = x - a * (torch.matmul(matrix, x) + d2x_x) - rhs
    assert residual.abs().max() < 1e-11
    # a stack of matrices, one per scalar (dimension -3), as the solver's scalars: (B, S, n, nx)
    stack = torch.stack((matrix, cell_centred_second_difference(16, 0.1, 1.0, 1.0)))
    stacked = ImplicitXYDiffusion(stack, nx, dx, torch.float64, "cpu")
    a = torch.tensor([0.05, 0.5], dtype=torch.float64).view(2, 1, 1, 1)
    rhs = rhs.view(2, 2, 16, nx)
    x = stacked.solve(rhs, stacked.factor(a))
    padded = torch.cat((x[..., -1:], x, x[..., :1]), dim=-1)
    residual = x - a * (torch.matmul(stack, x) + (padded[..., 2:] - 2 * x + padded[..., :-2]) / dx**2) - rhs
    assert residual.abs().max() < 1e-11


def test_the_increment_forms_keep_a_neumann_mean_exactly():
    # no flux at either wall: the mean is the matrix's null vector and passes through the solve unchanged
    n, nx = 32, 8
    matrix = cell_centred_second_difference(n, 1.0 / n, 1.0, 1.0)
    rhs = torch.rand(2, n, nx, dtype=torch.float32, generator=torch.Generator().manual_seed(2))
    a = torch.tensor([1e-3, 10.0], dtype=torch.float64).view(-1, 1, 1)
    y_solver = ImplicitYDiffusion(matrix, torch.float32, "cpu", increment=True)
    xy_solver = ImplicitXYDiffusion(matrix, nx, 0.2, torch.float32, "cpu")
    plain = ImplicitYDiffusion(matrix, torch.float32, "cpu")
    for solved in (y_solver.solve(rhs, y_solver.factor(a)), xy_solver.solve(rhs, xy_solver.factor(a))):
        torch.testing.assert_close(solved.double().sum(dim=(-2, -1)), rhs.double().sum(dim=(-2, -1)), rtol=1e-6, atol=0)
    torch.testing.assert_close(y_solver.solve(rhs, y_solver.factor(a)), plain.solve(rhs, plain.factor(a)), rtol=0, atol=1e-5)


def test_tvd_advection_translates_a_smooth_profile_and_keeps_a_step_bounded():
    # a uniform x-velocity (v = 0) carries a profile once around the periodic channel
    nx, ny, dx, dy = 64, 4, 1.0 / 64, 0.25
    x = (torch.arange(nx, dtype=torch.float64) + 0.5) * dx
    u = torch.full((1, ny, nx), 1.0, dtype=torch.float64)
    v = torch.zeros(1, ny + 1, nx, dtype=torch.float64)
    zero, one = torch.zeros(()), torch.ones(())

    def advance(s: torch.Tensor, steps: int, h: float) -> torch.Tensor:
        for _ in range(steps):  # Heun, the SSPRK(2, 2) of the solver's TVD scalars
            rate = tvd_advect_scalar(u, v, pad_scalar_rows(s, one, zero, one, zero), dx, dy)
            stage = s - h * rate
            s = 0.5 * s + 0.5 * (stage - h * tvd_advect_scalar(u, v, pad_scalar_rows(stage, one, zero, one, zero), dx, dy))
        return s

    smooth = (0.5 + 0.4 * torch.sin(2 * math.pi * x)).expand(1, 1, ny, nx)
    once_around = advance(smooth, 128, 1.0 / 128)  # Courant number 1/2
    # the limiter clips the extrema a little; first-order upwinding would lose 14 % of the amplitude
    assert (once_around - smooth).abs().max() < 0.02
    step = (x < 0.5).double().expand(1, 1, ny, nx)
    moved = advance(step, 64, 0.25 / 64)
    assert moved.min() >= -1e-15 and moved.max() <= 1.0 + 1e-15
    # moved by a quarter: [0, 1/2) is now [1/4, 3/4)
    assert moved[0, 0, 0, 40].item() == pytest.approx(1.0, abs=1e-3) and moved[0, 0, 0, 8].item() == pytest.approx(
        0.0, abs=1e-3
    )
    torch.testing.assert_close(moved.sum(), step.sum(), rtol=1e-14, atol=0)
