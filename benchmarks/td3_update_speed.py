"""Training cost of ConvTD3 and MADDPG: seconds per gradient step, and per environment step of collection.

    python benchmarks/td3_update_speed.py [--quick] [--batch-size 64] [--maddpg-batch-size 32] [--n-envs 1 16]
                                          [--device cpu] [--compare-ref DIR] [--output PATH]

* update: ``ConvTD3.train`` on a replay buffer pre-filled with random transitions of the paper's
  observation shape (4 x 32 x 48, 10 actions), at the paper's batch size (64 transitions; for
  ``CnnGruPolicy`` 64 windows of 16 steps, 4 of them burn-in), policy delay 2 (so half the steps also
  update the actor); the median over rounds of the mean seconds per gradient step;
* MADDPG update: ``MADDPG.train`` on a replay buffer of random agent blocks of ``rbc_marl_v0``'s shapes
  (10 agents, 4 x 32 x 15 patches, a 4 x 32 x 48 global state), at the paper's batch size (32 blocks, so
  320 actor evaluations; for ``CnnGruPolicy`` 32 windows of 16 steps of whole blocks, 4 of them burn-in),
  policy delay 2; the same statistic;
* ConvTD3's recurrent policy is also timed with one encoder for actor and critic (``CnnGruPolicy+shared``:
  ``policy_kwargs={"share_features_extractor": True}``, off by default, not the paper's), and the JSON gains
  ``ratio_shared_encoder_to_feedforward``;
* the update configurations (two algorithms, two policies, and the shared encoder) live in one worker process each version
  and take turns: every round times ``--gradient-steps`` steps of each in turn, so a load that drifts
  during the run reaches all of them alike; the JSON has every round and, per algorithm,
  ``ratio_recurrent_to_feedforward`` (of the medians);
* ``--compare-ref DIR``: ``DIR`` holds another version of the package (``git archive <commit>
  sb3_convection | tar -x -C DIR``, and the commit in ``DIR/REVISION``); its four configurations take
  their turns in the same rounds in a worker of their own, and the JSON gains its figures and the
  speed-up of this version over it;
* the encoder floor of each configuration (``encoder_floor``): the observations that each network's
  features extractor encodes per gradient step, counted by hooks over two steps (one with the actor's
  update), each priced at that extractor's measured seconds per observation, forward without gradient
  (the target networks, the burn-in and the critic's features for the actor's loss) or forward and
  backward (the passes that the losses train), the prices measured in every round right after the
  configuration's steps, so that they meet the same load; the median over the rounds. It is what an
  update with these losses costs in its extractors alone, whatever else it saves. The JSON gains
  ``least_ratio_these_losses_allow`` per algorithm, the median over the rounds of the recurrent floor over
  the feed-forward step: no recurrent update with the same losses, windows and batch sizes can bring
  ``ratio_recurrent_to_feedforward`` below it unless the feed-forward step gets slower;
* collection: ``ConvTD3.learn`` with every step in the warm-up (no updates) on the batched VecEnv of
  ``sb3_convection/RBC-v0`` (compiled solver), seconds per environment step, and the share of it spent in
  the networks (the recurrent policy runs its actor and critic GRUs at every step).

Writes a JSON file and a markdown table beside it, with the thread count. ``--device cuda`` times the
updates and the networks of the collection on a GPU (the simulation stays where the environment puts it).
"""

from __future__ import annotations

import argparse
import copy
import json
import os
import platform
import statistics
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3.common.logger import configure

import sb3_convection  # noqa: F401  (registers the environments)
from sb3_convection.common.buffers import SequenceReplayBuffer
from sb3_convection.common.torch_layers import CPU_CHUNK_SIZE
from sb3_convection.conv_td3 import ConvTD3
from sb3_convection.envs import make_convection_vec_env, make_marl_vec_env
from sb3_convection.envs.rbc_env import action_space, observation_space
from sb3_convection.envs.task import ConvectionTask
from sb3_convection.maddpg import MADDPG
from results_io import markdown_table, save_results

