"""Fixtures and the helpers shared by several test files (``from conftest import SMALL, trainable``)."""

import os
from pathlib import Path

import pytest
import torch

from sb3_convection.physics.baseline import cached_baseline
from sb3_convection.physics.config import RBCConfig
from sb3_convection.physics.state import FlowState

SMALL = {"nx": 48, "ny": 32, "compile": False}  # environment kwargs: the small grid, the eager solver
SMALL_ID = "sb3_convection/RBCSmall-v0"  # the registered small-grid single-agent task
SMALL_MARL_ID = "sb3_convection/RBCMarlSmall-v0"
CONFIGS = Path(__file__).parents[1] / "sb3_convection" / "zoo_configs"  # the shipped zoo configs
NO_PENALTIES = {"zero_mean_coef": 0.0, "spatial_smoothness_coef": 0.0, "temporal_smoothness_coef": 0.0, "energy_coef": 0.0}


def trainable(module: torch.nn.Module) -> int:
    """The number of trainable parameters of ``module``."""
    return sum(p.numel() for p in module.parameters() if p.requires_grad)


def user_error(capsys, function, *args) -> str:
    """The one line a command prints for a user's mistake (status 2, no traceback)."""
    with pytest.raises(SystemExit) as exit_info:
        function(*args)
    assert exit_info.value.code == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), lines
    return lines[0]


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


@pytest.fixture
def compile_counters():
    """torch.compile's counters, zeroed after emptying its caches, so they count what the test itself compiles.

    ``counters["stats"]["unique_graphs"]`` counts the graphs dynamo captured and ``counters["graph_break"]``
    the breaks that left code between graphs to run eagerly: a compiled callable that falls back to eager
    (compilation skipped or its error swallowed) shows here and not in the results.
    """
    from torch._dynamo.utils import counters

    torch._dynamo.reset()
    counters.clear()
    yield counters
    torch._dynamo.reset()


def assert_compiled_whole(counters, graphs: int) -> None:
    """Dynamo captured ``graphs`` graphs since :func:`compile_counters` zeroed ``counters``, every frame whole."""
    assert counters["stats"]["unique_graphs"] == graphs, f"graphs captured: {dict(counters['stats'])}"
    assert not counters["graph_break"], f"graph breaks: {dict(counters['graph_break'])}"
    assert counters["frames"]["ok"] == counters["frames"]["total"] == graphs, f"frames: {dict(counters['frames'])}"
