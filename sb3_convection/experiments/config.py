"""Configs in RL-zoo style: the algorithm table, loading and validating a section, the constructor arguments it gives."""

from __future__ import annotations

import argparse
import ast
import contextlib
import importlib
import importlib.resources
import importlib.util
import inspect
import os
import re
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import gymnasium as gym

import numpy as np
import torch
import yaml
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.noise import ActionNoise, NormalActionNoise, OrnsteinUhlenbeckActionNoise
from stable_baselines3.common.utils import LinearSchedule
from stable_baselines3.common.vec_env import VecEnv
from torch import nn

from sb3_convection.common.noise import DecayingNormalActionNoise
from sb3_convection.common.torch_layers import ConvEncoder, FlowCnnExtractor
from sb3_convection.experiments.checkpoints import CheckpointError
from sb3_convection.experiments.env_factory import agents_per_flow, episode_length

# name -> "module:class", imported on first use so that an algorithm's dependencies load only when it runs
ALGORITHMS: dict[str, str] = {
    "conv_td3": "sb3_convection.conv_td3:ConvTD3",
    "td3": "stable_baselines3:TD3",
    "sac": "stable_baselines3:SAC",
    "ppo": "stable_baselines3:PPO",
    "recurrent_ppo": "sb3_contrib:RecurrentPPO",
    "maddpg": "sb3_convection.maddpg:MADDPG",
}

# keys of a config section that the trainer consumes itself rather than passing to the algorithm
NOISE_KEYS = ("noise_type", "noise_std", "noise_std_final", "noise_decay_episodes")
TRAINER_KEYS = ("n_timesteps", "n_envs", "env_kwargs", "frame_stack", *NOISE_KEYS)
# constructor arguments that come from the command line, never from a config
COMMAND_LINE_KEYS = ("env", "seed", "verbose", "device", "tensorboard_log", "_init_setup_model")
SCHEDULE_KEYS = ("learning_rate", "clip_range", "clip_range_vf")
EVALUATED_KEYS = ("policy_kwargs", "replay_buffer_class", "replay_buffer_kwargs")
NOISE_TYPES = ("normal", "ornstein-uhlenbeck", "decaying-normal")
# what strings of Python in a config may use: the names rl-zoo3 offers that mean the same thing here, and
# this package's extractors for the stock algorithms (rl-zoo3's own trainer, under --zoo, knows only its names)
EVAL_NAMESPACE = {"nn": nn, "th": torch, "np": np, "FlowCnnExtractor": FlowCnnExtractor, "ConvEncoder": ConvEncoder}
# the kinds of the trainer's own keys (the constructors' come from their signatures)
TRAINER_KINDS: dict[str, tuple[str, ...]] = {
    "n_timesteps": ("integer",),
    "n_envs": ("integer",),
    "env_kwargs": ("dict",),
    "frame_stack": ("integer",),
    "noise_type": ("string",),
    "noise_std": ("number",),
    "noise_std_final": ("number",),
    "noise_decay_episodes": ("integer",),
}
KIND_NAMES = {
    "integer": "an integer",
    "number": "a number",
    "bool": "true or false",
    "string": "a string",
    "None": "null",
    "sequence": "a list",
    "dict": "a mapping",
    "callable": "a schedule (lin_<start>)",
    "class": "a class",
}
# ranges of the keys that have one: key -> (test, what it means); checked after the types
RANGES: dict[str, tuple[Any, str]] = {
    "n_timesteps": (lambda v: v >= 1, ">= 1"),
    "n_envs": (lambda v: v >= 1, ">= 1"),
    "frame_stack": (lambda v: v >= 1, ">= 1"),
    "buffer_size": (lambda v: v >= 1, ">= 1"),
    "batch_size": (lambda v: v >= 1, ">= 1"),
    "learning_starts": (lambda v: v >= 0, ">= 0"),
    "learning_rate": (lambda v: v > 0, "> 0"),
    "gamma": (lambda v: 0 <= v <= 1, "in [0, 1]"),
    "tau": (lambda v: 0 < v <= 1, "in (0, 1]"),
    "gae_lambda": (lambda v: 0 <= v <= 1, "in [0, 1]"),
    "gradient_steps": (lambda v: v >= 1 or v == -1, ">= 1, or -1 (as many as steps collected)"),
    "train_freq": (lambda v: v >= 1, ">= 1"),
    "n_steps": (lambda v: v >= 1, ">= 1"),
    "n_epochs": (lambda v: v >= 1, ">= 1"),
    "policy_delay": (lambda v: v >= 1, ">= 1"),
    "target_policy_noise": (lambda v: v >= 0, ">= 0"),
    "target_noise_clip": (lambda v: v >= 0, ">= 0"),
    "max_grad_norm": (lambda v: v > 0, "> 0"),
    "sequence_length": (lambda v: v >= 1, ">= 1"),
    "burn_in": (lambda v: v >= 0, ">= 0"),
    "clip_range": (lambda v: v > 0, "> 0"),
    "noise_std": (lambda v: v >= 0, ">= 0"),
    "noise_std_final": (lambda v: v >= 0, ">= 0"),
    "noise_decay_episodes": (lambda v: v >= 1, ">= 1"),
    **{key: (lambda v: v >= 0, ">= 0") for key in ("zero_mean_coef", "spatial_smoothness_coef", "temporal_smoothness_coef")},
    "energy_coef": (lambda v: v >= 0, ">= 0"),
    "vf_coef": (lambda v: v >= 0, ">= 0"),
}


