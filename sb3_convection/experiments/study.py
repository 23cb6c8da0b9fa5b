"""Studies: many training runs over seeds, on one machine or a Ray cluster, their costs, checkpoints and results.

    python -m sb3_convection.study plan FILE [--only RUN ...]
    python -m sb3_convection.study run FILE --output DIR [--address auto] [--resume] [--only RUN ...]
        [--seeds SEED ...] [--max-concurrent N] [--device DEVICE]
    python -m sb3_convection.study report DIR
    python -m sb3_convection.study ship DIR --run RUN --name NAME [--seed SEED]

A study is a YAML file (the shipped ones are in ``sb3_convection/zoo_configs/studies/``; ``FILE`` may name
one of them, e.g. ``rbc_cpu.yml``)::

    study: rbc_cpu                      # the study's name
    checkpoint_every: 10                # episodes between trial checkpoints (default 10)
    evaluation: {episode_length: 200, value_check: true, env_kwargs: {}}   # the final evaluation's settings (defaults)
    runs:
      - name: maddpg-cnn-small          # a run: one configuration, trained once per seed (a trial each)
        algo: maddpg                    # a name of sb3_convection.train's --algo
        env: sb3_convection/RBCMarlSmall-v0
        config: maddpg.yml              # a path (relative to the study file) or a shipped config (default <algo>.yml)
        params: {noise_decay_episodes: 100}   # as -params: keys over the config section's
        env_kwargs: {episode_length: 200}     # as --env-kwargs; a path in them (a `baseline` state file)
        seeds: [0, 1, 2]                      # is relative to the directory the study is run from
        episodes: 150                   # budget: episodes of all flows together, rounded up to whole rounds
      - name: pd-small                  # a classical controller: evaluated only, no seeds, no training
        controller: pd                  # zero or pd
        env: sb3_convection/RBCSmall-v0
        env_kwargs: {episode_length: 200}

Top-level keys that begin with ``x-`` are ignored: they hold YAML anchors (``&name``) that runs share, e.g.
``params: {<<: *name, policy: CnnGruPolicy}``.

Every trial trains through :func:`~sb3_convection.experiments.training.setup_training`, as
``python -m sb3_convection.train`` does, with the run's config section, overrides and seed, and ``n_timesteps``
set by the budget. It writes, under ``DIR/trials/<run>/seed_<seed>/``: ``episodes.csv`` (one line per
episode, :data:`~sb3_convection.experiments.episodes.EPISODE_FIELDS`), ``model.zip`` (the final model),
``evaluation.json`` (a deterministic episode from the uncontrolled steady state, with its Nu in both
normalisations, the actions and the final temperature field, the salinity's readings and statistics in the
double-diffusive case, and the critic's values against the returns that follow,
:mod:`~sb3_convection.experiments.value_check`) and ``trial.json`` (what was run, and its
status). A controller run writes ``evaluation.json`` and ``trial.json`` in ``DIR/trials/<run>/``.

``run`` executes the trials on Ray Tune, one CPU and one torch thread each, on an embedded local Ray
(one trial per core) or, with ``--address``, on a running Ray cluster (every node needs this package
installed; ``DIR`` must be on storage all nodes share). A trial saves a checkpoint (model, replay buffer,
exploration schedule, episode count, random states; :mod:`~sb3_convection.experiments.checkpoints`) every
``checkpoint_every`` episodes through Ray Tune; ``run --resume`` continues an interrupted study, restarting
its unfinished trials from their checkpoints, and gives the same models and records as an uninterrupted
run. Trials whose ``evaluation.json`` exists are finished and skipped, so a study can also be completed
in several runs, on several machines, from its committed results alone. Ray's own files and the checkpoints go to
``DIR/ray`` and ``DIR/checkpoints`` (``DIR/.gitignore`` keeps them, and the models, out of version control).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import shutil
import socket
import subprocess
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
import yaml
from stable_baselines3.common.callbacks import BaseCallback

from sb3_convection.envs import PDController, ZeroController
from sb3_convection.experiments.checkpoints import CheckpointCallback, checkpoint_folder, load_checkpoint_counters
from sb3_convection.experiments.config import ALGORITHMS, load_hyperparameters, resolve_config, shipped_config
from sb3_convection.experiments.env_factory import MULTI_AGENT_ENVS, agents_per_flow, episode_length, evaluate_on, task_of
from sb3_convection.experiments.episodes import EpisodeCsv, EpisodeMetricsCallback, late_mean, read_episodes
from sb3_convection.experiments.training import setup_training
from sb3_convection.experiments.value_check import critic_value_check
from sb3_convection.file_utils import copy_atomically, write_text_atomically

CONTROLLERS = ("zero", "pd")
STUDY_KEYS = ("study", "description", "checkpoint_every", "evaluation", "runs")
RUN_KEYS = ("name", "algo", "controller", "env", "config", "params", "env_kwargs", "seeds", "episodes", "evaluation")
EVALUATION_KEYS = ("episode_length", "value_check", "env_kwargs")
# value_check: the critic against the returns (experiments.value_check), three episodes more of simulation;
# env_kwargs: the evaluation's environment keywords over the training's
DEFAULT_EVALUATION = {"episode_length": 200, "value_check": True, "env_kwargs": {}}
IGNORED_OUTPUTS = ("ray/", "checkpoints/", "*.zip", "running.json", "*.partial")


@dataclass(frozen=True)
class RunSpec:
    """One configuration of a study: an algorithm trained once per seed, or a classical controller.

    :param name: the run's name (a folder name).
    :param env: the environment id.
    :param algo: a name of :data:`~sb3_convection.experiments.config.ALGORITHMS`; ``None`` for a controller.
    :param controller: ``"zero"`` or ``"pd"`` for a controller run.
    :param config: the config file of ``algo``.
    :param params: overrides of the config section.
    :param env_kwargs: environment keywords over the section's.
    :param seeds: one trial each.
    :param episodes: the budget, in episodes of all flows together.
    :param evaluation: the final evaluation's settings: ``episode_length``; ``value_check``, whether the
        critic's values are compared with the returns that follow (its rollout is three episodes long); and
        ``env_kwargs``, environment keywords over the training's (``{baseline: null}`` evaluates from the
        uncontrolled steady state a run trained from other starts).
    """

    name: str
    env: str
    algo: str | None = None
    controller: str | None = None
    config: str | None = None
    params: dict[str, Any] = field(default_factory=dict)
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    seeds: tuple[int, ...] = ()
    episodes: int = 0
    evaluation: dict[str, Any] = field(default_factory=lambda: dict(DEFAULT_EVALUATION))

    def hyperparameters(self) -> dict[str, Any]:
        """The validated config section of a trained run, with its ``env_kwargs`` complete."""
        assert self.algo is not None and self.config is not None
        hyperparams = load_hyperparameters(self.algo, self.env, self.config, self.params)
        env_kwargs = {**hyperparams.get("env_kwargs", {}), **self.env_kwargs}
        if env_kwargs:
            hyperparams["env_kwargs"] = env_kwargs
        return hyperparams

    def evaluation_env_kwargs(self, hyperparams: dict[str, Any] | None = None) -> dict[str, Any]:
        """The environment keywords of the evaluation: the training's, with the evaluation's over them."""
        env_kwargs = {**(hyperparams or {}).get("env_kwargs", self.env_kwargs), **self.evaluation["env_kwargs"]}
        return {**env_kwargs, "episode_length": int(self.evaluation["episode_length"]), "random_shift": False}


@dataclass(frozen=True)
class TrialSpec:
    """One seed of one run."""

    run: RunSpec
    seed: int

    @property
    def key(self) -> str:
        return f"{self.run.name}/seed_{self.seed}"

    def to_dict(self) -> dict[str, Any]:
        return {"run": asdict(self.run), "seed": self.seed}

    def record(self) -> dict[str, Any]:
        """:meth:`to_dict` with the config named as the study names it where it is a shipped one (no local paths)."""
        return {"run": run_record(self.run), "seed": self.seed}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> TrialSpec:
        run = dict(data["run"])
        run["seeds"] = tuple(run["seeds"])
        # a record written before a setting existed reads with its default
        run["evaluation"] = {**DEFAULT_EVALUATION, **run.get("evaluation", {})}
        return cls(RunSpec(**run), int(data["seed"]))


def run_record(run: RunSpec) -> dict[str, Any]:
    """The run as a dict for the study's files: a shipped config by its name, another by its path."""
    record = asdict(run)
    if run.config is not None:
        shipped = Path(str(shipped_config(""))).resolve()
        path = Path(run.config).resolve()
        record["config"] = str(path.relative_to(shipped)) if path.is_relative_to(shipped) else str(path)
    return record


