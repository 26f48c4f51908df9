"""The whole system through the README's main command: FetchReach-v4 learns to >= 0.95
eval success within a few minutes, leaving its CSV, curve and checkpoint, and Ctrl-C-style
shutdown leaves no process behind; then it resumes, over the shared-memory transport."""

from __future__ import annotations

import csv
import importlib.util
import os
import shutil
import signal
import socket
import subprocess
import time
from pathlib import Path

import pytest
import tomllib
from safetensors.numpy import load_file
from support import ROOT, Processes, free_port, listening, wait_for
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

LEARNER_BIN = ROOT / "target" / "release" / "learner"


def run_reach(
    run_dir: Path, replay_port: int, learner_port: int, *extra: str, learner: tuple = ()
) -> None:
    r = subprocess.run(
        [
            str(ROOT / "scripts" / "run.sh"),
            "--env",
            "FetchReach-v4",
            "--actors",
            "1",
            "--max-env-steps",
            "40000",
            "--stop-at-eval-success",
            "0.95",
            "--run-dir",
            str(run_dir),
            "--replay-port",
            str(replay_port),
            "--learner-port",
            str(learner_port),
            *extra,
            "--",
            "--log-interval-s",
            "5",
            *learner,
        ],
        capture_output=True,
        text=True,
        timeout=600,
        cwd=ROOT,
    )
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]


def test_fetch_reach_learns_end_to_end_and_resumes(tmp_path):
    run_dir = tmp_path / "reach"
    replay_port, learner_port = free_port(), free_port()
    run_reach(
        run_dir,
        replay_port,
        learner_port,
        "--seed",
        "3",
        "--replay-arg=--her-future-p=0.7",
        "--final-eval",
        "20",
    )
    # The resolved configuration: every process's command line with the one seed, the
    # replay flag passed through (and taken: the server logs its configuration), the task
    # table and the learner's hyper-parameters.
    commands = (run_dir / "config" / "commands.sh").read_text().splitlines()
    processes = [line for line in commands if not line.startswith("#")]
    assert len(processes) == 4, commands
    assert all("--seed" in line for line in processes), processes
    assert (
        "--her-future-p=0.7" in processes[0]
        and "future_p: 0.7" in (run_dir / "replay.log").read_text()
    )
    assert 'env_id = "FetchReach-v4"' in (run_dir / "config" / "tasks.toml").read_text()
    learner = tomllib.loads((run_dir / "config" / "learner.toml").read_text())
    assert abs(learner["gamma"] - 0.98) < 1e-6 and learner["batch_size"] == 256
    rows = list(csv.DictReader(open(run_dir / "progress.csv")))
    evals = [float(row["eval_success"]) for row in rows if row["eval_success"]]
    assert evals and max(evals) >= 0.95, rows
    assert int(rows[-1]["env_steps"]) <= 40000 and int(rows[-1]["updates"]) > 0
    assert (run_dir / "curve.png").stat().st_size > 1000
    assert (run_dir / "checkpoints" / "LATEST").exists()
    # The policy leaves the system: exported at the last checkpoint, scored by ker-actor
    # evaluate alone, and `learner export` writes the same tensors from the checkpoint.
    final = list(csv.DictReader(open(run_dir / "final-eval.csv")))
    assert len(final) == 1 and final[0]["episodes"] == "20", final
    # The last checkpoint is a few updates past the eval that stopped the run, and a learnt
    # FetchReach policy's 20-episode score still varies: the bound is one that an untrained
    # policy cannot reach, not the stopping eval's.
    assert float(final[0]["success_rate"]) >= 0.5, final
    exported = tmp_path / "exported.safetensors"
    subprocess.run(
        [str(LEARNER_BIN), "export", "--checkpoint", str(run_dir), "--out", str(exported)],
        check=True,
        capture_output=True,
    )
    ours, theirs = load_file(run_dir / "policy.safetensors"), load_file(exported)
    assert ours.keys() == theirs.keys() and "layers.3.weight" in ours
    assert all((ours[k] == theirs[k]).all() for k in ours)
    assert ours["layers.0.weight"].shape == (10 + 3, 256)
    # TensorBoard: the learner's losses and diagnostics, the actors' episode statistics.
    learner_events = EventAccumulator(str(run_dir / "tensorboard" / "learner"))
    learner_events.Reload()
    tags = set(learner_events.Tags()["scalars"])
    assert {
        "loss/critic", "loss/actor", "q/mean", "q/target_mean", "grad_norm/critic",
        "grad_norm/actor", "learner/updates_per_s", "replay/samples_per_insert",
        "success/eval", "success/train",
    } <= tags, tags  # fmt: skip
    assert max(e.value for e in learner_events.Scalars("success/eval")) >= 0.95
    assert all(e.value > 0 for e in learner_events.Scalars("grad_norm/critic"))
    actor_events = EventAccumulator(str(run_dir / "tensorboard" / "train"))  # --actors 1
    actor_events.Reload()
    assert {"actor/success", "actor/return", "actor/policy_lag"} <= set(
        actor_events.Tags()["scalars"]
    )
    if importlib.util.find_spec("torch"):  # KER_NO_SB3=1 leaves torch out
        from safetensors.torch import load_file as load_torch

        assert tuple(load_torch(exported)["layers.0.weight"].shape) == (10 + 3, 256)
    assert not listening(replay_port) and not listening(learner_port), "every service stopped"
    leftover = subprocess.run(
        ["pgrep", "-f", f"127.0.0.1:{replay_port}"], capture_output=True, text=True
    ).stdout
    assert leftover == "", f"orphan processes: {leftover}"

    # The learner continues from its checkpoint: same curve file, clock and versions go on;
    # this time the actors hand their episodes over iceoryx2 shared memory.
    run_reach(
        run_dir, replay_port, learner_port, "--resume", "--transport", "shm", "--final-eval", "0"
    )
    assert "shared-memory listener ready" in (run_dir / "replay.log").read_text()
    assert "resumed from checkpoint" in (run_dir / "learner.log").read_text()
    more = list(csv.DictReader(open(run_dir / "progress.csv")))
    assert len(more) > len(rows)
    assert float(more[-1]["wall_s"]) > float(rows[-1]["wall_s"])
    assert int(more[-1]["policy_version"]) > int(rows[-1]["policy_version"])


