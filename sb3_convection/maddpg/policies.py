"""Policies of :class:`~sb3_convection.maddpg.MADDPG`: one actor shared by all agents, a centralised critic.

Actors (the paper's, with the parameter counts of its Table 3), applied to each agent's local patch on its
own, so that an agent's action depends on nothing but its own observation (and, with the GRU, its own state):

* ``CnnPolicy`` ("MADDPG, no GRU", 54,609 parameters on ``rbc_marl_v0``'s 4 x 32 x 15 patches):
  :class:`~sb3_convection.common.torch_layers.LocalPatchExtractor` (two ``[Conv3x3 pad 1, GroupNorm, ReLU,
  MaxPool2]`` blocks, 16 and 32 channels, 768 features), ``Linear 64``, ReLU, ``Linear 1``, tanh. Four
  stacked frames (SB3's ``VecFrameStack``, 16 input channels) make 56,337 parameters and
  ``features_extractor_kwargs={"channels": (16, 48)}`` the "wide" actor, 81,537.
* ``CnnGruPolicy`` ("MADDPG + GRU", 79,569): the same extractor, ``Linear 64``, GRU(64), ``Linear 1``, tanh
  (:class:`~sb3_convection.common.recurrent.policies.RecurrentActor`); ``predict`` carries one state
  per agent row.
* ``MlpPolicy``: flattened vector observations and states (small synthetic tasks).

Centralised critic (ours; the paper specifies none), :class:`CentralisedCritic`: the flow's global state
(the full observation, ``state()``) goes through the paper's TD3 trunk
(:class:`~sb3_convection.common.torch_layers.FlowCnnExtractor`: four stride-2 convolutions, ``Linear 256``,
LayerNorm, LeakyReLU), which is known to read the full field (it is the single-agent actor's trunk), runs
once per block (not per agent) and, with stride-2 convolutions, costs about what one TD3 critic does at
the same batch; the joint action of the ``N`` agents is concatenated to its 256 features, and twin heads
``[256, 256]`` (ReLU) output ``N`` values, ``Q_j(s, a_1..a_N)`` for every agent ``j``: each agent's return
of its own reward (eq. 11 differs between agents by the local term). The action enters after the
convolutions because it is a vector of segments, not a field. The critic is feed-forward with either
actor: the global state holds the whole flow, so it needs no memory, and its input does not depend on
the actors' recurrent states.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from gymnasium import spaces
from stable_baselines3.common.policies import BaseModel
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor, FlattenExtractor, create_mlp
from stable_baselines3.common.type_aliases import Schedule
from stable_baselines3.td3.policies import TD3Policy
from torch import nn

from sb3_convection.common.torch_layers import FlowCnnExtractor, LocalPatchExtractor
from sb3_convection.common.recurrent.policies import RecurrentTD3Policy

Tensor = torch.Tensor

DEFAULT_NET_ARCH: dict[str, list[int]] = {"pi": [64], "qf": [256, 256]}


class CentralisedCritic(BaseModel):
    """Twin critics ``Q_j(s, a_1..a_N)`` of every agent ``j`` on the global state and the joint action.

    :param observation_space: the space of one flow's global state.
    :param n_agents: agents ``N`` (one action each).
    :param net_arch: hidden layers of each head.
    :param features_extractor: the network applied to the global state.
    :param features_dim: its output width.
    :param activation_fn: activation of the heads.
    :param normalize_images: divide uint8 images by 255 (flow fields are floats and are left alone).
    :param n_critics: number of heads.
    """

    def __init__(
        self,
        observation_space: spaces.Space,
        n_agents: int,
        net_arch: list[int],
        features_extractor: BaseFeaturesExtractor,
        features_dim: int,
        activation_fn: type[nn.Module] = nn.ReLU,
        normalize_images: bool = False,
        n_critics: int = 2,
    ) -> None:
        joint_action_space = spaces.Box(-1, 1, (n_agents,), dtype=np.float32)
        super().__init__(
            observation_space, joint_action_space, features_extractor=features_extractor, normalize_images=normalize_images
        )
        self.n_agents = n_agents
        self.q_networks = nn.ModuleList(
            nn.Sequential(*create_mlp(features_dim + n_agents, n_agents, net_arch, activation_fn)) for _ in range(n_critics)
        )

    def encode(self, states: Tensor) -> Tensor:
        """Features ``(B, features_dim)`` of global states ``(B, *state_shape)``."""
        return self.extract_features(states, self.features_extractor)

    def heads(self, features: Tensor, joint_actions: Tensor) -> tuple[Tensor, ...]:
        """Every head's ``(..., N)`` values on state features ``(..., F)`` and joint actions ``(..., N)``."""
        inputs = torch.cat((features, joint_actions), dim=-1)
        return tuple(q_network(inputs) for q_network in self.q_networks)

    def forward(self, states: Tensor, joint_actions: Tensor) -> tuple[Tensor, ...]:
        """Every head's values ``(B, N)`` of global states ``(B, *state_shape)`` and joint actions ``(B, N)``."""
        return self.heads(self.encode(states), joint_actions)

    def first_head(self, features: Tensor, joint_actions: Tensor) -> Tensor:
        """The first head's values ``(..., N)`` only (the actor's objective, as in TD3)."""
        return self.q_networks[0](torch.cat((features, joint_actions), dim=-1))


