"""The actors' TensorBoard event files (tensorboardX), read back with the tensorboard
package: the event log's steps and values, and a real actor's episode statistics. (The
learner's files are read back in tests/test_system.py.)"""

from __future__ import annotations

import pytest
from conftest import run_actor_cli
from ker_actor.environment_loop import Counts, EventLog
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator


def scalars(logdir) -> dict[str, list[tuple[int, float]]]:
    acc = EventAccumulator(str(logdir))
    acc.Reload()
    return {tag: [(e.step, e.value) for e in acc.Scalars(tag)] for tag in acc.Tags()["scalars"]}


def run_reach_actor(server, logdir, actor_id: str, episodes: int, envs: int, interval: float):
    """A FetchReach actor with random actions and --tensorboard; its scalars, read back."""
    r = run_actor_cli(
        "--env", "FetchReach-v4", "--replay", server.address, "--learner", "none",
        "--episodes", str(episodes), "--envs", str(envs), "--actor-id", actor_id,
        "--progress-interval", str(interval), "--tensorboard", str(logdir),
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    return scalars(logdir / actor_id)


def test_events_read_back_with_their_steps_and_values(tmp_path):
    log = EventLog(tmp_path, interval_s=0)
    counts = Counts(started=0.0)
    for steps, success, ret in ((100, False, -37.5), (200, True, -12.5), (2**40, True, 0.0)):
        counts.steps, counts.episodes = steps, counts.episodes + 1
        counts.recent.append(success)
        counts.returns.append(ret)
        counts.lags.append(2)
        log._write(counts, now=10.0)
    log.close(counts, now=10.0)  # nothing since the last event: nothing more written
    got = scalars(tmp_path)
    want = {
        "actor/success": [0.0, 0.5, 2 / 3],
        "actor/return": [-37.5, -25.0, -50 / 3],
        "actor/policy_lag": [2.0, 2.0, 2.0],
        "actor/steps_per_s": [10.0, 20.0, 2**40 / 10],
    }
    assert set(got) == set(want)
    for tag, values in want.items():
        assert [s for s, _ in got[tag]] == [100, 200, 2**40], tag
        assert [v for _, v in got[tag]] == pytest.approx(values, rel=1e-6), tag


def test_an_actor_writes_its_episode_statistics(replay_server, tmp_path):
    got = run_reach_actor(replay_server(), tmp_path, "tb", episodes=12, envs=2, interval=0.01)
    assert set(got) == {"actor/success", "actor/return", "actor/policy_lag", "actor/steps_per_s"}
    steps = [s for s, _ in got["actor/return"]]
    assert steps == sorted(steps) and steps[-1] == 12 * 50, "the actor's own env steps"
    # Random actions on FetchReach: every step's reward is -1 or 0, 50 steps an episode,
    # and most of them miss the goal.
    returns = [v for _, v in got["actor/return"]]
    assert all(-50.0 <= v <= 0.0 for v in returns) and min(returns) < -10, returns
    assert all(0.0 <= v <= 1.0 for _, v in got["actor/success"])
    assert all(v == 0.0 for _, v in got["actor/policy_lag"]), "no learner, no versions"


def test_episodes_since_the_last_progress_line_are_written_at_the_end(replay_server, tmp_path):
    got = run_reach_actor(replay_server(), tmp_path, "end", episodes=2, envs=1, interval=0)
    assert [s for s, _ in got["actor/success"]] == [100]
