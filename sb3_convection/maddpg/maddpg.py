"""MADDPG (Lowe et al. 2017) for the multi-agent convection task: one actor shared by all agents, a centralised critic.

Centralised training, decentralised execution (paper, sections 3 and 3.2). The environment is a
multi-agent VecEnv with one row per agent, row ``i`` being agent ``i % N`` of flow ``i // N``
(:func:`sb3_convection.envs.make_marl_vec_env`, or a PettingZoo env through
:func:`sb3_convection.common.make_supersuit_vec_env`); it gives ``n_agents``, ``global_states()`` (the
flows' full observations) and, where a flow's episode ended, ``terminal_state`` in its rows' infos.

* **Actor**: one network for all agents, applied row by row to each agent's local patch, so agent ``j``'s
  action depends on its own observation (and its own GRU state) only; collection, ``predict`` and
  deployment are decentralised. The actors are in :mod:`sb3_convection.maddpg.policies`.
* **Critic**: ``Q_j(s, a_1..a_N)`` of every agent ``j`` from the flow's global state ``s`` and the joint
  action, twin heads (:class:`~sb3_convection.maddpg.policies.CentralisedCritic`). Agent ``j``'s reward is
  its own (eq. 11: the shared global term and ``beta`` times its local Nusselt number), and the critic
  learns each agent's return: ``y_j = r_j + gamma (1 - d) min_i Q'_i,j(s', a')`` with ``a'_k`` the target
  actor's action on agent ``k``'s next observation plus clipped noise.
* **Actor objective**: the shared actor acts for all ``N`` agents of a block on their own observations,
  and its loss is ``-mean_j Q_j(s, pi(o_1)..pi(o_N))`` (first head) over agents and blocks, plus the
  auxiliary action losses on that joint action (zero mean, spatial and temporal smoothness, energy; the
  paper's MADDPG weights 0.1, 0.05, 0.025 and 0.1 by default), each logged as ``train/<name>_loss``. So
  every agent's gradient comes from the centralised critic evaluated at the *current* actions of all
  agents: the gradient of the team's return (the centralised policy gradient of FACMAC, Peng et al. 2021).
  Lowe et al.'s per-agent form puts the other agents' *replayed* actions into the critic instead; those
  carry their exploration noise, so each agent learns to hedge against its partners' noise, as
  independent learners do. ``tests/test_maddpg.py`` checks the difference on a cooperative task where
  independent learners keep a bias; the measurements are in ``docs/algorithms.md``.
* **TD3's devices** (so it is MATD3-flavoured MADDPG): twin critics with the minimum in the target,
  target policy smoothing, delayed actor and target updates; gradients clipped to ``max_grad_norm``.
* **Replay**: whole agent blocks, all ``N`` agents of one flow at one step
  (:class:`~sb3_convection.common.buffers.AgentBlockReplayBuffer`); ``batch_size`` counts blocks (the
  paper's 32). With ``CnnGruPolicy`` every agent's GRU state is carried through collection (as in ConvTD3),
  stored, and updates use windows of ``sequence_length`` steps of whole blocks
  (:class:`~sb3_convection.common.buffers.AgentBlockSequenceReplayBuffer`): the actors start from their
  stored states, the first ``burn_in`` steps only warm the states up (R2D2), and the target actor runs
  over the same window, then one step further on each next observation. The critic is feed-forward and is
  trained on the window's steps after the burn-in. With ``n_steps > 1`` (feed-forward policies) the buffer
  sums each agent's rewards over up to ``n_steps`` steps of its flow's episode and the critic bootstraps
  from the state after them with ``gamma ** m``; the temporal-smoothness pair stays one step apart.

Time steps, ``learning_starts`` and ``buffer_size`` count VecEnv rows (agent transitions), as SB3 counts
environments: one vector step of ``F`` flows of ``N`` agents is ``F N`` steps. Frame stacking (the paper's
``k = 4`` variant) is SB3's ``VecFrameStack`` around the VecEnv; the critic still sees the current state.
"""

from __future__ import annotations

import warnings
from typing import Any, ClassVar, TypeVar

import numpy as np
import torch
import torch.nn.functional as F
from gymnasium import spaces
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.noise import ActionNoise
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv, Schedule
from stable_baselines3.common.vec_env import VecEnv
from torch.profiler import record_function

