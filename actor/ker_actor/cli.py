"""``ker-actor``: collect Fetch episodes with the learner's policy and stream them to the
replay server, in P processes of M envs each. This module parses, builds and reports; the
acting is :class:`ker_actor.actor.Actor`, run by
:class:`ker_actor.environment_loop.EnvironmentLoop`."""

from __future__ import annotations

import argparse
import dataclasses
import logging
import multiprocessing as mp
import os
import signal
import sys
import threading
from enum import IntEnum
from importlib.metadata import version
from pathlib import Path
from typing import TYPE_CHECKING

from .config import ActorConfig, ConfigError, add_arguments, from_args, stream_seed

if TYPE_CHECKING:
    from collections.abc import Callable

    from .access import Access
    from .adder import EpisodeSink

log = logging.getLogger("ker_actor")


class ExitCode(IntEnum):
    """What ``ker-actor`` exits with; scripts and tests read the numbers. With --processes,
    the largest of the processes' codes."""

    OK = 0
    # Every episode was acknowledged, and the replay server refused some of them.
    EPISODES_REFUSED = 1
    # A flag out of range (argparse's own code), an unreadable token or CA file, an env
    # that is unknown or not goal-conditioned.
    USAGE = 2
    # No replay server within --connect-timeout.
    REPLAY_UNREACHABLE = 3
    # Some episodes were still unacknowledged when the actor stopped.
    NOT_ACKNOWLEDGED = 4
    # The learner was unreachable longer than --learner-grace.
    LEARNER_LOST = 5
    # A server refused the token (--token-file).
    ACCESS_REFUSED = 6
    # An unexpected error (its traceback is logged), or a process killed: not 1, which is
    # Python's own code for an uncaught exception and would read as "some refused".
    FAILED = 7


def build_parser() -> argparse.ArgumentParser:
    """ActorConfig's flags, and --processes."""
    p = argparse.ArgumentParser(
        prog="ker-actor",
        description=(
            "Collect episodes of a goal-conditioned gymnasium env (MuJoCo Fetch) and stream them "
            "to the KER/GER replay server. `ker-actor evaluate --help`: score an exported "
            "policy instead; `ker-actor health --help`: a container health check."
        ),
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    add_arguments(p)
    p.add_argument(
        "--processes",
        type=int,
        default=1,
        help="actor processes, one per core is a good start",
    )
    p.add_argument(
        "--check-config",
        action="store_true",
        help="check the flags, the env and the TLS and token files as a start would, "
        "connect to nothing, and exit 0 if a start would get past them",
    )
    return p


def parse_args(argv: list[str] | None = None) -> tuple[ActorConfig, int, bool]:
    """The config of each actor process, the number of processes, and --check-config."""
    p = build_parser()
    a = p.parse_args(argv)
    if a.processes < 1:
        p.error("--processes must be at least 1")
    try:
        config = from_args(a)
    except ConfigError as e:
        p.error(str(e))
    return config, a.processes, a.check_config


def check_config(config: ActorConfig) -> ExitCode:
    """--check-config: what run_actor reads and refuses before it connects."""
    from .access import Access, AccessError
    from .rollout import EnvError, Rollout

    try:
        Access.from_files(config.token_file, config.tls_ca)
        Rollout(config.env_id, 1, config.seed).close()
    except (AccessError, EnvError) as e:
        print(f"ker-actor: {e}", file=sys.stderr)
        return ExitCode.USAGE
    where = config.shm_service if config.transport == "shm" else config.replay
    print(f"ker-actor: the configuration would start ({config.env_id}, episodes to {where})")
    return ExitCode.OK


class Stop:
    """Set by SIGINT/SIGTERM: the partial episode is dropped and acks are flushed."""

    def __init__(self):
        self.event = threading.Event()
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, lambda *_: self.event.set())

    def __call__(self) -> bool:
        return self.event.is_set()


def open_sink(
    config: ActorConfig, access: Access, tick: Callable[[], object] | None = None
) -> EpisodeSink:
    """The transport's adder, once its server answers; ReplayUnreachable if it does not.
    ``tick`` is called while it waits (the heartbeat)."""
    from .adder import EpisodeAdder, wait_for_server
    from .shm import ShmEpisodeAdder

    if config.transport == "shm":
        return ShmEpisodeAdder(config.shm_service, config.max_in_flight, config.connect_timeout_s)
    wait_for_server(config.replay, config.connect_timeout_s, access, tick)
    return EpisodeAdder(config.replay, max_in_flight=config.max_in_flight, access=access)


