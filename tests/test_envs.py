import gymnasium as gym
import numpy as np
import pytest
import torch
from conftest import SMALL, SMALL_ID
from gymnasium.utils.env_checker import check_env as gymnasium_check_env
from stable_baselines3 import TD3
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import sb3_convection  # noqa: F401  (registers the environments)
from sb3_convection.envs import ConvectionVecEnv, RBCEnv, make_convection_vec_env, rbc_marl_v0
from sb3_convection.physics import FlowState, RBCConfig, load_baseline, nusselt


def small_env(**kwargs) -> RBCEnv:
    return RBCEnv(**{**SMALL, **kwargs})


def test_registered_env_has_the_paper_defaults():
    env = gym.make("sb3_convection/RBC-v0", compile=False)
    task = env.unwrapped.task
    assert (task.nx, task.ny, task.ra, task.pr, task.n_segments) == (96, 64, 1e4, 0.71, 10)
    assert (task.action_duration, task.episode_length, task.n_shift, task.reward_scale) == (1.5, 200, 2.67, 1.0)
    assert (task.objective, task.amplitude_cap, task.smoothing_fraction, task.action_scale) == ("minimise", 0.75, 0.1, 1.0)
    assert env.observation_space.shape == (4, 32, 48) and env.observation_space.dtype == np.float32
    assert env.action_space.shape == (10,) and env.action_space.low.min() == -1 and env.action_space.high.max() == 1


def test_every_parameter_is_a_keyword():
    env = gym.make("sb3_convection/RBCSmall-v0", compile=False, n_segments=5, previous_action_channel=False, ra=1e4)
    assert env.action_space.shape == (5,)
    assert env.observation_space.shape == (3, 16, 24)
    with pytest.raises(ValueError, match="n_segmentz"):
        gym.make("sb3_convection/RBC-v0", n_segmentz=5)
    cautious = gym.make("sb3_convection/RBCSmall-v0", compile=False, cfl=0.8, scheme="ab2cn")
    assert cautious.unwrapped._batch.solver.scheme.cfl == 0.8
    with pytest.raises(ValueError, match="cfl"):
        gym.make("sb3_convection/RBCSmall-v0", cfl=-1.0)


def test_checkers_pass():
    gymnasium_check_env(small_env(episode_length=5), skip_render_check=True)
    sb3_check_env(small_env(episode_length=5), warn=True)


def test_reset_starts_from_the_baseline_and_reports_its_info():
    env = small_env()
    observation, info = env.reset(seed=0)
    baseline = load_baseline(RBCConfig(nx=48, ny=32))
    assert info["nusselt"] == pytest.approx(nusselt(baseline, RBCConfig(nx=48, ny=32)).item(), rel=1e-6)
    assert info["nusselt_depth"] == pytest.approx(2 * info["nusselt"])
    assert info["time"] == 0.0 and info["rolls"] == 4 and not info["simulation_diverged"]
    assert info["local_nusselt"].shape == (10,)
    assert observation.shape == (4, 16, 24) and np.all(observation[3] == 0)
    # temperature channel: centred and normalised by T_H - T_C
    assert -0.5 <= observation[0].min() and observation[0].max() <= 0.5


def test_a_baseline_of_several_states_starts_each_episode_from_one_drawn_by_the_seed(tmp_path):
    config = RBCConfig(nx=48, ny=32)
    four_rolls = load_baseline(config)
    moved = four_rolls.map(lambda t: torch.roll(t, 12, dims=-1) if t.dim() > 1 else t.clone())  # a quarter period on
    starts = FlowState.concatenate([four_rolls, moved.with_history()])
    assert starts.batch_size == 2 and torch.equal(starts.u[1], moved.u[0])
    if four_rolls.previous_dt is None:  # a missing history becomes a zero one beside a state that has one
        assert torch.equal(starts.previous_dt, torch.zeros(2, dtype=torch.float64))
    paths = [tmp_path / name for name in ("four.pt", "moved.pt", "starts.pt")]
    for state, path in zip((four_rolls, moved, starts), paths, strict=True):
        state.save(path, config)
    expected = [small_env(baseline=str(path)).reset(seed=0)[0] for path in paths[:2]]

    def drawn(observations) -> list[int]:
        return [next(k for k, e in enumerate(expected) if np.allclose(o, e, atol=1e-6)) for o in observations]

    env = small_env(baseline=str(paths[2]))
    single = drawn([env.reset(seed=3)[0]] + [env.reset()[0] for _ in range(7)])
    assert set(single) == {0, 1} and drawn([env.reset(seed=3)[0]] + [env.reset()[0] for _ in range(7)]) == single
    vec_env = make_convection_vec_env(SMALL_ID, 8, seed=3, **SMALL, baseline=str(paths[2]))
    assert set(drawn(vec_env.reset())) == {0, 1}
    marl = rbc_marl_v0.parallel_env(**SMALL, baseline=str(paths[2]))
    global_states = []
    for seed in range(8):
        marl.reset(seed=seed)
        global_states.append(marl.state())
    assert set(drawn(global_states)) == {0, 1}


def test_step_reward_info_and_previous_action_channel():
    env = small_env()
    env.reset(seed=0)
    action = np.linspace(-1, 1, 10).astype(np.float32)
    observation, reward, terminated, truncated, info = env.step(action)
    assert not terminated and not truncated
    assert reward == pytest.approx(2.67 - info["nusselt"])
    assert info["time"] == pytest.approx(1.5)
    assert set(info) >= {"nusselt", "nusselt_depth", "local_nusselt", "time", "rolls", "simulation_diverged"}
    constrained = env.unwrapped._batch.actuation.constrain(torch.from_numpy(action[None]))[0].numpy()
    columns = observation[3, 0]
    assert np.allclose(columns[:2], constrained[0]) and np.allclose(columns[-2:], constrained[-1])
    assert np.all(observation[3] == observation[3, :1])  # constant along y
    maximising = small_env(objective="maximise")
    maximising.reset(seed=0)
    _, reward_max, *_ = maximising.step(action)
    assert reward_max == pytest.approx(-reward, rel=1e-5)


