"""Per-episode training metrics of the convection environments, the paper's section 5 and appendix quantities.

Every finished episode of every flow gives one record (:data:`EPISODE_FIELDS`):

- ``nu_avg``: the episode's mean Nusselt number, ``nu_late``: its mean over the last 20 % of the steps
  (the paper's ``Nu_avg`` and ``Nu_late``), both in the paper's normalisation (half-height, conduction 0.5);
- ``return``: the episode's return (for a multi-agent flow, the mean of its agents' returns);
- the actuation's smoothness as the paper's appendix tables give it, on the applied (zero-mean, capped)
  actions ``a_j^t`` of the ``N`` segments: ``spatial_roughness`` ``<(a_{j+1} - a_j)^2>`` (periodic in ``j``),
  ``temporal_jitter`` ``<(a_j^t - a_j^{t-1})^2>`` and ``a_rms`` ``<a_j^2>^(1/2)``;
- ``rolls`` at the end, ``diverged``, and the progress: ``episode`` (1, 2, ... over the run), ``flow``,
  ``env_steps`` (actions taken by all flows so far), ``gradient_steps`` and ``wall_time`` (seconds).
"""

from __future__ import annotations

import csv
import math
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from stable_baselines3.common.callbacks import BaseCallback

from sb3_convection.common.internals.sb3 import gradient_steps_done
from sb3_convection.envs.actuation import constrain_actions
from sb3_convection.experiments.env_factory import agents_per_flow

EPISODE_FIELDS = (
    "episode",
    "flow",
    "env_steps",
    "gradient_steps",
    "wall_time",
    "nu_avg",
    "nu_late",
    "return",
    "spatial_roughness",
    "temporal_jitter",
    "a_rms",
    "rolls",
    "diverged",
)
LATE_FRACTION = 0.2  # Nu_late: the last 20 % of an episode (paper, section 5)


def late_mean(values: Sequence[float], fraction: float = LATE_FRACTION) -> float:
    """Mean of the last ``fraction`` of ``values`` (at least one value)."""
    count = max(1, round(len(values) * fraction))
    return float(np.mean(values[-count:]))


def actuation_smoothness(actions: np.ndarray) -> dict[str, float]:
    """The paper's appendix measures of an episode's applied actions ``(steps, N)``.

    :return: ``spatial_roughness`` ``<(a_{j+1} - a_j)^2>`` (the last segment's neighbour is the first, as
        on the periodic wall), ``temporal_jitter`` ``<(a_j^t - a_j^{t-1})^2>`` (0 for one step) and ``a_rms``.
    """
    actions = np.asarray(actions, dtype=np.float64)
    temporal = float(np.mean(np.diff(actions, axis=0) ** 2)) if len(actions) > 1 else 0.0
    return {
        "spatial_roughness": float(np.mean((np.roll(actions, -1, axis=1) - actions) ** 2)),
        "temporal_jitter": temporal,
        "a_rms": float(np.sqrt(np.mean(actions**2))),
    }


def episode_summary(nusselt: Sequence[float], applied_actions: np.ndarray) -> dict[str, float]:
    """``nu_avg``, ``nu_late`` and the smoothness measures of one episode.

    :param nusselt: the Nusselt number after each action (paper normalisation).
    :param applied_actions: the constrained actions ``(steps, N)``.
    """
    return {"nu_avg": float(np.mean(nusselt)), "nu_late": late_mean(nusselt), **actuation_smoothness(applied_actions)}


