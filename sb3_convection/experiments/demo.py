"""The main demo job: a short uncontrolled simulation from the shipped baseline state.

    python -m sb3_convection.experiments.demo --output demo_output

Prints the Nusselt number (both normalisations) after every action period, and writes the temperature
field and the Nu(t) history as PNG files, with the numbers as JSON.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import torch

from sb3_convection.experiments.plots import plot_temperature_field, plot_time_series
from sb3_convection.physics.baseline import load_baseline
from sb3_convection.physics.config import RBCConfig
from sb3_convection.physics.diagnostics import kinetic_energy, nusselt, nusselt_depth, roll_count
from sb3_convection.physics.solver import BoussinesqSolver


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--output", type=Path, default=Path("demo_output"))
    parser.add_argument("--actions", type=int, default=20, help="action periods of 1.5 time units")
    parser.add_argument("--scheme", default="ab2cn", choices=["ab2cn", "paper"])
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    args.output.mkdir(parents=True, exist_ok=True)

    config = RBCConfig()
    solver = BoussinesqSolver(config, 1, args.scheme, dtype=torch.float32, state=load_baseline(config))
    times, nu_paper, nu_depth = [0.0], [nusselt(solver.state, config).item()], [nusselt_depth(solver.state, config).item()]
    print(f"uncontrolled RBC, Ra={config.ra:g} (half-height), Pr={config.pr}, {config.nx}x{config.ny}, scheme {args.scheme}")
    print("    t   Nu(paper, H)   Nu(depth)   rolls")
    start = time.perf_counter()
    steps = 0
    for _ in range(args.actions):
        steps += solver.advance(1.5)
        times.append(solver.state.time.item())
        nu_paper.append(nusselt(solver.state, config).item())
        nu_depth.append(nusselt_depth(solver.state, config).item())
        print(f"{times[-1]:6.1f}   {nu_paper[-1]:.6f}       {nu_depth[-1]:.6f}    {roll_count(solver.state)[0]}")
    elapsed = time.perf_counter() - start
    field = plot_temperature_field(
        solver.state,
        config,
        args.output / "temperature.png",
        title=f"uncontrolled, t = {times[-1]:.1f}, Nu = {nu_paper[-1]:.4f} (paper)",
    )
    history = plot_time_series(
        times,
        {"Nu (paper, H: conduction 0.5)": nu_paper},
        args.output / "nusselt.png",
        ylabel="Nu",
        title="uncontrolled Nusselt number",
    )
    summary = {
        "config": config.to_dict(),
        "scheme": args.scheme,
        "time": times,
        "nusselt_paper": nu_paper,
        "nusselt_depth": nu_depth,
        "kinetic_energy": kinetic_energy(solver.state).item(),
        "steps": steps,
        "wall_seconds": elapsed,
        "figures": [str(field), str(history)],
    }
    (args.output / "demo.json").write_text(json.dumps(summary, indent=2) + "\n")
    print(f"{steps} steps in {elapsed:.2f} s; wrote {field}, {history} and {args.output / 'demo.json'}")
    return summary


if __name__ == "__main__":
    main()
