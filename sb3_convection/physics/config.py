"""Physical and numerical configuration of the Boussinesq solver.

Free-fall units on a length unit ``H = 1`` (paper, section 2): lengths by ``H``, velocities by
``U_f = sqrt(g beta dT H)``, time by ``H / U_f``, temperature by ``dT = T_H - T_C``. With ``Ra`` and ``Pr``
defined on ``H`` the kinematic viscosity is ``nu = sqrt(Pr / Ra)`` and the thermal diffusivity
``kappa = 1 / sqrt(Ra Pr)``, whatever ``H`` stands for; the choice of ``H`` sets the channel's depth in
these units:

* Rayleigh-Benard convection (:class:`RBCConfig`): ``H`` is the half-height, the depth is ``ly = 2``, and
  ``Ra = 1e4`` on ``H`` is ``Ra = 8e4`` on the full depth ``2H``.
* Double-diffusive convection (:class:`DDCConfig`): ``H`` is the full height (``ly = 1``, the default) or the
  half-height (``ly = 2``, as in RBC), chosen by ``height_unit``. The salinity, non-dimensionalised by the
  salinity difference ``dS`` of the initial layers, diffuses with ``D_S = kappa / Le``.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, Literal

BoundaryKind = Literal["dirichlet", "neumann"]
AdvectionScheme = Literal["central", "tvd"]
HeightUnit = Literal["full", "half"]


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
    :param advection: ``"central"``: centred fluxes with the momentum's Adams-Bashforth 2 (energy conserving, but a
        scalar whose cell Peclet number is far above 2 overshoots its bounds); ``"tvd"``: van Leer flux-limited
        fluxes in a strong-stability-preserving Runge-Kutta step of their own, which keep the scalar within its
        bounds at any cell Peclet number (for a weakly diffusing scalar such as salinity; see
        :class:`~sb3_convection.physics.solver.BoussinesqSolver`). The first (actuated) scalar must be central.
    """

    name: str
    diffusivity: float
    buoyancy: float
    bottom: WallCondition
    top: WallCondition
    advection: AdvectionScheme = "central"

    def __post_init__(self) -> None:
        if self.advection not in ("central", "tvd"):
            raise ValueError(f"unknown advection scheme {self.advection!r}: expected 'central' or 'tvd'")


class FreeFallUnits:
    """What a flow config derives from its fields in free-fall units (module docstring), and its dict form.

    The configs (:class:`RBCConfig`, :class:`DDCConfig`) give ``nx``, ``ny``, ``lx``, ``ly``, ``ra``, ``pr``,
    ``t_bottom`` and ``t_top``, as fields or properties.
    """

    nx: int
    ny: int
    lx: float
    ly: float
    ra: float
    pr: float
    t_bottom: float
    t_top: float

    # checks that every config's __post_init__ makes, each config calling them in its own order among its own
    # checks (so that a config with several bad values names the same one first as before)
    def _check_grid(self) -> None:
        """At least 4 cells each way, and an even ``ny``: the mid-plane then lies on a cell face (the two salinity
        layers, the mid-plane flux) and the pressure solve's y-transform splits into halves even and odd about it."""
        if self.nx < 4 or self.ny < 4 or self.ny % 2:
            raise ValueError(f"grid must have nx >= 4 and an even ny >= 4, got nx={self.nx}, ny={self.ny}")

    def _check_wall_temperatures(self) -> None:
        """The walls' temperatures differ (:attr:`delta_t` normalises the Nusselt number)."""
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

    def to_dict(self) -> dict[str, Any]:
        return {"type": type(self).__name__, **dataclasses.asdict(self)}  # type: ignore[call-overload]

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Any:
        data = dict(data)
        kind = data.pop("type", cls.__name__)
        if kind != cls.__name__:
            raise ValueError(f"config of type {kind!r} cannot be read as {cls.__name__}")
        known = {f.name for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"unknown {cls.__name__} keys: {unknown}")
        return cls(**data)


@dataclass(frozen=True)
class RBCConfig(FreeFallUnits):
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
        self._check_grid()
        if min(self.lx, self.ly, self.ra, self.pr) <= 0:
            raise ValueError("lx, ly, ra and pr must be positive")
        self._check_wall_temperatures()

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


