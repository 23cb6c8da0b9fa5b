"""Hyperparameter search: the samplers in rl-zoo3's format, the native -optimize and a study shared by processes."""

import os
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from conftest import CONFIGS, SMALL_ID, SMALL_MARL_ID

optuna = pytest.importorskip("optuna", reason="Optuna is in the optional extra 'zoo'")

from sb3_convection.experiments import config, env_factory, hyperparams_opt  # noqa: E402

ENV_IDS = {"conv_td3": SMALL_ID, "recurrent_ppo": SMALL_ID, "maddpg": SMALL_MARL_ID}


@pytest.mark.parametrize("algo", sorted(hyperparams_opt.HYPERPARAMS_SAMPLER))
def test_each_sampler_gives_constructor_arguments_and_its_converter_the_same(algo):
    env_id = ENV_IDS[algo]
    section = yaml.safe_load((CONFIGS / f"{algo}.yml").read_text())[env_id]
    hyperparams = config.load_hyperparameters(
        algo, env_id, CONFIGS / f"{algo}.yml", {"buffer_size": 100} if "buffer_size" in section else {}
    )
    env = env_factory.make_env(env_id, 1, 0, {**hyperparams.get("env_kwargs", {}), "compile": False})
    trial = optuna.create_study().ask()
    sampled = hyperparams_opt.HYPERPARAMS_SAMPLER[algo](trial, env.action_space.shape[0], env.num_envs, {})
    assert sampled == hyperparams_opt.HYPERPARAMS_CONVERTER[algo](trial.params)
    config.constructor_arguments(algo, {**hyperparams, **sampled})  # every value in its type and range
    model = config.algorithm_class(algo)(env=env, **{**config.model_kwargs(algo, hyperparams, env), **sampled}, device="cpu")
    for key, value in sampled.items():
        if key.endswith("_coef") and key != "vf_coef" and key != "ent_coef":  # ConvTD3's and MADDPG's action losses
            assert getattr(model.action_penalties, key.removesuffix("_coef")) == value, key
        else:
            stored = getattr(model, key)
            assert (stored(1.0) if callable(stored) else stored) == value, key  # SB3 makes clip_range a schedule
    env.close()


def test_the_zoo_finds_the_samplers():
    pytest.importorskip("rl_zoo3", reason="rl-zoo3 is the optional extra 'zoo'")
    from rl_zoo3.hyperparams_opt import HYPERPARAMS_SAMPLER

    from sb3_convection.experiments import zoo

    zoo.register_zoo_algorithms()
    for algo in ("conv_td3", "maddpg", "recurrent_ppo"):
        assert HYPERPARAMS_SAMPLER[algo] is hyperparams_opt.HYPERPARAMS_SAMPLER[algo]


def test_two_processes_add_their_trials_to_one_shared_study(tmp_path):
    storage = f"sqlite:///{tmp_path / 'study.db'}"
    # ConvTD3 without its GRU, no update in 40 timesteps: each trial is collection and one 10-step evaluation
    command = [sys.executable, "-m", "sb3_convection.train", "--algo", "conv_td3", "--env", SMALL_ID, "-n", "40"]
    command += ["--env-kwargs", "compile:False", "episode_length:10", "-params", "policy:CnnPolicy", "policy_kwargs:None"]
    command += ["--eval-episodes", "1", "-f", str(tmp_path / "logs"), "-optimize", "--n-trials", "1"]
    command += ["--storage", storage, "--study-name", "shared", "--num-threads", "1"]
    environment = {**os.environ, "PYTHONPATH": str(Path(__file__).parents[1])}
    workers = [
        subprocess.Popen([*command, "--seed", str(seed)], env=environment, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
        for seed in (1, 2)
    ]
    for worker in workers:
        output, _ = worker.communicate(timeout=300)
        assert worker.returncode == 0, output.decode()
    study = optuna.load_study(study_name="shared", storage=storage)
    assert study.direction == optuna.study.StudyDirection.MINIMIZE  # the task minimises Nu
    trials = study.get_trials(states=[optuna.trial.TrialState.COMPLETE])
    assert len(trials) == 2 and all(0.5 < trial.value < 3.0 for trial in trials)  # mean Nu of the evaluation
    assert trials[0].params != trials[1].params
    assert (tmp_path / "logs" / "conv_td3" / "report_sb3_convection-RBCSmall-v0_shared.csv").is_file()


def test_optimize_refuses_an_algorithm_without_a_sampler_and_a_non_convection_env(tmp_path, capsys, monkeypatch):
    from sb3_convection.experiments import training

    monkeypatch.setitem(sys.modules, "rl_zoo3.hyperparams_opt", None)  # as without rl-zoo3
    argv = ["--algo", "td3", "--env", SMALL_ID, "-optimize", "--n-trials", "1", "-f", str(tmp_path)]
    with pytest.raises(SystemExit):
        training.main(argv)
    assert "no hyperparameter sampler for td3" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        training.main(["--algo", "conv_td3", "--env", "Pendulum-v1", "-optimize", "-c", "conv_td3.yml"])
    assert "error:" in capsys.readouterr().err
