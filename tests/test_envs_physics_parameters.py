"""Non-default physics from the Gym side: baselines spun up and cached on first use, stable under actuation."""

import gymnasium as gym
import numpy as np
import pytest

import sb3_convection  # noqa: F401 (registers the environments)
from sb3_convection.physics import baseline as baseline_module

CAP_ACTIONS = 6  # random actions at the amplitude cap after each reset


def _run_at_the_cap(env: gym.Env) -> list[dict]:
    env.reset(seed=0)
    infos = []
    for _ in range(CAP_ACTIONS):
        _, _, _, truncated, info = env.step(env.action_space.sample())
        infos.append(info)
        assert not truncated
    return infos


def test_a_non_default_ra_spins_up_once_and_is_cached(tmp_path, monkeypatch, caplog):
    monkeypatch.setenv("SB3_CONVECTION_CACHE", str(tmp_path))
    spin_ups = []
    original = baseline_module.spin_up

    def short_spin_up(config, n_rolls=4):  # the mechanics, not the physics: 30 time units instead of 250
        spin_ups.append(config)
        return original(config, 30.0, n_rolls)

    monkeypatch.setattr(baseline_module, "spin_up", short_spin_up)
    kwargs = {"ra": 3e4, "nx": 48, "ny": 32, "episode_length": 10, "compile": False}
    env = gym.make("sb3_convection/RBC-v0", **kwargs)
    env.action_space.seed(0)
    assert len(spin_ups) == 1 and spin_ups[0].ra == 3e4
    assert len(list(tmp_path.glob("rbc_ra30000_pr0.71_48x32_4rolls_*.pt"))) == 1
    infos = _run_at_the_cap(env)
    assert not any(info["simulation_diverged"] for info in infos)
    again = gym.make("sb3_convection/RBC-v0", **kwargs)  # from the cache: no second spin-up
    assert len(spin_ups) == 1
    np.testing.assert_array_equal(again.reset(seed=0)[0], env.reset(seed=0)[0])


def test_a_guard_divergence_truncates_the_episode_and_the_next_reset_is_clean():
    env = gym.make("sb3_convection/RBCSmall-v0", compile=False)
    first, _ = env.reset(seed=0)
    solver = env.unwrapped._batch.solver
    solver.state.scalars[0, 0, 12, 20] = 3.5  # far beyond [T_C, T_H + cap]: a bad solution
    _, _, terminated, truncated, info = env.step(np.zeros(env.action_space.shape, dtype=np.float32))
    assert truncated and not terminated and info["simulation_diverged"]
    observation, _ = env.reset(seed=0)
    np.testing.assert_array_equal(observation, first)
    _, _, _, truncated, info = env.step(np.zeros(env.action_space.shape, dtype=np.float32))
    assert not truncated and not info["simulation_diverged"]


@pytest.mark.slow
@pytest.mark.parametrize("parameters", [{"ra": 3e4}, {"pr": 7.0}, {"nx": 192, "ny": 128}], ids=["ra3e4", "pr7", "192x128"])
def test_non_default_parameters_spin_up_and_stay_stable_under_actuation(parameters, baseline_cache, fine_baseline):
    # the 192x128 baseline is the session's fine_baseline (the same cache); the others spin up here
    env = gym.make("sb3_convection/RBC-v0", **parameters, episode_length=50, compile=False)
    env.action_space.seed(1)
    infos = _run_at_the_cap(env)
    assert not any(info["simulation_diverged"] for info in infos)
    assert all(0.5 < info["nusselt"] < 10.0 for info in infos)
    assert len(list(baseline_cache.glob("*.pt"))) >= 1
