import gymnasium as gym
import numpy as np
import pytest
import torch
from conftest import NO_PENALTIES, SMALL, trainable
from gymnasium import spaces
from stable_baselines3 import TD3
from stable_baselines3.common.noise import NormalActionNoise
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv, VecFrameStack

from sb3_convection.common import make_supersuit_vec_env
from sb3_convection.common.buffers import AgentBlockSequenceReplayBuffer
from sb3_convection.envs import RBCEnv, make_marl_vec_env, rbc_marl_v0
from sb3_convection.envs.marl import agent_patches, patch_columns
from sb3_convection.maddpg import MADDPG

LOSSES = ("critic_loss", "actor_loss", "zero_mean_loss", "spatial_smoothness_loss", "temporal_smoothness_loss", "energy_loss")


def small_env(kind: str = "native", n_flows: int = 2, episode_length: int = 10, seed: int = 0) -> VecEnv:
    if kind == "supersuit":
        parallel_env = rbc_marl_v0.parallel_env(**SMALL, episode_length=episode_length)
        return make_supersuit_vec_env(parallel_env, n_copies=n_flows, seed=seed)
    return make_marl_vec_env(n_flows, seed=seed, **SMALL, episode_length=episode_length)


@pytest.mark.parametrize(
    ("policy", "policy_kwargs", "stack", "count"),
    [
        ("CnnPolicy", {}, 1, 54_609),
        ("CnnGruPolicy", {}, 1, 79_569),
        ("CnnPolicy", {}, 4, 56_337),  # the frame-stacked variant: SB3's VecFrameStack
        ("CnnPolicy", {"features_extractor_kwargs": {"channels": (16, 48)}}, 1, 81_537),  # the wide actor
    ],
)
def test_actor_parameter_counts_match_the_paper(policy, policy_kwargs, stack, count):
    env = make_marl_vec_env(1, compile=False)  # the paper's grid: 4 x 32 x 15 patches
    if stack > 1:
        env = VecFrameStack(env, stack, channels_order="first")
    model = MADDPG(policy, env, buffer_size=1000, learning_starts=160, policy_kwargs=policy_kwargs)
    assert model.observation_space.shape == (4 * stack, 32, 15)
    assert trainable(model.actor) == trainable(model.actor_target) == count


@pytest.mark.parametrize("policy", ["CnnPolicy", "CnnGruPolicy"])
def test_execution_is_decentralised(policy):
    env = small_env(n_flows=1)
    model = MADDPG(policy, env, buffer_size=1000, learning_starts=160, seed=0)
    observations = env.reset()
    rng = np.random.default_rng(0)
    state = rng.standard_normal((env.num_envs, 64)).astype(np.float32) if policy == "CnnGruPolicy" else None
    actions, states = model.predict(observations, state=state, deterministic=True)
    for agent in (0, 4, 9):
        perturbed = observations.copy()
        perturbed[agent] += rng.standard_normal(perturbed[agent].shape).astype(np.float32)
        new_actions, new_states = model.predict(perturbed, state=state, deterministic=True)
        changed = ~np.isclose(new_actions[:, 0], actions[:, 0], rtol=0, atol=1e-7)
        assert changed.tolist() == [row == agent for row in range(env.num_envs)]
        if states is not None:
            assert (np.abs(new_states - states).max(axis=1) > 0).tolist() == [row == agent for row in range(env.num_envs)]
    if state is not None:
        # an agent's own state changes its action only
        other_state = state.copy()
        other_state[3] = 0.0
        new_actions, _ = model.predict(observations, state=other_state, deterministic=True)
        assert (new_actions[:, 0] != actions[:, 0]).tolist() == [row == 3 for row in range(env.num_envs)]


