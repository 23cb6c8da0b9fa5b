"""The critic's value estimates against the returns that actually follow: a learning diagnostic.

Along a deterministic episode of the trained policy, the critic's first head gives ``Q(s_t, a_t)`` and the
rollout gives the discounted return ``G_t = sum_k gamma^k r_{t+k}``. The rollout runs ``tail`` steps past
the ``steps`` compared, so that the return of the last compared step misses only ``gamma^tail`` of its
horizon (0.018 for ``gamma = 0.99`` and ``tail = 400``). A critic that over- or under-estimates shows a
bias; one that has not learnt the long horizon yet shows ``Q`` well below ``G``.

It covers the deterministic actor-critics with a feed-forward critic on the observation (TD3, ConvTD3's
``CnnPolicy``) or on the global state (MADDPG's centralised critic, one value per agent); SAC's soft
values (entropy included) and recurrent critics (a GRU state) are not comparable this way and are skipped.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from stable_baselines3 import TD3
from stable_baselines3.common.base_class import BaseAlgorithm

from sb3_convection.experiments.env_factory import MULTI_AGENT_ENVS, make_env


def supports_value_check(model: BaseAlgorithm) -> bool:
    """Whether ``model`` has a critic whose values :func:`critic_value_check` can compare."""
    return isinstance(model, TD3) and not getattr(model, "recurrent", False)


def discounted_returns(rewards: np.ndarray, gamma: float) -> np.ndarray:
    """``G_t = r_t + gamma G_{t+1}`` along the first axis (0 after the last step)."""
    returns = np.zeros_like(rewards, dtype=np.float64)
    following = np.zeros(rewards.shape[1:], dtype=np.float64)
    for step in range(len(rewards) - 1, -1, -1):
        following = rewards[step] + gamma * following
        returns[step] = following
    return returns


def critic_value_check(
    model: BaseAlgorithm,
    env_id: str,
    env_kwargs: dict[str, Any],
    steps: int = 200,
    tail: int = 400,
    frame_stack: int | None = None,
) -> dict[str, Any] | None:
    """``Q(s_t, a_t)`` of the critic's first head against ``G_t`` over ``steps`` steps of a deterministic episode.

    :param model: a trained TD3-family model (see :func:`supports_value_check`; otherwise ``None`` is returned).
    :param env_id: its environment id (single- or multi-agent).
    :param env_kwargs: the environment's keywords (the episode is lengthened to ``steps + tail`` actions).
    :param steps: steps compared, from the uncontrolled steady state.
    :param tail: further steps whose rewards complete the returns.
    :param frame_stack: the observations' frame stack, as in training.
    :return: ``q_mean``, ``return_mean``, ``bias_mean`` (``Q - G``), ``relative_bias`` (over ``G``), the series
        ``q`` and ``returns`` (means over agents for a multi-agent model), ``gamma`` and ``tail_discount``.
    """
    if not supports_value_check(model):
        return None
    kwargs = {**env_kwargs, "episode_length": steps + tail, "random_shift": False}
    multi_agent = env_id in MULTI_AGENT_ENVS
    env = make_env(env_id, 1, 0, kwargs, frame_stack=frame_stack)
    observation = env.reset()
    values, rewards = [], []
    for _ in range(steps + tail):
        action, _ = model.predict(observation, deterministic=True)
        if len(values) < steps:
            with torch.no_grad():
                if multi_agent:
                    states = torch.as_tensor(env.unwrapped.global_states(), device=model.device)
                    joint = torch.as_tensor(action.reshape(1, -1), device=model.device)
                    values.append(model.critic(states, joint)[0].cpu().numpy()[0])
                else:
                    obs = torch.as_tensor(observation, device=model.device)
                    scaled = torch.as_tensor(model.policy.scale_action(action), device=model.device)
                    values.append(model.critic(obs, scaled)[0].cpu().numpy()[0])
        observation, reward, _, _ = env.step(action)
        rewards.append(np.asarray(reward, dtype=np.float64))
    env.close()
    returns = discounted_returns(np.stack(rewards), model.gamma)[:steps]
    q = np.stack(values).reshape(steps, -1).mean(axis=1)
    g = returns.reshape(steps, -1).mean(axis=1)
    return {
        "q_mean": float(q.mean()),
        "return_mean": float(g.mean()),
        "bias_mean": float((q - g).mean()),
        "relative_bias": float((q - g).mean() / abs(g.mean())) if g.mean() else None,
        "q": q.round(5).tolist(),
        "returns": g.round(5).tolist(),
        "gamma": model.gamma,
        "tail_discount": model.gamma**tail,
    }


__all__ = ["critic_value_check", "discounted_returns", "supports_value_check"]
