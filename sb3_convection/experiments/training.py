r"""Training from RL-zoo style YAML configs, resumable, with checkpoints that lose nothing.

    python -m sb3_convection.train --algo conv_td3 --env sb3_convection/RBC-v0 \
        [-c conv_td3.yml] [--seed S] [-n N] [-f logs] [--save-freq 10000] [-i CHECKPOINT_OR_MODEL] \
        [--save-replay-buffer] [-tb logs/tensorboard] [-params key:value ...] [--env-kwargs key:value ...]

A config file holds one algorithm's hyperparameters, one section per environment id; by default the one
shipped with the package for the algorithm (``sb3_convection/zoo_configs/<algo>.yml``; ``-c`` takes a path
or a shipped name). A section's keys are the algorithm's constructor arguments plus the zoo's own:
``n_timesteps``, ``n_envs``, ``env_kwargs``, ``frame_stack`` (SB3's ``VecFrameStack`` of that many
observations), ``noise_type``/``noise_std`` (``normal``, ``ornstein-uhlenbeck``, and ``decaying-normal``,
which adds ``noise_std_final`` and ``noise_decay_episodes``). As in the zoo, ``policy_kwargs``,
``replay_buffer_class`` and ``replay_buffer_kwargs`` may be strings of Python, evaluated with ``nn``, ``th``
and ``np`` in scope; ``learning_rate``, ``clip_range`` and ``clip_range_vf`` may be ``lin_<start>`` (a linear
decay to 0); ``train_freq`` may be a list ``[n, "episode"]``. An unknown key, a value of the wrong type or
out of range, and a bad environment keyword are errors that name the key, the value and what is expected,
before anything is built; so is a replay buffer larger than the memory available.

The run goes to ``<log folder>/<algo>/<env name>_<id>/`` (``env name`` is the id with ``/`` as ``-``, ``id``
one more than the largest there), made once the environment and the model are built: the final model
``<env name>.zip`` (and ``replay_buffer.pkl`` with ``--save-replay-buffer``), ``monitor.csv``,
``best_model.zip`` and ``evaluations.npz`` from the periodic evaluation, and ``<env name>/config.yml`` (the
hyperparameters used, ``n_timesteps`` the run's), ``args.yml``, ``command.txt``. ``--save-freq N`` writes a
checkpoint ``checkpoint/`` every N timesteps (model, replay buffer, exploration-noise schedule and random
states, written whole and then renamed into place; :mod:`sb3_convection.experiments.checkpoints`) and a copy
of its model as ``rl_model_<steps>_steps.zip``. Ctrl-C saves a last checkpoint and the model and exits with
status 130; a second Ctrl-C aborts at once.

``-i PATH`` continues a run: from a checkpoint folder, or from a saved model with the ``replay_buffer.pkl``
beside it if there is one. The model keeps its step count and its noise schedule, and trains up to the
run's ``n_timesteps`` in all (``-n`` counts the whole run, not the steps added); no update runs before the
buffer holds ``learning_starts`` rows. The new run folder records what it continued.

The convection environments are built as one batched solver VecEnv, other Gymnasium ids with SB3's
``make_vec_env``. The multi-agent ids (``sb3_convection/RBCMarl-v0``, ``sb3_convection/RBCMarlSmall-v0``,
for ``maddpg``) name the multi-agent VecEnv: ``n_envs`` flows of ``N`` agents make ``n_envs * N`` rows, one
per agent. Timesteps, ``learning_starts``, ``buffer_size``, ``--eval-freq`` and ``--save-freq`` count rows,
as SB3 counts environments; ``noise_decay_episodes``, ``--eval-episodes`` and an off-policy algorithm's
``--log-interval`` count episodes of a flow.

``-optimize`` searches hyperparameters with Optuna instead (``--n-trials``, ``--storage``, ``--study-name``,
``--sampler``, ``--pruner``, ``--n-evaluations``; :mod:`sb3_convection.experiments.optimize`): each trial
trains ``n_timesteps`` with the sampled values over the config's and is pruned on its evaluation Nusselt
number; processes given one ``--storage`` URL share one study.

``--zoo`` as the first argument hands the remaining arguments to rl-zoo3's own trainer instead, with this
package's algorithms and batched single-agent environments registered and one torch thread unless
``--num-threads`` says otherwise; rl-zoo3 cannot build the multi-agent VecEnv.

A user's mistake prints ``error: <message>`` and exits with status 2; ``--debug`` shows its traceback.
"""

