"""Faults under load, with the real binaries: 8 FetchReach actors and a learner. Killing an
actor shows only in the counts; killing the learner leaves the actors collecting with the
last policy and the learner resumes from its checkpoint; killing the replay server (-9,
between checkpoints) and restarting it loses no acknowledged episode, and actors and
learner reconnect by themselves."""

from __future__ import annotations

import re
import signal
import time
from pathlib import Path

import grpc
import pytest
from ker_actor.wire import policy_pb2, policy_pb2_grpc, replay_pb2, replay_pb2_grpc
from support import ROOT, Processes, free_port, wait_for

BIN = ROOT / "target" / "release"
ENV = "FetchReach-v4"
ACTORS = 8
MAX_IN_FLIGHT = 4


class Services(Processes):
    """The processes of one run, each logging to its own file."""

    def __init__(self, tmp: Path):
        super().__init__(tmp)
        self.tmp = tmp
        self.replay_port, self.learner_port = free_port(), free_port()
        self.replay_addr, self.learner_addr = (
            f"127.0.0.1:{self.replay_port}",
            f"127.0.0.1:{self.learner_port}",
        )

    def start_replay(self) -> None:
        # No interval checkpoint: what was acknowledged before the kill lives only in the log.
        self.start(
            "replay",
            [
                str(BIN / "replay"),
                "serve",
                "--listen",
                self.replay_addr,
                "--data-dir",
                str(self.tmp / "replay-data"),
                "--checkpoint-interval-s",
                "0",
                "--samples-per-insert",
                "0",
                "--min-size",
                "100",
            ],
        )
        wait_for("the replay server", lambda: self.stats() is not None, 20, logs=self.logs())

    def start_learner(self, *extra: str) -> None:
        self.start(
            "learner",
            [
                str(BIN / "learner"),
                "--replay",
                f"http://{self.replay_addr}",
                "--listen",
                self.learner_addr,
                "--env",
                ENV,
                "--run-dir",
                str(self.tmp / "learner-run"),
                "--checkpoint-interval-s",
                "2",
                "--log-interval-s",
                "2",
                "--set",
                "batch_size=64",
                *extra,
            ],
        )

    def start_actor(self, i: int) -> None:
        self.start(
            f"actor-{i}",
            [
                str(ROOT / ".venv" / "bin" / "ker-actor"),
                "--env",
                ENV,
                "--replay",
                self.replay_addr,
                "--learner",
                self.learner_addr,
                "--envs",
                "1",
                "--actor-id",
                f"actor-{i}",
                "--seed",
                str(i),
                "--max-in-flight",
                str(MAX_IN_FLIGHT),
                "--progress-interval",
                "0",
            ],
        )

    def stats(self) -> replay_pb2.TableStats | None:
        with grpc.insecure_channel(self.replay_addr) as ch:
            reply = replay_pb2_grpc.ReplayServiceStub(ch).Stats(
                replay_pb2.StatsRequest(), timeout=2
            )
        return next((t for t in reply.tables if t.env_id == ENV), replay_pb2.TableStats())

    def policy_version(self) -> int:
        with grpc.insecure_channel(self.learner_addr) as ch:
            return (
                policy_pb2_grpc.PolicyServiceStub(ch)
                .GetPolicy(policy_pb2.PolicyRequest(), timeout=2)
                .version
            )


def test_kills_of_actor_learner_and_replay_server_lose_no_acknowledged_episode(
    tmp_path,
):
    for binary in ("replay", "learner"):
        if not (BIN / binary).exists():
            pytest.fail(
                f"{BIN / binary} is missing: build it with `cargo build --release` "
                "(tests/run.sh does)"
            )
    s = Services(tmp_path)
    try:
        s.start_replay()
        s.start_learner()
        for i in range(ACTORS):
            s.start_actor(i)
        # Every actor must have delivered before one is killed: a fast actor can fill the
        # count alone while a slower one is still starting.
        wait_for(
            f"the learner's first policy, 40 stored episodes and all {ACTORS} actors",
            lambda: (
                s.policy_version() > 0
                and s.stats().real_episodes >= 40
                and len({a.actor_id for a in s.stats().actors}) == ACTORS
            ),
            120,
            logs=s.logs(),
        )

        # An actor dies: the server only counts; everyone else goes on.
        s.kill("actor-0")
        time.sleep(1)
        dead = next(a for a in s.stats().actors if a.actor_id == "actor-0").episodes
        at = s.stats().real_episodes
        wait_for(
            "more episodes from the other actors",
            lambda: s.stats().real_episodes >= at + 16,
            60,
            logs=s.logs(),
        )

        # The learner dies: the actors keep collecting with the policy they have.
        wait_for(
            "a learner checkpoint",
            lambda: (tmp_path / "learner-run" / "checkpoints" / "LATEST").exists(),
            30,
            logs=s.logs(),
        )
        s.kill("learner")
        at = s.stats().real_episodes
        wait_for(
            "episodes collected without a learner",
            lambda: s.stats().real_episodes >= at + 16,
            60,
            logs=s.logs(),
        )
        s.start_learner("--resume")
        wait_for(
            "the learner back from its checkpoint",
            lambda: "resumed from checkpoint" in s.log("learner") and s.policy_version() > 0,
            60,
            logs=s.logs(),
        )

        # The replay server dies between checkpoints and comes back on the same data. The
        # learner is paused around it, so its sample count is still and the actors' later
        # inserts carry it into the log.
        s.procs["learner"].send_signal(signal.SIGSTOP)
        time.sleep(1)
        sampled = s.stats().sampled_transitions
        at = s.stats().real_episodes
        wait_for(
            "inserts after the learner's last sample",
            lambda: s.stats().real_episodes >= at + 8,
            30,
            logs=s.logs(),
        )
        s.kill("replay")
        s.start_replay()
        assert "write-ahead log replayed" in s.log("replay")
        assert sampled > 0 and s.stats().sampled_transitions == sampled, (
            "the rate limiter's count came back"
        )
        s.procs["learner"].send_signal(signal.SIGCONT)
        restored = s.stats().real_episodes
        wait_for(
            "the actors reconnected",
            lambda: s.stats().real_episodes >= restored + 16,
            60,
            logs=s.logs(),
        )
        wait_for(
            "the learner sampling again",
            lambda: s.stats().sampled_transitions > sampled,
            60,
            logs=s.logs(),
        )

        # Every acknowledged episode is in the store: each surviving actor's own count (its
        # final line), plus what the dead actor had delivered before the kill.
        for i in range(1, ACTORS):
            s.procs[f"actor-{i}"].send_signal(signal.SIGTERM)
        acked = 0
        for i in range(1, ACTORS):
            assert s.procs[f"actor-{i}"].wait(60) == 0, s.log(f"actor-{i}")[-2000:]
            done = re.search(r"done: (\d+) episodes, (\d+) acknowledged", s.log(f"actor-{i}"))
            assert done and done[1] == done[2], s.log(f"actor-{i}")[-2000:]
            acked += int(done[2])
        stored = s.stats().real_episodes
        # At-least-once: an episode stored just before the kill whose ack was lost is resent.
        resent = (ACTORS - 1) * MAX_IN_FLIGHT
        assert acked + dead <= stored <= acked + dead + resent, (acked, dead, stored)
    finally:
        s.stop_all()
