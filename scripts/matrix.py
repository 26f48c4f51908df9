"""The learning matrix: KER + GER against plain HER on the Fetch tasks (issue #8).

Runs every entry of MATRIX in order through scripts/run.sh (the paper's protocol: 10
deterministic eval episodes every 5,000 real env steps, the rate limiter holding the paper's
samples-per-insert ratio), skips entries already done, resumes an interrupted one from its
checkpoints (learner and replay store, both in its run folder), and after each entry writes
the results page: one curve per task with both methods, a table of steps to 0.5 / 0.8 / 0.9
eval success, wall time, the ratio held and the exact command, and the raw CSVs.

    .venv/bin/python scripts/matrix.py            # run what is not done, then report
    .venv/bin/python scripts/matrix.py --list     # what is done, what is left
    .venv/bin/python scripts/matrix.py --report   # only rewrite the results page
    .venv/bin/python scripts/matrix.py --only fetchpush-her
    .venv/bin/python scripts/matrix.py --only push-ker-ger --seeds 2   # its seeds 0 and 1
    .venv/bin/python scripts/matrix.py --only push-ker1 --seeds 4      # 2 more than its own

Entries with several seeds (issue #23) run once per seed (run.sh --seed 0, 1, ...; seed k's
run folder is NAME-seedK), and the page summarises them: the mean over seeds with a 95 %
bootstrap band, the IQM, steps to 0.5 / 0.8 / 0.9 as the median over seeds with min-max,
each seed's 100-episode final evaluation and wall time (scripts/seeds.py), over the entry's
own count of seeds or every seed that ran where --seeds ran more. The paper's
ablations get a table each, with what the settings' order shows; and the README's table
of multi-seed results is rewritten from the finished seeds (only when the results go to
the repository's own results/matrix).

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
    # Issue #8's target for this task with KER + GER: eval success >= target within `within` steps.
    target: float | None = None
    within: int | None = None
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

    def for_seed(self, seed: int) -> Entry:
        """The run of this entry with run.sh --seed `seed`."""
        name = self.name if seed == 0 else f"{self.name}-seed{seed}"
        return dataclasses.replace(self, name=name, seed=seed, group=self.name)

    @property
    def label(self) -> str:
        label = METHODS[self.method][0]
        return f"{label} ({self.note})" if self.note else label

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
        return cmd


CURRENT = "current learner"
# The learners that runs from before issue #23 used (results/README.md): the actor's step
# after the critic's, and burn's Glorot-drawn biases; or those biases alone.
ORDER_AND_BIASES = "older learner: update order, biases"
BIASES = "older learner: biases"
# Trajectories stored per real episode and the run.sh flags that give them: the server keeps
# 1 + --ker-reflections random reflections and, with --ker-mirror (on), the mirror of each.
KER_TRAJECTORIES = {
    1: ("--no-ker",),
    2: ("--replay-arg=--ker-reflections=0",),
    4: ("--replay-arg=--ker-reflections=1",),
    8: ("--replay-arg=--ker-reflections=3",),
}
# GER's ablation: goal copies per sampled transition besides the HER goal (4 is the default).
GER_COPIES = (0, 1, 2)
# Seeds a side of the paper's three contrasts (1 KER trajectory against 16, 0 GER copies
# against 4, KER at sample against at insert); the other ablation settings have 2.
CONTRAST_SEEDS = 5


def plural(n: int, one: str, many: str) -> str:
    return f"{n} {one if n == 1 else many}"


# The order issue #8 asks for: the headline first, then the other tasks, baselines where time
# allows.
MATRIX = [
    Entry(
        "fetchpush-ker-ger",
        "FetchPush-v4",
        "ker-ger",
        100_000,
        0.9,
        100_000,
        note=ORDER_AND_BIASES,
    ),
    Entry("fetchpush-her", "FetchPush-v4", "her", 100_000, note=ORDER_AND_BIASES),
    Entry(
        "fetchslide-ker-ger",
        "FetchSlide-v4",
        "ker-ger",
        100_000,
        0.8,
        90_000,
        note=ORDER_AND_BIASES,
    ),
    Entry(
        "fetchpickandplace-ker-ger",
        "FetchPickAndPlace-v4",
        "ker-ger",
        300_000,
        0.8,
        275_000,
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
        0.8,
        90_000,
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
    # Issue #23: several seeds each, all with the current learner.
    Entry("push-ker-ger", "FetchPush-v4", "ker-ger", 100_000, 0.9, 100_000, seeds=5, note=CURRENT),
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
    Entry("push-default", "FetchPush-v4", "ker-ger", 60_000, seeds=2, note="default settings"),
]


@dataclass(frozen=True)
class Ablation:
    """One of the paper's ablations: one task and budget at several settings, each an entry
    of MATRIX; the last setting is the default. An entry whose runs go past the budget is
    cut there, and its final policies are not the budget's."""

    question: str
    # (setting, entry name), in the order the page lists them.
    levels: tuple[tuple[str, str], ...]
    # Whether the settings are ordered, so the page says whether the results rise with them.
    ordered: bool = True
    budget: int = 60_000

    @property
    def slug(self) -> str:
        return self.levels[0][1]


