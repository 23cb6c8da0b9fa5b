"""The exploration noise of sb3_convection.common.noise."""

import numpy as np
import pytest
from stable_baselines3.common.noise import VectorizedActionNoise

from sb3_convection.common.noise import DecayingNormalActionNoise


def test_decaying_noise_follows_the_steps_of_all_environments():
    noise = DecayingNormalActionNoise(np.zeros(3), sigma_start=0.1, sigma_end=0.01, decay_episodes=10, episode_length=5)
    vectorized = VectorizedActionNoise(noise, n_envs=5)  # SB3 resets every copy here: no effect on the schedule
    assert vectorized.noises[0].sigma == pytest.approx(0.1)
    for _ in range(4):  # 4 vector steps of 5 environments: 20 steps, 4 episodes of 5
        assert vectorized().shape == (5, 3)
    vectorized.reset()
    assert all(copy.sigma == pytest.approx(0.1 - 0.4 * 0.09) for copy in vectorized.noises)
    for _ in range(100):
        vectorized()
    assert vectorized.noises[3].sigma == pytest.approx(0.01)
    samples = np.stack([noise() for _ in range(4000)])
    assert samples.shape == (4000, 3) and samples.std() == pytest.approx(0.01, rel=0.1)
    with pytest.raises(ValueError, match="decay_episodes"):
        DecayingNormalActionNoise(np.zeros(1), decay_episodes=0)
