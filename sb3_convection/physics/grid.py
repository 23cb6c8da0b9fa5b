"""Coordinates of the staggered grid's unknowns (layout in :mod:`sb3_convection.physics.operators`).

The channel is ``x in [0, lx)`` (periodic) and ``y in [-ly/2, ly/2]``; ``dx = lx / nx`` and ``dy = ly / ny``:

* scalars and pressure at the cell centres ``(cell_centres_x, cell_centres_y)``;
* ``u`` at the vertical faces ``(face_positions_x, cell_centres_y)``;
* ``v`` at the horizontal faces ``(cell_centres_x, face_positions_y)``, whose first and last rows are the walls;
* a wall value (the bottom temperature) at the wall faces of the cells, ``x = cell_centres_x``.
"""

from __future__ import annotations

import torch

from sb3_convection.physics.config import FlowConfig


def cell_centres_x(config: FlowConfig, dtype: torch.dtype = torch.float64) -> torch.Tensor:
    """``x`` of the cell centres, ``(nx,)``: ``(i + 1/2) dx``."""
    return (torch.arange(config.nx, dtype=dtype) + 0.5) * config.dx


def cell_centres_y(config: FlowConfig, dtype: torch.dtype = torch.float64) -> torch.Tensor:
    """``y`` of the cell centres, ``(ny,)``, from ``-ly/2 + dy/2`` to ``ly/2 - dy/2``."""
    return -0.5 * config.ly + (torch.arange(config.ny, dtype=dtype) + 0.5) * config.dy


def face_positions_x(config: FlowConfig, dtype: torch.dtype = torch.float64) -> torch.Tensor:
    """``x`` of the vertical faces (where ``u`` lives), ``(nx,)``: ``i dx``, the west face of cell ``i``."""
    return torch.arange(config.nx, dtype=dtype) * config.dx


def face_positions_y(config: FlowConfig, dtype: torch.dtype = torch.float64) -> torch.Tensor:
    """``y`` of the horizontal faces (where ``v`` lives), ``(ny + 1,)``, from the bottom wall to the top wall."""
    return -0.5 * config.ly + torch.arange(config.ny + 1, dtype=dtype) * config.dy


__all__ = ["cell_centres_x", "cell_centres_y", "face_positions_x", "face_positions_y"]
