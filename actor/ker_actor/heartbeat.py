"""A file whose modification time says the actor's loop is alive, for container health
checks (`ker-actor --heartbeat FILE`, checked by `ker-actor health --heartbeat FILE`).

The loop beats wherever it asks whether to stop: at every round and inside every wait (for
the replay server at start, for room in the replay stream, for the eval schedule, each
second of --pause), so an actor that waits for a server it cannot reach stays healthy, and
one stuck anywhere else goes stale. A round of episodes runs without a beat: keep
--max-age-s above the longest round (50 steps of every env, seconds on a slow machine).
With --processes N, process i beats FILE.i and the check wants every one of them fresh."""

from __future__ import annotations

import argparse
import glob
import os
import sys
import time
from pathlib import Path

# At most one touch per this many seconds.
PERIOD_S = 1.0


class Heartbeat:
    def __init__(self, path: str):
        self.path = Path(path)
        self._last = 0.0
        self.beat()

    def beat(self) -> None:
        now = time.monotonic()
        if now - self._last < PERIOD_S:
            return
        self._last = now
        self.path.touch()


def stale(path: str, max_age_s: float, now: float | None = None) -> list[str]:
    """Why the heartbeat at ``path`` (and its per-process ``path.i`` files) is not fresh;
    empty when every one is."""
    now = time.time() if now is None else now
    files = [path] if os.path.exists(path) else sorted(glob.glob(glob.escape(path) + ".*"))
    if not files:
        return [f"no heartbeat file {path} (or {path}.N): is the actor started with --heartbeat?"]
    out = []
    for f in files:
        age = now - os.stat(f).st_mtime
        if age > max_age_s:
            out.append(f"{f} is {age:.0f} s old (more than --max-age-s {max_age_s:g})")
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="ker-actor health",
        description="Exit 0 if the actor's heartbeat file is fresh (a container health check).",
    )
    p.add_argument("--heartbeat", required=True, help="the file the actor's --heartbeat names")
    p.add_argument("--max-age-s", type=float, default=60.0, help="oldest a fresh beat may be")
    a = p.parse_args(argv)
    problems = stale(a.heartbeat, a.max_age_s)
    for problem in problems:
        print(f"ker-actor health: {problem}", file=sys.stderr)
    return 1 if problems else 0
