"""Operators and direct solvers pinned on manufactured fields."""

import math

import pytest
import torch

from sb3_convection.physics.config import RBCConfig
from sb3_convection.physics.linear_solvers import (
    ImplicitYDiffusion,
    MirrorHalves,
    PoissonSolver,
    cell_centred_second_difference,
    face_second_difference,
)
from sb3_convection.physics.operators import d2x, divergence, gradient_x, gradient_y, pad_u, pad_x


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
