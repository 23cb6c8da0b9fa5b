"""Solver speed and accuracy: the paper's configuration against the fast default, side by side.

    python benchmarks/solver_speed.py [--quick] [--device cpu|cuda] [--threads N] [--output PATH]

* paper: scheme "paper" (explicit AB2) with 750 substeps per 1.5-unit action (dt = 0.002), float64,
  one environment, eager;
* fast: scheme "ab2cn" (AB2 + Crank-Nicolson y-diffusion, adaptive dt at the default CFL), float32,
  compiled where torch.compile works, at several batch sizes.

Speed: seconds of wall time per 300-time-unit episode per environment, measured over a shortened run
from the shipped baseline and scaled, the median of repeats; the configurations take turns, one
sample each per round. Accuracy: the largest relative deviation
of Nu(t) (sampled every 0.5 time units) from a dt = 0.002 reference under one fixed, time-varying
actuation sequence. Writes a JSON file and prints a markdown table.
"""

from __future__ import annotations

import argparse
import math
import platform
import statistics
import time
from pathlib import Path

import torch

from sb3_convection.physics.baseline import load_baseline
from sb3_convection.physics.config import RBCConfig, SchemeConfig
from sb3_convection.physics.diagnostics import nusselt
from sb3_convection.physics.solver import BoussinesqSolver
from results_io import markdown_table, save_results

EPISODE_TIME = 300.0
ACTION_TIME = 1.5
PAPER_DT = ACTION_TIME / 750


def parse_args() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--quick", action="store_true", help="fewer repeats and shorter runs (under a minute)")
    parser.add_argument("--batch-sizes", type=int, nargs="+", default=None, help="default: 1 8 32 (CUDA: up to 1024)")
    parser.add_argument("--threads", type=int, default=1, help="torch intra-op threads")
    parser.add_argument("--repeats", type=int, default=None)
    parser.add_argument("--no-compile", action="store_true", help="time the fast scheme eagerly")
    parser.add_argument("--output", type=Path, default=Path(__file__).parent / "results" / "solver_speed.json")
    return parser.parse_args()


def actuation_profiles(config: RBCConfig, n_actions: int, seed: int = 0) -> list[torch.Tensor]:
    """A fixed sequence of zero-mean bottom-wall profiles (amplitude 0.75), one per action."""
    generator = torch.Generator().manual_seed(seed)
    x = (torch.arange(config.nx, dtype=torch.float64) + 0.5) * config.dx
    profiles = []
    for _ in range(n_actions):
        amplitudes = torch.randn(5, generator=generator, dtype=torch.float64)
        phases = 2 * math.pi * torch.rand(5, generator=generator, dtype=torch.float64)
        wave = sum(amplitudes[m] * torch.sin((m + 1) * x + phases[m]) for m in range(5))
        profiles.append(config.t_bottom + 0.75 * wave / wave.abs().max())
    return profiles


def synchronize(device: str) -> None:
    if device.startswith("cuda"):
        torch.cuda.synchronize()


def make_solver(config, batch, scheme, dtype, device, compile_step):
    return BoussinesqSolver(
        config, batch, scheme, device=device, dtype=dtype, compile=compile_step, state=load_baseline(config)
    )


class TimedConfiguration:
    """One configuration, compiled and warmed up, whose samples are taken in turn with the others'."""

    def __init__(self, config, batch, scheme, dtype, device, compile_step, sim_time, profiles):
        self.batch, self.device, self.profiles = batch, device, profiles
        self.n_actions = max(1, round(sim_time / ACTION_TIME))
        self.solver = make_solver(config, batch, scheme, dtype, device, compile_step)
        start = time.perf_counter()
        self.solver.set_bottom_temperature(profiles[0][None].expand(batch, -1))
        self.solver.advance(ACTION_TIME / 10)  # compiles on the first step
        synchronize(device)
        self.warm_up = time.perf_counter() - start
        self.samples: list[float] = []
        self.steps = 0

    def sample(self) -> None:
        """Time one shortened run and record it as seconds per episode per environment."""
        synchronize(self.device)
        start = time.perf_counter()
        self.steps = 0
        for action in range(self.n_actions):
            profile = self.profiles[(len(self.samples) * self.n_actions + action) % len(self.profiles)]
            self.solver.set_bottom_temperature(profile[None].expand(self.batch, -1))
            self.steps += self.solver.advance(ACTION_TIME)
        synchronize(self.device)
        elapsed = time.perf_counter() - start
        self.samples.append(elapsed / (self.n_actions * ACTION_TIME) * EPISODE_TIME / self.batch)

    def result(self) -> dict:
        return {
            "seconds_per_episode_per_env": statistics.median(self.samples),
            "samples": self.samples,
            "steps_per_time_unit": self.steps / (self.n_actions * ACTION_TIME),
            "warm_up_seconds": self.warm_up,
            "compiled": self.solver.compiled,
        }


