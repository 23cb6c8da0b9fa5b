"""The package's extractors with stock SB3 and sb3-contrib algorithms, on-policy ones (orthogonal init) included."""

import gymnasium as gym
import numpy as np
import pytest
import torch
from conftest import SMALL_ID
from sb3_contrib import RecurrentPPO
from stable_baselines3 import A2C, PPO, SAC, TD3

import sb3_convection  # noqa: F401  (registers the environments)
from sb3_convection.common.torch_layers import ConvEncoder, FlowCnnExtractor, LocalPatchExtractor

ON_POLICY = {PPO: "CnnPolicy", A2C: "CnnPolicy", RecurrentPPO: "CnnLstmPolicy"}
OFF_POLICY = {TD3: "CnnPolicy", SAC: "CnnPolicy"}


def first_convolution(model) -> torch.nn.Conv2d:
    owner = model.policy.actor if hasattr(model.policy, "actor") else model.policy  # off-policy: the actor's
    return next(module for module in owner.features_extractor.modules() if isinstance(module, torch.nn.Conv2d))


@pytest.mark.parametrize("extractor", [FlowCnnExtractor, ConvEncoder])
@pytest.mark.parametrize("algorithm", [*ON_POLICY, *OFF_POLICY], ids=lambda cls: cls.__name__)
def test_stock_algorithms_build_and_learn_with_the_extractors(algorithm, extractor):
    env = gym.make(SMALL_ID, compile=False, episode_length=8)
    policy = {**ON_POLICY, **OFF_POLICY}[algorithm]
    kwargs = (
        {"n_steps": 8, "batch_size": 8} if algorithm in (PPO, RecurrentPPO) else {"n_steps": 8} if algorithm is A2C else {}
    )
    if algorithm in OFF_POLICY:
        kwargs = {"buffer_size": 64, "learning_starts": 4, "batch_size": 4}
    model = algorithm(
        policy, env, policy_kwargs={"features_extractor_class": extractor, "normalize_images": False}, seed=0, **kwargs
    )
    model.learn(16)
    convolution = first_convolution(model)
    assert convolution.weight.is_contiguous(memory_format=torch.channels_last)  # the fast layout survives the init
    if algorithm in ON_POLICY:  # SB3's orthogonal initialisation ran, with the extractors' gain sqrt(2) ...
        model = algorithm(
            policy, env, policy_kwargs={"features_extractor_class": extractor, "normalize_images": False}, seed=0, **kwargs
        )
        matrix = first_convolution(model).weight.detach().reshape(convolution.out_channels, -1).double()
        assert torch.allclose(matrix @ matrix.T, 2.0 * torch.eye(convolution.out_channels, dtype=torch.float64), atol=1e-5)
    action, _ = model.predict(env.reset(seed=0)[0], deterministic=True)
    assert action.shape == (10,) and np.all(np.abs(action) <= 1)


def test_the_patch_extractor_survives_the_orthogonal_initialisation():
    space = gym.spaces.Box(-np.inf, np.inf, (4, 16, 9), np.float32)
    extractor = LocalPatchExtractor(space)
    extractor.apply(lambda module: torch.nn.init.orthogonal_(module.weight) if isinstance(module, torch.nn.Conv2d) else None)
    convolution = next(module for module in extractor.modules() if isinstance(module, torch.nn.Conv2d))
    assert convolution.weight.is_contiguous(memory_format=torch.channels_last)
    assert extractor(torch.zeros(2, *space.shape)).shape == (2, extractor.features_dim)
