"""Fetch-shaped synthetic episodes without MuJoCo, for transport tests and benchmarks (the
Python side of ``replay/src/synthetic.rs``): a 50-step FetchPush episode whose gripper and
object hover over the table's middle, so every KER copy stays on the table."""

from __future__ import annotations

import numpy as np

from .wire import f32, replay_pb2

# Gripper, object and the rest of FetchPush's 25-wide observation near the table's middle.
_OBS_CENTRE = np.array([1.3, 0.75, 0.5] * 8 + [0.0])


def push_episode(rng: np.random.Generator, actor_id: str, steps: int = 50) -> replay_pb2.Episode:
    return replay_pb2.Episode(
        env_id="FetchPush-v4",
        observations=f32(
            rng.uniform(-0.05, 0.05, (steps + 1) * 25) + np.tile(_OBS_CENTRE, steps + 1)
        ),
        achieved_goals=f32(np.tile([1.3, 0.75, 0.42], steps + 1)),
        desired_goal=f32([1.35, 0.8, 0.42]),
        actions=f32(rng.uniform(-1, 1, steps * 4)),
        successes=[False] * steps,
        actor_id=actor_id,
    )
