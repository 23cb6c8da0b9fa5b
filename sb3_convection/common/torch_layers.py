"""Feature extractors and the recurrent core for flow observations ``(C, H, W)``.

The convolutional stack is the paper's (section 3.1; the parameter counts of its Table 3): four 3x3 convolutions with
stride 2 and padding 1, each followed by LeakyReLU, with 32, 64, 128 and 128 channels, which reduce the
4 x 32 x 48 observation to 128 x 2 x 3 = 768 features. The extractors subclass SB3's
``BaseFeaturesExtractor``, so stock SB3 algorithms use them too::

    TD3("CnnPolicy", env, policy_kwargs={"features_extractor_class": FlowCnnExtractor})

The multi-agent actor's extractor (:class:`LocalPatchExtractor`, with the parameter counts of the paper's
Table 3) reads one agent's local patch: two ``[Conv3x3 pad 1, GroupNorm, ReLU, MaxPool2]`` blocks with 16
and 32 channels, which reduce a 4 x 32 x 15 patch to 32 x 8 x 3 = 768 features.

Flow observations are float fields, not uint8 images: SB3 does not rescale them (its ``is_image_space``
is false for float32), and nothing here does either.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Sequence

import gymnasium as gym
import torch
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from torch import nn

Tensor = torch.Tensor

PAPER_CHANNELS = (32, 64, 128, 128)
PATCH_CHANNELS = (16, 32)
CPU_CHUNK_SIZE = 128


def conv_stack(in_channels: int, channels: Sequence[int]) -> nn.Sequential:
    """The paper's strided convolutions: ``[Conv3x3 stride 2 pad 1, LeakyReLU]`` per entry of ``channels``."""
    layers: list[nn.Module] = []
    for out_channels in channels:
        layers += [nn.Conv2d(in_channels, out_channels, kernel_size=3, stride=2, padding=1), nn.LeakyReLU()]
        in_channels = out_channels
    return nn.Sequential(*layers, nn.Flatten())


def channels_last(convolutions: nn.Module) -> nn.Module:
    """``convolutions`` with channels-last weights, to be fed channels-last inputs (:func:`as_channels_last`).

    On CPU, mkldnn's convolution backward pass is faster in this layout for both stacks (measured in
    ``docs/algorithms.md``). The values are the same; only the memory order differs.
    """
    return convolutions.to(memory_format=torch.channels_last)


def as_channels_last(observations: Tensor) -> Tensor:
    return observations.contiguous(memory_format=torch.channels_last)


class ChannelsLastConvolutions(BaseFeaturesExtractor):
    """An extractor whose ``convolutions`` keep channels-last weights, also through SB3's initialisation.

    SB3's on-policy algorithms (PPO, A2C, sb3-contrib's RecurrentPPO) initialise every convolution with
    ``nn.init.orthogonal_``, which views the weight as a matrix: a channels-last weight cannot be viewed so.
    ``apply`` therefore runs on contiguous weights and restores the layout afterwards.
    """

    convolutions: nn.Module

    def apply(self, fn: Callable[[nn.Module], None]) -> ChannelsLastConvolutions:
        self.convolutions.to(memory_format=torch.contiguous_format)
        super().apply(fn)
        channels_last(self.convolutions)
        return self


def in_chunks(network: Callable[[Tensor], Tensor], observations: Tensor) -> Tensor:
    """``network(observations)``, on CPU :data:`CPU_CHUNK_SIZE` observations at a time.

    A recurrent update encodes a thousand or more observations in one call; on CPU each layer's output is
    then tens of megabytes, which misses the caches and is mapped afresh from the system at every call.
    In chunks the activations stay small and are reused from the allocator, and the same convolutions and
    norms run much faster, forward and backward (``benchmarks/results/td3_update_profile.md``). Every
    sample's output depends on that sample alone (no batch statistics), so the result is the same. Other
    devices take the batch in one call.
    """
    if observations.device.type != "cpu" or observations.shape[0] <= CPU_CHUNK_SIZE:
        return network(observations)
    return torch.cat([network(chunk) for chunk in observations.split(CPU_CHUNK_SIZE)])


def flattened_size(module: nn.Module, observation_space: gym.spaces.Box) -> int:
    with torch.no_grad():
        return int(module(torch.zeros(1, *observation_space.shape)).shape[1])


class ConvEncoder(ChannelsLastConvolutions):
    """The convolutional stack alone, flattened (768 features on a 32 x 48 observation).

    :param observation_space: a ``Box`` of shape ``(C, H, W)``.
    :param channels: output channels of the successive convolutions.
    """

    def __init__(self, observation_space: gym.spaces.Box, channels: Sequence[int] = PAPER_CHANNELS) -> None:
        if len(observation_space.shape) != 3:
            raise ValueError(f"a convolutional extractor needs (C, H, W) observations, got shape {observation_space.shape}")
        convolutions = conv_stack(observation_space.shape[0], channels)
        super().__init__(observation_space, flattened_size(convolutions, observation_space))
        self.convolutions = channels_last(convolutions)

    def forward(self, observations: Tensor) -> Tensor:
        return in_chunks(lambda chunk: self.convolutions(as_channels_last(chunk)), observations)


