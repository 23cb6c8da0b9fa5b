"""The training and evaluation command lines, the zoo configs, and the registration with rl-zoo3."""

import json
import re
import shlex
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml
from conftest import CONFIGS, SMALL_ID, SMALL_MARL_ID, user_error
from stable_baselines3 import TD3
from torch import nn

from sb3_convection.common.action_losses import ActionPenalties
from sb3_convection.common.noise import DecayingNormalActionNoise
from sb3_convection.envs import make_convection_vec_env, make_marl_vec_env
from sb3_convection.envs.controllers import evaluate_multi_agent
from sb3_convection.experiments import config, env_factory, evaluation, training, zoo

ENV_IDS = ("sb3_convection/RBC-v0", SMALL_ID)
MARL = "sb3_convection/RBCMarl-v0"
MARL_RUN = "sb3_convection-RBCMarlSmall-v0_1"
RUN = "sb3_convection-RBCSmall-v0_1"
# short runs: uncompiled solver, 120 timesteps (30 steps of 4 environments), quiet
QUICK = ["--env", SMALL_ID, "--seed", "0", "-n", "120", "--env-kwargs", "compile:False"]
QUICK += ["--num-threads", "1", "--verbose", "0"]


def small_env_id(algo: str) -> str:
    return SMALL_MARL_ID if algo == "maddpg" else SMALL_ID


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
    saved = yaml.safe_load((params / "config.yml").read_text())
    assert saved["learning_starts"] == 40  # the -params override
    assert saved["env_kwargs"] == {"compile": False}
    assert saved["noise_type"] == "decaying-normal" and saved["policy"] == "MlpPolicy"
    args = yaml.safe_load((params / "args.yml").read_text())
    assert (args["algo"], args["env"], args["seed"], args["n_timesteps"]) == ("td3", SMALL_ID, 0, 120)
    assert "--algo td3" in (params / "command.txt").read_text()
    for name in ("rl_model_60_steps.zip", "rl_model_120_steps.zip", "best_model.zip", "evaluations.npz", "monitor.csv"):
        assert (td3_run / name).is_file(), name
    assert list((td3_run.parents[1] / "tensorboard" / "sb3_convection-RBCSmall-v0").glob("TD3_1/events.out.tfevents.*"))
    model = TD3.load(td3_run / "sb3_convection-RBCSmall-v0.zip")
    assert model.num_timesteps == 120
    assert model.learning_starts == 40 and model.batch_size == 64


def test_evaluate_writes_the_metrics_as_json(td3_run):
    result = evaluation.main(["--algo", "td3", "--env", SMALL_ID, "-f", str(td3_run.parents[1])])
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
    argv = ["--algo", "td3", "--env", SMALL_ID, "-f", str(td3_run.parents[1]), "--load-last-checkpoint", "-o", str(output)]
    evaluation.main(argv)
    assert json.loads(output.read_text())["model"] == str(td3_run / "rl_model_120_steps.zip")
    with pytest.raises(FileNotFoundError, match="rl_model_7_steps"):
        evaluation.find_model(td3_run.parents[1], "td3", SMALL_ID, load_checkpoint=7)


def test_run_folders_are_numbered_after_the_largest(tmp_path):
    for name in ("sb3_convection-RBCSmall-v0_1", "sb3_convection-RBCSmall-v0_7", "sb3_convection-RBC-v0_9", "other_12"):
        (tmp_path / name).mkdir()
    assert training.latest_run_id(tmp_path, SMALL_ID) == 7
    assert training.latest_run_id(tmp_path, "sb3_convection/RBC-v0") == 9
    assert training.latest_run_id(tmp_path / "missing", SMALL_ID) == 0


