"""Hyperparameter search with Optuna in the native trainer (``python -m sb3_convection.train ... -optimize``).

Each trial builds the run's environment, replaces the config's constructor arguments with those its
sampler suggests (:mod:`sb3_convection.experiments.hyperparams_opt`), trains for ``n_timesteps`` and
evaluates the deterministic policy ``--n-evaluations`` times on the evaluation episodes: the mean Nusselt
number (paper normalisation) of the episodes is reported after each evaluation, for the pruner, and the last
is the trial's value. The study minimises it (maximises it for ``objective: maximise``).

``--storage`` takes an Optuna storage URL, so that several processes or machines share one study: a local
``sqlite:///study.db`` for processes on one machine, ``postgresql://user:password@host/database`` (with the
``psycopg2`` driver installed) for a cluster; ``--study-name`` names the study in it. Each process runs its
``--n-trials`` and adds them to the study. Without a storage the study lives in memory for one process.
The trials' table is written to ``<log folder>/<algo>/report_<env name>_<study name>.csv``.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

import optuna
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.utils import set_random_seed

from sb3_convection.experiments.config import algorithm_class, check_replay_buffer_memory, model_kwargs
from sb3_convection.experiments.env_factory import check_env_kwargs, evaluate_on, make_env
from sb3_convection.experiments.hyperparams_opt import sampler_for

STORAGE_ATTEMPTS = 5


def evaluation_nusselt(
    model: BaseAlgorithm,
    env_id: str,
    env_kwargs: dict[str, Any],
    frame_stack: int | None,
    n_episodes: int,
    seed: int,
) -> float:
    """The mean Nusselt number (paper normalisation) of ``n_episodes`` deterministic episodes of ``model``.

    :param model: the model.
    :param env_id: a convection environment id (single- or multi-agent).
    :param env_kwargs: its keywords.
    :param frame_stack: frames stacked in training, or ``None``.
    :param n_episodes: episodes to run.
    :param seed: seed of the first episode's reset.
    """
    metrics = evaluate_on(env_id, model, env_kwargs, frame_stack, n_episodes=n_episodes, seed=seed)
    return float(metrics["mean_nusselt"])


class NusseltPruningCallback(BaseCallback):
    """Evaluate every ``eval_freq`` VecEnv steps, report the mean Nu to the trial and stop a pruned one.

    :param trial: the Optuna trial.
    :param evaluate: the model's evaluation Nu (:func:`evaluation_nusselt` with the run's environment).
    :param eval_freq: VecEnv steps between evaluations.
    """

    def __init__(self, trial: optuna.Trial, evaluate: Any, eval_freq: int) -> None:
        super().__init__()
        self.trial, self.evaluate, self.eval_freq = trial, evaluate, eval_freq
        self.evaluations = 0
        self.last_nusselt = float("nan")
        self.pruned = False

    def _on_step(self) -> bool:
        if self.n_calls % self.eval_freq:
            return True
        self.last_nusselt = self.evaluate(self.model)
        self.evaluations += 1
        self.trial.report(self.last_nusselt, self.evaluations)
        self.pruned = self.trial.should_prune()
        return not self.pruned


def make_study(args: argparse.Namespace, direction: str) -> optuna.Study:
    """The study of ``--storage``/``--study-name`` (created if new), with the sampler and pruner asked for.

    :param args: the parsed command line.
    :param direction: ``"minimize"`` or ``"maximize"``.
    """
    seed = args.seed
    samplers = {
        "tpe": lambda: optuna.samplers.TPESampler(n_startup_trials=args.n_startup_trials, seed=seed),
        "random": lambda: optuna.samplers.RandomSampler(seed=seed),
    }
    pruners = {
        "median": lambda: optuna.pruners.MedianPruner(n_startup_trials=args.n_startup_trials, n_warmup_steps=1),
        "none": optuna.pruners.NopPruner,
    }
    attempt = 0
    while True:
        try:
            return optuna.create_study(
                storage=args.storage,
                study_name=args.study_name,
                sampler=samplers[args.sampler](),
                pruner=pruners[args.pruner](),
                direction=direction,
                load_if_exists=True,
            )
        except Exception as error:
            # processes that open a new database together race to create its tables: the loser retries
            attempt += 1
            if not type(error).__module__.startswith("sqlalchemy") or attempt == STORAGE_ATTEMPTS:
                raise
            time.sleep(0.5 * attempt)


def optimize(args: argparse.Namespace, hyperparams: dict[str, Any]) -> optuna.Study:
    """Run ``args.n_trials`` trials of the search that the command line describes; return the study.

    :param args: the parsed command line (its ``-optimize`` options).
    :param hyperparams: the validated config section, ``env_kwargs`` and ``n_timesteps`` complete.
    """
    sampler = sampler_for(args.algo)
    env_kwargs, frame_stack = hyperparams.get("env_kwargs", {}), hyperparams.get("frame_stack")
    task = check_env_kwargs(args.env, env_kwargs)
    if task is None:
        raise ValueError(f"{args.env} is not a convection environment: -optimize evaluates the Nusselt number")
    if args.n_evaluations < 1:
        raise ValueError(f"--n-evaluations must be at least 1, got {args.n_evaluations}")
    study = make_study(args, "minimize" if task.objective == "minimise" else "maximize")
    n_timesteps, n_envs = hyperparams["n_timesteps"], int(hyperparams.get("n_envs", 1))

    def objective(trial: optuna.Trial) -> float:
        seed = args.seed + trial.number
        set_random_seed(seed)
        env = make_env(args.env, n_envs, seed, env_kwargs, frame_stack=frame_stack)
        try:
            check_replay_buffer_memory(args.algo, hyperparams, env)
            kwargs = model_kwargs(args.algo, hyperparams, env)
            kwargs.update(sampler(trial, env.action_space.shape[0], env.num_envs, {"using_her_replay_buffer": False}))
            model = algorithm_class(args.algo)(env=env, seed=seed, device=args.device, verbose=0, **kwargs)

            def evaluate(model: BaseAlgorithm) -> float:
                return evaluation_nusselt(model, args.env, env_kwargs, frame_stack, args.eval_episodes, args.seed)

            steps = max(n_timesteps // (args.n_evaluations * env.num_envs), 1)
            callback = NusseltPruningCallback(trial, evaluate, steps)
            model.learn(n_timesteps, callback=callback)
        finally:
            env.close()
        if callback.pruned:
            raise optuna.TrialPruned()
        return callback.last_nusselt if callback.evaluations else evaluate(model)

    study.optimize(objective, n_trials=args.n_trials, gc_after_trial=True)
    report = Path(args.log_folder) / args.algo / f"report_{args.env.replace('/', '-')}_{study.study_name}.csv"
    report.parent.mkdir(parents=True, exist_ok=True)
    study.trials_dataframe().to_csv(report)
    finished = [trial for trial in study.trials if trial.state == optuna.trial.TrialState.COMPLETE]
    if finished:
        best = study.best_trial
        print(f"best trial {best.number}: mean Nu {best.value:.4f}; params {best.params}")
    print(f"{len(study.trials)} trial(s) in study {study.study_name}; table: {report}")
    return study


__all__ = ["NusseltPruningCallback", "evaluation_nusselt", "make_study", "optimize"]
