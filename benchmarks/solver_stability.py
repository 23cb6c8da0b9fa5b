"""Stability of the default solver on every grid and regime, and its cost against the limit it replaced.

    python benchmarks/solver_stability.py [--quick] [--threads 1] [--output PATH]

Regimes: Ra = 1e4, 3e4 and 1e5 (on the half-height) at Pr = 0.71 and 7; grids 48x32, 96x64, 192x128 and
384x256. Per regime and grid one float32 batch (default scheme ``ab2cn``; compiled for the long 192x128 run
only, where the compilation pays) of three environments runs:
environment 0 uncontrolled, environments 1 and 2 under random actions at the amplitude cap (uniform
``[-1, 1]`` per segment, ``WallActuation(nx, 10)``: zero mean, cap 0.75, a fresh draw every 1.5 time units).
Horizons (time units), sized for about half an hour on one idle thread: 48x32 and 96x64 100, from the
shipped steady state at Ra = 1e4, Pr = 0.71 and from a perturbed 4-roll conduction state otherwise;
192x128 300 at Ra = 1e4, Pr = 0.71 from the perturbed conduction state (the case that went unstable at the
former default) and 20 for the others from the 96x64 run's uncontrolled end state, interpolated; 384x256
3 from the 192x128 end state, interpolated (a short check: the transient of the interpolation, not a
steady state). ``--workers N`` runs the regimes in N processes of one thread each.

Recorded per environment, every step (through the solver's own flow measures) or every action:

* divergences (``SimulationDiverged``, with the cause; the environment is then left out of the figures);
* grid-scale content of the temperature: the share of the x-fluctuation energy in ``k_x dx >= 0.8 pi``, its
  largest value after the first 15 time units, and the largest growth of that energy over 15 time units
  (10 actions) among the windows ending in the second half of the run (the first half holds the
  transient from a smooth start, whose grid-scale content begins at round-off; a run shorter than two
  windows compares its last action with its first). An unstable grid-scale mode grows by orders of
  magnitude; a clean run stays near 1 uncontrolled and within the changes of the actuation otherwise;
* the wall-Nu mismatch ``|Nu_bottom - Nu_top| / Nu``: at the end (uncontrolled: the steady state where
  the flow is steady), and of the time means over the second half of the run;
* the scalar bounds: the overshoot of T beyond its maximum-principle bounds (initial field and wall values)
  per step, as a fraction of their span: what the guard's tolerance must allow;
* steps per time unit.

Cost: at Ra = 1e4 on 96x64, compiled, B = 1 and 8, the default against the former limit (the smaller of
the Courant step at 1.25 and the x-Fourier step at 0.2, kept while within 10 %, from the maximum speeds, with
no bounds guard: :class:`FormerLimit`), configurations taking turns sample by sample (15 time units of random
actions each), medians. The time ratio is that of the process's CPU time (one thread): on a shared machine the
wall time also counts the moments another process held the core (two identical configurations of one run, on
a loaded machine, differed by 9 % in wall time and by 0.1 % in CPU time); both times are recorded. Runs at
different times still scatter: four runs on a shared 2-core machine gave time ratios of 1.18-1.47 at B = 1 and
1.28-1.53 at B = 8, two on the idle machine 1.21-1.28 and 1.44-1.45, and two beside three other processes
1.00-1.02 and 1.12-1.23 (the load hides part of the per-step cost), while the step ratios do not depend on the load.
"""

from __future__ import annotations

import argparse
import functools
import math
import multiprocessing
import os
import platform
import statistics
import time
from pathlib import Path

import numpy as np
import torch

from sb3_convection.envs.actuation import WallActuation
from sb3_convection.physics import (
    BoussinesqSolver,
    FlowState,
    RBCConfig,
    SimulationDiverged,
    nusselt,
    nusselt_bottom,
    nusselt_top,
)
from sb3_convection.physics.baseline import load_baseline
from sb3_convection.physics.initial_conditions import perturbed_conduction_state
from sb3_convection.physics.solver import CFL_DRIFT, REMAINING_TOLERANCE
from results_io import markdown_table, save_results

