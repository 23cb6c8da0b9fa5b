"""The study runner: study files, trials that resume to the uninterrupted result (killed for real through Ray),
the per-episode records and the report."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml
from stable_baselines3 import TD3

from conftest import SMALL_ID, SMALL_MARL_ID

from sb3_convection.envs import make_convection_vec_env
from sb3_convection.experiments import study as study_module
from sb3_convection.experiments.config import shipped_config
from sb3_convection.physics import RBCConfig, load_baseline, nusselt
from sb3_convection.experiments.checkpoints import CheckpointError, load_checkpoint, save_checkpoint
from sb3_convection.experiments.episodes import actuation_smoothness, late_mean, read_episodes
from sb3_convection.experiments.study import (
    Study,
    TrialSpec,
    describe_study,
    evaluate_controller_run,
    run_trial,
    trial_checkpoint,
    trial_folder,
)
from sb3_convection.experiments.study_report import first_crossing, rolling_mean, saturated_fraction, write_report

QUICK_ENV = {"episode_length": 4, "compile": False}
TD3_PARAMS = {"learning_starts": 8, "buffer_size": 500, "noise_decay_episodes": 2, "policy_kwargs": "dict(net_arch=[32, 32])"}


def write_study(path: Path, runs: list[dict], checkpoint_every: int = 4, evaluation_length: int = 6) -> Path:
    data = {"study": "tiny", "checkpoint_every": checkpoint_every, "evaluation": {"episode_length": evaluation_length}}
    path.write_text(yaml.safe_dump({**data, "runs": runs}))
    return path


def td3_run(episodes: int = 8, **changes) -> dict:
    run = {"name": "td3-mlp", "algo": "td3", "env": SMALL_ID, "params": dict(TD3_PARAMS), "env_kwargs": dict(QUICK_ENV)}
    return {**run, "seeds": [0], "episodes": episodes, **changes}


def records_without_clock(path: Path) -> list[dict]:
    return [{key: value for key, value in row.items() if key != "wall_time"} for row in read_episodes(path)]


def same_weights(first, second) -> bool:
    reference = second.policy.state_dict()
    return all(torch.equal(value, reference[key]) for key, value in first.policy.state_dict().items())


# --------------------------------------------------------------------------------------------------
# study files
@pytest.mark.parametrize(
    ("change", "named"),
    [
        ({"learning_rat": 0.1}, "learning_rat"),  # a run key
        ({"algo": "dqn"}, "dqn"),
        ({"seeds": []}, "seeds"),
        ({"episodes": 0}, "episodes"),
        ({"params": {"batch_sise": 8}}, "batch_sise"),  # a hyperparameter, checked against the config
        ({"controller": "pd"}, "either 'algo'"),
    ],
)
def test_bad_study_files_are_rejected_by_name(tmp_path, change, named):
    path = write_study(tmp_path / "study.yml", [td3_run(**change)])
    with pytest.raises(ValueError, match=named):
        Study.load(path)


def test_a_study_reads_its_runs_and_names_unknown_ones(tmp_path):
    runs = [td3_run(seeds=[0, 3]), {"name": "pd", "controller": "pd", "env": SMALL_ID, "env_kwargs": {"compile": False}}]
    study = Study.load(write_study(tmp_path / "study.yml", runs))
    assert [trial.key for trial in study.trials()] == ["td3-mlp/seed_0", "td3-mlp/seed_3"]  # controllers have none
    assert study.runs[1].controller == "pd" and study.runs[0].evaluation == {
        "episode_length": 6,
        "value_check": True,
        "env_kwargs": {},
    }
    assert Path(study.runs[0].config).name == "td3.yml"  # the shipped config by default
    with pytest.raises(ValueError, match="nope"):
        study.select(["nope"])
    assert TrialSpec.from_dict(study.trials()[1].to_dict()) == study.trials()[1]


@pytest.mark.parametrize("name", sorted(path.name for path in shipped_config("studies").glob("*.yml")))
def test_the_shipped_studies_load(name):
    study = Study.load(name)  # found among the shipped studies; every run's config section is validated
    assert study.trials()


# --------------------------------------------------------------------------------------------------
# records
def test_the_smoothness_measures_on_a_known_actuation():
    actions = np.array([[0.5, -0.5, 0.5, -0.5], [0.5, -0.5, 0.5, -0.5], [-0.5, 0.5, -0.5, 0.5]])
    measured = actuation_smoothness(actions)
    assert measured["spatial_roughness"] == pytest.approx(1.0)  # every neighbour differs by 1, the wrap too
    assert measured["temporal_jitter"] == pytest.approx(0.5)  # one of the two steps changes every segment by 1
    assert measured["a_rms"] == pytest.approx(0.5)
    assert late_mean(list(range(10))) == pytest.approx(8.5)  # the last 20 %: 8 and 9


def test_the_saturated_fraction_of_an_evaluation():
    actions = [[1.0, -0.995, 0.5], [0.0, 0.99, -1.0]]  # three of six beyond 0.99 in magnitude; 0.99 itself is not
    assert saturated_fraction({"actions": actions}) == pytest.approx(0.5)
    assert saturated_fraction({"actions": [[[0.2], [-1.0]]]}) == pytest.approx(0.5)  # multi-agent (N, 1) rows
    assert saturated_fraction({"nu_late": 2.0}) is None


def test_the_rolling_mean_and_the_first_crossing():
    assert np.allclose(rolling_mean(np.arange(1.0, 13.0), 10)[[0, 9, 11]], [1.0, 5.5, 7.5])
    episodes = [
        {"episode": i + 1, "nu_late": value, "wall_time": 360.0 * (i + 1)} for i, value in enumerate([2.5] * 5 + [1.5] * 15)
    ]
    assert first_crossing(episodes, 2.0) == (10, 1.0)  # the rolling mean reaches 2.0 at the tenth episode
    assert first_crossing(episodes, 1.0) is None


# --------------------------------------------------------------------------------------------------
# trials and their checkpoints
@pytest.mark.parametrize("value_check", [True, False])
def test_a_trial_writes_its_records_model_and_evaluation(tmp_path, value_check):
    study = Study.load(write_study(tmp_path / "study.yml", [td3_run(episodes=6, evaluation={"value_check": value_check})]))
    trial = study.trials()[0]
    evaluation = run_trial(trial, tmp_path / "out", study.checkpoint_every)
    # the critic's check is on by default and can be left out where its three episodes cost too much
    assert (evaluation["value_check"]["gamma"] == 0.99) if value_check else evaluation["value_check"] is None
    folder = trial_folder(tmp_path / "out", trial)
    rows = read_episodes(folder / "episodes.csv")
    assert len(rows) == 8  # 6 episodes rounded up to two rounds of the 4 environments
    assert [row["episode"] for row in rows] == list(range(1, 9)) and rows[-1]["env_steps"] == 32
    assert all(2.0 < row["nu_avg"] < 3.0 and 0 < row["a_rms"] <= 0.75 for row in rows)
    assert evaluation["length"] == 6 and np.asarray(evaluation["final_temperature"]).shape == (16, 24)
    assert json.loads((folder / "trial.json").read_text())["status"] == "finished"
    assert TD3.load(folder / "model.zip").num_timesteps == 32


class Interrupt(Exception):
    pass


@pytest.mark.parametrize(
    "run",
    [
        td3_run(episodes=12),
        {  # the recurrent path: GRU states carried through collection and windows from the stored states
            "name": "conv-td3-gru",
            "algo": "conv_td3",
            "env": SMALL_ID,
            "params": {
                "policy": "MlpGruPolicy",
                "policy_kwargs": "dict(hidden_size=8)",
                "learning_starts": 64,
                "batch_size": 4,
                "sequence_length": 4,
                "burn_in": 1,
                "buffer_size": 500,
                "noise_decay_episodes": 2,
            },
            "env_kwargs": {**QUICK_ENV, "episode_length": 5},
            "seeds": [1],
            "episodes": 16,
        },
        {  # the multi-agent VecEnv and the agent-block buffer
            "name": "maddpg",
            "algo": "maddpg",
            "env": SMALL_MARL_ID,
            "params": {"learning_starts": 40, "batch_size": 4, "buffer_size": 800, "noise_decay_episodes": 2},
            "env_kwargs": {**QUICK_ENV, "n_segments": 4},
            "seeds": [2],
            "episodes": 6,
        },
    ],
    ids=["td3", "conv_td3-gru", "maddpg"],
)
def test_a_trial_continued_from_its_checkpoint_repeats_the_uninterrupted_one(tmp_path, run):
    study = Study.load(write_study(tmp_path / "study.yml", [run], checkpoint_every=2))
    trial = study.trials()[0]
    whole, parts = tmp_path / "whole", tmp_path / "parts"
    run_trial(trial, whole, study.checkpoint_every)

    def stop_after_first_checkpoint(record, checkpoint):
        if checkpoint is not None:
            raise Interrupt

    with pytest.raises(Interrupt):
        run_trial(trial, parts, study.checkpoint_every, report=stop_after_first_checkpoint)
    run_trial(trial, parts, study.checkpoint_every, resume_from=trial_checkpoint(parts, trial))
    algorithm = study_module.ALGORITHMS[run["algo"]]
    first, second = (trial_folder(root, trial) for root in (whole, parts))
    module, name = algorithm.split(":")
    cls = getattr(__import__(module, fromlist=[name]), name)
    assert same_weights(cls.load(first / "model.zip"), cls.load(second / "model.zip"))
    assert records_without_clock(first / "episodes.csv") == records_without_clock(second / "episodes.csv")


def test_a_missing_or_corrupt_checkpoint_is_named(tmp_path):
    from sb3_convection.envs import make_convection_vec_env

    env = make_convection_vec_env(SMALL_ID, 1, compile=False, **{"episode_length": 4})
    with pytest.raises(CheckpointError, match="no complete checkpoint"):
        load_checkpoint(TD3, tmp_path / "none", env)
    model = TD3("MlpPolicy", env, buffer_size=100, policy_kwargs={"net_arch": [8]})
    folder = save_checkpoint(model, tmp_path / "checkpoint", {"episodes": 3})
    (folder / "model.zip").write_bytes(b"not a zip")
    with pytest.raises(CheckpointError, match="cannot be read"):
        load_checkpoint(TD3, folder, env)


def test_a_checkpoint_replaces_the_previous_one_whole(tmp_path):
    from sb3_convection.envs import make_convection_vec_env
    from sb3_convection.experiments.checkpoints import load_checkpoint_counters

    env = make_convection_vec_env(SMALL_ID, 1, compile=False, **{"episode_length": 4})
    model = TD3("MlpPolicy", env, buffer_size=100, policy_kwargs={"net_arch": [8]})
    save_checkpoint(model, tmp_path / "checkpoint", {"episodes": 1})
    save_checkpoint(model, tmp_path / "checkpoint", {"episodes": 2})
    assert sorted(path.name for path in tmp_path.iterdir()) == ["checkpoint"]  # no partial or previous folder left
    assert load_checkpoint_counters(tmp_path / "checkpoint") == {"episodes": 2}
    # a kill between the two renames leaves only the previous checkpoint, which is found
    (tmp_path / "checkpoint").rename(tmp_path / "checkpoint.previous")
    assert load_checkpoint_counters(tmp_path / "checkpoint") == {"episodes": 2}


# --------------------------------------------------------------------------------------------------
# the command line on Ray Tune, killed and resumed
def study_command(*args: str) -> list[str]:
    return [sys.executable, "-m", "sb3_convection.study", *args]


@pytest.mark.slow
def test_a_study_killed_before_ray_records_its_trials_resumes_them(tmp_path):
    # Ray keeps no copy of the Tuner's param_space: a resume from an experiment that holds no trial yet must
    # be given the study's grid, or Ray generates the trial from an empty config
    pytest.importorskip("ray", reason="ray[tune] is the optional extra 'study'")
    trial_run = td3_run(episodes=8, env_kwargs={**QUICK_ENV, "episode_length": 6})
    path = write_study(tmp_path / "study.yml", [trial_run], checkpoint_every=4)
    trial = Study.load(path).trials()[0]
    output = tmp_path / "killed"
    process = subprocess.Popen(
        study_command("run", str(path), "--output", str(output)),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    tuner_state = output / "ray" / "tiny" / "tuner.pkl"
    deadline = time.monotonic() + 120
    while not tuner_state.is_file() and process.poll() is None and time.monotonic() < deadline:
        time.sleep(0.01)
    os.killpg(process.pid, signal.SIGKILL)
    process.wait()
    assert tuner_state.is_file() and not (trial_folder(output, trial) / "episodes.csv").is_file()

    result = subprocess.run(
        study_command("run", str(path), "--output", str(output), "--resume"), capture_output=True, text=True, timeout=600
    )
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    assert len(read_episodes(trial_folder(output, trial) / "episodes.csv")) == 8
    assert (trial_folder(output, trial) / "evaluation.json").is_file()


def test_a_study_killed_with_sigkill_resumes_on_ray_to_the_uninterrupted_result(tmp_path, monkeypatch):
    pytest.importorskip("ray", reason="ray[tune] is the optional extra 'study'")
    # the trial starts from a state file named relative to the directory the study is run from
    monkeypatch.chdir(tmp_path)
    start = make_convection_vec_env(SMALL_ID, 1, compile=False)
    start.reset()
    start.batch.flow_state(0).save(tmp_path / "start.pt", start.config)
    runs = [
        td3_run(episodes=48, env_kwargs={**QUICK_ENV, "episode_length": 6, "baseline": "start.pt"}),
        {"name": "zero", "controller": "zero", "env": SMALL_ID, "env_kwargs": {"compile": False}},
    ]
    path = write_study(tmp_path / "study.yml", runs, checkpoint_every=8)
    study = Study.load(path)
    trial = study.trials()[0]
    run_trial(trial, tmp_path / "whole", study.checkpoint_every)

    output = tmp_path / "killed"
    environment = {**os.environ, "PYTHONUNBUFFERED": "1"}
    process = subprocess.Popen(
        study_command("run", str(path), "--output", str(output)),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        env=environment,
        start_new_session=True,
    )
    checkpoint = trial_checkpoint(output, trial) / "training_state.pkl"
    deadline = time.monotonic() + 240
    while not checkpoint.is_file() and process.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    os.killpg(process.pid, signal.SIGKILL)  # the driver, Ray and the trial's worker: a machine cut off
    process.wait()
    assert checkpoint.is_file() and not (trial_folder(output, trial) / "evaluation.json").is_file()

    result = subprocess.run(
        study_command("run", str(path), "--output", str(output), "--resume"),
        capture_output=True,
        text=True,
        env=environment,
        timeout=600,
    )
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    first, second = trial_folder(tmp_path / "whole", trial), trial_folder(output, trial)
    assert same_weights(TD3.load(first / "model.zip"), TD3.load(second / "model.zip"))
    assert records_without_clock(first / "episodes.csv") == records_without_clock(second / "episodes.csv")
    again = subprocess.run(
        study_command("run", str(path), "--output", str(output)), capture_output=True, text=True, env=environment, timeout=300
    )
    assert "0 trial(s) to run, 1 finished" in again.stdout  # finished trials are skipped

    summary = write_report(output)
    rows = {row["run"]: row for row in summary["rows"]}
    assert rows["td3-mlp"]["seeds"] == [0] and rows["td3-mlp"]["episodes"] == 48 and rows["td3-mlp"]["grid"] == "48x32"
    assert rows["zero"]["algo"] is None and rows["zero"]["eval_nu_late_median"] == pytest.approx(2.5464, abs=1e-3)
    assert rows["zero"]["salinity"] is None and "Salinity" not in (output / "summary.md").read_text()
    assert rows["zero"]["eval_saturated_median"] == 0.0 and 0.0 <= rows["td3-mlp"]["eval_saturated_median"] <= 1.0
    for key in (
        "eval_nu_late_median",
        "eval_nu_late_min",
        "eval_nu_late_max",
        "eval_nu_avg_median",
        "episodes_to_2_0_median",
        "episodes_to_1_9_median",
        "wall_hours_median",
        "env_steps",
        "policy",
    ):
        assert key in rows["td3-mlp"]
    assert {path.name for path in (output / "figures").iterdir()} == {
        "training_48x32.png",
        "evaluation_48x32.png",
        "actuation_48x32.png",
        "fields_48x32.png",
    }
    assert "td3-mlp" in (output / "summary.md").read_text()
    assert (output / ".gitignore").read_text().split() == ["ray/", "checkpoints/", "*.zip", "running.json", "*.partial"]


def test_the_report_of_a_double_diffusive_study_has_its_salinity_statistics(tmp_path):
    ddc = {"env": "sb3_convection/DDCSmall-v0", "env_kwargs": {"compile": False}}
    runs = [{"name": "zero", "controller": "zero", **ddc}, {"name": "pd", "controller": "pd", **ddc}]
    study = Study.load(write_study(tmp_path / "study.yml", runs, evaluation_length=10))
    describe_study(study, tmp_path / "out")
    evaluations = {run.name: evaluate_controller_run(run, tmp_path / "out") for run in study.runs}
    summary = write_report(tmp_path / "out")
    rows = {row["run"]: row for row in summary["rows"]}
    for name, evaluation in evaluations.items():
        salinity, statistics = rows[name]["salinity"], evaluation["salinity_statistics"]
        assert salinity["salinity_variance"] == statistics["mean"]["salinity_variance"]  # one trial: its own value
        assert salinity["nusselt"] == pytest.approx(np.mean(evaluation["nusselt"][1:]))  # the last 9 of 10 actions
        assert salinity["half_life_fit"] == statistics["half_life"]["exponential_fit"] > 0
    assert rows["pd"]["salinity"]["nusselt"] != rows["zero"]["salinity"]["nusselt"]
    text = (tmp_path / "out" / "summary.md").read_text()
    assert "| zero | " in text.split("Salinity:")[1] and "sigma_S^2" in text
    assert (tmp_path / "out" / "figures" / "salinity_32x128.png").is_file()


def test_a_controller_run_evaluates_on_one_thread_and_restores_the_drivers(tmp_path, monkeypatch):
    threads_seen = []
    monkeypatch.setattr(study_module, "evaluate_model", lambda *args: threads_seen.append(torch.get_num_threads()) or {})
    run = Study.load(write_study(tmp_path / "study.yml", [{"name": "zero", "controller": "zero", "env": SMALL_ID}])).runs[0]
    before = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        evaluate_controller_run(run, tmp_path / "out")
        assert threads_seen == [1] and torch.get_num_threads() == 2
    finally:
        torch.set_num_threads(before)


def test_the_evaluation_environment_takes_the_evaluations_keywords_over_the_trainings(tmp_path):
    two_rolls = str(Path(__file__).parents[1] / "benchmarks" / "results" / "states" / "two_rolls_48x32.pt")
    runs = [
        {"name": name, "controller": "zero", "env": SMALL_ID, "env_kwargs": {"compile": False, "baseline": two_rolls}, **extra}
        for name, extra in (("two", {}), ("four", {"evaluation": {"env_kwargs": {"baseline": None}}}))
    ]
    two, four = Study.load(write_study(tmp_path / "study.yml", runs)).runs
    assert two.evaluation_env_kwargs()["baseline"] == two_rolls and four.evaluation_env_kwargs()["baseline"] is None
    nu = {run.name: evaluate_controller_run(run, tmp_path / "out")["nu_avg"] for run in (two, four)}
    uncontrolled = nusselt(load_baseline(RBCConfig(nx=48, ny=32)), RBCConfig(nx=48, ny=32)).item()
    assert nu["four"] == pytest.approx(uncontrolled, rel=1e-3) and nu["two"] < uncontrolled - 0.3  # 2.10 against 2.55


# --------------------------------------------------------------------------------------------------
# the critic's values against the returns, and shipped controllers
def test_discounted_returns_follow_the_recursion():
    from sb3_convection.experiments.value_check import discounted_returns

    rewards = np.array([[1.0, 0.0], [1.0, 2.0], [1.0, 0.0]])
    assert np.allclose(discounted_returns(rewards, 0.5), [[1.75, 1.0], [1.5, 2.0], [1.0, 0.0]])


def test_the_value_check_compares_the_critic_with_the_rollout(tmp_path):
    from stable_baselines3 import SAC

    from sb3_convection.envs import make_convection_vec_env
    from sb3_convection.experiments.value_check import critic_value_check

    env = make_convection_vec_env(SMALL_ID, 1, compile=False, episode_length=4)
    model = TD3("MlpPolicy", env, buffer_size=100, policy_kwargs={"net_arch": [8]}, gamma=0.5, seed=0)
    check = critic_value_check(model, SMALL_ID, {"compile": False}, steps=3, tail=6)
    assert len(check["q"]) == len(check["returns"]) == 3 and check["tail_discount"] == pytest.approx(0.5**6)
    assert check["bias_mean"] == pytest.approx(np.mean(check["q"]) - np.mean(check["returns"]), abs=1e-4)
    # the same rollout by hand: the first step's value and its return over the 9 steps
    rollout = make_convection_vec_env(SMALL_ID, 1, compile=False, episode_length=9)
    observation, rewards = rollout.reset(), []
    action, _ = model.predict(observation, deterministic=True)
    with torch.no_grad():
        first_q = float(model.critic(torch.as_tensor(observation), torch.as_tensor(action))[0])
    for _ in range(9):
        action, _ = model.predict(observation, deterministic=True)
        observation, reward, _, _ = rollout.step(action)
        rewards.append(float(reward[0]))
    assert check["q"][0] == pytest.approx(first_q, abs=1e-5)
    assert check["returns"][0] == pytest.approx(sum(0.5**k * r for k, r in enumerate(rewards)), abs=1e-5)
    assert critic_value_check(SAC("MlpPolicy", env, buffer_size=100), SMALL_ID, {"compile": False}) is None  # soft values


def test_a_shipped_controller_loads_with_its_card_and_evaluates(tmp_path, monkeypatch):
    from sb3_convection import pretrained
    from sb3_convection.experiments.evaluation import main as evaluate_main
    from sb3_convection.experiments.study import ship

    study = Study.load(write_study(tmp_path / "study.yml", [td3_run(episodes=4, seeds=[0, 1])]))
    output = tmp_path / "out"
    for trial in study.trials():
        run_trial(trial, output, study.checkpoint_every)
    study_module._write_json(output / "study.json", {"study": "tiny", "runs": [study_module.asdict(study.runs[0])]})
    monkeypatch.setattr(pretrained, "models_folder", lambda: tmp_path / "models")
    with pytest.raises(ValueError, match="no trained run"):
        ship(output, "nope", "x", destination=tmp_path / "models")
    ship(output, "td3-mlp", "tiny-td3", destination=tmp_path / "models")
    card = pretrained.card("tiny-td3")
    evaluations = [json.loads((trial_folder(output, t) / "evaluation.json").read_text())["nu_late"] for t in study.trials()]
    assert card["seed"] == int(np.argmin(evaluations)) and card["evaluation"]["nu_late"] == min(evaluations)
    assert pretrained.list() == ["tiny-td3"] and card["algo"] == "td3" and card["evaluation_env_kwargs"]["episode_length"] == 6
    assert isinstance(pretrained.load("tiny-td3"), TD3)
    shipped = (tmp_path / "models" / "tiny-td3.zip").read_bytes()

    def copy_half_then_fail(source, destination):
        Path(destination).write_bytes(Path(source).read_bytes()[:100])
        raise OSError("disk full")

    with monkeypatch.context() as patch:  # shipping again, cut halfway, leaves the shipped controller whole
        patch.setattr(study_module.shutil, "copyfile", copy_half_then_fail)
        with pytest.raises(OSError, match="disk full"):
            ship(output, "td3-mlp", "tiny-td3", destination=tmp_path / "models")
    assert (tmp_path / "models" / "tiny-td3.zip").read_bytes() == shipped
    assert sorted(p.name for p in (tmp_path / "models").iterdir()) == ["tiny-td3.json", "tiny-td3.zip"]
    result = evaluate_main(["--pretrained", "tiny-td3", "-o", str(tmp_path / "eval.json")])
    assert result["mean_nusselt"] == pytest.approx(card["evaluation"]["nu_avg"], rel=1e-6)  # deterministic: the same episode
    with pytest.raises(ValueError, match="no pretrained controller"):
        pretrained.card("missing")


def test_the_plan_measures_each_runs_cost(tmp_path, capsys):
    from sb3_convection.experiments.study import plan

    study = Study.load(write_study(tmp_path / "study.yml", [td3_run(episodes=40, seeds=[0, 1])]))
    (cost,) = plan(study, learning_steps=3)
    assert cost.run == "td3-mlp" and cost.trials == 2 and cost.warmup_seconds_per_step > 0
    assert cost.learning_seconds_per_step > 0 and cost.cpu_hours == pytest.approx(2 * cost.trial_hours)
    # 40 episodes of 4 steps in 4 environments: 40 vector steps, 2 of them warm-up, and a 6-step evaluation
    expected = 2 * cost.warmup_seconds_per_step + 38 * cost.learning_seconds_per_step + 6 * cost.warmup_seconds_per_step
    assert cost.trial_hours * 3600 == pytest.approx(expected)
    assert "total:" in capsys.readouterr().out


def test_a_trial_folder_in_use_is_refused_and_a_stale_lock_taken_over(tmp_path):
    import socket

    from sb3_convection.experiments.study import trial_lock

    folder = tmp_path / "trial"
    folder.mkdir()
    with trial_lock(folder):  # this process holds it: a second holder is refused, naming the process
        with pytest.raises(RuntimeError, match=f"process {os.getpid()}"):
            with trial_lock(folder):
                pass
    assert not (folder / "running.json").exists()
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    (folder / "running.json").write_text(json.dumps({"host": socket.gethostname(), "pid": int(dead.stdout)}))
    with trial_lock(folder):  # a process that is gone: its lock is taken over
        assert json.loads((folder / "running.json").read_text())["pid"] == os.getpid()
    (folder / "running.json").write_text(json.dumps({"host": "another-node", "pid": 1}))
    with pytest.raises(RuntimeError, match="another-node"):
        with trial_lock(folder):
            pass
