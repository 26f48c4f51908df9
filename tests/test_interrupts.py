"""tests/interrupts.py, the plugin tests/run.sh loads into its pytest runs: a run stopped by
SIGINT or SIGTERM still tears its fixtures down, even when it was started as a background
job (SIGINT ignored) and a second signal (the exit trap's SIGTERM) follows the first."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest
from support import ROOT, live_processes, wait_for

INNER = """
import pathlib, subprocess, time, pytest

@pytest.fixture
def engine_state(tmp_path_factory):
    yield
    time.sleep(1)  # a teardown that takes a while, as `docker compose down` does
    pathlib.Path({torn!r}).write_text("torn down")

def test_waits(engine_state):
    # A process the test never stops: it dies mid-way.
    leak = subprocess.Popen(["sleep", "300"])
    pathlib.Path({started!r}).write_text(str(leak.pid))
    time.sleep(60)
"""


def alive(pid: int) -> bool:
    return any(p.pid == pid for p in live_processes())


def background_job() -> None:
    # What a shell does to a job it starts with `&` when job control is off.
    signal.signal(signal.SIGINT, signal.SIG_IGN)


@pytest.mark.parametrize("first", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_a_signalled_background_run_tears_its_fixtures_down(tmp_path, first):
    started, torn = tmp_path / "started", tmp_path / "torn"
    (tmp_path / "test_inner.py").write_text(INNER.format(started=str(started), torn=str(torn)))
    env = {**os.environ, "PYTHONPATH": str(ROOT / "tests")}
    proc = subprocess.Popen(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-p", "interrupts"]
        + ["test_inner.py"],
        cwd=tmp_path,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        preexec_fn=background_job,
    )
    try:
        wait_for("the inner test to start", started.exists, 30, interval_s=0.1)
        proc.send_signal(first)
        # The exit trap's SIGTERM follows, while the second-long teardown runs.
        time.sleep(0.3)
        proc.send_signal(signal.SIGTERM)
        out, _ = proc.communicate(timeout=30)
    finally:
        proc.kill()
    assert torn.exists(), f"the fixture was not torn down; pytest said:\n{out}"
    leak = int(started.read_text())
    assert not alive(leak), f"pid {leak}, which the test started, is still running:\n{out}"
    assert f"a test left pid {leak} running, stopped now: sleep 300" in out
    # pytest's exit status for an interrupted run.
    assert proc.returncode == 2, out


def test_the_test_command_loads_the_plugin_into_both_pytest_runs():
    script = (ROOT / "tests" / "run.sh").read_text()
    assert "pytest_args=(-q -rs -p no:cacheprovider -p interrupts)" in script
    assert script.count('"${pytest_args[@]}"') == 2
