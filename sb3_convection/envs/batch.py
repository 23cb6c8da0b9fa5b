"""``B`` convection-control environments advanced as one solver batch.

This is the engine under every environment of the package: the Gymnasium env is a batch of one, the
SB3 VecEnv a batch of ``n_envs``, the multi-agent envs batches of flow copies whose agents share a wall.
It owns the episode bookkeeping (actions taken, truncation, divergence), so all of them behave alike.

Observation (``ConvectionTask.observation_shape``, float32, channels first): the fields at the cell
centres, averaged over ``f x f`` blocks of cells (``f = observation_downsample``, 2 by default: 96x64 to
48x32), in rows from the bottom wall up:

* channel 0: ``(T - (T_H + T_C) / 2) / (T_H - T_C)``, so -0.5 at the top wall and +0.5 at the mean bottom wall;
* channels 1, 2: ``u`` and ``v`` in free-fall units (order 1 already; ``u`` averaged from the faces);
* channel 3, double-diffusive convection only: the salinity ``S / dS - 1/2``, +0.5 in the salty bottom layer
  and -0.5 in the fresh top one at the start of an episode;
* the last channel (optional): the previous action after clipping, zero mean and cap (``a~``), each column
  holding the value of the segment that contains its centre (zero after a reset).

Besides the Nusselt numbers, a double-diffusive batch measures the salinity (:data:`SALINITY_DIAGNOSTICS`: the
three Sherwood numbers of :mod:`sb3_convection.physics.diagnostics` and the variance ``sigma_S^2``).
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
import torch
import torch.nn.functional as F

from sb3_convection.envs.actuation import WallActuation
from sb3_convection.envs.task import ConvectionTask
from sb3_convection.physics import (
    BoussinesqSolver,
    FlowConfig,
    FlowState,
    SimulationDiverged,
    local_nusselt,
    nusselt,
    roll_count,
    scalar_variance,
    sherwood_dissipation,
    sherwood_midplane,
    sherwood_volume,
)
from sb3_convection.physics.baseline import cached_baseline
from sb3_convection.physics.diagnostics import HALF_HEIGHT

logger = logging.getLogger(__name__)

Tensor = torch.Tensor

SALINITY = "S"  # the name of the salinity among a config's scalars
# the info keys of a flow with salinity, and the diagnostics of the state they hold, ``(B,)`` each
SALINITY_DIAGNOSTICS: dict[str, Callable[[FlowState, FlowConfig], Tensor]] = {
    "sherwood_volume": sherwood_volume,
    "sherwood_midplane": sherwood_midplane,
    "sherwood_dissipation": sherwood_dissipation,
    "salinity_variance": scalar_variance,
}


def check_actions(actions: np.ndarray | Tensor, expected_shape: tuple[int, ...]) -> np.ndarray:
    """The actions as float64, or a ``ValueError`` for a wrong shape, a complex or a non-finite value."""
    array = np.asarray(actions.detach().cpu() if isinstance(actions, Tensor) else actions)
    if np.iscomplexobj(array):  # float64 would drop the imaginary part with only a warning
        raise ValueError(f"actions must be real, got complex values {array.tolist()}")
    if not (np.issubdtype(array.dtype, np.number) or array.dtype == np.bool_):
        raise ValueError(f"actions must be numbers, got an array of {array.dtype}")
    array = array.astype(np.float64)
    if array.shape != expected_shape:
        raise ValueError(f"actions must have shape {expected_shape}, got {array.shape}")
    if not np.isfinite(array).all():
        raise ValueError(f"actions must be finite, got NaN or inf in {array.tolist()}")
    return array


@dataclass
class BatchStep:
    """What one action period produced for every environment of the batch.

    :param observation: ``(B, C, h, w)`` float32.
    :param nusselt: ``(B,)`` paper normalisation (conduction = 0.5).
    :param local_nusselt: ``(B, N)`` per segment, paper normalisation.
    :param rolls: ``(B,)`` number of convection rolls.
    :param truncated: ``(B,)`` the episode ended (time limit or divergence).
    :param diverged: ``(B,)`` the simulation diverged during this period.
    :param salinity: ``(B,)`` per key of :data:`SALINITY_DIAGNOSTICS` (none without salinity).
    """

    observation: np.ndarray
    nusselt: np.ndarray
    local_nusselt: np.ndarray
    rolls: np.ndarray
    truncated: np.ndarray
    diverged: np.ndarray
    salinity: dict[str, np.ndarray] = field(default_factory=dict)

    def update(self, other: BatchStep, indices: np.ndarray | list[int]) -> None:
        """Take the measurements (observation, Nusselt numbers, rolls, salinity) of ``indices`` from ``other``."""
        for name in ("observation", "nusselt", "local_nusselt", "rolls"):
            getattr(self, name)[indices] = getattr(other, name)[indices]
        for key, values in self.salinity.items():
            values[indices] = other.salinity[key][indices]

    def measured_copy(self, truncated: np.ndarray, diverged: np.ndarray) -> BatchStep:
        """A copy of the measurements with the episode flags ``truncated`` and ``diverged``."""
        salinity = {key: values.copy() for key, values in self.salinity.items()}
        measured = (self.observation, self.nusselt, self.local_nusselt, self.rolls)
        return BatchStep(*(values.copy() for values in measured), truncated, diverged, salinity)


class ConvectionBatch:
    """``batch_size`` independent episodes of ``task`` stepped together.

    :param task: the environment parameters.
    :param batch_size: number of simultaneous episodes.
    """

    def __init__(self, task: ConvectionTask, batch_size: int = 1) -> None:
        self.task = task
        self.config = task.physics
        names = [spec.name for spec in self.config.scalars]
        self._salinity_index = names.index(SALINITY) if SALINITY in names else None
        self.batch_size = batch_size
        dtype = task.torch_dtype
        self.solver = BoussinesqSolver(
            self.config, batch_size, task.time_scheme, device=task.device, dtype=dtype, compile=task.compile
        )
        if task.baseline is not None:
            baseline, _ = FlowState.load(task.baseline, self.config)
        else:
            baseline = cached_baseline(self.config)
        self.baseline = baseline.to(device=task.device)  # one start state, or several to draw from
        self.actuation = WallActuation(
            self.config.nx,
            task.n_segments,
            task.amplitude_cap,
            task.smoothing_fraction,
            task.action_scale,
            dtype=dtype,
            device=task.device,
        )
        n_columns = task.observation_shape[-1]
        centres = (torch.arange(n_columns, dtype=torch.float64) + 0.5) / n_columns
        owner = torch.floor(centres * task.n_segments).long()
        self._column_segments = F.one_hot(owner, task.n_segments).to(dtype=dtype, device=task.device)
        self.previous_actions = torch.zeros(batch_size, task.n_segments, dtype=dtype, device=task.device)
        self.elapsed_steps = np.zeros(batch_size, dtype=np.int64)
        self.last_advance_steps = 0  # solver steps of the last action period (the most over the batch)
        self.finished = np.ones(batch_size, dtype=bool)  # no episode has started yet
        self.solver.reset(self._start_states([0], [0]))
        self._last = self._measure()
        self._last.observation = self.observe()

    # ----------------------------------------------------------------------------------------------
    def draw_start(self, rng: np.random.Generator) -> tuple[int, int]:
        """A new episode's start drawn from an environment's ``rng``: its shift in cells (``task.random_shift``,
        else 0) and its state among the baseline's (the first, where the baseline holds one)."""
        shift = int(rng.integers(self.config.nx)) if self.task.random_shift else 0
        state = int(rng.integers(self.baseline.batch_size)) if self.baseline.batch_size > 1 else 0
        return shift, state

    def reset(
        self, indices: Sequence[int], shifts: Sequence[int] | None = None, states: Sequence[int] | None = None
    ) -> np.ndarray:
        """Start new episodes in ``indices`` from the baseline's ``states``, rolled by ``shifts`` cells in x.

        :return: the observations of the reset environments, ``(len(indices), C, h, w)``.
        """
        indices = list(indices)
        shifts = [0] * len(indices) if shifts is None else [int(shift) for shift in shifts]
        states = [0] * len(indices) if states is None else [int(state) for state in states]
        self.solver.reset_envs(indices, self._start_states(shifts, states))
        self.previous_actions[indices] = 0.0
        self.elapsed_steps[indices] = 0
        self.finished[indices] = False
        measured = self._measure()
        measured.observation = self.observe()
        self._last.update(measured, indices)
        return measured.observation[indices]

    def step(self, actions: np.ndarray | Tensor) -> BatchStep:
        """Apply one action per segment and environment, ``(B, N)``, for ``task.action_duration``.

        Actions are clipped to [-1, 1]. An environment whose simulation diverges (any
        :class:`~sb3_convection.physics.SimulationDiverged`: a velocity blowing up, or a temperature outside
        its maximum-principle bounds, the sign of a bad solution before it explodes) keeps its last valid
        observation and Nusselt numbers, is truncated and reported in ``diverged``; the others are
        unaffected (their step is recomputed from the same state).
        """
        task = self.task
        array = check_actions(actions, (self.batch_size, task.n_segments))
        if self.finished.any():
            finished = np.flatnonzero(self.finished).tolist()
            raise RuntimeError(
                f"the episodes of environment(s) {finished} have ended or never started: reset them before stepping"
            )
        constrained = self.actuation.constrain(torch.from_numpy(array))
        wall = self.config.t_bottom + self.actuation.profile(constrained)
        diverged = np.zeros(self.batch_size, dtype=bool)
        while True:
            parked = torch.from_numpy(diverged).to(wall.device)[:, None]
            self.solver.set_bottom_temperature(torch.where(parked, self.config.t_bottom, wall))
            try:
                self.last_advance_steps = self.solver.advance(task.action_duration)
                break
            except SimulationDiverged as error:
                logger.warning("%s; truncating the episode(s) of environment(s) %s", error, error.env_indices)
                diverged[error.env_indices] = True
                # the solver kept the state from before the advance: park the diverged environments on the
                # baseline so the batch can be recomputed (they are reset before they step again)
                self.solver.reset_envs(error.env_indices, self._start_states([0], [0]))
        self.previous_actions = torch.where(parked, self.previous_actions, constrained)
        self.elapsed_steps += 1
        measured = self._measure()
        measured.observation = self.observe()
        self._last.update(measured, np.flatnonzero(~diverged))
        truncated = diverged | (self.elapsed_steps >= task.episode_length)
        self.finished |= truncated
        return self._last.measured_copy(truncated, diverged)

    # ----------------------------------------------------------------------------------------------
    def observe(self) -> np.ndarray:
        """Observations of every environment, ``(B, C, h, w)`` float32 (see the module docstring)."""
        state, config, factor = self.solver.state, self.config, self.task.observation_downsample
        temperature = (state.temperature - 0.5 * (config.t_bottom + config.t_top)) / config.delta_t
        u = 0.5 * (state.u + torch.roll(state.u, -1, dims=-1))
        v = 0.5 * (state.v[:, 1:] + state.v[:, :-1])
        channels = [temperature, u, v]
        if self._salinity_index is not None:
            channels.append(state.scalars[:, self._salinity_index] / config.delta_s - 0.5)
        fields = torch.stack(channels, dim=1)
        if factor > 1:
            fields = F.avg_pool2d(fields, factor)
        if self.task.previous_action_channel:
            columns = self.previous_actions @ self._column_segments.T
            fields = torch.cat((fields, columns[:, None, None, :].expand(-1, 1, fields.shape[-2], -1)), dim=1)
        return fields.to(torch.float32).cpu().numpy()

    def _measure(self) -> BatchStep:
        state = self.solver.state
        values = nusselt(state, self.config).double().cpu().numpy()
        local = local_nusselt(state, self.config, self.task.n_segments, self.task.local_nusselt_wall)
        salinity = {}
        if self._salinity_index is not None:
            for key, diagnostic in SALINITY_DIAGNOSTICS.items():
                salinity[key] = diagnostic(state, self.config).double().cpu().numpy()
        empty = np.zeros(self.batch_size, dtype=bool)
        local_values = local.double().cpu().numpy()
        return BatchStep(np.empty(0, np.float32), values, local_values, roll_count(state), empty, empty, salinity)

    def _start_states(self, shifts: list[int], states: list[int]) -> FlowState:
        """The baseline's ``states``, each rolled by its shift in x."""
        if max(states, default=0) >= self.baseline.batch_size:
            raise ValueError(f"start states {states}: the baseline holds {self.baseline.batch_size}")

        def roll(tensor: Tensor) -> Tensor:
            if tensor.dim() == 1:  # per environment: the time, the previous step
                return tensor[states].clone()
            return torch.stack(
                [torch.roll(tensor[state], shift, dims=-1) for state, shift in zip(states, shifts, strict=True)]
            )

        return self.baseline.map(roll)

    def info(self, index: int, step: BatchStep | None = None) -> dict:
        """The info dict of environment ``index`` (after ``step``, or after a reset)."""
        source = step or self._last
        return {
            "nusselt": float(source.nusselt[index]),
            "nusselt_depth": float(source.nusselt[index] * self.config.ly / HALF_HEIGHT),
            "local_nusselt": source.local_nusselt[index].copy(),
            "time": float(self.elapsed_steps[index] * self.task.action_duration),
            "rolls": int(source.rolls[index]),
            "simulation_diverged": bool(step is not None and step.diverged[index]),
            **{key: float(values[index]) for key, values in source.salinity.items()},
        }

    def flow_state(self, index: int) -> FlowState:
        """A copy of environment ``index``'s flow state (one environment)."""
        return self.solver.state.map(lambda t: t[index : index + 1].clone())


__all__ = ["SALINITY_DIAGNOSTICS", "BatchStep", "ConvectionBatch", "check_actions"]
