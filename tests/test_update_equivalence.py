"""One gradient step of every algorithm and policy gives the recorded losses and gradients.

The reference (``tests/data/update_reference.pt``) was written in float64 by the update of 576b65f, before
its recurrent path was made cheaper: on a fixed batch and fixed weights (below), the logged losses of one
step with an actor update and the gradients of every parameter at the critic's and the actor's optimizer
step. A faster update must give the same to ``1e-6`` relative. Small networks and grids run the same code
path as the paper's. Regenerate the file only when the update's definition changes on purpose::

    PYTHONPATH=$PWD python tests/test_update_equivalence.py --write-reference
"""

from __future__ import annotations

import argparse
from pathlib import Path
from unittest import mock
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium import spaces
from stable_baselines3.common.type_aliases import ReplayBufferSamples

from sb3_convection.common import torch_layers
from sb3_convection.common.buffers import AgentBlockSamples, SequenceSamples
from sb3_convection.conv_td3 import ConvTD3
from sb3_convection.envs import make_marl_vec_env
from sb3_convection.maddpg import MADDPG

REFERENCE = Path(__file__).parent / "data" / "update_reference.pt"
RELATIVE_TOLERANCE = 1e-6
OBSERVATION_SHAPE, N_ACTIONS = (4, 16, 24), 10
WINDOW, BATCH, BLOCKS = 6, 5, 3
SMALL_CHANNELS = (4, 8, 8, 8)
TD3_NETWORKS = {
    "CnnPolicy": {
        "net_arch": {"pi": [], "qf": [16, 16]},
        "features_extractor_kwargs": {"features_dim": 16, "channels": SMALL_CHANNELS},
    },
    "CnnGruPolicy": {
        "net_arch": {"pi": [], "qf": [16, 16]},
        "features_extractor_kwargs": {"channels": SMALL_CHANNELS},
        "hidden_size": 8,
    },
}
MADDPG_NETWORKS = {
    "net_arch": {"pi": [8], "qf": [16, 16]},
    "features_extractor_kwargs": {"channels": (8, 8), "groups": 4},
    "critic_features_extractor_kwargs": {"features_dim": 16, "channels": SMALL_CHANNELS},
}
# name: (algorithm, policy, burn-in, whether windows hold episode starts after their first step)
CASES: dict[str, tuple[str, str, int, bool]] = {
    "conv_td3_gru_starts": ("ConvTD3", "CnnGruPolicy", 2, True),
    "conv_td3_gru_no_starts": ("ConvTD3", "CnnGruPolicy", 2, False),
    "conv_td3_gru_no_burn_in": ("ConvTD3", "CnnGruPolicy", 0, True),
    "conv_td3_cnn": ("ConvTD3", "CnnPolicy", 0, False),
    "maddpg_gru_starts": ("MADDPG", "CnnGruPolicy", 2, True),
    "maddpg_gru_no_starts": ("MADDPG", "CnnGruPolicy", 2, False),
    "maddpg_cnn": ("MADDPG", "CnnPolicy", 0, False),
}


