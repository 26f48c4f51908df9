"""Shared memory (iceoryx2) against gRPC, from 1, 4 and 16 actor processes to one replay
server on this machine, in the same run: episodes/s, latency from send to ack (stored), and
CPU per episode on the server and on the actors.

    .venv/bin/python actor/bench/bench_transport.py [--actors 1 4 16] [--episodes 32000] [--ker]

Each actor process sends pre-encoded synthetic FetchPush episodes (50 steps) as fast as the
acks allow; the server runs with the rate limiter off and, unless --ker, KER off, so that
the server's CPU is the transport's and the store's, not the augmentation's (which costs
the same on both transports). Throughput runs keep 4 episodes in flight per actor (over shm
4 requests, behind which up to 16 more episodes queue and go together in the next request;
a wider gRPC window barely moves its server's CPU per episode); latency runs keep 1, so the
figure is one round trip under the load of N actors. Each actor's first round trip, made
before the common start, is given apart (the median over the actors): its one-off setup is
not the steady state. For the slowest 1 % of round trips the table gives the median share
of their time that the sending thread spent runnable but waiting for a core (the
scheduler's own count), and the seconds the server's threads together spent so waiting per
second of the run. CPU is counted from the common start until every actor has its acks,
with all actors connected: the steady state (with iceoryx2 0.10, an actor joining or
leaving costs the server a one-off scan; see replay/src/shm.rs). Prints a Markdown table.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import socket
import statistics
import subprocess
import sys
import time
import uuid
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
REPLAY_BIN = ROOT / "target" / "release" / "replay"


def run_queue_wait_s() -> float:
    """Time this thread has spent runnable but waiting for a core, from the scheduler."""
    with open("/proc/thread-self/schedstat") as f:
        return int(f.read().split()[1]) / 1e9


def sender(args: argparse.Namespace) -> None:
    """One actor process: waits for the common start time, sends, prints its figures (in
    latency runs, each round trip's time and how much of it the sending thread spent
    waiting for a core)."""
    import numpy as np
    from ker_actor.adder import EpisodeAdder
    from ker_actor.shm import ShmEpisodeAdder
    from ker_actor.synthetic import push_episode

    rng = np.random.default_rng(os.getpid())
    episodes = [push_episode(rng, f"bench-{os.getpid()}") for _ in range(min(args.episodes, 64))]
    if args.transport == "shm":
        adder = ShmEpisodeAdder(args.target, max_in_flight=args.in_flight, connect_timeout_s=30)
    else:
        adder = EpisodeAdder(args.target, max_in_flight=args.in_flight)
    # One round trip before the common start: an actor's first costs both sides a one-off
    # setup (over shm, mapping the other's memory), which is timed apart from the rest.
    first = time.perf_counter()
    adder.add(episodes[0])
    adder.flush(60)
    first, warm = time.perf_counter() - first, adder.acked
    time.sleep(max(0.0, args.start_at - time.time()))
    cpu0, t0 = time.process_time(), time.perf_counter()
    latencies = []
    for i in range(args.episodes):
        ep = episodes[i % len(episodes)]
        if args.in_flight == 1:
            sent, waited = time.perf_counter(), run_queue_wait_s()
            adder.add(ep)
            adder.flush(30)
            latencies.append((time.perf_counter() - sent, run_queue_wait_s() - waited))
        else:
            adder.add(ep)
    ok = adder.flush(60)
    wall, cpu = time.perf_counter() - t0, time.process_time() - cpu0
    lat = ",".join(f"{x:.6f}:{w:.6f}" for x, w in latencies)
    print(
        f"RESULT {int(ok)} {adder.acked - warm} {wall:.6f} {cpu:.6f} {first:.6f} {lat}", flush=True
    )
    # Connected until the parent has read the server's CPU: leaving is not part of the steady state.
    sys.stdin.read()
    adder.close(5)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def proc_sched_s(pid: int) -> tuple[float, float]:
    """Time every thread of a process has spent on a core, and runnable but waiting for
    one, from the scheduler's nanosecond counters."""
    counters = [
        open(f"/proc/{pid}/task/{t}/schedstat").read().split()[:2]
        for t in os.listdir(f"/proc/{pid}/task")
    ]
    return tuple(sum(int(c[i]) for c in counters) / 1e9 for i in (0, 1))