POLICIES = ("CnnPolicy", "CnnGruPolicy")
ALGORITHMS = ("ConvTD3", "MADDPG")
# ConvTD3's recurrent policy with one encoder for actor and critic (share_features_extractor, off by default)
SHARED_ENCODER = "CnnGruPolicy+shared"
CONFIGURATIONS = {"ConvTD3": (*POLICIES, SHARED_ENCODER), "MADDPG": POLICIES}


def parse_args() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--batch-size", type=int, default=64)
    parser.add_argument("--maddpg-batch-size", type=int, default=32, help="agent blocks (or windows of blocks)")
    parser.add_argument("--gradient-steps", type=int, default=10, help="gradient steps per timed round")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--n-envs", type=int, nargs="+", default=[1, 16], help="VecEnv sizes for the collection timing")
    parser.add_argument("--collection-steps", type=int, default=4, help="vector steps per collection timing")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--device", default="cpu", help="torch device of the networks")
    parser.add_argument("--compare-ref", type=Path, help="a directory holding another version of sb3_convection")
    parser.add_argument("--serve", action="store_true", help=argparse.SUPPRESS)  # a worker process (module docstring)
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


def conv_td3_model(policy: str, args: argparse.Namespace) -> ConvTD3:
    policy_kwargs = {"share_features_extractor": True} if policy == SHARED_ENCODER else None
    model = ConvTD3(
        policy.removesuffix("+shared"),
        OfflineEnv(),
        batch_size=args.batch_size,
        buffer_size=2000,
        learning_starts=16,
        seed=0,
        device=args.device,
        policy_kwargs=policy_kwargs,
    )
    fill(model, 1000, np.random.default_rng(0))
    return model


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


def maddpg_model(policy: str, args: argparse.Namespace) -> MADDPG:
    env = make_marl_vec_env(1, compile=False)  # the paper's multi-agent spaces; never stepped
    model = MADDPG(
        policy,
        env,
        batch_size=args.maddpg_batch_size,
        buffer_size=2000 * env.num_envs,
        learning_starts=160,
        seed=0,
        device=args.device,
    )
    fill_blocks(model, 1000, np.random.default_rng(0))
    return model


def serve(args: argparse.Namespace) -> None:
    """Worker: builds each requested model once (with two warm-up steps), then times rounds on request.

    Requests and replies are JSON lines on stdin and stdout; anything else the libraries print goes to stderr.
    """
    replies = os.fdopen(os.dup(sys.stdout.fileno()), "w")
    sys.stdout = sys.stderr
    models: dict[tuple[str, str], ConvTD3] = {}
    passes: dict[tuple[str, str], dict[tuple[str, bool], float]] = {}
    for line in sys.stdin:
        request = json.loads(line)
        key = (request["algorithm"], request["policy"])
        if key not in models:
            models[key] = (conv_td3_model if key[0] == "ConvTD3" else maddpg_model)(key[1], args)
            models[key].set_logger(configure(None, []))
            models[key].train(gradient_steps=2, batch_size=models[key].batch_size)  # warm-up
        model = models[key]
        if key not in passes:
            passes[key] = encoder_passes(model)
        if model.device.type == "cuda":
            torch.cuda.synchronize()
        start = time.perf_counter()
        model.train(gradient_steps=args.gradient_steps, batch_size=model.batch_size)
        if model.device.type == "cuda":
            torch.cuda.synchronize()
        seconds = (time.perf_counter() - start) / args.gradient_steps
        replies.write(json.dumps({"seconds_per_gradient_step": seconds, **encoder_floor(model, passes[key])}) + "\n")
        replies.flush()


ONLINE_NETWORKS = ("actor", "critic")  # their passes with gradient are trained; the targets' never are


