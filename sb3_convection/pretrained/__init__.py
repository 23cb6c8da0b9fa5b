"""Trained controllers shipped with the package, each with a model card.

    from sb3_convection import pretrained

    pretrained.list()                                  # the names
    pretrained.card("maddpg-cnn-small")                # how it was trained and how it evaluated
    model = pretrained.load("maddpg-cnn-small")        # the SB3 model (MADDPG, ConvTD3, ...)
    env = pretrained.make_env("maddpg-cnn-small")      # the environment it was evaluated on

``python -m sb3_convection.evaluate --pretrained NAME`` evaluates one as a trained run is evaluated. A card
(``models/<name>.json``) holds the study, run and seed it comes from, the algorithm, environment id and
keywords, the config section it was trained with, its training budget, its evaluation (a deterministic
episode from the uncontrolled steady state: ``nu_late``, ``nu_avg``, rolls, in the paper's normalisation)
and the commit of the code that trained it. ``python -m sb3_convection.study ship`` writes them.
"""

from __future__ import annotations

import builtins
import importlib.resources
import json
from pathlib import Path
from typing import Any

from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.vec_env import VecEnv


def models_folder() -> Path:
    """The folder of the shipped models and their cards."""
    return Path(str(importlib.resources.files("sb3_convection") / "pretrained" / "models"))


def list() -> builtins.list[str]:  # shadows the builtin here on purpose: the name users look for
    """The names of the shipped controllers."""
    return sorted(path.stem for path in models_folder().glob("*.json"))


def card(name: str) -> dict[str, Any]:
    """The model card of ``name``."""
    path = models_folder() / f"{name}.json"
    if not path.is_file():
        raise ValueError(f"no pretrained controller {name!r}; shipped: {list()}")
    return json.loads(path.read_text())


def load(name: str, env: VecEnv | None = None, device: str = "auto") -> BaseAlgorithm:
    """The shipped model ``name``, as its algorithm's ``load`` gives it.

    :param name: one of :func:`list`.
    :param env: an environment to attach (needed to continue training; not to ``predict``).
    :param device: torch device.
    """
    from sb3_convection.experiments.config import algorithm_class

    model_card = card(name)
    return algorithm_class(model_card["algo"]).load(models_folder() / f"{name}.zip", env=env, device=device)


def make_env(name: str, **env_kwargs: Any) -> Any:
    """The evaluation environment of ``name``: a Gymnasium env, or a one-flow multi-agent VecEnv.

    :param name: one of :func:`list`.
    :param env_kwargs: keywords over the card's (e.g. ``compile=False``).
    """
    from sb3_convection.experiments.env_factory import make_evaluation_env

    model_card = card(name)
    kwargs = {**model_card["evaluation_env_kwargs"], **env_kwargs}
    return make_evaluation_env(model_card["env"], kwargs, model_card["hyperparameters"].get("frame_stack"))


__all__ = ["card", "list", "load", "make_env", "models_folder"]
