"""Can a flow coalesce from 4 rolls to 2, and what Nu do the two-roll states give? Open-loop experiments.

The paper's controllers lower Nu by merging the four uncontrolled rolls into two. This script forces the
uncontrolled steady state with a one-wavelength wall pattern ``a_j = 0.75 sin(2 pi (j + 1/2) / N)`` (the
largest the amplitude cap allows) for ``--force`` actions, then hands over to the zero controller, the PD
controller or a weaker one-wavelength pattern for the rest of a 200-action episode, all environments of one
batch. It prints and saves the roll count and Nu (paper normalisation) after the forcing and over the last
20 % of the episode, beside the uncontrolled flow and PD from the start, and each case's return from the
start of the episode under the paper's reward ``n_shift - Nu`` (eq. 11, m = 1), undiscounted and discounted
with the paper's ``gamma = 0.99``, and its discounted value: the discounted return with the last 20 %'s mean
reward continued past the episode's end, as a critic bootstrapped at the time limit sees it. A coalescence
costs Nu while the forcing lasts before the two rolls lower it; the last column gives the Nu the flow would
have to be held at from the end of the forcing on for its value to equal PD's.

    python benchmarks/coalescence.py [--nx 48 --ny 32] [--force 30 60] [--actions 200] [--gamma 0.99]
                                     [--save-state PATH] [--save-starts PATH] [--save-route PATH]

``--save-state`` writes the final two-roll state of the longest forcing followed by zero actuation, a flow
state file that the environments' ``baseline`` keyword starts episodes from. ``--save-starts`` writes the
uncontrolled four-roll state and that two-roll state in one file: a baseline whose episodes start from
either, drawn at random. ``--save-route`` writes the states along that route: the uncontrolled state, the
states after every 10 actions of the longest forcing and the final two-roll state, for episodes that start
anywhere on the way from four rolls to two.
"""

from __future__ import annotations

import argparse
import platform
import time
from pathlib import Path

import numpy as np
import torch

import sb3_convection  # noqa: F401  (registers the environments)
from results_io import markdown_table, save_results
from sb3_convection.envs import PDController, SinusoidalController, ZeroController, make_convection_vec_env
from sb3_convection.physics import FlowState

parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
parser.add_argument("--nx", type=int, default=96)
parser.add_argument("--ny", type=int, default=64)
parser.add_argument("--force", type=int, nargs="+", default=[30, 60], help="actions of one-wavelength forcing at the cap")
parser.add_argument("--actions", type=int, default=200, help="actions per episode")
parser.add_argument("--gamma", type=float, default=0.99, help="discount of the returns")
parser.add_argument("--save-state", type=Path, help="where to write the final state of the longest forcing, then zero")
parser.add_argument("--save-starts", type=Path, help="where to write the uncontrolled state and that two-roll state")
parser.add_argument("--save-route", type=Path, help="where to write the states along the longest forcing, then its end")
parser.add_argument("--threads", type=int, default=1)
args = parser.parse_args()
torch.set_num_threads(args.threads)

N = 10
forcing = SinusoidalController(N, wavenumber=1, amplitude=0.75)
HANDOVERS = [
    ("zero", ZeroController(N)),
    ("PD", PDController(N)),
    ("k=1 at 0.2", SinusoidalController(N, 1, 0.2)),
    ("k=1 at 0.4", SinusoidalController(N, 1, 0.4)),
]
# (name, actions of forcing, controller afterwards)
CASES = [("uncontrolled", 0, ZeroController(N)), ("PD from the start", 0, PDController(N))] + [
    (f"forced {length}, then {name}", length, after) for length in args.force for name, after in HANDOVERS
]
# one action more than is run, so that no flow is reset by its time limit and the final states stay readable
env = make_convection_vec_env(
    "sb3_convection/RBC-v0", len(CASES), seed=0, nx=args.nx, ny=args.ny, episode_length=args.actions + 1, compile=True
)
observations = env.reset()
two_rolls = [name for name, _, _ in CASES].index(f"forced {max(args.force)}, then zero")
ROUTE_INTERVAL = 10  # actions of forcing between two saved states of the route
route = [env.batch.baseline]
nusselt = np.zeros((args.actions, len(CASES)))
rewards = np.zeros((args.actions, len(CASES)))
rolls = np.zeros((args.actions, len(CASES)), dtype=int)
start = time.perf_counter()
for step in range(args.actions):
    actions = []
    for (_, forced_actions, after), observation in zip(CASES, observations, strict=True):
        controller = forcing if step < forced_actions else after
        actions.append(controller.predict(observation)[0])
    observations, rewards[step], _, infos = env.step(np.stack(actions))
    nusselt[step] = [info["nusselt"] for info in infos]
    rolls[step] = [info["rolls"] for info in infos]
    if (step + 1) % ROUTE_INTERVAL == 0 and step + 1 <= max(args.force):
        route.append(env.batch.flow_state(two_rolls))
