"""The training and evaluation command lines, the zoo configs, and the registration with rl-zoo3."""

import json
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml
from stable_baselines3 import TD3
from torch import nn

from sb3_convection.common.action_losses import ActionPenalties
from sb3_convection.common.noise import DecayingNormalActionNoise
from sb3_convection.envs import make_convection_vec_env
from sb3_convection.experiments import evaluation, training

CONFIGS = Path(__file__).parents[1] / "zoo_configs"
SMALL = "sb3_convection/RBCSmall-v0"
ENV_IDS = ("sb3_convection/RBC-v0", SMALL)
RUN = "sb3_convection-RBCSmall-v0_1"
# short runs: uncompiled solver, 120 timesteps (30 steps of 4 environments), quiet
QUICK = ["--env", SMALL, "--seed", "0", "-n", "120", "--env-kwargs", "compile:False", "--num-threads", "1", "--verbose", "0"]


def train_small(algo: str, log_folder: Path, *extra: str) -> Path:
    argv = ["--algo", algo, "-c", str(CONFIGS / f"{algo}.yml"), "-f", str(log_folder), *QUICK, "--no-progress", *extra]
    return training.main(argv)


@pytest.fixture(scope="module")
def td3_run(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("logs")
    periodic = ["--eval-freq", "60", "--eval-episodes", "1", "--save-freq", "60", "-tb", str(folder / "tensorboard")]
    run = train_small("td3", folder, "-params", "learning_starts:40", *periodic)
    assert run == folder / "td3" / RUN
    return run


def test_train_writes_the_model_config_checkpoints_and_logs(td3_run):
    params = td3_run / "sb3_convection-RBCSmall-v0"
    config = yaml.safe_load((params / "config.yml").read_text())
    assert config["learning_starts"] == 40  # the -params override
    assert config["env_kwargs"] == {"compile": False}
    assert config["noise_type"] == "decaying-normal" and config["policy"] == "MlpPolicy"
    args = yaml.safe_load((params / "args.yml").read_text())
    assert (args["algo"], args["env"], args["seed"], args["n_timesteps"]) == ("td3", SMALL, 0, 120)
    assert "--algo td3" in (params / "command.txt").read_text()
    for name in ("rl_model_60_steps.zip", "rl_model_120_steps.zip", "best_model.zip", "evaluations.npz", "monitor.csv"):
        assert (td3_run / name).is_file(), name
    assert list((td3_run.parents[1] / "tensorboard" / "sb3_convection-RBCSmall-v0").glob("TD3_1/events.out.tfevents.*"))
    model = TD3.load(td3_run / "sb3_convection-RBCSmall-v0.zip")
    assert model.num_timesteps == 120
    assert model.learning_starts == 40 and model.batch_size == 64


def test_evaluate_writes_the_metrics_as_json(td3_run):
    result = evaluation.main(["--algo", "td3", "--env", SMALL, "-f", str(td3_run.parents[1])])
    saved = json.loads((td3_run / "sb3_convection-RBCSmall-v0.evaluation.json").read_text())
    assert saved == result
    assert saved["model"] == str(td3_run / "sb3_convection-RBCSmall-v0.zip")
    assert saved["env_kwargs"] == {"compile": False}  # read back from the run's config
    assert saved["n_episodes"] == 1 and saved["deterministic"]
    episode = saved["episodes"][0]
    assert episode["length"] == 50 and len(episode["nusselt"]) == 50 and not episode["diverged"]
    assert 0.5 < saved["mean_nusselt"] < 3.0  # between conduction and well above the uncontrolled 2.55
    assert saved["mean_nusselt_depth"] == pytest.approx(2 * saved["mean_nusselt"])
    assert saved["return"] == pytest.approx(sum(episode["rewards"]))


def test_evaluate_finds_checkpoints_and_writes_where_asked(td3_run, tmp_path):
    output = tmp_path / "checkpoint.json"
    argv = ["--algo", "td3", "--env", SMALL, "-f", str(td3_run.parents[1]), "--load-last-checkpoint", "-o", str(output)]
    evaluation.main(argv)
    assert json.loads(output.read_text())["model"] == str(td3_run / "rl_model_120_steps.zip")
    with pytest.raises(FileNotFoundError, match="rl_model_7_steps"):
        evaluation.find_model(td3_run.parents[1], "td3", SMALL, load_checkpoint=7)


def test_run_folders_are_numbered_after_the_largest(tmp_path):
    for name in ("sb3_convection-RBCSmall-v0_1", "sb3_convection-RBCSmall-v0_7", "sb3_convection-RBC-v0_9", "other_12"):
        (tmp_path / name).mkdir()
    assert training.latest_run_id(tmp_path, SMALL) == 7
    assert training.latest_run_id(tmp_path, "sb3_convection/RBC-v0") == 9
    assert training.latest_run_id(tmp_path / "missing", SMALL) == 0


@pytest.fixture(scope="module")
def conv_td3_run(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("logs")
    # 64 = sequence_length * n_envs, the fewest steps before a recurrent update
    return train_small("conv_td3", folder, "-params", "learning_starts:64", "--eval-freq", "-1")


def test_conv_td3_trains_and_evaluates(conv_td3_run):
    from sb3_convection.conv_td3 import ConvTD3

    model = ConvTD3.load(conv_td3_run / "sb3_convection-RBCSmall-v0.zip")
    assert model.policy_class.__name__ == "RecurrentTD3Policy" and model.num_timesteps == 120
    result = evaluation.main(["--algo", "conv_td3", "--env", SMALL, "-f", str(conv_td3_run.parents[1])])
    assert result["episodes"][0]["length"] == 50 and np.isfinite(result["mean_nusselt"])


def test_the_zoo_route_trains_the_same_conv_td3(conv_td3_run, tmp_path, monkeypatch):
    pytest.importorskip("rl_zoo3", reason="rl-zoo3 is the optional extra 'zoo'")
    from sb3_convection.conv_td3 import ConvTD3

    monkeypatch.setattr(sys, "argv", list(sys.argv))  # the zoo's trainer reads sys.argv
    zoo_argv = ["--algo", "conv_td3", "-conf", str(CONFIGS / "conv_td3.yml"), "-f", str(tmp_path), *QUICK]
    training.main(["--zoo", *zoo_argv, "-params", "learning_starts:64", "--eval-freq", "-1"])
    ours = ConvTD3.load(conv_td3_run / "sb3_convection-RBCSmall-v0.zip")
    zoo = ConvTD3.load(tmp_path / "conv_td3" / RUN / "sb3_convection-RBCSmall-v0.zip")
    assert zoo.num_timesteps == 120 and (tmp_path / "conv_td3" / RUN / "monitor.csv").is_file()  # our batched VecEnv
    assert isinstance(zoo.action_noise.noises[0], DecayingNormalActionNoise)  # not the zoo's plain normal noise
    for key, value in ours.policy.state_dict().items():
        assert torch.equal(value, zoo.policy.state_dict()[key]), key


def test_zoo_registration_adds_our_algorithms():
    pytest.importorskip("rl_zoo3", reason="rl-zoo3 is the optional extra 'zoo'")
    from rl_zoo3.utils import ALGOS
    from sb3_contrib import RecurrentPPO

    from sb3_convection.conv_td3 import ConvTD3

    training.register_zoo_algorithms()
    assert ALGOS["conv_td3"] is ConvTD3
    assert ALGOS["recurrent_ppo"] is RecurrentPPO
    assert ALGOS["td3"] is TD3  # the zoo's own entries are left alone


@pytest.mark.parametrize(
    ("algo", "change", "named"),
    [
        ("td3", {"learning_rat": 0.1}, "learning_rat"),
        ("td3", {"seed": 1}, "seed"),
        ("td3", {"policy": "CnnGruPolicy"}, "CnnGruPolicy"),
        ("td3", {"noise_type": "gaussian"}, "gaussian"),
        ("td3", {"noise_type": "normal"}, "noise_std_final"),
        ("ppo", {"noise_type": "normal", "noise_std": 0.1}, "noise_type"),
        ("conv_td3", {"sequence_len": 8}, "sequence_len"),
    ],
)
def test_bad_hyperparameters_are_rejected_by_name(tmp_path, algo, change, named):
    section = {**yaml.safe_load((CONFIGS / f"{algo}.yml").read_text())[SMALL], **change}
    config = tmp_path / "config.yml"
    config.write_text(yaml.safe_dump({SMALL: section}))
    with pytest.raises(ValueError, match=named):
        training.load_hyperparameters(algo, SMALL, config)


def test_the_command_line_rejects_an_unknown_key_before_creating_a_run(tmp_path):
    with pytest.raises(ValueError, match="learning_rat"):
        train_small("td3", tmp_path, "-params", "learning_rat:0.1")
    with pytest.raises(ValueError, match="no section 'CartPole-v1'"):
        training.load_hyperparameters("td3", "CartPole-v1", CONFIGS / "td3.yml")
    assert not (tmp_path / "td3").exists()


def test_an_unknown_environment_keyword_is_named(tmp_path):
    with pytest.raises(ValueError, match="n_segmnts"):
        train_small("td3", tmp_path, "--env-kwargs", "n_segmnts:5")


def test_schedules_and_python_strings_are_read_as_in_the_zoo():
    env = make_convection_vec_env(SMALL, 1, compile=False)
    section = {
        "policy": "MlpPolicy",
        "n_timesteps": 10,
        "learning_rate": "lin_1e-3",
        "policy_kwargs": "dict(net_arch=[8], activation_fn=nn.Tanh)",
        "train_freq": [1, "episode"],
    }
    kwargs = training.model_kwargs("td3", section, env)
    assert kwargs["learning_rate"](1.0) == pytest.approx(1e-3) and kwargs["learning_rate"](0.0) == 0.0
    assert kwargs["policy_kwargs"] == {"net_arch": [8], "activation_fn": nn.Tanh}
    assert kwargs["train_freq"] == (1, "episode")
    with pytest.raises(ValueError, match="learning_rate"):
        training.model_kwargs("td3", {**section, "learning_rate": "1e-3"}, env)  # YAML's bare 1e-3 is a string
    assert training.parse_value("lin_1e-3") == "lin_1e-3" and training.parse_value("[64, 64]") == [64, 64]


def config_sections() -> list[tuple[str, str]]:
    return [(path.stem, env_id) for path in sorted(CONFIGS.glob("*.yml")) for env_id in yaml.safe_load(path.read_text())]


def test_every_config_is_an_algorithm_with_both_environments():
    names = sorted(path.stem for path in CONFIGS.glob("*.yml"))
    assert names == ["conv_td3", "ppo", "recurrent_ppo", "sac", "td3"]
    for name in names:
        assert name in training.ALGORITHMS
        assert sorted(yaml.safe_load((CONFIGS / f"{name}.yml").read_text())) == sorted(ENV_IDS)


@pytest.mark.parametrize(("algo", "env_id"), config_sections())
def test_every_config_section_builds_its_model(algo, env_id):
    section = yaml.safe_load((CONFIGS / f"{algo}.yml").read_text())[env_id]
    tiny = {"buffer_size": 1000} if "buffer_size" in section else {}  # the replay buffer is the only large part
    hyperparams = training.load_hyperparameters(algo, env_id, CONFIGS / f"{algo}.yml", tiny)
    env = training.make_env(env_id, hyperparams.get("n_envs", 1), 0, {**hyperparams.get("env_kwargs", {}), "compile": False})
    model = training.build_model(algo, hyperparams, env, seed=0, device="cpu")
    assert isinstance(model, training.algorithm_class(algo))
    assert model.n_envs == hyperparams.get("n_envs", 1)
    for key in ("gamma", "batch_size", "tau", "n_steps", "n_epochs", "learning_starts", "max_grad_norm", "sequence_length"):
        if key in hyperparams:
            assert getattr(model, key) == hyperparams[key], key
    if algo == "conv_td3":
        coefs = [hyperparams[f"{name}_coef"] for name in ("zero_mean", "spatial_smoothness", "temporal_smoothness", "energy")]
        assert model.action_penalties == ActionPenalties(*coefs) and model.burn_in == hyperparams["burn_in"]
    if hyperparams.get("noise_type") == "decaying-normal":
        assert isinstance(model.action_noise, DecayingNormalActionNoise)
        steps_per_episode = 200 if env_id == "sb3_convection/RBC-v0" else 50
        assert model.action_noise.decay_steps == hyperparams["noise_decay_episodes"] * steps_per_episode
    env.close()


def test_the_conv_td3_config_holds_the_papers_hyperparameters():
    paper = yaml.safe_load((CONFIGS / "conv_td3.yml").read_text())["sb3_convection/RBC-v0"]
    table_1 = {"learning_rate": 1e-3, "tau": 0.005, "batch_size": 64, "gamma": 0.99, "max_grad_norm": 0.75}
    table_1 |= {"noise_type": "decaying-normal", "noise_std": 0.1, "noise_std_final": 0.01, "noise_decay_episodes": 100}
    table_2 = {"zero_mean_coef": 2.0, "spatial_smoothness_coef": 0.02, "temporal_smoothness_coef": 0.025, "energy_coef": 0.1}
    section_3 = {"n_timesteps": 350 * 200, "sequence_length": 16, "burn_in": 4, "policy": "CnnGruPolicy"}
    assert {key: paper[key] for key in {**table_1, **table_2, **section_3}} == {**table_1, **table_2, **section_3}
    kwargs = training.model_kwargs("conv_td3", paper, make_convection_vec_env(SMALL, 1, compile=False))
    assert kwargs["policy_kwargs"]["hidden_size"] == 64


def test_other_gymnasium_environments_train_on_sb3_vec_envs_but_are_not_evaluated():
    env = training.make_env("Pendulum-v1", 2, 0, {})
    assert type(env).__name__ == "DummyVecEnv" and training.episode_length(env) == 200
    assert training.episode_length(make_convection_vec_env(SMALL, 2, compile=False)) == 50
    with pytest.raises(ValueError, match="Pendulum-v1 is not a single-agent convection environment"):
        evaluation.main(["--algo", "td3", "--env", "Pendulum-v1"])
