import numpy as np
import pytest
from conftest import SMALL
from stable_baselines3 import TD3

from sb3_convection.envs import (
    PDController,
    RandomController,
    RBCEnv,
    SinusoidalController,
    ZeroController,
    evaluate_controller,
)


def test_zero_controller_keeps_the_uncontrolled_steady_state():
    env = RBCEnv(**SMALL, episode_length=4)
    result = evaluate_controller(env, ZeroController(10), n_episodes=2, seed=0)
    baseline = env.reset(seed=0)[1]["nusselt"]
    assert result["n_episodes"] == 2 and len(result["episodes"]) == 2
    episode = result["episodes"][0]
    assert episode["length"] == 4 and not episode["diverged"] and episode["final_rolls"] == 4
    assert np.allclose(episode["nusselt"], baseline, rtol=1e-5)
    assert episode["time"] == [1.5, 3.0, 4.5, 6.0]
    assert result["mean_nusselt_depth"] == pytest.approx(2 * result["mean_nusselt"])
    assert episode["return"] == pytest.approx(sum(2.67 - n for n in episode["nusselt"]), rel=1e-6)


def test_pd_controller_lowers_the_nusselt_number():
    zero = evaluate_controller(RBCEnv(**SMALL, episode_length=20), ZeroController(10), seed=0)
    pd = evaluate_controller(RBCEnv(**SMALL, episode_length=20), PDController(10), seed=0)
    assert pd["final_nusselt"] < 0.92 * zero["final_nusselt"]


def test_pd_controller_sign_and_derivative():
    controller = PDController(10, proportional_gain=1.0, derivative_gain=1.5, action_duration=1.5)
    observation = np.zeros((4, 16, 24), dtype=np.float32)
    observation[0, 8, :3] = 0.3  # a warm plume above segment 0 at mid-height
    action, _ = controller.predict(observation, episode_start=np.ones(1, dtype=bool))
    anomaly = controller.sensed_anomaly(observation)
    assert action[0] < 0 and np.allclose(action, -anomaly)  # no derivative on the first step
    action, _ = controller.predict(observation, state=np.zeros(10), episode_start=np.zeros(1, dtype=bool))
    assert np.allclose(action, np.clip(-2 * anomaly, -1, 1), atol=1e-6)


def test_open_loop_controllers():
    random = RandomController(10, seed=0)
    first = random.predict(None)[0]
    assert first.shape == (10,) and np.all(np.abs(first) <= 1)
    assert np.array_equal(first, RandomController(10, seed=0).predict(None)[0])
    pattern = SinusoidalController(10, wavenumber=2, amplitude=0.5).predict(None)[0]
    assert np.abs(pattern).max() <= 0.5 and abs(pattern.sum()) < 1e-6
    assert np.allclose(pattern[:5], pattern[5:])  # two periods along the wall


def test_travelling_pattern_moves_one_segment_per_step_and_restarts_with_the_episode():
    # 8 segments, one wavelength per 12 time units of 1.5 per step: the pattern moves one segment per step
    controller = SinusoidalController(8, wavenumber=1, amplitude=0.75, period=12.0, action_duration=1.5)
    first, state = controller.predict(None, state=None, episode_start=np.ones(1, dtype=bool))
    assert np.allclose(first, SinusoidalController(8, wavenumber=1, amplitude=0.75).predict(None)[0])
    action = first
    for step in range(1, 9):
        action, state = controller.predict(None, state=state, episode_start=np.zeros(1, dtype=bool))
        assert np.allclose(action, np.roll(first, step), atol=1e-6)
    assert np.allclose(action, first, atol=1e-6)  # a whole period later
    restarted, state = controller.predict(None, state=state, episode_start=np.ones(1, dtype=bool))
    assert np.allclose(restarted, first) and state == 1
    with pytest.raises(ValueError, match="period"):
        SinusoidalController(8, period=0.0)


def test_recurrent_state_is_carried_and_reset_at_episode_starts():
    class CountingPolicy:
        def __init__(self) -> None:
            self.starts: list[bool] = []

        def predict(self, observation, state=None, episode_start=None, deterministic=True):
            self.starts.append(bool(episode_start[0]))
            count = 0 if episode_start[0] else state + 1
            assert episode_start[0] or state is not None
            return np.zeros(10, dtype=np.float32), count

    policy = CountingPolicy()
    evaluate_controller(RBCEnv(**SMALL, episode_length=3), policy, n_episodes=2)
    assert policy.starts == [True, False, False, True, False, False]


def test_trained_models_evaluate_like_controllers():
    env = RBCEnv(**SMALL, episode_length=2)
    model = TD3("MlpPolicy", env, policy_kwargs={"net_arch": [8]}, seed=0)
    result = evaluate_controller(env, model, n_episodes=1, seed=0)
    assert result["episodes"][0]["length"] == 2 and np.isfinite(result["mean_nusselt"])
