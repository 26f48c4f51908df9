"""The learning matrix: KER + GER against plain HER on the Fetch tasks, the paper's
ablations and the controls it lacks.

Runs every entry of MATRIX in order through scripts/run.sh (the paper's protocol: 10
deterministic eval episodes every 5,000 real env steps, the rate limiter holding the paper's
samples-per-insert ratio), skips entries already done, resumes an interrupted one from its
checkpoints (learner and replay store, both in its run folder), and after each entry writes
the results page: one curve per task, a table of every run's crossings (scripts/seeds.py),
wall time, the ratio held and the exact command, and the raw CSVs.

    .venv/bin/python scripts/matrix.py            # run what is not done, then report
    .venv/bin/python scripts/matrix.py --list     # what is done, what is left
    .venv/bin/python scripts/matrix.py --report   # only rewrite the results page
    .venv/bin/python scripts/matrix.py --only fetchpush-her
    .venv/bin/python scripts/matrix.py --only push-ker-ger --seeds 2   # its seeds 0 and 1
    .venv/bin/python scripts/matrix.py --only push-ker2 --seeds 4      # 2 more than its own

Entries with several seeds run once per seed (run.sh --seed 0, 1, ...; seed k's run folder
is NAME-seedK), and the page summarises them with scripts/seeds.py's statistics: rliable's
IQM and the mean with their intervals, the crossings of 0.5 / 0.8 / 0.9 as censored medians
over all seeds, the targets, each seed's 100-episode final evaluation, wall time and commit,
over the entry's own count of seeds or every seed that ran where --seeds ran more. Each
comparison (COMPARISONS) sets its settings against a default in sentences their intervals
support; and the README's table of multi-seed results is rewritten from the finished seeds
(only when the results go to the repository's own results/matrix).

Ctrl-C stops the running entry cleanly (its checkpoints are written); the next call goes on.
Run folders live in --state-dir (runs/matrix, not in git); results in --results-dir
(results/matrix, in git). An entry stopped before its budget is also packed into
results/matrix/NAME/state/ (the learner's latest checkpoint and the replay store's), so
that a fresh clone, another machine or a later session resumes it from there.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import itertools
import math
import shutil
import signal
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import plot  # noqa: E402
import seeds as stats  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "results" / "matrix"
EPOCH = 5_000  # docs/DESIGN.md §6: 1 epoch = 5,000 env steps; 10 test rollouts per epoch (§5)
THRESHOLDS = (0.5, 0.8, 0.9)


# Each method's label in curves and tables, and the run.sh flags that select it.
METHODS = {
    "ker-ger": ("KER + GER", []),
    "her": ("plain HER", ["--plain-her"]),
    "ker": ("KER alone", ["--no-ger"]),
}


@dataclass(frozen=True)
class Entry:
    name: str
    env: str
    # "ker-ger": the paper's defaults (KER 16 trajectories, GER 4 × 0.05); "her": both off;
    # "ker": KER alone (GER off), to tell the two apart.
    method: str
    budget: int
    # Targets stated before the runs, (X, S): the crossing of X (scripts/seeds.py), median
    # over seeds, at or before S real env steps.
    targets: tuple[tuple[float, int], ...] = ()
    # Real env steps between eval rounds.
    epoch: int = EPOCH
    # Tells this run from another of the same task and method in the curves and the table.
    note: str = ""
    # The MuJoCo release the actors simulate with, where not the pinned one (run.sh --mujoco).
    mujoco: str | None = None
    # Runs of this entry, with run.sh --seed 0, 1, ...; seed 0's run folder is the entry's
    # name, seed k's NAME-seedK (scripts/matrix.py --seeds overrides the count of runs; the
    # page reports this count, or more where a run with a larger --seeds left more: reported).
    seeds: int = 1
    # This run's seed (set by for_seed) and the entry its seeds are grouped under.
    seed: int = 0
    group: str = ""
    # More run.sh flags, e.g. an ablation's --replay-arg=--ger-copies=1.
    flags: tuple[str, ...] = ()
    # The learner's own flags (run.sh passes what follows -- to it), e.g. --set batch_size=1280.
    learner_flags: tuple[str, ...] = ()

    def for_seed(self, seed: int) -> Entry:
        """The run of this entry with run.sh --seed `seed`."""
        name = self.name if seed == 0 else f"{self.name}-seed{seed}"
        return dataclasses.replace(self, name=name, seed=seed, group=self.name)

    @property
    def label(self) -> str:
        label = METHODS[self.method][0]
        return f"{label} ({self.note})" if self.note else label

    @property
    def algo(self) -> str:
        """The learner's algorithm: its --algo flag, or the default DDPG."""
        flags = self.learner_flags
        return flags[flags.index("--algo") + 1] if "--algo" in flags else "ddpg"

    @property
    def current(self) -> bool:
        """Whether the entry is one of the current learner's own runs (DDPG at its
        settings, noted CURRENT, or another algorithm): a run the README's table shows."""
        return self.note == CURRENT or self.algo != "ddpg"

    def command(
        self, state: Path, resume: bool, ports: tuple[int, int] = (50051, 50052)
    ) -> list[str]:
        cmd = [
            "scripts/run.sh",
            "--env",
            self.env,
            "--max-env-steps",
            str(self.budget),
            "--eval-every",
            str(self.epoch),
            "--run-dir",
            str(state / self.name),
        ]
        if ports != (50051, 50052):
            cmd += ["--replay-port", str(ports[0]), "--learner-port", str(ports[1])]
        cmd += METHODS[self.method][1]
        cmd += self.flags
        if self.seed:
            cmd += ["--seed", str(self.seed)]
        if self.mujoco:
            cmd += ["--mujoco", self.mujoco]
        if resume:
            cmd.append("--resume")
        if self.learner_flags:
            cmd += ["--", *self.learner_flags]
        return cmd


CURRENT = "current learner"
# The learners that the older runs used (results/README.md): the actor's step
# after the critic's, and burn's Glorot-drawn biases; or those biases alone.
ORDER_AND_BIASES = "older learner: update order, biases"
BIASES = "older learner: biases"
# KER's ablation: trajectories stored per real episode (16 is the default), and the run.sh
# flags that give them.
KER_TRAJECTORIES = {
    n: ("--no-ker",) if n == 1 else (f"--replay-arg=--ker-trajectories={n}",) for n in (1, 2, 4, 8)
}
# GER's ablation: goal copies per sampled transition besides the HER goal (4 is the default).
GER_COPIES = (0, 1, 2)
# The batch-matched control's replay flags: 5x the sampled transitions per real one (1,280
# per update, not 256) and 5x the limiter's slack, so updates per real step stay KER + GER's.
ROWS_1280 = (
    "--replay-arg=--samples-per-insert=1024",
    "--replay-arg=--spi-tolerance=512000",
)
# Seeds a side of the paper's three contrasts (1 KER trajectory against 16, 0 GER copies
# against 4, KER at sample against at insert), and of the default's own runs to their
# budget, whose final policies the contrasts' finals are set against; the other ablation
# settings have 2.
CONTRAST_SEEDS = 5


