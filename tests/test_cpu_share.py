"""scripts/cpu_share.py, the wall-time breakdown scripts/run.sh records: a busy process tree
is charged its children's CPU, an idle one nearly none, the sampler ends when its processes
do, and the summary adds segments (a run and its resumption) up."""

from __future__ import annotations

import csv
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "scripts"))
import cpu_share  # noqa: E402

BUSY_S = 1.5
# A shell whose child, not the shell itself, burns BUSY_S of CPU time (not of wall time,
# which a loaded machine stretches): the role's process tree counts.
SPIN = f"import time\nwhile time.process_time() < {BUSY_S}: pass"
BUSY = ["sh", "-c", f"{sys.executable} -c '{SPIN}'; sleep 0.5"]
IDLE_S = BUSY_S + 1.5
IDLE = ["sleep", str(IDLE_S)]


def sampler_cmd(out: Path, interval_s: float, **roles: int) -> list[str]:
    script = str(ROOT / "scripts" / "cpu_share.py")
    pids = [f"{role}={pid}" for role, pid in roles.items()]
    return [sys.executable, script, "sample", str(out), "--interval-s", str(interval_s), *pids]


def rows(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


def test_a_busy_tree_is_charged_its_children_and_an_idle_one_nothing(tmp_path):
    out = tmp_path / "cpu.csv"
    busy, idle = subprocess.Popen(BUSY), subprocess.Popen(IDLE)
    started = time.monotonic()
    sampler = subprocess.run(sampler_cmd(out, 0.2, busy=busy.pid, idle=idle.pid), timeout=30)
    took = time.monotonic() - started
    busy.wait(), idle.wait()
    assert sampler.returncode == 0
    # It stopped by itself once both had ended, not at the first.
    assert IDLE_S - 0.1 < took < IDLE_S + 5
    last = {r["role"]: r for r in rows(out)}
    assert float(last["busy"]["cpu_s"]) >= 0.6 * BUSY_S, last
    assert float(last["idle"]["cpu_s"]) < 0.2, last
    # The shell and its python child were both seen.
    assert max(int(r["processes"]) for r in rows(out) if r["role"] == "busy") >= 2


def test_sigterm_takes_a_last_sample_and_the_summary_adds_segments(tmp_path):
    out = tmp_path / "cpu.csv"
    for _ in range(2):
        sleeper = subprocess.Popen(["sleep", "30"])
        sampler = subprocess.Popen(sampler_cmd(out, 60, sleeper=sleeper.pid))
        time.sleep(1.0)
        sampler.terminate()
        assert sampler.wait(timeout=10) == 0
        sleeper.kill(), sleeper.wait()
        time.sleep(1.1)  # segments are named by the second they start in
    got = rows(out)
    assert [r["wall_s"] != "0.0" for r in got].count(True) == 2, got
    assert len({r["segment"] for r in got}) == 2
    wall, shares = cpu_share.summarise(out, cores=2)
    assert wall == pytest.approx(2.0, abs=0.5)
    assert [s.role for s in shares] == ["sleeper"]
    text = cpu_share.summary(out, cores=2)
    assert "| sleeper |" in text and "(other or idle)" in text


def test_a_role_that_is_not_role_equals_pid_is_refused():
    with pytest.raises(SystemExit, match="ROLE=PID"):
        cpu_share.parse_roles(["learner:12"])


def test_a_core_count_below_one_is_refused_by_the_command_line(tmp_path):
    # Once a ZeroDivisionError in the summary.
    (tmp_path / "cpu.csv").write_text("segment,role,pid,cpu_s,wall_s\n1,replay,1,0.5,5\n")
    r = subprocess.run(
        [
            sys.executable,
            str(ROOT / "scripts" / "cpu_share.py"),
            "summary",
            str(tmp_path / "cpu.csv"),
            "--cores",
            "0",
        ],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 2 and "at least one core, not 0" in r.stderr, r.stderr
