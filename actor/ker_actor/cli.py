"""``ker-actor``: collect Fetch episodes with the learner's policy and stream them to the
replay server, in P processes of M envs each."""

from __future__ import annotations

import argparse
import dataclasses
import logging
import multiprocessing as mp
import os
import signal
import socket
import sys
import threading
import time
from collections import deque
from importlib.metadata import version

import numpy as np

from .config import ActorConfig

log = logging.getLogger("ker_actor")

DEFAULTS = ActorConfig()


def seed_arg(text: str) -> int:
    """An int, or ``random``: a fresh 31-bit seed from the OS."""
    if text == "random":
        return int.from_bytes(os.urandom(4), "little") >> 1
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer or 'random', got {text!r}") from None


def parse_args(argv: list[str] | None = None) -> tuple[ActorConfig, int]:
    p = argparse.ArgumentParser(
        prog="ker-actor",
        description=(
            "Collect episodes of a goal-conditioned gymnasium env (MuJoCo Fetch) and stream them "
            "to the KER/GER replay server."
        ),
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument(
        "--env",
        default=DEFAULTS.env_id,
        help=(
            "gymnasium env id: FetchReach-v4, FetchPush-v4, FetchSlide-v4, FetchPickAndPlace-v4, "
            "or any env with a dict observation (observation, achieved_goal, desired_goal)"
        ),
    )
    p.add_argument(
        "--replay",
        default=DEFAULTS.replay,
        help="replay server address HOST:PORT (--transport grpc)",
    )
    p.add_argument(
        "--transport",
        choices=["grpc", "shm"],
        default=DEFAULTS.transport,
        help=(
            "how episodes reach the replay server: gRPC, or iceoryx2 shared memory with a server "
            "on this host started with --shm"
        ),
    )
    p.add_argument(
        "--shm-service",
        default=DEFAULTS.shm_service,
        help="iceoryx2 service name, as the server's --shm-service",
    )
    p.add_argument(
        "--learner",
        default=DEFAULTS.learner,
        help="learner address HOST:PORT for policy weights; 'none' acts at random",
    )
    p.add_argument(
        "--envs",
        type=int,
        default=DEFAULTS.envs,
        help="envs stepped together in each process (batched inference)",
    )
    p.add_argument(
        "--processes",
        type=int,
        default=1,
        help="actor processes, one per core is a good start",
    )
    p.add_argument(
        "--seed",
        type=seed_arg,
        default=DEFAULTS.seed,
        help=(
            "base seed, or 'random' (drawn from the OS and printed; for replicas started from one "
            "command line, e.g. compose's --scale); process i uses seed + 1000 * i"
        ),
    )
    p.add_argument(
        "--episodes",
        type=int,
        default=DEFAULTS.episodes,
        help="episodes per process, 0 = until stopped",
    )
    p.add_argument(
        "--eval",
        action="store_true",
        help=(
            "deterministic policy without noise; episodes are flagged eval (counted, not trained "
            "on)"
        ),
    )
    p.add_argument(
        "--random-eps",
        type=float,
        default=DEFAULTS.random_eps,
        help="probability of a uniform random action",
    )
    p.add_argument(
        "--noise-eps",
        type=float,
        default=DEFAULTS.noise_eps,
        help="std of the Gaussian noise added to the policy's action",
    )
    p.add_argument(
        "--actor-id",
        default=None,
        help="name in the replay server's per-actor stats (default: HOST-PID); process i adds -i",
    )
    p.add_argument(
        "--max-in-flight",
        type=int,
        default=DEFAULTS.max_in_flight,
        help=(
            "unacknowledged episodes before collection waits (--transport shm: unanswered "
            "requests, and this + 16 episodes unacknowledged, queued together for the next "
            "request)"
        ),
    )
    p.add_argument(
        "--connect-timeout",
        type=float,
        default=DEFAULTS.connect_timeout_s,
        help="seconds to wait for the replay server at start",
    )
    p.add_argument(
        "--pause",
        type=float,
        default=DEFAULTS.pause_s,
        help="seconds to pause after each round of --envs episodes (paces an eval actor)",
    )
    p.add_argument(
        "--eval-every",
        type=int,
        default=DEFAULTS.eval_every,
        help=(
            "with --eval: one round of --envs episodes each time the replay server's real env "
            "steps reach the next multiple of this (the paper: 5000, with --envs 10); 0 = round "
            "after round, paced by --pause"
        ),
    )
    p.add_argument(
        "--eval-log",
        default=DEFAULTS.eval_log,
        help=(
            "with --eval: append one CSV row per round (env steps, policy version, successes); a "
            "restarted eval actor goes on from its last row"
        ),
    )
    p.add_argument(
        "--learner-grace",
        type=float,
        default=DEFAULTS.learner_grace_s,
        help=(
            "stop (exit code 5) once the learner has been unreachable this many seconds, counted "
            "from the start until first contact; 0 = keep collecting forever"
        ),
    )
    p.add_argument(
        "--progress-interval",
        type=float,
        default=DEFAULTS.progress_interval_s,
        help="seconds between progress lines, 0 = none",
    )
    p.add_argument(
        "--token-file",
        default=os.environ.get("KER_TOKEN_FILE"),
        help=(
            "file with the token servers started with --token-file require (env KER_TOKEN_FILE; "
            "default: none)"
        ),
    )
    p.add_argument(
        "--tls-ca",
        default=os.environ.get("KER_TLS_CA"),
        help=(
            "PEM of the CA that signed the servers' TLS certificates; dials them over TLS (env "
            "KER_TLS_CA; default: plain text)"
        ),
    )
    a = p.parse_args(argv)
    for name in ("envs", "processes"):
        if getattr(a, name) < 1:
            p.error(f"--{name} must be at least 1")
    if a.learner_grace < 0:
        p.error("--learner-grace must be 0 (never stop) or more seconds")
    if a.episodes < 0:
        p.error("--episodes must be 0 (until stopped) or more")
    if a.eval_every < 0:
        p.error("--eval-every must be 0 (round after round) or a positive number of env steps")
    if (a.eval_every or a.eval_log) and not a.eval:
        p.error("--eval-every and --eval-log need --eval")
    if not (0 <= a.random_eps <= 1) or a.noise_eps < 0:
        p.error("--random-eps must be within [0, 1] and --noise-eps non-negative")
    config = ActorConfig(
        env_id=a.env,
        replay=a.replay,
        transport=a.transport,
        shm_service=a.shm_service,
        learner=None if a.learner in (None, "", "none") else a.learner,
        envs=a.envs,
        seed=a.seed,
        episodes=a.episodes,
        eval=a.eval,
        random_eps=a.random_eps,
        noise_eps=a.noise_eps,
        actor_id=a.actor_id or f"{socket.gethostname()}-{os.getpid()}",
        max_in_flight=a.max_in_flight,
        connect_timeout_s=a.connect_timeout,
        pause_s=a.pause,
        eval_every=a.eval_every,
        eval_log=a.eval_log,
        progress_interval_s=a.progress_interval,
        learner_grace_s=a.learner_grace,
        token_file=a.token_file,
        tls_ca=a.tls_ca,
    )
    return config, a.processes


class Stop:
    """Set by SIGINT/SIGTERM: the partial episode is dropped and acks are flushed."""

    def __init__(self):
        self.event = threading.Event()
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, lambda *_: self.event.set())

    def __call__(self) -> bool:
        return self.event.is_set()


