"""What the Python tests of actor/tests and tests/ share, written once: a free loopback port,
a wait for a condition, the live processes, the harness that starts and stops the
processes under test, test certificates, whether a Docker engine answers, and the images
built for the container tests. tests/ is on the path of tests/*.py (pytest's rootdir-less
import), and actor/tests/conftest.py puts it on the actor tests' path."""

from __future__ import annotations

import json
import shutil
import signal
import socket
import subprocess
import time
import urllib.request
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import NamedTuple, TypeVar

import grpc
from ker_actor import ReplayError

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
    (or the replay client's ReplayError) counts as not yet (a server still starting or
    restarting). On timeout it raises
    AssertionError naming ``what``, the last value or error, and the tail of each log."""
    deadline = time.monotonic() + timeout_s
    last: object = None
    while True:
        try:
            last = check()
            if last:
                return last
        except ReplayError as e:
            last = e.code
        except grpc.RpcError as e:
            last = e.code() if hasattr(e, "code") else e
        if time.monotonic() >= deadline:
            break
        time.sleep(interval_s)
    tails = "".join(f"\n--- {p.name}\n{p.read_text()[-1500:]}" for p in logs if p.exists())
    raise AssertionError(
        f"timed out after {timeout_s:g} s waiting for {what} (last: {last!r}){tails}"
    )


class Process(NamedTuple):
    pid: int
    ppid: int
    pgrp: int
    cmdline: str


def live_processes() -> list[Process]:
    """Every live process (not a zombie) that /proc shows."""
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
            cmdline = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode()
        except OSError:
            continue
        # Fields after the command's closing parenthesis: state, ppid, pgrp, ...
        state, ppid, pgrp = stat.rsplit(")", 1)[1].split()[:3]
        if state != "Z":
            found.append(Process(int(entry.name), int(ppid), int(pgrp), cmdline.strip()))
    return found


def docker_answers() -> str | None:
    """None when a Docker engine and docker-compose answer, else why not."""
    if shutil.which("docker") is None or shutil.which("docker-compose") is None:
        return "docker or docker-compose is not installed"
    r = subprocess.run(["docker", "info"], capture_output=True, text=True, timeout=60)
    return None if r.returncode == 0 else f"no Docker engine answers: {r.stderr.strip()[:200]}"


def stop_process(proc: subprocess.Popen, grace_s: float = 30) -> None:
    """SIGTERM, then SIGKILL if it has not exited within ``grace_s``."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(grace_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(10)


def spawn(argv: list[str], log: Path, prefix: Iterable[str] = ()) -> subprocess.Popen:
    """``argv`` (after ``prefix``, e.g. ``ip netns exec NS``, which execs it) from the repo
    root, its stdout and stderr appended to ``log``."""
    with log.open("ab") as out:
        return subprocess.Popen([*prefix, *argv], stdout=out, stderr=subprocess.STDOUT, cwd=ROOT)


class Processes:
    """The processes of one test by name, each logging to ``logdir/NAME.log``; as a context
    manager, stopped in reverse start order at the end (SIGTERM, then SIGKILL)."""

    def __init__(self, logdir: Path):
        self.logdir = logdir
        self.procs: dict[str, subprocess.Popen] = {}

    def start(self, name: str, argv: list[str], prefix: Iterable[str] = ()) -> subprocess.Popen:
        self.procs[name] = spawn(argv, self.log_path(name), prefix)
        return self.procs[name]

    def log_path(self, name: str) -> Path:
        return self.logdir / f"{name}.log"

    def log(self, name: str) -> str:
        return self.log_path(name).read_text()

    def logs(self) -> list[Path]:
        return [self.log_path(n) for n in self.procs]

    def kill(self, name: str) -> None:
        self.procs[name].kill()
        self.procs[name].wait(10)

    def stop(self, name: str) -> None:
        stop_process(self.procs[name])

    def stop_all(self) -> None:
        for proc in reversed(list(self.procs.values())):
            stop_process(proc)

    def __enter__(self) -> Processes:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop_all()


def build_images(env: dict[str, str]) -> None:
    """deploy/build-images.sh with ``env`` (its KER_TAG), as a user would run it."""
    build = subprocess.run(
        [str(ROOT / "deploy" / "build-images.sh")],
        env=env,
        capture_output=True,
        text=True,
        timeout=1200,
    )
    assert build.returncode == 0, build.stdout[-3000:] + build.stderr[-3000:]


def certificates(folder: Path, ip: str = "127.0.0.1") -> tuple[Path, Path, Path]:
    """A CA and a certificate for ``ip`` signed by it, made by deploy/tls-files.sh as a
    user's would be: ca.pem, server.pem, server.key (and a token) in ``folder``/tls."""
    out = folder / "tls"
    subprocess.run(
        [str(ROOT / "deploy" / "tls-files.sh"), "--out", str(out), "--days", "1", ip],
        check=True,
        capture_output=True,
        timeout=120,
    )
    return out / "ca.pem", out / "server.pem", out / "server.key"


def prometheus_targets(port: int) -> dict[str, str]:
    """The Prometheus on 127.0.0.1:``port``: each scrape job's health (up, down, unknown),
    from its targets API; empty while it does not answer."""
    url = f"http://127.0.0.1:{port}/api/v1/targets"
    try:
        with urllib.request.urlopen(url, timeout=5) as r:
            active = json.load(r)["data"]["activeTargets"]
    except OSError:
        return {}
    return {t["labels"]["job"]: t["health"] for t in active}
