"""The double-diffusive multi-agent environment, made PettingZoo's way: ``ddc_marl_v0.parallel_env(**kwargs)``.

The environment of :mod:`sb3_convection.envs.rbc_marl_v0` on the task of
:data:`~sb3_convection.envs.task.DDC_TASK` (paper, section 7): eight agents, one per bottom-wall segment,
each observing its three-segment patch of ``T``, ``u``, ``v``, ``S`` and the previous actions, rewarded
``m [(1 - beta) Nu + beta Nu_loc - n_shift]`` (Nu maximised).
"""

from __future__ import annotations

from typing import Any

from pettingzoo.utils.conversions import parallel_to_aec
from pettingzoo.utils.env import AECEnv

from sb3_convection.envs import rbc_marl_v0
from sb3_convection.envs.marl import RBCMarlEnv
from sb3_convection.envs.task import DDC_TASK


def parallel_env(render_mode: str | None = None, **task_kwargs: Any) -> RBCMarlEnv:
    """The ``ParallelEnv`` with the paper's double-diffusive defaults, ``task_kwargs`` over them."""
    return rbc_marl_v0.parallel_env(render_mode=render_mode, **{**DDC_TASK, **task_kwargs})


def env(render_mode: str | None = None, **task_kwargs: Any) -> AECEnv:
    """The same environment through PettingZoo's AEC interface (agents act in turn within a step)."""
    return parallel_to_aec(parallel_env(render_mode=render_mode, **task_kwargs))
