"""The learning matrix's bookkeeping through the real system on FetchReach: an entry
stopped midway is packed into the results folder, resumed from there in an empty state
folder (a fresh clone), finished without repeating an eval, reported, and skipped by the
next clone."""

from __future__ import annotations

import csv
import os
import shutil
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
    "[matrix.Entry('reach', 'FetchReach-v4', 'ker-ger', 4000, targets=((0.9, 4000),), "
    "epoch=1000)]; "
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
    assert "packed into" in out and any((packed / "replay").glob("replay-*.ckpt")), out[-3000:]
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
    assert "| reach | KER + GER |" in page and "crossing of 0.9 by 4,000: " in page, page
    # Each start of the run (the first and the resume) left the commit it ran at.
    starts = list(csv.DictReader(open(results / "reach" / "commits.csv")))
    head = subprocess.run(
        ["git", "rev-parse", "--short=12", "HEAD"], cwd=ROOT, capture_output=True, text=True
    ).stdout.strip()
    assert [r["commit"] for r in starts] == [head, head], starts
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


def test_a_stale_run_folder_never_overwrites_newer_results(tmp_path):
    """A run folder unpacked from results at 4,000 steps, while the results were brought up
    to 8,000 from another machine: the page keeps 8,000, and the folder catches up."""
    sys.path.insert(0, str(ROOT / "scripts"))
    import matrix

    entry = matrix.Entry("x", "FetchReach-v4", "ker-ger", 10_000)
    folder, results = tmp_path / "state" / "x", tmp_path / "results"
    header = "wall_s,env_steps,updates,eval_success\n"
    for where, steps in ((folder, 4000), (results / "x", 8000)):
        write_evals(where, [0.1] * (steps // 2000), every=2000)
        (where / "progress.csv").write_text(header + f"1.0,{steps},10,0.1\n")
    row = matrix.run_row(entry, folder, results)
    assert "8,000 of 10,000" in row, row
    for where in (folder, results / "x"):
        assert matrix.last_steps(where / "progress.csv") == 8000, where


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
    # A CSV of another kind (a run's cpu.csv) is refused naming the file, from the command
    # line without a traceback.
    (tmp_path / "cpu.csv").write_text("segment,role,pid,cpu_s,wall_s\n1,replay,1,0.5,5\n")
    with pytest.raises(ValueError, match="cpu.csv has none of the columns success_rate"):
        plot.read(tmp_path / "cpu.csv")
    r = subprocess.run(
        [str(PYTHON), str(ROOT / "scripts" / "plot.py"), str(tmp_path / "cpu.csv"), "-o", "x.png"],
        capture_output=True,
        text=True,
        cwd=tmp_path,
    )
    assert r.returncode == 2 and "cpu.csv has none of the columns" in r.stderr, r.stderr
    assert "Traceback" not in r.stderr and not (tmp_path / "x.png").exists()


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
    # The learner's own flags come last, after run.sh's --, whatever else the command has.
    control = next(e for e in matrix.MATRIX if e.name == "push-her-rows1280").for_seed(1)
    cmd = control.command(tmp_path, resume=True)
    assert cmd[-4:] == ["--resume", "--", "--set", "batch_size=1280"], cmd
    assert "--replay-arg=--samples-per-insert=1024" in cmd and "--seed" in cmd[: cmd.index("--")]

    # Three seeds' eval rounds, all at the budget, one of them without the last round: the
    # summary covers the shared steps.
    curves = {"ab": [0.1, 0.6, 0.9], "ab-seed1": [0.0, 0.5, 0.8], "ab-seed2": [0.2, 0.9]}
    for name, successes in curves.items():
        write_final(write_evals(tmp_path / "state" / name, successes), 71)
    section = "\n".join(matrix.seed_section(runs, tmp_path / "state", tmp_path))
    assert "ab: KER + GER, 3 seeds" in section, section
    assert "| 5,000 | 10,000 |" in section and "15,000" not in section.split("\n- ")[0]
    # rliable's IQM of 3 seeds is their mean; its interval spans the resampled means.
    assert "| IQM [95 % CI] | 0.10 [0.00, 0.20] | 0.67 [0.50, 0.90] |" in section, section
    assert "| mean [95 % CI] | 0.10 [0.00, 0.20] | 0.67 [0.50, 0.90] |" in section
    # Only "ab" has three evals averaging 0.5 or more; the others never cross: the median
    # over all three seeds is beyond the budget.
    assert "- crossing of 0.5: > 10,000 (5,000 to > 10,000), 2 of 3 never" in section
    assert "- crossing of 0.9: > 10,000 (none of 3 crossed)" in section
    assert "per seed: 0.71, 0.71, 0.71; IQM 0.71 [0.71, 0.71], mean 0.71 [0.71, 0.71]" in section
    assert "- commits (" in section and "seed 0 unknown, seed 1 unknown" in section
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
        "KER + GER, IQM of 2 finished seeds",
        "KER + GER, seed 2",
    ]
    assert lines[0][0] == [5000, 10000, 15000] and lines[0][1] == pytest.approx([0.05, 0.55, 0.85])


def test_a_comparison_tabulates_finished_seeds_and_judges_only_what_its_intervals_support(
    tmp_path, monkeypatch
):
    sys.path.insert(0, str(ROOT / "scripts"))
    import matrix

    state = tmp_path / "state"
    ker = matrix.COMPARISONS[0]
    assert [name for _, name in ker.rows] == [
        "push-ker1",
        "push-ker2",
        "push-ker4",
        "push-ker8",
        "push-ker-ger",
        "push-default",
    ]
    # Evals every 20,000 steps to the 60,000 budget. push-ker1 has 3 seeds, clearly below
    # the default's; push-ker2 has 2 (one short of the budget, not counted): too few for a
    # verdict; push-ker4's 3 seeds overlap the default's.
    for k, curve in enumerate(([0.0, 0.1, 0.1], [0.1, 0.1, 0.2], [0.0, 0.0, 0.1])):
        write_evals(state / matrix.Entry("push-ker1", "", "", 0).for_seed(k).name, curve, 20_000)
    write_evals(state / "push-ker2", [0.1, 0.5, 0.9], every=20_000)
    write_evals(state / "push-ker2-seed1", [0.0, 0.0], every=20_000)
    for k, curve in enumerate(([0.1, 0.6, 0.9], [0.4, 0.5, 0.5], [0.2, 0.3, 0.4])):
        write_evals(state / f"push-ker4{f'-seed{k}' if k else ''}", curve, every=20_000)
    # The default: push-ker-ger's seeds go on to 100,000 and are cut at 60,000.
    defaults = ([0.3, 0.6, 0.9, 1.0, 1.0], [0.4, 0.5, 0.8, 1.0, 1.0], [0.2, 0.6, 0.7, 0.9, 1.0])
    for k, curve in enumerate(defaults):
        write_evals(state / f"push-ker-ger{f'-seed{k}' if k else ''}", curve, every=20_000)
    write_final(state / "push-ker-ger", 95)
    section = "\n".join(matrix.comparison_section(ker, state, tmp_path))
    assert (
        "| 1 trajectory | 3 | 0.08 [0.03, 0.13] | 0.08 [0.03, 0.13] | > 60,000 (none of 3"
        in section
    )
    assert "| 2 trajectories | 1 | 0.50 | 0.50 | 20,000 (20,000–20,000) | – |" in section, section
    assert "| 4 trajectories | 3 | 0.43 [0.30, 0.53] |" in section
    assert "| 8 trajectories | 0 | not run yet |" in section
    assert "| the default, push-ker-ger cut at 60,000 | 3 | 0.56 [0.50, 0.60] |" in section
    assert "| – (its runs go on to 100,000) |" in section, "the default's finals are past 60,000"
    assert (
        "Mean eval over the budget: 1 trajectory is lower than the default by 0.48 "
        "(difference -0.48 [-0.54, -0.41], P 0.00 [0.00, 0.00]; 3 and 3 seeds)."
    ) in section
    assert (
        "Mean eval over the budget: 2 trajectories against the default is not judged with "
        "1 and 3 seeds (at least 3 a side; difference -0.06, P 0.17)"
    ) in section
    # The bootstrap interval over 3 seeds excludes 0, Welch's t-test does not: no verdict.
    assert (
        "Mean eval over the budget: 4 trajectories and the default cannot be told apart with "
        "3 and 3 seeds (difference -0.12 [-0.24, -0.01], P 0.11 [0.00, 0.44]; the interval "
        "excludes 0, Welch's t-test does not: p = "
    ) in section
    assert "would take about" in section.split("4 trajectories and the default")[1]
    assert "8 trajectories: waits for its seeds to reach 60,000." in section
    assert "100-episode success" not in section, "no finals at the budget yet"
    assert (tmp_path / "comparison-push-ker1.png").stat().st_size > 1000

    # Once the setting's and the default's own runs to the budget have finals, they are
    # set against each other too.
    sample = matrix.COMPARISONS[2]
    for k, finals in enumerate((30, 35, 25)):
        name = f"push-ker-at-sample{f'-seed{k}' if k else ''}"
        write_final(write_evals(state / name, [0.1, 0.2, 0.3], every=20_000), finals)
    for k, finals in enumerate((90, 85, 95)):
        name = f"push-default{f'-seed{k}' if k else ''}"
        write_final(write_evals(state / name, [0.3, 0.6, 0.9], every=20_000), finals)
    section = "\n".join(matrix.comparison_section(sample, state, tmp_path))
    assert (
        "Final policies' 100-episode success: KER at sample is lower than the default's own "
        "runs to 60,000 by 0.60 (difference -0.60 ["
    ) in section, section
    assert "| the default's own runs to 60,000 | 3 | 0.60 [0.60, 0.60] |" in section

    # The worker-count comparison also gives the difference of the curves at each step.
    workers = matrix.COMPARISONS[-1]
    assert workers.per_step and workers.default[1] == "push-ker-ger"
    for k, curve in enumerate(([0.3, 0.5, 0.9, 1.0, 1.0], [0.2, 0.5, 0.8, 0.9, 1.0])):
        folder = state / f"push-ker-ger-actors4{f'-seed{k}' if k else ''}"
        write_evals(folder, curve, every=20_000)
    section = "\n".join(matrix.comparison_section(workers, state, tmp_path))
    assert "4 actor processes minus 1 actor process, mean eval success at each step" in section
    assert "| step | 20,000 | 40,000 | 60,000 | 80,000 | 100,000 |" in section, section
    assert "is not judged with 2 and 3 seeds" in section

    # Comparison-only entries stay out of the task's plot and list and the README's table;
    # compute counts every run.
    (state / "push-ker1" / "progress.csv").write_text("wall_s,env_steps\n1800,60000\n")
    (state / "push-ker-ger" / "progress.csv").write_text("wall_s,env_steps\n5400,80000\n")
    page = matrix.report(state, tmp_path / "results").read_text()
    push = page.split("## FetchPush-v4")[1].split("## The paper's ablations")[0]
    assert "push-ker1/eval.csv" not in push and "push-ker-ger/eval.csv" in push
    assert "push-default/eval.csv" not in push, "the ablations' default is theirs alone"
    assert "push-ker-ger-actors4/eval.csv" not in push
    assert "Total compute: 2 runs, 2.0 hours" in page and "current learner: 2, 2.0 hours" in page

    # A matrix with the default's entry but none of the settings' has no comparison section.
    headline_only = [e for e in matrix.MATRIX if e.name == "push-ker-ger"]
    monkeypatch.setattr(matrix, "MATRIX", headline_only)
    page = matrix.report(state, tmp_path / "trimmed").read_text()
    assert "push-ker-ger/eval.csv" in page and "## The paper's ablations" not in page


def test_the_learner_screen_picks_by_its_stated_rule_once_every_seed_has_finished(tmp_path):
    sys.path.insert(0, str(ROOT / "scripts"))
    import matrix

    state = tmp_path / "state"
    screen = next(c for c in matrix.COMPARISONS if c.pick_for)
    assert [name for _, name in screen.levels] == ["push-sac-ker-ger", "push-tqc-ker-ger"]

    def run(name: str, seed: int, curve: list[float], final: int) -> None:
        folder = state / matrix.Entry(name, "", "", 0).for_seed(seed).name
        write_final(write_evals(folder, curve, every=20_000), final)

    def pick() -> str:
        section = matrix.comparison_section(screen, state, tmp_path)
        return next(line for line in section if line.startswith("- The pick of"))

    # Robust crossings of 0.9 (3 evals in a row averaging 0.9) at 60,000 for both of SAC's
    # seeds; TQC's first seed crosses at 40,000.
    run("push-sac-ker-ger", 0, [0.2, 0.5, 0.9, 0.9, 1.0], 95)
    run("push-sac-ker-ger", 1, [0.2, 0.5, 0.8, 0.9, 1.0], 97)
    run("push-tqc-ker-ger", 0, [0.3, 0.9, 0.9, 1.0, 1.0], 99)
    assert "waits for every seed of TQC." in pick(), "one of TQC's two seeds has finished"
    # A seed that never crosses counts as past the budget: TQC's median is past it.
    run("push-tqc-ker-ger", 1, [0.1, 0.2, 0.3, 0.5, 0.6], 40)
    assert pick().endswith(
        ": **SAC** (SAC 60,000, final IQM 0.96; TQC > 100,000, final IQM 0.70)."
    ), pick()
    # An earlier median wins whatever the finals: (40,000 + 60,000) / 2 against 60,000.
    shutil.rmtree(state / "push-tqc-ker-ger-seed1")
    run("push-tqc-ker-ger", 1, [0.1, 0.2, 0.9, 0.9, 0.9], 40)
    assert ": **TQC** (TQC 50,000, final IQM 0.70; SAC 60,000" in pick(), pick()
    # On a tie of the medians, the higher IQM of the final policies.
    for seed in (0, 1):
        shutil.rmtree(state / f"push-tqc-ker-ger{'-seed1' if seed else ''}")
        run("push-tqc-ker-ger", seed, [0.2, 0.5, 0.9, 0.9, 1.0], 98 + seed)
    assert ": **TQC** (TQC 60,000, final IQM 0.98; SAC 60,000, final IQM 0.96)." in pick()
    for seed in (0, 1):
        (state / f"push-tqc-ker-ger{'-seed1' if seed else ''}" / "final-eval.csv").unlink()
        write_final(state / f"push-tqc-ker-ger{'-seed1' if seed else ''}", 90)
    assert ": **SAC** (SAC 60,000, final IQM 0.96; TQC 60,000, final IQM 0.90)." in pick()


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
    # Crossings over three evals: seed 0 crosses 0.8 and 0.9 at 50,000 (0.8, 0.9, 1.0);
    # seed 1 crosses 0.8 at 75,000 (0.7, 0.9, 1.0) and never 0.9. Two seeds' IQM has no
    # interval.
    assert row == (
        "| FetchPush-v4 | [KER + GER](results/matrix/README.md) | 100,000 | 2 of 5 "
        "| 62,500 (50,000–75,000) | > 100,000 (50,000 to > 100,000), 1 of 2 never "
        "| 0.96, 1.00; 0.98 | 37, 31 min | ITER ~80,000 |"
    ), row
    assert "plain HER" not in text, "an entry with no finished seed has no row"

    # Another algorithm's seeds have a row of their own; an ablation's seeds have none.
    for name in ("push-sac-ker-ger", "push-sac-ker-ger-seed1", "push-ker1", "push-ker1-seed1"):
        folder = write_evals(state / name, [0.2, 0.9, 1.0, 1.0, 1.0], every=25_000)
        (folder / "progress.csv").write_text("wall_s,env_steps\n3000,100000\n")
        write_final(folder, 99)
    matrix.write_headline(readme, state)
    rows = [line for line in readme.read_text().splitlines() if line.startswith("| Fetch")]
    assert len(rows) == 2, rows
    assert rows[1] == (
        "| FetchPush-v4 | [KER + GER, SAC](results/matrix/README.md) | 100,000 | 2 of 2 "
        "| 50,000 (50,000–50,000) | 50,000 (50,000–50,000) | 0.99, 0.99; 0.99 | 50, 50 min "
        "| ITER ~80,000 |"
    ), rows[1]

    # A finished seed without a progress row yet has no wall time, and no crash.
    (state / "push-ker-ger-seed1" / "progress.csv").write_text("wall_s,env_steps\n")
    readme.write_text(f"{matrix.HEADLINE_BEGIN}\n{matrix.HEADLINE_END}\n")
    matrix.write_headline(readme, state)
    assert "| 0.96, 1.00; 0.98 | 37, – min |" in readme.read_text()

    for broken in (
        "# a README without the block\n",
        f"{matrix.HEADLINE_END}\n{matrix.HEADLINE_BEGIN}\n",
    ):
        readme.write_text(broken)
        with pytest.raises(matrix.HeadlineError, match="has no"):
            matrix.write_headline(readme, state)
        assert readme.read_text() == broken


def test_the_crossing_needs_three_evals_and_the_median_counts_every_seed():
    sys.path.insert(0, str(ROOT / "scripts"))
    import seeds

    steps = [5000, 10000, 15000, 20000, 25000, 30000]
    # One lucky eval at 10,000 does not cross 0.8; three evals averaging 0.8 from 20,000 do.
    curve = (steps, [0.1, 0.9, 0.5, 0.9, 0.9, 0.8])
    assert seeds.first_eval_at(curve, 0.8) == 10000
    assert seeds.crossing(curve, 0.8) == 20000
    # A window must fit before the last eval: two high evals at the end are no crossing.
    late = (steps, [0.0, 0.0, 0.0, 0.0, 1.0, 1.0])
    assert seeds.crossing(late, 0.9) is None and seeds.crossing(late, 0.9, window=2) == 25000
    # Tenths that average to exactly the threshold cross it.
    assert seeds.crossing(([1, 2, 3], [0.7, 0.8, 0.9]), 0.8) == 1

    assert seeds.censored_median([70_000, 75_000, 85_000], 100_000) == "75,000 (70,000–85,000)"
    assert seeds.censored_median([70_000, None, 85_000], 100_000) == (
        "85,000 (70,000 to > 100,000), 1 of 3 never"
    )
    # Half or more never crossed: the median is beyond the budget, not the crossers' median.
    assert seeds.censored_median([135_000, None, None], 150_000) == (
        "> 150,000 (135,000 to > 150,000), 2 of 3 never"
    )
    assert seeds.censored_median([60_000, 70_000, None, None], 100_000).startswith("> 100,000")
    assert seeds.censored_median([60_000, 70_000, 80_000, None], 100_000).startswith("75,000")
    assert seeds.censored_median([None, None], 100_000) == "> 100,000 (none of 2 crossed)"


def test_a_target_past_what_the_runs_can_show_is_not_decided_rather_than_missed():
    sys.path.insert(0, str(ROOT / "scripts"))
    import matrix

    # Budget 30,000, evals every 5,000: a crossing needs two later evals, so the runs can
    # show crossings up to 20,000 and no later.
    entry = matrix.Entry("t", "FetchPush-v4", "ker-ger", 30_000, targets=((0.8, 15_000),))
    steps = [5000, 10000, 15000, 20000, 25000, 30000]
    never = (steps, [0.0] * 6)
    early = (steps, [0.0, 0.9, 0.9, 0.9, 0.9, 0.9])

    def verdict(by: int, curves, finished=True) -> str:
        return matrix.target_verdicts(
            matrix.dataclasses.replace(entry, targets=((0.8, by),)), curves, finished
        )[0]

    assert verdict(15_000, [early, early, never]) == "median crossing of 0.8 by 15,000: met"
    assert verdict(15_000, [early, never, never]).endswith(": missed")
    assert verdict(20_000, [never, never]).endswith(": missed")
    # A target at 25,000 or later lies past what 30,000 steps can show.
    assert verdict(25_000, [never, never]) == (
        "median crossing of 0.8 by 25,000: not decided (the runs show no crossing after 20,000)"
    )
    assert verdict(25_000, [early, never]).endswith(
        ": not decided (the runs show no crossing after 20,000)"
    )
    assert verdict(25_000, [early, early]).endswith(": met")
    # Runs still going whose curves do not yet reach the target's step: open.
    short = (steps[:3], [0.0] * 3)
    assert verdict(15_000, [short, short], finished=False).endswith(": open")
    # The PickAndPlace entry's targets are ITER's points, written once (ANCHORS).
    pick = next(e for e in matrix.MATRIX if e.name == "pickandplace-ker-ger-300k")
    assert pick.targets == ((0.8, 240_000), (0.9, 340_000))


@pytest.mark.filterwarnings("ignore:random_state is deprecated")
def test_the_iqm_and_its_intervals_are_rliables_and_reproducible():
    sys.path.insert(0, str(ROOT / "scripts"))
    import numpy as np
    import seeds
    from rliable import library, metrics

    rng = np.random.default_rng(1)
    # The one-call IQM per step is rliable's aggregate_iqm at each step, for any count of
    # runs and tasks.
    for runs in range(1, 13):
        for tasks in (1, 3):
            x = rng.random((runs, tasks, 4))
            expected = [metrics.aggregate_iqm(x[..., t]) for t in range(4)]
            assert seeds.iqm_per_step(x) == pytest.approx(expected), (runs, tasks)
    table = rng.random((7, 5))
    point, low, high = seeds.iqm_curve(table)
    assert point == pytest.approx([metrics.aggregate_iqm(table[:, t]) for t in range(5)])
    # So are the intervals: rliable's stratified bootstrap, computed the long way (its
    # resamples come from numpy's global generator, whatever random_state says).
    np.random.seed(seeds.BOOTSTRAP_SEED)
    _, ci = library.get_interval_estimates(
        {"x": table[:, None, :]},
        lambda x: np.array([metrics.aggregate_iqm(x[..., t]) for t in range(5)]),
        reps=seeds.BOOTSTRAP,
        random_state=np.random.RandomState(seeds.BOOTSTRAP_SEED),
    )
    assert low == pytest.approx(ci["x"][0]) and high == pytest.approx(ci["x"][1])
    # rliable's IQM of 3 seeds is their mean (trim_mean cuts no whole seed from 3).
    assert seeds.iqm([0.48, 0.45, 0.60]).value == pytest.approx(0.51)
    assert seeds.iqm([1.0, 2.0, 3.0, 100.0]).value == pytest.approx(2.5)
    # Fewer than 3 seeds: no interval.
    assert str(seeds.mean([0.2, 0.4])) == "0.30"
    # The same scores give the same intervals, and numpy's global generator is left alone.
    np.random.seed(5)
    expected = np.random.random()
    np.random.seed(5)
    first = seeds.contrast("a", [0.5, 0.47, 0.3], "b", [0.6, 0.57, 0.5])
    assert np.random.random() == expected
    assert seeds.contrast("a", [0.5, 0.47, 0.3], "b", [0.6, 0.57, 0.5]) == first


def test_a_contrast_is_called_only_where_the_interval_and_welchs_test_agree():
    sys.path.insert(0, str(ROOT / "scripts"))
    import seeds

    far = seeds.contrast("a", [0.1, 0.12, 0.08, 0.11, 0.09], "b", [0.5, 0.55, 0.45, 0.52, 0.48])
    assert far.separated and far.difference.high < 0 and far.p_value < 0.05
    assert far.verdict("M").startswith("M: a is lower than b by 0.40 (difference -0.40 [")
    near = seeds.contrast("a", [0.1, 0.5, 0.3, 0.2, 0.4], "b", [0.2, 0.6, 0.3, 0.4, 0.3])
    assert not near.separated
    text = near.verdict("M")
    assert "a and b cannot be told apart with 5 and 5 seeds" in text, text
    # The seeds a side to find the difference seen: (z(0.975) + z(0.8))² (0.025 + 0.023) /
    # 0.06² = 104.6.
    assert near.seeds_needed == 105 and "would take about 105 seeds a side to find" in text
    few = seeds.contrast("a", [0.1, 0.12], "b", [0.5, 0.55, 0.45])
    assert not few.separated and "is not judged with 2 and 3 seeds" in few.verdict("M")
    same = seeds.contrast("a", [0.2, 0.2, 0.2], "b", [0.2, 0.2, 0.2])
    assert same.seeds_needed is None and "no count of seeds" in same.verdict("M")
