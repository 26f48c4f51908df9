"""The learning matrix's bookkeeping through the real system on FetchReach: an entry
stopped midway is packed into the results folder, resumed from there in an empty state
folder (a fresh clone), finished without repeating an eval, reported, and skipped by the
next clone."""

from __future__ import annotations

import csv
import dataclasses
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from support import free_port

ROOT = Path(__file__).resolve().parents[1]
PYTHON = ROOT / ".venv" / "bin" / "python"
# matrix.py's own main over one small FetchReach entry (an eval round every 1,000 steps).
MAIN = (
    "import sys; sys.path.insert(0, 'scripts'); import matrix; "
    "matrix.MATRIX[:] = "
    "[matrix.Entry('reach', 'FetchReach-v4', 'ker-ger', 4000, 0.9, 4000, epoch=1000)]; "
    "matrix.main()"
)


def matrix(state: Path, results: Path, *extra: str) -> subprocess.Popen:
    args = [
        "--state-dir",
        str(state),
        "--results-dir",
        str(results),
        "--replay-port",
        str(free_port()),
        "--learner-port",
        str(free_port()),
        *extra,
    ]
    return subprocess.Popen(
        [str(PYTHON), "-c", MAIN, *args],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env={**os.environ, "KER_SKIP_BUILD": "1"},
    )


def scheduled(path: Path) -> list[int]:
    return [int(r["scheduled_steps"]) for r in csv.DictReader(open(path))] if path.exists() else []


def test_an_entry_stopped_midway_resumes_from_its_pack_and_is_reported(tmp_path):
    state, results = tmp_path / "state", tmp_path / "results"
    readme = (ROOT / "README.md").read_text()
    first = matrix(state, results)
    deadline = time.monotonic() + 240
    while not any(s >= 2000 for s in scheduled(state / "reach" / "eval.csv")):
        assert first.poll() is None, first.communicate()[0][-3000:]
        assert time.monotonic() < deadline, "no eval at 2,000 steps"
        time.sleep(0.5)
    first.send_signal(signal.SIGTERM)
    out = first.communicate(timeout=120)[0]
    assert first.returncode == 130, out[-3000:]
    packed = results / "reach" / "state"
    assert "packed into" in out and (packed / "replay" / "replay.ckpt").exists(), out[-3000:]
    assert (packed / "checkpoints" / "LATEST").exists()
    before = scheduled(results / "reach" / "eval.csv")
    assert before[-1] < 4000

    fresh = tmp_path / "fresh-clone-state"
    again = matrix(fresh, results)
    out = again.communicate(timeout=400)[0]
    assert again.returncode == 0, out[-3000:]
    assert "resuming from" in out, out[-3000:]
    learner_log = (fresh / "reach" / "learner.log").read_text()
    assert "resumed from checkpoint" in learner_log
    assert "replay checkpoint restored" in (fresh / "reach" / "replay.log").read_text()
    after = scheduled(results / "reach" / "eval.csv")
    assert after[: len(before)] == before and after[-1] >= 4000
    assert len(set(after)) == len(after), f"an eval was repeated: {after}"
    assert not packed.exists(), "a finished entry keeps no pack"

    page = (results / "README.md").read_text()
    assert "| reach | KER + GER |" in page and "≥ 0.9 by 4,000" in page, page
    assert (results / "fetchreach-v4.png").stat().st_size > 1000
    # Another fresh clone finds the entry done from the results alone, and runs nothing.
    third = matrix(tmp_path / "third-clone-state", results)
    out = third.communicate(timeout=60)[0]
    assert third.returncode == 0 and "reach: done, skipped" in out, out[-3000:]
    assert (ROOT / "README.md").read_text() == readme, "a scratch results folder left it alone"


