"""Hands episodes to a replay server on this host over iceoryx2 shared memory.

The same contract as :class:`ker_actor.adder.EpisodeAdder` over gRPC: every episode is kept
until the server acknowledges it (the acks come back as an encoded ``ker.v1.InsertAckBatch``,
routed to this client by iceoryx2's request-response service), and a request the server
dropped (it died or restarted) is sent again, so delivery is at-least-once. At most
``max_in_flight`` requests are unanswered; an episode added while they are goes into the
next request with whatever else queued meanwhile, so under load the per-request costs are
shared and a lone episode still leaves at once. ``add`` waits while ``max_unacked``
(``max_in_flight`` + ``MAX_EPISODES_PER_REQUEST``, 20 by default) episodes are
unacknowledged, so that a rate limiter holding inserts back holds collection back too. (A
tighter bound batches less, and many actors lose most of shared memory's gain.) After
each request the actor notifies the server's event service, which is what wakes the
server; nothing on either side busy-polls while idle.

All iceoryx2 calls happen on the thread that made the adder (its objects are not
thread-safe), so the adder has no thread of its own: ``add`` collects acks as it goes, and
while it waits for room it sleeps in growing steps of at most ``MAX_NAP_S``, or a tenth
of the last round trip when round trips are long (see :func:`longest_nap`).
"""

from __future__ import annotations

import ctypes
import logging
import time
from collections import OrderedDict, deque
from collections.abc import Callable
from typing import Any

import iceoryx2 as iox2

from .adder import AckCounts, ReplayUnreachable
from .shm_payload import FORMAT, GIVEN_UP, MAX_EPISODES_PER_REQUEST, EpisodeHeader
from .wire import replay_pb2

log = logging.getLogger(__name__)

# Longest sleep between looks at the acks while waiting; short, since acks come fast.
MAX_NAP_S = 0.002
# When acks come slowly (many actors queue at one server, each served in turn), naps may
# grow to this share of the last round trip, up to LONGEST_NAP_S: looking every MAX_NAP_S
# would then cost the actors more CPU than the server they wait for has to spare.
NAP_SHARE_OF_ROUND_TRIP = 0.1
LONGEST_NAP_S = 0.02
# How long a request whose server went away waits before it is sent again.
RESEND_AFTER_S = 0.5
# First guess of an episode's encoded size, room for a Fetch episode of 50 steps;
# iceoryx2 grows the segment by powers of two when one is larger.
INITIAL_SLICE_BYTES = 16 << 10

iox2.set_log_level_from_env_or(iox2.LogLevel.Error)


def longest_nap(round_trip_s: float) -> float:
    """The longest sleep between two looks at the acks, given the last round trip."""
    return min(LONGEST_NAP_S, max(MAX_NAP_S, NAP_SHARE_OF_ROUND_TRIP * round_trip_s))


# What :func:`answer` returns while the server still holds the request.
WAITING = object()


def answer(pending_response):
    """The server's response to a request; ``WAITING`` while the server still holds the
    request; None when it let go of it without answering (it died or restarted).

    The server sends its response before it lets go of the request, so a request seen let
    go is looked at once more: a response that landed between the first look and the
    connection check would otherwise be taken for lost, and its episodes stored twice."""
    response = pending_response.receive()
    if response is not None:
        return response
    if pending_response.is_connected:
        return WAITING
    return pending_response.receive()


def _unreachable(service: str, waited_s: float, e: Exception) -> str:
    """Why the service could not be opened, and the fix."""
    cause = f"{type(e).__name__}: {e}"
    if "ExceedsMaxNumberOf" in str(e):
        return (
            f"the replay server on shared-memory service {service!r} has as many actors as it "
            f"takes, and none left within {waited_s:g} s ({cause}): stop its actors and the "
            "server, then start the server with a larger `replay serve --shm-max-actors` (the "
            "actors still connected keep the old limit), or use --transport grpc"
        )
    return (
        f"no replay server serves shared-memory service {service!r} within {waited_s:g} s "
        f"({cause}): start it with `replay serve --shm --shm-service {service}` on this host, "
        "or use --transport grpc"
    )