# what a user's mistake raises: a command line prints these as one line, a fault (anything else) as a traceback
USER_ERRORS = (ValueError, TypeError, KeyError, OSError, CheckpointError, gym.error.Error)


@contextlib.contextmanager
def user_errors(debug: bool = False) -> Iterator[None]:
    """Within the block, a :data:`USER_ERRORS` exception prints ``error: <message>`` and exits with status 2, as
    argparse does; ``debug`` lets it through with its traceback.

    :param debug: the command line's ``--debug``.
    """
    try:
        yield
    except USER_ERRORS as error:
        if debug:
            raise
        message = error.args[0] if isinstance(error, KeyError) and error.args else error
        print(f"error: {message}", file=sys.stderr)
        raise SystemExit(2) from None


def plain_text(docstring: str) -> str:
    """A reST docstring as ``--help`` shows it: roles and literals without their markup.

    :param docstring: e.g. a module's ``__doc__``.
    """
    text = re.sub(r":[a-z]+:`~?(?:[\w.]+\.)?([^`<]+?)`", r"\1", docstring)
    return text.replace("``", "")


def shipped_config(name: str) -> Path:
    """The config file ``name`` shipped with the package (``sb3_convection/zoo_configs/<name>``).

    :param name: e.g. ``"conv_td3.yml"`` or ``"studies/rbc_cpu.yml"``.
    """
    return Path(str(importlib.resources.files("sb3_convection") / "zoo_configs" / name))


def resolve_config(path_or_name: str | Path) -> Path:
    """A config file: ``path_or_name`` if it is a file, else the shipped config of that name.

    :param path_or_name: a path, or the name of a shipped config (``"maddpg.yml"``).
    """
    path = Path(path_or_name)
    if path.is_file():
        return path
    shipped = shipped_config(str(path_or_name))
    if shipped.is_file():
        return shipped
    raise FileNotFoundError(f"no config file {path_or_name} (neither a path nor a config shipped in {shipped.parent})")


def algorithm_class(name: str) -> type[BaseAlgorithm]:
    """The algorithm class registered under ``name`` in :data:`ALGORITHMS`.

    :param name: e.g. ``"conv_td3"``.
    """
    if name not in ALGORITHMS:
        raise ValueError(f"unknown algorithm {name!r}; known: {sorted(ALGORITHMS)}")
    module, cls = ALGORITHMS[name].split(":")
    return getattr(importlib.import_module(module), cls)


