"""A goal task that is not Fetch, from a task file: gymnasium-robotics' PointMaze_UMaze-v3,
whose 2-wide goals and actions, 0/1 rewards and missing symmetry the server takes from
``replay/tasks/point-maze.toml`` alone (HER + GER, no KER)."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import ROOT
from ker_actor import ReplayClient, ReplayError
from ker_actor.rollout import Rollout

MAZE = "PointMaze_UMaze-v3"
TASKS = ROOT / "replay" / "tasks" / "point-maze.toml"


def test_a_maze_episode_is_stored_without_ker_and_sampled_with_her_ger_and_0_1_rewards(
    replay_server,
):
    server = replay_server("--tasks", str(TASKS))
    rollout = Rollout(MAZE, 2, seed=1)
    rng = np.random.default_rng(0)
    try:
        episodes = rollout.run(lambda o, g: rng.uniform(-1, 1, size=(len(o), 2)))
    finally:
        rollout.close()
    assert episodes[0].observations.shape == (301, 4) and episodes[0].actions.shape == (300, 2)
    with ReplayClient(server.address) as client:
        acks = client.insert_many(episodes, env_id=MAZE)
        assert all(a.ok and a.copies_stored == 1 for a in acks), acks
        batch = client.sample(MAZE, batch_size=64, seed=3)
        assert batch.obs.shape == (64, 4) and batch.actions.shape == (64, 2)
        assert batch.goal_copies == 5, "HER + 4 GER goals"
        assert batch.goals.shape == (5 * 64, 2)
        assert batch.reward_convention == "zero_one"
        # The maze's achieved goal is the ball's position, obs[:2], before and after the step.
        np.testing.assert_array_equal(batch.achieved_goals, batch.obs[:, :2])
        np.testing.assert_array_equal(batch.next_achieved_goals, batch.next_obs[:, :2])
        assert set(np.unique(batch.rewards)) <= {0.0, 1.0}
        # Each reward is the maze's: 1 within 0.45 of the goal copy.
        ag = np.tile(batch.next_achieved_goals, (5, 1))
        hit = np.linalg.norm(ag - batch.goals, axis=1) <= 0.45
        np.testing.assert_array_equal(batch.rewards, hit.astype(np.float32))
        # HER's goals (copy 0) are often the achieved goal itself: some rewards are 1.
        assert batch.rewards.max() == 1.0
        stored = list(client.read_episodes(MAZE))
        assert len(stored) == 2 and {s.transform for s in stored} == {"identity"}
        # The built-in Fetch tasks are not in this server's table.
        with pytest.raises(ReplayError) as e:
            client.sample("FetchPush-v4", batch_size=8)
        assert "PointMaze_UMaze-v3" in str(e.value)


def test_a_bad_task_file_is_refused_at_start_with_its_line_and_field(tmp_path):
    import subprocess

    from conftest import REPLAY_BIN

    bad = tmp_path / "tasks.toml"
    bad.write_text(TASKS.read_text().replace("goal_dim = 2", "goal_dim = 0", 1))
    r = subprocess.run(
        [str(REPLAY_BIN), "serve", "--listen", "127.0.0.1:0", "--tasks", str(bad)],
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert r.returncode != 0
    assert f'{bad}:6: task "PointMaze_UMaze-v3", field `goal_dim`: must be at least 1' in r.stderr
