import gymnasium as gym
import numpy as np
import pytest
import torch
from conftest import NO_PENALTIES, SMALL, trainable
from gymnasium import spaces
from stable_baselines3 import TD3
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.noise import NormalActionNoise

import sb3_convection  # noqa: F401  (registers the environments)
from sb3_convection.common.recurrent.windows import window_features
from sb3_convection.common.torch_layers import FlowCnnExtractor
from sb3_convection.conv_td3 import ConvTD3
from sb3_convection.envs import RBCEnv, make_convection_vec_env


@pytest.mark.parametrize(("policy", "count"), [("CnnPolicy", 441_066), ("CnnGruPolicy", 315_946)])
def test_actor_parameter_counts_match_the_paper(policy, count):
    model = ConvTD3(policy, gym.make("sb3_convection/RBC-v0", compile=False), buffer_size=1000, learning_starts=16)
    assert trainable(model.actor) == count
    assert trainable(model.actor_target) == count


class CueMemoryEnv(gym.Env):
    """A cue of +-1 is shown on the first step only; every later step rewards ``-(a - cue)^2``.

    A memoryless policy sees identical blank observations after the first step, so its blank-step reward
    is at most -1 on average (``E[(c - cue)^2] = 1 + c^2``); a policy that remembers the cue reaches 0.
    """

    def __init__(self, length: int = 5) -> None:
        self.observation_space = spaces.Box(-1, 1, (2,), np.float32)
        self.action_space = spaces.Box(-1, 1, (1,), np.float32)
        self.length = length

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.cue, self.t = float(self.np_random.choice([-1.0, 1.0])), 0
        return np.array([self.cue, 1.0], np.float32), {}

    def step(self, action):
        reward = 0.0 if self.t == 0 else -float((action[0] - self.cue) ** 2)
        self.t += 1
        return np.zeros(2, np.float32), reward, self.t >= self.length, False, {}


def blank_step_reward(model, episodes: int = 40) -> float:
    env, rewards = CueMemoryEnv(), []
    for episode in range(episodes):
        observation, _ = env.reset(seed=1000 + episode)
        state, start, done = None, np.ones(1, dtype=bool), False
        while not done:
            action, state = model.predict(observation, state=state, episode_start=start, deterministic=True)
            start = np.zeros(1, dtype=bool)
            observation, reward, done, _, _ = env.step(action)
            if env.t > 1:
                rewards.append(reward)
    return float(np.mean(rewards))


def memory_model(policy: str) -> ConvTD3:
    kwargs = (
        {"sequence_length": 8, "burn_in": 2, "policy_kwargs": {"net_arch": [32, 32], "hidden_size": 16}}
        if "Gru" in policy
        else {"policy_kwargs": {"net_arch": [32, 32]}}
    )
    return ConvTD3(
        policy,
        CueMemoryEnv(),
        learning_rate=3e-3,
        learning_starts=300,
        batch_size=32,
        gamma=0.9,
        seed=0,
        action_noise=NormalActionNoise(np.zeros(1), 0.3 * np.ones(1)),
        **NO_PENALTIES,
        **kwargs,
    )


def test_recurrent_policy_solves_a_memory_task_a_memoryless_one_cannot():
    recurrent = memory_model("MlpGruPolicy").learn(1000)
    memoryless = memory_model("MlpPolicy").learn(1000)
    assert blank_step_reward(recurrent) > -0.1
    assert blank_step_reward(memoryless) < -0.8


def test_gru_state_is_carried_through_the_warm_up_and_stored_with_the_transitions():
    env = make_convection_vec_env("sb3_convection/RBCSmall-v0", n_envs=2, episode_length=4, **SMALL)
    model = ConvTD3("CnnGruPolicy", env, learning_starts=1000, buffer_size=100)  # all warm-up
    model.learn(12)
    buffer = model.replay_buffer
    steps = buffer.pos
    assert steps == 6
    starts = buffer.episode_starts[:steps]
    assert np.array_equal(starts[:, 0], [1, 0, 0, 0, 1, 0])
    assert np.all(buffer.actor_states[:steps][starts == 1] == 0) and np.all(
        np.abs(buffer.actor_states[:steps][starts == 0]).sum(-1) > 0
    )
    # the stored states are the actor's own recurrence over the stored observations, reset only at starts
    observations = torch.as_tensor(buffer.observations[:steps])
    with torch.no_grad():
        _, states = model.actor.forward_sequence(observations, torch.zeros(2, 64), torch.as_tensor(starts))
        critic_states = model.critic.encode_sequence(observations, torch.zeros(2, 64), torch.as_tensor(starts))
    assert np.allclose(buffer.actor_states[1:steps], states[:-1].numpy() * (1 - starts[1:, :, None]), atol=1e-5)
    assert np.allclose(buffer.critic_states[1:steps], critic_states[:-1].numpy() * (1 - starts[1:, :, None]), atol=1e-5)


