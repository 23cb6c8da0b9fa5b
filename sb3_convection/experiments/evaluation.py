"""Evaluation of a saved model: its episodes' metrics as JSON.

    python -m sb3_convection.evaluate --algo conv_td3 --env sb3_convection/RBC-v0 -f logs \
        [--exp-id N] [--load-best | --load-checkpoint STEPS | --load-last-checkpoint | --model PATH] \
        [--n-episodes 1] [--seed 0] [--stochastic] [--env-kwargs key:value ...] [--output FILE]

The model is found as ``rl_zoo3.enjoy`` finds it: in ``<folder>/<algo>/<env name>_<exp id>/`` (exp id 0,
the default, is the latest run), the final model, ``best_model.zip`` or a checkpoint. The environment is
built with the ``env_kwargs`` saved in the run's ``<env name>/config.yml``, updated by ``--env-kwargs``.
The JSON (default: beside the model, ``<model>.evaluation.json``) holds what
:func:`~sb3_convection.envs.evaluate_controller` returns (return, Nu in both normalisations, rolls,
divergence, and the per-step series of every episode), with the model, environment and seed.

A multi-agent id (``maddpg``; :data:`~sb3_convection.experiments.env_factory.MULTI_AGENT_ENVS`) runs on the
multi-agent VecEnv of one flow, frame-stacked as in training when the run's config has ``frame_stack``,
through :func:`~sb3_convection.envs.controllers.evaluate_multi_agent`: the same metrics, with ``return``
the agents' mean, ``agent_returns`` one per agent, and actions, rewards and local Nu per agent each step.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import gymnasium as gym
import torch
import yaml
from stable_baselines3.common.utils import set_random_seed

from sb3_convection.envs import evaluate_controller
from sb3_convection.envs.controllers import evaluate_multi_agent
from sb3_convection.experiments.config import ALGORITHMS, StoreDict, algorithm_class
from sb3_convection.experiments.env_factory import MULTI_AGENT_ENVS, is_convection_env, make_env
from sb3_convection.experiments.training import env_folder_name, latest_run_id


def find_model(
    folder: str | Path,
    algo: str,
    env_id: str,
    exp_id: int = 0,
    load_best: bool = False,
    load_checkpoint: int | None = None,
    load_last_checkpoint: bool = False,
) -> Path:
    """The saved model of a run in the log folder layout of :mod:`sb3_convection.experiments.training`.

    :param folder: the log folder (``-f`` of the training).
    :param algo: the algorithm's name.
    :param env_id: the environment id.
    :param exp_id: the run's id; 0 for the latest.
    :param load_best: the best model of the periodic evaluation.
    :param load_checkpoint: the checkpoint after this many timesteps.
    :param load_last_checkpoint: the latest checkpoint.
    """
    log_path = Path(folder) / algo
    run = log_path / f"{env_folder_name(env_id)}_{exp_id or latest_run_id(log_path, env_id)}"
    if load_best:
        path = run / "best_model.zip"
    elif load_checkpoint is not None:
        path = run / f"rl_model_{load_checkpoint}_steps.zip"
    elif load_last_checkpoint:
        checkpoints = sorted(run.glob("rl_model_*_steps.zip"), key=lambda p: int(p.stem.split("_")[2]))
        if not checkpoints:
            raise FileNotFoundError(f"no checkpoint in {run}")
        path = checkpoints[-1]
    else:
        path = run / f"{env_folder_name(env_id)}.zip"
    if not path.is_file():
        raise FileNotFoundError(f"no model {path}")
    return path


class SavedConfigLoader(yaml.SafeLoader):
    """``yaml.SafeLoader`` that also reads rl-zoo3's saved files, which are OrderedDicts dumped with a Python tag."""


SavedConfigLoader.add_constructor(
    "tag:yaml.org,2002:python/object/apply:collections.OrderedDict",
    lambda loader, node: dict(loader.construct_sequence(node, deep=True)[0]),
)


def saved_run_file(model_path: Path, env_id: str, name: str) -> dict[str, Any]:
    """The saved ``config.yml`` or ``args.yml`` of the run ``model_path`` belongs to (``{}`` when it has none).

    :param model_path: a model in a run folder.
    :param env_id: the environment id.
    :param name: the file's name.
    """
    path = model_path.parent / env_folder_name(env_id) / name
    return yaml.load(path.read_text(), Loader=SavedConfigLoader) if path.is_file() else {}


def saved_env_kwargs(model_path: Path, env_id: str) -> dict[str, Any]:
    """The environment keywords of the run ``model_path`` belongs to: the config's, then the command line's.

    :param model_path: a model in a run folder (``{}`` when the run has no saved files).
    :param env_id: the environment id.
    """
    env_kwargs: dict[str, Any] = {}
    for name in ("config.yml", "args.yml"):
        env_kwargs.update(saved_run_file(model_path, env_id, name).get("env_kwargs") or {})
    return env_kwargs