def test_tqc_learns_fetch_reach_through_the_same_system(tmp_path):
    """`learner --algo tqc` behind the same actors, replay server and tools: the actors
    sample the policy's distribution, the eval actor and ker-actor evaluate act with its
    mean, and the exported file says which algorithm made it."""
    run_dir = tmp_path / "reach-tqc"
    ports = free_port(), free_port()
    run_reach(run_dir, *ports, "--seed", "3", "--final-eval", "20", learner=("--algo", "tqc"))
    learner = tomllib.loads((run_dir / "config" / "learner.toml").read_text())
    assert (learner["algo"], learner["critics"], learner["quantiles"]) == ("tqc", 2, 25)
    rows = list(csv.DictReader(open(run_dir / "progress.csv")))
    assert max(float(r["eval_success"]) for r in rows if r["eval_success"]) >= 0.95, rows
    final = list(csv.DictReader(open(run_dir / "final-eval.csv")))
    assert float(final[0]["success_rate"]) >= 0.5, final
    from safetensors import safe_open

    with safe_open(str(run_dir / "policy.safetensors"), framework="np") as f:
        assert f.metadata()["algorithm"] == "tqc"
        assert f.get_tensor("log_std.weight").shape == (256, 4)
    events = EventAccumulator(str(run_dir / "tensorboard" / "learner"))
    events.Reload()
    assert {"entropy/alpha", "entropy/log_prob_mean"} <= set(events.Tags()["scalars"])
    # Resuming it as DDPG is refused, naming the algorithm.
    r = subprocess.run(
        [str(LEARNER_BIN), "--resume", "--run-dir", str(run_dir), "--env", "FetchReach-v4"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode != 0 and 'algo = "tqc" (asked: "ddpg")' in r.stderr, r.stderr


def test_a_mujoco_release_that_is_no_version_number_is_refused_before_anything_starts(
    tmp_path,
):
    run_dir = tmp_path / "never"
    r = subprocess.run(
        [
            str(ROOT / "scripts" / "run.sh"),
            "--mujoco",
            "../3.11",
            "--run-dir",
            str(run_dir),
        ],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=ROOT,
    )
    assert r.returncode == 2
    assert "--mujoco takes a release number such as 2.3.7, not ../3.11" in r.stderr
    assert not run_dir.exists()


@pytest.mark.parametrize(
    ("learner_args", "message", "fix"),
    [
        (["--env", "NoSuch-v0"], 'unknown env "NoSuch-v0"', "check --env"),
        (
            ["--env", "FetchPush-v4", "--set", "batch_size=70000"],
            "more than the server's limit",
            "--max-batch-size",
        ),
    ],
)
def test_a_learner_the_replay_server_will_never_serve_stops_saying_what_to_fix(
    tmp_path, learner_args, message, fix
):
    # It used to ask again every 5 s for ever, "waiting for the first batch".
    replay_port = free_port()
    with Processes(tmp_path) as procs:
        procs.start(
            "replay",
            [
                str(ROOT / "target" / "release" / "replay"),
                "serve",
                "--listen",
                f"127.0.0.1:{replay_port}",
            ],
        )
        wait_for("the replay server", lambda: listening(replay_port), timeout_s=30)
        r = subprocess.run(
            [
                str(LEARNER_BIN),
                "--replay",
                f"http://127.0.0.1:{replay_port}",
                "--listen",
                f"127.0.0.1:{free_port()}",
                "--run-dir",
                str(tmp_path / "run"),
                *learner_args,
            ],
            capture_output=True,
            text=True,
            timeout=60,
            env={**os.environ, "RUST_BACKTRACE": "0"},
        )
    assert r.returncode == 1, r.stderr[-2000:]
    last = r.stderr.strip().splitlines()[-1]
    assert last.startswith("Error: the replay server at") and message in last and fix in last, last


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--actors", "0"], "--actors takes a number of training actor processes, a whole"),
        (["--envs", "two"], "--envs takes a number of envs per actor process, a whole number"),
        (["--max-env-steps", "1e5"], "--max-env-steps takes a number of real env steps"),
        (["--replay-port", "70000"], "--replay-port takes a port, a whole number from 1 to 65535"),
        (["--replay-port", "50061", "--learner-port", "50061"], "ports must differ"),
        (["--env"], "run.sh: --env takes a value"),
    ],
)
def test_a_mistaken_option_is_refused_by_name_before_anything_starts(tmp_path, args, message):
    run_dir = tmp_path / "never"
    # Ports of its own (the case's own come after them and win) and no build, so that an
    # option the checks let through fails alone.
    ports = ["--replay-port", str(free_port()), "--learner-port", str(free_port())]
    r = subprocess.run(
        [str(ROOT / "scripts" / "run.sh"), "--run-dir", str(run_dir), *ports, *args],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=ROOT,
        env={**os.environ, "KER_SKIP_BUILD": "1"},
    )
    assert r.returncode == 2 and message in r.stderr, r.stderr
    assert not run_dir.exists()


