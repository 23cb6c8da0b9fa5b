r"""Batched Boussinesq solver on a staggered grid (paper, section 2).

Equations, in free-fall units on the length unit H (see :mod:`sb3_convection.physics.config`)::

    div u = 0
    du/dt + (u . grad) u = -grad p + nu lap u + sum_s b_s s e_y       nu = sqrt(Pr/Ra), b_T = 1
    ds/dt + (u . grad) s = kappa_s lap s                               kappa_T = 1/sqrt(Ra Pr)

on ``x in [0, Lx)`` (periodic) and ``y in [-Ly/2, Ly/2]`` with no-slip walls, ``T = T_H + dT(x)`` at the
bottom (set per environment with :meth:`BoussinesqSolver.set_bottom_temperature`) and ``T = T_C`` at
the top; any other scalar (the salinity, ``b_S = -N_rho``) has its own wall conditions. The uniform part of
the buoyancy is absorbed in the pressure.

One step of size ``dt`` (incremental pressure correction, Van Kan 1986), with ``E`` the explicit terms
(advection, buoyancy and the x-diffusion; also the y-diffusion for the ``"paper"`` scheme) and ``D_y`` the
y-diffusion::

    u* - u^n   = dt [ AB2(E) - grad p^n ] + dt/2 nu D_y (u* + u^n)       ("ab2cn"; no D_y term for "paper")
    lap psi    = div u*
    u^{n+1}    = u* - grad psi,      p^{n+1} = p^n + psi / dt
    s^{n+1}    = s^n + dt AB2(E_s) + dt/2 kappa_s D_y (s^{n+1} + s^n)

``AB2(E) = (1 + r/2) E^n - r/2 E^{n-1}`` with ``r = dt_n / dt_{n-1}`` (forward Euler on the first step).
A steady state of the discrete equations is independent of ``dt`` (the pressure correction vanishes).

With ``SchemeConfig.implicit_x`` the x-diffusion moves from ``E`` into the Crank-Nicolson terms
(``D_y`` becomes ``D_x + D_y``), solved per x-Fourier mode. A scalar with TVD advection
(``ScalarSpec.advection = "tvd"``: the salinity of :class:`~sb3_convection.physics.config.DDCConfig`) is
advected after the projection, by a strong-stability-preserving Runge-Kutta step with flux-limited fluxes
and the velocity from ``u^n`` to ``u^{n+1}``, and then diffused (see :meth:`BoussinesqSolver._tvd_step`):
it stays within its bounds, and with no-flux walls its integral is conserved to round-off.

Every environment of the batch takes its own step size from its own state, so the batch members are
independent simulations that only share the tensor operations.
"""

from __future__ import annotations

import contextlib
import functools
import inspect
import logging
import math
import warnings
from collections.abc import Callable, Iterator

import numpy as np
import torch

from sb3_convection.physics.config import FlowConfig, ScalarSpec, SchemeConfig
from sb3_convection.physics.initial_conditions import conduction_state
from sb3_convection.physics.linear_solvers import (
    ImplicitXYDiffusion,
    ImplicitYDiffusion,
    PoissonSolver,
    cell_centred_second_difference,
    face_second_difference,
)
from sb3_convection.physics.operators import (
    advect_scalar,
    advect_u,
    advect_v,
    d2x,
    d2x_v,
    d2y,
    d2y_v,
    divergence,
    gradient_x,
    gradient_y,
    pad_scalar,
    pad_scalar_rows,
    pad_u,
    pad_x,
    to_v_faces,
    tvd_advect_scalar,
)
from sb3_convection.physics.stability import StabilityTable
from sb3_convection.physics.state import FlowState, SimulationDiverged

Tensor = torch.Tensor


@contextlib.contextmanager
def _inductor_notes_silenced() -> Iterator[None]:
    """Silence, inside the block only, two notes inductor emits while it compiles the step.

    It reports that it leaves the FFTs' complex tensors to ATen and, behind the C++ wrapper, that it calls the
    inverse FFT through its generic operator path: both are the intended split here, not a problem to report.
    """

    def no_shim_note(record: logging.LogRecord) -> bool:
        return "missing a c-shim" not in record.getMessage()

    logger = logging.getLogger("torch._inductor.ir")
    logger.addFilter(no_shim_note)
    try:
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message="Torchinductor does not support code generation for complex operators")
            yield
    finally:
        logger.removeFilter(no_shim_note)


def _wall_sign(kind: str) -> float:
    return -1.0 if kind == "dirichlet" else 1.0


