"""When an eval actor evaluates, and the log of what it measured.

The paper's protocol (docs/DESIGN.md §5): after every epoch of 5,000 real env steps, 10
deterministic test rollouts with the current policy. ``EvalSchedule`` reads the real env
steps from the replay server's Stats (eval episodes are not counted there), holds the eval
actor back until the next multiple of ``every`` is reached (``every`` = 0: evaluate round
after round), and appends one row per round to a CSV that survives restarts: a resumed run
goes on from the last threshold it logged instead of evaluating it again.
"""

from __future__ import annotations

import csv
import os
import time
from collections.abc import Callable
from dataclasses import dataclass

import grpc

from .access import PLAIN, Access, AccessRefused
from .wire import replay_pb2, replay_pb2_grpc

COLUMNS = [
    "env_steps",
    "scheduled_steps",
    "policy_version",
    "episodes",
    "successes",
    "success_rate",
    "unix_time",
]


@dataclass(frozen=True)
class EvalRow:
    # Real env steps the replay server had stored when the round started.
    env_steps: int
    # The multiple of `every` this round stands for (= env_steps with every = 0).
    scheduled_steps: int
    policy_version: int
    episodes: int
    successes: int


class EvalSchedule:
    def __init__(
        self,
        replay: str,
        env_id: str,
        every: int,
        log_path: str | None,
        access: Access = PLAIN,
        poll_s: float = 1.0,
    ):
        self.env_id = env_id
        self.every = every
        self.log_path = log_path
        self.poll_s = poll_s
        self.access = access
        self._channel = access.channel(replay)
        self._stub = replay_pb2_grpc.ReplayServiceStub(self._channel)
        self.next_at = 0
        if log_path and os.path.exists(log_path) and os.path.getsize(log_path) > 0:
            with open(log_path, newline="") as f:
                rows = list(csv.DictReader(f))
            if rows and every:
                self.next_at = int(rows[-1]["scheduled_steps"]) + every

    def env_steps(self) -> int | None:
        """Real env steps stored for this env, or None while the server cannot be asked."""
        try:
            stats = self._stub.Stats(
                replay_pb2.StatsRequest(), metadata=self.access.metadata, timeout=10
            )
        except grpc.RpcError as e:
            if e.code() == grpc.StatusCode.UNAUTHENTICATED:
                raise AccessRefused(
                    f"the replay server refused Stats: {e.details()} (--token-file)"
                ) from None
            return None
        return next(
            (t.inserted_real_transitions for t in stats.tables if t.env_id == self.env_id),
            0,
        )

    def wait(self, should_stop: Callable[[], bool]) -> tuple[int, int] | None:
        """Blocks until the next round is due; (env steps now, scheduled steps), or None if
        stopped."""
        while not should_stop():
            steps = self.env_steps()
            if steps is not None and steps >= self.next_at:
                scheduled = (steps // self.every) * self.every if self.every else steps
                # A threshold passed while the actor was down is evaluated once, at the latest one.
                self.next_at = scheduled + self.every if self.every else 0
                return steps, scheduled
            time.sleep(self.poll_s)
        return None

    def record(self, row: EvalRow) -> None:
        if not self.log_path:
            return
        new = not os.path.exists(self.log_path) or os.path.getsize(self.log_path) == 0
        with open(self.log_path, "a", newline="") as f:
            w = csv.writer(f)
            if new:
                w.writerow(COLUMNS)
            w.writerow(
                [
                    row.env_steps,
                    row.scheduled_steps,
                    row.policy_version,
                    row.episodes,
                    row.successes,
                    f"{row.successes / row.episodes:.4f}",
                    f"{time.time():.1f}",
                ]
            )
            f.flush()
            os.fsync(f.fileno())

    def close(self) -> None:
        self._channel.close()