class CentralisedCriticMixin:
    """The centralised critic of a TD3-style policy: ``make_critic`` builds a :class:`CentralisedCritic`.

    :param state_space: the space of one flow's global state.
    :param n_agents: agents per flow.
    :param critic_features_extractor_class: the critic's network on the global state.
    :param critic_features_extractor_kwargs: its keyword arguments.
    Other arguments are the TD3 policy's.
    """

    critic_kwargs: dict[str, Any]
    activation_fn: type[nn.Module]
    normalize_images: bool
    device: torch.device

    def __init__(
        self,
        *args: Any,
        state_space: spaces.Space,
        n_agents: int,
        critic_features_extractor_class: type[BaseFeaturesExtractor] = FlowCnnExtractor,
        critic_features_extractor_kwargs: dict[str, Any] | None = None,
        share_features_extractor: bool = False,
        **kwargs: Any,
    ) -> None:
        if share_features_extractor:
            raise ValueError("the actor reads a local patch and the critic the global state: they cannot share an extractor")
        self.state_space = state_space
        self.n_agents = n_agents
        self.critic_features_extractor_class = critic_features_extractor_class
        self.critic_features_extractor_kwargs = critic_features_extractor_kwargs or {}
        super().__init__(*args, share_features_extractor=False, **kwargs)

    def make_critic(self, features_extractor: BaseFeaturesExtractor | None = None) -> CentralisedCritic:
        extractor = self.critic_features_extractor_class(self.state_space, **self.critic_features_extractor_kwargs)
        return CentralisedCritic(
            self.state_space,
            self.n_agents,
            self.critic_kwargs["net_arch"],
            extractor,
            extractor.features_dim,
            self.activation_fn,
            self.normalize_images,
            self.critic_kwargs["n_critics"],
        ).to(self.device)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        return {
            **super()._get_constructor_parameters(),  # type: ignore[misc]
            "state_space": self.state_space,
            "n_agents": self.n_agents,
            "critic_features_extractor_class": self.critic_features_extractor_class,
            "critic_features_extractor_kwargs": self.critic_features_extractor_kwargs,
        }


