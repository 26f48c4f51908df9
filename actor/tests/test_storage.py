"""The replay server's storage, through the real binary and gRPC, as an operator meets it:
episodes acknowledged, damage between two starts, then every real episode read back and
compared byte for byte with what was sent. A start either serves exactly what was
acknowledged (falling back past a damaged checkpoint where it must) or refuses, naming the
file; SIGKILL inside a checkpoint's write and a full disk lose no acknowledged episode."""

from __future__ import annotations

import random
import shutil
import subprocess
import time
import uuid
from pathlib import Path

import grpc
import numpy as np
import pytest
from conftest import REPLAY_BIN, free_port
from ker_actor.wire import f32, replay_pb2, replay_pb2_grpc

ENV = "FetchPush-v4"
STEPS = 50
# Real episodes only, so a store of many fits the table and a checkpoint is their bytes.
NO_COPIES = ["--ker-trajectories", "1"]


def episodes(n: int, seed: int) -> list[replay_pb2.Episode]:
    """Distinct Fetch-shaped episodes that pass the server's checks."""
    rng = np.random.default_rng(seed)
    centre = np.tile([1.3, 0.75, 0.45, 1.3, 0.75, 0.42, 0, 0, 0] + [0.0] * 16, STEPS + 1)
    return [
        replay_pb2.Episode(
            env_id=ENV,
            observations=f32(centre + rng.uniform(-0.05, 0.05, (STEPS + 1) * 25)),
            achieved_goals=f32(np.tile([1.3, 0.75, 0.42], STEPS + 1) + rng.uniform(-0.01, 0.01)),
            desired_goal=f32([1.35, 0.8, 0.42] + rng.uniform(-0.05, 0.05, 3)),
            actions=f32(rng.uniform(-1, 1, STEPS * 4)),
            successes=[bool(b) for b in rng.integers(0, 2, STEPS)],
            actor_id="storage-test",
            sequence=i + 1,
        )
        for i in range(n)
    ]


def insert(address: str, eps: list[replay_pb2.Episode]) -> list[replay_pb2.InsertAck]:
    with grpc.insecure_channel(address) as channel:
        return list(replay_pb2_grpc.ReplayServiceStub(channel).Insert(iter(eps), timeout=60))


def acknowledged(address: str, eps: list[replay_pb2.Episode]) -> None:
    for ack in insert(address, eps):
        assert ack.error_code == 0, ack.error


def served(address: str) -> list[tuple]:
    """Every real episode the server holds, oldest first, as the fields an actor sent."""
    with grpc.insecure_channel(address) as channel:
        stub = replay_pb2_grpc.ReplayServiceStub(channel)
        stored = stub.ReadEpisodes(
            replay_pb2.ReadEpisodesRequest(env_id=ENV, real_only=True), timeout=60
        )
        return [data(s.episode) for s in stored]


def data(e: replay_pb2.Episode) -> tuple:
    return (e.observations, e.achieved_goals, e.desired_goal, e.actions, tuple(e.successes))