def encoder_passes(model: ConvTD3) -> dict[tuple[str, bool], float]:
    """Observations each network's extractor encodes per gradient step, by whether the pass is backpropagated.

    Two gradient steps (policy delay 2: one with the actor's update), counted by forward hooks. SB3's
    critic records the gradient of its own extractor even inside ``torch.no_grad`` (``ContinuousCritic``
    enables it unless the extractor is shared), so a target network's pass counts as a forward pass
    whatever the grad mode.
    """
    counts: dict[tuple[str, bool], float] = {}
    hooks, hooked = [], set()
    for name in ("actor", "critic", "actor_target", "critic_target"):
        extractor = getattr(model, name).features_extractor
        if id(extractor) in hooked:  # a shared encoder counts once, under its first network
            continue
        hooked.add(id(extractor))

        def count(module: torch.nn.Module, inputs: tuple, output: torch.Tensor, name: str = name) -> None:
            key = (name, name in ONLINE_NETWORKS and torch.is_grad_enabled())
            counts[key] = counts.get(key, 0.0) + inputs[0].shape[0] / 2

        hooks.append(extractor.register_forward_hook(count))
    try:
        model.train(gradient_steps=2, batch_size=model.batch_size)
    finally:
        for hook in hooks:
            hook.remove()
    return counts


def seconds_per_observation(extractor: torch.nn.Module, device: torch.device, repeats: int = 5) -> tuple[float, float]:
    """Median seconds per observation of ``extractor`` forward without gradient, and forward and backward.

    Timed on a copy (the model's gradients stay as they are), at ``CPU_CHUNK_SIZE`` observations per call.
    """
    network = copy.deepcopy(extractor)
    observations = torch.randn(CPU_CHUNK_SIZE, *network._observation_space.shape, device=device)
    forward, backward = [], []
    for _ in range(repeats):
        for times, with_gradient in ((forward, False), (backward, True)):
            if device.type == "cuda":
                torch.cuda.synchronize()
            start = time.perf_counter()
            with torch.set_grad_enabled(with_gradient):
                for _ in range(3):
                    features = network(observations)
                    if with_gradient:
                        network.zero_grad(set_to_none=True)
                        features.sum().backward()
            if device.type == "cuda":
                torch.cuda.synchronize()
            times.append((time.perf_counter() - start) / (3 * CPU_CHUNK_SIZE))
    return statistics.median(forward), statistics.median(backward)


def encoder_floor(model: ConvTD3, passes: dict[tuple[str, bool], float]) -> dict[str, Any]:
    """Seconds per gradient step of the encoder ``passes`` (:func:`encoder_passes`) of ``model``'s update alone."""
    networks = {name for name, _ in passes}  # each priced once, whether or not its passes are trained
    costs = {name: seconds_per_observation(getattr(model, name).features_extractor, model.device) for name in networks}
    floor = sum(frames * costs[name][trained] for (name, trained), frames in passes.items())
    return {
        "encoder_floor_s_per_gradient_step": floor,
        "observations_per_gradient_step": {
            f"{name}{' (trained)' if trained else ''}": n for (name, trained), n in passes.items()
        },
        "seconds_per_observation": {name: {"forward": f, "forward_backward": b} for name, (f, b) in costs.items()},
    }


class Worker:
    """A :func:`serve` process on the package in ``package_dir``."""

    def __init__(self, package_dir: Path, args: argparse.Namespace) -> None:
        benchmarks = Path(__file__).resolve().parent
        env = {**os.environ, "PYTHONPATH": os.pathsep.join((str(package_dir.resolve()), str(benchmarks)))}
        options = ["--threads", str(args.threads), "--device", args.device, "--gradient-steps", str(args.gradient_steps)]
        options += ["--batch-size", str(args.batch_size), "--maddpg-batch-size", str(args.maddpg_batch_size)]
        self.process = subprocess.Popen(
            [sys.executable, str(Path(__file__).resolve()), "--serve", *options],
            env=env,
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
        )

    def time_round(self, algorithm: str, policy: str) -> dict[str, Any]:
        """Seconds per gradient step of one round and the configuration's encoder floor priced after it."""
        assert self.process.stdin is not None and self.process.stdout is not None
        self.process.stdin.write(json.dumps({"algorithm": algorithm, "policy": policy}) + "\n")
        self.process.stdin.flush()
        reply = self.process.stdout.readline()
        if not reply:
            raise RuntimeError(f"the benchmark worker stopped (exit status {self.process.wait()})")
        return json.loads(reply)

    def close(self) -> None:
        assert self.process.stdin is not None
        self.process.stdin.close()
        self.process.wait()


