"""The parameters of the control task, shared by the single-agent, batched and multi-agent environments."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, Literal

import torch

from sb3_convection.physics import DDCConfig, FlowConfig, RBCConfig, SchemeConfig
from sb3_convection.physics.baseline import case_scheme
from sb3_convection.physics.config import HeightUnit

Tensor = torch.Tensor

Objective = Literal["minimise", "maximise"]
Flow = Literal["rbc", "ddc"]
# the fields that describe one flow only; the other flow's task leaves them at their defaults
FLOW_FIELDS: dict[str, tuple[str, ...]] = {"rbc": ("lx", "ly"), "ddc": ("height_unit", "aspect", "le", "n_rho")}


@dataclass(frozen=True)
class ConvectionTask:
    """Every parameter of a convection-control environment, with the defaults of the paper's RBC task (sections 2-3).

    The environments take these as keyword arguments (``gym.make("sb3_convection/RBC-v0", n_segments=5)``);
    an unknown keyword is an error that names it. ``flow`` chooses the physics: Rayleigh-Benard convection
    (:class:`~sb3_convection.physics.RBCConfig`) or double-diffusive convection
    (:class:`~sb3_convection.physics.DDCConfig`, paper section 7), whose task's parameters are :data:`DDC_TASK`
    (the registered keywords of ``sb3_convection/DDC-v0``). The fields of one flow only (``lx``, ``ly`` for RBC;
    ``height_unit``, ``aspect``, ``le``, ``n_rho`` for DDC) must keep their defaults under the other.

    :param flow: ``"rbc"`` or ``"ddc"``.
    :param nx: solver cells in x.
    :param ny: solver cells in y.
    :param ra: Rayleigh number on the length unit (RBC: the half-height; DDC: see ``height_unit``).
    :param pr: Prandtl number.
    :param lx: RBC channel length (periodic).
    :param ly: RBC channel depth.
    :param height_unit: DDC: the length unit on which ``ra`` and the Nusselt and Sherwood numbers are defined,
        ``"full"`` (the cavity's height, ``ly = 1``) or ``"half"`` (its half-height, ``ly = 2``, as in RBC).
    :param aspect: DDC: the cavity's width over its height.
    :param le: DDC: Lewis number ``kappa_T / kappa_S``.
    :param n_rho: DDC: buoyancy ratio ``beta_S dS / (beta_T dT)``.
    :param n_segments: actuated bottom-wall segments ``N`` (one action each; one agent each in the
        multi-agent env).
    :param action_duration: simulated time units per action (the actuation is held over it).
    :param episode_length: actions per episode; the episode is then truncated (a time limit, not a
        terminal state).
    :param objective: ``"minimise"`` (the paper) or ``"maximise"`` the Nusselt number.
    :param n_shift: reward offset ``n_shift`` of eq. 11.
    :param reward_scale: ``m`` of eq. 11.
    :param local_weight: ``beta`` of eq. 11, the weight of a segment's local Nu in its reward. The
        single-agent reward ignores it (it has no per-segment reward); the multi-agent default is 0.0015.
    :param local_nusselt_wall: the wall(s) over which the local Nu of a segment is taken: ``"both"``
        (the segment's x-range on both walls, as eq. 4 locally), ``"bottom"`` or ``"top"``.
    :param observation: what an agent of the multi-agent environments observes: ``"patch"``, its local patch
        of three segments (the paper's), or ``"recentred"``, the whole observation rolled in x so that its
        own segment is in the middle (Vignon et al.'s multi-agent formulation). The single-agent
        environment ignores it.
    :param amplitude_cap: ``C`` of eq. 10.
    :param smoothing_fraction: width of the Hermite transitions as a fraction of a segment.
    :param action_scale: wall temperature per unit of action (1:1 by default).
    :param previous_action_channel: add the observation channel holding the previous action.
    :param observation_downsample: averaging factor from the solver grid to the observation.
    :param random_shift: start each episode from the baseline shifted by a random whole number of cells
        in x (periodic), drawn from the environment's seeded generator.
    :param scheme: solver time scheme (``"ab2cn"``, ``"paper"``); the full-height DDC runs ``"ab2cn"`` with its
        x-diffusion implicit too (:func:`~sb3_convection.physics.baseline.case_scheme`).
    :param cfl: target Courant number of the solver's adaptive step; ``None`` keeps the scheme's default
        (see :class:`~sb3_convection.physics.SchemeConfig`).
    :param dtype: solver precision, ``"float32"`` or ``"float64"``.
    :param device: torch device of the solver.
    :param compile: compile the solver step with ``torch.compile`` (a warm-up on first use per batch size, then
        cheaper steps; the README's "Speed" section has the measured figures).
    :param baseline: path of a state file (:meth:`FlowState.save`) to start episodes from; by default the
        shipped uncontrolled state of the grid, or a spin-up cached on first use for other parameters
        (:mod:`sb3_convection.physics.baseline`; for DDC the spun-up flow with the two fresh salt layers).
        A file of several environments' states (:meth:`FlowState.concatenate`) is a set of starts: each
        episode starts from one of them drawn from the environment's seeded generator (after its shift).
    """

    flow: Flow = "rbc"
    nx: int = 96
    ny: int = 64
    ra: float = 1e4
    pr: float = 0.71
    lx: float = 2 * math.pi
    ly: float = 2.0
    height_unit: HeightUnit = "full"
    aspect: float = 1.0 / 3.0
    le: float = 100.0
    n_rho: float = 0.167
    n_segments: int = 10
    action_duration: float = 1.5
    episode_length: int = 200
    objective: Objective = "minimise"
    n_shift: float = 2.67
    reward_scale: float = 1.0
    local_weight: float = 0.0
    local_nusselt_wall: str = "both"
    observation: str = "patch"
    amplitude_cap: float = 0.75
    smoothing_fraction: float = 0.1
    action_scale: float = 1.0
    previous_action_channel: bool = True
    observation_downsample: int = 2
    random_shift: bool = False
    scheme: str = "ab2cn"
    cfl: float | None = None
    dtype: str = "float32"
    device: str = "cpu"
    compile: bool = True
    baseline: str | None = None

    def __post_init__(self) -> None:
        self._check_types()
        self._check_flow_fields()
        if self.objective not in ("minimise", "maximise"):
            raise ValueError(f"objective must be 'minimise' or 'maximise', got {self.objective!r}")
        if self.dtype not in ("float32", "float64"):
            raise ValueError(f"dtype must be 'float32' or 'float64', got {self.dtype!r}")
        if self.local_nusselt_wall not in ("both", "bottom", "top"):
            raise ValueError(f"local_nusselt_wall must be 'both', 'bottom' or 'top', got {self.local_nusselt_wall!r}")
        if self.observation not in ("patch", "recentred"):
            raise ValueError(f"observation must be 'patch' or 'recentred', got {self.observation!r}")
        if self.n_segments < 1 or self.episode_length < 1:
            raise ValueError(
                f"n_segments and episode_length must be positive, got n_segments={self.n_segments}, "
                f"episode_length={self.episode_length}"
            )
        for name in ("ra", "pr", "lx", "ly", "aspect", "le", "action_scale", "reward_scale"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive finite number, got {value}")
        if not 0.0 < self.amplitude_cap <= 1.0:
            raise ValueError(f"amplitude_cap must be in (0, 1], got {self.amplitude_cap}")
        if not 0.0 <= self.smoothing_fraction < 1.0:
            raise ValueError(f"smoothing_fraction must be in [0, 1), got {self.smoothing_fraction}")
        if not (math.isfinite(self.action_duration) and self.action_duration > 0):
            raise ValueError(f"action_duration must be positive, got {self.action_duration}")
        factor = self.observation_downsample
        if factor < 1 or self.nx % factor or self.ny % factor:
            raise ValueError(f"observation_downsample={factor} must divide nx={self.nx} and ny={self.ny}")
        # each segment needs an observation column of its own: its previous action and its agent's patch centre
        if self.n_segments > self.nx // factor:
            raise ValueError(
                f"n_segments={self.n_segments} is more than the {self.nx // factor} observation columns of nx={self.nx} "
                f"(observation_downsample={factor}): every segment must cover at least one"
            )
        if not 0.0 <= self.local_weight <= 1.0:
            raise ValueError(f"local_weight must be in [0, 1], got {self.local_weight}")
        _ = self.physics  # raises on a grid the solver cannot take
        _ = self.time_scheme  # raises on an unknown scheme or a bad Courant number

    def _check_flow_fields(self) -> None:
        """A ``ValueError`` for an unknown ``flow``, or for a field of the other flow set away from its default."""
        if self.flow not in FLOW_FIELDS:
            raise ValueError(f"flow must be one of {sorted(FLOW_FIELDS)}, got {self.flow!r}")
        defaults = {field.name: field.default for field in dataclasses.fields(self)}
        others = [name for flow, names in FLOW_FIELDS.items() if flow != self.flow for name in names]
        changed = [name for name in others if getattr(self, name) != defaults[name]]
        if changed:
            owner = next(flow for flow in FLOW_FIELDS if flow != self.flow)
            raise ValueError(f"{changed} describe flow={owner!r} only, not flow={self.flow!r}")

    def _check_types(self) -> None:
        """A ``ValueError`` naming a field whose value is not of its annotated type (``nx="48"``, ``compile="False"``)."""
        for field in dataclasses.fields(self):
            value = getattr(self, field.name)
            kinds = [kind.strip() for kind in str(field.type).split("|")]
            if "None" in kinds and value is None:
                continue
            if "bool" in kinds:
                valid, expected = isinstance(value, bool), "true or false"
            elif "int" in kinds:
                valid, expected = isinstance(value, int) and not isinstance(value, bool), "an integer"
            elif "float" in kinds:
                valid = isinstance(value, (int, float)) and not isinstance(value, bool)
                expected = "a number"
            else:  # str and the Literals (flow, height_unit, objective)
                valid, expected = isinstance(value, str), "a string"
            if not valid:
                optional = " or None" if "None" in kinds else ""
                raise ValueError(f"{field.name} must be {expected}{optional}, got {value!r} ({type(value).__name__})")

    @classmethod
    def from_kwargs(cls, defaults: dict[str, Any] | None = None, **kwargs: Any) -> ConvectionTask:
        """A task from keyword arguments over ``defaults``; unknown keys raise a ``ValueError`` naming them."""
        merged = {**(defaults or {}), **kwargs}
        known = {field.name for field in dataclasses.fields(cls)}
        unknown = sorted(set(merged) - known)
        if unknown:
            raise ValueError(f"unknown environment parameter(s) {unknown}; known parameters: {sorted(known)}")
        return cls(**merged)

    @property
    def physics(self) -> FlowConfig:
        if self.flow == "ddc":
            return DDCConfig(
                aspect=self.aspect,
                height_unit=self.height_unit,
                nx=self.nx,
                ny=self.ny,
                ra=self.ra,
                pr=self.pr,
                le=self.le,
                n_rho=self.n_rho,
            )
        return RBCConfig(lx=self.lx, ly=self.ly, nx=self.nx, ny=self.ny, ra=self.ra, pr=self.pr)

    @property
    def time_scheme(self) -> SchemeConfig:
        return case_scheme(self.physics, self.scheme, **({} if self.cfl is None else {"cfl": self.cfl}))

    @property
    def torch_dtype(self) -> torch.dtype:
        return getattr(torch, self.dtype)

    @property
    def observation_shape(self) -> tuple[int, int, int]:
        """``(C, h, w)``: ``T``, ``u``, ``v``, ``S`` (DDC), previous action (optional); :mod:`sb3_convection.envs.batch`."""
        fields = 3 if self.flow == "rbc" else 4
        factor = self.observation_downsample
        return fields + int(self.previous_action_channel), self.ny // factor, self.nx // factor

    def reward(self, nusselt: Tensor, local_nusselt: Tensor | None = None) -> Tensor:
        """Eq. 11: ``m [n_shift - (1 - beta) Nu - beta Nu_loc]`` (sign reversed to maximise Nu).

        :param nusselt: ``(B,)``, paper normalisation (on the length unit: for the full-height DDC the depth).
        :param local_nusselt: ``(B, N)``; with it the reward is per segment, ``(B, N)``, else ``(B,)`` with
            ``beta = 0``.
        """
        if local_nusselt is None:
            heat = nusselt
        else:
            heat = (1 - self.local_weight) * nusselt[:, None] + self.local_weight * local_nusselt
        sign = 1.0 if self.objective == "minimise" else -1.0
        return sign * self.reward_scale * (self.n_shift - heat)


# the double-diffusive task of the paper's section 7: its 128x512 tall cavity (Ra = 7e6 on the full height, Pr = 7,
# Le = 100, N_rho = 0.167), eight segments, Nu maximised. The paper gives no reward of its own for it: eq. 11 with
# the sign for maximising, r = m (Nu - n_shift), and n_shift = 10.44, the paper's uncontrolled mean, so that the
# reward is positive where Nu is above it. Nor does it give the observation's resolution: averages over 4 x 4
# cells, 32 x 128 columns by rows, a quarter of the cells that 2 x 2 would keep, for replay buffers that fit.
DDC_TASK: dict[str, Any] = {
    "flow": "ddc",
    "nx": 128,
    "ny": 512,
    "ra": 7e6,
    "pr": 7.0,
    "n_segments": 8,
    "objective": "maximise",
    "n_shift": 10.44,
    "observation_downsample": 4,
}
# the same on a 32x128 grid (observations 16 x 64), 50 actions per episode, for tests and demos: a fraction of a
# second per action, on a grid four times coarser than the paper's each way, which does not resolve its flow
DDC_SMALL_TASK: dict[str, Any] = {**DDC_TASK, "nx": 32, "ny": 128, "episode_length": 50, "observation_downsample": 2}