@dataclass(frozen=True)
class DDCConfig(FreeFallUnits):
    """Double-diffusive convection (paper, section 7): temperature and salinity in a tall periodic cavity.

    Momentum with the buoyancy ``(T - N_rho S) e_y``, temperature as in RBC (``T_H`` at the bottom, ``T_C`` at
    the top), and salinity ``dS/dt + u . grad S = lap S / (Le sqrt(Ra Pr))`` with no flux through either wall;
    no-slip walls and periodic ``x``. Salinity is non-dimensionalised by the salinity difference ``dS`` of the
    initial two layers (:func:`~sb3_convection.physics.initial_conditions.two_layer_salinity`: ``S = 1``
    below mid-height, ``0`` above), so ``dS = 1`` (:attr:`delta_s`) and ``N_rho = beta_S dS / (beta_T dT)``.

    The length unit ``H`` on which ``Ra`` is defined is a choice, ``height_unit``:

    * ``"full"`` (default): ``H`` is the full height, the cavity is ``ly = 1`` high and ``lx = aspect``
      wide, and ``Ra`` is the Rayleigh number on the full height;
    * ``"half"``: ``H`` is the half-height as in :class:`RBCConfig`, ``ly = 2`` and ``lx = 2 aspect``, and
      ``Ra`` is on the half-height (``8 Ra`` on the full height, :attr:`ra_full_depth`).

    In both, the diffusivities follow from ``Ra`` on ``H`` alone: ``nu = sqrt(Pr / Ra)``,
    ``kappa = 1 / sqrt(Ra Pr)`` and ``D_S = kappa / Le``. The same ``ra`` is therefore a different flow under the
    two units: ``"half"`` with ``ra = Ra_full / 8`` is the flow of ``"full"`` with ``ra = Ra_full``, its lengths
    twice, its velocities ``sqrt(2)`` times and its time unit ``1 / sqrt(2)`` times those of ``"full"``. The
    Nusselt and Sherwood numbers of :mod:`~sb3_convection.physics.diagnostics` are on ``H`` (conduction gives
    ``Nu = H / ly``: 1 for ``"full"``, 0.5 for ``"half"``) or on the depth (conduction 1).

    The time scheme: with ``"full"`` on the 128x512 grid the explicit x-viscosity limits the step to about
    ``1.7e-3``, and ``SchemeConfig(implicit_x=True)`` lifts it (the README's double-diffusive section has the
    measured steps and costs); with ``"half"`` the cells are twice as wide and the step is limited by the
    temperature's advection either way, so the default y-only scheme is the cheaper one there
    (:func:`~sb3_convection.physics.baseline.case_scheme` chooses accordingly).

    :param aspect: width over height, ``lx / ly``.
    :param height_unit: ``"full"`` or ``"half"``: what the length unit ``H`` is (see above).
    :param nx: cells in x.
    :param ny: cells in y.
    :param ra: thermal Rayleigh number on ``H``.
    :param pr: Prandtl number ``nu / kappa``.
    :param le: Lewis number ``kappa / D_S``.
    :param n_rho: buoyancy ratio ``N_rho = beta_S dS / (beta_T dT)``.
    :param t_bottom: mean bottom-wall temperature ``T_H`` (the actuation adds a zero-mean ``dT(x)``).
    :param t_top: top-wall temperature ``T_C``.
    """

    aspect: float = 1.0 / 3.0
    height_unit: HeightUnit = "full"
    nx: int = 128
    ny: int = 512
    ra: float = 7e6
    pr: float = 7.0
    le: float = 100.0
    n_rho: float = 0.167
    t_bottom: float = 1.0
    t_top: float = 0.0

    def __post_init__(self) -> None:
        if self.height_unit not in ("full", "half"):
            raise ValueError(f"unknown height unit {self.height_unit!r}: expected 'full' or 'half'")
        self._check_grid()
        if min(self.aspect, self.ra, self.pr, self.le) <= 0:
            raise ValueError("aspect, ra, pr and le must be positive")
        if not math.isfinite(self.n_rho):
            raise ValueError(f"n_rho must be finite, got {self.n_rho}")
        self._check_wall_temperatures()

    @property
    def ly(self) -> float:
        """Cavity height: 1 on the full height, 2 on the half-height."""
        return 1.0 if self.height_unit == "full" else 2.0

    @property
    def lx(self) -> float:
        """Cavity width ``aspect * ly`` (periodic direction x)."""
        return self.aspect * self.ly

    @property
    def salt_diffusivity(self) -> float:
        """Salinity diffusivity ``D_S = kappa / Le = 1 / (Le sqrt(Ra Pr))``."""
        return self.kappa / self.le

    @property
    def delta_s(self) -> float:
        """Reference salinity difference ``dS`` that normalises Sh: the unit of the non-dimensional salinity."""
        return 1.0

    @property
    def scalars(self) -> tuple[ScalarSpec, ...]:
        """Temperature (Dirichlet walls, central advection) and salinity (no-flux walls, TVD advection)."""
        return (
            ScalarSpec(
                "T",
                self.kappa,
                1.0,
                WallCondition("dirichlet", self.t_bottom),
                WallCondition("dirichlet", self.t_top),
            ),
            ScalarSpec(
                "S",
                self.salt_diffusivity,
                -self.n_rho,
                WallCondition("neumann", 0.0),
                WallCondition("neumann", 0.0),
                advection="tvd",
            ),
        )