def parse_value(text: str) -> Any:
    """A command-line value: a Python literal when it is one (``0.01``, ``[64, 64]``, ``False``), else the text."""
    try:
        return ast.literal_eval(text)
    except (ValueError, SyntaxError):
        return text


class StoreDict(argparse.Action):
    """``key:value`` arguments into a dict, values read by :func:`parse_value`."""

    def __call__(
        self, parser: argparse.ArgumentParser, namespace: argparse.Namespace, values: Any, option_string: str | None = None
    ) -> None:
        items = {}
        for item in values:
            key, sep, value = item.partition(":")
            if not sep:
                parser.error(f"{option_string} expects key:value, got {item!r}")
            items[key] = parse_value(value)
        setattr(namespace, self.dest, items)


def load_hyperparameters(
    algo: str, env_id: str, config_file: str | Path, overrides: dict[str, Any] | None = None
) -> dict[str, Any]:
    """The section ``env_id`` of ``config_file``, updated with ``overrides`` and validated for ``algo``.

    :param algo: a name in :data:`ALGORITHMS`.
    :param env_id: the section to read.
    :param config_file: a YAML file with one section per environment id.
    :param overrides: keys replacing those of the section (the command line's ``-params``).
    :return: the hyperparameters as written (strings not yet evaluated).
    """
    with open(config_file) as file:
        sections = yaml.safe_load(file)
    if not isinstance(sections, dict) or env_id not in sections:
        found = sorted(sections) if isinstance(sections, dict) else []
        raise ValueError(f"no section {env_id!r} in {config_file}; sections: {found}")
    hyperparams = {**sections[env_id], **(overrides or {})}
    validate_hyperparameters(algo, hyperparams, where=f"section {env_id!r} of {config_file}")
    return hyperparams


def validate_hyperparameters(algo: str, hyperparams: dict[str, Any], where: str = "the hyperparameters") -> None:
    """Raise a ``ValueError`` naming every key ``algo`` cannot take, a value of the wrong type or range, and
    inconsistent noise keys.

    Types are those of the constructor's signature (a float that is a whole number passes for an integer, as
    YAML's ``!!float 1e5`` is written in rl-zoo3's configs) and of :data:`TRAINER_KINDS`; ranges those of
    :data:`RANGES`.

    :param algo: a name in :data:`ALGORITHMS`.
    :param hyperparams: a config section.
    :param where: where the section comes from, for the messages.
    """
    cls = algorithm_class(algo)
    parameters = set(inspect.signature(cls.__init__).parameters) - {"self"}
    reserved = sorted(set(hyperparams) & set(COMMAND_LINE_KEYS))
    if reserved:
        raise ValueError(f"{reserved} in {where} are set by the command line, not by a config")
    if "action_noise" in hyperparams:
        raise ValueError(f"action_noise in {where}: give noise_type and noise_std instead")
    unknown = sorted(set(hyperparams) - parameters - set(TRAINER_KEYS))
    if unknown:
        valid = sorted((parameters - set(COMMAND_LINE_KEYS) - {"action_noise"}) | set(TRAINER_KEYS))
        raise ValueError(f"unknown hyperparameter(s) {unknown} for {algo} ({cls.__name__}) in {where}; valid keys: {valid}")
    for key in ("policy", "n_timesteps"):
        if key not in hyperparams:
            raise ValueError(f"{key} is missing from {where}")
    policy = hyperparams["policy"]
    if isinstance(policy, str) and "." not in policy and policy not in cls.policy_aliases:
        raise ValueError(f"unknown policy {policy!r} for {algo} in {where}; aliases: {sorted(cls.policy_aliases)}")
    constructor_arguments(algo, hyperparams, where)  # converts and checks every value
    _validate_noise(algo, hyperparams, parameters, where)


def _split_union(text: str) -> list[str]:
    """The alternatives of an annotation ``A | B[C, D] | None``, split at the top level only."""
    parts, depth, current = [], 0, ""
    for char in text:
        depth += (char == "[") - (char == "]")
        if char == "|" and depth == 0:
            parts.append(current.strip())
            current = ""
        else:
            current += char
    return [*parts, current.strip()]


