"""Optuna samplers of this package's algorithms, in rl-zoo3's format (``rl_zoo3.hyperparams_opt``).

A sampler ``sample_<algo>_params(trial, n_actions, n_envs, additional_args)`` suggests values on an Optuna
trial and returns constructor arguments that replace the config's; a converter turns a finished trial's
``params`` into the same arguments (rl-zoo3 prints the best trial's through it). Both route use them: the
native ``-optimize`` of :mod:`sb3_convection.experiments.training` and, under ``--zoo``, rl-zoo3's own
(:func:`~sb3_convection.experiments.zoo.register_zoo_algorithms` adds them to its tables).

The search spaces are centred on the paper's values (Tables 1-2): log-uniform over about a decade around
each learning rate, discount and auxiliary-loss weight. The exploration noise, the networks and the GRU
windows are left to the config: the ``decaying-normal`` schedule counts the episodes of the run, and the
policy's layers are the paper's.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import optuna

ACTION_LOSS_COEFS = {  # Table 2: (TD3 column, MADDPG column)
    "zero_mean_coef": (2.0, 0.1),
    "spatial_smoothness_coef": (0.02, 0.05),
    "temporal_smoothness_coef": (0.025, 0.025),
    "energy_coef": (0.1, 0.1),
}


def convert_actor_critic_params(sampled: dict[str, Any]) -> dict[str, Any]:
    """ConvTD3's and MADDPG's constructor arguments from a trial's ``params``."""
    params = dict(sampled)
    params["gamma"] = 1 - params.pop("one_minus_gamma")
    params["batch_size"] = 2 ** params.pop("batch_size_pow")
    return params


def _sample_actor_critic(trial: optuna.Trial, column: int) -> dict[str, Any]:
    sampled = {
        "one_minus_gamma": trial.suggest_float("one_minus_gamma", 0.003, 0.05, log=True),  # paper: 0.01
        "learning_rate": trial.suggest_float("learning_rate", 1e-4, 3e-3, log=True),  # paper: 1e-3
        "batch_size_pow": trial.suggest_int("batch_size_pow", 4, 8),  # 16 to 256; paper: 64 (32 blocks)
        "tau": trial.suggest_float("tau", 0.001, 0.02, log=True),  # paper: 0.005
        "max_grad_norm": trial.suggest_float("max_grad_norm", 0.25, 5.0, log=True),  # paper: 0.75
        "policy_delay": trial.suggest_int("policy_delay", 1, 3),  # paper: 2
    }
    for name, values in ACTION_LOSS_COEFS.items():
        sampled[name] = trial.suggest_float(name, values[column] / 10, values[column] * 10, log=True)
    return convert_actor_critic_params(sampled)


def sample_conv_td3_params(trial: optuna.Trial, n_actions: int, n_envs: int, additional_args: dict) -> dict[str, Any]:
    """ConvTD3's search space around Tables 1-2 (TD3 column).

    :param trial: the Optuna trial.
    :param n_actions: actions per step (unused: the noise is the config's).
    :param n_envs: VecEnv rows (unused).
    :param additional_args: rl-zoo3's extra arguments (unused).
    """
    return _sample_actor_critic(trial, 0)


def sample_maddpg_params(trial: optuna.Trial, n_actions: int, n_envs: int, additional_args: dict) -> dict[str, Any]:
    """MADDPG's search space around Tables 1-2 (MADDPG column); ``batch_size`` counts agent blocks.

    :param trial: the Optuna trial.
    :param n_actions: actions per agent (unused: the noise is the config's).
    :param n_envs: VecEnv rows (unused).
    :param additional_args: rl-zoo3's extra arguments (unused).
    """
    return _sample_actor_critic(trial, 1)


def convert_recurrent_ppo_params(sampled: dict[str, Any]) -> dict[str, Any]:
    """RecurrentPPO's constructor arguments from a trial's ``params``."""
    params = dict(sampled)
    params["gamma"] = 1 - params.pop("one_minus_gamma")
    params["gae_lambda"] = 1 - params.pop("one_minus_gae_lambda")
    return params


def sample_recurrent_ppo_params(trial: optuna.Trial, n_actions: int, n_envs: int, additional_args: dict) -> dict[str, Any]:
    """RecurrentPPO's search space; the rollout length and the batch stay the config's (whole episodes).

    :param trial: the Optuna trial.
    :param n_actions: actions per step (unused).
    :param n_envs: VecEnv rows (unused).
    :param additional_args: rl-zoo3's extra arguments (unused).
    """
    sampled = {
        "one_minus_gamma": trial.suggest_float("one_minus_gamma", 0.003, 0.05, log=True),
        "one_minus_gae_lambda": trial.suggest_float("one_minus_gae_lambda", 0.01, 0.2, log=True),
        "learning_rate": trial.suggest_float("learning_rate", 3e-5, 3e-3, log=True),
        "ent_coef": trial.suggest_float("ent_coef", 1e-8, 1e-2, log=True),
        "clip_range": trial.suggest_categorical("clip_range", [0.1, 0.2, 0.3]),
        "n_epochs": trial.suggest_categorical("n_epochs", [5, 10, 20]),
        "max_grad_norm": trial.suggest_float("max_grad_norm", 0.3, 5.0, log=True),
        "vf_coef": trial.suggest_float("vf_coef", 0.2, 1.0),
    }
    return convert_recurrent_ppo_params(sampled)


Sampler = Callable[[optuna.Trial, int, int, dict], dict[str, Any]]

HYPERPARAMS_SAMPLER: dict[str, Sampler] = {
    "conv_td3": sample_conv_td3_params,
    "maddpg": sample_maddpg_params,
    "recurrent_ppo": sample_recurrent_ppo_params,
}
HYPERPARAMS_CONVERTER: dict[str, Callable[[dict[str, Any]], dict[str, Any]]] = {
    "conv_td3": convert_actor_critic_params,
    "maddpg": convert_actor_critic_params,
    "recurrent_ppo": convert_recurrent_ppo_params,
}


def sampler_for(algo: str) -> Sampler:
    """The sampler of ``algo``: this package's, else rl-zoo3's (td3, sac, ppo) where rl-zoo3 is installed.

    :param algo: a name in :data:`~sb3_convection.experiments.config.ALGORITHMS`.
    """
    if algo in HYPERPARAMS_SAMPLER:
        return HYPERPARAMS_SAMPLER[algo]
    try:
        from rl_zoo3.hyperparams_opt import HYPERPARAMS_SAMPLER as ZOO_SAMPLERS
    except ImportError:
        ZOO_SAMPLERS = {}
    if algo not in ZOO_SAMPLERS:
        known = sorted(set(HYPERPARAMS_SAMPLER) | {"ppo", "sac", "td3"})
        raise ValueError(f"no hyperparameter sampler for {algo}; samplers: {known} (td3, sac, ppo need rl-zoo3)")
    return ZOO_SAMPLERS[algo]
