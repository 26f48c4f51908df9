"""A replay client for your own training code: insert episodes, sample HER + GER batches
as numpy arrays, read the stored episodes back with their KER origin.

    from ker_actor import ReplayClient

    with ReplayClient("127.0.0.1:50051") as replay:
        replay.insert(episode, env_id="FetchPush-v4")  # an EpisodeArrays
        for batch in replay.sample_stream("FetchPush-v4", batch_size=256, count=1000):
            train(batch.obs, batch.actions, batch.goals, batch.rewards, ...)

Every refusal of the server (and a request this client refuses before sending, such as
``batch_size=0``) raises :class:`ReplayError`, with the gRPC code and the field the message
names. An episode the server refuses is not an error of the call: its
:class:`InsertResult` carries the message.
"""

from __future__ import annotations

import queue
import re
import threading
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import grpc
import numpy as np

from .access import Access
from .episode import EpisodeArrays, from_proto, to_proto
from .wire import from_f32, replay_pb2, replay_pb2_grpc

# The server's messages start with the field at fault: "env_id: unknown env ...".
_FIELD = re.compile(r"^([a-z_][a-z0-9_]*): ")
_TRANSFORMS = {
    replay_pb2.TRANSFORM_KIND_IDENTITY: "identity",
    replay_pb2.TRANSFORM_KIND_REFLECTION: "reflection",
    replay_pb2.TRANSFORM_KIND_ROTATION: "rotation",
}


class ReplayError(Exception):
    """The replay server refused a call. ``code`` is its ``grpc.StatusCode``, ``message`` the
    server's words, ``field`` the request or episode field they name first (``"env_id"``,
    ``"batch_size"``, ``"observations"``, ...) or None when they name none."""

    def __init__(self, code: grpc.StatusCode, message: str):
        super().__init__(f"{code.name}: {message}")
        self.code = code
        self.message = message
        m = _FIELD.match(message)
        self.field = m.group(1) if m else None

    @classmethod
    def from_rpc(cls, e: grpc.RpcError) -> ReplayError:
        code = e.code() if hasattr(e, "code") else grpc.StatusCode.UNKNOWN
        details = e.details() if hasattr(e, "details") else str(e)
        return cls(code, details or "")


@dataclass(frozen=True)
class InsertResult:
    """The server's ack of one episode. ``copies_stored`` counts the real trajectory and the
    KER copies kept; ``copies_rejected`` the copies that left the workspace. A refused
    episode has ``error_code`` (a gRPC code, 3 = INVALID_ARGUMENT) and ``error`` naming the
    field; a stored one ``error_code`` 0 and ``error`` ""."""

    sequence: int
    episode_id: int
    copies_stored: int
    copies_rejected: int
    error_code: int
    error: str

    @property
    def ok(self) -> bool:
        return self.error_code == 0

    @classmethod
    def from_ack(cls, ack: replay_pb2.InsertAck) -> InsertResult:
        return cls(
            ack.sequence,
            ack.episode_id,
            ack.copies_stored,
            ack.copies_rejected,
            ack.error_code,
            ack.error,
        )


_REWARD_CONVENTIONS = {
    replay_pb2.REWARD_CONVENTION_MINUS_ONE_ZERO: "minus_one_zero",
    replay_pb2.REWARD_CONVENTION_ZERO_ONE: "zero_one",
}