@pytest.fixture(scope="module")
def conv_td3_run(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("logs")
    # 64 = sequence_length * n_envs, the fewest steps before a recurrent update
    return train_small("conv_td3", folder, "-params", "learning_starts:64", "--eval-freq", "-1")


def test_conv_td3_trains_and_evaluates(conv_td3_run):
    from sb3_convection.conv_td3 import ConvTD3

    model = ConvTD3.load(conv_td3_run / "sb3_convection-RBCSmall-v0.zip")
    assert model.policy_class.__name__ == "RecurrentTD3Policy" and model.num_timesteps == 120
    result = evaluation.main(["--algo", "conv_td3", "--env", SMALL_ID, "-f", str(conv_td3_run.parents[1])])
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
    from sb3_convection.maddpg import MADDPG

    zoo.register_zoo_algorithms()
    assert ALGOS["conv_td3"] is ConvTD3 and ALGOS["maddpg"] is MADDPG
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
        ("maddpg", {"frame_stak": 4}, "frame_stak"),
        ("maddpg", {"frame_stack": 0}, "frame_stack"),
        ("maddpg", {"policy": "MlpGruPolicy"}, "MlpGruPolicy"),
    ],
)
def test_bad_hyperparameters_are_rejected_by_name(tmp_path, algo, change, named):
    env_id = small_env_id(algo)
    section = {**yaml.safe_load((CONFIGS / f"{algo}.yml").read_text())[env_id], **change}
    config_file = tmp_path / "config.yml"
    config_file.write_text(yaml.safe_dump({env_id: section}))
    with pytest.raises(ValueError, match=named):
        config.load_hyperparameters(algo, env_id, config_file)


def test_the_command_line_rejects_an_unknown_key_before_creating_a_run(tmp_path, capsys):
    assert "learning_rat" in user_error(capsys, train_small, "td3", tmp_path, "-params", "learning_rat:0.1")
    with pytest.raises(ValueError, match="no section 'CartPole-v1'"):
        config.load_hyperparameters("td3", "CartPole-v1", CONFIGS / "td3.yml")
    assert not (tmp_path / "td3").exists()
    with pytest.raises(ValueError, match="learning_rat"):  # --debug: the exception itself, with its traceback
        train_small("td3", tmp_path, "-params", "learning_rat:0.1", "--debug")


def test_an_unknown_environment_keyword_is_named(tmp_path, capsys):
    assert "n_segmnts" in user_error(capsys, train_small, "td3", tmp_path, "--env-kwargs", "n_segmnts:5")


def test_schedules_and_python_strings_are_read_as_in_the_zoo():
    env = make_convection_vec_env(SMALL_ID, 1, compile=False)
    section = {
        "policy": "MlpPolicy",
        "n_timesteps": 10,
        "learning_rate": "lin_1e-3",
        "policy_kwargs": "dict(net_arch=[8], activation_fn=nn.Tanh)",
        "train_freq": [1, "episode"],
    }
    kwargs = config.model_kwargs("td3", section, env)
    assert kwargs["learning_rate"](1.0) == pytest.approx(1e-3) and kwargs["learning_rate"](0.0) == 0.0
    assert kwargs["policy_kwargs"] == {"net_arch": [8], "activation_fn": nn.Tanh}
    assert kwargs["train_freq"] == (1, "episode")
    with pytest.raises(ValueError, match="learning_rate"):
        config.model_kwargs("td3", {**section, "learning_rate": "1e-3"}, env)  # YAML's bare 1e-3 is a string
    assert config.parse_value("lin_1e-3") == "lin_1e-3" and config.parse_value("[64, 64]") == [64, 64]


def config_sections() -> list[tuple[str, str]]:
    return [(path.stem, env_id) for path in sorted(CONFIGS.glob("*.yml")) for env_id in yaml.safe_load(path.read_text())]


def test_every_config_is_an_algorithm_with_its_environments():
    names = sorted(path.stem for path in CONFIGS.glob("*.yml"))
    assert names == ["conv_td3", "maddpg", "ppo", "recurrent_ppo", "sac", "td3"]
    for name in names:
        assert name in config.ALGORITHMS
        env_ids = sorted(env_factory.MULTI_AGENT_ENVS) if name == "maddpg" else sorted(ENV_IDS)
        if name == "td3":  # stock TD3 is also the single-agent baseline of the double-diffusive task
            env_ids = sorted((*ENV_IDS, "sb3_convection/DDC-v0", "sb3_convection/DDCSmall-v0"))
        assert sorted(yaml.safe_load((CONFIGS / f"{name}.yml").read_text())) == env_ids


