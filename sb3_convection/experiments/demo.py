"""The main demo job: a short ConvTD3 training on the small grid, its evaluation, a report and figures.

    python -m sb3_convection.experiments.demo --output demo_output [--timesteps 3000] [--quick]

1. trains ConvTD3 (``CnnPolicy``) on ``sb3_convection/RBCSmall-v0`` (48x32 grid, 50 actions of 1.5 time
   units per episode) through the training command line (``python -m sb3_convection.train``) with the
   small-grid section of ``zoo_configs/conv_td3.yml`` and the short schedule of :data:`DEMO_OVERRIDES`;
2. evaluates the trained policy for one episode beside the uncontrolled flow and the PD controller;
3. evaluates the best controller shipped with the package for the small grid (:mod:`sb3_convection.pretrained`,
   trained by the ``rbc_cpu`` study) for one of its 200-action episodes beside the uncontrolled flow and
   the PD controller over the same episode, where one is shipped;
4. writes ``report.md`` and ``report.json`` (Nu in both normalisations, returns, timings) and the figures
   ``nusselt.png`` (Nu(t) of the three), ``learning_curve.png`` (episode returns during training),
   ``temperature.png`` (the controlled flow at the end of the episode) and ``pretrained_nusselt.png`` (the
   shipped controller's episode), beside the run folder ``logs/``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import torch

from sb3_convection import pretrained
from sb3_convection.conv_td3 import ConvTD3
from sb3_convection.envs import PDController, RBCEnv, ZeroController, evaluate_controller
from sb3_convection.experiments import training
from sb3_convection.experiments.config import shipped_config
from sb3_convection.experiments.env_factory import evaluate_on
from sb3_convection.experiments.episodes import late_mean
from sb3_convection.experiments.plots import plot_learning_curve, plot_temperature_field, plot_time_series, read_monitor
from sb3_convection.file_utils import write_text_atomically

ENV_ID = "sb3_convection/RBCSmall-v0"
# a schedule short enough for a laptop CPU: the feed-forward policy, 8 environments in one solver batch,
# wider early exploration than the paper's 0.1 and two updates per vector step
DEMO_OVERRIDES: dict[str, Any] = {
    "policy": "CnnPolicy",
    "policy_kwargs": None,
    "n_envs": 8,
    "learning_starts": 400,
    "gradient_steps": 2,
    "noise_std": 0.3,
    "noise_std_final": 0.05,
    "noise_decay_episodes": 60,
}
QUICK_OVERRIDES: dict[str, Any] = {"n_envs": 2, "learning_starts": 32, "batch_size": 8, "buffer_size": 500}


CONFIG = shipped_config("conv_td3.yml")


def train_policy(args: argparse.Namespace, env_kwargs: dict[str, Any]) -> Path:
    overrides = {**DEMO_OVERRIDES, **(QUICK_OVERRIDES if args.quick else {}), "n_timesteps": args.timesteps}
    argv = ["--algo", "conv_td3", "--env", ENV_ID, "-c", str(args.config), "-f", str(args.output / "logs")]
    argv += ["--seed", str(args.seed), "--eval-freq", "-1", "--no-progress", "--verbose", "0"]
    argv += ["-params", *(f"{key}:{value!r}" for key, value in overrides.items())]
    if env_kwargs:
        argv += ["--env-kwargs", *(f"{key}:{value!r}" for key, value in env_kwargs.items())]
    print("python -m sb3_convection.train " + " ".join(argv))
    run = training.main(argv)
    assert run is not None
    return run


SMALL_GRID_IDS = ("sb3_convection/RBCSmall-v0", "sb3_convection/RBCMarlSmall-v0")


def shipped_controller_episode(output: Path, compile_solver: bool) -> dict[str, Any] | None:
    """One evaluation episode of the best shipped small-grid controller (lowest Nu_late) beside zero and PD."""
    cards = {name: pretrained.card(name) for name in pretrained.list()}
    small_grid = [name for name, card in cards.items() if card["env"] in SMALL_GRID_IDS]
    if not small_grid:
        return None
    name = min(small_grid, key=lambda shipped: cards[shipped]["evaluation"]["nu_late"])
    card = cards[name]
    env_kwargs = {**card["evaluation_env_kwargs"], "compile": compile_solver}
    frame_stack = card["hyperparameters"].get("frame_stack")
    episode = evaluate_on(card["env"], pretrained.load(name), env_kwargs, frame_stack, n_episodes=1, seed=0)
    reference = gym.make("sb3_convection/RBCSmall-v0", **{**card["evaluation_env_kwargs"], "compile": compile_solver})
    n_segments = reference.unwrapped.task.n_segments
    results = {
        "uncontrolled": evaluate_controller(reference, ZeroController(n_segments), 1, 0),
        "PD controller": evaluate_controller(reference, PDController(n_segments), 1, 0),
        f"{name} ({card['algo']}, {card['policy']})": episode,
    }
    times = results["uncontrolled"]["episodes"][0]["time"]
    figure = plot_time_series(
        times,
        {label: result["episodes"][0]["nusselt"] for label, result in results.items()},
        output / "pretrained_nusselt.png",
        ylabel="Nu (paper normalisation, conduction 0.5)",
        title=f"shipped controller {name}: one evaluation episode",
    )
    late = {label: late_mean(result["episodes"][0]["nusselt"]) for label, result in results.items()}
    return {
        "name": name,
        "card": card,
        "mean_nusselt": {k: r["mean_nusselt"] for k, r in results.items()},
        "nu_late": late,
        "figure": str(figure),
    }


def main(argv: list[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--output", type=Path, default=Path("demo_output"))
    parser.add_argument("--timesteps", type=int, default=3000, help="training transitions (60 episodes)")
    parser.add_argument("--config", type=Path, default=CONFIG)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--quick", action="store_true", help="a few steps on 8-action episodes, eager solver (tests)")
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    args.output.mkdir(parents=True, exist_ok=True)
    env_kwargs: dict[str, Any] = {"compile": False, "episode_length": 8} if args.quick else {}

    start = time.perf_counter()
    run = train_policy(args, env_kwargs)
    training_seconds = time.perf_counter() - start
    model = ConvTD3.load(run / f"{training.env_folder_name(ENV_ID)}.zip", device="cpu")

    env = RBCEnv(**{**gym.spec(ENV_ID).kwargs, **env_kwargs})
    n_segments = env.task.n_segments
    controllers = {"uncontrolled": ZeroController(n_segments), "PD controller": PDController(n_segments), "ConvTD3": model}
    results = {
        name: evaluate_controller(env, controller, n_episodes=1, seed=args.seed) for name, controller in controllers.items()
    }
    final_state = env.flow_state()  # after the ConvTD3 episode, the last one run
    baseline = results["uncontrolled"]["mean_nusselt"]

    episode = results["ConvTD3"]["episodes"][0]
    times = [0.0, *episode["time"]]
    start_nu = env.reset(seed=args.seed)[1]["nusselt"]
    figures = [
        plot_time_series(
            times,
            {name: [start_nu, *result["episodes"][0]["nusselt"]] for name, result in results.items()},
            args.output / "nusselt.png",
            ylabel="Nu (paper normalisation, conduction 0.5)",
            title=f"{ENV_ID}: one evaluation episode",
        ),
        plot_learning_curve(
            *read_monitor(run / "monitor.csv"), args.output / "learning_curve.png", title="ConvTD3 training episodes"
        ),
        plot_temperature_field(
            final_state,
            env.config,
            args.output / "temperature.png",
            title=f"ConvTD3, t = {times[-1]:.1f}, Nu = {episode['final_nusselt']:.3f}",
        ),
    ]
    shipped = None if args.quick else shipped_controller_episode(args.output, compile_solver=True)
    if shipped is not None:
        figures.append(Path(shipped["figure"]))
    summary = {
        "env_id": ENV_ID,
        "env_kwargs": env_kwargs,
        "timesteps": args.timesteps,
        "overrides": {**DEMO_OVERRIDES, **(QUICK_OVERRIDES if args.quick else {})},
        "run": str(run),
        "training_seconds": training_seconds,
        "threads": torch.get_num_threads(),
        "controllers": {
            name: {
                **{key: result[key] for key in ("mean_nusselt", "final_nusselt", "mean_nusselt_depth", "return")},
                "change_vs_uncontrolled": result["mean_nusselt"] / baseline - 1,
            }
            for name, result in results.items()
        },
        "shipped_controller": shipped,
        "figures": [str(figure) for figure in figures],
    }
    report = markdown_report(summary)
    write_text_atomically(args.output / "report.json", json.dumps(summary, indent=2) + "\n")
    write_text_atomically(args.output / "report.md", report + "\n")
    print(report)
    return summary


def markdown_report(summary: dict[str, Any]) -> str:
    lines = [
        f"# Demo: ConvTD3 on {summary['env_id']}",
        "",
        f"{summary['timesteps']} training transitions in {summary['training_seconds']:.0f} s "
        f"({summary['threads']} torch thread(s)); run folder `{summary['run']}`.",
        "",
        "| controller | mean Nu (paper) | final Nu | mean Nu (depth) | return | mean Nu vs uncontrolled |",
        "|---|---|---|---|---|---|",
    ]
    for name, row in summary["controllers"].items():
        lines.append(
            f"| {name} | {row['mean_nusselt']:.4f} | {row['final_nusselt']:.4f} | {row['mean_nusselt_depth']:.4f} | "
            f"{row['return']:.2f} | {100 * row['change_vs_uncontrolled']:+.1f} % |"
        )
    shipped = summary.get("shipped_controller")
    if shipped is not None:
        card = shipped["card"]
        lines += [
            "",
            f"## A shipped controller: `{shipped['name']}`",
            "",
            f"{card['algo']} `{card['policy']}` on {card['env']}, trained by the `{card['study']}` study (run "
            f"`{card['run']}`, seed {card['seed']}, {card['episodes']} episodes); one 200-action evaluation episode:",
            "",
            "| controller | mean Nu (paper) | Nu_late (last 20 %) |",
            "|---|---|---|",
            *(
                f"| {label} | {value:.4f} | {shipped['nu_late'][label]:.4f} |"
                for label, value in shipped["mean_nusselt"].items()
            ),
        ]
    lines += ["", "Figures: " + ", ".join(f"`{Path(path).name}`" for path in summary["figures"])]
    return "\n".join(lines)


if __name__ == "__main__":
    main()
