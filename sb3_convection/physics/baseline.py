"""The converged uncontrolled 4-roll state, shipped as package data, and the command that regenerates it.

From a perturbed conduction state the Nusselt number is steady to 1e-7 after about 200 time units at
``Ra = 1e4`` (the paper's "400 thermal diffusion times", 33,700 time units, are not needed)::

    python -m sb3_convection.physics.baseline                 # the default 96x64 grid
    python -m sb3_convection.physics.baseline --nx 48 --ny 32 # the small grid used by the tests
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

import torch

from sb3_convection.physics.config import RBCConfig
from sb3_convection.physics.diagnostics import nusselt, nusselt_depth, roll_count
from sb3_convection.physics.initial_conditions import perturbed_conduction_state
from sb3_convection.physics.solver import BoussinesqSolver
from sb3_convection.physics.state import FlowState

logger = logging.getLogger(__name__)

SPIN_UP_TIME = 250.0


def baseline_filename(config: RBCConfig, n_rolls: int = 4) -> str:
    return f"rbc_ra{config.ra:g}_pr{config.pr:g}_{config.nx}x{config.ny}_{n_rolls}rolls.pt"


def baseline_path(config: RBCConfig, n_rolls: int = 4) -> Path:
    """Where the shipped baseline for ``config`` lives (it may not exist for a non-default config)."""
    return Path(str(resources.files("sb3_convection.physics") / "data" / baseline_filename(config, n_rolls)))


def load_baseline(config: RBCConfig | None = None, n_rolls: int = 4) -> FlowState:
    """The converged uncontrolled state for ``config`` (one environment, float64)."""
    config = config or RBCConfig()
    path = baseline_path(config, n_rolls)
    if not path.exists():
        raise FileNotFoundError(
            f"no shipped baseline state for {config}; generate one with "
            f"`python -m sb3_convection.physics.baseline --nx {config.nx} --ny {config.ny} --ra {config.ra:g} "
            f"--pr {config.pr:g} --output PATH` and load it with FlowState.load"
        )
    state, _ = FlowState.load(path, config)
    return state


def cache_directory() -> Path:
    """Where spun-up baselines of non-shipped configs are kept (``$SB3_CONVECTION_CACHE`` overrides it)."""
    return Path(os.environ.get("SB3_CONVECTION_CACHE", Path.home() / ".cache" / "sb3_convection"))


def cached_baseline(config: RBCConfig, n_rolls: int = 4) -> FlowState:
    """The shipped baseline of ``config``, else one spun up earlier, else a new spin-up (then cached).

    A spin-up takes 250 time units of simulation at the default scheme (float64): seconds on the small
    grid, a minute or two on the paper's, several minutes at 192x128. Where the uncontrolled flow is
    not steady (above about Ra = 2e4 on the paper's channel) the baseline is the flow at the end of the
    spin-up, a snapshot of its settled oscillation.
    """
    shipped = baseline_path(config, n_rolls)
    if shipped.exists():
        return load_baseline(config, n_rolls)
    # the shipped names carry only Ra, Pr and the grid; a cache entry must identify the whole config
    digest = hashlib.sha256(json.dumps(config.to_dict(), sort_keys=True).encode()).hexdigest()[:12]
    cached = cache_directory() / baseline_filename(config, n_rolls).replace(".pt", f"_{digest}.pt")
    if cached.exists():
        return FlowState.load(cached, config)[0]
    logger.warning("no baseline state for %s: spinning one up (%.0f time units), cached in %s", config, SPIN_UP_TIME, cached)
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
    steps = max(1, math.ceil(duration / report_every))
    for _ in range(steps):
        solver.advance(duration / steps)
        logger.info(
            "t=%.1f Nu(paper)=%.8f Nu(depth)=%.8f rolls=%d",
            solver.state.time.item(),
            nusselt(solver.state, config).item(),
            nusselt_depth(solver.state, config).item(),
            roll_count(solver.state)[0],
        )
    state = solver.state
    # the Adams-Bashforth history belongs to the step size used here; a restart begins with Euler
    return FlowState(state.u, state.v, state.scalars, state.pressure, state.bottom_temperature, torch.zeros_like(state.time))


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--nx", type=int, default=96)
    parser.add_argument("--ny", type=int, default=64)
    parser.add_argument("--ra", type=float, default=1e4)
    parser.add_argument("--pr", type=float, default=0.71)
    parser.add_argument("--rolls", type=int, default=4)
    parser.add_argument("--time", type=float, default=SPIN_UP_TIME, help="spin-up duration")
    parser.add_argument("--output", type=str, default=None, help="default: the package data folder")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    torch.set_num_threads(1)
    config = RBCConfig(nx=args.nx, ny=args.ny, ra=args.ra, pr=args.pr)
    state = spin_up(config, args.time, args.rolls)
    rolls = roll_count(state)[0]
    if rolls != args.rolls:
        raise SystemExit(f"the spin-up settled in {rolls} rolls, not {args.rolls}; nothing was written")
    output = args.output or os.fspath(baseline_path(config, args.rolls))
    state.save(output, config)
    logger.info("wrote %s", output)


if __name__ == "__main__":
    main()
