"""Steps M goal-conditioned envs together, one batched policy call per step, and cuts
their episodes into the arrays the replay server stores."""

from __future__ import annotations

from collections.abc import Callable

import gymnasium as gym
import gymnasium_robotics
import numpy as np

from .config import stream_seed
from .episode import EpisodeArrays

__all__ = ["EnvError", "EpisodeArrays", "Policy", "Rollout", "env_dims", "make_env"]

gym.register_envs(gymnasium_robotics)


class EnvError(ValueError):
    """The env id is unknown or the env is not goal-conditioned."""


def make_env(env_id: str, render_mode: str | None = None) -> gym.Env:
    try:
        env = gym.make(env_id, render_mode=render_mode)
    except gym.error.Error as e:
        fetch = ", ".join(f"Fetch{t}-v4" for t in ("Reach", "Push", "Slide", "PickAndPlace"))
        raise EnvError(f"unknown env {env_id!r} ({e}); try one of {fetch}") from None
    space = env.observation_space
    if not (
        isinstance(space, gym.spaces.Dict)
        and {"observation", "achieved_goal", "desired_goal"} <= set(space.spaces)
        and all(isinstance(space[k], gym.spaces.Box) for k in ("observation", "desired_goal"))
        and isinstance(env.action_space, gym.spaces.Box)
    ):
        env.close()
        raise EnvError(
            f"{env_id!r} is not goal-conditioned: its observation must be a dict with "
            "observation, achieved_goal and desired_goal, each a Box, and its actions a Box"
        )
    return env


def action_box(env: gym.Env) -> gym.spaces.Box:
    """The action space of an env from make_env, which checked that it is a Box."""
    space = env.action_space
    assert isinstance(space, gym.spaces.Box)
    return space


def env_dims(env: gym.Env) -> tuple[int, int, int]:
    """(observation, goal, action) widths of an env from make_env."""
    space = env.observation_space
    assert isinstance(space, gym.spaces.Dict)
    return (
        int(space["observation"].shape[0]),  # type: ignore[index]
        int(space["desired_goal"].shape[0]),  # type: ignore[index]
        int(action_box(env).shape[0]),
    )


def succeeded(info: dict) -> bool:
    """The env's success flag after a step: Fetch's ``is_success``, the mazes' ``success``."""
    return bool(info.get("is_success", info.get("success", False)))


# A policy maps (obs (M, d), goal (M, g)) to actions (M, a).
Policy = Callable[[np.ndarray, np.ndarray], np.ndarray]


class Rollout:
    """M envs of one id, reset and run to the end of an episode together."""

    def __init__(self, env_id: str, n_envs: int, seed: int):
        self.envs = [make_env(env_id) for _ in range(n_envs)]
        self.action_space = action_box(self.envs[0])
        self.episodes_started = 0
        # Env j's first reset is seeded from its own stream of `seed`; later resets go on
        # from the env's generator, so no two envs or processes ever replay one another's
        # initial states and goals, however many episodes they run.
        self._first_seeds: list[int | None] = [stream_seed(seed, j) for j in range(n_envs)]
        # The env's own return of each episode of the last run, in the order run returns them.
        self.last_returns: list[float] = []

    def reset_all(self) -> list[dict]:
        """Starts the next episode of every env; their first observations."""
        out = []
        for j, env in enumerate(self.envs):
            o, _ = env.reset(seed=self._first_seeds[j])
            self._first_seeds[j] = None
            self.episodes_started += 1
            out.append(o)
        return out

    def close(self) -> None:
        for e in self.envs:
            e.close()

    def run(
        self, policy: Policy, should_stop: Callable[[], bool] = lambda: False
    ) -> list[EpisodeArrays]:
        """One episode from each env; [] when stopped part-way (partial episodes are dropped)."""
        current = self.reset_all()
        m = len(self.envs)
        obs = [[o["observation"]] for o in current]
        ag = [[o["achieved_goal"]] for o in current]
        goals = [o["desired_goal"].copy() for o in current]
        actions: list[list[np.ndarray]] = [[] for _ in range(m)]
        successes: list[list[bool]] = [[] for _ in range(m)]
        returns = [0.0] * m
        running = list(range(m))
        while running:
            if should_stop():
                return []
            batch_obs = np.stack([obs[i][-1] for i in running])
            batch_goal = np.stack([goals[i] for i in running])
            u = policy(batch_obs, batch_goal)
            still = []
            for k, i in enumerate(running):
                a = np.clip(u[k], self.action_space.low, self.action_space.high)
                o, reward, terminated, truncated, info = self.envs[i].step(a)
                returns[i] += float(reward)
                obs[i].append(o["observation"])
                ag[i].append(o["achieved_goal"])
                actions[i].append(a)
                successes[i].append(succeeded(info))
                if not (terminated or truncated):
                    still.append(i)
            running = still
        self.last_returns = returns
        return [
            EpisodeArrays(
                observations=np.asarray(obs[i], dtype=np.float32),
                achieved_goals=np.asarray(ag[i], dtype=np.float32),
                desired_goal=np.asarray(goals[i], dtype=np.float32),
                actions=np.asarray(actions[i], dtype=np.float32),
                successes=np.asarray(successes[i], dtype=bool),
            )
            for i in range(m)
        ]
