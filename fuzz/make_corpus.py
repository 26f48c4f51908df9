"""Writes the fuzzers' seed inputs into fuzz/corpus/<target>/ (run with the actors' venv:
`.venv/bin/python fuzz/make_corpus.py`): well-formed messages for every task plus a few
known-bad ones, so libFuzzer starts from the shapes the server accepts instead of
searching for them. The corpus the fuzzers grow from these is kept in the repo."""

from __future__ import annotations

import struct
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "actor"))
from ker_actor.wire import f32, from_f32, policy_pb2, replay_pb2  # noqa: E402

CORPUS = Path(__file__).resolve().parent / "corpus"
# (env id, observation width); goals are 3 wide and actions 4 for every Fetch task.
TASKS = [
    ("FetchPush-v4", 25),
    ("FetchReach-v4", 10),
    ("FetchSlide-v4", 25),
    ("FetchPickAndPlace-v4", 25),
]


def episode(
    env_id: str, obs_dim: int, steps: int, rng: np.random.Generator, **fields
) -> replay_pb2.Episode:
    centre = np.array([1.3, 0.75, 0.45] * (obs_dim // 3) + [0.0] * (obs_dim % 3))
    return replay_pb2.Episode(
        env_id=env_id,
        observations=f32(
            rng.uniform(-0.05, 0.05, (steps + 1) * obs_dim) + np.tile(centre, steps + 1)
        ),
        achieved_goals=f32(np.tile([1.3, 0.75, 0.42], steps + 1)),
        desired_goal=f32([1.35, 0.8, 0.42]),
        actions=f32(rng.uniform(-1, 1, steps * 4)),
        successes=[bool(i % 3 == 0) for i in range(steps)],
        actor_id="seed",
        sequence=1,
        **fields,
    )


def episodes() -> list[replay_pb2.Episode]:
    rng = np.random.default_rng(0)
    good = [episode(env, dim, steps, rng) for env, dim in TASKS for steps in (1, 5)]
    nan = episode("FetchPush-v4", 25, 3, rng)
    obs = from_f32(nan.observations).copy()
    obs[4] = np.nan
    nan.observations = f32(obs)
    short = episode("FetchPush-v4", 25, 3, rng)
    short.actions = short.actions[:-4]
    return good + [episode("FetchReach-v4", 10, 4, rng, eval=True), nan, short]


def write(target: str, name: str, data: bytes) -> None:
    folder = CORPUS / target
    folder.mkdir(parents=True, exist_ok=True)
    (folder / f"seed-{name}").write_bytes(data)


def crc32c(data: bytes) -> int:
    """CRC-32C (Castagnoli), as replay/src/record_file.rs checks its frames with."""
    crc = 0xFFFFFFFF
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = (crc >> 1) ^ (0x82F63B78 if crc & 1 else 0)
    return crc ^ 0xFFFFFFFF


def frame(body: bytes) -> bytes:
    """One record as replay/src/record_file.rs frames it."""
    head = struct.pack("<II", len(body), crc32c(body))
    return head + struct.pack("<I", crc32c(head)) + body


def wal_segment(records: list[replay_pb2.WalRecord]) -> bytes:
    return (
        b"KERWAL\0\0"
        + struct.pack("<I", 2)
        + b"".join(frame(r.SerializeToString()) for r in records)
    )


def varint(n: int) -> bytes:
    out = b""
    while True:
        byte, n = n & 0x7F, n >> 7
        out += bytes([byte | (0x80 if n else 0)])
        if not n:
            return out


def checkpoint_records(eps: list[replay_pb2.Episode]) -> bytes:
    """A table with its parts' records, a real episode and two copies as transforms, each
    behind a varint length: the fuzz target frames and closes them."""
    records = [
        replay_pb2.CheckpointRecord(table=replay_pb2.CheckpointTable(env_id="FetchPush-v4")),
        replay_pb2.CheckpointRecord(
            rate_limiter=replay_pb2.RateLimiterCheckpoint(
                inserted_transitions=6, sampled_transitions=2
            )
        ),
        replay_pb2.CheckpointRecord(
            stats=replay_pb2.TableStatsCheckpoint(inserted_episodes=1, sampled_batches=3)
        ),
    ]
    records += [
        replay_pb2.CheckpointRecord(
            episode=replay_pb2.StoredEpisode(
                id=i + 1,
                source_id=1,
                transform=t,
                angle=0.3,
                episode=e if t == 0 else None,
            )
        )
        for i, (e, t) in enumerate(zip(eps, [0, 1, 2], strict=True))
    ]
    return b"".join(varint(len(b)) + b for b in (r.SerializeToString() for r in records))


def main() -> None:
    eps = episodes()
    for i, ep in enumerate(eps):
        body = ep.SerializeToString()
        write("episode", f"{i:02}", body)
        write(
            "shm_request",
            f"{i:02}",
            struct.pack("<IIQ", 1, len(body), ep.sequence) + body,
        )
    requests = [
        replay_pb2.SampleRequest(env_id="FetchPush-v4", batch_size=32, seed=5, timeout_ms=10),
        replay_pb2.SampleStreamRequest(
            request=replay_pb2.SampleRequest(env_id="FetchReach-v4", batch_size=8),
            count=2,
        ),
        replay_pb2.StatsRequest(),
        replay_pb2.ReadEpisodesRequest(env_id="FetchPush-v4", after_id=2, limit=3, real_only=True),
        policy_pb2.PolicyRequest(have_version=3),
    ]
    for i, r in enumerate(requests):
        write("requests", f"{i}", bytes([i]) + r.SerializeToString())
    push = [e for e in eps if e.env_id == "FetchPush-v4" and len(e.successes) == 5]
    copies = [
        replay_pb2.WalCopy(transform=1, angle=0.2),
        replay_pb2.WalCopy(transform=2, angle=-0.4),
    ]
    record = replay_pb2.WalRecord(
        episode_id=1,
        episode=push[0],
        copies=copies,
        sampled_transitions=4,
        inserted_transitions=5,
    )
    write("restore", "wal", b"\1" + wal_segment([record]))
    write("restore", "wal-record", b"\2" + record.SerializeToString())
    write("restore", "wal-older", b"\3" + wal_segment([record]))
    write("restore", "checkpoint-records", b"\4" + checkpoint_records(push * 3))
    print(f"seeds written under {CORPUS}")


if __name__ == "__main__":
    main()