@dataclass(frozen=True)
class Study:
    """A study file, validated.

    :param name: the study's name.
    :param runs: its runs.
    :param checkpoint_every: episodes between a trial's checkpoints.
    :param path: the file it was read from.
    """

    name: str
    runs: tuple[RunSpec, ...]
    checkpoint_every: int = 10
    path: Path | None = None

    @classmethod
    def load(cls, path_or_name: str | Path) -> Study:
        """Read and check a study file: unknown keys, algorithms, controllers and config sections are named."""
        given = Path(path_or_name)
        path = given if given.is_file() else resolve_config(f"studies/{path_or_name}")
        data = yaml.safe_load(path.read_text())
        if not isinstance(data, dict):
            raise ValueError(f"{path}: a study is a mapping with the keys {list(STUDY_KEYS)}")
        _check_keys({key: value for key, value in data.items() if not str(key).startswith("x-")}, STUDY_KEYS, f"{path}")
        if "study" not in data or not data.get("runs"):
            raise ValueError(f"{path}: a study needs a name ('study') and a list of runs ('runs')")
        evaluation = {**DEFAULT_EVALUATION, **(data.get("evaluation") or {})}
        _check_keys(evaluation, EVALUATION_KEYS, f"{path}: evaluation")
        runs = tuple(_run_spec(entry, path, evaluation) for entry in data["runs"])
        names = [run.name for run in runs]
        duplicates = sorted({name for name in names if names.count(name) > 1})
        if duplicates:
            raise ValueError(f"{path}: run names must be unique, repeated: {duplicates}")
        checkpoint_every = data.get("checkpoint_every", 10)
        if not (isinstance(checkpoint_every, int) and checkpoint_every >= 1):
            raise ValueError(f"{path}: checkpoint_every must be a positive integer, got {checkpoint_every!r}")
        return cls(str(data["study"]), runs, checkpoint_every, path)

    def select(self, names: Sequence[str] | None) -> Study:
        """The study restricted to the runs ``names`` (all when ``None``); unknown names are an error."""
        if not names:
            return self
        unknown = sorted(set(names) - {run.name for run in self.runs})
        if unknown:
            raise ValueError(f"no run {unknown} in study {self.name!r}; runs: {[run.name for run in self.runs]}")
        return Study(self.name, tuple(run for run in self.runs if run.name in names), self.checkpoint_every, self.path)

    def trials(self) -> list[TrialSpec]:
        """Every trial of the trained runs, run by run and seed by seed."""
        return [TrialSpec(run, seed) for run in self.runs if run.algo is not None for seed in run.seeds]