ABLATIONS = (
    Ablation(
        "KER trajectories per real episode (GER on)",
        tuple((str(n), f"push-ker{n}") for n in KER_TRAJECTORIES)
        + (("16, the default", "push-default"),),
    ),
    Ablation(
        "GER goal copies per sampled transition (KER's 16 trajectories)",
        tuple((str(n), f"push-ger{n}") for n in GER_COPIES) + (("4, the default", "push-default"),),
    ),
    Ablation(
        "KER at sample (one reflection drawn per sampled transition) or at insert (stored)",
        (("at sample", "push-ker-at-sample"), ("at insert, the default", "push-default")),
        ordered=False,
    ),
)
# Entries that exist only as an ablation's setting or default: the page shows them there, not
# among the task's runs.
ABLATION_ONLY = {name for a in ABLATIONS for _, name in a.levels}


# What the paper's authors report, read off their 1-worker ITER and plain HER curves
# (docs/DESIGN.md §6): (real env steps, eval success) points of each method, 1 epoch = 5,000
# steps. The page states them and the task plots mark them.
ANCHORS: dict[str, dict[str, tuple[tuple[int, float], ...]]] = {
    "FetchPush-v4": {"ITER": ((85_000, 0.8), (140_000, 1.0)), "plain HER": ((1_000_000, 0.8),)},
    "FetchSlide-v4": {"ITER": ((90_000, 0.8),), "plain HER": ((250_000, 0.8),)},
    "FetchPickAndPlace-v4": {
        "ITER": ((275_000, 0.8), (350_000, 0.92)),
        "plain HER": ((1_000_000, 0.6),),
    },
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


def seed_section(group: list[Entry], state: Path, results: Path) -> list[str]:
    """The multi-seed summary of one entry over its finished seeds (a seed still running
    would cut the shared steps short): a table and a curve with the mean, its 95 %
    bootstrap band over seeds, the IQM and each seed drawn faint."""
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
        "| over seeds | " + " | ".join(f"{x:,}" for x in grid[-6:]) + " |",
        "| --- |" + " --- |" * len(grid[-6:]),
    ]
    if len(grid):
        lo, hi = stats.bootstrap_band(table)
        mean, iqm = table.mean(axis=0), stats.iqm(table, axis=0)
        cells = [f"{m:.2f} [{a:.2f}, {b:.2f}]" for m, a, b in zip(mean, lo, hi, strict=True)]
        lines.append("| mean [95 % bootstrap] | " + " | ".join(cells[-6:]) + " |")
        lines.append("| IQM | " + " | ".join(f"{v:.2f}" for v in iqm[-6:]) + " |")
        png = results / f"{head.group}-seeds.png"
        plot.draw_seeds(
            curves, grid, mean, lo, hi, png, f"{head.env}: {head.label}", ANCHORS.get(head.env)
        )
        lines[2:2] = [f"![{head.group}]({png.name})", ""]
    lines += [""]
    for t in THRESHOLDS:
        reach = stats.median_range([stats.steps_to(c, t) for c in curves])
        lines.append(f"- steps to {t}: {reach} (median over seeds, min–max)")
    finals = [final_eval(state / e.name) for e in ran]
    shown = ", ".join("–" if f is None else f"{f:.2f}" for f in finals)
    lines.append(f"- final policy, 100 episodes, per seed: {shown}")
    walls = [wall_minutes(state / e.name) for e in ran]
    lines.append(
        "- wall time per seed: " + ", ".join("–" if w is None else f"{w:.0f} min" for w in walls)
    )
    return lines + [""]


