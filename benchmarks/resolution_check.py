"""Whether a run that leaves its scalar bounds does so because of the time step or of the grid.

    python benchmarks/resolution_check.py [--output PATH]

The one case of ``benchmarks/solver_stability.py`` that diverged at the default (48x32 at Ra = 1e5, Pr = 7:
the temperature leaves its maximum-principle bounds at t = 11.25) is rerun uncontrolled from the same
perturbed conduction state at the default Courant number 1.25 and at 0.5 and 0.25, and on the next finer
grid (64x48) at the same three. A step-size instability moves or disappears as the step shrinks; an
under-resolved grid (central differences at cell Peclet numbers far above 2 overshoot whatever the step)
fails at the same time at every step and runs clean on a finer grid.
"""

from __future__ import annotations

import argparse
import platform
import time
from pathlib import Path

import torch

from results_io import markdown_table, save_results
from sb3_convection.physics import BoussinesqSolver, RBCConfig, SchemeConfig, SimulationDiverged
from sb3_convection.physics.initial_conditions import perturbed_conduction_state

RA, PR = 1e5, 7.0
GRIDS = ((48, 32), (64, 48))
COURANT_NUMBERS = (1.25, 0.5, 0.25)
DURATION = 30.0
ACTION_TIME = 1.5


def run(nx: int, ny: int, cfl: float) -> dict:
    config = RBCConfig(nx=nx, ny=ny, ra=RA, pr=PR)
    start_state = perturbed_conduction_state(config, 1)
    solver = BoussinesqSolver(config, 1, scheme=SchemeConfig(cfl=cfl), dtype=torch.float32, compile=False, state=start_state)
    steps, low, high, failure = 0, float("inf"), float("-inf"), None
    start = time.perf_counter()
    try:
        for _ in range(round(DURATION / ACTION_TIME)):
            steps += solver.advance(ACTION_TIME)
            temperature = solver.state.temperature
            low, high = min(low, float(temperature.min())), max(high, float(temperature.max()))
    except SimulationDiverged as error:
        failure = {"reason": error.reason, "time": float(error.times[0]), "field": error.fields[0]}
    return {
        "grid": f"{nx}x{ny}",
        "cfl": cfl,
        "time": float(solver.state.time[0]),
        "steps": steps,
        "temperature_min": low,
        "temperature_max": high,
        "diverged": failure,
        "seconds": time.perf_counter() - start,
    }


def markdown(results: dict) -> str:
    lines = [
        f"Under-resolution check, Ra {RA:g}, Pr {PR:g}, uncontrolled from the perturbed 4-roll conduction state, "
        f"{DURATION:g} time units, float32, {results['threads']} thread(s), torch {results['torch']}",
        "",
    ]
    rows = []
    for row in results["runs"]:
        failure = row["diverged"]
        outcome = "clean" if failure is None else f"{failure['reason']} ({failure['field']}) at t = {failure['time']:.2f}"
        rows.append(
            (
                row["grid"],
                f"{row['cfl']:g}",
                row["steps"],
                f"{row['temperature_min']:.4f}",
                f"{row['temperature_max']:.4f}",
                outcome,
            )
        )
    lines += markdown_table(["grid", "CFL", "steps", "T min (before any failure)", "T max", "outcome"], rows)
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--output", type=Path, default=Path(__file__).parent / "results" / "resolution_check.json")
    args = parser.parse_args()
    torch.set_num_threads(1)
    results = {
        "machine": platform.machine(),
        "threads": torch.get_num_threads(),
        "torch": torch.__version__,
        "runs": [run(nx, ny, cfl) for nx, ny in GRIDS for cfl in COURANT_NUMBERS],
    }
    save_results(args.output, results, markdown(results))


if __name__ == "__main__":
    main()
