"""A pytest plugin that makes an interrupted test run tear down its fixtures.

tests/run.sh loads it into both of its pytest runs with `-p interrupts`. The container
tests run as a background job, which a shell starts with SIGINT ignored, and SIGTERM (the
script's exit trap, a cancelled CI job) ends Python without unwinding: either way their
teardown would be skipped, leaving compose projects, swarm stacks or the swarm itself on
the Docker engine. Here both signals become KeyboardInterrupt, which pytest turns into an
orderly stop that runs every teardown.

Not a conftest.py: a second module of that name would shadow actor/tests/conftest.py,
whose names the actor tests import.
"""

from __future__ import annotations

import signal


def _interrupt(signum: int, _frame: object) -> None:
    # Once only: a Ctrl-C is followed by the exit trap's SIGTERM, and a second
    # KeyboardInterrupt would cut the first one's teardown short. The processes the
    # teardown starts (`docker compose down`) inherit the ignoring too, so a second Ctrl-C
    # stops none of them; a teardown that hangs is ended with kill -9.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    raise KeyboardInterrupt(f"stopped by {signal.Signals(signum).name}")


def pytest_configure(config: object) -> None:
    signal.signal(signal.SIGINT, _interrupt)
    signal.signal(signal.SIGTERM, _interrupt)
