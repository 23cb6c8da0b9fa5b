"""A PettingZoo ``ParallelEnv`` as an SB3 VecEnv through SuperSuit, with SuperSuit's two defects fixed.

``supersuit.concat_vec_envs_v1(..., base_class="stable_baselines3")`` gives a VecEnv that has no working
``seed()`` (an algorithm built with ``seed=`` fails) and never sets ``TimeLimit.truncated``, so off-policy
learners bootstrap nothing at a time limit and treat it as a true end. :class:`SuperSuitVecEnv` wraps
SuperSuit's gymnasium-style vector env instead and does both: ``seed(s)`` makes the next reset seed copy
``k`` with ``s + k`` (SuperSuit's own convention for its copies), and a step's truncations become
``TimeLimit.truncated`` (``dones`` are terminations or truncations, as SB3 expects).

For a centralised critic (MADDPG) it offers the native VecEnv's multi-agent interface when the
environment has a global state (PettingZoo's ``state_space`` and ``state()``): ``n_agents``, ``n_flows``
(the copies), :meth:`SuperSuitVecEnv.global_states` and ``terminal_state`` in the infos of a copy whose
episode ended. SuperSuit resets a finished copy inside ``step()``, so :class:`TerminalStateWrapper`
records the state before that happens.

The native :func:`sb3_convection.envs.make_marl_vec_env` gives the same transitions in one solver batch;
this adapter serves any PettingZoo environment, ours included.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import supersuit
from gymnasium import spaces
from pettingzoo import ParallelEnv
from pettingzoo.utils.wrappers import BaseParallelWrapper
from stable_baselines3.common.vec_env import VecEnv, VecMonitor
from stable_baselines3.common.vec_env.base_vec_env import VecEnvIndices, VecEnvObs, VecEnvStepReturn

from sb3_convection.common.internals.supersuit import parallel_envs
from sb3_convection.envs.vec_env import flow_seeds


class TerminalStateWrapper(BaseParallelWrapper):
    """Puts ``state()`` at the end of an episode into every agent's info as ``terminal_state``.

    :param env: a PettingZoo environment with a global state.
    """

    def step(self, actions: dict[Any, Any]) -> tuple[dict, dict, dict, dict, dict]:
        observations, rewards, terminations, truncations, infos = self.env.step(actions)
        if all(terminations[agent] or truncations[agent] for agent in terminations):
            state = self.env.state()
            for info in infos.values():
                info["terminal_state"] = state
        return observations, rewards, terminations, truncations, infos


class SuperSuitVecEnv(VecEnv):
    """SB3 VecEnv over ``concat_vec_envs_v1(pettingzoo_env_to_vec_env_v1(env), n_copies)``.

    Row ``i`` is agent ``i % N`` of copy ``i // N``. With a global state (``parallel_env.state_space``),
    the multi-agent interface of the module docstring.

    :param parallel_env: the PettingZoo environment (it is copied ``n_copies`` times).
    :param n_copies: copies of the environment.
    """

    def __init__(self, parallel_env: ParallelEnv, n_copies: int = 1) -> None:
        self.state_space: spaces.Space | None = getattr(parallel_env, "state_space", None)
        if self.state_space is not None:
            parallel_env = TerminalStateWrapper(parallel_env)
        agents_env = supersuit.pettingzoo_env_to_vec_env_v1(parallel_env)
        self.n_agents = agents_env.num_envs
        self.n_flows = n_copies
        self.venv = supersuit.concat_vec_envs_v1(agents_env, n_copies, num_cpus=0, base_class="gymnasium")
        self.render_mode = parallel_env.render_mode
        self._actions: np.ndarray | None = None
        super().__init__(self.venv.num_envs, self.venv.observation_space, self.venv.action_space)

    def seed(self, seed: int | None = None) -> list[int | None]:
        self._seeds = flow_seeds(seed, self.num_envs, self.n_agents)
        return self._seeds

    def global_states(self) -> np.ndarray:
        """Global states ``(n_flows, *state_shape)`` of the copies (``state()`` of each)."""
        if self.state_space is None:
            raise NotImplementedError("this PettingZoo environment has no global state (no state_space)")
        return np.stack([env.state() for env in parallel_envs(self.venv)])

    def reset(self) -> VecEnvObs:
        # SuperSuit seeds copy k with seed + k itself, from the first copy's seed
        observations, self.reset_infos = self.venv.reset(seed=self._seeds[0])
        self._reset_seeds()
        return observations

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self) -> VecEnvStepReturn:
        observations, rewards, terminations, truncations, infos = self.venv.step(self._actions)
        terminations, truncations = np.asarray(terminations, dtype=bool), np.asarray(truncations, dtype=bool)
        for info, terminated, truncated in zip(infos, terminations, truncations, strict=True):
            info["TimeLimit.truncated"] = bool(truncated and not terminated)
        return observations, np.asarray(rewards, dtype=np.float32), terminations | truncations, infos

    def close(self) -> None:
        self.venv.close()

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        return [getattr(self.venv, attr_name) for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        raise AttributeError(f"SuperSuit's vector env does not support setting {attr_name!r} per environment")

    def env_method(
        self, method_name: str, *method_args: Any, indices: VecEnvIndices = None, **method_kwargs: Any
    ) -> list[Any]:
        raise AttributeError(f"SuperSuit's vector env does not support calling {method_name!r} per environment")

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]


def make_supersuit_vec_env(
    parallel_env: ParallelEnv, n_copies: int = 1, seed: int | None = None, monitor: bool = True
) -> VecEnv:
    """:class:`SuperSuitVecEnv` of ``parallel_env``, seeded, in ``VecMonitor`` by default.

    :param parallel_env: the PettingZoo environment.
    :param n_copies: copies of the environment (each gives ``N`` rows).
    :param seed: seed of copy 0 (copy ``k`` gets ``seed + k``).
    :param monitor: wrap in SB3's ``VecMonitor``.
    """
    venv: VecEnv = SuperSuitVecEnv(parallel_env, n_copies)
    if seed is not None:
        venv.seed(seed)
    return VecMonitor(venv) if monitor else venv
