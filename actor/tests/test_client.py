"""ker_actor.ReplayClient against the real replay server: the acks of insert and
insert_many, a batch's shapes, dtypes and row order, a seed's determinism, sample_stream's
count and early close, read_episodes' origins, and refusals raised as ReplayError naming
the field."""

from __future__ import annotations

import json
import subprocess

import grpc
import numpy as np
import pytest
from conftest import REPLAY_BIN
from ker_actor import EpisodeArrays, InsertResult, ReplayClient, ReplayError
from ker_actor.synthetic import push_episode
from ker_actor.wire import f32, from_f32

PUSH = "FetchPush-v4"
# FetchPush-v4's success threshold: a reward is 0 within it of the achieved goal, else -1.
THRESHOLD = 0.05


@pytest.fixture
def filled(replay_server):
    """A server holding 8 synthetic FetchPush episodes (and their KER copies), a client."""
    server = replay_server()
    client = ReplayClient(server.address)
    rng = np.random.default_rng(0)
    results = client.insert_many([push_episode(rng, "test") for _ in range(8)])
    assert all(r.ok for r in results), results
    yield server, client
    client.close()


def test_insert_many_acks_in_order_with_a_refused_episodes_message(replay_server):
    server = replay_server()
    rng = np.random.default_rng(1)
    bad = push_episode(rng, "test")
    obs = from_f32(bad.observations).copy()
    obs[7] = np.nan
    bad.observations = f32(obs)
    with ReplayClient(server.address) as client:
        first = client.insert(push_episode(rng, "test"))
        results = client.insert_many([push_episode(rng, "test"), bad, push_episode(rng, "test")])
        arrays = EpisodeArrays(
            observations=np.full((3, 10), 0.1, np.float32),
            achieved_goals=np.full((3, 3), 0.1, np.float32),
            desired_goal=np.full(3, 0.1, np.float32),
            actions=np.zeros((2, 4), np.float32),
            successes=np.zeros(2, bool),
        )
        reach = client.insert(arrays, env_id="FetchReach-v4")
        with pytest.raises(ValueError, match="env_id"):
            client.insert(arrays)
        assert client.insert_many([]) == []

    assert isinstance(first, InsertResult) and first.ok and first.error == ""
    assert first.copies_stored > 1, "a real FetchPush episode is stored with its KER copies"
    assert [r.sequence for r in results] == [first.sequence + i for i in (1, 2, 3)]
    assert [r.ok for r in results] == [True, False, True]
    refused = results[1]
    assert refused.error_code == grpc.StatusCode.INVALID_ARGUMENT.value[0]
    assert refused.error.startswith("observations:") and "not finite" in refused.error
    assert refused.episode_id == 0 and refused.copies_stored == 0
    assert results[0].episode_id < results[2].episode_id
    assert reach.ok and reach.copies_stored >= 1
    table = server.table(PUSH)
    assert table.inserted_real_episodes == 3
    assert table.actors[0].actor_id == "test"


def test_a_batch_has_the_documented_shapes_dtypes_and_row_order(filled):
    _, client = filled
    b = client.sample(PUSH, batch_size=64, seed=3)
    g = b.goal_copies
    assert (b.env_id, b.size, g) == (PUSH, 64, 5), "FetchPush: 1 HER goal + 4 GER goals"
    shapes = {
        "obs": (64, 25),
        "next_obs": (64, 25),
        "next_achieved_goals": (64, 3),
        "actions": (64, 4),
        "goals": (g * 64, 3),
        "rewards": (g * 64,),
        "her_relabelled": (64,),
        "episode_ids": (64,),
        "steps": (64,),
    }
    for name, shape in shapes.items():
        assert getattr(b, name).shape == shape, name
    for name in ("obs", "next_obs", "next_achieved_goals", "actions", "goals", "rewards"):
        a = getattr(b, name)
        assert a.dtype == np.float32 and not a.flags.writeable, name
    assert b.her_relabelled.dtype == bool
    assert b.episode_ids.dtype == np.uint64 and b.steps.dtype == np.uint32
    assert b.steps.max() < 50
    # Row c*B + i is goal copy c of transition i: its reward is the threshold applied to
    # that goal and transition i's achieved goal.
    achieved = b.tiled(b.next_achieved_goals)
    far = np.linalg.norm(b.goals - achieved, axis=1) > THRESHOLD
    np.testing.assert_array_equal(b.rewards, np.where(far, -1.0, 0.0))
    assert 0 < b.her_relabelled.mean() < 1


