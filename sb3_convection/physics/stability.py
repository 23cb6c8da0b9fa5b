r"""Linear stability of the time schemes: the largest stable step of an advection-diffusion equation.

Von Neumann analysis with frozen coefficients. A field ``s`` advected by a locally constant velocity
``(u, v)`` and diffused with diffusivity ``k`` is discretised as in :mod:`sb3_convection.physics.operators`
(centred fluxes, 3-point Laplacians). A Fourier mode ``exp(i (theta_x x / dx + theta_y y / dy))``,
``theta_x, theta_y in [0, pi]``, then obeys, per step of size ``dt``,

.. code-block:: text

    (1 + beta) z^2 - (1 - beta + 3 mu / 2) z + mu / 2 = 0,

    mu   = -i (c_x sin theta_x + c_y sin theta_y) - 4 f_x sin^2(theta_x / 2)   [- 4 f_y sin^2(theta_y / 2)]
    beta = 2 f_y sin^2(theta_y / 2)                                             [0]

with the Courant numbers ``c_x = |u| dt / dx``, ``c_y = |v| dt / dy`` and the Fourier numbers
``f_x = k dt / dx^2``, ``f_y = k dt / dy^2``: ``mu`` holds the Adams-Bashforth 2 (explicit) terms and
``beta`` the Crank-Nicolson y-diffusion of ``"ab2cn"``; the bracketed terms are the ``"paper"`` scheme,
explicit in y too. With the x-diffusion implicit as well (``SchemeConfig.implicit_x``) its term moves from
``mu`` to ``beta``: ``mu = -i (c_x sin theta_x + c_y sin theta_y)`` and
``beta = 2 f_x sin^2(theta_x / 2) + 2 f_y sin^2(theta_y / 2)``. The step is stable for the mode when both
roots satisfy ``|z| <= 1``.

Two facts make this analysis, and not the separate limits ``c <= C`` and ``f_x <= 1/4``, the bound:

* Pure diffusion of the ``theta_x = pi`` mode (``mu = -4 f_x``) is stable up to ``f_x = 1/4``, but there
  AB2's stability region narrows to a point: the same mode with y-advection (``theta_y`` near ``pi/2``,
  where the implicit damping ``beta`` is moderate) leaves it at Fourier numbers well below 1/4.
* On the imaginary axis (advection without diffusion) AB2 is weakly unstable, ``|z| = 1 + c^4/4 + ...``;
  the explicit and implicit diffusion of the same mode must outweigh that.

Written in the cell Peclet numbers ``P_x = |u| dx / k``, ``P_y = |v| dy / k`` and ``r = dx / dy``, every
coefficient is ``f_x`` times a function of ``(P_x, P_y, r)`` (``c_x = f_x P_x``, ``c_y = f_x r^2 P_y``,
``f_y = f_x r^2``), so the largest stable ``f_x``, :func:`stable_fourier_number`, depends only on the cell
Peclet numbers and the grid's aspect ratio, and one table of it serves every diffusivity
(:class:`StabilityTable`). The solver applies it with the velocity of each cell (the frozen coefficients
are local: where ``|v|`` peaks, in a plume, ``|u|`` is small, and near the walls the other way round) and
every diffusivity of the equations (viscosity and each scalar's), and takes the smallest step.

With both diffusions implicit, pure diffusion is stable at any step and only the advection limits it: the
diffusion damps AB2's weak instability on the imaginary axis, so the stable ``f_x`` falls with the cell
Peclet numbers, about as ``P^(-4/3)`` where they are large (the growth ``(c theta)^4 / 4`` of a mode against
its damping ``f theta^2``), and grows without bound as they vanish (the table's first node then gives a
smaller, safe, step). A scalar advected by the TVD scheme (:class:`~sb3_convection.physics.config.ScalarSpec`)
takes no part in this analysis of its advection: its own Runge-Kutta step is bounded by construction up to the
Courant limit, and only its diffusion is looked up, at zero Peclet number.
"""

from __future__ import annotations

import functools
import math

import numpy as np
import torch

Tensor = torch.Tensor