class BoussinesqSolver:
    """``B`` independent Boussinesq simulations advanced together.

    :param config: physical parameters and grid (:class:`RBCConfig`, :class:`DDCConfig`: any config with scalars).
    :param batch_size: number of environments ``B``.
    :param scheme: a :class:`SchemeConfig` or the name of a preset (``"ab2cn"``, ``"paper"``).
    :param device: torch device of the state.
    :param dtype: ``torch.float32`` or ``torch.float64``.
    :param compile: compile the step with ``torch.compile`` (falls back to eager, with a warning, where
        compilation fails).
    :param state: initial state; by default the conduction state.
    """

    def __init__(
        self,
        config: FlowConfig,
        batch_size: int = 1,
        scheme: SchemeConfig | str = "ab2cn",
        device: torch.device | str = "cpu",
        dtype: torch.dtype = torch.float32,
        compile: bool = False,
        state: FlowState | None = None,
    ) -> None:
        if dtype not in (torch.float32, torch.float64):
            raise ValueError(f"dtype must be torch.float32 or torch.float64, got {dtype}")
        if batch_size < 1:
            raise ValueError(f"batch_size must be at least 1, got {batch_size}")
        self.config = config
        self.scheme = SchemeConfig.preset(scheme) if isinstance(scheme, str) else scheme
        self.batch_size = batch_size
        self.device = torch.device(device)
        self.dtype = dtype
        specs = config.scalars
        if specs[0].bottom.kind != "dirichlet":
            raise ValueError("the first scalar is the actuated temperature and needs a Dirichlet bottom wall")
        if specs[0].advection != "central":
            raise ValueError("the first scalar is the actuated temperature and needs central advection")
        factory = {"dtype": dtype, "device": self.device}
        self._diffusivity = torch.tensor([s.diffusivity for s in specs], **factory).view(-1, 1, 1)
        self._diffusivity64 = self._diffusivity.double()
        self._buoyancy = torch.tensor([s.buoyancy for s in specs], **factory).view(-1, 1, 1)
        self._bottom_sign = torch.tensor([_wall_sign(s.bottom.kind) for s in specs], **factory).view(-1, 1, 1)
        self._top_sign = torch.tensor([_wall_sign(s.top.kind) for s in specs], **factory).view(-1, 1, 1)
        ny, dy = config.ny, config.dy
        velocity_matrix = cell_centred_second_difference(ny, dy, -1.0, -1.0)
        scalar_matrices = torch.stack(
            [cell_centred_second_difference(ny, dy, _wall_sign(s.bottom.kind), _wall_sign(s.top.kind)) for s in specs]
        )
        face_matrix = face_second_difference(ny - 1, dy)
        self._implicit_u: ImplicitYDiffusion | ImplicitXYDiffusion
        self._implicit_v: ImplicitYDiffusion | ImplicitXYDiffusion
        self._implicit_scalars: ImplicitYDiffusion | ImplicitXYDiffusion
        if self.scheme.implicit_x_diffusion:
            nx, dx = config.nx, config.dx
            self._implicit_u = ImplicitXYDiffusion(velocity_matrix, nx, dx, dtype, self.device)
            self._implicit_v = ImplicitXYDiffusion(face_matrix, nx, dx, dtype, self.device)
            self._implicit_scalars = ImplicitXYDiffusion(scalar_matrices, nx, dx, dtype, self.device)
        else:
            self._implicit_u = ImplicitYDiffusion(velocity_matrix, dtype, self.device)
            self._implicit_v = ImplicitYDiffusion(face_matrix, dtype, self.device)
            # a scalar without a Dirichlet wall has a conserved mean, which the increment form keeps to round-off
            conserved = any("dirichlet" not in (spec.bottom.kind, spec.top.kind) for spec in specs)
            self._implicit_scalars = ImplicitYDiffusion(scalar_matrices, dtype, self.device, increment=conserved)
        self._poisson = PoissonSolver(config.nx, ny, config.dx, dy, dtype, self.device)
        self._stability = StabilityTable(
            config.dx / dy, self.scheme.implicit_y_diffusion, dtype, self.device, implicit_x=self.scheme.implicit_x_diffusion
        )
        # every diffusivity of the equations bounds the step (viscosity for u and v, one per scalar); a TVD
        # scalar's advection is bounded by its own step (see _tvd_step), so only its diffusion counts
        diffusivities = sorted({config.viscosity, *(s.diffusivity for s in specs if s.advection == "central")})
        self._stability_diffusivities = torch.tensor(diffusivities, **factory)
        self._setup_tvd_scalars(specs)
        self._bin_tops = torch.arange(1, STABILITY_BINS + 1, **factory) / STABILITY_BINS
        # the maximum principle bounds a scalar whose walls add no heat: Dirichlet or no-flux at both walls
        self._bounded_scalars = [all(w.kind == "dirichlet" or w.value == 0 for w in (s.bottom, s.top)) for s in specs]
        self.compiled = compile
        self._compiled_specialisations: set[tuple] = set()  # see _call_compiled
        self._build_step_functions()
        self.reset(state)

    def _setup_tvd_scalars(self, specs: tuple[ScalarSpec, ...]) -> None:
        """The groups of centrally and TVD-advected scalars, and what the TVD ones' step needs."""
        cfg = self.config
        central = [k for k, spec in enumerate(specs) if spec.advection == "central"]
        tvd = [k for k, spec in enumerate(specs) if spec.advection == "tvd"]
        self._has_tvd = bool(tvd)
        if not tvd:
            return
        if not math.isfinite(self.scheme.cfl_limit):
            raise ValueError("a TVD-advected scalar needs a finite cfl_limit: it sets the number of its Runge-Kutta stages")
        # stages of SSPRK(m, 2): each is a forward-Euler step of dt / (m - 1), bounded at Courant TVD_COURANT
        self._tvd_stages = 1 + max(1, math.ceil(self.scheme.cfl_limit / TVD_COURANT - 1e-9))
        index = {"dtype": torch.long, "device": self.device}
        self._central_index = torch.tensor(central, **index)
        self._tvd_index = torch.tensor(tvd, **index)
        # the order of the scalars after concatenating the central group and the TVD group (None: already in order)
        order = central + tvd
        self._scalar_order = (
            None if order == sorted(order) else torch.tensor([order.index(k) for k in range(len(specs))], **index)
        )
        # (diffusivity, bottom sign, top sign) of each group, (S_group, 1, 1) each
        constants = (self._diffusivity, self._bottom_sign, self._top_sign)
        self._central_constants = tuple(self._group(c[None], False)[0] for c in constants)
        self._tvd_constants = tuple(self._group(c[None], True)[0] for c in constants)
        # a TVD scalar's diffusion, split from its advection, is limited as pure diffusion (zero Peclet numbers)
        zero = torch.zeros(1, dtype=torch.float64)
        fourier = self._stability.stable_fourier(zero, zero).item()
        self._tvd_diffusion_dt = min(fourier * cfg.dx**2 / specs[k].diffusivity for k in tvd)

    def _group(self, tensor: Tensor, tvd: bool) -> Tensor:
        """The central (``tvd=False``) or TVD scalars of a ``(B or 1, S, ...)`` tensor, along dimension 1."""
        return tensor.index_select(1, self._tvd_index if tvd else self._central_index)

    def _merge(self, central: Tensor, tvd: Tensor) -> Tensor:
        """The scalars of the two groups, in the config's order, along dimension 1."""
        merged = torch.cat((central, tvd), dim=1)
        return merged if self._scalar_order is None else merged.index_select(1, self._scalar_order)

    def _build_step_functions(self) -> None:
        self._plan_function: Callable[..., tuple] = self._first_plan
        self._physics_function: Callable[..., tuple] = self._masked_step
        if self.compiled:
            # on CPU, a C++ wrapper around the generated kernels instead of a Python one: cheaper steps for a
            # longer first compile (measured in docs/physics.md); elsewhere it is unmeasured
            options = {"cpp_wrapper": self.device.type == "cpu"}
            compile_step = functools.partial(torch.compile, dynamic=False, options=options, **_RECOMPILE_LIMIT)
            self._plan_function = compile_step(self._first_plan)
            self._physics_function = compile_step(self._masked_step)

    def __getstate__(self) -> dict:
        # compiled graphs do not pickle (copies of environments are made by pickling); they are rebuilt
        state = self.__dict__.copy()
        del state["_plan_function"], state["_physics_function"]
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._build_step_functions()

    # ----------------------------------------------------------------------------------------------
    # state handling
    def reset(self, state: FlowState | None = None) -> None:
        """Start from ``state`` (a one-environment state is broadcast to the batch), or from conduction."""
        if state is None:
            state = conduction_state(self.config, 1)
        if state.batch_size == 1 and self.batch_size > 1:
            state = state.repeat(self.batch_size)
        if state.batch_size != self.batch_size:
            raise ValueError(f"state has {state.batch_size} environments, the solver {self.batch_size}")
        state.check_shapes(self.config)
        self.state = state.to(device=self.device, dtype=self.dtype)
        self.scalar_bounds = self._bounds_of(self.state)

    def reset_envs(self, env_indices: list[int] | Tensor, state: FlowState) -> None:
        """Replace the environments ``env_indices`` by ``state`` (one environment, or one per index)."""
        index = torch.as_tensor(env_indices, dtype=torch.long, device=self.device)
        if state.batch_size == 1:
            state = state.repeat(len(index))
        if state.batch_size != len(index):
            raise ValueError(f"{len(index)} environments to reset but the state holds {state.batch_size}")
        state.check_shapes(self.config)
        # zero history marks a fresh start per environment, so the others keep their Adams-Bashforth history
        new = state.to(device=self.device, dtype=self.dtype).with_history()

        def replace(name: str, tensor: Tensor | None) -> Tensor | None:
            tensor = tensor.clone()
            tensor[index] = getattr(new, name)
            return tensor

        self.state = FlowState(**{name: replace(name, t) for name, t in self.state.with_history()._tensor_fields().items()})
        self.scalar_bounds = self.scalar_bounds.index_put((index,), self._bounds_of(new))

    def _bounds_of(self, state: FlowState) -> Tensor:
        """``(B, S, 2)``: the least and greatest values the maximum principle allows each scalar of ``state``.

        They span the scalar's initial field and its Dirichlet wall values (the bottom temperature of each
        environment included); ``-inf`` and ``inf`` for a scalar with a wall flux, which the principle does
        not bound.
        """
        scalars = state.scalars
        low, high = scalars.amin(dim=(-2, -1)), scalars.amax(dim=(-2, -1))
        for index, spec in enumerate(self.config.scalars):
            if not self._bounded_scalars[index]:
                low[:, index], high[:, index] = -math.inf, math.inf
                continue
            for wall in (spec.bottom, spec.top):
                if wall.kind == "dirichlet":
                    low[:, index] = low[:, index].clamp(max=wall.value)
                    high[:, index] = high[:, index].clamp(min=wall.value)
        low[:, 0] = torch.minimum(low[:, 0], state.bottom_temperature.amin(-1))
        high[:, 0] = torch.maximum(high[:, 0], state.bottom_temperature.amax(-1))
        return torch.stack((low, high), dim=-1)

    def set_bottom_temperature(self, profile: Tensor | np.ndarray) -> None:
        """Set the bottom-wall temperature ``T_H + dT(x)`` of every environment, shape ``(B, nx)`` (``(nx,)`` for ``B = 1``).

        Entry ``i`` is the wall temperature under cell ``i``, at ``x = (i + 1/2) dx``
        (:func:`~sb3_convection.physics.grid.cell_centres_x`), or its average over the cell's wall face
        ``[i dx, (i + 1) dx]``: the second-order scheme does not tell the two apart. It is held until the next
        call (the actuation is piecewise constant in time), and it widens the bounds of the temperature's
        maximum-principle guard (see :meth:`advance`) until the environment is reset.
        """
        profile = torch.as_tensor(profile)
        expected = (self.batch_size, self.config.nx)
        if self.batch_size == 1 and tuple(profile.shape) == expected[1:]:
            profile = profile[None]
        if tuple(profile.shape) != expected:
            raise ValueError(f"bottom temperature must have shape {expected}, got {tuple(profile.shape)}")
        if not torch.isfinite(profile).all():
            raise ValueError("bottom temperature contains NaN or infinite values")
        self.state.bottom_temperature = profile.to(device=self.device, dtype=self.dtype).clone()
        bounds = self.scalar_bounds.clone()
        bounds[:, 0, 0] = torch.minimum(bounds[:, 0, 0], self.state.bottom_temperature.amin(-1))
        bounds[:, 0, 1] = torch.maximum(bounds[:, 0, 1], self.state.bottom_temperature.amax(-1))
        self.scalar_bounds = bounds

    # ----------------------------------------------------------------------------------------------
    # time stepping
    def _ghost_offsets(self) -> tuple[Tensor, Tensor]:
        """Ghost-cell offsets ``(B, S, 1, nx)`` and ``(1, S, 1, 1)`` of the bottom and top walls."""
        specs, dy = self.config.scalars, self.config.dy
        factory = {"dtype": self.dtype, "device": self.device}

        def offset(kind: str, value: float, gradient_sign: float) -> float:
            return 2.0 * value if kind == "dirichlet" else gradient_sign * value * dy

        bottom = torch.tensor([offset(s.bottom.kind, s.bottom.value, -1.0) for s in specs], **factory)
        bottom = bottom.view(1, -1, 1, 1).repeat(self.batch_size, 1, 1, self.config.nx)
        bottom[:, 0, 0] = 2.0 * self.state.bottom_temperature
        top = torch.tensor([offset(s.top.kind, s.top.value, 1.0) for s in specs], **factory).view(1, -1, 1, 1)
        return bottom, top

    def _step(
        self,
        u: Tensor,
        v: Tensor,
        s: Tensor,
        p: Tensor,
        explicit_u: Tensor,
        explicit_v: Tensor,
        explicit_s: Tensor,
        dt: Tensor,
        ratio: Tensor,
        bottom_offset: Tensor,
        top_offset: Tensor,
        inverses: tuple[Tensor, ...],
    ) -> tuple[Tensor, ...]:
        """One step of every environment; pure function.

        ``dt`` and the AB2 ``ratio`` are ``(B,)``; ``inverses`` are the Crank-Nicolson inverses of u, v and the
        scalars for these steps (see :meth:`_implicit_inverses`; empty for the explicit scheme).
        """
        cfg = self.config
        dx, dy, nu = cfg.dx, cfg.dy, cfg.viscosity
        implicit, implicit_x = self.scheme.implicit_y_diffusion, self.scheme.implicit_x_diffusion
        dt3, dt4 = dt.view(-1, 1, 1), dt.view(-1, 1, 1, 1)
        r3, r4 = ratio.view(-1, 1, 1), ratio.view(-1, 1, 1, 1)
        u_pad, v_pad = pad_u(u), pad_x(v)
        # Crank-Nicolson needs the wall values of both time levels on its right-hand side; the walls are
        # held during an advance, so doubling the ghost offsets adds them twice. Only D_y reads the ghost
        # rows of s (the wall-normal velocity is zero), so the explicit terms are unaffected.
        wall_factor = 2.0 if implicit else 1.0
        # the centrally advected scalars (all of them without a TVD scalar) take the momentum's AB2 step
        s_central, diffusivity = s, self._diffusivity
        bottom_sign, top_sign, explicit_central = self._bottom_sign, self._top_sign, explicit_s
        bottom_central, top_central = bottom_offset, top_offset
        if self._has_tvd:
            s_central, (diffusivity, bottom_sign, top_sign) = self._group(s, False), self._central_constants
            explicit_central = self._group(explicit_s, False)
            bottom_central, top_central = self._group(bottom_offset, False), self._group(top_offset, False)
        s_pad = pad_scalar(s_central, bottom_sign, wall_factor * bottom_central, top_sign, wall_factor * top_central)

        new_u = -advect_u(u_pad, v_pad, dx, dy)
        new_v = -advect_v(u_pad, v_pad, dx, dy)
        new_s = -advect_scalar(u_pad, v_pad, s_pad, dx, dy)
        if not implicit_x:
            new_u = new_u + nu * d2x(u_pad, dx)
            new_v = new_v + nu * d2x_v(v_pad, dx)
            new_s = new_s + diffusivity * d2x(s_pad, dx)
        new_v = new_v + to_v_faces((self._buoyancy * s).sum(-3))
        if not implicit:
            new_u = new_u + nu * d2y(u_pad, dy)
            new_v = new_v + nu * d2y_v(v, dy)
            new_s = new_s + diffusivity * d2y(s_pad, dy)

        u_star = u + dt3 * ((1 + 0.5 * r3) * new_u - 0.5 * r3 * explicit_u - gradient_x(p, dx))
        v_star = v[:, 1:-1] + dt3 * ((1 + 0.5 * r3) * new_v - 0.5 * r3 * explicit_v - gradient_y(p, dy))
        s_next = s_central + dt4 * ((1 + 0.5 * r4) * new_s - 0.5 * r4 * explicit_central)
        if implicit:
            inverse_u, inverse_v, inverse_s = inverses
            a_velocity = 0.5 * nu * dt3
            a_scalar = 0.5 * diffusivity * dt4
            if implicit_x:
                u_star = self._implicit_u.solve(u_star + a_velocity * (d2y(u_pad, dy) + d2x(u_pad, dx)), inverse_u)
                v_star = self._implicit_v.solve(v_star + a_velocity * (d2y_v(v, dy) + d2x_v(v_pad, dx)), inverse_v)
                s_next = s_next + a_scalar * (d2y(s_pad, dy) + d2x(s_pad, dx))
            else:
                u_star = self._implicit_u.solve(u_star + a_velocity * d2y(u_pad, dy), inverse_u)
                v_star = self._implicit_v.solve(v_star + a_velocity * d2y_v(v, dy), inverse_v)
                s_next = s_next + a_scalar * d2y(s_pad, dy)
            if not self._has_tvd:
                s_next = self._implicit_scalars.solve(s_next, inverse_s)

        wall = torch.zeros_like(u[:, :1])
        v_star = torch.cat((wall, v_star, wall), dim=-2)
        psi = self._poisson.solve(divergence(u_star, v_star, dx, dy))
        u_next = u_star - gradient_x(psi, dx)
        v_next = v_star - torch.cat((wall, gradient_y(psi, dy), wall), dim=-2)
        p_next = p + psi / dt3
        if self._has_tvd:
            # the TVD scalars: advection by the velocity from u^n to u^(n+1), then diffusion; one solve for all
            tvd_next = self._tvd_step(s, u, v, u_next, v_next, dt4, bottom_offset, top_offset)
            s_next = self._merge(s_next, tvd_next)
            if implicit:
                s_next = self._implicit_scalars.solve(s_next, inverses[2])
            new_s = self._merge(new_s, torch.zeros_like(tvd_next))  # no Adams-Bashforth history
        return u_next, v_next, s_next, p_next, new_u, new_v, new_s

    def _tvd_step(
        self,
        s: Tensor,
        u: Tensor,
        v: Tensor,
        u_next: Tensor,
        v_next: Tensor,
        dt4: Tensor,
        bottom_offset: Tensor,
        top_offset: Tensor,
    ) -> Tensor:
        r"""The TVD scalars' step up to their implicit solve: bounded advection, then the diffusion's right-hand side.

        Advection by SSPRK(m, 2), the m-stage second-order strong-stability-preserving Runge-Kutta scheme
        (Shu-Osher form; ``m = self._tvd_stages``, ``h = dt / (m - 1)``)::

            s^(0) = s^n,   s^(i) = s^(i-1) - h A(u(t_n + (i-1) h), s^(i-1))   for i = 1 .. m-1,
            s*    = s^n / m + (m - 1) / m [s^(m-1) - h A(u(t_n + dt), s^(m-1))]

        with the van Leer fluxes ``A`` (:func:`~sb3_convection.physics.operators.tvd_advect_scalar`) and the
        velocity interpolated linearly between ``u^n`` and the projected ``u^(n+1)`` (divergence-free, as both
        ends are). Each stage is a forward-Euler step at Courant number ``dt (max|u|/dx + max|v|/dy) / (m - 1)``,
        which ``m = 1 + ceil(cfl_limit / TVD_COURANT)`` keeps below :data:`TVD_COURANT`, where it keeps the scalar
        within its neighbours' values; ``s*`` is a convex combination of the stages, so the whole step keeps the
        scalar within its bounds at any cell Peclet number. Adams-Bashforth 2 with the same fluxes gives no such
        bound, and is measured to break it: two salt layers inserted into a 32x128 flow of the double-diffusive
        case (float64, implicit x-diffusion, every scheme at the same steps) left [0, 1] by more than the guard's
        5 % (:data:`BOUNDS_TOLERANCE`) within 4.3 time units at the default Courant number 1.25 (at 0.6 they
        stayed within 2e-15). SSPRK(m, 2) with m = 2 (Heun), 3 and 4 all stayed within 1e-14 there and in the
        tests' stirred flow, so the sufficient Courant bound is not tight; m = 4 is kept for the guarantee, at
        about 5-15 % more time per step than m = 2 at 128x512 (compiled, one CPU thread).

        The diffusion, ``D_S`` far below what the grid resolves, follows as a split step from ``s*`` (first order
        in time; negligible for a weakly diffusing scalar) with the other scalars' operators: ``D_x`` by forward
        Euler and Crank-Nicolson in y, Crank-Nicolson in both with ``implicit_x``, or forward Euler in both for
        ``"paper"``; the implicit solve of every scalar comes after. It keeps the bounds too while its explicit
        part has non-negative weights, ``2 f_x + f_y <= 1`` (``f_x + f_y <= 1`` with ``implicit_x``) in the
        Fourier numbers ``f = D dt / h^2``: ``f ~ 1e-3`` in the double-diffusive case. Boundedness assumes a
        divergence-free ``u^n``, as every step leaves it; a user's initial velocity that is not is projected by
        the first step, whose salinity may then leave its bounds by the divergence's share.

        :return: ``(B, S_tvd, ny, nx)``: the next values (explicit scheme) or the Crank-Nicolson right-hand side.
        """
        cfg = self.config
        dx, dy = cfg.dx, cfg.dy
        implicit = self.scheme.implicit_y_diffusion
        field, (diffusivity, bottom_sign, top_sign) = self._group(s, True), self._tvd_constants
        bottom, top = self._group(bottom_offset, True), self._group(top_offset, True)
        stages = self._tvd_stages
        h = dt4 / (stages - 1)

        def rate(values: Tensor, fraction: float) -> Tensor:
            u_stage = u if fraction == 0.0 else u_next if fraction == 1.0 else u + fraction * (u_next - u)
            v_stage = v if fraction == 0.0 else v_next if fraction == 1.0 else v + fraction * (v_next - v)
            rows = pad_scalar_rows(values, bottom_sign, bottom, top_sign, top)
            return tvd_advect_scalar(u_stage, v_stage, rows, dx, dy)

        stage = field
        for index in range(stages - 1):
            stage = stage - h * rate(stage, index / (stages - 1))
        advected = field / stages + (stages - 1) / stages * (stage - h * rate(stage, 1.0))

        wall_factor = 2.0 if implicit else 1.0
        padded = pad_scalar(advected, bottom_sign, wall_factor * bottom, top_sign, wall_factor * top)
        if not implicit:
            return advected + dt4 * diffusivity * (d2x(padded, dx) + d2y(padded, dy))
        a_scalar = 0.5 * diffusivity * dt4
        if self.scheme.implicit_x_diffusion:
            return advected + a_scalar * (d2y(padded, dy) + d2x(padded, dx))
        return advected + dt4 * diffusivity * d2x(padded, dx) + a_scalar * d2y(padded, dy)

    def _flow_measures(self, u: Tensor, v: Tensor, s: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """What the next step's plan and checks read from a flow; pure function.

        The stable step is that of :mod:`sb3_convection.physics.stability` with each cell's velocity (the mean
        of its faces' in each direction) and each diffusivity. The stable step falls as ``|u|`` or ``|v|``
        grows, so the cells are not looked up one by one: they are sorted into ``STABILITY_BINS`` equal bins
        of ``|u|``, and each bin counts with the top of its ``|u|`` range and the largest ``|v|`` in it, a
        velocity at least as fast in both directions as any of its cells'.

        :return: ``(B, 2)`` max ``|u|`` and ``|v|``; ``(B,)`` float64 stable step; ``(B, S, 2)`` least and greatest
            value of each scalar.
        """
        cfg = self.config
        speed = torch.stack((u.abs().amax(dim=(-2, -1)), v.abs().amax(dim=(-2, -1))), dim=-1)
        u_cells = (0.5 * (u + torch.cat((u[..., 1:], u[..., :1]), dim=-1))).abs().flatten(1)
        v_cells = (0.5 * (v[:, 1:] + v[:, :-1])).abs().flatten(1)
        top_u = speed[:, :1]  # the fastest face bounds every cell's mean of two faces
        position = (u_cells / top_u.clamp_min(torch.finfo(u.dtype).tiny) * STABILITY_BINS).nan_to_num(0.0)
        bins = position.floor().clamp(0, STABILITY_BINS - 1).long()
        v_bins = v_cells.new_zeros(len(v_cells), STABILITY_BINS).scatter_reduce(1, bins, v_cells, "amax")
        u_bins = top_u * self._bin_tops  # (B, bins)
        diffusivity = self._stability_diffusivities.view(1, -1, 1)
        fourier = self._stability.stable_fourier(
            u_bins[:, None] * (cfg.dx / diffusivity), v_bins[:, None] * (cfg.dy / diffusivity)
        )
        stable_dt = (fourier * (cfg.dx**2 / diffusivity)).amin(dim=(1, 2)).double()
        if self._has_tvd:
            stable_dt = stable_dt.clamp(max=self._tvd_diffusion_dt)
        extent = torch.stack((s.amin(dim=(-2, -1)), s.amax(dim=(-2, -1))), dim=-1)
        return speed, stable_dt, extent

    def max_velocity(self) -> Tensor:
        """``(B, 2)``: max ``|u|`` and max ``|v|`` of each environment."""
        return torch.stack((self.state.u.abs().amax(dim=(-2, -1)), self.state.v.abs().amax(dim=(-2, -1))), dim=-1)

    def stable_step(self) -> Tensor:
        """``(B,)`` float64: the largest step the linear stability analysis allows each environment's flow."""
        return self._flow_measures(self.state.u, self.state.v, self.state.scalars)[1]

    def step_limits(self, max_velocity: Tensor, stable_dt: Tensor) -> tuple[Tensor, Tensor]:
        """The step to plan and the largest step to keep, ``(B,)`` float64 each.

        The planned step is the smallest of the step at the target Courant number ``cfl``, the stable step
        less a headroom of ``STABILITY_HEADROOM`` and ``dt_max``. A planned step is kept while it stays within
        ``1 + CFL_DRIFT`` of the Courant and ``dt_max`` parts and below the stable step itself, so the
        drift never leaves the stability bound.

        :param max_velocity: ``(B, 2)`` max ``|u|`` and ``|v|``.
        :param stable_dt: ``(B,)`` stable step of the flow (:meth:`stable_step`).
        """
        cfg, scheme = self.config, self.scheme
        stable_dt = stable_dt.to(torch.float64)
        if scheme.fixed_dt is not None:
            fixed = torch.full_like(stable_dt, scheme.fixed_dt)
            return fixed, fixed
        max_velocity = max_velocity.to(torch.float64)
        rate = max_velocity[:, 0] / cfg.dx + max_velocity[:, 1] / cfg.dy
        accuracy = (scheme.cfl / rate.clamp_min(1e-30)).clamp(max=scheme.dt_max)
        planned = torch.minimum(accuracy, stable_dt / (1 + STABILITY_HEADROOM))
        return planned, torch.minimum(accuracy * (1 + CFL_DRIFT), stable_dt)

    def _plan_step(
        self,
        previous_dt: Tensor,
        remaining: Tensor,
        measures: tuple[Tensor, Tensor, Tensor],
        planned_dt: Tensor,
        bounds: Tensor,
    ) -> tuple[tuple[Tensor, ...], Tensor]:
        """Each environment's next step and its checks; pure function.

        An environment keeps its planned step while :meth:`step_limits` allows it, and otherwise re-plans
        equal steps to the end of the advance.

        :param previous_dt: ``(B,)`` float64, 0 where there is no Adams-Bashforth history yet.
        :param remaining: ``(B,)`` float64 time left in the advance.
        :param measures: the flow's :meth:`_flow_measures`.
        :param planned_dt: ``(B,)`` float64 step planned so far (``inf`` before the first step of an advance).
        :param bounds: ``(B, S, 2)`` the values each scalar must stay within, tolerance included.
        :return: the plan: ``active``, ``dt`` (float64), ``dt`` and the AB2 ratio in the solver's dtype, a ``(B,)``
            failure code (see :data:`FAILURES`; ``BOUNDS_FAILURE + k`` for scalar ``k`` outside its bounds) and
            the ``(B,)`` mask of re-planned environments; and the flags ``(any failure, any re-planned)``.
        """
        scheme = self.scheme
        max_velocity, stable_dt, extent = measures
        active = remaining > REMAINING_TOLERANCE
        limit, keep = self.step_limits(max_velocity, stable_dt)
        replan = active & (planned_dt > keep)
        n_steps = torch.ceil(remaining / limit - 1e-9).clamp_min(1)
        dt = torch.where(replan, remaining / n_steps, planned_dt)
        ratio = torch.where(previous_dt > 0, dt / previous_dt.clamp_min(1e-30), torch.zeros_like(dt))
        rate = max_velocity[:, 0].double() / self.config.dx + max_velocity[:, 1].double() / self.config.dy
        unstable = ~torch.isfinite(max_velocity).all(-1) | (max_velocity.amax(-1) > scheme.velocity_limit)
        # NaN fails both comparisons, so a non-finite scalar counts as outside its bounds
        outside = ~((extent[..., 0] >= bounds[..., 0]) & (extent[..., 1] <= bounds[..., 1]))  # (B, S)
        first_outside = torch.argmax(outside.long(), dim=-1)
        # an adaptive step stays below the stable step by construction; a fixed one is only checked
        beyond_stable = (dt > stable_dt) if scheme.fixed_dt is not None else torch.zeros_like(active)
        failure = (
            torch.where(
                unstable,
                1,
                torch.where(
                    outside.any(-1),
                    BOUNDS_FAILURE + first_outside,
                    torch.where(
                        limit < scheme.dt_min,
                        2,
                        torch.where(dt * rate > scheme.cfl_limit, 3, torch.where(beyond_stable, 4, 0)),
                    ),
                ),
            )
            * active.long()
        )
        plan = (active, dt, dt.to(self.dtype), ratio.to(self.dtype), failure, replan)
        return plan, torch.stack(((failure > 0).any(), replan.any()))

    def _implicit_inverses(self, dt: Tensor, replan: Tensor, inverses: tuple[Tensor, ...]) -> tuple[Tensor, ...]:
        """The Crank-Nicolson inverses of u, v and the scalars, re-formed for the step ``dt`` where ``replan``.

        :param dt: ``(B,)`` float64 steps.
        :param replan: ``(B,)`` mask of the environments whose step changed.
        :param inverses: the current inverses (empty before the first step of an advance).
        """
        if not self.scheme.implicit_y_diffusion:
            return ()
        index = torch.nonzero(replan).flatten()
        a_velocity = 0.5 * self.config.viscosity * dt[index].view(-1, 1, 1)
        a_scalars = 0.5 * self._diffusivity64 * dt[index].view(-1, 1, 1, 1)
        new = (
            self._implicit_u.factor(a_velocity),
            self._implicit_v.factor(a_velocity),
            self._implicit_scalars.factor(a_scalars),
        )
        if not inverses:
            inverses = tuple(n.new_zeros(self.batch_size, *n.shape[1:]) for n in new)
        return tuple(old.index_put((index,), n) for old, n in zip(inverses, new, strict=True))

    def _masked_step(
        self,
        fields: tuple[Tensor, ...],
        history: tuple[Tensor, ...],
        plan: tuple[Tensor, ...],
        previous_dt: Tensor,
        remaining: Tensor,
        measures: tuple[Tensor, ...],
        bottom_offset: Tensor,
        top_offset: Tensor,
        inverses: tuple[Tensor, ...],
        bounds: Tensor,
        masked: bool,
    ) -> tuple:
        """Take the planned step where time remains, and plan the next one; pure function.

        Planning the next step here, from the new flow, saves a second compiled call per step.

        :param masked: some environment may have reached the end (``False`` when every one is known to run).
        :return: fields, history, previous_dt, remaining, the flow's measures (:meth:`_flow_measures`), the next
            plan (see :meth:`_plan_step`) and the flags ``(any time left, time left everywhere, any failure of the
            next plan, any re-planned)``.
        """
        active, dt, step_dt, ratio = plan[:4]
        out = self._step(*fields, *history, step_dt, ratio, bottom_offset, top_offset, inverses)
        new_fields, new_history = out[:4], out[4:7]
        new_measures = self._flow_measures(*new_fields[:3])

        def keep_finished(new: Tensor, old: Tensor) -> Tensor:
            if not masked:  # every environment is still running: skip a pass over every field
                return new
            return torch.where(active.view(-1, *([1] * (new.dim() - 1))), new, old)

        new_fields = tuple(keep_finished(n, o) for n, o in zip(new_fields, fields, strict=True))
        new_history = tuple(keep_finished(n, o) for n, o in zip(new_history, history, strict=True))
        new_measures = tuple(keep_finished(n, o) for n, o in zip(new_measures, measures, strict=True))
        new_previous_dt = torch.where(active, dt, previous_dt)
        new_remaining = remaining - torch.where(active, dt, torch.zeros_like(dt))
        next_plan, plan_flags = self._plan_step(new_previous_dt, new_remaining, new_measures, dt, bounds)
        still_running = new_remaining > REMAINING_TOLERANCE
        flags = torch.cat((torch.stack((still_running.any(), still_running.all())), plan_flags))
        return new_fields, new_history, new_previous_dt, new_remaining, new_measures, next_plan, flags

    def _controlled_step(
        self,
        fields: tuple[Tensor, ...],
        history: tuple[Tensor, ...],
        plan: tuple[Tensor, ...],
        previous_dt: Tensor,
        remaining: Tensor,
        measures: tuple[Tensor, ...],
        bottom_offset: Tensor,
        top_offset: Tensor,
        inverses: tuple[Tensor, ...],
        bounds: Tensor,
        masked: bool,
    ) -> tuple:
        """One planned step; see :meth:`_masked_step`."""
        return self._physics_function(
            fields, history, plan, previous_dt, remaining, measures, bottom_offset, top_offset, inverses, bounds, masked
        )

    def _first_plan(
        self, fields: tuple[Tensor, ...], previous_dt: Tensor, remaining: Tensor, bounds: Tensor
    ) -> tuple[tuple[Tensor, ...], tuple[Tensor, ...], Tensor]:
        """The flow's measures and the plan of an advance's first step; pure function (see :meth:`_plan_step`)."""
        measures = self._flow_measures(*fields[:3])
        planned_dt = torch.full_like(remaining, math.inf)  # every environment plans its steps on the first
        plan, flags = self._plan_step(previous_dt, remaining, measures, planned_dt, bounds)
        return measures, plan, flags

    def _initial_plan(self, *args: Tensor | tuple[Tensor, ...]) -> tuple:
        """The plan of an advance's first step; see :meth:`_first_plan`."""
        return self._plan_function(*args)

    def guard_bounds(self) -> Tensor:
        """``(B, S, 2)``: the values beyond which a scalar counts as diverged in the next advance.

        The maximum principle keeps a scalar of an advection-diffusion equation without sources within
        :attr:`scalar_bounds` (its initial field and its Dirichlet wall values since the last reset), and the
        central differences overshoot them by a little where a cell Peclet number exceeds 2: a scalar
        beyond its bounds by more than ``BOUNDS_TOLERANCE`` of their span is a bad solution.
        """
        low, high = self.scalar_bounds[..., 0], self.scalar_bounds[..., 1]
        span = high - low
        magnitude = torch.maximum(low.abs(), high.abs()).nan_to_num(0.0, posinf=0.0)
        slack = BOUNDS_TOLERANCE * span.nan_to_num(0.0, posinf=0.0) + 100 * torch.finfo(self.dtype).eps * magnitude
        return torch.stack((low - slack, high + slack), dim=-1)

    def advance(self, duration: float) -> int:
        """Integrate every environment by ``duration`` time units with adaptive steps.

        Each environment plans equal steps to the end of the advance from its own flow and re-plans them
        when its flow speeds up (see :class:`SchemeConfig` and :meth:`step_limits`).

        The environments are checked after every step: a non-finite or excessive velocity, a collapsed step,
        a Courant number beyond ``cfl_limit``, a fixed step beyond the stable one, or a scalar outside its
        maximum-principle bounds (:meth:`guard_bounds`) is a divergence. On divergence the state is left as it
        was before the call and :class:`SimulationDiverged` names the environments, their times, the cause
        and, for a scalar out of bounds, the field.

        :return: the number of steps taken (the largest over the batch).
        """
        if not (math.isfinite(duration) and duration > 10 * REMAINING_TOLERANCE):
            raise ValueError(f"duration must be positive and finite, got {duration}")
        start = self.state
        bottom_offset, top_offset = self._ghost_offsets()
        bounds = self.guard_bounds()
        fields = (start.u, start.v, start.scalars, start.pressure)
        with_history = start.with_history()
        history = (with_history.explicit_u, with_history.explicit_v, with_history.explicit_scalars)
        previous_dt = with_history.previous_dt
        remaining = torch.full_like(start.time, float(duration))
        measures, plan, plan_flags = self._call_compiled(self._initial_plan, fields, previous_dt, remaining, bounds)
        failed, any_replan = plan_flags.tolist()
        inverses: tuple[Tensor, ...] = ()
        steps = 0
        all_running = True
        while True:
            if failed:
                raise self._diverged(plan[4], duration - remaining)
            if any_replan:
                inverses = self._implicit_inverses(plan[1], plan[5], inverses)
            fields, history, previous_dt, remaining, measures, plan, flags = self._call_compiled(
                self._controlled_step,
                fields,
                history,
                plan,
                previous_dt,
                remaining,
                measures,
                bottom_offset,
                top_offset,
                inverses,
                bounds,
                not all_running,
            )
            steps += 1
            time_left, all_running, failed, any_replan = flags.tolist()
            if not time_left:
                break
        if failed:  # the checks of the last step's flow
            raise self._diverged(plan[4], duration - remaining)
        self.state = FlowState(
            *fields, start.bottom_temperature, start.time + duration, *history, previous_dt=previous_dt.clone()
        )
        return steps

    def _call_compiled(self, function: Callable[..., tuple], *args: Tensor | tuple[Tensor, ...] | bool) -> tuple:
        """Call ``function`` (a method that runs a compiled graph) and fall back to eager where compilation fails."""
        try:
            if not self.compiled:
                return function(*args)
            # inductor writes its notes while it compiles: at the first call of each graph, which the function and
            # its flags select. The silencing stays off the other calls, where it cost a tenth of a step at B = 1.
            specialisation = (function.__name__, *(arg for arg in args if isinstance(arg, bool)))
            if specialisation in self._compiled_specialisations:
                return function(*args)
            with _inductor_notes_silenced():
                result = function(*args)
            self._compiled_specialisations.add(specialisation)
            return result
        except Exception as error:  # torch.compile fails in backend-specific ways (no C++ compiler, ...)
            if not self.compiled:
                raise
            warnings.warn(f"torch.compile failed, the solver runs eagerly: {error!r}", stacklevel=3)
            self._plan_function, self._physics_function = self._first_plan, self._masked_step
            self.compiled = False
            return function(*args)

    def _diverged(self, failure: Tensor, elapsed: Tensor) -> SimulationDiverged:
        """The exception for the environments with a non-zero ``failure`` code, ``elapsed`` into the advance."""
        indices = torch.nonzero(failure > 0).flatten().tolist()
        codes = failure[indices].tolist()
        times = (self.state.time + elapsed)[indices].tolist()
        names = [spec.name for spec in self.config.scalars]
        fields = [names[code - BOUNDS_FAILURE] if code >= BOUNDS_FAILURE else None for code in codes]
        reasons = dict.fromkeys(FAILURES[min(code, BOUNDS_FAILURE)] for code in codes)
        return SimulationDiverged(indices, times, "; ".join(reasons), fields)


# Every solver's compiled step shares one cache of graphs, one per configuration, batch size, dtype and device
# met in the process (solvers of the same ones share a graph). Past torch's default of 8 graphs a function runs
# eagerly, with only a logged warning, about 8 times slower on CPU (docs/physics.md, "Compilation"), so the step
# allows more; a torch whose torch.compile lacks the argument keeps the global limit.
_RECOMPILE_LIMIT = {"recompile_limit": 128} if "recompile_limit" in inspect.signature(torch.compile).parameters else {}
REMAINING_TOLERANCE = 1e-9  # time units; below this an advance has reached its end
# a planned step is kept while the flow speeds up by up to this fraction (the Courant number may exceed the
# target by as much), so that the Crank-Nicolson inverses are re-formed rarely
CFL_DRIFT = 0.1
# a step is planned this fraction below the stable step, so that it is kept while the flow speeds up a little
STABILITY_HEADROOM = 0.01
STABILITY_BINS = 16  # bins of |u| in which the cells' velocities are gathered for the stable step
BOUNDS_FAILURE = 5  # failure code of scalar 0 outside its bounds; scalar k is BOUNDS_FAILURE + k
FAILURES = {
    1: "non-finite or excessive velocity",
    2: "time step collapsed",
    3: "Courant number beyond limit",
    4: "fixed step beyond the stable step",
    BOUNDS_FAILURE: "scalar outside its maximum-principle bounds",
}
# a scalar may overshoot its bounds by this fraction of their span before it counts as diverged (see
# BoussinesqSolver.guard_bounds): above the overshoots of resolved runs and below that of an under-resolved one
# (benchmarks/solver_stability.py)
BOUNDS_TOLERANCE = 0.05
# the Courant number dt (max|u|/dx + max|v|/dy) up to which a forward-Euler step of the van Leer TVD fluxes keeps
# a scalar within its bounds (operators.tvd_advect_scalar); each Runge-Kutta stage of a TVD scalar stays below it
TVD_COURANT = 0.5
