"""The batched flow state and its file format."""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from sb3_convection.file_utils import write_atomically
from sb3_convection.physics.config import FlowConfig, config_from_dict
from sb3_convection.physics.grid import cell_centres_x, cell_centres_y, face_positions_x, face_positions_y

Tensor = torch.Tensor
# a field given to FlowState.from_fields: a callable of (x, y) tensors, or values at the field's positions
FieldSpec = Callable[[Tensor, Tensor], Any] | Tensor | np.ndarray | float

STATE_FORMAT = "sb3_convection.flow_state"
STATE_VERSION = 1


class SimulationDiverged(RuntimeError):
    """The simulation of one or more environments blew up.

    :param env_indices: the environments of the batch that diverged.
    :param times: their simulated times when it was detected.
    :param reason: what was detected (non-finite or excessive velocity, Courant number beyond its limit, a
        scalar outside its maximum-principle bounds, ...).
    :param fields: per environment, the name of the scalar found outside its bounds (``None`` for the other
        causes); ``None`` for none at all.
    """

    def __init__(
        self, env_indices: list[int], times: list[float], reason: str, fields: list[str | None] | None = None
    ) -> None:
        self.env_indices = env_indices
        self.times = times
        self.reason = reason
        self.fields = fields if fields is not None else [None] * len(env_indices)
        where = ", ".join(
            f"env {i} at t={t:.4f}" + ("" if field is None else f" (field {field})")
            for i, t, field in zip(env_indices, times, self.fields, strict=True)
        )
        super().__init__(f"simulation diverged ({reason}): {where}")