def floor_summary(replies: list[dict[str, Any]]) -> dict[str, Any]:
    """The medians over the rounds of a configuration's encoder floor and its prices."""
    prices = replies[0]["seconds_per_observation"]
    floors = [reply["encoder_floor_s_per_gradient_step"] for reply in replies]
    return {
        "encoder_floor_s_per_gradient_step": statistics.median(floors),
        "rounds": floors,
        "observations_per_gradient_step": replies[0]["observations_per_gradient_step"],
        "seconds_per_observation": {
            name: {kind: statistics.median(r["seconds_per_observation"][name][kind] for r in replies) for kind in kinds}
            for name, kinds in prices.items()
        },
    }


def time_all_updates(args: argparse.Namespace) -> dict[str, dict[str, Any]]:
    """Seconds per gradient step of every version, algorithm and policy, the configurations taking turns."""
    versions = {"current": Path(__file__).resolve().parent.parent}
    if args.compare_ref is not None:
        versions["reference"] = args.compare_ref
    workers = {version: Worker(directory, args) for version, directory in versions.items()}
    # the reference version may predate the shared encoder: it times the paper's configurations only
    replies: dict[tuple[str, str, str], list[dict[str, Any]]] = {
        (version, algorithm, policy): []
        for version in versions
        for algorithm in ALGORITHMS
        for policy in (CONFIGURATIONS[algorithm] if version == "current" else POLICIES)
    }
    try:
        for _ in range(args.repeats):
            for version, algorithm, policy in replies:
                reply = workers[version].time_round(algorithm, policy)
                replies[version, algorithm, policy].append(reply)
                print(version, algorithm, policy, f"{reply['seconds_per_gradient_step']:.4f} s", flush=True)
    finally:
        for worker in workers.values():
            worker.close()
    rounds = {key: [reply["seconds_per_gradient_step"] for reply in values] for key, values in replies.items()}
    floor_summaries = {key: floor_summary(values) for key, values in replies.items()}
    floors = {key: summary["rounds"] for key, summary in floor_summaries.items()}

    def median_ratio(version: str, algorithm: str, recurrent: dict, feedforward: dict) -> float:
        """The median over the rounds of a recurrent figure over a feed-forward one."""
        pairs = zip(recurrent[version, algorithm, "CnnGruPolicy"], feedforward[version, algorithm, "CnnPolicy"], strict=True)
        return statistics.median(numerator / denominator for numerator, denominator in pairs)

    results: dict[str, dict[str, Any]] = {}
    for version in versions:
        rows = {
            algorithm: [
                {
                    "policy": policy,
                    "seconds_per_gradient_step": statistics.median(rounds[version, algorithm, policy]),
                    "rounds": rounds[version, algorithm, policy],
                    "encoder_floor": floor_summaries[version, algorithm, policy],
                }
                for policy in (CONFIGURATIONS[algorithm] if version == "current" else POLICIES)
            ]
            for algorithm in ALGORITHMS
        }
        if version == "reference":
            # paired within each round, where both versions met the same load
            for algorithm in ALGORITHMS:
                for row in rows[algorithm]:
                    policy = row["policy"]  # the paper's configurations, which both versions time
                    pairs = zip(rounds["reference", algorithm, policy], rounds["current", algorithm, policy], strict=True)
                    row["speed_up_of_current_median_over_rounds"] = statistics.median(old / new for old, new in pairs)
        if version == "current":
            shared = statistics.median(rounds[version, "ConvTD3", SHARED_ENCODER])
            feedforward = statistics.median(rounds[version, "ConvTD3", "CnnPolicy"])
            shared_ratio = {"ratio_shared_encoder_to_feedforward": shared / feedforward}
        else:
            shared_ratio = {}
        results[version] = {
            **shared_ratio,
            "updates": rows["ConvTD3"],
            "maddpg_updates": rows["MADDPG"],
            "ratio_recurrent_to_feedforward": {
                algorithm: rows[algorithm][1]["seconds_per_gradient_step"] / rows[algorithm][0]["seconds_per_gradient_step"]
                for algorithm in ALGORITHMS
            },
            "ratio_recurrent_to_feedforward_median_over_rounds": {
                algorithm: median_ratio(version, algorithm, rounds, rounds) for algorithm in ALGORITHMS
            },
            # a recurrent step costs at least its encoder floor; the feed-forward step is what it is
            "least_ratio_these_losses_allow": {
                algorithm: median_ratio(version, algorithm, floors, rounds) for algorithm in ALGORITHMS
            },
        }
    return results