ANNOTATION_KINDS = {
    "int": "integer",
    "float": "number",
    "bool": "bool",
    "str": "string",
    "None": "None",
    "NoneType": "None",
    "tuple": "sequence",
    "list": "sequence",
    "dict": "dict",
    "Schedule": "callable",
    "Callable": "callable",
    "type": "class",
}


def annotation_kinds(annotation: Any) -> tuple[str, ...] | None:
    """The kinds of value (:data:`KIND_NAMES`) an annotation admits, or ``None`` when it is not checked here.

    Works on the annotation as text, so that the postponed annotations of ``from __future__ import
    annotations`` need not be resolved (their names are often imported for type checking only).

    :param annotation: an annotation or its text (``"int | tuple[int, str]"``).
    """
    if annotation is inspect.Parameter.empty:
        return None
    text = annotation if isinstance(annotation, str) else getattr(annotation, "__name__", None) or str(annotation)
    if text.startswith("Optional["):
        text = text[len("Optional[") : -1] + " | None"
    kinds = []
    for part in _split_union(text.removeprefix("typing.")):
        head = part.split("[", 1)[0].rsplit(".", 1)[-1]
        if head not in ANNOTATION_KINDS:
            return None  # a class of its own (ActionNoise, torch.device, ...): left to the constructor
        kinds.append(ANNOTATION_KINDS[head])
    return tuple(kinds)


def check_value(key: str, value: Any, kinds: tuple[str, ...], where: str) -> Any:
    """``value`` if it is of one of ``kinds`` (a whole float becomes an int), else a ``ValueError`` naming all three.

    :param key: the key, for the message.
    :param value: the value.
    :param kinds: names of :data:`KIND_NAMES`.
    :param where: where the value comes from, for the message.
    """
    for kind in kinds:
        if kind == "integer" and isinstance(value, float) and value.is_integer():
            return int(value)
        if _is_kind(value, kind):
            return value
    expected = " or ".join(KIND_NAMES[kind] for kind in kinds)
    raise ValueError(f"{key} in {where} must be {expected}, got {value!r} ({type(value).__name__})")


def _is_kind(value: Any, kind: str) -> bool:
    number = isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, (bool, np.bool_))
    return {
        "integer": isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_)),
        "number": number and bool(np.isfinite(value)),
        "bool": isinstance(value, (bool, np.bool_)),
        "string": isinstance(value, str),
        "None": value is None,
        "sequence": isinstance(value, (list, tuple)),
        "dict": isinstance(value, dict),
        "callable": callable(value) and not isinstance(value, type),
        "class": isinstance(value, type),
    }[kind]


def _check_range(key: str, value: Any, where: str) -> None:
    if key not in RANGES or isinstance(value, (str, bool)) or not isinstance(value, (int, float)):
        return
    test, meaning = RANGES[key]
    if not test(value):
        raise ValueError(f"{key} in {where} must be {meaning}, got {value!r}")


