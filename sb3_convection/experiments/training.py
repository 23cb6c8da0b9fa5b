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
import ast
import importlib
import importlib.util
import inspect
import json
import re
import shlex
import sys
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch
import yaml
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback, CheckpointCallback, EvalCallback
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.noise import ActionNoise, NormalActionNoise, OrnsteinUhlenbeckActionNoise
from stable_baselines3.common.utils import LinearSchedule, set_random_seed
from stable_baselines3.common.vec_env import VecEnv, VecFrameStack, VecMonitor
from torch import nn

from sb3_convection.common.noise import DecayingNormalActionNoise
from sb3_convection.envs import SMALL_GRID, RBCEnv, make_convection_vec_env, make_marl_vec_env

# name -> "module:class", imported on first use so that an algorithm's dependencies load only when it runs
ALGORITHMS: dict[str, str] = {
    "conv_td3": "sb3_convection.conv_td3:ConvTD3",
    "td3": "stable_baselines3:TD3",
    "sac": "stable_baselines3:SAC",
    "ppo": "stable_baselines3:PPO",
    "recurrent_ppo": "sb3_contrib:RecurrentPPO",
    "maddpg": "sb3_convection.maddpg:MADDPG",
}

# command-line names of the multi-agent VecEnv (make_marl_vec_env): id -> task keywords under env_kwargs
MULTI_AGENT_ENVS: dict[str, dict[str, Any]] = {
    "sb3_convection/RBCMarl-v0": {},  # the paper's task: 96x64, 10 agents, 200 actions
    "sb3_convection/RBCMarlSmall-v0": SMALL_GRID,  # 48x32, 50 actions
}

# keys of a config section that the trainer consumes itself rather than passing to the algorithm
NOISE_KEYS = ("noise_type", "noise_std", "noise_std_final", "noise_decay_episodes")
TRAINER_KEYS = ("n_timesteps", "n_envs", "env_kwargs", "frame_stack", *NOISE_KEYS)
# constructor arguments that come from the command line, never from a config
COMMAND_LINE_KEYS = ("env", "seed", "verbose", "device", "tensorboard_log", "_init_setup_model")
SCHEDULE_KEYS = ("learning_rate", "clip_range", "clip_range_vf")
EVALUATED_KEYS = ("policy_kwargs", "replay_buffer_class", "replay_buffer_kwargs")
NOISE_TYPES = ("normal", "ornstein-uhlenbeck", "decaying-normal")
# what strings of Python in a config may use: the names rl-zoo3 offers that mean the same thing here
EVAL_NAMESPACE = {"nn": nn, "th": torch, "np": np}


def algorithm_class(name: str) -> type[BaseAlgorithm]:
    """The algorithm class registered under ``name`` in :data:`ALGORITHMS`.

    :param name: e.g. ``"conv_td3"``.
    """
    if name not in ALGORITHMS:
        raise ValueError(f"unknown algorithm {name!r}; known: {sorted(ALGORITHMS)}")
    module, cls = ALGORITHMS[name].split(":")
    return getattr(importlib.import_module(module), cls)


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


def parse_value(text: str) -> Any:
    """A command-line value: a Python literal when it is one (``0.01``, ``[64, 64]``, ``False``), else the text."""
    try:
        return ast.literal_eval(text)
    except (ValueError, SyntaxError):
        return text


class StoreDict(argparse.Action):
    """``key:value`` arguments into a dict, values read by :func:`parse_value`."""

    def __call__(
        self, parser: argparse.ArgumentParser, namespace: argparse.Namespace, values: Any, option_string: str | None = None
    ) -> None:
        items = {}
        for item in values:
            key, sep, value = item.partition(":")
            if not sep:
                parser.error(f"{option_string} expects key:value, got {item!r}")
            items[key] = parse_value(value)
        setattr(namespace, self.dest, items)


def load_hyperparameters(
    algo: str, env_id: str, config_file: str | Path, overrides: dict[str, Any] | None = None
) -> dict[str, Any]:
    """The section ``env_id`` of ``config_file``, updated with ``overrides`` and validated for ``algo``.

    :param algo: a name in :data:`ALGORITHMS`.
    :param env_id: the section to read.
    :param config_file: a YAML file with one section per environment id.
    :param overrides: keys replacing those of the section (the command line's ``-params``).
    :return: the hyperparameters as written (strings not yet evaluated).
    """
    with open(config_file) as file:
        sections = yaml.safe_load(file)
    if not isinstance(sections, dict) or env_id not in sections:
        found = sorted(sections) if isinstance(sections, dict) else []
        raise ValueError(f"no section {env_id!r} in {config_file}; sections: {found}")
    hyperparams = {**sections[env_id], **(overrides or {})}
    validate_hyperparameters(algo, hyperparams, where=f"section {env_id!r} of {config_file}")
    return hyperparams


