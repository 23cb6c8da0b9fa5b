"""Training checkpoints that lose nothing: the model, its replay buffer, the random states and the caller's counters.

A checkpoint is a folder written whole before it replaces the previous one, so that a process killed at any
moment leaves one complete checkpoint behind:

- ``model.zip``: SB3's save (weights, optimizers, step and update counters, the exploration noise with its
  schedule, e.g. :class:`~sb3_convection.common.noise.DecayingNormalActionNoise`'s sample count);
- ``replay_buffer.pkl``: the replay buffer of an off-policy algorithm (SB3's ``save_replay_buffer``);
- ``training_state.pkl``: the random states of Python, NumPy and torch and of the action space (warm-up
  actions), and a dict of the caller's own counters (episodes done, wall time, ...).

Restoring all of it and continuing with ``learn(..., reset_num_timesteps=False)`` repeats the run that was
not interrupted, as long as the checkpoint was taken at an episode boundary of every environment and the
environments' resets are deterministic (the convection environments' are, unless ``random_shift``): the
observation after a checkpoint is then a fresh reset's, which the resumed run computes again.
"""

from __future__ import annotations

import pickle
import random
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import torch
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.vec_env import VecEnv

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
    the start of that call.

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
        model.load_replay_buffer(folder / BUFFER_FILE)
    _restore_random_states(model, saved["random"])
    # SB3 resets the environments in learn() when it has no last observation; the saved one belongs to
    # environments that no longer exist
    model._last_obs = None
    return model, saved["counters"]


__all__ = ["CheckpointError", "checkpoint_folder", "load_checkpoint", "load_checkpoint_counters", "save_checkpoint"]
