"""Draws a learning curve: eval success against real env steps, from one or more run
folders' eval.csv (the eval actor's rounds) or progress.csv (the learner's eval windows),
or learner/bench/reference_her.py's CSV (its test episodes per epoch), or
actor/bench/sb3_push.py's eval.csv (SB3's deterministic evals), one line each,
labelled by --label or the run folder's name.

    .venv/bin/python scripts/plot.py runs/x/eval.csv [more.csv ...] -o curve.png
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

# The column that holds a CSV's eval success, one per kind of CSV read() knows.
SUCCESS_COLUMNS = ("success_rate", "test_success", "eval_success")


def read(path: Path) -> tuple[list[int], list[float]]:
    """(env steps, eval success) from an eval.csv, a progress.csv, a reference CSV or an
    SB3 eval.csv; ValueError, naming the file, for a CSV of none of these kinds."""
    steps, success = [], []
    with open(path) as f:
        rows = csv.DictReader(f)
        if not set(SUCCESS_COLUMNS) & set(rows.fieldnames or ()):
            raise ValueError(
                f"{path} has none of the columns {', '.join(SUCCESS_COLUMNS)}: give a run's "
                "eval.csv or progress.csv"
            )
        for row in rows:
            if "success_rate" in row:
                # The eval actor's rounds are scheduled; SB3's evals land on the step.
                steps.append(int(row.get("scheduled_steps") or row["env_steps"]))
                success.append(float(row["success_rate"]))
            elif "test_success" in row:
                steps.append(int(row["env_steps"]))
                success.append(float(row["test_success"]))
            elif row["eval_success"]:
                steps.append(int(row["env_steps"]))
                success.append(float(row["eval_success"]))
    return steps, success


def rate(v: float) -> str:
    """A success rate with the digits it was given: 0.8, 1.0, 0.92."""
    return f"{v:.1f}" if round(v, 1) == v else f"{v:.2f}"


def mark_anchors(ax, anchors, right: float) -> None:
    """The paper's points per method ({method: ((steps, success), ...)}) as stars joined by a
    dotted line; points past `right` (the runs' last step) are named in the legend instead."""
    colors = ("black", "tab:gray", "tab:brown", "tab:olive")
    for i, (method, points) in enumerate(anchors.items()):
        color = colors[i % len(colors)]
        shown = [(s, v) for s, v in points if s <= right]
        past = [f"{rate(v)} at ~{s:,}" for s, v in points if s > right]
        label = f"the paper's {method} (read off its figure)"
        if past:
            label += f"; {', '.join(past)}, off the plot"
        xs, ys = [s for s, _ in shown], [v for _, v in shown]
        ax.plot(xs, ys, color=color, linestyle=":", marker="*", markersize=10, label=label)
    ax.set_xlim(left=0, right=right * 1.03)


def finish(fig, ax, output: Path, title: str) -> None:
    """The axes every curve here shares, then the PNG."""
    ax.set_xlabel("real env steps")
    ax.set_ylabel("eval success (mean of one eval's episodes)")
    ax.set_ylim(-0.02, 1.02)
    ax.grid(alpha=0.3)
    ax.legend(loc="upper left", fontsize="small", framealpha=0.85)
    ax.set_title(title)
    fig.tight_layout()
    fig.savefig(output)
    plt.close(fig)


def draw(
    series: list[tuple[list[int], list[float], str]], output: Path, title: str, anchors=None
) -> None:
    """One line per (steps, success, label), and the paper's points where given
    (mark_anchors), into a PNG at `output`."""
    fig, ax = plt.subplots(figsize=(7, 4.2), dpi=110)
    for steps, success, label in series:
        ax.plot(steps, success, marker="o", markersize=3, label=label)
    if anchors:
        mark_anchors(ax, anchors, max(max(steps, default=0) for steps, _, _ in series))
    finish(fig, ax, output, title)


def draw_seeds(curves, grid, iqm, lo, hi, output: Path, title: str, anchors=None) -> None:
    """Each seed's curve faint, and over the steps all seeds reached rliable's IQM with its
    95 % stratified bootstrap interval (scripts/seeds.py), and the paper's points where
    given, into a PNG at `output`."""
    fig, ax = plt.subplots(figsize=(7, 4.2), dpi=110)
    for steps, success in curves:
        ax.plot(steps, success, color="tab:blue", alpha=0.25, linewidth=1)
    ax.fill_between(grid, lo, hi, color="tab:blue", alpha=0.2, label="95 % interval (rliable)")
    ax.plot(
        grid, iqm, color="tab:blue", marker="o", markersize=3, label=f"IQM of {len(curves)} seeds"
    )
    if anchors:
        mark_anchors(ax, anchors, max(max(steps, default=0) for steps, _ in curves))
    finish(fig, ax, output, title)


def main() -> None:
    p = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("csv", nargs="+", type=Path, help="eval.csv, progress.csv or reference CSVs")
    p.add_argument("-o", "--output", type=Path, required=True, help="the PNG to write")
    p.add_argument("--label", action="append", help="one per csv, in order")
    p.add_argument("--title", default=None, help="the plot's title (default: none)")
    a = p.parse_args()
    labels = a.label or [c.parent.name for c in a.csv]
    if len(labels) != len(a.csv):
        p.error(f"give one --label per csv ({len(a.csv)} csv files, {len(labels)} labels)")
    try:
        series = [(*read(path), label) for path, label in zip(a.csv, labels, strict=True)]
    except (OSError, ValueError) as e:
        p.error(str(e))
    draw(
        series,
        a.output,
        a.title or ", ".join(labels),
    )
    print(f"wrote {a.output}")


if __name__ == "__main__":
    main()
