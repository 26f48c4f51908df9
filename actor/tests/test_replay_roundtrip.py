"""Actors against the real replay binary: round trip, reconnect and resend, clear errors."""

import time

import numpy as np
from conftest import run_actor_cli
from ker_actor.adder import EpisodeAdder, to_proto
from ker_actor.rollout import EpisodeArrays
from ker_actor.wire import f32, from_f32


def test_cli_round_trip_stores_every_episode_with_its_copies(replay_server):
    server = replay_server("--ker-workspace-check", "false")
    r = run_actor_cli(
        "--env",
        "FetchPush-v4",
        "--replay",
        server.address,
        "--learner",
        "none",
        "--episodes",
        "3",
        "--envs",
        "2",
        "--actor-id",
        "t",
    )
    assert r.returncode == 0, r.stderr
    assert "done: 3 episodes, 3 acknowledged, 48 trajectories stored, 0 refused" in r.stdout
    t = server.table("FetchPush-v4")
    assert (t.real_episodes, t.real_transitions) == (3, 150)
    assert (t.augmented_episodes, t.copies_rejected) == (3 * 15, 0)
    assert [(a.actor_id, a.episodes) for a in t.actors] == [("t", 3)]


def test_processes_each_stream_their_own_episodes(replay_server):
    server = replay_server()
    r = run_actor_cli(
        "--env",
        "FetchReach-v4",
        "--replay",
        server.address,
        "--learner",
        "none",
        "--episodes",
        "2",
        "--envs",
        "1",
        "--processes",
        "2",
        "--actor-id",
        "p",
    )
    assert r.returncode == 0, r.stderr
    t = server.table("FetchReach-v4")
    assert t.real_episodes == 4
    assert sorted((a.actor_id, a.episodes) for a in t.actors) == [
        ("p-0", 2),
        ("p-1", 2),
    ]


def test_eval_episodes_are_counted_not_stored(replay_server):
    server = replay_server()
    r = run_actor_cli(
        "--env",
        "FetchReach-v4",
        "--replay",
        server.address,
        "--learner",
        "none",
        "--episodes",
        "2",
        "--envs",
        "2",
        "--eval",
    )
    assert r.returncode == 0, r.stderr
    t = server.table("FetchReach-v4")
    assert (t.real_episodes, t.eval_episodes, t.recent_eval_episodes) == (0, 2, 2)


def synthetic(i: int) -> EpisodeArrays:
    rng = np.random.default_rng(i)
    pos = np.array([1.3, 0.75, 0.5], np.float32) + rng.uniform(-0.05, 0.05, (51, 3)).astype(
        np.float32
    )
    obs = np.zeros((51, 10), np.float32)
    obs[:, :3] = pos
    return EpisodeArrays(
        obs,
        pos.copy(),
        np.array([1.3, 0.75, 0.5], np.float32),
        rng.uniform(-1, 1, (50, 4)).astype(np.float32),
        np.zeros(50, bool),
    )


def test_reconnects_and_resends_what_was_not_acknowledged(replay_server):
    first = replay_server()
    adder = EpisodeAdder(first.address, backoff_s=(0.1, 0.5))
    for i in range(5):
        adder.add(to_proto("FetchReach-v4", synthetic(i), "r", 0, False))
    assert adder.flush(20)
    assert first.table("FetchReach-v4").real_episodes == 5
    first.kill()
    for i in range(5, 12):
        adder.add(to_proto("FetchReach-v4", synthetic(i), "r", 0, False))
    time.sleep(1.0)
    assert adder.unacked == 7, "nothing can be acknowledged while the server is down"
    second = replay_server(port=first.port)
    assert adder.close(timeout_s=30), "everything is acknowledged after the restart"
    assert adder.acked == 12 and adder.reconnects >= 1
    t = second.table("FetchReach-v4")
    assert t.real_episodes == 7, "the new server got exactly the unacknowledged episodes"


def test_refused_episodes_are_reported_not_resent(replay_server):
    server = replay_server()
    adder = EpisodeAdder(server.address)
    bad = to_proto("FetchReach-v4", synthetic(0), "r", 0, False)
    obs = from_f32(bad.observations).copy()
    obs[3] = np.nan
    bad.observations = f32(obs)
    adder.add(bad)
    adder.add(to_proto("FetchReach-v4", synthetic(1), "r", 0, False))
    assert adder.close(timeout_s=20)
    assert (
        len(adder.rejected) == 1 and "observations: value NaN at index 3" in adder.rejected[0].error
    )
    assert server.stats().invalid_episodes == 1
    assert server.table("FetchReach-v4").real_episodes == 1


