"""The report of a study's folder (:mod:`sb3_convection.experiments.study`): medians over seeds, tables, figures.

``write_report(DIR)`` reads ``DIR/study.json`` and every finished trial under ``DIR/trials/`` and writes:

- ``summary.json``: ``{"study": str, "rows": [...]}``, one row per run (schema in :func:`run_row`), Nu in the
  paper's normalisation (half-height; conduction 0.5), ``null`` where a threshold was never reached or a
  value does not apply (a controller is not trained);
- ``summary.md``: the same as tables, one per grid;
- ``figures/``: per grid, the paper's training figure (``training_<grid>.png``: the ten-episode rolling
  means of ``Nu_avg`` and ``Nu_late``, median over seeds with the min-max envelope of ``Nu_late``, one
  colour per run), the evaluation episodes' Nu(t) beside the controllers (``evaluation_<grid>.png``), the
  applied wall actuation as space-time diagrams (``actuation_<grid>.png``) and the final temperature
  fields (``fields_<grid>.png``) of each run's median seed.

The evaluation is each final model's deterministic episode from the uncontrolled steady state; ``nu_late`` is
its mean over the last 20 % of the steps, ``nu_avg`` over the whole episode.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import matplotlib
import numpy as np
import torch

matplotlib.use("Agg")  # files only

import matplotlib.pyplot as plt

from sb3_convection.common.action_losses import SATURATED
from sb3_convection.envs.actuation import constrain_actions
from sb3_convection.experiments.env_factory import task_of
from sb3_convection.experiments.episodes import read_episodes
from sb3_convection.file_utils import write_text_atomically

ROLLING = 10  # episodes of the rolling mean (the paper's training figures)
THRESHOLDS = (2.0, 1.9)
LATE_TRAINING_EPISODES = 50  # the paper's appendix tables average the final 50 training episodes


def rolling_mean(values: np.ndarray, window: int = ROLLING) -> np.ndarray:
    """Trailing mean over ``window`` values (over fewer at the start)."""
    values = np.asarray(values, dtype=np.float64)
    cumulative = np.concatenate(([0.0], np.cumsum(values)))
    end = np.arange(1, len(values) + 1)
    start = np.maximum(end - window, 0)
    return (cumulative[end] - cumulative[start]) / (end - start)


def first_crossing(episodes: list[dict[str, Any]], threshold: float) -> tuple[int, float] | None:
    """The first episode (and its wall time, hours) at which the rolling mean of ``nu_late`` is at most ``threshold``."""
    rolling = rolling_mean(np.array([row["nu_late"] for row in episodes]))
    below = np.flatnonzero(rolling <= threshold)
    if not len(below):
        return None
    row = episodes[int(below[0])]
    return int(row["episode"]), row["wall_time"] / 3600


def _median(values: list[float]) -> float | None:
    finite = [value for value in values if value is not None]
    if len(finite) < len(values):  # a seed that never got there counts as infinitely late
        finite += [math.inf] * (len(values) - len(finite))
    if not finite:
        return None
    median = float(np.median(finite))
    return None if math.isinf(median) else median


def load_study_results(output: Path) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """The study's description and, per run, its trials: episodes, trial file and, once finished, the evaluation.

    A trial in progress (its ``episodes.csv`` written, no ``evaluation.json`` yet) has ``evaluation`` ``None``:
    its episodes enter the training figures and figures, not the evaluation's.
    """
    study = json.loads((output / "study.json").read_text())
    runs = []
    for run in study["runs"]:
        folder = output / "trials" / run["name"]
        trials = []
        if run["controller"] is not None:
            if (folder / "evaluation.json").is_file():
                trials.append(
                    {"seed": None, "episodes": [], "evaluation": json.loads((folder / "evaluation.json").read_text())}
                )
        else:
            for seed in run["seeds"]:
                trial = folder / f"seed_{seed}"
                if not (trial / "episodes.csv").is_file():
                    continue
                evaluation = trial / "evaluation.json"
                trials.append(
                    {
                        "seed": seed,
                        "episodes": read_episodes(trial / "episodes.csv"),
                        "evaluation": json.loads(evaluation.read_text()) if evaluation.is_file() else None,
                        "trial": json.loads((trial / "trial.json").read_text()),
                    }
                )
        runs.append({"run": run, "trials": trials})
    return study, runs


def run_row(run: dict[str, Any], trials: list[dict[str, Any]]) -> dict[str, Any]:
    """One row of ``summary.json``.

    Keys: ``run``, ``algo`` (``null`` for a controller), ``env``, ``grid``, ``policy`` (the controller's name
    for a controller), ``seeds`` (finished), ``seeds_planned``, ``seeds_in_progress`` (seed: episodes done so
    far), ``episodes``, ``env_steps`` (median),
    ``eval_nu_late_median/min/max``, ``eval_nu_avg_median``, ``eval_rolls`` (final roll counts, per seed),
    ``eval_saturated_median`` (the share of the evaluation's actions at the bounds, :func:`saturated_fraction`),
    ``episodes_to_2_0_median``, ``episodes_to_1_9_median``, ``hours_to_2_0_median``, ``hours_to_1_9_median``,
    ``wall_hours_median``, and over the last 50 training episodes (medians over seeds; the episodes-to and
    late-training figures include the trials in progress) ``late_nu_late``,
    ``late_spatial_roughness``, ``late_temporal_jitter``, ``late_a_rms``, and the critic's check (medians over
    seeds): ``value_q_mean_median``, ``value_return_mean_median``, ``value_relative_bias_median``; ``salinity``
    (:func:`salinity_row`, ``null`` for a flow without salinity).
    """
    task = task_of(run["env"], run["env_kwargs"])
    finished = [trial for trial in trials if trial["evaluation"] is not None]
    evaluations = [trial["evaluation"] for trial in finished]
    late = [value["nu_late"] for value in evaluations]
    row: dict[str, Any] = {
        "run": run["name"],
        "algo": run["algo"],
        "env": run["env"],
        "grid": f"{task.nx}x{task.ny}",
        "policy": run["controller"] or (trials[0]["trial"]["hyperparameters"]["policy"] if trials else None),
        "seeds": [trial["seed"] for trial in finished if trial["seed"] is not None],
        "seeds_planned": list(run["seeds"]),
        "seeds_in_progress": {str(t["seed"]): len(t["episodes"]) for t in trials if t["evaluation"] is None},
        "episodes": run["episodes"] or None,
        "env_steps": _median([value.get("env_steps") for value in evaluations]) if run["algo"] else None,
        "eval_nu_late_median": float(np.median(late)) if late else None,
        "eval_nu_late_min": float(np.min(late)) if late else None,
        "eval_nu_late_max": float(np.max(late)) if late else None,
        "eval_nu_avg_median": float(np.median([value["nu_avg"] for value in evaluations])) if late else None,
        "eval_rolls": [value["final_rolls"] for value in evaluations],
        "eval_saturated_median": _median([saturated_fraction(value) for value in evaluations]),
    }
    trained = [trial for trial in trials if trial["episodes"]]
    for threshold in THRESHOLDS:
        crossings = [first_crossing(trial["episodes"], threshold) for trial in trained]
        name = str(threshold).replace(".", "_")
        row[f"episodes_to_{name}_median"] = _median([c[0] if c else None for c in crossings]) if trained else None
        row[f"hours_to_{name}_median"] = _median([c[1] if c else None for c in crossings]) if trained else None
    row["wall_hours_median"] = _median([trial["episodes"][-1]["wall_time"] / 3600 for trial in trained]) if trained else None
    checks = [value["value_check"] for value in evaluations if value.get("value_check")]
    row["value_q_mean_median"] = float(np.median([check["q_mean"] for check in checks])) if checks else None
    row["value_return_mean_median"] = float(np.median([check["return_mean"] for check in checks])) if checks else None
    row["value_relative_bias_median"] = float(np.median([check["relative_bias"] for check in checks])) if checks else None
    row["salinity"] = salinity_row(evaluations)
    for key in ("nu_late", "spatial_roughness", "temporal_jitter", "a_rms"):
        values = [
            np.nanmean([r[key] for r in trial["episodes"][-LATE_TRAINING_EPISODES:]]) for trial in trained
        ]  # NaN: not recorded
        row[f"late_{key}"] = float(np.median(values)) if values else None
    return row


def saturated_fraction(evaluation: dict[str, Any]) -> float | None:
    """The share of an evaluation episode's actions beyond ``SATURATED`` in magnitude (``None`` without actions).

    The actions are the controller's outputs before the environment's constraints (zero mean, cap, smoothing):
    for the TD3-style actors their tanh, whose gradient vanishes there.
    """
    actions = evaluation.get("actions")
    if not actions:
        return None
    return float((np.abs(np.asarray(actions, dtype=np.float64)) > SATURATED).mean())


def salinity_row(evaluations: list[dict[str, Any]]) -> dict[str, float | None] | None:
    """Medians over seeds of the evaluations' salinity statistics (``None`` for a flow without salinity).

    Keys: the means over the episode's last 90 % of ``nusselt``, ``nusselt_depth`` and every salinity reading, the
    standard deviation ``nusselt_std``, and the variance's half-lives ``half_life_crossing`` and ``half_life_fit``
    (:func:`~sb3_convection.physics.diagnostics.variance_half_lives`; ``None`` where the median seed's never came).
    """
    statistics = [value["salinity_statistics"] for value in evaluations if "salinity_statistics" in value]
    if not statistics:
        return None
    row = {key: _median([s["mean"][key] for s in statistics]) for key in statistics[0]["mean"]}
    row["nusselt_std"] = _median([s["std"]["nusselt"] for s in statistics])
    row["half_life_crossing"] = _median([s["half_life"]["first_crossing"] for s in statistics])
    row["half_life_fit"] = _median([s["half_life"]["exponential_fit"] for s in statistics])
    return row


def median_trial(trials: list[dict[str, Any]]) -> dict[str, Any] | None:
    """The finished trial whose evaluation ``nu_late`` is the median (the lower middle one for an even count)."""
    order = sorted((t for t in trials if t["evaluation"] is not None), key=lambda trial: trial["evaluation"]["nu_late"])
    if not order:
        return None
    return order[(len(order) - 1) // 2]


def _format(value: Any, digits: int = 3) -> str:
    if value is None:
        return "-"
    if isinstance(value, float):
        return f"{value:.{digits}f}"
    return str(value)


def summary_markdown(study: dict[str, Any], rows: list[dict[str, Any]]) -> str:
    """``summary.md``: one table per grid."""
    lines = [
        f"# Study {study['study']}",
        "",
        "Nu in the paper's normalisation (RBC: on the half-height, conduction 0.5; double-diffusive: on the config's",
        "height unit, the full height by default, conduction 1). Evaluation: each final model's deterministic",
        "episode from the uncontrolled steady state; Nu_late over its last 20 %. Medians over the finished seeds, with",
        "min-max; seeds in progress are listed with the episodes they have done, and count in the training columns only.",
        "Episodes/hours to 2.0 and 1.9: the ten-episode rolling mean of the training episodes' Nu_late (median",
        "over seeds; - where the median seed never got there). Late training: means over the last 50 training episodes.",
        "Eval saturated: the share of the evaluation's actions (before the env's constraints) beyond ±0.99.",
        "Critic Q, return G: the critic's mean value along the evaluation episode and the discounted returns that followed.",
        "",
    ]
    header = (
        "| run | algo | policy | seeds | episodes | eval Nu_late median [min, max] | eval Nu_avg | rolls | ep. to 2.0 | "
        "ep. to 1.9 | h to 2.0 | h to 1.9 | wall h | late Nu_late | late a_rms | late (a_j+1-a_j)² | late (a^t-a^t-1)² | "
        "eval saturated | critic Q | return G | (Q-G)/G |"
    )
    for grid in sorted({row["grid"] for row in rows}, key=lambda g: -int(g.split("x")[0])):
        lines += [f"## Grid {grid}", "", header, "|" + "---|" * (header.count("|") - 1)]
        for row in (r for r in rows if r["grid"] == grid):
            low, high = _format(row["eval_nu_late_min"]), _format(row["eval_nu_late_max"])
            interval = (
                f"{_format(row['eval_nu_late_median'])} [{low}, {high}]" if row["eval_nu_late_median"] is not None else "-"
            )
            seeds = f"{len(row['seeds'])}/{len(row['seeds_planned'])}" if row["algo"] else "-"
            if row["seeds_in_progress"]:
                seeds += " (" + ", ".join(f"seed {k} at {v}" for k, v in row["seeds_in_progress"].items()) + ")"
            cells = [
                row["run"],
                row["algo"] or "controller",
                _format(row["policy"]),
                seeds,
                _format(row["episodes"]),
                interval,
                _format(row["eval_nu_avg_median"]),
                ",".join(map(str, row["eval_rolls"])) or "-",
                _format(row["episodes_to_2_0_median"], 0),
                _format(row["episodes_to_1_9_median"], 0),
                _format(row["hours_to_2_0_median"], 2),
                _format(row["hours_to_1_9_median"], 2),
                _format(row["wall_hours_median"], 2),
                _format(row["late_nu_late"]),
                _format(row["late_a_rms"]),
                _format(row["late_spatial_roughness"]),
                _format(row["late_temporal_jitter"]),
                _format(row["eval_saturated_median"], 2),
                _format(row["value_q_mean_median"], 2),
                _format(row["value_return_mean_median"], 2),
                _format(row["value_relative_bias_median"], 2),
            ]
            lines.append("| " + " | ".join(cells) + " |")
        lines.append("")
        lines += _salinity_table([r for r in rows if r["grid"] == grid and r["salinity"]])
    return "\n".join(lines)


def _salinity_table(rows: list[dict[str, Any]]) -> list[str]:
    """The double-diffusive runs' evaluation statistics over the last 90 % of the episode (none without salinity)."""
    if not rows:
        return []
    lines = [
        "Salinity: means over the evaluation episode's last 90 % (the paper's window; medians over seeds), Nu ± its",
        "standard deviation in time; the salinity variance's half-life: its first halving, and an exponential fit.",
        "",
        "| run | Nu ± std | Nu_depth | sigma_S^2 | Sh_volume | Sh_midplane | Sh_dissipation | half-life (halving, fit) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for row in rows:
        salinity = row["salinity"]
        cells = [
            row["run"],
            f"{_format(salinity['nusselt'], 2)} ± {_format(salinity['nusselt_std'], 2)}",
            _format(salinity["nusselt_depth"], 2),
            _format(salinity["salinity_variance"], 4),
            _format(salinity["sherwood_volume"], 1),
            _format(salinity["sherwood_midplane"], 1),
            _format(salinity["sherwood_dissipation"], 1),
            f"{_format(salinity['half_life_crossing'], 1)}, {_format(salinity['half_life_fit'], 1)}",
        ]
        lines.append("| " + " | ".join(cells) + " |")
    return [*lines, ""]


def plot_training(runs: list[dict[str, Any]], controllers: dict[str, float], path: Path, title: str) -> None:
    """The paper's training figure: rolling Nu_avg (dashed) and Nu_late (solid, min-max envelope) per run."""
    figure, axis = plt.subplots(figsize=(8, 4.5))
    for index, entry in enumerate(runs):
        episodes = [trial["episodes"] for trial in entry["trials"] if trial["episodes"]]
        if not episodes:
            continue
        length = min(len(e) for e in episodes)
        late = np.stack([rolling_mean(np.array([r["nu_late"] for r in e[:length]])) for e in episodes])
        average = np.stack([rolling_mean(np.array([r["nu_avg"] for r in e[:length]])) for e in episodes])
        x = np.arange(1, length + 1)
        colour = f"C{index % 10}"
        label = f"{entry['run']['name']} ({len(episodes)} seed{'s' if len(episodes) > 1 else ''})"
        axis.plot(x, np.median(late, axis=0), color=colour, label=label)
        axis.plot(x, np.median(average, axis=0), color=colour, linestyle="--", linewidth=0.8)
        if len(episodes) > 1:
            axis.fill_between(x, late.min(axis=0), late.max(axis=0), color=colour, alpha=0.15, linewidth=0)
    for (name, value), style in zip(controllers.items(), (":", "-."), strict=False):
        axis.axhline(value, color="black", linestyle=style, linewidth=1, label=f"{name} (evaluation Nu_late {value:.3f})")
    axis.set_xlabel("training episode")
    axis.set_ylabel("Nu (10-episode rolling mean)")
    axis.set_title(title + "\nsolid: Nu_late (median, min-max over seeds), dashed: Nu_avg")
    axis.legend(fontsize=7, loc="upper right")
    axis.grid(alpha=0.3)
    figure.tight_layout()
    figure.savefig(path, dpi=120)
    plt.close(figure)


def plot_evaluations(
    entries: list[tuple[str, dict[str, Any]]], path: Path, title: str, key: str = "nusselt", label: str = "Nu"
) -> None:
    """A series (Nu(t) by default) of each run's median-seed evaluation episode and of the controllers."""
    figure, axis = plt.subplots(figsize=(8, 4.2))
    for index, (name, evaluation) in enumerate(entries):
        legend = f"{name}: Nu_late {evaluation['nu_late']:.3f}" if key == "nusselt" else name
        axis.plot(evaluation["time"], evaluation[key], color=f"C{index % 10}", label=legend)
    axis.set_xlabel("time (free-fall units)")
    axis.set_ylabel(label)
    axis.set_title(title)
    axis.legend(fontsize=7)
    axis.grid(alpha=0.3)
    figure.tight_layout()
    figure.savefig(path, dpi=120)
    plt.close(figure)


def plot_panels(entries: list[tuple[str, np.ndarray, dict[str, Any]]], path: Path, title: str, label: str) -> None:
    """One image per run (a space-time diagram or a field), stacked."""
    figure, axes = plt.subplots(len(entries), 1, figsize=(7, 2.1 * len(entries)), squeeze=False)
    for axis, (name, image, options) in zip(axes[:, 0], entries, strict=True):
        shown = axis.imshow(image, origin="lower", aspect="auto", **options)
        axis.set_title(name, fontsize=8)
        figure.colorbar(shown, ax=axis, label=label)
    figure.suptitle(title, fontsize=9)
    figure.tight_layout()
    figure.savefig(path, dpi=110)
    plt.close(figure)


def write_report(output: Path) -> dict[str, Any]:
    """Write ``summary.json``, ``summary.md`` and the figures of the study in ``output``; return the summary."""
    output = Path(output)
    study, runs = load_study_results(output)
    rows = [run_row(entry["run"], entry["trials"]) for entry in runs]
    summary = {"study": study["study"], "rows": rows}
    write_text_atomically(output / "summary.json", json.dumps(summary, indent=1) + "\n")
    write_text_atomically(output / "summary.md", summary_markdown(study, rows))
    figures = output / "figures"
    figures.mkdir(exist_ok=True)
    for grid in sorted({row["grid"] for row in rows}):
        in_grid = [(entry, row) for entry, row in zip(runs, rows, strict=True) if row["grid"] == grid and entry["trials"]]
        controllers = {
            entry["run"]["name"]: entry["trials"][0]["evaluation"]["nu_late"]
            for entry, _ in in_grid
            if entry["run"]["controller"]
        }
        trained = [entry for entry, _ in in_grid if entry["run"]["algo"]]
        title = f"{study['study']}, grid {grid}"
        if trained:
            plot_training(trained, controllers, figures / f"training_{grid}.png", title)
        evaluations = []
        for entry, _ in in_grid:
            shown = entry["trials"][0] if entry["run"]["controller"] else median_trial(entry["trials"])
            if shown is not None:
                evaluations.append((entry["run"]["name"], shown["evaluation"]))
        if not evaluations:
            continue
        plot_evaluations(evaluations, figures / f"evaluation_{grid}.png", title + ": evaluation episodes (median seed)")
        if all("salinity_variance" in e for _, e in evaluations):
            plot_evaluations(
                evaluations, figures / f"salinity_{grid}.png", title + ": salinity variance", "salinity_variance", "sigma_S^2"
            )
        task = task_of(in_grid[0][0]["run"]["env"], in_grid[0][0]["run"]["env_kwargs"])
        actuation = [
            (
                name,
                constrain_actions(torch.tensor(_joint_actions(e), dtype=torch.float64), task.amplitude_cap).numpy().T,
                {
                    "cmap": "RdBu_r",
                    "vmin": -task.amplitude_cap,
                    "vmax": task.amplitude_cap,
                    "extent": (0, e["time"][-1], 0, task.n_segments),
                },
            )
            for name, e in evaluations
        ]
        plot_panels(actuation, figures / f"actuation_{grid}.png", title + ": applied actions (segment against time)", "action")
        fields = [
            (name, np.asarray(e["final_temperature"]), {"cmap": "RdBu_r", "vmin": -0.5, "vmax": 0.5})
            for name, e in evaluations
        ]
        plot_panels(fields, figures / f"fields_{grid}.png", title + ": final temperature (T - T_mean)/ΔT", "T")
    return summary


def _joint_actions(evaluation: dict[str, Any]) -> np.ndarray:
    """The evaluation's actions as ``(steps, N)``: a multi-agent evaluation holds one per agent per step already."""
    actions = np.asarray(evaluation["actions"], dtype=np.float64)
    return np.clip(actions.reshape(len(actions), -1), -1.0, 1.0)


__all__ = ["first_crossing", "load_study_results", "rolling_mean", "run_row", "summary_markdown", "write_report"]
