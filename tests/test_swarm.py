"""Docker swarm: deploy/swarm/stack.yaml on a single-node swarm, with TLS and the token as
swarm secrets made by deploy/swarm/secrets.sh. After deploy the replay server hears from N
actors and the learner updates; scaled to N+1 it hears from N+1; a rolling update of the
actors goes through while the learner keeps updating (an update that swarm pauses or rolls
back fails the test at once, with swarm's reason); the replay container killed with SIGKILL
is restarted by swarm with every episode the actors' own acks counted; and `docker stack rm`
plus the test's own removals (volumes, secrets) leave nothing with the stack's name. The
engine's swarm state is left as found: a swarm this test made is left, and a node label it
added is removed. Skips, saying why, without an engine or a swarm."""

from __future__ import annotations

import json
import os
import re
import subprocess

import grpc
import pytest
from ker_actor import ReplayClient, ReplayError
from ker_actor.access import Access
from ker_actor.wire import policy_pb2, policy_pb2_grpc
from support import ROOT, build_images, docker_answers, free_port, prometheus_targets, wait_for

STACK_FILE = ROOT / "deploy" / "swarm" / "stack.yaml"
LABEL = "ker.replay"
ACTORS = 1
# Replicas after `docker service scale`; each is a MuJoCo process on the test machine's cores.
SCALED = ACTORS + 1
NAMESPACE = "com.docker.stack.namespace"


def docker(*args: str, timeout: float = 300, check: bool = True) -> str:
    r = subprocess.run(["docker", *args], capture_output=True, text=True, timeout=timeout)
    if check and r.returncode != 0:
        raise AssertionError(f"docker {' '.join(args)}: {r.stderr.strip()[-2000:]}")
    return r.stdout.strip()


@pytest.fixture
def swarm():
    """A swarm manager to deploy on, this node labelled for the replay server; undone after."""
    why = docker_answers()
    if why:
        pytest.skip(why)
    state = docker("info", "--format", "{{.Swarm.LocalNodeState}}")
    networks = set(docker("network", "ls", "--format", "{{.Name}}").split())
    made = state == "inactive"
    if made:
        r = subprocess.run(
            ["docker", "swarm", "init", "--advertise-addr", "127.0.0.1"],
            capture_output=True,
            text=True,
            timeout=120,
        )
        if r.returncode != 0:
            pytest.skip(f"docker swarm init failed: {r.stderr.strip()[:300]}")
    elif state != "active":
        pytest.skip(f"this engine's swarm state is {state!r}, neither inactive nor active")
    node, labelled = None, False
    try:
        if docker("info", "--format", "{{.Swarm.ControlAvailable}}") != "true":
            pytest.skip("this engine is a swarm worker, not a manager")
        node = docker("info", "--format", "{{.Swarm.NodeID}}")
        labels = json.loads(docker("node", "inspect", node, "--format", "{{json .Spec.Labels}}"))
        labelled = LABEL not in labels
        if labelled:
            docker("node", "update", "--label-add", f"{LABEL}=true", node)
        yield node
    finally:
        if made:
            docker("swarm", "leave", "--force", check=False)
            # swarm init makes this bridge and leaving keeps it.
            if "docker_gwbridge" not in networks:
                docker("network", "rm", "docker_gwbridge", check=False)
        elif labelled:
            docker("node", "update", "--label-rm", LABEL, node, check=False)


def named(kind: str, stack: str) -> list[str]:
    """The stack's objects of one kind (service, network, volume, secret) left on the engine."""
    if kind == "secret":
        out = docker("secret", "ls", "--format", "{{.Name}}")
    else:
        out = docker(kind, "ls", "--format", "{{.Name}}")
    return [n for n in out.split() if n.startswith(stack)]


def training_actors(client: ReplayClient) -> set[str]:
    stats = client.stats()
    return {a["actor_id"] for t in stats["tables"] for a in t["actors"] if a["episodes"] > 0}