def test_an_entry_on_another_mujoco_runs_its_actors_on_that_release_and_the_rest_on_the_pin():
    sys.path.insert(0, str(ROOT / "scripts"))
    import matrix

    state = Path("runs/matrix")
    other = next(e for e in matrix.MATRIX if e.mujoco)
    cmd = other.command(state, resume=False)
    assert cmd[cmd.index("--mujoco") + 1] == other.mujoco
    assert all(
        "--mujoco" not in e.command(state, resume=True) for e in matrix.MATRIX if not e.mujoco
    )


def test_the_plot_reads_every_curve_format_it_is_given(tmp_path):
    sys.path.insert(0, str(ROOT / "scripts"))
    import plot

    formats = {
        "eval.csv": "env_steps,scheduled_steps,policy_version,episodes,successes,success_rate,"
        "unix_time\n5012,5000,9,10,3,0.3000,1.0\n",
        "progress.csv": "wall_s,env_steps,updates,eval_success\n1.0,4000,10,\n2.0,5000,20,0.3\n",
        "reference.csv": "epoch,env_steps,test_success,train_success,critic_loss,wall_s\n"
        "1,5000,0.3,0.1,0.01,48\n",
        "sb3-eval.csv": "env_steps,success_rate,eval_episodes,wall_s,env_steps_per_s\n"
        "5000,0.3,20,1034.7,4.9\n",
    }
    for name, text in formats.items():
        (tmp_path / name).write_text(text)
        assert plot.read(tmp_path / name) == ([5000], [0.3]), name


def write_evals(folder: Path, successes: list[float], every: int = 5000) -> Path:
    """An eval.csv with one round every `every` steps, from `every` on."""
    folder.mkdir(parents=True)
    lines = ["env_steps,scheduled_steps,policy_version,episodes,successes,success_rate,unix_time"]
    for i, v in enumerate(successes, 1):
        lines.append(f"{i * every},{i * every},{i},10,{round(v * 10)},{v},0")
    (folder / "eval.csv").write_text("\n".join(lines) + "\n")
    return folder


def write_final(folder: Path, successes: int) -> None:
    """A final-eval.csv: the final policy's `successes` in 100 episodes."""
    (folder / "final-eval.csv").write_text(
        "policy,env_id,policy_version,updates,episodes,successes\n"
        f"p,FetchPush-v4,9,9,100,{successes}\n"
    )