def test_predict_shapes_and_episode_start_resets_the_state():
    env = RBCEnv(**SMALL)
    observation, _ = env.reset(seed=0)
    model = ConvTD3("CnnGruPolicy", env, buffer_size=100, learning_starts=16, seed=0)
    action, state = model.predict(observation, deterministic=True)
    assert action.shape == (10,) and state.shape == (1, 64)
    second, _ = model.predict(observation, state=state, episode_start=np.zeros(1, bool), deterministic=True)
    restarted, _ = model.predict(observation, state=state, episode_start=np.ones(1, bool), deterministic=True)
    assert np.allclose(restarted, action) and not np.allclose(second, action)
    batch, states = model.predict(np.stack([observation] * 3), deterministic=True)
    assert batch.shape == (3, 10) and states.shape == (3, 64)
    feedforward = ConvTD3("CnnPolicy", env, buffer_size=100)
    action, state = feedforward.predict(observation, deterministic=True)
    assert action.shape == (10,) and state is None


@pytest.mark.parametrize("policy", ["CnnPolicy", "CnnGruPolicy"])
def test_learns_saves_loads_and_resumes(policy, tmp_path):
    env = make_convection_vec_env("sb3_convection/RBCSmall-v0", n_envs=2, episode_length=10, seed=0, **SMALL)
    model = ConvTD3(policy, env, learning_starts=40, batch_size=8, buffer_size=1000, seed=0, train_freq=2)
    model.learn(120)
    assert model.num_timesteps == 120 and model._n_updates > 0
    for name in (
        "critic_loss",
        "actor_loss",
        "zero_mean_loss",
        "spatial_smoothness_loss",
        "temporal_smoothness_loss",
        "energy_loss",
    ):
        assert np.isfinite(model.logger.name_to_value[f"train/{name}"])
    observation = env.reset()
    expected, _ = model.predict(observation, deterministic=True)
    model.save(tmp_path / "model")
    model.save_replay_buffer(tmp_path / "buffer")
    loaded = ConvTD3.load(tmp_path / "model", env=env)
    loaded.load_replay_buffer(tmp_path / "buffer")
    assert np.array_equal(loaded.predict(observation, deterministic=True)[0], expected)
    assert loaded.replay_buffer.pos == model.replay_buffer.pos
    loaded.learn(40, reset_num_timesteps=False)
    assert loaded.num_timesteps == 160


def episode_actions(model, env: gym.Env, carry_state: bool) -> tuple[np.ndarray, float]:
    """A deterministic episode's actions and return, the recurrent state carried from step to step or reset at each."""
    observation, _ = env.reset()
    state, start, done, actions, total = None, np.ones(1, dtype=bool), False, [], 0.0
    while not done:
        action, state = model.predict(observation, state=state, episode_start=start, deterministic=True)
        start = np.zeros(1, dtype=bool) if carry_state else np.ones(1, dtype=bool)
        observation, reward, terminated, truncated, _ = env.step(action)
        actions.append(action)
        total, done = total + float(reward), terminated or truncated
    return np.stack(actions), total


def test_evaluate_policy_with_a_recurrent_model():
    env = Monitor(RBCEnv(**SMALL, episode_length=3))
    model = ConvTD3("CnnGruPolicy", env, buffer_size=100, learning_starts=16, seed=0)
    observation, _ = env.reset()
    # predict reads the state it is given: another state gives another action, an episode start none
    first, state = model.predict(observation, deterministic=True)
    kept, _ = model.predict(observation, state=state, episode_start=np.zeros(1, bool), deterministic=True)
    other, _ = model.predict(observation, state=-state, episode_start=np.zeros(1, bool), deterministic=True)
    restarted, _ = model.predict(observation, state=-state, episode_start=np.ones(1, bool), deterministic=True)
    assert not np.allclose(kept, first, rtol=0, atol=1e-4) and not np.allclose(other, kept, rtol=0, atol=1e-4)
    assert np.allclose(restarted, first, rtol=0, atol=1e-6)
    taken = []  # the actions evaluate_policy takes, step by step
    mean_reward, _ = evaluate_policy(model, env, 2, callback=lambda local, _: taken.append(local["actions"][0]))
    carried, carried_return = episode_actions(model, env, carry_state=True)
    forgotten, _ = episode_actions(model, env, carry_state=False)
    # evaluate_policy carries the state through each episode (both episodes start alike, from the baseline),
    # and forgetting it acts otherwise after the first step
    assert np.allclose(np.stack(taken), np.concatenate([carried, carried]), rtol=0, atol=1e-6)
    assert mean_reward == pytest.approx(carried_return, abs=1e-6)  # Monitor rounds returns to 6 decimals
    assert np.allclose(carried[0], forgotten[0], rtol=0, atol=1e-6)
    assert all(np.abs(carried[t] - forgotten[t]).max() > 1e-3 for t in (1, 2))


def test_bad_recurrent_settings_are_rejected():
    env = RBCEnv(**SMALL)
    with pytest.raises(ValueError, match="burn_in"):
        ConvTD3("CnnGruPolicy", env, burn_in=16, sequence_length=16, learning_starts=16)
    with pytest.raises(ValueError, match="learning_starts"):
        ConvTD3("CnnGruPolicy", env, learning_starts=4)


