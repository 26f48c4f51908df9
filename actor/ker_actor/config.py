"""Actor settings; defaults follow OpenAI baselines' DDPG+HER as used by the paper."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class ActorConfig:
    env_id: str = "FetchPush-v4"
    replay: str = "127.0.0.1:50051"
    # "grpc", or "shm": iceoryx2 shared memory to a replay server on this host (`--shm`).
    transport: str = "grpc"
    # The server's --shm-service.
    shm_service: str = "ker/v1/episodes"
    # None: no learner; act at random.
    learner: str | None = "127.0.0.1:50052"
    # Envs stepped together in one process (baselines' rollout_batch_size = 2).
    envs: int = 2
    seed: int = 0
    # Episodes this process collects; 0 = until stopped.
    episodes: int = 0
    # Deterministic policy, no noise, episodes flagged eval.
    eval: bool = False
    # Probability of a uniform random action (baselines' random_eps = 0.3).
    random_eps: float = 0.3
    # Gaussian noise on the policy's action, times max_u (baselines' noise_eps = 0.2).
    noise_eps: float = 0.2
    actor_id: str = "actor"
    # Unacknowledged episodes allowed before collection waits (over shm: unanswered
    # requests, and this + 16 unacknowledged episodes, the rest queued together for the
    # next request). Small, so that when the replay server's rate limiter holds inserts
    # back, collection waits too instead of running ahead with a stale policy.
    max_in_flight: int = 4
    # How long to wait for the replay server at start before giving up.
    connect_timeout_s: float = 30.0
    # Seconds to pause after each round of M episodes (an eval actor's pacing); 0 = none.
    pause_s: float = 0.0
    # Eval actors: one round of M episodes each time the real env steps stored reach the next
    # multiple of this (the paper's epoch: 5,000 steps, 10 test rollouts); 0 = round after round.
    eval_every: int = 0
    # Eval actors: CSV that gets one row per round (ker_actor.evaluation.COLUMNS); None: none.
    eval_log: str | None = None
    # Stop (exit code 5) once the learner has been unreachable this long, seconds; 0 = never.
    # Long enough for a learner restart from its checkpoint.
    learner_grace_s: float = 600.0
    # Seconds between progress lines; 0 = none.
    progress_interval_s: float = 5.0
    # The servers' shared token (sent as `authorization: Bearer`), and the CA to verify their
    # TLS certificates with; None: no token, plain text (loopback).
    token_file: str | None = None
    tls_ca: str | None = None