# the roots of the theta = 0 mode are 1 and 0; round-off puts |z| a few ulps from 1
STABLE_MODULUS = 1.0 + 1e-12
# the bisection's bounds on f_x; with implicit x- and y-diffusion pure diffusion has no limit, and this cap
# (a step of 1e6 dx^2 / k) stands for none
SMALLEST_FOURIER = 1e-9
LARGEST_IMPLICIT_FOURIER = 1e6
TABLE_WAVENUMBERS = 33  # theta nodes per direction of the table's analysis, 0 to pi
# table nodes in log10 of the cell Peclet numbers; below the first node the first is used (advection
# is negligible there and the limit is flat), above the last the table extrapolates its power law (a
# cell Peclet number of 1e6 is far beyond what centred differences resolve)
TABLE_LOG_PECLET = np.linspace(-2.0, 6.0, 33)
# the step the table gives is this fraction of the interpolated one: it covers the interpolation between
# nodes and wavenumbers between the analysis nodes (checked against finer analyses in the tests)
TABLE_SAFETY = 0.99


def amplification(
    courant_x: np.ndarray,
    courant_y: np.ndarray,
    fourier_x: np.ndarray,
    fourier_y: np.ndarray,
    theta_x: np.ndarray,
    theta_y: np.ndarray,
    implicit_y: bool = True,
    implicit_x: bool = False,
) -> np.ndarray:
    """The larger root modulus ``|z|`` of the characteristic equation in the module docstring (broadcast).

    :param courant_x: ``|u| dt / dx``.
    :param courant_y: ``|v| dt / dy``.
    :param fourier_x: ``k dt / dx^2``.
    :param fourier_y: ``k dt / dy^2``.
    :param theta_x: ``k_x dx`` of the mode, in ``[0, pi]``.
    :param theta_y: ``k_y dy`` of the mode, in ``[0, pi]``.
    :param implicit_y: Crank-Nicolson y-diffusion (``"ab2cn"``), else explicit (``"paper"``).
    :param implicit_x: Crank-Nicolson x-diffusion too (``SchemeConfig.implicit_x``; needs ``implicit_y``).
    """
    if implicit_x and not implicit_y:
        raise ValueError("implicit x-diffusion is analysed with implicit y-diffusion only")
    diffusion_x = 4 * fourier_x * np.sin(theta_x / 2) ** 2
    diffusion_y = 4 * fourier_y * np.sin(theta_y / 2) ** 2
    mu = -1j * (courant_x * np.sin(theta_x) + courant_y * np.sin(theta_y))
    if implicit_x:
        beta = 0.5 * (diffusion_x + diffusion_y)
    elif implicit_y:
        mu, beta = mu - diffusion_x, 0.5 * diffusion_y
    else:
        mu, beta = mu - diffusion_x - diffusion_y, 0.0 * diffusion_y
    a, b, c = 1 + beta, -(1 - beta + 1.5 * mu), 0.5 * mu
    root = np.sqrt(b * b - 4 * a * c + 0j)
    return np.maximum(np.abs(-b + root), np.abs(-b - root)) / (2 * a)


def max_amplification(
    courant_x: float,
    courant_y: float,
    fourier_x: float,
    fourier_y: float,
    implicit_y: bool = True,
    n_wavenumbers: int = 257,
    implicit_x: bool = False,
) -> float:
    """The largest ``|z|`` over ``n_wavenumbers x n_wavenumbers`` modes of ``[0, pi]^2`` (see :func:`amplification`)."""
    theta = np.linspace(0.0, math.pi, n_wavenumbers)
    modulus = amplification(courant_x, courant_y, fourier_x, fourier_y, theta[:, None], theta[None, :], implicit_y, implicit_x)
    return float(modulus.max())