def constructor_arguments(algo: str, hyperparams: dict[str, Any], where: str = "the hyperparameters") -> dict[str, Any]:
    """A config section's values as the constructor and the trainer take them, each checked for type and range.

    Schedules ``lin_<start>`` become functions, strings of Python (:data:`EVALUATED_KEYS`) are evaluated,
    a dotted ``policy`` is imported, ``train_freq: [n, "episode"]`` becomes a tuple and whole floats of
    integer keys become ints. The noise keys stay as they are (:func:`action_noise` reads them).

    :param algo: a name in :data:`ALGORITHMS`.
    :param hyperparams: a config section (left unchanged).
    :param where: where the section comes from, for the messages.
    :return: the section, converted.
    """
    signature = inspect.signature(algorithm_class(algo).__init__).parameters
    converted = {}
    for key, value in hyperparams.items():
        if key in SCHEDULE_KEYS:
            value = _schedule(key, value, where)
        elif key in EVALUATED_KEYS and isinstance(value, str):
            try:
                value = eval(value, dict(EVAL_NAMESPACE))  # configs are trusted code, as in rl-zoo3
            except Exception as error:
                raise ValueError(
                    f"{key} in {where}: {value!r} cannot be evaluated ({type(error).__name__}: {error})"
                ) from None
        elif key == "train_freq" and isinstance(value, list):
            value = tuple(value)
        elif key == "policy" and isinstance(value, str) and "." in value:
            module, _, name = value.rpartition(".")
            try:
                value = getattr(importlib.import_module(module), name)
            except (ImportError, AttributeError) as error:
                raise ValueError(f"policy in {where}: {value!r} cannot be imported ({error})") from None
        kinds = TRAINER_KINDS.get(key) or annotation_kinds(signature[key].annotation if key in signature else None)
        if kinds is not None:
            value = check_value(key, value, kinds, where)
        _check_range(key, value, where)
        converted[key] = value
    if isinstance(converted.get("train_freq"), tuple):
        frequency = converted["train_freq"]
        if len(frequency) != 2 or not _is_kind(frequency[0], "integer") or frequency[1] not in ("step", "episode"):
            raise ValueError(f"train_freq in {where} must be an integer or [n, 'step' | 'episode'], got {list(frequency)}")
        _check_range("train_freq", frequency[0], where)
    window = converted.get("sequence_length", getattr(signature.get("sequence_length"), "default", None))
    if "burn_in" in converted and window is not None and converted["burn_in"] >= window:
        raise ValueError(f"burn_in in {where} must be smaller than sequence_length, got {converted['burn_in']}")
    return converted


def _validate_noise(algo: str, hyperparams: dict[str, Any], parameters: set[str], where: str) -> None:
    noise_type = hyperparams.get("noise_type")
    if noise_type is None:
        given = [key for key in NOISE_KEYS if key in hyperparams and key != "noise_type"]
        if given:
            raise ValueError(f"{given} in {where} without a noise_type")
        return
    if "action_noise" not in parameters:
        raise ValueError(f"noise_type in {where}, but {algo} takes no action noise")
    if noise_type not in NOISE_TYPES:
        raise ValueError(f"unknown noise_type {noise_type!r} in {where}; known: {list(NOISE_TYPES)}")
    if "noise_std" not in hyperparams:
        raise ValueError(f"noise_type {noise_type!r} in {where} needs a noise_std")
    if noise_type != "decaying-normal":
        extra = [key for key in ("noise_std_final", "noise_decay_episodes") if key in hyperparams]
        if extra:
            raise ValueError(f"{extra} in {where} apply only to noise_type 'decaying-normal', not {noise_type!r}")


def action_noise(hyperparams: dict[str, Any], env: VecEnv) -> ActionNoise | None:
    """The exploration noise a (validated) config section describes, or ``None``.

    :param hyperparams: a config section.
    :param env: the training VecEnv (its action space, and its episode length for ``decaying-normal``).

    ``decaying-normal`` counts samples over all VecEnv rows (:class:`DecayingNormalActionNoise`), and the
    ``N`` rows of a multi-agent flow draw ``N`` per step, so an episode of a flow is ``N`` times its length.
    """
    noise_type = hyperparams.get("noise_type")
    if noise_type is None:
        return None
    n_actions = env.action_space.shape[0]
    sigma = float(hyperparams["noise_std"])
    if noise_type == "decaying-normal":
        options = {"noise_std_final": "sigma_end", "noise_decay_episodes": "decay_episodes"}
        decay = {name: hyperparams[key] for key, name in options.items() if key in hyperparams}
        samples_per_episode = episode_length(env) * agents_per_flow(env)
        return DecayingNormalActionNoise(np.zeros(n_actions), sigma_start=sigma, episode_length=samples_per_episode, **decay)
    noise_class = NormalActionNoise if noise_type == "normal" else OrnsteinUhlenbeckActionNoise
    return noise_class(mean=np.zeros(n_actions), sigma=sigma * np.ones(n_actions))