def test_seeds_run_with_their_own_seed_and_flags_and_are_summarised(tmp_path):
    sys.path.insert(0, str(ROOT / "scripts"))
    import matrix

    entry = matrix.Entry(
        "ab", "FetchPush-v4", "ker-ger", 10_000, seeds=3, flags=("--replay-arg=--ger-copies=1",)
    )
    runs = matrix.expand([entry])
    assert [r.name for r in runs] == ["ab", "ab-seed1", "ab-seed2"]
    assert [r.group for r in runs] == ["ab"] * 3
    cmds = [r.command(tmp_path, resume=False) for r in runs]
    assert "--seed" not in cmds[0], "seed 0 keeps the command the older runs had"
    assert [c[c.index("--seed") + 1] for c in cmds[1:]] == ["1", "2"]
    assert all("--replay-arg=--ger-copies=1" in c for c in cmds)
    assert [r.name for r in matrix.expand([entry], seeds=2)] == ["ab", "ab-seed1"]

    # Three seeds' eval rounds, all at the budget, one of them without the last round: the
    # summary covers the shared steps.
    curves = {"ab": [0.1, 0.6, 0.9], "ab-seed1": [0.0, 0.5, 0.8], "ab-seed2": [0.2, 0.9]}
    for name, successes in curves.items():
        write_final(write_evals(tmp_path / "state" / name, successes), 71)
    section = "\n".join(matrix.seed_section(runs, tmp_path / "state", tmp_path))
    assert "ab: KER + GER, 3 seeds" in section, section
    assert "| 5,000 | 10,000 |" in section and "15,000" not in section.split("\n- ")[0]
    assert "| mean [95 % bootstrap] | 0.10 [0.00, 0.20] | 0.67 [0.50, 0.90] |" in section
    assert "- steps to 0.5: 10,000 (10,000–10,000)" in section
    assert "- steps to 0.9: 12,500 (10,000–15,000), 1 of 3 not" in section
    assert "per seed: 0.71, 0.71, 0.71" in section
    assert (tmp_path / "ab-seeds.png").stat().st_size > 1000
    # A call that runs fewer seeds (--seeds 1) still reports the entry's three.
    trimmed = (
        "import sys; sys.path.insert(0, 'scripts'); import matrix; "
        "matrix.MATRIX[:] = [matrix.Entry('ab', 'FetchPush-v4', 'ker-ger', 10_000, seeds=3)]; "
        "matrix.main()"
    )
    args = ["--report", "--seeds", "1", "--state-dir", str(tmp_path / "state")]
    args += ["--results-dir", str(tmp_path / "page")]
    subprocess.run([str(PYTHON), "-c", trimmed, *args], cwd=ROOT, check=True, capture_output=True)
    assert "ab: KER + GER, 3 seeds" in (tmp_path / "page" / "README.md").read_text()
    # A run with --seeds 4 left a fourth seed: the page reports it, and so does a fresh
    # clone's page, whose state folder has only the results' CSVs.
    write_evals(tmp_path / "state" / "ab-seed3", [0.3, 0.7, 1.0])
    subprocess.run([str(PYTHON), "-c", trimmed, *args], cwd=ROOT, check=True, capture_output=True)
    page = (tmp_path / "page" / "README.md").read_text()
    assert "ab: KER + GER, 4 seeds" in page and "ab-seed3/eval.csv" in page, page
    fresh = ["--report", "--state-dir", str(tmp_path / "fresh"), "--results-dir"]
    fresh.append(str(tmp_path / "page"))
    subprocess.run([str(PYTHON), "-c", trimmed, *fresh], cwd=ROOT, check=True, capture_output=True)
    assert (tmp_path / "fresh" / "ab-seed3" / "eval.csv").exists()
    assert "ab: KER + GER, 4 seeds" in (tmp_path / "page" / "README.md").read_text()

    # A seed still short of the budget is named but not counted, so it does not cut the
    # finished seeds' shared steps short; the task plot draws it on its own.
    running = tmp_path / "running"
    for name, successes in (("ab", [0.1, 0.6, 0.9]), ("ab-seed1", [0.0, 0.5, 0.8])):
        write_evals(running / name, successes)
    write_evals(running / "ab-seed2", [0.2])
    section = "\n".join(matrix.seed_section(runs, running, tmp_path))
    assert "ab: KER + GER, 2 seeds finished" in section, section
    assert "Still running, not counted: ab-seed2 (last eval at 5,000)." in section
    assert "| 5,000 | 10,000 | 15,000 |" in section
    lines = matrix.task_curves(runs, running)
    assert [label for *_, label in lines] == [
        "KER + GER, mean of 2 finished seeds",
        "KER + GER, seed 2",
    ]
    assert lines[0][0] == [5000, 10000, 15000] and lines[0][1] == pytest.approx([0.05, 0.55, 0.85])


