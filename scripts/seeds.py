"""Statistics over seeds of one matrix entry (issue #23): the mean eval curve with a 95 %
bootstrap band over seeds, the interquartile mean (rliable's IQM: the mean of the middle
50 % of the seeds' scores), and steps to a threshold as the median over seeds with its
range. Pure numpy; scripts/matrix.py draws and tabulates with it.
"""

from __future__ import annotations

import numpy as np

# Resamples of the seeds for the bootstrap band; its seed keeps a report reproducible.
BOOTSTRAP = 5_000
BOOTSTRAP_SEED = 0


def common_grid(curves: list[tuple[list[int], list[float]]]) -> tuple[np.ndarray, np.ndarray]:
    """The eval steps every seed has reached, and a (seeds, steps) array of success there."""
    shared = sorted(set.intersection(*(set(steps) for steps, _ in curves)))
    table = np.array([[dict(zip(s, v, strict=True))[x] for x in shared] for s, v in curves])
    return np.array(shared), table.reshape(len(curves), len(shared))


def iqm(values: np.ndarray, axis: int = 0) -> np.ndarray:
    """The interquartile mean along `axis`: the mean of the values between the 25th and
    75th percentile, the ends weighted by the fraction of them inside (rliable's
    definition, `scipy.stats.trim_mean(values, 0.25)` for whole quarters)."""
    x = np.sort(np.asarray(values, dtype=float), axis=axis)
    n = x.shape[axis]
    # Each sorted value covers [i/n, (i+1)/n) of the distribution; weight it by how much of
    # that lies in [0.25, 0.75].
    edges = np.arange(n + 1) / n
    w = np.clip(np.minimum(edges[1:], 0.75) - np.maximum(edges[:-1], 0.25), 0, None)
    shape = [1] * x.ndim
    shape[axis] = n
    return (x * w.reshape(shape)).sum(axis=axis) / w.sum()


def bootstrap_band(table: np.ndarray, level: float = 0.95) -> tuple[np.ndarray, np.ndarray]:
    """The `level` percentile interval of the mean over seeds (rows), at each step
    (column), from resampling the seeds with replacement."""
    rng = np.random.default_rng(BOOTSTRAP_SEED)
    n = table.shape[0]
    picks = rng.integers(0, n, size=(BOOTSTRAP, n))
    means = table[picks].mean(axis=1)
    tail = (1 - level) / 2 * 100
    return np.percentile(means, tail, axis=0), np.percentile(means, 100 - tail, axis=0)


def steps_to(curve: tuple[list[int], list[float]], threshold: float) -> int | None:
    """The first eval step at or above `threshold`, or None."""
    return next((s for s, v in zip(*curve, strict=True) if v >= threshold), None)


def median_range(values: list[int | None]) -> str:
    """'median (min–max)' over the seeds that reached it, and how many did not."""
    reached = sorted(v for v in values if v is not None)
    missing = len(values) - len(reached)
    if not reached:
        return "not reached"
    text = f"{int(np.median(reached)):,} ({reached[0]:,}–{reached[-1]:,})"
    return text + (f", {missing} of {len(values)} not" if missing else "")
