"""The actor's loop apart from envs and servers: a scripted rollout and actor, and the
observers it hands each round to (the progress line, the eval log)."""

from __future__ import annotations

import numpy as np
from ker_actor.environment_loop import Counts, EnvironmentLoop, EvalLog, ProgressLine, Round
from ker_actor.episode import EpisodeArrays


def episode(success: bool, steps: int = 3) -> EpisodeArrays:
    return EpisodeArrays(
        observations=np.zeros((steps + 1, 2), np.float32),
        achieved_goals=np.zeros((steps + 1, 1), np.float32),
        desired_goal=np.zeros(1, np.float32),
        actions=np.zeros((steps, 1), np.float32),
        successes=np.array([False] * (steps - 1) + [success]),
    )


class ScriptedRollout:
    """Two envs: round k's episodes succeed in env 0 only when k is odd."""

    def __init__(self):
        self.rounds = 0
        self.last_returns: list[float] = []

    def run(self, policy, should_stop):
        assert not should_stop()
        self.rounds += 1
        odd = self.rounds % 2 == 1
        self.last_returns = [-1.0 * self.rounds, -2.0 * self.rounds]
        return [episode(odd), episode(False)]


class Policies:
    version = 0


class ScriptedActor:
    """Hands episodes to a list; the learner publishes a new version every round."""

    def __init__(self):
        self.policies = Policies()
        self.version = 0
        self.observed: list[EpisodeArrays] = []

    def begin_round(self):
        self.version = self.policies.version

    def select_action(self, obs, goal):
        raise AssertionError("the scripted rollout acts itself")

    def observe(self, ep, should_stop):
        self.observed.append(ep)
        self.policies.version += 1


class Seen:
    def __init__(self):
        self.rounds: list[tuple[Round, int, int]] = []
        self.closed: Counts | None = None

    def observe(self, round, counts, now):
        self.rounds.append((round, counts.episodes, counts.steps))

    def close(self, counts, now):
        self.closed = counts


class Schedule:
    """Every round is due, at 5,000 env steps a round; records what it is given."""

    def __init__(self):
        self.due = 0
        self.rows = []

    def wait(self, should_stop):
        self.due += 5000
        return self.due, self.due

    def record(self, row):
        self.rows.append(row)


def test_observers_see_every_round_and_the_budget_cuts_the_last():
    actor, seen = ScriptedActor(), Seen()
    loop = EnvironmentLoop(
        ScriptedRollout(), actor, lambda: False, interrupted=lambda: False,
        observers=[seen], episodes=5,
    )  # fmt: skip
    loop.run()
    loop.close()
    assert [len(r.episodes) for r, _, _ in seen.rounds] == [2, 2, 1]
    assert [(n, steps) for _, n, steps in seen.rounds] == [(2, 6), (4, 12), (5, 15)]
    # Each round acted with the version it began with; the actor saw every episode.
    assert [r.version for r, _, _ in seen.rounds] == [0, 2, 4]
    assert [list(r.returns) for r, _, _ in seen.rounds] == [[-1, -2], [-2, -4], [-3]]
    assert len(actor.observed) == 5 and seen.closed is loop.counts
    assert list(loop.counts.recent) == [True, False, False, False, True]
    # The lag at hand-over: the newest version once the episode is handed over (one more
    # per episode here) less the round's.
    assert list(loop.counts.lags) == [1, 2, 1, 2, 1]


def test_a_stop_ends_the_loop_before_the_next_round():
    calls = []

    def should_stop():
        calls.append(1)
        return len(calls) > 3

    rollout = ScriptedRollout()
    EnvironmentLoop(rollout, ScriptedActor(), should_stop, interrupted=lambda: False).run()
    # should_stop is asked before each round and by each observe's wait (here: never).
    assert rollout.rounds == 3


def test_the_eval_log_records_only_rounds_that_ran_every_env():
    schedule = Schedule()
    loop = EnvironmentLoop(
        ScriptedRollout(), ScriptedActor(), lambda: False, interrupted=lambda: False,
        observers=[EvalLog(schedule, envs=2)], schedule=schedule, episodes=5,
    )  # fmt: skip
    loop.run()
    # Rounds 1 and 2 ran both envs; round 3 was cut to one episode by the budget.
    assert [(r.env_steps, r.policy_version, r.episodes, r.successes) for r in schedule.rows] == [
        (5000, 0, 2, 1),
        (10000, 2, 2, 0),
    ]


def test_the_progress_line_prints_once_an_interval(capsys):
    line = ProgressLine("a", 10.0, lambda: "policy v3")
    counts = Counts(episodes=4, steps=200, started=0.0)
    counts.recent.extend([True, False, True, True])
    r = Round([], [], 0, None)
    start = line.due._last
    line.observe(r, counts, start + 5)
    line.observe(r, counts, start + 10)
    line.observe(r, counts, start + 15)
    out = capsys.readouterr().out.splitlines()
    assert len(out) == 1 and out[0].startswith("[a] 4 episodes, ")
    assert out[0].endswith("success 0.75 (last 4), policy v3")
    ProgressLine("b", 0, lambda: "").observe(r, counts, start + 1e6)
    assert capsys.readouterr().out == "", "interval 0: never"
