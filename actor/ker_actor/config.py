"""Actor settings; defaults follow OpenAI baselines' DDPG+HER as used by the paper.

Each field carries its command-line flag and help text as metadata, so the ``ker-actor``
flags are built from the dataclass (``add_arguments`` / ``from_args``) and the help is
written once. The checks live in ``__post_init__``, so a config made in code is refused as
one from the command line is."""

from __future__ import annotations

import argparse
import dataclasses
import os
import socket
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from .output_file import unwritable


class ConfigError(ValueError):
    """A setting out of range; the message names the flag, the field and the fix."""


def seed_arg(text: str) -> int:
    """An int, or ``random``: a fresh 31-bit seed from the OS."""
    if text == "random":
        return int.from_bytes(os.urandom(4), "little") >> 1
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer or 'random', got {text!r}") from None


def stream_seed(seed: int, *stream: int) -> int:
    """The seed of one stream of ``seed`` (process i, env j): numpy's SeedSequence, whose
    streams are independent, where ``seed + i`` would make stream i + 1 of one seed the
    stream i of the next."""
    import numpy as np

    return int(np.random.SeedSequence([seed, *stream]).generate_state(1)[0])


def learner_arg(text: str) -> str | None:
    """An address, or ``none`` (or empty): no learner."""
    return None if text in ("", "none") else text


def host_pid() -> str:
    return f"{socket.gethostname()}-{os.getpid()}"


def actor_id_arg(text: str) -> str:
    return text or host_pid()


def from_env(name: str) -> Callable[[], str | None]:
    """A command-line default read from the environment when the flags are parsed."""
    return lambda: os.environ.get(name)


def setting(
    default: Any,
    flag: str,
    help: str,
    cli_default: Callable[[], Any] | None = None,
    **argparse_kwargs: Any,
) -> Any:
    """A field with its flag and help; ``cli_default`` replaces the default on the command
    line only; the rest goes to ``add_argument`` (type, choices, action)."""
    return dataclasses.field(
        default=default,
        metadata={
            "flag": flag,
            "help": help,
            "cli_default": cli_default,
            "argparse": argparse_kwargs,
        },
    )