def _schedule(key: str, value: Any, where: str) -> Any:
    if not isinstance(value, str):
        return value
    match = re.fullmatch(r"lin_([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)", value)
    if match is None:
        raise ValueError(
            f"{key} in {where}: {value!r} is neither a number nor lin_<start> (in YAML write 1e-3 as !!float 1e-3)"
        )
    _check_range(key, float(match.group(1)), where)
    return LinearSchedule(float(match.group(1)), 0.0, 1.0)


def model_kwargs(algo: str, hyperparams: dict[str, Any], env: VecEnv) -> dict[str, Any]:
    """The constructor arguments of ``algo`` from a validated config section.

    :param algo: a name in :data:`ALGORITHMS`.
    :param hyperparams: the section (left unchanged).
    :param env: the training VecEnv, for the action noise.
    """
    converted = constructor_arguments(algo, hyperparams)
    kwargs = {key: value for key, value in converted.items() if key not in TRAINER_KEYS}
    noise = action_noise(converted, env)
    if noise is not None:
        kwargs["action_noise"] = noise
    return kwargs


def available_memory() -> int:
    """Bytes of memory available to a new allocation: psutil's figure (free memory and reclaimable cache).

    Where psutil is missing, Linux's ``MemAvailable`` (the same figure), else the free pages alone.
    """
    try:
        import psutil
    except ImportError:
        meminfo = Path("/proc/meminfo")
        match = re.search(r"^MemAvailable:\s+(\d+) kB", meminfo.read_text(), re.MULTILINE) if meminfo.is_file() else None
        if match is not None:
            return int(match.group(1)) * 1024
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    return int(psutil.virtual_memory().available)


def replay_buffer_bytes(algo: str, hyperparams: dict[str, Any], env: VecEnv) -> int:
    """Bytes of the replay buffer a config section gives ``algo`` on ``env`` (0 for an on-policy algorithm).

    Counts what SB3's ``ReplayBuffer`` stores per transition: the observation and the next one (one copy
    with ``optimize_memory_usage``), the action, the reward, the done and time-out flags.

    :param algo: a name in :data:`ALGORITHMS`.
    :param hyperparams: a validated config section.
    :param env: the training VecEnv.
    """
    parameters = inspect.signature(algorithm_class(algo).__init__).parameters
    if "buffer_size" not in parameters:
        return 0
    rows = int(hyperparams.get("buffer_size", parameters["buffer_size"].default))
    observation = int(np.prod(env.observation_space.shape)) * env.observation_space.dtype.itemsize
    copies = 1 if hyperparams.get("optimize_memory_usage", False) else 2
    action = int(np.prod(env.action_space.shape)) * env.action_space.dtype.itemsize
    return rows * (copies * observation + action + 3 * 4)


def check_replay_buffer_memory(algo: str, hyperparams: dict[str, Any], env: VecEnv) -> None:
    """A ``ValueError`` when the replay buffer would not fit in the memory available, before it is allocated.

    NumPy allocates the buffer lazily, so SB3 would only fail (or swap) hours later, once it fills up.

    :param algo: a name in :data:`ALGORITHMS`.
    :param hyperparams: a validated config section.
    :param env: the training VecEnv.
    """
    needed, available = replay_buffer_bytes(algo, hyperparams, env), available_memory()
    if needed > available:
        rows = hyperparams.get("buffer_size", "the default")
        raise ValueError(
            f"the replay buffer of buffer_size={rows} needs {needed / 1e9:.1f} GB, more than the {available / 1e9:.1f} GB "
            "of memory available: give a smaller buffer_size (-params buffer_size:N)"
        )


def build_model(algo: str, hyperparams: dict[str, Any], env: VecEnv, **kwargs: Any) -> BaseAlgorithm:
    """The model a validated config section describes, on ``env``.

    :param algo: a name in :data:`ALGORITHMS`.
    :param hyperparams: the section.
    :param env: the training VecEnv.
    :param kwargs: the command line's constructor arguments (``seed``, ``device``, ``verbose``, ``tensorboard_log``).
    """
    return algorithm_class(algo)(env=env, **model_kwargs(algo, hyperparams, env), **kwargs)