def plural(n: int, one: str, many: str) -> str:
    return f"{n} {one if n == 1 else many}"


# The order the runs were made in: the headline first, then the other tasks, baselines where time
# allows.
# What the paper's authors report, read off their 1-worker ITER curves on its env-step axis
# and plain HER's in epochs of 5,000 steps (docs/DESIGN.md §6): (real env steps, eval
# success) points of each method. The page states them and the task plots mark them.
ANCHORS: dict[str, dict[str, tuple[tuple[int, float], ...]]] = {
    "FetchPush-v4": {"ITER": ((80_000, 0.8), (105_000, 0.9)), "plain HER": ((1_000_000, 0.8),)},
    "FetchSlide-v4": {"ITER": ((95_000, 0.8), (175_000, 0.9)), "plain HER": ((250_000, 0.8),)},
    "FetchPickAndPlace-v4": {
        "ITER": ((240_000, 0.8), (340_000, 0.9)),
        "plain HER": ((1_000_000, 0.6),),
    },
}


MATRIX = [
    Entry(
        "fetchpush-ker-ger",
        "FetchPush-v4",
        "ker-ger",
        100_000,
        targets=((0.9, 100_000),),
        note=ORDER_AND_BIASES,
    ),
    Entry("fetchpush-her", "FetchPush-v4", "her", 100_000, note=ORDER_AND_BIASES),
    Entry(
        "fetchslide-ker-ger",
        "FetchSlide-v4",
        "ker-ger",
        100_000,
        targets=((0.8, 90_000),),
        note=ORDER_AND_BIASES,
    ),
    Entry(
        "fetchpickandplace-ker-ger",
        "FetchPickAndPlace-v4",
        "ker-ger",
        300_000,
        targets=((0.8, 275_000),),
        note=BIASES,
    ),
    Entry("fetchslide-her", "FetchSlide-v4", "her", 100_000, note=ORDER_AND_BIASES),
    Entry("fetchpickandplace-her", "FetchPickAndPlace-v4", "her", 300_000, note=BIASES),
    # Slide again to 300,000 with the learner's current update order (both gradients from the
    # parameters before the update), which the 100,000 runs above predate; still with burn's
    # biases.
    Entry(
        "fetchslide-ker-ger-300k",
        "FetchSlide-v4",
        "ker-ger",
        300_000,
        targets=((0.8, 90_000),),
        note=BIASES,
    ),
    # Its baseline: the same learner and budget with KER and GER off.
    Entry("fetchslide-her-300k", "FetchSlide-v4", "her", 300_000, note=BIASES),
    # Which augmentation Slide's runs owe their lead to: KER with GER off.
    Entry("fetchslide-ker-300k", "FetchSlide-v4", "ker", 300_000, note=BIASES),
    # Whether MuJoCo 3's contacts are what holds Slide back: plain HER again on MuJoCo 2.3.7
    # (the paper ran gym's FetchSlide-v1, the same model and table, on mujoco-py's MuJoCo 1.5).
    Entry(
        "fetchslide-her-300k-mujoco2",
        "FetchSlide-v4",
        "her",
        300_000,
        note=f"MuJoCo 2.3.7; {BIASES}",
        mujoco="2.3.7",
    ),
    # Several seeds each, all with the current learner.
    Entry(
        "push-ker-ger",
        "FetchPush-v4",
        "ker-ger",
        100_000,
        targets=((0.9, 100_000),),
        seeds=5,
        note=CURRENT,
    ),
    Entry("push-her", "FetchPush-v4", "her", 100_000, seeds=5, note=CURRENT),
    Entry(
        "pickandplace-ker-ger", "FetchPickAndPlace-v4", "ker-ger", 150_000, seeds=3, note=CURRENT
    ),
    # The paper's ablations on FetchPush to 60,000 steps: KER trajectories per real episode
    # and GER copies, against push-default (KER's 16 trajectories, GER's 4 copies).
    *(
        Entry(
            f"push-ker{n}",
            "FetchPush-v4",
            "ker-ger",
            60_000,
            seeds=CONTRAST_SEEDS if n == 1 else 2,
            flags=f,
            note=plural(n, "KER trajectory", "KER trajectories"),
        )
        for n, f in KER_TRAJECTORIES.items()
    ),
    *(
        Entry(
            f"push-ger{n}",
            "FetchPush-v4",
            "ker-ger",
            60_000,
            seeds=CONTRAST_SEEDS if n == 0 else 2,
            flags=(f"--replay-arg=--ger-copies={n}",),
            note=plural(n, "GER copy", "GER copies"),
        )
        for n in GER_COPIES
    ),
    # The paper's footnote: KER at sample time (only real episodes stored, one transform of
    # the same 16 per sampled transition) against storing the copies (push-default).
    Entry(
        "push-ker-at-sample",
        "FetchPush-v4",
        "ker-ger",
        60_000,
        seeds=CONTRAST_SEEDS,
        flags=("--replay-arg=--ker-at=sample",),
        note="KER at sample",
    ),
    # Every ablation's default setting, to the ablations' budget: push-ker-ger's seeds cut at
    # 60,000 would give its curves, but their final policies are those of 100,000 steps.
    Entry(
        "push-default",
        "FetchPush-v4",
        "ker-ger",
        60_000,
        seeds=CONTRAST_SEEDS,
        note="default settings",
    ),
    # Whether GER's goals or GER's larger batch does the work: KER + GER trains on 256
    # transitions × 5 goals = 1,280 rows an update; these train plain HER, and KER alone, on
    # 1,280 transitions an update at the same updates per real step.
    *(
        Entry(
            f"push-{method}-rows1280",
            "FetchPush-v4",
            method,
            100_000,
            seeds=3,
            flags=ROWS_1280,
            learner_flags=("--set", "batch_size=1280"),
            note="1,280-row batches",
        )
        for method in ("her", "ker")
    ),
    # Learning in env steps should not depend on how many actor processes feed the server:
    # the samples-per-insert limiter holds the ratio (compare push-ker-ger, 1 process).
    Entry(
        "push-ker-ger-actors4",
        "FetchPush-v4",
        "ker-ger",
        100_000,
        seeds=3,
        flags=("--actors", "4"),
        note="4 actor processes",
    ),
    # PickAndPlace at the paper's budget, targets from ITER's 1-worker curve (ANCHORS).
    Entry(
        "pickandplace-ker-ger-300k",
        "FetchPickAndPlace-v4",
        "ker-ger",
        300_000,
        targets=tuple((x, by) for by, x in ANCHORS["FetchPickAndPlace-v4"]["ITER"]),
        seeds=5,
        note=CURRENT,
    ),
    Entry("pickandplace-her-300k", "FetchPickAndPlace-v4", "her", 300_000, seeds=3, note=CURRENT),
    # Past the paper's learner: SAC and TQC (learner --algo) with KER + GER, a screen of 2
    # seeds on FetchPush first, targets stated before the runs (the crossing of 0.9 at or
    # before 60,000 steps), at the paper's samples-per-insert ratio and 1,280-row batches.
    # Their comparison with DDPG picks the learner for PickAndPlace and Slide (`pick_line`).
    *(
        Entry(
            f"push-{algo}-ker-ger",
            "FetchPush-v4",
            "ker-ger",
            100_000,
            targets=((0.9, 60_000),),
            seeds=2,
            learner_flags=("--algo", algo),
            note=algo.upper(),
        )
        for algo in ("sac", "tqc")
    ),
    # The learner the FetchPush screen picked (TQC: its comparison below names the pick) on
    # PickAndPlace and Slide with KER + GER, 2 seeds each first; targets stated before the
    # runs. Slide's budget runs two evals past its target's step, so that a crossing there
    # can be seen.
    *(
        Entry(
            f"{task}-tqc-ker-ger",
            env,
            "ker-ger",
            budget,
            targets=(target,),
            seeds=2,
            learner_flags=("--algo", "tqc"),
            note="TQC",
        )
        for task, env, budget, target in (
            ("pickandplace", "FetchPickAndPlace-v4", 300_000, (0.9, 200_000)),
            ("fetchslide", "FetchSlide-v4", 310_000, (0.8, 300_000)),
        )
    ),
]


