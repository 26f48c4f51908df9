"""The loop that runs an :class:`ker_actor.actor.Actor`: rounds of one episode per env, until
``should_stop()`` or the episode budget ends it; an eval actor's rounds wait for the
schedule. What is made of each round (the progress line, TensorBoard, the eval log) is up to
its observers, as Acme's loggers are apart from its loop."""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

import numpy as np
from tensorboardX import SummaryWriter

from .actor import Actor
from .episode import EpisodeArrays
from .evaluation import EvalRow, EvalSchedule
from .rollout import Rollout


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
    # When the loop started (time.monotonic()), for the rates.
    started: float = field(default_factory=time.monotonic)

    def steps_per_s(self, now: float) -> float:
        return self.steps / max(now - self.started, 1e-9)


@dataclass(frozen=True)
class Round:
    """One round's episodes (one per env, fewer at the end of the budget), handed over."""

    episodes: Sequence[EpisodeArrays]
    returns: Sequence[float]
    # The policy version the round acted with (an eval round's; 0: random actions).
    version: int
    # The eval slot the round stands for, (env steps, scheduled steps); None for training.
    due: tuple[int, int] | None


class Observer(Protocol):
    """Sees every round after its episodes are counted, and the end of the loop."""

    def observe(self, round: Round, counts: Counts, now: float) -> None: ...

    def close(self, counts: Counts, now: float) -> None: ...


class EnvironmentLoop:
    def __init__(
        self,
        rollout: Rollout,
        actor: Actor,
        should_stop: Callable[[], bool],
        *,
        interrupted: Callable[[], bool],
        observers: Sequence[Observer] = (),
        schedule: EvalSchedule | None = None,
        episodes: int = 0,
        pause_s: float = 0.0,
        pause: Callable[[float], object] | None = None,
    ):
        self.rollout = rollout
        self.actor = actor
        # Every wait asks it (for the schedule, for room in the sink, each second of a
        # pause): a signal, or the learner gone.
        self.should_stop = should_stop
        # What cuts a round short: a signal only (a round's episodes are worth keeping).
        self.interrupted = interrupted
        self.observers = list(observers)
        self.schedule = schedule
        # The episode budget (0: none) and the sleep between rounds (--pause).
        self.episodes = episodes
        self.pause_s = pause_s
        self.pause = pause or threading.Event().wait
        self.counts = Counts()

    def close(self) -> None:
        now = time.monotonic()
        for o in self.observers:
            o.close(self.counts, now)

    def _pause(self, seconds: float) -> None:
        """--pause, a second at a time, so that a long pause keeps asking should_stop."""
        end = time.monotonic() + seconds
        while not self.should_stop() and (left := end - time.monotonic()) > 0:
            self.pause(min(1.0, left))

    def budget_left(self) -> bool:
        return self.episodes == 0 or self.counts.episodes < self.episodes

    def run(self) -> None:
        counts = self.counts
        counts.started = time.monotonic()
        while not self.should_stop() and self.budget_left():
            due = None
            if self.schedule:
                due = self.schedule.wait(self.should_stop)
                if due is None:
                    break
            self.actor.begin_round()
            acted_with = self.actor.version
            batch = self.rollout.run(self.actor.select_action, self.interrupted)
            returns = self.rollout.last_returns
            if self.episodes:
                batch = batch[: self.episodes - counts.episodes]
            for ep, ret in zip(batch, returns, strict=False):
                self.actor.observe(ep, self.should_stop)
                counts.episodes += 1
                counts.steps += ep.steps
                counts.recent.append(bool(ep.successes[-1]))
                counts.returns.append(ret)
                counts.lags.append(self.actor.policies.version - acted_with)
            if self.pause_s and batch:
                self._pause(self.pause_s)
            done = Round(batch, returns[: len(batch)], acted_with, due)
            now = time.monotonic()
            for o in self.observers:
                o.observe(done, counts, now)


class Every:
    """True once each ``interval_s`` seconds (0: never), counted from when it is made."""

    def __init__(self, interval_s: float):
        self.interval_s = interval_s
        self._last = time.monotonic()

    def __call__(self, now: float) -> bool:
        if not self.interval_s or now - self._last < self.interval_s:
            return False
        self._last = now
        return True


class ProgressLine:
    """Prints the actor's counts every ``interval_s`` seconds (0: never); ``status()`` adds
    what the caller knows (the policy version, episodes not yet acknowledged)."""

    def __init__(self, actor_id: str, interval_s: float, status: Callable[[], str]):
        self.actor_id = actor_id
        self.due = Every(interval_s)
        self.status = status

    def observe(self, round: Round, counts: Counts, now: float) -> None:
        if not self.due(now):
            return
        recent = counts.recent
        print(
            f"[{self.actor_id}] {counts.episodes} episodes, "
            f"{counts.steps_per_s(now):.0f} steps/s, "
            f"success {np.mean(recent) if recent else 0:.2f} (last {len(recent)}), "
            f"{self.status()}",
            flush=True,
        )

    def close(self, counts: Counts, now: float) -> None:
        pass


class EventLog:
    """The actor's episode statistics as TensorBoard scalars (tensorboardX) in ``logdir``,
    at the actor's env steps: every ``interval_s`` seconds (0: at the end only) and at the
    end for the episodes since. Each event is flushed as it is written, so a killed actor
    loses none that were written."""

    def __init__(self, logdir: str | Path, interval_s: float):
        self.writer = SummaryWriter(str(logdir), max_queue=1, flush_secs=1)
        self.due = Every(interval_s)
        self._written_at = 0

    def _write(self, counts: Counts, now: float) -> None:
        values = {
            "actor/success": float(np.mean(counts.recent)),
            "actor/return": float(np.mean(counts.returns)),
            "actor/policy_lag": float(np.mean(counts.lags)),
            "actor/steps_per_s": counts.steps_per_s(now),
        }
        for tag, v in values.items():
            self.writer.add_scalar(tag, v, counts.steps)
        self.writer.flush()
        self._written_at = counts.episodes

    def observe(self, round: Round, counts: Counts, now: float) -> None:
        if self.due(now) and counts.recent:
            self._write(counts, now)

    def close(self, counts: Counts, now: float) -> None:
        if counts.episodes > self._written_at:
            self._write(counts, now)
        self.writer.close()


class EvalLog:
    """Logs each scheduled eval round that ran every env to its end to the schedule."""

    def __init__(self, schedule: EvalSchedule, envs: int):
        self.schedule = schedule
        self.envs = envs

    def observe(self, round: Round, counts: Counts, now: float) -> None:
        if round.due and len(round.episodes) == self.envs:
            successes = sum(bool(ep.successes[-1]) for ep in round.episodes)
            self.schedule.record(
                EvalRow(round.due[0], round.due[1], round.version, self.envs, successes)
            )

    def close(self, counts: Counts, now: float) -> None:
        pass
