"""scripts/run.sh stopped by SIGINT at each stage of its start (the replay server starting,
the learner starting, the actors starting, everything running) stops every process it
started and exits 130. Each run is its own process group, so what is left is found by
group, whatever its name; a leftover is killed when the test ends."""

from __future__ import annotations

import os
import queue
import signal
import subprocess
import threading
import time

import grpc
import pytest
from ker_actor.wire import replay_pb2, replay_pb2_grpc
from support import ROOT, free_port, listening, live_processes, wait_for

ACTORS = 2
# The line run.sh prints as each stage begins, and the one the next stage begins with (none
# may follow the signal: it came in that stage).
STAGES = {
    "replay starting": ("== replay server on", "== learner on"),
    "learner starting": ("== learner on", "actor process(es)"),
    "actors starting": (f"== {ACTORS} actor process(es)", None),
    "running": (f"== {ACTORS} actor process(es)", None),
}


def group_members(pgid: int) -> list[str]:
    """The live processes of process group ``pgid``: 'pid command' each."""
    return [f"{p.pid} {p.cmdline}" for p in live_processes() if p.pgrp == pgid]


def default_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def training_actors(replay_port: int) -> set[str]:
    with grpc.insecure_channel(f"127.0.0.1:{replay_port}") as channel:
        stats = replay_pb2_grpc.ReplayServiceStub(channel).Stats(
            replay_pb2.StatsRequest(), timeout=5
        )
    return {a.actor_id for t in stats.tables for a in t.actors if a.episodes > 0}


@pytest.mark.parametrize("stage", list(STAGES))
def test_sigint_at_each_stage_of_the_start_leaves_no_process(tmp_path, stage):
    for binary in ("replay", "learner"):
        if not (ROOT / "target" / "release" / binary).exists():
            pytest.fail(f"target/release/{binary} is missing: cargo build --release (tests/run.sh)")
    replay_port, learner_port = free_port(), free_port()
    run = subprocess.Popen(
        [
            str(ROOT / "scripts" / "run.sh"),
            "--env",
            "FetchReach-v4",
            "--actors",
            str(ACTORS),
            "--envs",
            "1",
            "--max-env-steps",
            "20000",
            "--run-dir",
            str(tmp_path / "run"),
            "--replay-port",
            str(replay_port),
            "--learner-port",
            str(learner_port),
        ],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
        env={**os.environ, "KER_SKIP_BUILD": "1"},
        # As a terminal's Ctrl-C finds it: a test suite started in the background (`cmd &`
        # in a script) has SIGINT ignored, which run.sh would inherit and could not trap.
        preexec_fn=default_sigint,
    )
    lines: queue.Queue[str | None] = queue.Queue()
    output: list[str] = []

    def read() -> None:
        for line in run.stdout:
            lines.put(line)
        lines.put(None)

    threading.Thread(target=read, daemon=True).start()
    marker, next_stage = STAGES[stage]
    try:
        deadline = time.monotonic() + 120
        while not output or marker not in output[-1]:
            line = lines.get(timeout=max(0.1, deadline - time.monotonic()))
            assert line is not None, f"run.sh ended before {marker!r}:\n{''.join(output)}"
            output.append(line)
        if stage == "running":
            wait_for(
                "episodes from every training actor process",
                lambda: training_actors(replay_port) >= {f"train-{i}" for i in range(ACTORS)},
                timeout_s=120,
                interval_s=0.2,
            )
        os.kill(run.pid, signal.SIGINT)
        assert run.wait(90) == 130, "".join(output)
        while (line := lines.get(timeout=10)) is not None:
            output.append(line)
        text = "".join(output)
        assert "== stopping" in text, text
        if next_stage:
            assert next_stage not in text, f"the signal came after {stage}:\n{text}"
        if stage == "running":
            # Stopped before the replay server, the actors had every episode acknowledged.
            logs = (tmp_path / "run" / "actors.log").read_text()
            logs += (tmp_path / "run" / "eval.log").read_text()
            for actor in [f"train-{i}" for i in range(ACTORS)] + ["eval"]:
                assert f"[{actor}] done:" in logs, logs[-3000:]
        left = group_members(run.pid)
        assert left == [], f"left running after SIGINT while {stage}: {left}\n{text}"
        assert not listening(replay_port) and not listening(learner_port)
    finally:
        if run.poll() is None:
            run.kill()
            run.wait(10)
        if group_members(run.pid):
            os.killpg(run.pid, signal.SIGKILL)
