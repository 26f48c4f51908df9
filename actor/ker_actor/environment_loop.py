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

import numpy as np

from .actor import Actor
from .config import ActorConfig
from .evaluation import EvalRow, EvalSchedule
from .rollout import Rollout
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
    ):
        self.config = config
        self.rollout = rollout
        self.actor = actor
        self.stop = stop
        self.learner = learner
        self.schedule = schedule
        # Sleeps between rounds (--pause); a signal should cut it short.
        self.pause = pause or threading.Event().wait
        self.counts = Counts()

    def should_stop(self) -> bool:
        """A signal, or the learner gone: also what ends a wait for the schedule or for room
        in the sink (a rate limiter waiting for a learner that is gone would hold an add
        forever)."""
        return self.stop() or self.learner()

    def budget_left(self) -> bool:
        return self.config.episodes == 0 or self.counts.episodes < self.config.episodes

    def run(self) -> None:
        c, counts = self.config, self.counts
        started = last_print = time.monotonic()
        while not self.should_stop() and self.budget_left():
            due = None
            if self.schedule:
                due = self.schedule.wait(self.should_stop)
                if due is None:
                    break
            self.actor.begin_round()
            batch = self.rollout.run(self.actor.select_action, self.stop)
            if c.episodes:
                batch = batch[: c.episodes - counts.episodes]
            if due and len(batch) == c.envs:
                successes = sum(bool(ep.successes[-1]) for ep in batch)
                self.schedule.record(
                    EvalRow(due[0], due[1], self.actor.version, len(batch), successes)
                )
            for ep in batch:
                self.actor.observe(ep, self.should_stop)
                counts.episodes += 1
                counts.steps += ep.steps
                counts.recent.append(bool(ep.successes[-1]))
            if c.pause_s and batch:
                self.pause(c.pause_s)
            now = time.monotonic()
            if c.progress_interval_s and now - last_print >= c.progress_interval_s:
                last_print = now
                recent = counts.recent
                print(
                    f"[{c.actor_id}] {counts.episodes} episodes, "
                    f"{counts.steps / (now - started):.0f} steps/s, "
                    f"success {np.mean(recent) if recent else 0:.2f} (last {len(recent)}), "
                    f"policy v{self.actor.policies.version}, {self.actor.sink.unacked} unacked",
                    flush=True,
                )