def test_the_same_seed_gives_the_same_batch_and_the_stream_goes_seed_plus_k(filled):
    _, client = filled
    a, b = client.sample(PUSH, 32, seed=11), client.sample(PUSH, 32, seed=11)
    other = client.sample(PUSH, 32, seed=12)
    fields = ("obs", "actions", "goals", "rewards", "episode_ids", "steps", "her_relabelled")
    for name in fields:
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    assert not np.array_equal(a.goals, other.goals)
    with client.sample_stream(PUSH, 32, count=2, seed=11) as stream:
        streamed = list(stream)
    np.testing.assert_array_equal(streamed[0].goals, a.goals)
    np.testing.assert_array_equal(streamed[1].goals, other.goals)


def test_sample_stream_yields_count_batches_and_stops_cleanly_when_closed(filled):
    server, client = filled
    stream = client.sample_stream(PUSH, batch_size=16, count=5, prefetch=2)
    batches = list(stream)
    assert len(batches) == 5 and all(b.size == 16 for b in batches)
    assert not stream._thread.is_alive() and stream._call.code() == grpc.StatusCode.OK
    with pytest.raises(StopIteration):
        next(stream)

    endless = client.sample_stream(PUSH, batch_size=16, prefetch=2)
    for _ in range(3):
        assert next(endless).size == 16
    endless.close()
    assert not endless._thread.is_alive()
    assert endless._call.done(), "the call itself is cancelled"
    assert endless._call.code() == grpc.StatusCode.CANCELLED
    with pytest.raises(StopIteration):
        next(endless)
    with client.sample_stream(PUSH, batch_size=16) as s:
        next(s)
    assert not s._thread.is_alive()
    # The client is still usable, and the server counted what was sent.
    assert client.sample(PUSH, 8).size == 8
    assert server.table(PUSH).sampled_batches >= 5 + 3 + 1 + 1


def test_refusals_raise_replay_error_naming_the_field(filled):
    _, client = filled
    with pytest.raises(ReplayError) as e:
        client.sample("NoSuchTask-v0")
    assert e.value.code == grpc.StatusCode.INVALID_ARGUMENT and e.value.field == "env_id"
    assert "unknown env" in e.value.message and PUSH in e.value.message
    with pytest.raises(ReplayError) as e:
        client.sample(PUSH, batch_size=0)
    assert e.value.field == "batch_size" and e.value.code == grpc.StatusCode.INVALID_ARGUMENT
    with pytest.raises(ReplayError) as e:
        client.sample(PUSH, batch_size=100_000)
    assert e.value.field == "batch_size" and e.value.code == grpc.StatusCode.RESOURCE_EXHAUSTED
    with pytest.raises(ReplayError) as e:
        client.sample(PUSH, seed=0)
    assert e.value.field == "seed"
    stream = client.sample_stream("NoSuchTask-v0")
    with pytest.raises(ReplayError) as e:
        next(stream)
    assert e.value.field == "env_id"
    with pytest.raises(ReplayError) as e:
        list(client.read_episodes("NoSuchTask-v0"))
    assert e.value.field == "env_id"


def test_a_wrong_token_is_refused_and_the_right_one_admitted(replay_server, tmp_path):
    token = tmp_path / "token"
    token.write_text("client-token\n")
    server = replay_server("--token-file", str(token))
    with ReplayClient(server.address, token="client-token") as client:
        assert client.insert(push_episode(np.random.default_rng(2), "t")).ok
    with ReplayClient(server.address, token="wrong-token") as client:
        with pytest.raises(ReplayError) as e:
            client.stats()
    assert e.value.code == grpc.StatusCode.UNAUTHENTICATED


