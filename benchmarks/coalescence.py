"""Can a flow coalesce from 4 rolls to 2, and what Nu do the two-roll states give? Open-loop experiments.

The paper's controllers lower Nu by merging the four uncontrolled rolls into two. This script forces the
uncontrolled steady state with a one-wavelength wall pattern ``a_j = 0.75 sin(2 pi (j + 1/2) / N)`` (the
largest the amplitude cap allows) for ``--force`` actions, then hands over to the zero controller, the PD
controller or a weaker one-wavelength pattern for the rest of a 200-action episode, all environments of one
batch. It prints and saves the roll count and Nu (paper normalisation) after the forcing and over the last
20 % of the episode, beside the uncontrolled flow and PD from the start.

    python benchmarks/coalescence.py [--nx 48 --ny 32] [--force 60] [--actions 200]
"""

from __future__ import annotations

import argparse
import platform
import time
from pathlib import Path

import numpy as np
import torch

import sb3_convection  # noqa: F401  (registers the environments)
from results_io import save_results
from sb3_convection.envs import PDController, SinusoidalController, ZeroController, make_convection_vec_env

parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
parser.add_argument("--nx", type=int, default=96)
parser.add_argument("--ny", type=int, default=64)
parser.add_argument("--force", type=int, default=60, help="actions of one-wavelength forcing at the cap")
parser.add_argument("--actions", type=int, default=200, help="actions per episode")
parser.add_argument("--threads", type=int, default=1)
args = parser.parse_args()
torch.set_num_threads(args.threads)

N = 10
forcing = SinusoidalController(N, wavenumber=1, amplitude=0.75)
# (name, controller during the forcing phase or None for none, controller afterwards)
CASES = [
    ("uncontrolled", None, ZeroController(N)),
    ("PD from the start", None, PDController(N)),
    ("forced, then zero", forcing, ZeroController(N)),
    ("forced, then PD", forcing, PDController(N)),
    ("forced, then k=1 at 0.2", forcing, SinusoidalController(N, 1, 0.2)),
    ("forced, then k=1 at 0.4", forcing, SinusoidalController(N, 1, 0.4)),
]
env = make_convection_vec_env(
    "sb3_convection/RBC-v0", len(CASES), seed=0, nx=args.nx, ny=args.ny, episode_length=args.actions, compile=True
)
observations = env.reset()
nusselt = np.zeros((args.actions, len(CASES)))
rolls = np.zeros((args.actions, len(CASES)), dtype=int)
start = time.perf_counter()
for step in range(args.actions):
    actions = []
    for (_, forced, after), observation in zip(CASES, observations, strict=True):
        controller = forced if forced is not None and step < args.force else after
        actions.append(controller.predict(observation)[0])
    observations, _, _, infos = env.step(np.stack(actions))
    nusselt[step] = [info["nusselt"] for info in infos]
    rolls[step] = [info["rolls"] for info in infos]
seconds = time.perf_counter() - start
late = max(1, round(0.2 * args.actions))
rows = [
    {
        "case": name,
        "rolls_after_forcing": int(rolls[args.force - 1, index]),
        "rolls_final": int(rolls[-1, index]),
        "nu_avg": float(nusselt[:, index].mean()),
        "nu_late": float(nusselt[-late:, index].mean()),
        "nu_min": float(nusselt[:, index].min()),
    }
    for index, (name, _, _) in enumerate(CASES)
]
results = {
    "benchmark": "coalescence",
    "grid": f"{args.nx}x{args.ny}",
    "force_actions": args.force,
    "actions": args.actions,
    "seconds": seconds,
    "threads": torch.get_num_threads(),
    "machine": platform.processor() or platform.machine(),
    "rows": rows,
}
header = "| case | rolls after forcing | final rolls | Nu_avg | Nu_late (last 20 %) | min Nu |\n|---|---|---|---|---|---|\n"
table = header + "".join(
    f"| {r['case']} | {r['rolls_after_forcing']} | {r['rolls_final']} | "
    f"{r['nu_avg']:.4f} | {r['nu_late']:.4f} | {r['nu_min']:.4f} |\n"
    for r in rows
)
title = (
    f"Coalescence on the {args.nx}x{args.ny} grid: {args.force} actions of one-wavelength forcing at the cap, "
    f"then another controller; {args.actions} actions in all"
)
save_results(Path(__file__).parent / "results" / f"coalescence_{args.nx}x{args.ny}.json", results, f"# {title}\n\n{table}")
