r"""Evaluation of a saved model: its episodes' metrics as JSON.

    python -m sb3_convection.evaluate --algo conv_td3 --env sb3_convection/RBC-v0 -f logs \
        [--exp-id N] [--load-best | --load-checkpoint STEPS | --load-last-checkpoint | --model PATH] \
        [--n-episodes 1] [--seed 0] [--stochastic] [--env-kwargs key:value ...] [--output FILE]

The model is found as ``rl_zoo3.enjoy`` finds it: in ``<folder>/<algo>/<env name>_<exp id>/`` (exp id 0,
the default, is the latest run that has the model asked for), the final model, ``best_model.zip`` or a
checkpoint; a model saved by another algorithm than ``--algo`` is refused. A run trained on stacked frames
(``frame_stack``) is evaluated on stacked frames. ``--stochastic`` samples the actions of a stochastic policy
(PPO, SAC, RecurrentPPO); td3, conv_td3 and maddpg refuse it, their actors being deterministic. The environment is
built with the ``env_kwargs`` saved in the run's ``<env name>/config.yml``, updated by ``--env-kwargs``.
The JSON (default: beside the model, ``<model>.evaluation.json``) holds what
:func:`~sb3_convection.envs.evaluate_controller` returns (return, Nu in both normalisations, rolls,
divergence, and the per-step series of every episode), with the model, environment and seed.

A multi-agent id (``maddpg``; :data:`~sb3_convection.experiments.env_factory.MULTI_AGENT_ENVS`) runs on the
multi-agent VecEnv of one flow, frame-stacked as in training when the run's config has ``frame_stack``,
through :func:`~sb3_convection.envs.controllers.evaluate_multi_agent`: the same metrics, with ``return``
the agents' mean, ``agent_returns`` one per agent, and actions, rewards and local Nu per agent each step.

A user's mistake prints ``error: <message>`` and exits with status 2; ``--debug`` shows its traceback.
"""

from __future__ import annotations

import argparse
import inspect
import json
from pathlib import Path
from typing import Any

import torch
import yaml
from stable_baselines3.common.save_util import load_from_zip_file
from stable_baselines3.common.utils import set_random_seed

from sb3_convection.experiments.config import ALGORITHMS, StoreDict, algorithm_class, plain_text, user_errors
from sb3_convection.experiments.env_factory import MULTI_AGENT_ENVS, evaluate_on, is_convection_env
from sb3_convection.experiments.training import env_folder_name, latest_run_id
from sb3_convection.file_utils import write_text_atomically

