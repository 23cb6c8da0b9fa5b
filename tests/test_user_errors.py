"""A user's first day: readable errors for mistakes, checked values, the run folder, help, imports and files."""

import json
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import yaml
from conftest import SMALL_ID, SMALL_MARL_ID, user_error
from stable_baselines3 import TD3

from sb3_convection.conv_td3 import ConvTD3
from sb3_convection.envs import make_convection_vec_env
from sb3_convection.envs.task import ConvectionTask
from sb3_convection.experiments import config, env_factory, evaluation, training

ROOT = Path(__file__).parents[1]
ENV_NAME = "sb3_convection-RBCSmall-v0"
QUICK = ["--algo", "td3", "--env", SMALL_ID, "--seed", "0", "-n", "8", "--env-kwargs", "compile:False", "--verbose", "0"]


@pytest.mark.parametrize(
    ("extra", "named"),
    [
        (["-params", "batch_size:sixty-four"], ["batch_size", "'sixty-four'", "an integer"]),
        (["-params", "gamma:[0.99]"], ["gamma", "[0.99]", "a number"]),
        (["-params", "buffer_size:5000.5"], ["buffer_size", "5000.5", "an integer"]),
        (["-params", "gamma:1.5"], ["gamma", "1.5", "in [0, 1]"]),
        (["-params", "policy:CnnGruPolicy"], ["CnnGruPolicy", "aliases"]),
        (["--env-kwargs", "compile:False", "nx:'48'"], ["nx", "'48'", "an integer"]),
        (["--env-kwargs", "compile:False", "n_segments:2.5"], ["n_segments", "2.5", "an integer"]),
        (["--env-kwargs", "compile:'False'"], ["compile", "'False'", "true or false"]),
        (["--env-kwargs", "compile:False", "n_segments:100"], ["n_segments=100", "24 observation columns"]),
        (["--env", "sb3_convection/RBCSmal-v0"], ["RBCSmal"]),
        (["-c", "no_such.yml"], ["no_such.yml"]),
        (["-i", "no_such_checkpoint"], ["no_such_checkpoint"]),
    ],
)
def test_a_mistake_on_the_training_command_line_is_one_line_and_leaves_no_run(tmp_path, capsys, extra, named):
    message = user_error(capsys, training.main, [*QUICK, "-f", str(tmp_path), *extra])
    for part in named:
        assert part in message, message
    assert not (tmp_path / "td3").exists() or not list((tmp_path / "td3").iterdir())


def test_a_start_that_fails_after_the_environment_is_built_removes_its_run_folder(tmp_path, capsys):
    # a replay buffer of 10^12 rows fits no memory: refused before it is allocated, once the env exists
    message = user_error(capsys, training.main, [*QUICK, "-f", str(tmp_path), "-params", "buffer_size:1000000000000"])
    assert "buffer_size=1000000000000" in message and "GB" in message
    assert not list((tmp_path / "td3").iterdir())


def test_the_replay_buffer_size_counts_observations_twice():
    env = make_convection_vec_env(SMALL_ID, 1, compile=False)  # 4 x 16 x 24 float32 observations, 10 actions
    expected = 100 * (2 * 4 * 16 * 24 * 4 + 10 * 4 + 12)
    assert config.replay_buffer_bytes("td3", {"buffer_size": 100}, env) == expected
    assert config.replay_buffer_bytes("ppo", {}, env) == 0
    env.close()


def test_convection_task_fields_are_checked_for_type_and_range():
    for kwargs, named in [
        ({"nx": "48"}, "nx must be an integer, got '48'"),
        ({"compile": "False"}, "compile must be true or false"),
        ({"cfl": "0.5"}, "cfl must be a number or None"),
        ({"ra": -1.0}, "ra must be a positive"),
        ({"nx": 48, "ny": 32, "n_segments": 25}, "n_segments=25"),
        ({"amplitude_cap": 0.0}, "amplitude_cap"),
    ]:
        with pytest.raises(ValueError, match=named):
            ConvectionTask(**kwargs)
    ConvectionTask(nx=48, ny=32, n_segments=24, ra=2e4, cfl=None)  # one observation column per segment is enough


def test_complex_and_non_numeric_actions_are_refused_like_nan():
    env = gym.make(SMALL_ID, compile=False)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="actions must be real"):
        env.step(np.full(10, 0.1 + 0.2j))
    with pytest.raises(ValueError, match="actions must be numbers"):
        env.step(np.array(["a"] * 10))
    with pytest.raises(ValueError, match="finite"):
        env.step(np.full(10, np.nan))
    env.close()


def test_whole_floats_pass_for_integers_and_become_ints():
    section = {"policy": "MlpPolicy", "n_timesteps": 1e4, "buffer_size": 5000.0, "learning_starts": 100}
    converted = config.constructor_arguments("td3", section)
    assert converted["buffer_size"] == 5000 and isinstance(converted["buffer_size"], int)
    assert converted["n_timesteps"] == 10_000 and isinstance(converted["n_timesteps"], int)
    with pytest.raises(ValueError, match=r"burn_in .* must be smaller than sequence_length"):
        config.constructor_arguments("conv_td3", {"policy": "CnnGruPolicy", "n_timesteps": 10, "burn_in": 16})


