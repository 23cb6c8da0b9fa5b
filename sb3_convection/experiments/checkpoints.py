"""Training checkpoints that lose nothing: the model, its replay buffer, the random states and the caller's counters.

A checkpoint is a folder written whole before it replaces the previous one, so that a process killed at any
moment leaves one complete checkpoint behind:

- ``model.zip``: SB3's save (weights, optimizers, step and update counters, the exploration noise with its
  schedule, e.g. :class:`~sb3_convection.common.noise.DecayingNormalActionNoise`'s sample count);
- ``replay_buffer.pkl``: the replay buffer of an off-policy algorithm (SB3's ``save_replay_buffer``);
- ``training_state.pkl``: the random states of Python, NumPy and torch and of the action space (warm-up
  actions), and a dict of the caller's own counters (episodes done, wall time, ...).

:class:`CheckpointCallback` takes them during training, every so many timesteps and when asked to stop
(:func:`stop_on_sigint`), at the first moment the model, its buffer and its counters are in step.

Restoring all of it and continuing with ``learn(..., reset_num_timesteps=False)`` repeats the run that was
not interrupted, as long as the checkpoint was taken at an episode boundary of every environment and the
environments' resets are deterministic (the convection environments' are, unless ``random_shift``): the
observation after a checkpoint is then a fresh reset's, which the resumed run computes again.
"""

from __future__ import annotations

import contextlib
import pickle
import random
import shutil
import signal
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import torch
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.vec_env import VecEnv

from sb3_convection.common.buffers import SequenceReplayBuffer

MODEL_FILE = "model.zip"
BUFFER_FILE = "replay_buffer.pkl"
STATE_FILE = "training_state.pkl"


class CheckpointError(RuntimeError):
    """A checkpoint folder that is missing, incomplete or unreadable."""


def _random_states(model: BaseAlgorithm) -> dict[str, Any]:
    states: dict[str, Any] = {"python": random.getstate(), "numpy": np.random.get_state(), "torch": torch.get_rng_state()}
    if torch.cuda.is_available():
        states["cuda"] = torch.cuda.get_rng_state_all()
    if model.action_space.np_random is not None:
        states["action_space"] = model.action_space.np_random.bit_generator.state
    return states


def _restore_random_states(model: BaseAlgorithm, states: dict[str, Any]) -> None:
    random.setstate(states["python"])
    np.random.set_state(states["numpy"])
    torch.set_rng_state(states["torch"])
    if "cuda" in states and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(states["cuda"])
    if "action_space" in states:
        model.action_space.np_random.bit_generator.state = states["action_space"]


def save_checkpoint(model: BaseAlgorithm, directory: str | Path, counters: dict[str, Any] | None = None) -> Path:
    """Write ``model``, its replay buffer, the random states and ``counters`` to ``directory``, atomically.

    The files are written to ``<directory>.partial`` first; the previous checkpoint is moved to
    ``<directory>.previous`` while the new one is renamed into place, and removed after.

    :param model: the model being trained.
    :param directory: the checkpoint folder (replaced if it exists).
    :param counters: the caller's own progress, returned by :func:`load_checkpoint`.
    :return: ``directory``.
    """
    directory = Path(directory)
    partial, previous = directory.with_name(directory.name + ".partial"), directory.with_name(directory.name + ".previous")
    shutil.rmtree(partial, ignore_errors=True)
    partial.mkdir(parents=True)
    model.save(partial / MODEL_FILE)
    if isinstance(model, OffPolicyAlgorithm) and model.replay_buffer is not None:
        model.save_replay_buffer(partial / BUFFER_FILE)
    with open(partial / STATE_FILE, "wb") as file:
        pickle.dump({"random": _random_states(model), "counters": dict(counters or {})}, file)
    if directory.exists():
        shutil.rmtree(previous, ignore_errors=True)
        directory.rename(previous)
    partial.rename(directory)
    shutil.rmtree(previous, ignore_errors=True)
    return directory


def checkpoint_folder(directory: str | Path) -> Path | None:
    """The complete checkpoint at ``directory``, or the previous one if a kill interrupted its replacement."""
    directory = Path(directory)
    for candidate in (directory, directory.with_name(directory.name + ".previous")):
        if (candidate / STATE_FILE).is_file() and (candidate / MODEL_FILE).is_file():
            return candidate
    return None


def load_checkpoint_counters(directory: str | Path) -> dict[str, Any]:
    """The caller's counters saved with a checkpoint (:func:`save_checkpoint`)."""
    folder = checkpoint_folder(directory)
    if folder is None:
        raise CheckpointError(f"no complete checkpoint in {directory} (expected {MODEL_FILE} and {STATE_FILE})")
    return _read_state(folder)["counters"]


