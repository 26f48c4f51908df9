"""Statistics over the seeds of a matrix entry, defined once here and used by
scripts/matrix.py for every table and plot:

- the **crossing** of a threshold X: the first eval step from which the mean of that eval
  and the next two (30 deterministic episodes) is at least X. A single 10-episode eval is
  too noisy to time anything by: a policy whose true success is 0.7 scores 0.8 or more in
  one eval about 38 % of the time, and 0.8 or more over three independent evals about 16 %
  of the time. The window ends inside the budget, so a crossing needs three evals seen.
  The old measure, the first single eval at or above X, is `first_eval_at`;
- a **censored median** over all seeds of a crossing: a seed that never crossed counts as
  beyond the budget, so the median is "> budget" once half or more of the seeds missed;
- rliable's **IQM** (scipy's `trim_mean(x, 0.25)`) and mean, each with rliable's
  **stratified bootstrap** 95 % interval over seeds, per eval step or per seed score;
- the **difference** of two settings' mean scores with its bootstrap interval, rliable's
  **probability of improvement** with its interval, a verdict the interval supports (and
  Welch's t-test with it, since a percentile bootstrap over a few seeds runs narrow), and
  the seeds a side that a difference of the size seen would need.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np
from rliable import library, metrics
from scipy import stats

# Bootstrap resamples, and the seed that keeps a report reproducible.
BOOTSTRAP = 2_000
BOOTSTRAP_SEED = 0
# Evals whose mean makes a crossing (30 episodes at 10 per eval).
WINDOW = 3
# The interval's coverage, and the power a "seeds needed" figure is computed for.
LEVEL = 0.95
POWER = 0.8
# Fewest seeds a side for an interval or a verdict: a bootstrap over 2 seeds only restates
# their range.
MIN_SEEDS = 3

Curve = tuple[list[int], list[float]]


def common_grid(curves: list[Curve]) -> tuple[np.ndarray, np.ndarray]:
    """The eval steps every seed has reached, and a (seeds, steps) array of success there."""
    shared = sorted(set.intersection(*(set(steps) for steps, _ in curves)))
    table = np.array([[dict(zip(s, v, strict=True))[x] for x in shared] for s, v in curves])
    return np.array(shared), table.reshape(len(curves), len(shared))


def crossing(curve: Curve, threshold: float, window: int = WINDOW) -> int | None:
    """The first eval step from which the mean of `window` consecutive evals is at least
    `threshold`, or None."""
    steps, values = curve
    for i in range(len(values) - window + 1):
        # Means of tenths: a rounding error must not make 0.8 fall short of 0.8.
        if np.mean(values[i : i + window]) >= threshold - 1e-9:
            return steps[i]
    return None


def first_eval_at(curve: Curve, threshold: float) -> int | None:
    """The first single eval step at or above `threshold`, or None (noisy: see `crossing`)."""
    return next((s for s, v in zip(*curve, strict=True) if v >= threshold), None)


def median_crossing(values: list[int | None]) -> float:
    """The median over all seeds, a seed that never crossed (None) counting as infinite."""
    order = sorted(math.inf if v is None else v for v in values)
    n = len(order)
    if n == 0:
        return math.inf
    return float(np.mean(order[(n - 1) // 2 : n // 2 + 1]))


def censored_median(values: list[int | None], budget: int) -> str:
    """'median (min–max)' over all seeds, a seed that never crossed (None) counting as
    beyond `budget`, and how many never did."""
    n = len(values)
    if n == 0:
        return "no seeds"
    order = sorted(values, key=lambda v: math.inf if v is None else v)

    def shown(v: int | float | None) -> str:
        return f"> {budget:,}" if v is None or v == math.inf else f"{round(v):,}"

    median = median_crossing(values)
    missed = values.count(None)
    if missed == n:
        return f"> {budget:,} (none of {n} crossed)"
    dash = " to " if order[-1] is None else "–"
    text = f"{shown(median)} ({shown(order[0])}{dash}{shown(order[-1])})"
    return text + (f", {missed} of {n} never" if missed else "")


def _bootstrap(func, *samples: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """rliable's point estimate of `func` and its stratified bootstrap interval."""
    scores: np.ndarray | tuple[np.ndarray, ...] = samples[0] if len(samples) == 1 else samples
    # rliable's bootstraps draw their resamples from numpy's global generator, not from
    # random_state: seed that, and put it back after.
    saved = np.random.get_state()
    np.random.seed(BOOTSTRAP_SEED)
    try:
        with warnings.catch_warnings():
            # rliable hands arch a RandomState through an argument arch has deprecated.
            warnings.filterwarnings("ignore", "random_state is deprecated", FutureWarning)
            point, interval = library.get_interval_estimates(
                {"x": scores},
                func,
                reps=BOOTSTRAP,
                confidence_interval_size=LEVEL,
                random_state=np.random.RandomState(BOOTSTRAP_SEED),
            )
    finally:
        np.random.set_state(saved)
    return np.asarray(point["x"]), np.asarray(interval["x"][0]), np.asarray(interval["x"][1])


