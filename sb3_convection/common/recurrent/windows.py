"""The parts of a recurrent update over a window of ``L`` steps that ConvTD3 and MADDPG share.

A window starts from the recurrent states stored with its first transition; its first ``burn_in`` steps
only warm the states up, without gradient and without loss (R2D2), and the steps after them carry the
losses. The actor's temporal-smoothness pairs are consecutive actions of a window; a pair is valid
unless its later step begins an episode.
"""

from __future__ import annotations

import torch
from stable_baselines3.common.preprocessing import get_action_dim

from sb3_convection.common.buffers import SequenceSamples
from sb3_convection.common.recurrent.policies import RecurrentActor, RecurrentCritic

Tensor = torch.Tensor


def window_features(network: RecurrentActor | RecurrentCritic, data: SequenceSamples) -> tuple[Tensor, Tensor]:
    """Features of a window's observations and of its next observations, ``(L, B, F)`` each.

    A next observation is the following step's observation unless an episode ended in between, so only
    the window's last step and those episode ends go through the extractor again (the convolutions are
    most of an update's cost).

    :param network: the network whose extractor encodes the observations.
    :param data: the window (``observations`` and ``next_observations`` ``(L, B, *obs)``, ``episode_starts``).
    """
    features = network.encode(data.observations)
    fresh = torch.zeros_like(data.episode_starts, dtype=torch.bool)
    fresh[-1] = True
    fresh[:-1] = data.episode_starts[1:] > 0
    next_features = torch.empty_like(features)
    next_features[:-1] = features[1:]
    next_features[fresh] = network.encode(data.next_observations[fresh])
    return features, next_features


def burn_in_actor(
    actor: RecurrentActor,
    observations: Tensor,
    states: Tensor,
    episode_starts: Tensor,
    burn_in: int,
    features: Tensor | None = None,
) -> tuple[Tensor, Tensor]:
    """The actor's states after the burn-in steps and its action at the last of them, without gradient.

    :param actor: the recurrent actor.
    :param observations: ``(L, B, *obs)``, the window's observations (its first ``burn_in`` steps are read).
    :param states: ``(B, H)``, the stored states at the window's first step.
    :param episode_starts: ``(L, B)``.
    :param burn_in: steps to warm up; with none, the stored states and zero actions are returned.
    :param features: ``(L, B, F)``, the window's features where they are already encoded (a shared encoder),
        read instead of the observations.
    :return: ``(B, H)`` states and ``(B, A)`` the previous action of the first step after the burn-in.
    """
    if not burn_in:
        return states, states.new_zeros(states.shape[0], get_action_dim(actor.action_space))
    with torch.no_grad():
        if features is None:
            actions, burn_states = actor.forward_sequence(observations[:burn_in], states, episode_starts[:burn_in])
        else:
            actions, burn_states = actor.act_on_features(features[:burn_in], states, episode_starts[:burn_in])
    return burn_states[-1], actions[-1]


def temporal_pair_mask(episode_starts: Tensor, burn_in: int) -> Tensor:
    """1 where a step after the burn-in and the step before it form a valid temporal-smoothness pair, else 0.

    A pair is invalid where its step begins an episode and, without burn-in, at the window's first step
    (its previous action is not in the window).

    :param episode_starts: ``(L, ...)`` episode-start flags of the window.
    :param burn_in: the window's burn-in steps.
    :return: ``(L - burn_in, ...)``.
    """
    mask = 1.0 - episode_starts[burn_in:]
    if not burn_in:
        mask = torch.cat((torch.zeros_like(mask[:1]), mask[1:]))
    return mask


__all__ = ["burn_in_actor", "temporal_pair_mask", "window_features"]