ACTION_TIME = 1.5
N_SEGMENTS = 10
N_ENVS = 3  # one uncontrolled, two actuated
GRID_SCALE = 0.8  # k_x dx from which a mode counts as grid-scale (in units of pi)
WINDOW = 10  # actions over which the grid-scale growth is taken (15 time units)
GRIDS = [(48, 32), (96, 64), (192, 128), (384, 256)]
REGIMES = [(ra, pr) for ra in (1e4, 3e4, 1e5) for pr in (0.71, 7.0)]


def parse_args() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="a tenth of every horizon and fewer cost samples")
    parser.add_argument("--seed", type=int, default=0, help="seed of the random actions")
    parser.add_argument("--threads", type=int, default=1, help="torch intra-op threads")
    parser.add_argument("--workers", type=int, default=1, help="processes that run the regimes (one thread each)")
    parser.add_argument(
        "--cost-only",
        action="store_true",
        help="only the cost comparison, to results/solver_stability_cost.json unless --output says otherwise",
    )
    parser.add_argument("--output", type=Path, help="default: results/solver_stability.json")
    args = parser.parse_args()
    if args.output is None:
        name = "solver_stability_cost.json" if args.cost_only else "solver_stability.json"
        args.output = Path(__file__).parent / "results" / name
    return args


class InstrumentedSolver(BoussinesqSolver):
    """The solver with a per-environment record, over every step, of each scalar's least and greatest value."""

    def reset_records(self) -> None:
        self.extent = torch.stack(
            (torch.full((self.batch_size,), math.inf), torch.full((self.batch_size,), -math.inf)), dim=-1
        ).double()
        self.steps = 0

    def _controlled_step(self, fields, history, plan, previous_dt, remaining, measures, *args):
        out = super()._controlled_step(fields, history, plan, previous_dt, remaining, measures, *args)
        active = remaining > REMAINING_TOLERANCE
        temperature = out[4][2][:, 0].double()  # the new flow's (B, 2) extent of T
        self.extent[:, 0] = torch.where(active, torch.minimum(self.extent[:, 0], temperature[:, 0]), self.extent[:, 0])
        self.extent[:, 1] = torch.where(active, torch.maximum(self.extent[:, 1], temperature[:, 1]), self.extent[:, 1])
        return out