def evaluate(args: argparse.Namespace) -> dict[str, Any]:
    """Evaluate as the command line says; write and return the metrics.

    :param args: the parsed command line (:func:`build_parser`).
    """
    if args.pretrained:
        return evaluate_pretrained(args)
    if args.algo is None:
        raise ValueError("--algo is required (unless --pretrained names a shipped controller)")
    multi_agent = args.env in MULTI_AGENT_ENVS
    if not multi_agent and not is_convection_env(args.env):
        raise ValueError(f"{args.env} is not a convection environment, whose metrics this writes")
    if args.num_threads > 0:
        torch.set_num_threads(args.num_threads)
    set_random_seed(args.seed)
    if args.model:
        model_path = Path(args.model)
    else:
        model_path = find_model(
            args.folder, args.algo, args.env, args.exp_id, args.load_best, args.load_checkpoint, args.load_last_checkpoint
        )
    env_kwargs = {**saved_env_kwargs(model_path, args.env), **(args.env_kwargs or {})}
    frame_stack = saved_run_file(model_path, args.env, "config.yml").get("frame_stack")
    if frame_stack is not None and not multi_agent:
        raise ValueError(f"{model_path} was trained on {frame_stack} stacked frames; the evaluation runs single frames")
    model = algorithm_class(args.algo).load(model_path, device=args.device)
    print(f"evaluating {model_path} on {args.env} for {args.n_episodes} episode(s)")
    episodes = {"n_episodes": args.n_episodes, "seed": args.seed, "deterministic": not args.stochastic}
    if multi_agent:
        venv = make_env(args.env, 1, None, env_kwargs, frame_stack=frame_stack)
        metrics = evaluate_multi_agent(venv, model, **episodes)
        venv.close()
    else:
        env = gym.make(args.env, **env_kwargs)
        metrics = evaluate_controller(env, model, **episodes)
        env.close()
    result = {
        "algo": args.algo,
        "env": args.env,
        "model": str(model_path),
        "env_kwargs": env_kwargs,
        "seed": args.seed,
        "deterministic": not args.stochastic,
        **metrics,
    }
    output = Path(args.output) if args.output else model_path.with_suffix(".evaluation.json")
    output.parent.mkdir(parents=True, exist_ok=True)
    output.write_text(json.dumps(result, indent=1))
    print(
        f"return {metrics['return']:.4f}, mean Nu {metrics['mean_nusselt']:.4f} (paper, H), "
        f"final Nu {metrics['final_nusselt']:.4f}, mean Nu {metrics['mean_nusselt_depth']:.4f} (depth); wrote {output}"
    )
    return result


def evaluate_pretrained(args: argparse.Namespace) -> dict[str, Any]:
    """Evaluate the shipped controller ``args.pretrained`` on the environment of its card; write and return the metrics."""
    from sb3_convection import pretrained

    if args.num_threads > 0:
        torch.set_num_threads(args.num_threads)
    set_random_seed(args.seed)
    card = pretrained.card(args.pretrained)
    model = pretrained.load(args.pretrained, device=args.device)
    env = pretrained.make_env(args.pretrained, **(args.env_kwargs or {}))
    print(f"evaluating the shipped controller {args.pretrained} on {card['env']} for {args.n_episodes} episode(s)")
    episodes = {"n_episodes": args.n_episodes, "seed": args.seed, "deterministic": not args.stochastic}
    evaluate_episodes = evaluate_multi_agent if card["env"] in MULTI_AGENT_ENVS else evaluate_controller
    metrics = evaluate_episodes(env, model, **episodes)
    env.close()
    result = {"pretrained": args.pretrained, "algo": card["algo"], "env": card["env"], "seed": args.seed, **metrics}
    output = Path(args.output or f"{args.pretrained}.evaluation.json")
    output.parent.mkdir(parents=True, exist_ok=True)
    output.write_text(json.dumps(result, indent=1))
    print(
        f"mean Nu {metrics['mean_nusselt']:.4f} (paper, H), final Nu {metrics['final_nusselt']:.4f}; "
        f"the card's evaluation: mean Nu {card['evaluation']['nu_avg']:.4f}; wrote {output}"
    )
    return result


def build_parser() -> argparse.ArgumentParser:
    """The command line of ``python -m sb3_convection.evaluate`` (``rl_zoo3.enjoy``'s names where they exist)."""
    parser = argparse.ArgumentParser(
        prog="python -m sb3_convection.evaluate", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--algo", choices=sorted(ALGORITHMS), help="the algorithm of the run (not with --pretrained)")
    parser.add_argument("--env", default="sb3_convection/RBC-v0")
    parser.add_argument("-f", "--folder", default="logs", help="log folder of the training")
    parser.add_argument("--exp-id", type=int, default=0, help="run id (0: the latest)")
    choice = parser.add_mutually_exclusive_group()
    choice.add_argument("--load-best", action="store_true", help="the best model of the periodic evaluation")
    choice.add_argument("--load-checkpoint", type=int, metavar="STEPS", help="the checkpoint after STEPS timesteps")
    choice.add_argument("--load-last-checkpoint", action="store_true")
    choice.add_argument("--model", help="a model file, instead of looking in the log folder")
    choice.add_argument(
        "--pretrained", metavar="NAME", help="a controller shipped with the package (sb3_convection.pretrained)"
    )
    parser.add_argument("--n-episodes", type=int, default=1)
    parser.add_argument("--seed", type=int, default=0, help="seed of the first episode's reset")
    parser.add_argument("--stochastic", action="store_true", help="sample actions instead of the deterministic ones")
    parser.add_argument("--env-kwargs", nargs="+", action=StoreDict, help="environment keywords over the saved ones")
    parser.add_argument("-o", "--output", help="JSON file (default: <model>.evaluation.json)")
    parser.add_argument("--device", default="auto")
    parser.add_argument("--num-threads", type=int, default=1, help="torch threads (<= 0: torch's default)")
    return parser


def main(argv: list[str] | None = None) -> dict[str, Any]:
    """Entry point of ``python -m sb3_convection.evaluate``.

    :param argv: the arguments (default ``sys.argv[1:]``).
    :return: what was written to the JSON file.
    """
    return evaluate(build_parser().parse_args(argv))
