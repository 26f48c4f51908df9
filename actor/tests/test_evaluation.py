"""The eval actor's schedule (a round each time the real env steps reach a multiple of
--eval-every) and its log, against the real replay binary."""

import csv
import subprocess
import sys
import time

import numpy as np
from conftest import ROOT, run_actor_cli
from ker_actor.adder import EpisodeAdder
from ker_actor.synthetic import push_episode


def eval_actor(address: str, log, episodes: int) -> subprocess.Popen:
    return subprocess.Popen(
        [
            sys.executable,
            "-m",
            "ker_actor.cli",
            "--env",
            "FetchPush-v4",
            "--replay",
            address,
            "--learner",
            "none",
            "--eval",
            "--envs",
            "2",
            "--episodes",
            str(episodes),
            "--eval-every",
            "100",
            "--eval-log",
            str(log),
        ],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def logged(log) -> list[dict]:
    return list(csv.DictReader(open(log))) if log.exists() else []


def wait_rows(log, n: int, proc: subprocess.Popen) -> list[dict]:
    deadline = time.monotonic() + 120
    while len(logged(log)) < n:
        assert proc.poll() is None or len(logged(log)) >= n, proc.communicate()
        assert time.monotonic() < deadline, f"{n} rows never came: {logged(log)}"
        time.sleep(0.2)
    return logged(log)


def train(address: str, episodes: int, seed: int) -> None:
    """Stores `episodes` × 50 real training steps."""
    adder = EpisodeAdder(address)
    rng = np.random.default_rng(seed)
    for _ in range(episodes):
        adder.add(push_episode(rng, "train"))
    assert adder.flush(20)
    adder.close()


def test_rounds_follow_the_env_steps_and_a_restart_goes_on_from_the_log(replay_server, tmp_path):
    server = replay_server("--ker-workspace-check", "false")
    log = tmp_path / "eval.csv"
    proc = eval_actor(server.address, log, episodes=4)
    first = wait_rows(log, 1, proc)
    assert (
        first[0]["env_steps"],
        first[0]["scheduled_steps"],
        first[0]["episodes"],
    ) == ("0", "0", "2")
    time.sleep(2)
    assert len(logged(log)) == 1, "an eval round ran before the next 100 env steps were stored"
    train(server.address, 3, seed=1)  # 150 steps: the round due at 100 runs once, not twice
    rows = wait_rows(log, 2, proc)
    assert proc.wait(60) == 0, proc.communicate()
    # The round may start once the second episode is stored, before the third arrives.
    assert rows[1]["scheduled_steps"] == "100" and rows[1]["env_steps"] in (
        "100",
        "150",
    ), rows[1]
    assert server.table("FetchPush-v4").eval_episodes == 4

    again = eval_actor(server.address, log, episodes=2)
    time.sleep(3)
    assert len(logged(log)) == 2, "a restarted eval actor evaluated a threshold already logged"
    train(server.address, 1, seed=2)  # 200 steps
    rows = wait_rows(log, 3, again)
    assert again.wait(60) == 0
    assert [r["scheduled_steps"] for r in rows] == ["0", "100", "200"]
    assert all(0 <= float(r["success_rate"]) <= 1 and r["policy_version"] == "0" for r in rows)


def test_eval_flags_need_eval_and_a_sane_period():
    r = run_actor_cli("--eval-every", "5000")
    assert r.returncode == 2 and "--eval-every and --eval-log need --eval" in r.stderr
    r = run_actor_cli("--eval", "--eval-every", "-1")
    assert r.returncode == 2 and "--eval-every must be 0" in r.stderr