class ShapesEnv(gym.Env):
    """The spaces of a small single-agent task without its simulation: an update needs only the shapes."""

    observation_space = spaces.Box(-np.inf, np.inf, OBSERVATION_SHAPE, np.float32)
    action_space = spaces.Box(-1.0, 1.0, (N_ACTIONS,), np.float32)

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[np.ndarray, dict]:
        return np.zeros(OBSERVATION_SHAPE, np.float32), {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        return np.zeros(OBSERVATION_SHAPE, np.float32), 0.0, False, False, {}


def set_weights(module: torch.nn.Module, rng: np.random.Generator) -> None:
    """Weights drawn in parameter order, independent of any initialisation scheme."""
    with torch.no_grad():
        for name, parameter in module.named_parameters():
            if parameter.dim() > 1:
                values = rng.standard_normal(parameter.shape) / np.sqrt(parameter[0].numel())
            elif "norm" in name or (name.endswith("weight") and parameter.dim() == 1):
                values = 1.0 + 0.1 * rng.standard_normal(parameter.shape)
            else:
                values = 0.3 * rng.standard_normal(parameter.shape)
            parameter.copy_(torch.from_numpy(values))


def streams(rng: np.random.Generator, length: int, batch: int, shape: tuple[int, ...], starts: np.ndarray) -> tuple:
    """Observations and next observations ``(L, B, *shape)`` consistent with the episode starts ``(L, B)``.

    A step's next observation is the following step's observation, except before an episode start, where
    it is the previous episode's last (terminal) observation.
    """
    observations = rng.standard_normal((length + 1, batch, *shape))
    next_observations = observations[1:].copy()
    terminal = starts[1:] > 0
    next_observations[:-1][terminal] = rng.standard_normal((int(terminal.sum()), *shape))
    return observations[:-1], next_observations


def episode_starts(rng: np.random.Generator, length: int, batch: int, inside: bool) -> np.ndarray:
    starts = np.zeros((length, batch))
    starts[0] = rng.random(batch) < 0.4
    if inside:
        for window in range(0, batch, 2):  # every other window holds one start after its first step
            starts[rng.integers(1, length), window] = 1.0
    return starts


def terminations(rng: np.random.Generator, starts: np.ndarray) -> np.ndarray:
    """Episode ends before a start: half true terminations, half time limits (not terminations)."""
    dones = np.zeros_like(starts)
    dones[:-1] = starts[1:] * (rng.random(starts[1:].shape) < 0.5)
    dones[-1] = rng.random(starts.shape[1]) < 0.2
    return dones


def td3_batch(rng: np.random.Generator, recurrent: bool, inside: bool) -> SequenceSamples | ReplayBufferSamples:
    length = WINDOW if recurrent else 1
    starts = episode_starts(rng, length, BATCH, inside)
    observations, next_observations = streams(rng, length, BATCH, OBSERVATION_SHAPE, starts)
    fields = {
        "observations": observations,
        "actions": rng.uniform(-1, 1, (length, BATCH, N_ACTIONS)),
        "next_observations": next_observations,
        "dones": terminations(rng, starts)[..., None],
        "rewards": rng.standard_normal((length, BATCH, 1)),
    }
    tensors = {name: torch.from_numpy(value) for name, value in fields.items()}
    if not recurrent:
        return ReplayBufferSamples(**{name: value[0] for name, value in tensors.items()}, discounts=None)
    hidden = (BATCH, 8)
    return SequenceSamples(
        **tensors,
        episode_starts=torch.from_numpy(starts),
        actor_states=torch.from_numpy(rng.standard_normal(hidden)),
        critic_states=torch.from_numpy(rng.standard_normal(hidden)),
    )


def maddpg_batch(rng: np.random.Generator, model: MADDPG, recurrent: bool, inside: bool) -> AgentBlockSamples:
    length, n_agents = (WINDOW if recurrent else 1), model.n_agents
    block_starts = episode_starts(rng, length, BLOCKS, inside)  # a flow's agents start episodes together
    observation_shape = model.observation_space.shape
    state_shape = model.policy_kwargs["state_space"].shape
    observations, next_observations = streams(
        rng, length, BLOCKS * n_agents, observation_shape, block_starts.repeat(n_agents, 1)
    )
    states, next_states = streams(rng, length, BLOCKS, state_shape, block_starts)
    fields = {
        "observations": observations.reshape(length, BLOCKS, n_agents, *observation_shape),
        "actions": rng.uniform(-1, 1, (length, BLOCKS, n_agents, 1)),
        "next_observations": next_observations.reshape(length, BLOCKS, n_agents, *observation_shape),
        "dones": terminations(rng, block_starts).repeat(n_agents, 1).reshape(length, BLOCKS, n_agents),
        "rewards": rng.standard_normal((length, BLOCKS, n_agents)),
        "states": states,
        "next_states": next_states,
    }
    tensors = {name: torch.from_numpy(value) for name, value in fields.items()}
    if not recurrent:
        return AgentBlockSamples(**{name: value[0] for name, value in tensors.items()})
    return AgentBlockSamples(
        **tensors,
        episode_starts=torch.from_numpy(block_starts.repeat(n_agents, 1).reshape(length, BLOCKS, n_agents)),
        actor_states=torch.from_numpy(rng.standard_normal((BLOCKS, n_agents, 8))),
    )


def one_update(case: str) -> dict[str, Any]:
    """The logged losses and the gradients at each optimizer step of one update with an actor step, in float64."""
    algorithm, policy, burn_in, inside = CASES[case]
    recurrent = "Gru" in policy
    common = {"learning_starts": 100, "sequence_length": WINDOW, "burn_in": burn_in, "max_grad_norm": None, "seed": 0}
    if algorithm == "ConvTD3":
        model = ConvTD3(policy, ShapesEnv(), buffer_size=200, policy_kwargs=TD3_NETWORKS[policy], **common)
    else:
        networks = {**MADDPG_NETWORKS, "hidden_size": 8} if recurrent else MADDPG_NETWORKS
        env = make_marl_vec_env(1, nx=48, ny=32, compile=False)
        model = MADDPG(policy, env, buffer_size=2000, policy_kwargs=networks, **common)
    model.policy.double()
    rng = np.random.default_rng(sorted(CASES).index(case))
    for network in (model.actor, model.critic, model.actor_target, model.critic_target):
        set_weights(network, rng)
    if algorithm == "ConvTD3":
        batch = td3_batch(rng, recurrent, inside)
    else:
        batch = maddpg_batch(rng, model, recurrent, inside)
    sampler = {
        "ConvTD3": "sample_sequences" if recurrent else "sample",
        "MADDPG": "sample_block_windows" if recurrent else "sample_blocks",
    }
    setattr(model.replay_buffer, sampler[algorithm], lambda *args, **kwargs: batch)

    gradients: dict[str, torch.Tensor] = {}
    for label, network in (("critic", model.critic), ("actor", model.actor)):
        step = network.optimizer.step

        def recording_step(*args: Any, _label: str = label, _network: torch.nn.Module = network, _step=step, **kwargs: Any):
            for name, parameter in _network.named_parameters():
                gradients[f"{_label}.{name}"] = parameter.grad.detach().clone()
            return _step(*args, **kwargs)

        network.optimizer.step = recording_step
    torch.manual_seed(0)  # the target policy smoothing noise
    update = model._train_on_windows if recurrent else model._train_on_transitions
    # SB3's preprocessing casts float observations to float32; these are float64 and need no preprocessing
    with mock.patch("stable_baselines3.common.policies.preprocess_obs", lambda observations, *args, **kwargs: observations):
        losses = update(BATCH if algorithm == "ConvTD3" else BLOCKS, True)
    return {"losses": losses, "gradients": gradients}


@pytest.fixture(scope="module")
def reference() -> dict[str, dict[str, Any]]:
    return torch.load(REFERENCE)


@pytest.mark.parametrize("chunk_size", [torch_layers.CPU_CHUNK_SIZE, 7])
@pytest.mark.parametrize("case", sorted(CASES))
def test_one_update_gives_the_recorded_losses_and_gradients(case, chunk_size, reference, monkeypatch):
    monkeypatch.setattr(torch_layers, "CPU_CHUNK_SIZE", chunk_size)  # 7: every encoder pass runs in chunks
    expected, result = reference[case], one_update(case)
    # the update's logs now add the actor's saturated fraction, a measure, not a loss
    assert 0.0 <= result["losses"].pop("saturated_fraction") <= 1.0
    assert result["losses"].keys() == expected["losses"].keys()
    for name, value in expected["losses"].items():
        assert result["losses"][name] == pytest.approx(value, rel=RELATIVE_TOLERANCE), name
    assert result["gradients"].keys() == expected["gradients"].keys()
    for name, gradient in expected["gradients"].items():
        assert gradient.abs().max() > 0, name  # every parameter takes part in the loss of its network
        scale = float(gradient.abs().max())
        torch.testing.assert_close(
            result["gradients"][name], gradient, rtol=RELATIVE_TOLERANCE, atol=RELATIVE_TOLERANCE * scale, msg=name
        )


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--write-reference", action="store_true", help=f"write {REFERENCE.name}")
    if parser.parse_args().write_reference:
        torch.set_num_threads(1)
        REFERENCE.parent.mkdir(exist_ok=True)
        torch.save({case: one_update(case) for case in sorted(CASES)}, REFERENCE)
        print(f"wrote {REFERENCE}")
