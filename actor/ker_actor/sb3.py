"""The replay server as a Stable-Baselines3 replay buffer: KER, HER and GER for SB3's
off-policy algorithms (SAC, TD3, DDPG with ``MultiInputPolicy``) on a goal env.

    from stable_baselines3 import SAC
    from ker_actor.sb3 import KerReplayBuffer

    model = SAC(
        "MultiInputPolicy",
        env,  # FetchPush-v4, ...
        replay_buffer_class=KerReplayBuffer,
        replay_buffer_kwargs=dict(address="127.0.0.1:50051", env_id="FetchPush-v4"),
    )
    model.learn(100_000)

Needs the optional extra: ``pip install ker-actor[sb3]``. Start the server with
``replay serve --samples-per-insert 0 --min-size 1``: SB3 sets the ratio of gradient steps
to env steps itself (``train_freq``, ``gradient_steps``), and a rate limiter on the server
would block the one thread that both steps the env and samples.

What the buffer does:

- ``add`` keeps each env's episode locally and, when it ends (``done``: a time limit or a
  termination; SB3 hands the true last observation over as ``next_obs``), inserts it. The
  server stores it with its KER copies. Its ``buffer_size`` is not used: the server's
  ``--capacity`` bounds the store. Every episode is treated as cut by its time limit, as
  SB3's ``HerReplayBuffer`` does with ``handle_timeout_termination``: ``dones`` are 0 for
  every row. Envs whose episodes end in a true terminal state are not served right.
- ``sample(batch_size)`` asks the server for ``ceil(batch_size / goal_copies)``
  transitions (over one prefetching SampleStream) and flattens them: copy c of transition
  i is a row with the transition's observations and action, goal copy c as
  ``desired_goal`` of both observations, and copy c's reward (computed by the server in
  the task's convention, -1/0 for Fetch); the rows are cut to ``batch_size``.
- ``achieved_goal`` of both observations is the served achieved goal before and after the
  step (``Batch.achieved_goals``, ``next_achieved_goals``).
- Actions: SB3 stores actions scaled to [-1, 1] and the server's KER reflects the stored
  actions as the env's own, so the action space must be a Box in [-1, 1] (the Fetch
  tasks' is); other bounds are refused.
- ``VecNormalize`` works as with SB3's own buffers: the server stores and reflects the
  raw observations (SB3 hands the buffer the unnormalised ones), and ``sample(batch_size,
  env)`` normalises the served rows with the env's running statistics when it is given
  one (SAC and TD3 pass theirs). Normalise the observations only (``norm_reward=False``):
  a normalised reward is no longer the task's -1/0, which the server computes.
"""

from __future__ import annotations

import logging
import math
from typing import Any, cast

import numpy as np

try:
    import torch as th
    from gymnasium import spaces
    from stable_baselines3.common.buffers import BaseBuffer, DictReplayBuffer
    from stable_baselines3.common.type_aliases import DictReplayBufferSamples
except ImportError as e:  # pragma: no cover - exercised without the extra
    raise ImportError(
        f"ker_actor.sb3 needs Stable-Baselines3 ({e.name} is missing): pip install 'ker-actor[sb3]'"
    ) from e

from .client import Batch, BatchStream, ReplayClient, ReplayError
from .episode import EpisodeArrays

log = logging.getLogger(__name__)

GOAL_KEYS = ("observation", "achieved_goal", "desired_goal")


class _EpisodeInProgress:
    """One env's steps since its last reset."""

    def __init__(self, obs: dict[str, np.ndarray], i: int):
        self.observations = [np.array(obs["observation"][i], dtype=np.float32)]
        self.achieved_goals = [np.array(obs["achieved_goal"][i], dtype=np.float32)]
        self.desired_goal = np.array(obs["desired_goal"][i], dtype=np.float32)
        self.actions: list[np.ndarray] = []
        self.successes: list[bool] = []

    def continues(self, obs: dict[str, np.ndarray], i: int) -> bool:
        """Whether ``obs`` is where this episode stands (and not a fresh reset)."""
        return np.array_equal(
            self.observations[-1], np.asarray(obs["observation"][i], dtype=np.float32)
        ) and np.array_equal(
            self.desired_goal, np.asarray(obs["desired_goal"][i], dtype=np.float32)
        )

    def step(self, next_obs: dict[str, np.ndarray], i: int, action: np.ndarray, info) -> None:
        self.observations.append(np.array(next_obs["observation"][i], dtype=np.float32))
        self.achieved_goals.append(np.array(next_obs["achieved_goal"][i], dtype=np.float32))
        self.actions.append(np.array(action, dtype=np.float32))
        self.successes.append(bool(info.get("is_success", False)))

    def arrays(self) -> EpisodeArrays:
        return EpisodeArrays(
            observations=np.stack(self.observations),
            achieved_goals=np.stack(self.achieved_goals),
            desired_goal=self.desired_goal,
            actions=np.stack(self.actions),
            successes=np.asarray(self.successes, dtype=bool),
        )


