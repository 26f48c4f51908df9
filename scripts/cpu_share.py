"""Where a run's wall time goes: the CPU time of each of its processes (a role: replay,
learner, actors, eval), each counted with its descendants, sampled into a CSV while the
run lasts and summed up after it.

    python scripts/cpu_share.py sample RUN/cpu.csv --interval-s 30 replay=PID learner=PID ...
    python scripts/cpu_share.py summary RUN/cpu.csv

scripts/run.sh samples every run. Each start of the sampler (a run and each of its
resumptions) is one segment of the CSV; a segment's last sample per role is its total (a
process that ends by itself loses what it used after its last sample).
The summary gives each role's CPU seconds, its share of the machine (wall time x cores)
and of one core. Standard library only; Linux (/proc).
"""

from __future__ import annotations

import argparse
import csv
import os
import signal
import sys
import time
from dataclasses import dataclass
from pathlib import Path

HEADER = ["segment", "wall_s", "role", "cpu_s", "processes"]
TICK = os.sysconf("SC_CLK_TCK")


def stat_fields(pid: int) -> list[str] | None:
    """/proc/PID/stat's fields after the command name (which may hold spaces)."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    return text[text.rindex(")") + 2 :].split()


def process_table() -> dict[int, tuple[int, float]]:
    """Every live process: its parent and its CPU seconds, its reaped children's included.
    Zombies are left out: they have ended, and their CPU time is their parent's once reaped."""
    table = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        f = stat_fields(int(entry))
        if f is None or f[0] == "Z":
            continue
        # After the name: state ppid ... utime(11) stime(12) cutime(13) cstime(14).
        ticks = sum(int(x) for x in f[11:15])
        table[int(entry)] = (int(f[1]), ticks / TICK)
    return table


def tree_cpu(root: int, table: dict[int, tuple[int, float]]) -> tuple[float, int]:
    """CPU seconds of `root` and its live descendants, and how many processes that is."""
    children: dict[int, list[int]] = {}
    for pid, (ppid, _) in table.items():
        children.setdefault(ppid, []).append(pid)
    total, count, todo = 0.0, 0, [root] if root in table else []
    while todo:
        pid = todo.pop()
        total += table[pid][1]
        count += 1
        todo.extend(children.get(pid, []))
    return total, count


def parse_roles(words: list[str]) -> dict[str, int]:
    roles = {}
    for w in words:
        role, sep, pid = w.partition("=")
        if not sep or not role or not pid.isdigit():
            raise SystemExit(f"cpu_share: a role is ROLE=PID (e.g. learner=1234), not {w!r}")
        roles[role] = int(pid)
    return roles


def sample(out: Path, interval_s: float, roles: dict[str, int]) -> None:
    """Appends one row per role every interval until every role's process has ended or a
    SIGTERM/SIGINT comes; the last sample is taken on the way out."""
    stop = False

    def on_signal(*_):
        nonlocal stop
        stop = True

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    segment = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
    start = time.monotonic()
    # A role's last reading stays its total once its process has gone.
    last: dict[str, tuple[float, int]] = {role: (0.0, 0) for role in roles}
    new = not out.exists() or out.stat().st_size == 0
    with out.open("a", newline="") as f:
        w = csv.writer(f)
        if new:
            w.writerow(HEADER)
        while True:
            table = process_table()
            for role, pid in roles.items():
                cpu, count = tree_cpu(pid, table)
                if count:
                    last[role] = (cpu, count)
                w.writerow(
                    [
                        segment,
                        f"{time.monotonic() - start:.1f}",
                        role,
                        f"{last[role][0]:.2f}",
                        last[role][1],
                    ]
                )
            f.flush()
            if stop or not any(pid in table for pid in roles.values()):
                return
            deadline = time.monotonic() + interval_s
            while not stop and time.monotonic() < deadline:
                time.sleep(min(0.2, interval_s))


@dataclass
class Share:
    role: str
    cpu_s: float
    wall_s: float
    cores: int

    @property
    def of_machine(self) -> float:
        return self.cpu_s / (self.wall_s * self.cores) if self.wall_s else 0.0

    @property
    def of_core(self) -> float:
        return self.cpu_s / self.wall_s if self.wall_s else 0.0


def at_least_one(text: str) -> int:
    """argparse's type for a count of cores."""
    n = int(text)
    if n < 1:
        raise argparse.ArgumentTypeError(f"a machine has at least one core, not {n}")
    return n


def summarise(path: Path, cores: int) -> tuple[float, list[Share]]:
    """The wall time over all segments and each role's CPU seconds over them."""
    last: dict[tuple[str, str], float] = {}
    walls: dict[str, float] = {}
    with path.open(newline="") as f:
        for row in csv.DictReader(f):
            last[(row["segment"], row["role"])] = float(row["cpu_s"])
            walls[row["segment"]] = float(row["wall_s"])
    wall = sum(walls.values())
    totals: dict[str, float] = {}
    for (_, role), cpu in last.items():
        totals[role] = totals.get(role, 0.0) + cpu
    return wall, [Share(role, cpu, wall, cores) for role, cpu in totals.items()]


def summary(path: Path, cores: int) -> str:
    wall, shares = summarise(path, cores)
    lines = [
        f"wall {wall:,.0f} s on {cores} cores ({wall * cores:,.0f} core-seconds)",
        "| role | CPU s | share of the machine | cores busy |",
        "| --- | --- | --- | --- |",
    ]
    for s in shares:
        lines.append(
            f"| {s.role} | {s.cpu_s:,.0f} | {100 * s.of_machine:.1f} % | {s.of_core:.2f} |"
        )
    idle = wall * cores - sum(s.cpu_s for s in shares)
    lines.append(
        f"| (other or idle) | {idle:,.0f} | {100 * idle / (wall * cores) if wall else 0:.1f} % | |"
    )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    sub = p.add_subparsers(dest="command", required=True)
    s = sub.add_parser("sample", help="sample the roles' CPU time into CSV until they end")
    s.add_argument("csv", type=Path, help="the CSV to append to (RUN/cpu.csv)")
    s.add_argument("roles", nargs="+", help="ROLE=PID, each process counted with its descendants")
    s.add_argument("--interval-s", type=float, default=30.0, help="seconds between samples")
    m = sub.add_parser("summary", help="each role's CPU seconds and share, as a Markdown table")
    m.add_argument("csv", type=Path, help="a run's cpu.csv (RUN/cpu.csv)")
    m.add_argument(
        "--cores",
        type=at_least_one,
        default=os.cpu_count(),
        help="the machine's cores (default: this one's)",
    )
    args = p.parse_args(argv)
    if args.command == "sample":
        sample(args.csv, args.interval_s, parse_roles(args.roles))
    else:
        if not args.csv.exists():
            sys.exit(f"cpu_share: {args.csv}: no such file (scripts/run.sh writes RUN/cpu.csv)")
        print(summary(args.csv, args.cores))


if __name__ == "__main__":
    main()