def test_read_episodes_gives_each_copy_its_origin(replay_server):
    server = replay_server()
    sent = push_episode(np.random.default_rng(4), "reader")
    sent.policy_version = 9
    with ReplayClient(server.address) as client:
        ack = client.insert(sent)
        stored = list(client.read_episodes(PUSH))
        real = list(client.read_episodes(PUSH, real_only=True))
        after = list(client.read_episodes(PUSH, after_id=ack.episode_id, limit=2))

    assert len(stored) == ack.copies_stored > 1
    first = stored[0]
    assert (first.id, first.source_id, first.transform) == (ack.episode_id,) * 2 + ("identity",)
    # The store keeps the arrays, not who sent them: the wire's fields read as their defaults.
    assert (first.actor_id, first.policy_version, first.eval) == ("", 0, False)
    np.testing.assert_array_equal(
        first.episode.observations, from_f32(sent.observations).reshape(51, 25)
    )
    assert first.episode.actions.shape == (50, 4) and first.episode.steps == 50
    copies = stored[1:]
    assert {c.transform for c in copies} == {"reflection", "rotation"}
    assert all(c.source_id == ack.episode_id and c.id != c.source_id for c in copies)
    assert any(c.angle != 0 for c in copies)
    assert [s.id for s in real] == [ack.episode_id]
    assert [s.id for s in after] == [c.id for c in copies[:2]]


def test_ker_at_sample_stores_real_episodes_only_and_moves_sampled_transitions(replay_server):
    """replay serve --ker-at sample (the ablation of the paper's footnote): one trajectory
    per episode is stored, and about one sampled transition in 16 (the trajectories KER at
    insert stores) comes back as it was; the others are moved, heights kept."""
    server = replay_server(
        "--ker-at", "sample", "--ker-workspace-check", "false", "--her-future-p", "0"
    )
    rng = np.random.default_rng(5)
    with ReplayClient(server.address) as client:
        acks = client.insert_many([push_episode(rng, "test") for _ in range(4)])
        stored = {s.id: s.episode for s in client.read_episodes(PUSH)}
        batch = client.sample(PUSH, batch_size=4096, seed=3)

    assert [a.copies_stored for a in acks] == [1] * 4
    assert len(stored) == 4 and server.table(PUSH).augmented_episodes == 0
    rows = zip(batch.episode_ids, batch.steps, strict=True)
    real_obs = np.stack([stored[int(i)].observations[int(t)] for i, t in rows])
    kept = np.all(batch.obs == real_obs, axis=1).mean()
    assert abs(kept - 1 / 16) < 0.02, kept
    # The gripper's height (observation slot 2) is the same after a vertical-plane move.
    np.testing.assert_array_equal(batch.obs[:, 2], real_obs[:, 2])


def test_stats_gives_the_figures_under_the_names_replay_stats_prints(filled):
    server, client = filled
    stats = client.stats()
    printed = json.loads(
        subprocess.run(
            [str(REPLAY_BIN), "stats", "--addr", f"http://{server.address}", "--format", "json"],
            check=True,
            capture_output=True,
            text=True,
            timeout=30,
        ).stdout
    )
    assert stats.keys() == printed.keys(), (stats.keys(), printed.keys())
    assert stats["shm"] == printed["shm"] and stats["shm"]["service"] == "", "the transport is off"
    (table,) = stats["tables"]
    assert table.keys() == printed["tables"][0].keys()
    assert table["env_id"] == PUSH and table["inserted_real_episodes"] == 8
    assert isinstance(table["inserted_real_transitions"], int), "64-bit counts stay numbers"
    for name in ("real_episodes", "augmented_episodes", "inserted_real_transitions"):
        assert table[name] == printed["tables"][0][name], name
    assert isinstance(table["actors"], list) and table["actors"][0]["actor_id"] == "test"