@dataclass
class FlowState:
    """State of ``B`` environments (shapes in :mod:`sb3_convection.physics.operators`).

    ``explicit_*`` hold the previous step's explicit right-hand sides for Adams-Bashforth and
    ``previous_dt`` its step; they are ``None`` after a reset (or ``previous_dt`` is 0 for an environment),
    and the first step is then forward Euler.

    :param u: x-velocity ``(B, ny, nx)``.
    :param v: y-velocity ``(B, ny+1, nx)`` including the two wall rows.
    :param scalars: ``(B, S, ny, nx)``; scalar 0 is the temperature.
    :param pressure: ``(B, ny, nx)``.
    :param bottom_temperature: actuated bottom-wall temperature ``T_H + dT(x)``, ``(B, nx)``.
    :param time: simulated time per environment, ``(B,)`` float64.
    """

    u: Tensor
    v: Tensor
    scalars: Tensor
    pressure: Tensor
    bottom_temperature: Tensor
    time: Tensor
    explicit_u: Tensor | None = None
    explicit_v: Tensor | None = None
    explicit_scalars: Tensor | None = None
    previous_dt: Tensor | None = None

    @classmethod
    def from_fields(
        cls,
        config: FlowConfig,
        T: FieldSpec | None = None,
        u: FieldSpec | None = None,
        v: FieldSpec | None = None,
        scalars: dict[str, FieldSpec] | None = None,
        bottom_temperature: Callable[[Tensor], Any] | Tensor | np.ndarray | float | None = None,
        batch_size: int | None = None,
    ) -> FlowState:
        """A state (float64, at rest in time, no history) from the user's own fields.

        Each field is a callable of ``(x, y)`` (float64 tensors, broadcast to the field's grid, see
        :mod:`sb3_convection.physics.grid`), or its values at the field's own positions, one environment
        ``(rows, nx)`` or several ``(B, rows, nx)``, or a constant:

        * ``T`` and the other ``scalars`` at the cell centres ``(cell_centres_x, cell_centres_y)``, ``(ny, nx)``;
        * ``u`` at the vertical faces ``(face_positions_x, cell_centres_y)``, ``(ny, nx)``;
        * ``v`` at the horizontal faces ``(cell_centres_x, face_positions_y)``, ``(ny + 1, nx)``; rows 0 and
          ``ny`` are the walls, where ``v`` must be zero (a callable's wall values are set to zero);
        * ``bottom_temperature`` a callable of ``x`` or values at ``cell_centres_x``, ``(nx,)`` or ``(B, nx)``.

        Missing fields are the conduction state's (linear ``T`` between the walls, zero for another scalar
        without two Dirichlet walls, fluid at rest, ``T_H`` at the bottom). The velocity need not be
        divergence-free: the first step's projection removes its divergent part.

        :param config: the grid and walls.
        :param T: the temperature (scalar 0).
        :param u: the x-velocity.
        :param v: the y-velocity.
        :param scalars: the other scalars of ``config``, by name.
        :param bottom_temperature: the bottom-wall temperature ``T_H + dT(x)``.
        :param batch_size: environments; by default the largest batch of the given arrays (others are repeated).
        """
        names = [spec.name for spec in config.scalars]
        given = dict(scalars or {})
        unknown = sorted(set(given) - set(names[1:]))
        if unknown:
            raise ValueError(f"unknown scalar(s) {unknown}: the config's other scalars are {names[1:]}")
        if T is not None:
            given[names[0]] = T
        xc, yc, xf, yf = cell_centres_x(config), cell_centres_y(config), face_positions_x(config), face_positions_y(config)
        fields = {name: _field_values(name, spec, xc, yc) for name, spec in given.items()}
        if u is not None:
            fields["u"] = _field_values("u", u, xf, yc)
        if v is not None:
            fields["v"] = _field_values("v", v, xc, yf).clone()
            if callable(v):
                fields["v"][:, [0, -1]] = 0.0
            elif fields["v"][:, [0, -1]].abs().max() > 0:
                raise ValueError("v must be zero at the walls (rows 0 and ny of the (ny + 1, nx) array)")
        if bottom_temperature is not None:
            wall = bottom_temperature(xc) if callable(bottom_temperature) else bottom_temperature
            fields["bottom_temperature"] = _field_values("bottom_temperature", wall, xc, yc[:1])[:, 0]
        sizes = {len(field) for field in fields.values()} - {1}
        if len(sizes) > 1 or (batch_size is not None and sizes and sizes != {batch_size}):
            raise ValueError(f"the fields hold different numbers of environments: {sorted(sizes)}")
        batch = batch_size or (sizes.pop() if sizes else 1)
        ny, nx = config.ny, config.nx
        # the conduction state: linear profiles between Dirichlet walls, which the discrete equations keep exactly
        # (their ghost values extrapolate them)
        fraction = (yc + 0.5 * config.ly) / config.ly  # 0 at the bottom wall, 1 at the top
        scalar_fields = torch.zeros(batch, len(names), ny, nx, dtype=torch.float64)
        for index, spec in enumerate(config.scalars):
            if spec.bottom.kind == "dirichlet" and spec.top.kind == "dirichlet":
                scalar_fields[:, index] = (spec.bottom.value + (spec.top.value - spec.bottom.value) * fraction)[:, None]
            if spec.name in fields:
                scalar_fields[:, index] = fields[spec.name]
        zeros = torch.zeros(batch, ny, nx, dtype=torch.float64)

        def field_or(name: str, default: Tensor) -> Tensor:
            return fields[name].expand(batch, *default.shape[1:]).clone() if name in fields else default

        return cls(
            u=field_or("u", zeros.clone()),
            v=field_or("v", torch.zeros(batch, ny + 1, nx, dtype=torch.float64)),
            scalars=scalar_fields,
            pressure=zeros,
            bottom_temperature=field_or("bottom_temperature", torch.full((batch, nx), config.t_bottom, dtype=torch.float64)),
            time=torch.zeros(batch, dtype=torch.float64),
        )

    @property
    def batch_size(self) -> int:
        return self.u.shape[0]

    @property
    def temperature(self) -> Tensor:
        return self.scalars[:, 0]

    def _tensor_fields(self) -> dict[str, Tensor | None]:
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}

    def map(self, function: Any) -> FlowState:
        """A new state with ``function`` applied to every tensor (``None`` history stays ``None``)."""
        return FlowState(**{k: None if t is None else function(t) for k, t in self._tensor_fields().items()})

    def with_history(self) -> FlowState:
        """This state with a zero history (``previous_dt = 0``) in place of a missing one."""
        if self.previous_dt is not None:
            return self
        return dataclasses.replace(
            self,
            explicit_u=torch.zeros_like(self.u),
            # contiguous, as after a step, so that a compiled step does not recompile for the second step
            explicit_v=torch.zeros_like(self.v[:, 1:-1], memory_format=torch.contiguous_format),
            explicit_scalars=torch.zeros_like(self.scalars),
            previous_dt=torch.zeros_like(self.time),
        )

    @classmethod
    def concatenate(cls, states: Sequence[FlowState]) -> FlowState:
        """The environments of ``states`` in one state, in order; where some have a history and others none,
        those without get a zero history (a fresh start, as after a reset)."""
        if not states:
            raise ValueError("no states to concatenate")
        if len({state.previous_dt is None for state in states}) > 1:
            states = [state.with_history() for state in states]
        fields = [state._tensor_fields() for state in states]
        return cls(
            **{name: None if tensor is None else torch.cat([f[name] for f in fields]) for name, tensor in fields[0].items()}
        )

    def repeat(self, batch_size: int) -> FlowState:
        """Broadcast a one-environment state to ``batch_size`` environments."""
        if self.batch_size != 1:
            raise ValueError(f"only a one-environment state can be repeated, this one has {self.batch_size}")
        return self.map(lambda t: t.expand(batch_size, *t.shape[1:]).clone())

    def to(self, device: torch.device | str | None = None, dtype: torch.dtype | None = None) -> FlowState:
        """Move to ``device`` and cast the fields (not the float64 ``time`` and ``previous_dt``) to ``dtype``."""

        def convert(name: str, tensor: Tensor) -> Tensor:
            keep_dtype = name in ("time", "previous_dt") or dtype is None
            return tensor.to(device=device) if keep_dtype else tensor.to(device=device, dtype=dtype)

        return FlowState(**{k: None if t is None else convert(k, t) for k, t in self._tensor_fields().items()})

    def check_shapes(self, config: FlowConfig) -> None:
        """Raise ``ValueError`` if the tensors do not fit ``config``."""
        b, ny, nx, n_scalars = self.batch_size, config.ny, config.nx, len(config.scalars)
        expected = {
            "u": (b, ny, nx),
            "v": (b, ny + 1, nx),
            "scalars": (b, n_scalars, ny, nx),
            "pressure": (b, ny, nx),
            "bottom_temperature": (b, nx),
            "time": (b,),
        }
        for name, shape in expected.items():
            actual = tuple(getattr(self, name).shape)
            if actual != shape:
                raise ValueError(f"state field {name!r} has shape {actual}, expected {shape} for {config}")

    def save(self, path: str | os.PathLike[str], config: FlowConfig) -> None:
        """Write the state with its config; the file is replaced atomically, so a crash loses nothing."""
        self.check_shapes(config)
        payload = {
            "format": STATE_FORMAT,
            "version": STATE_VERSION,
            "config": config.to_dict(),
            "tensors": {k: None if t is None else t.detach().cpu() for k, t in self._tensor_fields().items()},
        }
        write_atomically(path, lambda partial: torch.save(payload, partial))

    @classmethod
    def load(cls, path: str | os.PathLike[str], config: FlowConfig | None = None) -> tuple[FlowState, FlowConfig]:
        """Read a state file; with ``config`` given, a file written for another config is an error.

        :return: the state (on the CPU, in the file's dtype) and the config it was written for.
        """
        path = os.fspath(path)
        if not os.path.exists(path):
            raise FileNotFoundError(f"flow state file {path!r} does not exist")
        try:
            payload = torch.load(path, map_location="cpu", weights_only=True)
        except Exception as error:  # torch raises several types for truncated or foreign files
            raise ValueError(f"flow state file {path!r} is corrupt or not a flow state: {error}") from error
        if not isinstance(payload, dict) or payload.get("format") != STATE_FORMAT:
            raise ValueError(f"file {path!r} is not a {STATE_FORMAT} file")
        if payload.get("version") != STATE_VERSION:
            raise ValueError(f"flow state file {path!r} has version {payload.get('version')}, expected {STATE_VERSION}")
        stored = config_from_dict(payload["config"])
        if config is not None and not configs_match(stored, config):
            raise ValueError(f"flow state file {path!r} was written for {stored}, not for {config}")
        state = cls(**payload["tensors"])
        state.check_shapes(stored)
        return state, stored


