"""The uncontrolled double-diffusive baseline, side by side with the paper's (section 7, table of its results).

    python benchmarks/ddc_baseline.py [--quick] [--height-units full half] [--seeds 0 1] [--nx 128 --ny 512]
                                      [--episode-time 300] [--device cpu|cuda] [--no-compile] [--output PATH]

For each height unit (``DDCConfig.height_unit``) and seed: the episode's initial state
(:func:`~sb3_convection.physics.baseline.spin_up_ddc`: ``u`` and ``T`` spun up without salt from a perturbation
drawn from the seed, then the salty-bottom layers; seed 0 is the shipped baseline), run without actuation for a
300-time-unit episode (200 actions of 1.5 units) in the environments' scheme and precision (float32, compiled),
sampled at the end of every action period. Over the last 90 % of the episode, as the paper averages: the mean
and standard deviation in time of the Nusselt number (on the length unit ``H`` and on the depth), of the three
Sherwood readings (volume-averaged and mid-plane salt flux, and the dissipation form, see
:mod:`sb3_convection.physics.diagnostics`) and of the salinity variance ``sigma_S^2``. The variance's half-life:
the first time ``sigma_S^2 <= sigma_S^2(0) / 2`` (interpolated between samples; none if it is not reached) and
``ln 2 / k`` of the exponential ``sigma_S^2(0) exp(-k t)`` fitted to the whole episode by least squares on
``log sigma_S^2``. Writes a JSON file (with the sampled series) and a markdown table beside it.

The full run is four 300-unit episodes at 128x512; ``benchmarks/results/ddc_speed.md`` gives their cost.
``--quick``: the 32x128 grid, full height, seeds 0 and 1, 15-unit episodes (a minute): the mechanics, not the
physics (the salt interface is under-resolved there).
"""

from __future__ import annotations

import argparse
import platform
import time
from pathlib import Path

import numpy as np
import torch

from sb3_convection.envs.batch import SALINITY_DIAGNOSTICS
from sb3_convection.physics import (
    BoussinesqSolver,
    DDCConfig,
    FlowState,
    SimulationDiverged,
    nusselt,
    nusselt_depth,
    variance_half_lives,
)
from sb3_convection.physics.baseline import baseline_path, case_scheme, load_baseline, spin_up_ddc
from results_io import markdown_table, save_results

ACTION_TIME = 1.5
AVERAGED_FRACTION = 0.9  # the paper's averages are over the last 90 % of the episode
# the paper's uncontrolled baseline (section 7): Nu, Sh (the salt flux m_S H / (D_S dS)), sigma_S^2, half-life
PAPER = {"nusselt": (10.44, 2.54), "sherwood": (198.97, 44.16), "salinity_variance": 0.0629, "half_life": 96.0}


def parse_args() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="32x128, full height, 15 time units")
    parser.add_argument("--height-units", nargs="+", choices=["full", "half"], default=None, help="default: full half")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1], help="seeds of the spin-up's perturbation")
    parser.add_argument("--nx", type=int, default=None, help="default 128 (quick: 32)")
    parser.add_argument("--ny", type=int, default=None, help="default 512 (quick: 128)")
    parser.add_argument("--episode-time", type=float, default=None, help="default 300 (quick: 15)")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--threads", type=int, default=1, help="torch intra-op threads")
    parser.add_argument("--no-compile", action="store_true", help="run the solver eagerly")
    parser.add_argument("--output", type=Path, default=Path(__file__).parent / "results" / "ddc_baseline.json")
    return parser.parse_args()


def initial_state(config: DDCConfig, seed: int) -> FlowState:
    """The episode's initial state of ``seed``: the shipped baseline for seed 0 where there is one, else a spin-up."""
    if seed == 0 and baseline_path(config).exists():
        return load_baseline(config)
    print(f"spinning up {config.height_unit} height {config.nx}x{config.ny}, seed {seed} ...", flush=True)
    return spin_up_ddc(config, seed=seed)


def measure(solver: BoussinesqSolver) -> dict[str, float]:
    state, config = solver.state, solver.config
    values = {"nusselt": nusselt(state, config).item(), "nusselt_depth": nusselt_depth(state, config).item()}
    return {**values, **{key: diagnostic(state, config).item() for key, diagnostic in SALINITY_DIAGNOSTICS.items()}}


