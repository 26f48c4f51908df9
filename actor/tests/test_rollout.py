"""A real FetchPush-v4 episode: shapes, goals and success flags."""

import numpy as np
import pytest
from ker_actor.config import stream_seed
from ker_actor.rollout import EnvError, Rollout, make_env


def test_fetch_push_episode_shapes_and_success_flags():
    rollout = Rollout("FetchPush-v4", n_envs=2, seed=3)
    rng = np.random.default_rng(0)
    episodes = rollout.run(lambda o, g: rng.uniform(-1, 1, size=(len(o), 4)))
    env = rollout.envs[0].unwrapped
    rollout.close()
    assert len(episodes) == 2
    for ep in episodes:
        assert ep.observations.shape == (51, 25)
        assert ep.achieved_goals.shape == (51, 3)
        assert ep.desired_goal.shape == (3,)
        assert ep.actions.shape == (50, 4) and np.all(np.abs(ep.actions) <= 1)
        assert ep.successes.shape == (50,) and ep.successes.dtype == bool
        # The achieved goal is the object's position, observation[3:6].
        np.testing.assert_allclose(ep.achieved_goals, ep.observations[:, 3:6], atol=1e-6)
        # object_rel_pos = object - gripper.
        np.testing.assert_allclose(
            ep.observations[:, 6:9],
            ep.observations[:, 3:6] - ep.observations[:, 0:3],
            atol=1e-5,
        )
        # Success after step t is the distance from achieved goal t+1 to the goal.
        d = np.linalg.norm(ep.achieved_goals[1:] - ep.desired_goal, axis=1)
        np.testing.assert_array_equal(ep.successes, d < env.distance_threshold)
    assert not np.array_equal(episodes[0].desired_goal, episodes[1].desired_goal), (
        "each env has its own goal"
    )


def test_stopping_drops_the_partial_episode():
    rollout = Rollout("FetchReach-v4", n_envs=1, seed=0)
    calls = []

    def stop():
        calls.append(1)
        return len(calls) > 10

    assert rollout.run(lambda o, g: np.zeros((len(o), 4)), stop) == []
    rollout.close()


def test_unknown_or_unsuitable_envs_are_refused_clearly():
    with pytest.raises(EnvError, match="unknown env 'FetchNope-v1'.*FetchPush-v4"):
        make_env("FetchNope-v1")
    with pytest.raises(EnvError, match="not goal-conditioned"):
        make_env("CartPole-v1")


def test_no_two_processes_or_envs_replay_each_others_episodes():
    """Process i used to start at seed + 1000 i and add the episode count at each reset, so
    after 1,000 episodes process 0 replayed process 1's goals. Now every (process, env) has
    its own stream: none of the first goals of process 1 turns up in 1,001 resets of
    process 0's two envs."""
    seed = 7
    p0 = Rollout("FetchReach-v4", 2, stream_seed(seed, 0))
    p1 = Rollout("FetchReach-v4", 2, stream_seed(seed, 1))
    try:
        first = [o["desired_goal"] for o in p1.reset_all()]
        seen = np.array([o["desired_goal"] for _ in range(1001) for o in p0.reset_all()])
    finally:
        p0.close()
        p1.close()
    assert len(np.unique(seen.round(6), axis=0)) > 1900, "resets go on drawing new goals"
    for goal in first:
        assert not np.any(np.all(np.isclose(seen, goal, atol=1e-9), axis=1))
    assert not np.allclose(first[0], first[1]), "the envs of one process differ"