class FormerLimit(BoussinesqSolver):
    """The solver before the coupled limit and the bounds guard: the Courant target and the x-Fourier cap 0.2,
    taken apart, from the maximum speeds alone.

    Its per-step measures are the former ones too (the maximum speeds, no binned cell velocities, no scalar
    extent), so that the comparison holds the whole cost of the default's stability limit and guard.
    """

    def _flow_measures(self, u: torch.Tensor, v: torch.Tensor, s: torch.Tensor) -> tuple[torch.Tensor, ...]:
        speed = torch.stack((u.abs().amax(dim=(-2, -1)), v.abs().amax(dim=(-2, -1))), dim=-1)
        unused_stable_dt = torch.full((len(u),), math.inf, dtype=torch.float64, device=u.device)
        # an extent from +inf down to -inf lies within any bounds: no guard
        inside = torch.tensor([math.inf, -math.inf], dtype=s.dtype, device=s.device).expand(len(s), s.shape[1], 2)
        return speed, unused_stable_dt, inside

    def step_limits(self, max_velocity: torch.Tensor, stable_dt: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        cfg = self.config
        velocity = max_velocity.double()
        rate = velocity[:, 0] / cfg.dx + velocity[:, 1] / cfg.dy
        fourier_dt = 0.2 * cfg.dx**2 / max(cfg.viscosity, cfg.kappa)
        limit = (self.scheme.cfl / rate.clamp_min(1e-30)).clamp(max=min(fourier_dt, self.scheme.dt_max))
        return limit, limit * (1 + CFL_DRIFT)


def grid_scale_energy(temperature: torch.Tensor) -> tuple[np.ndarray, np.ndarray]:
    """``(B,)`` energy of the temperature's x-fluctuation at ``k_x dx >= 0.8 pi``, and in all ``k_x > 0``."""
    spectrum = torch.fft.rfft(temperature.double(), dim=-1).abs().square().sum(-2)  # (B, nx/2 + 1)
    nx = temperature.shape[-1]
    theta = 2 * torch.arange(spectrum.shape[-1], dtype=torch.float64) / nx  # k_x dx in units of pi
    return spectrum[:, theta >= GRID_SCALE].sum(-1).numpy(), spectrum[:, 1:].sum(-1).numpy()


def bilinear(values: torch.Tensor, x0: float, dx: float, y0: float, dy: float):
    """A callable of ``(x, y)`` interpolating ``values[j, i]`` given at ``(x0 + i dx, y0 + j dy)`` bilinearly."""

    def at(x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
        x, y = torch.broadcast_tensors(x, y)
        fx, fy = (x - x0) / dx, (y - y0) / dy
        i = fx.floor().clamp(0, values.shape[1] - 2).long()
        j = fy.floor().clamp(0, values.shape[0] - 2).long()
        wx, wy = fx - i, fy - j
        return (1 - wy) * ((1 - wx) * values[j, i] + wx * values[j, i + 1]) + wy * (
            (1 - wx) * values[j + 1, i] + wx * values[j + 1, i + 1]
        )

    return at


def prolong(state: FlowState, coarse: RBCConfig, fine: RBCConfig) -> FlowState:
    """Environment 0 of ``state`` interpolated bilinearly onto the finer grid of ``fine``.

    Periodic columns are added on both sides in x; the cell-centred fields get ghost rows beyond the walls
    that put the wall value (no slip for ``u``, the wall temperatures for ``T``) on the wall.
    """
    dx, dy = coarse.dx, coarse.dy

    def wrap(values: torch.Tensor) -> torch.Tensor:
        return torch.cat((values[:, -1:], values, values[:, :1]), dim=1)

    def with_ghosts(values: torch.Tensor, bottom: torch.Tensor, top: torch.Tensor) -> torch.Tensor:
        return torch.cat(((2 * bottom - values[0])[None], values, (2 * top - values[-1])[None]), dim=0)

    u, v, temperature = state.u[0].double(), state.v[0].double(), state.temperature[0].double()
    zero = torch.zeros(coarse.nx, dtype=torch.float64)
    bottom, top = state.bottom_temperature[0].double(), torch.full_like(zero, coarse.t_top)
    y_ghost = -0.5 * coarse.ly - 0.5 * dy  # the ghost row below the first cell centre
    return FlowState.from_fields(
        fine,
        T=bilinear(wrap(with_ghosts(temperature, bottom, top)), -0.5 * dx, dx, y_ghost, dy),
        u=bilinear(wrap(with_ghosts(u, zero, zero)), -dx, dx, y_ghost, dy),
        v=bilinear(wrap(v), -0.5 * dx, dx, -0.5 * coarse.ly, dy),
    )


def run_case(config: RBCConfig, start: FlowState, duration: float, seed: int, compile_step: bool) -> tuple[dict, FlowState]:
    """One batch of ``N_ENVS`` environments from ``start``; the figures and the uncontrolled end state."""
    actuation = WallActuation(config.nx, N_SEGMENTS)
    solver = InstrumentedSolver(config, N_ENVS, dtype=torch.float32, compile=compile_step, state=start)
    solver.reset_records()
    generator = torch.Generator().manual_seed(seed)
    controlled = torch.arange(N_ENVS) > 0
    alive = torch.ones(N_ENVS, dtype=torch.bool)
    divergences: list[dict] = []
    n_actions = max(1, round(duration / ACTION_TIME))
    grid_scale, total, bottom, top, mean_nu = [], [], [], [], []
    steps = 0
    start_time = time.perf_counter()
    for _ in range(n_actions):
        actions = torch.rand(N_ENVS, N_SEGMENTS, generator=generator, dtype=torch.float64) * 2 - 1
        wall = config.t_bottom + actuation(actions) * (controlled & alive)[:, None]
        solver.set_bottom_temperature(wall)
        try:
            steps += solver.advance(ACTION_TIME)
        except SimulationDiverged as error:
            for index, at, field in zip(error.env_indices, error.times, error.fields, strict=True):
                divergences.append({"env": index, "time": at, "reason": error.reason, "field": field})
            alive[error.env_indices] = False
            break  # a divergence at the default is the finding; the figures below cover the run up to it
        energy, all_energy = grid_scale_energy(solver.state.temperature)
        grid_scale.append(energy)
        total.append(all_energy)
        bottom.append(nusselt_bottom(solver.state, config).double().numpy())
        top.append(nusselt_top(solver.state, config).double().numpy())
        mean_nu.append(nusselt(solver.state, config).double().numpy())
    elapsed = time.perf_counter() - start_time
    simulated = float(solver.state.time[0] - start.time[0])
    grid_scale, total = np.array(grid_scale), np.array(total)
    bottom, top, mean_nu = np.array(bottom), np.array(top), np.array(mean_nu)
    settled = slice(WINDOW, None)
    share = grid_scale[settled] / np.maximum(total[settled], 1e-300)
    # growth over the windows that end in the second half of the run (the first half holds the transient from a
    # smooth start, whose grid-scale content begins at round-off); a run of fewer actions compares its ends
    later = grid_scale[max(WINDOW, len(grid_scale) // 2) :]
    earlier = grid_scale[max(WINDOW, len(grid_scale) // 2) - WINDOW : len(grid_scale) - WINDOW]
    if len(later) == 0:
        later, earlier = grid_scale[-1:], grid_scale[:1]
    growth = later / np.maximum(earlier, 1e-300)
    half = slice(len(mean_nu) // 2, None)
    bounds = solver.scalar_bounds[:, 0].double()
    span = bounds[:, 1] - bounds[:, 0]
    overshoot = torch.maximum(bounds[:, 0] - solver.extent[:, 0], solver.extent[:, 1] - bounds[:, 1]).clamp_min(0) / span
    per_env = []
    for env in range(N_ENVS):
        per_env.append(
            {
                "controlled": bool(controlled[env]),
                "grid_scale_share_max": float(share[:, env].max()) if len(share) else math.nan,
                "grid_scale_growth_max": float(growth[:, env].max()),
                "nu_end": float(mean_nu[-1, env]),
                "wall_mismatch_end": float(abs(bottom[-1, env] - top[-1, env]) / mean_nu[-1, env]),
                "wall_mismatch_mean": float(abs(bottom[half, env].mean() - top[half, env].mean()) / mean_nu[half, env].mean()),
                "t_min": float(solver.extent[env, 0]),
                "t_max": float(solver.extent[env, 1]),
                "bounds": bounds[env].tolist(),
                "overshoot": float(overshoot[env]),
            }
        )
    figures = {
        "duration": simulated,
        "divergences": divergences,
        "steps_per_time_unit": steps / max(simulated, 1e-9),
        "seconds": elapsed,
        "compiled": solver.compiled,
        "envs": per_env,
    }
    end = solver.state.map(lambda t: t[:1].clone())
    return figures, end


def regime_runs(regime: tuple[float, float], quick: bool, seed: int, threads: int) -> dict[str, dict]:
    """Every grid of one ``(Ra, Pr)`` regime (see the module docstring)."""
    torch.set_num_threads(threads)
    # every grid is a graph of its own (two, with the masked end of an advance), more than dynamo's default of 8
    torch._dynamo.config.recompile_limit = 4 * len(GRIDS) + 8
    ra, pr = regime
    scale = 0.1 if quick else 1.0
    results: dict[str, dict] = {}
    previous: tuple[RBCConfig, FlowState] | None = None
    for nx, ny in GRIDS:
        config = RBCConfig(nx=nx, ny=ny, ra=ra, pr=pr)
        paper_regime = ra == 1e4 and pr == 0.71
        if nx <= 96 and paper_regime:
            start, duration, origin = load_baseline(config), 100.0, "shipped steady state"
        elif nx <= 96 or (nx == 192 and paper_regime):
            duration = 300.0 if nx == 192 else 100.0
            start, origin = perturbed_conduction_state(config), "perturbed conduction"
        else:
            start, duration = prolong(previous[1], previous[0], config), 20.0 if nx == 192 else 3.0
            origin = f"{previous[0].nx}x{previous[0].ny} end state"
        duration *= scale
        figures, end = run_case(config, start, duration, seed, compile_step=nx == 192 and duration > 100)
        figures["start"] = origin
        results[f"ra{ra:g}_pr{pr:g}_{nx}x{ny}"] = {"ra": ra, "pr": pr, "nx": nx, "ny": ny, **figures}
        print(
            f"Ra {ra:g}, Pr {pr:g}, {nx}x{ny}: {duration:g} time units from {origin}, "
            f"{figures['steps_per_time_unit']:.1f} steps/tu, {len(figures['divergences'])} divergences, "
            f"{figures['seconds']:.0f} s",
            flush=True,
        )
        if nx in (96, 192):
            previous = (config, end)
    return results


def cost_comparison(quick: bool, seed: int) -> dict:
    """Wall time and steps of the default against :class:`FormerLimit` at Ra 1e4 on 96x64, compiled, in turns."""
    config = RBCConfig()
    actuation = WallActuation(config.nx, N_SEGMENTS)
    rounds, sample_actions = (3, 4) if quick else (7, 10)
    load = os.getloadavg()
    results = {}
    solvers = {}
    for batch in (1, 8):
        for name, kind in [("former", FormerLimit), ("default", BoussinesqSolver)]:
            solver = kind(config, batch, dtype=torch.float32, compile=True, state=load_baseline(config))
            solvers[(batch, name)] = (solver, torch.Generator().manual_seed(seed))

    def sample(key: tuple[int, str], n_actions: int) -> tuple[float, float, int]:
        solver, generator = solvers[key]
        steps, start, cpu_start = 0, time.perf_counter(), time.process_time()
        for _ in range(n_actions):
            actions = torch.rand(solver.batch_size, N_SEGMENTS, generator=generator, dtype=torch.float64) * 2 - 1
            solver.set_bottom_temperature(config.t_bottom + actuation(actions))
            steps += solver.advance(ACTION_TIME)
        return time.perf_counter() - start, time.process_time() - cpu_start, steps

    for key in solvers:
        sample(key, 2)  # compilation and warm-up
    samples: dict[tuple[int, str], list[tuple[float, float, int]]] = {key: [] for key in solvers}
    for _ in range(rounds):
        for key in solvers:
            samples[key].append(sample(key, sample_actions))
    for batch in (1, 8):
        row = {}
        per_episode_per_env = 300.0 / (batch * sample_actions * ACTION_TIME)
        for name in ("former", "default"):
            taken = samples[(batch, name)]
            row[name] = {
                "seconds_per_episode_per_env": statistics.median(s for s, _, _ in taken) * per_episode_per_env,
                "cpu_seconds_per_episode_per_env": statistics.median(c for _, c, _ in taken) * per_episode_per_env,
                "steps_per_time_unit": sum(n for _, _, n in taken) / (len(taken) * sample_actions * ACTION_TIME),
                "compiled": solvers[(batch, name)][0].compiled,
            }
        cpu = "cpu_seconds_per_episode_per_env"
        row["time_ratio"] = row["default"][cpu] / row["former"][cpu]
        row["wall_time_ratio"] = row["default"]["seconds_per_episode_per_env"] / row["former"]["seconds_per_episode_per_env"]
        row["steps_ratio"] = row["default"]["steps_per_time_unit"] / row["former"]["steps_per_time_unit"]
        results[f"B{batch}"] = row
    return {"rounds": rounds, "sample_time_units": sample_actions * ACTION_TIME, "by_batch": results, "load": load}


def markdown(summary: dict) -> str:
    lines = [
        f"Solver stability, scheme ab2cn (default limits), float32, {N_ENVS} environments per case (env 0 "
        f"uncontrolled, 1-2 random actions at the cap), {summary['threads']} thread(s), torch {summary['torch']}",
        "",
    ]
    header = [
        "Ra",
        "Pr",
        "grid",
        "start",
        "time units",
        "steps / tu",
        "diverged",
        "env",
        "grid-scale share max",
        "grid-scale growth max (15 tu)",
        "Nu end",
        "wall mismatch end",
        "wall mismatch mean",
        "T min",
        "T max",
        "overshoot",
    ]
    rows = []
    for case in summary["cases"].values():
        for env, figures in enumerate(case["envs"]):
            label = "uncontrolled" if not figures["controlled"] else f"actuated {env}"
            rows.append(
                (
                    f"{case['ra']:g}",
                    f"{case['pr']:g}",
                    f"{case['nx']}x{case['ny']}",
                    case["start"],
                    f"{case['duration']:g}",
                    f"{case['steps_per_time_unit']:.1f}",
                    len(case["divergences"]),
                    label,
                    f"{figures['grid_scale_share_max']:.1e}",
                    f"{figures['grid_scale_growth_max']:.2f}",
                    f"{figures['nu_end']:.5f}",
                    f"{figures['wall_mismatch_end']:.1e}",
                    f"{figures['wall_mismatch_mean']:.1e}",
                    f"{figures['t_min']:.4f}",
                    f"{figures['t_max']:.4f}",
                    f"{figures['overshoot']:.1e}",
                )
            )
    lines += markdown_table(header, rows)
    failures = [(key, d) for key, case in summary["cases"].items() for d in case["divergences"]]
    if failures:
        lines.append("")
        lines += markdown_table(
            ["case", "env", "time", "reason", "field"],
            ((key, d["env"], f"{d['time']:.2f}", d["reason"], d["field"]) for key, d in failures),
        )
    return "\n".join([*lines, "", cost_table(summary["cost"])])


def cost_table(cost: dict) -> str:
    lines = [
        f"Cost at Ra 1e4, 96x64, compiled: medians of {cost['rounds']} samples of {cost['sample_time_units']:g} time units "
        "of random actions at the cap, the configurations in turns",
        "",
    ]
    rows = []
    for batch, row in cost["by_batch"].items():
        for name in ("former", "default"):
            figures = row[name]
            ratio_keys = ("time_ratio", "wall_time_ratio", "steps_ratio")
            ratios = tuple(f"{row[key]:.3f}" for key in ratio_keys) if name == "default" else (1, 1, 1)
            rows.append(
                (
                    batch[1:],
                    name,
                    f"{figures['cpu_seconds_per_episode_per_env']:.2f}",
                    f"{figures['seconds_per_episode_per_env']:.2f}",
                    f"{figures['steps_per_time_unit']:.1f}",
                    *ratios,
                )
            )
    header = ["B", "limit", "CPU s / episode / env", "wall s / episode / env", "steps / time unit", "time ratio (CPU)"]
    lines += markdown_table([*header, "wall-time ratio", "steps ratio"], rows)
    load = ", ".join(f"{value:.1f}" for value in cost["load"])
    lines += ["", f"Load average (1, 5, 15 min) at the start: {load} on {os.cpu_count()} cores"]
    return "\n".join(lines)


def main() -> None:
    args = parse_args()
    torch.set_num_threads(args.threads)
    header = {
        "device_name": platform.processor() or platform.machine(),
        "threads": torch.get_num_threads(),
        "torch": torch.__version__,
    }
    if args.cost_only:
        cost = cost_comparison(args.quick, args.seed)
        table = f"{header['threads']} thread(s), torch {header['torch']}, {header['device_name']}\n\n{cost_table(cost)}"
        save_results(args.output, {**header, "quick": args.quick, "seed": args.seed, "cost": cost}, table)
        return
    run = functools.partial(regime_runs, quick=args.quick, seed=args.seed, threads=args.threads)
    if args.workers > 1:
        with multiprocessing.get_context("spawn").Pool(args.workers) as pool:
            parts = pool.map(run, REGIMES, chunksize=1)
    else:
        parts = [run(regime) for regime in REGIMES]
    cases = {key: case for part in parts for key, case in part.items()}
    cost = cost_comparison(args.quick, args.seed)
    summary = {
        **header,
        "quick": args.quick,
        "seed": args.seed,
        "cases": cases,
        "cost": cost,
    }
    save_results(args.output, summary, markdown(summary))


if __name__ == "__main__":
    main()
