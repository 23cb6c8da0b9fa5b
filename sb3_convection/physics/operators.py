"""Second-order finite-difference operators on the staggered (MAC) grid.

Layout, with ``B`` environments in the leading dimension and ``S`` scalars::

    u  (B, ny,   nx)      x-velocity on vertical faces    (x_i = i dx,        y_j = -Ly/2 + (j + 1/2) dy)
    v  (B, ny+1, nx)      y-velocity on horizontal faces  (x_i = (i + 1/2) dx, y_j = -Ly/2 + j dy),
                          rows 0 and ny are the walls and stay zero
    s  (B, S, ny, nx)     scalars at cell centres          (x_i = (i + 1/2) dx, y_j = -Ly/2 + (j + 1/2) dy)
    p  (B, ny,   nx)      pressure at cell centres

The stencils read from ghost-padded copies (one column each side for the periodic x direction and one row
each side for the walls) through plain slices: a compiled stencil of slices vectorises about ten times
better than one of ``torch.roll`` calls. Each field is padded once per step.

Advection is in divergence form with centred averages (energy conserving for a discretely
divergence-free velocity), as in Harlow & Welch's MAC scheme. A scalar may instead be advected with
upwind-biased, flux-limited face values (:func:`tvd_advect_scalar`), which keep it within its bounds.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

Tensor = torch.Tensor


def pad_x(field: Tensor) -> Tensor:
    """Append one periodic ghost column on each side of the last dimension."""
    return torch.cat((field[..., -1:], field, field[..., :1]), dim=-1)


def _pad_rows(field: Tensor, bottom: Tensor, top: Tensor) -> Tensor:
    """Stack the rows ``bottom``, ``field``, ``top`` along dimension -2.

    A sum of zero-padded pieces rather than ``torch.cat``: a compiled consumer computes it in place, where a
    cat would be materialised once more before the x padding (about 35 % more time for the padding).
    """
    n = field.shape[-2]
    return F.pad(field, (0, 0, 1, 1)) + F.pad(bottom, (0, 0, 0, n + 1)) + F.pad(top, (0, 0, n + 1, 0))


def pad_scalar_rows(s: Tensor, bottom_sign: Tensor, bottom_offset: Tensor, top_sign: Tensor, top_offset: Tensor) -> Tensor:
    """Ghost-pad scalars in y only (one row at each wall, as in :func:`pad_scalar`), for :func:`tvd_advect_scalar`."""
    return _pad_rows(s, bottom_sign * s[..., :1, :] + bottom_offset, top_sign * s[..., -1:, :] + top_offset)


def pad_u(u: Tensor) -> Tensor:
    """Ghost-pad ``u``: periodic in x, no-slip walls (the ghost row mirrors ``u`` with a sign change)."""
    return pad_x(_pad_rows(u, -u[..., :1, :], -u[..., -1:, :]))


def pad_scalar(s: Tensor, bottom_sign: Tensor, bottom_offset: Tensor, top_sign: Tensor, top_offset: Tensor) -> Tensor:
    """Ghost-pad scalars: periodic in x, ``ghost = sign * s_wall_cell + offset`` at each wall.

    Dirichlet value ``w`` gives ``sign = -1, offset = 2w``; Neumann gradient ``g`` gives ``sign = +1`` and
    ``offset = -g dy`` (bottom) or ``+g dy`` (top). See :func:`wall_ghost_coefficients`.
    """
    bottom = bottom_sign * s[..., :1, :] + bottom_offset
    top = top_sign * s[..., -1:, :] + top_offset
    return pad_x(_pad_rows(s, bottom, top))


def d2x(padded: Tensor, dx: float) -> Tensor:
    """Second x-difference at the interior of a field padded by one row and one column on each side."""
    core = padded[..., 1:-1, 1:-1]
    return (padded[..., 1:-1, 2:] - 2 * core + padded[..., 1:-1, :-2]) / dx**2


def d2y(padded: Tensor, dy: float) -> Tensor:
    """Second y-difference at the interior of a field padded by one row and one column on each side."""
    core = padded[..., 1:-1, 1:-1]
    return (padded[..., 2:, 1:-1] - 2 * core + padded[..., :-2, 1:-1]) / dy**2


def d2x_v(v_padded: Tensor, dx: float) -> Tensor:
    """Second x-difference of ``v`` at the interior faces (``v_padded`` is padded in x only)."""
    core = v_padded[..., 1:-1, 1:-1]
    return (v_padded[..., 1:-1, 2:] - 2 * core + v_padded[..., 1:-1, :-2]) / dx**2


def d2y_v(v: Tensor, dy: float) -> Tensor:
    """Second y-difference of ``v`` at the interior faces (the wall rows are the Dirichlet values)."""
    return (v[..., 2:, :] - 2 * v[..., 1:-1, :] + v[..., :-2, :]) / dy**2


def advect_u(u_padded: Tensor, v_padded: Tensor, dx: float, dy: float) -> Tensor:
    """``d(uu)/dx + d(uv)/dy`` at the u faces."""
    u_c = u_padded[..., 1:-1, 1:-1]
    u_east = 0.5 * (u_c + u_padded[..., 1:-1, 2:])
    u_west = 0.5 * (u_padded[..., 1:-1, :-2] + u_c)
    # corners above and below the u face: u averaged in y, v averaged in x over the cells i-1 and i
    u_north = 0.5 * (u_c + u_padded[..., 2:, 1:-1])
    u_south = 0.5 * (u_padded[..., :-2, 1:-1] + u_c)
    v_north = 0.5 * (v_padded[..., 1:, :-2] + v_padded[..., 1:, 1:-1])
    v_south = 0.5 * (v_padded[..., :-1, :-2] + v_padded[..., :-1, 1:-1])
    return (u_east**2 - u_west**2) / dx + (u_north * v_north - u_south * v_south) / dy


def advect_v(u_padded: Tensor, v_padded: Tensor, dx: float, dy: float) -> Tensor:
    """``d(uv)/dx + d(vv)/dy`` at the interior v faces (rows 1 .. ny-1)."""
    # corners east and west of the v face: u averaged in y over the cells j-1 and j, v averaged in x
    u_east = 0.5 * (u_padded[..., 1:-2, 2:] + u_padded[..., 2:-1, 2:])
    u_west = 0.5 * (u_padded[..., 1:-2, 1:-1] + u_padded[..., 2:-1, 1:-1])
    v_core = v_padded[..., 1:-1, 1:-1]
    v_east = 0.5 * (v_core + v_padded[..., 1:-1, 2:])
    v_west = 0.5 * (v_padded[..., 1:-1, :-2] + v_core)
    v_centre = 0.5 * (v_padded[..., :-1, 1:-1] + v_padded[..., 1:, 1:-1])
    return (u_east * v_east - u_west * v_west) / dx + (v_centre[..., 1:, :] ** 2 - v_centre[..., :-1, :] ** 2) / dy


def advect_scalar(u_padded: Tensor, v_padded: Tensor, s_padded: Tensor, dx: float, dy: float) -> Tensor:
    """``d(us)/dx + d(vs)/dy`` at the cell centres, for every scalar (dimension -3 of ``s_padded``)."""
    u_c = u_padded[..., 1:-1, 1:-1].unsqueeze(-3)
    u_e = u_padded[..., 1:-1, 2:].unsqueeze(-3)
    v_n = v_padded[..., 1:, 1:-1].unsqueeze(-3)
    v_s = v_padded[..., :-1, 1:-1].unsqueeze(-3)
    s_c = s_padded[..., 1:-1, 1:-1]
    flux_x = u_e * (s_c + s_padded[..., 1:-1, 2:]) - u_c * (s_padded[..., 1:-1, :-2] + s_c)
    flux_y = v_n * (s_c + s_padded[..., 2:, 1:-1]) - v_s * (s_padded[..., :-2, 1:-1] + s_c)
    return 0.5 * (flux_x / dx + flux_y / dy)


def van_leer_slope(backward: Tensor, forward: Tensor) -> Tensor:
    """Van Leer's limited slope of a cell from its backward and forward differences.

    The harmonic mean ``2 a b / (a + b)`` where the differences have the same sign, zero at an extremum. As a flux
    limiter, ``phi(r) = (r + |r|) / (1 + |r|)``: ``0 <= phi(r) <= 2`` and ``0 <= phi(r) / r <= 2``, Sweby's TVD region.
    """
    product = backward * forward
    monotone = product > 0
    total = torch.where(monotone, backward + forward, torch.ones_like(product))
    return 2.0 * product.clamp_min(0.0) / total


def tvd_advect_scalar(u: Tensor, v: Tensor, s_rows: Tensor, dx: float, dy: float) -> Tensor:
    """``d(us)/dx + d(vs)/dy`` at the cell centres from van Leer limited upwind face values (MUSCL), per scalar.

    Each face takes the value its upwind cell extrapolates to it with the cell's limited slope
    (:func:`van_leer_slope`), times the face velocity; the wall faces carry no flux (``v = 0`` there). In flux
    form, so a scalar's integral changes only by what the walls let through; and with a discretely
    divergence-free velocity the forward-Euler update ``s - h * this`` is a convex combination of ``s`` at the
    cell and its neighbours (each limited face value lies between its two cells' values) as long as
    ``h (|u_w| + |u_e|) / dx + h (|v_s| + |v_n|) / dy <= 1`` in every cell, which
    ``h (max|u| / dx + max|v| / dy) <= 1/2`` ensures: it keeps the scalar within its bounds.

    :param u: ``(B, ny, nx)`` x-velocity at the vertical faces.
    :param v: ``(B, ny + 1, nx)`` y-velocity at the horizontal faces, walls included.
    :param s_rows: ``(B, S, ny + 2, nx)`` scalars with one ghost row at each wall (:func:`pad_scalar_rows`); the
        ghost rows enter only the slopes of the cells next to the walls.
    :param dx: x spacing.
    :param dy: y spacing.
    """
    s = s_rows[..., 1:-1, :]
    u = u.unsqueeze(-3)
    # x: periodic; difference k is s_k - s_(k-1) for k = 0 .. nx
    differences_x = torch.diff(torch.cat((s[..., -1:], s, s[..., :1]), dim=-1), dim=-1)
    half_slope_x = 0.5 * van_leer_slope(differences_x[..., :-1], differences_x[..., 1:])
    east, west = s + half_slope_x, s - half_slope_x  # each cell's values at its east and west faces
    west_of_face = torch.cat((east[..., -1:], east[..., :-1]), dim=-1)  # the cell west of face i is i - 1
    flux_x = u.clamp_min(0.0) * west_of_face + u.clamp_max(0.0) * west
    flux_y = F.pad(tvd_flux_y(v, s_rows), (0, 0, 1, 1))  # no flux through the walls
    divergence_x = torch.cat((flux_x[..., 1:], flux_x[..., :1]), dim=-1) - flux_x
    return divergence_x / dx + (flux_y[..., 1:, :] - flux_y[..., :-1, :]) / dy


def tvd_flux_y(v: Tensor, s_rows: Tensor) -> Tensor:
    """``v s`` at the interior horizontal faces (rows 1 .. ny-1) with van Leer limited upwind face values.

    :param v: ``(B, ny + 1, nx)`` y-velocity at the horizontal faces, walls included.
    :param s_rows: ``(B, S, ny + 2, nx)`` scalars with one ghost row at each wall (:func:`pad_scalar_rows`).
    :return: ``(B, S, ny - 1, nx)``.
    """
    s = s_rows[..., 1:-1, :]
    # difference k is s_k - s_(k-1) for k = 0 .. ny, the ghost rows at k = 0 and ny
    differences_y = torch.diff(s_rows, dim=-2)
    half_slope_y = 0.5 * van_leer_slope(differences_y[..., :-1, :], differences_y[..., 1:, :])
    north, south = s + half_slope_y, s - half_slope_y  # each cell's values at its north and south faces
    v_inner = v[..., 1:-1, :].unsqueeze(-3)
    return v_inner.clamp_min(0.0) * north[..., :-1, :] + v_inner.clamp_max(0.0) * south[..., 1:, :]


def divergence(u: Tensor, v: Tensor, dx: float, dy: float) -> Tensor:
    """Discrete divergence at the cell centres."""
    u_east = torch.cat((u[..., 1:], u[..., :1]), dim=-1)
    return (u_east - u) / dx + (v[..., 1:, :] - v[..., :-1, :]) / dy


def gradient_x(p: Tensor, dx: float) -> Tensor:
    """``dp/dx`` at the u faces (periodic)."""
    p_west = torch.cat((p[..., -1:], p[..., :-1]), dim=-1)
    return (p - p_west) / dx


def gradient_y(p: Tensor, dy: float) -> Tensor:
    """``dp/dy`` at the interior v faces."""
    return (p[..., 1:, :] - p[..., :-1, :]) / dy


def to_v_faces(s: Tensor) -> Tensor:
    """Average a cell-centred field onto the interior v faces."""
    return 0.5 * (s[..., 1:, :] + s[..., :-1, :])
