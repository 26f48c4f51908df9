"""Env steps/s of one actor process against the number of envs it steps together: the
actor's loop with batched policy inference (a 3x256 network, as the learner publishes) and
exploration, and with episodes streamed to a real replay server when --replay is given, each
against raw stepping of one env with random actions.

    .venv/bin/python actor/bench/bench_actor.py [--env FetchPush-v4] [--steps 5000] \
        [--envs 1,2,3,4,6,8] [--replay HOST:PORT]

Prints one JSON line per measurement as it is made (for plot_actor_envs.py), then a markdown
table, one row per envs count; the target is >= 90 % of raw stepping.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
from ker_actor.adder import EpisodeAdder, to_proto
from ker_actor.policy import NumpyPolicy, explore
from ker_actor.rollout import Rollout, make_env
from ker_actor.wire import policy_pb2


def random_policy_message(
    obs_dim: int, goal_dim: int, hidden: int = 256, seed: int = 0
) -> policy_pb2.Policy:
    rng = np.random.default_rng(seed)
    sizes = [obs_dim + goal_dim, hidden, hidden, hidden, 4]
    layers = []
    for i, (n_in, n_out) in enumerate(zip(sizes, sizes[1:], strict=False)):
        act = policy_pb2.ACTIVATION_TANH if i == len(sizes) - 2 else policy_pb2.ACTIVATION_RELU
        w = rng.normal(0, 1 / np.sqrt(n_in), (n_in, n_out)).astype(np.float32)
        layers.append(
            policy_pb2.Layer(
                inputs=n_in,
                outputs=n_out,
                weight=w.ravel(),
                bias=np.zeros(n_out),
                activation=act,
            )
        )
    norm = lambda d: policy_pb2.Normalizer(mean=np.zeros(d), std=np.ones(d), clip=5.0)  # noqa: E731
    return policy_pb2.Policy(
        version=1, obs=norm(obs_dim), goal=norm(goal_dim), layers=layers, max_action=1.0
    )


def raw_steps_per_s(env_id: str, steps: int) -> float:
    env = make_env(env_id)
    env.reset(seed=0)
    env.action_space.seed(0)
    start = time.perf_counter()
    for _ in range(steps):
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        if terminated or truncated:
            env.reset()
    rate = steps / (time.perf_counter() - start)
    env.close()
    return rate


def actor_steps_per_s(env_id: str, n_envs: int, steps: int, replay: str | None) -> float:
    rollout = Rollout(env_id, n_envs, seed=0)
    space = rollout.envs[0].observation_space
    obs_dim, goal_dim = space["observation"].shape[0], space["desired_goal"].shape[0]
    policy = NumpyPolicy.from_proto(random_policy_message(obs_dim, goal_dim), obs_dim, goal_dim)
    rng = np.random.default_rng(0)
    adder = EpisodeAdder(replay) if replay else None
    done = 0
    start = time.perf_counter()
    while done < steps:
        for ep in rollout.run(lambda o, g: explore(policy(o, g), rng, 0.2, 0.3)):
            done += ep.steps
            if adder:
                adder.add(to_proto(env_id, ep, "bench", 1, False))
    if adder:
        adder.close()
    rate = done / (time.perf_counter() - start)
    rollout.close()
    return rate


def envs_list(text: str) -> list[int]:
    """--envs: comma-separated positive integers, each once."""
    try:
        counts = [int(t) for t in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"{text!r} is not a comma-separated list of integers, e.g. 1,2,4"
        ) from None
    if any(m < 1 for m in counts):
        raise argparse.ArgumentTypeError(f"{text!r}: every envs count must be at least 1")
    if len(set(counts)) != len(counts):
        raise argparse.ArgumentTypeError(f"{text!r} names an envs count twice")
    return counts


def emit(row: dict) -> None:
    # Flushed as each is measured, so a long run killed part-way still leaves its rows.
    print(json.dumps(row), flush=True)


def main() -> None:
    p = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("--env", default="FetchPush-v4", help="gymnasium-robotics env id")
    p.add_argument("--steps", type=int, default=5000, help="env steps per measurement")
    p.add_argument(
        "--envs",
        type=envs_list,
        default=[1, 2, 3, 4, 6, 8],
        help="envs per process to measure, comma-separated (default 1,2,3,4,6,8)",
    )
    p.add_argument("--replay", default=None, help="also stream to this replay server")
    a = p.parse_args()
    # Raw stepping is one env in a plain loop, so it does not depend on the envs count: it is
    # measured once and is the 100 % of every row.
    raw = raw_steps_per_s(a.env, a.steps)
    emit({"kind": "raw", "env": a.env, "steps": a.steps, "steps_per_s": raw})
    rows = []
    for m in a.envs:
        row = {"kind": "actor", "env": a.env, "steps": a.steps, "envs": m}
        row["policy_steps_per_s"] = actor_steps_per_s(a.env, m, a.steps, None)
        row["policy_of_raw"] = row["policy_steps_per_s"] / raw
        if a.replay:
            row["replay_steps_per_s"] = actor_steps_per_s(a.env, m, a.steps, a.replay)
            row["replay_of_raw"] = row["replay_steps_per_s"] / raw
        emit(row)
        rows.append(row)
    print()
    print(f"{a.env}, {a.steps} steps a measurement, one process")
    print(f"raw env.step, one env, random actions (measured once, the 100 %): {raw:.0f} steps/s")
    print()
    head = ["envs", "policy + exploration, steps/s", "of raw"]
    if a.replay:
        head += ["+ streaming to replay, steps/s", "of raw"]
    print("| " + " | ".join(head) + " |")
    print("| " + " | ".join("---:" for _ in head) + " |")
    for r in rows:
        cells = [str(r["envs"]), f"{r['policy_steps_per_s']:.0f}", f"{r['policy_of_raw']:.0%}"]
        if a.replay:
            cells += [f"{r['replay_steps_per_s']:.0f}", f"{r['replay_of_raw']:.0%}"]
        print("| " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
