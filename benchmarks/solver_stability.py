"""Robustness and accuracy of the fast default solver at several target Courant numbers.

    python benchmarks/solver_stability.py [--cfl 1.0 1.1 1.2 1.25 1.3] [--cfl-limit C] [--episode-time 300] [--output PATH]

For each target CFL (with the solver's drift re-planning) one compiled float32 batch of 32 environments
runs an episode from the shipped baseline under the actuation scenarios below, one action every 1.5
time units, with the environments' actuation (``WallActuation(nx, 10)``: clip, zero mean, cap 0.75) on
top of ``T_H = 2``:

* ``random``: uniform ``[-1, 1]`` actions, a fresh draw per environment and action (at the cap);
* fixed patterns held for the whole episode: ``alternating`` (``+-0.75`` segments), ``single_hot`` (one
  hot segment), ``sinusoid`` (``k = 1`` across the segments), each at two positions;
* ``switching``: the same patterns, replaced by their negative at every action.

Recorded per scenario: divergences (``SimulationDiverged``; a diverged environment is restarted from the
baseline without actuation and left out of the figures), the largest Courant number ``dt (max|u|/dx +
max|v|/dy)`` of any step taken, the largest ``|u|`` and ``|v|``, and steps per time unit. Per CFL also the
accuracy figure of ``benchmarks/solver_speed.py`` (max relative Nu(t) deviation from ``dt = 0.002``; limit
1e-3), and the wall time per episode per environment (past the compilation; it depends on the machine's
load). Writes a JSON file and a markdown table next to it.

A step beyond the scheme's ``cfl_limit`` counts as divergence. With ``--cfl-limit`` raised, targets past the
stable range run on, and the onset of the numerical instability shows as maxima of ``|u|`` and ``|v|`` above
those of the stable targets (the physical flow is the same at every stable target).
"""

from __future__ import annotations

import argparse
import math
import platform
import time
from pathlib import Path

import torch

from sb3_convection.envs.actuation import WallActuation
from sb3_convection.physics.baseline import load_baseline
from sb3_convection.physics.config import RBCConfig, SchemeConfig
from sb3_convection.physics.solver import REMAINING_TOLERANCE, BoussinesqSolver
from sb3_convection.physics.state import SimulationDiverged
from results_io import save_results
from solver_speed import PAPER_DT, actuation_profiles, nusselt_history

ACTION_TIME = 1.5
N_SEGMENTS = 10
N_RANDOM = 20  # the other 12 environments of a batch of 32 run the fixed and switching patterns
ACCURACY_ACTIONS = 12  # as in solver_speed.py


def parse_args() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--cfl", type=float, nargs="+", default=[1.0, 1.1, 1.2, 1.25, 1.3], help="target Courant numbers")
    parser.add_argument(
        "--cfl-limit",
        type=float,
        default=None,
        help="Courant number that counts as divergence (default: the scheme's); raise it to see where the flow "
        "itself goes unstable",
    )
    parser.add_argument("--episode-time", type=float, default=300.0, help="simulated time units per environment")
    parser.add_argument("--seed", type=int, default=0, help="seed of the random actions")
    parser.add_argument("--threads", type=int, default=1, help="torch intra-op threads")
    parser.add_argument("--no-compile", action="store_true", help="run the batches eagerly")
    parser.add_argument("--output", type=Path, default=Path(__file__).parent / "results" / "solver_stability.json")
    return parser.parse_args()


class InstrumentedSolver(BoussinesqSolver):
    """The solver with a per-environment record of the largest Courant number and velocities of its steps."""

    def reset_records(self) -> None:
        self.max_courant = torch.zeros(self.batch_size, dtype=torch.float64)
        self.max_speed = torch.zeros(self.batch_size, 2, dtype=torch.float64)

    def _controlled_step(self, fields, history, plan, previous_dt, remaining, max_velocity, *args):
        out = super()._controlled_step(fields, history, plan, previous_dt, remaining, max_velocity, *args)
        # the step just taken was planned from max_velocity, the flow before it; out[4] is the flow after it
        dt, new_max_velocity = plan[1], out[4].double()
        velocity = max_velocity.double()
        courant = dt * (velocity[:, 0] / self.config.dx + velocity[:, 1] / self.config.dy)
        active = remaining > REMAINING_TOLERANCE
        self.max_courant = torch.maximum(self.max_courant, torch.where(active, courant, 0.0))
        self.max_speed = torch.maximum(self.max_speed, new_max_velocity)
        return out


