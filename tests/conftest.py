import os
from pathlib import Path

import pytest
import torch

from sb3_convection.physics.baseline import cached_baseline
from sb3_convection.physics.config import RBCConfig
from sb3_convection.physics.state import FlowState


@pytest.fixture(autouse=True)
def _one_thread():
    # a second intra-op thread rarely helps these small problems and hurts on a loaded machine
    torch.set_num_threads(1)


@pytest.fixture
def small_config() -> RBCConfig:
    return RBCConfig(nx=48, ny=32)


@pytest.fixture(scope="session")
def baseline_cache(tmp_path_factory):
    """A cache of spun-up baselines shared by the session's tests (``SB3_CONVECTION_CACHE`` points to it).

    A fresh one per session, unless ``SB3_CONVECTION_TEST_CACHE`` names a folder to keep spin-ups in across runs.
    """
    kept = os.environ.get("SB3_CONVECTION_TEST_CACHE")
    path = Path(kept) if kept else tmp_path_factory.mktemp("baselines")
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv("SB3_CONVECTION_CACHE", str(path))
        yield path


@pytest.fixture(scope="session")
def fine_baseline(baseline_cache) -> FlowState:
    """The 192x128 uncontrolled state, spun up at the default settings (250 time units, a few minutes), cached."""
    return cached_baseline(RBCConfig(nx=192, ny=128))
