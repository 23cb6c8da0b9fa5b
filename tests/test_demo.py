"""The demo job end to end, shortened."""

import json

from sb3_convection.experiments.demo import main


def test_demo_trains_evaluates_and_reports(tmp_path):
    summary = main(["--quick", "--timesteps", "64", "--output", str(tmp_path)])
    for name in ("nusselt.png", "learning_curve.png", "temperature.png"):
        assert (tmp_path / name).stat().st_size > 10_000
    saved = json.loads((tmp_path / "report.json").read_text())
    assert set(saved["controllers"]) == {"uncontrolled", "PD controller", "ConvTD3"}
    assert abs(saved["controllers"]["uncontrolled"]["mean_nusselt"] - 2.5464) < 1e-3  # the 48x32 steady state
    assert saved["controllers"]["uncontrolled"]["change_vs_uncontrolled"] == 0.0
    assert saved["controllers"]["PD controller"]["mean_nusselt"] < saved["controllers"]["uncontrolled"]["mean_nusselt"]
    assert summary["timesteps"] == 64 and (tmp_path / "report.md").read_text().startswith("# Demo")
    assert list((tmp_path / "logs" / "conv_td3").glob("*/monitor.csv"))