class _Pending:
    """One request's episodes (``count`` of them from sequence ``first``, each as
    ``(sequence, encoded one-episode batch)``), and the request in flight (None: to
    resend)."""

    __slots__ = ("first", "count", "episodes", "response", "sent_at")

    def __init__(self, episodes: list[tuple[int, bytes]]):
        self.first = episodes[0][0]
        self.count = len(episodes)
        self.episodes = episodes
        # iceoryx2's pending response (untyped), None while the request is to be resent.
        self.response: Any = None
        self.sent_at = 0.0


class ShmEpisodeAdder(AckCounts):
    """Sends episodes over shared memory and tracks their acknowledgements."""

    def __init__(
        self,
        service: str = "ker/v1/episodes",
        max_in_flight: int = 4,
        connect_timeout_s: float = 30.0,
    ):
        self.service_name = service
        self.max_in_flight = max_in_flight
        self._node = (
            iox2.NodeBuilder.new()
            .signal_handling_mode(iox2.SignalHandlingMode.Disabled)
            .create(iox2.ServiceType.Ipc)
        )
        deadline = time.monotonic() + connect_timeout_s
        while True:
            try:
                rr = (
                    self._node.service_builder(iox2.ServiceName.new(service))
                    .request_response(iox2.Slice[ctypes.c_uint8], iox2.Slice[ctypes.c_uint8])
                    .request_header(EpisodeHeader)
                    .open()
                )
                event = (
                    self._node.service_builder(iox2.ServiceName.new(f"{service}/ready"))
                    .event()
                    .open()
                )
                break
            except Exception as e:  # iceoryx2 raises one exception type per failure cause
                if time.monotonic() >= deadline:
                    raise ReplayUnreachable(_unreachable(service, connect_timeout_s, e)) from None
                time.sleep(0.2)
        limit = rr.static_config.max_active_requests_per_client
        if max_in_flight > limit:
            log.warning(
                "--max-in-flight %d is more than the server's --shm-max-in-flight %d; using %d",
                max_in_flight,
                limit,
                limit,
            )
            self.max_in_flight = limit
        self.max_unacked = self.max_in_flight + MAX_EPISODES_PER_REQUEST
        self._client = (
            rr.client_builder()
            .initial_max_slice_len(INITIAL_SLICE_BYTES)
            .allocation_strategy(iox2.AllocationStrategy.PowerOfTwo)
            .create()
        )
        self._notifier = event.notifier_builder().create()
        # Episodes not sent yet, oldest first: (sequence, encoded one-episode batch).
        self._queue: deque[tuple[int, bytes]] = deque()
        # First sequence -> request sent and not yet answered, oldest first.
        self._pending: OrderedDict[int, _Pending] = OrderedDict()
        self._next_sequence = 1
        AckCounts.__init__(self)
        self.reconnects = 0
        # Send to ack of the last request answered, which sets how long naps may grow.
        self._round_trip_s = 0.0

    def add(
        self,
        episode: replay_pb2.Episode,
        should_stop: Callable[[], bool] = lambda: False,
    ) -> int:
        """Sends an episode, or queues it for the next request while ``max_in_flight`` are
        unanswered, first waiting while ``max_unacked`` are unacknowledged (unless
        ``should_stop()`` turns true); returns its sequence."""
        self._collect_until(lambda: self.unacked < self.max_unacked or should_stop())
        seq = self._next_sequence
        self._next_sequence += 1
        episode.sequence = seq
        self._queue.append((seq, replay_pb2.EpisodeBatch(episodes=[episode]).SerializeToString()))
        self._send_queued()
        return seq

    @property
    def unacked(self) -> int:
        return len(self._queue) + sum(p.count for p in self._pending.values())

    def flush(self, timeout_s: float) -> bool:
        """Waits until every episode is acknowledged; False on timeout."""
        deadline = time.monotonic() + timeout_s
        return self._collect_until(lambda: not self._pending and not self._queue, deadline)

    def close(self, timeout_s: float = 10.0) -> bool:
        """Flushes, then releases the shared-memory ports; returns whether everything was
        acknowledged."""
        flushed = self.flush(timeout_s)
        for p in self._pending.values():
            if p.response is not None:
                p.response.delete()
                p.response = None
        self._notifier.delete()
        self._client.delete()
        return flushed

    def _collect_until(self, done: Callable[[], bool], deadline: float = float("inf")) -> bool:
        """Collects acks, napping in growing steps, until ``done()``; False at the deadline."""
        nap = 0.0001
        while True:
            self._collect()
            if done():
                return True
            if time.monotonic() >= deadline:
                return False
            time.sleep(nap)
            nap = min(nap * 2, longest_nap(self._round_trip_s))

    def _send_queued(self) -> None:
        """Sends what is queued, in requests of up to MAX_EPISODES_PER_REQUEST consecutive
        sequences, while fewer than ``max_in_flight`` are unanswered."""
        while self._queue and len(self._pending) < self.max_in_flight:
            batch = [self._queue.popleft()]
            while (
                self._queue
                and len(batch) < MAX_EPISODES_PER_REQUEST
                and self._queue[0][0] == batch[-1][0] + 1
            ):
                batch.append(self._queue.popleft())
            pending = _Pending(batch)
            self._pending[pending.first] = pending
            try:
                self._send(pending)
            except Exception as e:  # the server is going away: _collect sends it again later
                pending.sent_at = time.monotonic()
                log.warning(
                    "cannot send shared-memory request %d yet (%s: %s)",
                    pending.first,
                    type(e).__name__,
                    e,
                )
                return

    def _send(self, pending: _Pending) -> None:
        # Concatenated one-episode encodings are the encoding of the whole batch.
        data = b"".join(data for _, data in pending.episodes)
        request = self._client.loan_slice_uninit(len(data))
        ctypes.memmove(request.payload().as_ptr(), data, len(data))
        header = request.user_header().contents
        header.format = FORMAT
        header.payload_len = len(data)
        header.sequence = pending.first
        header.episodes = pending.count
        pending.response = request.assume_init().send()
        pending.sent_at = time.monotonic()
        self._notifier.notify()

    def _collect(self) -> None:
        """Takes every ack that arrived; sends again what a vanished server dropped, then
        what queued."""
        now = time.monotonic()
        for seq, p in list(self._pending.items()):
            if p.response is not None:
                response = answer(p.response)
                if response is WAITING:
                    continue
                if response is not None:
                    self._on_ack(seq, p, response)
                    continue
                if now - p.sent_at < RESEND_AFTER_S:
                    continue
                p.response.delete()
                p.response = None
                self.reconnects += 1
                log.warning("shared-memory request %d lost its server; sending it again", seq)
            if now - p.sent_at >= RESEND_AFTER_S:
                try:
                    self._send(p)
                except Exception as e:  # no server yet: try again later
                    p.sent_at = now
                    log.warning(
                        "cannot send shared-memory request %d yet (%s: %s)",
                        seq,
                        type(e).__name__,
                        e,
                    )
        self._send_queued()

    def _on_ack(self, seq: int, p: _Pending, response) -> None:
        acks = list(
            replay_pb2.InsertAckBatch.FromString(bytes(response.payload().as_memory_view())).acks
        )
        response.delete()
        p.response.delete()
        del self._pending[seq]
        self._round_trip_s = time.monotonic() - p.sent_at
        expected = range(p.first, p.first + p.count)
        if [a.sequence for a in acks] != list(expected):
            # Only a server that breaks the protocol answers this way; never count such
            # episodes as stored.
            acks = [
                replay_pb2.InsertAck(
                    sequence=s,
                    error_code=13,
                    error=f"the server's response did not acknowledge episode {s}",
                )
                for s in expected
            ]
        again = []
        for ack, queued in zip(acks, p.episodes, strict=True):
            if ack.error_code == GIVEN_UP:
                again.append(queued)
            else:
                self.count_ack(ack)
        if again:
            log.info(
                "the replay server stopped before storing %d episodes; sending them again",
                len(again),
            )
            self._queue = deque(sorted([*again, *self._queue], key=lambda q: q[0]))
