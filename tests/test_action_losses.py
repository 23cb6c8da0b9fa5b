import pytest
import torch
from torch import nn

from sb3_convection.common.action_losses import (
    ActionPenalties,
    energy_loss,
    preactivation_loss,
    recorded_preactivations,
    spatial_smoothness_loss,
    squashing_layer,
    temporal_smoothness_loss,
    zero_mean_loss,
)


class HeadOnly(nn.Module):
    """An actor reduced to its ``mu`` head, as SB3's ``Actor`` and the recurrent actor end."""

    def __init__(self, *layers: nn.Module) -> None:
        super().__init__()
        self.mu = nn.Sequential(*layers)

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        return self.mu(features)


def test_losses_on_hand_made_actions():
    alternating = torch.tensor([[1.0, -1.0, 1.0, -1.0]])
    assert zero_mean_loss(alternating).item() == 0.0
    assert spatial_smoothness_loss(alternating).item() == pytest.approx(4.0)
    assert energy_loss(alternating).item() == pytest.approx(1.0)
    offset = torch.full((2, 5), 0.5)
    assert zero_mean_loss(offset).item() == pytest.approx(0.25)
    assert spatial_smoothness_loss(offset).item() == 0.0
    step = torch.tensor([[0.0, 0.0, 1.0]])
    assert spatial_smoothness_loss(step, periodic=True).item() == pytest.approx(2 / 3)  # (0-0), (1-0), (0-1) wrapped
    assert spatial_smoothness_loss(step, periodic=False).item() == pytest.approx(1 / 2)
    assert temporal_smoothness_loss(alternating, torch.zeros_like(alternating)).item() == pytest.approx(1.0)


def test_temporal_mask_drops_pairs_across_episode_starts():
    actions = torch.tensor([[[1.0, 1.0]], [[3.0, 3.0]]])  # (time, batch, segments)
    previous = torch.zeros_like(actions)
    mask = torch.tensor([[1.0], [0.0]])
    assert temporal_smoothness_loss(actions, previous, mask).item() == pytest.approx(1.0)


def test_weighted_total_and_logged_parts():
    penalties = ActionPenalties(zero_mean=2.0, spatial_smoothness=0.02, temporal_smoothness=0.025, energy=0.1)
    actions = torch.tensor([[0.5, 0.5, -0.5, 1.0]], requires_grad=True)
    previous = torch.tensor([[0.0, 0.5, -0.5, 0.0]])
    total, parts = penalties(actions, previous)
    expected = (
        2.0 * zero_mean_loss(actions)
        + 0.02 * spatial_smoothness_loss(actions)
        + 0.025 * temporal_smoothness_loss(actions, previous)
        + 0.1 * energy_loss(actions)
    )
    assert total.item() == pytest.approx(expected.item())
    assert set(parts) == {"zero_mean", "spatial_smoothness", "temporal_smoothness", "energy"}
    total.backward()
    assert actions.grad is not None
    assert "temporal_smoothness" not in penalties(actions)[1]


def test_preactivations_are_recorded_inside_the_block_only():
    torch.manual_seed(0)
    actor = HeadOnly(nn.Linear(3, 4), nn.Tanh())
    features = torch.randn(5, 3)
    with recorded_preactivations(actor) as recorded:
        actions = actor(torch.cat((features, features)))
    assert len(recorded) == 1 and torch.equal(recorded[0], actor.mu[0](torch.cat((features, features))))
    assert torch.equal(torch.tanh(recorded[0]), actions)
    assert not actor.mu[-1]._forward_hooks  # the hook is gone after the block
    actor(features)
    assert len(recorded) == 1
    with recorded_preactivations(actor, record=False) as nothing:
        actor(features)
    assert nothing == [] and not actor.mu[-1]._forward_hooks
    assert preactivation_loss([torch.tensor([[1.0, -3.0]]), torch.tensor([2.0])]).item() == pytest.approx(14 / 3)


def test_an_actor_without_a_tanh_head_is_refused():
    with pytest.raises(ValueError, match="no mu head ending in tanh"):
        squashing_layer(HeadOnly(nn.Linear(3, 4)))
    with pytest.raises(ValueError, match="no mu head ending in tanh"):
        squashing_layer(nn.Linear(3, 4))


def test_the_preactivation_loss_keeps_a_gradient_where_the_energy_loss_has_none():
    actor = HeadOnly(nn.Linear(3, 4), nn.Tanh())
    with torch.no_grad():
        actor.mu[0].bias.fill_(12.0)  # tanh rounds to exactly 1 in float32: the output is saturated
    features = torch.rand(8, 3)
    with recorded_preactivations(actor) as recorded:
        actions = actor(features)
    assert torch.all(actions == 1.0)
    (energy_gradient,) = torch.autograd.grad(energy_loss(actions), actor.mu[0].bias, retain_graph=True)
    assert torch.all(energy_gradient == 0)
    (gradient,) = torch.autograd.grad(preactivation_loss(recorded), actor.mu[0].bias)
    # d<z^2>/db_j = 2 mean over the batch of z_j / 4 segments: positive, so a descent step lowers z
    assert torch.allclose(gradient, 2 * recorded[0].detach().mean(0) / 4)


def test_the_preactivation_weight_enters_the_total():
    z = torch.tensor([[0.5, -2.0, 3.0]])
    actions = torch.tanh(z)
    without, parts = ActionPenalties()(actions)
    assert "preactivation" not in parts
    total, parts = ActionPenalties(preactivation=0.5)(actions, preactivations=[z])
    assert parts["preactivation"] == pytest.approx((0.25 + 4 + 9) / 3)
    assert total.item() == pytest.approx(without.item() + 0.5 * (0.25 + 4 + 9) / 3)
    with pytest.raises(ValueError, match="pre-activation weight"):
        ActionPenalties(preactivation=-1.0)
