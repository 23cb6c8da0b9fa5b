"""Convection-control environments: actuation, Gymnasium, batched SB3 VecEnvs, PettingZoo, controllers.

Importing :mod:`sb3_convection` registers ``sb3_convection/RBC-v0`` (the paper's task) and
``sb3_convection/RBCSmall-v0`` (the same task on a 48x32 grid, 50 actions per episode, for tests and demos),
and their double-diffusive counterparts ``sb3_convection/DDC-v0`` (paper, section 7: :data:`DDC_TASK`) and
``sb3_convection/DDCSmall-v0`` (32x128, 50 actions: :data:`DDC_SMALL_TASK`). The multi-agent environments
are ``rbc_marl_v0`` and ``ddc_marl_v0`` (PettingZoo) and :func:`make_marl_vec_env` (``**DDC_TASK`` for the
double-diffusive one).
"""

from sb3_convection.envs import ddc_marl_v0, rbc_marl_v0
from sb3_convection.envs.actuation import WallActuation, constrain_actions
from sb3_convection.envs.batch import ConvectionBatch
from sb3_convection.envs.controllers import (
    PDController,
    RandomController,
    SinusoidalController,
    ZeroController,
    evaluate_controller,
    evaluate_multi_agent,
)
from sb3_convection.envs.marl import MultiAgentConvectionVecEnv, RBCMarlEnv, make_marl_vec_env
from sb3_convection.envs.rbc_env import RBCEnv
from sb3_convection.envs.task import DDC_SMALL_TASK, DDC_TASK, ConvectionTask
from sb3_convection.envs.vec_env import ConvectionVecEnv, make_convection_vec_env

SMALL_GRID: dict = {"nx": 48, "ny": 32, "episode_length": 50}

__all__ = [
    "DDC_SMALL_TASK",
    "DDC_TASK",
    "SMALL_GRID",
    "ConvectionBatch",
    "ConvectionTask",
    "ConvectionVecEnv",
    "MultiAgentConvectionVecEnv",
    "PDController",
    "RBCEnv",
    "RBCMarlEnv",
    "RandomController",
    "SinusoidalController",
    "WallActuation",
    "ZeroController",
    "constrain_actions",
    "ddc_marl_v0",
    "evaluate_controller",
    "evaluate_multi_agent",
    "make_convection_vec_env",
    "make_marl_vec_env",
    "rbc_marl_v0",
]
