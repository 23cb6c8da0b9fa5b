"""The double-diffusive environments: DDC-v0 and its small grid, the multi-agent ones, the spin-up of their baselines."""

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium.utils.env_checker import check_env as gymnasium_check_env
from pettingzoo.test import parallel_api_test
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import sb3_convection  # noqa: F401  (registers the environments)
from sb3_convection.envs import DDC_SMALL_TASK, DDC_TASK, SMALL_GRID, ConvectionTask, RBCEnv, ddc_marl_v0, make_marl_vec_env
from sb3_convection.envs.actuation import WallActuation
from sb3_convection.envs.batch import SALINITY_DIAGNOSTICS
from sb3_convection.envs.vec_env import make_convection_vec_env
from sb3_convection.physics import DDCConfig, RBCConfig, SchemeConfig, scalar_variance, sherwood_midplane
from sb3_convection.physics import baseline as baseline_module
from sb3_convection.physics.baseline import load_baseline, spin_up_ddc
from sb3_convection.physics.initial_conditions import two_layer_salinity

SMALL_ID = "sb3_convection/DDCSmall-v0"
SMALL = {**DDC_SMALL_TASK, "compile": False}  # the small grid, the eager solver
SMALL_CONFIG = DDCConfig(nx=32, ny=128)
N_SHIFT = 10.44
INFO_KEYS = {"nusselt", "nusselt_depth", "local_nusselt", "time", "rolls", "simulation_diverged", *SALINITY_DIAGNOSTICS}


def small_env(**kwargs) -> RBCEnv:
    return RBCEnv(**{**SMALL, **kwargs})


def test_registered_envs_have_the_papers_double_diffusive_task():
    task = ConvectionTask.from_kwargs(gym.spec("sb3_convection/DDC-v0").kwargs)
    assert (task.flow, task.nx, task.ny, task.ra, task.pr, task.le, task.n_rho) == ("ddc", 128, 512, 7e6, 7.0, 100.0, 0.167)
    assert (task.n_segments, task.action_duration, task.episode_length, task.objective) == (8, 1.5, 200, "maximise")
    assert (task.amplitude_cap, task.smoothing_fraction, task.n_shift, task.height_unit) == (0.75, 0.1, N_SHIFT, "full")
    assert task.physics == DDCConfig() and task.observation_shape == (5, 128, 32)
    assert task.time_scheme == SchemeConfig(implicit_x=True)  # the x-viscosity would limit the step at full height
    half = ConvectionTask.from_kwargs(DDC_TASK, height_unit="half")
    assert half.physics == DDCConfig(height_unit="half") and half.time_scheme == SchemeConfig()
    assert ConvectionTask.from_kwargs(DDC_TASK, scheme="paper").time_scheme == SchemeConfig.preset("paper")
    small = gym.make(SMALL_ID, compile=False)
    assert small.unwrapped.task.physics == SMALL_CONFIG
    assert small.observation_space.shape == (5, 64, 16) and small.action_space.shape == (8,)
    # the RBC environments and their tasks are as they were
    assert gym.spec("sb3_convection/RBC-v0").kwargs == {} and gym.spec("sb3_convection/RBCSmall-v0").kwargs == SMALL_GRID
    rbc = ConvectionTask()
    assert rbc.flow == "rbc" and rbc.physics == RBCConfig() and rbc.time_scheme == SchemeConfig()
    assert rbc.observation_shape == (4, 32, 48)


def test_checkers_pass():
    gymnasium_check_env(small_env(episode_length=3), skip_render_check=True)
    sb3_check_env(small_env(episode_length=3), warn=True)


def test_observation_has_the_salinity_channel_and_the_previous_action_after_it():
    env = small_env()
    observation, info = env.reset(seed=0)
    # channels T, u, v, S, previous action; at t = 0 the salty bottom half and the fresh top half
    assert observation.shape == (5, 64, 16)
    assert np.all(observation[3, :32] == 0.5) and np.all(observation[3, 32:] == -0.5)
    assert np.all(observation[4] == 0) and -0.5 <= observation[0].min() and observation[0].max() <= 0.5
    baseline = load_baseline(SMALL_CONFIG)
    assert info["salinity_variance"] == pytest.approx(0.25) and baseline.time.item() == 0.0
    action = np.linspace(-1, 1, 8).astype(np.float32)
    observation, *_ = env.step(action)
    salinity = env.flow_state().scalars[0, 1]
    expected = torch.nn.functional.avg_pool2d(salinity[None, None].double() - 0.5, 2)[0, 0].numpy()
    np.testing.assert_allclose(observation[3], expected, atol=1e-6)
    assert -1e-6 <= salinity.min() and salinity.max() <= 1 + 1e-6  # the bounded advection keeps the layers' values
    constrained = env._batch.actuation.constrain(torch.from_numpy(action[None]))[0].numpy()
    np.testing.assert_allclose(observation[4, 0], np.repeat(constrained, 2), atol=1e-6)  # two columns per segment
    assert np.all(observation[4] == observation[4, :1])


