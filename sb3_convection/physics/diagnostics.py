"""Diagnostics as functions of the state; each returns one value per environment.

Two Nusselt normalisations are in use, and every function says which one it returns:

* **paper** (eq. 4): ``Nu_wall = -(H / (T_H - T_C)) <dT/dy>_wall`` with ``H = 1`` the half-height,
  ``Nu = (Nu_bot + Nu_top) / 2``. Conduction gives ``Nu = H / Ly = 0.5`` (not 1, as the paper's text says);
  the uncontrolled 4-roll state at 96x64 gives 2.486. This is the value the environments reward.
* **depth**: the standard normalisation by the full depth, ``Nu_depth = Nu * Ly / H``; conduction gives 1.

The wall gradient is the one-sided difference between the first cell centre and the wall value,
``(T_0 - T_wall) / (dy / 2)``, so the actuated bottom temperature ``T_H + dT(x)`` enters it.

``H`` is the length unit of the config (``HALF_HEIGHT = 1``): the half-height in RBC, and in the
double-diffusive case (:class:`~sb3_convection.physics.config.DDCConfig`) the full height (``ly = 1``,
``height_unit="full"``) or the half-height (``ly = 2``). The "paper" Nusselt numbers are on ``H`` (conduction
gives ``H / ly``: 1 or 0.5 there), the "depth" ones on the depth (conduction 1).

Salinity (double-diffusive case), with ``D_S`` its diffusivity, ``dS = 1`` the salinity difference of the initial
layers (``config.delta_s``), ``<.>`` the volume average and ``J_S = v S - D_S dS/dy`` the upward salt flux:

* :func:`sherwood_volume`: ``Sh_vol = H <J_S> / (D_S dS)``, the volume-averaged flux, as :func:`nusselt_volume`;
* :func:`sherwood_midplane`: ``Sh_mid = H <J_S>_(y=0) / (D_S dS)``, the flux through the mid-plane averaged
  along it (``<J_S>`` at one height);
* :func:`sherwood_dissipation`: ``Sh_diss = H^2 <|grad S|^2> / dS^2``, the mean squared gradient. With no-flux
  walls no salt enters, so this is not a flux: the variance decays as ``d sigma_S^2/dt = -2 D_S <|grad S|^2>``
  (the advection conserves it in the equations; the TVD scheme's numerical diffusion adds to the decay of the
  discrete variance), and ``Sh_diss`` is that decay rate in units of ``2 D_S dS^2 / H^2``;
* :func:`scalar_variance`: ``sigma_S^2 = <(S - <S>)^2>``, the variance of ``S`` over the domain, and
  :func:`variance_half_lives`, the half-lives of a series of it (the paper's mixing time).

The paper's ``Sh = m_S H / (D_S dS)`` names the salt flux ``m_S`` but not where it is taken; with no-flux
walls the flux is zero at the walls, and ``Sh_vol`` and ``Sh_mid`` are its two interior readings (the
horizontal mean of ``J_S`` at a height changes with the height, and in time, while the layers mix).
The advective part of ``J_S`` uses the face values of the scalar's own advection scheme (the mean of the two
cells for central advection, the van Leer limited upwind value for TVD), so ``Sh_vol`` is the flux the solver
transports.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from sb3_convection.physics.config import FlowConfig, ScalarSpec
from sb3_convection.physics.operators import divergence, pad_scalar_rows, tvd_flux_y
from sb3_convection.physics.state import FlowState

Tensor = torch.Tensor

HALF_HEIGHT = 1.0  # the length unit of the non-dimensionalisation


def wall_nusselt_profiles(state: FlowState, config: FlowConfig) -> tuple[Tensor, Tensor]:
    """Local Nusselt numbers along the bottom and top walls, paper normalisation, each ``(B, nx)``."""
    temperature = state.temperature
    half_dy = 0.5 * config.dy
    scale = -HALF_HEIGHT / config.delta_t
    bottom = scale * (temperature[:, 0] - state.bottom_temperature) / half_dy
    top = scale * (config.t_top - temperature[:, -1]) / half_dy
    return bottom, top


def nusselt(state: FlowState, config: FlowConfig) -> Tensor:
    """Nusselt number in the paper's normalisation (eq. 4; conduction = 0.5), ``(B,)``."""
    bottom, top = wall_nusselt_profiles(state, config)
    return 0.5 * (bottom.mean(-1) + top.mean(-1))