class MADDPGPolicy(CentralisedCriticMixin, TD3Policy):
    """The shared feed-forward actor and the centralised critic (module docstring).

    :param state_space: the space of one flow's global state (MADDPG passes the environment's).
    :param n_agents: agents per flow (MADDPG passes the environment's).
    :param critic_features_extractor_class: the critic's network on the global state.
    :param critic_features_extractor_kwargs: its keyword arguments.
    Other parameters as SB3's ``TD3Policy``: ``net_arch["pi"]`` is the actor's head after the extractor,
    ``net_arch["qf"]`` the critic heads' hidden layers; ``activation_fn`` serves both.
    """

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Box,
        lr_schedule: Schedule,
        net_arch: list[int] | dict[str, list[int]] | None = None,
        activation_fn: type[nn.Module] = nn.ReLU,
        features_extractor_class: type[BaseFeaturesExtractor] = LocalPatchExtractor,
        features_extractor_kwargs: dict[str, Any] | None = None,
        normalize_images: bool = False,
        optimizer_class: type[torch.optim.Optimizer] = torch.optim.Adam,
        optimizer_kwargs: dict[str, Any] | None = None,
        n_critics: int = 2,
        share_features_extractor: bool = False,
        *,
        state_space: spaces.Space,
        n_agents: int,
        critic_features_extractor_class: type[BaseFeaturesExtractor] = FlowCnnExtractor,
        critic_features_extractor_kwargs: dict[str, Any] | None = None,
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
            share_features_extractor=share_features_extractor,
            state_space=state_space,
            n_agents=n_agents,
            critic_features_extractor_class=critic_features_extractor_class,
            critic_features_extractor_kwargs=critic_features_extractor_kwargs,
        )


class RecurrentMADDPGPolicy(CentralisedCriticMixin, RecurrentTD3Policy):
    """The shared GRU actor (ConvTD3's ``RecurrentActor``) and the centralised critic (module docstring).

    :meth:`predict` carries one state per VecEnv row, that is per agent (``RecurrentTD3Policy.predict``).

    :param hidden_size: GRU width of the actor.
    :param state_space: the space of one flow's global state (MADDPG passes the environment's).
    :param n_agents: agents per flow (MADDPG passes the environment's).
    :param critic_features_extractor_class: the critic's network on the global state.
    :param critic_features_extractor_kwargs: its keyword arguments.
    Other parameters as SB3's ``TD3Policy``; ``net_arch["pi"]`` is the actor head between the GRU and the
    output (none in the paper).
    """

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Box,
        lr_schedule: Schedule,
        net_arch: list[int] | dict[str, list[int]] | None = None,
        activation_fn: type[nn.Module] = nn.ReLU,
        features_extractor_class: type[BaseFeaturesExtractor] = LocalPatchExtractor,
        features_extractor_kwargs: dict[str, Any] | None = None,
        normalize_images: bool = False,
        optimizer_class: type[torch.optim.Optimizer] = torch.optim.Adam,
        optimizer_kwargs: dict[str, Any] | None = None,
        n_critics: int = 2,
        share_features_extractor: bool = False,
        hidden_size: int = 64,
        *,
        state_space: spaces.Space,
        n_agents: int,
        critic_features_extractor_class: type[BaseFeaturesExtractor] = FlowCnnExtractor,
        critic_features_extractor_kwargs: dict[str, Any] | None = None,
    ) -> None:
        super().__init__(
            observation_space,
            action_space,
            lr_schedule,
            net_arch,
            activation_fn,
            features_extractor_class,
            features_extractor_kwargs,
            normalize_images,
            optimizer_class,
            optimizer_kwargs,
            n_critics,
            share_features_extractor=share_features_extractor,
            hidden_size=hidden_size,
            state_space=state_space,
            n_agents=n_agents,
            critic_features_extractor_class=critic_features_extractor_class,
            critic_features_extractor_kwargs=critic_features_extractor_kwargs,
        )


class MlpPolicy(MADDPGPolicy):
    """:class:`MADDPGPolicy` on flattened vector observations and states, ``[256, 256]`` actor and critic heads."""

    def __init__(
        self,
        *args: Any,
        net_arch: list[int] | dict[str, list[int]] | None = None,
        features_extractor_class: type[BaseFeaturesExtractor] = FlattenExtractor,
        critic_features_extractor_class: type[BaseFeaturesExtractor] = FlattenExtractor,
        **kwargs: Any,
    ) -> None:
        super().__init__(
            *args,
            net_arch=[256, 256] if net_arch is None else net_arch,
            features_extractor_class=features_extractor_class,
            critic_features_extractor_class=critic_features_extractor_class,
            **kwargs,
        )


CnnPolicy = MADDPGPolicy
CnnGruPolicy = RecurrentMADDPGPolicy

__all__ = ["CentralisedCritic", "CnnGruPolicy", "CnnPolicy", "MADDPGPolicy", "MlpPolicy", "RecurrentMADDPGPolicy"]