@dataclass(frozen=True)
class Comparison:
    """Settings of one task against a default at one budget, each an entry of MATRIX: the
    paper's ablations and the controls it lacks. Each setting is set against the default on
    the mean eval over the budget and on the final policies' 100-episode success
    (scripts/seeds.py's contrasts). An entry whose runs go past the budget is cut there, and
    its final policies are not the budget's."""

    question: str
    # (setting, entry name), in the order the page lists them.
    levels: tuple[tuple[str, str], ...]
    # The default: its curves (cut at the budget) and, where they end there, its finals.
    default: tuple[str, str]
    # The default's own runs to the budget, whose finals stand for it where its curves'
    # runs go on past the budget (None: the default's runs end at the budget).
    final_default: tuple[str, str] | None = None
    budget: int = 60_000
    # Whether the page also gives the difference of the mean curves at each eval step.
    per_step: bool = False
    # What the comparison picks a setting for, by the rule stated before its runs (see
    # `pick_line`); None: it picks nothing.
    pick_for: str | None = None

    @property
    def slug(self) -> str:
        return self.levels[0][1]

    @property
    def rows(self) -> tuple[tuple[str, str], ...]:
        """Every row of the comparison's table: the settings, the default, its own runs."""
        return (*self.levels, self.default, *([self.final_default] if self.final_default else []))


# The ablations' default: push-ker-ger's five seeds (the paper's settings, the same code as
# push-default's) cut at 60,000, whose final policies are those of 100,000 steps; and
# push-default's own runs to 60,000 for the final policies.
DEFAULT_60K = ("the default, push-ker-ger cut at 60,000", "push-ker-ger")
DEFAULT_OWN = ("the default's own runs to 60,000", "push-default")
COMPARISONS = (
    Comparison(
        "KER trajectories per real episode (GER on; the default stores 16)",
        tuple((plural(n, "trajectory", "trajectories"), f"push-ker{n}") for n in KER_TRAJECTORIES),
        DEFAULT_60K,
        DEFAULT_OWN,
    ),
    Comparison(
        "GER goal copies per sampled transition (KER's 16 trajectories; the default has 4)",
        tuple((plural(n, "GER copy", "GER copies"), f"push-ger{n}") for n in GER_COPIES),
        DEFAULT_60K,
        DEFAULT_OWN,
    ),
    Comparison(
        "KER at sample (one reflection drawn per sampled transition) or at insert (stored, "
        "the default)",
        (("KER at sample", "push-ker-at-sample"),),
        DEFAULT_60K,
        DEFAULT_OWN,
    ),
    Comparison(
        "GER's goals or GER's batch: KER + GER trains on 256 transitions × 5 goals = 1,280 "
        "rows an update; the controls train on 1,280 transitions at the same updates per real "
        "step",
        (
            ("KER alone, 1,280 rows", "push-ker-rows1280"),
            ("plain HER, 1,280 rows", "push-her-rows1280"),
            ("plain HER, 256 rows", "push-her"),
        ),
        ("KER + GER, 1,280 rows", "push-ker-ger"),
        budget=100_000,
    ),
    Comparison(
        "KER + GER against plain HER: FetchPickAndPlace to the paper's budget of 300,000 steps",
        (("plain HER", "pickandplace-her-300k"),),
        ("KER + GER", "pickandplace-ker-ger-300k"),
        budget=300_000,
    ),
    Comparison(
        "The learner under KER + GER on FetchPush: SAC and TQC against the paper's DDPG",
        (("SAC", "push-sac-ker-ger"), ("TQC", "push-tqc-ker-ger")),
        ("DDPG", "push-ker-ger"),
        budget=100_000,
        pick_for="the learner of the PickAndPlace and Slide runs",
    ),
    Comparison(
        "Learning against the number of actor processes (KER + GER, 2 envs each)",
        (("4 actor processes", "push-ker-ger-actors4"),),
        ("1 actor process", "push-ker-ger"),
        budget=100_000,
        per_step=True,
    ),
)
# Entries that exist only in a comparison: the page shows them there, not among the task's
# runs nor in the README's table.
COMPARISON_ONLY = {
    name
    for c in COMPARISONS
    for _, name in c.rows
    if not next(e for e in MATRIX if e.name == name).current
}


def anchor_text(env: str) -> str:
    """The paper's points for `env` in words, e.g. 'ITER 0.8 at ~85,000 and 1.0 at ~140,000'."""
    return "; ".join(
        f"{method} " + " and ".join(f"{plot.rate(v)} at ~{s:,}" for s, v in points)
        for method, points in ANCHORS[env].items()
    )


# A run's files kept in the results folder (and put back into a fresh clone's run folder):
# its curves, its final policy's evaluation, where its CPU went and the commit of each of its
# starts (run.sh writes them all).
KEPT = ("eval.csv", "progress.csv", "final-eval.csv", "cpu.csv", "commits.csv")


def expand(entries: list[Entry], seeds: int | None = None) -> list[Entry]:
    """Each entry's runs: its own number of seeds, or `seeds` for every entry."""
    return [e.for_seed(k) for e in entries for k in range(seeds or e.seeds)]


