"""Checks that reference_her.py's KER (reference_augment.py) makes the replay server's
copies: scripted episodes go through a replay server of our own (KER on, its defaults;
ker_validity.py's collection), and every stored copy is made again by the reference from its
real episode, its transform and its angle. Prints the largest difference per copy kind and
field; exits 1 when one exceeds float32 rounding. actor/tests/test_reference_ker.py runs the
same check.

    cargo build --release --workspace --all-targets
    .venv/bin/python learner/bench/check_reference_ker.py [--env FetchSlide-v4] [--episodes 4]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path[:0] = [
    str(ROOT / "actor"),
    str(ROOT / "actor" / "bench"),
    str(Path(__file__).parent),
]

from ker_actor.wire import from_f32, replay_pb2  # noqa: E402
from ker_validity import TRANSFORMS, collect  # noqa: E402
from reference_augment import SYMMETRIES, plane, transform  # noqa: E402

# Both sides store float32; the Euler angles go through a matrix and back.
TOLERANCE = 1e-4


def arrays(stored: replay_pb2.StoredEpisode) -> dict[str, np.ndarray]:
    """A stored trajectory in reference_her.py's episode layout (g once per step)."""
    ep = stored.episode
    ag = from_f32(ep.achieved_goals).reshape(-1, 3)
    steps = len(ag) - 1
    return {
        "o": from_f32(ep.observations).reshape(len(ag), -1),
        "ag": ag,
        "g": np.tile(from_f32(ep.desired_goal), (steps, 1)),
        "u": from_f32(ep.actions).reshape(steps, -1),
    }


def matrix(stored: replay_pb2.StoredEpisode) -> np.ndarray:
    """The linear part of a stored copy's transform: a reflection's plane or a rotation."""
    if stored.transform == replay_pb2.TRANSFORM_KIND_REFLECTION:
        return plane(stored.angle)
    c, s = np.cos(stored.angle), np.sin(stored.angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def differences(
    env_id: str, stored: list[replay_pb2.StoredEpisode]
) -> dict[tuple[str, str], float]:
    """The largest difference between the server's copies and the reference's, per copy kind
    and field."""
    real = {s.source_id: s for s in stored if s.transform == replay_pb2.TRANSFORM_KIND_IDENTITY}
    pivot = np.array(SYMMETRIES[env_id].pivot)
    worst: dict[tuple[str, str], float] = {}
    for copy in stored:
        if copy.transform == replay_pb2.TRANSFORM_KIND_IDENTITY:
            continue
        ours = transform(arrays(real[copy.source_id]), matrix(copy), pivot)
        for field, theirs in arrays(copy).items():
            key = (TRANSFORMS[copy.transform], field)
            worst[key] = max(worst.get(key, 0.0), float(np.max(np.abs(ours[field] - theirs))))
    return worst


def main() -> int:
    p = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument(
        "--env",
        default="FetchSlide-v4",
        choices=sorted(SYMMETRIES),
        help="Fetch env id (default FetchSlide-v4)",
    )
    p.add_argument("--episodes", type=int, default=4, help="real episodes to send (default 4)")
    p.add_argument("--seed", type=int, default=0, help="seed of the scripted episodes (default 0)")
    a = p.parse_args()
    stored = collect(a.env, a.episodes, a.seed)
    worst = differences(a.env, stored)
    copies = sum(s.transform != replay_pb2.TRANSFORM_KIND_IDENTITY for s in stored)
    print(f"{a.env}: {len(stored) - copies} real episodes, {copies} copies\n")
    print("| copies | field | largest difference |\n| --- | --- | --- |")
    for (kind, field), diff in sorted(worst.items()):
        print(f"| {kind} | {field} | {diff:.2e} |")
    return 0 if max(worst.values()) <= TOLERANCE else 1


if __name__ == "__main__":
    sys.exit(main())
