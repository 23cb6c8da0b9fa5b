"""Recurrent TD3 policies: a GRU actor and a GRU critic, shared by ConvTD3 and MADDPG.

:class:`RecurrentTD3Policy` (ConvTD3's and the paper's "TD3 + GRU"): actor = features extractor
(:class:`~sb3_convection.common.torch_layers.ConvEncoder` by default, 768 features on the paper's grid),
``Linear 64``, GRU(64), ``Linear(64, N)`` and tanh. Critic: the same extractor and GRU with their own
weights, then twin heads ``[256, 256] -> 1`` on the GRU state concatenated with the action. The critic's
recurrent state reads observations only (the previous action is a channel of the observation), so it can
be carried through collection and stored like the actor's, and a window's Q-values condition on the
history as the actions do. :class:`MlpRecurrentTD3Policy` is the same with a flattening extractor, for
vector observations. MADDPG's recurrent policy keeps :class:`RecurrentActor` and replaces the critic by
its centralised one.

The window helpers that both algorithms' recurrent updates use are in
:mod:`sb3_convection.common.recurrent.windows`, their collection in
:mod:`sb3_convection.common.recurrent.collection`.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
import torch
from gymnasium import spaces
from stable_baselines3.common.policies import BaseModel, BasePolicy
from stable_baselines3.common.preprocessing import get_action_dim
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor, FlattenExtractor, create_mlp
from stable_baselines3.common.type_aliases import PyTorchObs, Schedule
from stable_baselines3.td3.policies import TD3Policy
from torch import nn

from sb3_convection.common.torch_layers import ConvEncoder, GruCore

Tensor = torch.Tensor

# the paper's heads: the action layer directly on the trunk's (or the GRU's) features; twin [256, 256] Q heads
DEFAULT_NET_ARCH: dict[str, list[int]] = {"pi": [], "qf": [256, 256]}


def encode(model: BaseModel, observations: Tensor) -> Tensor:
    """``model``'s extractor applied to observations with any leading dimensions (time, batch)."""
    leading = observations.shape[: observations.dim() - len(model.observation_space.shape)]
    flat = observations.reshape(-1, *model.observation_space.shape)
    return model.extract_features(flat, model.features_extractor).view(*leading, -1)


class RecurrentActor(BasePolicy):
    """Features extractor, :class:`GruCore`, then an MLP head with tanh.

    :param observation_space: of one environment.
    :param action_space: a ``Box``.
    :param net_arch: hidden layers of the head between the GRU and the output (none in the paper).
    :param features_extractor: the network applied to each observation.
    :param features_dim: its output width.
    :param hidden_size: GRU width.
    :param activation_fn: activation of the head's hidden layers.
    :param normalize_images: divide uint8 images by 255 (flow fields are floats and are left alone).
    :param detach_features: read the extractor's features without gradient (the extractor is the critic's
        and trained by it alone: :class:`RecurrentTD3Policy`'s ``share_features_extractor``).
    """

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Box,
        net_arch: list[int],
        features_extractor: BaseFeaturesExtractor,
        features_dim: int,
        hidden_size: int = 64,
        activation_fn: type[nn.Module] = nn.LeakyReLU,
        normalize_images: bool = False,
        detach_features: bool = False,
    ) -> None:
        super().__init__(
            observation_space,
            action_space,
            features_extractor=features_extractor,
            normalize_images=normalize_images,
            squash_output=True,
        )
        self.net_arch = net_arch
        self.features_dim = features_dim
        self.hidden_size = hidden_size
        self.activation_fn = activation_fn
        self.detach_features = detach_features
        self.core = GruCore(features_dim, hidden_size)
        self.mu = nn.Sequential(
            *create_mlp(hidden_size, get_action_dim(action_space), net_arch, activation_fn, squash_output=True)
        )

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(
            net_arch=self.net_arch,
            features_extractor=self.features_extractor,
            features_dim=self.features_dim,
            hidden_size=self.hidden_size,
            activation_fn=self.activation_fn,
            detach_features=self.detach_features,
        )
        return data

    def _features(self, features: Tensor) -> Tensor:
        return features.detach() if self.detach_features else features

    def own_parameters(self) -> list[nn.Parameter]:
        """The parameters this actor trains: all, or all but a shared extractor's (``detach_features``)."""
        if not self.detach_features:
            return list(self.parameters())
        return [param for name, param in self.named_parameters() if not name.startswith("features_extractor.")]

    def encode(self, observations: Tensor) -> Tensor:
        """Features ``(..., features_dim)`` of observations ``(..., *obs)`` (any leading dimensions)."""
        return self._features(encode(self, observations))

    def act_on_features(self, features: Tensor, hidden: Tensor, episode_starts: Tensor) -> tuple[Tensor, Tensor]:
        """Actions ``(L, B, A)`` and states after each step ``(L, B, H)`` over a window's features ``(L, B, F)``."""
        states = self.core(features, hidden, episode_starts)
        return self.mu(states), states

    def forward_sequence(self, observations: Tensor, hidden: Tensor, episode_starts: Tensor) -> tuple[Tensor, Tensor]:
        """Actions ``(L, B, A)`` and states after each step ``(L, B, H)`` over a window ``(L, B, *obs)``."""
        return self.act_on_features(self.encode(observations), hidden, episode_starts)

    def forward(self, observations: Tensor, hidden: Tensor) -> tuple[Tensor, Tensor]:
        """One step for independent states: actions ``(N, A)`` and the next states ``(N, H)``."""
        states = self.core.step(self._features(self.extract_features(observations, self.features_extractor)), hidden)
        return self.mu(states), states

    def _predict(self, observation: PyTorchObs, deterministic: bool = False) -> Tensor:
        """The action of an episode's first step (zero state); :meth:`RecurrentTD3Policy.predict` carries states."""
        assert isinstance(observation, Tensor)
        return self(observation, observation.new_zeros(observation.shape[0], self.hidden_size))[0]


