"""The table of learner/bench/compare_torch.sh: updates/s of burn and PyTorch from their
JSON lines, per algorithm, rows and threads, the ratio, and each one's achieved GFLOP/s
against this CPU's peak.

    python learner/bench/compare_table.py ROWS.jsonl [--peak-gflops X]

FLOPs of one update, counted as 2 per multiply-add of the matrix products (the rest, Adam
and the elementwise work, is a few per parameter or activation and left out). DDPG: with
A and C the multiply-adds of one row through the actor (28-256-256-256-4) and the critic
(32-256-256-256-1), an update of B rows does the target actor and target critic forward
(A + C), the critic forward and backward (C + 2C), and the actor's loss: actor forward,
critic forward, backward through the critic's activations only (its weights are constants
there) and through the actor (A + C + C + 2A): B (4A + 6C) multiply-adds. SAC and TQC: the
actor has two heads (A' = A + 256·4) and is run on o (with gradients) and on o'
(without), the K critics (C for SAC, C_q with 25 outputs for TQC) the same way as DDPG's
one: B (4A' + 6K·C) multiply-adds. TQC's sort and pairwise quantile loss (B·K·25·46
elements) are elementwise and left out.

The CPU's peak: cores x FMA units x f32 SIMD lanes x 2 FLOPs x clock, read from
/proc/cpuinfo (AVX-512 or AVX2 for the lanes; 2 FMA units a core, as on every x86 core
this runs on; the clock is the kernel's `cpu MHz`, which in a VM is the nominal one);
--peak-gflops replaces it (0: not known, as for a GPU unless given; no % of peak then).
"""

from __future__ import annotations

import argparse
import json
import os

OBS, GOAL, ACT, HIDDEN = 25, 3, 4, 256
CRITICS, QUANTILES = 2, 25


def macs(inputs: int, outputs: int) -> int:
    return inputs * HIDDEN + 2 * HIDDEN * HIDDEN + HIDDEN * outputs


def update_flops(algo: str, batch: int) -> int:
    if algo == "ddpg":
        actor, critic = macs(OBS + GOAL, ACT), macs(OBS + GOAL + ACT, 1)
        return 2 * batch * (4 * actor + 6 * critic)
    actor = macs(OBS + GOAL, ACT) + HIDDEN * ACT
    critic = macs(OBS + GOAL + ACT, QUANTILES if algo == "tqc" else 1)
    return 2 * batch * (4 * actor + 6 * CRITICS * critic)


def cpu_peak_gflops(threads: int) -> tuple[float, str]:
    info = open("/proc/cpuinfo").read()
    flags = next(line for line in info.splitlines() if line.startswith("flags")).split()
    mhz = float(
        next(line for line in info.splitlines() if line.startswith("cpu MHz")).split(":")[1]
    )
    lanes = 16 if "avx512f" in flags else 8 if "avx2" in flags else 4
    cores = min(threads, os.cpu_count() or 1)
    peak = cores * 2 * lanes * 2 * mhz / 1000
    return peak, f"{cores} cores x 2 FMA x {lanes} lanes x 2 x {mhz / 1000:.2f} GHz"


def share(gflops: float, peak: float) -> str:
    """`gflops` as a share of `peak`, or '-' when the peak is not known."""
    return f"{gflops / peak:.1%}" if peak else "-"


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("rows", help="the JSON lines of both benchmarks")
    p.add_argument("--peak-gflops", type=float, help="the device's peak, instead of the CPU's")
    a = p.parse_args()
    rows = [json.loads(line) for line in open(a.rows)]

    def key(r):
        return r.get("algo", "ddpg"), r["threads"], r["batch"]

    burn = {key(r): r for r in rows if r["impl"].startswith("burn")}
    torch = {key(r): r for r in rows if r["impl"].startswith("torch")}
    names = (next(iter(burn.values()))["impl"], next(iter(torch.values()))["impl"])
    print(f"burn: {names[0]}, PyTorch: {names[1]}; GFLOP/s: 2 per multiply-add of one update")
    print(
        f"{'algo':>5} {'threads':>7} {'batch':>6} {'burn':>8} {'PyTorch':>8} {'burn/PyTorch':>12} "
        f"{'GFLOP/s burn':>12} {'PyTorch':>8} {'peak':>6} {'burn':>6} {'PyTorch':>8}"
    )
    how = []
    order = {"ddpg": 0, "sac": 1, "tqc": 2}
    for k in sorted(burn, key=lambda k: (order.get(k[0], 3), k[1], k[2])):
        if k not in torch:
            continue
        algo, threads, batch = k
        b, t = burn[k]["updates_per_s"], torch[k]["updates_per_s"]
        flops = update_flops(algo, batch) / 1e9
        if a.peak_gflops is None:
            peak, basis = cpu_peak_gflops(threads)
            how.append(f"peak at {threads} threads: {basis} = {peak:.0f} GFLOP/s")
        else:
            peak = a.peak_gflops
            how.append(f"peak: {peak:.0f} GFLOP/s, given" if peak else "peak: not known")
        print(
            f"{algo:>5} {threads:>7} {batch:>6} {b:>8.1f} {t:>8.1f} {b / t:>11.2f}x "
            f"{b * flops:>12.1f} {t * flops:>8.1f} {peak:>6.0f} {share(b * flops, peak):>6} "
            f"{share(t * flops, peak):>8}"
        )
    print("\n".join(dict.fromkeys(how)))


if __name__ == "__main__":
    main()