def test_supersuit_and_native_vec_envs_give_the_same_global_states():
    kwargs = {**SMALL, "episode_length": 2, "random_shift": True}
    adapted = make_supersuit_vec_env(rbc_marl_v0.parallel_env(**kwargs), n_copies=2, seed=5)
    native = make_marl_vec_env(2, seed=5, **kwargs)
    assert adapted.n_agents == native.n_agents == 10
    adapted.reset(), native.reset()
    assert np.allclose(adapted.global_states(), native.global_states(), atol=1e-6)
    rng, ended = np.random.default_rng(0), []
    for _ in range(3):
        actions = rng.uniform(-1, 1, (20, 1))
        observations, *_, adapted_infos = adapted.step(actions)
        *_, native_infos = native.step(actions)
        assert np.allclose(adapted.global_states(), native.global_states(), atol=1e-5)
        ended.append(all("terminal_state" in info for info in adapted_infos))
        for first, second in zip(adapted_infos, native_infos, strict=True):
            assert ("terminal_state" in first) == ("terminal_state" in second)
            if "terminal_state" in first:
                assert np.allclose(first["terminal_state"], second["terminal_state"], atol=1e-5)
    assert ended == [False, True, False]
    # the state is the full observation the patches are cut from
    assert np.array_equal(adapted.global_states()[1][..., patch_columns(24, 10)[3].numpy()], observations[13])


@pytest.mark.parametrize("kind", ["native", "supersuit"])
def test_replayed_blocks_match_the_global_states(kind):
    env = small_env(kind, episode_length=3)
    model = MADDPG("CnnPolicy", env, learning_starts=10**6, buffer_size=1000, seed=0)  # all warm-up
    model.learn(100)
    buffer = model.replay_buffer
    steps, columns = buffer.pos, patch_columns(24, 10)
    assert steps == 5
    observations, next_observations = buffer._by_flow(buffer.observations), buffer._by_flow(buffer.next_observations)
    for t in range(steps):
        for flow in range(2):
            assert np.array_equal(observations[t, flow], agent_patches(buffer.states[t, flow][None], columns)[0])
            next_patches = agent_patches(buffer.next_states[t, flow][None], columns)[0]
            assert np.array_equal(next_observations[t, flow], next_patches)  # terminal states at the episode ends
            if t + 1 < steps and not buffer.dones[t, flow * 10]:
                assert np.array_equal(buffer.next_states[t, flow], buffer.states[t + 1, flow])
    assert buffer.dones[2].all() and not np.array_equal(buffer.next_states[2], buffer.states[3])


@pytest.mark.parametrize(
    ("kind", "policy", "updates"), [("native", "CnnPolicy", 10), ("supersuit", "CnnPolicy", 10), ("native", "CnnGruPolicy", 3)]
)
def test_a_few_hundred_learning_steps(kind, policy, updates):
    env = small_env(kind, episode_length=20)
    windows = {"sequence_length": 8, "burn_in": 2} if policy == "CnnGruPolicy" else {}
    model = MADDPG(policy, env, learning_starts=320, batch_size=8, buffer_size=2000, seed=0, gradient_steps=updates, **windows)
    before = [p.detach().clone() for p in model.actor.parameters()]
    model.learn(16 * 20 + 20 * 20)  # 16 vector steps of warm-up, then 20 steps of `updates` updates each
    assert model._n_updates == 20 * updates
    for name in LOSSES:
        assert np.isfinite(model.logger.name_to_value[f"train/{name}"])
    assert all(not torch.equal(p, q) for p, q in zip(before, model.actor.parameters(), strict=True))


def test_n_step_targets_bootstrap_with_the_samples_discounts(recwarn):
    env = small_env(episode_length=20)
    model = MADDPG("CnnPolicy", env, learning_starts=320, batch_size=8, buffer_size=2000, seed=0, n_steps=4, gamma=0.9)
    assert not [w for w in recwarn.list if "n_steps" in str(w.message)]  # SB3's warning about custom buffers
    assert (model.replay_buffer.n_steps, model.replay_buffer.gamma) == (4, 0.9)
    model.learn(16 * 20 + 5 * 20)
    assert model._n_updates == 5 and np.isfinite(model.logger.name_to_value["train/critic_loss"])
    data = model.replay_buffer.sample_blocks(8)
    next_actions = torch.zeros_like(data.rewards)
    with torch.no_grad():
        next_q = torch.stack(model.critic_target(data.next_states, next_actions)).amin(dim=0)
        expected = data.rewards + (1 - data.dones) * data.discounts * next_q
        assert torch.allclose(model._critic_targets(data, next_actions), expected)
    assert data.discounts.min() < 0.9**4 + 1e-6 and data.discounts.max() <= 0.9
    with pytest.raises(ValueError, match="n_steps=4"):
        MADDPG("CnnGruPolicy", env, n_steps=4)


