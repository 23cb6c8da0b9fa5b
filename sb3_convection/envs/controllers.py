"""Classical controllers and the evaluation loops for them and for learned policies.

Every controller has SB3's ``predict(observation, state, episode_start, deterministic)`` interface, so
:func:`evaluate_controller` runs them and trained SB3 models (recurrent ones included) the same way;
:func:`evaluate_multi_agent` runs a multi-agent model on the rows of one flow.
The controllers read only the observation (layout in :mod:`sb3_convection.envs.batch`).
"""

from __future__ import annotations

import math
from typing import Any, Protocol

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env import VecEnv

from sb3_convection.envs.batch import SALINITY_DIAGNOSTICS
from sb3_convection.physics.diagnostics import variance_half_lives


class Predictor(Protocol):
    def predict(
        self,
        observation: np.ndarray,
        state: Any = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = False,
    ) -> tuple[np.ndarray, Any]: ...


def _starts_episode(state: Any, episode_start: Any) -> bool:
    """Whether a controller's ``predict`` begins an episode: no state yet, or SB3's ``episode_start`` flag."""
    return state is None or (episode_start is not None and bool(np.asarray(episode_start).any()))


class ZeroController:
    """No actuation: the uncontrolled flow.

    :param n_segments: actions per step.
    """

    def __init__(self, n_segments: int) -> None:
        self.n_segments = n_segments

    def predict(
        self, observation: np.ndarray, state: Any = None, episode_start: Any = None, deterministic: bool = True
    ) -> tuple[np.ndarray, Any]:
        return np.zeros(self.n_segments, dtype=np.float32), state


class RandomController:
    """Independent uniform actions in [-1, 1] every step.

    :param n_segments: actions per step.
    :param seed: seed of its generator.
    """

    def __init__(self, n_segments: int, seed: int | None = None) -> None:
        self.n_segments = n_segments
        self.rng = np.random.default_rng(seed)

    def predict(
        self, observation: np.ndarray, state: Any = None, episode_start: Any = None, deterministic: bool = True
    ) -> tuple[np.ndarray, Any]:
        return self.rng.uniform(-1.0, 1.0, self.n_segments).astype(np.float32), state


class SinusoidalController:
    """A pattern ``a_j = amplitude sin(2 pi k (j + 1/2) / N + phase - 2 pi t / period)``: standing or travelling.

    With no ``period`` the pattern is held for the whole episode; with one it travels along the wall
    towards increasing ``x``, one wavelength per ``period`` time units (``t`` counts the episode's actions
    times ``action_duration``).

    :param n_segments: actions per step.
    :param wavenumber: periods ``k`` along the wall (2 for a pattern commensurate with 4 rolls).
    :param amplitude: of the pattern (the cap of 0.75 applies afterwards).
    :param phase: in radians.
    :param period: time units per wavelength of travel; ``None`` for a standing pattern.
    :param action_duration: time units per step.
    """

    def __init__(
        self,
        n_segments: int,
        wavenumber: int = 2,
        amplitude: float = 0.75,
        phase: float = 0.0,
        period: float | None = None,
        action_duration: float = 1.5,
    ) -> None:
        if period is not None and period <= 0:
            raise ValueError(f"period must be positive, got {period}")
        self.centres = (np.arange(n_segments) + 0.5) / n_segments
        self.wavenumber = wavenumber
        self.amplitude = amplitude
        self.phase = phase
        self.period = period
        self.action_duration = action_duration

    def predict(
        self, observation: np.ndarray, state: int | None = None, episode_start: Any = None, deterministic: bool = True
    ) -> tuple[np.ndarray, int]:
        """``state`` is the number of steps taken in the episode (``None`` or an episode start resets it)."""
        starting = _starts_episode(state, episode_start)
        step = 0 if starting else int(state)
        travel = 0.0 if self.period is None else 2 * math.pi * step * self.action_duration / self.period
        pattern = self.amplitude * np.sin(2 * math.pi * self.wavenumber * self.centres + self.phase - travel)
        return pattern.astype(np.float32), step + 1