@dataclass(frozen=True)
class Batch:
    """B transitions sampled with HER and GER, each with ``goal_copies`` goals. Goal copy 0
    of a transition is its HER goal (the episode's goal, or with probability future_p an
    achieved goal of a later step), copies 1.. are GER goals jittered around it.

    Shapes (float32 unless said; B = ``size``, G = ``goal_copies``):

    - ``obs``, ``next_obs``: (B, obs_dim), the observation before and after the step;
    - ``achieved_goals``, ``next_achieved_goals``: (B, goal_dim), the achieved goal before
      and after the step (the rewards are computed from the one after);
    - ``actions``: (B, action_dim);
    - ``goals``: (G·B, goal_dim) and ``rewards``: (G·B,), copy-major: row ``c·B + i`` is
      goal copy c of transition i, so ``goals[:B]`` are the HER goals and
      ``goals.reshape(G, B, goal_dim)[c]`` copy c of every transition. A learner trains on
      G·B rows: :meth:`tiled` repeats a (B, ...) array to match. Rewards are recomputed
      from the relabelled goal in the task's convention, ``reward_convention``:
      ``"minus_one_zero"`` (-1, then 0 on success: Fetch) or ``"zero_one"`` (the mazes);
    - ``her_relabelled``: (B,) bool, whether HER replaced the episode's goal;
    - ``episode_ids`` (uint64), ``steps`` (uint32): (B,), the stored episode (see
      :meth:`ReplayClient.read_episodes`) and step t of each transition, t -> t+1.

    The float arrays are read-only views of the wire bytes (``np.frombuffer``, no copy per
    element); copy one to change it. The three per-transition lists are converted.
    """

    env_id: str
    size: int
    goal_copies: int
    reward_convention: str
    obs: np.ndarray
    next_obs: np.ndarray
    achieved_goals: np.ndarray
    next_achieved_goals: np.ndarray
    actions: np.ndarray
    goals: np.ndarray
    rewards: np.ndarray
    her_relabelled: np.ndarray
    episode_ids: np.ndarray
    steps: np.ndarray

    @classmethod
    def from_proto(cls, b: replay_pb2.Batch) -> Batch:
        n, rows = b.size, b.goal_copies * b.size
        return cls(
            env_id=b.env_id,
            size=n,
            goal_copies=b.goal_copies,
            reward_convention=_REWARD_CONVENTIONS[b.reward_convention],
            obs=from_f32(b.observations).reshape(n, b.obs_dim),
            next_obs=from_f32(b.next_observations).reshape(n, b.obs_dim),
            achieved_goals=from_f32(b.achieved_goals).reshape(n, b.goal_dim),
            next_achieved_goals=from_f32(b.next_achieved_goals).reshape(n, b.goal_dim),
            actions=from_f32(b.actions).reshape(n, b.action_dim),
            goals=from_f32(b.goals).reshape(rows, b.goal_dim),
            rewards=from_f32(b.rewards).reshape(rows),
            her_relabelled=np.fromiter(b.her_relabelled, dtype=bool, count=n),
            episode_ids=np.fromiter(b.episode_ids, dtype=np.uint64, count=n),
            steps=np.fromiter(b.steps, dtype=np.uint32, count=n),
        )

    def tiled(self, a: np.ndarray) -> np.ndarray:
        """A (B, ...) array repeated ``goal_copies`` times along its rows (a copy), so that
        row c·B + i pairs with ``goals[c·B + i]`` and ``rewards[c·B + i]``."""
        return np.tile(a, (self.goal_copies,) + (1,) * (a.ndim - 1))


@dataclass(frozen=True)
class StoredEpisode:
    """A stored trajectory and its origin: a real episode (``transform`` "identity",
    ``source_id == id``) or a KER copy of real episode ``source_id``, "reflection" through the
    vertical plane at ``angle`` (radians) to the x axis, or "rotation" by ``angle`` about the
    vertical axis through the task's pivot. ``actor_id``, ``policy_version`` and ``eval`` are
    the wire episode's; the server's store keeps only the arrays, so today they read "", 0
    and False."""

    id: int
    source_id: int
    transform: str
    angle: float
    episode: EpisodeArrays
    actor_id: str
    policy_version: int
    eval: bool

    @classmethod
    def from_proto(cls, s: replay_pb2.StoredEpisode) -> StoredEpisode:
        return cls(
            id=s.id,
            source_id=s.source_id,
            transform=_TRANSFORMS.get(s.transform, str(s.transform)),
            angle=s.angle,
            episode=from_proto(s.episode),
            actor_id=s.episode.actor_id,
            policy_version=s.episode.policy_version,
            eval=s.episode.eval,
        )


_END = object()