def nusselt_depth(state: FlowState, config: FlowConfig) -> Tensor:
    """Nusselt number normalised by the full depth (conduction = 1), ``(B,)``."""
    return nusselt(state, config) * config.ly / HALF_HEIGHT


def nusselt_bottom(state: FlowState, config: FlowConfig) -> Tensor:
    """Nusselt number of the bottom wall alone, paper normalisation (conduction = 0.5), ``(B,)``."""
    return wall_nusselt_profiles(state, config)[0].mean(-1)


def nusselt_top(state: FlowState, config: FlowConfig) -> Tensor:
    """Nusselt number of the top wall alone, paper normalisation (conduction = 0.5), ``(B,)``."""
    return wall_nusselt_profiles(state, config)[1].mean(-1)


def nusselt_volume(state: FlowState, config: FlowConfig) -> Tensor:
    """Volume-averaged heat flux ``<v T - kappa dT/dy>`` as a Nusselt number, paper normalisation, ``(B,)``.

    ``H <J> / (kappa (T_H - T_C))``, with the flux ``J`` of the scheme's own discretisation at the horizontal
    faces (``v`` times the mean of the two cells' ``T``, the one-sided wall gradients at the walls) and the
    faces weighted by the depth they stand for (half a cell at each wall). In a steady state the
    horizontally averaged flux is the same at every face, so this equals the wall Nusselt numbers; in
    an unsteady one it differs from them by the rate of change of the stored heat.
    """
    temperature, kappa, dy = state.temperature, config.kappa, config.dy
    interior = state.v[:, 1:-1] * 0.5 * (temperature[:, 1:] + temperature[:, :-1])
    interior = interior - kappa * (temperature[:, 1:] - temperature[:, :-1]) / dy
    bottom = -kappa * (temperature[:, 0] - state.bottom_temperature) / (0.5 * dy)
    top = -kappa * (config.t_top - temperature[:, -1]) / (0.5 * dy)
    flux = (interior.sum(-2) * dy + 0.5 * dy * (bottom + top)).mean(-1) / config.ly
    return HALF_HEIGHT * flux / (kappa * config.delta_t)


def segment_weights(n_columns: int, n_segments: int) -> Tensor:
    """``(n_segments, n_columns)`` matrix averaging grid columns over equal segments of the periodic wall.

    A column that straddles two segments counts in each by the fraction of its width inside it, so the
    averages are exact for any ``n_columns / n_segments`` (9.6 columns per segment at 96 / 10).
    """
    edges = torch.arange(n_columns + 1, dtype=torch.float64) / n_columns  # column edges in [0, 1]
    starts = torch.arange(n_segments, dtype=torch.float64)[:, None] / n_segments
    ends = starts + 1.0 / n_segments
    overlap = (torch.minimum(edges[None, 1:], ends) - torch.maximum(edges[None, :-1], starts)).clamp_min(0)
    return overlap / overlap.sum(-1, keepdim=True)


def local_nusselt(state: FlowState, config: FlowConfig, n_segments: int, wall: str = "both") -> Tensor:
    """Nusselt number over each of ``n_segments`` equal wall segments, paper normalisation, ``(B, n_segments)``.

    :param wall: ``"both"`` (mean of the two walls over the segment's x-range, as eq. 4), ``"bottom"`` or ``"top"``.
    """
    bottom, top = wall_nusselt_profiles(state, config)
    profiles = {"both": 0.5 * (bottom + top), "bottom": bottom, "top": top}
    if wall not in profiles:
        raise ValueError(f"wall must be one of {sorted(profiles)}, got {wall!r}")
    weights = segment_weights(config.nx, n_segments).to(device=bottom.device, dtype=bottom.dtype)
    return profiles[wall] @ weights.T


def kinetic_energy(state: FlowState) -> Tensor:
    """Volume-averaged kinetic energy ``<|u|^2> / 2``, ``(B,)`` (face values, the wall faces are zero)."""
    u_squared = state.u.square().mean(dim=(-2, -1))
    v_squared = state.v.square().sum(dim=(-2, -1)) / (state.u.shape[-2] * state.u.shape[-1])
    return 0.5 * (u_squared + v_squared)


