"""An SB3 ``VecEnv`` that steps ``n_envs`` single-agent environments as one solver batch."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.utils import seeding
from stable_baselines3.common.vec_env import VecEnv, VecMonitor
from stable_baselines3.common.vec_env.base_vec_env import VecEnvIndices, VecEnvObs, VecEnvStepReturn

from sb3_convection.envs.batch import ConvectionBatch
from sb3_convection.envs.rbc_env import RBCEnv, action_space, observation_space, temperature_image
from sb3_convection.envs.task import ConvectionTask
from sb3_convection.physics import FlowState


def flow_seeds(seed: int | None, n_rows: int, rows_per_flow: int) -> list[int | None]:
    """Seeds of the rows of a VecEnv whose flows span ``rows_per_flow`` rows: flow ``k`` gets ``seed + k``.

    This is SuperSuit's convention for the copies of ``concat_vec_envs_v1``; ``None`` draws a seed, as SB3's
    ``VecEnv.seed`` does.
    """
    if seed is None:
        seed = int(np.random.randint(0, np.iinfo(np.uint32).max, dtype=np.uint32))
    return [seed + row // rows_per_flow for row in range(n_rows)]


class EnvView:
    """What ``get_attr``/``set_attr``/``env_method`` see of one environment of a batched VecEnv.

    Shared attributes (``task``, ``config``, ``render_mode``, the spaces) come from the VecEnv; per
    environment there are ``np_random``, ``elapsed_steps``, ``flow_state()`` and ``render()``.
    """

    def __init__(self, vec_env: BatchedVecEnv, index: int) -> None:
        self._vec_env = vec_env
        self._index = index
        self.np_random, _ = seeding.np_random(None)

    @property
    def elapsed_steps(self) -> int:
        return int(self._vec_env.batch.elapsed_steps[self._index])

    def seed(self, seed: int | None) -> None:
        self.np_random, _ = seeding.np_random(seed)

    def flow_state(self) -> FlowState:
        return self._vec_env.batch.flow_state(self._index)

    def render(self) -> np.ndarray:
        return temperature_image(self._vec_env.batch.solver.state, self._vec_env.batch.config, self._index)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._vec_env, name)


class BatchedVecEnv(VecEnv):
    """Base of the batched VecEnvs: a :class:`ConvectionBatch`, per-environment seeding and views.

    :param task: the environment parameters.
    :param n_flows: flow simulations in the batch.
    :param rows_per_flow: VecEnv rows per flow (1, or one per agent); ``num_envs = n_flows * rows_per_flow``.
    :param observation_space: of one row.
    :param action_space: of one row.
    :param render_mode: ``"rgb_array"`` or ``None``.
    """

    def __init__(
        self,
        task: ConvectionTask,
        n_flows: int,
        rows_per_flow: int,
        observation_space: gym.spaces.Box,
        action_space: gym.spaces.Box,
        render_mode: str | None,
    ) -> None:
        self.task = task
        self.batch = ConvectionBatch(task, n_flows)
        self.config = self.batch.config
        self.render_mode = render_mode
        self.views = [EnvView(self, index) for index in range(n_flows)]
        self.rows_per_flow = rows_per_flow
        self._actions: np.ndarray | None = None
        super().__init__(n_flows * rows_per_flow, observation_space, action_space)

    def _reset_flows(self, flows: Sequence[int]) -> np.ndarray:
        starts = [self.batch.draw_start(self.views[flow].np_random) for flow in flows]
        return self.batch.reset(flows, [shift for shift, _ in starts], [state for _, state in starts])

    def _seed_flows(self, seeds: Sequence[int | None]) -> None:
        for view, seed in zip(self.views, seeds, strict=True):
            if seed is not None:
                view.seed(seed)

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def close(self) -> None:
        self._actions = None

    def _view_targets(self, indices: VecEnvIndices) -> list[EnvView]:
        return [self.views[index // self.rows_per_flow] for index in self._get_indices(indices)]

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        return [getattr(view, attr_name) for view in self._view_targets(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        for view in self._view_targets(indices):
            setattr(view, attr_name, value)

    def env_method(
        self, method_name: str, *method_args: Any, indices: VecEnvIndices = None, **method_kwargs: Any
    ) -> list[Any]:
        return [getattr(view, method_name)(*method_args, **method_kwargs) for view in self._view_targets(indices)]

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        return [view.render() for view in self._view_targets(None)]


class ConvectionVecEnv(BatchedVecEnv):
    """``n_envs`` copies of :class:`~sb3_convection.envs.rbc_env.RBCEnv` in one solver batch, with SB3's
    semantics: automatic reset, ``terminal_observation`` and ``TimeLimit.truncated`` in the infos,
    ``seed(s)`` seeding environment ``i`` with ``s + i`` at the next reset, ``reset_infos``.

    Stepping it gives the same observations, rewards and infos as ``n_envs`` separate ``RBCEnv``, each
    reset with the seed ``s + i``.

    :param n_envs: number of environments.
    :param render_mode: ``"rgb_array"`` or ``None``.
    :param task_kwargs: the parameters of :class:`ConvectionTask`.
    """

    def __init__(self, n_envs: int = 1, render_mode: str | None = None, **task_kwargs: Any) -> None:
        task = ConvectionTask.from_kwargs(**task_kwargs)
        super().__init__(task, n_envs, 1, observation_space(task), action_space(task.n_segments), render_mode)

    def reset(self) -> VecEnvObs:
        self._seed_flows(self._seeds)
        observations = self._reset_flows(range(self.num_envs))
        self.reset_infos = [self.batch.info(index) for index in range(self.num_envs)]
        self._reset_seeds()
        self._reset_options()
        return observations

    def step_wait(self) -> VecEnvStepReturn:
        if self._actions is None:
            raise RuntimeError("step_wait() called without step_async()")
        result = self.batch.step(self._actions)  # checks the actions' shape and values
        self._actions = None
        rewards = self.task.reward(result.nusselt).astype(np.float32)
        infos = [self.batch.info(index, result) for index in range(self.num_envs)]
        for info, truncated in zip(infos, result.truncated, strict=True):
            info["TimeLimit.truncated"] = bool(truncated)  # episodes end only by truncation
        observations = result.observation
        done = np.flatnonzero(result.truncated)
        if len(done):
            terminal_observations = observations[done]  # a copy (fancy indexing)
            observations[done] = self._reset_flows(done)
            for index, terminal_observation in zip(done, terminal_observations, strict=True):
                infos[index]["terminal_observation"] = terminal_observation
                self.reset_infos[index] = self.batch.info(index)
        return observations, rewards, result.truncated.copy(), infos


def is_convection_env_id(env_id: str) -> bool:
    """Whether the registered Gymnasium id ``env_id`` is a single-agent convection environment (:class:`RBCEnv`)."""
    entry_point = gym.spec(env_id).entry_point
    return entry_point in (RBCEnv, f"{RBCEnv.__module__}:{RBCEnv.__name__}")


def make_convection_vec_env(
    env_id: str = "sb3_convection/RBC-v0",
    n_envs: int = 1,
    seed: int | None = None,
    monitor: bool = True,
    monitor_filename: str | None = None,
    render_mode: str | None = None,
    **task_kwargs: Any,
) -> VecEnv:
    """A batched VecEnv of the registered environment ``env_id``, like SB3's ``make_vec_env``.

    The registered defaults of ``env_id`` apply, overridden by ``task_kwargs``. The VecEnv is wrapped in
    ``VecMonitor`` (SB3 records episode returns only for VecEnvs it made itself).

    :param env_id: a registered id whose entry point is :class:`RBCEnv` (``sb3_convection/RBC-v0``,
        ``sb3_convection/RBCSmall-v0``, ``sb3_convection/DDC-v0``, ``sb3_convection/DDCSmall-v0``).
    :param n_envs: number of environments, stepped as one solver batch.
    :param seed: seed of environment 0 (environment ``i`` gets ``seed + i``).
    :param monitor: wrap in ``VecMonitor``.
    :param monitor_filename: ``VecMonitor``'s log file.
    :param render_mode: ``"rgb_array"`` or ``None``.
    :param task_kwargs: the parameters of :class:`ConvectionTask`.
    """
    spec = gym.spec(env_id)
    if not is_convection_env_id(env_id):
        raise ValueError(f"{env_id} is not a single-agent convection environment (entry point {spec.entry_point})")
    venv: VecEnv = ConvectionVecEnv(n_envs, render_mode=render_mode, **{**spec.kwargs, **task_kwargs})
    if seed is not None:
        venv.seed(seed)
    if monitor:
        venv = VecMonitor(venv, filename=monitor_filename)
    return venv
