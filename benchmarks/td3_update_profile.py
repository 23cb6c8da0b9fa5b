"""Where a recurrent gradient step of ConvTD3 and MADDPG spends its time: torch.profiler on one thread.

    python benchmarks/td3_update_profile.py [--steps 4] [--policies CnnGruPolicy CnnPolicy] [--output PATH]

The models and replay buffers are those of ``td3_update_speed.py`` (the paper's shapes and batch sizes).
After two warm-up steps, ``--steps`` gradient steps (half of them with an actor update) run under the
profiler. The summary has, per algorithm and policy, the phases of the update (the ``update/...`` ranges
that the algorithms mark: target computation, critic forward and backward, actor forward and backward,
optimizer steps) and the operators that take the most time (convolutions and their backward passes, GRU
steps, norms, pooling), in milliseconds per gradient step.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

import torch
from stable_baselines3.common.logger import configure
from torch.profiler import ProfilerActivity, profile
from td3_update_speed import conv_td3_model, maddpg_model

from sb3_convection.conv_td3 import ConvTD3


def parse_args() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=4, help="profiled gradient steps per model")
    parser.add_argument("--policies", nargs="+", default=["CnnGruPolicy", "CnnPolicy"])
    parser.add_argument("--operators", type=int, default=18, help="operators listed per model")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--output", type=Path, default=Path(__file__).parent / "results" / "td3_update_profile.md")
    return parser.parse_args()


def summary(name: str, model: ConvTD3, steps: int, operators: int) -> str:
    model.set_logger(configure(None, []))
    model.train(gradient_steps=2, batch_size=model.batch_size)  # warm-up
    activities = [ProfilerActivity.CPU] + ([ProfilerActivity.CUDA] if model.device.type == "cuda" else [])
    with profile(activities=activities) as profiler:
        model.train(gradient_steps=steps, batch_size=model.batch_size)
    events = profiler.key_averages()
    total = sum(event.self_cpu_time_total for event in events) / 1e3 / steps

    def row(event, time_us: float) -> str:
        milliseconds = time_us / 1e3 / steps
        return f"| `{event.key}` | {event.count / steps:.1f} | {milliseconds:.1f} | {100 * milliseconds / total:.1f} % |"

    phases = sorted((event for event in events if event.key.startswith("update/")), key=lambda event: event.key)
    ops = sorted((event for event in events if not event.key.startswith("update/")), key=lambda e: -e.self_cpu_time_total)
    return "\n".join(
        [
            f"## {name}: {total:.0f} ms of operators per gradient step",
            "",
            "| phase (inclusive) | calls / step | ms / step | share |",
            "|---|---|---|---|",
            *(row(event, event.cpu_time_total) for event in phases),
            "",
            "| operator (self time) | calls / step | ms / step | share |",
            "|---|---|---|---|",
            *(row(event, event.self_cpu_time_total) for event in ops[:operators]),
            "",
        ]
    )


def main() -> None:
    args = parse_args()
    torch.set_num_threads(1)
    sections = [
        f"# Profile of one gradient step, {torch.get_num_threads()} thread, torch {torch.__version__}, device {args.device}",
        "",
        f"{args.steps} profiled steps per model after 2 warm-up steps, policy delay 2 (half the steps update the actor).",
        "Load average (1, 5, 15 min) at the start: {:.1f}, {:.1f}, {:.1f} on {} cores.".format(
            *os.getloadavg(), os.cpu_count()
        ),
        "",
    ]
    shapes = argparse.Namespace(batch_size=64, maddpg_batch_size=32, device=args.device)  # td3_update_speed's defaults
    for policy in args.policies:
        for name, build in (("ConvTD3", conv_td3_model), ("MADDPG", maddpg_model)):
            sections.append(summary(f"{name} {policy}", build(policy, shapes), args.steps, args.operators))
            print(sections[-1])
    args.output.parent.mkdir(parents=True, exist_ok=True)
    args.output.write_text("\n".join(sections))


if __name__ == "__main__":
    main()
