"""Streams episodes to the replay server over one long-lived Insert call.

Every episode is kept until the server acknowledges it. When the stream breaks (the server
is down or restarts) the adder backs off, reconnects and resends everything not yet
acknowledged, in order. Delivery is therefore at-least-once: an episode whose ack was lost
in the break is stored twice.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import OrderedDict
from collections.abc import Callable
from typing import Protocol, runtime_checkable

import grpc

from .access import PLAIN, Access, AccessRefused
from .episode import to_proto
from .wire import replay_pb2, replay_pb2_grpc

# to_proto lives in .episode; the tests and the benches import it from here.
__all__ = ["EpisodeAdder", "EpisodeSink", "ReplayUnreachable", "to_proto", "wait_for_server"]

log = logging.getLogger(__name__)


class ReplayUnreachable(ConnectionError):
    """The replay server did not answer within the connect timeout."""


class AckCounts:
    """What a sink's server answered, counted the one way both transports count it."""

    def __init__(self) -> None:
        self.acked = 0
        self.stored_copies = 0
        self.rejected: list[replay_pb2.InsertAck] = []

    def count_ack(self, ack: replay_pb2.InsertAck) -> None:
        self.acked += 1
        if ack.error_code:
            self.rejected.append(ack)
            log.error("replay server refused episode %d: %s", ack.sequence, ack.error)
        else:
            self.stored_copies += ack.copies_stored


@runtime_checkable
class EpisodeSink(Protocol):
    """Where an actor's episodes go, whichever the transport: :class:`EpisodeAdder` (gRPC)
    and :class:`ker_actor.shm.ShmEpisodeAdder` (shared memory). Each episode is kept until
    the server acknowledges it; the counts are the actor's final report."""

    # Episodes the server answered for, stored or refused.
    acked: int
    # Trajectories stored for them (each real episode and its KER copies).
    stored_copies: int
    # The acks of episodes the server refused.
    rejected: list[replay_pb2.InsertAck]

    @property
    def unacked(self) -> int: ...

    def add(self, episode: replay_pb2.Episode, should_stop: Callable[[], bool] = ...) -> int:
        """Hands an episode over, waiting while too many are unacknowledged unless
        ``should_stop()`` turns true; returns its sequence."""
        ...

    def flush(self, timeout_s: float) -> bool:
        """Waits until every episode is acknowledged; False on timeout."""
        ...

    def close(self, timeout_s: float = 10.0) -> bool:
        """Flushes, then lets go of the transport; whether everything was acknowledged."""
        ...


def wait_for_server(
    address: str,
    timeout_s: float,
    access: Access = PLAIN,
    tick: Callable[[], object] | None = None,
) -> None:
    """Returns once the server at ``address`` answers; ReplayUnreachable after
    ``timeout_s``. ``tick`` is called about every second while it waits (the heartbeat)."""
    channel = access.channel(address)
    ready = grpc.channel_ready_future(channel)
    deadline = time.monotonic() + timeout_s
    try:
        while True:
            if tick is not None:
                tick()
            try:
                ready.result(timeout=max(0.0, min(1.0, deadline - time.monotonic())))
                return
            except grpc.FutureTimeoutError:
                if time.monotonic() >= deadline:
                    raise
    except grpc.FutureTimeoutError:
        raise ReplayUnreachable(
            f"cannot reach the replay server at {address} within {timeout_s:g} s: "
            f"start it with `replay serve --listen {address}` or pass --replay HOST:PORT"
        ) from None
    finally:
        channel.close()