def test_relative_run_folder_and_task_file_are_from_the_callers_folder(tmp_path):
    (tmp_path / "old" / "checkpoints" / "checkpoint-000000001000").mkdir(parents=True)

    def run(*args: str) -> subprocess.CompletedProcess:
        return subprocess.run(
            [str(ROOT / "scripts" / "run.sh"), *args],
            capture_output=True,
            text=True,
            timeout=60,
            cwd=tmp_path,
            env={**os.environ, "KER_SKIP_BUILD": "1"},
        )

    r = run("--run-dir", "old")
    assert r.returncode == 2 and f"{tmp_path}/old holds a run's checkpoints" in r.stderr, r.stderr
    r = run("--tasks", "mine.toml", "--run-dir", "new")
    assert r.returncode == 2 and f"--tasks {tmp_path}/mine.toml: no such file" in r.stderr
    assert not (tmp_path / "new").exists() and not (ROOT / "new").exists()


def test_a_port_in_use_is_refused_before_the_run_would_feed_another_run(tmp_path):
    with socket.create_server(("127.0.0.1", 0)) as other:
        port = other.getsockname()[1]
        r = subprocess.run(
            [
                str(ROOT / "scripts" / "run.sh"),
                "--env",
                "FetchReach-v4",
                "--run-dir",
                str(tmp_path / "run"),
                "--replay-port",
                str(free_port()),
                "--learner-port",
                str(port),
            ],
            capture_output=True,
            text=True,
            timeout=120,
            cwd=ROOT,
            env={**os.environ, "KER_SKIP_BUILD": "1"},
        )
    assert r.returncode == 2, r.stderr
    assert f"port {port} is in use (another run?): give --learner-port another number" in r.stderr
    assert not (tmp_path / "run" / "replay.log").exists(), "no server was started"


