import pytest
import torch

from sb3_convection.common.action_losses import (
    ActionPenalties,
    energy_loss,
    spatial_smoothness_loss,
    temporal_smoothness_loss,
    zero_mean_loss,
)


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
