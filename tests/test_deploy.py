"""Deployment: the Kubernetes base and its GPU overlay render and pass the Kubernetes schema;
the compose file, with images built here, runs the whole system, its Prometheus scrapes
both servers, it scales its actors (gRPC ones, then a shared-memory one in another
container), keeps the replay store across a restart of its container, and `down` leaves
nothing behind. The compose test needs a Docker
engine and skips, saying so, when none answers."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import grpc
import pytest
import yaml
from ker_actor.wire import policy_pb2, policy_pb2_grpc, replay_pb2, replay_pb2_grpc
from support import (
    build_images,
    certificates,
    docker_answers,
    free_port,
    prometheus_targets,
    wait_for,
)

ROOT = Path(__file__).resolve().parents[1]
COMPOSE = ROOT / "deploy" / "compose.yaml"
K8S = ROOT / "deploy" / "k8s"
VENV_BIN = Path(sys.executable).parent


def kubectl() -> str:
    """kubectl from PATH; as root, Debian's kubernetes-client is installed when it is missing."""
    found = shutil.which("kubectl")
    if found is None and os.geteuid() == 0:
        install = [
            "apt-get",
            "install",
            "-y",
            "--no-install-recommends",
            "kubernetes-client",
        ]
        if subprocess.run(install, capture_output=True, timeout=600).returncode != 0:
            subprocess.run(["apt-get", "update"], check=True, capture_output=True, timeout=600)
            subprocess.run(install, check=True, capture_output=True, timeout=600)
        found = shutil.which("kubectl")
    if found is None:
        pytest.skip("no kubectl on PATH and not root to install Debian's kubernetes-client")
    return found