# algorithms whose policy has no distribution to sample from
DETERMINISTIC_ACTORS = ("td3", "conv_td3", "maddpg")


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
    :param exp_id: the run's id; 0 for the latest run that has the model asked for.
    :param load_best: the best model of the periodic evaluation.
    :param load_checkpoint: the checkpoint after this many timesteps.
    :param load_last_checkpoint: the latest checkpoint.
    """
    log_path = Path(folder) / algo
    name = env_folder_name(env_id)

    def model_of(run: Path) -> Path | None:
        if load_best:
            path = run / "best_model.zip"
        elif load_checkpoint is not None:
            path = run / f"rl_model_{load_checkpoint}_steps.zip"
        elif load_last_checkpoint:
            checkpoints = sorted(run.glob("rl_model_*_steps.zip"), key=lambda p: int(p.stem.split("_")[2]))
            path = checkpoints[-1] if checkpoints else run / "rl_model_<steps>_steps.zip"
        else:
            path = run / f"{name}.zip"
        return path if path.is_file() else None

    if exp_id:
        run = log_path / f"{name}_{exp_id}"
        found = model_of(run)
        if found is None:
            raise FileNotFoundError(
                f"no model in {run} ({'no such run' if not run.is_dir() else 'the run has not saved one'})"
            )
        return found
    # the latest run that has the model: a run still training, or one that failed, has none yet
    for run_id in range(latest_run_id(log_path, env_id), 0, -1):
        found = model_of(log_path / f"{name}_{run_id}")
        if found is not None:
            return found
    wanted = (
        "best_model.zip" if load_best else f"rl_model_{load_checkpoint}_steps.zip" if load_checkpoint is not None else None
    )
    wanted = wanted or ("a checkpoint" if load_last_checkpoint else f"{name}.zip")
    raise FileNotFoundError(f"no run of {algo} on {env_id} in {log_path} has {wanted}")


def saved_algorithm(model_path: Path) -> str | None:
    """The name in :data:`ALGORITHMS` of the algorithm that saved ``model_path``, or ``None`` if none fits.

    A model file names its policy class, not its algorithm: the algorithm is the one whose policy aliases
    include that class and whose constructor arguments the file holds the most of (ConvTD3's MlpPolicy is
    TD3's, but a ConvTD3 file also holds ``sequence_length``), the fewest missing breaking a tie.

    :param model_path: a model saved by SB3.
    """
    data, _, _ = load_from_zip_file(model_path, load_data=True, device="cpu")
    if data is None or "policy_class" not in data:
        return None
    scores = {}
    for name in ALGORITHMS:
        cls = algorithm_class(name)
        if data["policy_class"] in cls.policy_aliases.values():
            parameters = set(inspect.signature(cls.__init__).parameters) - {"self"}
            scores[name] = (len(parameters & set(data)), -len(parameters - set(data)))
    return max(scores, key=scores.get) if scores else None


def check_algorithm(model_path: Path, algo: str) -> None:
    """A ``ValueError`` when ``model_path`` was saved by another algorithm than ``algo``.

    :param model_path: a model saved by SB3.
    :param algo: the algorithm it is to be loaded as.
    """
    saved = saved_algorithm(model_path)
    if saved is not None and saved != algo:
        raise ValueError(
            f"{model_path} was saved by {saved} ({algorithm_class(saved).__name__}), not {algo}: give --algo {saved}"
        )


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
    if args.stochastic and args.algo in DETERMINISTIC_ACTORS:
        raise ValueError(
            f"--stochastic: the actor of {args.algo} is deterministic (its exploration noise belongs to training); "
            "evaluate it without --stochastic"
        )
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
    if not model_path.is_file():
        raise FileNotFoundError(f"no model {model_path}")
    env_kwargs = {**saved_env_kwargs(model_path, args.env), **(args.env_kwargs or {})}
    frame_stack = saved_run_file(model_path, args.env, "config.yml").get("frame_stack")
    check_algorithm(model_path, args.algo)
    model = algorithm_class(args.algo).load(model_path, device=args.device)
    print(f"evaluating {model_path} on {args.env} for {args.n_episodes} episode(s)")
    episodes = {"n_episodes": args.n_episodes, "seed": args.seed, "deterministic": not args.stochastic}
    metrics = evaluate_on(args.env, model, env_kwargs, frame_stack, **episodes)
    result = {
        "algo": args.algo,
        "env": args.env,
        "model": str(model_path),
        "env_kwargs": env_kwargs,
        "seed": args.seed,
        "deterministic": not args.stochastic,
        **metrics,
    }
    write_evaluation(result, Path(args.output) if args.output else model_path.with_suffix(".evaluation.json"))
    return result


def write_evaluation(result: dict[str, Any], output: Path, note: str = "") -> None:
    """Write an evaluation's metrics to ``output`` (JSON) and print their summary, with ``note`` after it."""
    output.parent.mkdir(parents=True, exist_ok=True)
    write_text_atomically(output, json.dumps(result, indent=1))
    print(
        f"return {result['return']:.4f}, mean Nu {result['mean_nusselt']:.4f} (paper, H), "
        f"final Nu {result['final_nusselt']:.4f}, mean Nu {result['mean_nusselt_depth']:.4f} (depth){note}; wrote {output}"
    )


def evaluate_pretrained(args: argparse.Namespace) -> dict[str, Any]:
    """Evaluate the shipped controller ``args.pretrained`` on the environment of its card; write and return the metrics."""
    from sb3_convection import pretrained

    if args.num_threads > 0:
        torch.set_num_threads(args.num_threads)
    set_random_seed(args.seed)
    card = pretrained.card(args.pretrained)
    model = pretrained.load(args.pretrained, device=args.device)
    env_kwargs = {**card["evaluation_env_kwargs"], **(args.env_kwargs or {})}
    print(f"evaluating the shipped controller {args.pretrained} on {card['env']} for {args.n_episodes} episode(s)")
    episodes = {"n_episodes": args.n_episodes, "seed": args.seed, "deterministic": not args.stochastic}
    metrics = evaluate_on(card["env"], model, env_kwargs, card["hyperparameters"].get("frame_stack"), **episodes)
    result = {"pretrained": args.pretrained, "algo": card["algo"], "env": card["env"], "seed": args.seed, **metrics}
    note = f"; the card's evaluation: mean Nu {card['evaluation']['nu_avg']:.4f}"
    write_evaluation(result, Path(args.output or f"{args.pretrained}.evaluation.json"), note)
    return result


def build_parser() -> argparse.ArgumentParser:
    """The command line of ``python -m sb3_convection.evaluate`` (``rl_zoo3.enjoy``'s names where they exist)."""
    parser = argparse.ArgumentParser(
        prog="python -m sb3_convection.evaluate",
        description=plain_text(__doc__),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--algo", choices=sorted(ALGORITHMS), help="the algorithm of the run (not with --pretrained)")
    parser.add_argument("--env", default="sb3_convection/RBC-v0", help="the environment id (default: %(default)s)")
    parser.add_argument("-f", "--folder", default="logs", help="log folder of the training")
    parser.add_argument("--exp-id", type=int, default=0, help="run id (0: the latest)")
    choice = parser.add_mutually_exclusive_group()
    choice.add_argument("--load-best", action="store_true", help="the best model of the periodic evaluation")
    choice.add_argument("--load-checkpoint", type=int, metavar="STEPS", help="the checkpoint after STEPS timesteps")
    choice.add_argument("--load-last-checkpoint", action="store_true", help="the latest checkpoint")
    choice.add_argument("--model", help="a model file, instead of looking in the log folder")
    choice.add_argument(
        "--pretrained", metavar="NAME", help="a controller shipped with the package (sb3_convection.pretrained)"
    )
    parser.add_argument("--n-episodes", type=int, default=1, help="episodes to run (default: %(default)s)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the first episode's reset")
    parser.add_argument(
        "--stochastic", action="store_true", help="sample the actions of a stochastic policy (ppo, sac, recurrent_ppo)"
    )
    parser.add_argument("--env-kwargs", nargs="+", action=StoreDict, help="environment keywords over the saved ones")
    parser.add_argument("-o", "--output", help="JSON file (default: <model>.evaluation.json)")
    parser.add_argument("--device", default="auto", help="torch device of the model (default: %(default)s)")
    parser.add_argument("--num-threads", type=int, default=1, help="torch threads (<= 0: torch's default; default: 1)")
    parser.add_argument("--debug", action="store_true", help="show the traceback of a user's mistake too")
    return parser


def main(argv: list[str] | None = None) -> dict[str, Any]:
    """Entry point of ``python -m sb3_convection.evaluate``.

    :param argv: the arguments (default ``sys.argv[1:]``).
    :return: what was written to the JSON file.
    """
    args = build_parser().parse_args(argv)
    with user_errors(args.debug):
        return evaluate(args)