def pattern_actions() -> dict[str, torch.Tensor]:
    """The violent fixed patterns, ``(2, N)`` each (two positions), as raw actions before the constraint."""
    segments = torch.arange(N_SEGMENTS, dtype=torch.float64)
    alternating = torch.where(segments % 2 == 0, 1.0, -1.0)
    single_hot = (segments == 0).double()
    sinusoid = torch.sin(2 * math.pi * (segments + 0.5) / N_SEGMENTS)
    shift = N_SEGMENTS // 4  # second position: a quarter of the channel along
    return {
        name: torch.stack((pattern, pattern.roll(shift if name != "alternating" else 1)))
        for name, pattern in [("alternating", alternating), ("single_hot", single_hot), ("sinusoid", sinusoid)]
    }


def scenario_layout() -> tuple[list[str], torch.Tensor, torch.Tensor]:
    """Scenario name per environment, the fixed raw actions of the pattern environments and their switching mask."""
    patterns = pattern_actions()
    names = ["random"] * N_RANDOM
    fixed, switching = [], []
    for kind, switch in [("fixed", False), ("switching", True)]:
        for pattern, actions in patterns.items():
            names += [f"{kind}_{pattern}"] * len(actions)
            fixed.append(actions)
            switching += [switch] * len(actions)
    return names, torch.cat(fixed), torch.tensor(switching)


def run_batch(config: RBCConfig, scheme: SchemeConfig, episode_time: float, seed: int, compile_step: bool) -> dict:
    """One episode of every scenario with ``scheme``; per-environment records."""
    names, fixed, switching = scenario_layout()
    batch = len(names)
    actuation = WallActuation(config.nx, N_SEGMENTS)
    baseline = load_baseline(config)
    solver = InstrumentedSolver(config, batch, scheme, dtype=torch.float32, compile=compile_step, state=baseline)
    solver.reset_records()
    generator = torch.Generator().manual_seed(seed)
    alive = torch.ones(batch, dtype=torch.bool)
    divergences: list[dict] = []
    n_actions = round(episode_time / ACTION_TIME)
    steps = 0
    start = time.perf_counter()
    for action in range(n_actions):
        if action == 1:  # time past the compilation
            steps, start = 0, time.perf_counter()
        actions = torch.empty(batch, N_SEGMENTS, dtype=torch.float64)
        actions[:N_RANDOM] = torch.rand(N_RANDOM, N_SEGMENTS, generator=generator, dtype=torch.float64) * 2 - 1
        sign = torch.where(switching & (action % 2 == 1), -1.0, 1.0).double()
        actions[N_RANDOM:] = sign[:, None] * fixed
        profile = config.t_bottom + actuation(actions) * alive[:, None]  # a restarted environment runs calm
        solver.set_bottom_temperature(profile)
        while True:
            try:
                steps += solver.advance(ACTION_TIME)
                break
            except SimulationDiverged as error:  # the state is as before the advance: restart those, retry
                for index, at in zip(error.env_indices, error.times, strict=True):
                    divergences.append({"env": index, "scenario": names[index], "time": at, "reason": error.reason})
                    alive[index] = False
                solver.reset_envs(error.env_indices, baseline)
                solver.set_bottom_temperature(config.t_bottom + actuation(actions) * alive[:, None])
    elapsed = time.perf_counter() - start
    return {
        "names": names,
        "alive": alive,
        "divergences": divergences,
        "max_courant": solver.max_courant,
        "max_speed": solver.max_speed,
        "steps_per_time_unit": steps / ((n_actions - 1) * ACTION_TIME),
        "seconds_per_episode_per_env": elapsed / batch * 300.0 / ((n_actions - 1) * ACTION_TIME),
        "compiled": solver.compiled,
    }


def summarise(run: dict) -> dict[str, dict]:
    """Per-scenario figures over the environments that did not diverge."""
    scenarios: dict[str, dict] = {}
    for name in dict.fromkeys(run["names"]):
        members = torch.tensor([n == name for n in run["names"]])
        ok = members & run["alive"]
        courant = run["max_courant"][ok]
        speed = run["max_speed"][ok]
        scenarios[name] = {
            "environments": int(members.sum()),
            "diverged": int((members & ~run["alive"]).sum()),
            "max_courant": courant.max().item() if ok.any() else math.nan,
            "max_u": speed[:, 0].max().item() if ok.any() else math.nan,
            "max_v": speed[:, 1].max().item() if ok.any() else math.nan,
        }
    return scenarios