def run_actor(config: ActorConfig, stop: Stop | None = None) -> int:
    """One process: M envs, one replay stream, one policy watcher. Returns an exit code."""
    from .access import Access, AccessError, AccessRefused
    from .adder import EpisodeAdder, ReplayUnreachable, to_proto, wait_for_server
    from .evaluation import EvalRow, EvalSchedule
    from .policy import explore
    from .rollout import EnvError, Rollout
    from .shm import ShmEpisodeAdder
    from .variable_source import PolicySource

    stop = stop or Stop()
    try:
        access = Access.from_files(config.token_file, config.tls_ca)
    except AccessError as e:
        print(f"ker-actor: {e}", file=sys.stderr)
        return 2
    try:
        rollout = Rollout(config.env_id, config.envs, config.seed)
    except EnvError as e:
        print(f"ker-actor: {e}", file=sys.stderr)
        return 2
    try:
        if config.transport == "shm":
            adder = ShmEpisodeAdder(
                config.shm_service, config.max_in_flight, config.connect_timeout_s
            )
        else:
            wait_for_server(config.replay, config.connect_timeout_s, access)
            adder = EpisodeAdder(config.replay, max_in_flight=config.max_in_flight, access=access)
    except ReplayUnreachable as e:
        print(f"ker-actor: {e}", file=sys.stderr)
        rollout.close()
        return 3
    space = rollout.envs[0].observation_space
    obs_dim, goal_dim = space["observation"].shape[0], space["desired_goal"].shape[0]
    source = PolicySource(config.learner, obs_dim, goal_dim, access=access)
    rng = np.random.default_rng(config.seed)
    low, high = rollout.action_space.low, rollout.action_space.high
    max_u = float(high.max())

    # An eval round runs one policy version from start to end; training actors take the
    # newest at every step.
    round_policy = None

    def act(obs: np.ndarray, goal: np.ndarray) -> np.ndarray:
        policy = round_policy if config.eval else source.current()
        if policy is None:
            return rng.uniform(low, high, size=(obs.shape[0],) + low.shape).astype(np.float32)
        u = policy(obs, goal)
        return u if config.eval else explore(u, rng, config.noise_eps, config.random_eps, max_u)

    episodes = steps = 0
    learner_gone = False

    def learner_lost() -> bool:
        """True (once said, for good) when the learner has been away longer than the grace."""
        nonlocal learner_gone
        if (
            not learner_gone
            and config.learner_grace_s
            and source.unreachable_for() > config.learner_grace_s
        ):
            learner_gone = True
            print(
                f"ker-actor: the learner at {config.learner} has been unreachable for more than "
                f"{config.learner_grace_s:g} s (--learner-grace); stopping",
                file=sys.stderr,
                flush=True,
            )
        return learner_gone

    # With an eval log or an eval period, rounds are timed by and logged against the replay
    # server's env steps (always over gRPC: Stats is not on the shm path).
    schedule = None
    if config.eval and (config.eval_every or config.eval_log):
        schedule = EvalSchedule(
            config.replay, config.env_id, config.eval_every, config.eval_log, access
        )
    recent = deque(maxlen=100)
    started = last_print = time.monotonic()
    refused = None
    try:
        while (
            not stop()
            and not learner_lost()
            and (config.episodes == 0 or episodes < config.episodes)
        ):
            due = schedule.wait(lambda: stop() or learner_lost()) if schedule else None
            if schedule and due is None:
                break
            round_policy = source.current()
            version = round_policy.version if round_policy else 0
            batch = rollout.run(act, stop)
            if config.episodes:
                batch = batch[: config.episodes - episodes]
            if due and len(batch) == config.envs:
                successes = sum(bool(ep.successes[-1]) for ep in batch)
                schedule.record(EvalRow(due[0], due[1], version, len(batch), successes))
            for ep in batch:
                # A rate limiter waiting for a learner that is gone would hold this add forever.
                adder.add(
                    to_proto(config.env_id, ep, config.actor_id, version, config.eval),
                    lambda: stop() or learner_lost(),
                )
                episodes += 1
                steps += ep.steps
                recent.append(bool(ep.successes[-1]))
            if config.pause_s and batch:
                stop.event.wait(config.pause_s)
            now = time.monotonic()
            if config.progress_interval_s and now - last_print >= config.progress_interval_s:
                last_print = now
                print(
                    f"[{config.actor_id}] {episodes} episodes, "
                    f"{steps / (now - started):.0f} steps/s, "
                    f"success {np.mean(recent) if recent else 0:.2f} (last {len(recent)}), "
                    f"policy v{source.version}, {adder.unacked} unacked",
                    flush=True,
                )
    except AccessRefused as e:
        refused = e
    finally:
        flushed = adder.close(timeout_s=10.0)
        if schedule:
            schedule.close()
        source.close()
        rollout.close()
    if refused:
        print(f"ker-actor: {refused}", file=sys.stderr)
        return 6
    if learner_gone:
        print(
            f"[{config.actor_id}] stopped without a learner: {episodes} episodes, "
            f"{adder.acked} acknowledged, {adder.unacked} not",
            flush=True,
        )
        return 5
    if not flushed:
        where = config.shm_service if config.transport == "shm" else config.replay
        print(
            f"ker-actor: {adder.unacked} episodes were not acknowledged by {where}",
            file=sys.stderr,
        )
        return 4
    print(
        f"[{config.actor_id}] done: {episodes} episodes, {adder.acked} acknowledged, "
        f"{adder.stored_copies} trajectories stored, {len(adder.rejected)} refused",
        flush=True,
    )
    return 1 if adder.rejected else 0