def uncontrolled_episode(config: DDCConfig, state: FlowState, args: argparse.Namespace) -> dict:
    """The sampled series of one uncontrolled episode from ``state`` (cut short where the simulation diverges)."""
    solver = BoussinesqSolver(
        config, 1, case_scheme(config), device=args.device, dtype=torch.float32, compile=not args.no_compile, state=state
    )
    series: dict[str, list[float]] = {"time": [0.0], **{key: [value] for key, value in measure(solver).items()}}
    start, steps, diverged = time.perf_counter(), 0, None
    for action in range(round(args.episode_time / ACTION_TIME)):
        try:
            steps += solver.advance(ACTION_TIME)
        except SimulationDiverged as error:
            diverged = f"{error.reason} at t = {error.times[0]:.2f}"
            break
        series["time"].append((action + 1) * ACTION_TIME)
        for key, value in measure(solver).items():
            series[key].append(value)
    return {"series": series, "diverged": diverged, "wall_seconds": time.perf_counter() - start, "solver_steps": steps}


def statistics_of(run: dict, episode_time: float) -> dict:
    """Means and standard deviations over the last 90 % of the episode, and the variance's half-lives."""
    series = {key: np.asarray(values) for key, values in run["series"].items()}
    late = series["time"] > (1 - AVERAGED_FRACTION) * episode_time
    summary = {
        key: {"mean": float(values[late].mean()), "std": float(values[late].std())} if late.any() else None
        for key, values in series.items()
        if key != "time"
    }
    return {**summary, "half_life": variance_half_lives(series["time"], series["salinity_variance"])}


def cell(entry: dict | None, digits: int = 2) -> str:
    return "-" if entry is None else f"{entry['mean']:.{digits}f} ± {entry['std']:.{digits}f}"


def markdown(summary: dict) -> str:
    rows = []
    for name, run in summary["runs"].items():
        stats = run["statistics"]
        lives = stats["half_life"]
        crossing, fit = (
            "-" if life is None else f"{life:.0f}" for life in (lives["first_crossing"], lives["exponential_fit"])
        )
        variance = stats["salinity_variance"]
        rows.append(
            (
                name,
                *(
                    cell(stats[key])
                    for key in ("nusselt", "nusselt_depth", "sherwood_volume", "sherwood_midplane", "sherwood_dissipation")
                ),
                "-" if variance is None else format(variance["mean"], ".4f"),
                f"{crossing}, {fit}",
                f"{run['wall_seconds']:.0f}",
                run["diverged"] or "no",
            )
        )
    (nu, nu_std), (sh, sh_std) = PAPER["nusselt"], PAPER["sherwood"]
    sherwood = f"Sh = {sh} ± {sh_std} (the paper does not say where it takes the flux)"
    # the paper gives no Nu on the depth, one Sh and no cost: its empty cells
    rows.append(
        ("paper", f"{nu} ± {nu_std}", "", sherwood, "", "", PAPER["salinity_variance"], f"{PAPER['half_life']:.0f}", "", "")
    )
    header = [
        "run",
        "Nu (on H)",
        "Nu (depth)",
        "Sh volume",
        "Sh mid-plane",
        "Sh dissipation",
        "sigma_S^2",
        "half-life: first crossing, exponential fit",
        "wall s (with compilation)",
        "diverged",
    ]
    return "\n".join(
        [
            f"Uncontrolled double-diffusive baseline, {summary['grid']}, {summary['episode_time']:g}-unit episodes, "
            f"averages over the last 90 %, {summary['device_name']} ({summary['device']}), torch {summary['torch']}",
            "",
            *markdown_table(header, rows),
        ]
    )


def main() -> None:
    args = parse_args()
    torch.set_num_threads(args.threads)
    heights = args.height_units or (["full"] if args.quick else ["full", "half"])
    args.nx = args.nx or (32 if args.quick else 128)
    args.ny = args.ny or (128 if args.quick else 512)
    args.episode_time = args.episode_time or (15.0 if args.quick else 300.0)
    runs = {}
    for height_unit in heights:
        config = DDCConfig(height_unit=height_unit, nx=args.nx, ny=args.ny)
        for seed in args.seeds:
            name = f"{height_unit}_seed{seed}"
            state = initial_state(config, seed)
            print(f"{name}: {args.episode_time:g} time units uncontrolled ...", flush=True)
            run = uncontrolled_episode(config, state, args)
            run["statistics"] = statistics_of(run, args.episode_time)
            runs[name] = run
            print(f"{name}: {run['statistics']}", flush=True)
    device_name = (
        torch.cuda.get_device_name() if args.device.startswith("cuda") else platform.processor() or platform.machine()
    )
    summary = {
        "grid": f"{args.nx}x{args.ny}",
        "episode_time": args.episode_time,
        "averaged_fraction": AVERAGED_FRACTION,
        "quick": args.quick,
        "device": args.device,
        "device_name": device_name,
        "threads": torch.get_num_threads(),
        "torch": torch.__version__,
        "compiled": not args.no_compile,
        "paper": PAPER,
        "runs": runs,
    }
    save_results(args.output, summary, markdown(summary))


if __name__ == "__main__":
    main()
