"""Solver speed and accuracy: the paper's configuration against the fast default, side by side.

    python benchmarks/solver_speed.py [--quick] [--device cpu|cuda] [--output PATH]

* paper: scheme "paper" (explicit AB2) with 750 substeps per 1.5-unit action (dt = 0.002), float64,
  one environment, eager;
* fast: scheme "ab2cn" (AB2 + Crank-Nicolson y-diffusion, adaptive dt at the default CFL), float32,
  compiled where torch.compile works, at several batch sizes.

Speed: seconds of wall time per 300-time-unit episode per environment, measured over a shortened run
from the shipped baseline and scaled, the median of repeats. Accuracy: the largest relative deviation
of Nu(t) (sampled every 0.5 time units) from a dt = 0.002 reference under one fixed, time-varying
actuation sequence. Writes a JSON file and prints a markdown table.
"""

from __future__ import annotations

import argparse
import json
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


def time_configuration(config, batch, scheme, dtype, device, compile_step, sim_time, repeats, profiles):
    """Median wall seconds per episode per environment, steps per time unit and warm-up seconds."""
    solver = make_solver(config, batch, scheme, dtype, device, compile_step)
    start = time.perf_counter()
    solver.set_bottom_temperature(profiles[0][None].expand(batch, -1))
    solver.advance(ACTION_TIME / 10)  # compiles on the first step
    synchronize(device)
    warm_up = time.perf_counter() - start
    samples, steps = [], 0
    for repeat in range(repeats):
        synchronize(device)
        start = time.perf_counter()
        n_actions = max(1, round(sim_time / ACTION_TIME))
        steps = 0
        for action in range(n_actions):
            profile = profiles[(repeat * n_actions + action) % len(profiles)]
            solver.set_bottom_temperature(profile[None].expand(batch, -1))
            steps += solver.advance(ACTION_TIME)
        synchronize(device)
        elapsed = time.perf_counter() - start
        samples.append(elapsed / (n_actions * ACTION_TIME) * EPISODE_TIME / batch)
    return {
        "seconds_per_episode_per_env": statistics.median(samples),
        "samples": samples,
        "steps_per_time_unit": steps / (max(1, round(sim_time / ACTION_TIME)) * ACTION_TIME),
        "warm_up_seconds": warm_up,
        "compiled": solver.compiled,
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
    repeats = args.repeats or (1 if args.quick else 3)
    paper_time = 0.3 if args.quick else 1.5
    fast_time = 1.5 if args.quick else 6.0
    n_accuracy_actions = 3 if args.quick else 12
    profiles = actuation_profiles(config, max(n_accuracy_actions, 8))
    paper_scheme = SchemeConfig.preset("paper", fixed_dt=PAPER_DT)
    fast_scheme = SchemeConfig.preset("ab2cn")

    results: dict[str, dict] = {}
    print("timing the paper's configuration ...", flush=True)
    results["paper_ab2_dt0.002_f64_B1"] = time_configuration(
        config, 1, paper_scheme, torch.float64, device, False, paper_time, repeats, profiles
    )
    for batch in batch_sizes:
        print(f"timing the fast default at B={batch} ...", flush=True)
        results[f"fast_ab2cn_f32_B{batch}"] = time_configuration(
            config, batch, fast_scheme, torch.float32, device, not args.no_compile, fast_time, repeats, profiles
        )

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
    args.output.parent.mkdir(parents=True, exist_ok=True)
    args.output.write_text(json.dumps(summary, indent=2) + "\n")

    lines = [
        f"Solver speed, 96x64, {summary['device_name']} ({device}), {summary['threads']} thread(s), torch {torch.__version__}",
        "",
        "| configuration | s / episode / env | speed-up | steps / time unit | warm-up s | compiled |",
        "|---|---|---|---|---|---|",
    ]
    for name, row in results.items():
        cost = row["seconds_per_episode_per_env"]
        lines.append(
            f"| {name} | {cost:.3f} | {paper_cost / cost:.1f}x | {row['steps_per_time_unit']:.1f} | "
            f"{row['warm_up_seconds']:.1f} | {row['compiled']} |"
        )
    lines += ["", "| accuracy (max relative Nu(t) deviation from dt = 0.002) | value |", "|---|---|"]
    lines += [f"| {name} | {value:.2e} |" for name, value in errors.items()]
    table = "\n".join(lines)
    print(table)
    args.output.with_suffix(".md").write_text(table + "\n")


if __name__ == "__main__":
    main()