def test_reward_maximises_the_nusselt_number():
    env = small_env()
    env.reset(seed=0)
    action = np.tile([0.5, -0.5], 4)
    _, reward, terminated, truncated, info = env.step(action)
    assert not terminated and not truncated
    assert reward == pytest.approx(info["nusselt"] - N_SHIFT, abs=1e-6)  # eq. 11 with its sign reversed
    minimising = small_env(objective="minimise")
    minimising.reset(seed=0)
    _, reward_min, *_ = minimising.step(action)
    assert reward_min == pytest.approx(-reward, rel=1e-5)


def test_info_has_both_nusselt_normalisations_and_the_salinity_readings(tmp_path):
    env = small_env()
    _, info = env.reset(seed=0)
    assert set(info) == INFO_KEYS and info["time"] == 0.0
    assert info["nusselt_depth"] == info["nusselt"]  # on the full height the length unit is the depth
    _, _, _, _, info = env.step(np.zeros(8))
    assert set(info) == INFO_KEYS and info["time"] == 1.5
    state = env.flow_state()
    assert info["salinity_variance"] == pytest.approx(scalar_variance(state, SMALL_CONFIG).item(), rel=1e-6)
    assert info["sherwood_midplane"] == pytest.approx(sherwood_midplane(state, SMALL_CONFIG).item(), rel=1e-5)
    assert 0.2 < info["salinity_variance"] < 0.25 and info["sherwood_dissipation"] > 0
    # on the half-height the Nusselt numbers differ by ly / H = 2: the conduction state gives 0.5 and 1
    half = DDCConfig(nx=32, ny=128, height_unit="half")
    path = tmp_path / "half.pt"
    two_layer_salinity(half).save(path, half)
    _, info = small_env(height_unit="half", baseline=str(path)).reset(seed=0)
    assert info["nusselt"] == pytest.approx(0.5) and info["nusselt_depth"] == pytest.approx(1.0)
    assert info["sherwood_dissipation"] == pytest.approx(1 / (half.dy * half.ly))  # one face of jump 1 over dy, H = 1


def test_actions_are_constrained_as_in_rbc():
    env = small_env()
    env.reset(seed=0)
    action = np.array([3.0, -1.0, 0.2, 0.9, -0.7, 0.0, 1.0, -5.0])
    env.step(action)
    wall = env.unwrapped._batch.solver.state.bottom_temperature[0].double()
    expected = WallActuation(32, 8, dtype=torch.float64)(torch.from_numpy(np.clip(action, -1, 1))[None])[0]
    torch.testing.assert_close(wall - 1.0, expected, rtol=0, atol=1e-6)  # T_H = 1
    assert abs((wall - 1.0).mean().item()) < 1e-6 and (wall - 1.0).abs().max().item() <= 0.75 + 1e-6
    with pytest.raises(ValueError, match=r"\(8,\)"):
        env.step(np.zeros(10))


def test_parallel_api():
    env = ddc_marl_v0.parallel_env(**{**SMALL, "episode_length": 4})
    assert env.metadata["name"] == "ddc_marl_v0" and env.observation_space("segment_0").shape == (5, 64, 7)
    parallel_api_test(env, num_cycles=6)