class EpisodeMetricsCallback(BaseCallback):
    """Hands one record per finished episode of every flow (:data:`EPISODE_FIELDS`) to each of ``sinks``.

    Works on the convection VecEnvs (single- and multi-agent, possibly wrapped): a multi-agent flow's
    ``N`` rows are one flow, whose actions are the ``N`` agents' actions.

    :param sinks: callables taking a record.
    :param first_episode: episodes already done before this training (a resumed run continues the count).
    :param wall_time_offset: seconds already spent before this training.
    """

    def __init__(
        self, sinks: Sequence[Callable[[dict[str, Any]], None]], first_episode: int = 0, wall_time_offset: float = 0.0
    ) -> None:
        super().__init__()
        self.sinks = list(sinks)
        self.episodes = first_episode
        self.wall_time_offset = wall_time_offset

    @property
    def wall_time(self) -> float:
        """Seconds of training so far, earlier sittings included."""
        return self.wall_time_offset + time.perf_counter() - self._start

    def _on_training_start(self) -> None:
        env = self.training_env
        self.rows_per_flow = agents_per_flow(env)
        self.n_flows = env.num_envs // self.rows_per_flow
        task = env.unwrapped.task
        self.amplitude_cap = task.amplitude_cap
        self.n_segments = task.n_segments
        self._start = time.perf_counter()
        self._reset_series(range(self.n_flows))

    def _reset_series(self, flows: Sequence[int]) -> None:
        if not hasattr(self, "_nusselt"):
            self._nusselt: list[list[float]] = [[] for _ in range(self.n_flows)]
            self._actions: list[list[np.ndarray]] = [[] for _ in range(self.n_flows)]
            self._rewards: list[list[float]] = [[] for _ in range(self.n_flows)]
        for flow in flows:
            self._nusselt[flow], self._actions[flow], self._rewards[flow] = [], [], []

    def _on_step(self) -> bool:
        infos, dones = self.locals["infos"], np.asarray(self.locals["dones"])
        rewards = np.asarray(self.locals["rewards"], dtype=np.float64).reshape(self.n_flows, self.rows_per_flow)
        actions = np.clip(np.asarray(self.locals["actions"], dtype=np.float64), -1.0, 1.0)
        applied = constrain_actions(torch.from_numpy(actions.reshape(self.n_flows, self.n_segments)), self.amplitude_cap)
        for flow in range(self.n_flows):
            self._nusselt[flow].append(float(infos[flow * self.rows_per_flow]["nusselt"]))
            self._actions[flow].append(applied[flow].numpy())
            self._rewards[flow].append(float(rewards[flow].mean()))
        finished = [flow for flow in range(self.n_flows) if dones[flow * self.rows_per_flow]]
        for flow in finished:
            self.episodes += 1
            info = infos[flow * self.rows_per_flow]
            record = {
                "episode": self.episodes,
                "flow": flow,
                "env_steps": self.num_timesteps // self.rows_per_flow,
                "gradient_steps": gradient_steps_done(self.model),
                "wall_time": round(self.wall_time, 3),
                **episode_summary(self._nusselt[flow], np.stack(self._actions[flow])),
                "return": float(np.sum(self._rewards[flow])),
                "rolls": int(info["rolls"]),
                "diverged": bool(info["simulation_diverged"]),
            }
            for sink in self.sinks:
                sink(record)
        self._reset_series(finished)
        return True


class EpisodeCsv:
    """Appends episode records to a CSV file, one line each, flushed at once.

    :param path: the file; created with a header if it does not exist.
    :param keep: rows of an existing file to keep (a resumed run drops the rows after its checkpoint);
        ``None`` keeps them all.
    """

    def __init__(self, path: str | Path, keep: int | None = None) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        rows = read_episodes(self.path) if self.path.is_file() else []
        if keep is not None:
            if len(rows) < keep:
                raise ValueError(f"{self.path} holds {len(rows)} episodes, fewer than the {keep} of the checkpoint")
            rows = rows[:keep]
        with open(self.path, "w", newline="") as file:
            writer = csv.DictWriter(file, EPISODE_FIELDS)
            writer.writeheader()
            writer.writerows(rows)

    def __call__(self, record: dict[str, Any]) -> None:
        with open(self.path, "a", newline="") as file:
            csv.DictWriter(file, EPISODE_FIELDS).writerow(record)


def read_episodes(path: str | Path) -> list[dict[str, Any]]:
    """The records of an episode CSV, with numbers as numbers (an empty measure, one not recorded, as NaN)."""
    with open(path, newline="") as file:
        rows = list(csv.DictReader(file))
    integers = ("episode", "flow", "env_steps", "gradient_steps", "rolls")
    for row in rows:
        for key in EPISODE_FIELDS:
            if key == "diverged":
                row[key] = row[key] == "True"
            elif key in integers:
                row[key] = int(row[key])
            else:
                row[key] = float(row[key]) if row[key] != "" else math.nan
    return rows


__all__ = [
    "EPISODE_FIELDS",
    "EpisodeCsv",
    "EpisodeMetricsCallback",
    "actuation_smoothness",
    "episode_summary",
    "late_mean",
    "read_episodes",
]
