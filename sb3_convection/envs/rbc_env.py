"""The single-agent Gymnasium environment: ``sb3_convection/RBC-v0`` (paper, sections 3.1, 3.3 and 3.4) and
``sb3_convection/DDC-v0`` (section 7)."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import matplotlib
import numpy as np
from gymnasium import spaces

from sb3_convection.envs.batch import ConvectionBatch, check_actions
from sb3_convection.envs.task import ConvectionTask
from sb3_convection.physics import FlowConfig, FlowState

RENDER_SCALE = 4  # pixels per solver cell


def temperature_image(state: FlowState, config: FlowConfig, index: int = 0) -> np.ndarray:
    """An RGB image ``(ny * 4, nx * 4, 3)`` uint8 of one environment's temperature, the top wall on top."""
    temperature = state.temperature[index].detach().double().cpu().numpy()
    normalised = (temperature - config.t_top) / config.delta_t  # 0 at the top wall, 1 at the mean bottom wall
    colours = matplotlib.colormaps["RdBu_r"](np.clip(normalised, 0.0, 1.0)[::-1], bytes=True)[..., :3]
    return np.repeat(np.repeat(colours, RENDER_SCALE, axis=0), RENDER_SCALE, axis=1)


def observation_space(task: ConvectionTask) -> spaces.Box:
    """Unbounded float32 fields (velocities have no a-priori bound), channels first."""
    return spaces.Box(-np.inf, np.inf, shape=task.observation_shape, dtype=np.float32)


def action_space(n_actions: int) -> spaces.Box:
    return spaces.Box(-1.0, 1.0, shape=(n_actions,), dtype=np.float32)


class RBCEnv(gym.Env[np.ndarray, np.ndarray]):
    """Convection controlled through ``N`` bottom-wall segments by one agent: Rayleigh-Benard (``RBC-v0``) or,
    with ``flow="ddc"``, double-diffusive (``DDC-v0``, :data:`~sb3_convection.envs.task.DDC_TASK`).

    Each step holds the wall temperature ``T_H + dT(x)`` made from the action (clipped to [-1, 1], zero
    mean, capped, smoothed: :mod:`sb3_convection.envs.actuation`) for ``action_duration`` time units and
    returns the reward ``m (n_shift - Nu)`` (``m (Nu - n_shift)`` with ``objective="maximise"``, as in
    ``DDC-v0``: ``Nu - 10.44``), with the instantaneous Nu at the end of the step in the paper's normalisation.
    The observation is documented in :mod:`sb3_convection.envs.batch`. Episodes start from the uncontrolled
    steady state (for DDC: the spun-up flow with fresh salt layers, :mod:`sb3_convection.physics.baseline`) and
    are truncated after ``episode_length`` actions; they never terminate.

    ``info`` holds ``nusselt`` (paper normalisation), ``nusselt_depth`` (conduction = 1),
    ``local_nusselt`` (per segment, paper normalisation), ``time`` (since the episode's start), ``rolls``
    and ``simulation_diverged``; with salinity also ``sherwood_volume``, ``sherwood_midplane``,
    ``sherwood_dissipation`` and ``salinity_variance`` (:func:`~sb3_convection.physics.sherwood_volume` and the
    others). A diverging simulation truncates the episode with the last valid observation and
    ``simulation_diverged=True``; the next reset starts clean.

    :param render_mode: ``"rgb_array"`` or ``None``.
    :param task_kwargs: the parameters of :class:`ConvectionTask`.
    """

    metadata: dict[str, Any] = {"render_modes": ["rgb_array"], "render_fps": 10}  # noqa: RUF012

    def __init__(self, render_mode: str | None = None, **task_kwargs: Any) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']} or None, got {render_mode!r}")
        self.render_mode = render_mode
        self.task = ConvectionTask.from_kwargs(**task_kwargs)
        self._batch = ConvectionBatch(self.task, 1)
        self.observation_space = observation_space(self.task)
        self.action_space = action_space(self.task.n_segments)

    @property
    def config(self) -> FlowConfig:
        return self._batch.config

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        shift, state = self._batch.draw_start(self.np_random)
        observation = self._batch.reset([0], [shift], [state])[0]
        return observation, self._batch.info(0)

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        action = check_actions(action, (self.task.n_segments,))
        result = self._batch.step(action[None])
        reward = float(self.task.reward(result.nusselt)[0])
        return result.observation[0], reward, False, bool(result.truncated[0]), self._batch.info(0, result)

    def render(self) -> np.ndarray | None:
        if self.render_mode is None:
            gym.logger.warn("render() was called without a render_mode; pass render_mode='rgb_array'")
            return None
        return temperature_image(self._batch.solver.state, self.config)

    def flow_state(self) -> FlowState:
        """A copy of the current flow state (for analysis, or to save with :meth:`FlowState.save`)."""
        return self._batch.flow_state(0)
