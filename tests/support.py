"""What the Python tests of actor/tests and tests/ share, written once: a free loopback port,
and a wait for a condition. tests/ is on the path of tests/*.py (pytest's rootdir-less
import), and actor/tests/conftest.py puts it on the actor tests' path."""

from __future__ import annotations

import socket
import time
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import TypeVar

import grpc

ROOT = Path(__file__).resolve().parents[1]

T = TypeVar("T")


def free_port() -> int:
    """A loopback port nothing listens on now (the OS's pick for port 0)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def listening(port: int) -> bool:
    with socket.socket() as s:
        return s.connect_ex(("127.0.0.1", port)) == 0


def wait_for(
    what: str,
    check: Callable[[], T],
    timeout_s: float = 60.0,
    *,
    interval_s: float = 0.5,
    logs: Iterable[Path] = (),
) -> T:
    """Polls ``check()`` until it returns something true, and returns that. A gRPC error
    counts as not yet (a server still starting or restarting). On timeout it raises
    AssertionError naming ``what``, the last value or error, and the tail of each log."""
    deadline = time.monotonic() + timeout_s
    last: object = None
    while True:
        try:
            last = check()
            if last:
                return last
        except grpc.RpcError as e:
            last = e.code() if hasattr(e, "code") else e
        if time.monotonic() >= deadline:
            break
        time.sleep(interval_s)
    tails = "".join(f"\n--- {p.name}\n{p.read_text()[-1500:]}" for p in logs if p.exists())
    raise AssertionError(
        f"timed out after {timeout_s:g} s waiting for {what} (last: {last!r}){tails}"
    )
