"""Policies of :class:`~sb3_convection.conv_td3.ConvTD3`.

``CnnPolicy`` (paper's "TD3, no GRU", 441,066 actor parameters on ``sb3_convection/RBC-v0``): actor =
:class:`FlowCnnExtractor` (convolutions, ``Linear 256``, LayerNorm, LeakyReLU) then ``Linear(256, N)`` and tanh.
Critic (ours; the paper gives none): the same trunk with its own weights, the action concatenated to its
256 features, and twin heads ``[256, 256] -> 1`` with LeakyReLU (SB3's ``ContinuousCritic``). The critic
sees what the actor sees, and the action enters after the convolutions because it is a per-segment
vector, not a field.

``CnnGruPolicy`` (paper's "TD3 + GRU", 315,946 actor parameters) and ``MlpGruPolicy`` are the recurrent
policies of :mod:`sb3_convection.common.recurrent.policies`. ``MlpPolicy`` is SB3's TD3 ``MlpPolicy``.
"""

from __future__ import annotations

from typing import Any

import torch
from gymnasium import spaces
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from stable_baselines3.common.type_aliases import Schedule
from stable_baselines3.td3.policies import MlpPolicy, TD3Policy
from torch import nn

from sb3_convection.common.recurrent.policies import DEFAULT_NET_ARCH, MlpRecurrentTD3Policy, RecurrentTD3Policy
from sb3_convection.common.torch_layers import FlowCnnExtractor


class CnnPolicy(TD3Policy):
    """TD3 policy with the paper's convolutional actor (module docstring). Arguments as SB3's ``TD3Policy``."""

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Box,
        lr_schedule: Schedule,
        net_arch: list[int] | dict[str, list[int]] | None = None,
        activation_fn: type[nn.Module] = nn.LeakyReLU,
        features_extractor_class: type[BaseFeaturesExtractor] = FlowCnnExtractor,
        features_extractor_kwargs: dict[str, Any] | None = None,
        normalize_images: bool = False,
        optimizer_class: type[torch.optim.Optimizer] = torch.optim.Adam,
        optimizer_kwargs: dict[str, Any] | None = None,
        n_critics: int = 2,
        share_features_extractor: bool = False,
    ) -> None:
        super().__init__(
            observation_space,
            action_space,
            lr_schedule,
            DEFAULT_NET_ARCH if net_arch is None else net_arch,
            activation_fn,
            features_extractor_class,
            features_extractor_kwargs,
            normalize_images,
            optimizer_class,
            optimizer_kwargs,
            n_critics,
            share_features_extractor,
        )


CnnGruPolicy = RecurrentTD3Policy  # the paper's recurrent policy, on ConvEncoder features
MlpGruPolicy = MlpRecurrentTD3Policy

__all__ = ["CnnGruPolicy", "CnnPolicy", "MlpGruPolicy", "MlpPolicy", "RecurrentTD3Policy"]
