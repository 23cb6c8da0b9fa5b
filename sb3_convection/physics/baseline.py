"""The uncontrolled baseline states, shipped as package data, and the command that regenerates them.

Rayleigh-Benard convection (:class:`~sb3_convection.physics.config.RBCConfig`): the converged 4-roll state.
From a perturbed conduction state the Nusselt number is steady to 1e-7 after about 200 time units at
``Ra = 1e4`` (the paper's "400 thermal diffusion times", 33,700 time units, are not needed).

Double-diffusive convection (:class:`~sb3_convection.physics.config.DDCConfig`): the flow never settles (the
salt layers mix for the whole episode), so the baseline is the state an episode starts from, built in two
stages (:func:`spin_up_ddc`):

1. the velocity and the temperature are spun up without salt (``S = 0``, so its buoyancy vanishes) for
   ``DDC_SPIN_UP_TIME`` time units, from conduction with a seeded random temperature perturbation, in the
   case's time scheme (:func:`case_scheme`);
2. the salinity is replaced by the two layers of :func:`~sb3_convection.physics.initial_conditions.two_layer_salinity`,
   salty at the bottom (``S = 1`` below mid-height, ``0`` above), and the time is reset to 0.

The salt thus takes no part in the convective onset, and the layers it starts from are stable (salt makes the
fluid heavier): only the convection mixes them. The double-diffusive states are stored in float32, the
environments' precision (a 128x512 one is 1.3 MB). The shipped states (the double-diffusive ones with seed 0)::

    python -m sb3_convection.physics.baseline                                     # RBC, the default 96x64 grid
    python -m sb3_convection.physics.baseline --nx 48 --ny 32                     # RBC, the small grid of the tests
    python -m sb3_convection.physics.baseline --flow ddc                          # DDC, 128x512, full height
    python -m sb3_convection.physics.baseline --flow ddc --height-unit half       # DDC, 128x512, half height
    python -m sb3_convection.physics.baseline --flow ddc --nx 32 --ny 128         # DDC, the small grid
"""

from __future__ import annotations

import argparse
import hashlib
import json
import logging
import math
import os
from importlib import resources
from pathlib import Path
from typing import Any

import torch

from sb3_convection.physics.config import DDCConfig, FlowConfig, RBCConfig, SchemeConfig
from sb3_convection.physics.diagnostics import nusselt, nusselt_depth, roll_count
from sb3_convection.physics.grid import cell_centres_y
from sb3_convection.physics.initial_conditions import conduction_state, perturbed_conduction_state, two_layer_salinity
from sb3_convection.physics.solver import BoussinesqSolver
from sb3_convection.physics.state import FlowState

logger = logging.getLogger(__name__)

SPIN_UP_TIME = 250.0
DDC_SPIN_UP_TIME = 30.0
# standard deviation of the seeded temperature noise that starts the double-diffusive spin-up (tapered to zero
# at the walls)
DDC_PERTURBATION = 0.01
DDC_STATE_DTYPE = torch.float32


def case_scheme(config: FlowConfig, name: str = "ab2cn", **overrides: Any) -> SchemeConfig:
    """The time scheme ``name`` with its preset limits, as a case runs it.

    The full-height double-diffusive case takes its x-diffusion implicitly too (``implicit_x``, with ``"ab2cn"``):
    there, with ``Pr = 7``, the explicit x-viscosity would set the step. The half-height one (cells twice as wide)
    and Rayleigh-Benard convection keep the y-only scheme (see :class:`~sb3_convection.physics.config.DDCConfig`).

    :param config: the flow.
    :param name: ``"ab2cn"`` or ``"paper"``.
    :param overrides: other :class:`SchemeConfig` fields (``cfl``, ``fixed_dt``, ...).
    """
    implicit_x = isinstance(config, DDCConfig) and config.height_unit == "full" and name == "ab2cn"
    return SchemeConfig.preset(name, **{"implicit_x": implicit_x, **overrides})


def baseline_filename(config: FlowConfig, n_rolls: int = 4) -> str:
    """The file name of the baseline of ``config`` (``n_rolls``: the rolls of a Rayleigh-Benard baseline)."""
    if isinstance(config, DDCConfig):
        return (
            f"ddc_{config.height_unit}_ra{config.ra:g}_pr{config.pr:g}_le{config.le:g}_nrho{config.n_rho:g}"
            f"_aspect{config.aspect:.4g}_{config.nx}x{config.ny}.pt"
        )
    return f"rbc_ra{config.ra:g}_pr{config.pr:g}_{config.nx}x{config.ny}_{n_rolls}rolls.pt"


def baseline_path(config: FlowConfig, n_rolls: int = 4) -> Path:
    """Where the shipped baseline for ``config`` lives (it may not exist for a non-default config)."""
    return Path(str(resources.files("sb3_convection.physics") / "data" / baseline_filename(config, n_rolls)))


