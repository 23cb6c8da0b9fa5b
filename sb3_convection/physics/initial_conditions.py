"""Initial flow states: the conduction state, a perturbed one that grows into a chosen number of rolls, and the
double-diffusive case's two salinity layers inserted into a flow."""

from __future__ import annotations

import dataclasses
import math

import torch

from sb3_convection.physics.config import FlowConfig
from sb3_convection.physics.grid import cell_centres_x, cell_centres_y
from sb3_convection.physics.state import FlowState


def conduction_state(config: FlowConfig, batch_size: int = 1) -> FlowState:
    """Fluid at rest with linear profiles between Dirichlet walls (zero for any other scalar), in float64.

    The linear profile is an exact fixed point of the discrete equations (its ghost values extrapolate it).
    """
    return FlowState.from_fields(config, batch_size=batch_size)


def perturbed_conduction_state(
    config: FlowConfig, batch_size: int = 1, n_rolls: int = 4, amplitude: float = 0.1, phase: float = 0.0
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


def two_layer_salinity(
    config: FlowConfig,
    state: FlowState | None = None,
    name: str = "S",
    interface: float = 0.0,
    width: float = 0.0,
    lower: float = 1.0,
    upper: float = 0.0,
) -> FlowState:
    """``state`` with its scalar ``name`` replaced by two layers: ``lower`` below ``y = interface``, ``upper`` above.

    The double-diffusive case's start (paper, section 7): a salty bottom layer (``S = 1`` below mid-height,
    ``0`` above; stable, as salt makes the fluid heavier) inserted into a velocity and temperature already
    spun up without salinity. With ``width = 0`` each cell holds the exact average of the step over the cell,
    so the default interface, at mid-height on a cell face (``ny`` is even), gives cells of exactly 1 and 0;
    with ``width > 0`` the step is smoothed to ``upper + (lower - upper) (1 - tanh((y - interface) / width)) / 2``.
    The TVD advection (:class:`~sb3_convection.physics.config.ScalarSpec`) keeps a sharp step within its two
    values, so no smoothing is needed for the solver's sake.

    The velocity, the temperature, any other scalar, the pressure, the walls and the time are those of ``state``
    (the conduction state by default; a state of one scalar, the temperature, is accepted too); the
    Adams-Bashforth history is dropped, so the first step is forward Euler. The result is float64 on the CPU,
    as :meth:`FlowState.from_fields` gives.

    :param config: the grid and scalars (with a scalar ``name``, such as :class:`~sb3_convection.physics.config.DDCConfig`).
    :param state: the flow to insert the layers into.
    :param name: the scalar to replace.
    :param interface: height of the interface (``y`` from ``-ly/2`` to ``ly/2``; 0 is mid-height).
    :param width: the smoothing length (0: a sharp step).
    :param lower: the value below the interface.
    :param upper: the value above it.
    """
    names = [spec.name for spec in config.scalars]
    if name not in names[1:]:
        raise ValueError(f"the config has no scalar {name!r} besides the temperature: its scalars are {names}")
    if width < 0:
        raise ValueError(f"width must be non-negative, got {width}")
    state = conduction_state(config) if state is None else state.to(device="cpu", dtype=torch.float64)
    y = cell_centres_y(config)
    if width == 0:
        # the fraction of each cell below the interface
        fraction = ((interface - (y - 0.5 * config.dy)) / config.dy).clamp(0.0, 1.0)
    else:
        fraction = 0.5 * (1.0 - torch.tanh((y - interface) / width))
    layers = (upper + (lower - upper) * fraction)[:, None].expand(config.ny, config.nx)
    others = {n: state.scalars[:, k] for k, n in enumerate(names[1:], start=1) if n != name and k < state.scalars.shape[1]}
    layered = FlowState.from_fields(
        config,
        T=state.temperature,
        u=state.u,
        v=state.v,
        scalars={**others, name: layers},
        bottom_temperature=state.bottom_temperature,
        batch_size=state.batch_size,
    )
    return dataclasses.replace(layered, pressure=state.pressure.clone(), time=state.time.clone())