def test_native_multi_agent_vec_env_gives_the_pettingzoo_envs_transitions():
    kwargs = {**SMALL, "episode_length": 2, "random_shift": True, "dtype": "float64"}
    flows = [ddc_marl_v0.parallel_env(**kwargs) for _ in range(2)]
    native = make_marl_vec_env(2, seed=11, **kwargs)
    assert native.num_envs == 16 and native.observation_space.shape == (5, 64, 7)
    agents = flows[0].possible_agents
    observations = [flow.reset(seed=11 + k)[0] for k, flow in enumerate(flows)]
    expected = np.stack([observations[k][agent] for k in range(2) for agent in agents])
    np.testing.assert_allclose(native.reset(), expected, atol=1e-6)
    rng = np.random.default_rng(1)
    for _ in range(3):
        actions = rng.uniform(-1, 1, (16, 1))
        rows, rewards, dones, infos = native.step(actions)
        for k, flow in enumerate(flows):
            step = flow.step({agent: actions[8 * k + j] for j, agent in enumerate(agents)})
            flow_observations, flow_rewards, _, truncations, flow_infos = step
            for j, agent in enumerate(agents):
                row = 8 * k + j
                assert rewards[row] == pytest.approx(flow_rewards[agent], abs=1e-5)
                assert dones[row] == truncations[agent] == infos[row]["TimeLimit.truncated"]
                for key in SALINITY_DIAGNOSTICS:
                    assert infos[row][key] == pytest.approx(flow_infos[agent][key], rel=1e-9)
                if truncations[agent]:
                    np.testing.assert_allclose(infos[row]["terminal_observation"], flow_observations[agent], atol=1e-6)
                else:
                    np.testing.assert_allclose(rows[row], flow_observations[agent], atol=1e-6)
                info = flow_infos[agent]
                local = (1 - 0.0015) * info["nusselt"] + 0.0015 * info["local_nusselt"]
                assert flow_rewards[agent] == pytest.approx(local - N_SHIFT, abs=1e-9)
            if all(truncations.values()):  # the VecEnv reset this flow; the PettingZoo env resets now
                fresh, _ = flow.reset()
                np.testing.assert_allclose(rows[8 * k : 8 * k + 8], np.stack([fresh[a] for a in agents]), atol=1e-6)


def test_single_agent_vec_env_of_the_ddc_id_gives_the_envs_transitions():
    venv = make_convection_vec_env(SMALL_ID, n_envs=2, seed=3, compile=False, random_shift=True, monitor=False)
    envs = [small_env(random_shift=True) for _ in range(2)]
    starts = np.stack([env.reset(seed=3 + index)[0] for index, env in enumerate(envs)])
    np.testing.assert_allclose(venv.reset(), starts, atol=1e-6)
    actions = np.random.default_rng(0).uniform(-1, 1, (2, 8))
    observations, rewards, _, infos = venv.step(actions)
    for index, env in enumerate(envs):
        observation, reward, _, _, info = env.step(actions[index])
        np.testing.assert_allclose(observations[index], observation, atol=1e-6)
        assert rewards[index] == pytest.approx(reward, abs=1e-5)
        assert infos[index]["sherwood_volume"] == pytest.approx(info["sherwood_volume"], rel=1e-6)


def test_the_shipped_baseline_regenerates_deterministically():
    shipped = load_baseline(SMALL_CONFIG)
    regenerated = spin_up_ddc(SMALL_CONFIG)  # 30 time units at 32x128: seconds
    for name in ("u", "v", "scalars", "pressure", "bottom_temperature", "time"):
        # bit for bit on the machine that wrote it; elsewhere the chaotic flow may amplify the round-off a little
        torch.testing.assert_close(getattr(regenerated, name), getattr(shipped, name), rtol=0, atol=1e-4)
    assert regenerated.scalars.dtype == torch.float32 and regenerated.previous_dt is None
    assert torch.equal(regenerated.scalars[0, 1], two_layer_salinity(SMALL_CONFIG).scalars[0, 1].float())
    temperature = regenerated.temperature
    assert 0.0 <= temperature.min() and temperature.max() <= 1.0 and regenerated.u.abs().max() > 0.05  # convecting
    # the seed picks the realisation, and the same seed gives the same one
    first, again, other = (spin_up_ddc(SMALL_CONFIG, duration=2.0, seed=seed) for seed in (0, 0, 1))
    assert torch.equal(first.temperature, again.temperature) and not torch.equal(first.temperature, other.temperature)