def validate_hyperparameters(algo: str, hyperparams: dict[str, Any], where: str = "the hyperparameters") -> None:
    """Raise a ``ValueError`` naming every key ``algo`` cannot take, and on inconsistent noise keys.

    :param algo: a name in :data:`ALGORITHMS`.
    :param hyperparams: a config section.
    :param where: where the section comes from, for the messages.
    """
    cls = algorithm_class(algo)
    parameters = set(inspect.signature(cls.__init__).parameters) - {"self"}
    reserved = sorted(set(hyperparams) & set(COMMAND_LINE_KEYS))
    if reserved:
        raise ValueError(f"{reserved} in {where} are set by the command line, not by a config")
    if "action_noise" in hyperparams:
        raise ValueError(f"action_noise in {where}: give noise_type and noise_std instead")
    unknown = sorted(set(hyperparams) - parameters - set(TRAINER_KEYS))
    if unknown:
        valid = sorted((parameters - set(COMMAND_LINE_KEYS) - {"action_noise"}) | set(TRAINER_KEYS))
        raise ValueError(f"unknown hyperparameter(s) {unknown} for {algo} ({cls.__name__}) in {where}; valid keys: {valid}")
    for key in ("policy", "n_timesteps"):
        if key not in hyperparams:
            raise ValueError(f"{key} is missing from {where}")
    policy = hyperparams["policy"]
    if isinstance(policy, str) and "." not in policy and policy not in cls.policy_aliases:
        raise ValueError(f"unknown policy {policy!r} for {algo} in {where}; aliases: {sorted(cls.policy_aliases)}")
    frame_stack = hyperparams.get("frame_stack")
    if frame_stack is not None and not (isinstance(frame_stack, int) and frame_stack >= 1):
        raise ValueError(f"frame_stack in {where} must be a positive integer, got {frame_stack!r}")
    _validate_noise(algo, hyperparams, parameters, where)


def _validate_noise(algo: str, hyperparams: dict[str, Any], parameters: set[str], where: str) -> None:
    noise_type = hyperparams.get("noise_type")
    if noise_type is None:
        given = [key for key in NOISE_KEYS if key in hyperparams and key != "noise_type"]
        if given:
            raise ValueError(f"{given} in {where} without a noise_type")
        return
    if "action_noise" not in parameters:
        raise ValueError(f"noise_type in {where}, but {algo} takes no action noise")
    if noise_type not in NOISE_TYPES:
        raise ValueError(f"unknown noise_type {noise_type!r} in {where}; known: {list(NOISE_TYPES)}")
    if "noise_std" not in hyperparams:
        raise ValueError(f"noise_type {noise_type!r} in {where} needs a noise_std")
    if noise_type != "decaying-normal":
        extra = [key for key in ("noise_std_final", "noise_decay_episodes") if key in hyperparams]
        if extra:
            raise ValueError(f"{extra} in {where} apply only to noise_type 'decaying-normal', not {noise_type!r}")


def episode_length(env: VecEnv) -> int:
    """Steps per episode of the environments of ``env`` (their time limit).

    :param env: a convection VecEnv, or one of Gymnasium environments with a time limit.
    """
    task = getattr(env.unwrapped, "task", None)
    if task is not None:
        return task.episode_length
    spec = env.get_attr("spec", [0])[0]
    if spec is None or spec.max_episode_steps is None:
        raise ValueError("noise_type 'decaying-normal' needs episodes of a fixed length (a time limit)")
    return spec.max_episode_steps


def agents_per_flow(env: VecEnv) -> int:
    """VecEnv rows per simulated flow: ``N`` for a multi-agent VecEnv (one row per agent), else 1."""
    return int(getattr(env.unwrapped, "n_agents", 1))


