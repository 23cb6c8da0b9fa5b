"""Double-diffusive solver speed at 128x512: the default scheme against the paper's, side by side.

    python benchmarks/ddc_speed.py [--quick] [--device cpu|cuda] [--height-units full half] [--batch-sizes 1 8]
                                   [--time T] [--paper-time T] [--repeats R] [--threads N] [--no-compile] [--output PATH]

For each height unit (``DDCConfig.height_unit``), from the shipped baseline (the spun-up flow with its fresh salt
layers) under one fixed sequence of random actions (eight segments, constrained as the environments do):

* default: the environments' scheme (:func:`~sb3_convection.physics.baseline.case_scheme`: ``"ab2cn"``, with the
  x-diffusion implicit too at full height), adaptive steps, float32, compiled where torch.compile works;
* paper: explicit Adams-Bashforth 2 for everything (scheme ``"paper"``), float64, eager, at the paper's fixed step
  ``dt = 2e-3`` (750 steps per 1.5-unit action) where that step is stable, else at the scheme's own adaptive step
  (Courant number 0.1 as in the paper's section 2.2, below the stable step of the solver's stability analysis).

Whether ``dt = 2e-3`` is stable is asked of the solver first: its linear stability analysis of the flow
(``BoussinesqSolver.stable_step``), the largest amplification of a Fourier mode at that step
(:func:`~sb3_convection.physics.stability.max_amplification`, with the flow's fastest velocities and the
viscosity, the largest diffusivity) and an attempted action at that fixed step, which the solver's guards stop if
the step is beyond the stable one.

Speed: seconds of wall time per 300-time-unit episode per environment, from a few time units per sample
(``--time``; ``--paper-time`` for the paper's scheme, whose steps are many) scaled up, the median over repeats;
the configurations take turns, one sample each per round. Writes a JSON file and a markdown table beside it.
"""

from __future__ import annotations

import argparse
import platform
import statistics
import time
from pathlib import Path

import torch

from sb3_convection.envs.actuation import WallActuation
from sb3_convection.physics import BoussinesqSolver, DDCConfig, FlowState, SchemeConfig, SimulationDiverged
from sb3_convection.physics.baseline import case_scheme, load_baseline
from sb3_convection.physics.stability import max_amplification
from results_io import markdown_table, save_results

EPISODE_TIME = 300.0
ACTION_TIME = 1.5
PAPER_DT = ACTION_TIME / 750
N_SEGMENTS = 8
EPISODE_TARGET_SECONDS = 300.0  # at most 5 minutes per episode per environment at B = 8, one thread
SPEEDUP_TARGET = 10.0


def parse_args() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--quick", action="store_true", help="one round of short samples")
    parser.add_argument("--height-units", nargs="+", choices=["full", "half"], default=["full", "half"])
    parser.add_argument("--batch-sizes", type=int, nargs="+", default=[1, 8])
    parser.add_argument("--time", type=float, default=None, help="time units per sample, default scheme (3; quick 1.5)")
    parser.add_argument("--paper-time", type=float, default=None, help="time units per sample, paper (0.1; quick 0.02)")
    parser.add_argument("--repeats", type=int, default=None, help="rounds (3; quick 1)")
    parser.add_argument("--threads", type=int, default=1, help="torch intra-op threads")
    parser.add_argument("--no-compile", action="store_true", help="time the default scheme eagerly")
    parser.add_argument("--output", type=Path, default=Path(__file__).parent / "results" / "ddc_speed.json")
    return parser.parse_args()


def synchronize(device: str) -> None:
    if device.startswith("cuda"):
        torch.cuda.synchronize()


def wall_profiles(config: DDCConfig, n_actions: int, seed: int = 0) -> list[torch.Tensor]:
    """Bottom-wall temperatures ``(nx,)`` float64 of random actions, constrained and smoothed as in the environments."""
    generator = torch.Generator().manual_seed(seed)
    actuation = WallActuation(config.nx, N_SEGMENTS)
    actions = 2 * torch.rand(n_actions, N_SEGMENTS, generator=generator, dtype=torch.float64) - 1
    return list(config.t_bottom + actuation(actions))


