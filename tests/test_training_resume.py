"""Training that loses nothing: checkpoints under a real SIGKILL, SIGINT, -i from a checkpoint or a model file."""

import os
import pickle
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch
from stable_baselines3 import TD3

from conftest import SMALL_ID

from sb3_convection.conv_td3 import ConvTD3
from sb3_convection.envs import make_convection_vec_env
from sb3_convection.experiments import checkpoints, training

ENV_NAME = "sb3_convection-RBCSmall-v0"
# td3 on 4 small uncompiled environments: 4 rows per step, episodes of 50 steps
QUICK = ["--algo", "td3", "--env", SMALL_ID, "--seed", "0", "--env-kwargs", "compile:False", "--eval-freq", "-1"]
QUICK += ["--num-threads", "1", "--verbose", "0", "-params", "learning_starts:40"]


def start_training(log_folder: Path, *extra: str) -> subprocess.Popen:
    command = [sys.executable, "-m", "sb3_convection.train", *QUICK, "-f", str(log_folder), *extra]
    environment = {**os.environ, "PYTHONPATH": str(Path(__file__).parents[1])}
    return subprocess.Popen(command, env=environment, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def wait_for(condition, process: subprocess.Popen, timeout: float = 240.0) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        if process.poll() is not None:
            pytest.fail(f"training ended early ({process.returncode}): {process.stdout.read()}")
        if time.monotonic() > deadline:
            process.kill()
            pytest.fail("training did not get there in time")
        time.sleep(0.2)


def checkpoint_steps(folder: Path) -> int:
    """The model's timesteps in the complete checkpoint at ``folder`` (0 when there is none yet)."""
    complete = checkpoints.checkpoint_folder(folder)
    return 0 if complete is None else TD3.load(complete / checkpoints.MODEL_FILE, device="cpu").num_timesteps


def load_with_buffer(model_file: Path, buffer_file: Path) -> TD3:
    model = TD3.load(model_file, device="cpu")
    model.load_replay_buffer(buffer_file)
    return model


def assert_nothing_lost(model: TD3) -> None:
    """Every step is in the buffer once and the noise schedule has counted every row's sample."""
    assert model.replay_buffer.size() * model.replay_buffer.n_envs == model.num_timesteps
    assert model.action_noise.noises[0].samples.value == model.num_timesteps


def test_a_run_killed_with_sigkill_resumes_from_its_last_checkpoint(tmp_path):
    run = tmp_path / "td3" / f"{ENV_NAME}_1"
    process = start_training(tmp_path, "-n", "4000", "--save-freq", "80")
    wait_for(lambda: checkpoint_steps(run / "checkpoint") >= 160, process)
    process.send_signal(signal.SIGKILL)
    process.wait()
    folder = checkpoints.checkpoint_folder(run / "checkpoint")
    saved = load_with_buffer(folder / checkpoints.MODEL_FILE, folder / checkpoints.BUFFER_FILE)
    assert saved.num_timesteps % 80 == 0 and saved.num_timesteps >= 160
    assert_nothing_lost(saved)  # model, buffer and noise schedule of one moment

    total = saved.num_timesteps + 40
    resumed_run = training.main(
        [*QUICK, "-f", str(tmp_path), "-n", str(total), "-i", str(run / "checkpoint"), "--save-replay-buffer"]
    )
    assert resumed_run == tmp_path / "td3" / f"{ENV_NAME}_2"
    resumed = load_with_buffer(resumed_run / f"{ENV_NAME}.zip", resumed_run / checkpoints.BUFFER_FILE)
    assert resumed.num_timesteps == total
    assert_nothing_lost(resumed)  # the checkpoint's steps and the new ones, once each


def test_sigint_saves_the_model_buffer_and_noise_and_exits_130(tmp_path):
    run = tmp_path / "td3" / f"{ENV_NAME}_1"
    process = start_training(tmp_path, "-n", "4000")
    monitor = run / "monitor.csv"
    wait_for(lambda: monitor.is_file() and len(monitor.read_text().splitlines()) > 2, process)  # an episode done
    process.send_signal(signal.SIGINT)
    output, _ = process.communicate(timeout=120)
    assert process.returncode == 130, output
    assert "interrupted at" in output and "Traceback" not in output
    folder = run / "checkpoint"
    saved = load_with_buffer(folder / checkpoints.MODEL_FILE, folder / checkpoints.BUFFER_FILE)
    assert saved.num_timesteps >= 200
    assert_nothing_lost(saved)
    assert TD3.load(run / f"{ENV_NAME}.zip", device="cpu").num_timesteps == saved.num_timesteps
    with open(folder / checkpoints.STATE_FILE, "rb") as file:
        assert set(pickle.load(file)["random"]) >= {"python", "numpy", "torch"}


def test_a_model_file_without_its_buffer_collects_learning_starts_rows_before_updating(tmp_path):
    # the recurrent ConvTD3 of the issue: a model saved past learning_starts, resumed without a buffer
    env = make_convection_vec_env(SMALL_ID, 2, seed=0, compile=False)
    model = ConvTD3("CnnGruPolicy", env, buffer_size=500, learning_starts=40, seed=0, device="cpu")
    model.learn(60)
    assert model._n_updates > 0
    model.save(tmp_path / "model.zip")
    loaded, counters = checkpoints.load_trained_agent(ConvTD3, tmp_path / "model.zip", env, device="cpu")
    assert counters == {} and loaded.replay_buffer.size() == 0
    # max(learning_starts = 40, one window of 16 steps of each of the 2 rows = 32) rows after the 60 done
    assert loaded.learning_starts == 60 + 40
    updates = loaded._n_updates
    loaded.learn(40, reset_num_timesteps=False)  # stops at 100 timesteps: still collecting, no update
    assert loaded._n_updates == updates and loaded.replay_buffer.size() * 2 == 40
    loaded.learn(10, reset_num_timesteps=False)
    assert loaded._n_updates > updates
    env.close()


def test_a_checkpoint_with_a_full_enough_buffer_keeps_learning_starts(tmp_path):
    env = make_convection_vec_env(SMALL_ID, 2, seed=0, compile=False)
    model = TD3("MlpPolicy", env, buffer_size=500, learning_starts=20, seed=0, device="cpu")
    model.learn(30)
    checkpoints.save_checkpoint(model, tmp_path / "checkpoint")
    loaded, _ = checkpoints.load_trained_agent(TD3, tmp_path / "checkpoint", env, device="cpu")
    assert loaded.learning_starts == 20 and loaded.replay_buffer.size() * 2 == 30
    with pytest.raises(checkpoints.CheckpointError, match="2 VecEnv rows, the environment has 4"):
        checkpoints.load_trained_agent(TD3, tmp_path / "checkpoint", make_convection_vec_env(SMALL_ID, 4, compile=False))
    env.close()


def test_the_zoo_route_continues_with_the_saved_noise_schedule_on_one_thread(tmp_path, monkeypatch):
    pytest.importorskip("rl_zoo3", reason="rl-zoo3 is the optional extra 'zoo'")
    monkeypatch.setattr(sys, "argv", list(sys.argv))  # the zoo's trainer reads sys.argv
    threads = torch.get_num_threads()
    torch.set_num_threads(2)
    # no -conf: the shipped td3.yml; no --num-threads: one
    argv = ["--zoo", "--algo", "td3", "--env", SMALL_ID, "--seed", "0", "-n", "80", "--env-kwargs", "compile:False"]
    argv += ["-f", str(tmp_path), "--eval-freq", "-1", "-params", "learning_starts:40", "--verbose", "0"]
    try:
        training.main(argv)
        assert torch.get_num_threads() == 1
        first = tmp_path / "td3" / f"{ENV_NAME}_1" / f"{ENV_NAME}.zip"
        training.main([*argv, "-i", str(first)])
    finally:
        torch.set_num_threads(threads)
    model = TD3.load(tmp_path / "td3" / f"{ENV_NAME}_2" / f"{ENV_NAME}.zip", device="cpu")
    # the step count and the noise schedule go on from the first run's (80 + 80), not from zero
    assert model.num_timesteps == 160 and model.action_noise.noises[0].samples.value == 160
