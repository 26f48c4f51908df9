"""One episode as numpy arrays, and its wire form (``replay_pb2.Episode``); needs neither
gymnasium nor MuJoCo."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .wire import f32, from_f32, replay_pb2


@dataclass
class EpisodeArrays:
    """An episode of T steps: the arrays the replay server stores (float32, row-major)."""

    observations: np.ndarray  # (T+1, obs_dim)
    achieved_goals: np.ndarray  # (T+1, goal_dim)
    desired_goal: np.ndarray  # (goal_dim,)
    actions: np.ndarray  # (T, action_dim)
    successes: np.ndarray  # (T,) bool

    @property
    def steps(self) -> int:
        return len(self.actions)


def to_proto(
    env_id: str, ep: EpisodeArrays, actor_id: str, policy_version: int, eval: bool
) -> replay_pb2.Episode:
    return replay_pb2.Episode(
        env_id=env_id,
        observations=f32(ep.observations),
        achieved_goals=f32(ep.achieved_goals),
        desired_goal=f32(ep.desired_goal),
        actions=f32(ep.actions),
        successes=ep.successes.tolist(),
        actor_id=actor_id,
        policy_version=policy_version,
        eval=eval,
    )


def from_proto(ep: replay_pb2.Episode) -> EpisodeArrays:
    """The arrays of a wire episode, shaped by its step count (read-only views of its bytes).
    The dims follow from the lengths: T = len(successes), goal_dim = len(desired_goal)."""
    steps = len(ep.successes)
    if steps == 0:
        raise ValueError("successes: the episode has no steps")
    goal = from_f32(ep.desired_goal)
    return EpisodeArrays(
        observations=from_f32(ep.observations).reshape(steps + 1, -1),
        achieved_goals=from_f32(ep.achieved_goals).reshape(steps + 1, len(goal)),
        desired_goal=goal,
        actions=from_f32(ep.actions).reshape(steps, -1),
        successes=np.array(ep.successes, dtype=bool),
    )