def action_noise(hyperparams: dict[str, Any], env: VecEnv) -> ActionNoise | None:
    """The exploration noise a (validated) config section describes, or ``None``.

    :param hyperparams: a config section.
    :param env: the training VecEnv (its action space, and its episode length for ``decaying-normal``).

    ``decaying-normal`` counts samples over all VecEnv rows (:class:`DecayingNormalActionNoise`), and the
    ``N`` rows of a multi-agent flow draw ``N`` per step, so an episode of a flow is ``N`` times its length.
    """
    noise_type = hyperparams.get("noise_type")
    if noise_type is None:
        return None
    n_actions = env.action_space.shape[0]
    sigma = float(hyperparams["noise_std"])
    if noise_type == "decaying-normal":
        options = {"noise_std_final": "sigma_end", "noise_decay_episodes": "decay_episodes"}
        decay = {name: hyperparams[key] for key, name in options.items() if key in hyperparams}
        samples_per_episode = episode_length(env) * agents_per_flow(env)
        return DecayingNormalActionNoise(np.zeros(n_actions), sigma_start=sigma, episode_length=samples_per_episode, **decay)
    noise_class = NormalActionNoise if noise_type == "normal" else OrnsteinUhlenbeckActionNoise
    return noise_class(mean=np.zeros(n_actions), sigma=sigma * np.ones(n_actions))


def _schedule(key: str, value: Any) -> Any:
    if not isinstance(value, str):
        return value
    match = re.fullmatch(r"lin_([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)", value)
    if match is None:
        raise ValueError(f"{key}: {value!r} is neither a number nor lin_<start> (in YAML write 1e-3 as !!float 1e-3)")
    return LinearSchedule(float(match.group(1)), 0.0, 1.0)


def model_kwargs(algo: str, hyperparams: dict[str, Any], env: VecEnv) -> dict[str, Any]:
    """The constructor arguments of ``algo`` from a validated config section.

    :param algo: a name in :data:`ALGORITHMS`.
    :param hyperparams: the section (left unchanged).
    :param env: the training VecEnv, for the action noise.
    """
    kwargs = {key: value for key, value in hyperparams.items() if key not in TRAINER_KEYS}
    for key in SCHEDULE_KEYS:
        if key in kwargs:
            kwargs[key] = _schedule(key, kwargs[key])
    if isinstance(kwargs.get("train_freq"), list):
        kwargs["train_freq"] = tuple(kwargs["train_freq"])
    for key in EVALUATED_KEYS:
        if isinstance(kwargs.get(key), str):
            kwargs[key] = eval(kwargs[key], dict(EVAL_NAMESPACE))  # configs are trusted code, as in rl-zoo3
    policy = kwargs["policy"]
    if isinstance(policy, str) and "." in policy:
        module, _, name = policy.rpartition(".")
        kwargs["policy"] = getattr(importlib.import_module(module), name)
    noise = action_noise(hyperparams, env)
    if noise is not None:
        kwargs["action_noise"] = noise
    return kwargs


def is_convection_env(env_id: str) -> bool:
    """Whether ``env_id`` is a single-agent convection environment, built as one batched solver VecEnv."""
    if env_id in MULTI_AGENT_ENVS:  # not in the Gymnasium registry
        return False
    entry_point = gym.spec(env_id).entry_point
    return entry_point in (RBCEnv, f"{RBCEnv.__module__}:{RBCEnv.__name__}")


def make_env(
    env_id: str,
    n_envs: int,
    seed: int | None,
    env_kwargs: dict[str, Any],
    monitor_dir: Path | None = None,
    frame_stack: int | None = None,
) -> VecEnv:
    """A monitored VecEnv of ``env_id``: one solver batch for a convection environment, else SB3's ``make_vec_env``.

    :param env_id: a registered Gymnasium id, or a multi-agent id of :data:`MULTI_AGENT_ENVS`.
    :param n_envs: environments (flows of a multi-agent id, each ``N`` rows).
    :param seed: seed of environment (flow) 0; environment ``i`` gets ``seed + i``.
    :param env_kwargs: keyword arguments of the environment.
    :param monitor_dir: folder of the monitor file(s); ``None`` writes none.
    :param frame_stack: stack this many observations with SB3's ``VecFrameStack`` (``None``: none).
    """
    directory = None if monitor_dir is None else str(monitor_dir)  # VecMonitor writes <dir>/monitor.csv
    convection = env_id in MULTI_AGENT_ENVS or is_convection_env(env_id)
    if env_id in MULTI_AGENT_ENVS:
        task_kwargs = {**MULTI_AGENT_ENVS[env_id], **env_kwargs}
        env = VecMonitor(make_marl_vec_env(n_envs, seed=seed, monitor=False, **task_kwargs), filename=directory)
    elif convection:
        env = make_convection_vec_env(env_id, n_envs, seed=seed, monitor_filename=directory, **env_kwargs)
    else:
        env = make_vec_env(env_id, n_envs, seed=seed, env_kwargs=env_kwargs, monitor_dir=directory)
    if frame_stack is None:
        return env
    # the flow observations are channels-first; SB3 guesses the layout of others, as rl-zoo3 lets it
    return VecFrameStack(env, frame_stack, channels_order="first" if convection else None)