def test_gru_states_are_carried_per_agent_and_stored_with_the_blocks():
    env = small_env(n_flows=1, episode_length=4)
    model = MADDPG("CnnGruPolicy", env, learning_starts=10**6, buffer_size=1000)  # all warm-up
    model.learn(60)
    buffer, steps = model.replay_buffer, 6
    starts = buffer.episode_starts[:steps]
    assert buffer.pos == steps and np.array_equal(starts[:, 0], [1, 0, 0, 0, 1, 0]) and np.all(starts == starts[:, :1])
    observations = torch.as_tensor(buffer.observations[:steps])
    with torch.no_grad():
        _, states = model.actor.forward_sequence(observations, torch.zeros(10, 64), torch.as_tensor(starts))
    assert np.allclose(buffer.actor_states[1:steps], states[:-1].numpy() * (1 - starts[1:, :, None]), atol=1e-5)
    assert np.abs(buffer.actor_states[1:4]).sum(-1).min() > 0


@pytest.mark.parametrize("policy", ["CnnPolicy", "CnnGruPolicy"])
def test_saves_loads_and_resumes(policy, tmp_path):
    env = small_env(episode_length=10)
    model = MADDPG(policy, env, learning_starts=320, batch_size=4, buffer_size=1000, seed=0, train_freq=4)
    model.learn(400)
    observation = env.reset()
    expected, _ = model.predict(observation, deterministic=True)
    model.save(tmp_path / "model")
    model.save_replay_buffer(tmp_path / "buffer")
    loaded = MADDPG.load(tmp_path / "model", env=env)
    loaded.load_replay_buffer(tmp_path / "buffer")
    assert np.array_equal(loaded.predict(observation, deterministic=True)[0], expected)
    assert loaded.replay_buffer.pos == model.replay_buffer.pos and loaded.n_agents == 10
    loaded.learn(80, reset_num_timesteps=False)
    assert loaded.num_timesteps == 480 and loaded._n_updates > model._n_updates
    without_env = MADDPG.load(tmp_path / "model")  # deployment: the actor alone
    assert np.array_equal(without_env.predict(observation, deterministic=True)[0], expected)


def test_wrong_environments_are_rejected():
    with pytest.raises(ValueError, match="multi-agent VecEnv"):
        MADDPG("CnnPolicy", RBCEnv(**SMALL))
    with pytest.raises(ValueError, match="multi-agent VecEnv"):
        MADDPG("MlpPolicy", DummyVecEnv([lambda: gym.make("Pendulum-v1")]))
    with pytest.raises(ValueError, match="AgentBlockReplayBuffer"):
        MADDPG("CnnPolicy", small_env(), replay_buffer_class=AgentBlockSequenceReplayBuffer)
    model = MADDPG("CnnPolicy", small_env(), buffer_size=1000)
    with pytest.raises(ValueError, match="agents"):
        model.set_env(make_marl_vec_env(1, **SMALL, n_segments=5))