class FlowCnnExtractor(BaseFeaturesExtractor):
    """The paper's TD3 trunk: the convolutional stack, then ``Linear(features_dim)``, LayerNorm and LeakyReLU.

    :param observation_space: a ``Box`` of shape ``(C, H, W)``.
    :param features_dim: width of the linear layer (256 in the paper).
    :param channels: output channels of the successive convolutions.
    """

    def __init__(
        self, observation_space: gym.spaces.Box, features_dim: int = 256, channels: Sequence[int] = PAPER_CHANNELS
    ) -> None:
        super().__init__(observation_space, features_dim)
        self.encoder = ConvEncoder(observation_space, channels)
        self.head = nn.Sequential(
            nn.Linear(self.encoder.features_dim, features_dim), nn.LayerNorm(features_dim), nn.LeakyReLU()
        )

    def forward(self, observations: Tensor) -> Tensor:
        return self.head(self.encoder(observations))


class ContiguousGroupNorm(nn.GroupNorm):
    """``nn.GroupNorm`` that normalises channels-last CPU inputs in the contiguous layout and returns channels-last.

    PyTorch's CPU kernels of GroupNorm are several times slower, forward and backward, on channels-last
    inputs of a few channels per group than on contiguous ones; the two copies cost less
    (``benchmarks/results/td3_update_profile.md``). The values are the same; other devices use the input as it is.
    """

    def forward(self, input: Tensor) -> Tensor:
        if input.device.type != "cpu" or not input.is_contiguous(memory_format=torch.channels_last):
            return super().forward(input)
        return as_channels_last(super().forward(input.contiguous()))


class LocalPatchExtractor(ChannelsLastConvolutions):
    """The paper's multi-agent trunk: ``[Conv3x3 pad 1, GroupNorm, ReLU, MaxPool2]`` per entry of ``channels``, flattened.

    768 features on the default 4 x 32 x 15 patch, so that ``Linear 64, ReLU, Linear 1`` after it makes the
    paper's 54,609 parameters, 16 input channels (4 stacked frames) 56,337 and ``channels=(16, 48)`` (the
    "wide" actor) 81,537. GroupNorm's affine parameters are per channel, so the count does not depend on
    ``groups``; it normalises each sample on its own (unlike BatchNorm), so an agent's features never
    depend on the other patches of a batch, which decentralised execution needs.

    :param observation_space: a ``Box`` of shape ``(C, H, W)``.
    :param channels: output channels of the successive blocks.
    :param groups: GroupNorm groups (must divide every entry of ``channels``).
    """

    def __init__(self, observation_space: gym.spaces.Box, channels: Sequence[int] = PATCH_CHANNELS, groups: int = 8) -> None:
        if len(observation_space.shape) != 3:
            raise ValueError(f"a convolutional extractor needs (C, H, W) observations, got shape {observation_space.shape}")
        layers: list[nn.Module] = []
        in_channels = observation_space.shape[0]
        for out_channels in channels:
            if out_channels % groups:
                raise ValueError(f"GroupNorm needs groups={groups} to divide the channels, got {out_channels}")
            layers += [
                nn.Conv2d(in_channels, out_channels, kernel_size=3, padding=1),
                ContiguousGroupNorm(groups, out_channels),
                nn.ReLU(),
                nn.MaxPool2d(2),
            ]
            in_channels = out_channels
        convolutions = nn.Sequential(*layers, nn.Flatten())
        super().__init__(observation_space, flattened_size(convolutions, observation_space))
        self.convolutions = channels_last(convolutions)

    def forward(self, observations: Tensor) -> Tensor:
        return in_chunks(lambda chunk: self.convolutions(as_channels_last(chunk)), observations)


class GruCore(nn.Module):
    """``Linear(features -> hidden)`` then a one-layer GRU, run over time with resets at episode starts.

    :param features_dim: input features per step.
    :param hidden_size: GRU width (64 in the paper).
    """

    def __init__(self, features_dim: int, hidden_size: int = 64) -> None:
        super().__init__()
        self.hidden_size = hidden_size
        self.projection = nn.Linear(features_dim, hidden_size)
        self.gru = nn.GRU(hidden_size, hidden_size)

    def forward(self, features: Tensor, hidden: Tensor, episode_starts: Tensor) -> Tensor:
        """Hidden states after each step, ``(L, B, hidden)``.

        :param features: ``(L, B, features_dim)``.
        :param hidden: state before the first step, ``(B, hidden)``.
        :param episode_starts: ``(L, B)``, 1 where a step begins an episode: the state is zeroed before it.
        """
        inputs = self.projection(features)
        keep = 1.0 - episode_starts.to(inputs.dtype)[..., None]
        # one fused GRU call (cuDNN, MKL) per span of steps without an episode start in any sequence; the
        # states are zeroed where a sequence starts one at a span's first step
        span_starts = (torch.nonzero(episode_starts[1:].any(dim=1)).flatten() + 1).tolist()
        bounds = [0, *span_starts, inputs.shape[0]]
        outputs = []
        for begin, end in itertools.pairwise(bounds):
            span, hidden = self.gru(inputs[begin:end], (keep[begin] * hidden)[None])
            outputs.append(span)
            hidden = hidden[0]
        return torch.cat(outputs)

    def step(self, features: Tensor, hidden: Tensor) -> Tensor:
        """One step for a batch of independent states: ``features (N, F)``, ``hidden (N, H)`` to ``(N, H)``."""
        return self.gru(self.projection(features)[None], hidden[None].contiguous())[1][0]


__all__ = [
    "PAPER_CHANNELS",
    "PATCH_CHANNELS",
    "ContiguousGroupNorm",
    "ConvEncoder",
    "FlowCnnExtractor",
    "GruCore",
    "LocalPatchExtractor",
    "conv_stack",
    "in_chunks",
]
