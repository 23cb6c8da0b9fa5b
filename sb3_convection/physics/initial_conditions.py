"""Initial flow states: the conduction state and a perturbed one that grows into a chosen number of rolls."""

from __future__ import annotations

import math

import torch

from sb3_convection.physics.config import RBCConfig
from sb3_convection.physics.state import FlowState


def cell_centres_y(config: RBCConfig, dtype: torch.dtype = torch.float64) -> torch.Tensor:
    """``y`` of the cell centres, ``(ny,)``, from ``-ly/2 + dy/2`` to ``ly/2 - dy/2``."""
    return -0.5 * config.ly + (torch.arange(config.ny, dtype=dtype) + 0.5) * config.dy


def cell_centres_x(config: RBCConfig, dtype: torch.dtype = torch.float64) -> torch.Tensor:
    """``x`` of the cell centres, ``(nx,)``."""
    return (torch.arange(config.nx, dtype=dtype) + 0.5) * config.dx


def conduction_state(config: RBCConfig, batch_size: int = 1) -> FlowState:
    """Fluid at rest with linear profiles between Dirichlet walls (zero for any other scalar), in float64.

    The linear profile is an exact fixed point of the discrete equations (its ghost values extrapolate it).
    """
    ny, nx = config.ny, config.nx
    fraction = (cell_centres_y(config) + 0.5 * config.ly) / config.ly  # 0 at the bottom wall, 1 at the top
    scalars = torch.zeros(batch_size, len(config.scalars), ny, nx, dtype=torch.float64)
    for index, spec in enumerate(config.scalars):
        if spec.bottom.kind == "dirichlet" and spec.top.kind == "dirichlet":
            profile = spec.bottom.value + (spec.top.value - spec.bottom.value) * fraction
            scalars[:, index] = profile[:, None]
    return FlowState(
        u=torch.zeros(batch_size, ny, nx, dtype=torch.float64),
        v=torch.zeros(batch_size, ny + 1, nx, dtype=torch.float64),
        scalars=scalars,
        pressure=torch.zeros(batch_size, ny, nx, dtype=torch.float64),
        bottom_temperature=torch.full((batch_size, nx), config.t_bottom, dtype=torch.float64),
        time=torch.zeros(batch_size, dtype=torch.float64),
    )


def perturbed_conduction_state(
    config: RBCConfig, batch_size: int = 1, n_rolls: int = 4, amplitude: float = 0.1, phase: float = 0.0
) -> FlowState:
    """Conduction plus a temperature mode ``A cos(k (x - phase)) cos(pi y / ly)`` with ``n_rolls / 2`` periods.

    Above onset it grows into ``n_rolls`` counter-rotating rolls; below onset it decays.
    """
    if n_rolls < 2 or n_rolls % 2:
        raise ValueError(f"n_rolls must be a positive even number, got {n_rolls}")
    state = conduction_state(config, batch_size)
    wavenumber = 2 * math.pi * (n_rolls // 2) / config.lx
    x, y = cell_centres_x(config), cell_centres_y(config)
    mode = torch.cos(wavenumber * (x[None, :] - phase)) * torch.cos(math.pi * y[:, None] / config.ly)
    state.scalars[:, 0] += amplitude * mode
    return state