@pytest.mark.parametrize(("algo", "env_id"), config_sections())
def test_every_config_section_builds_its_model(algo, env_id):
    section = yaml.safe_load((CONFIGS / f"{algo}.yml").read_text())[env_id]
    tiny = {"buffer_size": 1000} if "buffer_size" in section else {}  # the replay buffer is the only large part
    hyperparams = config.load_hyperparameters(algo, env_id, CONFIGS / f"{algo}.yml", tiny)
    env = env_factory.make_env(
        env_id, hyperparams.get("n_envs", 1), 0, {**hyperparams.get("env_kwargs", {}), "compile": False}
    )
    model = config.build_model(algo, hyperparams, env, seed=0, device="cpu")
    assert isinstance(model, config.algorithm_class(algo))
    # one row per agent: the task's segments
    rows_per_env = env_factory.task_of(env_id, {}).n_segments if env_id in env_factory.MULTI_AGENT_ENVS else 1
    assert model.n_envs == hyperparams.get("n_envs", 1) * rows_per_env
    for key in ("gamma", "batch_size", "tau", "n_steps", "n_epochs", "learning_starts", "max_grad_norm", "sequence_length"):
        if key in hyperparams:
            assert getattr(model, key) == hyperparams[key], key
    if algo in ("conv_td3", "maddpg"):
        coefs = [hyperparams[f"{name}_coef"] for name in ("zero_mean", "spatial_smoothness", "temporal_smoothness", "energy")]
        assert model.action_penalties == ActionPenalties(*coefs) and model.burn_in == hyperparams["burn_in"]
    if hyperparams.get("noise_type") == "decaying-normal":
        assert isinstance(model.action_noise, DecayingNormalActionNoise)
        steps_per_episode = env_factory.task_of(env_id, hyperparams.get("env_kwargs", {})).episode_length
        # the noise counts samples of every row: a multi-agent flow's episode is N rows' episodes
        assert model.action_noise.decay_steps == hyperparams["noise_decay_episodes"] * steps_per_episode * rows_per_env
    env.close()


def test_the_conv_td3_config_holds_the_papers_hyperparameters():
    paper = yaml.safe_load((CONFIGS / "conv_td3.yml").read_text())["sb3_convection/RBC-v0"]
    table_1 = {"learning_rate": 1e-3, "tau": 0.005, "batch_size": 64, "gamma": 0.99, "max_grad_norm": 0.75}
    table_1 |= {"noise_type": "decaying-normal", "noise_std": 0.1, "noise_std_final": 0.01, "noise_decay_episodes": 100}
    table_2 = {"zero_mean_coef": 2.0, "spatial_smoothness_coef": 0.02, "temporal_smoothness_coef": 0.025, "energy_coef": 0.1}
    section_3 = {"n_timesteps": 350 * 200, "sequence_length": 16, "burn_in": 4, "policy": "CnnGruPolicy"}
    assert {key: paper[key] for key in {**table_1, **table_2, **section_3}} == {**table_1, **table_2, **section_3}
    kwargs = config.model_kwargs("conv_td3", paper, make_convection_vec_env(SMALL_ID, 1, compile=False))
    assert kwargs["policy_kwargs"]["hidden_size"] == 64


def test_other_gymnasium_environments_train_on_sb3_vec_envs_but_are_not_evaluated():
    env = env_factory.make_env("Pendulum-v1", 2, 0, {})
    assert type(env).__name__ == "DummyVecEnv" and env_factory.episode_length(env) == 200
    assert env_factory.episode_length(make_convection_vec_env(SMALL_ID, 2, compile=False)) == 50
    with pytest.raises(ValueError, match="Pendulum-v1 is not a convection environment"):
        evaluation.main(["--algo", "td3", "--env", "Pendulum-v1", "--debug"])


