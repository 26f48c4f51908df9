"""KER and GER for reference_her.py, written again from docs/DESIGN.md §3–§4 with numpy alone
(no part of this project), so that check_reference_ker.py and its test can hold the replay
server's copies against it in the actors' venv."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from gymnasium_robotics.utils import rotations


@dataclass(frozen=True)
class Symmetry:
    """Where KER's planes stand (docs/DESIGN.md §3, from the authors' code): through the pivot,
    at angles up to theta_max from the table's mirror plane y = 0.75; and GER's mode."""

    pivot: tuple[float, float, float]
    theta_max: float
    planar_ger: bool  # Slide: offsets in the table's plane, goals clipped to it


SYMMETRIES = {
    "FetchPush-v4": Symmetry((0.695, 0.75, 0.0), 0.1443, False),
    "FetchPickAndPlace-v4": Symmetry((0.695, 0.75, 0.0), 0.1443, False),
    "FetchSlide-v4": Symmetry((0.34, 0.75, 0.0), 0.0697, True),
}
# Slide's GER goals stay on its table (docs/DESIGN.md §4).
SLIDE_GOAL_LOW, SLIDE_GOAL_HIGH = np.array([0.695, 0.3]), np.array([1.945, 1.2])
# The object tasks' observation (docs/DESIGN.md §2): points, free vectors, the angular velocity
# (a pseudovector), the object's Euler angles, and the fingers' positions and velocities.
POINTS, VECTORS = (
    (slice(0, 3), slice(3, 6)),
    (slice(6, 9), slice(14, 17), slice(20, 23)),
)
VELR, ROT, FINGERS = slice(17, 20), slice(11, 14), (slice(9, 11), slice(23, 25))
MIRROR_Y = np.diag([1.0, -1.0, 1.0])


def plane(theta: float) -> np.ndarray:
    """The reflection through the vertical plane at theta to the x axis: Rz(2θ)·M."""
    c, s = np.cos(2 * theta), np.sin(2 * theta)
    return np.array([[c, s, 0.0], [s, -c, 0.0], [0.0, 0.0, 1.0]])


def transform(ep: dict[str, np.ndarray], m: np.ndarray, pivot: np.ndarray) -> dict[str, np.ndarray]:
    """The episode moved by the isometry p -> m·(p - pivot) + pivot (m a reflection or a
    rotation about the vertical axis)."""
    mirror = np.linalg.det(m) < 0
    point = lambda p: (p - pivot) @ m.T + pivot  # noqa: E731
    o = ep["o"].astype(np.float64)
    out = o.copy()
    for sl in POINTS:
        out[:, sl] = point(o[:, sl])
    for sl in VECTORS:
        out[:, sl] = o[:, sl] @ m.T
    out[:, VELR] = (-1.0 if mirror else 1.0) * o[:, VELR] @ m.T
    r = m @ rotations.euler2mat(o[:, ROT])  # R' = m·R, and ·M again for a mirror: a proper rotation
    out[:, ROT] = rotations.mat2euler(r @ MIRROR_Y if mirror else r)
    if mirror:  # the left finger's image is the right one
        for sl in FINGERS:
            out[:, sl] = o[:, sl][:, ::-1]
    u = ep["u"].copy()
    u[:, :3] = u[:, :3] @ m.T
    return {
        "o": out.astype(np.float32),
        "ag": point(ep["ag"]).astype(np.float32),
        "g": point(ep["g"]).astype(np.float32),
        "u": u.astype(np.float32),
    }


def kaleidoscope(
    ep: dict[str, np.ndarray], sym: Symmetry, rng: np.random.Generator, reflections: int
) -> list[dict[str, np.ndarray]]:
    """The authors' set: the real episode, `reflections` reflections at θ ~ U(0, θmax), and
    the table's mirror (θ = 0) of each of those."""
    pivot = np.array(sym.pivot)
    first = [ep] + [
        transform(ep, plane(rng.uniform(0, sym.theta_max)), pivot) for _ in range(reflections)
    ]
    return first + [transform(e, plane(0.0), pivot) for e in first]


def ger(
    b: dict[str, np.ndarray],
    copies: int,
    radius: float,
    sym: Symmetry,
    rng: np.random.Generator,
    reward,
) -> dict[str, np.ndarray]:
    """The batch and `copies` more of it whose goals move by offsets uniform in the ball
    (Slide: the same draw with z = 0, goals clipped to the table); rewards recomputed."""
    n = len(b["g"])
    out = {k: np.concatenate([v] * (1 + copies)) for k, v in b.items()}
    d = rng.normal(size=(copies * n, 3))
    # r = radius·U^(1/3) over a uniform direction: uniform in the ball (docs/DESIGN.md §4).
    d *= (radius * rng.uniform(size=copies * n) ** (1 / 3) / np.linalg.norm(d, axis=1))[:, None]
    if sym.planar_ger:
        d[:, 2] = 0.0
    g = out["g"][n:] + d
    if sym.planar_ger:
        g[:, :2] = np.clip(g[:, :2], SLIDE_GOAL_LOW, SLIDE_GOAL_HIGH)
    out["g"][n:] = g
    out["r"] = reward(out["ag2"], out["g"]).astype(np.float32)
    return out