class KerReplayBuffer(DictReplayBuffer):
    """A replay buffer for SB3 off-policy algorithms that lives in a KER/GER replay server.

    SB3 passes the first six arguments; name the rest in ``replay_buffer_kwargs``:

    :param address: the replay server, ``HOST:PORT``.
    :param env_id: its table, the env's id (``"FetchPush-v4"``).
    :param token: the server's shared token (``replay serve --token-file``), or None.
    :param tls_ca: the CA that signed a TLS server's certificate (PEM bytes or a path).
    :param prefetch: served batches decoded ahead of ``sample`` on a background thread
        (one SampleStream call); 0 asks with one Sample call each instead.
    :param seed: makes the server's draws a function of it and the stored data.
    :param sample_timeout_ms: how long one Sample call waits on the server's rate limiter.
    :param handle_timeout_termination: only True (every episode end is a time limit).
    """

    def __init__(
        self,
        buffer_size: int,
        observation_space: spaces.Dict,
        action_space: spaces.Space,
        device: th.device | str = "auto",
        n_envs: int = 1,
        optimize_memory_usage: bool = False,
        handle_timeout_termination: bool = True,
        *,
        address: str,
        env_id: str,
        token: str | None = None,
        tls_ca: Any = None,
        prefetch: int = 4,
        seed: int | None = None,
        sample_timeout_ms: int | None = 60_000,
    ):
        if not (
            isinstance(observation_space, spaces.Dict)
            and set(observation_space.spaces) == set(GOAL_KEYS)
        ):
            keys = (
                sorted(observation_space.spaces)
                if isinstance(observation_space, spaces.Dict)
                else type(observation_space).__name__
            )
            raise ValueError(
                "KerReplayBuffer needs a goal env: a Dict observation space with exactly "
                f"{', '.join(GOAL_KEYS)} (got {keys})"
            )
        for key in GOAL_KEYS:
            shape = observation_space[key].shape
            if shape is None or len(shape) != 1:
                raise ValueError(f"observation_space[{key!r}] must be flat, not {shape}")
        if not (
            isinstance(action_space, spaces.Box)
            and np.all(action_space.low == -1.0)
            and np.all(action_space.high == 1.0)
        ):
            raise ValueError(
                "KerReplayBuffer needs a Box action space in [-1, 1]: SB3 stores actions scaled "
                "to [-1, 1] and the server's KER reflects them as the env's own actions "
                f"(got {action_space})"
            )
        if optimize_memory_usage:
            raise ValueError("KerReplayBuffer does not support optimize_memory_usage")
        if not handle_timeout_termination:
            raise ValueError(
                "KerReplayBuffer treats every episode end as a time limit "
                "(handle_timeout_termination=True)"
            )
        # Not DictReplayBuffer's own __init__: it would allocate buffer_size transitions.
        BaseBuffer.__init__(
            self, buffer_size, observation_space, action_space, device, n_envs=n_envs
        )
        self.buffer_size = max(buffer_size // n_envs, 1)
        self.optimize_memory_usage = False
        self.handle_timeout_termination = True
        self.env_id = env_id
        self.prefetch = prefetch
        self.seed = seed
        self.sample_timeout_ms = sample_timeout_ms
        self.client = ReplayClient(address, token=token, tls_ca=tls_ca, actor_id="sb3")
        self._address, self._token, self._tls_ca = address, token, tls_ca
        self._episodes: list[_EpisodeInProgress | None] = [None] * n_envs
        self._goal_copies: int | None = None
        self._stream: BatchStream | None = None
        self._stream_size = 0
        self._draws = 0
        # Counters: episodes stored, and what the server stored for them.
        self.episodes_inserted = 0
        self.copies_stored = 0
        self.partial_episodes_dropped = 0

    # -- pickling (SB3's save_replay_buffer): the data is on the server, so only settings.

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        for k in ("client", "_stream"):
            state[k] = None
        state["_episodes"] = [None] * self.n_envs
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self.client = ReplayClient(
            self._address, token=self._token, tls_ca=self._tls_ca, actor_id="sb3"
        )

    # -- adding

    def add(  # type: ignore[override]
        self,
        obs: dict[str, np.ndarray],
        next_obs: dict[str, np.ndarray],
        action: np.ndarray,
        reward: np.ndarray,
        done: np.ndarray,
        infos: list[dict[str, Any]],
    ) -> None:
        action = np.asarray(action).reshape(self.n_envs, self.action_dim)
        finished = []
        for i in range(self.n_envs):
            ep = self._episodes[i]
            if ep is not None and not ep.continues(obs, i):
                # learn() reset the env part-way through an episode: its steps are dropped.
                self.partial_episodes_dropped += 1
                ep = None
            if ep is None:
                ep = self._episodes[i] = _EpisodeInProgress(obs, i)
            ep.step(next_obs, i, action[i], infos[i])
            if done[i]:
                finished.append(ep.arrays())
                self._episodes[i] = None
        self.pos += self.n_envs
        if self.pos >= self.buffer_size:
            self.full, self.pos = True, self.buffer_size
        if finished:
            self._insert(finished)

    def _insert(self, episodes: list[EpisodeArrays]) -> None:
        for ep, result in zip(
            episodes, self.client.insert_many(episodes, self.env_id), strict=True
        ):
            if not result.ok:
                raise ReplayError(
                    _code(result.error_code),
                    f"the replay server refused an episode of {ep.steps} steps: {result.error}",
                )
            self.episodes_inserted += 1
            self.copies_stored += result.copies_stored

    # -- sampling

    def _draw(self, transitions: int) -> Batch:
        """One served batch of ``transitions`` transitions."""
        if self.prefetch <= 0:
            self._draws += 1
            return self.client.sample(
                self.env_id,
                transitions,
                seed=None if self.seed is None else self.seed + self._draws,
                timeout_ms=self.sample_timeout_ms,
            )
        if self._stream is None or self._stream_size != transitions:
            self.close_stream()
            self._stream = self.client.sample_stream(
                self.env_id, transitions, seed=self.seed, prefetch=self.prefetch
            )
            self._stream_size = transitions
        try:
            return next(self._stream)
        except StopIteration:
            self._stream = None
            raise ReplayError(_code(14), "the server ended the SampleStream") from None

    def sample(self, batch_size: int, env=None) -> DictReplayBufferSamples:  # type: ignore[override]
        """``batch_size`` rows of HER + GER relabelled transitions; ``env``: a
        ``VecNormalize`` whose statistics normalise the observations and rewards, or None."""
        if env is not None and not hasattr(env, "normalize_obs"):
            raise TypeError(
                f"sample(env=...) takes a VecNormalize (or None), not {type(env).__name__}"
            )
        if self.episodes_inserted == 0 and self._stored_episodes() == 0:
            raise RuntimeError(
                "KerReplayBuffer: nothing to sample before the first episode ends; set "
                "learning_starts to at least the env's episode length"
            )
        if self._goal_copies is None:
            # The first batch says how many goal copies the task's GER makes.
            b = self.client.sample(self.env_id, 1, timeout_ms=self.sample_timeout_ms)
            self._goal_copies = b.goal_copies
        b = self._draw(math.ceil(batch_size / self._goal_copies))
        return self._flatten(b, batch_size, env)

    def _stored_episodes(self) -> int:
        """Real episodes the server holds for this env: a restored store (a resumed run) or
        another writer may have filled it before this buffer inserted anything."""
        tables = [t for t in self.client.stats()["tables"] if t["env_id"] == self.env_id]
        return tables[0]["real_episodes"] if tables else 0

    def _flatten(self, b: Batch, rows: int, env=None) -> DictReplayBufferSamples:
        """The goal copies of ``b`` as rows (copy-major, as served), cut to ``rows``."""
        self._goal_copies = b.goal_copies
        c = b.goal_copies
        obs, next_obs, achieved = b.obs, b.next_obs, b.achieved_goals

        def tile(a: np.ndarray) -> np.ndarray:
            return np.tile(a, (c, 1))[:rows]

        goals = b.goals[:rows]
        before = {"observation": tile(obs), "achieved_goal": tile(achieved), "desired_goal": goals}
        after = {
            "observation": tile(next_obs),
            "achieved_goal": tile(b.next_achieved_goals),
            "desired_goal": goals,
        }
        rewards = b.rewards[:rows].reshape(-1, 1)
        if env is not None:
            # SB3 hands back the type it was given (its annotation says array or dict).
            before = cast(dict[str, np.ndarray], self._normalize_obs(before, env))
            after = cast(dict[str, np.ndarray], self._normalize_obs(after, env))
            rewards = self._normalize_reward(rewards, env)
        t = self.to_torch
        return DictReplayBufferSamples(
            observations={k: t(v.astype(np.float32, copy=False)) for k, v in before.items()},
            actions=t(tile(b.actions)),
            next_observations={k: t(v.astype(np.float32, copy=False)) for k, v in after.items()},
            dones=th.zeros((len(rewards), 1), dtype=th.float32, device=self.device),
            rewards=t(rewards.astype(np.float32, copy=False)),
        )

    def close_stream(self) -> None:
        if self._stream is not None:
            self._stream.close()
            self._stream = None

    def close(self) -> None:
        """Ends the sample stream and the connection (the stored data stays on the server)."""
        self.close_stream()
        self.client.close()


def _code(value: int):
    import grpc

    return {c.value[0]: c for c in grpc.StatusCode}.get(value, grpc.StatusCode.UNKNOWN)