def accuracy_profiles(config: RBCConfig) -> list[torch.Tensor]:
    """The actuation sequence of the accuracy figure of ``benchmarks/solver_speed.py``."""
    return actuation_profiles(config, max(ACCURACY_ACTIONS, 8))[:ACCURACY_ACTIONS]


def accuracy(config: RBCConfig, scheme: SchemeConfig, reference: torch.Tensor) -> float:
    """Max relative Nu(t) deviation from the ``dt = 0.002`` ``reference``, as in ``benchmarks/solver_speed.py``."""
    history = nusselt_history(config, scheme, torch.float32, "cpu", accuracy_profiles(config))
    return ((history - reference).abs() / reference).max().item()


def markdown(summary: dict) -> str:
    lines = [
        f"Solver stability, 96x64, scheme ab2cn, float32, B={summary['batch_size']}, "
        f"{summary['episode_time']:g} time units per environment, divergence beyond Courant {summary['cfl_limit']:g}, "
        f"torch {summary['torch']}",
        "",
        "| CFL | scenario | envs | diverged | max Courant | max abs u | max abs v |",
        "|---|---|---|---|---|---|---|",
    ]
    for cfl, row in summary["by_cfl"].items():
        for name, figures in row["scenarios"].items():
            lines.append(
                f"| {cfl} | {name} | {figures['environments']} | {figures['diverged']} | {figures['max_courant']:.3f} | "
                f"{figures['max_u']:.3f} | {figures['max_v']:.3f} |"
            )
    lines += [
        "",
        "| CFL | divergences | max Courant (all) | steps / time unit | s / episode / env | Nu(t) accuracy |",
        "|---|---|---|---|---|---|",
    ]
    for cfl, row in summary["by_cfl"].items():
        lines.append(
            f"| {cfl} | {len(row['divergences'])} | {row['max_courant']:.3f} | {row['steps_per_time_unit']:.1f} | "
            f"{row['seconds_per_episode_per_env']:.2f} | {row['max_rel_nu_error']:.2e} |"
        )
    failures = [(cfl, d) for cfl, row in summary["by_cfl"].items() for d in row["divergences"]]
    if failures:
        lines += ["", "| CFL | diverged env | scenario | time | reason |", "|---|---|---|---|---|"]
        lines += [f"| {cfl} | {d['env']} | {d['scenario']} | {d['time']:.2f} | {d['reason']} |" for cfl, d in failures]
    return "\n".join(lines)


def scheme(cfl: float, cfl_limit: float | None) -> SchemeConfig:
    return SchemeConfig.preset("ab2cn", cfl=cfl, **({} if cfl_limit is None else {"cfl_limit": cfl_limit}))


def main() -> None:
    args = parse_args()
    torch.set_num_threads(args.threads)
    # each target Courant number is a graph of its own (two, with the masked end of an advance): more than
    # dynamo's default of 8 per function would leave the later targets to run eagerly
    torch._dynamo.config.recompile_limit = max(8, 2 * len(args.cfl) + 2)
    config = RBCConfig()
    print("Nu(t) reference at dt = 0.002 ...", flush=True)
    paper = SchemeConfig.preset("paper", fixed_dt=PAPER_DT)
    reference = nusselt_history(config, paper, torch.float64, "cpu", accuracy_profiles(config))
    by_cfl: dict[str, dict] = {}
    for cfl in args.cfl:
        print(f"CFL {cfl}: {args.episode_time:g} time units of every scenario ...", flush=True)
        fast_scheme = scheme(cfl, args.cfl_limit)
        run = run_batch(config, fast_scheme, args.episode_time, args.seed, not args.no_compile)
        scenarios = summarise(run)
        by_cfl[f"{cfl:g}"] = {
            "scenarios": scenarios,
            "divergences": run["divergences"],
            "max_courant": max(s["max_courant"] for s in scenarios.values()),
            "steps_per_time_unit": run["steps_per_time_unit"],
            "seconds_per_episode_per_env": run["seconds_per_episode_per_env"],
            "compiled": run["compiled"],
            "max_rel_nu_error": accuracy(config, fast_scheme, reference),
        }
    summary = {
        "device_name": platform.processor() or platform.machine(),
        "threads": torch.get_num_threads(),
        "torch": torch.__version__,
        "batch_size": len(scenario_layout()[0]),
        "episode_time": args.episode_time,
        "cfl_limit": scheme(1.0, args.cfl_limit).cfl_limit,
        "seed": args.seed,
        "by_cfl": by_cfl,
    }
    save_results(args.output, summary, markdown(summary))


if __name__ == "__main__":
    main()