def paper_step_probe(config: DDCConfig, baseline: FlowState, device: str) -> dict:
    """Is the paper's ``dt = 2e-3`` stable for the baseline flow? The solver's analysis, the growth, one attempt."""
    scheme = SchemeConfig.preset("paper", fixed_dt=PAPER_DT)
    solver = BoussinesqSolver(config, 1, scheme, device=device, dtype=torch.float64, state=baseline)
    stable_dt = solver.stable_step().item()
    max_u, max_v = solver.max_velocity()[0].tolist()
    nu = config.viscosity
    growth = max_amplification(
        max_u * PAPER_DT / config.dx,
        max_v * PAPER_DT / config.dy,
        nu * PAPER_DT / config.dx**2,
        nu * PAPER_DT / config.dy**2,
        implicit_y=False,
    )
    try:
        solver.advance(ACTION_TIME)
        outcome = "ran one action"
    except SimulationDiverged as error:
        outcome = f"diverged: {error.reason} at t = {error.times[0]:.4f}"
    default = BoussinesqSolver(config, 1, case_scheme(config), device=device, dtype=torch.float64, state=baseline)
    planned, _ = default.step_limits(default.max_velocity(), default.stable_step())
    return {
        "paper_dt": PAPER_DT,
        "paper_stable_dt": stable_dt,
        "paper_dt_is_stable": PAPER_DT <= stable_dt and outcome == "ran one action",
        "paper_dt_max_amplification_per_step": growth,
        "paper_dt_attempt": outcome,
        "explicit_x_viscous_limit": 0.25 * config.dx**2 / nu,
        "explicit_xy_viscous_limit": 0.25 / (nu * (1 / config.dx**2 + 1 / config.dy**2)),
        "default_stable_dt": default.stable_step().item(),
        "default_planned_dt": planned.item(),
        "max_velocity": [max_u, max_v],
    }


class TimedConfiguration:
    """One configuration, warmed up (compiled), whose samples are taken in turn with the others'.

    :param sim_time: time units per sample.
    """

    def __init__(
        self,
        config: DDCConfig,
        baseline: FlowState,
        batch: int,
        scheme: SchemeConfig,
        dtype: torch.dtype,
        device: str,
        compile_step: bool,
        sim_time: float,
        profiles: list[torch.Tensor],
    ) -> None:
        self.batch, self.device, self.profiles, self.sim_time = batch, device, profiles, sim_time
        self.solver = BoussinesqSolver(config, batch, scheme, device=device, dtype=dtype, compile=compile_step, state=baseline)
        start = time.perf_counter()
        self.solver.set_bottom_temperature(profiles[0][None].expand(batch, -1))
        self.solver.advance(min(sim_time, ACTION_TIME) / 10)  # compiles on the first step
        synchronize(device)
        self.warm_up = time.perf_counter() - start
        self.samples: list[float] = []
        self.steps = 0
        self.actions = 0

    def sample(self) -> None:
        """Time ``sim_time`` time units, in actions of up to 1.5 units, as seconds per episode per environment."""
        synchronize(self.device)
        start = time.perf_counter()
        self.steps, remaining = 0, self.sim_time
        while remaining > 1e-9:
            duration = min(ACTION_TIME, remaining)
            profile = self.profiles[self.actions % len(self.profiles)]
            self.solver.set_bottom_temperature(profile[None].expand(self.batch, -1))
            self.steps += self.solver.advance(duration)
            self.actions += 1
            remaining -= duration
        synchronize(self.device)
        elapsed = time.perf_counter() - start
        self.samples.append(elapsed / self.sim_time * EPISODE_TIME / self.batch)

    def result(self) -> dict:
        seconds = statistics.median(self.samples)
        return {
            "batch_size": self.batch,
            "seconds_per_episode_per_env": seconds,
            "samples": self.samples,
            "steps_per_time_unit": self.steps / self.sim_time,
            "milliseconds_per_step": 1e3 * seconds * self.batch / EPISODE_TIME / (self.steps / self.sim_time),
            "warm_up_seconds": self.warm_up,
            "compiled": self.solver.compiled,
        }


