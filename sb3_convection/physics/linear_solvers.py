"""Direct solvers for the pressure Poisson equation and the implicit diffusion (in y, or in x and y).

Both act on whole batches with precomputed factors and no Python loop over rows or wavenumbers:

* the y second-difference matrices are symmetric, so ``M = Q diag(lambda) Q^T`` once (dense ``eigh`` is
  exact and cheap at these sizes). The dense inverse ``(I - a M)^{-1} = Q diag(1 / (1 - a lambda)) Q^T`` of each
  environment's step size ``a`` is formed once per step size (a step is held for many steps, see
  :meth:`BoussinesqSolver.advance`), and a solve is then one small matrix product per environment;
* the pressure equation is diagonal in x after an FFT (the periodic 3-point Laplacian has eigenvalues
  ``-4 sin^2(pi k / nx) / dx^2``), and per wavenumber ``k`` the y part uses the eigenvectors of the Neumann
  matrix: ``psi_k = Q ((Q^T r_k) / (lambda + lambda_k))``. The x and y transforms commute, and the y transform
  is the same for every environment, so it comes first (and last), as one product over the whole batch.
  The Neumann matrix is symmetric under the reflection about the mid-plane, so in the basis of even and
  odd parts (:class:`MirrorHalves`) it splits into two half-size blocks, and each transform is two
  half-size products: a quarter of the arithmetic of a dense one.

The implicit y-diffusion is not split the same way: the split reads the right-hand side at two rows,
which the compiled step then computes twice, and that costs more than the halved product saves.

The implicit x- and y-diffusion (:class:`ImplicitXYDiffusion`) is diagonal in the same basis as the pressure
equation, the x-Fourier modes times the eigenvectors of the y matrix, so its "factor" is a table of
``1 / (1 - a (lambda_j + lambda_k)) - 1`` and a solve adds the right-hand side's transform there and back,
scaled by it, to the right-hand side.
"""

from __future__ import annotations

import math

import torch

Tensor = torch.Tensor


def cell_centred_second_difference(n: int, dy: float, bottom_sign: float, top_sign: float) -> Tensor:
    """y second difference of a cell-centred field whose ghost cells are ``sign * s_wall_cell + offset``.

    The offsets (wall values) are affine and handled by the caller; ``sign = -1`` is Dirichlet and ``+1``
    Neumann.
    """
    matrix = torch.zeros(n, n, dtype=torch.float64)
    index = torch.arange(n)
    matrix[index, index] = -2.0
    matrix[index[:-1], index[1:]] = 1.0
    matrix[index[1:], index[:-1]] = 1.0
    matrix[0, 0] += bottom_sign
    matrix[-1, -1] += top_sign
    return matrix / dy**2


def face_second_difference(n: int, dy: float) -> Tensor:
    """y second difference at the ``n`` interior faces between two walls with homogeneous Dirichlet values."""
    return cell_centred_second_difference(n, dy, 0.0, 0.0)


class MirrorHalves:
    """Orthonormal even and odd parts of an even number ``n`` of rows (dimension -2) about the middle.

    :meth:`split` maps ``(..., n, k)`` to ``(..., 2, n/2, k)``: the even part ``(x_j + x_{n-1-j}) / sqrt(2)`` and
    the odd part ``(x_j - x_{n-1-j}) / sqrt(2)``, ``j < n/2``. :meth:`merge` is its inverse. A matrix that
    commutes with the reflection (the same boundary condition at both ends) is block diagonal in this basis
    (:meth:`blocks`).

    :param n: number of rows, even.
    """

    def __init__(self, n: int) -> None:
        if n % 2:
            raise ValueError(f"the number of rows must be even, got {n}")
        self.half = n // 2

    def split(self, x: Tensor) -> Tensor:
        low, high = x[..., : self.half, :], x[..., self.half :, :].flip(-2)
        return torch.stack((low + high, low - high), dim=-3) * math.sqrt(0.5)

    def merge(self, halves: Tensor) -> Tensor:
        even, odd = halves[..., 0, :, :], halves[..., 1, :, :]
        return torch.cat((even + odd, (even - odd).flip(-2)), dim=-2) * math.sqrt(0.5)

    def blocks(self, matrix: Tensor) -> Tensor:
        """``(2, n/2, n/2)``: the even and odd blocks of an ``(n, n)`` matrix that commutes with the reflection."""
        if not torch.allclose(matrix, matrix.flip(-2, -1), rtol=0, atol=1e-12 * float(matrix.abs().max())):
            raise ValueError("the matrix does not commute with the reflection about the middle")
        basis = self.split(torch.eye(2 * self.half, dtype=matrix.dtype, device=matrix.device))  # (2, n/2, n)
        return basis @ matrix @ basis.transpose(-1, -2)


