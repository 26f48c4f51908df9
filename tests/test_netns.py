"""Actors on another host: two network namespaces made by the test, joined by a veth pair on
a private /30 that exists only inside them. The replay server and the learner listen in
one over TLS with a token; two actors in the other reach them. Episodes arrive; a wrong
token and a plain-text client are refused; the link is cut for 30 s (ip link down) and
the actors resume by themselves, and the store holds every episode they were told was
stored. Needs root and iproute2; skips, saying why, without them. Everything the test made
(namespaces, the veth pair, processes) is gone afterwards."""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest
from support import ROOT, Processes, certificates, wait_for

BIN = ROOT / "target" / "release"
VENV_BIN = Path(sys.executable).parent
ENV = "FetchReach-v4"
CUT_S = 30
# Exit code of an actor whose token a server refused (ker_actor.cli.ExitCode).
ACCESS_REFUSED = 6


def ip(*args: str) -> None:
    subprocess.run(["ip", *args], check=True, capture_output=True, timeout=30)


def namespaces_possible() -> str | None:
    if os.geteuid() != 0:
        return "network namespaces need root"
    if shutil.which("ip") is None:
        return "no ip command (Debian: iproute2)"
    probe = f"kerprobe{os.getpid()}"
    r = subprocess.run(["ip", "netns", "add", probe], capture_output=True, text=True)
    if r.returncode != 0:
        return f"ip netns add failed: {r.stderr.strip()[:200]}"
    subprocess.run(["ip", "netns", "del", probe], capture_output=True)
    return None


@pytest.fixture
def hosts():
    """Two namespaces, server and actors, linked by a veth pair: (server ns, actor ns,
    server address, the actor side's link name)."""
    why = namespaces_possible()
    if why:
        pytest.skip(why)
    pid = os.getpid()
    server, actors = f"kersrv{pid}", f"keract{pid}"
    # A /30 of 10.0.0.0/8 picked per process; it exists only inside the two namespaces.
    net = f"10.{200 + pid % 50}.{pid // 50 % 250}"
    link_s, link_a = f"kvs{pid % 100000}", f"kva{pid % 100000}"
    made = []
    try:
        for ns in (server, actors):
            ip("netns", "add", ns)
            made.append(ns)
            ip("-n", ns, "link", "set", "lo", "up")
        # Made inside the namespaces, so that nothing of it is ever on the host.
        ip(
            "link",
            "add",
            link_s,
            "netns",
            server,
            "type",
            "veth",
            "peer",
            "name",
            link_a,
            "netns",
            actors,
        )
        ip("-n", server, "addr", "add", f"{net}.1/30", "dev", link_s)
        ip("-n", actors, "addr", "add", f"{net}.2/30", "dev", link_a)
        ip("-n", server, "link", "set", link_s, "up")
        ip("-n", actors, "link", "set", link_a, "up")
        yield server, actors, f"{net}.1", link_a
    finally:
        # Deleting a namespace deletes the veth end inside it, and so the pair.
        for ns in made:
            subprocess.run(["ip", "netns", "del", ns], capture_output=True, timeout=30)


def in_ns(ns: str) -> list[str]:
    """What runs a program in ``ns``: `ip netns exec` execs it, so the pid is the program's."""
    return ["ip", "netns", "exec", ns]


