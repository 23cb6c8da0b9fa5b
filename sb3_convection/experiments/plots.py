"""Figures of flow states and time series, written as PNG files."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib
import numpy as np

matplotlib.use("Agg")  # files only: no display is needed or assumed

import matplotlib.pyplot as plt

from sb3_convection.physics.config import RBCConfig
from sb3_convection.physics.state import FlowState


def plot_temperature_field(state: FlowState, config: RBCConfig, path: str | Path, env_index: int = 0, title: str = "") -> Path:
    """Temperature of one environment with the velocity at the cell centres as arrows."""
    temperature = state.temperature[env_index].detach().cpu().double().numpy()
    u = state.u[env_index].detach().cpu().double().numpy()
    v = state.v[env_index].detach().cpu().double().numpy()
    u_centre = 0.5 * (u + np.roll(u, -1, axis=-1))
    v_centre = 0.5 * (v[1:] + v[:-1])
    extent = (0.0, config.lx, -0.5 * config.ly, 0.5 * config.ly)
    figure, axis = plt.subplots(figsize=(9, 3.4))
    image = axis.imshow(temperature, origin="lower", extent=extent, cmap="RdBu_r", aspect="equal")
    step = max(1, config.nx // 24)  # about 24 arrows across
    x = (np.arange(config.nx) + 0.5) * config.dx
    y = -0.5 * config.ly + (np.arange(config.ny) + 0.5) * config.dy
    axis.quiver(x[::step], y[::step], u_centre[::step, ::step], v_centre[::step, ::step], scale=15, width=0.002)
    axis.set_xlabel("x")
    axis.set_ylabel("y")
    axis.set_title(title or f"temperature, t = {state.time[env_index].item():.1f}")
    figure.colorbar(image, ax=axis, label="T", shrink=0.8)
    figure.tight_layout()
    path = Path(path)
    figure.savefig(path, dpi=120)
    plt.close(figure)
    return path


def plot_time_series(
    times: Sequence[float], series: dict[str, Sequence[float]], path: str | Path, ylabel: str, title: str = ""
) -> Path:
    """One line per named series against time."""
    figure, axis = plt.subplots(figsize=(6.5, 3.6))
    for name, values in series.items():
        axis.plot(times, values, label=name)
    return _finish_line_plot(figure, axis, "t (free-fall units)", ylabel, title, path)


def read_monitor(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """Episode returns and lengths from an SB3 ``monitor.csv`` (a JSON comment line, then ``r,l,t`` rows)."""
    table = np.genfromtxt(path, delimiter=",", names=True, skip_header=1, ndmin=1)
    return np.asarray(table["r"], dtype=float), np.asarray(table["l"], dtype=int)


def plot_learning_curve(returns: np.ndarray, lengths: np.ndarray, path: str | Path, title: str = "") -> Path:
    """Episode returns against training timesteps (episodes of all environments in the order they ended)."""
    figure, axis = plt.subplots(figsize=(6.5, 3.6))
    timesteps = np.cumsum(lengths)
    axis.plot(timesteps, returns, ".", alpha=0.5, label="episode")
    window = min(10, len(returns))
    if window > 1:
        smooth = np.convolve(returns, np.ones(window) / window, mode="valid")
        axis.plot(timesteps[window - 1 :], smooth, label=f"mean of {window}")
    return _finish_line_plot(figure, axis, "timesteps", "episode return", title, path)


def _finish_line_plot(figure: plt.Figure, axis: plt.Axes, xlabel: str, ylabel: str, title: str, path: str | Path) -> Path:
    axis.set_xlabel(xlabel)
    axis.set_ylabel(ylabel)
    if title:
        axis.set_title(title)
    axis.grid(alpha=0.3)
    axis.legend()
    figure.tight_layout()
    path = Path(path)
    figure.savefig(path, dpi=120)
    plt.close(figure)
    return path