class ImplicitYDiffusion:
    """Solves ``(I - a M) x = r`` along dimension -2 for symmetric ``M`` and any per-environment ``a``.

    :param matrices: ``(n, n)`` or a stack ``(S, n, n)`` (one per scalar; the stack dimension then matches
        dimension -3 of the right-hand side).
    :param dtype: floating type of the factors.
    :param device: where the factors live.
    :param increment: form ``(I - a M)^{-1} - I`` and add ``r`` to its product (see :meth:`solve`), for matrices
        with a null vector, whose component the solve must keep exactly.
    """

    def __init__(self, matrices: Tensor, dtype: torch.dtype, device: torch.device | str, increment: bool = False) -> None:
        eigenvalues, eigenvectors = torch.linalg.eigh(matrices.to(torch.float64))
        # kept in float64: the inverses are formed rarely and rounded once, to the solver's dtype
        self.dtype = dtype
        self.increment = increment
        self.eigenvalues = eigenvalues.unsqueeze(-2).to(device=device)  # (..., 1, n)
        self.eigenvectors = eigenvectors.to(device=device)

    def factor(self, a: Tensor) -> Tensor:
        """The inverses ``(I - a M)^{-1}``, ``(..., n, n)``, for ``a`` broadcastable to ``(..., 1, 1)`` (less ``I`` with
        ``increment``)."""
        a = a.to(torch.float64)
        if self.increment:
            scaled = self.eigenvectors * (a * self.eigenvalues / (1.0 - a * self.eigenvalues))
        else:
            scaled = self.eigenvectors / (1.0 - a * self.eigenvalues)
        inverse = torch.matmul(scaled, self.eigenvectors.transpose(-1, -2))
        # the entries decay geometrically away from the diagonal: those below eps^2 add nothing but would
        # round to subnormal numbers, which slow matrix products down many times
        negligible = inverse.abs() < torch.finfo(self.dtype).eps ** 2
        return inverse.masked_fill(negligible, 0.0).to(self.dtype)

    def solve(self, rhs: Tensor, inverse: Tensor) -> Tensor:
        """:param rhs: ``(..., n, nx)``. :param inverse: from :meth:`factor`. :return: the solution.

        With ``increment`` the solution is ``r + ((I - a M)^{-1} - I) r``: the rounding of the factor then scales
        with ``a M`` instead of ``I``, so that a null vector of ``M`` (the mean of a scalar with no-flux walls,
        which diffusion must conserve) passes unchanged to round-off; with the inverse itself, its rounding
        would change the mean by a fixed fraction, of order the machine epsilon, at every step.
        """
        if self.increment:
            return rhs + torch.matmul(inverse, rhs)
        return torch.matmul(inverse, rhs)


