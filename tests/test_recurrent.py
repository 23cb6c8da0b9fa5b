"""The recurrent machinery of ConvTD3 and MADDPG: the GRU core, the window helpers, collection and saves."""

import json
import zipfile

import numpy as np
import pytest
import torch
from conftest import SMALL, SMALL_ID
from stable_baselines3.common.buffers import NStepReplayBuffer

from sb3_convection.common.recurrent.collection import RECURRENT_STATE_ATTRIBUTES
from sb3_convection.common.recurrent.windows import burn_in_actor, temporal_pair_mask
from sb3_convection.common.torch_layers import GruCore
from sb3_convection.conv_td3 import ConvTD3
from sb3_convection.envs import make_convection_vec_env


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


def test_a_shared_encoder_is_trained_by_the_critic_alone_and_moves_its_target_once(tmp_path):
    env = make_convection_vec_env(SMALL_ID, 1, seed=0, **SMALL, episode_length=20)
    policy_kwargs = {"share_features_extractor": True, "features_extractor_kwargs": {"channels": (4, 8, 8, 8)}}
    model = ConvTD3(
        "CnnGruPolicy", env, learning_starts=16, buffer_size=64, batch_size=4, sequence_length=4, burn_in=1,
        policy_kwargs=policy_kwargs, seed=0, tau=0.25,
    )  # fmt: skip
    assert model.actor.features_extractor is model.critic.features_extractor
    assert model.actor_target.features_extractor is model.critic_target.features_extractor
    encoder = list(model.critic.features_extractor.parameters())
    assert not {id(p) for p in encoder} & {id(p) for group in model.actor.optimizer.param_groups for p in group["params"]}
    model.learn(24)
    # an actor step with a frozen critic leaves the encoder as it was and trains the actor's own layers
    for group in model.critic.optimizer.param_groups:
        group["lr"] = 0.0
    encoder_before = [p.detach().clone() for p in encoder]
    head_before = [p.detach().clone() for p in model.actor.own_parameters()]
    target_before = [p.detach().clone() for p in model.critic_target.features_extractor.parameters()]
    model._train_on_windows(4, update_actor=True)
    assert all(torch.equal(before, p) for before, p in zip(encoder_before, encoder, strict=True))
    assert any(not torch.equal(before, p) for before, p in zip(head_before, model.actor.own_parameters(), strict=True))
    # the target encoder moved by tau once (with the critic's parameters), not twice (again with the actor's)
    for before, online, target in zip(
        target_before, encoder, model.critic_target.features_extractor.parameters(), strict=True
    ):
        torch.testing.assert_close(target, 0.75 * before + 0.25 * online)
    model.save(tmp_path / "shared.zip")
    loaded = ConvTD3.load(tmp_path / "shared.zip", env=env)
    assert loaded.actor.features_extractor is loaded.critic.features_extractor and loaded.actor.detach_features
