import numpy as np
import pytest
from conftest import SMALL
from pettingzoo.test import parallel_api_test
from stable_baselines3 import TD3

from sb3_convection.common import make_supersuit_vec_env
from sb3_convection.envs import make_marl_vec_env, rbc_marl_v0
from sb3_convection.envs.marl import patch_columns


def test_patches_cover_three_segments_centred_with_periodic_wrap():
    columns = patch_columns(48, 10)
    assert columns.shape == (10, 15)  # 14.4 columns rounded up to the next odd number
    centres = columns[:, 7].tolist()
    assert centres == [int((j + 0.5) * 4.8) for j in range(10)]
    assert columns[0, :5].tolist() == [43, 44, 45, 46, 47]  # agent 0 wraps around to the end of the wall
    for j in range(10):
        covered = {int(np.floor((c + 0.5) / 4.8)) for c in columns[j].tolist()}
        assert {(j - 1) % 10, j, (j + 1) % 10} <= covered
    assert patch_columns(24, 10).shape == (10, 9)
    assert rbc_marl_v0.parallel_env(compile=False).observation_space("segment_0").shape == (4, 32, 15)


def test_recentred_observations_roll_the_whole_field_to_each_agents_segment():
    columns = patch_columns(48, 10, recentred=True)
    assert columns.shape == (10, 48) and columns[:, 24].tolist() == [int((j + 0.5) * 4.8) for j in range(10)]
    assert all(sorted(row.tolist()) == list(range(48)) for row in columns)  # every column, once
    env = rbc_marl_v0.parallel_env(**SMALL, observation="recentred")
    observations, _ = env.reset(seed=0)
    state = env.state()
    for j, agent in enumerate(env.agents):
        centre = int((j + 0.5) * 2.4)
        assert np.array_equal(observations[agent], np.roll(state, 12 - centre, axis=-1))
    venv = make_marl_vec_env(1, seed=0, **SMALL, observation="recentred")
    assert venv.observation_space.shape == (4, 16, 24)
    assert np.array_equal(venv.reset()[3], observations["segment_3"])
    with pytest.raises(ValueError, match="observation"):
        rbc_marl_v0.parallel_env(**SMALL, observation="global")


def test_parallel_api():
    parallel_api_test(rbc_marl_v0.parallel_env(**SMALL, episode_length=4), num_cycles=6)


def test_observations_rewards_and_state():
    env = rbc_marl_v0.parallel_env(**SMALL)
    observations, infos = env.reset(seed=0)
    assert env.agents == [f"segment_{j}" for j in range(10)]
    assert observations["segment_3"].shape == (4, 16, 9) == env.observation_space("segment_3").shape
    state = env.state()
    assert state.shape == (4, 16, 24)
    assert np.array_equal(observations["segment_0"], state[..., patch_columns(24, 10)[0].numpy()])
    actions = {agent: np.array([0.1 * j], dtype=np.float32) for j, agent in enumerate(env.agents)}
    observations, rewards, terminations, truncations, infos = env.step(actions)
    for agent in env.agents:
        info = infos[agent]
        expected = 2.67 - (1 - 0.0015) * info["nusselt"] - 0.0015 * info["local_nusselt"]
        assert rewards[agent] == pytest.approx(expected, abs=1e-9)
        assert not terminations[agent] and not truncations[agent]
    assert len({rewards[a] for a in env.agents}) > 1  # the local term differs between agents
    # the previous-action channel of the patches holds the constrained actions of the three segments
    assert observations["segment_5"][3, 0, 4] == pytest.approx(0.5 - 0.45, abs=1e-6)


def test_bad_actions_and_finished_episodes():
    env = rbc_marl_v0.parallel_env(**SMALL, episode_length=1)
    with pytest.raises(RuntimeError, match="reset"):
        env.step({})
    env.reset(seed=0)
    with pytest.raises(ValueError, match="missing"):
        env.step({"segment_0": np.zeros(1)})
    actions = {agent: np.zeros(1) for agent in env.agents}
    actions["segment_2"] = np.array([np.nan])
    with pytest.raises(ValueError, match="finite"):
        env.step(actions)
    *_, truncations, _ = env.step({agent: np.zeros(1) for agent in env.agents})
    assert all(truncations.values()) and env.agents == []


def test_supersuit_adapter_and_native_vec_env_give_the_same_transitions():
    kwargs = {**SMALL, "episode_length": 2, "random_shift": True, "dtype": "float64"}
    adapted = make_supersuit_vec_env(rbc_marl_v0.parallel_env(**kwargs), n_copies=2, seed=11)
    native = make_marl_vec_env(2, seed=11, **kwargs)
    assert adapted.num_envs == native.num_envs == 20
    assert np.allclose(adapted.reset(), native.reset(), atol=1e-6)
    rng = np.random.default_rng(1)
    for _ in range(5):
        actions = rng.uniform(-1, 1, (20, 1))
        adapted_step, native_step = adapted.step(actions), native.step(actions)
        for first, second in zip(adapted_step[:3], native_step[:3], strict=True):
            assert np.allclose(first, second, atol=1e-6)
        for first, second in zip(adapted_step[3], native_step[3], strict=True):
            assert first["TimeLimit.truncated"] == second["TimeLimit.truncated"]
            assert ("terminal_observation" in first) == ("terminal_observation" in second)
            if "terminal_observation" in first:
                assert np.allclose(first["terminal_observation"], second["terminal_observation"], atol=1e-6)
                assert first["episode"]["l"] == second["episode"]["l"] == 2


def test_native_vec_env_truncation_terminal_state_and_global_states():
    venv = make_marl_vec_env(2, seed=0, **SMALL, episode_length=1, monitor=False)
    venv.reset()
    states = venv.global_states()
    assert states.shape == (2, 4, 16, 24)
    _, rewards, dones, infos = venv.step(np.zeros((20, 1)))
    assert dones.all() and all(info["TimeLimit.truncated"] for info in infos)
    assert infos[13]["terminal_state"].shape == (4, 16, 24)
    assert infos[13]["terminal_observation"].shape == (4, 16, 9)
    assert rewards.shape == (20,)
    assert venv.get_attr("elapsed_steps", indices=[0, 19]) == [0, 0]


def test_stock_td3_accepts_the_seeded_supersuit_adapter():
    # SuperSuit's own SB3 wrapper has no seed(): an algorithm built with seed= fails on it
    def adapter(seed: int):
        return make_supersuit_vec_env(rbc_marl_v0.parallel_env(**SMALL, episode_length=2, random_shift=True), seed=seed)

    first = {seed: adapter(seed).reset() for seed in (0, 7)}
    assert not np.array_equal(first[0], first[7])  # the seed picks the random shift of the first flow
    venv = adapter(7)
    model = TD3("MlpPolicy", venv, learning_starts=10, buffer_size=100, batch_size=4, seed=0, policy_kwargs={"net_arch": [8]})
    model.learn(30)
    assert model.num_timesteps == 30 and model.replay_buffer.pos == 3 and model._n_updates > 0
    # TD3's seed= reached the adapter: training started from seed 0's flow, not from the 7 it was made with
    assert np.array_equal(model.replay_buffer.observations[0], first[0])