def _runs(table: np.ndarray) -> np.ndarray:
    """A (seeds, steps) table as rliable's (runs, tasks, steps): one task."""
    return np.asarray(table, dtype=float)[:, None, :]


def iqm_per_step(x: np.ndarray) -> np.ndarray:
    """rliable's `aggregate_iqm` over runs and tasks at each step of a (runs, tasks, steps)
    array, in one call: scipy's `trim_mean(x, 0.25)` over all runs and tasks, written out
    (sort, drop a quarter of the values, rounded down, at each end, average) because the
    bootstrap calls it thousands of times and scipy's wrapper costs more than the work.
    tests/test_matrix.py checks it against `aggregate_iqm`."""
    values = np.sort(x.reshape(-1, x.shape[-1]), axis=0)
    cut = int(0.25 * len(values))
    return values[cut : len(values) - cut].mean(axis=0)


def iqm_curve(table: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """rliable's IQM over seeds at each step of a (seeds, steps) table, with its interval."""
    return _bootstrap(iqm_per_step, _runs(table))


def mean_curve(table: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The mean over seeds at each step of a (seeds, steps) table, with rliable's interval."""
    return _bootstrap(lambda x: x.mean(axis=(0, 1)), _runs(table))


@dataclass(frozen=True)
class Estimate:
    value: float
    # The 95 % interval; None with fewer than MIN_SEEDS seeds.
    low: float | None
    high: float | None

    def __str__(self) -> str:
        if self.low is None or self.high is None:
            return f"{self.value:.2f}"
        return f"{self.value:.2f} [{self.low:.2f}, {self.high:.2f}]"


def _one_score(curve, scores: list[float]) -> Estimate:
    point, low, high = curve(np.asarray(scores, dtype=float)[:, None])
    if len(scores) < MIN_SEEDS:
        return Estimate(float(point[0]), None, None)
    return Estimate(float(point[0]), float(low[0]), float(high[0]))


def iqm(scores: list[float]) -> Estimate:
    """rliable's IQM of one score per seed, with its interval from MIN_SEEDS seeds on."""
    return _one_score(iqm_curve, scores)


def mean(scores: list[float]) -> Estimate:
    """The mean of one score per seed, with rliable's interval from MIN_SEEDS seeds on."""
    return _one_score(mean_curve, scores)


@dataclass(frozen=True)
class Contrast:
    """Setting `a` against setting `b` on one score per seed."""

    a: str
    b: str
    n_a: int
    n_b: int
    # mean(a) - mean(b), with its bootstrap interval (each side resampled on its own).
    difference: Estimate
    # rliable's P(a run of a scores above a run of b), ties counting half.
    improvement: Estimate
    # Seeds a side that would separate a true difference of this size (None: no difference).
    seeds_needed: int | None
    # Welch's t-test of the two means: a percentile bootstrap over a few seeds is too
    # narrow, so a verdict needs this test to agree with the interval.
    p_value: float

    @property
    def judged(self) -> bool:
        """Whether both sides have the seeds for a verdict."""
        return min(self.n_a, self.n_b) >= MIN_SEEDS

    @property
    def interval_excludes_zero(self) -> bool:
        d = self.difference
        return d.low is not None and d.high is not None and (d.low > 0 or d.high < 0)

    @property
    def separated(self) -> bool:
        return self.judged and self.interval_excludes_zero and self.p_value < 1 - LEVEL

    def verdict(self, measure: str) -> str:
        """What the interval supports, in a sentence."""
        d, seeds = self.difference, f"{self.n_a} and {self.n_b} seeds"
        figures = f"difference {d}, P {self.improvement}"
        need = (
            "no count of seeds would separate them: the difference seen is 0"
            if self.seeds_needed is None
            else f"a true difference of {abs(d.value):.2f} would take about "
            f"{self.seeds_needed} seeds a side to find"
        )
        if not self.judged:
            return (
                f"{measure}: {self.a} against {self.b} is not judged with {seeds} (at least "
                f"{MIN_SEEDS} a side; {figures}); {need}."
            )
        if self.separated:
            side = "higher" if d.value > 0 else "lower"
            return (
                f"{measure}: {self.a} is {side} than {self.b} by {abs(d.value):.2f} "
                f"({figures}; {seeds})."
            )
        apart = f"{self.a} and {self.b} cannot be told apart with {seeds}"
        if self.interval_excludes_zero:
            figures += f"; the interval excludes 0, Welch's t-test does not: p = {self.p_value:.2f}"
        return f"{measure}: {apart} ({figures}); {need}."


def seeds_needed(a: np.ndarray, b: np.ndarray) -> int | None:
    """Seeds a side for a two-sided test at 1 - LEVEL to find a true difference equal to
    the one seen with probability POWER, from the seeds' own standard deviations (the normal
    approximation; each side's spread taken as the same at every count)."""
    d = float(np.mean(a) - np.mean(b))
    if abs(d) < 1e-12:
        return None
    spread = np.var(a, ddof=1) if len(a) > 1 else 0.0
    spread += np.var(b, ddof=1) if len(b) > 1 else 0.0
    z = stats.norm.ppf(1 - (1 - LEVEL) / 2) + stats.norm.ppf(POWER)
    return max(2, math.ceil(z**2 * spread / d**2))


def _paired(func, scores_a: list[float], scores_b: list[float]) -> Estimate:
    """`func` of two sides' scores (one per seed), each side resampled on its own; no
    interval where a side has fewer than MIN_SEEDS seeds."""
    x = np.asarray(scores_a, dtype=float)[:, None]
    y = np.asarray(scores_b, dtype=float)[:, None]
    if min(len(x), len(y)) < MIN_SEEDS:
        return Estimate(float(func(x, y)[0]), None, None)
    return Estimate(*(float(v[0]) for v in _bootstrap(func, x, y)))


def difference(scores_a: list[float], scores_b: list[float]) -> Estimate:
    """mean(a) - mean(b), with its bootstrap interval."""
    return _paired(lambda p, q: np.array([p.mean() - q.mean()]), scores_a, scores_b)


def contrast(a: str, scores_a: list[float], b: str, scores_b: list[float]) -> Contrast:
    """Setting `a` against `b` on one score per seed each."""
    return Contrast(
        a,
        b,
        len(scores_a),
        len(scores_b),
        difference(scores_a, scores_b),
        _paired(
            lambda p, q: np.array([metrics.probability_of_improvement(p, q)]), scores_a, scores_b
        ),
        seeds_needed(np.asarray(scores_a, dtype=float), np.asarray(scores_b, dtype=float)),
        welch(scores_a, scores_b),
    )


def welch(scores_a: list[float], scores_b: list[float]) -> float:
    """Welch's two-sided t-test p-value of the two means (1 with a side of one seed; 0 for
    different means with no spread on either side)."""
    if min(len(scores_a), len(scores_b)) < 2:
        return 1.0
    with warnings.catch_warnings():
        # Seeds with (nearly) equal scores: the test's moments lose precision, its p stays.
        warnings.filterwarnings("ignore", "Precision loss", RuntimeWarning)
        p = float(stats.ttest_ind(scores_a, scores_b, equal_var=False).pvalue)
    if math.isnan(p):
        return 1.0 if np.mean(scores_a) == np.mean(scores_b) else 0.0
    return p