def reported(*places: Path) -> list[Entry]:
    """MATRIX with each entry's count of seeds raised to cover the seed folders (with an
    eval.csv) that runs with a larger --seeds left in any of `places`, so the page reports
    every seed that ran."""

    def ran(e: Entry, seed: int) -> bool:
        return any((p / e.for_seed(seed).name / "eval.csv").exists() for p in places)

    counts = {e.name: next(k for k in itertools.count(e.seeds) if not ran(e, k)) for e in MATRIX}
    return [dataclasses.replace(e, seeds=counts[e.name]) for e in MATRIX]


def final_eval(folder: Path) -> float | None:
    """The success rate of the run's final policy evaluation (run.sh --final-eval)."""
    done_rows = rows(folder / "final-eval.csv")
    if not done_rows:
        return None
    last = done_rows[-1]
    return int(last["successes"]) / int(last["episodes"])


# The code a run's learning depends on: two seeds whose commits differ here did not run the
# same learner or sampler.
LEARNING_CODE = (
    "learner/src",
    "replay/src/sampler.rs",
    "replay/src/table.rs",
    "replay/src/rate_limiter.rs",
    "replay/src/kaleidoscope.rs",
    "replay/src/reflection.rs",
    "replay/src/task.rs",
)


def git(*args: str) -> str:
    return subprocess.run(
        ["git", *args], cwd=ROOT, check=True, capture_output=True, text=True
    ).stdout.strip()


def learning_changes(commits: list[str]) -> list[str] | None:
    """The commits between the earliest and the latest of `commits` that changed
    LEARNING_CODE (`%h %s`), or None where git cannot tell (no git, a shallow clone)."""
    known = list(dict.fromkeys(c for c in commits if c != "unknown"))
    if len(known) < 2:
        return []
    try:
        when = {c: int(git("log", "-1", "--format=%ct", c)) for c in known}
        first, last = min(known, key=when.__getitem__), max(known, key=when.__getitem__)
        return git("log", "--format=%h %s", f"{first}..{last}", "--", *LEARNING_CODE).splitlines()
    except (OSError, subprocess.CalledProcessError):
        return None


def commits_line(runs: list[Entry], state: Path) -> str:
    """Which commit each seed ran at (each start of a resumed run), and whether the
    learner's or the sampler's code changed between them."""
    per_seed, commits, dirty = [], [], []
    for run in runs:
        starts = rows(state / run.name / "commits.csv")
        ran_at = list(dict.fromkeys(r["commit"] for r in starts)) or ["unknown"]
        commits += ran_at
        per_seed.append(f"seed {run.seed} {' then '.join(ran_at)}")
        if any(r["uncommitted_changes"] == "yes" for r in starts):
            dirty.append(f"seed {run.seed}")
    line = "- commits (results/README.md says how they are known): " + ", ".join(per_seed)
    if dirty:
        line += f"; with uncommitted changes to the code: {', '.join(dirty)}"
    changes = learning_changes(commits)
    if changes is None:
        return line + "; whether the learner or the sampler changed between them: unknown"
    if not changes:
        return line + "; the learner's and the sampler's code are the same at all of them"
    shown = "; ".join(c[:80] for c in changes[:3])
    if len(changes) > 3:
        shown += f"; and {len(changes) - 3} more"
    return (
        line + f"; **the seeds span {plural(len(changes), 'change', 'changes')} of the learner's "
        f"or the sampler's code**: {shown}"
    )


def finals_text(finals: list[float | None]) -> str:
    """Each seed's final 100-episode success and, where every seed has one, their IQM and
    mean with rliable's intervals."""
    shown = ", ".join("–" if f is None else f"{f:.2f}" for f in finals)
    if len(finals) < 2 or None in finals:
        return shown
    scores = [f for f in finals if f is not None]
    return f"{shown}; IQM {stats.iqm(scores)}, mean {stats.mean(scores)}"


def target_verdicts(entry: Entry, curves: list[stats.Curve], finished: bool) -> list[str]:
    """Each of the entry's targets judged on the median crossing over its seeds: met, missed,
    open (the runs go on), or not decided where the runs, finished, stop before the last
    step at which a crossing by the target's step could be seen (a crossing needs the
    window's later evals, so a budget of B sees crossings up to B less WINDOW - 1 epochs)."""
    out = []
    # The last eval step from which the curves (as far as they go) could show a crossing.
    seen_to = max(c[0][-1] for c in curves) - (stats.WINDOW - 1) * entry.epoch
    for x, by in entry.targets:
        median = stats.median_crossing([stats.crossing(c, x) for c in curves])
        if median <= by:
            verdict = "met"
        elif seen_to >= by:
            verdict = "missed"
        elif finished:
            verdict = f"not decided (the runs show no crossing after {seen_to:,})"
        else:
            verdict = "open"
        what = "median crossing" if len(curves) > 1 else "crossing"
        out.append(f"{what} of {x} by {by:,}: {verdict}")
    return out


def seed_section(group: list[Entry], state: Path, results: Path) -> list[str]:
    """The multi-seed summary of one entry over its finished seeds (a seed still running
    would cut the shared steps short): rliable's IQM and the mean with their intervals at
    the last evals, a plot of the IQM with its band and each seed faint, the crossings as
    censored medians over all seeds, the targets, the finals, wall times and commits."""
    ran = [e for e in group if done(e, state / e.name)]
    running = [e for e in group if evals(state / e.name) and e not in ran]
    if len(ran) < 2:
        return []
    curves = [plot.read(state / e.name / "eval.csv") for e in ran]
    grid, table = stats.common_grid(curves)
    head = ran[0]
    lines = [
        f"### {head.group}: {head.label}, {len(ran)} seeds finished",
        "",
        *(
            f"Still running, not counted: {e.name} (last eval at {evals(state / e.name)[-1][0]:,})."
            for e in running
        ),
        *([""] if running else []),
    ]
    if len(grid):
        iqm, lo, hi = stats.iqm_curve(table)
        mean, mean_lo, mean_hi = stats.mean_curve(table)

        def cells(v, a, b) -> str:
            shown = zip(v, a, b, strict=True)
            return " | ".join(f"{m:.2f} [{x:.2f}, {y:.2f}]" for m, x, y in shown)

        lines += [
            "| over seeds, at step | " + " | ".join(f"{x:,}" for x in grid[-6:]) + " |",
            "| --- |" + " --- |" * len(grid[-6:]),
            f"| IQM [95 % CI] | {cells(iqm[-6:], lo[-6:], hi[-6:])} |",
            f"| mean [95 % CI] | {cells(mean[-6:], mean_lo[-6:], mean_hi[-6:])} |",
            "",
        ]
        png = results / f"{head.group}-seeds.png"
        plot.draw_seeds(
            curves, grid, iqm, lo, hi, png, f"{head.env}: {head.label}", ANCHORS.get(head.env)
        )
        lines[2:2] = [f"![{head.group}]({png.name})", ""]
    for t in THRESHOLDS:
        reach = stats.censored_median([stats.crossing(c, t) for c in curves], head.budget)
        lines.append(f"- crossing of {t}: {reach} (median over seeds, min–max)")
    verdicts = target_verdicts(head, curves, len(ran) == len(group))
    if verdicts:
        lines.append("- targets stated before the runs: " + "; ".join(verdicts))
    finals = [final_eval(state / e.name) for e in ran]
    lines.append(f"- final policy, 100 episodes, per seed: {finals_text(finals)}")
    walls = [wall_minutes(state / e.name) for e in ran]
    lines.append(
        "- wall time per seed: " + ", ".join("–" if w is None else f"{w:.0f} min" for w in walls)
    )
    lines.append(commits_line(ran, state))
    return lines + [""]