def regeneration_command(config: FlowConfig, n_rolls: int = 4) -> str:
    """The command line that spins up the baseline of ``config`` and writes it to ``PATH``."""
    if isinstance(config, DDCConfig):
        return (
            f"python -m sb3_convection.physics.baseline --flow ddc --height-unit {config.height_unit} "
            f"--nx {config.nx} --ny {config.ny} --ra {config.ra:g} --pr {config.pr:g} --le {config.le:g} "
            f"--n-rho {config.n_rho:g} --aspect {config.aspect!r} --output PATH"
        )
    return (
        f"python -m sb3_convection.physics.baseline --nx {config.nx} --ny {config.ny} --ra {config.ra:g} "
        f"--pr {config.pr:g} --rolls {n_rolls} --output PATH"
    )


def load_baseline(config: FlowConfig | None = None, n_rolls: int = 4) -> FlowState:
    """The shipped uncontrolled state for ``config`` (one environment; float64 for RBC, float32 for DDC)."""
    config = config or RBCConfig()
    path = baseline_path(config, n_rolls)
    if not path.exists():
        raise FileNotFoundError(
            f"no shipped baseline state for {config}; generate one with `{regeneration_command(config, n_rolls)}` "
            "and load it with FlowState.load"
        )
    state, _ = FlowState.load(path, config)
    return state


def cache_directory() -> Path:
    """Where spun-up baselines of non-shipped configs are kept (``$SB3_CONVECTION_CACHE`` overrides it)."""
    return Path(os.environ.get("SB3_CONVECTION_CACHE", Path.home() / ".cache" / "sb3_convection"))


def cached_baseline(config: FlowConfig, n_rolls: int = 4) -> FlowState:
    """The shipped baseline of ``config``, else one spun up earlier, else a new spin-up (then cached).

    A Rayleigh-Benard spin-up takes 250 time units of simulation at the default scheme (float64): seconds on
    the small grid, a minute or two on the paper's, several minutes at 192x128. Where the uncontrolled flow is
    not steady (above about Ra = 2e4 on the paper's channel) the baseline is the flow at the end of the
    spin-up, a snapshot of its settled oscillation. A double-diffusive one (:func:`spin_up_ddc`) takes 30 time
    units: seconds at 32x128, minutes at 128x512.

    :param config: the flow.
    :param n_rolls: the rolls of a Rayleigh-Benard baseline (a double-diffusive one has none to choose).
    """
    shipped = baseline_path(config, n_rolls)
    if shipped.exists():
        return load_baseline(config, n_rolls)
    # the shipped names carry only some parameters and the grid; a cache entry must identify the whole config
    digest = hashlib.sha256(json.dumps(config.to_dict(), sort_keys=True).encode()).hexdigest()[:12]
    cached = cache_directory() / baseline_filename(config, n_rolls).replace(".pt", f"_{digest}.pt")
    if cached.exists():
        return FlowState.load(cached, config)[0]
    duration = DDC_SPIN_UP_TIME if isinstance(config, DDCConfig) else SPIN_UP_TIME
    logger.warning("no baseline state for %s: spinning one up (%.0f time units), cached in %s", config, duration, cached)
    if isinstance(config, DDCConfig):
        state = spin_up_ddc(config)
    else:
        state = spin_up(config, n_rolls=n_rolls)
        rolls = int(roll_count(state)[0])
        if rolls != n_rolls:
            logger.warning("the spin-up for %s settled in %d rolls, not %d", config, rolls, n_rolls)
    cached.parent.mkdir(parents=True, exist_ok=True)
    state.save(cached, config)
    return state


def spin_up(config: RBCConfig, duration: float = SPIN_UP_TIME, n_rolls: int = 4, report_every: float = 25.0) -> FlowState:
    """Integrate a perturbed conduction state to the steady uncontrolled state (float64, default scheme)."""
    solver = BoussinesqSolver(config, 1, dtype=torch.float64, state=perturbed_conduction_state(config, n_rolls=n_rolls))
    _advance_logged(solver, duration, report_every)
    state = solver.state
    # the Adams-Bashforth history belongs to the step size used here; a restart begins with Euler
    return FlowState(state.u, state.v, state.scalars, state.pressure, state.bottom_temperature, torch.zeros_like(state.time))


