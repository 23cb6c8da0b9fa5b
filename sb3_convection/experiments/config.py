"""Configs in RL-zoo style: the algorithm table, loading and validating a section, the constructor arguments it gives."""

from __future__ import annotations

import argparse
import ast
import importlib
import importlib.resources
import importlib.util
import inspect
import re
from pathlib import Path
from typing import Any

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
    """Raise a ``ValueError`` naming every key ``algo`` cannot take, and on inconsistent noise keys.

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
    frame_stack = hyperparams.get("frame_stack")
    if frame_stack is not None and not (isinstance(frame_stack, int) and frame_stack >= 1):
        raise ValueError(f"frame_stack in {where} must be a positive integer, got {frame_stack!r}")
    _validate_noise(algo, hyperparams, parameters, where)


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


def _schedule(key: str, value: Any) -> Any:
    if not isinstance(value, str):
        return value
    match = re.fullmatch(r"lin_([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)", value)
    if match is None:
        raise ValueError(f"{key}: {value!r} is neither a number nor lin_<start> (in YAML write 1e-3 as !!float 1e-3)")
    return LinearSchedule(float(match.group(1)), 0.0, 1.0)


def model_kwargs(algo: str, hyperparams: dict[str, Any], env: VecEnv) -> dict[str, Any]:
    """The constructor arguments of ``algo`` from a validated config section.

    :param algo: a name in :data:`ALGORITHMS`.
    :param hyperparams: the section (left unchanged).
    :param env: the training VecEnv, for the action noise.
    """
    kwargs = {key: value for key, value in hyperparams.items() if key not in TRAINER_KEYS}
    for key in SCHEDULE_KEYS:
        if key in kwargs:
            kwargs[key] = _schedule(key, kwargs[key])
    if isinstance(kwargs.get("train_freq"), list):
        kwargs["train_freq"] = tuple(kwargs["train_freq"])
    for key in EVALUATED_KEYS:
        if isinstance(kwargs.get(key), str):
            kwargs[key] = eval(kwargs[key], dict(EVAL_NAMESPACE))  # configs are trusted code, as in rl-zoo3
    policy = kwargs["policy"]
    if isinstance(policy, str) and "." in policy:
        module, _, name = policy.rpartition(".")
        kwargs["policy"] = getattr(importlib.import_module(module), name)
    noise = action_noise(hyperparams, env)
    if noise is not None:
        kwargs["action_noise"] = noise
    return kwargs


def build_model(algo: str, hyperparams: dict[str, Any], env: VecEnv, **kwargs: Any) -> BaseAlgorithm:
    """The model a validated config section describes, on ``env``.

    :param algo: a name in :data:`ALGORITHMS`.
    :param hyperparams: the section.
    :param env: the training VecEnv.
    :param kwargs: the command line's constructor arguments (``seed``, ``device``, ``verbose``, ``tensorboard_log``).
    """
    return algorithm_class(algo)(env=env, **model_kwargs(algo, hyperparams, env), **kwargs)