def test_an_ablation_is_tabulated_over_finished_seeds_and_its_order_is_judged(
    tmp_path, monkeypatch
):
    sys.path.insert(0, str(ROOT / "scripts"))
    import matrix

    state = tmp_path / "state"
    ker = matrix.ABLATIONS[0]
    assert [name for _, name in ker.levels] == [
        "push-ker1",
        "push-ker2",
        "push-ker4",
        "push-ker8",
        "push-default",
    ]
    # Evals every 20,000 steps to the 60,000 budget; one of push-ker2's seeds has not reached
    # the budget, so it does not count.
    write_evals(state / "push-ker1", [0.0, 0.2, 0.4], every=20_000)
    write_evals(state / "push-ker1-seed1", [0.2, 0.4, 0.6], every=20_000)
    write_evals(state / "push-ker2", [0.1, 0.5, 0.9], every=20_000)
    write_evals(state / "push-ker2-seed1", [0.0, 0.0], every=20_000)
    write_evals(state / "push-default", [0.3, 0.6, 0.9], every=20_000)
    write_final(state / "push-ker1-seed1", 64)
    section = "\n".join(matrix.ablation_section(ker, state, tmp_path))
    assert "1 of 2 not | not reached | –, 0.64 |" in section, "final evals per seed"
    assert "| 1 | 2 | 0.30 (0.20–0.40) | 0.30 | 60,000 (60,000–60,000), 1 of 2 not |" in section
    assert "| 2 | 1 | 0.50 (0.50–0.50) |" in section, section
    assert "| 4 | 0 | not run yet |" in section
    assert "| 16, the default | 1 | 0.60 (0.60–0.60) | 0.60 |" in section
    assert "3 of 5 settings have finished; the order is judged once all have." in section
    assert "100-episode success" not in section, "no verdict on finals while some are missing"
    assert (tmp_path / "ablation-push-ker1.png").stat().st_size > 1000

    # Once every setting's seeds have final evals at the budget, the order is judged on them too.
    sample = matrix.ABLATIONS[2]
    write_evals(state / "push-ker-at-sample", [0.1, 0.2, 0.3], every=20_000)
    write_final(state / "push-ker-at-sample", 30)
    section = "\n".join(matrix.ablation_section(sample, state, tmp_path))
    assert "100-episode success" not in section, "the default's final is missing"
    write_final(state / "push-default", 90)
    section = "\n".join(matrix.ablation_section(sample, state, tmp_path))
    assert (
        "The final policies' mean 100-episode success: at insert, the default "
        "0.90, at sample 0.30 (+0.60 for at insert, the default)." in section
    ), section

    # A default whose runs go on past the budget is cut there, its finals not counted: they
    # are another budget's. It counts as many seeds as the settings have (2): seed 2 is out.
    write_evals(state / "push-ker-ger", [0.3, 0.6, 0.9, 1.0], every=20_000)
    write_evals(state / "push-ker-ger-seed2", [1.0, 1.0, 1.0], every=20_000)
    write_final(state / "push-ker-ger", 95)
    longer = dataclasses.replace(ker, levels=ker.levels[:-1] + (("16", "push-ker-ger"),))
    section = "\n".join(matrix.ablation_section(longer, state, tmp_path))
    assert "| 16 | 1 | 0.60 (0.60–0.60) | 0.60 |" in section, "cut at 60,000"
    assert "| – (its runs go on to 100,000) |" in section, "the default's final is past 60,000"

    scores = [("1", 0.3), ("2", 0.5), ("4", 0.6)]
    assert "rises with every setting (1 → 2: +0.20, 2 → 4: +0.10)" in matrix.ordering(ker, scores)
    scores = [("1", 0.3), ("2", 0.5), ("4", 0.4)]
    assert "not monotonic: it falls from 2 to 4" in matrix.ordering(ker, scores)
    scores = [("1", 0.3), ("2", 0.5), ("4", 0.501)]
    assert "never falls, but is flat from 2 to 4" in matrix.ordering(ker, scores)
    text = matrix.ordering(sample, [("at sample", 0.25), ("at insert, the default", 0.5)])
    assert "(+0.25 for at insert, the default)" in text
    text = matrix.ordering(ker, [("1", 0.3), ("2", 0.5)], matrix.FINAL_MEASURE)
    assert text.startswith("The final policies' mean 100-episode success rises")

    # Ablation-only entries stay out of the task's plot and list; compute counts every run.
    (state / "push-ker1" / "progress.csv").write_text("wall_s,env_steps\n1800,60000\n")
    (state / "push-ker-ger" / "progress.csv").write_text("wall_s,env_steps\n5400,80000\n")
    page = matrix.report(state, tmp_path / "results").read_text()
    push = page.split("## FetchPush-v4")[1].split("## The paper's ablations")[0]
    assert "push-ker1/eval.csv" not in push and "push-ker-ger/eval.csv" in push
    assert "push-default/eval.csv" not in push, "the ablations' default is theirs alone"
    assert "Total compute: 2 runs, 2.0 hours" in page and "current learner: 2, 2.0 hours" in page

    # A matrix with the default's entry but none of the settings' has no ablation section.
    headline_only = [e for e in matrix.MATRIX if e.name == "push-ker-ger"]
    monkeypatch.setattr(matrix, "MATRIX", headline_only)
    page = matrix.report(state, tmp_path / "trimmed").read_text()
    assert "push-ker-ger/eval.csv" in page and "## The paper's ablations" not in page


