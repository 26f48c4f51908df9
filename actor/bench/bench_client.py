"""The batches/s a Python learner gets from ``ker_actor.ReplayClient``, beside the HER buffers
it would otherwise sample in-process, in the same run: FetchPush-v4 shapes, batches of 256
transitions.

    .venv/bin/python actor/bench/bench_client.py [--episodes 1000] [--batches 2000]

Rows:
- ``ReplayClient.sample_stream``: one SampleStream call, prefetched on a background thread;
  each batch is HER + GER relabelled (5 goals per transition: 1,280 rows) from a server
  (``target/release/replay serve``, rate limiter off) holding ``--episodes`` synthetic
  episodes and their KER copies;
- ``ReplayClient.sample``: one Sample call per batch, the same batches;
- a numpy HER + GER buffer in the style of OpenAI baselines' (episodes in (N, T+1, dim)
  arrays, the future strategy, then GER's 4 jittered goals per transition and the rewards
  recomputed: the same 1,280 rows), holding the same real episodes, no KER copies;
- the same numpy buffer without GER (256 rows), baselines' HER as it is;
- Stable-Baselines3's ``HerReplayBuffer`` (future strategy, 4 sampled goals), holding the
  same real episodes, when stable_baselines3 is importable (skipped with a message
  otherwise): 256 rows, torch tensors on the CPU.

Each consumer touches every batch (sums its rewards), so a lazily made batch is not
counted as free. The server runs on the same machine and shares its cores with the
consumer. Prints one Markdown table.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
REPLAY_BIN = ROOT / "target" / "release" / "replay"
sys.path.insert(0, str(ROOT / "tests"))
from ker_actor import ReplayClient  # noqa: E402
from ker_actor.episode import from_proto  # noqa: E402
from ker_actor.synthetic import push_episode  # noqa: E402
from support import free_port, wait_for  # noqa: E402

ENV = "FetchPush-v4"
THRESHOLD = 0.05  # FetchPush's success distance, and GER's radius
FUTURE_P = 0.8
GER_COPIES = 4


class NumpyHer:
    """Whole episodes in (N, T+1, dim) arrays, sampled as baselines' her_sampler does:
    uniform (episode, t), the goal replaced with probability future_p by the achieved goal
    of a uniform step in t+1..T; with ``ger``, GER's jittered copies of each goal appended
    (copy-major, as the server's batches) and every reward recomputed."""

    def __init__(self, episodes, ger: int):
        self.o = np.stack([e.observations for e in episodes])
        self.ag = np.stack([e.achieved_goals for e in episodes])
        self.g = np.stack([e.desired_goal for e in episodes])
        self.u = np.stack([e.actions for e in episodes])
        self.ger = ger

    def sample(self, n: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
        t_max = self.u.shape[1]
        ep, t = rng.integers(0, len(self.o), n), rng.integers(0, t_max, n)
        g = self.g[ep].copy()
        her = rng.uniform(size=n) < FUTURE_P
        future = t + 1 + (rng.uniform(size=n) * (t_max - t)).astype(int)
        g[her] = self.ag[ep[her], future[her]]
        ag2 = self.ag[ep, t + 1]
        if self.ger:
            d = rng.normal(size=(self.ger, n, g.shape[1]))
            d *= (
                THRESHOLD
                * rng.uniform(size=(self.ger, n, 1)) ** (1 / 3)
                / np.linalg.norm(d, axis=2, keepdims=True)
            )
            g = np.concatenate([g[None], g[None] + d]).reshape(-1, g.shape[1])
            ag2_rows = np.tile(ag2, (self.ger + 1, 1))
        else:
            ag2_rows = ag2
        r = -(np.linalg.norm(g - ag2_rows, axis=1) > THRESHOLD).astype(np.float32)
        return {
            "o": self.o[ep, t],
            "o2": self.o[ep, t + 1],
            "u": self.u[ep, t],
            "ag2": ag2,
            "g": g,
            "r": r,
        }


def timed(batches: int, draw) -> float:
    """Batches/s of ``draw()``, each batch touched."""
    start = time.perf_counter()
    total = 0.0
    for _ in range(batches):
        total += float(draw())
    return batches / (time.perf_counter() - start)


def sb3_buffer(episodes, batch_size: int):
    """SB3's HerReplayBuffer holding the episodes, or the reason it cannot be made."""
    try:
        from stable_baselines3 import HerReplayBuffer
        from stable_baselines3.common.vec_env import DummyVecEnv
    except ImportError as e:
        return None, f"skipped: {e.name} is not importable (pip install stable-baselines3)"
    import gymnasium as gym
    import gymnasium_robotics

    gym.register_envs(gymnasium_robotics)
    env = DummyVecEnv([lambda: gym.make(ENV)])
    steps = sum(e.steps for e in episodes)
    buf = HerReplayBuffer(
        steps + 1,
        env.observation_space,
        env.action_space,
        env=env,
        n_sampled_goal=4,
        goal_selection_strategy="future",
        device="cpu",
    )
    for e in episodes:
        for t in range(e.steps):
            last = t == e.steps - 1
            obs = {
                "observation": e.observations[t][None],
                "achieved_goal": e.achieved_goals[t][None],
                "desired_goal": e.desired_goal[None],
            }
            nxt = {
                "observation": e.observations[t + 1][None],
                "achieved_goal": e.achieved_goals[t + 1][None],
                "desired_goal": e.desired_goal[None],
            }
            far = np.linalg.norm(e.achieved_goals[t + 1] - e.desired_goal) > THRESHOLD
            buf.add(
                obs,
                nxt,
                e.actions[t][None],
                np.array([-float(far)]),
                np.array([last]),
                [{"TimeLimit.truncated": last}],
            )
    return buf, None


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--episodes", type=int, default=1000, help="real episodes held")
    p.add_argument("--batches", type=int, default=2000, help="batches timed per row")
    p.add_argument("--batch-size", type=int, default=256, help="transitions per batch")
    p.add_argument("--prefetch", type=int, default=4, help="batches queued ahead of the consumer")
    a = p.parse_args()
    if not REPLAY_BIN.exists():
        sys.exit(f"{REPLAY_BIN} is missing: cargo build --release --workspace --all-targets")

    rng = np.random.default_rng(0)
    protos = [push_episode(rng, "bench") for _ in range(a.episodes)]
    episodes = [from_proto(e) for e in protos]
    address = f"127.0.0.1:{free_port()}"
    server = subprocess.Popen(
        [str(REPLAY_BIN), "serve", "--listen", address, "--samples-per-insert", "0"]
        + ["--min-size", "1", "--seed", "1"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    rows = []
    try:
        with ReplayClient(address, actor_id="bench") as client:
            wait_for("the replay server", client.stats, 30)
            for i in range(0, len(protos), 100):
                assert all(r.ok for r in client.insert_many(protos[i : i + 100]))
            table = client.stats()["tables"][0]
            held = f"{table['real_episodes']} real + {table['augmented_episodes']} KER episodes"
            goal_copies = client.sample(ENV, a.batch_size).goal_copies
            with client.sample_stream(ENV, a.batch_size, prefetch=a.prefetch) as stream:
                next(stream)  # the call is open and the first batch in
                rate = timed(a.batches, lambda: next(stream).rewards.sum())
            rows.append(("ReplayClient.sample_stream", held, goal_copies, rate))
            rate = timed(a.batches, lambda: client.sample(ENV, a.batch_size).rewards.sum())
            rows.append(("ReplayClient.sample", held, goal_copies, rate))
    finally:
        server.terminate()
        server.wait(10)

    for ger in (GER_COPIES, 0):
        buf = NumpyHer(episodes, ger)
        rate = timed(a.batches, lambda b=buf: b.sample(a.batch_size, rng)["r"].sum())
        name = "numpy HER + GER buffer" if ger else "numpy HER buffer (baselines)"
        rows.append((name, f"{a.episodes} real episodes", 1 + ger, rate))
    buf, why = sb3_buffer(episodes, a.batch_size)
    if buf is None:
        rows.append(("SB3 HerReplayBuffer", why, 1, None))
    else:
        rate = timed(a.batches, lambda: buf.sample(a.batch_size).rewards.sum())
        rows.append(("SB3 HerReplayBuffer", f"{a.episodes} real episodes", 1, rate))

    print(f"{ENV} shapes, {a.batch_size} transitions a batch, {a.batches} batches a row\n")
    print("| source | holds | goals a transition | rows a batch | batches/s | rows/s |")
    print("| --- | --- | --- | --- | --- | --- |")
    for name, holds, goals, rate in rows:
        n = goals * a.batch_size
        figures = f"{rate:,.0f} | {rate * n:,.0f}" if rate is not None else "- | -"
        print(f"| {name} | {holds} | {goals} | {n} | {figures} |")


if __name__ == "__main__":
    main()
