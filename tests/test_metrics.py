"""Prometheus metrics (`--metrics-listen`) scraped from the real binaries: a replay server
with a write-ahead log, fed synthetic FetchPush episodes from two actors (one of them bad,
one of an unknown task) and sampled; then a learner training on it. Every figure checked is
one the test caused, so a metric that stops counting, or counts the wrong thing, fails."""

from __future__ import annotations

import re
import socket
import subprocess
import urllib.request

import numpy as np
from ker_actor import ReplayClient
from ker_actor.synthetic import push_episode
from ker_actor.wire import f32, from_f32
from support import ROOT, Processes, free_port, wait_for

BIN = ROOT / "target" / "release"
PUSH = "FetchPush-v4"
LINE = re.compile(r"^([a-zA-Z_:][a-zA-Z0-9_:]*)(?:\{(.*)\})? (\S+)$")
LABEL = re.compile(r'(\w+)="((?:[^"\\]|\\.)*)"')


def scrape(port: int) -> dict[tuple[str, frozenset], float]:
    """/metrics as {(name, labels): value}, parsed from the text exposition format."""
    with urllib.request.urlopen(f"http://127.0.0.1:{port}/metrics", timeout=5) as r:
        assert r.status == 200
        text = r.read().decode()
    out = {}
    for line in text.splitlines():
        if not line or line.startswith("#"):
            continue
        m = LINE.match(line)
        assert m, f"not an exposition line: {line!r}"
        labels = frozenset(LABEL.findall(m.group(2) or ""))
        out[(m.group(1), labels)] = float(m.group(3))
    return out


def value(metrics: dict, name: str, **labels: str) -> float | None:
    return metrics.get((name, frozenset(labels.items())))


def test_replay_and_learner_metrics_count_what_happened(tmp_path):
    replay_port, replay_metrics, learner_port, learner_metrics = (free_port() for _ in range(4))
    procs = Processes(tmp_path)
    logs = [procs.log_path("replay"), procs.log_path("learner")]
    replay = procs.start(
        "replay",
        [
            str(BIN / "replay"),
            "serve",
            f"--listen=127.0.0.1:{replay_port}",
            f"--metrics-listen=127.0.0.1:{replay_metrics}",
            f"--data-dir={tmp_path / 'data'}",
            "--samples-per-insert=0",
            "--min-size=1",
        ],
    )
    try:
        client = wait_for(
            "the replay server",
            lambda: (c := ReplayClient(f"127.0.0.1:{replay_port}")).stats() and c,
            30,
            logs=logs,
        )
        rng = np.random.default_rng(3)
        good = [push_episode(rng, "alpha") for _ in range(4)] + [push_episode(rng, "beta")]
        bad = push_episode(rng, "beta")
        obs = from_f32(bad.observations).copy()
        obs[3] = np.nan
        bad.observations = f32(obs)
        unknown = push_episode(rng, "beta")
        unknown.env_id = "NoSuchTask-v0"
        acks = client.insert_many([*good, bad, unknown])
        assert [a.ok for a in acks] == [True] * 5 + [False, False], acks
        for seed in (1, 2, 3):
            client.sample(PUSH, batch_size=64, seed=seed)

        table = {"table": PUSH}
        copies = sum(a.copies_stored - 1 for a in acks[:5])

        def replay_counted():
            m = scrape(replay_metrics)
            return m if value(m, "ker_replay_sampled_batches_total", **table) == 3 else None

        m = wait_for("the replay server's metrics", replay_counted, 15, logs=logs)
        assert value(m, "ker_replay_episodes_inserted_total", **table) == 5
        assert value(m, "ker_replay_transitions_inserted_total", **table) == 250
        assert value(m, "ker_replay_episodes_refused_total", **table) == 1
        assert value(m, "ker_replay_transitions_refused_total", **table) == 50
        assert value(m, "ker_replay_episodes_refused_total", table="unknown") == 1
        assert value(m, "ker_replay_invalid_episodes_total") == 2
        assert value(m, "ker_replay_ker_copies_stored_total", **table) == copies > 0
        stored = value(m, "ker_replay_table_episodes", **table, kind="augmented")
        assert stored == copies, "the augmented episodes stored are the copies counted"
        assert value(m, "ker_replay_table_episodes", **table, kind="real") == 5
        assert value(m, "ker_replay_sampled_transitions_total", **table) == 3 * 64
        assert value(m, "ker_replay_actor_episodes_total", **table, actor="alpha") == 4
        assert value(m, "ker_replay_actor_episodes_total", **table, actor="beta") == 1
        assert value(m, "ker_replay_wal_bytes_total") > 5 * 50 * 25 * 4
        # --wal-sync always: at least one fsync per acknowledged insert call.
        assert value(m, "ker_replay_wal_fsync_seconds_count") >= 1
        assert value(m, "ker_replay_rate_limiter_waiting", **table, side="sample") == 0

        procs.start(
            "learner",
            [
                str(BIN / "learner"),
                f"--replay=http://127.0.0.1:{replay_port}",
                f"--listen=127.0.0.1:{learner_port}",
                f"--metrics-listen=127.0.0.1:{learner_metrics}",
                f"--env={PUSH}",
                f"--run-dir={tmp_path / 'run'}",
                "--log-interval-s=1",
                "--threads=1",
                "--no-tensorboard",
            ],
        )

        def learner_counted():
            try:
                m = scrape(learner_metrics)
            except OSError:  # not listening yet
                return None
            rows = value(m, "ker_learner_env_steps")
            return m if rows is not None and value(m, "ker_learner_updates_total") >= 45 else None

        lm = wait_for("the learner's metrics", learner_counted, 120, logs=logs)
        updates = value(lm, "ker_learner_updates_total")
        assert value(lm, "ker_learner_batch_wait_seconds_count") >= updates - 1
        assert value(lm, "ker_learner_update_seconds_count") >= updates - 1
        assert value(lm, "ker_learner_env_steps") == 250
        assert np.isfinite(value(lm, "ker_learner_loss", net="critic"))
        assert np.isfinite(value(lm, "ker_learner_loss", net="actor"))
        assert value(lm, "ker_learner_entropy_alpha") is None, "a DDPG learner has no α"
        # A policy every 40 updates (publish_every).
        assert value(lm, "ker_learner_policy_version") >= 1
        # The learner's samples show on the replay side too.
        wait_for(
            "the learner's samples in the replay metrics",
            lambda: (
                value(scrape(replay_metrics), "ker_replay_sampled_batches_total", **table) > 3 + 10
            ),
            15,
            logs=logs,
        )
        client.close()
    finally:
        procs.stop_all()
    assert replay.returncode == 0, logs[0].read_text()[-2000:]


def test_a_taken_metrics_port_is_refused_naming_the_flag(tmp_path):
    port = free_port()
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", port))
        taken.listen()
        run = subprocess.run(
            [
                str(BIN / "replay"),
                "serve",
                f"--listen=127.0.0.1:{free_port()}",
                f"--metrics-listen=127.0.0.1:{port}",
            ],
            capture_output=True,
            text=True,
            timeout=30,
        )
    assert run.returncode != 0
    assert f"cannot serve metrics on 127.0.0.1:{port}" in run.stderr
    assert "--metrics-listen" in run.stderr