def spin_up_ddc(config: DDCConfig, duration: float = DDC_SPIN_UP_TIME, seed: int = 0, report_every: float = 5.0) -> FlowState:
    """The double-diffusive episode's initial state: ``u`` and ``T`` spun up without salt, then the two salt layers.

    The spin-up starts from conduction plus Gaussian temperature noise of standard deviation ``DDC_PERTURBATION``
    (drawn from ``seed``, tapered as ``cos(pi y / ly)`` to zero at the walls) and runs in float64 with the case's
    scheme (:func:`case_scheme`), eagerly (reproducible on one machine to the last bit).

    :param config: the flow.
    :param duration: time units of the salt-free spin-up.
    :param seed: the seed of the perturbation: different seeds give different realisations of the flow.
    :param report_every: time units between two log lines.
    :return: one environment at time 0, without Adams-Bashforth history, in ``DDC_STATE_DTYPE`` (float32).
    """
    state = conduction_state(config)
    generator = torch.Generator().manual_seed(seed)
    noise = torch.randn(config.ny, config.nx, generator=generator, dtype=torch.float64)
    taper = torch.cos(math.pi * cell_centres_y(config) / config.ly)
    state.scalars[:, 0] += DDC_PERTURBATION * taper[:, None] * noise
    solver = BoussinesqSolver(config, 1, case_scheme(config), dtype=torch.float64, state=state)
    _advance_logged(solver, duration, report_every)
    layered = two_layer_salinity(config, solver.state)
    return FlowState(
        layered.u, layered.v, layered.scalars, layered.pressure, layered.bottom_temperature, torch.zeros_like(layered.time)
    ).to(dtype=DDC_STATE_DTYPE)


def _advance_logged(solver: BoussinesqSolver, duration: float, report_every: float) -> None:
    """Advance ``solver`` by ``duration`` in about ``report_every`` long pieces, logging Nu after each."""
    config = solver.config
    pieces = max(1, math.ceil(duration / report_every))
    for _ in range(pieces):
        solver.advance(duration / pieces)
        logger.info(
            "t=%.1f Nu(paper)=%.8f Nu(depth)=%.8f rolls=%d",
            solver.state.time.item(),
            nusselt(solver.state, config).item(),
            nusselt_depth(solver.state, config).item(),
            roll_count(solver.state)[0],
        )


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--flow", choices=["rbc", "ddc"], default="rbc", help="Rayleigh-Benard or double-diffusive")
    parser.add_argument("--nx", type=int, default=None, help="default: the flow's (96 RBC, 128 DDC)")
    parser.add_argument("--ny", type=int, default=None, help="default: the flow's (64 RBC, 512 DDC)")
    parser.add_argument("--ra", type=float, default=None, help="default: the flow's (1e4 RBC, 7e6 DDC)")
    parser.add_argument("--pr", type=float, default=None, help="default: the flow's (0.71 RBC, 7 DDC)")
    parser.add_argument("--rolls", type=int, default=4, help="RBC: the rolls of the steady state")
    parser.add_argument("--height-unit", choices=["full", "half"], default=None, help="DDC: the length unit H")
    parser.add_argument("--le", type=float, default=None, help="DDC: Lewis number (default 100)")
    parser.add_argument("--n-rho", type=float, default=None, help="DDC: buoyancy ratio (default 0.167)")
    parser.add_argument("--aspect", type=float, default=None, help="DDC: width over height (default 1/3)")
    parser.add_argument("--seed", type=int, default=None, help="DDC: the seed of the spin-up's perturbation (default 0)")
    parser.add_argument("--time", type=float, default=None, help="spin-up duration (default 250 RBC, 30 DDC)")
    parser.add_argument("--output", type=str, default=None, help="default: the package data folder")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    torch.set_num_threads(1)
    common = {"nx": args.nx, "ny": args.ny, "ra": args.ra, "pr": args.pr}
    ddc_physics = {"height_unit": args.height_unit, "le": args.le, "n_rho": args.n_rho, "aspect": args.aspect}
    if args.flow == "ddc":
        config: FlowConfig = DDCConfig(**{k: v for k, v in {**common, **ddc_physics}.items() if v is not None})
        duration = DDC_SPIN_UP_TIME if args.time is None else args.time
        state = spin_up_ddc(config, duration, 0 if args.seed is None else args.seed)
    else:
        ddc_options = {**ddc_physics, "seed": args.seed}
        given = [f"--{name.replace('_', '-')}" for name, value in ddc_options.items() if value is not None]
        if given:
            parser.error(f"{', '.join(given)} apply to --flow ddc only")
        config = RBCConfig(**{k: v for k, v in common.items() if v is not None})
        state = spin_up(config, SPIN_UP_TIME if args.time is None else args.time, args.rolls)
        rolls = roll_count(state)[0]
        if rolls != args.rolls:
            raise SystemExit(f"the spin-up settled in {rolls} rolls, not {args.rolls}; nothing was written")
    output = args.output or os.fspath(baseline_path(config, args.rolls))
    state.save(output, config)
    logger.info("wrote %s", output)


if __name__ == "__main__":
    main()
