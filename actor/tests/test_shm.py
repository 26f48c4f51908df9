"""The iceoryx2 shared-memory transport against the real replay binary: the header layout
matches across languages, episodes round-trip with acks, episodes queued while requests
are in flight go together in one request, actors with requests waiting are served in turn,
bad payloads are refused and counted, a request a stopping server let in partly is resent
from its first episode not stored, a killed actor is reclaimed while the server keeps
serving, 16 and 64 actors at once lose nothing, and an idle server sleeps."""

from __future__ import annotations

import ctypes
import json
import os
import select
import signal
import subprocess
import sys
import time
import uuid
from collections import OrderedDict, deque

import grpc
import numpy as np
import pytest
from conftest import REPLAY_BIN, ROOT, free_port, run_actor_cli, wait_for
from ker_actor.adder import EpisodeSink, ReplayUnreachable
from ker_actor.shm import (
    LONGEST_NAP_S,
    MAX_NAP_S,
    WAITING,
    ShmEpisodeAdder,
    answer,
    longest_nap,
)
from ker_actor.shm_payload import FORMAT, GIVEN_UP, MAX_EPISODES_PER_REQUEST, EpisodeHeader
from ker_actor.wire import f32, replay_pb2, replay_pb2_grpc

# A process that streams synthetic FetchPush episodes over shared memory: N of them (0 =
# until killed), then prints how many were acknowledged, and stays connected until its
# stdin closes.
SENDER = """
import sys, numpy as np
from ker_actor.shm import ShmEpisodeAdder
from ker_actor.synthetic import push_episode
service, count, actor_id = sys.argv[1], int(sys.argv[2]), sys.argv[3]
rng = np.random.default_rng(abs(hash(actor_id)) % 2**32)
adder = ShmEpisodeAdder(service, max_in_flight=4, connect_timeout_s=20)
sent = 0
while count == 0 or sent < count:
    adder.add(push_episode(rng, actor_id))
    sent += 1
flushed = adder.flush(60)
print("acked", adder.acked, "flushed", flushed, flush=True)
sys.stdin.read()
adder.close(5)
"""


def service_name() -> str:
    return f"ker/test/{uuid.uuid4().hex[:12]}"


def start_sender(service: str, count: int, actor_id: str) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-c", SENDER, service, str(count), actor_id],
        cwd=ROOT,
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def finish(sender: subprocess.Popen) -> str:
    """Lets a sender leave (closes its stdin), killing it if it does not within 60 s; its stderr."""
    if sender.returncode is not None:
        return ""
    try:
        return sender.communicate(timeout=60)[1]
    except subprocess.TimeoutExpired:
        sender.kill()
        return sender.communicate()[1]


def episode(rng: np.random.Generator, **fields) -> replay_pb2.Episode:
    base = dict(
        env_id="FetchReach-v4",
        observations=f32(rng.uniform(-1, 1, 51 * 10)),
        achieved_goals=f32(rng.uniform(-1, 1, 51 * 3)),
        desired_goal=f32([1.3, 0.7, 0.5]),
        actions=f32(rng.uniform(-1, 1, 50 * 4)),
        successes=[False] * 50,
        actor_id="unit",
    )
    base.update(fields)
    return replay_pb2.Episode(**base)


# The rate limiter lets the first 50-step episode in, then one more per 50 transitions sampled.
ONE_EPISODE_PER_SAMPLE = ("--min-size", "50", "--samples-per-insert", "1", "--spi-tolerance", "1")


def let_one_in(stub: replay_pb2_grpc.ReplayServiceStub) -> None:
    """Samples 50 transitions: room for one more episode under ONE_EPISODE_PER_SAMPLE."""
    stub.Sample(replay_pb2.SampleRequest(env_id="FetchReach-v4", batch_size=50), timeout=10)