def max_divergence(state: FlowState, config: FlowConfig) -> Tensor:
    """Largest ``|div u|`` over the grid, ``(B,)``."""
    return divergence(state.u, state.v, config.dx, config.dy).abs().amax(dim=(-2, -1))


def roll_count(state: FlowState, relative_threshold: float = 0.05) -> np.ndarray:
    """Number of convection rolls: sign changes of ``v`` along the (periodic) mid-plane, ``(B,)`` ints.

    Values below ``relative_threshold`` of the environment's largest ``|v|`` there are ignored, so a
    fluid at rest has 0 rolls and noise near a roll boundary is not counted twice.
    """
    mid_plane = state.v[:, state.v.shape[1] // 2].detach().cpu().double().numpy()
    counts = np.zeros(len(mid_plane), dtype=np.int64)
    for index, row in enumerate(mid_plane):
        peak = np.abs(row).max()
        signs = np.sign(row[np.abs(row) > relative_threshold * peak]) if peak > 0 else np.array([])
        if len(signs) > 1:
            counts[index] = int(np.count_nonzero(signs != np.roll(signs, 1)))
    return counts


def _scalar(config: FlowConfig, name: str) -> tuple[int, ScalarSpec]:
    """The index and spec of the scalar ``name`` of ``config``."""
    names = [spec.name for spec in config.scalars]
    if name not in names:
        raise ValueError(f"the config has no scalar {name!r}: its scalars are {names}")
    return names.index(name), config.scalars[names.index(name)]


def _wall_gradients(state: FlowState, config: FlowConfig, name: str) -> tuple[Tensor, Tensor]:
    """``ds/dy`` at the bottom and top walls, ``(B, nx)`` each: the Neumann value, or the one-sided difference."""
    index, spec = _scalar(config, name)
    field, half_dy = state.scalars[:, index], 0.5 * config.dy
    gradients = []
    for wall, row, sign in ((spec.bottom, 0, 1.0), (spec.top, -1, -1.0)):
        if wall.kind == "neumann":
            gradients.append(torch.full_like(field[:, row], wall.value))
            continue
        value = state.bottom_temperature if (index == 0 and row == 0) else wall.value
        gradients.append(sign * (field[:, row] - value) / half_dy)
    return gradients[0], gradients[1]


def _reference_difference(config: FlowConfig, name: str) -> float:
    """The scalar difference that normalises its transport numbers: ``delta_t`` for the temperature, ``delta_s``
    (1 by default) for any other scalar."""
    index, _ = _scalar(config, name)
    return config.delta_t if index == 0 else float(getattr(config, "delta_s", 1.0))


def scalar_flux_profile(state: FlowState, config: FlowConfig, name: str = "S") -> Tensor:
    """The upward flux ``v s - k ds/dy`` of scalar ``name`` at every horizontal face, walls included, ``(B, ny + 1, nx)``.

    The advective part takes the face values of the scalar's advection scheme (central mean or van Leer limited
    upwind value); the diffusive part the face difference, or the wall gradient at the walls (where ``v = 0``).
    """
    index, spec = _scalar(config, name)
    field, dy = state.scalars[:, index], config.dy
    if spec.advection == "tvd":
        bottom_gradient, top_gradient = _wall_gradients(state, config, name)
        # ghost rows from the wall gradients: s_ghost = s_wall_cell -/+ gradient dy (as the solver's, for Neumann
        # and Dirichlet walls alike; they enter only the slopes of the cells next to the walls)
        one = torch.ones((), dtype=field.dtype, device=field.device)
        rows = pad_scalar_rows(
            field[:, None], one, -bottom_gradient[:, None, None] * dy, one, top_gradient[:, None, None] * dy
        )
        advective = tvd_flux_y(state.v, rows)[:, 0]
    else:
        advective = state.v[:, 1:-1] * 0.5 * (field[:, 1:] + field[:, :-1])
    interior = advective - spec.diffusivity * (field[:, 1:] - field[:, :-1]) / dy
    bottom_gradient, top_gradient = _wall_gradients(state, config, name)
    walls = (-spec.diffusivity * bottom_gradient[:, None], -spec.diffusivity * top_gradient[:, None])
    return torch.cat((walls[0], interior, walls[1]), dim=-2)


def sherwood_volume(state: FlowState, config: FlowConfig, name: str = "S") -> Tensor:
    """``Sh_vol = H <v S - D_S dS/dy> / (D_S dS)``: the volume-averaged upward salt flux, ``(B,)``.

    The faces are weighted by the depth they stand for (half a cell at each wall), as in :func:`nusselt_volume`.
    """
    _, spec = _scalar(config, name)
    flux = scalar_flux_profile(state, config, name).mean(-1)  # (B, ny + 1)
    weights = torch.ones_like(flux[0])
    weights[0] = weights[-1] = 0.5
    average = (flux * weights).sum(-1) * config.dy / config.ly
    return HALF_HEIGHT * average / (spec.diffusivity * _reference_difference(config, name))


def sherwood_midplane(state: FlowState, config: FlowConfig, name: str = "S") -> Tensor:
    """``Sh_mid = H <v S - D_S dS/dy>_(y=0) / (D_S dS)``: the upward salt flux through the mid-plane, ``(B,)``."""
    _, spec = _scalar(config, name)
    flux = scalar_flux_profile(state, config, name)[:, config.ny // 2].mean(-1)
    return HALF_HEIGHT * flux / (spec.diffusivity * _reference_difference(config, name))


def sherwood_dissipation(state: FlowState, config: FlowConfig, name: str = "S") -> Tensor:
    """``Sh_diss = H^2 <|grad S|^2> / dS^2``, ``(B,)``: the salinity variance's decay rate ``-d sigma_S^2/dt`` over
    ``2 D_S dS^2 / H^2`` (no-flux walls).

    ``<|grad S|^2>`` sums the squared x-differences at the vertical faces (periodic) and the squared
    y-differences at the horizontal faces, each face standing for one cell's area (half a cell at a wall,
    where the gradient is the wall's: zero for no flux).
    """
    index, _ = _scalar(config, name)
    field, dx, dy = state.scalars[:, index], config.dx, config.dy
    gradient_x = (field - torch.cat((field[..., -1:], field[..., :-1]), dim=-1)) / dx
    gradient_y = (field[:, 1:] - field[:, :-1]) / dy
    bottom, top = _wall_gradients(state, config, name)
    y_part = gradient_y.square().sum(-2) * dy + 0.5 * dy * (bottom.square() + top.square())
    mean_square = gradient_x.square().mean(dim=(-2, -1)) + y_part.mean(-1) / config.ly
    return HALF_HEIGHT**2 * mean_square / _reference_difference(config, name) ** 2


def scalar_variance(state: FlowState, config: FlowConfig, name: str = "S") -> Tensor:
    """``sigma^2 = <(s - <s>)^2>``: the variance of scalar ``name`` over the domain (the cells), ``(B,)``."""
    index, _ = _scalar(config, name)
    field = state.scalars[:, index]
    return (field - field.mean(dim=(-2, -1), keepdim=True)).square().mean(dim=(-2, -1))


def variance_half_lives(times: np.ndarray, variance: np.ndarray) -> dict[str, float | None]:
    """Two half-lives of a decaying variance series (``sigma_S^2`` of an episode, its first value at ``t = 0``).

    * ``first_crossing``: the first time the series is at most half its first value, linearly interpolated
      between samples (``None`` if it never gets there);
    * ``exponential_fit``: ``ln 2 / k`` of ``sigma^2(t) = sigma^2(0) exp(-k t)`` fitted to ``log sigma^2`` by least
      squares through the first value (``None`` if the fit does not decay).

    :param times: ``(T,)`` increasing times, ``times[0]`` the reference.
    :param variance: ``(T,)`` positive variances at those times.
    """
    times, variance = np.asarray(times, dtype=np.float64), np.asarray(variance, dtype=np.float64)
    times = times - times[0]
    half = variance[0] / 2
    below = np.flatnonzero(variance <= half)
    crossing = None
    if len(below):
        i = below[0]
        fraction = (variance[i - 1] - half) / (variance[i - 1] - variance[i])
        crossing = float(times[i - 1] + fraction * (times[i] - times[i - 1]))
    rate = -float(np.sum(times * (np.log(variance) - np.log(variance[0]))) / np.sum(times**2))
    return {"first_crossing": crossing, "exponential_fit": math.log(2) / rate if rate > 0 else None}