def test_actors_in_another_namespace_over_tls_survive_a_cut_link(hosts, tmp_path):
    server_ns, actor_ns, addr, link = hosts
    ca, cert, key = certificates(tmp_path, ip=addr)
    token = tmp_path / "token"
    token.write_text("netns-test-token\n")
    wrong = tmp_path / "wrong-token"
    wrong.write_text("not-the-token\n")
    tls = ["--tls-cert", str(cert), "--tls-key", str(key), "--token-file", str(token)]
    replay, learner = f"{addr}:50051", f"{addr}:50052"
    procs = Processes(tmp_path)
    logs = {n: procs.log_path(n) for n in ("replay", "learner", "actor-0", "actor-1")}
    # The store's count once the actors have stopped, before the server does.
    final = None

    def stats() -> dict | None:
        """`replay stats` from the server's namespace; None while it does not answer."""
        r = subprocess.run(
            ["ip", "netns", "exec", server_ns, str(BIN / "replay"), "stats"]
            + ["--addr", f"https://{replay}", "--tls-ca", str(ca), "--token-file", str(token)]
            + ["--format", "json"],
            capture_output=True,
            text=True,
            timeout=30,
        )
        return json.loads(r.stdout) if r.returncode == 0 else None

    def stored() -> int:
        now = stats()
        assert now is not None, logs["replay"].read_text()[-2000:]
        tables = now["tables"]
        return tables[0]["real_episodes"] if tables else 0

    try:
        procs.start(
            "replay",
            [str(BIN / "replay"), "serve", "--listen", replay, *tls]
            + ["--data-dir", str(tmp_path / "data"), "--min-size", "100"],
            in_ns(server_ns),
        )
        wait_for("the replay server", lambda: stats() is not None, 30, logs=logs.values())
        procs.start(
            "learner",
            [str(BIN / "learner"), "--replay", f"https://{replay}", "--listen", learner, *tls]
            + ["--tls-ca", str(ca), "--env", ENV, "--run-dir", str(tmp_path / "run")]
            + ["--threads", "1", "--no-tensorboard"],
            in_ns(server_ns),
        )
        actor_argv = [str(VENV_BIN / "ker-actor"), "--env", ENV, "--replay", replay]
        actor_argv += ["--learner", learner, "--tls-ca", str(ca), "--envs", "1"]
        actor_argv += ["--connect-timeout", "60", "--progress-interval", "5"]
        for i in range(2):
            procs.start(
                f"actor-{i}",
                [*actor_argv, "--token-file", str(token), "--actor-id", f"netns-{i}"],
                in_ns(actor_ns),
            )

        def actors() -> set[str]:
            return {a["actor_id"] for t in stats()["tables"] for a in t["actors"]}

        # Both actors, each on its own clock: one may start slower than the other one
        # fills the count.
        wait_for(
            "episodes from both actors",
            lambda: stored() >= 10 and actors() == {"netns-0", "netns-1"},
            180,
            logs=logs.values(),
        )

        # A wrong token and a plain-text client are refused.
        refused = subprocess.run(
            ["ip", "netns", "exec", actor_ns, *actor_argv, "--token-file", str(wrong)]
            + ["--episodes", "1", "--actor-id", "intruder"],
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert refused.returncode == ACCESS_REFUSED, refused.stderr[-2000:]
        plain = subprocess.run(
            ["ip", "netns", "exec", actor_ns, str(BIN / "replay"), "stats"]
            + ["--addr", f"http://{replay}", "--token-file", str(token)],
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert plain.returncode != 0, plain.stdout

        # The link goes down for 30 s; the actors go on by themselves once it is back.
        ip("-n", actor_ns, "link", "set", link, "down")
        cut_at = time.monotonic()
        probe = subprocess.run(
            ["ip", "netns", "exec", actor_ns, str(BIN / "replay"), "health"]
            + ["--addr", f"https://{replay}", "--tls-ca", str(ca), "--timeout-ms", "2000"],
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert probe.returncode != 0, "the server answered over a link that is down"
        held = stored()
        time.sleep(max(0.0, CUT_S - (time.monotonic() - cut_at)))
        ip("-n", actor_ns, "link", "set", link, "up")

        def per_actor() -> dict[str, int]:
            return {a["actor_id"]: a["episodes"] for t in stats()["tables"] for a in t["actors"]}

        before = per_actor()
        wait_for(
            "episodes from each actor after the link came back",
            lambda: all(per_actor()[a] >= before[a] + 3 for a in ("netns-0", "netns-1")),
            180,
            logs=logs.values(),
        )
        assert stored() > held
        for i in range(2):
            assert procs.procs[f"actor-{i}"].poll() is None, logs[f"actor-{i}"].read_text()[-2000:]
    finally:
        for name in ("actor-0", "actor-1", "learner", "replay"):
            if name in procs.procs:
                if name == "replay":
                    try:
                        final = stored()
                    except (AssertionError, subprocess.SubprocessError):
                        pass
                procs.stop(name)
    acked = sum(
        int(m)
        for i in range(2)
        for m in re.findall(r"(\d+) acknowledged", logs[f"actor-{i}"].read_text())
    )
    assert acked > 0, [logs[f"actor-{i}"].read_text()[-1000:] for i in range(2)]
    assert final is not None and final >= acked, (final, acked)
