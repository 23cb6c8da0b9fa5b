r"""From actions to the bottom-wall temperature (paper, section 3.4), as pure batched functions.

The bottom wall is split into ``N`` equal segments; the raw actions ``a in [-1, 1]^N`` (one per segment)
become a wall temperature ``T_H + dT(x)`` in four steps:

1. clipping to ``[-1, 1]`` (the action space's bounds);
2. zero mean, ``a'_j = a_j - mean(a)`` (eq. 9), so the actuation adds no net heat;
3. proportional rescale ``a~ = a' C / ||a'||_inf`` whenever ``||a'||_inf > C`` (eq. 10, ``C = 0.75``);
4. a piecewise-constant profile with cubic Hermite transitions ``3t^2 - 2t^3`` of width ``f w`` centred on
   every segment boundary (``w = Lx / N``, ``f = 0.1``; periodic wrap), scaled by ``scale`` (1:1 by default,
   so ``C = 0.75`` is 75 % of ``T_H - T_C``).

Each transition is antisymmetric about its boundary, so the smoothed profile has the same integral as the
step profile. The solver's wall value of a cell is the *cell average* of the smoothed profile, computed
exactly from the antiderivative of the Hermite ramp (the transition, 0.063 wide at the defaults, is
narrower than a 0.065-wide cell, so point sampling would lose it). The cell averages therefore sum to
zero to round-off for any grid, including the 9.6 cells per segment of 96 / 10.
"""

from __future__ import annotations

import math

import torch

Tensor = torch.Tensor

DEFAULT_AMPLITUDE_CAP = 0.75
DEFAULT_SMOOTHING_FRACTION = 0.1


def zero_mean(actions: Tensor) -> Tensor:
    """Subtract the mean over the last (segment) axis (eq. 9)."""
    return actions - actions.mean(dim=-1, keepdim=True)


def cap_amplitude(actions: Tensor, cap: float = DEFAULT_AMPLITUDE_CAP) -> Tensor:
    """Scale each action vector down proportionally where its largest magnitude exceeds ``cap`` (eq. 10)."""
    peak = actions.abs().amax(dim=-1, keepdim=True)
    return actions * torch.where(peak > cap, cap / peak.clamp_min(torch.finfo(actions.dtype).tiny), 1.0)


def constrain_actions(actions: Tensor, cap: float = DEFAULT_AMPLITUDE_CAP) -> Tensor:
    """Clip to ``[-1, 1]``, remove the mean and cap the amplitude: the per-segment values ``a~``."""
    return cap_amplitude(zero_mean(actions.clamp(-1.0, 1.0)), cap)


def _ramp_antiderivative(t: Tensor) -> Tensor:
    """Antiderivative of the Hermite ramp ``S(t) = 3t^2 - 2t^3`` on [0, 1] (0 before, 1 after), ``F(0) = 0``."""
    inside = t.clamp(0.0, 1.0)
    return inside.pow(3) - 0.5 * inside.pow(4) + (t - 1.0).clamp_min(0.0)


def _ramp_average(start: Tensor, end: Tensor, boundary: Tensor, width: float) -> Tensor:
    """Mean over ``[start, end]`` of the ramp rising from 0 to 1 across ``[boundary - width/2, boundary + width/2]``."""
    if width == 0.0:
        return ((end - boundary).clamp_min(0.0) - (start - boundary).clamp_min(0.0)) / (end - start)
    position = lambda x: (x - boundary) / width + 0.5  # noqa: E731
    return width * (_ramp_antiderivative(position(end)) - _ramp_antiderivative(position(start))) / (end - start)