@dataclass(frozen=True)
class ActorConfig:
    env_id: str = setting(
        "FetchPush-v4",
        "--env",
        "gymnasium env id: FetchReach-v4, FetchPush-v4, FetchSlide-v4, FetchPickAndPlace-v4, "
        "or any env with a dict observation (observation, achieved_goal, desired_goal)",
    )
    replay: str = setting(
        "127.0.0.1:50051", "--replay", "replay server address HOST:PORT (--transport grpc)"
    )
    transport: str = setting(
        "grpc",
        "--transport",
        "how episodes reach the replay server: gRPC, or iceoryx2 shared memory with a server "
        "on this host started with --shm",
        choices=["grpc", "shm"],
    )
    shm_service: str = setting(
        "ker/v1/episodes", "--shm-service", "iceoryx2 service name, as the server's --shm-service"
    )
    # None: no learner; act at random.
    learner: str | None = setting(
        "127.0.0.1:50052",
        "--learner",
        "learner address HOST:PORT for policy weights; 'none' acts at random",
        type=learner_arg,
    )
    # Baselines' rollout_batch_size = 2.
    envs: int = setting(2, "--envs", "envs stepped together in each process (batched inference)")
    seed: int = setting(
        0,
        "--seed",
        "base seed, or 'random' (drawn from the OS and printed; for replicas started from one "
        "command line, e.g. compose's --scale); process i and each of its envs get their own "
        "stream of it",
        type=seed_arg,
    )
    episodes: int = setting(0, "--episodes", "episodes per process, 0 = until stopped")
    eval: bool = setting(
        False,
        "--eval",
        "deterministic policy without noise; episodes are flagged eval (counted, not trained on)",
        action="store_true",
    )
    # Baselines' random_eps = 0.3.
    random_eps: float = setting(
        0.3,
        "--random-eps",
        "probability of a uniform random action (DDPG policies; SAC and TQC policies sample "
        "their own distribution instead)",
    )
    # Times max_u (baselines' noise_eps = 0.2).
    noise_eps: float = setting(
        0.2, "--noise-eps", "std of the Gaussian noise added to the policy's action"
    )
    actor_id: str = setting(
        "actor",
        "--actor-id",
        "name in the replay server's per-actor stats (default: HOST-PID); process i adds -i",
        cli_default=lambda: None,
        type=actor_id_arg,
    )
    # Small, so that when the replay server's rate limiter holds inserts back, collection
    # waits too instead of running ahead with a stale policy.
    max_in_flight: int = setting(
        4,
        "--max-in-flight",
        "unacknowledged episodes before collection waits (--transport shm: unanswered "
        "requests, and this + 16 episodes unacknowledged, queued together for the next "
        "request)",
    )
    connect_timeout_s: float = setting(
        30.0, "--connect-timeout", "seconds to wait for the replay server at start"
    )
    pause_s: float = setting(
        0.0,
        "--pause",
        "seconds to pause after each round of --envs episodes (paces an eval actor)",
    )
    # The paper's epoch: 5,000 steps, 10 test rollouts.
    eval_every: int = setting(
        0,
        "--eval-every",
        "with --eval: one round of --envs episodes each time the replay server's real env "
        "steps reach the next multiple of this (the paper: 5000, with --envs 10); 0 = round "
        "after round, paced by --pause",
    )
    # Columns: ker_actor.evaluation.COLUMNS.
    eval_log: str | None = setting(
        None,
        "--eval-log",
        "with --eval: append one CSV row per round (env steps, policy version, successes); a "
        "restarted eval actor goes on from its last row",
    )
    # Long enough for a learner restart from its checkpoint.
    learner_grace_s: float = setting(
        600.0,
        "--learner-grace",
        "stop (exit code 5) once the learner has been unreachable this many seconds, counted "
        "from the start until first contact; 0 = keep collecting forever",
    )
    progress_interval_s: float = setting(
        5.0, "--progress-interval", "seconds between progress lines, 0 = none"
    )
    # One sub-folder per actor id, beside the learner's tensorboard/learner/.
    tensorboard: str | None = setting(
        None,
        "--tensorboard",
        "folder for TensorBoard event files: at each progress line, this process's success "
        "rate, mean return and policy lag, in DIR/ACTOR_ID/ (default: none)",
    )
    heartbeat: str | None = setting(
        None,
        "--heartbeat",
        "touch this file at least every few seconds while the loop runs or waits, for a "
        "container health check (`ker-actor health --heartbeat FILE`; default: none)",
    )
    # Sent as `authorization: Bearer`.
    token_file: str | None = setting(
        None,
        "--token-file",
        "file with the token servers started with --token-file require (env KER_TOKEN_FILE; "
        "default: none)",
        cli_default=from_env("KER_TOKEN_FILE"),
    )
    tls_ca: str | None = setting(
        None,
        "--tls-ca",
        "PEM of the CA that signed the servers' TLS certificates; dials them over TLS (env "
        "KER_TLS_CA; default: plain text)",
        cli_default=from_env("KER_TLS_CA"),
    )

    def __post_init__(self):
        if self.transport not in ("grpc", "shm"):
            self._refuse("transport", "must be grpc or shm", "pick one of the two")
        if self.envs < 1:
            self._refuse("envs", "must be at least 1", "give each process one env or more")
        if self.episodes < 0:
            self._refuse("episodes", "must be 0 (until stopped) or more", "pass 0 or a count")
        if not 0 <= self.random_eps <= 1:
            self._refuse("random_eps", "must be within [0, 1]", "it is a probability")
        if self.noise_eps < 0:
            self._refuse("noise_eps", "must be non-negative", "pass 0 for no noise")
        if self.max_in_flight < 1:
            # With no room for one episode, the first add would wait forever.
            self._refuse("max_in_flight", "must be at least 1", "pass 1 or more")
        if self.eval_every < 0:
            self._refuse(
                "eval_every",
                "must be 0 (round after round) or a positive number of env steps",
                "pass 0 or a step count",
            )
        if (self.eval_every or self.eval_log) and not self.eval:
            raise ConfigError(
                "--eval-every and --eval-log need --eval (ActorConfig.eval is False, with "
                f"eval_every={self.eval_every!r}, eval_log={self.eval_log!r}): add --eval, or "
                "drop them on a training actor"
            )
        # The replay server takes ids of up to 128 bytes; this leaves room for -i of a process.
        if len(self.actor_id.encode()) > 120:
            self._refuse("actor_id", "must be at most 120 bytes", "give a shorter name")
        if self.learner_grace_s < 0:
            self._refuse(
                "learner_grace_s", "must be 0 (never stop) or more seconds", "pass 0 or seconds"
            )
        # The eval log's columns belong to the eval schedule's module (which loads grpc).
        from .evaluation import COLUMNS

        for problem in (
            self.heartbeat and unwritable(self.heartbeat, "--heartbeat"),
            self.eval_log and unwritable(self.eval_log, "--eval-log", COLUMNS),
        ):
            if problem:
                raise ConfigError(problem)

    def _refuse(self, name: str, rule: str, fix: str) -> None:
        flag = FIELDS[name].metadata["flag"]
        raise ConfigError(f"{flag} {rule} (ActorConfig.{name} is {getattr(self, name)!r}): {fix}")


FIELDS = {f.name: f for f in dataclasses.fields(ActorConfig)}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """One flag per ActorConfig field, its help and default from the field."""
    for f in FIELDS.values():
        meta = f.metadata
        kwargs = dict(meta["argparse"])
        default = meta["cli_default"]() if meta["cli_default"] else f.default
        if kwargs.get("action") is None:
            kwargs.setdefault("type", type(f.default) if f.default is not None else str)
            if "choices" not in kwargs:
                kwargs.setdefault("metavar", meta["flag"].lstrip("-").replace("-", "_").upper())
        parser.add_argument(meta["flag"], dest=f.name, default=default, help=meta["help"], **kwargs)


def from_args(args: argparse.Namespace) -> ActorConfig:
    """The config the flags of ``add_arguments`` give; ConfigError if one is out of range."""
    values = {name: getattr(args, name) for name in FIELDS}
    if values["actor_id"] is None:
        values["actor_id"] = host_pid()
    return ActorConfig(**values)