class PDController:
    """Proportional-derivative feedback on the local temperature above each segment.

    The sensed signal of segment ``j`` is the temperature anomaly ``T'_j`` (its mean over the segment's
    observation columns at one height, minus the mean over the wall) and the action
    ``a_j = -(k_p T'_j + k_d dT'_j/dt)``: warm rising plumes get a cooler wall below them, cold descending
    ones a warmer wall, which opposes the rolls and lowers Nu (negative gains raise it). The derivative
    is a backward difference over one action period; it is zero on an episode's first step. The
    defaults lower Nu by about 13 % within 45 time units on the 48x32 grid (``tests/test_envs_controllers.py``).

    :param n_segments: actions per step.
    :param proportional_gain: ``k_p`` (per unit of normalised temperature).
    :param derivative_gain: ``k_d`` (per unit of normalised temperature per time unit).
    :param sensing_height: height of the sensed row as a fraction of the depth (0 = bottom wall).
    :param action_duration: time units per step, for the derivative.
    """

    def __init__(
        self,
        n_segments: int,
        proportional_gain: float = 8.0,
        derivative_gain: float = 0.0,
        sensing_height: float = 0.5,
        action_duration: float = 1.5,
    ) -> None:
        if not 0.0 <= sensing_height <= 1.0:
            raise ValueError(f"sensing_height must be in [0, 1], got {sensing_height}")
        self.n_segments = n_segments
        self.proportional_gain = proportional_gain
        self.derivative_gain = derivative_gain
        self.sensing_height = sensing_height
        self.action_duration = action_duration

    def sensed_anomaly(self, observation: np.ndarray) -> np.ndarray:
        """``T'_j`` of one observation ``(C, h, w)``, ``(N,)``."""
        temperature = observation[0]
        row = min(int(self.sensing_height * temperature.shape[0]), temperature.shape[0] - 1)
        columns = temperature[row]
        owner = np.floor((np.arange(len(columns)) + 0.5) * self.n_segments / len(columns)).astype(int)
        local = np.bincount(owner, weights=columns, minlength=self.n_segments) / np.bincount(owner, minlength=self.n_segments)
        return local - local.mean()

    def predict(
        self, observation: np.ndarray, state: np.ndarray | None = None, episode_start: Any = None, deterministic: bool = True
    ) -> tuple[np.ndarray, np.ndarray]:
        """``state`` is the previous step's sensed anomaly (``None`` or an episode start resets it)."""
        anomaly = self.sensed_anomaly(observation)
        starting = _starts_episode(state, episode_start)
        rate = np.zeros_like(anomaly) if starting else (anomaly - state) / self.action_duration
        action = -(self.proportional_gain * anomaly + self.derivative_gain * rate)
        return np.clip(action, -1.0, 1.0).astype(np.float32), anomaly