@dataclass
class Scored:
    """One row of a comparison: its seeds' curves cut at the budget and their scores."""

    label: str
    curves: list[stats.Curve]
    # The mean eval over the budget and the mean of its last 3 evals, per seed.
    whole: list[float]
    last3: list[float]
    # Each seed's final 100-episode success, where every seed has one at the budget.
    finals: list[float] | None


def scored(label: str, entry: Entry, state: Path, budget: int) -> Scored | None:
    """`entry`'s seeds that reached `budget`, scored (None: no seed has)."""
    curves, finals = [], []
    for run in expand([entry]):
        pts = [(x, v) for x, v in evals(state / run.name) if x <= budget]
        if pts and pts[-1][0] >= budget:
            curves.append(([x for x, _ in pts], [v for _, v in pts]))
            finals.append(final_eval(state / run.name) if entry.budget == budget else None)
    if not curves:
        return None
    kept = [f for f in finals if f is not None]
    return Scored(
        label,
        curves,
        [float(np.mean(v)) for _, v in curves],
        [float(np.mean(v[-3:])) for _, v in curves],
        kept if len(kept) == len(finals) else None,
    )


# The two scores every setting is set against the default on.
BUDGET_MEASURE = "Mean eval over the budget"
FINAL_MEASURE = "Final policies' 100-episode success"


