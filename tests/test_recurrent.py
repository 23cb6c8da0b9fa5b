"""The recurrent machinery of ConvTD3 and MADDPG: the GRU core, the window helpers, collection and saves."""

import json
import zipfile

import numpy as np
import pytest
import torch
from stable_baselines3.common.buffers import NStepReplayBuffer

from sb3_convection.common.recurrent.collection import RECURRENT_STATE_ATTRIBUTES
from sb3_convection.common.recurrent.windows import burn_in_actor, temporal_pair_mask
from sb3_convection.common.torch_layers import GruCore
from sb3_convection.conv_td3 import ConvTD3


def test_gru_core_resets_at_episode_starts_inside_a_window():
    torch.manual_seed(0)
    core = GruCore(3, 5)
    features = torch.randn(6, 2, 3)
    hidden = torch.randn(2, 5)
    starts = torch.zeros(6, 2)
    starts[3, 1] = 1.0
    outputs = core(features, hidden, starts)
    fresh = core(features[3:, 1:], torch.zeros(1, 5), torch.zeros(3, 1))
    assert torch.allclose(outputs[3:, 1:], fresh, atol=1e-6)
    uninterrupted = core(features[:, :1], hidden[:1], torch.zeros(6, 1))
    assert torch.allclose(outputs[:, :1], uninterrupted, atol=1e-6)
    stepped = core.step(features[0], hidden)
    assert torch.allclose(stepped, outputs[0], atol=1e-6)


# ---------------------------------------------------------------------------------------------------
# the shared recurrent machinery: windows, collection, saves
def pendulum_model(policy: str, **kwargs) -> ConvTD3:
    defaults = {"learning_starts": 32, "buffer_size": 256, "batch_size": 4, "sequence_length": 4, "burn_in": 1, "seed": 0}
    return ConvTD3(policy, "Pendulum-v1", **{**defaults, **kwargs})


def test_temporal_pair_mask_drops_episode_starts_and_the_window_edge():
    starts = torch.tensor([[0.0], [0.0], [1.0], [0.0]])  # (L, B): an episode begins at step 2
    assert temporal_pair_mask(starts, 0).flatten().tolist() == [0.0, 1.0, 0.0, 1.0]
    # after one burn-in step the first step's partner is the burn-in action, so the pair is valid
    assert temporal_pair_mask(starts, 1).flatten().tolist() == [1.0, 0.0, 1.0]


def test_burn_in_warms_the_actor_up_without_gradient():
    model = pendulum_model("MlpGruPolicy")
    observations = torch.randn(4, 2, 3)
    starts, stored = torch.zeros(4, 2), torch.randn(2, model.policy.hidden_size)
    states, previous = burn_in_actor(model.actor, observations, stored, starts, 0)
    assert states is stored and torch.equal(previous, torch.zeros(2, 1))
    states, previous = burn_in_actor(model.actor, observations, stored, starts, 2)
    actions, expected = model.actor.forward_sequence(observations[:2], stored, starts[:2])
    assert torch.allclose(states, expected[-1]) and torch.allclose(previous, actions[-1])
    assert not states.requires_grad and not previous.requires_grad


def test_recurrent_states_are_not_saved_and_start_afresh_after_loading(tmp_path):
    model = pendulum_model("MlpGruPolicy")
    model.learn(40)
    assert np.abs(model._actor_hidden).sum() > 0  # carried through collection
    model.save(tmp_path / "model.zip")
    with zipfile.ZipFile(tmp_path / "model.zip") as archive:
        saved = json.loads(archive.read("data"))
    assert not set(RECURRENT_STATE_ATTRIBUTES) & set(saved)
    loaded = ConvTD3.load(tmp_path / "model.zip")
    assert not loaded._actor_hidden.any() and not loaded._critic_hidden.any()
    assert loaded._recurrent_episode_starts.all()


def test_n_step_returns_as_in_sb3_for_feed_forward_policies_only():
    model = pendulum_model("MlpPolicy", n_steps=3)
    assert isinstance(model.replay_buffer, NStepReplayBuffer)
    model.learn(40)
    assert model.replay_buffer.sample(4).discounts is not None
    with pytest.raises(ValueError, match="n_steps=3"):
        pendulum_model("MlpGruPolicy", n_steps=3)