def _check_keys(data: dict[str, Any], allowed: Sequence[str], where: str) -> None:
    unknown = sorted(set(data) - set(allowed))
    if unknown:
        raise ValueError(f"unknown key(s) {unknown} in {where}; valid keys: {sorted(allowed)}")


def _run_spec(entry: Any, path: Path, evaluation: dict[str, Any]) -> RunSpec:
    if not isinstance(entry, dict) or "name" not in entry or "env" not in entry:
        raise ValueError(f"{path}: every run is a mapping with at least 'name' and 'env', got {entry!r}")
    where = f"{path}: run {entry['name']!r}"
    _check_keys(entry, RUN_KEYS, where)
    run_evaluation = {**evaluation, **(entry.get("evaluation") or {})}
    _check_keys(run_evaluation, EVALUATION_KEYS, f"{where}: evaluation")
    common = {
        "name": str(entry["name"]),
        "env": str(entry["env"]),
        "env_kwargs": dict(entry.get("env_kwargs") or {}),
        "evaluation": run_evaluation,
    }
    if ("algo" in entry) == ("controller" in entry):
        raise ValueError(f"{where}: give either 'algo' (a trained run) or 'controller' ({list(CONTROLLERS)})")
    if "controller" in entry:
        if entry["controller"] not in CONTROLLERS:
            raise ValueError(f"{where}: unknown controller {entry['controller']!r}; known: {list(CONTROLLERS)}")
        extra = sorted(set(entry) & {"config", "params", "seeds", "episodes"})
        if extra:
            raise ValueError(f"{where}: {extra} apply to trained runs, not to a controller")
        if entry["env"] in MULTI_AGENT_ENVS:
            raise ValueError(f"{where}: evaluate a controller on a single-agent environment id")
        return RunSpec(controller=entry["controller"], **common)
    algo = entry["algo"]
    if algo not in ALGORITHMS:
        raise ValueError(f"{where}: unknown algorithm {algo!r}; known: {sorted(ALGORITHMS)}")
    config = entry.get("config") or f"{algo}.yml"
    config_path = path.parent / config if (path.parent / config).is_file() else resolve_config(config)
    seeds = entry.get("seeds")
    if not (isinstance(seeds, list) and seeds and all(isinstance(seed, int) for seed in seeds)):
        raise ValueError(f"{where}: seeds must be a non-empty list of integers, got {seeds!r}")
    episodes = entry.get("episodes")
    if not (isinstance(episodes, int) and episodes >= 1):
        raise ValueError(f"{where}: episodes must be a positive integer, got {episodes!r}")
    run = RunSpec(
        algo=algo,
        config=str(config_path.resolve()),
        params=dict(entry.get("params") or {}),
        seeds=tuple(seeds),
        episodes=episodes,
        **common,
    )
    run.hyperparameters()  # unknown or inconsistent keys are named now, not in a trial hours later
    return run


# --------------------------------------------------------------------------------------------------
# trials
def trial_folder(output: Path, trial: TrialSpec) -> Path:
    return Path(output) / "trials" / trial.run.name / f"seed_{trial.seed}"


def trial_checkpoint(output: Path, trial: TrialSpec) -> Path:
    return Path(output) / "checkpoints" / trial.run.name / f"seed_{trial.seed}"


def is_finished(output: Path, trial: TrialSpec) -> bool:
    """Whether the trial has finished: its evaluation is written."""
    return (trial_folder(output, trial) / "evaluation.json").is_file()


