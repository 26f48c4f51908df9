"""Fixtures: the real ``replay`` binary on a free loopback port."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import grpc
import pytest
from ker_actor.wire import replay_pb2, replay_pb2_grpc

ROOT = Path(__file__).resolve().parents[2]
# free_port and wait_for are written once, in tests/support.py, for both test folders.
sys.path.insert(0, str(ROOT / "tests"))
from support import free_port, spawn, stop_process, wait_for  # noqa: E402

__all__ = ["REPLAY_BIN", "ROOT", "free_port", "run_actor_cli", "wait_for"]
REPLAY_BIN = Path(os.environ.get("KER_REPLAY_BIN", ROOT / "target" / "release" / "replay"))
# Real transitions are stored at once and sampling is free: these tests drive inserts only.
FREE = ["--samples-per-insert", "0", "--min-size", "1"]


class ReplayProcess:
    def __init__(self, port: int, args: list[str], log_path: Path, tls_ca: Path | None = None):
        self.port = port
        # The CA to check that a TLS server is up with; None: plain text.
        self.tls_ca = tls_ca
        self.address = f"127.0.0.1:{port}"
        self.args = args
        self.log_path = log_path
        self.proc: subprocess.Popen | None = None

    def start(self) -> ReplayProcess:
        if not REPLAY_BIN.exists():
            pytest.fail(
                f"{REPLAY_BIN} is missing: build it with "
                "`cargo build --release --workspace --all-targets` (tests/run.sh does)"
            )
        self.proc = spawn(
            [str(REPLAY_BIN), "serve", "--listen", self.address, *self.args], self.log_path
        )
        channel = (
            grpc.secure_channel(
                self.address, grpc.ssl_channel_credentials(self.tls_ca.read_bytes())
            )
            if self.tls_ca
            else grpc.insecure_channel(self.address)
        )
        try:
            grpc.channel_ready_future(channel).result(timeout=20)
        except grpc.FutureTimeoutError:
            self.kill()
            pytest.fail(
                f"replay did not start on {self.address}: {self.log_path.read_text()[-2000:]}"
            )
        finally:
            channel.close()
        return self

    def kill(self) -> None:
        if self.proc and self.proc.poll() is None:
            self.proc.send_signal(signal.SIGKILL)
            self.proc.wait(10)

    def stop(self) -> int:
        self.proc.send_signal(signal.SIGTERM)
        return self.proc.wait(10)

    def close(self) -> None:
        """Stops a server still running (SIGTERM, so it releases its shared memory), or kills it."""
        if self.proc:
            stop_process(self.proc, grace_s=10)

    def stats(self) -> replay_pb2.StatsResponse:
        with grpc.insecure_channel(self.address) as channel:
            return replay_pb2_grpc.ReplayServiceStub(channel).Stats(
                replay_pb2.StatsRequest(), timeout=10
            )

    def table(self, env_id: str) -> replay_pb2.TableStats:
        for t in self.stats().tables:
            if t.env_id == env_id:
                return t
        raise AssertionError(f"no table {env_id} in {self.stats()}")


def pytest_configure(config):
    config.addinivalue_line(
        "markers",
        "package_build: builds the actor's sdist and wheel and installs the wheel into a fresh "
        "venv (pip fetches from PyPI, or its cache); deselect with -m 'not package_build'",
    )


@pytest.fixture
def replay_server(tmp_path):
    """Starts replay servers (``start(*extra_args, port=None, rate_limited=False,
    tls_ca=None)``; the paper's rate limiter only when asked) and stops them afterwards."""
    started: list[ReplayProcess] = []

    def start(
        *args: str,
        port: int | None = None,
        rate_limited: bool = False,
        tls_ca: Path | None = None,
    ) -> ReplayProcess:
        p = ReplayProcess(
            port or free_port(),
            ([] if rate_limited else FREE) + list(args),
            tmp_path / f"replay-{len(started)}.log",
            tls_ca,
        )
        started.append(p)
        return p.start()

    yield start
    for p in started:
        p.close()


def run_actor_cli(*args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "ker_actor.cli", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=ROOT,
    )
