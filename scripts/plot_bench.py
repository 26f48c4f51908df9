"""Plots of the cost curves whose raw outputs are tables (docs/benchmarks.md, "How the cost
grows"), one PNG each:

- ``learner``: `learner/bench/compare_torch.sh` output, updates/s and GFLOP/s against rows
  per batch, each algorithm at 1 and 2 threads, burn beside PyTorch;
- ``checkpoint``: `cargo run --example checkpoint_cost` output, checkpoint size, write and
  restore time against the stored trajectories, and the restart against the log's length;
- ``transport``: `actor/bench/bench_transport.py` output, episodes/s and ack latency p50
  and p99 against actor processes, gRPC beside shared memory.

    .venv/bin/python scripts/plot_bench.py learner results/bench/learner/DATE.md OUT.png

The curves of the replay examples that print JSON lines are drawn by
replay/bench/plot_curves.py.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def markdown_tables(text: str) -> list[tuple[str, list[list[str]]]]:
    """Every Markdown table in ``text`` with the heading above it, as rows of cells, header
    first, rule dropped."""
    tables, current, heading = [], [], ""
    for line in text.splitlines() + [""]:
        if line.startswith("|"):
            cells = [c.strip() for c in line.strip().strip("|").split("|")]
            if not all(set(c) <= {"-", " ", ":"} for c in cells):
                current.append(cells)
            continue
        if current:
            tables.append((heading, current))
            current = []
        if line.startswith("#"):
            heading = line.lstrip("#").strip()
    return tables


def number(cell: str) -> float:
    return float(cell.replace(",", "").rstrip("x%"))


def learner(text: str, out: Path) -> None:
    rows = []
    for line in text.splitlines():
        f = line.split()
        if len(f) >= 8 and f[0] in ("ddpg", "sac", "tqc") and f[1].isdigit():
            rows.append(f)
    if not rows:
        sys.exit("plot_bench: no compare_torch.sh rows (algo threads batch burn PyTorch ...)")
    fig, (rate, flops) = plt.subplots(1, 2, figsize=(11, 4.2))
    for algo, color in (("ddpg", "C0"), ("sac", "C1"), ("tqc", "C2")):
        for threads, style in (("1", "--"), ("2", "-")):
            sel = [r for r in rows if r[0] == algo and r[1] == threads]
            x = [int(r[2]) for r in sel]
            label = f"{algo.upper()}, {threads} thread{'s' if threads == '2' else ''}"
            rate.plot(x, [float(r[3]) for r in sel], style, color=color, marker="o", label=label)
            rate.plot(x, [float(r[4]) for r in sel], style, color=color, marker="x", alpha=0.4)
            flops.plot(x, [float(r[6]) for r in sel], style, color=color, marker="o")
            flops.plot(x, [float(r[7]) for r in sel], style, color=color, marker="x", alpha=0.4)
    for ax, title in ((rate, "updates/s"), (flops, "GFLOP/s")):
        ax.set_xscale("log", base=2)
        ax.set_xlabel("rows per batch")
        ax.set_title(f"{title} (o burn, x PyTorch)")
        ax.grid(alpha=0.3)
    rate.set_yscale("log")
    rate.legend(fontsize=8)
    flops.set_ylim(bottom=0)
    fig.tight_layout()
    fig.savefig(out, dpi=110)


def checkpoint(text: str, out: Path) -> None:
    tables = [t for _, t in markdown_tables(text)]
    if len(tables) < 2:
        sys.exit("plot_bench: a checkpoint_cost output has two tables (fills, then logs)")
    fills, logs = tables[0], tables[1]
    col = {name: i for i, name in enumerate(fills[0])}
    x = [number(r[col["trajectories"]]) for r in fills[1:]]
    fig, (size, time, log) = plt.subplots(1, 3, figsize=(13, 4))
    size.plot(x, [number(r[col["checkpoint (MB)"]]) for r in fills[1:]], "o-", label="checkpoint")
    size.plot(x, [number(r[col["store (MB in memory)"]]) for r in fills[1:]], "s--", label="store")
    size.set_ylabel("MB")
    size.legend()
    time.plot(x, [number(r[col["write (s)"]]) for r in fills[1:]], "o-", label="write")
    time.plot(x, [number(r[col["restore (s)"]]) for r in fills[1:]], "s-", label="restore")
    time.set_ylabel("s")
    time.legend()
    for ax in (size, time):
        ax.set_xlabel("stored trajectories (KER's copies included)")
    lcol = {name: i for i, name in enumerate(logs[0])}
    episodes = [number(r[lcol["real episodes in the log"]]) for r in logs[1:]]
    log.plot(episodes, [number(r[lcol["restore: checkpoint + log (s)"]]) for r in logs[1:]], "o-")
    log.plot(episodes, [number(r[lcol["of which the log (s)"]]) for r in logs[1:]], "s--")
    log.legend(["checkpoint + log", "of which the log"])
    log.set_xlabel("real episodes in the log")
    log.set_ylabel("restart (s)")
    for ax, title in ((size, "size"), (time, "write and restore"), (log, "restart")):
        ax.set_title(title)
        ax.set_ylim(bottom=0)
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(out, dpi=110)


def transport(text: str, out: Path) -> None:
    tables = [(h, t) for h, t in markdown_tables(text) if t[0][:2] == ["actors", "transport"]]
    if not tables:
        sys.exit("plot_bench: no bench_transport.py table (| actors | transport | ...)")
    fig, (rate, latency) = plt.subplots(1, 2, figsize=(12, 4.6))
    for (heading, table), style in zip(tables, ("-", "--", ":", "-."), strict=False):
        col = {name: i for i, name in enumerate(table[0])}
        for name, color in (("grpc", "C0"), ("shm", "C1")):
            sel = [r for r in table[1:] if r[1] == name]
            x = [int(r[0]) for r in sel]
            label = f"{name}, {heading.split(':')[0]}" if len(tables) > 1 else name
            rate.plot(
                x,
                [number(r[col["episodes/s"]]) for r in sel],
                style,
                color=color,
                marker="o",
                label=label,
            )
            latency.plot(
                x, [number(r[col["latency p50 ms"]]) for r in sel], style, color=color, marker="o"
            )
            latency.plot(
                x,
                [number(r[col["p99 ms"]]) for r in sel],
                style,
                color=color,
                marker="s",
                alpha=0.5,
            )
    rate.set_title("episodes/s")
    rate.set_ylim(bottom=0)
    rate.legend(fontsize=7)
    latency.set_title("ack latency, ms (o p50, s p99)")
    latency.set_yscale("log")
    for ax in (rate, latency):
        ax.set_xscale("log", base=2)
        ax.set_xlabel("actor processes")
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(out, dpi=110)


def main() -> None:
    p = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("kind", choices=["learner", "checkpoint", "transport"], help="which output")
    p.add_argument("results", type=Path, help="the results file holding the raw output")
    p.add_argument("out", type=Path, help="the PNG to write")
    a = p.parse_args()
    if not a.results.exists():
        sys.exit(f"plot_bench: {a.results} does not exist")
    {"learner": learner, "checkpoint": checkpoint, "transport": transport}[a.kind](
        a.results.read_text(), a.out
    )


if __name__ == "__main__":
    main()