from __future__ import annotations

import argparse
import json
import re
import shlex
import shutil
import sys
from pathlib import Path
from typing import Any

import numpy as np
import torch
import yaml
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback, EvalCallback
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.utils import set_random_seed
from stable_baselines3.common.vec_env import VecEnv

from sb3_convection.experiments.checkpoints import (
    BUFFER_FILE,
    MODEL_FILE,
    CheckpointCallback,
    load_trained_agent,
    stop_on_sigint,
)
from sb3_convection.experiments.config import (
    ALGORITHMS,
    StoreDict,
    algorithm_class,
    build_model,
    check_replay_buffer_memory,
    load_hyperparameters,
    plain_text,
    resolve_config,
    user_errors,
)
from sb3_convection.experiments.env_factory import agents_per_flow, check_env_kwargs, make_env
from sb3_convection.experiments.zoo import zoo_train
from sb3_convection.file_utils import copy_atomically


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
    """The training VecEnv and the model of a run, new or continued.

    This is what the command line and the study runner (:mod:`sb3_convection.experiments.study`) both train.

    :param algo: a name in :data:`~sb3_convection.experiments.config.ALGORITHMS`.
    :param env_id: the environment id.
    :param hyperparams: a validated config section, its ``env_kwargs`` complete.
    :param seed: seed of the run (random, NumPy and torch, the environments and the model).
    :param monitor_dir: folder of the VecEnv's ``monitor.csv``; ``None`` writes none.
    :param resume_from: a checkpoint folder (:func:`~sb3_convection.experiments.checkpoints.save_checkpoint`)
        or a saved model to continue (:func:`~sb3_convection.experiments.checkpoints.load_trained_agent`).
    :param model_arguments: the constructor's arguments from the command line (``device``, ``verbose``,
        ``tensorboard_log``), for a new model; a resumed one takes ``device`` only.
    """
    set_random_seed(seed)
    n_envs = int(hyperparams.get("n_envs", 1))
    env_kwargs = hyperparams.get("env_kwargs", {})
    env = make_env(env_id, n_envs, seed, env_kwargs, monitor_dir=monitor_dir, frame_stack=hyperparams.get("frame_stack"))
    try:
        if resume_from is not None:
            device = model_arguments.get("device", "auto")
            model, _ = load_trained_agent(algorithm_class(algo), resume_from, env, device=device)
        else:
            check_replay_buffer_memory(algo, hyperparams, env)
            model = build_model(algo, hyperparams, env, seed=seed, **model_arguments)
    except BaseException:
        env.close()
        raise
    return env, model


def _run_folder(args: argparse.Namespace) -> Path:
    log_path = Path(args.log_folder) / args.algo
    return log_path / f"{env_folder_name(args.env)}_{latest_run_id(log_path, args.env) + 1}"


