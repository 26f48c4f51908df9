"""The loop that runs an :class:`ker_actor.actor.Actor`: rounds of one episode per env,
until a signal, the episode budget or a learner gone too long stops it; an eval actor's
rounds wait for the schedule and are logged. Its counts and stop conditions are attributes,
for the caller's report."""

from __future__ import annotations

import sys
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .actor import Actor
from .config import ActorConfig
from .evaluation import EvalRow, EvalSchedule
from .heartbeat import Heartbeat
from .rollout import Rollout
from .tensorboard import EventWriter
from .variable_source import PolicySource


class LearnerWatch:
    """True, once and for good, when the learner has been unreachable longer than the grace
    (``learner_grace_s``; 0: never)."""

    def __init__(self, address: str | None, grace_s: float, policies: PolicySource):
        self.address = address
        self.grace_s = grace_s
        self.policies = policies
        self.gone = False

    def __call__(self) -> bool:
        if not self.gone and self.grace_s and self.policies.unreachable_for() > self.grace_s:
            self.gone = True
            print(
                f"ker-actor: the learner at {self.address} has been unreachable for more than "
                f"{self.grace_s:g} s (--learner-grace); stopping",
                file=sys.stderr,
                flush=True,
            )
        return self.gone


@dataclass
class Counts:
    episodes: int = 0
    steps: int = 0
    # Whether each of the newest episodes ended in success, for the progress line.
    recent: deque[bool] = field(default_factory=lambda: deque(maxlen=100))
    # Their env returns, and how many policy versions behind the newest one the actor held
    # when each was handed over the policy that collected it was.
    returns: deque[float] = field(default_factory=lambda: deque(maxlen=100))
    lags: deque[int] = field(default_factory=lambda: deque(maxlen=100))


class EnvironmentLoop:
    def __init__(
        self,
        config: ActorConfig,
        rollout: Rollout,
        actor: Actor,
        stop: Callable[[], bool],
        learner: LearnerWatch,
        schedule: EvalSchedule | None = None,
        pause: Callable[[float], object] | None = None,
        heartbeat: Heartbeat | None = None,
    ):
        self.config = config
        self.rollout = rollout
        self.actor = actor
        self.stop = stop
        self.learner = learner
        self.schedule = schedule
        self.heartbeat = heartbeat
        # Sleeps between rounds (--pause); a signal should cut it short.
        self.pause = pause or threading.Event().wait
        self.counts = Counts()
        self.events = (
            EventWriter(Path(config.tensorboard) / config.actor_id) if config.tensorboard else None
        )
        # Episodes counted when the last event was written; when run() started.
        self._events_at = 0
        self._started = time.monotonic()

    def close(self) -> None:
        """Writes the episodes since the last progress line to TensorBoard, and closes it."""
        if self.events is not None:
            if self.counts.episodes > self._events_at:
                self._write_events(self.events, time.monotonic())
            self.events.close()

    def _write_events(self, events: EventWriter, now: float) -> None:
        counts = self.counts
        events.scalars(
            counts.steps,
            {
                "actor/success": float(np.mean(counts.recent)),
                "actor/return": float(np.mean(counts.returns)),
                "actor/policy_lag": float(np.mean(counts.lags)),
                "actor/steps_per_s": counts.steps / max(now - self._started, 1e-9),
            },
        )
        self._events_at = counts.episodes

    def should_stop(self) -> bool:
        """A signal, or the learner gone: also what ends a wait for the schedule or for room
        in the sink (a rate limiter waiting for a learner that is gone would hold an add
        forever). Every wait asks it, so it is where the heartbeat beats."""
        if self.heartbeat is not None:
            self.heartbeat.beat()
        return self.stop() or self.learner()

    def _pause(self, seconds: float) -> None:
        """--pause, a second at a time, so that a long pause keeps the heartbeat."""
        end = time.monotonic() + seconds
        while not self.should_stop() and (left := end - time.monotonic()) > 0:
            self.pause(min(1.0, left))

    def budget_left(self) -> bool:
        return self.config.episodes == 0 or self.counts.episodes < self.config.episodes

    def run(self) -> None:
        c, counts = self.config, self.counts
        started = last_print = self._started = time.monotonic()
        while not self.should_stop() and self.budget_left():
            due = None
            if self.schedule:
                due = self.schedule.wait(self.should_stop)
                if due is None:
                    break
            self.actor.begin_round()
            acted_with = self.actor.version
            batch = self.rollout.run(self.actor.select_action, self.stop)
            returns = self.rollout.last_returns
            if c.episodes:
                batch = batch[: c.episodes - counts.episodes]
            if due and self.schedule and len(batch) == c.envs:
                successes = sum(bool(ep.successes[-1]) for ep in batch)
                self.schedule.record(
                    EvalRow(due[0], due[1], self.actor.version, len(batch), successes)
                )
            for ep, ret in zip(batch, returns, strict=False):
                self.actor.observe(ep, self.should_stop)
                counts.episodes += 1
                counts.steps += ep.steps
                counts.recent.append(bool(ep.successes[-1]))
                counts.returns.append(ret)
                counts.lags.append(self.actor.policies.version - acted_with)
            if c.pause_s and batch:
                self._pause(c.pause_s)
            now = time.monotonic()
            if c.progress_interval_s and now - last_print >= c.progress_interval_s:
                last_print = now
                recent = counts.recent
                if self.events is not None and recent:
                    self._write_events(self.events, now)
                print(
                    f"[{c.actor_id}] {counts.episodes} episodes, "
                    f"{counts.steps / (now - started):.0f} steps/s, "
                    f"success {np.mean(recent) if recent else 0:.2f} (last {len(recent)}), "
                    f"policy v{self.actor.policies.version}, {self.actor.sink.unacked} unacked",
                    flush=True,
                )