def _field_values(name: str, spec: FieldSpec, x: Tensor, y: Tensor) -> Tensor:
    """``(B, len(y), len(x))`` float64 values of a field given as in :meth:`FlowState.from_fields` at ``(x, y)``."""
    shape = (len(y), len(x))
    if callable(spec):
        field = torch.as_tensor(spec(x[None, :], y[:, None]), dtype=torch.float64)
    else:
        field = torch.as_tensor(spec, dtype=torch.float64)
        if name == "bottom_temperature" and field.dim() in (1, 2):  # (nx,) or (B, nx): one row
            field = field.unsqueeze(-2)
    expected = (shape[1],) if name == "bottom_temperature" else shape
    wrong_shape = ValueError(f"field {name!r} must have shape {expected} or (B, *{expected}), got {tuple(field.shape)}")
    if field.dim() <= 2:  # one environment, or a constant or a callable's result that broadcasts to one
        try:
            field = field.expand(shape)[None]
        except RuntimeError:
            raise wrong_shape from None
    if field.dim() != 3 or tuple(field.shape[1:]) != shape:
        raise wrong_shape
    if not torch.isfinite(field).all():
        raise ValueError(f"field {name!r} contains NaN or infinite values")
    return field


def configs_match(first: FlowConfig, second: FlowConfig) -> bool:
    """Same type and the same parameters up to float round-off (``2*pi`` written and read back)."""
    if type(first) is not type(second):
        return False
    for name, value in dataclasses.asdict(first).items():
        other = getattr(second, name)
        if isinstance(value, float) and not math.isclose(value, other, rel_tol=1e-12):
            return False
        if not isinstance(value, float) and value != other:
            return False
    return True