def run_hyperparameters(args: argparse.Namespace) -> dict[str, Any]:
    """The config section of the command line, validated, with its overrides: ``-params``, ``--env-kwargs`` and
    ``-n``; sets torch's threads and draws the seed if none is given.

    :param args: the parsed command line (:func:`build_parser`).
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
    if args.n_timesteps > 0:
        hyperparams["n_timesteps"] = args.n_timesteps
    hyperparams["n_timesteps"] = int(hyperparams["n_timesteps"])
    return hyperparams


def prepare_run(args: argparse.Namespace, command: str) -> tuple[Path, VecEnv, BaseAlgorithm, dict[str, Any]]:
    """Everything up to training: the config checked, the environment and the model built, then the run folder.

    A failure leaves no run folder behind.

    :param args: the parsed command line (:func:`build_parser`).
    :param command: the command, recorded in the run folder.
    :return: the run folder, the training VecEnv, the model and the hyperparameters.
    """
    hyperparams = run_hyperparameters(args)
    check_env_kwargs(args.env, hyperparams.get("env_kwargs", {}))
    for option in ("save_freq", "eval_freq"):
        if getattr(args, option) == 0:
            raise ValueError(f"--{option.replace('_', '-')} 0: give a positive number of timesteps, or -1 for never")
    if args.trained_agent and not Path(args.trained_agent).exists():
        raise FileNotFoundError(f"-i {args.trained_agent}: no such checkpoint folder or model file")
    env_name = env_folder_name(args.env)
    save_path = _run_folder(args)
    # the monitor file needs the folder; it is removed again if the environment or the model fails
    save_path.mkdir(parents=True)
    try:
        tensorboard_log = str(Path(args.tensorboard_log) / env_name) if args.tensorboard_log else None
        env, model = setup_training(
            args.algo,
            args.env,
            hyperparams,
            args.seed,
            monitor_dir=save_path,
            resume_from=Path(args.trained_agent) if args.trained_agent else None,
            device=args.device,
            verbose=args.verbose,
            tensorboard_log=tensorboard_log,
        )
        if model.num_timesteps >= hyperparams["n_timesteps"]:
            env.close()
            raise ValueError(
                f"{args.trained_agent} has trained {model.num_timesteps} timesteps already, n_timesteps is "
                f"{hyperparams['n_timesteps']}: -n counts the whole run, give a larger one"
            )
    except BaseException:
        shutil.rmtree(save_path, ignore_errors=True)
        raise
    params_path = save_path / env_name
    params_path.mkdir()
    _write_yaml(params_path / "config.yml", hyperparams)
    _write_yaml(params_path / "args.yml", vars(args))
    (params_path / "command.txt").write_text(command)
    return save_path, env, model, hyperparams


def search_hyperparameters(args: argparse.Namespace) -> None:
    """``-optimize``: the Optuna search of :mod:`sb3_convection.experiments.optimize` over the run's config.

    :param args: the parsed command line (:func:`build_parser`).
    """
    from sb3_convection.experiments.optimize import optimize  # Optuna is the optional extra 'zoo'

    optimize(args, run_hyperparameters(args))


def train(args: argparse.Namespace, command: str = "") -> Path | None:
    """Train as the command line says; return the run folder (``None`` for ``-optimize``, which makes none).

    A first SIGINT saves a checkpoint and the model and raises ``SystemExit(130)``.

    :param args: the parsed command line (:func:`build_parser`).
    :param command: the command, recorded in the run folder.
    """
    if args.optimize_hyperparameters:
        with user_errors(args.debug):
            search_hyperparameters(args)
        return None
    with user_errors(getattr(args, "debug", False)):
        save_path, env, model, hyperparams = prepare_run(args, command)
    env_name = env_folder_name(args.env)
    n_timesteps, n_envs = hyperparams["n_timesteps"], int(hyperparams.get("n_envs", 1))
    resumed = model.num_timesteps > 0
    rows = f"{n_envs} env(s)" if env.num_envs == n_envs else f"{n_envs} flow(s) of {agents_per_flow(env)} agents"
    start = f", from {args.trained_agent} at {model.num_timesteps}" if resumed else ""
    print(f"{args.algo} on {args.env}, seed {args.seed}, {rows}, {n_timesteps} timesteps{start}; log path: {save_path}")

    def copy_checkpoint_model(directory: Path, counters: dict[str, Any]) -> None:
        # rl-zoo3's names, which evaluate --load-checkpoint finds
        copy_atomically(directory / MODEL_FILE, save_path / f"rl_model_{model.num_timesteps}_steps.zip")

    # frequencies count VecEnv rows, as in rl-zoo3 (num_envs per step)
    checkpoints = CheckpointCallback(
        save_path / "checkpoint", max(args.save_freq, 0), on_saved=copy_checkpoint_model, verbose=min(args.verbose, 1)
    )
    callbacks: list[BaseCallback] = [checkpoints]
    eval_env = None
    if args.eval_freq > 0:
        eval_env = make_env(
            args.env,
            args.n_eval_envs,
            args.seed,
            hyperparams.get("env_kwargs", {}),
            frame_stack=hyperparams.get("frame_stack"),
        )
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
    learn_kwargs = {"log_interval": log_interval(model, env, args.log_interval)}
    learn_kwargs = {key: value for key, value in learn_kwargs.items() if value is not None}
    try:
        with stop_on_sigint(checkpoints):
            model.learn(
                n_timesteps - model.num_timesteps,
                callback=callbacks,
                progress_bar=args.progress,
                reset_num_timesteps=not resumed,
                **learn_kwargs,
            )
    except KeyboardInterrupt:
        print(f"aborted by a second interrupt; the last checkpoint, if any, is in {save_path / 'checkpoint'}", file=sys.stderr)
        raise SystemExit(130) from None
    finally:
        env.close()
        if eval_env is not None:
            eval_env.close()
    if checkpoints.stopped:  # the model as checkpointed, not as it is one (discarded) step later
        copy_atomically(save_path / "checkpoint" / MODEL_FILE, save_path / f"{env_name}.zip")
        print(
            f"interrupted at {model.num_timesteps} timesteps: saved {save_path / 'checkpoint'} and {save_path / env_name}.zip"
        )
        print(f"continue with: -i {save_path / 'checkpoint'}")
        raise SystemExit(130)
    model.save(save_path / env_name)
    if args.save_replay_buffer and isinstance(model, OffPolicyAlgorithm):
        model.save_replay_buffer(save_path / BUFFER_FILE)
    print(f"saved {save_path / env_name}.zip")
    return save_path


def log_interval(model: BaseAlgorithm, env: VecEnv, interval: int) -> int | None:
    """The ``log_interval`` to give ``learn``: an off-policy algorithm's counts episodes of each VecEnv row.

    SB3 dumps the logs when its episode count is a multiple of ``log_interval``, once per row whose episode
    ends; rows that end together (a solver batch, a flow's agents) would dump them several times in one step.
    Counting ``interval`` episodes of every row (``interval * num_envs``) dumps them once.

    :param model: the model.
    :param env: its training VecEnv.
    :param interval: the command line's ``--log-interval``; ``<= 0`` for the algorithm's default (4 episodes for
        an off-policy one).
    :return: ``None`` for the algorithm's own default.
    """
    if isinstance(model, OffPolicyAlgorithm):
        return (interval if interval > 0 else 4) * env.num_envs
    return interval if interval > 0 else None


def build_parser() -> argparse.ArgumentParser:
    """The command line of ``python -m sb3_convection.train`` (rl-zoo3's names for the same options)."""
    parser = argparse.ArgumentParser(
        prog="python -m sb3_convection.train",
        description=plain_text(__doc__),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--algo", required=True, choices=sorted(ALGORITHMS), help="the algorithm")
    parser.add_argument(
        "--env", default="sb3_convection/RBC-v0", help="Gymnasium or multi-agent id, the config section (default: %(default)s)"
    )
    parser.add_argument(
        "-c", "-conf", "--conf-file", help="YAML config: a path, or the name of a shipped config (default: <algo>.yml)"
    )
    parser.add_argument("-n", "--n-timesteps", type=int, default=-1, help="timesteps of the whole run, over the config's")
    parser.add_argument("--seed", type=int, help="random seed (default: drawn at random and recorded)")
    parser.add_argument("-f", "--log-folder", default="logs", help="where the run folders go (default: %(default)s)")
    parser.add_argument("-i", "--trained-agent", help="continue from a checkpoint folder, or a saved model (.zip)")
    parser.add_argument("--save-freq", type=int, default=-1, help="checkpoint every N timesteps (default: -1, never)")
    parser.add_argument("--save-replay-buffer", action="store_true", help="save the replay buffer beside the final model")
    parser.add_argument("-tb", "--tensorboard-log", default="", help="TensorBoard folder (default: none)")
    parser.add_argument(
        "--eval-freq", type=int, default=25_000, help="evaluate every N timesteps (-1: never; default: %(default)s)"
    )
    parser.add_argument(
        "--eval-episodes", type=int, default=5, help="episodes (of a flow) per evaluation (default: %(default)s)"
    )
    parser.add_argument("--n-eval-envs", type=int, default=1, help="environments of the evaluation (default: %(default)s)")
    parser.add_argument(
        "--log-interval", type=int, default=-1, help="log every N episodes (iterations on-policy; default: the algorithm's)"
    )
    parser.add_argument(
        "-P",
        "--progress",
        action=argparse.BooleanOptionalAction,
        default=False,
        help="show a progress bar (needs tqdm and rich; default: off, as in rl-zoo3)",
    )
    parser.add_argument(
        "-params", "--hyperparams", nargs="+", action=StoreDict, help="config keys over the file's: key:value ..."
    )
    parser.add_argument(
        "--env-kwargs", nargs="+", action=StoreDict, help="environment keywords over the config's: key:value ..."
    )
    parser.add_argument("--device", default="auto", help="torch device of the model (default: %(default)s)")
    parser.add_argument("--num-threads", type=int, default=1, help="torch threads (<= 0: torch's default; default: 1)")
    parser.add_argument("--verbose", type=int, default=1, help="0 quiet, 1 SB3's logs, 2 debug (default: %(default)s)")
    parser.add_argument("--debug", action="store_true", help="show the traceback of a user's mistake too")
    search = parser.add_argument_group("hyperparameter search (Optuna; sb3_convection.experiments.optimize)")
    search.add_argument(
        "-optimize", "--optimize-hyperparameters", action="store_true", help="search instead of training one run"
    )
    search.add_argument("--n-trials", type=int, default=10, help="trials this process runs (default: %(default)s)")
    search.add_argument("--sampler", choices=("tpe", "random"), default="tpe", help="Optuna sampler (default: %(default)s)")
    search.add_argument("--pruner", choices=("median", "none"), default="median", help="Optuna pruner (default: %(default)s)")
    search.add_argument(
        "--n-startup-trials", type=int, default=10, help="trials before the sampler and pruner act (default: %(default)s)"
    )
    search.add_argument(
        "--n-evaluations", type=int, default=2, help="evaluations of the Nusselt number per trial (default: %(default)s)"
    )
    search.add_argument(
        "--storage", help="Optuna storage URL shared by processes: sqlite:///study.db, postgresql://... (default: memory)"
    )
    search.add_argument("--study-name", help="the study in the storage (default: a new name)")
    return parser


def main(argv: list[str] | None = None) -> Path | None:
    """Entry point of ``python -m sb3_convection.train``; ``--zoo`` first runs rl-zoo3's trainer instead.

    :param argv: the arguments (default ``sys.argv[1:]``).
    :return: the run folder (``None`` with ``--zoo``).
    """
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["--zoo"]:
        rest = [arg for arg in argv[1:] if arg != "--debug"]
        with user_errors("--debug" in argv):
            zoo_train(rest)
        return None
    return train(build_parser().parse_args(argv), shlex.join(["python", "-m", "sb3_convection.train", *argv]))