def episodes_per_request(port: int) -> float:
    """How many episodes the shm actors batched in each request, from the server's stats."""
    out = subprocess.run(
        [
            str(REPLAY_BIN),
            "stats",
            "--addr",
            f"http://127.0.0.1:{port}",
            "--format",
            "json",
        ],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    shm = json.loads(out)["shm"]
    return int(shm["episodes"]) / int(shm["requests"])


# What a latency run adds to its case's row.
LATENCY = ("first_ms", "p50_ms", "p99_ms", "tail_waiting", "server_waiting")


def run_case(transport: str, actors: int, in_flight: int, episodes: int, ker: bool) -> dict:
    port, service = free_port(), f"ker/bench/{uuid.uuid4().hex[:8]}"
    augment = [] if ker else ["--ker-trajectories", "1"]
    server = subprocess.Popen(
        [
            str(REPLAY_BIN),
            "serve",
            "--listen",
            f"127.0.0.1:{port}",
            "--shm",
            "--shm-service",
            service,
            "--samples-per-insert",
            "0",
            "--capacity",
            "100000",
            *augment,
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        time.sleep(1.0)
        target = service if transport == "shm" else f"127.0.0.1:{port}"
        start_at = time.time() + 3.0 + 0.25 * actors
        senders = [
            subprocess.Popen(
                [
                    sys.executable,
                    __file__,
                    "--sender",
                    "--transport",
                    transport,
                    "--target",
                    target,
                    "--episodes",
                    str(episodes),
                    "--in-flight",
                    str(in_flight),
                    "--start-at",
                    str(start_at),
                ],
                stdin=subprocess.PIPE,
                stdout=subprocess.PIPE,
                stderr=subprocess.DEVNULL,
                text=True,
                cwd=ROOT,
            )
            for _ in range(actors)
        ]
        time.sleep(max(0.0, start_at - time.time()))
        (server_cpu0, server_wait0), t0 = proc_sched_s(server.pid), time.perf_counter()
        results = []
        for s in senders:
            line = ""
            while not line.startswith("RESULT"):
                line = s.stdout.readline()
                if not line:
                    raise RuntimeError(f"a {transport} sender died before it finished")
            results.append(line.strip().split(" ", 6)[1:])
        wall = time.perf_counter() - t0
        server_cpu, server_wait = proc_sched_s(server.pid)
        server_cpu, server_wait = server_cpu - server_cpu0, server_wait - server_wait0
        batching = episodes_per_request(port) if transport == "shm" else None
        for s in senders:
            s.communicate(timeout=60)
    finally:
        server.send_signal(signal.SIGTERM)
        server.wait(20)
    acked = sum(int(r[1]) for r in results)
    assert all(r[0] == "1" for r in results) and acked == actors * episodes, (
        f"{transport}: lost episodes: {results}"
    )
    latencies = sorted(
        tuple(float(v) for v in x.split(":"))
        for r in results
        if len(r) > 5 and r[5]
        for x in r[5].split(",")
    )
    # The slowest 1 %: how much of their time the sender waited for a core.
    tail = latencies[int(0.99 * (len(latencies) - 1)) :]
    return {
        "episodes_per_s": acked / wall,
        "server_us_per_episode": 1e6 * server_cpu / acked,
        "server_waiting": server_wait / wall,
        "actor_us_per_episode": 1e6 * sum(float(r[3]) for r in results) / acked,
        "p50_ms": 1e3 * statistics.median(x for x, _ in latencies) if latencies else None,
        "p99_ms": 1e3 * tail[0][0] if latencies else None,
        "tail_waiting": statistics.median(w / x for x, w in tail) if latencies else None,
        "first_ms": 1e3 * statistics.median(float(r[4]) for r in results),
        "episodes_per_request": batching,
    }


def main() -> None:
    p = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument(
        "--actors",
        type=int,
        nargs="+",
        default=[1, 4, 16],
        help="actor process counts to compare",
    )
    p.add_argument(
        "--episodes",
        type=int,
        default=32000,
        help="episodes in all per throughput run, split evenly across the actor processes "
        "(latency runs: a quarter); the same for every actor count, so each run wraps the "
        "2,000-episode table as often",
    )
    p.add_argument(
        "--repeats",
        type=int,
        default=3,
        help="runs of every case; the table shows medians (this VM's speed drifts)",
    )
    p.add_argument(
        "--ker",
        action="store_true",
        help="keep KER on in the server (16 trajectories per episode)",
    )
    p.add_argument("--sender", action="store_true", help=argparse.SUPPRESS)
    p.add_argument("--transport", help=argparse.SUPPRESS)
    p.add_argument("--target", help=argparse.SUPPRESS)
    p.add_argument("--in-flight", type=int, default=4, help=argparse.SUPPRESS)
    p.add_argument("--start-at", type=float, default=0.0, help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.sender:
        sender(args)
        return
    if not REPLAY_BIN.exists():
        sys.exit(f"{REPLAY_BIN} is missing: cargo build --release --workspace --all-targets")
    print(
        f"KER {'on' if args.ker else 'off'}; {args.episodes} episodes per throughput run, "
        f"{max(1, args.episodes // 4)} per latency run; {os.cpu_count()} cores\n"
    )
    print(
        f"Each figure is the median of {args.repeats} runs, the transports taking turns; "
        "the last column lists each run's ratio.\n"
    )
    print(
        "| actors | transport | episodes/s | server CPU µs/episode | actor CPU µs/episode "
        "| first round trip ms | latency p50 ms | p99 ms | slowest 1 %: share waiting for a core "
        "| server threads waiting for a core | episodes per shm request |"
    )
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for n in args.actors:
        runs = {"grpc": [], "shm": []}
        for _ in range(args.repeats):
            for transport in runs:
                tp = run_case(transport, n, 4, max(1, args.episodes // n), args.ker)
                lat = run_case(transport, n, 1, max(1, args.episodes // 4 // n), args.ker)
                latency = {k: lat[k] for k in LATENCY}
                runs[transport].append({**tp, **latency})
        median = {
            t: {
                k: statistics.median(r[k] for r in rs) if rs[0][k] is not None else None
                for k in rs[0]
            }
            for t, rs in runs.items()
        }
        for transport, m in median.items():
            batching = f"{m['episodes_per_request']:.1f}" if m["episodes_per_request"] else ""
            print(
                f"| {n} | {transport} | {m['episodes_per_s']:.0f} "
                f"| {m['server_us_per_episode']:.0f} | {m['actor_us_per_episode']:.0f} "
                f"| {m['first_ms']:.1f} | {m['p50_ms']:.2f} | {m['p99_ms']:.2f} "
                f"| {m['tail_waiting']:.0%} "
                f"| {m['server_waiting']:.2f} | {batching} |",
                flush=True,
            )
        ratio = median["grpc"]["server_us_per_episode"] / median["shm"]["server_us_per_episode"]
        each = ", ".join(
            f"{g['server_us_per_episode'] / s['server_us_per_episode']:.1f}"
            for g, s in zip(runs["grpc"], runs["shm"], strict=True)
        )
        print(f"| {n} | grpc / shm | | {ratio:.1f}x | | | | | | | runs: {each} |", flush=True)


if __name__ == "__main__":
    main()
