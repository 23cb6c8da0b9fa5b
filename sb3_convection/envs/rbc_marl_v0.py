"""The multi-agent environment, made PettingZoo's way: ``rbc_marl_v0.parallel_env(**kwargs)``."""

from __future__ import annotations

from typing import Any

from pettingzoo.utils.conversions import parallel_to_aec
from pettingzoo.utils.env import AECEnv

from sb3_convection.envs.marl import RBCMarlEnv


def parallel_env(render_mode: str | None = None, **task_kwargs: Any) -> RBCMarlEnv:
    """The ``ParallelEnv`` (:class:`~sb3_convection.envs.marl.RBCMarlEnv`) with the paper's defaults."""
    return RBCMarlEnv(render_mode=render_mode, **task_kwargs)


def env(render_mode: str | None = None, **task_kwargs: Any) -> AECEnv:
    """The same environment through PettingZoo's AEC interface (agents act in turn within a step)."""
    return parallel_to_aec(parallel_env(render_mode=render_mode, **task_kwargs))
