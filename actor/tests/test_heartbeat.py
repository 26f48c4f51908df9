"""The actor's heartbeat file and `ker-actor health`: fresh, stale, missing, one file per
process; and a real actor beats while it runs."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

from conftest import ROOT, run_actor_cli
from ker_actor.heartbeat import Heartbeat, stale


def test_a_fresh_beat_is_healthy_and_a_stale_or_missing_one_is_not(tmp_path):
    beat = tmp_path / "hb"
    Heartbeat(str(beat))
    assert stale(str(beat), 60) == []
    old = time.time() - 120
    os.utime(beat, (old, old))
    assert "120 s old" in stale(str(beat), 60)[0]
    assert "no heartbeat file" in stale(str(tmp_path / "none"), 60)[0]


def test_every_process_file_must_be_fresh(tmp_path):
    base = tmp_path / "hb"
    for i in range(3):
        Heartbeat(f"{base}.{i}")
    assert stale(str(base), 60) == []
    old = time.time() - 300
    os.utime(f"{base}.1", (old, old))
    (problem,) = stale(str(base), 60)
    assert problem.startswith(f"{base}.1 ")


def test_health_exit_codes_and_a_real_actor_beats(replay_server, tmp_path):
    beat = tmp_path / "hb"
    missing = run_actor_cli("health", "--heartbeat", str(beat))
    assert missing.returncode == 1 and "no heartbeat file" in missing.stderr
    server = replay_server()
    actor = subprocess.Popen(
        [sys.executable, "-m", "ker_actor.cli", "--env=FetchReach-v4"]
        + [f"--replay={server.address}", "--learner=none", "--episodes=100000", "--envs=1"]
        + [f"--heartbeat={beat}"],
        cwd=ROOT,
        stdout=subprocess.DEVNULL,
        stderr=(tmp_path / "actor.log").open("w"),
    )
    # The beats the test sees while the actor runs: the loop keeps touching the file, not
    # only once at start (mtimes, which the touches move at most once a second). Three are
    # enough; then SIGTERM, which an actor answers by flushing its acks and exiting 0.
    seen = set()
    deadline = time.monotonic() + 90
    while actor.poll() is None and len(seen) < 3 and time.monotonic() < deadline:
        if beat.exists():
            seen.add(beat.stat().st_mtime_ns)
        time.sleep(0.2)
    running = actor.poll() is None
    actor.send_signal(signal.SIGTERM)
    assert actor.wait(timeout=60) == 0, (tmp_path / "actor.log").read_text()[-2000:]
    assert running, "the actor stopped before the test saw three beats"
    assert len(seen) >= 3, f"only {len(seen)} distinct beats in 90 s of the actor's run"
    ok = run_actor_cli("health", "--heartbeat", str(beat), "--max-age-s", "60")
    assert ok.returncode == 0, ok.stderr
    tight = run_actor_cli("health", "--heartbeat", str(beat), "--max-age-s", "0")
    assert tight.returncode == 1 and "--max-age-s 0" in tight.stderr