def acknowledged(stack: str) -> int:
    """Episodes the stopped actors said the replay server acknowledged ("done: N episodes,
    M acknowledged" at each actor's exit), over every task the service has had."""
    logs = subprocess.run(
        ["docker", "service", "logs", "--raw", f"{stack}_actor"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    return sum(int(m) for m in re.findall(r"(\d+) acknowledged", logs.stdout + logs.stderr))


def update_done(service: str) -> bool:
    """Whether the service's update has completed; an update swarm paused or rolled back
    fails the test at once, with swarm's reason and each task's error."""
    status = json.loads(docker("service", "inspect", service, "--format", "{{json .UpdateStatus}}"))
    state = (status or {}).get("State", "")
    if state in ("paused", "rollback_started", "rollback_paused", "rollback_completed"):
        tasks = docker(
            "service",
            "ps",
            "--no-trunc",
            "--format",
            "{{.Name}} {{.CurrentState}} {{.Error}}",
            service,
            check=False,
        )
        raise AssertionError(
            f"the update of {service} is {state}: {status.get('Message')}\n{tasks}"
        )
    return state == "completed"


def test_stack_deploys_scales_restarts_updates_and_leaves_nothing(swarm, tmp_path):
    stack = f"kerswarm{os.getpid()}"
    ports = {k: free_port() for k in ("replay", "learner", "prometheus")}
    env = dict(
        os.environ,
        KER_TAG="test",
        KER_ENV="FetchReach-v4",
        KER_SECRET_PREFIX=stack,
        KER_ACTORS=str(ACTORS),
        # The eval actor only needs to run: long pauses leave the cores to the rest.
        KER_EVAL_PAUSE_S="60",
        KER_REPLAY_PORT=str(ports["replay"]),
        KER_LEARNER_PORT=str(ports["learner"]),
        KER_PROMETHEUS_PORT=str(ports["prometheus"]),
    )
    build_images(env)
    secrets = tmp_path / "secrets"
    try:
        made = subprocess.run(
            [str(ROOT / "deploy" / "swarm" / "secrets.sh"), "--prefix", stack]
            + ["--out", str(secrets)],
            env=env,
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert made.returncode == 0, made.stderr
        token = (secrets / "token").read_text().strip()
        ca = secrets / "ca.pem"
        deploy = subprocess.run(
            ["docker", "stack", "deploy", "--detach=true", "-c", str(STACK_FILE), stack],
            env=env,
            capture_output=True,
            text=True,
            timeout=300,
        )
        assert deploy.returncode == 0, deploy.stderr
        client = ReplayClient(f"127.0.0.1:{ports['replay']}", token=token, tls_ca=ca)
        access = Access.of(token, ca)
        learner = policy_pb2_grpc.PolicyServiceStub(access.channel(f"127.0.0.1:{ports['learner']}"))

        def updates() -> int:
            reply = learner.GetPolicy(
                policy_pb2.PolicyRequest(), timeout=5, metadata=access.metadata
            )
            return reply.updates

        first = wait_for(
            f"episodes from {ACTORS} actors over TLS",
            lambda: len(training_actors(client)) >= ACTORS and training_actors(client),
            420,
            interval_s=3,
        )
        assert len(first) == ACTORS, first
        wait_for("learner updates", lambda: updates() > 0, 300, interval_s=3)

        # A client without the token is refused; so is one in plain text.
        with pytest.raises(ReplayError) as refused:
            ReplayClient(f"127.0.0.1:{ports['replay']}", tls_ca=ca).stats()
        assert refused.value.code == grpc.StatusCode.UNAUTHENTICATED
        with pytest.raises(ReplayError) as plain:
            ReplayClient(f"127.0.0.1:{ports['replay']}", token=token).stats()
        assert plain.value.code == grpc.StatusCode.UNAVAILABLE

        docker("service", "scale", "--detach", f"{stack}_actor={SCALED}", timeout=120)
        scaled = wait_for(
            f"{SCALED} actors",
            lambda: len(training_actors(client)) >= SCALED and training_actors(client),
            420,
            interval_s=3,
        )
        assert first < scaled and len(scaled) == SCALED, (first, scaled)

        # A rolling update (one task at a time, start-first) while the learner trains on.
        before = updates()
        service = f"{stack}_actor"
        docker("service", "update", "--detach", "--env-add", "KER_ROLLED=1", service)
        wait_for("the rolling update to complete", lambda: update_done(service), 600, interval_s=3)
        wait_for("learner updates after the update", lambda: updates() > before, 120)
        assert len(training_actors(client)) >= 2 * SCALED - 1, "the new tasks send too"

        # Every episode the actors were told was stored survives a SIGKILL of the replay
        # container: swarm starts a new one, which restores the volume's store.
        docker("service", "scale", f"{stack}_actor=0", f"{stack}_eval-actor=0", timeout=300)
        acked = acknowledged(stack)
        assert acked > 0
        of_replay = f"label=com.docker.swarm.service.name={stack}_replay"
        killed = docker("ps", "-q", "--filter", of_replay)
        assert killed, "no replay container"
        docker("kill", "--signal", "KILL", killed)

        def restored():
            ids = docker("ps", "-q", "--filter", of_replay)
            if not ids or ids == killed:
                return None
            tables = client.stats()["tables"]
            # A tuple, so that an empty store (0) still ends the wait.
            return (tables[0]["real_episodes"] if tables else 0,)

        (stored,) = wait_for("the restarted replay server", restored, 240, interval_s=3)
        assert stored >= acked, f"{stored} episodes restored, {acked} acknowledged"

        # Prometheus on the overlay scrapes both servers.
        up = {"replay": "up", "learner": "up"}
        wait_for(
            "Prometheus with both targets up",
            lambda: prometheus_targets(ports["prometheus"]) == up,
            120,
            interval_s=3,
        )
        client.close()
    except AssertionError:
        for service in ("replay", "learner", "actor"):
            logs = subprocess.run(
                ["docker", "service", "logs", "--tail", "20", f"{stack}_{service}"],
                capture_output=True,
                text=True,
            )
            print(f"--- {service}\n{logs.stdout[-3000:]}{logs.stderr[-3000:]}")
        raise
    finally:
        docker("stack", "rm", stack, check=False)
        # Task containers stop after `stack rm` returns; the volumes go once they are gone.
        # A timeout here must not hide the test's own error, nor skip the removals below:
        # what is left is then reported by the checks after this block.
        try:
            wait_for(
                "the stack's containers to stop",
                lambda: not docker("ps", "-aq", "--filter", f"label={NAMESPACE}={stack}"),
                180,
                interval_s=2,
            )
        except AssertionError as e:
            print(e)
        for volume in named("volume", stack):
            docker("volume", "rm", volume, check=False)
        subprocess.run(
            [str(ROOT / "deploy" / "swarm" / "secrets.sh"), "--rm", "--prefix", stack],
            capture_output=True,
            timeout=120,
        )
    for kind in ("service", "network", "volume", "secret"):
        assert wait_for(
            f"no {kind} left", lambda kind=kind: named(kind, stack) == [], 60, interval_s=2
        ), kind
