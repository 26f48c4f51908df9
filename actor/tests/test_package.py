"""ker-actor as a package: the repository's stubs are current against proto/, importing it
loads neither gymnasium nor MuJoCo, and the wheel that ``python -m build actor`` makes
installs into a fresh venv outside the repository and works there."""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
import textwrap
from importlib.metadata import version
from pathlib import Path

import pytest
from conftest import ROOT

ACTOR = ROOT / "actor"
# The repo venv's uv (scripts/setup-venv.sh installs it): it fills this test's venvs in
# parallel from its cache, where pip unpacks one wheel at a time.
UV = str(Path(sys.executable).parent / "uv")


def build_proto():
    spec = importlib.util.spec_from_file_location("build_proto", ACTOR / "build_proto.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_stubs_are_current_against_proto():
    from ker_actor import wire

    stubs = ACTOR / "ker_actor" / "_proto"
    assert Path(wire.replay_pb2.__file__).parent == stubs
    stamp = (stubs / "STAMP").read_text().strip()
    assert stamp == build_proto().digest(ROOT / "proto"), (
        "actor/ker_actor/_proto is stale against proto/: run scripts/setup-venv.sh "
        "(or `python actor/build_proto.py`)"
    )
    # The stubs import each other relatively: no top-level `ker` package.
    assert "ker" not in sys.modules and "ker.v1" not in sys.modules


def test_importing_the_package_loads_no_simulator():
    code = (
        "import sys, ker_actor; "
        "print(sorted(m for m in ('gymnasium', 'mujoco', 'gymnasium_robotics', 'iceoryx2') "
        "if m in sys.modules))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=60
    )
    assert out.stdout.strip() == "[]", out.stdout + out.stderr


def test_the_health_check_loads_neither_grpc_nor_numpy():
    # A container's health check runs every few seconds, on a node whose cores the actors
    # keep busy: it must start fast enough for its own timeout.
    code = (
        "import sys, ker_actor.cli, ker_actor.heartbeat; "
        "print(sorted(m for m in ('grpc', 'numpy', 'google.protobuf') if m in sys.modules))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=60
    )
    assert out.stdout.strip() == "[]", out.stdout + out.stderr


ROUND_TRIP = textwrap.dedent(
    """
    import sys
    from pathlib import Path

    import numpy as np
    import ker_actor
    from ker_actor import ReplayClient
    from ker_actor.synthetic import push_episode

    # The installed package, not the repository's, and no top-level stub package.
    assert Path(ker_actor.__file__).is_relative_to(sys.prefix), ker_actor.__file__
    assert "ker" not in sys.modules
    with ReplayClient(sys.argv[1]) as client:
        rng = np.random.default_rng(0)
        acks = client.insert_many([push_episode(rng, "fresh-venv") for _ in range(2)])
        assert all(a.ok for a in acks), acks
        batch = client.sample("FetchPush-v4", batch_size=8, seed=1)
        assert batch.obs.shape == (8, 25) and batch.goals.shape == (8 * batch.goal_copies, 3)
        t = client.stats()["tables"][0]
        print("round trip:", t["env_id"], t["inserted_real_episodes"], t["sampled_batches"])
    """
)


def run(*args, **kwargs) -> subprocess.CompletedProcess:
    r = subprocess.run(args, capture_output=True, text=True, **kwargs)
    assert r.returncode == 0, f"{args}:\n{r.stdout[-3000:]}\n{r.stderr[-3000:]}"
    return r


@pytest.mark.package_build
def test_the_wheel_installs_into_a_fresh_venv_and_works_outside_the_repo(replay_server, tmp_path):
    """Builds the sdist and the wheel from it (``python -m build``, whose isolated build
    envs uv fills with setuptools and grpcio-tools from PyPI, or its cache), installs the
    wheel with pip into a new venv under tmp_path, with only the run-time deps that --help
    and the client need (numpy, grpcio, protobuf: the repo venv's versions, from uv's cache),
    then from tmp_path runs ``ker-actor --help`` and a client round trip against a real
    server."""
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    dist = tmp_path / "dist"
    build = [sys.executable, "-m", "build", "--installer", "uv", "--outdir", str(dist), str(ACTOR)]
    run(*build, env=env, timeout=300)
    (wheel,) = dist.glob("ker_actor-*.whl")
    assert len(list(dist.glob("ker_actor-*.tar.gz"))) == 1

    # A venv without pip of its own (faster to make). uv installs the deps (from its cache,
    # which setup-venv.sh filled); this venv's pip installs the wheel, as a user's would.
    venv = tmp_path / "venv"
    python = str(venv / "bin" / "python")
    run(sys.executable, "-m", "venv", "--without-pip", str(venv), timeout=120)
    deps = [f"{d}=={version(d)}" for d in ("numpy", "grpcio", "protobuf")]
    run(UV, "pip", "install", "--quiet", "--python", python, *deps, env=env, timeout=300)
    pip = [sys.executable, "-m", "pip", "--python", python, "install", "--quiet"]
    run(*pip, "--disable-pip-version-check", "--no-deps", str(wheel), env=env, timeout=120)

    out = tmp_path / "elsewhere"
    out.mkdir()
    r = run(str(venv / "bin" / "ker-actor"), "--help", cwd=out, env=env, timeout=60)
    assert r.stdout.startswith("usage: ker-actor")
    server = replay_server()
    r = run(
        str(venv / "bin" / "python"), "-c", ROUND_TRIP, server.address, cwd=out, env=env, timeout=60
    )
    assert "round trip: FetchPush-v4 2 1" in r.stdout
