"""The SuperSuit names this package relies on that SuperSuit does not document as public API.

``concat_vec_envs_v1`` keeps its copies in ``ConcatVecEnv.vec_envs``, each a ``MarkovVectorEnv`` over the
PettingZoo environment in ``par_env``. A centralised critic needs each copy's global state (PettingZoo's
``state()``), which SuperSuit's vector env does not expose.
"""

from __future__ import annotations

from typing import Any

from pettingzoo import ParallelEnv

PRIVATE_NAMES: dict[str, tuple[str, ...]] = {
    "supersuit.vector.concat_vec_env:ConcatVecEnv": ("vec_envs",),
    "supersuit.vector.markov_vector_wrapper:MarkovVectorEnv": ("par_env",),
}


def parallel_envs(concatenated: Any) -> list[ParallelEnv]:
    """The PettingZoo environment of each copy of ``concat_vec_envs_v1(pettingzoo_env_to_vec_env_v1(env), n)``."""
    return [vec_env.par_env for vec_env in concatenated.vec_envs]


__all__ = ["PRIVATE_NAMES", "parallel_envs"]