def stable_fourier_number(
    peclet_x: np.ndarray,
    peclet_y: np.ndarray,
    aspect: float,
    implicit_y: bool = True,
    n_wavenumbers: int = TABLE_WAVENUMBERS,
    iterations: int = 40,
    implicit_x: bool = False,
) -> np.ndarray:
    """The largest stable ``f_x = k dt / dx^2`` for the cell Peclet numbers ``(P_x, P_y)`` (broadcast together).

    Bisection in ``log f_x`` between ``1e-9`` and pure diffusion's limit, above every other: ``1/4`` with CN
    in y, ``1 / (4 (1 + (dx/dy)^2))`` fully explicit, and :data:`LARGEST_IMPLICIT_FOURIER` with CN in both
    directions (stable at any step). On ``n_wavenumbers`` modes per direction; the result is stable on those
    modes. The stable set of ``f_x`` is an interval from 0 (checked on fine scans of ``f_x`` in the tests), so
    the bisection finds its end.

    :param peclet_x: ``|u| dx / k``.
    :param peclet_y: ``|v| dy / k``.
    :param aspect: ``dx / dy``.
    :param implicit_y: as in :func:`amplification`.
    :param implicit_x: as in :func:`amplification`.
    """
    peclet_x, peclet_y = np.broadcast_arrays(np.asarray(peclet_x, dtype=np.float64), np.asarray(peclet_y, dtype=np.float64))
    theta = np.linspace(0.0, math.pi, n_wavenumbers)
    theta_x, theta_y = theta[:, None, None], theta[None, :, None]
    px, py, r2 = peclet_x.reshape(-1), peclet_y.reshape(-1), aspect**2
    low = np.full(px.shape, math.log(SMALLEST_FOURIER))
    top = LARGEST_IMPLICIT_FOURIER if implicit_x else 0.25 if implicit_y else 0.25 / (1 + r2)
    high = np.full(px.shape, math.log(top))

    def stable(log_fourier: np.ndarray) -> np.ndarray:
        f = np.exp(log_fourier)
        modulus = amplification(f * px, f * r2 * py, f, f * r2, theta_x, theta_y, implicit_y, implicit_x)
        return modulus.max(axis=(0, 1)) <= STABLE_MODULUS

    top_stable = stable(high)
    for _ in range(iterations):
        middle = 0.5 * (low + high)
        ok = stable(middle)
        low, high = np.where(ok, middle, low), np.where(ok, high, middle)
    return np.exp(np.where(top_stable, high, low)).reshape(peclet_x.shape)


class StabilityTable:
    """:func:`stable_fourier_number` tabulated over the cell Peclet numbers, for lookups inside a compiled step.

    Nodes at ``log10 P`` in :data:`TABLE_LOG_PECLET` on both axes; a lookup interpolates ``log f_x``
    bilinearly in ``log P`` and scales by :data:`TABLE_SAFETY`.

    :param aspect: ``dx / dy`` of the grid.
    :param implicit_y: as in :func:`amplification`.
    :param dtype: floating type of the lookups.
    :param device: where the table lives.
    :param implicit_x: as in :func:`amplification`.
    """

    def __init__(
        self, aspect: float, implicit_y: bool, dtype: torch.dtype, device: torch.device | str, implicit_x: bool = False
    ) -> None:
        table = _log_fourier_table(round(aspect, 12), implicit_y, implicit_x)
        self.log_table = torch.tensor(table, dtype=dtype, device=device).flatten()
        self.n_nodes = len(TABLE_LOG_PECLET)
        self.first = float(TABLE_LOG_PECLET[0] * math.log(10))
        self.spacing = float((TABLE_LOG_PECLET[1] - TABLE_LOG_PECLET[0]) * math.log(10))

    def stable_fourier(self, peclet_x: Tensor, peclet_y: Tensor) -> Tensor:
        """The stable ``f_x`` for cell Peclet numbers of any (equal) shape."""
        tiny = math.exp(self.first)

        def coordinate(peclet: Tensor) -> tuple[Tensor, Tensor]:
            # a non-finite velocity (caught by the solver's checks) must still index the table
            position = (peclet.clamp_min(tiny).log() - self.first) / self.spacing
            position = position.nan_to_num(0.0).clamp(0.0, 2.0 * self.n_nodes)
            index = position.floor().clamp(max=self.n_nodes - 2)
            return index.long(), position - index  # beyond the last node the fraction exceeds 1: extrapolation

        (i, fi), (j, fj) = coordinate(peclet_x), coordinate(peclet_y)
        n, table = self.n_nodes, self.log_table
        corner = i * n + j
        log_fourier = (
            (1 - fi) * (1 - fj) * table[corner]
            + (1 - fi) * fj * table[corner + 1]
            + fi * (1 - fj) * table[corner + n]
            + fi * fj * table[corner + n + 1]
        )
        return TABLE_SAFETY * log_fourier.exp()


@functools.lru_cache(maxsize=8)
def _log_fourier_table(aspect: float, implicit_y: bool, implicit_x: bool = False) -> np.ndarray:
    """``log f_x`` at the table's nodes, ``(n, n)`` over ``(log10 P_x, log10 P_y)``; computed once per process."""
    peclet = 10.0**TABLE_LOG_PECLET
    # the implicit scheme's range of f_x is 35 e-folds wide, against 19: more halvings for the same resolution
    iterations = 26 if implicit_x else 24
    fourier = stable_fourier_number(
        peclet[:, None], peclet[None, :], aspect, implicit_y, iterations=iterations, implicit_x=implicit_x
    )
    return np.log(fourier)