def _read_state(folder: Path) -> dict[str, Any]:
    try:
        with open(folder / STATE_FILE, "rb") as file:
            return pickle.load(file)
    except Exception as error:
        raise CheckpointError(f"{folder / STATE_FILE} cannot be read: {type(error).__name__}: {error}") from error


def load_checkpoint(
    algorithm: type[BaseAlgorithm], directory: str | Path, env: VecEnv, device: str = "auto"
) -> tuple[BaseAlgorithm, dict[str, Any]]:
    """The model of a checkpoint on ``env``, with its replay buffer and the random states restored.

    Continue it with ``model.learn(remaining, reset_num_timesteps=False)``: the environments are reset at
    the start of that call (``load`` sets the env with ``force_reset=True``, so ``learn`` resets it).

    :param algorithm: the model's class (e.g. :class:`~sb3_convection.conv_td3.ConvTD3`).
    :param directory: a folder written by :func:`save_checkpoint`.
    :param env: the training VecEnv, built as for the run that wrote the checkpoint.
    :param device: torch device of the model.
    :return: the model and the counters saved with it.
    """
    folder = checkpoint_folder(directory)
    if folder is None:
        raise CheckpointError(f"no complete checkpoint in {directory} (expected {MODEL_FILE} and {STATE_FILE})")
    saved = _read_state(folder)
    try:
        model = algorithm.load(folder / MODEL_FILE, env=env, device=device)
    except Exception as error:
        raise CheckpointError(f"the checkpoint in {folder} cannot be read: {type(error).__name__}: {error}") from error
    if isinstance(model, OffPolicyAlgorithm):
        if not (folder / BUFFER_FILE).is_file():
            raise CheckpointError(f"the checkpoint in {folder} has no {BUFFER_FILE}")
        _load_buffer(model, folder / BUFFER_FILE, env)
    _restore_random_states(model, saved["random"])
    return model, saved["counters"]


def _load_buffer(model: OffPolicyAlgorithm, path: Path, env: VecEnv) -> None:
    model.load_replay_buffer(path)
    if model.replay_buffer.n_envs != env.num_envs:
        raise CheckpointError(
            f"the replay buffer {path} was collected on {model.replay_buffer.n_envs} VecEnv rows, "
            f"the environment has {env.num_envs}: train it with the n_envs of its run"
        )
    hold_updates_until_filled(model)


def load_trained_agent(
    algorithm: type[BaseAlgorithm], path: str | Path, env: VecEnv, device: str = "auto"
) -> tuple[BaseAlgorithm, dict[str, Any]]:
    """A model to continue training (``-i``): a checkpoint folder, or a saved model with its replay buffer if any.

    A model file ``<run>/<name>.zip`` takes the replay buffer ``<run>/replay_buffer.pkl`` beside it (where
    ``--save-replay-buffer`` and rl-zoo3 write it), or starts with an empty one. Either way no update runs
    before the buffer holds ``learning_starts`` rows (:func:`hold_updates_until_filled`).

    :param algorithm: the model's class.
    :param path: a checkpoint folder (:func:`save_checkpoint`) or a ``.zip`` saved by SB3.
    :param env: the training VecEnv, built as for the run that saved the model.
    :param device: torch device of the model.
    :return: the model and the counters of its checkpoint (``{}`` for a model file).
    """
    path = Path(path)
    if path.is_dir() or checkpoint_folder(path) is not None:
        return load_checkpoint(algorithm, path, env, device)
    if not path.is_file():
        raise CheckpointError(f"no trained agent {path} (neither a model file nor a checkpoint folder)")
    try:
        model = algorithm.load(path, env=env, device=device)  # SB3 keeps the saved action noise and its schedule
    except Exception as error:
        raise CheckpointError(f"{path} cannot be loaded as {algorithm.__name__}: {type(error).__name__}: {error}") from error
    if isinstance(model, OffPolicyAlgorithm):
        buffer = path.parent / BUFFER_FILE
        if buffer.is_file():
            _load_buffer(model, buffer, env)
        else:
            hold_updates_until_filled(model)
    return model, {}


def rows_needed_before_updates(model: OffPolicyAlgorithm) -> int:
    """Rows the replay buffer must hold before an update: ``learning_starts``, and one window per row of a
    recurrent buffer."""
    rows = model.learning_starts
    if isinstance(model.replay_buffer, SequenceReplayBuffer):
        rows = max(rows, model.sequence_length * model.replay_buffer.n_envs)
    return rows