def test_the_readme_table_quotes_the_finished_seeds_of_the_current_learner(tmp_path):
    sys.path.insert(0, str(ROOT / "scripts"))
    import matrix

    state = tmp_path / "state"
    # Two seeds of push-ker-ger have finished (100,000 steps), the third is midway.
    for name, curve, final, wall in (
        ("push-ker-ger", [0.1, 0.8, 0.9, 1.0, 1.0], 96, 2220),
        ("push-ker-ger-seed1", [0.0, 0.5, 0.7, 0.9, 1.0], 100, 1860),
        ("push-ker-ger-seed2", [0.0, 1.0], None, 600),
    ):
        folder = write_evals(state / name, curve, every=25_000)
        (folder / "progress.csv").write_text(f"wall_s,env_steps\n{wall},100000\n")
        if final is not None:
            write_final(folder, final)
    readme = tmp_path / "README.md"
    readme.write_text(
        f"# x\n\nbefore\n{matrix.HEADLINE_BEGIN}\nold\n{matrix.HEADLINE_END}\nafter\n"
    )
    matrix.write_headline(readme, state)
    text = readme.read_text()
    assert "old" not in text and text.startswith("# x\n\nbefore\n") and text.endswith("after\n")
    row = next(line for line in text.splitlines() if line.startswith("| FetchPush-v4"))
    assert row == (
        "| FetchPush-v4 | [KER + GER](results/matrix/README.md) | 2 of 5 "
        "| 75,000 (50,000–100,000) | 87,500 (75,000–100,000) | 0.96, 1.00 | 37, 31 min "
        "| ITER ~85,000 |"
    ), row
    assert "plain HER" not in text, "an entry with no finished seed has no row"

    # A finished seed without a progress row yet has no wall time, and no crash.
    (state / "push-ker-ger-seed1" / "progress.csv").write_text("wall_s,env_steps\n")
    readme.write_text(f"{matrix.HEADLINE_BEGIN}\n{matrix.HEADLINE_END}\n")
    matrix.write_headline(readme, state)
    assert "| 0.96, 1.00 | 37, – min |" in readme.read_text()

    for broken in (
        "# a README without the block\n",
        f"{matrix.HEADLINE_END}\n{matrix.HEADLINE_BEGIN}\n",
    ):
        readme.write_text(broken)
        with pytest.raises(matrix.HeadlineError, match="has no"):
            matrix.write_headline(readme, state)
        assert readme.read_text() == broken


def test_iqm_is_the_mean_of_the_middle_half():
    sys.path.insert(0, str(ROOT / "scripts"))
    import numpy as np
    import seeds

    assert seeds.iqm(np.array([1.0, 2.0, 3.0, 100.0])) == 2.5
    # Five values: the middle 50 % is half of the 2nd, the 3rd, half of the 4th.
    assert seeds.iqm(np.array([0.0, 1.0, 2.0, 3.0, 10.0])) == (0.5 + 2.0 + 1.5) / 2.0
    lo, hi = seeds.bootstrap_band(np.array([[0.0, 1.0], [1.0, 1.0]]))
    assert list(lo) == [0.0, 1.0] and list(hi) == [1.0, 1.0]