def _child(config: ActorConfig) -> None:
    sys.exit(run_actor(config))


def main(argv: list[str] | None = None) -> None:
    logging.basicConfig(
        level=logging.INFO, format="%(asctime)s %(levelname)s %(name)s: %(message)s"
    )
    config, processes = parse_args(argv)
    # The MuJoCo release is named because physics differ between releases (run.sh --mujoco).
    log.info(
        "actor %s on %s (MuJoCo %s): seed %d, %d process(es) x %d envs",
        config.actor_id,
        config.env_id,
        version("mujoco"),
        config.seed,
        processes,
        config.envs,
    )
    if processes == 1:
        sys.exit(run_actor(config))
    # SIGINT from a terminal reaches the whole process group; SIGTERM to the parent is
    # forwarded, so each child drops its partial episode and flushes its acks.
    ctx = mp.get_context("spawn")
    children = []
    for i in range(processes):
        child_config = dataclasses.replace(
            config, seed=config.seed + 1000 * i, actor_id=f"{config.actor_id}-{i}"
        )
        proc = ctx.Process(target=_child, args=(child_config,), name=f"ker-actor-{i}")
        proc.start()
        children.append(proc)

    def forward(sig, _frame):
        for c in children:
            if c.is_alive():
                os.kill(c.pid, signal.SIGTERM)

    signal.signal(signal.SIGTERM, forward)
    signal.signal(signal.SIGINT, forward)
    for c in children:
        c.join()
    sys.exit(max(c.exitcode if c.exitcode is not None and c.exitcode >= 0 else 1 for c in children))


if __name__ == "__main__":
    main()
