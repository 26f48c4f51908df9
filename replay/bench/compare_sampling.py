"""HER(+GER) 256-batches per second from the replay server, beside the replay buffers a
learner would otherwise sample in its own process, in one run on the same FetchPush-shaped
data; prints one Markdown table of rates and ratios.

    .venv/bin/python replay/bench/compare_sampling.py [--seconds 5] [--episodes 1000]

Rows:
- the server (``cargo bench --workspace --bench sample_rate``): in process, and over loopback
  gRPC to 1 and to 4 client processes (Rust, each decoding every batch), with GER's 4 goals
  a transition (1,280 rows a batch) and without (256 rows); its store holds the episodes
  and their KER copies;
- a numpy HER buffer in the style of OpenAI baselines' (``actor/bench/bench_client.py``),
  holding the same real episodes, with and without GER;
- cpprb's ``HindsightReplayBuffer`` (the future strategy, 4 additional goals, uniform):
  relabels at episode end, so a sample is a uniform draw of 256 stored rows;
Reverb is not among them: dm-reverb's sampling from Python goes through TensorFlow
datasets, which this benchmark does not install.

Every consumer touches every batch (sums its rewards). All of it shares this machine's
cores: the gRPC rows' clients run beside the server. Ratios are against the numpy HER
buffer and cpprb, each measured in this run.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "actor" / "bench"))
from bench_client import THRESHOLD, NumpyHer  # noqa: E402
from ker_actor.episode import from_proto  # noqa: E402
from ker_actor.synthetic import push_episode  # noqa: E402

BATCH = 256


def rate_of(seconds: float, draw) -> float:
    """Batches/s of ``draw()`` over ``seconds`` (after one untimed call), each touched."""
    draw()
    n, total, start = 0, 0.0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        total += float(draw())
        n += 1
    return n / (time.perf_counter() - start)


def server_rows(a) -> list[dict]:
    cmd = ["cargo", "bench", "--locked", "--workspace", "--bench", "sample_rate", "--"]
    cmd += ["--seconds", str(a.seconds), "--episodes", str(a.episodes), "--clients", "1,4"]
    print("+", " ".join(cmd), file=sys.stderr, flush=True)
    out = subprocess.run(cmd, cwd=ROOT, check=True, stdout=subprocess.PIPE, text=True).stdout
    rows = []
    for line in out.splitlines():
        if line.startswith("{"):
            r = json.loads(line)
            where = "in process" if r["where"] == "in_process" else f"gRPC, {r['clients']} clients"
            name = "this server, HER + GER" if r["rows"] > BATCH else "this server, HER"
            rows.append(
                {"source": name, "where": where, "rows": r["rows"], "rate": r["batches_per_s"]}
            )
    return rows


def cpprb_buffer(episodes):
    """cpprb's HindsightReplayBuffer holding the episodes: states are observation and
    achieved goal side by side, so its goal function reads the goal back out of them."""
    from cpprb import HindsightReplayBuffer

    steps = episodes[0].steps
    obs_dim = episodes[0].observations.shape[1] + episodes[0].achieved_goals.shape[1]
    goal_dim = episodes[0].desired_goal.shape[0]

    def goal(states):
        return states[:, -goal_dim:]

    def reward(next_states, _actions, goals):
        far = np.linalg.norm(goal(next_states) - goals, axis=1) > THRESHOLD
        return -far.astype(np.float32)

    buf = HindsightReplayBuffer(
        len(episodes) * steps * 5,
        {
            "obs": {"shape": obs_dim},
            "act": {"shape": episodes[0].actions.shape[1]},
            "next_obs": {"shape": obs_dim},
        },
        max_episode_len=steps,
        reward_func=reward,
        goal_func=goal,
        goal_shape=goal_dim,
        additional_goals=4,
        prioritized=False,
    )
    for e in episodes:
        states = np.concatenate([e.observations, e.achieved_goals], axis=1)
        buf.add(obs=states[:-1], act=e.actions, next_obs=states[1:])
        buf.on_episode_end(e.desired_goal)
    return buf


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--seconds", type=float, default=5.0, help="timed seconds per row")
    p.add_argument("--episodes", type=int, default=1000, help="real 50-step episodes held")
    a = p.parse_args()

    rows = server_rows(a)
    rng = np.random.default_rng(0)
    episodes = [from_proto(push_episode(rng, "bench")) for _ in range(a.episodes)]
    for ger in (4, 0):
        buf = NumpyHer(episodes, ger)
        rate = rate_of(a.seconds, lambda b=buf: b.sample(BATCH, rng)["r"].sum())
        name = "numpy HER + GER" if ger else "numpy HER (baselines)"
        rows.append(
            {"source": name, "where": "in process", "rows": BATCH * (1 + ger), "rate": rate}
        )
    buf = cpprb_buffer(episodes)
    rate = rate_of(a.seconds, lambda: buf.sample(BATCH)["rew"].sum())
    rows.append(
        {
            "source": "cpprb HindsightReplayBuffer",
            "where": "in process",
            "rows": BATCH,
            "rate": rate,
        }
    )

    anchor = {r["source"]: r["rate"] for r in rows}
    numpy_her, cpprb = anchor["numpy HER (baselines)"], anchor["cpprb HindsightReplayBuffer"]
    cpu = os.cpu_count()
    print(
        f"FetchPush-v4 shapes, {BATCH} transitions a batch, {a.episodes} real 50-step episodes,"
        f" {a.seconds:g} s a row, {cpu} cores shared by every process\n"
    )
    print("| source | where | rows a batch | batches/s | rows/s | × numpy HER | × cpprb |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for r in rows:
        print(
            f"| {r['source']} | {r['where']} | {r['rows']:,} | {r['rate']:,.0f} "
            f"| {r['rate'] * r['rows']:,.0f} | {r['rate'] / numpy_her:.2f} "
            f"| {r['rate'] / cpprb:.2f} |"
        )


if __name__ == "__main__":
    main()
