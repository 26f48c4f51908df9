"""The curves of ``actor/bench/bench_actor.py``: its JSON lines (a results file holding them
among other text will do) drawn as one PNG of env steps/s of one process against the envs
it steps together, one line per loop (policy + exploration, and + streaming to replay where
the run had --replay), with raw ``env.step`` of one env and 90 % of it as horizontal lines.

    .venv/bin/python actor/bench/plot_actor_envs.py results/bench/actor/DATE.md OUT.png
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

LOOPS = (
    ("policy_steps_per_s", "policy + exploration"),
    ("replay_steps_per_s", "+ streaming to replay"),
)


class ResultsError(ValueError):
    """The results file does not hold exactly one bench_actor run."""


def read(path: Path) -> tuple[dict, list[dict]]:
    """The raw line and the per-envs rows of the one bench_actor run in ``path``."""
    raws, rows = [], []
    for line in path.read_text().splitlines():
        line = line.strip()
        if not (line.startswith("{") and '"kind"' in line):
            continue
        row = json.loads(line)
        if row.get("kind") == "raw":
            raws.append(row)
        elif row.get("kind") == "actor":
            rows.append(row)
    if not raws or not rows:
        raise ResultsError(f"no bench_actor lines (a raw line and envs rows) in {path}")
    # One raw rate is the reference of every row, so two runs in one file cannot share a plot.
    if len(raws) > 1 or len({r["env"] for r in rows}) > 1:
        raise ResultsError(f"{path} holds more than one bench_actor run; plot one at a time")
    return raws[0], sorted(rows, key=lambda r: r["envs"])


def draw(raw: dict, rows: list[dict], out: Path) -> None:
    fig, ax = plt.subplots(figsize=(7, 4.5))
    envs = [r["envs"] for r in rows]
    for key, label in LOOPS:
        pts = [(r["envs"], r[key]) for r in rows if key in r]
        if pts:
            ax.plot([m for m, _ in pts], [v for _, v in pts], marker="o", label=label)
    ax.axhline(raw["steps_per_s"], color="black", ls="--", label="raw env.step, one env")
    ax.axhline(0.9 * raw["steps_per_s"], color="grey", ls=":", label="90 % of raw (target)")
    ax.set_xticks(envs)
    ax.set_xlabel("envs per process")
    ax.set_ylabel("env steps/s")
    ax.set_ylim(bottom=0)
    ax.set_title(f"{raw['env']}, one actor process, {raw['steps']} steps a measurement")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out, dpi=110)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("results", type=Path, help="bench_actor.py's stdout (JSON lines)")
    p.add_argument("out", type=Path, help="the PNG to write")
    a = p.parse_args(argv)
    try:
        raw, rows = read(a.results)
    except (OSError, ResultsError) as e:
        print(f"plot_actor_envs: {e}", file=sys.stderr)
        return 2
    draw(raw, rows, a.out)
    print(f"wrote {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