def time_collection(policy: str, n_envs: int, args: argparse.Namespace) -> dict:
    env = make_convection_vec_env("sb3_convection/RBC-v0", n_envs=n_envs, seed=0)
    steps = args.collection_steps * n_envs
    model = ConvTD3(policy, env, learning_starts=10**9, buffer_size=max(64, 4 * steps), seed=0, device=args.device)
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


def update_table(rows: list[dict], reference: list[dict] | None) -> list[str]:
    if reference is None:
        return markdown_table(
            ["policy", "s / gradient step"], ((row["policy"], f"{row['seconds_per_gradient_step']:.4f}") for row in rows)
        )
    header = [
        "policy",
        "s / gradient step",
        "reference version",
        "speed-up (medians)",
        "speed-up (median of the rounds' ratios)",
    ]
    compared = (
        (
            row["policy"],
            f"{row['seconds_per_gradient_step']:.4f}",
            f"{old['seconds_per_gradient_step']:.4f}",
            f"{old['seconds_per_gradient_step'] / row['seconds_per_gradient_step']:.2f}x",
            f"{old['speed_up_of_current_median_over_rounds']:.2f}x",
        )
        for row, old in zip(rows, reference, strict=False)  # the reference lacks the shared-encoder row
    )
    new = ((row["policy"], f"{row['seconds_per_gradient_step']:.4f}", "-", "-", "-") for row in rows[len(reference) :])
    return markdown_table(header, [*compared, *new])


def floor_lines(rows: list[dict], algorithm: str, results: dict) -> list[str]:
    table = markdown_table(
        ["policy", "encoder floor, s / gradient step", "step / floor", "observations encoded per step (trained)"],
        (
            (
                row["policy"],
                f"{row['encoder_floor']['encoder_floor_s_per_gradient_step']:.4f}",
                f"{row['seconds_per_gradient_step'] / row['encoder_floor']['encoder_floor_s_per_gradient_step']:.2f}",
                ", ".join(f"{name} {n:g}" for name, n in row["encoder_floor"]["observations_per_gradient_step"].items()),
            )
            for row in rows
        ),
    )
    return [
        *table,
        "",
        "CnnGruPolicy's encoder floor / CnnPolicy's step, the least CnnGruPolicy / CnnPolicy ratio that these losses "
        f"allow at these windows and batch sizes: {results['least_ratio_these_losses_allow'][algorithm]:.2f}x, "
        "median of the rounds' ratios",
    ]


def ratio_line(results: dict, algorithm: str) -> str:
    def ratios(figures: dict) -> str:
        return (
            f"{figures['ratio_recurrent_to_feedforward'][algorithm]:.2f}x of the medians, "
            f"{figures['ratio_recurrent_to_feedforward_median_over_rounds'][algorithm]:.2f}x median of the rounds' ratios"
        )

    line = f"CnnGruPolicy / CnnPolicy per gradient step: {ratios(results)}"
    if "reference" in results:
        line += f" (reference version: {ratios(results['reference'])})"
    return line


