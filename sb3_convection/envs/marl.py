"""Multi-agent convection control (paper, section 3.2): one agent per bottom-wall segment.

Agent ``j`` sets the action of segment ``j`` and observes a local patch of the full observation (the
channels of :mod:`sb3_convection.envs.batch`, the previous-action channel included) over three consecutive
segments, its own in the middle, with periodic wrap. Three segments are ``3 w / N`` observation columns
(14.4 of 48 at the defaults); the patch is the smallest odd number of columns at least that wide (15),
centred on the column that holds the segment's centre, so it covers the three segments entirely and
is the same shape for every agent. With ``observation="recentred"`` (Vignon et al.'s formulation) an agent
sees all columns instead, rolled so that its segment's centre column is the middle one. Agent ``j``'s
reward is eq. 11,
``m [n_shift - (1 - beta) Nu - beta Nu_loc,j]`` with ``beta = 0.0015``; ``state()`` is the full
observation, for a centralised critic.

Two implementations: :class:`RBCMarlEnv`, a PettingZoo ``ParallelEnv`` (one flow), and
:class:`MultiAgentConvectionVecEnv`, an SB3 VecEnv with one row per agent of ``n_flows`` flows simulated
as one batch. They give the same transitions for the same seeds and actions. Both serve either flow of
:class:`~sb3_convection.envs.task.ConvectionTask`: ``flow="ddc"`` with the keywords of
:data:`~sb3_convection.envs.task.DDC_TASK` is the double-diffusive task (:mod:`sb3_convection.envs.ddc_marl_v0`).
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import Any

import numpy as np
import torch
from gymnasium import spaces
from gymnasium.utils import seeding
from pettingzoo import ParallelEnv
from stable_baselines3.common.vec_env import VecEnv, VecMonitor
from stable_baselines3.common.vec_env.base_vec_env import VecEnvObs, VecEnvStepReturn

from sb3_convection.envs.batch import BatchStep, ConvectionBatch, check_actions
from sb3_convection.envs.rbc_env import action_space, observation_space, temperature_image
from sb3_convection.envs.task import ConvectionTask
from sb3_convection.envs.vec_env import BatchedVecEnv, flow_seeds
from sb3_convection.physics import FlowState

MULTI_AGENT_DEFAULTS: dict[str, Any] = {"local_weight": 0.0015}


def patch_columns(n_columns: int, n_segments: int, segments_per_patch: int = 3, recentred: bool = False) -> torch.Tensor:
    """Observation columns of each agent's patch, ``(N, W)`` indices with periodic wrap (module docstring).

    :param n_columns: columns of the full observation.
    :param n_segments: agents.
    :param segments_per_patch: segments a patch covers (odd widths: the next odd number of columns).
    :param recentred: every column, rolled so that the agent's centre column is column ``n_columns // 2``.
    """
    if recentred:
        width = n_columns
    else:
        width = math.ceil(segments_per_patch * n_columns / n_segments - 1e-9)
        width += 1 - width % 2  # the next odd number, so the patch centres on a column
    centres = torch.floor((torch.arange(n_segments, dtype=torch.float64) + 0.5) * n_columns / n_segments).long()
    offsets = torch.arange(width) - width // 2
    return (centres[:, None] + offsets[None, :]) % n_columns


def agent_patches(observations: np.ndarray, columns: torch.Tensor) -> np.ndarray:
    """``(B, C, h, w)`` full observations to ``(B, N, C, h, W)`` agent patches."""
    patches = observations[..., columns.numpy()]  # (B, C, h, N, W)
    return np.ascontiguousarray(np.moveaxis(patches, -2, 1))


def agent_infos(flow_info: dict) -> list[dict]:
    """One info per agent from a flow's info: the flow's values, and each agent's own ``local_nusselt``."""
    shared = {key: value for key, value in flow_info.items() if key != "local_nusselt"}
    return [{**shared, "local_nusselt": float(local)} for local in flow_info["local_nusselt"]]


def task_patch_columns(task: ConvectionTask) -> torch.Tensor:
    """The patch columns of a task's agents, as its ``observation`` mode says."""
    return patch_columns(task.observation_shape[-1], task.n_segments, recentred=task.observation == "recentred")


def patch_space(task: ConvectionTask) -> spaces.Box:
    channels, height, _ = task.observation_shape
    width = task_patch_columns(task).shape[1]
    return spaces.Box(-np.inf, np.inf, shape=(channels, height, width), dtype=np.float32)