def test_header_layout_matches_the_server():
    layout = json.loads(
        subprocess.run(
            [str(REPLAY_BIN), "shm-layout"], capture_output=True, text=True, check=True
        ).stdout
    )
    assert layout["type_name"] == EpisodeHeader.type_name()
    assert layout["format"] == FORMAT
    assert layout["max_episodes_per_request"] == MAX_EPISODES_PER_REQUEST
    assert layout["given_up"] == GIVEN_UP
    assert (layout["size"], layout["align"]) == (
        ctypes.sizeof(EpisodeHeader),
        ctypes.alignment(EpisodeHeader),
    )
    python_fields = [
        [name, getattr(EpisodeHeader, name).offset, getattr(EpisodeHeader, name).size]
        for name, _ in EpisodeHeader._fields_
    ]
    assert layout["fields"] == python_fields


def test_cli_round_trip_over_shm(replay_server):
    service = service_name()
    server = replay_server("--shm", "--shm-service", service, "--ker-workspace-check", "false")
    r = run_actor_cli(
        "--env",
        "FetchPush-v4",
        "--transport",
        "shm",
        "--shm-service",
        service,
        "--learner",
        "none",
        "--episodes",
        "4",
        "--envs",
        "2",
        "--actor-id",
        "shm",
    )
    assert r.returncode == 0, r.stderr
    assert "done: 4 episodes, 4 acknowledged, 64 trajectories stored, 0 refused" in r.stdout
    stats = server.stats()
    assert (stats.shm.service, stats.shm.episodes, stats.shm.malformed) == (
        service,
        4,
        0,
    )
    assert 1 <= stats.shm.requests <= 4
    t = server.table("FetchPush-v4")
    assert (t.real_episodes, t.augmented_episodes) == (4, 4 * 15)
    assert [(a.actor_id, a.episodes) for a in t.actors] == [("shm", 4)]


def send_by_hand(
    adder: ShmEpisodeAdder,
    data: bytes,
    sequence: int,
    episodes: int,
    payload_len: int | None = None,
) -> list:
    """Sends one request around the adder's bookkeeping; returns its acks."""
    request = adder._client.loan_slice_uninit(len(data))
    ctypes.memmove(request.payload().as_ptr(), data, len(data))
    header = request.user_header().contents
    header.format, header.sequence, header.episodes = FORMAT, sequence, episodes
    header.payload_len = len(data) if payload_len is None else payload_len
    pending = request.assume_init().send()
    adder._notifier.notify()
    response = wait_for("the response", pending.receive, timeout_s=20, interval_s=0.1)
    acks = list(
        replay_pb2.InsertAckBatch.FromString(bytes(response.payload().as_memory_view())).acks
    )
    response.delete()
    pending.delete()
    return acks


def test_malformed_and_non_finite_payloads_are_refused_and_counted(replay_server):
    service = service_name()
    server = replay_server("--shm", "--shm-service", service)
    adder = ShmEpisodeAdder(service, connect_timeout_s=10)
    rng = np.random.default_rng(0)
    try:
        # A header whose length disagrees with the payload: each announced episode is refused.
        data = replay_pb2.EpisodeBatch(
            episodes=[episode(rng, sequence=99), episode(rng, sequence=100)]
        ).SerializeToString()
        acks = send_by_hand(adder, data, 99, 2, payload_len=len(data) + 5)
        assert [(a.sequence, a.error_code) for a in acks] == [(99, 3), (100, 3)], acks
        assert all(a.error.startswith("header.payload_len") for a in acks)
        # A batch whose sequences do not follow the header's.
        data = replay_pb2.EpisodeBatch(
            episodes=[episode(rng, sequence=7), episode(rng, sequence=9)]
        ).SerializeToString()
        acks = send_by_hand(adder, data, 7, 2)
        assert [a.sequence for a in acks] == [7, 8] and acks[0].error.startswith(
            "episodes[1].sequence: 9"
        ), acks

        obs = rng.uniform(-1, 1, 51 * 10)
        obs[17] = np.nan
        adder.add(episode(rng, observations=f32(obs)))
        adder.add(episode(rng))
        assert adder.flush(10)
        assert (
            len(adder.rejected) == 1
            and "observations" in adder.rejected[0].error
            and "finite" in adder.rejected[0].error
        )
    finally:
        adder.close(5)
    stats = server.stats()
    assert (stats.shm.malformed, stats.invalid_episodes, stats.shm.episodes) == (
        2,
        1,
        2,
    )
    assert server.table("FetchReach-v4").real_episodes == 1