def evaluate_controller(
    env: gym.Env, controller: Predictor, n_episodes: int = 1, seed: int | None = None, deterministic: bool = True
) -> dict[str, Any]:
    """Run ``n_episodes`` of a single-agent environment under ``controller`` and summarise them.

    ``controller`` is anything with SB3's ``predict`` (a controller of this module or a trained model);
    its recurrent state is carried through the episode and reset at its start, as in SB3's
    ``evaluate_policy``.

    :param env: a single-agent environment of this package (``gym.make("sb3_convection/RBC-v0")``).
    :param controller: the policy.
    :param n_episodes: episodes to run.
    :param seed: seed of the first reset (episode ``i`` uses ``seed + i``).
    :param deterministic: passed to ``predict``.
    :return: per-episode records (``return``, ``mean_nusselt`` and ``final_nusselt`` in the paper's
        normalisation, ``mean_nusselt_depth``, ``final_rolls``, ``diverged``, ``length``, ``final_temperature``
        (the last observation's temperature channel, ``(ny/2, nx/2)``) and the series
        ``nusselt``, ``nusselt_depth``, ``local_nusselt``, ``time``, ``actions``, ``rewards``; for a flow with
        salinity also the series of its readings and ``salinity_statistics``, see :class:`_SalinityRecord`) and
        the means of the first four over the episodes.
    """
    episodes = []
    for episode in range(n_episodes):
        observation, info = env.reset(seed=None if seed is None else seed + episode)
        state, episode_start = None, np.ones(1, dtype=bool)
        record: dict[str, list] = {key: [] for key in SERIES}
        salinity = _SalinityRecord(info)
        diverged, done = False, False
        while not done:
            action, state = controller.predict(
                observation, state=state, episode_start=episode_start, deterministic=deterministic
            )
            episode_start = np.zeros(1, dtype=bool)
            observation, reward, terminated, truncated, info = env.step(action)
            done = terminated or truncated
            diverged = diverged or info["simulation_diverged"]
            for key in ("nusselt", "nusselt_depth", "local_nusselt", "time"):
                record[key].append(info[key])
            salinity.append(info)
            record["actions"].append(np.asarray(action, dtype=np.float64))
            record["rewards"].append(reward)
        episode_return = float(np.sum(record["rewards"]))
        episode_record = _episode_record(record, episode_return, info["rolls"], diverged, np.asarray(observation)[0])
        episodes.append({**episode_record, **salinity.summary(record)})
    return _summary(episodes)


def evaluate_multi_agent(
    venv: VecEnv, model: Predictor, n_episodes: int = 1, seed: int | None = None, deterministic: bool = True
) -> dict[str, Any]:
    """Run ``n_episodes`` of one multi-agent flow under ``model`` and summarise them as :func:`evaluate_controller` does.

    ``model`` acts on all rows at once (one per agent); its recurrent state is carried per row and reset at
    the episode's start. The flow's values (``nusselt``, ``nusselt_depth``, ``time``, ``rolls``, divergence)
    come from the first row's info, ``local_nusselt`` from each agent's.

    :param venv: a multi-agent VecEnv of one flow (:func:`~sb3_convection.envs.make_marl_vec_env` with
        ``n_envs=1``, possibly wrapped, e.g. in ``VecFrameStack``).
    :param model: the policy, e.g. a trained :class:`~sb3_convection.maddpg.MADDPG`.
    :param n_episodes: episodes to run.
    :param seed: seed of the first reset (episode ``i`` uses ``seed + i``).
    :param deterministic: passed to ``predict``.
    :return: the records of :func:`evaluate_controller`, with ``return`` the mean over the agents of their
        returns, ``agent_returns`` (one per agent) and the series ``actions``, ``rewards`` and
        ``local_nusselt`` holding one value per agent each step; the summary also has the agents' mean
        ``agent_returns`` over the episodes.
    """
    if venv.num_envs != venv.n_agents:
        raise ValueError(f"evaluate_multi_agent runs one flow: got {venv.num_envs} rows of {venv.n_agents} agents")
    episodes = []
    for episode in range(n_episodes):
        venv.seed(None if seed is None else seed + episode)
        observation = venv.reset()
        state, episode_start = None, np.ones(venv.num_envs, dtype=bool)
        record: dict[str, list] = {key: [] for key in SERIES}
        salinity = _SalinityRecord(venv.unwrapped.reset_infos[0])  # wrappers keep empty reset infos of their own
        diverged, done = False, False
        while not done:
            action, state = model.predict(observation, state=state, episode_start=episode_start, deterministic=deterministic)
            episode_start = np.zeros(venv.num_envs, dtype=bool)
            observation, reward, dones, infos = venv.step(action)
            done = bool(dones.all())  # a flow's rows end together
            diverged = diverged or infos[0]["simulation_diverged"]
            for key in ("nusselt", "nusselt_depth", "time"):
                record[key].append(infos[0][key])
            salinity.append(infos[0])
            record["local_nusselt"].append([info["local_nusselt"] for info in infos])
            record["actions"].append(np.asarray(action, dtype=np.float64).reshape(-1))
            record["rewards"].append(np.asarray(reward, dtype=np.float64))
        agent_returns = np.sum(record["rewards"], axis=0)
        final_temperature = np.asarray(infos[0]["terminal_state"])[0]
        episode_record = _episode_record(record, float(agent_returns.mean()), infos[0]["rolls"], diverged, final_temperature)
        episodes.append({**episode_record, **salinity.summary(record), "agent_returns": agent_returns.tolist()})
    agent_returns = np.mean([e["agent_returns"] for e in episodes], axis=0).tolist()
    return {**_summary(episodes), "agent_returns": agent_returns}


