"""Signals for a pytest that tests/run.sh starts in the background (the container tests).

A background job of a script starts with SIGINT ignored, and a plain SIGTERM ends Python
without its fixtures' teardown: either way a stack, a compose project or a swarm the tests
made would be left on the engine. Here both become KeyboardInterrupt, which pytest turns
into an orderly stop that runs every teardown.
"""

from __future__ import annotations

import signal


def _interrupt(signum, frame):
    raise KeyboardInterrupt(f"signal {signum}")


def pytest_configure(config):
    signal.signal(signal.SIGINT, signal.default_int_handler)
    signal.signal(signal.SIGTERM, _interrupt)