class BatchStream(Iterator[Batch]):
    """The batches of one SampleStream call, received and decoded on a background thread
    into a queue of at most ``prefetch``. :meth:`close` (also ``with``, or dropping the
    last reference) cancels the call and joins the thread; the iterator then stops."""

    def __init__(self, call, prefetch: int):
        self._call = call
        self._queue: queue.Queue = queue.Queue(maxsize=prefetch)
        self._stop = threading.Event()
        self._done = False
        self._thread = threading.Thread(target=self._pump, name="sample-stream", daemon=True)
        self._thread.start()

    def _put(self, item) -> None:
        while not self._stop.is_set():
            try:
                self._queue.put(item, timeout=0.1)
                return
            except queue.Full:
                pass

    def _pump(self) -> None:
        try:
            for msg in self._call:
                self._put(Batch.from_proto(msg))
                if self._stop.is_set():
                    return
        except grpc.RpcError as e:
            if not self._stop.is_set():
                self._put(ReplayError.from_rpc(e))
        except Exception as e:  # a batch that does not decode: handed to the consumer
            self._put(e)
        self._put(_END)

    def __next__(self) -> Batch:
        if self._done:
            raise StopIteration
        item = self._queue.get()
        if item is _END:
            self.close()
            raise StopIteration
        if isinstance(item, Exception):
            self.close()
            raise item
        return item

    def close(self) -> None:
        self._done = True
        self._stop.set()
        self._call.cancel()
        while True:  # let a blocked put see the stop at once
            try:
                self._queue.get_nowait()
            except queue.Empty:
                break
        if threading.current_thread() is not self._thread:
            self._thread.join(timeout=10)

    def __enter__(self) -> BatchStream:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self) -> None:
        if not self._done:
            self.close()


def to_python(message) -> dict[str, Any]:
    """A protobuf message as plain Python under its fields' proto names: numbers as int and
    float (not protobuf's JSON strings for 64-bit integers), repeated fields as lists, a
    message field as a dict, or None where it is unset."""
    out: dict[str, Any] = {}
    for field in message.DESCRIPTOR.fields:
        value = getattr(message, field.name)
        if field.message_type is None:
            out[field.name] = list(value) if field.is_repeated else value
        elif field.is_repeated:
            out[field.name] = [to_python(v) for v in value]
        else:
            out[field.name] = to_python(value) if message.HasField(field.name) else None
    return out


