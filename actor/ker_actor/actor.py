"""The actor: picks actions for a batch of envs and hands over the episodes they made. As
in Acme, the actor (select_action / observe) is apart from the loop that runs it
(:mod:`ker_actor.environment_loop`), so what it holds is in one place."""

from __future__ import annotations

from collections.abc import Callable

import gymnasium as gym
import numpy as np

from .adder import EpisodeSink
from .config import ActorConfig
from .episode import EpisodeArrays, to_proto
from .policy import NumpyPolicy, explore
from .variable_source import PolicySource


class Actor:
    """Acts with the learner's policy (random actions until there is one): a training actor
    takes the newest policy at every step and explores with it (DDPG's noise around a
    deterministic policy; a draw from a SAC or TQC policy's own distribution); an eval
    actor acts deterministically with the policy its round began with. Episodes go to the
    sink tagged with that round's policy version."""

    def __init__(
        self,
        config: ActorConfig,
        policies: PolicySource,
        sink: EpisodeSink,
        action_space: gym.spaces.Box,
    ):
        self.config = config
        self.policies = policies
        self.sink = sink
        self._rng = np.random.default_rng(config.seed)
        self._low, self._high = action_space.low, action_space.high
        self._max_u = float(self._high.max())
        self._round: NumpyPolicy | None = None

    def begin_round(self) -> None:
        """Takes the newest policy for the episodes about to start."""
        self._round = self.policies.current()

    @property
    def version(self) -> int:
        """The policy version of this round's episodes; 0 while acting at random."""
        return self._round.version if self._round else 0

    def select_action(self, obs: np.ndarray, goal: np.ndarray) -> np.ndarray:
        """Actions (M, action_dim) for observations (M, obs_dim) and goals (M, goal_dim)."""
        policy = self._round if self.config.eval else self.policies.current()
        if policy is None:
            shape = (obs.shape[0],) + self._low.shape
            return self._rng.uniform(self._low, self._high, size=shape).astype(np.float32)
        if self.config.eval:
            return policy(obs, goal)
        if policy.log_std is not None:
            # SAC and TQC explore by sampling their own distribution; no noise is added.
            return policy.sample(obs, goal, self._rng)
        u = policy(obs, goal)
        return explore(u, self._rng, self.config.noise_eps, self.config.random_eps, self._max_u)

    def observe(self, episode: EpisodeArrays, should_stop: Callable[[], bool]) -> None:
        """Hands a finished episode to the sink (which may wait for room unless
        ``should_stop()``)."""
        c = self.config
        self.sink.add(to_proto(c.env_id, episode, c.actor_id, self.version, c.eval), should_stop)
