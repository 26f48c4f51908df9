"""A real FetchPush-v4 episode: shapes, goals and success flags."""

import numpy as np
import pytest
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
