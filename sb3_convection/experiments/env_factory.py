"""The training environments: one batched solver VecEnv for the convection ids, SB3's ``make_vec_env`` for others."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import gymnasium as gym
from gymnasium.envs.registration import EnvSpec
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import VecEnv, VecFrameStack, VecMonitor

from sb3_convection.envs import (
    DDC_SMALL_TASK,
    DDC_TASK,
    SMALL_GRID,
    evaluate_controller,
    make_convection_vec_env,
    make_marl_vec_env,
)
from sb3_convection.envs.controllers import evaluate_multi_agent
from sb3_convection.envs.vec_env import is_convection_env_id
from sb3_convection.envs.marl import MULTI_AGENT_DEFAULTS
from sb3_convection.envs.task import ConvectionTask

# command-line names of the multi-agent VecEnv (make_marl_vec_env): id -> task keywords under env_kwargs
MULTI_AGENT_ENVS: dict[str, dict[str, Any]] = {
    "sb3_convection/RBCMarl-v0": {},  # the paper's task: 96x64, 10 agents, 200 actions
    "sb3_convection/RBCMarlSmall-v0": SMALL_GRID,  # 48x32, 50 actions
    "sb3_convection/DDCMarl-v0": DDC_TASK,  # the paper's double-diffusive task: 128x512, 8 agents, Nu maximised
    "sb3_convection/DDCMarlSmall-v0": DDC_SMALL_TASK,  # 32x128, 50 actions
}


def is_convection_env(env_id: str) -> bool:
    """Whether ``env_id`` is a single-agent convection environment, built as one batched solver VecEnv."""
    return env_id not in MULTI_AGENT_ENVS and is_convection_env_id(env_id)  # those are not in Gymnasium's registry


def check_env_kwargs(env_id: str, env_kwargs: dict[str, Any]) -> ConvectionTask | None:
    """Raise the ``ValueError`` a convection environment would, before any environment is built.

    Unknown ids raise Gymnasium's ``NameNotFound``; the keywords of other Gymnasium environments are left
    to them.

    :param env_id: a registered Gymnasium id, or a multi-agent id of :data:`MULTI_AGENT_ENVS`.
    :param env_kwargs: keyword arguments of the environment.
    :return: the task of a convection environment, ``None`` for another environment.
    """
    if env_id in MULTI_AGENT_ENVS:
        return ConvectionTask.from_kwargs({**MULTI_AGENT_DEFAULTS, **MULTI_AGENT_ENVS[env_id]}, **env_kwargs)
    if is_convection_env(env_id):
        return ConvectionTask.from_kwargs(gym.spec(env_id).kwargs, **env_kwargs)
    return None


def make_env(
    env_id: str,
    n_envs: int,
    seed: int | None,
    env_kwargs: dict[str, Any],
    monitor_dir: Path | None = None,
    frame_stack: int | None = None,
) -> VecEnv:
    """A monitored VecEnv of ``env_id``: one solver batch for a convection environment, else SB3's ``make_vec_env``.

    :param env_id: a registered Gymnasium id, or a multi-agent id of :data:`MULTI_AGENT_ENVS`.
    :param n_envs: environments (flows of a multi-agent id, each ``N`` rows).
    :param seed: seed of environment (flow) 0; environment ``i`` gets ``seed + i``.
    :param env_kwargs: keyword arguments of the environment.
    :param monitor_dir: folder of the monitor file(s); ``None`` writes none.
    :param frame_stack: stack this many observations with SB3's ``VecFrameStack`` (``None``: none).
    """
    directory = None if monitor_dir is None else str(monitor_dir)  # VecMonitor writes <dir>/monitor.csv
    convection = env_id in MULTI_AGENT_ENVS or is_convection_env(env_id)
    if convection:
        if env_id in MULTI_AGENT_ENVS:
            env = make_marl_vec_env(n_envs, seed=seed, monitor=False, **{**MULTI_AGENT_ENVS[env_id], **env_kwargs})
            env.spec = EnvSpec(env_id, entry_point=f"{type(env).__module__}:{type(env).__name__}")
        else:
            env = make_convection_vec_env(env_id, n_envs, seed=seed, monitor=False, **env_kwargs)
            env.spec = gym.spec(env_id)
        env = VecMonitor(env, filename=directory)  # its header names env.spec's id
    else:
        env = make_vec_env(env_id, n_envs, seed=seed, env_kwargs=env_kwargs, monitor_dir=directory)
    if frame_stack is None:
        return env
    # the flow observations are channels-first; SB3 guesses the layout of others, as rl-zoo3 lets it
    return VecFrameStack(env, frame_stack, channels_order="first" if convection else None)


def frame_stacked(env: gym.Env, n_frames: int) -> gym.Env:
    """``env`` with its last ``n_frames`` observations stacked along the channels, oldest first and zeros
    before the first, as SB3's ``VecFrameStack(channels_order="first")`` stacks them in training.

    :param env: a single-agent environment with ``(C, h, w)`` observations.
    :param n_frames: frames to stack.
    """
    channels, *rest = env.observation_space.shape
    stacked = gym.wrappers.FrameStackObservation(env, n_frames, padding_type="zero")
    return gym.wrappers.ReshapeObservation(stacked, (n_frames * channels, *rest))


def make_evaluation_env(env_id: str, env_kwargs: dict[str, Any], frame_stack: int | None = None) -> gym.Env | VecEnv:
    """The environment a controller is evaluated on: a Gymnasium env, or a one-flow multi-agent VecEnv.

    :param env_id: a registered Gymnasium id, or a multi-agent id of :data:`MULTI_AGENT_ENVS`.
    :param env_kwargs: keyword arguments of the environment.
    :param frame_stack: the frames the controller was trained on (``None``: one).
    """
    if env_id in MULTI_AGENT_ENVS:
        return make_env(env_id, 1, None, env_kwargs, frame_stack=frame_stack)
    env = gym.make(env_id, **env_kwargs)
    return env if frame_stack is None else frame_stacked(env, frame_stack)


def evaluate_on(
    env_id: str, controller: Any, env_kwargs: dict[str, Any], frame_stack: int | None = None, **episodes: Any
) -> dict[str, Any]:
    """Episodes of ``controller`` (a model or a classical controller) on :func:`make_evaluation_env`'s environment.

    :param env_id: as :func:`make_evaluation_env`.
    :param controller: anything with SB3's ``predict``.
    :param env_kwargs: keyword arguments of the environment.
    :param frame_stack: as :func:`make_evaluation_env`.
    :param episodes: ``n_episodes``, ``seed``, ``deterministic`` of
        :func:`~sb3_convection.envs.evaluate_controller` (or its multi-agent twin).
    :return: their metrics.
    """
    env = make_evaluation_env(env_id, env_kwargs, frame_stack)
    evaluate = evaluate_multi_agent if env_id in MULTI_AGENT_ENVS else evaluate_controller
    try:
        return evaluate(env, controller, **episodes)
    finally:
        env.close()


def episode_length(env: VecEnv) -> int:
    """Steps per episode of the environments of ``env`` (their time limit).

    :param env: a convection VecEnv, or one of Gymnasium environments with a time limit.
    """
    task = getattr(env.unwrapped, "task", None)
    if task is not None:
        return task.episode_length
    spec = env.get_attr("spec", [0])[0]
    if spec is None or spec.max_episode_steps is None:
        raise ValueError("noise_type 'decaying-normal' needs episodes of a fixed length (a time limit)")
    return spec.max_episode_steps


def agents_per_flow(env: VecEnv) -> int:
    """VecEnv rows per simulated flow: ``N`` for a multi-agent VecEnv (one row per agent), else 1."""
    return int(getattr(env.unwrapped, "n_agents", 1))


def task_of(env_id: str, env_kwargs: dict[str, Any]) -> ConvectionTask:
    """The task of a convection environment id with keywords (its grid, segments, cap), without building the env."""
    defaults = MULTI_AGENT_ENVS[env_id] if env_id in MULTI_AGENT_ENVS else gym.spec(env_id).kwargs
    return ConvectionTask.from_kwargs(None, **{**defaults, **env_kwargs, "compile": False})