@pytest.mark.parametrize("kustomization", ["base", "overlays/gpu", "overlays/tls"])
def test_k8s_renders_and_validates(kustomization, tmp_path):
    r = subprocess.run(
        [kubectl(), "kustomize", str(K8S / kustomization)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 0, r.stderr
    rendered = tmp_path / "rendered.yaml"
    rendered.write_text(r.stdout)
    docs = {(d["kind"], d["metadata"]["name"]): d for d in yaml.safe_load_all(r.stdout)}
    kinds = {k for k, _ in docs}
    assert {
        "StatefulSet",
        "Deployment",
        "Service",
        "ConfigMap",
        "PersistentVolumeClaim",
    } <= kinds, kinds
    v = subprocess.run(
        [str(VENV_BIN / "kubernetes-validate"), "--strict", "--quiet", str(rendered)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert v.returncode == 0 and "ERROR" not in v.stdout, v.stdout + v.stderr

    def container(kind: str, name: str) -> dict:
        return docs[(kind, name)]["spec"]["template"]["spec"]["containers"][0]

    # The replay server keeps its checkpoints on its volume; replay and learner are probed
    # through gRPC health.
    assert (
        docs[("StatefulSet", "ker-replay")]["spec"]["volumeClaimTemplates"][0]["metadata"]["name"]
        == "data"
    )
    replay_c = container("StatefulSet", "ker-replay")
    mount = next(m["mountPath"] for m in replay_c["volumeMounts"] if m["name"] == "data")
    assert f"--data-dir={mount}" in replay_c["args"]
    for kind, name, port in [
        ("StatefulSet", "ker-replay", 50051),
        ("Deployment", "ker-learner", 50052),
    ]:
        c = container(kind, name)
        for probe in (c["readinessProbe"], c["livenessProbe"]):
            if kustomization == "overlays/tls":
                # gRPC probes cannot speak TLS: `replay health` with the CA instead.
                assert "grpc" not in probe, probe
                assert probe["exec"]["command"][:2] == ["replay", "health"]
                assert f"--addr=https://localhost:{port}" in probe["exec"]["command"]
                assert any(a.startswith("--tls-ca=") for a in probe["exec"]["command"])
            else:
                assert probe["grpc"]["port"] == port
    # Each actor is probed through the heartbeat file its own arguments name, on a
    # writable folder (the root filesystem is read-only).
    for name in ("ker-actor", "ker-eval-actor"):
        c = container("Deployment", name)
        beat = next(a for a in c["args"] if a.startswith("--heartbeat="))
        command = c["livenessProbe"]["exec"]["command"]
        assert command[-3:-1] == ["health", beat], command
        path = beat.split("=", 1)[1]
        assert any(path.startswith(m["mountPath"] + "/") for m in c["volumeMounts"]), c
    # Every $(VAR) in an argument is a key of the generated ConfigMap the pod reads.
    config = next(d for (k, _), d in docs.items() if k == "ConfigMap")
    for kind, name in docs:
        if kind in ("StatefulSet", "Deployment"):
            c = container(kind, name)
            assert c["envFrom"][0]["configMapRef"]["name"] == config["metadata"]["name"]
            for arg in c["args"]:
                if "$(" in arg:
                    key = arg.split("$(", 1)[1].split(")", 1)[0]
                    assert key in config["data"], f"{name}: {arg} names no ConfigMap key"
    # Every container's command passes its own binary's --check-config, which parses the
    # flags and reads the files as a start would (a learner on 0.0.0.0 without TLS, a
    # token or --insecure-remote is refused there: the GPU overlay's patch once dropped it).
    # Files under a mounted Secret are stood in for by this test's certificates and token.
    # deploy/tls-files.sh's folder holds every file the Secret does (ca.pem, server.pem,
    # server.key, token).
    secrets = certificates(tmp_path)[0].parent
    for kind, name in docs:
        if kind in ("StatefulSet", "Deployment"):
            c = container(kind, name)
            pod = docs[(kind, name)]["spec"]["template"]["spec"]
            mounts = {
                m["mountPath"]: m["name"]
                for m in c.get("volumeMounts", [])
                if any(v["name"] == m["name"] and "secret" in v for v in pod.get("volumes", []))
            }
            argv = check_config_argv(c, config["data"], kustomization)
            for i, arg in enumerate(argv):
                for path in mounts:
                    if f"={path}/" in arg:
                        argv[i] = arg.replace(f"={path}/", f"={secrets}/")
            assert not any("/run/secrets/" in a for a in argv), f"{name}: a file no Secret mounts"
            check = subprocess.run(
                argv,
                capture_output=True,
                text=True,
                timeout=120,
                cwd=tmp_path,
                env={k: v for k, v in os.environ.items() if not k.startswith(ENV_PREFIXES)},
            )
            assert check.returncode == 0, f"{name} would not start: {check.stderr[:2000]}"
            assert "the configuration would start" in check.stdout, check.stdout
    learner = container("Deployment", "ker-learner")
    if kustomization == "overlays/gpu":
        assert (
            "--device=cuda" in learner["args"]
            and learner["resources"]["limits"]["nvidia.com/gpu"] == 1
        )
    else:
        assert "nvidia.com/gpu" not in learner["resources"].get("limits", {})


@pytest.mark.parametrize(
    "argv, names",
    [
        (["learner", "--listen=0.0.0.0:50052"], "--insecure-remote"),
        (["learner", "--log-interval-s=-1"], "--log-interval-s"),
        (["learner", "--set", "gamma=x"], "--set"),
        (["replay", "serve", "--tasks=/nonexistent.toml"], "/nonexistent.toml"),
        (["replay", "serve", "--listen=0.0.0.0:50051"], "--insecure-remote"),
        (["replay", "serve", "--ger-radius=-1"], "--ger-radius"),
        (["ker-actor", "--token-file=/nonexistent-token"], "/nonexistent-token"),
        (["ker-actor", "--env=NoSuchEnv-v0"], "NoSuchEnv-v0"),
    ],
)
def test_check_config_refuses_what_a_start_would(argv, names, tmp_path):
    binary = (
        VENV_BIN / "ker-actor" if argv[0] == "ker-actor" else ROOT / "target" / "release" / argv[0]
    )
    r = subprocess.run(
        [str(binary), *argv[1:], "--check-config"],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=tmp_path,
        env={k: v for k, v in os.environ.items() if not k.startswith(ENV_PREFIXES)},
    )
    assert r.returncode != 0 and names in r.stderr, r.stdout + r.stderr
    assert "would start" not in r.stdout
    assert not list(tmp_path.iterdir()), "--check-config wrote files"


# Environment variables the binaries read as flags: the host's must not stand in for the pod's.
ENV_PREFIXES = ("KER_", "REPLAY_", "LEARNER_")


def check_config_argv(container: dict, config: dict[str, str], kustomization: str) -> list[str]:
    """The container's command, $(VAR)s expanded from the ConfigMap as Kubernetes does, run
    through this checkout's binary of its image with --check-config."""
    args = [re.sub(r"\$\((\w+)\)", lambda m: config[m.group(1)], a) for a in container["args"]]
    if container["image"].startswith("ker-actor"):
        return [str(VENV_BIN / "ker-actor"), *args, "--check-config"]
    assert container["image"].startswith("ker-server"), container["image"]
    if kustomization == "overlays/gpu":
        # This checkout's learner is the CPU build (a CUDA build needs a download): every
        # other flag of the GPU learner is checked.
        args = ["--device=flex" if a == "--device=cuda" else a for a in args]
    return [str(ROOT / "target" / "release" / args[0]), *args[1:], "--check-config"]


def training_actors(stub) -> set[str]:
    stats = stub.Stats(replay_pb2.StatsRequest(), timeout=5)
    return {a.actor_id for t in stats.tables for a in t.actors if a.episodes > 0}


@pytest.mark.skipif(docker_answers() is not None, reason=str(docker_answers()))
def test_compose_runs_scales_and_leaves_nothing():
    project = f"kertest{os.getpid()}"
    replay_port, learner_port, prometheus_port = free_port(), free_port(), free_port()
    env = dict(
        os.environ,
        KER_ENV="FetchReach-v4",
        KER_REPLAY_PORT=str(replay_port),
        KER_LEARNER_PORT=str(learner_port),
        KER_PROMETHEUS_PORT=str(prometheus_port),
        KER_TAG="test",
    )
    build_images(env)
    compose = ["docker-compose", "-f", str(COMPOSE), "-p", project, "--profile", "shm"]

    def run(*args: str) -> subprocess.CompletedProcess:
        return subprocess.run(
            compose + list(args), env=env, capture_output=True, text=True, timeout=300
        )

    try:
        up = run("up", "-d", "--scale", "actor=2", "--scale", "actor-shm=0")
        assert up.returncode == 0, up.stderr
        replay = replay_pb2_grpc.ReplayServiceStub(
            grpc.insecure_channel(f"127.0.0.1:{replay_port}")
        )
        learner = policy_pb2_grpc.PolicyServiceStub(
            grpc.insecure_channel(f"127.0.0.1:{learner_port}")
        )
        two = wait_for(
            "episodes from 2 training actors",
            lambda: len(training_actors(replay)) >= 2 and training_actors(replay),
            300,
            interval_s=2,
        )
        assert len(two) == 2, two
        wait_for(
            "learner updates",
            lambda: learner.GetPolicy(policy_pb2.PolicyRequest(), timeout=5).updates > 0,
            300,
            interval_s=2,
        )
        # Prometheus scrapes both servers' /metrics over the compose network.
        targets = wait_for(
            "Prometheus reporting both targets up",
            lambda: (
                prometheus_targets(prometheus_port) == {"replay": "up", "learner": "up"}
                and prometheus_targets(prometheus_port)
            ),
            120,
            interval_s=2,
        )
        assert targets == {"replay": "up", "learner": "up"}, targets

        up = run("up", "-d", "--scale", "actor=3", "--scale", "actor-shm=0", "--no-recreate")
        assert up.returncode == 0, up.stderr
        three = wait_for(
            "a third actor",
            lambda: len(training_actors(replay)) >= 3 and training_actors(replay),
            300,
            interval_s=2,
        )
        assert two < three and len(three) == 3, (two, three)
        assert replay.Stats(replay_pb2.StatsRequest(), timeout=5).shm.episodes == 0

        # The shm profile's actor reaches the replay server through shared memory across containers.
        up = run("up", "-d", "--scale", "actor=3", "--scale", "actor-shm=1", "--no-recreate")
        assert up.returncode == 0, up.stderr
        wait_for(
            "episodes over shared memory",
            lambda: replay.Stats(replay_pb2.StatsRequest(), timeout=5).shm.episodes > 0,
            300,
            interval_s=2,
        )
        four = wait_for(
            "the shm actor in the stats",
            lambda: len(training_actors(replay)) >= 4 and training_actors(replay),
            300,
            interval_s=2,
        )
        assert three < four, (three, four)

        # The replay store outlives its container: checkpointed to its volume on stop,
        # restored on start.
        held = replay.Stats(replay_pb2.StatsRequest(), timeout=5).tables[0].real_episodes
        assert run("stop", "replay").returncode == 0
        assert "replay checkpoint written" in run("logs", "replay").stdout
        assert run("start", "replay").returncode == 0
        restored = wait_for(
            "the restored store",
            lambda: "store restored" in run("logs", "replay").stdout,
            120,
            interval_s=2,
        )
        assert restored
        back = wait_for(
            "stats after the restart",
            lambda: replay.Stats(replay_pb2.StatsRequest(), timeout=5).tables,
            120,
            interval_s=2,
        )
        assert back[0].real_episodes >= min(held, 1), (held, back[0].real_episodes)
    except AssertionError:
        print(run("logs", "--tail", "30").stdout[-6000:])
        raise
    finally:
        down = run("down", "--volumes", "--remove-orphans")
    assert down.returncode == 0, down.stderr
    label = f"label=com.docker.compose.project={project}"
    for what in (["ps", "-a"], ["network", "ls"], ["volume", "ls"]):
        left = subprocess.run(
            ["docker", *what, "-q", "--filter", label], capture_output=True, text=True
        ).stdout.split()
        assert left == [], f"docker {' '.join(what)} still lists {left}"
    # The containers' programs, as the host sees them, are gone too.
    for cmd in ("--listen=0.0.0.0:5005", "/opt/ker/bin/python -m ker_actor"):
        left = subprocess.run(["pgrep", "-af", cmd], capture_output=True, text=True).stdout
        assert left == "", f"processes left: {left}"