def periodic_second_difference_eigenvalues(nx: int, dx: float) -> Tensor:
    """``(nx // 2 + 1,)`` float64: the eigenvalues ``-4 sin^2(pi k / nx) / dx^2`` of the periodic 3-point ``d2x``.

    Its eigenvectors are the Fourier modes ``exp(2 pi i k j / nx)``, ``k = 0 .. nx // 2`` (those of a real
    field's ``rfft``).
    """
    wavenumbers = torch.arange(nx // 2 + 1, dtype=torch.float64)
    return -4.0 * torch.sin(math.pi * wavenumbers / nx) ** 2 / dx**2


class ImplicitXYDiffusion:
    """Solves ``(I - a (M + D_x)) x = r`` for symmetric ``M`` along dimension -2 and the periodic ``d2x`` along -1.

    ``D_x`` is diagonal in the x-Fourier modes and ``M = Q diag(lambda) Q^T``, so the solution is
    ``r + Q irfft(rfft(Q^T r) g)`` with ``g = 1 / (1 - a (lambda_j + lambda_k)) - 1``: two products with ``Q``
    shared by every environment and step size, and two real FFTs. The per-environment part, :meth:`factor`, is
    only the table of ``g``, cheap to re-form whenever a step size changes.

    :param matrices: ``(n, n)`` or a stack ``(S, n, n)`` (one per scalar; the stack dimension then matches
        dimension -3 of the right-hand side).
    :param nx: points along dimension -1 (periodic).
    :param dx: their spacing.
    :param dtype: floating type of the transforms and factors.
    :param device: where they live.
    """

    def __init__(self, matrices: Tensor, nx: int, dx: float, dtype: torch.dtype, device: torch.device | str) -> None:
        eigenvalues, eigenvectors = torch.linalg.eigh(matrices.to(torch.float64))
        self.nx = nx
        self.dtype = dtype
        # (..., n, nkx) float64: the eigenvalues of M + D_x on the product basis
        self.eigenvalues = (eigenvalues[..., :, None] + periodic_second_difference_eigenvalues(nx, dx)).to(device=device)
        self.eigenvectors = eigenvectors.to(dtype=dtype, device=device).contiguous()
        self.eigenvectors_t = eigenvectors.transpose(-1, -2).to(dtype=dtype, device=device).contiguous()

    def factor(self, a: Tensor) -> Tensor:
        """``(..., n, nkx, 1)``: ``1 / (1 - a (lambda_j + lambda_k)) - 1`` for ``a`` broadcastable to ``(..., 1, 1)``.

        The trailing dimension multiplies the real and imaginary parts of the spectrum alike.
        """
        scaled = a.to(torch.float64) * self.eigenvalues
        return (scaled / (1.0 - scaled)).unsqueeze(-1).to(self.dtype)

    def solve(self, rhs: Tensor, factor: Tensor) -> Tensor:
        """:param rhs: ``(..., n, nx)``. :param factor: from :meth:`factor`. :return: the solution.

        It is ``r`` plus the transformed increment, as :meth:`ImplicitYDiffusion.solve` with ``increment``: a
        null mode of ``M + D_x`` (the mean of a scalar with no-flux walls) passes unchanged to round-off.
        """
        modal = torch.matmul(self.eigenvectors_t, rhs)
        # the spectrum as real pairs: the compiled step leaves complex arithmetic to ATen, but not this product
        spectrum = torch.view_as_real(torch.fft.rfft(modal, dim=-1)) * factor
        solved = torch.fft.irfft(torch.view_as_complex(spectrum.contiguous()), n=self.nx, dim=-1)
        return rhs + torch.matmul(self.eigenvectors, solved)


class PoissonSolver:
    """Solves ``lap psi = r`` at the cell centres: periodic in x, homogeneous Neumann at both walls.

    The solution has zero mean (the compatible right-hand side of a projection has zero mean).

    :param nx: cells in x.
    :param ny: cells in y.
    :param dx: x spacing.
    :param dy: y spacing.
    :param dtype: floating type.
    :param device: where the factors live.
    """

    def __init__(self, nx: int, ny: int, dx: float, dy: float, dtype: torch.dtype, device: torch.device | str) -> None:
        self.nx = nx
        self.mirror = MirrorHalves(ny)
        eigenvalues, eigenvectors = torch.linalg.eigh(self.mirror.blocks(cell_centred_second_difference(ny, dy, 1.0, 1.0)))
        x_eigenvalues = periodic_second_difference_eigenvalues(nx, dx)
        denominator = eigenvalues[..., None] + x_eigenvalues  # (2, ny/2, nkx)
        # the constant mode (k = 0 and the null vector of the Neumann matrix, which is even) is the free constant of psi
        null_mode = denominator.abs() < 1e-8 / min(dx, dy) ** 2
        inverse = torch.where(null_mode, torch.zeros_like(denominator), 1.0 / denominator)
        self.inverse = inverse[:, :, None, :, None].to(dtype=dtype, device=device)  # (2, ny/2, 1, nkx, 1) over (re, im)
        self.eigenvectors = eigenvectors.to(dtype=dtype, device=device).contiguous()
        self.eigenvectors_t = eigenvectors.transpose(-1, -2).to(dtype=dtype, device=device).contiguous()

    def solve(self, rhs: Tensor) -> Tensor:
        """:param rhs: ``(..., ny, nx)``. :return: ``psi`` of the same shape."""
        lead, plane = rhs.shape[:-2], rhs.shape[-2:]
        halves = self.mirror.split(rhs.reshape(-1, *plane)).permute(1, 2, 0, 3)  # (2, ny/2, N, nx) for N fields
        shape = halves.shape
        modal = torch.matmul(self.eigenvectors_t, halves.reshape(*shape[:2], -1)).reshape(shape)
        spectrum = torch.view_as_real(torch.fft.rfft(modal, dim=-1)) * self.inverse
        solved = torch.fft.irfft(torch.view_as_complex(spectrum.contiguous()), n=self.nx, dim=-1)
        psi = torch.matmul(self.eigenvectors, solved.reshape(*shape[:2], -1)).reshape(shape)
        return self.mirror.merge(psi.permute(2, 0, 1, 3)).reshape(*lead, *plane)
