"""Every undocumented name of another library that the package relies on still exists in the installed one.

The names are listed once, in :mod:`sb3_convection.common.internals`; an upgrade that removes one fails
here, naming it.
"""

from __future__ import annotations

import importlib
import inspect
from typing import Any

import pytest
from stable_baselines3 import TD3

from sb3_convection.common.internals import rl_zoo3 as zoo_internals
from sb3_convection.common.internals import sb3 as sb3_internals
from sb3_convection.common.internals import supersuit as supersuit_internals


def resolve(where: str) -> Any:
    module_name, _, qualname = where.partition(":")
    target: Any = importlib.import_module(module_name)
    for part in filter(None, qualname.split(".")):
        target = getattr(target, part)
    return target


@pytest.fixture(scope="module")
def sb3_instances() -> dict[str, Any]:
    """An instance of each SB3 class whose instance attributes are listed, after one short learn."""
    model = TD3("MlpPolicy", "Pendulum-v1", learning_starts=8, buffer_size=64, batch_size=8, seed=0)
    model.learn(16)
    return {
        "stable_baselines3.td3:TD3": model,
        "stable_baselines3.td3.policies:TD3Policy": model.policy,
        "stable_baselines3.common.buffers:ReplayBuffer": model.replay_buffer,
        "stable_baselines3.common.vec_env:DummyVecEnv": model.get_env(),
    }


def listed(module: Any) -> list[tuple[str, str]]:
    return [(where, name) for where, names in module.PRIVATE_NAMES.items() for name in names]


@pytest.mark.parametrize(("where", "name"), listed(sb3_internals))
def test_sb3_names_exist(sb3_instances: dict[str, Any], where: str, name: str) -> None:
    instance = sb3_instances[where]
    assert isinstance(instance, resolve(where))
    assert hasattr(instance, name), f"stable-baselines3 no longer has {where}.{name}"


@pytest.mark.parametrize(("where", "name"), listed(supersuit_internals) + listed(zoo_internals))
def test_supersuit_and_zoo_names_exist(where: str, name: str) -> None:
    owner = resolve(where)
    # instance attributes are set in __init__; methods, classes and tables are attributes of the owner
    in_init = inspect.isclass(owner) and f"self.{name} =" in inspect.getsource(owner.__init__)
    assert hasattr(owner, name) or in_init, f"{where}.{name} no longer exists"


@pytest.mark.parametrize("name", zoo_internals.MANAGER_ATTRIBUTES)
def test_zoo_manager_attributes_are_set(name: str) -> None:
    from rl_zoo3.exp_manager import ExperimentManager

    source = inspect.getsource(ExperimentManager)
    assert f"self.{name} =" in source or f"self.{name}," in source, f"rl-zoo3's ExperimentManager no longer sets {name}"


def test_setup_learn_resets_env_follows_sb3(sb3_instances: dict[str, Any]) -> None:
    """The condition :func:`setup_learn_resets_env` re-derives is the one SB3's ``_setup_learn`` applies."""
    model = sb3_instances["stable_baselines3.td3:TD3"]
    for reset_num_timesteps in (False, True):
        observations = model._last_obs
        expected = sb3_internals.setup_learn_resets_env(model, reset_num_timesteps)
        model._setup_learn(16, reset_num_timesteps=reset_num_timesteps)
        assert (model._last_obs is not observations) == expected
    model._last_obs = None
    assert sb3_internals.setup_learn_resets_env(model, False)
    model._setup_learn(16, reset_num_timesteps=False)
    assert model._last_obs is not None


def test_run_train_restores_argv_and_manager(monkeypatch: pytest.MonkeyPatch) -> None:
    import sys

    import rl_zoo3.train

    manager, argv = rl_zoo3.train.ExperimentManager, list(sys.argv)
    seen: dict[str, Any] = {}

    def fake_train() -> None:
        seen.update(argv=list(sys.argv), manager=rl_zoo3.train.ExperimentManager)
        raise RuntimeError("stop")

    monkeypatch.setattr(rl_zoo3.train, "train", fake_train)
    with pytest.raises(RuntimeError, match="stop"):
        zoo_internals.run_train(["--algo", "td3"], dict)
    assert seen == {"argv": ["rl_zoo3.train", "--algo", "td3"], "manager": dict}
    assert rl_zoo3.train.ExperimentManager is manager and sys.argv == argv
