"""Diagnostics as functions of the state; each returns one value per environment.

Two Nusselt normalisations are in use, and every function says which one it returns:

* **paper** (eq. 4): ``Nu_wall = -(H / (T_H - T_C)) <dT/dy>_wall`` with ``H = 1`` the half-height,
  ``Nu = (Nu_bot + Nu_top) / 2``. Conduction gives ``Nu = H / Ly = 0.5`` (not 1, as the paper's text says);
  the uncontrolled 4-roll state at 96x64 gives 2.486. This is the value the environments reward.
* **depth**: the standard normalisation by the full depth, ``Nu_depth = Nu * Ly / H``; conduction gives 1.

The wall gradient is the one-sided difference between the first cell centre and the wall value,
``(T_0 - T_wall) / (dy / 2)``, so the actuated bottom temperature ``T_H + dT(x)`` enters it.
"""

from __future__ import annotations

import numpy as np
import torch

from sb3_convection.physics.config import RBCConfig
from sb3_convection.physics.operators import divergence
from sb3_convection.physics.state import FlowState

Tensor = torch.Tensor

HALF_HEIGHT = 1.0  # the length unit of the non-dimensionalisation


def wall_nusselt_profiles(state: FlowState, config: RBCConfig) -> tuple[Tensor, Tensor]:
    """Local Nusselt numbers along the bottom and top walls, paper normalisation, each ``(B, nx)``."""
    temperature = state.temperature
    half_dy = 0.5 * config.dy
    scale = -HALF_HEIGHT / config.delta_t
    bottom = scale * (temperature[:, 0] - state.bottom_temperature) / half_dy
    top = scale * (config.t_top - temperature[:, -1]) / half_dy
    return bottom, top


def nusselt(state: FlowState, config: RBCConfig) -> Tensor:
    """Nusselt number in the paper's normalisation (eq. 4; conduction = 0.5), ``(B,)``."""
    bottom, top = wall_nusselt_profiles(state, config)
    return 0.5 * (bottom.mean(-1) + top.mean(-1))


def nusselt_depth(state: FlowState, config: RBCConfig) -> Tensor:
    """Nusselt number normalised by the full depth (conduction = 1), ``(B,)``."""
    return nusselt(state, config) * config.ly / HALF_HEIGHT


def nusselt_bottom(state: FlowState, config: RBCConfig) -> Tensor:
    """Nusselt number of the bottom wall alone, paper normalisation (conduction = 0.5), ``(B,)``."""
    return wall_nusselt_profiles(state, config)[0].mean(-1)


def nusselt_top(state: FlowState, config: RBCConfig) -> Tensor:
    """Nusselt number of the top wall alone, paper normalisation (conduction = 0.5), ``(B,)``."""
    return wall_nusselt_profiles(state, config)[1].mean(-1)


def nusselt_volume(state: FlowState, config: RBCConfig) -> Tensor:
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


def local_nusselt(state: FlowState, config: RBCConfig, n_segments: int, wall: str = "both") -> Tensor:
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


def max_divergence(state: FlowState, config: RBCConfig) -> Tensor:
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