class ReplayClient:
    """A connection to a replay server (``replay serve``). ``token`` is the shared token of
    a server started with ``--token-file``; ``tls_ca`` the CA (PEM bytes or a file's path)
    that signed a TLS server's certificate. ``actor_id`` names this client in the server's
    per-actor counts. Thread-safe: gRPC channels are."""

    def __init__(
        self,
        address: str,
        token: str | None = None,
        tls_ca: str | Path | bytes | None = None,
        *,
        actor_id: str = "replay-client",
    ):
        self.address = address
        self.actor_id = actor_id
        self._access = Access.of(token, tls_ca)
        self._channel = self._access.channel(address)
        self._stub = replay_pb2_grpc.ReplayServiceStub(self._channel)
        self._sequence = 0
        self._lock = threading.Lock()

    # -- inserting

    def _episode(self, episode, env_id: str | None) -> replay_pb2.Episode:
        if isinstance(episode, EpisodeArrays):
            if env_id is None:
                raise ValueError("env_id: required to insert an EpisodeArrays")
            msg = to_proto(env_id, episode, self.actor_id, 0, False)
        elif isinstance(episode, replay_pb2.Episode):
            msg = replay_pb2.Episode()
            msg.CopyFrom(episode)
            if env_id is not None:
                msg.env_id = env_id
            msg.actor_id = msg.actor_id or self.actor_id
        else:
            raise TypeError(
                f"an episode is an EpisodeArrays or a replay_pb2.Episode, not {type(episode)}"
            )
        with self._lock:
            self._sequence += 1
            msg.sequence = self._sequence
        return msg

    def insert(self, episode, env_id: str | None = None) -> InsertResult:
        """Stores one episode (an :class:`EpisodeArrays`, which needs ``env_id``, or a
        ``replay_pb2.Episode``); the server applies KER. A refused episode's result says why."""
        return self.insert_many([episode], env_id)[0]

    def insert_many(self, episodes: Iterable, env_id: str | None = None) -> list[InsertResult]:
        """Stores episodes over one Insert stream; their results in order."""
        msgs = [self._episode(e, env_id) for e in episodes]
        if not msgs:
            return []
        try:
            acks = list(self._stub.Insert(iter(msgs), metadata=self._access.metadata))
        except grpc.RpcError as e:
            raise ReplayError.from_rpc(e) from None
        if [a.sequence for a in acks] != [m.sequence for m in msgs]:
            raise ReplayError(
                grpc.StatusCode.DATA_LOSS,
                f"sequence: {len(msgs)} episodes sent, acks for "
                f"{[a.sequence for a in acks]} instead of {[m.sequence for m in msgs]}",
            )
        return [InsertResult.from_ack(a) for a in acks]

    # -- sampling

    @staticmethod
    def _request(
        env_id: str, batch_size: int, seed: int | None, timeout_ms: int | None
    ) -> replay_pb2.SampleRequest:
        # The wire's 0 means a default for each of these, so a 0 asked for is refused here.
        if not 1 <= batch_size < 2**32:
            raise ReplayError(
                grpc.StatusCode.INVALID_ARGUMENT,
                f"batch_size: {batch_size} is not a batch size; ask for 1 or more",
            )
        if seed is not None and not 1 <= seed < 2**64:
            raise ReplayError(
                grpc.StatusCode.INVALID_ARGUMENT,
                f"seed: {seed} is out of range 1..2^64-1; None samples unseeded",
            )
        if timeout_ms is not None and not 1 <= timeout_ms < 2**32:
            raise ReplayError(
                grpc.StatusCode.INVALID_ARGUMENT,
                f"timeout_ms: {timeout_ms} is out of range; None uses the server's default",
            )
        return replay_pb2.SampleRequest(
            env_id=env_id, batch_size=batch_size, seed=seed or 0, timeout_ms=timeout_ms or 0
        )

    def sample(
        self,
        env_id: str,
        batch_size: int = 256,
        seed: int | None = None,
        timeout_ms: int | None = None,
    ) -> Batch:
        """One HER + GER batch of ``batch_size`` transitions (× goal_copies goals). With a
        ``seed`` the batch is a pure function of it and the stored data. Waits on the
        server's rate limiter up to ``timeout_ms`` (None: the server's default), then raises
        ReplayError with DEADLINE_EXCEEDED."""
        request = self._request(env_id, batch_size, seed, timeout_ms)
        try:
            msg = self._stub.Sample(request, metadata=self._access.metadata)
        except grpc.RpcError as e:
            raise ReplayError.from_rpc(e) from None
        return Batch.from_proto(msg)

    def sample_stream(
        self,
        env_id: str,
        batch_size: int = 256,
        count: int | None = None,
        seed: int | None = None,
        prefetch: int = 4,
    ) -> BatchStream:
        """Batches over one SampleStream call, as fast as the rate limiter allows, prefetched
        on a background thread (at most ``prefetch`` waiting); ``count`` of them, or until
        closed when None. With a ``seed``, batch k is what ``sample(seed=seed + k)`` gives.
        A bad request raises ReplayError from the first ``next()``."""
        if count is not None and count < 1:
            raise ValueError("count: 1 or more, or None for an endless stream")
        if prefetch < 1:
            raise ValueError("prefetch: 1 or more")
        request = replay_pb2.SampleStreamRequest(
            request=self._request(env_id, batch_size, seed, None), count=count or 0
        )
        call = self._stub.SampleStream(request, metadata=self._access.metadata)
        return BatchStream(call, prefetch)

    # -- inspecting

    def stats(self) -> dict[str, Any]:
        """The server's figures with the names ``replay stats --format json`` gives them
        (replay.proto's StatsResponse): ``uptime_s``, ``tables`` (one dict per table: its
        counters, rates and success rates), ``shm`` (its ``service`` empty when the transport
        is off), ..."""
        try:
            reply = self._stub.Stats(replay_pb2.StatsRequest(), metadata=self._access.metadata)
        except grpc.RpcError as e:
            raise ReplayError.from_rpc(e) from None
        return to_python(reply)

    def read_episodes(
        self, env_id: str, after_id: int = 0, limit: int = 0, real_only: bool = False
    ) -> Iterator[StoredEpisode]:
        """The stored episodes with ids above ``after_id``, oldest first (at most ``limit``;
        0: all), the KER copies too unless ``real_only``."""
        request = replay_pb2.ReadEpisodesRequest(
            env_id=env_id, after_id=after_id, limit=limit, real_only=real_only
        )
        call = self._stub.ReadEpisodes(request, metadata=self._access.metadata)
        try:
            for s in call:
                yield StoredEpisode.from_proto(s)
        except grpc.RpcError as e:
            raise ReplayError.from_rpc(e) from None
        finally:
            call.cancel()

    def close(self) -> None:
        self._channel.close()

    def __enter__(self) -> ReplayClient:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