def comparison_section(c: Comparison, state: Path, results: Path) -> list[str]:
    """One comparison: a table of every row's seeds (scores with rliable's intervals,
    the crossing of 0.5, the finals), a plot of each row's IQM curve, and each setting's
    contrast with the default on both measures, in sentences the intervals support."""
    b = c.budget
    lines = [
        f"### {c.question}",
        "",
        f"| setting | seeds | mean eval over 0–{b:,} [95 % CI] | mean of the last 3 evals "
        "[95 % CI] | crossing of 0.5 | final policy, 100 episodes, per seed |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    entries = {e.name: e for e in reported(state)}
    data: dict[str, Scored] = {}
    series = []
    for label, name in c.rows:
        if name not in entries:
            continue
        row = scored(label, entries[name], state, b)
        if row is None:
            lines.append(f"| {label} | 0 | not run yet | | | |")
            continue
        data[name] = row
        final = (
            finals_text(row.finals)
            if row.finals is not None
            else (
                f"– (its runs go on to {entries[name].budget:,})"
                if entries[name].budget != b
                else "–"
            )
        )
        reach = stats.censored_median([stats.crossing(x, 0.5) for x in row.curves], b)
        lines.append(
            f"| {label} | {len(row.curves)} | {stats.mean(row.whole)} | {stats.mean(row.last3)} "
            f"| {reach} | {final} |"
        )
        grid, table = stats.common_grid(row.curves)
        iqm = list(stats.iqm_curve(table)[0])
        series.append((list(grid), iqm, f"{label}, IQM of {len(table)}"))
    lines += [
        "",
        "Each setting against the default: the difference of their means with its 95 % "
        "stratified bootstrap interval; P, rliable's probability of improvement (that a seed "
        "of the setting scores above a seed of the default) with its interval; and where the "
        "interval holds 0, the seeds a side that a true difference of the size seen would "
        "need to be found at the 5 % level 80 % of the time, from the seeds' spread. A "
        "difference is called one only where its interval excludes 0 and Welch's t-test "
        "agrees at the 5 % level (a percentile bootstrap over a few seeds runs narrow); a side "
        f"with fewer than {stats.MIN_SEEDS} seeds gets no interval and no verdict.",
        "",
    ]
    default, final_default = c.default, c.final_default or c.default
    for label, name in c.levels:
        if name not in data or default[1] not in data:
            missing = "its seeds" if name not in data else "the default's seeds"
            lines.append(f"- {label}: waits for {missing} to reach {b:,}.")
            continue
        row, base = data[name], data[default[1]]
        said = [
            stats.contrast(label, row.whole, short(default), base.whole).verdict(BUDGET_MEASURE)
        ]
        own = data.get(final_default[1])
        if row.finals is not None and own is not None and own.finals is not None:
            versus = stats.contrast(label, row.finals, short(final_default), own.finals)
            said.append(versus.verdict(FINAL_MEASURE))
        lines.append("- " + " ".join(said))
    if c.pick_for:
        lines.append(pick_line(c, data, entries))
    if c.per_step:
        lines += ["", *per_step_table(c, data)]
    if len(series) > 1:
        png = results / f"comparison-{c.slug}.png"
        plot.draw(series, png, f"{entries[c.default[1]].env}: {c.question.split(':')[0]}")
        lines[2:2] = [f"![{c.question}]({png.name})", ""]
    return lines + [""]


# The success that a comparison's pick is made on (`pick_line`).
PICK_AT = 0.9


def pick_line(c: Comparison, data: dict[str, Scored], entries: dict[str, Entry]) -> str:
    """The setting `c` picks once every seed of every setting has reached the budget: the
    earlier median robust crossing of PICK_AT (a seed that never crosses counting as past
    the budget), and on a tie the higher IQM of the final policies."""
    head = f"- The pick of {c.pick_for}"
    rule = (
        f"(the rule stated before the runs: the earlier median robust crossing of {PICK_AT}, "
        "a seed that never crosses counting as past the budget; on a tie, the higher IQM of "
        "the final policies)"
    )
    waiting = [
        label
        for label, name in c.levels
        if name not in data
        or len(data[name].curves) < entries[name].seeds
        or data[name].finals is None
    ]
    if waiting:
        return f"{head} {rule} waits for every seed of {' and '.join(waiting)}."

    def median(name: str) -> float:
        return stats.median_crossing([stats.crossing(x, PICK_AT) for x in data[name].curves])

    def finals_iqm(name: str) -> float:
        return stats.iqm(data[name].finals or []).value

    ranked = sorted(c.levels, key=lambda level: (median(level[1]), -finals_iqm(level[1])))

    def said(level: tuple[str, str]) -> str:
        m = median(level[1])
        at = f"> {c.budget:,}" if m == math.inf else f"{round(m):,}"
        return f"{level[0]} {at}, final IQM {finals_iqm(level[1]):.2f}"

    return f"{head} {rule}: **{ranked[0][0]}** ({'; '.join(said(x) for x in ranked)})."


def short(row: tuple[str, str]) -> str:
    """A row's label in sentences: up to its first ", "."""
    return row[0].split(", ")[0]


def per_step_table(c: Comparison, data: dict[str, Scored]) -> list[str]:
    """Each setting's mean curve minus the default's at each eval step both reached, with
    the difference's 95 % interval."""
    base = data.get(c.default[1])
    out = []
    for label, name in c.levels:
        if base is None or name not in data:
            continue
        grid, a = stats.common_grid(data[name].curves)
        base_grid, d = stats.common_grid(base.curves)
        steps = [x for x in grid if x in set(base_grid)]
        cells = []
        for x in steps:
            i, j = list(grid).index(x), list(base_grid).index(x)
            cells.append(str(stats.difference(list(a[:, i]), list(d[:, j]))))
        out += [
            f"{label} minus {c.default[0]}, mean eval success at each step [95 % CI]:",
            "",
            "| step | " + " | ".join(f"{x:,}" for x in steps) + " |",
            "| --- |" + " --- |" * len(steps),
            "| difference | " + " | ".join(cells) + " |",
            "",
        ]
    return out


# The README's block of multi-seed results, which report() rewrites between these lines.
HEADLINE_BEGIN = "<!-- scripts/matrix.py writes this table: do not edit by hand -->"
HEADLINE_END = "<!-- end of scripts/matrix.py's table -->"
# The paper's method each of ours is set against in the headline's last column.
PAPER_METHOD = {"ker-ger": "ITER", "her": "plain HER"}


def paper_steps(env: str, method: str) -> str:
    """The paper's steps to 0.8 for our method's counterpart, or its best point below 0.8."""
    points = ANCHORS.get(env, {}).get(PAPER_METHOD.get(method, ""), ())
    name = PAPER_METHOD.get(method, "")
    reach = next((x for x, v in points if v >= 0.8), None)
    if reach is not None:
        return f"{name} ~{reach:,}"
    return "; ".join(f"{name} ~{plot.rate(v)} at {x:,}" for x, v in points[-1:])


def headline(state: Path) -> list[str]:
    """The README's table: each multi-seed entry of the current learner (DDPG, SAC or
    TQC; not a comparison's own), over its finished seeds: the crossings of 0.8 and 0.9
    (censored medians over seeds, min–max), the final 100-episode evaluations (per seed,
    with rliable's IQM and its interval) and wall times."""
    lines = [
        "| task | method | real env steps | seeds done | crossing of 0.8 | crossing of 0.9 "
        "| final 100-episode evals: per seed; IQM [95 % CI] | wall time per seed "
        "| the paper: steps to 0.8 |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for entry in reported(state):
        if entry.seeds < 2 or not entry.current or entry.name in COMPARISON_ONLY:
            continue
        runs = expand([entry])
        finished = [r for r in runs if done(r, state / r.name)]
        if not finished:
            continue
        curves = [plot.read(state / r.name / "eval.csv") for r in finished]
        reach = [
            stats.censored_median([stats.crossing(c, t) for c in curves], entry.budget)
            for t in (0.8, 0.9)
        ]
        finals = [final_eval(state / r.name) for r in finished]
        shown = ", ".join("–" if f is None else f"{f:.2f}" for f in finals)
        if len(finals) > 1 and None not in finals:
            shown += f"; {stats.iqm([f for f in finals if f is not None])}"
        walls = [wall_minutes(state / r.name) for r in finished]
        label = METHODS[entry.method][0]
        if entry.algo != "ddpg":
            label += f", {entry.algo.upper()}"
        lines.append(
            f"| {entry.env} | [{label}](results/matrix/README.md) | {entry.budget:,} "
            f"| {len(finished)} of {len(runs)} | {reach[0]} | {reach[1]} | {shown} | "
            + ", ".join("–" if w is None else f"{w:.0f}" for w in walls)
            + f" min | {paper_steps(entry.env, entry.method)} |"
        )
    return lines


def wall_minutes(folder: Path) -> float | None:
    """The run's wall time so far, from its last progress row (None: no row yet)."""
    progress = rows(folder / "progress.csv")
    return float(progress[-1].get("wall_s", 0) or 0) / 60 if progress else None


class HeadlineError(Exception):
    """The README has no well-formed block for the multi-seed table."""


def write_headline(readme: Path, state: Path) -> None:
    """Replaces the block between HEADLINE_BEGIN and HEADLINE_END in `readme`."""
    text = readme.read_text()
    begin, end = text.find(HEADLINE_BEGIN), text.find(HEADLINE_END)
    if begin < 0 or end < begin:
        raise HeadlineError(
            f"{readme} has no {HEADLINE_BEGIN!r} line followed by {HEADLINE_END!r}: put both "
            "where the multi-seed table goes"
        )
    head, rest = text.split(HEADLINE_BEGIN, 1)
    _, tail = rest.split(HEADLINE_END, 1)
    block = "\n".join([HEADLINE_BEGIN, *headline(state), HEADLINE_END])
    readme.write_text(head + block + tail)


def compute_line(state: Path) -> str:
    """The machine time the runs of the page took, all and the current learner's."""
    minutes = {e: wall_minutes(state / e.name) for e in expand(reported(state))}
    walls = {e: m / 60 for e, m in minutes.items() if m is not None}
    current = [w for e, w in walls.items() if "older learner" not in e.note]
    return (
        f"Total compute: {len(walls)} runs, {sum(walls.values()):.1f} hours of wall time on "
        f"this 2-core machine (both cores for that long: {2 * sum(walls.values()):.0f} "
        "core-hours); the runs "
        f"with the current learner: {len(current)}, {sum(current):.1f} hours. A run's wall time "
        "includes whatever else ran on the machine with it (results/README.md)."
    )


def rows(path: Path) -> list[dict[str, str]]:
    if not path.exists():
        return []
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def evals(folder: Path) -> list[tuple[int, float]]:
    """(scheduled env steps, success) of every eval round logged."""
    path = folder / "eval.csv"
    return list(zip(*plot.read(path), strict=True)) if path.exists() else []


def done(entry: Entry, folder: Path) -> bool:
    return any(steps >= entry.budget for steps, _ in evals(folder))


def has_checkpoint(folder: Path) -> bool:
    return any((folder / "checkpoints").glob("checkpoint-*"))


def pack(entry: Entry, state: Path, results: Path) -> None:
    """Keeps what resuming `entry` needs in `results` (in git): its latest learner checkpoint,
    the replay store's newest checkpoint and the two CSVs; drops it once the entry is done."""
    folder, packed = state / entry.name, results / entry.name / "state"
    shutil.rmtree(packed, ignore_errors=True)
    latest = folder / "checkpoints" / "LATEST"
    # The replay server's checkpoints are named for the log segment after them, oldest first.
    replay = sorted((folder / "replay").glob("replay-*.ckpt"))
    if done(entry, folder) or not latest.exists() or not replay:
        return
    name = latest.read_text().strip()
    shutil.copytree(folder / "checkpoints" / name, packed / "checkpoints" / name)
    shutil.copyfile(latest, packed / "checkpoints" / "LATEST")
    (packed / "replay").mkdir()
    shutil.copyfile(replay[-1], packed / "replay" / replay[-1].name)
    print(f"== {entry.name}: packed into {packed} for resuming elsewhere", flush=True)


def unpack(entry: Entry, state: Path, results: Path) -> None:
    """Fills an empty run folder (a fresh clone, another machine) from `results`: the CSVs,
    so a finished entry counts as done, and the pack of an unfinished one."""
    folder, kept = state / entry.name, results / entry.name
    if (folder / "eval.csv").exists() or not (kept / "eval.csv").exists():
        return
    folder.mkdir(parents=True, exist_ok=True)
    for name in KEPT:
        if (kept / name).exists():
            shutil.copyfile(kept / name, folder / name)
    if (kept / "state").exists():
        shutil.copytree(kept / "state", folder, dirs_exist_ok=True)
        print(f"== {entry.name}: resuming from {kept / 'state'}", flush=True)


def run_entry(entry: Entry, state: Path, ports: tuple[int, int]) -> int:
    folder = state / entry.name
    cmd = entry.command(state, resume=has_checkpoint(folder), ports=ports)
    print(f"== {entry.name}: {' '.join(cmd)}", flush=True)
    child = subprocess.Popen(cmd, cwd=ROOT)
    try:
        return child.wait()
    except KeyboardInterrupt:
        # run.sh stops its processes in order (SIGTERM: a shell started in the background
        # ignores SIGINT).
        child.send_signal(signal.SIGTERM)
        child.wait()
        raise


def seed_label(e: Entry) -> str:
    return f", seed {e.seed}" if e.seeds > 1 else ""


def task_curves(group: list[Entry], state: Path) -> list[tuple[list[int], list[float], str]]:
    """The task plot's lines for one entry's runs: with several finished seeds their IQM
    over the steps all of them reached and a line per seed still running; otherwise a line
    per run."""
    finished = [e for e in group if done(e, state / e.name)]
    if len(finished) < 2:
        finished = []
    lines = [
        (*plot.read(state / e.name / "eval.csv"), e.label + seed_label(e))
        for e in group
        if e not in finished
    ]
    if finished:
        curves = [plot.read(state / e.name / "eval.csv") for e in finished]
        grid, table = stats.common_grid(curves)
        label = f"{group[0].label}, IQM of {len(curves)} finished seeds"
        iqm = stats.iqm_per_step(table[:, None, :])
        lines.insert(0, (list(grid), list(iqm), label))
    return lines


def fmt_steps(steps: int | None) -> str:
    return f"{steps:,}" if steps is not None else "not reached"


# The results page's prose, filled in by report().
PAGE_HEAD = """\
# Learning results: KER + GER against plain HER

Written by `scripts/matrix.py` (do not edit by hand). Each run: `scripts/run.sh` on this
2-core machine, one training actor process (2 envs) and one eval actor; eval success is
the mean of 10 deterministic episodes every {epoch:,} real env steps (the paper's epoch);
the replay server's rate limiter holds 204.8 sampled transitions per real one (the
paper's 40 batches of 256 per 50-step episode, docs/DESIGN.md §5). Runs marked
"older learner" predate the current learner's update order or its zero biases
([results/README.md](../README.md) says which); the multi-seed entries run the
current one.

**The crossing of X** is the first eval step from which the mean of that eval and the \
next {later} ({episodes} episodes) is at least X. One 10-episode \
eval is too noisy to time a policy by (one whose true success is 0.7 scores 0.8 or more \
in a single eval 38 % of the time, over three evals 16 %); the first single eval at or \
above X is given only under that name. Over seeds, a crossing is the **median over all \
seeds**, a seed that never crossed counting as beyond the budget ("> 100,000" once \
half or more miss). IQMs, means and their **95 % intervals** are rliable's \
(`rliable` 1.2.0: its IQM, `trim_mean(x, 0.25)`, and its stratified bootstrap over \
seeds, {bootstrap:,} resamples); with 3 seeds the IQM is the mean.

| run | method | real env steps | last eval | mean of last 3 | crossing of 0.5 | of 0.8 \
| of 0.9 | first single eval ≥ 0.9 | target | wall time | sampled per real transition |
| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"""

COMMANDS_HEAD = """
`.venv/bin/python scripts/matrix.py` runs what is left; each entry is this command (with
`--resume` when it goes on from a checkpoint):

```"""

COMPARISONS_HEAD = """\
## The paper's ablations and the controls it lacks

Each setting's seeds to the budget (only seeds that reached it count) against the
default's. Every verdict below is one its interval supports: where the interval of
a difference holds 0 the two cannot be told apart with the seeds run, and the
sentence says how many seeds a side a true difference of the size seen would need.
"""


def last_steps(progress: Path) -> int:
    """The env steps of a progress.csv's last row; 0 without one."""
    if not progress.exists():
        return 0
    last = rows(progress)[-1:] or [{}]
    return int(last[0].get("env_steps", 0) or 0)


def run_row(entry: Entry, folder: Path, results: Path) -> str:
    """One run's row of the page's table, its CSVs copied into `results`."""
    if not (folder / "eval.csv").exists():
        return (
            f"| {entry.name} | {entry.label} | not started ({entry.budget:,} planned) "
            "| | | | | | | | | |"
        )
    out = results / entry.name
    out.mkdir(exist_ok=True)
    # A run folder unpacked from older results (a resumed entry since finished elsewhere)
    # must not overwrite the newer results: refresh it from them instead.
    source, target = folder, out
    if last_steps(out / "progress.csv") > last_steps(folder / "progress.csv"):
        source, target = out, folder
        print(f"== {entry.name}: {folder} is older than {out}; refreshed from it", flush=True)
    for name in KEPT:
        if (source / name).exists():
            shutil.copyfile(source / name, target / name)
    points = evals(folder)
    curve = ([x for x, _ in points], [v for _, v in points])
    progress = rows(folder / "progress.csv")
    last = progress[-1] if progress else {}
    steps = max(int(last.get("env_steps", 0) or 0), points[-1][0] if points else 0)
    status = f"{steps:,} of {entry.budget:,}" + ("" if done(entry, folder) else " (in progress)")
    last3 = [s for _, s in points[-3:]]
    wall = float(last.get("wall_s", 0) or 0)
    return (
        f"| {entry.name} | {entry.label} | {status} | {points[-1][1]:.2f} "
        f"| {sum(last3) / len(last3):.2f} | "
        + " | ".join(fmt_steps(stats.crossing(curve, t)) for t in THRESHOLDS)
        + f" | {fmt_steps(stats.first_eval_at(curve, 0.9))} "
        f"| {'; '.join(target_verdicts(entry, [curve], done(entry, folder)))} "
        f"| {wall / 60:.0f} min "
        f"| {float(last.get('samples_per_insert', 0) or 0):.1f} |"
    )


def task_section(env: str, matrix: list[Entry], state: Path, results: Path) -> list[str]:
    """One task's curves (a PNG), its entries' seed summaries and every run's evals; empty
    while none of its runs has started."""
    entries = [e for e in matrix if e.env == env and e.name not in COMPARISON_ONLY]
    groups = [[r for r in expand([e]) if (state / r.name / "eval.csv").exists()] for e in entries]
    if not any(groups):
        return []
    png = results / f"{env.lower()}.png"
    plot.draw(
        [curve for g in groups if g for curve in task_curves(g, state)],
        png,
        env,
        ANCHORS.get(env),
    )
    lines = [f"## {env}", "", f"![{env}]({png.name})", ""]
    if env in ANCHORS:
        lines += [f"The paper (its 1-worker curves, read by eye): {anchor_text(env)}.", ""]
    for entry in entries:
        lines += seed_section(expand([entry]), state, results)
    for e in (r for g in groups for r in g):
        per_epoch = ", ".join(f"{s:.1f}" for _, s in evals(state / e.name))
        lines += [
            f"- {e.label}{seed_label(e)} ([eval.csv]({e.name}/eval.csv), "
            f"[progress.csv]({e.name}/progress.csv)), "
            f"every {e.epoch:,} steps from 0: {per_epoch}",
            "",
        ]
    return lines


def report(state: Path, results: Path, readme: Path | None = None) -> Path:
    """Copies each entry's CSVs into `results` and writes its README.md and one PNG per task;
    with `readme`, also that file's multi-seed table (write_headline). Each entry is reported
    over its own count of seeds, or over more where more ran (reported)."""
    results.mkdir(parents=True, exist_ok=True)
    head = PAGE_HEAD.format(
        epoch=EPOCH, later=stats.WINDOW - 1, episodes=10 * stats.WINDOW, bootstrap=stats.BOOTSTRAP
    )
    lines = head.split("\n")
    matrix = reported(state)
    shown = state.relative_to(ROOT) if state.is_relative_to(ROOT) else state
    commands = []
    for entry in expand(matrix):
        lines.append(run_row(entry, state / entry.name, results))
        if (state / entry.name / "eval.csv").exists():
            commands.append(f"{entry.name}: {' '.join(entry.command(shown, resume=False))}")
    lines += COMMANDS_HEAD.split("\n")
    lines += commands + ["```", "", compute_line(state), ""]
    for env in dict.fromkeys(e.env for e in matrix):
        lines += task_section(env, matrix, state, results)
    # A trimmed MATRIX (tests, a user's own) may leave out the comparisons' entries.
    names = {e.name for e in MATRIX}
    comparisons = [c for c in COMPARISONS if any(n in names for _, n in c.levels)]
    if comparisons:
        lines += COMPARISONS_HEAD.split("\n")
    for comparison in comparisons:
        lines += comparison_section(comparison, state, results)
    page = results / "README.md"
    page.write_text("\n".join(lines))
    if readme is not None:
        write_headline(readme, state)
    return page


def interrupted(*_) -> None:
    raise KeyboardInterrupt


def main() -> None:
    # SIGTERM (a batch system, `kill`) stops an entry as cleanly as Ctrl-C does.
    signal.signal(signal.SIGTERM, interrupted)
    p = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument(
        "--only",
        action="append",
        choices=[e.name for e in MATRIX],
        help="run only these entries (repeat)",
    )
    p.add_argument(
        "--list",
        action="store_true",
        help="say what is done and what is left, run nothing",
    )
    p.add_argument(
        "--report",
        action="store_true",
        help="only rewrite the results page from the state folder",
    )
    p.add_argument(
        "--state-dir",
        type=Path,
        default=ROOT / "runs" / "matrix",
        help="run folders (checkpoints, replay store, logs)",
    )
    p.add_argument(
        "--results-dir",
        type=Path,
        default=RESULTS,
        help="where the page, PNGs and CSVs go (the repository's own: the README's "
        "multi-seed table too)",
    )
    p.add_argument(
        "--seeds",
        type=int,
        help="runs per entry, with run.sh --seed 0 .. S-1 (default: each entry's own count); "
        "the page reports each entry's own count, or every seed that ran where more did",
    )
    p.add_argument("--replay-port", type=int, default=50051, help="replay server port of the runs")
    p.add_argument(
        "--learner-port",
        type=int,
        default=50052,
        help="learner's policy port of the runs",
    )
    a = p.parse_args()
    if a.seeds is not None and a.seeds < 1:
        p.error(f"--seeds takes a count of at least 1, not {a.seeds}")
    entries = expand([e for e in MATRIX if not a.only or e.name in a.only], a.seeds)
    # The README quotes the repository's own results, not a scratch folder's.
    readme = ROOT / "README.md" if a.results_dir.resolve() == RESULTS.resolve() else None

    def rewrite() -> Path:
        try:
            return report(a.state_dir, a.results_dir, readme)
        except HeadlineError as e:
            # The page is written; a README to fix by hand must not stop the queue of runs.
            print(f"== warning: the README's table was not rewritten: {e}", file=sys.stderr)
            return a.results_dir / "README.md"

    # The packs of the runs the page reports, and of this call's runs.
    runs = [*expand(reported(a.state_dir, a.results_dir)), *entries]
    for e in {r.name: r for r in runs}.values():
        unpack(e, a.state_dir, a.results_dir)
    if a.list:
        for e in entries:
            folder = a.state_dir / e.name
            pts = evals(folder)
            state = (
                "done"
                if done(e, folder)
                else (f"at {pts[-1][0]:,} steps, resumable" if pts else "not started")
            )
            print(f"{e.name:34} {e.env:22} {e.label:10} {e.budget:>8,} steps  {state}")
        return
    if not a.report:
        for i, e in enumerate(entries, 1):
            if done(e, a.state_dir / e.name):
                print(f"== [{i}/{len(entries)}] {e.name}: done, skipped", flush=True)
                continue
            print(f"== [{i}/{len(entries)}] {e.name}", flush=True)
            try:
                code = run_entry(e, a.state_dir, (a.replay_port, a.learner_port))
            except KeyboardInterrupt:
                pack(e, a.state_dir, a.results_dir)
                print(f"== stopped; wrote {rewrite()}; run again to resume", flush=True)
                sys.exit(130)
            pack(e, a.state_dir, a.results_dir)
            rewrite()
            if code != 0:
                sys.exit(f"matrix: {e.name} failed (exit {code}); see {a.state_dir / e.name}/*.log")
    print(f"== wrote {rewrite()}", flush=True)


if __name__ == "__main__":
    main()