def test_resuming_needs_a_run_folder_and_a_run_folder_with_checkpoints_needs_resume(tmp_path):
    def run(*args: str) -> subprocess.CompletedProcess:
        # Ports of its own and no build, so that a run the guard let through fails alone;
        # its process group is stopped if it runs on.
        ports = ["--replay-port", str(free_port()), "--learner-port", str(free_port())]
        cmd = [str(ROOT / "scripts" / "run.sh"), "--env", "FetchReach-v4", *ports, *args]
        env = {**os.environ, "KER_SKIP_BUILD": "1"}
        p = subprocess.Popen(
            cmd, cwd=ROOT, env=env, text=True, start_new_session=True,
            stdout=subprocess.PIPE, stderr=subprocess.PIPE,
        )  # fmt: skip
        try:
            out, err = p.communicate(timeout=30)
        except subprocess.TimeoutExpired:
            os.killpg(p.pid, signal.SIGKILL)
            out, err = p.communicate()
        return subprocess.CompletedProcess(cmd, p.returncode, out, err)

    before = set((ROOT / "runs").glob("*"))
    r = run("--resume")
    made = set((ROOT / "runs").glob("*")) - before
    for folder in made:
        shutil.rmtree(folder)
    assert r.returncode == 2 and "--resume goes on with a run: add --run-dir DIR" in r.stderr
    assert not made, "no run folder is made"
    old = tmp_path / "old"
    (old / "checkpoints" / "checkpoint-000000001000").mkdir(parents=True)
    r = run("--run-dir", str(old))
    assert r.returncode == 2, r.stderr
    assert f"{old} holds a run's checkpoints: add --resume to go on with it" in r.stderr
    assert sorted(p.name for p in old.iterdir()) == ["checkpoints"], "nothing started"


def test_run_sh_goes_on_as_it_was_read_when_its_file_changes_under_it(tmp_path):
    # bash reads a script as it runs it, so run.sh changed in place under a running run (an
    # editor writing in place) went on from a shifted offset: once it died before the final
    # evaluation with "onds: command not found". Its body is one block, read whole first.
    text = (ROOT / "scripts" / "run.sh").read_text()
    first = "\nset -euo pipefail\n"
    assert first in text
    copy = tmp_path / "scripts" / "run.sh"
    copy.parent.mkdir()
    copy.write_text(text.replace(first, first + "sleep 3\n", 1))
    run = subprocess.Popen(
        ["bash", str(copy), "--mujoco", "../x"], stderr=subprocess.PIPE, text=True
    )
    time.sleep(1)
    # The same file (same inode) rewritten: a script read as it goes would land in the
    # comments and reach `exit 9`.
    copy.write_text("#\n" * 5000 + "exit 9\n")
    _, err = run.communicate(timeout=30)
    assert run.returncode == 2, (run.returncode, err)
    assert "--mujoco takes a release number such as 2.3.7, not ../x" in err