def refused_start(data_dir: Path) -> str:
    """Starts the server on `data_dir` expecting it to refuse; returns what it said."""
    r = subprocess.run(
        [
            str(REPLAY_BIN),
            "serve",
            "--listen",
            f"127.0.0.1:{free_port()}",
            "--data-dir",
            str(data_dir),
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode != 0, r.stderr[-2000:]
    return r.stdout + r.stderr


def checkpoints(data_dir: Path) -> list[Path]:
    return sorted(data_dir.glob("replay-*.ckpt"))


def log_segments(data_dir: Path) -> list[Path]:
    return sorted((data_dir / "wal").glob("wal-*.log"))


def flip(path: Path, fraction: float) -> None:
    b = bytearray(path.read_bytes())
    b[int(len(b) * fraction)] ^= 0x20
    path.write_bytes(bytes(b))


def cut(path: Path, keep: int) -> None:
    path.write_bytes(path.read_bytes()[:keep])


# What each damage between the two starts must lead to: "all" served, "all but the last",
# or a refusal naming the file the damage is in.
DAMAGE = {
    "kill -9 after the acks": (lambda d: None, "all"),
    "the log's last record cut short": (
        lambda d: cut(log_segments(d)[-1], log_segments(d)[-1].stat().st_size - 10),
        "all but the last",
    ),
    "one byte flipped in the middle of the log": (
        lambda d: flip(log_segments(d)[-1], 0.5),
        "refused: newest segment",
    ),
    "the newest checkpoint cut in half": (
        lambda d: cut(checkpoints(d)[-1], checkpoints(d)[-1].stat().st_size // 2),
        "all",
    ),
    "one byte flipped at 30 % of the newest checkpoint": (
        lambda d: flip(checkpoints(d)[-1], 0.3),
        "all",
    ),
    "one byte flipped at 70 % of the newest checkpoint": (
        lambda d: flip(checkpoints(d)[-1], 0.7),
        "all",
    ),
    "both checkpoints damaged": (
        lambda d: [flip(c, 0.5) for c in checkpoints(d)],
        "refused: both checkpoints",
    ),
}


@pytest.mark.parametrize("damage", list(DAMAGE))
def test_damage_between_two_starts_is_refused_or_served_exactly(replay_server, tmp_path, damage):
    data_dir = tmp_path / "store"
    args = (
        "--data-dir",
        str(data_dir),
        "--checkpoint-interval-s",
        "0",
        "--ker-workspace-check",
        "false",
    )
    sent = episodes(24, seed=1)
    first = replay_server(*args)
    acknowledged(first.address, sent[:8])
    assert first.stop() == 0
    second = replay_server(*args, port=first.port)
    acknowledged(second.address, sent[8:16])
    assert second.stop() == 0
    assert len(checkpoints(data_dir)) == 2
    third = replay_server(*args, port=first.port)
    acknowledged(third.address, sent[16:])
    third.kill()  # the last 8 only in the log

    how, expected = DAMAGE[damage]
    targets = {
        "newest segment": log_segments(data_dir)[-1:],
        "both checkpoints": checkpoints(data_dir),
    }
    how(data_dir)
    if expected.startswith("refused"):
        said = refused_start(data_dir)
        for path in targets[expected.removeprefix("refused: ")]:
            assert str(path) in said, said[-2000:]
        return
    again = replay_server(*args, port=first.port)
    want = [data(e) for e in sent]
    if expected == "all but the last":
        want = want[:-1]
    assert served(again.address) == want
    log = again.log_path.read_text()
    if "checkpoint" in damage:
        assert "a damaged replay checkpoint was passed over" in log, log[-3000:]
        assert list(data_dir.glob("replay-*.ckpt.damaged")), "set aside for a look"


def test_kills_inside_checkpoint_writes_lose_no_acknowledged_episode(replay_server, tmp_path):
    data_dir = tmp_path / "store"
    # Checkpoints back to back, so most moments are inside one's write.
    args = ("--data-dir", str(data_dir), "--checkpoint-interval-s", "0.05", *NO_COPIES)
    sent: list[replay_pb2.Episode] = []
    rng = random.Random(7)
    port = free_port()
    inside = 0
    for round_ in range(6):
        server = replay_server(*args, port=port)
        assert served(server.address) == [data(e) for e in sent], f"round {round_}"
        batch = episodes(400, seed=100 + round_)
        acknowledged(server.address, batch)
        sent += batch
        deadline = time.monotonic() + 10
        while not list(data_dir.glob("*.ckpt.tmp")) and time.monotonic() < deadline:
            time.sleep(0.001)
        time.sleep(rng.uniform(0, 0.02))
        inside += bool(list(data_dir.glob("*.ckpt.tmp")))
        server.kill()
    final = replay_server(*args, port=port)
    assert served(final.address) == [data(e) for e in sent]
    assert inside >= 2, f"only {inside} of 6 kills landed inside a checkpoint's write"


def test_a_full_disk_refuses_inserts_and_loses_no_acknowledged_episode(replay_server, tmp_path):
    mount = tmp_path / f"small-{uuid.uuid4().hex[:8]}"
    mount.mkdir()
    r = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", "size=1m", "tmpfs", str(mount)],
        capture_output=True,
        text=True,
    )
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here ({r.stderr.strip() or r.returncode}): needs root")
    try:
        data_dir = mount / "store"
        args = ("--data-dir", str(data_dir), "--checkpoint-interval-s", "0", *NO_COPIES)
        server = replay_server(*args)
        kept: list[replay_pb2.Episode] = []
        refusals: list[str] = []
        for e in episodes(200, seed=5):
            (ack,) = insert(server.address, [e])
            if ack.error_code == 0:
                kept.append(e)
            else:
                refusals.append(ack.error)
            if len(refusals) >= 3:
                break
        assert kept and refusals, "the disk never filled"
        assert all("not made durable" in m and "No space left on device" in m for m in refusals), (
            refusals
        )
        subprocess.run(["mount", "-o", "remount,size=64m", str(mount)], check=True)
        # Killed, so no checkpoint can keep what was stored but not made durable: exactly the
        # acknowledged episodes come back.
        server.kill()
        again = replay_server(*args, port=server.port)
        assert served(again.address) == [data(e) for e in kept]
        again.stop()
    finally:
        subprocess.run(["umount", "-l", str(mount)], check=False)
        shutil.rmtree(mount, ignore_errors=True)