# the configs the solver runs; each has the grid (nx, ny, lx, ly, dx, dy), the diffusivities (viscosity, kappa),
# the walls' temperatures (t_bottom, t_top, delta_t) and its scalars
FlowConfig = RBCConfig | DDCConfig
CONFIG_TYPES: dict[str, type] = {"RBCConfig": RBCConfig, "DDCConfig": DDCConfig}


def config_from_dict(data: dict[str, Any]) -> FlowConfig:
    """The config written by ``to_dict``, of the type its ``"type"`` key names (``RBCConfig`` without one)."""
    kind = data.get("type", "RBCConfig")
    if kind not in CONFIG_TYPES:
        raise ValueError(f"unknown config type {kind!r}: expected one of {sorted(CONFIG_TYPES)}")
    return CONFIG_TYPES[kind].from_dict(data)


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
        drift up to 10 % above while the step is kept). ``benchmarks/solver_speed.py`` measures what the
        default 1.25 changes in the transient Nu against a ``dt = 0.002`` reference (``docs/physics.md``).
    :param dt_max: upper bound on the step (accuracy, not stability, sets it for ``"ab2cn"``).
    :param fixed_dt: if set, every step has this size (the paper's 750 substeps per 1.5 time units are
        ``fixed_dt=0.002``); the limits are then only checked, and a step beyond the stable one is a divergence.
    :param dt_min: a stable step below this means the simulation diverged.
    :param cfl_limit: a step beyond this Courant number is a diverged simulation.
    :param velocity_limit: a velocity beyond this (in free-fall units) is a diverged simulation.
    :param implicit_x: with ``"ab2cn"``, Crank-Nicolson for the x-diffusion too (viscosity and every scalar's
        diffusion), solved per x-Fourier mode (:class:`~sb3_convection.physics.linear_solvers.ImplicitXYDiffusion`).
        It removes the explicit x-diffusion's step limit, which sets the step where the viscosity is large
        against ``dx^2`` (``Pr = 7`` on fine grids: the double-diffusive case at full height); the stable step
        then comes from the advection of the temperature, at a higher cost per step. Off by default: RBC at
        the paper's settings is not limited by it, and its results stay those of the y-only scheme.
    """

    name: SchemeName = "ab2cn"
    cfl: float = 1.25
    dt_max: float = 0.05
    fixed_dt: float | None = None
    dt_min: float = 1e-6
    cfl_limit: float = 1.5
    velocity_limit: float = 100.0
    implicit_x: bool = False

    def __post_init__(self) -> None:
        if self.name not in ("ab2cn", "paper"):
            raise ValueError(f"unknown time scheme {self.name!r}: expected one of 'ab2cn', 'paper'")
        if self.cfl <= 0 or self.dt_max <= 0:
            raise ValueError("cfl and dt_max must be positive")
        if self.fixed_dt is not None and not self.fixed_dt > 0:
            raise ValueError(f"fixed_dt must be positive, got {self.fixed_dt}")
        if self.implicit_x and self.name != "ab2cn":
            raise ValueError(f"implicit_x needs the 'ab2cn' scheme (implicit y-diffusion), not {self.name!r}")

    @property
    def implicit_y_diffusion(self) -> bool:
        return self.name == "ab2cn"

    @property
    def implicit_x_diffusion(self) -> bool:
        return self.implicit_x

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


__all__ = ["DDCConfig", "FlowConfig", "RBCConfig", "ScalarSpec", "SchemeConfig", "WallCondition", "config_from_dict"]
