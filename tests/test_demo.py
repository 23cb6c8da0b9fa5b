"""The demo job end to end, shortened."""

import json
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

from sb3_convection.conv_td3 import ConvTD3
from sb3_convection.envs import RBCEnv, evaluate_controller
from sb3_convection.experiments.demo import ENV_ID, main
from sb3_convection.experiments.plots import read_monitor
from sb3_convection.experiments.training import env_folder_name


def test_demo_trains_evaluates_and_reports(tmp_path):
    summary = main(["--quick", "--timesteps", "64", "--output", str(tmp_path)])
    for name in ("nusselt.png", "learning_curve.png", "temperature.png"):
        assert (tmp_path / name).stat().st_size > 10_000
    saved = json.loads((tmp_path / "report.json").read_text())
    assert saved == json.loads(json.dumps(summary))  # the report holds what the job returns
    controllers = saved["controllers"]
    assert set(controllers) == {"uncontrolled", "PD controller", "ConvTD3"}
    assert abs(controllers["uncontrolled"]["mean_nusselt"] - 2.5464) < 1e-3  # the 48x32 steady state
    assert controllers["PD controller"]["mean_nusselt"] < controllers["uncontrolled"]["mean_nusselt"]
    for row in controllers.values():
        assert row["change_vs_uncontrolled"] == pytest.approx(
            row["mean_nusselt"] / controllers["uncontrolled"]["mean_nusselt"] - 1, abs=1e-12
        )
    # the run it trained: 64 transitions in episodes of 8 (the quick settings), with updates of the networks
    run = Path(saved["run"])
    assert run.parent == tmp_path / "logs" / "conv_td3"
    model = ConvTD3.load(run / f"{env_folder_name(ENV_ID)}.zip", device="cpu")
    assert model.num_timesteps == 64 and model._n_updates > 0
    returns, lengths = read_monitor(run / "monitor.csv")
    assert lengths.tolist() == [8] * 8 and np.all(np.isfinite(returns))
    # the ConvTD3 row is that model's evaluation episode: run again, it gives the same numbers
    env = RBCEnv(**{**gym.spec(ENV_ID).kwargs, **saved["env_kwargs"]})
    again = evaluate_controller(env, model, n_episodes=1, seed=0)
    for key in ("mean_nusselt", "final_nusselt", "mean_nusselt_depth", "return"):
        assert controllers["ConvTD3"][key] == pytest.approx(again[key], rel=1e-9), key
    report = (tmp_path / "report.md").read_text()
    assert report.startswith(f"# Demo: ConvTD3 on {ENV_ID}")
    for name, row in controllers.items():
        assert f"| {name} | {row['mean_nusselt']:.4f} | {row['final_nusselt']:.4f} |" in report
