"""The recurrent machinery that ConvTD3 and MADDPG share: GRU policies, window helpers, recurrent collection."""

from sb3_convection.common.recurrent.policies import MlpRecurrentTD3Policy, RecurrentActor, RecurrentCritic, RecurrentTD3Policy

__all__ = ["MlpRecurrentTD3Policy", "RecurrentActor", "RecurrentCritic", "RecurrentTD3Policy"]
