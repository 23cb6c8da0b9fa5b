import pytest
import torch

from sb3_convection.physics.config import RBCConfig


@pytest.fixture(autouse=True)
def _one_thread():
    # a second intra-op thread rarely helps these small problems and hurts on a loaded machine
    torch.set_num_threads(1)


@pytest.fixture
def small_config() -> RBCConfig:
    return RBCConfig(nx=48, ny=32)
