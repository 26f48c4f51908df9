"""Keeps the newest policy the learner publishes, from its WatchPolicy stream."""

from __future__ import annotations

import logging
import sys
import threading
import time

import grpc

from .access import PLAIN, Access
from .policy import NumpyPolicy
from .wire import policy_pb2, policy_pb2_grpc

log = logging.getLogger(__name__)


class PolicySource:
    """Watches the learner in a background thread; ``current()`` never blocks.

    Until the learner has published a policy (or while it is unreachable), ``current()``
    is None and the actor acts at random; after it goes away the last policy is kept.
    """

    def __init__(
        self,
        address: str | None,
        obs_dim: int,
        goal_dim: int,
        retry_s: float = 2.0,
        access: Access = PLAIN,
    ):
        self.address = address
        self.access = access
        self.obs_dim = obs_dim
        self.goal_dim = goal_dim
        self.retry_s = retry_s
        self._policy: NumpyPolicy | None = None
        # Since when the learner has been unreachable (monotonic s), None while connected;
        # counted from the start until the first contact.
        self._down_since: float | None = time.monotonic()
        self._stop = threading.Event()
        self._thread = None
        if address:
            self._thread = threading.Thread(target=self._run, name="policy-source", daemon=True)
            self._thread.start()

    def current(self) -> NumpyPolicy | None:
        return self._policy

    @property
    def version(self) -> int:
        p = self._policy
        return p.version if p else 0

    def unreachable_for(self) -> float:
        """Seconds the learner has been unreachable, 0 while connected (always 0 without one)."""
        since = self._down_since
        return 0.0 if since is None or not self.address else time.monotonic() - since

    def close(self) -> None:
        self._stop.set()

    def _run(self) -> None:
        # Started only with an address (__init__).
        assert self.address is not None
        warned = False
        while not self._stop.is_set():
            channel = self.access.channel(self.address)
            try:
                grpc.channel_ready_future(channel).result(timeout=self.retry_s)
                self._down_since = None
                stub = policy_pb2_grpc.PolicyServiceStub(channel)
                for msg in stub.WatchPolicy(
                    policy_pb2.PolicyRequest(have_version=self.version),
                    metadata=self.access.metadata,
                ):
                    if self._stop.is_set():
                        return
                    if msg.layers and msg.version > self.version:
                        try:
                            self._policy = NumpyPolicy.from_proto(msg, self.obs_dim, self.goal_dim)
                        except ValueError as e:
                            log.error(
                                "learner sent a policy that does not fit this env: %s",
                                e,
                            )
                    warned = False
            except (grpc.RpcError, grpc.FutureTimeoutError) as e:
                if self._down_since is None:
                    self._down_since = time.monotonic()
                if isinstance(e, grpc.RpcError) and e.code() == grpc.StatusCode.UNAUTHENTICATED:
                    log.error(
                        "learner at %s refused this actor: %s (--token-file)",
                        self.address,
                        e.details(),
                    )
                elif not warned:
                    code = e.code() if isinstance(e, grpc.RpcError) else "not reachable"
                    log.warning(
                        "no learner at %s (%s); acting with %s",
                        self.address,
                        code,
                        f"policy v{self.version}" if self._policy else "random actions",
                    )
                    warned = True
            finally:
                channel.close()
            time.sleep(self.retry_s)


class LearnerWatch:
    """True, once and for good, when the learner has been unreachable longer than the grace
    (``learner_grace_s``; 0: never): a stop condition of the actor's loop."""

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
