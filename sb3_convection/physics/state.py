"""The batched flow state and its file format."""

from __future__ import annotations

import dataclasses
import math
import os
from dataclasses import dataclass
from typing import Any

import torch

from sb3_convection.physics.config import RBCConfig

Tensor = torch.Tensor

STATE_FORMAT = "sb3_convection.flow_state"
STATE_VERSION = 1


class SimulationDiverged(RuntimeError):
    """The simulation of one or more environments blew up.

    :param env_indices: the environments of the batch that diverged.
    :param times: their simulated times when it was detected.
    :param reason: what was detected (non-finite field, velocity or Courant number beyond its limit).
    """

    def __init__(self, env_indices: list[int], times: list[float], reason: str) -> None:
        self.env_indices = env_indices
        self.times = times
        self.reason = reason
        where = ", ".join(f"env {i} at t={t:.4f}" for i, t in zip(env_indices, times, strict=True))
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

    def repeat(self, batch_size: int) -> FlowState:
        """Broadcast a one-environment state to ``batch_size`` environments."""
        if self.batch_size != 1:
            raise ValueError(f"only a one-environment state can be repeated, this one has {self.batch_size}")
        return self.map(lambda t: t.expand(batch_size, *t.shape[1:]).clone())

    def to(self, device: torch.device | str | None = None, dtype: torch.dtype | None = None) -> FlowState:
        """Move to ``device`` and cast the fields (not the float64 ``time``) to ``dtype``."""

        def convert(name: str, tensor: Tensor) -> Tensor:
            keep_dtype = name == "time" or dtype is None
            return tensor.to(device=device) if keep_dtype else tensor.to(device=device, dtype=dtype)

        return FlowState(**{k: None if t is None else convert(k, t) for k, t in self._tensor_fields().items()})

    def check_shapes(self, config: RBCConfig) -> None:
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

    def save(self, path: str | os.PathLike[str], config: RBCConfig) -> None:
        """Write the state with its config; the file is replaced atomically, so a crash loses nothing."""
        self.check_shapes(config)
        payload = {
            "format": STATE_FORMAT,
            "version": STATE_VERSION,
            "config": config.to_dict(),
            "tensors": {k: None if t is None else t.detach().cpu() for k, t in self._tensor_fields().items()},
        }
        temporary = f"{os.fspath(path)}.tmp"
        torch.save(payload, temporary)
        os.replace(temporary, path)

    @classmethod
    def load(cls, path: str | os.PathLike[str], config: RBCConfig | None = None) -> tuple[FlowState, RBCConfig]:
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
        stored = RBCConfig.from_dict(payload["config"])
        if config is not None and not configs_match(stored, config):
            raise ValueError(f"flow state file {path!r} was written for {stored}, not for {config}")
        state = cls(**payload["tensors"])
        state.check_shapes(stored)
        return state, stored


def configs_match(first: RBCConfig, second: RBCConfig) -> bool:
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