def test_bad_env_id_and_unreachable_server_give_clear_errors(replay_server):
    r = run_actor_cli("--env", "FetchNope-v1", "--replay", "127.0.0.1:1", "--learner", "none")
    assert (
        r.returncode == 2
        and "unknown env 'FetchNope-v1'" in r.stderr
        and "FetchPush-v4" in r.stderr
    )
    r = run_actor_cli(
        "--env",
        "FetchReach-v4",
        "--replay",
        "127.0.0.1:1",
        "--learner",
        "none",
        "--connect-timeout",
        "1",
    )
    assert r.returncode == 3 and "cannot reach the replay server at 127.0.0.1:1" in r.stderr
    r = run_actor_cli("--envs", "0")
    assert r.returncode == 2 and "--envs must be at least 1" in r.stderr


def test_sigterm_drops_the_partial_episode_and_flushes(replay_server):
    import signal
    import subprocess
    import sys

    server = replay_server()
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "ker_actor.cli",
            "--env",
            "FetchReach-v4",
            "--replay",
            server.address,
            "--learner",
            "none",
            "--envs",
            "1",
            "--progress-interval",
            "0",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.time() + 60
    while time.time() < deadline and not server.stats().tables:
        time.sleep(0.2)
    proc.send_signal(signal.SIGTERM)
    out, err = proc.communicate(timeout=30)
    assert proc.returncode == 0, err
    done = [line for line in out.splitlines() if "done:" in line][0]
    sent = int(done.split("done: ")[1].split(" episodes")[0])
    assert sent >= 1 and f"{sent} acknowledged" in done
    assert server.table("FetchReach-v4").real_episodes == sent


def test_stats_cli_prints_json_and_a_table(replay_server):
    import json
    import subprocess

    from conftest import REPLAY_BIN

    server = replay_server()
    adder = EpisodeAdder(server.address)
    for i in range(2):
        adder.add(to_proto("FetchReach-v4", synthetic(i), "cli", 3, False))
    assert adder.close(timeout_s=20)
    out = subprocess.run(
        [
            str(REPLAY_BIN),
            "stats",
            "--addr",
            f"http://{server.address}",
            "--format",
            "json",
        ],
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert out.returncode == 0, out.stderr
    stats = json.loads(out.stdout)
    table = stats["tables"][0]
    assert (
        table["env_id"],
        table["real_episodes"],
        table["inserted_real_transitions"],
    ) == ("FetchReach-v4", 2, 100)
    assert table["actors"] == [
        {
            "actor_id": "cli",
            "episodes": 2,
            "transitions": 100,
            "eval_episodes": 0,
            "last_policy_version": 3,
        }
    ]
    text = subprocess.run(
        [str(REPLAY_BIN), "stats", "--addr", f"http://{server.address}"],
        capture_output=True,
        text=True,
        timeout=30,
    ).stdout
    assert "FetchReach-v4" in text and "actor cli" in text
    down = subprocess.run(
        [str(REPLAY_BIN), "stats", "--addr", "http://127.0.0.1:1"],
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert (
        down.returncode != 0
        and "cannot reach the replay server at http://127.0.0.1:1" in down.stderr
    )


def test_the_server_stops_cleanly_on_sigterm(replay_server):
    server = replay_server()
    adder = EpisodeAdder(server.address)
    adder.add(to_proto("FetchReach-v4", synthetic(0), "s", 0, False))
    assert adder.flush(20)
    assert server.stop() == 0, "SIGTERM ends open streams and exits 0"
    adder.close(timeout_s=0.5)


def test_actor_stops_when_the_learner_stays_away(replay_server):
    """With the paper's rate limiter an actor would otherwise wait for a learner forever."""
    server = replay_server(rate_limited=True)
    started = time.monotonic()
    r = run_actor_cli(
        "--env",
        "FetchReach-v4",
        "--replay",
        server.address,
        "--learner",
        "127.0.0.1:9",
        "--envs",
        "2",
        "--learner-grace",
        "4",
        timeout=120,
    )
    assert r.returncode == 5, r.stdout + r.stderr
    assert "unreachable for more than 4 s (--learner-grace)" in r.stderr
    assert "stopped without a learner" in r.stdout
    assert time.monotonic() - started < 60
    assert server.table("FetchReach-v4").real_episodes > 0


def test_store_survives_a_restart_with_data_dir(replay_server, tmp_path):
    data = tmp_path / "store"
    server = replay_server("--data-dir", str(data), "--ker-workspace-check", "false")
    r = run_actor_cli(
        "--env",
        "FetchPush-v4",
        "--replay",
        server.address,
        "--learner",
        "none",
        "--episodes",
        "3",
        "--envs",
        "1",
    )
    assert r.returncode == 0, r.stderr
    assert server.stop() == 0
    assert (
        any(data.glob("replay-*.ckpt"))
        and "replay checkpoint written" in server.log_path.read_text()
    )

    again = replay_server("--data-dir", str(data), port=server.port)
    t = again.table("FetchPush-v4")
    assert (t.real_episodes, t.augmented_episodes) == (3, 45)
    assert "store restored" in again.log_path.read_text()