class EpisodeAdder(AckCounts):
    """Sends episodes and tracks their acknowledgements, in a background thread."""

    def __init__(
        self,
        address: str,
        max_in_flight: int = 64,
        backoff_s: tuple[float, float] = (0.2, 5.0),
        access: Access = PLAIN,
    ):
        self.address = address
        self.access = access
        # Set when the server refuses the token: nothing will ever be stored, so add() raises.
        self.refused: str | None = None
        self.max_in_flight = max_in_flight
        self.backoff_s = backoff_s
        # Sequence -> episode, oldest first: everything sent or queued and not yet acked.
        self._pending: OrderedDict[int, replay_pb2.Episode] = OrderedDict()
        self._next_sequence = 1
        self._cond = threading.Condition()
        self._closing = False
        # Bumped on every reconnect, so a stale request generator stops.
        self._connection = 0
        AckCounts.__init__(self)
        self.reconnects = 0
        self._call = None
        self._thread = threading.Thread(target=self._run, name="episode-adder", daemon=True)
        self._thread.start()

    def add(
        self,
        episode: replay_pb2.Episode,
        should_stop: Callable[[], bool] = lambda: False,
    ) -> int:
        """Queues an episode, waiting while too many are unacknowledged (unless
        ``should_stop()`` turns true: then it is queued at once for the final flush);
        returns its sequence."""
        with self._cond:
            while (
                len(self._pending) >= self.max_in_flight
                and not self._closing
                and not should_stop()
                and not self.refused
            ):
                self._cond.wait(0.1)
            if self.refused:
                raise AccessRefused(
                    f"the replay server at {self.address} refused this actor: {self.refused}"
                )
            seq = self._next_sequence
            self._next_sequence += 1
            episode.sequence = seq
            self._pending[seq] = episode
            self._cond.notify_all()
            return seq

    @property
    def unacked(self) -> int:
        with self._cond:
            return len(self._pending)

    def flush(self, timeout_s: float) -> bool:
        """Waits until every episode is acknowledged; False on timeout."""
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while self._pending and not self.refused:
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self._cond.wait(min(left, 0.1))
            return not self._pending

    def close(self, timeout_s: float = 10.0) -> bool:
        """Flushes, then ends the stream; returns whether everything was acknowledged."""
        flushed = self.flush(timeout_s)
        with self._cond:
            self._closing = True
            self._cond.notify_all()
            call = self._call
        if call is not None and not flushed:
            call.cancel()
        self._thread.join(timeout=5.0)
        return flushed

    def _requests(self, connection: int):
        """Yields the pending episodes in order, then new ones as they come."""
        cursor = 0
        while True:
            with self._cond:
                while True:
                    if self._connection != connection:
                        return
                    todo = [ep for seq, ep in self._pending.items() if seq >= cursor]
                    if todo:
                        break
                    if self._closing:
                        return
                    self._cond.wait(0.1)
            for ep in todo:
                cursor = ep.sequence + 1
                yield ep

    def _run(self) -> None:
        delay = self.backoff_s[0]
        while True:
            with self._cond:
                if self._closing and not self._pending:
                    return
                self._connection += 1
                connection = self._connection
            channel = self.access.channel(self.address)
            try:
                stub = replay_pb2_grpc.ReplayServiceStub(channel)
                call = stub.Insert(self._requests(connection), metadata=self.access.metadata)
                with self._cond:
                    self._call = call
                for ack in call:
                    self._on_ack(ack)
                    delay = self.backoff_s[0]
                with self._cond:
                    if self._closing and not self._pending:
                        return
            except grpc.RpcError as e:
                code = e.code() if hasattr(e, "code") else None
                with self._cond:
                    if code == grpc.StatusCode.UNAUTHENTICATED:
                        self.refused = f"{e.details()} (--token-file)"
                        log.error(
                            "replay server at %s refused this actor: %s",
                            self.address,
                            self.refused,
                        )
                        self._cond.notify_all()
                        return
                    if self._closing and (not self._pending or code == grpc.StatusCode.CANCELLED):
                        return
                    if code == grpc.StatusCode.RESOURCE_EXHAUSTED and self._pending:
                        # The oldest unacked episode is too large to ever be accepted.
                        seq, _ = self._pending.popitem(last=False)
                        log.error("replay server refused episode %d: %s", seq, e.details())
                        self._cond.notify_all()
                log.warning(
                    "replay stream to %s broke (%s); %d unacked, reconnecting in %.1f s",
                    self.address,
                    code,
                    self.unacked,
                    delay,
                )
                self.reconnects += 1
                time.sleep(delay)
                delay = min(delay * 2, self.backoff_s[1])
            finally:
                channel.close()

    def _on_ack(self, ack: replay_pb2.InsertAck) -> None:
        with self._cond:
            if self._pending.pop(ack.sequence, None) is None:
                return
            self.count_ack(ack)
            self._cond.notify_all()
