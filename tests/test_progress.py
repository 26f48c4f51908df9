"""scripts/progress.py, the live view scripts/run.sh shows: plain lines off a terminal, a
bar redrawn in place on one, with an ETA from the env-step rate; rows of a resumed run's
file are not shown again, and it ends with the learner."""

from __future__ import annotations

import io
import subprocess
import sys

from support import ROOT

sys.path.insert(0, str(ROOT / "scripts"))
import progress  # noqa: E402

HEADER = (
    "wall_s,env_steps,updates,policy_version,eval_episodes,eval_success,train_success,"
    "samples_per_insert,updates_per_s,wait_fraction\n"
)


def row(wall: float, steps: int, eval_success: str = "") -> str:
    return f"{wall},{steps},{steps // 4},1,10,{eval_success},0.1,200.0,25.0,0.01\n"


def follow(csv_path, mode: str, rows_while_running: list[str], monkeypatch) -> str:
    """progress.follow over csv_path while a stand-in learner lives: each of its waits
    between reads appends the next row, and once they are all in, the learner ends."""
    learner = subprocess.Popen(["sleep", "60"])
    pending = list(rows_while_running)

    def between_reads(_seconds: float) -> None:
        if pending:
            with open(csv_path, "a") as f:
                f.write(pending.pop(0))
        else:
            learner.kill()
            learner.wait()

    monkeypatch.setattr(progress.time, "sleep", between_reads)
    monkeypatch.setenv("COLUMNS", "120")
    args = progress.parse_args(
        [str(csv_path), "--max-env-steps", "10000", "--until-pid", str(learner.pid)]
        + ["--mode", mode]
    )
    out = io.StringIO()
    try:
        assert progress.follow(args, out) == 0
    finally:
        learner.kill()
        learner.wait()
    assert not pending, "it ended before the learner did"
    return out.getvalue()


def test_lines_carry_the_budget_eval_and_eta(tmp_path, monkeypatch):
    csv_path = tmp_path / "progress.csv"
    rows = [HEADER, row(10, 1000), row(20, 2000, "0.5"), row(30, 3000)]
    out = follow(csv_path, "lines", rows, monkeypatch)
    lines = out.splitlines()
    assert len(lines) == 3, out
    assert lines[0].startswith("1,000/10,000 env steps  10%"), lines[0]
    # 1,000 env steps per 10 s: 7,000 to go at the third row is 70 s.
    assert "ETA 1m10s" in lines[2] and "eval 0.50" in lines[2], lines[2]
    assert "eval 0.50" in lines[1] and "25 updates/s" in lines[1]
    assert "\r" not in out


def test_a_run_past_its_budget_says_the_budget_was_reached(tmp_path, monkeypatch):
    csv_path = tmp_path / "progress.csv"
    rows = [HEADER, row(10, 9000), row(20, 10000), row(30, 10750)]
    lines = follow(csv_path, "lines", rows, monkeypatch).splitlines()
    assert lines[0].startswith("9,000/10,000 env steps  90%  "), lines[0]
    for line in lines[1:]:
        assert " env steps: the 10,000 budget reached, stopping  " in line, line
        assert "/10,000" not in line and "ETA" not in line, line


def test_a_bar_is_redrawn_in_place_and_old_rows_are_not_shown(tmp_path, monkeypatch):
    csv_path = tmp_path / "progress.csv"
    csv_path.write_text(HEADER + row(10, 1000, "0.2") + row(20, 2000))
    out = follow(csv_path, "bar", [row(30, 5000)], monkeypatch)
    assert out.count("\r") == 1, repr(out)
    assert "[" in out and "#" * 10 in out and "5,000/10,000 env steps  50%" in out, repr(out)
    assert "eval 0.20" in out, "the last eval of the rows before it started"
    assert out.endswith("\n"), "the bar's line is ended when the learner stops"