from sb3_convection.common.action_losses import recorded_preactivations
from sb3_convection.common.buffers import (
    AgentBlockReplayBuffer,
    AgentBlockSamples,
    AgentBlockSequenceReplayBuffer,
    AgentBlockStorage,
)
from sb3_convection.common.recurrent.windows import burn_in_actor, temporal_pair_mask, window_features
from sb3_convection.conv_td3 import ConvTD3
from sb3_convection.maddpg.policies import CentralisedCritic, CnnGruPolicy, CnnPolicy, MlpPolicy

Tensor = torch.Tensor
SelfMADDPG = TypeVar("SelfMADDPG", bound="MADDPG")


def multi_agent_spaces(env: VecEnv) -> tuple[int, spaces.Box]:
    """``n_agents`` and the global state's space of a multi-agent VecEnv; a ``ValueError`` for any other env."""
    expected = (
        "MADDPG needs a multi-agent VecEnv with one row per agent, n_agents and global_states() "
        "(sb3_convection.envs.make_marl_vec_env, or sb3_convection.common.make_supersuit_vec_env of an env with state())"
    )
    try:
        n_agents, states = int(env.n_agents), np.asarray(env.global_states())
    except (AttributeError, NotImplementedError) as error:
        raise ValueError(f"{expected}; got {type(env).__name__} ({error})") from None
    if n_agents < 1 or env.num_envs % n_agents or states.shape[0] != env.num_envs // n_agents:
        raise ValueError(f"{expected}; got {env.num_envs} rows, n_agents={n_agents} and global states of shape {states.shape}")
    if not isinstance(env.action_space, spaces.Box) or env.action_space.shape != (1,):
        raise ValueError(f"MADDPG needs one continuous action per agent (a Box of shape (1,)), got {env.action_space}")
    return n_agents, spaces.Box(-np.inf, np.inf, states.shape[1:], dtype=np.float32)