seconds = time.perf_counter() - start
late = max(1, round(0.2 * args.actions))
discounts = args.gamma ** np.arange(args.actions)
rows = [
    {
        "case": name,
        "force_actions": forced_actions,
        "rolls_after_forcing": int(rolls[max(forced_actions, 1) - 1, index]),
        "rolls_final": int(rolls[-1, index]),
        "nu_avg": float(nusselt[:, index].mean()),
        "nu_late": float(nusselt[-late:, index].mean()),
        "nu_min": float(nusselt[:, index].min()),
        "return": float(rewards[:, index].sum()),
        "discounted_return": float(discounts @ rewards[:, index]),
    }
    for index, (name, forced_actions, _) in enumerate(CASES)
]
# SB3's buffers bootstrap at a time limit, so the critic values the flow past the episode's end: here its
# steady part, the last 20 %'s mean reward, continued with the remaining discount weight.
beyond_episode = args.gamma**args.actions / (1 - args.gamma) if args.gamma < 1 else 0.0
for index, row in enumerate(rows):
    row["discounted_value"] = row["discounted_return"] + beyond_episode * float(rewards[-late:, index].mean())
# The Nu that, held from the end of a case's forcing on, gives PD's value: how good a two-roll controller
# must be for the coalescence to pay.
pd_value = rows[1]["discounted_value"]
for index, (row, (_, forced_actions, _)) in enumerate(zip(rows, CASES, strict=True)):
    if forced_actions:
        forcing_return = discounts[:forced_actions] @ rewards[:forced_actions, index]
        reward_needed = (pd_value - forcing_return) / (discounts[forced_actions:].sum() + beyond_episode)
        row["break_even_nu"] = float(env.task.n_shift - reward_needed)
results = {
    "benchmark": "coalescence",
    "grid": f"{args.nx}x{args.ny}",
    "force_actions": args.force,
    "actions": args.actions,
    "gamma": args.gamma,
    "seconds": seconds,
    "threads": torch.get_num_threads(),
    "machine": platform.processor() or platform.machine(),
    "rows": rows,
}
header = [
    "case",
    "rolls after forcing",
    "final rolls",
    "Nu_avg",
    "Nu_late (last 20 %)",
    "min Nu",
    "return",
    f"return, gamma {args.gamma}",
    f"value, gamma {args.gamma}",
    "Nu to hold after the forcing for PD's value",
]
cells = [
    [
        r["case"],
        r["rolls_after_forcing"],
        r["rolls_final"],
        f"{r['nu_avg']:.4f}",
        f"{r['nu_late']:.4f}",
        f"{r['nu_min']:.4f}",
        f"{r['return']:.2f}",
        f"{r['discounted_return']:.2f}",
        f"{r['discounted_value']:.2f}",
        f"{r['break_even_nu']:.3f}" if "break_even_nu" in r else "-",
    ]
    for r in rows
]
table = "\n".join(markdown_table(header, cells))
title = (
    f"Coalescence on the {args.nx}x{args.ny} grid: {' or '.join(map(str, args.force))} actions of one-wavelength "
    f"forcing at the cap, then another controller; {args.actions} actions in all, one thread"
)
save_results(Path(__file__).parent / "results" / f"coalescence_{args.nx}x{args.ny}.json", results, f"# {title}\n\n{table}")
if args.save_state is not None:
    args.save_state.parent.mkdir(parents=True, exist_ok=True)
    env.batch.flow_state(two_rolls).save(args.save_state, env.config)
    print(f"the final state of '{CASES[two_rolls][0]}' ({rows[two_rolls]['rolls_final']} rolls) is in {args.save_state}")
if args.save_starts is not None:
    args.save_starts.parent.mkdir(parents=True, exist_ok=True)
    pair = [env.batch.baseline, env.batch.flow_state(two_rolls)]
    starts = FlowState.concatenate([state.to("cpu", torch.float64) for state in pair])
    starts.save(args.save_starts, env.config)
    print(f"the uncontrolled state and the final state of '{CASES[two_rolls][0]}' are in {args.save_starts}")
if args.save_route is not None:
    args.save_route.parent.mkdir(parents=True, exist_ok=True)
    route.append(env.batch.flow_state(two_rolls))
    FlowState.concatenate([state.to("cpu", torch.float64) for state in route]).save(args.save_route, env.config)
    along = f"'{CASES[two_rolls][0]}' (every {ROUTE_INTERVAL} forced actions, then its end)"
    print(f"{len(route)} states along {along} are in {args.save_route}")
