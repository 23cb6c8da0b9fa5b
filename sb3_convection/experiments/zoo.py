"""The rl-zoo3 route: this package's algorithms and batched environments inside rl-zoo3's own trainer."""

from __future__ import annotations

import argparse
import functools
from pathlib import Path

from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.vec_env import VecEnv, VecFrameStack

from sb3_convection.common.internals.rl_zoo3 import register_algorithms, run_train
from sb3_convection.experiments.checkpoints import hold_updates_until_filled
from sb3_convection.experiments.config import (
    ALGORITHMS,
    NOISE_KEYS,
    action_noise,
    algorithm_class,
    resolve_config,
    shipped_config,
)
from sb3_convection.experiments.env_factory import MULTI_AGENT_ENVS, is_convection_env, make_env


def register_zoo_algorithms() -> None:
    """Add the algorithms of :data:`ALGORITHMS` that rl-zoo3 lacks to its ``ALGOS``, and their hyperparameter
    samplers (:mod:`~sb3_convection.experiments.hyperparams_opt`) to its Optuna tables."""
    from sb3_convection.experiments import hyperparams_opt

    register_algorithms(
        {name: algorithm_class(name) for name in ALGORITHMS},
        hyperparams_opt.HYPERPARAMS_SAMPLER,
        hyperparams_opt.HYPERPARAMS_CONVERTER,
    )


def zoo_experiment_manager() -> type:
    """rl-zoo3's ``ExperimentManager`` taught the ``decaying-normal`` noise and the batched convection VecEnv.

    It overrides the manager's hooks and reads its attributes, as listed in
    :mod:`sb3_convection.common.internals.rl_zoo3`.
    """
    from rl_zoo3.exp_manager import ExperimentManager

    class ConvectionExperimentManager(ExperimentManager):
        def create_envs(self, n_envs: int, eval_env: bool = False, no_log: bool = False) -> VecEnv:
            if not is_convection_env(self.env_name.gym_id):
                return super().create_envs(n_envs, eval_env, no_log)
            if self.env_wrapper is not None:
                raise ValueError("env_wrapper wraps single environments; the convection environments are one batch")
            kwargs = self.eval_env_kwargs if eval_env else self.env_kwargs
            monitor_dir = None if eval_env or no_log else Path(self.save_path)
            env = make_env(self.env_name.gym_id, n_envs, self.seed, kwargs, monitor_dir)
            if self.vec_env_wrapper is not None:
                env = self.vec_env_wrapper(env)
            env = self._maybe_normalize(env, eval_env)
            # channels first, as the native route stacks them; SB3 would guess the last axis for a 3-d Box
            return env if self.frame_stack is None else VecFrameStack(env, self.frame_stack, channels_order="first")

        def _load_pretrained_agent(self, hyperparams: dict, env: VecEnv) -> BaseAlgorithm:
            # the zoo would pass a fresh noise object to load(), restarting the saved schedule
            hyperparams.pop("action_noise", None)
            model = super()._load_pretrained_agent(hyperparams, env)
            hold_updates_until_filled(model)
            return model

        def learn(self, model: BaseAlgorithm) -> None:
            if not self.continue_training:
                return super().learn(model)
            # the zoo's learn() would restart the step count of a continued model (and its schedules with it)
            model.learn = functools.partial(model.learn, reset_num_timesteps=False)
            try:
                super().learn(model)
            finally:
                del model.learn  # back to the method, before the zoo saves the model

        def _preprocess_action_noise(self, hyperparams: dict, saved_hyperparams: dict, env: VecEnv) -> dict:
            # the zoo matches noise types by substring, so it would take "decaying-normal" for "normal"
            if hyperparams.get("noise_type") == "decaying-normal":
                hyperparams["action_noise"] = action_noise(hyperparams, env)
                for key in NOISE_KEYS:
                    hyperparams.pop(key, None)
            return super()._preprocess_action_noise(hyperparams, saved_hyperparams, env)

    return ConvectionExperimentManager


def zoo_train(argv: list[str]) -> None:
    """Run ``rl_zoo3.train`` with ``argv``, this package's algorithms and its batched environments.

    ``-conf`` may name a config shipped with the package and defaults to the algorithm's; torch runs one
    thread unless ``--num-threads`` says otherwise; ``-i`` keeps the model's step count and its saved
    exploration-noise schedule (``-n`` steps are added, as in rl-zoo3) and collects ``learning_starts`` rows
    before its first update when no replay buffer comes with the model.

    :param argv: rl-zoo3's own arguments (``--algo conv_td3 --env sb3_convection/RBC-v0 -conf FILE ...``).
    """
    env_parser = argparse.ArgumentParser(add_help=False)
    env_parser.add_argument("--env")
    env_parser.add_argument("--algo")
    env_parser.add_argument("-conf", "--conf-file")
    env_parser.add_argument("--num-threads")
    known = env_parser.parse_known_args(argv)[0]
    env_id = known.env
    argv = list(argv)
    if known.conf_file is not None:  # a path, or the name of a config shipped with the package
        argv[argv.index(known.conf_file)] = str(resolve_config(known.conf_file))
    elif known.algo is not None and shipped_config(f"{known.algo}.yml").is_file():
        argv += ["-conf", str(shipped_config(f"{known.algo}.yml"))]
    if known.num_threads is None:  # torch's default would take every core for small networks
        argv += ["--num-threads", "1"]
    if env_id in MULTI_AGENT_ENVS:
        # the zoo looks environments up in the Gymnasium registry and counts n_envs environments, not agent rows
        raise ValueError(
            f"{env_id} names this package's multi-agent VecEnv, which rl-zoo3 cannot build: "
            "train it with python -m sb3_convection.train (without --zoo)"
        )
    register_zoo_algorithms()
    run_train(argv, zoo_experiment_manager())
