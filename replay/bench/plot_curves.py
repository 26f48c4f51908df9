"""The replay server's cost curves as one PNG of three panels, from the JSON lines of
either example (a results file holding them among other text will do):

- ``cargo run --release --example store_curves``, against the store's size: sampling rate,
  a batch's latency (p50 and p99), in process (solid markers) and over one gRPC
  SampleStream (hollow), and resident bytes per stored transition against the raw float
  bytes of one, for KER at insert and at sample;
- ``cargo run --release --example insert_curve``, against the number of concurrent
  actors: real transitions/s acknowledged, an episode's ack latency (p50 and p99), and the
  server's CPU per real episode.

    .venv/bin/python replay/bench/plot_curves.py results/bench/curves/DATE.md OUT.png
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
    """Every line of ``path`` that is one of the examples' JSON objects."""
    rows = []
    for line in path.read_text().splitlines():
        line = line.strip()
        if line.startswith("{") and '"kind"' in line:
            rows.append(json.loads(line))
    return rows


def finish(fig, out: Path, xlabel: str, base: int, *panels) -> None:
    """Labels each (axes, title, ylabel) panel on a log x axis of ``base``: the first from
    0 up, the second (latencies) on a log y axis, the third from 0 up; writes ``out``."""
    for ax, title, ylabel in panels:
        ax.set_xscale("log", base=base)
        ax.set_xlabel(xlabel)
        ax.set_title(title)
        ax.set_ylabel(ylabel)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    first, latency, last = (p[0] for p in panels)
    first.set_ylim(bottom=0)
    latency.set_yscale("log")
    last.set_ylim(bottom=0)
    fig.tight_layout()
    fig.savefig(out, dpi=110)


def draw_store(rows: list[dict], out: Path) -> None:
    fig, (rate, latency, memory) = plt.subplots(1, 3, figsize=(15, 4.5))
    sampling = [r for r in rows if r["kind"] == "sampling"]
    curves = sorted(
        {(r.get("path", "in_process"), r["ker_at"], r["rows"]) for r in sampling},
        key=lambda c: (c[0], c[1], -c[2]),
    )
    for path, at, n in curves:
        pts = sorted(
            (r["size"], r)
            for r in sampling
            if (r.get("path", "in_process"), r["ker_at"], r["rows"]) == (path, at, n)
        )
        sizes = [s for s, _ in pts]
        how = "in process" if path == "in_process" else "gRPC stream"
        label = f"{how}, KER at {at}, {'HER + GER' if n > 256 else 'HER'} ({n} rows)"
        style = {"marker": "o", "mfc": "none" if path != "in_process" else None}
        rate.plot(sizes, [r["batches_per_s"] for _, r in pts], label=label, **style)
        line = latency.plot(sizes, [r["p50_us"] for _, r in pts], label=label, **style)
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
    finish(
        fig,
        out,
        "stored transitions, KER at insert (copies included)",
        10,
        (rate, "Sampling", "256-batches/s"),
        (latency, "A batch's latency (solid p50, dashed p99)", "µs"),
        (memory, "Resident bytes per stored transition", "× raw float bytes"),
    )


def draw_inserts(rows: list[dict], out: Path) -> None:
    fig, (rate, latency, cpu) = plt.subplots(1, 3, figsize=(15, 4.5))
    for transport in sorted({r["transport"] for r in rows}):
        pts = sorted((r["actors"], r) for r in rows if r["transport"] == transport)
        n = [a for a, _ in pts]
        rate.plot(n, [r["real_transitions_per_s"] for _, r in pts], marker="o", label=transport)
        line = latency.plot(
            n, [r["ack_p50_ms"] for _, r in pts], marker="o", label=f"{transport} p50"
        )
        latency.plot(
            n, [r["ack_p99_ms"] for _, r in pts], ls="--", color=line[0].get_color(), label="p99"
        )
        cpu.plot(n, [r["server_cpu_ms_per_episode"] for _, r in pts], marker="o", label=transport)
    finish(
        fig,
        out,
        "concurrent actor connections",
        2,
        (rate, "Inserts acknowledged", "real transitions/s"),
        (latency, "An episode's ack latency", "ms"),
        (cpu, "Server CPU per real episode (KER's copies made)", "ms"),
    )


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("results", type=Path, help="store_curves' or insert_curve's output")
    p.add_argument("out", type=Path, help="the PNG to write")
    a = p.parse_args(argv)
    rows = read(a.results)
    kinds = {"insert" if r["kind"] == "insert" else "store" for r in rows}
    if len(kinds) != 1:
        which = "both examples'" if kinds else "no store_curves or insert_curve"
        print(f"plot_curves: {which} lines in {a.results}; one a file", file=sys.stderr)
        return 2
    (draw_inserts if kinds == {"insert"} else draw_store)(rows, a.out)
    print(f"wrote {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
