"""scripts/run.sh stopped by SIGINT at each stage of its start (the replay server starting,
the learner starting, the actors starting, everything running) stops every process it
started and exits 130; a part that stops by itself before the learner ends the run, named.
Each run is its own process group, so what is left is found by group, whatever its name; a
leftover is killed when the test ends."""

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


class Run:
    """scripts/run.sh on FetchReach in its own process group, its output read as it comes."""

    def __init__(self, tmp_path) -> None:
        for binary in ("replay", "learner"):
            if not (ROOT / "target" / "release" / binary).exists():
                pytest.fail(
                    f"target/release/{binary} is missing: cargo build --release (tests/run.sh)"
                )
        self.replay_port, self.learner_port = free_port(), free_port()
        self.folder = tmp_path / "run"
        self.process = subprocess.Popen(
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
                str(self.folder),
                "--replay-port",
                str(self.replay_port),
                "--learner-port",
                str(self.learner_port),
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
        self.lines: queue.Queue[str | None] = queue.Queue()
        self.output: list[str] = []
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        for line in self.process.stdout:
            self.lines.put(line)
        self.lines.put(None)

    def until(self, marker: str, timeout_s: float = 120) -> None:
        """Reads the output up to the line with `marker`."""
        deadline = time.monotonic() + timeout_s
        while not self.output or marker not in self.output[-1]:
            line = self.lines.get(timeout=max(0.1, deadline - time.monotonic()))
            assert line is not None, f"run.sh ended before {marker!r}:\n{self.text}"
            self.output.append(line)

    def rest(self) -> str:
        """The whole output, once run.sh has ended."""
        while (line := self.lines.get(timeout=10)) is not None:
            self.output.append(line)
        return self.text

    @property
    def text(self) -> str:
        return "".join(self.output)

    def every_process_gone(self, when: str) -> None:
        left = group_members(self.process.pid)
        assert left == [], f"left running {when}: {left}\n{self.text}"
        assert not listening(self.replay_port) and not listening(self.learner_port)

    def close(self) -> None:
        if self.process.poll() is None:
            self.process.kill()
            self.process.wait(10)
        if group_members(self.process.pid):
            os.killpg(self.process.pid, signal.SIGKILL)


@pytest.mark.parametrize("stage", list(STAGES))
def test_sigint_at_each_stage_of_the_start_leaves_no_process(tmp_path, stage):
    r = Run(tmp_path)
    marker, next_stage = STAGES[stage]
    try:
        r.until(marker)
        if stage == "running":
            wait_for(
                "episodes from every training actor process",
                lambda: training_actors(r.replay_port) >= {f"train-{i}" for i in range(ACTORS)},
                timeout_s=120,
                interval_s=0.2,
            )
        os.kill(r.process.pid, signal.SIGINT)
        assert r.process.wait(90) == 130, r.text
        text = r.rest()
        assert "== stopping" in text, text
        if next_stage:
            assert next_stage not in text, f"the signal came after {stage}:\n{text}"
        if stage == "running":
            # Stopped before the replay server, the actors had every episode acknowledged.
            logs = (r.folder / "actors.log").read_text()
            logs += (r.folder / "eval.log").read_text()
            for actor in [f"train-{i}" for i in range(ACTORS)] + ["eval"]:
                assert f"[{actor}] done:" in logs, logs[-3000:]
        r.every_process_gone(f"after SIGINT while {stage}")
    finally:
        r.close()


# A part that stops by itself before the learner: how it is found in the run's group, the
# signal it gets, and the name run.sh gives it.
PARTS = {
    "training actors": ("--actor-id train", signal.SIGTERM),
    "replay server": ("replay serve", signal.SIGKILL),
}


@pytest.mark.parametrize("part", list(PARTS))
def test_a_part_that_stops_before_the_learner_ends_the_run_and_is_named(tmp_path, part):
    # The learner waits for batches (or episodes) that a stopped replay server (or stopped
    # actors) will never send: run.sh used to wait on it for ever.
    r = Run(tmp_path)
    words, sig = PARTS[part]
    try:
        r.until(f"== {ACTORS} actor process(es)")
        wait_for(
            "episodes from every training actor process",
            lambda: training_actors(r.replay_port) >= {f"train-{i}" for i in range(ACTORS)},
            timeout_s=120,
            interval_s=0.2,
        )
        # The part's first process: the actors' parent, not one of the processes it forked.
        pid = min(p.pid for p in live_processes() if p.pgrp == r.process.pid and words in p.cmdline)
        os.kill(pid, sig)
        assert r.process.wait(60) == 1, r.text
        text = r.rest()
        assert f"run.sh: the {part} stopped (exit " in text and "before the learner" in text, text
        assert "== stopping" in text, text
        r.every_process_gone(f"after the {part} stopped")
    finally:
        r.close()