def test_feature_extractor_works_with_stock_td3():
    env = RBCEnv(**SMALL, episode_length=4)
    model = TD3(
        "CnnPolicy",
        env,
        buffer_size=100,
        learning_starts=4,
        batch_size=4,
        seed=0,
        policy_kwargs={"features_extractor_class": FlowCnnExtractor, "normalize_images": False},
    )
    extractors = {"actor": model.actor.features_extractor, "critic": model.critic.features_extractor}
    assert all(isinstance(extractor, FlowCnnExtractor) for extractor in extractors.values())
    # it acts through the extractor, on the observation as it is (float fields, not rescaled as images)
    observations = torch.as_tensor(np.stack([env.reset(seed=0)[0], env.reset(seed=0)[0][:, :, ::-1].copy()]))
    with torch.no_grad():
        actions = model.actor(observations)
        assert torch.allclose(actions, model.actor.mu(extractors["actor"](observations)))
    assert not torch.allclose(actions[0], actions[1], rtol=0, atol=1e-4)  # the mirrored flow: other features
    before = {name: [p.detach().clone() for p in extractor.parameters()] for name, extractor in extractors.items()}
    model.learn(8)
    assert model._n_updates >= 4
    # the updates train the extractors: the actor's through the actor loss, the critic's through the TD loss
    for name, extractor in extractors.items():
        changed = [not torch.equal(p, q) for p, q in zip(before[name], extractor.parameters(), strict=True)]
        assert all(changed), f"the {name}'s extractor kept {changed.count(False)} of its tensors"


def test_window_features_reuse_the_following_observation_only_where_it_is_the_next_one():
    env = make_convection_vec_env("sb3_convection/RBCSmall-v0", n_envs=1, episode_length=3, **SMALL)
    model = ConvTD3("CnnGruPolicy", env, learning_starts=16, buffer_size=100, seed=0)
    model.learn(20)
    data = model.replay_buffer.sample_sequences(32, 16)
    assert data.episode_starts[1:].any()  # some windows hold an episode end
    with torch.no_grad():
        features, next_features = window_features(model.critic_target, data)
        assert torch.allclose(next_features, model.critic_target.encode(data.next_observations), atol=1e-6)
        assert torch.allclose(features, model.critic_target.encode(data.observations))


def test_the_paper_task_in_a_batched_vec_env_of_sixteen():
    env = make_convection_vec_env("sb3_convection/RBC-v0", n_envs=16, compile=False)
    model = ConvTD3("CnnPolicy", env, buffer_size=1000, learning_starts=16, batch_size=16)
    model.learn(32)
    assert model.num_timesteps == 32 and model.replay_buffer.observations.shape[1:] == (16, 4, 32, 48)


def test_progress_bar_and_tensorboard_logging(tmp_path):
    env = RBCEnv(**SMALL, episode_length=4)
    model = ConvTD3("CnnPolicy", env, buffer_size=100, learning_starts=4, batch_size=4, tensorboard_log=str(tmp_path))
    model.learn(12, progress_bar=True)
    assert list(tmp_path.glob("ConvTD3_1/events.out.tfevents.*"))


@pytest.mark.parametrize("coef", [0.0, 0.05])
def test_the_preactivation_loss_brings_a_saturated_actor_back(coef):
    model = ConvTD3(
        "MlpPolicy",
        "Pendulum-v1",
        learning_starts=50,
        batch_size=32,
        learning_rate=0.05,
        policy_kwargs={"net_arch": [16]},
        preactivation_coef=coef,
        seed=0,
    )
    with torch.no_grad():
        model.actor.mu[-2].bias.fill_(12.0)  # every output saturated: tanh rounds to exactly 1
    before = [p.detach().clone() for p in model.actor.parameters()]
    model.learn(50 + 400)  # 400 gradient steps, 200 of them actor updates
    observations = torch.as_tensor(model.replay_buffer.observations[:450, 0])
    with torch.no_grad():
        outputs = model.actor(observations)
    logged = model.logger.name_to_value
    if coef == 0:
        # the critic's gradient and the paper's action losses all pass through tanh' = 0: the actor never moves
        assert all(torch.equal(p, q) for p, q in zip(before, model.actor.parameters(), strict=True))
        assert torch.all(outputs == 1.0) and logged["train/saturated_fraction"] == 1.0
        assert "train/preactivation_loss" not in logged
    else:
        assert (outputs.abs() > 0.99).float().mean() < 0.5
        assert np.isfinite(logged["train/preactivation_loss"]) and logged["train/saturated_fraction"] < 1.0


def test_the_preactivation_loss_in_recurrent_updates():
    env = make_convection_vec_env("sb3_convection/RBCSmall-v0", n_envs=2, episode_length=10, seed=0, **SMALL)
    windows = {"sequence_length": 4, "burn_in": 1}
    model = ConvTD3(
        "CnnGruPolicy", env, learning_starts=8, batch_size=4, buffer_size=100, seed=0, preactivation_coef=0.1, **windows
    )
    model.learn(12)
    assert model._n_updates > 0
    assert np.isfinite(model.logger.name_to_value["train/preactivation_loss"])
    assert 0.0 <= model.logger.name_to_value["train/saturated_fraction"] <= 1.0
