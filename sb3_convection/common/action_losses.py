r"""Auxiliary actor losses on the raw actions ``a in [-1, 1]^N`` of the wall segments (paper, eqs. 16-19).

* zero mean ``<abar^2>``, ``abar = mean_j a_j``: a residual net heat input before the projection of eq. 9;
* spatial smoothness ``<(a_{j+1} - a_j)^2>`` over neighbouring segments, **with the periodic wrap**
  ``(a_0 - a_{N-1})`` included, since the wall is periodic and segment N-1 touches segment 0;
* temporal smoothness ``<(a_j^t - a_j^{t-1})^2>`` between the policy's actions at consecutive steps
  (CAPS, Mysore et al. 2021);
* energy ``<a_j^2>``, which keeps the tanh output away from saturation.

Not the paper's, off by default: the pre-activation loss ``<z_j^2>`` on the actor's values before its tanh,
``a = tanh(z)``. The energy loss cannot bring a saturated output back: its gradient with respect to ``z``,
``2 a (1 - a^2)``, vanishes as ``|a| -> 1``, as the critic's does, so a saturated actor stops learning on
those outputs; ``d<z^2>/dz = 2 z`` grows instead. In the linear range (``z ~ a``) it adds to the energy loss.

Each is a mean over everything but the segment axis, so the weights do not depend on batch shapes.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass

import torch
from torch import nn

Tensor = torch.Tensor

SATURATED = 0.99  # an actor output beyond this in magnitude counts as saturated (tanh' < 0.02 there)


def zero_mean_loss(actions: Tensor) -> Tensor:
    return actions.mean(dim=-1).square().mean()


def spatial_smoothness_loss(actions: Tensor, periodic: bool = True) -> Tensor:
    neighbours = torch.roll(actions, -1, dims=-1) if periodic else actions[..., 1:]
    own = actions if periodic else actions[..., :-1]
    return (neighbours - own).square().mean()


def temporal_smoothness_loss(actions: Tensor, previous_actions: Tensor, mask: Tensor | None = None) -> Tensor:
    """``mask`` (broadcastable to the pairs without the segment axis) drops pairs that straddle an episode start."""
    squared = (actions - previous_actions).square().mean(dim=-1)
    if mask is None:
        return squared.mean()
    mask = mask.to(squared.dtype).expand_as(squared)
    return (squared * mask).sum() / mask.sum().clamp_min(1.0)


def energy_loss(actions: Tensor) -> Tensor:
    return actions.square().mean()


def preactivation_loss(preactivations: list[Tensor]) -> Tensor:
    """``<z^2>`` over every value of the tensors (the inputs of the actor's tanh)."""
    return torch.cat([values.flatten() for values in preactivations]).square().mean()


def squashing_layer(actor: nn.Module) -> nn.Tanh:
    """The tanh that ends an actor's ``mu`` head (SB3's ``Actor`` and the recurrent actor both end so)."""
    head = getattr(actor, "mu", None)
    if not (isinstance(head, nn.Sequential) and len(head) and isinstance(head[-1], nn.Tanh)):
        raise ValueError(f"{type(actor).__name__} has no mu head ending in tanh: it has no pre-activations to penalise")
    return head[-1]


@contextmanager
def recorded_preactivations(actor: nn.Module, record: bool = True) -> Iterator[list[Tensor]]:
    """The inputs of the actor's final tanh in every forward run inside the block; an empty list if not ``record``.

    SB3's actor applies its tanh inside ``mu``; a forward hook reads the tanh's input during the forward the
    loss needs anyway, without a second forward or a change to the actor's class.
    """
    recorded: list[Tensor] = []
    if not record:
        yield recorded
        return
    handle = squashing_layer(actor).register_forward_hook(lambda _module, inputs, _output: recorded.append(inputs[0]))
    try:
        yield recorded
    finally:
        handle.remove()


@dataclass(frozen=True)
class ActionPenalties:
    """Weights of the four auxiliary losses (the paper's TD3 values by default, Table 2).

    :param zero_mean: weight of the zero-mean loss.
    :param spatial_smoothness: weight of the spatial smoothness loss.
    :param temporal_smoothness: weight of the temporal smoothness loss.
    :param energy: weight of the energy loss.
    :param periodic: include the wrap-around pair in the spatial loss.
    :param preactivation: weight of the pre-activation loss (not the paper's; 0 leaves it out).
    """

    zero_mean: float = 2.0
    spatial_smoothness: float = 0.02
    temporal_smoothness: float = 0.025
    energy: float = 0.1
    periodic: bool = True
    preactivation: float = 0.0

    def __post_init__(self) -> None:
        if not self.preactivation >= 0:
            raise ValueError(f"the pre-activation weight must be >= 0, got {self.preactivation}")

    def __call__(
        self,
        actions: Tensor,
        previous_actions: Tensor | None = None,
        mask: Tensor | None = None,
        preactivations: list[Tensor] | None = None,
    ) -> tuple[Tensor, dict[str, float]]:
        """The weighted sum and each unweighted loss (for logging).

        :param actions: ``(..., N)``.
        :param previous_actions: the policy's actions at the neighbouring steps, paired element by element
            with ``actions`` (the term is symmetric); without them the temporal term is left out.
        :param mask: see :func:`temporal_smoothness_loss`.
        :param preactivations: the actor's values before its tanh (:func:`recorded_preactivations`); without
            them the pre-activation term is left out.
        """
        losses = {
            "zero_mean": zero_mean_loss(actions),
            "spatial_smoothness": spatial_smoothness_loss(actions, self.periodic),
            "energy": energy_loss(actions),
        }
        if previous_actions is not None:
            losses["temporal_smoothness"] = temporal_smoothness_loss(actions, previous_actions, mask)
        if preactivations:
            losses["preactivation"] = preactivation_loss(preactivations)
        total = sum(getattr(self, name) * value for name, value in losses.items())
        return total, {name: float(value.detach()) for name, value in losses.items()}


__all__ = [
    "SATURATED",
    "ActionPenalties",
    "energy_loss",
    "preactivation_loss",
    "recorded_preactivations",
    "spatial_smoothness_loss",
    "squashing_layer",
    "temporal_smoothness_loss",
    "zero_mean_loss",
]
