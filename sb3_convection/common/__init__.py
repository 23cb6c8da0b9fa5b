"""SB3 pieces shared by the algorithms."""

from sb3_convection.common.buffers import AgentBlockReplayBuffer, AgentBlockSequenceReplayBuffer, SequenceReplayBuffer
from sb3_convection.common.supersuit import SuperSuitVecEnv, TerminalStateWrapper, make_supersuit_vec_env
from sb3_convection.common.torch_layers import LocalPatchExtractor

__all__ = [
    "AgentBlockReplayBuffer",
    "AgentBlockSequenceReplayBuffer",
    "LocalPatchExtractor",
    "SequenceReplayBuffer",
    "SuperSuitVecEnv",
    "TerminalStateWrapper",
    "make_supersuit_vec_env",
]