class MADDPG(ConvTD3):
    """MADDPG with a shared actor and a centralised critic (module docstring); ConvTD3's API and arguments.

    :param policy: ``"CnnPolicy"``, ``"CnnGruPolicy"``, ``"MlpPolicy"`` or a policy class.
    :param env: a multi-agent VecEnv (module docstring).
    :param learning_rate: of actor and critic (paper: 1e-3).
    :param buffer_size: replay capacity in agent transitions (VecEnv rows).
    :param learning_starts: agent transitions of random actions before learning.
    :param batch_size: agent blocks per update (paper: 32); windows of blocks with ``CnnGruPolicy``.
    :param tau: target update rate (paper: 0.005).
    :param gamma: discount (paper: 0.99).
    :param train_freq: as SB3's (vector steps by default).
    :param gradient_steps: as SB3's.
    :param action_noise: exploration noise (``DecayingNormalActionNoise`` for the paper's schedule).
    :param replay_buffer_class: an ``AgentBlockReplayBuffer`` (``AgentBlockSequenceReplayBuffer`` with
        ``CnnGruPolicy``); chosen when ``None``.
    :param replay_buffer_kwargs: its keyword arguments.
    :param policy_delay: critic updates per actor update (TD3).
    :param target_policy_noise: standard deviation of the target smoothing noise (TD3).
    :param target_noise_clip: its clip (TD3).
    :param zero_mean_coef: weight of the zero-mean loss on the joint action (paper: 0.1).
    :param spatial_smoothness_coef: weight of the spatial smoothness loss between neighbouring agents (paper: 0.05).
    :param temporal_smoothness_coef: weight of the temporal smoothness loss (paper: 0.025).
    :param energy_coef: weight of the action energy loss (paper: 0.1).
    :param periodic_smoothness: include the pair of the last and the first agent in the spatial loss.
    :param preactivation_coef: weight of the loss on the actor's values before its tanh, as ConvTD3's (not the
        paper's; off by default).
    :param max_grad_norm: gradient clipping of actor and critic (paper: 0.75); ``None`` disables it.
    :param sequence_length: window length ``L`` of recurrent updates (paper: 16).
    :param burn_in: steps at the start of each window without gradient (paper: 4).
    :param n_steps: n-step returns, as SB3's ``TD3`` (feed-forward policies only): the critic's target sums
        each agent's rewards over up to ``n_steps`` steps before bootstrapping, so values travel ``n_steps``
        steps per backup instead of one. Not the paper's (which gives no such setting); off (1) by default.
    Others as SB3's ``TD3``, but for ``optimize_memory_usage``, which the agent-block buffers do not offer.
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {
        "CnnPolicy": CnnPolicy,
        "CnnGruPolicy": CnnGruPolicy,
        "MlpPolicy": MlpPolicy,
    }
    critic: CentralisedCritic
    critic_target: CentralisedCritic

    def __init__(
        self,
        policy: str | type[BasePolicy],
        env: GymEnv | str,
        learning_rate: float | Schedule = 1e-3,
        buffer_size: int = 1_000_000,
        learning_starts: int = 100,
        batch_size: int = 32,
        tau: float = 0.005,
        gamma: float = 0.99,
        train_freq: int | tuple[int, str] = 1,
        gradient_steps: int = 1,
        action_noise: ActionNoise | None = None,
        replay_buffer_class: type[ReplayBuffer] | None = None,
        replay_buffer_kwargs: dict[str, Any] | None = None,
        policy_delay: int = 2,
        target_policy_noise: float = 0.2,
        target_noise_clip: float = 0.5,
        zero_mean_coef: float = 0.1,
        spatial_smoothness_coef: float = 0.05,
        temporal_smoothness_coef: float = 0.025,
        energy_coef: float = 0.1,
        periodic_smoothness: bool = True,
        preactivation_coef: float = 0.0,
        max_grad_norm: float | None = 0.75,
        sequence_length: int = 16,
        burn_in: int = 4,
        n_steps: int = 1,
        stats_window_size: int = 100,
        tensorboard_log: str | None = None,
        policy_kwargs: dict[str, Any] | None = None,
        verbose: int = 0,
        seed: int | None = None,
        device: torch.device | str = "auto",
        _init_setup_model: bool = True,
    ) -> None:
        super().__init__(
            policy,
            env,
            learning_rate=learning_rate,
            buffer_size=buffer_size,
            learning_starts=learning_starts,
            batch_size=batch_size,
            tau=tau,
            gamma=gamma,
            train_freq=train_freq,
            gradient_steps=gradient_steps,
            action_noise=action_noise,
            replay_buffer_class=replay_buffer_class,
            replay_buffer_kwargs=replay_buffer_kwargs,
            policy_delay=policy_delay,
            target_policy_noise=target_policy_noise,
            target_noise_clip=target_noise_clip,
            zero_mean_coef=zero_mean_coef,
            spatial_smoothness_coef=spatial_smoothness_coef,
            temporal_smoothness_coef=temporal_smoothness_coef,
            energy_coef=energy_coef,
            periodic_smoothness=periodic_smoothness,
            preactivation_coef=preactivation_coef,
            max_grad_norm=max_grad_norm,
            sequence_length=sequence_length,
            burn_in=burn_in,
            n_steps=n_steps,
            stats_window_size=stats_window_size,
            tensorboard_log=tensorboard_log,
            policy_kwargs=policy_kwargs,
            verbose=verbose,
            seed=seed,
            device=device,
            _init_setup_model=False,
        )
        self._last_global_states: np.ndarray | None = None
        if _init_setup_model:
            self._setup_model()

    @property
    def n_agents(self) -> int:
        return int(self.policy_kwargs["n_agents"])

    def _setup_model(self) -> None:
        if self.env is not None:
            n_agents, state_space = multi_agent_spaces(self.env)
            saved = {key: self.policy_kwargs[key] for key in ("n_agents", "state_space") if key in self.policy_kwargs}
            if saved and saved != {"n_agents": n_agents, "state_space": state_space}:
                raise ValueError(f"the env has {n_agents} agents and states {state_space}; the model was made for {saved}")
            self.policy_kwargs = {**self.policy_kwargs, "n_agents": n_agents, "state_space": state_space}
        block_buffer = AgentBlockSequenceReplayBuffer if self.recurrent else AgentBlockReplayBuffer
        if self.replay_buffer_class is None:
            self.replay_buffer_class = block_buffer
        if not issubclass(self.replay_buffer_class, block_buffer):
            raise ValueError(f"MADDPG with {self.policy_class.__name__} needs a {block_buffer.__name__}")
        self.replay_buffer_kwargs = {
            "n_agents": self.n_agents,
            "state_space": self.policy_kwargs["state_space"],
            "seed": self.seed,
            **({"n_steps": self.n_steps, "gamma": self.gamma} if self.n_steps > 1 else {}),
            **self.replay_buffer_kwargs,
        }
        with warnings.catch_warnings():
            # SB3 sets n-step returns up for its own buffers only and warns about any other; this one has them
            warnings.filterwarnings("ignore", message=r"`n_steps=\d+` is ignored because a custom", category=UserWarning)
            super()._setup_model()

    def set_env(self, env: GymEnv, force_reset: bool = True) -> None:
        n_agents, state_space = multi_agent_spaces(env)  # a multi-agent VecEnv already, which SB3 leaves as it is
        if (n_agents, state_space) != (self.n_agents, self.policy_kwargs["state_space"]):
            raise ValueError(f"the env has {n_agents} agents and states {state_space}; the model was made for others")
        super().set_env(env, force_reset)

    def _on_environment_reset(self) -> None:
        super()._on_environment_reset()
        self._last_global_states = self.env.global_states()

    # ----------------------------------------------------------------------------------------------
    # collection
    def _store_transition(
        self,
        replay_buffer: ReplayBuffer,
        buffer_action: np.ndarray,
        new_obs: np.ndarray | dict[str, np.ndarray],
        reward: np.ndarray,
        dones: np.ndarray,
        infos: list[dict[str, Any]],
    ) -> None:
        states = self.env.global_states()  # after the automatic resets of finished flows
        next_states = states.copy()
        for flow in np.flatnonzero(np.asarray(dones).reshape(-1, self.n_agents).any(axis=1)):
            if "terminal_state" not in infos[flow * self.n_agents]:
                raise ValueError(f"flow {flow} ended without a terminal_state in its infos: not a multi-agent VecEnv")
            next_states[flow] = infos[flow * self.n_agents]["terminal_state"]
        assert isinstance(replay_buffer, AgentBlockStorage)
        replay_buffer.set_global_states(self._last_global_states, next_states)
        super()._store_transition(replay_buffer, buffer_action, new_obs, reward, dones, infos)
        self._last_global_states = states

    # ----------------------------------------------------------------------------------------------
    # updates
    def _critic_targets(self, data: AgentBlockSamples, next_actions: Tensor, steps: slice = slice(None)) -> Tensor:
        """``r_j + gamma (1 - d) min_i Q'_i,j(s', a')`` for the blocks (of the window's ``steps``), ``(..., N)``.

        With n-step samples ``r_j`` is the sum over the steps and ``gamma`` the sample's ``discounts``.
        """
        next_states = data.next_states[steps].reshape(-1, *self.critic.observation_space.shape)
        q_heads = self.critic_target(next_states, next_actions.reshape(-1, self.n_agents))
        next_q = torch.stack(q_heads).amin(dim=0).view_as(next_actions)
        discounts = self.gamma if data.discounts is None else data.discounts
        return data.rewards[steps] + (1 - data.dones[steps]) * discounts * next_q

    def _critic_update(self, states: Tensor, actions: Tensor, targets: Tensor) -> float:
        """One critic step on states ``(B, *state)``, joint actions and targets ``(B, N)``."""
        with record_function("update/critic"):
            critic_loss = sum(F.mse_loss(q, targets) for q in self.critic(states, actions))
            self._optimize(self.critic, critic_loss)
        return float(critic_loss.detach())

    def _actor_update(
        self,
        states: Tensor,
        actions: Tensor,
        previous: Tensor,
        mask: Tensor | None = None,
        preactivations: list[Tensor] | None = None,
    ) -> dict[str, float]:
        """One actor step: ``-mean_j Q_j`` of the actor's joint actions plus their action losses.

        :param states: global states ``(B, *state)``.
        :param actions: the actor's joint actions ``(..., N)`` with ``B`` blocks in all.
        :param previous: the actor's joint actions at the neighbouring steps (temporal smoothness).
        :param mask: valid temporal pairs (windows).
        :param preactivations: the actor's values before its tanh in the forwards that computed ``actions`` (and,
            feed-forward, ``previous``) with gradient.
        """
        with torch.no_grad(), record_function("update/critic_features_for_actor"):
            features = self.critic.encode(states)  # after the critic's step, as in TD3; no gradient to the trunk
        with record_function("update/actor_loss_backward_step"):
            q_values = self.critic.first_head(features, actions.reshape(-1, self.n_agents))
            loss, logs = self._actor_loss(q_values, actions, previous, mask, preactivations)
            self._optimize(self.actor, loss)
        self._update_targets()
        return logs

    def _train_on_transitions(self, batch_size: int, update_actor: bool) -> dict[str, float]:
        data = self.replay_buffer.sample_blocks(batch_size, env=self._vec_normalize_env)
        agents = data.rewards.shape
        with torch.no_grad(), record_function("update/targets"):
            next_actions = self.actor_target(data.next_observations.flatten(0, 1)).view(agents)
            target_q = self._critic_targets(data, self._smoothed_target_actions(next_actions))
        logs = {"critic_loss": self._critic_update(data.states, data.actions.view(agents), target_q)}
        if update_actor:
            # one forward for both: the action on the next observation is the temporal-smoothness partner
            following = data.next_observations if data.following_observations is None else data.following_observations
            observations = torch.cat((data.observations, following)).flatten(0, 1)
            with (
                record_function("update/actor_forward"),
                recorded_preactivations(self.actor, self._penalises_preactivations) as preactivations,
            ):
                actions, next_policy_actions = self.actor(observations).view(2, *agents)
            logs.update(self._actor_update(data.states, actions, next_policy_actions, None, preactivations))
        return logs

    def _train_on_windows(self, batch_size: int, update_actor: bool) -> dict[str, float]:
        data = self.replay_buffer.sample_block_windows(batch_size, self.sequence_length, env=self._vec_normalize_env)
        assert data.episode_starts is not None and data.actor_states is not None
        shape, burn = data.rewards.shape, self.burn_in  # (L, B, N)
        starts = data.episode_starts.flatten(1, 2)  # one sequence per agent of each block: (L, B N)
        actor_states = data.actor_states.flatten(0, 1)
        with torch.no_grad(), record_function("update/targets"):
            # the target actor runs over the window from the stored states, then one step further on each
            # next observation from the state after the step it follows
            features, next_features = window_features(self.actor_target, data)
            target_states = self.actor_target.core(features.flatten(1, 2), actor_states, starts)[burn:]
            next_states = self.actor_target.core.step(next_features[burn:].flatten(0, 2), target_states.flatten(0, 1))
            next_actions = self.actor_target.mu(next_states).view(shape[0] - burn, *shape[1:])
            target_q = self._critic_targets(data, self._smoothed_target_actions(next_actions), slice(burn, None))
        states = data.states[burn:].flatten(0, 1)
        stored_actions = data.actions[burn:].view(target_q.shape)
        logs = {"critic_loss": self._critic_update(states, stored_actions.flatten(0, 1), target_q.flatten(0, 1))}
        if update_actor:
            observations = data.observations.flatten(1, 2)
            with record_function("update/actor_forward"):
                actor_states, previous = burn_in_actor(self.actor, observations, actor_states, starts, burn)
                with recorded_preactivations(self.actor, self._penalises_preactivations) as preactivations:
                    actions, _ = self.actor.forward_sequence(observations[burn:], actor_states, starts[burn:])
            actions = actions.view(target_q.shape)
            previous_actions = torch.cat((previous.view(1, *shape[1:]), actions[:-1]))
            mask = temporal_pair_mask(data.episode_starts[:, :, 0], burn)
            logs.update(self._actor_update(states, actions, previous_actions, mask, preactivations))
        return logs

    def learn(
        self: SelfMADDPG,
        total_timesteps: int,
        callback: Any = None,
        log_interval: int = 4,
        tb_log_name: str = "MADDPG",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfMADDPG:
        return super().learn(
            total_timesteps=total_timesteps,
            callback=callback,
            log_interval=log_interval,
            tb_log_name=tb_log_name,
            reset_num_timesteps=reset_num_timesteps,
            progress_bar=progress_bar,
        )
