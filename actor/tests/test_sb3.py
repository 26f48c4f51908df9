"""ker_actor.sb3.KerReplayBuffer against the real replay server: the rows SB3 gets (goal
copies flattened, achieved goals from the observation, rewards of each row's own goal,
dones 0), the refusals, and SB3's SAC learning FetchReach-v4 with it."""

from __future__ import annotations

import os
import time

import gymnasium as gym
import numpy as np
import pytest

if os.environ.get("KER_NO_SB3"):
    pytest.skip(
        "KER_NO_SB3 is set: scripts/setup-venv.sh left Stable-Baselines3 out",
        allow_module_level=True,
    )

import gymnasium_robotics  # noqa: E402
import torch  # noqa: E402
from ker_actor.sb3 import KerReplayBuffer  # noqa: E402
from stable_baselines3 import SAC  # noqa: E402
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize  # noqa: E402

gym.register_envs(gymnasium_robotics)

REACH = "FetchReach-v4"
PUSH = "FetchPush-v4"
# The Fetch tasks' success threshold: a reward is 0 within it of the achieved goal, else -1.
THRESHOLD = 0.05


def _buffer(env: gym.Env, address: str, **kwargs) -> KerReplayBuffer:
    return KerReplayBuffer(
        1000, env.observation_space, env.action_space, device="cpu", address=address, **kwargs
    )


def _fill(buf: KerReplayBuffer, env: gym.Env, episodes: int, seed: int) -> None:
    """Random-action episodes added as SB3 adds them (one env, the true last observation
    as next_obs at the end)."""
    rng = np.random.default_rng(seed)
    for e in range(episodes):
        obs, _ = env.reset(seed=seed + e)
        done = False
        while not done:
            action = rng.uniform(-1, 1, env.action_space.shape).astype(np.float32)
            nxt, reward, terminated, truncated, info = env.step(action)
            done = terminated or truncated
            buf.add(
                {k: v[None] for k, v in obs.items()},
                {k: v[None] for k, v in nxt.items()},
                action[None],
                np.array([reward]),
                np.array([done]),
                [info],
            )
            obs = nxt


def test_rows_are_the_goal_copies_of_the_served_transitions(replay_server):
    server = replay_server()
    env = gym.make(PUSH)
    buf = _buffer(env, server.address, env_id=PUSH, seed=7)
    _fill(buf, env, episodes=4, seed=0)
    assert buf.episodes_inserted == 4
    assert server.table(PUSH).inserted_real_episodes == 4
    assert buf.copies_stored > 4, "the server stored KER copies"

    s = buf.sample(256)
    c = buf._goal_copies
    assert c == 5, "FetchPush: 1 HER goal + 4 GER goals"
    for part in (s.observations, s.next_observations):
        assert set(part) == {"observation", "achieved_goal", "desired_goal"}
        assert part["observation"].shape == (256, 25)
        assert part["achieved_goal"].shape == part["desired_goal"].shape == (256, 3)
    assert s.actions.shape == (256, 4) and s.rewards.shape == s.dones.shape == (256, 1)
    assert not s.dones.any(), "every episode end is a time limit"
    obs, nxt = s.observations, s.next_observations
    assert torch.equal(obs["desired_goal"], nxt["desired_goal"])
    assert torch.equal(obs["achieved_goal"], obs["observation"][:, 3:6])
    assert torch.equal(nxt["achieved_goal"], nxt["observation"][:, 3:6])
    # ceil(256 / 5) = 52 transitions, each as 5 consecutive blocks of 52 rows, cut to 256.
    n = 52
    for k in range(1, c):
        block = slice(k * n, min((k + 1) * n, 256))
        rows = block.stop - block.start
        assert torch.equal(obs["observation"][block], obs["observation"][:rows])
        assert torch.equal(s.actions[block], s.actions[:rows])
    # GER moves the goal of every copy but the first, within the success ball.
    g = obs["desired_goal"].numpy()
    assert not np.allclose(g[n : 2 * n], g[:n])
    assert np.all(np.linalg.norm(g[n : 2 * n] - g[:n], axis=1) <= THRESHOLD + 1e-6)
    # Each row's reward is its own goal's: 0 within the threshold of the achieved goal.
    dist = np.linalg.norm(nxt["achieved_goal"].numpy() - g, axis=1)
    want = np.where(dist <= THRESHOLD, 0.0, -1.0)
    far = np.abs(dist - THRESHOLD) > 1e-5
    np.testing.assert_array_equal(s.rewards.numpy()[far, 0], want[far])
    assert (want == 0).any() and (want == -1).any()
    # One step: the served next observation is where the action led from the observation.
    step = np.linalg.norm(nxt["observation"][:, :3] - obs["observation"][:, :3], axis=1)
    assert step.max() < 0.1
    buf.close()
    env.close()