class RecurrentCritic(BaseModel):
    """Twin Q-networks on a shared features extractor and :class:`GruCore` state, and the action.

    :param observation_space: of one environment.
    :param action_space: a ``Box``.
    :param net_arch: hidden layers of each Q head.
    :param features_extractor: the network applied to each observation.
    :param features_dim: its output width.
    :param hidden_size: GRU width.
    :param activation_fn: activation of the heads.
    :param normalize_images: divide uint8 images by 255.
    :param n_critics: number of Q heads.
    :param share_features_extractor: the extractor is the actor's as well (:class:`RecurrentTD3Policy`).
    """

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Box,
        net_arch: list[int],
        features_extractor: BaseFeaturesExtractor,
        features_dim: int,
        hidden_size: int = 64,
        activation_fn: type[nn.Module] = nn.LeakyReLU,
        normalize_images: bool = False,
        n_critics: int = 2,
        share_features_extractor: bool = False,
    ) -> None:
        super().__init__(
            observation_space, action_space, features_extractor=features_extractor, normalize_images=normalize_images
        )
        self.core = GruCore(features_dim, hidden_size)
        action_dim = get_action_dim(action_space)
        self.q_networks = nn.ModuleList(
            nn.Sequential(*create_mlp(hidden_size + action_dim, 1, net_arch, activation_fn)) for _ in range(n_critics)
        )

    def encode(self, observations: Tensor) -> Tensor:
        """Features ``(..., features_dim)`` of observations ``(..., *obs)`` (any leading dimensions)."""
        return encode(self, observations)

    def encode_sequence(self, observations: Tensor, hidden: Tensor, episode_starts: Tensor) -> Tensor:
        """States after each step ``(L, B, H)`` over a window ``(L, B, *obs)``."""
        return self.core(self.encode(observations), hidden, episode_starts)

    def encode_step(self, observations: Tensor, hidden: Tensor) -> Tensor:
        """The next states ``(N, H)`` of independent states ``(N, H)`` after observations ``(N, *obs)``."""
        return self.core.step(self.extract_features(observations, self.features_extractor), hidden)

    def forward(self, states: Tensor, actions: Tensor) -> tuple[Tensor, ...]:
        """Every head's Q-values ``(..., 1)`` of recurrent ``states`` and ``actions``."""
        inputs = torch.cat((states, actions), dim=-1)
        return tuple(q_network(inputs) for q_network in self.q_networks)

    def q1_forward(self, states: Tensor, actions: Tensor) -> Tensor:
        """The first head only (the actor's objective, as in TD3)."""
        return self.q_networks[0](torch.cat((states, actions), dim=-1))


