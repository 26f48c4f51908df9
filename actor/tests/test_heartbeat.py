"""The actor's heartbeat file and `ker-actor health`: fresh, stale, missing, one file per
process; and a real actor beats while it runs."""

from __future__ import annotations

import os
import time

from conftest import run_actor_cli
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
    started = time.time()
    run = run_actor_cli(
        "--env=FetchReach-v4",
        f"--replay={server.address}",
        "--learner=none",
        "--episodes=150",
        "--envs=1",
        f"--heartbeat={beat}",
    )
    ended = time.time()
    assert run.returncode == 0, run.stderr
    # The loop kept beating to its end, not only when the actor started.
    assert ended - started > 5, "the run is too short to tell"
    assert ended - beat.stat().st_mtime < 2.5
    ok = run_actor_cli("health", "--heartbeat", str(beat), "--max-age-s", "60")
    assert ok.returncode == 0, ok.stderr
    tight = run_actor_cli("health", "--heartbeat", str(beat), "--max-age-s", "0")
    assert tight.returncode == 1 and "--max-age-s 0" in tight.stderr