def test_one_request_stores_each_episode_or_refuses_it_alone(replay_server):
    service = service_name()
    server = replay_server(
        "--shm",
        "--shm-service",
        service,
        "--ker-trajectories",
        "1",
    )
    adder = ShmEpisodeAdder(service, connect_timeout_s=10)
    rng = np.random.default_rng(1)
    try:
        bad = episode(rng, sequence=2, desired_goal=f32([1.0, 2.0]))
        episodes = [episode(rng, sequence=1), bad, episode(rng, sequence=3)]
        data = b"".join(replay_pb2.EpisodeBatch(episodes=[e]).SerializeToString() for e in episodes)
        acks = send_by_hand(adder, data, 1, 3)
    finally:
        adder.close(5)
    assert [a.sequence for a in acks] == [1, 2, 3]
    assert [a.error_code for a in acks] == [0, 3, 0] and "desired_goal" in acks[1].error
    assert acks[0].episode_id and acks[2].episode_id > acks[0].episode_id
    stats = server.stats()
    assert (
        stats.shm.requests,
        stats.shm.episodes,
        stats.shm.malformed,
        stats.invalid_episodes,
    ) == (1, 3, 0, 1)
    assert server.table("FetchReach-v4").real_episodes == 2


def stop_and_wait(proc: subprocess.Popen) -> None:
    """SIGSTOPs a server and waits until the kernel says it is stopped."""
    proc.send_signal(signal.SIGSTOP)
    wait_for(
        "the server stopped",
        lambda: open(f"/proc/{proc.pid}/stat").read().rsplit(")", 1)[1].split()[0] == "T",
        timeout_s=20,
        interval_s=0.1,
    )