class RecurrentTD3Policy(TD3Policy):
    """TD3 policy with recurrent actor and critic (module docstring).

    :meth:`predict` carries the actor's state: ``state`` is ``(n_envs, hidden_size)`` (zeros when ``None``)
    and is zeroed where ``episode_start`` is set, as SB3's ``evaluate_policy`` expects.

    :param share_features_extractor: one convolutional encoder for actor and critic, trained by the critic
        alone; the actor reads its features without gradient (SAC-AE and DrQ practice, not the paper's, which
        gives each network its own). Each GRU keeps its own weights. A recurrent update then encodes every
        window once per network pair instead of twice (ConvTD3), about halving the convolutions' cost. Off
        by default.
    :param hidden_size: GRU width of the actor and the critic.
    Other parameters as SB3's ``TD3Policy``; ``net_arch["pi"]`` is the actor head between the GRU and the output.
    """

    recurrent: ClassVar[bool] = True

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Box,
        lr_schedule: Schedule,
        net_arch: list[int] | dict[str, list[int]] | None = None,
        activation_fn: type[nn.Module] = nn.LeakyReLU,
        features_extractor_class: type[BaseFeaturesExtractor] = ConvEncoder,
        features_extractor_kwargs: dict[str, Any] | None = None,
        normalize_images: bool = False,
        optimizer_class: type[torch.optim.Optimizer] = torch.optim.Adam,
        optimizer_kwargs: dict[str, Any] | None = None,
        n_critics: int = 2,
        share_features_extractor: bool = False,
        hidden_size: int = 64,
    ) -> None:
        self.hidden_size = hidden_size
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

    def make_actor(self, features_extractor: BaseFeaturesExtractor | None = None) -> RecurrentActor:  # type: ignore[override]
        kwargs = self._update_features_extractor(self.actor_kwargs, features_extractor)
        actor = RecurrentActor(**kwargs, hidden_size=self.hidden_size, detach_features=self.share_features_extractor)
        return actor.to(self.device)

    def make_critic(self, features_extractor: BaseFeaturesExtractor | None = None) -> RecurrentCritic:  # type: ignore[override]
        kwargs = self._update_features_extractor(self.critic_kwargs, features_extractor)
        return RecurrentCritic(**kwargs, hidden_size=self.hidden_size).to(self.device)

    def _build(self, lr_schedule: Schedule) -> None:
        super()._build(lr_schedule)
        if self.share_features_extractor:
            # SB3's actor optimizer also trains the shared extractor; here the critic alone does
            self.actor.optimizer = self.optimizer_class(
                self.actor.own_parameters(),
                lr=lr_schedule(1),  # type: ignore[call-arg]
                **self.optimizer_kwargs,
            )

    def _get_constructor_parameters(self) -> dict[str, Any]:
        return {**super()._get_constructor_parameters(), "hidden_size": self.hidden_size}

    def predict(
        self,
        observation: np.ndarray | dict[str, np.ndarray],
        state: np.ndarray | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = False,
    ) -> tuple[np.ndarray, np.ndarray]:
        self.set_training_mode(False)
        observations, vectorized = self.obs_to_tensor(observation)
        assert isinstance(observations, Tensor)
        n_envs = observations.shape[0]
        if state is None:
            hidden = observations.new_zeros(n_envs, self.hidden_size)
        else:
            hidden = torch.as_tensor(np.asarray(state), dtype=torch.float32, device=self.device).reshape(
                n_envs, self.hidden_size
            )
        if episode_start is not None:
            starts = torch.as_tensor(np.asarray(episode_start), dtype=torch.float32, device=self.device).reshape(n_envs, 1)
            hidden = hidden * (1.0 - starts)
        with torch.no_grad():
            actions, hidden = self.actor(observations, hidden)
        actions_array = self.unscale_action(actions.cpu().numpy().reshape((-1, *self.action_space.shape)))
        if not vectorized:
            actions_array = actions_array.squeeze(axis=0)
        return actions_array, hidden.cpu().numpy()


class MlpRecurrentTD3Policy(RecurrentTD3Policy):
    """The recurrent policy on flattened vector observations."""

    def __init__(
        self, *args: Any, features_extractor_class: type[BaseFeaturesExtractor] = FlattenExtractor, **kwargs: Any
    ) -> None:
        super().__init__(*args, features_extractor_class=features_extractor_class, **kwargs)


__all__ = ["DEFAULT_NET_ARCH", "MlpRecurrentTD3Policy", "RecurrentActor", "RecurrentCritic", "RecurrentTD3Policy", "encode"]