def build_model(algo: str, hyperparams: dict[str, Any], env: VecEnv, **kwargs: Any) -> BaseAlgorithm:
    """The model a validated config section describes, on ``env``.

    :param algo: a name in :data:`ALGORITHMS`.
    :param hyperparams: the section.
    :param env: the training VecEnv.
    :param kwargs: the command line's constructor arguments (``seed``, ``device``, ``verbose``, ``tensorboard_log``).
    """
    return algorithm_class(algo)(env=env, **model_kwargs(algo, hyperparams, env), **kwargs)


def _write_yaml(path: Path, data: dict[str, Any]) -> None:
    # through JSON so that tuples become lists and the file stays loadable with yaml.safe_load
    path.write_text(yaml.safe_dump(json.loads(json.dumps(data)), sort_keys=True))


def train(args: argparse.Namespace, command: str = "") -> Path:
    """Train as the command line says; return the run folder.

    :param args: the parsed command line (:func:`build_parser`).
    :param command: the command, recorded in the run folder.
    """
    if args.num_threads > 0:
        torch.set_num_threads(args.num_threads)
    if args.seed is None:
        args.seed = int(np.random.randint(2**31 - 1))
    set_random_seed(args.seed)
    config_file = args.conf_file or f"zoo_configs/{args.algo}.yml"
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
    env = make_env(args.env, n_envs, args.seed, env_kwargs, monitor_dir=save_path, frame_stack=frame_stack)
    rows = f"{n_envs} env(s)" if env.num_envs == n_envs else f"{n_envs} flow(s) of {agents_per_flow(env)} agents"
    print(f"{args.algo} on {args.env}, seed {args.seed}, {rows}, {n_timesteps} timesteps; log path: {save_path}")
    tensorboard_log = str(Path(args.tensorboard_log) / env_name) if args.tensorboard_log else None
    model = build_model(
        args.algo, hyperparams, env, seed=args.seed, verbose=args.verbose, device=args.device, tensorboard_log=tensorboard_log
    )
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


def register_zoo_algorithms() -> None:
    """Add the algorithms of :data:`ALGORITHMS` that rl-zoo3 lacks to ``rl_zoo3.utils.ALGOS``.

    rl-zoo3 freezes ``--algo``'s choices when its parser is built, so this must run before
    ``rl_zoo3.train.train()`` is called in the same process.
    """
    from rl_zoo3.utils import ALGOS

    for name in ALGORITHMS:
        if name not in ALGOS:
            ALGOS[name] = algorithm_class(name)


def zoo_experiment_manager() -> type:
    """rl-zoo3's ``ExperimentManager`` taught the ``decaying-normal`` noise and the batched convection VecEnv."""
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
            return env if self.frame_stack is None else VecFrameStack(env, self.frame_stack)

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

    :param argv: rl-zoo3's own arguments (``--algo conv_td3 --env sb3_convection/RBC-v0 -conf FILE ...``).
    """
    env_parser = argparse.ArgumentParser(add_help=False)
    env_parser.add_argument("--env")
    env_id = env_parser.parse_known_args(argv)[0].env
    if env_id in MULTI_AGENT_ENVS:
        # the zoo looks environments up in the Gymnasium registry and counts n_envs environments, not agent rows
        raise ValueError(
            f"{env_id} names this package's multi-agent VecEnv, which rl-zoo3 cannot build: "
            "train it with python -m sb3_convection.train (without --zoo)"
        )
    import rl_zoo3.train

    register_zoo_algorithms()
    rl_zoo3.train.ExperimentManager = zoo_experiment_manager()
    sys.argv = ["rl_zoo3.train", *argv]  # the zoo's train() parses sys.argv
    rl_zoo3.train.train()


def build_parser() -> argparse.ArgumentParser:
    """The command line of ``python -m sb3_convection.train`` (rl-zoo3's names for the same options)."""
    progress_default = all(importlib.util.find_spec(name) for name in ("tqdm", "rich"))
    parser = argparse.ArgumentParser(
        prog="python -m sb3_convection.train", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--algo", required=True, choices=sorted(ALGORITHMS))
    parser.add_argument("--env", default="sb3_convection/RBC-v0", help="Gymnasium or multi-agent id, the config section")
    parser.add_argument("-c", "-conf", "--conf-file", help="YAML config (default zoo_configs/<algo>.yml)")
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
