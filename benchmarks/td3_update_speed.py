"""Training cost of ConvTD3 and MADDPG: seconds per gradient step, and per environment step of collection.

    python benchmarks/td3_update_speed.py [--quick] [--batch-size 64] [--maddpg-batch-size 32] [--n-envs 1 16]
                                          [--output PATH]

* update: ``ConvTD3.train`` on a replay buffer pre-filled with random transitions of the paper's
  observation shape (4 x 32 x 48, 10 actions), at the paper's batch size (64 transitions; for
  ``CnnGruPolicy`` 64 windows of 16 steps, 4 of them burn-in), policy delay 2 (so half the steps also
  update the actor); the median over rounds of the mean seconds per gradient step;
* MADDPG update: ``MADDPG.train`` on a replay buffer of random agent blocks of ``rbc_marl_v0``'s shapes
  (10 agents, 4 x 32 x 15 patches, a 4 x 32 x 48 global state), at the paper's batch size (32 blocks, so
  320 actor evaluations; for ``CnnGruPolicy`` 32 windows of 16 steps of whole blocks, 4 of them burn-in),
  policy delay 2; the same statistic;
* collection: ``ConvTD3.learn`` with every step in the warm-up (no updates) on the batched VecEnv of
  ``sb3_convection/RBC-v0`` (compiled solver), seconds per environment step, and the share of it spent in
  the networks (the recurrent policy runs its actor and critic GRUs at every step).

Writes a JSON file and a markdown table beside it, with the thread count.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3.common.logger import configure

import sb3_convection  # noqa: F401  (registers the environments)
from sb3_convection.common.buffers import SequenceReplayBuffer
from sb3_convection.conv_td3 import ConvTD3
from sb3_convection.envs import make_convection_vec_env, make_marl_vec_env
from sb3_convection.envs.rbc_env import action_space, observation_space
from sb3_convection.envs.task import ConvectionTask
from sb3_convection.maddpg import MADDPG
from results_io import save_results

POLICIES = ("CnnPolicy", "CnnGruPolicy")


def parse_args() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--batch-size", type=int, default=64)
    parser.add_argument("--maddpg-batch-size", type=int, default=32, help="agent blocks (or windows of blocks)")
    parser.add_argument("--gradient-steps", type=int, default=10, help="gradient steps per timed round")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--n-envs", type=int, nargs="+", default=[1, 16], help="VecEnv sizes for the collection timing")
    parser.add_argument("--collection-steps", type=int, default=4, help="vector steps per collection timing")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--quick", action="store_true", help="2 gradient steps x 2 rounds, collection at n_envs 1 only")
    parser.add_argument("--output", type=Path, default=Path(__file__).parent / "results" / "td3_update_speed.json")
    return parser.parse_args()


class OfflineEnv(gym.Env):
    """The paper's spaces without a simulation: the update timing needs only the shapes."""

    def __init__(self) -> None:
        task = ConvectionTask()
        self.observation_space = observation_space(task)
        self.action_space = action_space(task.n_segments)

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        return self.observation_space.sample(), {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        return self.observation_space.sample(), 0.0, False, False, {}


def fill(model: ConvTD3, transitions: int, rng: np.random.Generator) -> None:
    buffer = model.replay_buffer
    shape = model.observation_space.shape
    for step in range(transitions):
        if isinstance(buffer, SequenceReplayBuffer):
            hidden = rng.standard_normal((1, buffer.hidden_size)).astype(np.float32)
            buffer.set_recurrent_inputs(hidden, hidden, np.array([float(step % 200 == 0)]))
        observation = rng.standard_normal((1, *shape)).astype(np.float32)
        buffer.add(observation, observation, rng.uniform(-1, 1, (1, 10)), rng.standard_normal(1), np.zeros(1), [{}])


def time_updates(policy: str, args: argparse.Namespace) -> dict:
    model = ConvTD3(policy, OfflineEnv(), batch_size=args.batch_size, buffer_size=2000, learning_starts=16, seed=0)
    model.set_logger(configure(None, []))
    fill(model, 1000, np.random.default_rng(0))
    model.train(gradient_steps=2, batch_size=args.batch_size)  # warm-up
    rounds = []
    for _ in range(args.repeats):
        start = time.perf_counter()
        model.train(gradient_steps=args.gradient_steps, batch_size=args.batch_size)
        rounds.append((time.perf_counter() - start) / args.gradient_steps)
    return {"policy": policy, "seconds_per_gradient_step": statistics.median(rounds), "rounds": rounds}


def fill_blocks(model: MADDPG, steps: int, rng: np.random.Generator) -> None:
    buffer = model.replay_buffer
    rows, flows = buffer.n_envs, buffer.n_flows
    state_shape = model.policy_kwargs["state_space"].shape
    for step in range(steps):
        if isinstance(buffer, SequenceReplayBuffer):
            hidden = rng.standard_normal((rows, buffer.hidden_size)).astype(np.float32)
            buffer.set_recurrent_inputs(hidden, np.zeros((rows, 0), np.float32), np.full(rows, float(step % 200 == 0)))
        states = rng.standard_normal((flows, *state_shape)).astype(np.float32)
        buffer.set_global_states(states, states)
        observations = rng.standard_normal((rows, *model.observation_space.shape)).astype(np.float32)
        buffer.add(
            observations, observations, rng.uniform(-1, 1, (rows, 1)), rng.standard_normal(rows), np.zeros(rows), [{}] * rows
        )


def time_maddpg_updates(policy: str, args: argparse.Namespace) -> dict:
    env = make_marl_vec_env(1, compile=False)  # the paper's multi-agent spaces; never stepped
    batch_size = args.maddpg_batch_size
    model = MADDPG(policy, env, batch_size=batch_size, buffer_size=2000 * env.num_envs, learning_starts=160, seed=0)
    model.set_logger(configure(None, []))
    fill_blocks(model, 1000, np.random.default_rng(0))
    model.train(gradient_steps=2, batch_size=batch_size)  # warm-up
    rounds = []
    for _ in range(args.repeats):
        start = time.perf_counter()
        model.train(gradient_steps=args.gradient_steps, batch_size=batch_size)
        rounds.append((time.perf_counter() - start) / args.gradient_steps)
    return {"policy": policy, "seconds_per_gradient_step": statistics.median(rounds), "rounds": rounds}


def time_collection(policy: str, n_envs: int, args: argparse.Namespace) -> dict:
    env = make_convection_vec_env("sb3_convection/RBC-v0", n_envs=n_envs, seed=0)
    steps = args.collection_steps * n_envs
    model = ConvTD3(policy, env, learning_starts=10**9, buffer_size=max(64, 4 * steps), seed=0)
    model.learn(3 * n_envs)  # warm-up: compilation, and the recompilation once the solver has a step history
    network_seconds = []
    sample_action = model._sample_action

    def timed_sample_action(*call_args, **call_kwargs):
        start = time.perf_counter()
        result = sample_action(*call_args, **call_kwargs)
        network_seconds.append(time.perf_counter() - start)
        return result

    model._sample_action = timed_sample_action  # type: ignore[method-assign]
    start = time.perf_counter()
    model.learn(steps, reset_num_timesteps=False)
    elapsed = time.perf_counter() - start
    return {
        "policy": policy,
        "n_envs": n_envs,
        "seconds_per_env_step": elapsed / steps,
        "network_share": sum(network_seconds) / elapsed,
    }


def markdown(results: dict) -> str:
    lines = [
        f"ConvTD3 training cost, {results['machine']}, {results['threads']} thread(s), torch {results['torch']}, "
        f"batch size {results['batch_size']}",
        "",
        "| policy | s / gradient step |",
        "|---|---|",
        *(f"| {row['policy']} | {row['seconds_per_gradient_step']:.4f} |" for row in results["updates"]),
        "",
        "| policy | n_envs | s / env step of collection | networks' share |",
        "|---|---|---|---|",
        *(
            f"| {row['policy']} | {row['n_envs']} | {row['seconds_per_env_step']:.4f} | {100 * row['network_share']:.1f} % |"
            for row in results["collection"]
        ),
        "",
        f"MADDPG (10 agents, shared actor, centralised critic), batch size {results['maddpg_batch_size']} agent blocks",
        "",
        "| policy | s / gradient step |",
        "|---|---|",
        *(f"| {row['policy']} | {row['seconds_per_gradient_step']:.4f} |" for row in results["maddpg_updates"]),
    ]
    return "\n".join(lines)


def main() -> None:
    args = parse_args()
    if args.quick:
        args.gradient_steps, args.repeats, args.n_envs, args.collection_steps = 2, 2, [1], 2
    torch.set_num_threads(args.threads)
    updates = [time_updates(policy, args) for policy in POLICIES]
    for row in updates:
        print(json.dumps(row))
    collection = [time_collection(policy, n_envs, args) for policy in POLICIES for n_envs in args.n_envs]
    for row in collection:
        print(json.dumps(row))
    maddpg_updates = [time_maddpg_updates(policy, args) for policy in POLICIES]
    for row in maddpg_updates:
        print(json.dumps(row))
    results = {
        "machine": f"{platform.machine()} (cpu)",
        "threads": torch.get_num_threads(),
        "torch": torch.__version__,
        "batch_size": args.batch_size,
        "sequence_length": 16,
        "burn_in": 4,
        "updates": updates,
        "collection": collection,
        "maddpg_batch_size": args.maddpg_batch_size,
        "maddpg_updates": maddpg_updates,
    }
    save_results(args.output, results, markdown(results))


if __name__ == "__main__":
    main()