def markdown(results: dict) -> str:
    reference = results.get("reference", {})
    load = ", ".join(f"{value:.1f}" for value in results["load_average_at_start"])
    lines = [
        f"ConvTD3 training cost, {results['machine']}, {results['threads']} thread(s), torch {results['torch']}, "
        f"batch size {results['batch_size']}; {results['repeats']} rounds of {results['gradient_steps']} gradient steps, "
        "the configurations taking turns, medians; load average (1, 5, 15 min) "
        f"{load} at the start on {results['cpu_count']} cores",
        *([f"Reference version: {reference['version']}"] if reference else []),
        "",
        *update_table(results["updates"], reference.get("updates")),
        "",
        ratio_line(results, "ConvTD3"),
        "",
        *floor_lines(results["updates"], "ConvTD3", results),
        "",
        f"{SHARED_ENCODER} (one encoder for actor and critic, off by default) / CnnPolicy per gradient step: "
        f"{results['ratio_shared_encoder_to_feedforward']:.2f}x of the medians",
        "",
        *markdown_table(
            ["policy", "n_envs", "s / env step of collection", "networks' share"],
            (
                (row["policy"], row["n_envs"], f"{row['seconds_per_env_step']:.4f}", f"{100 * row['network_share']:.1f} %")
                for row in results["collection"]
            ),
        ),
        "",
        f"MADDPG (10 agents, shared actor, centralised critic), batch size {results['maddpg_batch_size']} agent blocks",
        "",
        *update_table(results["maddpg_updates"], reference.get("maddpg_updates")),
        "",
        ratio_line(results, "MADDPG"),
        "",
        *floor_lines(results["maddpg_updates"], "MADDPG", results),
    ]
    return "\n".join(lines)


def main() -> None:
    args = parse_args()
    if args.quick:
        args.gradient_steps, args.repeats, args.n_envs, args.collection_steps = 2, 2, [1], 2
    torch.set_num_threads(args.threads)
    if args.serve:
        serve(args)
        return
    load_at_start = os.getloadavg()
    updates = time_all_updates(args)
    collection = [time_collection(policy, n_envs, args) for policy in POLICIES for n_envs in args.n_envs]
    for row in collection:
        print(json.dumps(row))
    results = {
        "machine": f"{platform.machine()} ({torch.device(args.device).type})",
        "threads": torch.get_num_threads(),
        "torch": torch.__version__,
        "cpu_count": os.cpu_count(),
        "load_average_at_start": load_at_start,
        "load_average_at_end": os.getloadavg(),
        "batch_size": args.batch_size,
        "sequence_length": 16,
        "burn_in": 4,
        "gradient_steps": args.gradient_steps,
        "repeats": args.repeats,
        "updates": updates["current"]["updates"],
        "collection": collection,
        "maddpg_batch_size": args.maddpg_batch_size,
        "maddpg_updates": updates["current"]["maddpg_updates"],
        "ratio_recurrent_to_feedforward": updates["current"]["ratio_recurrent_to_feedforward"],
        "ratio_recurrent_to_feedforward_median_over_rounds": updates["current"][
            "ratio_recurrent_to_feedforward_median_over_rounds"
        ],
        "ratio_shared_encoder_to_feedforward": updates["current"]["ratio_shared_encoder_to_feedforward"],
        "least_ratio_these_losses_allow": updates["current"]["least_ratio_these_losses_allow"],
    }
    if args.compare_ref is not None:
        version_file = args.compare_ref / "REVISION"
        version = version_file.read_text().strip() if version_file.exists() else str(args.compare_ref)
        results["reference"] = {"version": version, **updates["reference"]}
    save_results(args.output, results, markdown(results))


if __name__ == "__main__":
    main()
