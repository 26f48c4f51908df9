"""A pytest plugin that makes an interrupted test run tear down its fixtures and leave no
process behind.

tests/run.sh loads it into both of its pytest runs with `-p interrupts`. Both run as
background jobs, which a shell starts with SIGINT ignored, and SIGTERM (the script's exit
trap, a cancelled CI job) ends Python without unwinding: either way their teardown would
be skipped, leaving compose projects, swarm stacks or the swarm itself on the Docker
engine. Here both signals become KeyboardInterrupt, which pytest turns into an orderly
stop that runs every teardown. A test that dies mid-way (interrupted, or failing before
it stops what it started) may still leave a subprocess running: at the session's end any
process still descended from pytest is stopped, and named.

Not a conftest.py: a second module of that name would shadow actor/tests/conftest.py,
whose names the actor tests import.
"""

from __future__ import annotations

import os
import signal
import time

import pytest
from support import live_processes


def _interrupt(signum: int, _frame: object) -> None:
    # Once only: a Ctrl-C is followed by the exit trap's SIGTERM, and a second
    # KeyboardInterrupt would cut the first one's teardown short. The processes the
    # teardown starts (`docker compose down`) inherit the ignoring too, so a second Ctrl-C
    # stops none of them; a teardown that hangs is ended with kill -9.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    raise KeyboardInterrupt(f"stopped by {signal.Signals(signum).name}")


def pytest_configure(config: pytest.Config) -> None:
    signal.signal(signal.SIGINT, _interrupt)
    signal.signal(signal.SIGTERM, _interrupt)


def _descendants(root: int) -> list[tuple[int, str]]:
    """The live processes below ``root``: (pid, command line) each."""
    children: dict[int, list[tuple[int, str]]] = {}
    for p in live_processes():
        children.setdefault(p.ppid, []).append((p.pid, p.cmdline))
    found, todo = [], [root]
    while todo:
        for child in children.get(todo.pop(), []):
            found.append(child)
            todo.append(child[0])
    return found


def _signal(pid: int, signum: int) -> None:
    try:
        os.kill(pid, signum)
    except ProcessLookupError:
        pass


@pytest.hookimpl(trylast=True)
def pytest_sessionfinish(session: pytest.Session) -> None:
    left = _descendants(os.getpid())
    if not left:
        return
    reporter = session.config.pluginmanager.get_plugin("terminalreporter")
    for pid, cmdline in left:
        if reporter is not None:
            reporter.write_line(f"a test left pid {pid} running, stopped now: {cmdline[:200]}")
        _signal(pid, signal.SIGTERM)
    deadline = time.monotonic() + 5
    while time.monotonic() < deadline and _descendants(os.getpid()):
        time.sleep(0.1)
    for pid, _ in _descendants(os.getpid()):
        _signal(pid, signal.SIGKILL)