class RBCMarlEnv(ParallelEnv):
    """PettingZoo ``ParallelEnv`` with one agent per wall segment (agents ``"segment_0"`` ...).

    All agents act at once; every step needs one action in [-1, 1] (shape ``(1,)``) per live agent. The
    episode is truncated for every agent after ``episode_length`` steps (or on divergence, with
    ``info["simulation_diverged"]``); agents are then removed, as PettingZoo expects. Each agent's info
    holds the flow's ``nusselt``, ``nusselt_depth``, ``time``, ``rolls``, ``simulation_diverged`` (and its
    salinity's Sherwood numbers and variance, with ``flow="ddc"``) and its own ``local_nusselt``. The
    metadata's name is ``"rbc_marl_v0"`` or ``"ddc_marl_v0"``, after the flow.

    :param render_mode: ``"rgb_array"`` or ``None``.
    :param task_kwargs: the parameters of :class:`ConvectionTask` (``local_weight`` defaults to 0.0015).
    """

    metadata: dict[str, Any] = {"name": "rbc_marl_v0", "render_modes": ["rgb_array"], "render_fps": 10}  # noqa: RUF012

    def __init__(self, render_mode: str | None = None, **task_kwargs: Any) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']} or None, got {render_mode!r}")
        self.render_mode = render_mode
        self.task = ConvectionTask.from_kwargs(MULTI_AGENT_DEFAULTS, **task_kwargs)
        self.metadata = {**self.metadata, "name": f"{self.task.flow}_marl_v0"}
        self._batch = ConvectionBatch(self.task, 1)
        self.possible_agents = [f"segment_{j}" for j in range(self.task.n_segments)]
        self.agents: list[str] = []
        self._columns = task_patch_columns(self.task)
        self._patch_space = patch_space(self.task)
        self._action_space = action_space(1)
        self.state_space = observation_space(self.task)
        self._np_random, _ = seeding.np_random(None)
        self._full_observation = np.zeros(self.task.observation_shape, dtype=np.float32)

    def observation_space(self, agent: str) -> spaces.Box:
        return self._patch_space

    def action_space(self, agent: str) -> spaces.Box:
        return self._action_space

    def reset(self, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[dict, dict]:
        if seed is not None:
            self._np_random, _ = seeding.np_random(seed)
        shift, state = self._batch.draw_start(self._np_random)
        self._full_observation = self._batch.reset([0], [shift], [state])[0]
        self.agents = list(self.possible_agents)
        return self._observations(), self._infos(self._batch.info(0))

    def step(self, actions: dict[str, np.ndarray]) -> tuple[dict, dict, dict, dict, dict]:
        if not self.agents:
            raise RuntimeError("the episode has ended or never started: call reset() before step()")
        missing = sorted(set(self.agents) - set(actions))
        unknown = sorted(set(actions) - set(self.agents))
        if missing or unknown:
            raise ValueError(f"step() needs one action per live agent: missing {missing}, unknown {unknown}")
        action = np.stack([check_actions(actions[agent], (1,)) for agent in self.possible_agents], axis=-1)
        result = self._batch.step(action)
        self._full_observation = result.observation[0]
        rewards = self.task.reward(result.nusselt, result.local_nusselt)[0]
        truncated = bool(result.truncated[0])
        observations = self._observations()
        infos = self._infos(self._batch.info(0, result))
        agents = self.possible_agents
        reward_dict = {agent: float(rewards[j]) for j, agent in enumerate(agents)}
        terminations = dict.fromkeys(agents, False)
        truncations = dict.fromkeys(agents, truncated)
        if truncated:
            self.agents = []
        return observations, reward_dict, terminations, truncations, infos

    def state(self) -> np.ndarray:
        """The full observation ``(C, h, w)`` of the flow (the centralised critic's input)."""
        return self._full_observation.copy()

    def render(self) -> np.ndarray | None:
        if self.render_mode is None:
            return None
        return temperature_image(self._batch.solver.state, self._batch.config)

    def flow_state(self) -> FlowState:
        return self._batch.flow_state(0)

    def close(self) -> None:
        self.agents = []

    def _observations(self) -> dict[str, np.ndarray]:
        patches = agent_patches(self._full_observation[None], self._columns)[0]
        return {agent: patches[j] for j, agent in enumerate(self.possible_agents)}

    def _infos(self, flow_info: dict) -> dict[str, dict]:
        return dict(zip(self.possible_agents, agent_infos(flow_info), strict=True))


class MultiAgentConvectionVecEnv(BatchedVecEnv):
    """SB3 VecEnv with one row per agent of ``n_flows`` multi-agent flows, all in one solver batch.

    Row ``i`` is agent ``i % N`` of flow ``i // N``; its observation is the agent's patch, its action has
    shape ``(1,)`` and its reward and info are those of :class:`RBCMarlEnv`. A flow's rows end together
    (``TimeLimit.truncated``, ``terminal_observation``; ``terminal_state`` holds the flow's final full
    observation) and are reset together. :meth:`global_states` gives the full observation of every flow
    for a centralised critic. ``seed(s)`` seeds flow ``k`` with ``s + k`` at the next reset, as SuperSuit's
    ``concat_vec_envs_v1`` does for its copies.

    :param n_flows: number of flows (copies of the multi-agent environment).
    :param render_mode: ``"rgb_array"`` or ``None``.
    :param task_kwargs: the parameters of :class:`ConvectionTask` (``local_weight`` defaults to 0.0015).
    """

    def __init__(self, n_flows: int = 1, render_mode: str | None = None, **task_kwargs: Any) -> None:
        task = ConvectionTask.from_kwargs(MULTI_AGENT_DEFAULTS, **task_kwargs)
        self.n_flows = n_flows
        self.n_agents = task.n_segments
        self._columns = task_patch_columns(task)
        super().__init__(task, n_flows, task.n_segments, patch_space(task), action_space(1), render_mode)
        self._full_observations = np.zeros((n_flows, *task.observation_shape), dtype=np.float32)

    def seed(self, seed: int | None = None) -> list[int | None]:
        self._seeds = flow_seeds(seed, self.num_envs, self.n_agents)
        return self._seeds

    def global_states(self) -> np.ndarray:
        """Full observations ``(n_flows, C, h, w)`` of the flows."""
        return self._full_observations.copy()

    def reset(self) -> VecEnvObs:
        self._seed_flows(self._seeds[:: self.n_agents])
        self._full_observations = self._reset_flows(range(self.n_flows))
        self.reset_infos = self._row_infos(range(self.n_flows))
        self._reset_seeds()
        self._reset_options()
        return self._rows(self._full_observations)

    def step_wait(self) -> VecEnvStepReturn:
        if self._actions is None:
            raise RuntimeError("step_wait() called without step_async()")
        actions = check_actions(self._actions, (self.num_envs, 1)).reshape(self.n_flows, self.n_agents)
        self._actions = None
        result = self.batch.step(actions)
        rewards = self.task.reward(result.nusselt, result.local_nusselt).astype(np.float32).reshape(-1)
        infos = self._row_infos(range(self.n_flows), result)
        observations = self._rows(result.observation)
        self._full_observations = result.observation
        dones = np.repeat(result.truncated, self.n_agents)
        for info, done in zip(infos, dones, strict=True):
            info["TimeLimit.truncated"] = bool(done)  # episodes end only by truncation
        done_flows = np.flatnonzero(result.truncated)
        if len(done_flows):
            terminal_states = result.observation[done_flows]  # a copy (fancy indexing)
            fresh = self._reset_flows(done_flows)
            self._full_observations[done_flows] = fresh
            fresh_rows, fresh_infos = self._rows(fresh), self._row_infos(done_flows)
            rows = (done_flows[:, None] * self.n_agents + np.arange(self.n_agents)).reshape(-1)
            for position, row in enumerate(rows):
                infos[row]["terminal_observation"] = observations[row].copy()
                infos[row]["terminal_state"] = terminal_states[position // self.n_agents]
                self.reset_infos[row] = fresh_infos[position]
            observations[rows] = fresh_rows
        return observations, rewards, dones, infos

    def _rows(self, full_observations: np.ndarray) -> np.ndarray:
        patches = agent_patches(full_observations, self._columns)
        return patches.reshape(-1, *patches.shape[2:])

    def _row_infos(self, flows: Iterable[int], step: BatchStep | None = None) -> list[dict]:
        """The rows' infos of ``flows``, agent by agent (after ``step``, or after a reset)."""
        return [info for flow in flows for info in agent_infos(self.batch.info(flow, step))]


def make_marl_vec_env(
    n_envs: int = 1, seed: int | None = None, monitor: bool = True, render_mode: str | None = None, **task_kwargs: Any
) -> VecEnv:
    """The native batched multi-agent VecEnv (:class:`MultiAgentConvectionVecEnv`), one row per agent.

    :param n_envs: number of flows (copies of the multi-agent environment); the VecEnv has
        ``n_envs * n_segments`` rows.
    :param seed: seed of flow 0 (flow ``k`` gets ``seed + k``).
    :param monitor: wrap in SB3's ``VecMonitor`` (per-row episode statistics).
    :param render_mode: ``"rgb_array"`` or ``None``.
    :param task_kwargs: the parameters of :class:`ConvectionTask` (``**DDC_TASK`` for the double-diffusive task).
    """
    venv: VecEnv = MultiAgentConvectionVecEnv(n_envs, render_mode=render_mode, **task_kwargs)
    if seed is not None:
        venv.seed(seed)
    return VecMonitor(venv) if monitor else venv