def nusselt_history(config, scheme, dtype, device, profiles):
    solver = make_solver(config, 1, scheme, dtype, device, False)
    history = []
    for profile in profiles:
        solver.set_bottom_temperature(profile[None])
        for _ in range(3):
            solver.advance(ACTION_TIME / 3)
            history.append(nusselt(solver.state, config).item())
    return torch.tensor(history, dtype=torch.float64)


def main() -> None:
    args = parse_args()
    torch.set_num_threads(args.threads)
    device = args.device
    config = RBCConfig()
    default_batches = [1, 8, 32] if not device.startswith("cuda") else [1, 32, 256, 1024]
    batch_sizes = args.batch_sizes or default_batches
    repeats = args.repeats or (1 if args.quick else 7)
    paper_time = 0.3 if args.quick else 1.5
    fast_time = 1.5 if args.quick else 15.0
    n_accuracy_actions = 3 if args.quick else 12
    profiles = actuation_profiles(config, max(n_accuracy_actions, 8))
    paper_scheme = SchemeConfig.preset("paper", fixed_dt=PAPER_DT)
    fast_scheme = SchemeConfig.preset("ab2cn")

    print("compiling and warming up ...", flush=True)
    configurations = {
        "paper_ab2_dt0.002_f64_B1": TimedConfiguration(
            config, 1, paper_scheme, torch.float64, device, False, paper_time, profiles
        )
    }
    for batch in batch_sizes:
        configurations[f"fast_ab2cn_f32_B{batch}"] = TimedConfiguration(
            config, batch, fast_scheme, torch.float32, device, not args.no_compile, fast_time, profiles
        )
    # the configurations take turns, so that a change in the machine's load affects them alike
    for repeat in range(repeats):
        print(f"round {repeat + 1} of {repeats} ...", flush=True)
        for timed in configurations.values():
            timed.sample()
    results = {name: timed.result() for name, timed in configurations.items()}

    print("accuracy against the dt = 0.002 reference ...", flush=True)
    accuracy_profiles = profiles[:n_accuracy_actions]
    reference = nusselt_history(config, paper_scheme, torch.float64, device, accuracy_profiles)
    errors = {}
    for name, scheme, dtype in [
        ("fast_ab2cn_f32", fast_scheme, torch.float32),
        ("fast_ab2cn_f64", fast_scheme, torch.float64),
    ]:
        history = nusselt_history(config, scheme, dtype, device, accuracy_profiles)
        errors[name] = ((history - reference).abs() / reference).max().item()

    paper_cost = results["paper_ab2_dt0.002_f64_B1"]["seconds_per_episode_per_env"]
    fast = {k: v for k, v in results.items() if k.startswith("fast")}
    best = min(fast, key=lambda k: fast[k]["seconds_per_episode_per_env"])
    summary = {
        "device": device,
        "device_name": torch.cuda.get_device_name()
        if device.startswith("cuda")
        else platform.processor() or platform.machine(),
        "threads": torch.get_num_threads(),
        "torch": torch.__version__,
        "quick": args.quick,
        "repeats": repeats,
        "simulated_time_per_sample": {"paper": paper_time, "fast": fast_time},
        "fast_scheme": {"name": fast_scheme.name, "cfl": fast_scheme.cfl, "dt_max": fast_scheme.dt_max},
        "seconds_per_episode": {k: v["seconds_per_episode_per_env"] for k, v in results.items()},
        "speedup_vs_paper": paper_cost / fast[best]["seconds_per_episode_per_env"],
        "best_configuration": best,
        "speedup_by_configuration": {k: paper_cost / v["seconds_per_episode_per_env"] for k, v in fast.items()},
        "max_rel_nu_error": errors["fast_ab2cn_f32"],
        "max_rel_nu_error_by_configuration": errors,
        "accuracy_simulated_time": n_accuracy_actions * ACTION_TIME,
        "details": results,
    }
    lines = [
        f"Solver speed, 96x64, {summary['device_name']} ({device}), {summary['threads']} thread(s), torch {torch.__version__}",
        "",
    ]
    lines += markdown_table(
        ["configuration", "s / episode / env", "speed-up", "steps / time unit", "warm-up s", "compiled"],
        (
            (
                name,
                f"{row['seconds_per_episode_per_env']:.3f}",
                f"{paper_cost / row['seconds_per_episode_per_env']:.1f}x",
                f"{row['steps_per_time_unit']:.1f}",
                f"{row['warm_up_seconds']:.1f}",
                row["compiled"],
            )
            for name, row in results.items()
        ),
    )
    lines.append("")
    lines += markdown_table(
        ["accuracy (max relative Nu(t) deviation from dt = 0.002)", "value"],
        ((name, f"{value:.2e}") for name, value in errors.items()),
    )
    save_results(args.output, summary, "\n".join(lines))


if __name__ == "__main__":
    main()