def test_a_non_shipped_ddc_task_spins_up_once_and_is_cached(tmp_path, monkeypatch):
    monkeypatch.setenv("SB3_CONVECTION_CACHE", str(tmp_path))
    spin_ups = []
    original = baseline_module.spin_up_ddc

    def short_spin_up(config):  # the mechanics, not the physics: 3 time units instead of 30
        spin_ups.append(config)
        return original(config, 3.0)

    monkeypatch.setattr(baseline_module, "spin_up_ddc", short_spin_up)
    first = small_env(n_rho=0.2).reset(seed=0)[0]
    assert len(spin_ups) == 1 and spin_ups[0] == DDCConfig(nx=32, ny=128, n_rho=0.2)
    assert len(list(tmp_path.glob("ddc_full_ra7e+06_pr7_le100_nrho0.2_aspect0.3333_32x128_*.pt"))) == 1
    np.testing.assert_array_equal(small_env(n_rho=0.2).reset(seed=0)[0], first)  # from the cache
    assert len(spin_ups) == 1


def test_bad_input_raises_clear_errors(capsys):
    with pytest.raises(ValueError, match="n_segmentz"):
        gym.make(SMALL_ID, n_segmentz=5)
    for kwargs, named in [
        ({"flow": "dns"}, "flow must be one of"),
        ({"flow": "ddc", "lx": 1.0}, r"\['lx'\] describe flow='rbc' only"),
        ({"le": 50.0}, r"\['le'\] describe flow='ddc' only"),
        ({"flow": "ddc", "height_unit": "quarter"}, "unknown height unit"),
        ({"flow": "ddc", "n_rho": float("nan")}, "n_rho must be finite"),
        ({"flow": "ddc", "le": -1.0}, "le must be a positive"),
        ({"flow": "ddc", "height_unit": 2}, "height_unit must be a string"),
    ]:
        with pytest.raises(ValueError, match=named):
            ConvectionTask(**kwargs)
    with pytest.raises(ValueError, match="n_segments=40"):
        ConvectionTask.from_kwargs(DDC_SMALL_TASK, n_segments=40)  # more segments than observation columns
    with pytest.raises(FileNotFoundError, match="--flow ddc --height-unit half --nx 32 --ny 128"):
        load_baseline(DDCConfig(nx=32, ny=128, height_unit="half"))
    with pytest.raises(SystemExit) as exit_info:
        baseline_module.main(["--le", "50"])
    assert exit_info.value.code == 2 and "--le apply to --flow ddc only" in capsys.readouterr().err


class _RowsAtZero:
    """A multi-agent model that leaves every segment at the mean wall temperature."""

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        return np.zeros((len(observation), 1), dtype=np.float32), None


def test_evaluations_record_the_salinity_statistics_over_the_papers_window():
    from sb3_convection.envs import ZeroController, evaluate_controller, evaluate_multi_agent

    single = evaluate_controller(small_env(episode_length=10), ZeroController(8), seed=0)["episodes"][0]
    venv = make_marl_vec_env(1, seed=0, **{**SMALL, "episode_length": 10})
    multi = evaluate_multi_agent(venv, _RowsAtZero(), seed=0)["episodes"][0]
    for episode in (single, multi):
        statistics = episode["salinity_statistics"]
        variance = np.asarray(episode["salinity_variance"])
        late = slice(1, None)  # the last 90 %: 9 of the 10 actions
        assert len(variance) == 10
        assert statistics["mean"]["salinity_variance"] == pytest.approx(variance[late].mean())
        assert statistics["std"]["nusselt"] == pytest.approx(np.std(np.asarray(episode["nusselt"])[late]))
        assert set(statistics["mean"]) == {"nusselt", "nusselt_depth", *SALINITY_DIAGNOSTICS}
        # the reset's reading is the half-life's reference; 15 time units are far too short to halve it
        assert 0.2 < statistics["initial"]["salinity_variance"] < 0.26
        assert statistics["half_life"]["first_crossing"] is None
    # the zero controller acts alike in both, so the two evaluations see the same flow
    assert multi["salinity_variance"] == pytest.approx(single["salinity_variance"], rel=1e-5)


def test_variance_half_lives():
    from sb3_convection.physics import variance_half_lives

    times = np.arange(0.0, 300.0, 1.5)
    lives = variance_half_lives(times, 0.06 * np.exp(-np.log(2) * times / 96.0))
    assert lives["exponential_fit"] == pytest.approx(96.0, rel=1e-9)
    assert lives["first_crossing"] == pytest.approx(96.0, rel=1e-3)  # linear interpolation of the exponential
    assert variance_half_lives(times, np.full_like(times, 0.06)) == {"first_crossing": None, "exponential_fit": None}
