"""Training from RL-zoo style YAML: the algorithm table, config loading and validation, the trainer.

    python -m sb3_convection.train --algo conv_td3 --env sb3_convection/RBC-v0 -c zoo_configs/conv_td3.yml \
        [--seed S] [--n-timesteps N] [-f logs] [--save-freq 10000] [-tb logs/tensorboard] [-params key:value ...]

A config file holds one algorithm's hyperparameters, one section per environment id. A section's keys are
the algorithm's constructor arguments plus the zoo's own: ``n_timesteps``, ``n_envs``, ``env_kwargs``,
``frame_stack`` (SB3's ``VecFrameStack`` of that many observations), ``noise_type``/``noise_std``
(``normal``, ``ornstein-uhlenbeck``, and ``decaying-normal``, which adds ``noise_std_final`` and
``noise_decay_episodes``). As in the zoo, ``policy_kwargs``, ``replay_buffer_class`` and
``replay_buffer_kwargs`` may be strings of Python, evaluated with ``nn``, ``th`` and ``np`` in scope;
``learning_rate``, ``clip_range`` and ``clip_range_vf`` may be ``lin_<start>`` (a linear decay to 0);
``train_freq`` may be a list ``[n, "episode"]``. Any other key is an error that names it.

The run goes to ``<log folder>/<algo>/<env name>_<id>/`` (``env name`` is the id with ``/`` as ``-``,
``id`` one more than the largest there): the final model ``<env name>.zip``, checkpoints
``rl_model_<steps>_steps.zip``, ``best_model.zip`` and ``evaluations.npz`` from the periodic evaluation,
``monitor.csv``, and ``<env name>/config.yml`` (the hyperparameters used), ``args.yml``, ``command.txt``.
TensorBoard logs go to ``<-tb folder>/<env name>/``.

The convection environments are built as one batched solver VecEnv (:func:`make_convection_vec_env`), other
Gymnasium ids with SB3's ``make_vec_env``. The multi-agent ids of :data:`MULTI_AGENT_ENVS` (for ``maddpg``)
are this command line's names of the multi-agent VecEnv (:func:`make_marl_vec_env`), not Gymnasium
registrations: ``n_envs`` flows of ``N`` agents make ``n_envs * N`` rows, one per agent. Timesteps,
``learning_starts``, ``buffer_size``, ``--eval-freq`` and ``--save-freq`` count rows, as SB3 counts
environments; ``noise_decay_episodes`` and ``--eval-episodes`` count episodes of a flow.

``--zoo`` as the first argument hands the remaining arguments to rl-zoo3's own trainer instead, with this
package's algorithms (``maddpg`` included) and batched single-agent environments registered
(:func:`zoo_train`); rl-zoo3 cannot build the multi-agent VecEnv.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import json
import re
import shlex
import sys
from pathlib import Path
from typing import Any

import numpy as np
import torch
import yaml
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback, CheckpointCallback, EvalCallback
from stable_baselines3.common.utils import set_random_seed
from stable_baselines3.common.vec_env import VecEnv

from sb3_convection.experiments.checkpoints import load_checkpoint
from sb3_convection.experiments.config import (
    ALGORITHMS,
    StoreDict,
    algorithm_class,
    build_model,
    load_hyperparameters,
    resolve_config,
)
from sb3_convection.experiments.env_factory import agents_per_flow, make_env
from sb3_convection.experiments.zoo import zoo_train


def env_folder_name(env_id: str) -> str:
    """The name of an environment in paths, as rl-zoo3 writes it (``/`` becomes ``-``)."""
    return env_id.replace("/", "-")


def latest_run_id(log_path: Path, env_id: str) -> int:
    """The largest ``id`` of the run folders ``<env name>_<id>`` in ``log_path`` (0 when there are none).

    :param log_path: ``<log folder>/<algo>``.
    :param env_id: the environment id.
    """
    pattern = re.compile(re.escape(env_folder_name(env_id)) + r"_(\d+)")
    matches = (pattern.fullmatch(path.name) for path in log_path.glob("*_*") if path.is_dir())
    return max((int(match.group(1)) for match in matches if match), default=0)


def _write_yaml(path: Path, data: dict[str, Any]) -> None:
    # through JSON so that tuples become lists and the file stays loadable with yaml.safe_load
    path.write_text(yaml.safe_dump(json.loads(json.dumps(data)), sort_keys=True))


def setup_training(
    algo: str,
    env_id: str,
    hyperparams: dict[str, Any],
    seed: int,
    monitor_dir: Path | None = None,
    resume_from: Path | None = None,
    **model_arguments: Any,
) -> tuple[VecEnv, BaseAlgorithm]:
    """The training VecEnv and the model of a run, new or continued from a checkpoint.

    This is what the command line and the study runner (:mod:`sb3_convection.experiments.study`) both train.

    :param algo: a name in :data:`~sb3_convection.experiments.config.ALGORITHMS`.
    :param env_id: the environment id.
    :param hyperparams: a validated config section, its ``env_kwargs`` complete.
    :param seed: seed of the run (random, NumPy and torch, the environments and the model).
    :param monitor_dir: folder of the VecEnv's ``monitor.csv``; ``None`` writes none.
    :param resume_from: a checkpoint folder (:func:`~sb3_convection.experiments.checkpoints.save_checkpoint`) to
        continue; the model, its replay buffer and the random states come from there.
    :param model_arguments: the constructor's arguments from the command line (``device``, ``verbose``,
        ``tensorboard_log``), for a new model; a resumed one takes ``device`` only.
    """
    set_random_seed(seed)
    n_envs = int(hyperparams.get("n_envs", 1))
    env_kwargs = hyperparams.get("env_kwargs", {})
    env = make_env(env_id, n_envs, seed, env_kwargs, monitor_dir=monitor_dir, frame_stack=hyperparams.get("frame_stack"))
    if resume_from is not None:
        model, _ = load_checkpoint(algorithm_class(algo), resume_from, env, device=model_arguments.get("device", "auto"))
    else:
        model = build_model(algo, hyperparams, env, seed=seed, **model_arguments)
    return env, model


def train(args: argparse.Namespace, command: str = "") -> Path:
    """Train as the command line says; return the run folder.

    :param args: the parsed command line (:func:`build_parser`).
    :param command: the command, recorded in the run folder.
    """
    if args.num_threads > 0:
        torch.set_num_threads(args.num_threads)
    if args.seed is None:
        args.seed = int(np.random.randint(2**31 - 1))
    config_file = resolve_config(args.conf_file or f"{args.algo}.yml")
    hyperparams = load_hyperparameters(args.algo, args.env, config_file, args.hyperparams)
    env_kwargs = {**hyperparams.get("env_kwargs", {}), **(args.env_kwargs or {})}
    if env_kwargs:
        hyperparams["env_kwargs"] = env_kwargs
    n_timesteps = args.n_timesteps if args.n_timesteps > 0 else int(hyperparams["n_timesteps"])
    n_envs = int(hyperparams.get("n_envs", 1))
    frame_stack = hyperparams.get("frame_stack")
    env_name = env_folder_name(args.env)
    log_path = Path(args.log_folder) / args.algo
    save_path = log_path / f"{env_name}_{latest_run_id(log_path, args.env) + 1}"
    params_path = save_path / env_name
    params_path.mkdir(parents=True)
    _write_yaml(params_path / "config.yml", hyperparams)
    _write_yaml(params_path / "args.yml", vars(args))
    (params_path / "command.txt").write_text(command)
    tensorboard_log = str(Path(args.tensorboard_log) / env_name) if args.tensorboard_log else None
    env, model = setup_training(
        args.algo,
        args.env,
        hyperparams,
        args.seed,
        monitor_dir=save_path,
        device=args.device,
        verbose=args.verbose,
        tensorboard_log=tensorboard_log,
    )
    rows = f"{n_envs} env(s)" if env.num_envs == n_envs else f"{n_envs} flow(s) of {agents_per_flow(env)} agents"
    print(f"{args.algo} on {args.env}, seed {args.seed}, {rows}, {n_timesteps} timesteps; log path: {save_path}")
    callbacks: list[BaseCallback] = []
    if args.save_freq > 0:  # frequencies count VecEnv steps, num_envs transitions each, as in rl-zoo3
        callbacks.append(CheckpointCallback(max(args.save_freq // env.num_envs, 1), str(save_path), verbose=1))
    eval_env = None
    if args.eval_freq > 0:
        eval_env = make_env(args.env, args.n_eval_envs, args.seed, env_kwargs, frame_stack=frame_stack)
        callbacks.append(
            EvalCallback(
                eval_env,
                # evaluate_policy counts episodes of rows: a flow's episode is N of them (a multiple of N
                # gives all rows of a flow the same count), and mean_reward is the agents' mean return
                n_eval_episodes=args.eval_episodes * agents_per_flow(eval_env),
                eval_freq=max(args.eval_freq // env.num_envs, 1),
                log_path=str(save_path),
                best_model_save_path=str(save_path),
            )
        )
    log_interval = {} if args.log_interval < 0 else {"log_interval": args.log_interval}
    try:
        model.learn(n_timesteps, callback=callbacks, progress_bar=args.progress, **log_interval)
    except KeyboardInterrupt:
        print("interrupted: saving the model as it is")
    finally:
        env.close()
        if eval_env is not None:
            eval_env.close()
    model.save(save_path / env_name)
    print(f"saved {save_path / env_name}.zip")
    return save_path


def build_parser() -> argparse.ArgumentParser:
    """The command line of ``python -m sb3_convection.train`` (rl-zoo3's names for the same options)."""
    progress_default = all(importlib.util.find_spec(name) for name in ("tqdm", "rich"))
    parser = argparse.ArgumentParser(
        prog="python -m sb3_convection.train", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--algo", required=True, choices=sorted(ALGORITHMS))
    parser.add_argument("--env", default="sb3_convection/RBC-v0", help="Gymnasium or multi-agent id, the config section")
    parser.add_argument(
        "-c", "-conf", "--conf-file", help="YAML config: a path, or the name of a shipped config (default <algo>.yml)"
    )
    parser.add_argument("-n", "--n-timesteps", type=int, default=-1, help="override the config's n_timesteps")
    parser.add_argument("--seed", type=int, help="random seed (default: drawn at random and recorded)")
    parser.add_argument("-f", "--log-folder", default="logs")
    parser.add_argument("-tb", "--tensorboard-log", default="", help="TensorBoard folder (default: none)")
    parser.add_argument("--eval-freq", type=int, default=25_000, help="evaluate every N timesteps (<= 0: never)")
    parser.add_argument("--eval-episodes", type=int, default=5)
    parser.add_argument("--n-eval-envs", type=int, default=1)
    parser.add_argument("--save-freq", type=int, default=-1, help="checkpoint every N timesteps (<= 0: never)")
    parser.add_argument("--log-interval", type=int, default=-1, help="override the algorithm's log interval")
    parser.add_argument("-P", "--progress", action=argparse.BooleanOptionalAction, default=progress_default)
    parser.add_argument("-params", "--hyperparams", nargs="+", action=StoreDict, help="override: key:value ...")
    parser.add_argument("--env-kwargs", nargs="+", action=StoreDict, help="environment keywords over the config's")
    parser.add_argument("--device", default="auto")
    parser.add_argument("--num-threads", type=int, default=1, help="torch threads (<= 0: torch's default)")
    parser.add_argument("--verbose", type=int, default=1)
    return parser


def main(argv: list[str] | None = None) -> Path | None:
    """Entry point of ``python -m sb3_convection.train``; ``--zoo`` first runs rl-zoo3's trainer instead.

    :param argv: the arguments (default ``sys.argv[1:]``).
    :return: the run folder (``None`` with ``--zoo``).
    """
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["--zoo"]:
        zoo_train(argv[1:])
        return None
    return train(build_parser().parse_args(argv), shlex.join(["python", "-m", "sb3_convection.train", *argv]))
