"""Convection-control environments: actuation, Gymnasium, batched SB3 VecEnvs, PettingZoo, controllers.

Importing :mod:`sb3_convection` registers ``sb3_convection/RBC-v0`` (the paper's task) and
``sb3_convection/RBCSmall-v0`` (the same task on a 48x32 grid, 50 actions per episode, for tests and demos).
"""

from sb3_convection.envs import rbc_marl_v0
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
from sb3_convection.envs.task import ConvectionTask
from sb3_convection.envs.vec_env import ConvectionVecEnv, make_convection_vec_env

SMALL_GRID: dict = {"nx": 48, "ny": 32, "episode_length": 50}

__all__ = [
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
    "evaluate_controller",
    "evaluate_multi_agent",
    "make_convection_vec_env",
    "make_marl_vec_env",
    "rbc_marl_v0",
]