def test_episodes_queued_while_a_request_is_in_flight_go_in_one_request(replay_server):
    service = service_name()
    server = replay_server("--shm", "--shm-service", service)
    adder = ShmEpisodeAdder(service, max_in_flight=1, connect_timeout_s=10)
    assert isinstance(adder, EpisodeSink)
    rng = np.random.default_rng(2)
    total = adder.max_unacked
    try:
        # Stopped, the server cannot answer the first request, so the next ones queue, up to
        # max_unacked in all. (The stop also interrupts the listener's sleep, which must
        # not end it.)
        stop_and_wait(server.proc)
        try:
            for _ in range(total):
                adder.add(episode(rng))
            assert adder.unacked == total
            blocked = time.monotonic()
            adder.add(episode(rng), should_stop=lambda: time.monotonic() - blocked > 0.5)
            assert time.monotonic() - blocked > 0.5, (
                "add did not wait with max_unacked episodes unacknowledged"
            )
        finally:
            server.proc.send_signal(signal.SIGCONT)
        assert adder.flush(10) and adder.acked == total + 1 and not adder.rejected
    finally:
        adder.close(5)
    stats = server.stats()
    # The first episode alone, then everything that queued behind it (the one that waited too).
    assert (stats.shm.requests, stats.shm.episodes) == (
        1 + -(-total // MAX_EPISODES_PER_REQUEST),
        total + 1,
    )
    assert server.table("FetchReach-v4").real_episodes == total + 1


def test_actors_with_requests_waiting_are_served_in_turn(replay_server):
    """Each actor with a request waiting is served once before any is served again, whatever
    its place among the server's clients: an actor answered early cannot go ahead of the
    others (iceoryx2 looks at its clients in the same order every time)."""
    service = service_name()
    server = replay_server("--shm", "--shm-service", service)
    # What the server stores of an episode tells the actors apart: their goals.
    goals = {"a": 1.25, "b": 1.35}
    actors = {
        name: ShmEpisodeAdder(service, max_in_flight=3, connect_timeout_s=10) for name in goals
    }
    rng = np.random.default_rng(4)
    try:
        stop_and_wait(server.proc)
        try:
            # Three requests from each, all waiting when the server goes on.
            for name, adder in actors.items():
                for _ in range(3):
                    adder.add(episode(rng, desired_goal=f32([goals[name], 0.7, 0.5])))
        finally:
            server.proc.send_signal(signal.SIGCONT)
        assert all(adder.flush(10) for adder in actors.values())
    finally:
        for adder in actors.values():
            adder.close(5)
    with grpc.insecure_channel(server.address) as channel:
        stored = replay_pb2_grpc.ReplayServiceStub(channel).ReadEpisodes(
            replay_pb2.ReadEpisodesRequest(env_id="FetchReach-v4", real_only=True), timeout=60
        )
        by_goal = {f32([g, 0.7, 0.5]): name for name, g in goals.items()}
        order = "".join(by_goal[s.episode.desired_goal] for s in stored)
    assert order in ("ababab", "bababa"), f"stored in the order {order}"


def test_an_insert_the_rate_limiter_held_back_is_acked_as_soon_as_it_is_let_through(
    replay_server,
):
    """The runtime wakes the listener when a held insert finishes (eventfd), rather than
    the ack waiting for the listener's 250 ms tick."""
    service = service_name()
    server = replay_server(
        "--shm",
        "--shm-service",
        service,
        "--ker-trajectories",
        "1",
        *ONE_EPISODE_PER_SAMPLE,
        rate_limited=True,
    )
    adder = ShmEpisodeAdder(service, max_in_flight=1, connect_timeout_s=10)
    rng = np.random.default_rng(3)
    try:
        adder.add(episode(rng))
        assert adder.flush(10)
        with grpc.insecure_channel(server.address) as channel:
            stub = replay_pb2_grpc.ReplayServiceStub(channel)
            for _ in range(3):
                adder.add(episode(rng))
                assert not adder.flush(0.3), "the rate limiter let an insert through early"
                let_one_in(stub)
                released = time.monotonic()
                assert adder.flush(5)
                assert time.monotonic() - released < 0.1, "the ack waited for the listener's tick"
    finally:
        adder.close(5)
    assert server.table("FetchReach-v4").real_episodes == 4


def test_a_server_stopped_during_inserts_stores_exactly_what_it_acknowledged(
    replay_server, tmp_path
):
    """With every insert waiting on the log's fsync when SIGTERM comes, the requests in
    flight are either answered or left whole to be resent: never stored unanswered, which
    the resend would store twice."""
    for attempt in range(3):
        data = tmp_path / f"data-{attempt}"
        durable = ("--data-dir", str(data), "--wal-sync", "always")
        service = service_name()
        server = replay_server("--shm", "--shm-service", service, *durable)
        adder = ShmEpisodeAdder(service, max_in_flight=4, connect_timeout_s=10)
        rng = np.random.default_rng(attempt)
        try:
            for _ in range(10 + 10 * attempt):
                adder.add(episode(rng))
            proc = server.proc
            proc.send_signal(signal.SIGTERM)

            def stopped(proc=proc) -> bool:
                return proc.poll() is not None

            while not stopped():
                adder.add(episode(rng), should_stop=stopped)
            assert proc.wait(10) == 0
            adder.flush(0.5)
            assert not adder.rejected, adder.rejected[0]
            stored = adder.acked
        finally:
            adder.close(0)
        restored = replay_server(*durable).table("FetchReach-v4").real_episodes
        assert restored == stored, f"attempt {attempt}: {restored} stored, {stored} acknowledged"


def test_a_request_stopped_halfway_is_resent_from_the_first_episode_not_stored(
    replay_server, tmp_path
):
    """One request of three episodes, the rate limiter letting in the first and holding the
    second when SIGTERM comes: the first is acknowledged, the other two answered given up,
    and only those two are sent to the next server. Resending the request whole would
    store the first one twice."""
    durable = ("--data-dir", str(tmp_path / "data"), "--wal-sync", "always")
    service = service_name()
    limited = ("--shm", "--shm-service", service, "--ker-trajectories", "1", *durable)
    server = replay_server(*limited, *ONE_EPISODE_PER_SAMPLE, rate_limited=True)
    adder = ShmEpisodeAdder(service, max_in_flight=1, connect_timeout_s=10)
    rng = np.random.default_rng(7)
    try:
        adder.add(episode(rng))
        assert adder.flush(10)
        with grpc.insecure_channel(server.address) as channel:
            stub = replay_pb2_grpc.ReplayServiceStub(channel)
            for _ in range(4):  # the second goes out alone and is held; three queue behind it
                adder.add(episode(rng))
            let_one_in(stub)
            assert not adder.flush(0.5), "the three queued episodes were let in"
            let_one_in(stub)
            wait_for(
                "the request's first episode stored",
                lambda: server.table("FetchReach-v4").real_episodes == 3,
            )
        server.proc.send_signal(signal.SIGTERM)
        assert server.proc.wait(10) == 0
        adder.flush(0.5)
        assert (adder.acked, adder.unacked, adder.rejected) == (3, 2, [])
        replay_server(*limited)
        assert adder.flush(10)
    finally:
        adder.close(0)
    assert not adder.rejected, adder.rejected[0]
    assert replay_server(*durable).table("FetchReach-v4").real_episodes == 5


def test_episodes_sent_again_go_out_in_requests_of_consecutive_sequences():
    """A request announces its first sequence and its count, so episodes given up by a
    stopped server, queued again beside newer ones, never share a request across a gap."""
    adder = ShmEpisodeAdder.__new__(ShmEpisodeAdder)
    adder.max_in_flight = 4
    adder._pending = OrderedDict()
    adder._queue = deque((seq, b"") for seq in (4, 5, 9, 10, 11))
    adder._send = lambda pending: None
    adder._send_queued()
    assert [(p.first, p.count) for p in adder._pending.values()] == [(4, 2), (9, 3)]


def test_killed_actor_is_reclaimed_and_a_new_one_is_served(replay_server):
    service = service_name()
    server = replay_server("--shm", "--shm-service", service)
    victim = start_sender(service, 0, "victim")
    wait_for(
        "the victim's episodes",
        lambda: server.stats().shm.episodes >= 20,
        timeout_s=20,
        interval_s=0.1,
    )
    victim.send_signal(signal.SIGKILL)
    victim.wait(10)
    wait_for(
        "the dead actor's resources reclaimed",
        lambda: server.stats().shm.dead_actors >= 1,
        timeout_s=20,
        interval_s=0.1,
    )
    survivor = start_sender(service, 10, "survivor")
    out, err = survivor.communicate(timeout=60)
    assert survivor.returncode == 0 and "acked 10 flushed True" in out, err
    actors = {a.actor_id: a.episodes for a in server.table("FetchPush-v4").actors}
    assert actors["survivor"] == 10 and actors["victim"] >= 20
    assert "reclaimed its shared memory" in server.log_path.read_text()


class ScriptedResponse:
    """A pending response whose server answers and lets go of the request between the
    client's first look and its connection check (the race that once stored an episode
    twice in the sixteen-actor test)."""

    def __init__(self):
        self.looks = 0
        self.answered = False

    def receive(self):
        self.looks += 1
        if self.looks == 1:
            self.answered = True  # the server answers and lets go right after this look
            return None
        return "the ack"

    @property
    def is_connected(self):
        return not self.answered


class SilentResponse:
    def __init__(self, connected: bool):
        self.is_connected = connected

    def receive(self):
        return None


def test_naps_grow_with_slow_round_trips_within_bounds():
    """An actor waiting for acks looks often while round trips are short, and at a tenth of
    the round trip, up to a bound, while they are long (many actors queued at one server)."""
    assert longest_nap(0.0) == longest_nap(0.005) == MAX_NAP_S
    assert longest_nap(0.1) == pytest.approx(0.01)
    assert longest_nap(10.0) == LONGEST_NAP_S


def test_an_answer_that_lands_with_the_disconnect_is_taken_not_resent():
    assert answer(ScriptedResponse()) == "the ack"
    assert answer(SilentResponse(connected=True)) is WAITING
    assert answer(SilentResponse(connected=False)) is None


@pytest.mark.parametrize("actors, each", [(16, 25), (64, 5)])
def test_many_actors_at_once_deliver_every_episode(replay_server, actors, each):
    """16 actor processes, and the 64 the default limits are sized for (--shm-max-actors 80),
    all connected at once (none leaves before every one has its acks), each get every
    episode stored exactly once."""
    service = service_name()
    server = replay_server("--shm", "--shm-service", service, "--capacity", "2000000")
    senders = [start_sender(service, each, f"a{i}") for i in range(actors)]
    deadline = time.monotonic() + 240
    try:
        for i, s in enumerate(senders):
            ready, _, _ = select.select([s.stdout], [], [], max(0.0, deadline - time.monotonic()))
            line = s.stdout.readline() if ready else "(nothing within 240 s)"
            assert line.strip() == f"acked {each} flushed True", (
                f"actor a{i}: {line!r} {finish(s)[-1500:]}"
            )
    finally:
        for s in senders:
            finish(s)
    assert all(s.returncode == 0 for s in senders)
    stats = server.stats()
    assert (stats.shm.episodes, stats.shm.malformed, stats.shm.undelivered_acks) == (
        actors * each,
        0,
        0,
    )
    t = server.table("FetchPush-v4")
    assert t.real_episodes == actors * each and t.evicted_episodes == 0
    assert sorted(a.actor_id for a in t.actors) == sorted(f"a{i}" for i in range(actors))
    assert all(a.episodes == each for a in t.actors)


@pytest.mark.parametrize("actors", [0, 64])
def test_idle_server_sleeps(replay_server, actors):
    """No busy polling: an idle server with the shm listener uses under 2.5 % of a core, also
    with 64 idle actors connected (looking for dead ones must stay rare)."""
    service = service_name()
    server = replay_server("--shm", "--shm-service", service)
    adders = [ShmEpisodeAdder(service, connect_timeout_s=10) for _ in range(actors)]
    try:
        time.sleep(1.0)
        ticks = os.sysconf("SC_CLK_TCK")

        def cpu_s() -> float:
            fields = open(f"/proc/{server.proc.pid}/stat").read().rsplit(")", 1)[1].split()
            return (int(fields[11]) + int(fields[12])) / ticks

        before = cpu_s()
        time.sleep(4.0)
        assert cpu_s() - before < 0.1, "the idle server burns CPU"
    finally:
        for adder in adders:
            adder.close(1)


def test_actor_without_server_says_how_to_start_one():
    r = run_actor_cli(
        "--env",
        "FetchReach-v4",
        "--transport",
        "shm",
        "--shm-service",
        service_name(),
        "--learner",
        "none",
        "--episodes",
        "1",
        "--connect-timeout",
        "1",
    )
    assert r.returncode == 3
    assert "replay serve --shm" in r.stderr


def test_an_actor_past_the_limit_is_told_which_flag_raises_it(replay_server):
    service = service_name()
    replay_server("--shm", "--shm-service", service, "--shm-max-actors", "1")
    first = ShmEpisodeAdder(service, connect_timeout_s=10)
    try:
        with pytest.raises(ReplayUnreachable, match="--shm-max-actors"):
            ShmEpisodeAdder(service, connect_timeout_s=1)
    finally:
        first.close(1)


def test_a_server_asking_more_of_a_service_its_actors_still_hold_says_how_to_go_on(
    replay_server,
):
    service = service_name()
    first = replay_server("--shm", "--shm-service", service, "--shm-max-actors", "1")
    adder = ShmEpisodeAdder(service, connect_timeout_s=10)
    try:
        assert first.stop() == 0
        larger = subprocess.run(
            [
                str(REPLAY_BIN),
                "serve",
                "--listen",
                f"127.0.0.1:{free_port()}",
                "--shm",
                "--shm-service",
                service,
                "--shm-max-actors",
                "2",
            ],
            capture_output=True,
            text=True,
            timeout=30,
        )
        assert (
            larger.returncode != 0
            and "stop them first, or serve a new --shm-service" in larger.stderr
        ), larger.stderr
    finally:
        adder.close(1)
