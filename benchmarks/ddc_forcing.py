"""What open-loop forcing of the bottom wall gives the salt-finger flow: Nu, salinity and their cost in actuation.

The double-diffusive task maximises Nu (paper section 7). The learners' first episodes, uniform random actions
through the environment's constraints, raise Nu more than PD and than most learned policies, so this script
measures the open-loop reference a learner must beat: deterministic episodes of ``sb3_convection/DDC-v0``
(128 x 512, 200 actions of 1.5 time units, from the shipped baseline, as the studies evaluate) under

* no actuation and the PD controller with its default gains (the ``pd`` row of the ``ddc_cpu`` study), for
  reference, and with the opposite gain (a warmer wall below warm fluid: feedback that strengthens the plumes);
* uniform random actions (two seeds), as the learners' first episodes;
* one- and two-wavelength patterns at the amplitude cap (0.75), standing and travelling along the wall with
  periods of 15 and 60 time units (10 and 40 actions per wavelength), and the standing one-wavelength
  pattern at 0.4.

For each case: Nu (on the config's height unit) and the salinity readings over the episode's last 90 % (the
paper's window, as ``evaluate_controller`` reports them), the salinity variance's half-life, and the
applied actions' smoothness metrics (after the zero mean and the cap). Writes
``benchmarks/results/ddc_forcing.json`` and ``.md``; with ``--update`` the cases run replace those of the same
name in an existing output and the others are kept (an episode at 128 x 512 takes about nine minutes here).

    python benchmarks/ddc_forcing.py [--cases NAME ...] [--update] [--nx 128 --ny 512] [--episode-length 200]
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch

import sb3_convection  # noqa: F401  (registers the environments)
from results_io import markdown_table, save_results
from sb3_convection.envs import (
    PDController,
    RandomController,
    SinusoidalController,
    ZeroController,
    evaluate_controller,
)
from sb3_convection.envs.actuation import DEFAULT_AMPLITUDE_CAP, constrain_actions
from sb3_convection.experiments.episodes import episode_summary

N = 8
CAP = DEFAULT_AMPLITUDE_CAP
CASES = {
    "zero": ZeroController(N),
    "pd": PDController(N),
    "pd, gain -8": PDController(N, proportional_gain=-8.0),
    "random, seed 0": RandomController(N, seed=0),
    "random, seed 1": RandomController(N, seed=1),
    "k=1 standing": SinusoidalController(N, wavenumber=1, amplitude=CAP),
    "k=1 standing at 0.4": SinusoidalController(N, wavenumber=1, amplitude=0.4),
    "k=2 standing": SinusoidalController(N, wavenumber=2, amplitude=CAP),
    "k=1 travelling, period 15": SinusoidalController(N, wavenumber=1, amplitude=CAP, period=15.0),
    "k=1 travelling, period 60": SinusoidalController(N, wavenumber=1, amplitude=CAP, period=60.0),
    "k=2 travelling, period 15": SinusoidalController(N, wavenumber=2, amplitude=CAP, period=15.0),
    "k=2 travelling, period 60": SinusoidalController(N, wavenumber=2, amplitude=CAP, period=60.0),
}

parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
parser.add_argument("--cases", nargs="+", choices=list(CASES), default=list(CASES))
parser.add_argument("--nx", type=int, default=None, help="default: the environment's (128)")
parser.add_argument("--ny", type=int, default=None, help="default: the environment's (512)")
parser.add_argument("--episode-length", type=int, default=200, help="actions per episode")
parser.add_argument("--update", action="store_true", help="keep the other cases of an existing output")
parser.add_argument("--threads", type=int, default=1)
parser.add_argument("--output", type=Path, default=Path(__file__).parent / "results" / "ddc_forcing.json")
args = parser.parse_args()
torch.set_num_threads(args.threads)

grid = {key: value for key, value in (("nx", args.nx), ("ny", args.ny)) if value is not None}
env = gym.make("sb3_convection/DDC-v0", episode_length=args.episode_length, **grid)
config = env.unwrapped.config
previous_rows = []
if args.update and args.output.exists():
    previous = json.loads(args.output.read_text())
    if (previous["grid"], previous["episode_length"]) != (f"{config.nx}x{config.ny}", args.episode_length):
        raise ValueError(f"{args.output} holds another grid or episode length: run without --update or name another --output")
    previous_rows = previous["rows"]
rows = []
for name in args.cases:
    start = time.perf_counter()
    episode = evaluate_controller(env, CASES[name], seed=0)["episodes"][0]
    seconds = time.perf_counter() - start
    statistics = episode["salinity_statistics"]
    applied = constrain_actions(torch.as_tensor(np.asarray(episode["actions"])), env.unwrapped.task.amplitude_cap).numpy()
    rows.append(
        {
            "case": name,
            **episode_summary(episode["nusselt"], applied),
            **{f"late90_{key}": value for key, value in statistics["mean"].items()},
            **{f"late90_{key}_std": value for key, value in statistics["std"].items()},
            "initial_salinity_variance": statistics["initial"]["salinity_variance"],
            "half_life": statistics["half_life"],
            "diverged": episode["diverged"],
            "seconds": seconds,
        }
    )
    print(f"{name}: Nu {rows[-1]['late90_nusselt']:.2f} over the last 90 %, {seconds:.0f} s", flush=True)

if previous_rows:
    run = {row["case"]: row for row in rows}
    kept = {row["case"]: row for row in previous_rows if row["case"] not in run}
    rows = [case_rows[name] for name in CASES for case_rows in (run, kept) if name in case_rows]
reference = next((row for row in rows if row["case"] == "zero"), None)
header = [
    "case",
    "Nu ± std (last 90 %)",
    "against zero",
    "Nu_avg",
    "sigma_S^2 (last 90 %)",
    "against zero",
    "Sh volume",
    "half-life: halving, fit",
    "applied a_rms",
    "(a_j+1 - a_j)²",
    "(a^t - a^t-1)²",
    "diverged",
    "s",
]


def change(row: dict, key: str) -> str:
    return "-" if reference is None else f"{100 * (row[key] / reference[key] - 1):+.1f} %"


def half_life(row: dict) -> str:
    return ", ".join("-" if value is None else f"{value:.0f}" for value in row["half_life"].values())


cells = [
    [
        row["case"],
        f"{row['late90_nusselt']:.2f} ± {row['late90_nusselt_std']:.2f}",
        change(row, "late90_nusselt"),
        f"{row['nu_avg']:.2f}",
        f"{row['late90_salinity_variance']:.4f}",
        change(row, "late90_salinity_variance"),
        f"{row['late90_sherwood_volume']:.1f}",
        half_life(row),
        f"{row['a_rms']:.3f}",
        f"{row['spatial_roughness']:.3f}",
        f"{row['temporal_jitter']:.3f}",
        "yes" if row["diverged"] else "no",
        f"{row['seconds']:.0f}",
    ]
    for row in rows
]
results = {
    "benchmark": "ddc_forcing",
    "grid": f"{config.nx}x{config.ny}",
    "episode_length": args.episode_length,
    "threads": torch.get_num_threads(),
    "torch": torch.__version__,
    "machine": platform.processor() or platform.machine(),
    "rows": rows,
}
title = (
    f"Open-loop forcing of the salt-finger flow, {config.nx}x{config.ny}, {args.episode_length} actions from the shipped "
    f"baseline, deterministic, {torch.get_num_threads()} thread(s), torch {torch.__version__}"
)
save_results(args.output, results, f"# {title}\n\n" + "\n".join(markdown_table(header, cells)))