def segment_profile_matrix(n_columns: int, n_segments: int, smoothing_fraction: float = DEFAULT_SMOOTHING_FRACTION) -> Tensor:
    """``(n_columns, n_segments)`` matrix ``M`` with ``dT = M a~``: cell averages of the smoothed profile.

    Column ``j`` is the cell-averaged smoothed indicator of segment ``j``; the columns sum to one in every
    cell (a constant action gives a constant profile) and every column integrates to one segment width.
    The wall has unit length here (cells and segments are fractions of ``Lx``), so the matrix does not
    depend on ``Lx``.

    :param n_columns: grid cells along the wall.
    :param n_segments: actuated segments ``N``.
    :param smoothing_fraction: width of each Hermite transition as a fraction of the segment width (< 1).
    """
    if not 0.0 <= smoothing_fraction < 1.0:
        raise ValueError(f"smoothing_fraction must be in [0, 1), got {smoothing_fraction}")
    if n_segments < 1 or n_columns < 1:
        raise ValueError(f"n_columns and n_segments must be positive, got {n_columns} and {n_segments}")
    edges = torch.arange(n_columns + 1, dtype=torch.float64) / n_columns
    start, end = edges[:-1, None], edges[1:, None]
    segment = 1.0 / n_segments
    width = smoothing_fraction * segment
    matrix = torch.zeros(n_columns, n_segments, dtype=torch.float64)
    left_edges = torch.arange(n_segments, dtype=torch.float64)[None, :] * segment
    # segment j is "ramp up at its left edge minus ramp up at its right edge"; the images at +-1 wrap the
    # transitions of the first and last segments around the periodic wall
    for image in (-1.0, 0.0, 1.0):
        left = left_edges + image
        matrix += _ramp_average(start, end, left, width) - _ramp_average(start, end, left + segment, width)
    return matrix


def smoothed_profile(
    actions: Tensor, x: Tensor, length: float = 2 * math.pi, smoothing_fraction: float = DEFAULT_SMOOTHING_FRACTION
) -> Tensor:
    """Point values of the smoothed profile of per-segment values ``actions`` ``(..., N)`` at positions ``x``.

    This is the continuous profile whose cell averages :func:`segment_profile_matrix` gives; it is C^1
    (the Hermite ramp has zero slope at both ends), which the tests check.
    """
    n_segments = actions.shape[-1]
    segment = length / n_segments
    width = smoothing_fraction * segment
    phase = torch.remainder(x, length) / segment  # position in segment widths, in [0, N)
    index = torch.floor(phase).long().clamp_max(n_segments - 1)
    offset = (phase - index) * segment  # distance from the segment's left boundary
    here = actions[..., index]
    left = actions[..., (index - 1) % n_segments]
    right = actions[..., (index + 1) % n_segments]
    if width == 0.0:
        return here
    ramp = lambda t: (3 - 2 * t) * t * t  # noqa: E731
    # the transition straddles each boundary: half of it inside this segment, half in the neighbour
    t_left = (offset / width + 0.5).clamp(0.0, 1.0)
    t_right = ((offset - segment) / width + 0.5).clamp(0.0, 1.0)
    profile = left + (here - left) * ramp(t_left)
    return profile + (right - here) * ramp(t_right)


class WallActuation:
    """The action-to-wall-temperature map of one wall grid, precomputed for batched use.

    :param n_columns: grid cells along the wall (the solver's ``nx``).
    :param n_segments: actuated segments ``N``.
    :param amplitude_cap: ``C`` of eq. 10.
    :param smoothing_fraction: Hermite transition width as a fraction of the segment width.
    :param scale: temperature per unit of action (``dT = scale * profile``).
    :param dtype: dtype of the returned profiles.
    :param device: device of the returned profiles.
    """

    def __init__(
        self,
        n_columns: int,
        n_segments: int,
        amplitude_cap: float = DEFAULT_AMPLITUDE_CAP,
        smoothing_fraction: float = DEFAULT_SMOOTHING_FRACTION,
        scale: float = 1.0,
        dtype: torch.dtype = torch.float64,
        device: torch.device | str = "cpu",
    ) -> None:
        if not 0.0 < amplitude_cap <= 1.0:
            raise ValueError(f"amplitude_cap must be in (0, 1], got {amplitude_cap}")
        if not math.isfinite(scale):
            raise ValueError(f"scale must be finite, got {scale}")
        self.n_segments = n_segments
        self.amplitude_cap = amplitude_cap
        self.scale = scale
        self.matrix = segment_profile_matrix(n_columns, n_segments, smoothing_fraction).to(dtype=dtype, device=device)

    def constrain(self, actions: Tensor) -> Tensor:
        """Per-segment values ``a~`` ``(B, N)`` after clipping, zero mean and cap."""
        return constrain_actions(actions.to(self.matrix), self.amplitude_cap)

    def profile(self, constrained: Tensor) -> Tensor:
        """Wall perturbation ``dT`` ``(B, n_columns)`` of already constrained per-segment values."""
        return self.scale * constrained.to(self.matrix) @ self.matrix.T

    def __call__(self, actions: Tensor) -> Tensor:
        """Wall perturbation ``dT`` ``(B, n_columns)`` of raw actions ``(B, N)``."""
        return self.profile(self.constrain(actions))
