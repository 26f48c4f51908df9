"""Actors and the stats CLI against a replay server that requires a token, in plain text
on loopback and over TLS: the right token delivers, a missing one stops the actor with exit
code 6 and a message that names the flag."""

import subprocess

from conftest import REPLAY_BIN, run_actor_cli
from support import certificates

EPISODES = (
    "--env",
    "FetchReach-v4",
    "--learner",
    "none",
    "--episodes",
    "2",
    "--envs",
    "1",
    "--actor-id",
    "a",
)


def test_token_required_by_the_server_is_sent_by_actors_and_the_cli(replay_server, tmp_path):
    token = tmp_path / "token"
    token.write_text("actor-token\n")
    server = replay_server("--token-file", str(token))

    r = run_actor_cli(*EPISODES, "--replay", server.address, "--token-file", str(token))
    assert r.returncode == 0, r.stderr
    assert "done: 2 episodes, 2 acknowledged" in r.stdout

    r = run_actor_cli(*EPISODES, "--replay", server.address)
    assert r.returncode == 6, r.stdout + r.stderr
    assert "refused this actor: authorization: missing" in r.stderr and "--token-file" in r.stderr

    stats = subprocess.run(
        [
            str(REPLAY_BIN),
            "stats",
            "--addr",
            f"http://{server.address}",
            "--token-file",
            str(token),
        ],
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert stats.returncode == 0 and "FetchReach-v4" in stats.stdout, stats.stderr
    denied = subprocess.run(
        [str(REPLAY_BIN), "stats", "--addr", f"http://{server.address}"],
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert denied.returncode != 0 and "authorization: missing" in denied.stderr, denied.stderr

    r = run_actor_cli(*EPISODES, "--replay", server.address, "--token-file", str(tmp_path / "nope"))
    assert r.returncode == 2 and "cannot read --token-file" in r.stderr


def test_actors_reach_a_tls_server_through_its_ca(replay_server, tmp_path):
    ca, cert, key = certificates(tmp_path)
    token = tmp_path / "token"
    token.write_text("tls-token")
    server = replay_server(
        "--tls-cert",
        str(cert),
        "--tls-key",
        str(key),
        "--token-file",
        str(token),
        tls_ca=ca,
    )
    r = run_actor_cli(
        *EPISODES,
        "--replay",
        server.address,
        "--token-file",
        str(token),
        "--tls-ca",
        str(ca),
    )
    assert r.returncode == 0, r.stderr
    assert "done: 2 episodes, 2 acknowledged" in r.stdout