def test_the_buffer_refuses_what_it_cannot_serve(replay_server):
    server = replay_server()
    env = gym.make(REACH)
    with pytest.raises(ValueError, match="goal env"):
        KerReplayBuffer(
            100,
            env.observation_space["observation"],
            env.action_space,
            address=server.address,
            env_id=REACH,
        )
    with pytest.raises(ValueError, match=r"\[-1, 1\]"):
        KerReplayBuffer(
            100,
            env.observation_space,
            gym.spaces.Box(-2.0, 2.0, (4,), np.float32),
            address=server.address,
            env_id=REACH,
        )
    buf = _buffer(env, server.address, env_id=REACH)
    with pytest.raises(RuntimeError, match="learning_starts"):
        buf.sample(16)
    _fill(buf, env, episodes=1, seed=0)
    with pytest.raises(TypeError, match="VecNormalize"):
        buf.sample(16, env=DummyVecEnv([lambda: gym.make(REACH)]))
    # A buffer on a server that holds episodes already (a restored store, a resumed run)
    # samples before inserting any of its own.
    again = _buffer(env, server.address, env_id=REACH)
    assert again.sample(16).actions.shape == (16, 4)
    again.close()
    buf.close()
    env.close()


def test_vecnormalize_normalises_the_served_rows_and_the_server_keeps_them_raw(replay_server):
    server = replay_server()
    env = gym.make(REACH)
    venv = VecNormalize(DummyVecEnv([lambda: gym.make(REACH)]), norm_reward=False)
    venv.reset()
    rng = np.random.default_rng(0)
    for _ in range(60):  # running statistics away from their start
        venv.step(rng.uniform(-1, 1, (1, 4)))
    buf = _buffer(env, server.address, env_id=REACH, seed=3)
    _fill(buf, env, episodes=2, seed=0)
    assert buf.sample(64, env=venv).observations["observation"].shape == (64, 10)
    served = buf.client.sample(REACH, 64, seed=11)
    raw, normed = buf._flatten(served, 64), buf._flatten(served, 64, venv)
    for part in ("observations", "next_observations"):
        r, n = getattr(raw, part), getattr(normed, part)
        want = venv.normalize_obs({k: v.numpy() for k, v in r.items()})
        for k in want:
            np.testing.assert_allclose(n[k].numpy(), want[k], rtol=1e-5, atol=1e-6)
        assert not np.allclose(n["observation"].numpy(), r["observation"].numpy())
    assert torch.equal(raw.rewards, normed.rewards), "norm_reward=False: the task's -1/0"
    assert torch.equal(raw.actions, normed.actions)
    stored = next(buf.client.read_episodes(REACH, real_only=True)).episode
    assert np.allclose(stored.observations[:, :3], stored.achieved_goals), "stored raw"
    venv.close()
    buf.close()
    env.close()


def _success_rate(model: SAC, venv: VecNormalize, episodes: int, seed: int) -> float:
    """Deterministic episodes on a fresh env, seen through the training env's statistics."""
    env = gym.make(REACH)
    wins = 0
    for e in range(episodes):
        obs, _ = env.reset(seed=seed + e)
        done = False
        while not done:
            action, _ = model.predict(venv.normalize_obs(obs), deterministic=True)
            obs, _, terminated, truncated, info = env.step(action)
            done = terminated or truncated
        wins += bool(info["is_success"])
    env.close()
    return wins / episodes


# SAC with rl-baselines3-zoo's FetchReach settings (gamma 0.95, lr 1e-3, 64x64 nets,
# observations normalised by VecNormalize). Seeds 1, 2 and 3 each first reached 1.0 on 10
# eval episodes at 1,750 steps (evals every 250) and pass at 2,000; without VecNormalize
# none passed 0.0 in 4,000.
STEPS = int(os.environ.get("KER_SB3_REACH_STEPS", 2000))


def test_sac_learns_fetchreach_with_the_server_as_its_buffer(replay_server):
    server = replay_server()
    seed = int(os.environ.get("KER_SB3_SEED", 1))
    torch.manual_seed(seed)
    torch.set_num_threads(1)
    venv = VecNormalize(DummyVecEnv([lambda: gym.make(REACH)]), norm_reward=False)
    model = SAC(
        "MultiInputPolicy",
        venv,
        replay_buffer_class=KerReplayBuffer,
        replay_buffer_kwargs=dict(address=server.address, env_id=REACH, seed=seed),
        learning_starts=100,
        batch_size=256,
        gamma=0.95,
        learning_rate=1e-3,
        policy_kwargs=dict(net_arch=[64, 64]),
        seed=seed,
        device="cpu",
    )
    started = time.monotonic()
    model.learn(STEPS)
    took = time.monotonic() - started
    table = server.table(REACH)
    assert table.inserted_real_episodes == STEPS // 50
    assert table.sampled_batches > 0
    venv.training = False
    rate = _success_rate(model, venv, episodes=20, seed=10_000 + seed)
    model.replay_buffer.close()
    venv.close()
    print(f"SAC + KerReplayBuffer, {STEPS} steps in {took:.0f} s: eval success {rate:.2f}")
    assert rate >= 0.9, f"eval success {rate:.2f} after {STEPS} steps ({took:.0f} s)"