class SignalSumVecEnv(VecEnv):
    """A cooperative one-step game: agent ``j`` sees a private signal ``x_j = +-1`` and should act ``x_j / 2``.

    All agents of a flow share ``r = -w(e) e^2 / N`` with ``e = sum_j (a_j - x_j / 2)`` and ``w = 9`` for
    ``e < 0``, 1 otherwise. The decentralised optimum is ``a_j = x_j / 2`` (``e = 0``). An independent
    learner's local critic averages the reward over its partners' exploration noise, and under the
    asymmetric penalty its best response hedges: it keeps ``E[e] > 0`` (by 0.86 standard deviations of
    the partners' noise, the 0.9-expectile, shared between the agents). A centralised critic sees the
    partners' signals and actions, and the actor's objective evaluates it at their current, noiseless
    actions, so it has no reason to hedge.
    """

    render_mode = None

    def __init__(self, n_flows: int = 4, n_agents: int = 2, seed: int = 0) -> None:
        self.n_agents, self.n_flows = n_agents, n_flows
        box = spaces.Box(-1, 1, (1,), np.float32)
        super().__init__(n_flows * n_agents, box, box)
        self.rng = np.random.default_rng(seed)
        self.signals = self.rng.choice([-1.0, 1.0], size=(n_flows, n_agents)).astype(np.float32)

    def global_states(self) -> np.ndarray:
        return self.signals.copy()

    def reset(self) -> np.ndarray:
        self.signals = self.rng.choice([-1.0, 1.0], size=(self.n_flows, self.n_agents)).astype(np.float32)
        return self.signals.reshape(-1, 1).copy()

    def step_async(self, actions: np.ndarray) -> None:
        self.actions = np.asarray(actions).reshape(self.n_flows, self.n_agents)

    def step_wait(self):
        errors = (self.actions - 0.5 * self.signals).sum(axis=1)
        rewards = -np.where(errors < 0, 9.0, 1.0) * errors**2 / self.n_agents
        final = self.signals.copy()
        infos = [
            {"terminal_observation": final.reshape(-1, 1)[row], "terminal_state": final[row // self.n_agents]}
            for row in range(self.num_envs)
        ]
        return self.reset(), np.repeat(rewards, self.n_agents).astype(np.float32), np.ones(self.num_envs, bool), infos

    def close(self) -> None:
        pass

    def get_attr(self, attr_name, indices=None):
        return [getattr(self, attr_name) for _ in self._get_indices(indices)]

    def set_attr(self, attr_name, value, indices=None):
        setattr(self, attr_name, value)

    def env_method(self, method_name, *method_args, indices=None, **method_kwargs):
        return [getattr(self, method_name)(*method_args, **method_kwargs) for _ in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class, indices=None):
        return [False for _ in self._get_indices(indices)]


def action_bias(model) -> float:
    """Mean of ``pi(x) - x / 2`` over both signals: positive when the policy hedges."""
    actions, _ = model.predict(np.array([[-1.0], [1.0]], np.float32), deterministic=True)
    return float(np.mean(actions[:, 0] - np.array([-0.5, 0.5])))


def test_the_centralised_critic_solves_a_cooperative_task_independent_learners_hedge_on():
    kwargs = {
        "learning_rate": 3e-3,
        "learning_starts": 200,
        "gamma": 0.0,
        "buffer_size": 20_000,
        "seed": 0,
        "policy_kwargs": {"net_arch": [32, 32]},
        "action_noise": NormalActionNoise(np.zeros(1), 0.5 * np.ones(1)),
    }
    maddpg = MADDPG("MlpPolicy", SignalSumVecEnv(), batch_size=32, **NO_PENALTIES, **kwargs).learn(6000)
    # independent learners with local critics: TD3 on the agent rows (the same shared actor), as many samples
    independent = TD3("MlpPolicy", SignalSumVecEnv(), batch_size=64, **kwargs).learn(6000)
    assert abs(action_bias(maddpg)) < 0.1
    assert action_bias(independent) > 0.15  # the expectile argument above predicts 0.21


@pytest.mark.parametrize("policy", ["CnnPolicy", "CnnGruPolicy"])
def test_the_preactivation_loss_is_added_and_logged(policy):
    env = small_env(episode_length=20)
    windows = {"sequence_length": 8, "burn_in": 2} if policy == "CnnGruPolicy" else {}
    model = MADDPG(
        policy,
        env,
        learning_starts=320,
        batch_size=8,
        buffer_size=2000,
        seed=0,
        gradient_steps=2,
        preactivation_coef=0.1,
        **windows,
    )
    model.learn(16 * 20 + 2 * 20)
    assert model._n_updates == 4
    assert np.isfinite(model.logger.name_to_value["train/preactivation_loss"])
    assert 0.0 <= model.logger.name_to_value["train/saturated_fraction"] <= 1.0