def make_run(folder: Path, run_id: int, model: TD3 | None, frame_stack: int | None = None) -> Path:
    run = folder / "td3" / f"{ENV_NAME}_{run_id}"
    (run / ENV_NAME).mkdir(parents=True)
    section = {"env_kwargs": {"compile": False, "episode_length": 5}}
    if frame_stack is not None:
        section["frame_stack"] = frame_stack
    (run / ENV_NAME / "config.yml").write_text(yaml.safe_dump(section))
    if model is not None:
        model.save(run / ENV_NAME)
    return run


def test_evaluate_takes_the_latest_run_with_a_model_and_stacks_frames(tmp_path):
    # run 1 trained on 2 stacked frames; run 2 failed to start and has no model
    env = env_factory.make_env(SMALL_ID, 1, 0, {"compile": False}, frame_stack=2)
    assert env.observation_space.shape == (8, 16, 24)
    run = make_run(tmp_path, 1, TD3("MlpPolicy", env, buffer_size=10, seed=0, device="cpu"), frame_stack=2)
    make_run(tmp_path, 2, None)
    assert evaluation.find_model(tmp_path, "td3", SMALL_ID) == run / f"{ENV_NAME}.zip"
    result = evaluation.main(["--algo", "td3", "--env", SMALL_ID, "-f", str(tmp_path)])
    assert result["model"] == str(run / f"{ENV_NAME}.zip") and result["episodes"][0]["length"] == 5
    env.close()


def test_evaluate_refuses_another_algorithms_model_and_stochastic_deterministic_actors(tmp_path, capsys):
    env = make_convection_vec_env(SMALL_ID, 1, compile=False)
    ConvTD3("MlpPolicy", env, buffer_size=10, seed=0, device="cpu").save(tmp_path / "conv_td3.zip")
    TD3("MlpPolicy", env, buffer_size=10, seed=0, device="cpu").save(tmp_path / "td3.zip")
    assert evaluation.saved_algorithm(tmp_path / "conv_td3.zip") == "conv_td3"  # the policy class is TD3's
    assert evaluation.saved_algorithm(tmp_path / "td3.zip") == "td3"
    message = user_error(
        capsys, evaluation.main, ["--algo", "td3", "--env", SMALL_ID, "--model", str(tmp_path / "conv_td3.zip")]
    )
    assert "saved by conv_td3" in message and "--algo conv_td3" in message
    for algo in ("td3", "conv_td3", "maddpg"):
        message = user_error(capsys, evaluation.main, ["--algo", algo, "--model", str(tmp_path / "td3.zip"), "--stochastic"])
        assert "deterministic" in message
    message = user_error(capsys, evaluation.main, ["--algo", "td3", "--env", SMALL_ID, "-f", str(tmp_path / "none")])
    assert "no run of td3" in message
    env.close()


def test_the_monitor_header_names_the_environment(tmp_path):
    for env_id in (SMALL_ID, SMALL_MARL_ID):
        env = env_factory.make_env(env_id, 1, 0, {"compile": False}, monitor_dir=tmp_path)
        env.close()
        assert json.loads((tmp_path / "monitor.csv").read_text().splitlines()[0][1:])["env_id"] == env_id


def test_off_policy_logs_are_dumped_once_per_round_of_episodes():
    # SB3 dumps when its episode count is a multiple of log_interval, once per row whose episode ends; the
    # rows of a batch end together, so a multiple of their number gives one dump per step at most
    env = make_convection_vec_env(SMALL_ID, 4, compile=False)
    td3 = TD3("MlpPolicy", env, buffer_size=10, device="cpu")
    assert training.log_interval(td3, env, -1) == 16 and training.log_interval(td3, env, 1) == 4
    env.close()


def test_the_help_is_plain_text_and_explains_every_option(capsys):
    for parser in (training.build_parser(), evaluation.build_parser()):
        text = parser.format_help()
        assert "``" not in text and ":func:" not in text and ":mod:" not in text
        assert all(action.help for action in parser._actions), [a.dest for a in parser._actions if not a.help]
    assert (
        "python -m sb3_convection.train --algo conv_td3 --env sb3_convection/RBC-v0 \\\n"
        in training.build_parser().format_help()
    )
    assert training.build_parser().parse_args(["--algo", "td3"]).progress is False  # rl-zoo3's default
    assert training.build_parser().parse_args(["--algo", "td3", "-P"]).progress is True


def test_the_algorithms_import_from_the_package_and_the_license_ships():
    import sb3_convection
    from sb3_convection import MADDPG, ConvTD3

    assert ConvTD3.__name__ == "ConvTD3" and MADDPG.__name__ == "MADDPG"
    assert sb3_convection.conv_td3.CnnGruPolicy is ConvTD3.policy_aliases["CnnGruPolicy"]
    assert (ROOT / "LICENSE").read_text().startswith("MIT License")
    assert "license_files = LICENSE" in (ROOT / "setup.cfg").read_text()


def test_the_memory_available_is_psutils_figure_or_linuxs_without_it(monkeypatch):
    psutil = pytest.importorskip("psutil", reason="psutil is installed with the package")
    with_psutil = config.available_memory()
    assert with_psutil == pytest.approx(psutil.virtual_memory().available, rel=0.1)
    monkeypatch.setitem(sys.modules, "psutil", None)  # as where psutil is missing
    assert config.available_memory() == pytest.approx(with_psutil, rel=0.1)  # /proc/meminfo's MemAvailable
