"""Env steps/s of one actor process: raw stepping against the actor's loop with batched
policy inference (a 3x256 network, as the learner publishes) and exploration, and with
episodes streamed to a real replay server when --replay is given.

    .venv/bin/python actor/bench/bench_actor.py [--env FetchPush-v4] [--steps 5000] \
        [--replay HOST:PORT]

Prints a table; the target is >= 90 % of raw stepping.
"""

from __future__ import annotations

import argparse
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


def main() -> None:
    p = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("--env", default="FetchPush-v4", help="gymnasium-robotics env id")
    p.add_argument("--steps", type=int, default=5000, help="env steps per measurement")
    p.add_argument(
        "--envs",
        type=int,
        nargs="+",
        default=[1, 2, 4],
        help="envs per process to measure",
    )
    p.add_argument("--replay", default=None, help="also stream to this replay server")
    a = p.parse_args()
    raw = raw_steps_per_s(a.env, a.steps)
    print(f"{a.env}, {a.steps} steps each, one process")
    print(f"{'loop':<40} {'steps/s':>9} {'of raw':>7}")
    print(f"{'raw env.step, random actions':<40} {raw:>9.0f} {1.0:>7.0%}")
    for m in a.envs:
        rate = actor_steps_per_s(a.env, m, a.steps, None)
        print(f"{f'actor, {m} envs, policy + exploration':<40} {rate:>9.0f} {rate / raw:>7.0%}")
        if a.replay:
            rate = actor_steps_per_s(a.env, m, a.steps, a.replay)
            print(
                f"{f'actor, {m} envs, + streaming to replay':<40} {rate:>9.0f} {rate / raw:>7.0%}"
            )


if __name__ == "__main__":
    main()
