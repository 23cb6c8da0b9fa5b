"""Every controller shipped with the package loads and evaluates to the Nu its model card records."""

import pytest

from sb3_convection import pretrained
from sb3_convection.envs import evaluate_controller
from sb3_convection.envs.controllers import evaluate_multi_agent
from sb3_convection.experiments.env_factory import MULTI_AGENT_ENVS
from sb3_convection.experiments.episodes import late_mean


@pytest.mark.parametrize("name", pretrained.list())
def test_a_shipped_controller_evaluates_to_its_cards_nusselt_number(name):
    card = pretrained.card(name)
    model = pretrained.load(name, device="cpu")
    env = pretrained.make_env(name)  # compiled, as the card's evaluation was (and a third of the eager time)
    evaluate = evaluate_multi_agent if card["env"] in MULTI_AGENT_ENVS else evaluate_controller
    episode = evaluate(env, model, n_episodes=1, seed=0)["episodes"][0]
    assert episode["length"] == card["evaluation_env_kwargs"]["episode_length"]
    assert episode["mean_nusselt"] == pytest.approx(card["evaluation"]["nu_avg"], abs=2e-3)
    assert late_mean(episode["nusselt"]) == pytest.approx(card["evaluation"]["nu_late"], abs=2e-3)
    assert {"study", "run", "seed", "episodes", "hyperparameters", "commit"} <= set(card)