class EpisodeCheckpointCallback(CheckpointCallback):
    """Checkpoint every ``every`` episodes, at the start of the next step (:class:`CheckpointCallback`), and only
    where every flow has just ended an episode: a flow in mid-episode could not be restored exactly.

    :param metrics: the run's episode counter and clock.
    :param directory: the checkpoint folder.
    :param every: episodes between checkpoints.
    :param on_saved: called with the folder and the counters after each save.
    """

    def __init__(
        self,
        metrics: EpisodeMetricsCallback,
        directory: Path,
        every: int,
        on_saved: Callable[[Path, dict[str, Any]], None] | None = None,
    ) -> None:
        counters = lambda: {"episodes": metrics.episodes, "wall_time": metrics.wall_time}  # noqa: E731
        super().__init__(directory, counters=counters, on_saved=on_saved, save_at_end=False)
        self.metrics, self.every = metrics, every
        self._episodes_saved = metrics.episodes

    def is_due(self) -> bool:
        due = (
            np.asarray(self.locals["dones"]).all() and self.metrics.episodes // self.every > self._episodes_saved // self.every
        )
        if due:
            self._episodes_saved = self.metrics.episodes
        return bool(due)


def trial_timesteps(run: RunSpec, env: Any) -> int:
    """The budget of a trial in VecEnv rows: ``episodes`` rounded up to whole rounds of the env's flows."""
    rows_per_flow = agents_per_flow(env)
    flows = env.num_envs // rows_per_flow
    rounds = -(-run.episodes // flows)
    return rounds * flows * episode_length(env) * rows_per_flow


def run_trial(
    trial: TrialSpec,
    output: Path,
    checkpoint_every: int,
    resume_from: Path | None = None,
    report: Callable[[dict[str, Any], Path | None], None] | None = None,
    device: str = "auto",
    start_over: bool = False,
) -> dict[str, Any]:
    """Train one trial (or continue it from a checkpoint), evaluate it, write its files; return the evaluation.

    The trial folder is locked meanwhile (:func:`trial_lock`): a second process given the same trial is refused.

    :param trial: the run and seed.
    :param output: the study's folder.
    :param checkpoint_every: episodes between checkpoints.
    :param resume_from: a checkpoint folder to continue from.
    :param report: called with each episode's record (and ``None``) and after each checkpoint (with the
        last record and the checkpoint folder): the Ray Tune hook.
    :param device: torch device.
    :param start_over: remove the trial's own checkpoint of an earlier attempt first.
    """
    folder = trial_folder(output, trial)
    folder.mkdir(parents=True, exist_ok=True)
    with trial_lock(folder):
        if start_over:
            shutil.rmtree(trial_checkpoint(output, trial), ignore_errors=True)
        return _train_and_evaluate(trial, output, checkpoint_every, resume_from, report, device)


@contextmanager
def trial_lock(folder: Path) -> Iterator[None]:
    """Hold ``folder/running.json`` (host and process) while a trial runs there.

    A lock whose process is gone from this host is taken over; one held by a live process, or by a process
    of another host (a cluster's shared folder), raises a ``RuntimeError`` that names it and the file.
    """
    lock = folder / "running.json"
    holder = {"host": socket.gethostname(), "pid": os.getpid()}
    while True:
        try:
            descriptor = os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
            break
        except FileExistsError:
            try:
                other = json.loads(lock.read_text() or "{}")
            except (OSError, ValueError):
                other = {}
            if other.get("host") != holder["host"] or _process_alive(other.get("pid")):
                raise RuntimeError(
                    f"the trial in {folder} is being run by process {other.get('pid')} on {other.get('host')}; "
                    f"if that process is gone, delete {lock}"
                ) from None
            lock.unlink(missing_ok=True)
    with os.fdopen(descriptor, "w") as file:
        json.dump(holder, file)
    try:
        yield
    finally:
        lock.unlink(missing_ok=True)


def _process_alive(pid: Any) -> bool:
    if not isinstance(pid, int):
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _train_and_evaluate(
    trial: TrialSpec,
    output: Path,
    checkpoint_every: int,
    resume_from: Path | None,
    report: Callable[[dict[str, Any], Path | None], None] | None,
    device: str,
) -> dict[str, Any]:
    torch.set_num_threads(1)
    run, folder = trial.run, trial_folder(output, trial)
    hyperparams = run.hyperparameters()
    record = {**trial.record(), "hyperparameters": hyperparams, "commit": code_commit()}
    _write_json(folder / "trial.json", {**record, "status": "training"})
    counters = load_checkpoint_counters(resume_from) if resume_from is not None else {}
    assert run.algo is not None
    env, model = setup_training(run.algo, run.env, hyperparams, trial.seed, resume_from=resume_from, device=device, verbose=0)
    n_timesteps = trial_timesteps(run, env)
    last: dict[str, Any] = {}

    def on_episode(record: dict[str, Any]) -> None:
        last.update(record)
        if report is not None:
            report(record, None)

    csv_log = EpisodeCsv(folder / "episodes.csv", keep=counters.get("episodes", 0))
    metrics = EpisodeMetricsCallback([csv_log, on_episode], counters.get("episodes", 0), counters.get("wall_time", 0.0))
    saved = None if report is None else (lambda directory, _: report(dict(last), directory))
    checkpoints = EpisodeCheckpointCallback(metrics, trial_checkpoint(output, trial), checkpoint_every, saved)
    model.learn(n_timesteps - model.num_timesteps, callback=[metrics, checkpoints], reset_num_timesteps=resume_from is None)
    env.close()
    model.save(folder / "model.zip")
    evaluation = evaluate_model(model, run, hyperparams)
    eval_kwargs, steps = run.evaluation_env_kwargs(hyperparams), run.evaluation["episode_length"]
    evaluation["value_check"] = (
        critic_value_check(model, run.env, eval_kwargs, steps, frame_stack=hyperparams.get("frame_stack"))
        if run.evaluation["value_check"]
        else None
    )
    evaluation.update(
        wall_time=metrics.wall_time, env_steps=model.num_timesteps // agents_per_flow(env), host=socket.gethostname()
    )
    _write_json(folder / "evaluation.json", evaluation)
    _write_json(folder / "trial.json", {**record, "status": "finished"})
    shutil.rmtree(trial_checkpoint(output, trial), ignore_errors=True)  # its replay buffer: gigabytes, now of no use
    return evaluation


def evaluate_model(model: Any, run: RunSpec, hyperparams: dict[str, Any] | None = None) -> dict[str, Any]:
    """A deterministic episode of ``model`` (or of the run's controller) from the uncontrolled steady state.

    :return: :func:`~sb3_convection.envs.evaluate_controller`'s record of the episode, with ``nu_late``
        (the mean over its last 20 %) and ``nu_avg``.
    """
    env_kwargs = run.evaluation_env_kwargs(hyperparams)
    frame_stack = (hyperparams or {}).get("frame_stack")
    metrics = evaluate_on(run.env, model, env_kwargs, frame_stack, n_episodes=1, seed=0)
    episode = metrics["episodes"][0]
    return {"nu_avg": episode["mean_nusselt"], "nu_late": late_mean(episode["nusselt"]), **episode}


def evaluate_controller_run(run: RunSpec, output: Path) -> dict[str, Any]:
    """Evaluate a controller run, on one torch thread as a trial is, and write its files."""
    n_segments = task_of(run.env, run.env_kwargs).n_segments
    controller = ZeroController(n_segments) if run.controller == "zero" else PDController(n_segments)
    # The driver runs beside the trials, one per core: its default thread count would take their cores.
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        evaluation = evaluate_model(controller, run)
    finally:
        torch.set_num_threads(threads)
    folder = Path(output) / "trials" / run.name
    folder.mkdir(parents=True, exist_ok=True)
    _write_json(folder / "evaluation.json", evaluation)
    _write_json(folder / "trial.json", {"run": run_record(run), "status": "finished"})
    return evaluation


def code_commit() -> str | None:
    """The git commit of this package's source (with ``-dirty`` when it has changes), or ``None`` outside a checkout."""
    source = Path(__file__).resolve().parents[1]
    try:
        commit = subprocess.run(["git", "-C", str(source), "rev-parse", "HEAD"], capture_output=True, text=True, check=True)
        status = subprocess.run(["git", "-C", str(source), "status", "--porcelain", "--", "."], capture_output=True, text=True)
    except (OSError, subprocess.CalledProcessError):
        return None
    return commit.stdout.strip() + ("-dirty" if status.stdout.strip() else "")


def ship(output: Path, run_name: str, name: str, seed: int | None = None, destination: Path | None = None) -> Path:
    """Copy a finished trial's model into the shipped controllers (:mod:`sb3_convection.pretrained`) with its card.

    :param output: the study's folder.
    :param run_name: the run.
    :param name: the controller's name.
    :param seed: the trial; by default the seed whose evaluation ``nu_late`` is the best (the lowest, or the highest
        where the task maximises Nu).
    :param destination: the models folder (default: the package's).
    :return: the model file written.
    """
    from sb3_convection.pretrained import models_folder

    study = json.loads((Path(output) / "study.json").read_text())
    runs = {run["name"]: run for run in study["runs"]}
    if run_name not in runs or runs[run_name]["algo"] is None:
        raise ValueError(f"no trained run {run_name!r} in {output}; runs: {sorted(r for r in runs if runs[r]['algo'])}")
    run = RunSpec(**{**runs[run_name], "seeds": tuple(runs[run_name]["seeds"])})
    finished = [TrialSpec(run, s) for s in run.seeds if is_finished(Path(output), TrialSpec(run, s))]
    if not finished:
        raise ValueError(f"run {run_name!r} has no finished trial in {output}")
    evaluations = {
        trial.seed: json.loads((trial_folder(Path(output), trial) / "evaluation.json").read_text()) for trial in finished
    }
    if seed is None:
        best = max if task_of(run.env, run.env_kwargs).objective == "maximise" else min
        seed = best(evaluations, key=lambda s: evaluations[s]["nu_late"])
    if seed not in evaluations:
        raise ValueError(f"seed {seed} of run {run_name!r} has not finished; finished: {sorted(evaluations)}")
    trial = TrialSpec(run, seed)
    folder = trial_folder(Path(output), trial)
    record = json.loads((folder / "trial.json").read_text())
    evaluation = evaluations[seed]
    card = {
        "name": name,
        "study": study["study"],
        "run": run_name,
        "seed": seed,
        "algo": run.algo,
        "env": run.env,
        "policy": record["hyperparameters"]["policy"],
        "episodes": run.episodes,
        "env_steps": evaluation.get("env_steps"),
        "wall_hours": evaluation.get("wall_time", 0.0) / 3600,
        "hyperparameters": record["hyperparameters"],
        "evaluation_env_kwargs": run.evaluation_env_kwargs(record["hyperparameters"]),
        "evaluation": {
            key: evaluation[key] for key in ("nu_late", "nu_avg", "final_nusselt", "mean_nusselt_depth", "final_rolls")
        },
        "commit": record.get("commit"),
    }
    destination = Path(destination) if destination is not None else models_folder()
    destination.mkdir(parents=True, exist_ok=True)
    # a copy cut halfway would leave a corrupt controller in the package
    copy_atomically(folder / "model.zip", destination / f"{name}.zip")
    _write_json(destination / f"{name}.json", card)
    return destination / f"{name}.zip"


def _write_json(path: Path, data: dict[str, Any]) -> None:
    """Write ``path`` whole or not at all, even while other processes sharing the study's folder write it."""
    text = json.dumps(data, indent=1, default=_json_default)
    write_text_atomically(path, text)


def _json_default(value: Any) -> Any:
    if isinstance(value, (np.integer, np.floating)):
        return value.item()
    if isinstance(value, (np.ndarray, tuple)):
        return list(value)
    if isinstance(value, Path):
        return str(value)
    return repr(value)


# --------------------------------------------------------------------------------------------------
# plan
@dataclass
class RunCost:
    """Measured cost of one run's trials.

    :param run: the run's name.
    :param warmup_seconds_per_step: one VecEnv step before ``learning_starts`` (collection only).
    :param learning_seconds_per_step: one VecEnv step with its gradient steps.
    :param trial_hours: estimated hours of one trial (training and evaluation).
    :param trials: its number of trials.
    """

    run: str
    warmup_seconds_per_step: float
    learning_seconds_per_step: float
    trial_hours: float
    trials: int

    @property
    def cpu_hours(self) -> float:
        return self.trial_hours * self.trials


class _StepTimer(BaseCallback):
    def __init__(self) -> None:
        super().__init__()
        self.times: list[float] = []

    def _on_step(self) -> bool:
        self.times.append(time.perf_counter())
        return True


def calibrate_run(run: RunSpec, learning_steps: int = 10, device: str = "auto") -> RunCost:
    """Measure a run's seconds per VecEnv step, warm-up and learning, and estimate a trial's hours.

    The run's config is built as a trial builds it (seed 0); the environment's compilation is excluded by
    discarding the first steps. The estimate: ``learning_starts`` rows of warm-up, the rest with updates,
    and one evaluation episode at the warm-up rate of a single flow.

    :param run: a trained run.
    :param learning_steps: VecEnv steps with updates to time.
    :param device: torch device.
    """
    torch.set_num_threads(1)
    hyperparams = run.hyperparameters()
    env, model = setup_training(run.algo, run.env, hyperparams, 0, device=device, verbose=0)
    rows = env.num_envs
    warmup_rows = int(getattr(model, "learning_starts", 0))
    timer = _StepTimer()
    model.learn(warmup_rows + learning_steps * rows, callback=timer)
    env.close()
    intervals = np.diff(timer.times)
    warmup_steps = max(warmup_rows // rows, 1)
    skip = min(5, max(warmup_steps - 2, 0))  # the first steps compile the solver
    warmup = float(np.median(intervals[skip : max(warmup_steps - 1, skip + 1)]))
    learning = float(np.median(intervals[-learning_steps:]))
    total_steps = trial_timesteps(run, env) // rows
    seconds = warmup_steps * warmup + max(total_steps - warmup_steps, 0) * learning + run.evaluation["episode_length"] * warmup
    return RunCost(run.name, warmup, learning, seconds / 3600, len(run.seeds))


def plan(study: Study, learning_steps: int = 10) -> list[RunCost]:
    """The measured cost of every trained run of ``study``, printed as a table with the total in CPU-hours."""
    costs = []
    print(f"study {study.name}: calibrating {len([run for run in study.runs if run.algo])} run(s) on {socket.gethostname()}")
    print(f"{'run':<34} {'warm-up s/step':>14} {'learning s/step':>15} {'h/trial':>8} {'trials':>6} {'CPU-h':>7}")
    for run in study.runs:
        if run.algo is None:
            continue
        cost = calibrate_run(run, learning_steps)
        costs.append(cost)
        print(
            f"{cost.run:<34} {cost.warmup_seconds_per_step:>14.3f} {cost.learning_seconds_per_step:>15.3f} "
            f"{cost.trial_hours:>8.2f} {cost.trials:>6} {cost.cpu_hours:>7.2f}",
            flush=True,
        )
    total = sum(cost.cpu_hours for cost in costs)
    print(f"total: {total:.1f} CPU-hours ({sum(cost.trials for cost in costs)} trials, one CPU each)")
    return costs


# --------------------------------------------------------------------------------------------------
# run, on Ray Tune
REPORTED = ("episode", "env_steps", "nu_avg", "nu_late", "return", "a_rms", "rolls")


def _tune_trainable(config: dict[str, Any], output: str, checkpoint_every: int, resume: bool, device: str) -> None:
    from ray import tune

    trial = TrialSpec.from_dict(config["trial"])

    def report(record: dict[str, Any], checkpoint_dir: Path | None) -> None:
        metrics = {key: record[key] for key in REPORTED if key in record}
        checkpoint = None if checkpoint_dir is None else tune.Checkpoint.from_directory(str(checkpoint_dir))
        tune.report(metrics, checkpoint=checkpoint)

    checkpoint = tune.get_checkpoint()
    own = checkpoint_folder(trial_checkpoint(Path(output), trial)) if resume else None
    if checkpoint is None and own is not None:
        # Ray's experiment state was lost (killed before its first snapshot, or another machine): the
        # trial's own checkpoint, written in the same moment as the one it reported, continues it
        evaluation = run_trial(trial, Path(output), checkpoint_every, own, report=report, device=device)
    elif checkpoint is None:  # a trial that starts over leaves nothing of an earlier attempt behind
        evaluation = run_trial(trial, Path(output), checkpoint_every, report=report, device=device, start_over=not resume)
    else:
        with checkpoint.as_directory() as folder:
            evaluation = run_trial(trial, Path(output), checkpoint_every, Path(folder), report=report, device=device)
    tune.report({"eval_nu_late": evaluation["nu_late"], "eval_nu_avg": evaluation["nu_avg"]})


def run_study(
    study: Study,
    output: str | Path,
    only: Sequence[str] | None = None,
    seeds: Sequence[int] | None = None,
    address: str | None = None,
    resume: bool = False,
    max_concurrent: int | None = None,
    device: str = "auto",
) -> None:
    """Run the unfinished trials of ``study`` on Ray Tune and evaluate its controllers; see the module docstring.

    :param study: the study.
    :param output: the study's folder.
    :param only: run these runs only (several processes or sittings may share a folder, each with its runs).
    :param seeds: run these seeds of them only.
    :param address: a Ray cluster to join (``"auto"``, ``"ray://host:port"``); ``None`` starts a local Ray.
    :param resume: continue an interrupted run of this study in ``output`` from its trials' checkpoints.
    :param max_concurrent: trials at once (default: as many as the CPUs allow).
    :param device: torch device of the trials.
    """
    # the classic progress table, whose columns can be chosen, and no warning on frequent checkpoints
    os.environ.setdefault("RAY_AIR_NEW_OUTPUT", "0")
    os.environ.setdefault("TUNE_WARN_EXCESSIVE_EXPERIMENT_CHECKPOINT_SYNC_THRESHOLD_S", "0")
    # trials keep the driver's working directory (Tune would move them to their own), so that a relative path
    # in a run's env_kwargs (a `baseline` state file) names the same file in the trials as here
    os.environ.setdefault("RAY_CHDIR_TO_TRIAL_DIR", "0")
    import ray
    from ray import tune

    output = Path(output).resolve()
    describe_study(study, output)
    selection = study.select(only)
    for run in selection.runs:
        if run.controller is not None and not (output / "trials" / run.name / "evaluation.json").is_file():
            print(f"evaluating controller run {run.name}", flush=True)
            evaluate_controller_run(run, output)
    selected = [trial for trial in selection.trials() if seeds is None or trial.seed in seeds]
    pending = [trial for trial in selected if not is_finished(output, trial)]
    finished = len(selected) - len(pending)
    print(f"study {study.name}: {len(pending)} trial(s) to run, {finished} finished", flush=True)
    if not pending:
        return
    if address is None:
        ray.init(num_cpus=os.cpu_count(), include_dashboard=False, configure_logging=False)
    else:
        ray.init(address=address)
    trainable = tune.with_resources(
        tune.with_parameters(
            _tune_trainable, output=str(output), checkpoint_every=study.checkpoint_every, resume=resume, device=device
        ),
        {"cpu": 1},
    )
    storage = output / "ray"
    # one Ray experiment per selection of runs, so that processes running different runs never share one
    key = ",".join(sorted(only or [])) + "/" + ",".join(map(str, sorted(seeds or [])))
    name = study.name if not (only or seeds) else f"{study.name}-{hashlib.sha1(key.encode()).hexdigest()[:8]}"
    experiment = storage / name
    # Ray keeps no copy of a Tuner's param_space: a driver killed before Ray's first snapshot of its trials would
    # restore a search that generates them from an empty config. The grid goes beside the experiment, as first
    # started, since the restored search continues it by position.
    grid_file = storage / f"{name}.trials.json"
    if resume and tune.Tuner.can_restore(str(experiment)):
        grid = json.loads(grid_file.read_text())["trials"] if grid_file.is_file() else None
        tuner = tune.Tuner.restore(
            str(experiment),
            trainable,
            resume_unfinished=True,
            resume_errored=True,
            param_space=None if grid is None else {"trial": tune.grid_search(grid)},
        )
    else:
        grid = [trial.to_dict() for trial in pending]
        storage.mkdir(parents=True, exist_ok=True)
        _write_json(grid_file, {"trials": grid})
        reporter = tune.CLIReporter(
            metric_columns=["episode", "nu_avg", "nu_late", "eval_nu_late"],
            parameter_columns={"trial/run/name": "run", "trial/seed": "seed"},
        )
        tuner = tune.Tuner(
            trainable,
            param_space={"trial": tune.grid_search(grid)},
            tune_config=tune.TuneConfig(max_concurrent_trials=max_concurrent, trial_dirname_creator=_trial_dirname),
            run_config=tune.RunConfig(
                name=name,
                storage_path=str(storage),
                checkpoint_config=tune.CheckpointConfig(num_to_keep=1),
                progress_reporter=reporter,
                verbose=1,
            ),
        )
    results = tuner.fit()
    for result in results:  # Ray's copies of the finished trials' checkpoints
        if result.error is None and result.checkpoint is not None:
            shutil.rmtree(result.checkpoint.path, ignore_errors=True)
    errors = [result.error for result in results if result.error is not None]
    ray.shutdown()
    if errors:
        raise RuntimeError(f"{len(errors)} trial(s) failed; the first: {errors[0]}")


def describe_study(study: Study, output: Path) -> None:
    """Write ``study.json`` (the study's runs, all of them), which the report reads, and ``.gitignore`` in ``output``."""
    output.mkdir(parents=True, exist_ok=True)
    (output / ".gitignore").write_text("".join(f"{pattern}\n" for pattern in IGNORED_OUTPUTS))
    file = study.path.name if study.path is not None else None
    _write_json(output / "study.json", {"study": study.name, "file": file, "runs": [run_record(run) for run in study.runs]})


def _trial_dirname(trial: Any) -> str:
    spec = TrialSpec.from_dict(trial.config["trial"])
    return f"{spec.run.name}-seed_{spec.seed}"


def read_trial(output: Path, trial: TrialSpec) -> dict[str, Any]:
    """A finished trial's episode records and evaluation."""
    folder = trial_folder(output, trial)
    return {
        "episodes": read_episodes(folder / "episodes.csv"),
        "evaluation": json.loads((folder / "evaluation.json").read_text()),
    }


__all__ = [
    "RunCost",
    "RunSpec",
    "Study",
    "TrialSpec",
    "calibrate_run",
    "evaluate_model",
    "plan",
    "read_trial",
    "run_study",
    "run_trial",
]


def build_parser() -> argparse.ArgumentParser:
    """The command line of ``python -m sb3_convection.study``."""
    parser = argparse.ArgumentParser(prog="python -m sb3_convection.study", description="Plan, run and report studies.")
    commands = parser.add_subparsers(dest="command", required=True)
    plan_parser = commands.add_parser("plan", help="measure each run's cost here and print the study's CPU-hours")
    plan_parser.add_argument("study", help="a study file, or the name of a shipped study (rbc_cpu.yml)")
    plan_parser.add_argument("--only", nargs="+", metavar="RUN", help="these runs only")
    plan_parser.add_argument("--learning-steps", type=int, default=10, help="VecEnv steps with updates to time per run")
    run_parser = commands.add_parser("run", help="run the study's unfinished trials on Ray Tune")
    run_parser.add_argument("study", help="a study file, or the name of a shipped study")
    run_parser.add_argument("--output", required=True, help="the study's folder (results, checkpoints, Ray's files)")
    run_parser.add_argument("--address", help="join this Ray cluster ('auto', 'ray://host:port') instead of a local Ray")
    run_parser.add_argument("--resume", action="store_true", help="continue an interrupted run from its checkpoints")
    run_parser.add_argument("--only", nargs="+", metavar="RUN", help="these runs only")
    run_parser.add_argument("--seeds", nargs="+", type=int, metavar="SEED", help="these seeds of the runs only")
    run_parser.add_argument("--max-concurrent", type=int, help="trials at once (default: one per CPU)")
    run_parser.add_argument("--device", default="auto", help="torch device of the trials")
    report_parser = commands.add_parser("report", help="aggregate a study's results into summary.json, summary.md, figures")
    report_parser.add_argument("output", help="the study's folder")
    ship_parser = commands.add_parser("ship", help="copy a trial's model into the package's pretrained controllers")
    ship_parser.add_argument("output", help="the study's folder")
    ship_parser.add_argument("--run", required=True, help="the run")
    ship_parser.add_argument("--name", required=True, help="the controller's name")
    ship_parser.add_argument("--seed", type=int, help="the trial (default: the seed with the lowest evaluation Nu_late)")
    return parser


def main(argv: list[str] | None = None) -> None:
    """Entry point of ``python -m sb3_convection.study``.

    :param argv: the arguments (default ``sys.argv[1:]``).
    """
    args = build_parser().parse_args(argv)
    if args.command == "report":
        from sb3_convection.experiments.study_report import write_report

        write_report(Path(args.output))
        return
    if args.command == "ship":
        print(f"wrote {ship(Path(args.output), args.run, args.name, args.seed)}")
        return
    study = Study.load(args.study)
    if args.command == "plan":
        plan(study.select(args.only), args.learning_steps)
    else:
        run_study(study, args.output, args.only, args.seeds, args.address, args.resume, args.max_concurrent, args.device)
