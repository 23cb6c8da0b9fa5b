"""The rl-zoo3 route and the native trainer build the same observations, frame-stacked ones included."""

import sys
from pathlib import Path

import pytest
from conftest import CONFIGS, SMALL_ID
from stable_baselines3 import TD3

from sb3_convection.experiments import training

RUN = Path("td3") / "sb3_convection-RBCSmall-v0_1" / "sb3_convection-RBCSmall-v0.zip"


def test_both_routes_stack_frames_along_the_channels(tmp_path, monkeypatch):
    pytest.importorskip("rl_zoo3", reason="rl-zoo3 is the optional extra 'zoo'")
    monkeypatch.setattr(sys, "argv", list(sys.argv))  # the zoo's trainer reads sys.argv
    common = ["--algo", "td3", "-conf", str(CONFIGS / "td3.yml"), "--env", SMALL_ID, "--seed", "0", "-n", "16"]
    common += ["--env-kwargs", "compile:False", "--eval-freq", "-1", "-params", "frame_stack:4", "learning_starts:8"]
    training.main(["--zoo", *common, "-f", str(tmp_path / "zoo")])
    training.main([*common, "-f", str(tmp_path / "native"), "--no-progress", "--verbose", "0"])
    zoo, native = (TD3.load(tmp_path / route / RUN) for route in ("zoo", "native"))
    # 4 frames of the 4 x 16 x 24 observation, stacked as channels (along the width they would be 4 x 16 x 96)
    assert zoo.observation_space.shape == native.observation_space.shape == (16, 16, 24)
    assert (zoo._last_obs == native._last_obs).all()  # the same stacked observations after the same steps
