"""The demo job end to end, shortened."""

import json

from sb3_convection.experiments.demo import main


def test_demo_writes_its_figures_and_numbers(tmp_path):
    summary = main(["--actions", "2", "--output", str(tmp_path)])
    assert (tmp_path / "temperature.png").stat().st_size > 10_000
    assert (tmp_path / "nusselt.png").stat().st_size > 10_000
    saved = json.loads((tmp_path / "demo.json").read_text())
    assert saved["time"] == [0.0, 1.5, 3.0]
    assert abs(saved["nusselt_paper"][-1] - 2.486) < 3e-3  # uncontrolled 4-roll state, paper normalisation
    assert summary["nusselt_depth"][-1] == 2 * summary["nusselt_paper"][-1]
