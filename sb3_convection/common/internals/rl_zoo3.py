"""The rl-zoo3 names this package relies on that rl-zoo3 does not document as public API.

rl-zoo3 is a command-line program, not a library: its trainer ``rl_zoo3.train.train()`` takes no
arguments (it parses ``sys.argv``) and builds the ``ExperimentManager`` it finds in its own module, and
its algorithms and Optuna samplers are module-level tables. The rl-zoo3 route
(:mod:`sb3_convection.experiments.zoo`) therefore registers this package's algorithms in those tables,
runs ``train()`` with a subclass of ``ExperimentManager`` in that module's namespace and its arguments in
``sys.argv`` (both restored afterwards), and the subclass overrides the manager's hooks and reads its
attributes listed here.
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Sequence
from typing import Any

PRIVATE_NAMES: dict[str, tuple[str, ...]] = {
    "rl_zoo3.exp_manager:ExperimentManager": (
        "create_envs",
        "learn",
        "_maybe_normalize",
        "_load_pretrained_agent",
        "_preprocess_action_noise",
    ),
    "rl_zoo3.utils": ("ALGOS",),
    "rl_zoo3.hyperparams_opt": ("HYPERPARAMS_SAMPLER", "HYPERPARAMS_CONVERTER"),
    "rl_zoo3.train": ("train", "ExperimentManager"),
}
# attributes that ExperimentManager.__init__ (or the hyperparameter preprocessing it calls) sets
MANAGER_ATTRIBUTES: tuple[str, ...] = (
    "env_name",
    "env_kwargs",
    "eval_env_kwargs",
    "env_wrapper",
    "vec_env_wrapper",
    "frame_stack",
    "seed",
    "save_path",
    "continue_training",
)


def register_algorithms(
    algorithms: dict[str, type], samplers: dict[str, Callable[..., Any]], converters: dict[str, Callable[..., Any]]
) -> None:
    """Add algorithms rl-zoo3 lacks to its ``ALGOS``, and their samplers and converters to its Optuna tables.

    rl-zoo3 freezes ``--algo``'s choices when its parser is built, so this must run before :func:`run_train`.
    """
    from rl_zoo3.hyperparams_opt import HYPERPARAMS_CONVERTER, HYPERPARAMS_SAMPLER
    from rl_zoo3.utils import ALGOS

    for name, algorithm in algorithms.items():
        ALGOS.setdefault(name, algorithm)
    for name, sampler in samplers.items():  # -optimize looks them up by the algorithm's name
        HYPERPARAMS_SAMPLER.setdefault(name, sampler)
        HYPERPARAMS_CONVERTER.setdefault(name, converters[name])


def run_train(argv: Sequence[str], experiment_manager: type) -> None:
    """``rl_zoo3.train.train()`` on ``argv`` with ``experiment_manager`` as its ``ExperimentManager``."""
    import rl_zoo3.train

    saved_manager, saved_argv = rl_zoo3.train.ExperimentManager, sys.argv
    rl_zoo3.train.ExperimentManager = experiment_manager
    sys.argv = ["rl_zoo3.train", *argv]
    try:
        rl_zoo3.train.train()
    finally:
        rl_zoo3.train.ExperimentManager, sys.argv = saved_manager, saved_argv


__all__ = ["MANAGER_ATTRIBUTES", "PRIVATE_NAMES", "register_algorithms", "run_train"]
