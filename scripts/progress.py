"""Live progress of a run, from the learner's progress.csv: on a terminal one line redrawn
in place (a bar toward --max-env-steps, eval success, updates/s and an ETA); elsewhere, as
in CI logs, one plain line per progress row with the same figures.

    python scripts/progress.py RUN/progress.csv --max-env-steps 100000 --until-pid PID

scripts/run.sh runs it while the learner trains. Standard library only.
"""

from __future__ import annotations

import argparse
import csv
import io
import os
import shutil
import signal
import sys
import time
from pathlib import Path


def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("csv", type=Path, help="the learner's progress.csv (it may not exist yet)")
    p.add_argument("--max-env-steps", type=int, default=0, help="the budget (0: none, no ETA)")
    p.add_argument("--until-pid", type=int, help="stop once this process (the learner) ends")
    p.add_argument(
        "--mode",
        choices=["auto", "bar", "lines"],
        default="auto",
        help="bar on a terminal, lines otherwise (auto)",
    )
    p.add_argument("--poll-s", type=float, default=0.5, help="seconds between reads")
    return p.parse_args(argv)


def alive(pid: int | None) -> bool:
    if pid is None:
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def minutes(seconds: float) -> str:
    seconds = max(0, int(seconds))
    h, rem = divmod(seconds, 3600)
    return f"{h}h{rem // 60:02d}m" if h else f"{rem // 60}m{rem % 60:02d}s"


class Render:
    """Turns progress rows into the text shown; keeps the rows an ETA is measured over."""

    def __init__(self, max_env_steps: int, width: int = 100):
        self.max = max_env_steps
        self.width = width
        self.window: list[tuple[float, int]] = []
        self.last_eval = "-"

    def line(self, row: dict, bar: bool) -> str:
        wall, steps = float(row["wall_s"]), int(row["env_steps"])
        self.window = [*self.window[-5:], (wall, steps)]
        if row.get("eval_success"):
            self.last_eval = f"{float(row['eval_success']):.2f}"
        parts = [f"eval {self.last_eval}", f"{float(row['updates_per_s']):.0f} updates/s"]
        (w0, s0), (w1, s1) = self.window[0], self.window[-1]
        rate = (s1 - s0) / (w1 - w0) if w1 > w0 else 0.0
        if self.max > 0 and steps >= self.max:
            # The learner stops at the budget; episodes the actors had under way still arrive.
            frac = 1.0
            head = f"{steps:,} env steps: the {self.max:,} budget reached, stopping"
        elif self.max > 0:
            frac = steps / self.max
            eta = f"ETA {minutes((self.max - steps) / rate)}" if rate > 0 else "ETA -"
            head = f"{steps:,}/{self.max:,} env steps {100 * frac:3.0f}%"
            parts.append(eta)
        else:
            frac = None
            head = f"{steps:,} env steps"
        parts.append(f"{minutes(wall)} in")
        text = f"{head}  " + "  ".join(parts)
        # The bar takes what room the figures leave on the line, 10 to 40 characters.
        room = min(40, self.width - 1 - len(text) - 3)
        if bar and frac is not None and room >= 10:
            filled = int(round(frac * room))
            text = f"[{'#' * filled}{'.' * (room - filled)}] {text}"
        return text


def follow(args: argparse.Namespace, out=sys.stdout) -> int:
    bar = args.mode == "bar" or (args.mode == "auto" and out.isatty())
    width = shutil.get_terminal_size((100, 20)).columns
    render = Render(args.max_env_steps, width)
    header: list[str] | None = None
    offset, pending = 0, ""
    shown = False
    # Rows already in the file (a resumed run's) set the ETA's window and the last eval,
    # and are not shown again.
    quiet = args.csv.exists()
    while True:
        running = alive(args.until_pid)
        if args.csv.exists():
            with open(args.csv) as f:
                f.seek(offset)
                chunk = f.read()
                offset = f.tell()
            pending += chunk
            *complete, pending = pending.split("\n")
            for raw in complete:
                if not raw.strip():
                    continue
                if header is None:
                    header = next(csv.reader(io.StringIO(raw)))
                    continue
                row = dict(zip(header, next(csv.reader(io.StringIO(raw))), strict=False))
                if row.get("wall_s") == "wall_s":  # a resumed run's file keeps its header
                    continue
                text = render.line(row, bar)
                if quiet:
                    continue
                if bar:
                    out.write("\r" + text.ljust(width - 1)[: width - 1])
                else:
                    out.write(text + "\n")
                out.flush()
                shown = True
        quiet = False
        if not running:
            if bar and shown:
                out.write("\n")
            return 0
        time.sleep(args.poll_s)


class Stop(Exception):
    pass


def main(argv=None) -> int:
    def stop(*_):
        raise Stop

    signal.signal(signal.SIGTERM, stop)
    try:
        return follow(parse_args(argv))
    except (KeyboardInterrupt, Stop):
        # Ends a bar's line, so that what is printed next starts on its own.
        if sys.stdout.isatty():
            sys.stdout.write("\n")
        return 0


if __name__ == "__main__":
    sys.exit(main())