# the multi-agent runs: 200 timesteps (20 steps of one flow's 10 agent rows), episodes of 10 steps, quiet
MARL_QUICK = ["--seed", "0", "-n", "200", "--env-kwargs", "compile:False", "episode_length:10", "--verbose", "0"]
# two of the paper's variants; 160 = sequence_length * 10 rows, the fewest steps before a recurrent update
MADDPG_RUNS = {"stack 4": ["frame_stack:4", "learning_starts:100"], "GRU": ["policy:CnnGruPolicy", "learning_starts:160"]}


@pytest.fixture(scope="module", params=sorted(MADDPG_RUNS))
def maddpg_run(request, tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("logs")
    argv = ["--algo", "maddpg", "--env", SMALL_MARL_ID, *MARL_QUICK, "-f", str(folder), "--no-progress"]
    periodic = ["--eval-freq", "100", "--eval-episodes", "1", "--save-freq", "100"]
    run = training.main([*argv, *periodic, "-params", *MADDPG_RUNS[request.param]])
    assert run == folder / "maddpg" / MARL_RUN
    return run


def test_maddpg_trains_on_the_multi_agent_vec_env(maddpg_run):
    from sb3_convection.maddpg import MADDPG

    saved = yaml.safe_load((maddpg_run / "sb3_convection-RBCMarlSmall-v0" / "config.yml").read_text())
    assert saved["env_kwargs"] == {"compile": False, "episode_length": 10} and saved["batch_size"] == 32
    model = MADDPG.load(maddpg_run / "sb3_convection-RBCMarlSmall-v0.zip")
    assert model.num_timesteps == 200 and model.n_envs == 10 and model.n_agents == 10
    assert model.observation_space.shape == (16 if "frame_stack" in saved else 4, 16, 9)  # 9-column patches
    noise = model.action_noise.noises[0]  # SB3 vectorises the noise over the rows, sharing one counter
    assert noise.samples.value == 200 and noise.decay_steps == 30 * 10 * 10  # 30 episodes of 10 steps of 10 rows
    for name in ("rl_model_100_steps.zip", "rl_model_200_steps.zip", "best_model.zip", "monitor.csv"):
        assert (maddpg_run / name).is_file(), name
    # evaluations at 100 and 200 timesteps, each one flow episode counted once per agent
    evaluations = np.load(maddpg_run / "evaluations.npz")
    assert evaluations["timesteps"].tolist() == [100, 200] and evaluations["results"].shape == (2, 10)
    assert (evaluations["ep_lengths"] == 10).all()


def test_maddpg_evaluates_one_flow_with_every_agent(maddpg_run):
    result = evaluation.main(["--algo", "maddpg", "--env", SMALL_MARL_ID, "-f", str(maddpg_run.parents[1])])
    assert json.loads((maddpg_run / "sb3_convection-RBCMarlSmall-v0.evaluation.json").read_text()) == result
    assert result["env_kwargs"] == {"compile": False, "episode_length": 10}  # read back from the run's config
    episode = result["episodes"][0]
    assert episode["length"] == 10 and not episode["diverged"] and episode["final_rolls"] > 0
    rewards = np.array(episode["rewards"])
    assert rewards.shape == np.shape(episode["actions"]) == np.shape(episode["local_nusselt"]) == (10, 10)
    assert episode["agent_returns"] == pytest.approx(rewards.sum(axis=0).tolist())
    assert result["return"] == pytest.approx(np.mean(episode["agent_returns"]))
    assert 0.5 < result["mean_nusselt"] < 3.0
    assert result["mean_nusselt_depth"] == pytest.approx(2 * result["mean_nusselt"])


class CountingController:
    """Zero actions; the state counts the steps since the last episode start, one count per row."""

    def __init__(self) -> None:
        self.calls: list[tuple[np.ndarray | None, np.ndarray]] = []

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        self.calls.append((state, episode_start.copy()))
        steps = np.zeros(len(observation)) if state is None else np.where(episode_start, 0, state + 1)
        return np.zeros((len(observation), 1), dtype=np.float32), steps


def test_the_multi_agent_evaluation_carries_each_rows_state_and_runs_one_flow():
    venv = make_marl_vec_env(1, nx=48, ny=32, episode_length=3, compile=False, n_segments=5)
    controller = CountingController()
    metrics = evaluate_multi_agent(venv, controller, n_episodes=2, seed=0)
    assert [e["length"] for e in metrics["episodes"]] == [3, 3] and len(metrics["agent_returns"]) == 5
    starts = [start.tolist() for _, start in controller.calls]
    assert starts == [[True] * 5, [False] * 5, [False] * 5] * 2  # every row starts each episode afresh
    assert [None if state is None else state.tolist() for state, _ in controller.calls[:3]] == [None, [0] * 5, [1] * 5]
    with pytest.raises(ValueError, match="one flow"):
        evaluate_multi_agent(make_marl_vec_env(2, nx=48, ny=32, compile=False), controller)


def documented_maddpg_variants() -> dict[str, tuple[int, dict]]:
    """The header of maddpg.yml: variant -> (actor parameters, its -params as the command line reads them)."""
    header = r"^#   (\S.*?)\s+\(([\d,]+)\): (?:-params (.+)|the section as it is)$"
    parser = training.build_parser()
    variants = {}
    for name, count, params in re.findall(header, (CONFIGS / "maddpg.yml").read_text(), re.MULTILINE):
        overrides = parser.parse_args(["--algo", "maddpg", "-params", *shlex.split(params)]).hyperparams if params else {}
        variants[name] = (int(count.replace(",", "")), overrides)
    return variants


def test_the_documented_maddpg_variants_build_the_papers_actors():
    variants = documented_maddpg_variants()
    paper = {"no GRU": 54_609, "GRU": 79_569, "stack 4": 56_337, "wide": 81_537}
    assert {name: count for name, (count, _) in variants.items()} == paper
    for name, (count, overrides) in variants.items():
        hyperparams = config.load_hyperparameters("maddpg", MARL, CONFIGS / "maddpg.yml", {**overrides, "buffer_size": 1000})
        env = env_factory.make_env(MARL, 1, 0, {"compile": False}, frame_stack=hyperparams.get("frame_stack"))
        model = config.build_model("maddpg", hyperparams, env, seed=0, device="cpu")
        assert sum(p.numel() for p in model.actor.parameters()) == count, name
        assert model.recurrent == (name == "GRU"), name
        env.close()


def test_the_maddpg_config_holds_the_papers_hyperparameters():
    paper = yaml.safe_load((CONFIGS / "maddpg.yml").read_text())[MARL]
    table_1 = {"learning_rate": 1e-3, "tau": 0.005, "batch_size": 32, "gamma": 0.99, "max_grad_norm": 0.75}
    table_1 |= {"noise_type": "decaying-normal", "noise_std": 0.1, "noise_std_final": 0.01, "noise_decay_episodes": 100}
    table_2 = {"zero_mean_coef": 0.1, "spatial_smoothness_coef": 0.05, "temporal_smoothness_coef": 0.025, "energy_coef": 0.1}
    td3 = {"policy_delay": 2, "target_policy_noise": 0.2, "target_noise_clip": 0.5, "sequence_length": 16, "burn_in": 4}
    runs = {"n_timesteps": 350 * 200 * 10, "policy": "CnnPolicy"}  # 350 episodes of the flow's 10 agent rows
    expected = {**table_1, **table_2, **td3, **runs}
    assert {key: paper[key] for key in expected} == expected


def test_the_zoo_route_refuses_the_multi_agent_vec_env(capsys):
    argv = ["--zoo", "--algo", "maddpg", "--env", SMALL_MARL_ID, "-n", "10"]
    assert "rl-zoo3 cannot build" in user_error(capsys, training.main, argv)
