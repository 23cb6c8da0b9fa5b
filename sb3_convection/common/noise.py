"""Exploration noise whose scale decays over a number of episodes (paper, Table 1: 0.1 to 0.01 over 100)."""

from __future__ import annotations

import copy
from typing import Any

import numpy as np
from stable_baselines3.common.noise import ActionNoise


class SampleCounter:
    """Noise samples drawn so far, shared by the per-environment copies of one noise."""

    def __init__(self) -> None:
        self.value = 0


class DecayingNormalActionNoise(ActionNoise):
    """Gaussian noise with ``sigma`` going linearly from ``sigma_start`` to ``sigma_end`` over ``decay_episodes``.

    Progress is counted in samples, one per environment step, over all environments: SB3's
    ``VectorizedActionNoise`` copies share one :class:`SampleCounter`, so ``n_envs`` environments decay the
    noise ``n_envs`` times faster per vector step, as the paper's single environment would over the same
    number of episodes. ``reset()`` does nothing: SB3 calls it when the noise is vectorised, at every
    ``learn()`` and at episode ends, none of which should move the schedule. The counter is saved with the
    model, so a resumed training continues the schedule.

    :param mean: noise mean, one value per action dimension.
    :param sigma_start: standard deviation at the start.
    :param sigma_end: standard deviation after ``decay_episodes`` episodes.
    :param decay_episodes: episodes over which ``sigma`` decays.
    :param episode_length: steps per episode (200 for ``sb3_convection/RBC-v0``).
    :param dtype: dtype of the samples.
    """

    def __init__(
        self,
        mean: np.ndarray,
        sigma_start: float = 0.1,
        sigma_end: float = 0.01,
        decay_episodes: int = 100,
        episode_length: int = 200,
        dtype: np.dtype | type = np.float32,
    ) -> None:
        if sigma_start < 0 or sigma_end < 0:
            raise ValueError(f"noise scales must be non-negative, got {sigma_start} and {sigma_end}")
        if decay_episodes < 1 or episode_length < 1:
            raise ValueError(f"decay_episodes and episode_length must be positive, got {decay_episodes} and {episode_length}")
        self._mean = np.asarray(mean, dtype=np.float64)
        self.sigma_start = sigma_start
        self.sigma_end = sigma_end
        self.decay_steps = decay_episodes * episode_length
        self._dtype = dtype
        self.samples = SampleCounter()
        super().__init__()

    @property
    def sigma(self) -> float:
        """The standard deviation of the next sample."""
        fraction = min(self.samples.value / self.decay_steps, 1.0)
        return self.sigma_start + fraction * (self.sigma_end - self.sigma_start)

    def __call__(self) -> np.ndarray:
        sample = np.random.normal(self._mean, self.sigma).astype(self._dtype)
        self.samples.value += 1
        return sample

    def __deepcopy__(self, memo: dict[int, Any]) -> DecayingNormalActionNoise:
        clone = copy.copy(self)  # shares the sample counter
        clone._mean = self._mean.copy()
        return clone

    def __repr__(self) -> str:
        return (
            f"DecayingNormalActionNoise(sigma {self.sigma_start} -> {self.sigma_end} over {self.decay_steps} steps, "
            f"now {self.sigma:.4g} after {self.samples.value})"
        )