SERIES = ("nusselt", "nusselt_depth", "local_nusselt", "time", "actions", "rewards")
# the double-diffusive case's statistics are over the last 90 % of an episode, as the paper's (its section 7)
SALINITY_AVERAGED_FRACTION = 0.9


class _SalinityRecord:
    """The salinity readings of an episode of a flow with salinity (nothing for one without).

    The reset's info gives the readings at ``t = 0``, from which the variance's half-lives are measured.

    :param reset_info: the info of the episode's reset.
    """

    def __init__(self, reset_info: dict[str, Any]) -> None:
        self.keys = [key for key in SALINITY_DIAGNOSTICS if key in reset_info]
        self.initial = {key: float(reset_info[key]) for key in self.keys}
        self.series: dict[str, list[float]] = {key: [] for key in self.keys}

    def append(self, info: dict[str, Any]) -> None:
        for key in self.keys:
            self.series[key].append(float(info[key]))

    def summary(self, record: dict[str, list]) -> dict[str, Any]:
        """The series, and ``salinity_statistics``: the initial readings, the means and standard deviations of
        the readings and of both Nusselt numbers over the episode's last :data:`SALINITY_AVERAGED_FRACTION`, and
        the half-lives of ``salinity_variance`` (:func:`~sb3_convection.physics.diagnostics.variance_half_lives`)."""
        if not self.keys:
            return {}
        times = np.asarray(record["time"], dtype=np.float64)
        # the steps are equal, so the window is a count of them (a time threshold would fall on a sample)
        late = slice(len(times) - round(SALINITY_AVERAGED_FRACTION * len(times)), None)
        values = {key: np.asarray(record[key], dtype=np.float64) for key in ("nusselt", "nusselt_depth")}
        values.update({key: np.asarray(series) for key, series in self.series.items()})
        half_life = variance_half_lives(
            np.concatenate(([0.0], times)), np.concatenate(([self.initial["salinity_variance"]], values["salinity_variance"]))
        )
        statistics = {
            "averaged_fraction": SALINITY_AVERAGED_FRACTION,
            "initial": self.initial,
            "mean": {key: float(series[late].mean()) for key, series in values.items()},
            "std": {key: float(series[late].std()) for key, series in values.items()},
            "half_life": half_life,
        }
        return {**{key: series for key, series in self.series.items()}, "salinity_statistics": statistics}


def _episode_record(
    record: dict[str, list], episode_return: float, rolls: int, diverged: bool, final_temperature: np.ndarray
) -> dict[str, Any]:
    nusselt = np.asarray(record["nusselt"])
    return {
        "return": episode_return,
        "mean_nusselt": float(nusselt.mean()),
        "final_nusselt": float(nusselt[-1]),
        "mean_nusselt_depth": float(np.mean(record["nusselt_depth"])),
        "final_rolls": int(rolls),
        "diverged": bool(diverged),
        "length": len(nusselt),
        "final_temperature": np.round(final_temperature.astype(np.float64), 5).tolist(),
        **{key: np.asarray(values).tolist() for key, values in record.items()},
    }


def _summary(episodes: list[dict[str, Any]]) -> dict[str, Any]:
    means = {
        key: float(np.mean([e[key] for e in episodes]))
        for key in ("return", "mean_nusselt", "final_nusselt", "mean_nusselt_depth")
    }
    return {**means, "n_episodes": len(episodes), "episodes": episodes}
