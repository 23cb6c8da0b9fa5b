"""Physical and numerical configuration of the Boussinesq solver.

Free-fall units on the half-height ``H = 1`` (paper, section 2): lengths by ``H``, velocities by
``U_f = sqrt(g beta dT H)``, time by ``H / U_f``, temperature by ``dT = T_H - T_C``. With ``Ra`` and ``Pr``
defined on ``H`` the kinematic viscosity is ``nu = sqrt(Pr / Ra)`` and the thermal diffusivity
``kappa = 1 / sqrt(Ra Pr)``. ``Ra = 1e4`` on ``H`` is ``Ra = 8e4`` on the full depth ``2H``.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, Literal

BoundaryKind = Literal["dirichlet", "neumann"]


@dataclass(frozen=True)
class WallCondition:
    """Boundary condition of a scalar at one horizontal wall.

    :param kind: ``"dirichlet"`` (fixed value) or ``"neumann"`` (fixed wall-normal gradient ``ds/dy``).
    :param value: the wall value (Dirichlet) or the gradient ``ds/dy`` at the wall (Neumann; 0 = no flux).
    """

    kind: BoundaryKind
    value: float = 0.0

    def __post_init__(self) -> None:
        if self.kind not in ("dirichlet", "neumann"):
            raise ValueError(f"unknown wall condition kind {self.kind!r}: expected 'dirichlet' or 'neumann'")


@dataclass(frozen=True)
class ScalarSpec:
    """An advected-diffused scalar (temperature, salinity) and its coupling to the momentum equation.

    :param name: short name (``"T"``, ``"S"``); the first scalar of a config is the actuated one.
    :param diffusivity: non-dimensional diffusivity.
    :param buoyancy: coefficient of the scalar in the vertical momentum equation (``+1`` for T, ``-N_rho`` for S).
    :param bottom: condition at ``y = -Ly/2``.
    :param top: condition at ``y = +Ly/2``.
    """

    name: str
    diffusivity: float
    buoyancy: float
    bottom: WallCondition
    top: WallCondition


@dataclass(frozen=True)
class RBCConfig:
    """Rayleigh-Benard convection in a periodic channel, with the paper's defaults.

    :param lx: channel length (periodic direction x).
    :param ly: channel depth; the walls are at ``y = -ly/2`` and ``y = +ly/2``.
    :param nx: cells in x.
    :param ny: cells in y.
    :param ra: Rayleigh number on the half-height ``H = 1``.
    :param pr: Prandtl number.
    :param t_bottom: mean bottom-wall temperature ``T_H`` (the actuation adds a zero-mean ``dT(x)``).
    :param t_top: top-wall temperature ``T_C``.
    """

    lx: float = 2 * math.pi
    ly: float = 2.0
    nx: int = 96
    ny: int = 64
    ra: float = 1e4
    pr: float = 0.71
    t_bottom: float = 2.0
    t_top: float = 1.0

    def __post_init__(self) -> None:
        if self.nx < 4 or self.ny < 4 or self.ny % 2:
            raise ValueError(f"grid must have nx >= 4 and an even ny >= 4, got nx={self.nx}, ny={self.ny}")
        if min(self.lx, self.ly, self.ra, self.pr) <= 0:
            raise ValueError("lx, ly, ra and pr must be positive")
        if self.t_bottom == self.t_top:
            raise ValueError("t_bottom and t_top must differ: the Nusselt number is normalised by their difference")

    @property
    def viscosity(self) -> float:
        """Kinematic viscosity ``sqrt(Pr / Ra)``."""
        return math.sqrt(self.pr / self.ra)

    @property
    def kappa(self) -> float:
        """Thermal diffusivity ``1 / sqrt(Ra Pr)``."""
        return 1.0 / math.sqrt(self.ra * self.pr)

    @property
    def dx(self) -> float:
        return self.lx / self.nx

    @property
    def dy(self) -> float:
        return self.ly / self.ny

    @property
    def delta_t(self) -> float:
        """Reference temperature difference ``T_H - T_C`` that normalises Nu."""
        return self.t_bottom - self.t_top

    @property
    def ra_full_depth(self) -> float:
        """Rayleigh number on the full depth ``ly`` (``Ra`` scales with length cubed)."""
        return self.ra * self.ly**3

    @property
    def scalars(self) -> tuple[ScalarSpec, ...]:
        return (
            ScalarSpec(
                "T",
                self.kappa,
                1.0,
                WallCondition("dirichlet", self.t_bottom),
                WallCondition("dirichlet", self.t_top),
            ),
        )

    def to_dict(self) -> dict[str, Any]:
        return {"type": type(self).__name__, **dataclasses.asdict(self)}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> RBCConfig:
        data = dict(data)
        kind = data.pop("type", cls.__name__)
        if kind != cls.__name__:
            raise ValueError(f"config of type {kind!r} cannot be read as {cls.__name__}")
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"unknown {cls.__name__} keys: {unknown}")
        return cls(**data)


SchemeName = Literal["ab2cn", "paper"]


@dataclass(frozen=True)
class SchemeConfig:
    """Time integration and its adaptive step.

    Every environment of a batch chooses its own step from its own state, so that environments never
    influence each other. At the start of an advance an environment plans equal steps that end the advance
    exactly on time, each as large as keeps the Courant number at ``cfl``, below the step that the linear
    stability analysis of the scheme allows its flow (:mod:`sb3_convection.physics.stability`: advection and
    diffusion together, every diffusivity, each cell's velocity) less a small headroom, and below ``dt_max``.
    It keeps that step, so that its Crank-Nicolson inverses are formed once, while the Courant number stays
    within 10 % of ``cfl`` (``solver.CFL_DRIFT``) and the step within the stable one; it then plans the rest of
    the advance afresh in the same way. The stable step, not ``cfl``, sets the step on fine grids and at
    high Ra (``benchmarks/solver_stability.py`` measures where).

    :param name: ``"ab2cn"``: Adams-Bashforth 2 for advection, buoyancy and x-diffusion, Crank-Nicolson for the
        stiff y-diffusion (the fast default). ``"paper"``: Adams-Bashforth 2 for everything, as in the paper.
    :param cfl: target Courant number ``dt (max|u|/dx + max|v|/dy)`` of a planned step, for accuracy (it may
        drift up to 10 % above while the step is kept). The default 1.25 changes the transient Nu by about
        1.6e-4 against a ``dt = 0.002`` reference (``benchmarks/solver_speed.py``).
    :param dt_max: upper bound on the step (accuracy, not stability, sets it for ``"ab2cn"``).
    :param fixed_dt: if set, every step has this size (the paper's 750 substeps per 1.5 time units are
        ``fixed_dt=0.002``); the limits are then only checked, and a step beyond the stable one is a divergence.
    :param dt_min: a stable step below this means the simulation diverged.
    :param cfl_limit: a step beyond this Courant number is a diverged simulation.
    :param velocity_limit: a velocity beyond this (in free-fall units) is a diverged simulation.
    """

    name: SchemeName = "ab2cn"
    cfl: float = 1.25
    dt_max: float = 0.05
    fixed_dt: float | None = None
    dt_min: float = 1e-6
    cfl_limit: float = 1.5
    velocity_limit: float = 100.0

    def __post_init__(self) -> None:
        if self.name not in ("ab2cn", "paper"):
            raise ValueError(f"unknown time scheme {self.name!r}: expected one of 'ab2cn', 'paper'")
        if self.cfl <= 0 or self.dt_max <= 0:
            raise ValueError("cfl and dt_max must be positive")
        if self.fixed_dt is not None and not self.fixed_dt > 0:
            raise ValueError(f"fixed_dt must be positive, got {self.fixed_dt}")

    @property
    def implicit_y_diffusion(self) -> bool:
        return self.name == "ab2cn"

    @classmethod
    def preset(cls, name: str, **overrides: Any) -> SchemeConfig:
        """The named scheme with its default limits (``"paper"``: CFL 0.1 as in section 2.2; its Fo 0.25 is the
        stability analysis's limit of pure diffusion for the explicit scheme)."""
        presets: dict[str, dict[str, Any]] = {
            "ab2cn": {},
            "paper": {"cfl": 0.1, "dt_max": math.inf, "cfl_limit": 1.0},
        }
        if name not in presets:
            raise ValueError(f"unknown time scheme {name!r}: expected one of {sorted(presets)}")
        return cls(name=name, **{**presets[name], **overrides})  # type: ignore[arg-type]


__all__ = ["RBCConfig", "ScalarSpec", "SchemeConfig", "WallCondition"]
