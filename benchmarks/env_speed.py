"""Environment speed: the batched VecEnv against SB3's DummyVecEnv and against the raw solver.

    python benchmarks/env_speed.py [--quick] [--batch-sizes 1 8 32] [--steps N] [--repeats R] [--output PATH]

For each batch size B, in rounds where the three take turns action by action, on the paper's task
(96x64, 1.5 time units per action, float32, compiled solver), with the same fixed random actions everywhere:

* solver: ``BoussinesqSolver`` of B environments, ``set_bottom_temperature`` + ``advance(1.5)`` per action
  (the wall profiles precomputed outside the timing): the floor;
* batched: ``ConvectionVecEnv(B)``, ``step`` (validation, actuation, observations, Nu, rolls, infos);
* dummy: SB3's ``DummyVecEnv`` of B ``RBCEnv``, ``step``.

Reported: environment steps (actions) per second, the batched VecEnv's speed-up over DummyVecEnv and its
overhead over the raw solver (median over rounds of per-round ratios; target at most 10 %), and the
solver steps per action, which must match between the configurations (equal work). Writes a JSON file
and a markdown table beside it.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import time
from pathlib import Path

import numpy as np
import torch
from stable_baselines3.common.vec_env import DummyVecEnv

from sb3_convection.envs import ConvectionVecEnv, RBCEnv
from sb3_convection.envs.actuation import WallActuation
from sb3_convection.envs.task import ConvectionTask
from sb3_convection.physics import BoussinesqSolver, load_baseline
from results_io import markdown_table, save_results

OVERHEAD_TARGET = 0.10


def parse_args() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--batch-sizes", type=int, nargs="+", default=[1, 8, 32])
    parser.add_argument("--steps", type=int, default=8, help="actions per timed round")
    parser.add_argument("--repeats", type=int, default=3, help="timed rounds per configuration")
    parser.add_argument("--threads", type=int, default=1, help="torch intra-op threads")
    parser.add_argument("--no-compile", action="store_true", help="eager solver")
    parser.add_argument("--quick", action="store_true", help="batch sizes 1 and 4, 3 actions, 2 rounds")
    parser.add_argument("--output", type=Path, default=Path(__file__).parent / "results" / "env_speed.json")
    return parser.parse_args()


class SolverRunner:
    """The raw solver fed the same actions, turned into wall profiles before the timing."""

    def __init__(self, task: ConvectionTask, batch: int) -> None:
        self.task = task
        self.solver = BoussinesqSolver(task.physics, batch, task.time_scheme, dtype=task.torch_dtype, compile=task.compile)
        self.baseline = load_baseline(task.physics)
        self.actuation = WallActuation(task.nx, task.n_segments, dtype=task.torch_dtype)
        self.solver_steps = 0

    def reset(self) -> None:
        self.solver.reset(self.baseline)

    def profiles(self, actions: list[np.ndarray]) -> list[torch.Tensor]:
        return [self.task.physics.t_bottom + self.actuation(torch.from_numpy(a)) for a in actions]

    def run(self, profiles: list[torch.Tensor]) -> None:
        for profile in profiles:
            self.solver.set_bottom_temperature(profile)
            self.solver_steps += self.solver.advance(self.task.action_duration)


def make_dummy(task_kwargs: dict, batch: int) -> DummyVecEnv:
    return DummyVecEnv([lambda: RBCEnv(**task_kwargs) for _ in range(batch)])


def time_rounds(batch: int, args: argparse.Namespace, task_kwargs: dict) -> dict:
    task = ConvectionTask(**task_kwargs)
    rng = np.random.default_rng(0)
    actions = [rng.uniform(-1, 1, (batch, task.n_segments)) for _ in range(args.steps)]
    runner = SolverRunner(task, batch)
    batched = ConvectionVecEnv(batch, **task_kwargs)
    dummy = make_dummy(task_kwargs, batch)
    profiles = runner.profiles(actions)

    start = time.perf_counter()  # warm-up: compilation and first steps of every configuration
    runner.reset()
    runner.run(profiles[:1])
    runner.solver_steps = 0
    batched.reset()
    batched.step(actions[0])
    dummy.reset()
    dummy.step(actions[0])
    warm_up = time.perf_counter() - start

    seconds: dict[str, list[float]] = {"solver": [], "batched": [], "dummy": []}
    batched_steps = 0
    for _ in range(args.repeats):
        runner.reset()
        batched.reset()
        dummy.reset()
        elapsed = dict.fromkeys(seconds, 0.0)
        # the three take turns action by action, so that a change of load on the shared machine hits all
        for action, profile in zip(actions, profiles, strict=True):
            start = time.perf_counter()
            runner.run([profile])
            elapsed["solver"] += time.perf_counter() - start
            start = time.perf_counter()
            batched.step(action)
            elapsed["batched"] += time.perf_counter() - start
            batched_steps += batched.batch.last_advance_steps
            start = time.perf_counter()
            dummy.step(action)
            elapsed["dummy"] += time.perf_counter() - start
        for name, value in elapsed.items():
            seconds[name].append(value)

    env_steps = batch * args.steps
    overheads = [b / s - 1 for b, s in zip(seconds["batched"], seconds["solver"], strict=True)]
    speedups = [d / b for d, b in zip(seconds["dummy"], seconds["batched"], strict=True)]
    return {
        "batch_size": batch,
        "steps_per_second": {name: env_steps / statistics.median(values) for name, values in seconds.items()},
        "seconds": seconds,
        "batched_overhead_over_solver": statistics.median(overheads),
        "batched_speedup_over_dummy": statistics.median(speedups),
        "solver_steps_per_action": runner.solver_steps / (args.steps * args.repeats),
        "batched_solver_steps_per_action": batched_steps / (args.steps * args.repeats),
        "warm_up_seconds": warm_up,
        "compiled": batched.batch.solver.compiled,
    }


def markdown(results: dict) -> str:
    lines = [
        f"Environment speed, {results['grid']}, {results['machine']}, {results['threads']} thread(s), "
        f"torch {results['torch']}, {results['actions_per_round']} actions x {results['rounds']} rounds per configuration",
        "",
    ]
    header = [
        "B",
        "solver (env steps/s)",
        "batched VecEnv",
        "DummyVecEnv",
        "batched / dummy",
        "overhead over solver",
        "solver steps / action (solver, VecEnv)",
    ]
    lines += markdown_table(
        header,
        (
            (
                row["batch_size"],
                *(f"{row['steps_per_second'][kind]:.2f}" for kind in ("solver", "batched", "dummy")),
                f"{row['batched_speedup_over_dummy']:.2f}x",
                f"{100 * row['batched_overhead_over_solver']:+.1f} %",
                f"{row['solver_steps_per_action']:.1f}, {row['batched_solver_steps_per_action']:.1f}",
            )
            for row in results["rows"]
        ),
    )
    lines += ["", f"Overhead target: at most {100 * OVERHEAD_TARGET:.0f} %."]
    return "\n".join(lines)


def main() -> None:
    args = parse_args()
    if args.quick:
        args.batch_sizes, args.steps, args.repeats = [1, 4], 3, 2
    torch.set_num_threads(args.threads)
    task_kwargs = {"compile": not args.no_compile}
    rows = []
    for batch in args.batch_sizes:
        row = time_rounds(batch, args, task_kwargs)
        rows.append(row)
        print(json.dumps({k: v for k, v in row.items() if k != "seconds"}))
    task = ConvectionTask(**task_kwargs)
    results = {
        "grid": f"{task.nx}x{task.ny}",
        "machine": f"{platform.machine()} (cpu)",
        "threads": torch.get_num_threads(),
        "torch": torch.__version__,
        "actions_per_round": args.steps,
        "rounds": args.repeats,
        "overhead_target": OVERHEAD_TARGET,
        "rows": rows,
    }
    save_results(args.output, results, markdown(results))


if __name__ == "__main__":
    main()