def run_actor(config: ActorConfig, stop: Stop | None = None) -> ExitCode:
    """One process: M envs, one replay stream, one policy watcher."""
    from .access import Access, AccessError, AccessRefused
    from .actor import Actor
    from .adder import ReplayUnreachable
    from .environment_loop import EnvironmentLoop, EvalLog, EventLog, Observer, ProgressLine
    from .evaluation import EvalSchedule
    from .heartbeat import Heartbeat
    from .rollout import EnvError, Rollout, env_dims
    from .variable_source import LearnerWatch, PolicySource

    stop = stop or Stop()
    # Beats from here on, so the wait for the replay server counts as alive too.
    heartbeat = Heartbeat(config.heartbeat) if config.heartbeat else None
    try:
        access = Access.from_files(config.token_file, config.tls_ca)
        rollout = Rollout(config.env_id, config.envs, config.seed)
    except (AccessError, EnvError) as e:
        print(f"ker-actor: {e}", file=sys.stderr)
        return ExitCode.USAGE
    try:
        sink = open_sink(config, access, heartbeat.beat if heartbeat else None)
    except ReplayUnreachable as e:
        print(f"ker-actor: {e}", file=sys.stderr)
        rollout.close()
        return ExitCode.REPLAY_UNREACHABLE
    obs_dim, goal_dim, _ = env_dims(rollout.envs[0])
    policies = PolicySource(config.learner, obs_dim, goal_dim, access=access)
    # With an eval log or an eval period, rounds are timed by and logged against the replay
    # server's env steps (always over gRPC: Stats is not on the shm path).
    schedule = None
    if config.eval and (config.eval_every or config.eval_log):
        schedule = EvalSchedule(
            config.replay, config.env_id, config.eval_every, config.eval_log, access
        )
    learner = LearnerWatch(config.learner, config.learner_grace_s, policies)
    actor = Actor(config, policies, sink, rollout.action_space)

    def should_stop() -> bool:
        # Every wait asks it, so it is where the heartbeat beats.
        if heartbeat is not None:
            heartbeat.beat()
        return stop() or learner()

    observers: list[Observer] = [
        ProgressLine(
            config.actor_id,
            config.progress_interval_s,
            lambda: f"policy v{policies.version}, {sink.unacked} unacked",
        )
    ]
    if config.tensorboard:
        observers.append(
            EventLog(Path(config.tensorboard) / config.actor_id, config.progress_interval_s)
        )
    if schedule:
        observers.append(EvalLog(schedule, config.envs))
    loop = EnvironmentLoop(
        rollout,
        actor,
        should_stop,
        interrupted=stop,
        observers=observers,
        schedule=schedule,
        episodes=config.episodes,
        pause_s=config.pause_s,
        pause=stop.event.wait,
    )
    refused = None
    try:
        loop.run()
    except AccessRefused as e:
        refused = e
    finally:
        loop.close()
        flushed = sink.close(timeout_s=10.0)
        if schedule:
            schedule.close()
        policies.close()
        rollout.close()
    if refused:
        print(f"ker-actor: {refused}", file=sys.stderr)
        return ExitCode.ACCESS_REFUSED
    episodes = loop.counts.episodes
    if learner.gone:
        print(
            f"[{config.actor_id}] stopped without a learner: {episodes} episodes, "
            f"{sink.acked} acknowledged, {sink.unacked} not",
            flush=True,
        )
        return ExitCode.LEARNER_LOST
    if not flushed:
        where = config.shm_service if config.transport == "shm" else config.replay
        print(
            f"ker-actor: {sink.unacked} episodes were not acknowledged by {where} "
            f"({sink.acked} acknowledged)",
            file=sys.stderr,
        )
        return ExitCode.NOT_ACKNOWLEDGED
    print(
        f"[{config.actor_id}] done: {episodes} episodes, {sink.acked} acknowledged, "
        f"{sink.stored_copies} trajectories stored, {len(sink.rejected)} refused",
        flush=True,
    )
    return ExitCode.EPISODES_REFUSED if sink.rejected else ExitCode.OK


def run_guarded(config: ActorConfig) -> ExitCode:
    """run_actor, with an unexpected error logged and told by its own exit code."""
    try:
        return run_actor(config)
    except Exception:
        log.exception("[%s] failed: an unexpected error", config.actor_id)
        return ExitCode.FAILED


def _child(config: ActorConfig) -> None:
    sys.exit(run_guarded(config))


def main(argv: list[str] | None = None) -> None:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["evaluate"]:
        from .evaluate import main as evaluate

        sys.exit(evaluate(argv[1:]))
    if argv[:1] == ["health"]:
        from .heartbeat import main as health

        sys.exit(health(argv[1:]))
    logging.basicConfig(
        level=logging.INFO, format="%(asctime)s %(levelname)s %(name)s: %(message)s"
    )
    config, processes, check = parse_args(argv)
    if check:
        sys.exit(check_config(config))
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
        sys.exit(run_guarded(config))
    # SIGINT from a terminal reaches the whole process group; SIGTERM to the parent is
    # forwarded, so each child drops its partial episode and flushes its acks. The handler
    # is in place before the first child starts, so a signal during start-up leaves none.
    ctx = mp.get_context("spawn")
    children: list[mp.process.BaseProcess] = []
    stopping = threading.Event()

    def forward(sig, _frame):
        stopping.set()
        for c in children:
            if c.is_alive():
                os.kill(c.pid, signal.SIGTERM)

    signal.signal(signal.SIGTERM, forward)
    signal.signal(signal.SIGINT, forward)
    for i in range(processes):
        if stopping.is_set():
            break
        child_config = dataclasses.replace(
            config,
            seed=stream_seed(config.seed, i),
            actor_id=f"{config.actor_id}-{i}",
            heartbeat=f"{config.heartbeat}.{i}" if config.heartbeat else None,
        )
        proc = ctx.Process(target=_child, args=(child_config,), name=f"ker-actor-{i}")
        proc.start()
        children.append(proc)
        if stopping.is_set() and proc.pid is not None:
            # The signal came while this child was starting, before forward could see it.
            os.kill(proc.pid, signal.SIGTERM)
    for c in children:
        c.join()
    codes = (
        c.exitcode if c.exitcode is not None and c.exitcode >= 0 else ExitCode.FAILED
        for c in children
    )
    sys.exit(max(codes, default=ExitCode.OK))


if __name__ == "__main__":
    main()