def test_random_shift_is_seeded_and_keeps_nu():
    env = small_env(random_shift=True)
    first, info = env.reset(seed=3)
    again, _ = env.reset(seed=3)
    other, other_info = env.reset(seed=4)
    assert np.array_equal(first, again)
    assert not np.array_equal(first, other)
    assert info["nusselt"] == pytest.approx(other_info["nusselt"], rel=1e-5)
    unshifted, _ = small_env().reset(seed=3)
    assert not np.array_equal(first, unshifted)


def test_bad_actions_raise_and_out_of_range_actions_are_clipped():
    env = small_env()
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"\(10,\)"):
        env.step(np.zeros(9))
    bad = np.zeros(10)
    bad[3] = np.nan
    with pytest.raises(ValueError, match="finite"):
        env.step(bad)
    bad[3] = np.inf
    with pytest.raises(ValueError, match="finite"):
        env.step(bad)
    pattern = np.tile([1.0, -1.0], 5)
    clipped = small_env()
    clipped.reset(seed=0)
    assert np.array_equal(env.step(5 * pattern)[0], clipped.step(pattern)[0])


def test_finished_or_unstarted_episodes_cannot_be_stepped():
    env = small_env(episode_length=2)
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(10))
    env.reset(seed=0)
    assert not env.step(np.zeros(10))[3]
    assert env.step(np.zeros(10))[3]
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(10))
    env.reset()
    env.step(np.zeros(10))


def test_divergence_truncates_without_nan_and_the_next_reset_is_clean(caplog):
    env = small_env(action_scale=1e6)
    before, _ = env.reset(seed=0)
    with caplog.at_level("WARNING"):
        observation, reward, terminated, truncated, info = env.step(np.tile([1.0, -1.0], 5))
    assert truncated and not terminated and info["simulation_diverged"]
    assert "diverged" in caplog.text
    assert np.isfinite(observation).all() and np.isfinite(reward)
    assert np.array_equal(observation, before)
    fresh, info = env.reset()
    assert np.array_equal(fresh, before) and not info["simulation_diverged"]
    _, _, _, truncated, info = env.step(np.zeros(10))
    assert not truncated and not info["simulation_diverged"]


def test_render_gives_an_rgb_image():
    env = small_env(render_mode="rgb_array")
    env.reset(seed=0)
    image = env.render()
    assert image.dtype == np.uint8 and image.shape == (32 * 4, 48 * 4, 3)


def run_separately(n_envs: int, seed: int, actions: list[np.ndarray], **kwargs) -> list[list[tuple]]:
    records = []
    for index in range(n_envs):
        env = small_env(**kwargs)
        env.reset(seed=seed + index)
        steps = []
        for action in actions:
            next_observation, reward, terminated, truncated, _ = env.step(action[index])
            if terminated or truncated:
                terminal, (next_observation, _) = next_observation, env.reset()
            else:
                terminal = None
            steps.append((next_observation, reward, truncated, terminal))
        records.append(steps)
    return records


def test_vec_env_matches_separate_envs_across_auto_resets():
    kwargs = {"episode_length": 2, "random_shift": True, "dtype": "float64"}
    rng = np.random.default_rng(0)
    actions = [rng.uniform(-1, 1, (3, 10)) for _ in range(5)]
    expected = run_separately(3, 7, actions, **kwargs)
    venv = ConvectionVecEnv(3, **SMALL, **kwargs)
    venv.seed(7)
    venv.reset()
    for step, action in enumerate(actions):
        observations, rewards, dones, infos = venv.step(action)
        for index in range(3):
            observation, reward, truncated, terminal = expected[index][step]
            assert np.allclose(observations[index], observation, atol=1e-6)
            assert rewards[index] == pytest.approx(reward, abs=1e-6)
            assert dones[index] == truncated == infos[index]["TimeLimit.truncated"]
            if terminal is not None:
                assert np.allclose(infos[index]["terminal_observation"], terminal, atol=1e-6)
            else:
                assert "terminal_observation" not in infos[index]


def test_vec_env_attributes_methods_and_monitor():
    venv = make_convection_vec_env("sb3_convection/RBCSmall-v0", n_envs=2, seed=0, compile=False, episode_length=2)
    venv.reset()
    assert venv.get_attr("task")[0].nx == 48
    assert venv.env_method("flow_state", indices=[1])[0].batch_size == 1
    venv.step(np.zeros((2, 10)))
    assert venv.get_attr("elapsed_steps") == [1, 1]
    assert venv.env_is_wrapped(gym.Wrapper) == [False, False]
    _, _, dones, infos = venv.step(np.zeros((2, 10)))
    assert dones.all() and infos[0]["episode"]["l"] == 2
    assert venv.get_attr("elapsed_steps") == [0, 0]  # auto-reset
    with pytest.raises(ValueError, match="10"):
        venv.step(np.zeros((2, 9)))


def test_stock_td3_trains_on_the_batched_vec_env():
    venv = make_convection_vec_env("sb3_convection/RBCSmall-v0", n_envs=2, compile=False, episode_length=3)
    model = TD3("MlpPolicy", venv, learning_starts=2, buffer_size=100, batch_size=4, seed=0, policy_kwargs={"net_arch": [8]})
    model.learn(8)
    action, _ = model.predict(venv.reset(), deterministic=True)
    assert action.shape == (2, 10)
