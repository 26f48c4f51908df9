"""The replay server's KER copies against a second implementation of docs/DESIGN.md §3, the one
learner/bench/reference_her.py trains with (learner/bench/reference_augment.py): every copy
of scripted episodes on each object task is the reference's transform of its real episode,
to float32 rounding."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "learner" / "bench"))
import check_reference_ker as check  # noqa: E402
import ker_validity as kv  # noqa: E402
from reference_augment import FINGERS  # noqa: E402


@pytest.mark.parametrize("env_id", sorted(check.SYMMETRIES))
def test_server_copies_are_the_reference_transforms(replay_server, env_id):
    server = replay_server("--seed", "11")
    kv.send_scripted(server.address, env_id, 2, seed=5)
    stored = kv.read_stored(server.address, env_id, 2, newest=False)
    worst = check.differences(env_id, stored)
    assert {kind for kind, _ in worst} == {"reflection", "rotation"}
    assert {field for _, field in worst} == {"o", "ag", "g", "u"}
    assert max(worst.values()) <= check.TOLERANCE, worst


def test_a_mirror_that_keeps_the_fingers_unswapped_is_caught(replay_server):
    """The check sees a slip as small as one swapped pair: the fingers' velocities of a
    mirrored copy put back in their real order."""
    server = replay_server("--seed", "11")
    kv.send_scripted(server.address, "FetchPush-v4", 1, seed=5)
    stored = kv.read_stored(server.address, "FetchPush-v4", 1, newest=False)
    real = next(s for s in stored if s.transform == kv.replay_pb2.TRANSFORM_KIND_IDENTITY)
    copy = next(s for s in stored if s.transform == kv.replay_pb2.TRANSFORM_KIND_REFLECTION)
    velocities = FINGERS[1]
    o = check.arrays(copy)["o"].copy()
    o[:, velocities] = check.arrays(real)["o"][:, velocities]
    slipped = type(copy)()
    slipped.CopyFrom(copy)
    slipped.episode.observations = o.astype("<f4").tobytes()
    assert check.differences("FetchPush-v4", [real, slipped])[("reflection", "o")] > check.TOLERANCE