def hold_updates_until_filled(model: BaseAlgorithm) -> None:
    """Move ``learning_starts`` of a loaded off-policy model so that no update runs on a buffer that is too short.

    SB3 updates once ``num_timesteps > learning_starts``; a model loaded past that point with an empty or
    short buffer would train at once on a few rows (or fail to draw a window). Its ``learning_starts``
    becomes ``num_timesteps`` plus the rows still missing, so it collects them first, with uniform random
    actions as at the start of a run (SB3's warm-up). A buffer that holds enough leaves it unchanged.

    :param model: a loaded model (others than off-policy ones are left alone).
    """
    if not isinstance(model, OffPolicyAlgorithm):
        return
    buffer = model.replay_buffer
    stored = 0 if buffer is None else buffer.size() * buffer.n_envs
    missing = rows_needed_before_updates(model) - stored
    if missing > 0 and model.num_timesteps + missing > model.learning_starts:
        model.learning_starts = model.num_timesteps + missing


class CheckpointCallback(BaseCallback):
    """A checkpoint (:func:`save_checkpoint`) every ``save_freq`` timesteps, and one last when asked to stop.

    SB3 calls ``on_step`` before it stores the step's transition and trains on it, so a checkpoint that is
    due is taken at the start of the next rollout, the first moment at which the model, its buffer and its
    counters are all in step. :meth:`stop` (a SIGINT, :func:`stop_on_sigint`) saves at that moment too and
    then ends ``learn`` at the next step; an on-policy algorithm, whose partial rollout would be discarded
    anyway, saves and stops at once.

    :param directory: the checkpoint folder (replaced by each checkpoint).
    :param save_freq: timesteps (VecEnv rows) between checkpoints; 0 for none but the last.
    :param counters: the caller's counters to save with each checkpoint (called at each save).
    :param on_saved: called with the folder and the counters after each save.
    :param save_at_end: take a checkpoint that falls due on the last step at the end of training (no rollout
        starts after it).
    :param verbose: 1 prints a line per checkpoint.
    """

    def __init__(
        self,
        directory: str | Path,
        save_freq: int = 0,
        counters: Callable[[], dict[str, Any]] | None = None,
        on_saved: Callable[[Path, dict[str, Any]], None] | None = None,
        save_at_end: bool = True,
        verbose: int = 0,
    ) -> None:
        super().__init__(verbose)
        self.directory, self.save_freq = Path(directory), save_freq
        self.counters, self.on_saved, self.save_at_end = counters, on_saved, save_at_end
        self.stopping = False  # a stop was asked for
        self.stopped = False  # the last checkpoint is written; learn() ends at the next step
        self._due = False
        self._saved_at = 0

    def _on_training_start(self) -> None:
        self._saved_at = self.num_timesteps

    def stop(self) -> None:
        """Save at the next consistent moment, then end training."""
        self.stopping = True

    def is_due(self) -> bool:
        """Whether a checkpoint is due after this step (override for other schedules)."""
        return self.save_freq > 0 and self.num_timesteps // self.save_freq > self._saved_at // self.save_freq

    def _on_step(self) -> bool:
        if self.stopped:
            return False
        if self.is_due():
            self._due = True
        if self.stopping and not isinstance(self.model, OffPolicyAlgorithm):
            self._save()
            self.stopped = True
            return False
        return True

    def _on_rollout_start(self) -> None:
        if self._due or self.stopping:
            self._save()
            self._due = False
            self.stopped = self.stopping

    def _on_training_end(self) -> None:
        # the last step's transition is stored and trained on by now; no rollout starts after it
        if self._due and self.save_at_end and not self.stopped:
            self._save()
            self._due = False

    def _save(self) -> None:
        self._saved_at = self.model.num_timesteps
        counters = self.counters() if self.counters is not None else {}
        save_checkpoint(self.model, self.directory, counters)
        if self.verbose:
            print(f"checkpoint at {self.model.num_timesteps} timesteps: {self.directory}")
        if self.on_saved is not None:
            self.on_saved(self.directory, counters)


@contextlib.contextmanager
def stop_on_sigint(callback: CheckpointCallback) -> Iterator[None]:
    """Within the block, a first SIGINT (Ctrl-C) asks ``callback`` to save and stop; a second one interrupts at once.

    :param callback: the training's checkpoint callback.
    """

    def handler(signum: int, frame: Any) -> None:
        print("\ninterrupted: saving a checkpoint at the next step, then stopping (Ctrl-C again to abort)", flush=True)
        callback.stop()
        signal.signal(signal.SIGINT, previous)

    previous = signal.signal(signal.SIGINT, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


__all__ = [
    "CheckpointCallback",
    "CheckpointError",
    "checkpoint_folder",
    "hold_updates_until_filled",
    "load_checkpoint",
    "load_checkpoint_counters",
    "load_trained_agent",
    "save_checkpoint",
    "stop_on_sigint",
]
