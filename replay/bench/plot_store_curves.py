"""The curves of ``cargo run --release --example store_curves``: its JSON lines (a results
file holding them among other text will do) drawn as one PNG of three panels against the
store's size: sampling rate, a batch's latency (p50 and p99), and resident bytes per
stored transition against the raw float bytes of one, for KER at insert and at sample.

    .venv/bin/python replay/bench/plot_store_curves.py results/bench/curves/DATE.md OUT.png
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def read(path: Path) -> list[dict]:
    """Every line of ``path`` that is one of store_curves' JSON objects."""
    rows = []
    for line in path.read_text().splitlines():
        line = line.strip()
        if line.startswith("{") and '"kind"' in line:
            rows.append(json.loads(line))
    return rows


def draw(rows: list[dict], out: Path) -> None:
    fig, (rate, latency, memory) = plt.subplots(1, 3, figsize=(15, 4.5))
    sampling = [r for r in rows if r["kind"] == "sampling"]
    for at in ("insert", "sample"):
        for n in sorted({r["rows"] for r in sampling}, reverse=True):
            pts = sorted((r["size"], r) for r in sampling if r["ker_at"] == at and r["rows"] == n)
            if not pts:
                continue
            sizes = [s for s, _ in pts]
            label = f"KER at {at}, {'HER + GER' if n > 256 else 'HER'} ({n} rows)"
            rate.plot(sizes, [r["batches_per_s"] for _, r in pts], marker="o", label=label)
            line = latency.plot(sizes, [r["p50_us"] for _, r in pts], marker="o", label=label)
            latency.plot(sizes, [r["p99_us"] for _, r in pts], ls="--", color=line[0].get_color())
    store = [r for r in rows if r["kind"] == "store"]
    for at in ("insert", "sample"):
        pts = sorted((r["size"], r) for r in store if r["ker_at"] == at)
        if pts:
            memory.plot(
                [s for s, _ in pts],
                [r["ratio_to_raw"] for _, r in pts],
                marker="o",
                label=f"KER at {at}",
            )
    memory.axhline(1.5, color="grey", ls=":", label="1.5× the raw bytes")
    for ax, title, ylabel in (
        (rate, "Sampling, in process", "256-batches/s"),
        (latency, "A batch's latency (solid p50, dashed p99)", "µs"),
        (memory, "Resident bytes per stored transition", "× raw float bytes"),
    ):
        ax.set_xscale("log")
        ax.set_xlabel("stored transitions, KER at insert (copies included)")
        ax.set_title(title)
        ax.set_ylabel(ylabel)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    rate.set_ylim(bottom=0)
    latency.set_yscale("log")
    memory.set_ylim(bottom=0)
    fig.tight_layout()
    fig.savefig(out, dpi=110)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("results", type=Path, help="store_curves' output (JSON lines)")
    p.add_argument("out", type=Path, help="the PNG to write")
    a = p.parse_args(argv)
    rows = read(a.results)
    if not rows:
        print(f"plot_store_curves: no store_curves lines in {a.results}", file=sys.stderr)
        return 2
    draw(rows, a.out)
    print(f"wrote {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