def markdown(summary: dict) -> str:
    sample = summary["simulated_time_per_sample"]
    lines = [
        f"DDC solver speed, 128x512, {summary['device_name']} ({summary['device']}), {summary['threads']} thread(s), "
        f"torch {summary['torch']}, {summary['repeats']} round(s), samples of {sample['default']} (default) and "
        f"{sample['paper']} (paper) time units, scaled to 300",
        "",
    ]
    speeds = []
    for height, rows in summary["heights"].items():
        configurations = rows["configurations"]
        for name, row in configurations.items():
            cost = row["seconds_per_episode_per_env"]
            paper = configurations[f"paper_{rows['paper_step']}_f64_B{row['batch_size']}"]["seconds_per_episode_per_env"]
            speeds.append(
                (
                    height,
                    name,
                    f"{cost:.0f}",
                    f"{cost / 60:.1f}",
                    f"{paper / cost:.1f}x",
                    f"{row['steps_per_time_unit']:.0f}",
                    f"{row['milliseconds_per_step']:.1f}",
                    f"{row['warm_up_seconds']:.0f}",
                    row["compiled"],
                )
            )
    lines += markdown_table(
        [
            "height",
            "configuration",
            "s / episode / env",
            "min / episode / env",
            "speed-up over paper, same B",
            "steps / time unit",
            "ms / step",
            "warm-up s",
            "compiled",
        ],
        speeds,
    )
    probes = []
    for height, rows in summary["heights"].items():
        probe = rows["paper_step_probe"]
        probes.append(
            (
                height,
                f"{probe['paper_dt']:.1e}",
                f"{probe['paper_stable_dt']:.2e}",
                f"{probe['paper_dt_max_amplification_per_step']:.3g}",
                probe["paper_dt_attempt"],
                f"{probe['explicit_x_viscous_limit']:.2e} / {probe['explicit_xy_viscous_limit']:.2e}",
                f"{probe['default_stable_dt']:.2e}, {probe['default_planned_dt']:.2e}",
            )
        )
    lines.append("")
    lines += markdown_table(
        [
            "height",
            "paper dt",
            "its stable dt (solver analysis)",
            "max amplification per step at dt = 2e-3",
            "attempt at dt = 2e-3",
            "explicit viscous limit x / x+y",
            "default scheme: stable dt, planned dt",
        ],
        probes,
    )
    lines += [
        "",
        f"Targets: at most {EPISODE_TARGET_SECONDS / 60:.0f} min per episode per environment at B = 8 on one thread, "
        f"and at least {SPEEDUP_TARGET:.0f}x the paper's scheme. Where dt = 2e-3 is unstable the paper's scheme runs at "
        "its adaptive step ('adaptive': CFL 0.1, at most the stable step).",
    ]
    return "\n".join(lines)


def main() -> None:
    args = parse_args()
    torch.set_num_threads(args.threads)
    device = args.device
    repeats = args.repeats or (1 if args.quick else 3)
    default_time = args.time or (1.5 if args.quick else 3.0)
    paper_time = args.paper_time or (0.02 if args.quick else 0.1)
    compile_step = not args.no_compile
    heights = {}
    for height_unit in args.height_units:
        config = DDCConfig(height_unit=height_unit)
        baseline = load_baseline(config)
        print(f"{height_unit} height: is the paper's dt = 2e-3 stable? ...", flush=True)
        probe = paper_step_probe(config, baseline, device)
        print(probe, flush=True)
        paper_step = "dt0.002" if probe["paper_dt_is_stable"] else "adaptive"
        paper_scheme = SchemeConfig.preset("paper", **({"fixed_dt": PAPER_DT} if probe["paper_dt_is_stable"] else {}))
        profiles = wall_profiles(config, 16)
        print(f"{height_unit} height: compiling and warming up ...", flush=True)
        configurations = {}
        for batch in args.batch_sizes:
            configurations[f"default_f32_B{batch}"] = TimedConfiguration(
                config, baseline, batch, case_scheme(config), torch.float32, device, compile_step, default_time, profiles
            )
            configurations[f"paper_{paper_step}_f64_B{batch}"] = TimedConfiguration(
                config, baseline, batch, paper_scheme, torch.float64, device, False, paper_time, profiles
            )
        # the configurations take turns, so that a change in the machine's load affects them alike
        for repeat in range(repeats):
            print(f"{height_unit} height: round {repeat + 1} of {repeats} ...", flush=True)
            for timed in configurations.values():
                timed.sample()
        heights[height_unit] = {
            "paper_step": paper_step,
            "paper_step_probe": probe,
            "configurations": {name: timed.result() for name, timed in configurations.items()},
        }
    device_name = torch.cuda.get_device_name() if device.startswith("cuda") else platform.processor() or platform.machine()
    summary = {
        "device": device,
        "device_name": device_name,
        "threads": torch.get_num_threads(),
        "torch": torch.__version__,
        "quick": args.quick,
        "repeats": repeats,
        "simulated_time_per_sample": {"default": default_time, "paper": paper_time},
        "episode_target_seconds": EPISODE_TARGET_SECONDS,
        "speedup_target": SPEEDUP_TARGET,
        "heights": heights,
    }
    for rows in heights.values():
        costs = {
            (name.split("_")[0], row["batch_size"]): row["seconds_per_episode_per_env"]
            for name, row in rows["configurations"].items()
        }
        smallest = min(args.batch_sizes)
        rows["speedup_at_equal_batch"] = {b: costs["paper", b] / costs["default", b] for b in args.batch_sizes}
        rows[f"speedup_best_default_over_paper_B{smallest}"] = costs["paper", smallest] / min(
            costs["default", b] for b in args.batch_sizes
        )
    save_results(args.output, summary, markdown(summary))


if __name__ == "__main__":
    main()