def ablation_section(ablation: Ablation, state: Path, results: Path) -> list[str]:
    """One ablation's table (per setting, over the seeds that reached the budget: the mean
    eval success over the whole budget, the mean of the last 3 evals, steps to 0.5 and 0.8,
    each seed's 100-episode evaluation of its final policy),
    a plot of each setting's mean curve, and what the numbers say about the order."""
    b = ablation.budget
    lines = [
        f"### {ablation.question}",
        "",
        f"| setting | seeds | mean eval over 0–{b:,} (min–max over seeds) "
        "| mean of the last 3 evals | steps to 0.5 | steps to 0.8 "
        "| final policy, 100 episodes, per seed |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    scores: list[tuple[str, float | None]] = []
    # Each setting's mean over seeds of its final policies' 100-episode success, where every
    # seed has one at the budget.
    final_scores: list[tuple[str, float | None]] = []
    series = []
    entries = {e.name: e for e in reported(state)}
    # A default with more seeds than the settings counts as many as they have.
    settings = [entries[n].seeds for _, n in ablation.levels[:-1] if n in entries]
    count = min(settings, default=None)
    for setting, name in ablation.levels:
        if name not in entries:
            continue
        entry = entries[name]
        curves, finals = [], []
        for run in expand([entry])[:count]:
            pts = [(x, v) for x, v in evals(state / run.name) if x <= b]
            if pts and pts[-1][0] >= b:
                curves.append(([x for x, _ in pts], [v for _, v in pts]))
                finals.append(final_eval(state / run.name))
        # A run with a longer budget has its final policy past this one's.
        at_budget = entry.budget == b
        final = (
            ", ".join("–" if f is None else f"{f:.2f}" for f in finals)
            if at_budget
            else f"– (its runs go on to {entry.budget:,})"
        )
        scored = at_budget and finals and None not in finals
        final_scores.append((setting, float(np.mean(finals)) if scored else None))
        if not curves:
            lines.append(f"| {setting} | 0 | not run yet | | | | |")
            scores.append((setting, None))
            continue
        whole = [float(np.mean(v)) for _, v in curves]
        last3 = [float(np.mean(v[-3:])) for _, v in curves]
        scores.append((setting, float(np.mean(whole))))
        spread = f"{np.mean(whole):.2f} ({min(whole):.2f}–{max(whole):.2f})"
        lines.append(
            f"| {setting} | {len(curves)} | {spread} "
            f"| {np.mean(last3):.2f} | "
            + " | ".join(
                stats.median_range([stats.steps_to(c, t) for c in curves]) for t in (0.5, 0.8)
            )
            + f" | {final} |"
        )
        grid, table = stats.common_grid(curves)
        series.append((list(grid), list(table.mean(axis=0)), f"{setting}, mean of {len(curves)}"))
    lines += ["", ordering(ablation, scores), ""]
    if len(final_scores) == len(ablation.levels) and all(v is not None for _, v in final_scores):
        lines += [ordering(ablation, final_scores, FINAL_MEASURE), ""]
    if series:
        png = results / f"ablation-{ablation.slug}.png"
        plot.draw(series, png, f"FetchPush-v4: {ablation.question}")
        lines[2:2] = [f"![{ablation.question}]({png.name})", ""]
    return lines


# What an ablation's verdicts are judged on: the evals over the whole budget, and the final
# policies' 100-episode evaluations (fewer points, each less noisy).
BUDGET_MEASURE = "The mean eval over the budget"
FINAL_MEASURE = "The final policies' mean 100-episode success"


def ordering(
    ablation: Ablation, scores: list[tuple[str, float | None]], measure: str = BUDGET_MEASURE
) -> str:
    """What the settings' scores (by `measure`) say: for ordered settings whether they rise
    with every step and by how much each step adds; otherwise the difference to the
    default."""
    finished = [(name, v) for name, v in scores if v is not None]
    if len(finished) < len(scores):
        return (
            f"{len(finished)} of {len(scores)} settings have finished; the order is judged "
            "once all have."
        )
    if not ablation.ordered:
        (a, x), (d, y) = scores[0], scores[-1]
        return f"{measure}: {d} {y:.2f}, {a} {x:.2f} ({y - x:+.2f} for {d})."
    # Steps as the page prints them, to 2 decimals: a step that prints as +0.00 is flat.
    steps = [(a, b, round(y - x, 2)) for (a, x), (b, y) in itertools.pairwise(scores)]
    gains = ", ".join(f"{a} → {b}: {d:+.2f}" for a, b, d in steps)
    falls = [f"{a} to {b}" for a, b, d in steps if d < 0]
    flats = [f"{a} to {b}" for a, b, d in steps if d == 0]
    if falls:
        verdict = "is not monotonic: it falls from " + ", from ".join(falls)
    elif flats:
        verdict = "never falls, but is flat from " + ", from ".join(flats)
    else:
        verdict = "rises with every setting"
    return f"{measure} {verdict} ({gains})."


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
    """The README's table: each multi-seed entry with the current learner, over its
    finished seeds: steps to 0.8 and 0.9 (median, min–max), each seed's 100-episode final
    evaluation and wall time."""
    lines = [
        "| task | method | seeds done | steps to 0.8 | steps to 0.9 "
        "| final 100-episode evals | wall time per seed | the paper: steps to 0.8 |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for entry in reported(state):
        if entry.seeds < 2 or entry.note != CURRENT:
            continue
        runs = expand([entry])
        finished = [r for r in runs if done(r, state / r.name)]
        if not finished:
            continue
        curves = [plot.read(state / r.name / "eval.csv") for r in finished]
        reach = [
            stats.median_range([stats.steps_to(c, t) for c in curves]).replace(
                "not reached", f"not in {entry.budget:,}"
            )
            for t in (0.8, 0.9)
        ]
        finals = [final_eval(state / r.name) for r in finished]
        walls = [wall_minutes(state / r.name) for r in finished]
        label = METHODS[entry.method][0]
        lines.append(
            f"| {entry.env} | [{label}](results/matrix/README.md) "
            f"| {len(finished)} of {len(runs)} | {reach[0]} | {reach[1]} | "
            + ", ".join("–" if f is None else f"{f:.2f}" for f in finals)
            + " | "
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
    """The machine time the runs of the page took, all and issue #23's."""
    minutes = {e: wall_minutes(state / e.name) for e in expand(reported(state))}
    walls = {e: m / 60 for e, m in minutes.items() if m is not None}
    current = [w for e, w in walls.items() if "older learner" not in e.note]
    return (
        f"Total compute: {len(walls)} runs, {sum(walls.values()):.1f} hours of wall time on "
        f"this 2-core machine (both cores for that long: {2 * sum(walls.values()):.0f} "
        "core-hours); issue #23's runs "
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
    the replay store's checkpoint and the two CSVs; drops it once the entry is done."""
    folder, packed = state / entry.name, results / entry.name / "state"
    shutil.rmtree(packed, ignore_errors=True)
    latest = folder / "checkpoints" / "LATEST"
    if (
        done(entry, folder)
        or not latest.exists()
        or not (folder / "replay" / "replay.ckpt").exists()
    ):
        return
    name = latest.read_text().strip()
    shutil.copytree(folder / "checkpoints" / name, packed / "checkpoints" / name)
    shutil.copyfile(latest, packed / "checkpoints" / "LATEST")
    (packed / "replay").mkdir()
    shutil.copyfile(folder / "replay" / "replay.ckpt", packed / "replay" / "replay.ckpt")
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
    """The task plot's lines for one entry's runs: with several finished seeds their mean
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
        label = f"{group[0].label}, mean of {len(curves)} finished seeds"
        lines.insert(0, (list(grid), list(table.mean(axis=0)), label))
    return lines


def fmt_steps(steps: int | None) -> str:
    return f"{steps:,}" if steps is not None else "not reached"


def report(state: Path, results: Path, readme: Path | None = None) -> Path:
    """Copies each entry's CSVs into `results` and writes its README.md and one PNG per task;
    with `readme`, also that file's multi-seed table (write_headline). Each entry is reported
    over its own count of seeds, or over more where more ran (reported)."""
    results.mkdir(parents=True, exist_ok=True)
    lines = [
        "# Learning results: KER + GER against plain HER",
        "",
        "Written by `scripts/matrix.py` (do not edit by hand). Each run: `scripts/run.sh` on this",
        "2-core machine, one training actor process (2 envs) and one eval actor; eval success is",
        f"the mean of 10 deterministic episodes every {EPOCH:,} real env steps "
        "(the paper's epoch);",
        "the replay server's rate limiter holds 204.8 sampled transitions per real one (the",
        'paper\'s 40 batches of 256 per 50-step episode, docs/DESIGN.md §5). "steps to X" is the',
        "first eval at or above X (single 10-episode evals are noisy: see the curves). Runs",
        'marked "older learner" predate the current learner\'s update order or its zero biases',
        "([results/README.md](../README.md) says which); issue #23's seeds all run the",
        "current one.",
        "",
        "| run | method | real env steps | last eval | mean of last 3 | steps to 0.5 | to 0.8 "
        "| to 0.9 | target | wall time | sampled per real transition |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    commands = []
    matrix = reported(state)
    for entry in expand(matrix):
        folder = state / entry.name
        if not (folder / "eval.csv").exists():
            lines.append(
                f"| {entry.name} | {entry.label} | not started ({entry.budget:,} planned) "
                "| | | | | | | | |"
            )
            continue
        out = results / entry.name
        out.mkdir(exist_ok=True)
        for name in KEPT:
            if (folder / name).exists():
                shutil.copyfile(folder / name, out / name)
        points = evals(folder)
        curve = ([x for x, _ in points], [v for _, v in points])
        progress = rows(folder / "progress.csv")
        last = progress[-1] if progress else {}
        steps = max(int(last.get("env_steps", 0) or 0), points[-1][0] if points else 0)
        status = f"{steps:,} of {entry.budget:,}" + (
            "" if done(entry, folder) else " (in progress)"
        )
        last3 = [s for _, s in points[-3:]]
        target = ""
        if entry.target is not None:
            first = stats.steps_to(curve, entry.target)
            reached = first if first is not None and first <= entry.within else None
            past = done(entry, folder) or points[-1][0] >= entry.within
            verdict = "met" if reached is not None else ("missed" if past else "open")
            target = f"≥ {entry.target} by {entry.within:,}: {verdict}"
        wall = float(last.get("wall_s", 0) or 0)
        lines.append(
            f"| {entry.name} | {entry.label} | {status} | {points[-1][1]:.2f} "
            f"| {sum(last3) / len(last3):.2f} | "
            + " | ".join(fmt_steps(stats.steps_to(curve, t)) for t in THRESHOLDS)
            + f" | {target} | {wall / 60:.0f} min "
            f"| {float(last.get('samples_per_insert', 0) or 0):.1f} |"
        )
        shown = state.relative_to(ROOT) if state.is_relative_to(ROOT) else state
        commands.append(f"{entry.name}: {' '.join(entry.command(shown, resume=False))}")
    lines += [
        "",
        "`.venv/bin/python scripts/matrix.py` runs what is left; each entry is this command (with",
        "`--resume` when it goes on from a checkpoint):",
        "",
        "```",
    ]
    lines += commands + ["```", "", compute_line(state), ""]
    for env in dict.fromkeys(e.env for e in matrix):
        entries = [e for e in matrix if e.env == env and e.name not in ABLATION_ONLY]
        groups = [
            [r for r in expand([e]) if (state / r.name / "eval.csv").exists()] for e in entries
        ]
        if not any(groups):
            continue
        png = results / f"{env.lower()}.png"
        plot.draw(
            [curve for g in groups if g for curve in task_curves(g, state)],
            png,
            env,
            ANCHORS.get(env),
        )
        lines += [f"## {env}", "", f"![{env}]({png.name})", ""]
        if env in ANCHORS:
            lines += [f"The paper (its 1-worker curves, read by eye): {anchor_text(env)}.", ""]
        for entry in entries:
            lines += seed_section(expand([entry]), state, results)
        for e in (r for g in groups for r in g):
            pts = evals(state / e.name)
            per_epoch = ", ".join(f"{s:.1f}" for _, s in pts)
            lines += [
                f"- {e.label}{seed_label(e)} ([eval.csv]({e.name}/eval.csv), "
                f"[progress.csv]({e.name}/progress.csv)), "
                f"every {e.epoch:,} steps from 0: {per_epoch}",
                "",
            ]
    # A trimmed MATRIX (tests, a user's own) may leave out the ablations' entries.
    names = {e.name for e in MATRIX}
    ablations = [a for a in ABLATIONS if any(n in names for _, n in a.levels[:-1])]
    if ablations:
        lines += [
            "## The paper's ablations, FetchPush-v4",
            "",
            "Each setting's seeds to 60,000 real env steps, the default's (push-default) as",
            "well; only seeds that reached 60,000 count. With 2 seeds of 10-episode evals, a",
            "difference smaller than the spread between a setting's seeds is not a finding.",
            "The last column, each seed's final policy over 100 episodes, is the least noisy",
            "figure; each ablation's order is judged on both.",
            "",
        ]
    for ablation in ablations:
        lines += ablation_section(ablation, state, results)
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
