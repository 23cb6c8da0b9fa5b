"""Initial flow states: the conduction state and a perturbed one that grows into a chosen number of rolls."""

from __future__ import annotations

import math

import torch

from sb3_convection.physics.config import RBCConfig
from sb3_convection.physics.grid import cell_centres_x, cell_centres_y
from sb3_convection.physics.state import FlowState


def conduction_state(config: RBCConfig, batch_size: int = 1) -> FlowState:
    """Fluid at rest with linear profiles between Dirichlet walls (zero for any other scalar), in float64.

    The linear profile is an exact fixed point of the discrete equations (its ghost values extrapolate it).
    """
    return FlowState.from_fields(config, batch_size=batch_size)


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
