"""Statistics a verdict rests on: intervals, distinct episodes, paired comparisons, Holm's correction.

Pure functions of numbers and of the rows :func:`simcrowd.tooling.report.load_results` gives, with nothing
from simcrowd imported, so a bench script reaches the same numbers as the report. Rates get Wilson
intervals and means seeded bootstrap percentile intervals, which stay within the quantity's range
where a Student t interval on a small skewed sample does not; the unit of a sample is a distinct
episode (:func:`distinct_episodes`), and planners are compared on the episodes they share
(:func:`paired`; along an ordered sweep, :func:`trend`), corrected for the number of comparisons
(:func:`holm`).
"""

from __future__ import annotations

import json
import math
import warnings
from collections.abc import Hashable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, TypeVar

import numpy as np

CONFIDENCE = 0.95
BOOTSTRAP = 4000  # resamples of a bootstrap interval; seeded, so a report is reproducible
# The configuration of an episode, less its seed: rows alike in these differ only by the seed.
CONFIG_KEYS = (
    "scenario",
    "planner",
    "options",
    "predictor",
    "time_limit_s",
    "robot_awareness",
    "inattentive_share",
    "forecast_clock",
)
WILCOXON_ZERO_METHOD = "pratt"

_NAN = float("nan")
Row = TypeVar("Row", bound=Mapping[str, Any])
Key = TypeVar("Key", bound=Hashable)  # an episode's identity, e.g. (scenario, seed)


def wilson_interval(successes: float, n: int, confidence: float = CONFIDENCE) -> tuple[float, float]:
    """The Wilson score interval of a binomial proportion ``successes / n``; (NaN, NaN) for n = 0."""
    if n <= 0:
        return _NAN, _NAN
    from scipy.stats import norm

    z = float(norm.ppf(0.5 + confidence / 2))
    p = successes / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z / (1 + z * z / n) * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    lo = 0.0 if successes <= 0 else max(0.0, centre - half)  # exact ends, not 1 - 1e-16
    hi = 1.0 if successes >= n else min(1.0, centre + half)
    return lo, hi


def t_interval(values: Iterable[float], confidence: float = CONFIDENCE) -> tuple[float, float, float]:
    """(mean, lo, hi): the Student t interval of the mean of the finite ``values``. The mean alone
    (interval NaN) for one value; all NaN for none."""
    x = _finite(values)
    if len(x) == 0:
        return _NAN, _NAN, _NAN
    mean = float(x.mean())
    if len(x) == 1:
        return mean, _NAN, _NAN
    from scipy.stats import t

    half = float(t.ppf(0.5 + confidence / 2, len(x) - 1)) * float(x.std(ddof=1)) / math.sqrt(len(x))
    return mean, mean - half, mean + half


def bootstrap_interval(
    values: Iterable[float], confidence: float = CONFIDENCE, *, resamples: int = BOOTSTRAP, seed: int = 0
) -> tuple[float, float, float]:
    """(mean, lo, hi): the bootstrap percentile interval of the mean of the finite ``values``.

    Each end is a mean of values drawn from the data, so the interval stays within the data's range
    (never below 0 for a non-negative quantity). The mean alone (interval NaN) for one value; all
    NaN for none. Seeded: the same values give the same interval.
    """
    x = _finite(values)
    if len(x) == 0:
        return _NAN, _NAN, _NAN
    mean = float(x.mean())
    if len(x) == 1:
        return mean, _NAN, _NAN
    rng = np.random.default_rng(seed)
    means = x[rng.integers(0, len(x), (resamples, len(x)))].mean(axis=1)
    lo, hi = np.quantile(means, [0.5 - confidence / 2, 0.5 + confidence / 2])
    return mean, float(max(lo, x.min())), float(min(hi, x.max()))


def bootstrap_quantile(
    values: Iterable[float],
    q: float,
    confidence: float = CONFIDENCE,
    *,
    resamples: int = BOOTSTRAP,
    seed: int = 0,
) -> tuple[float, float, float]:
    """(quantile, lo, hi): the ``q`` quantile of the finite ``values`` with its seeded bootstrap
    percentile interval; for a tail of per-episode values, where a mean hides the near misses."""
    x = _finite(values)
    if len(x) == 0:
        return _NAN, _NAN, _NAN
    est = float(np.quantile(x, q))
    if len(x) == 1:
        return est, _NAN, _NAN
    rng = np.random.default_rng(seed)
    stats = np.quantile(x[rng.integers(0, len(x), (resamples, len(x)))], q, axis=1)
    lo, hi = np.quantile(stats, [0.5 - confidence / 2, 0.5 + confidence / 2])
    return est, float(lo), float(hi)


def _finite(values: Iterable[float]) -> np.ndarray:
    return np.asarray([v for v in values if math.isfinite(v)], dtype=np.float64)


# ---------------------------------------------------------------- distinct episodes


def _wall_clock(metric: str) -> bool:
    """Solve times (the keys in ms) are measured on the host's clock: they differ between two runs
    of one episode, so they never tell episodes apart."""
    return metric.endswith("_ms")


def configuration(row: Mapping[str, Any]) -> str:
    """A row's configuration less its seed, as canonical JSON: rows alike in it ran one setup."""
    return json.dumps({k: row.get(k) for k in CONFIG_KEYS}, sort_keys=True, default=str)


def outcome_signature(row: Mapping[str, Any]) -> tuple[tuple[str, str], ...]:
    """A row's outcome metrics, wall-clock ones left out, exactly (repr): equal for one episode."""
    metrics: Mapping[str, float] = row.get("metrics") or {}
    return tuple(sorted((k, repr(float(v))) for k, v in metrics.items() if not _wall_clock(k)))


def distinct_episodes(rows: Sequence[Row]) -> tuple[list[Row], int]:
    """``rows`` with each episode counted once, in their order, and how many were dropped.

    Seeds of one configuration (:data:`CONFIG_KEYS`) whose outcome metrics are identical (NaN equal
    to NaN; wall-clock metrics, the ``*_ms`` solve times, left out) played out the same episode: a
    blind replay with a deterministic planner and predictor does under every seed. Counted as
    independent samples they would overstate n, so the lowest seed of each such set is kept.
    """
    seen: dict[tuple[str, tuple[tuple[str, str], ...]], Row] = {}
    for r in rows:
        key = (configuration(r), outcome_signature(r))
        if key not in seen or _seed(r) < _seed(seen[key]):
            seen[key] = r
    kept = {id(r) for r in seen.values()}
    return [r for r in rows if id(r) in kept], len(rows) - len(seen)


def _seed(row: Mapping[str, Any]) -> int:
    seed = row.get("seed")
    return seed if isinstance(seed, int) else 0


# ---------------------------------------------------------------- paired comparisons


@dataclass(frozen=True)
class Paired:
    """A paired comparison of b against a on their common episodes.

    ``n``: episodes where both have a finite value; ``mean_a``, ``mean_b``: their means over those;
    ``diff``: the mean of b - a (positive: b is higher); ``lo``, ``hi``: the seeded bootstrap
    percentile interval of that mean difference; ``p``: the two-sided Wilcoxon signed-rank p-value
    (zeros handled by Pratt's method: ranked with the others, then dropped), 1.0 when every
    difference is 0, NaN for fewer than 2 pairs.
    """

    n: int
    mean_a: float
    mean_b: float
    diff: float
    lo: float
    hi: float
    p: float


def paired(
    a: Mapping[Key, float],
    b: Mapping[Key, float],
    *,
    resamples: int = BOOTSTRAP,
    seed: int = 0,
    confidence: float = CONFIDENCE,
) -> Paired:
    """b against a on the keys (episode identities, e.g. (scenario, seed)) both hold a finite value
    for: pairing removes the spread between episodes, which is most of the spread between planners'
    means, so a difference shows on far fewer episodes than two unpaired intervals need."""
    keys = [k for k in a if k in b and math.isfinite(a[k]) and math.isfinite(b[k])]
    xa = np.asarray([a[k] for k in keys], dtype=np.float64)
    xb = np.asarray([b[k] for k in keys], dtype=np.float64)
    n = len(keys)
    if n == 0:
        return Paired(0, _NAN, _NAN, _NAN, _NAN, _NAN, _NAN)
    d = xb - xa
    diff = float(d.mean())
    if n < 2:
        return Paired(n, float(xa.mean()), float(xb.mean()), diff, _NAN, _NAN, _NAN)
    rng = np.random.default_rng(seed)
    means = d[rng.integers(0, n, (resamples, n))].mean(axis=1)
    lo, hi = np.quantile(means, [0.5 - confidence / 2, 0.5 + confidence / 2])
    if not np.any(d != 0):
        p = 1.0
    else:
        from scipy.stats import wilcoxon

        with warnings.catch_warnings():  # a single non-zero difference: scipy warns, p is still right
            warnings.simplefilter("ignore", RuntimeWarning)
            p = float(wilcoxon(d, zero_method=WILCOXON_ZERO_METHOD).pvalue)
    return Paired(n, float(xa.mean()), float(xb.mean()), diff, float(lo), float(hi), p)


@dataclass(frozen=True)
class Trend:
    """An ordered comparison of k >= 3 arms on their common episodes (Page's L test).

    ``n``: episodes with a finite value in every arm; ``means``: each arm's mean over those, in the
    order given; ``p``: the one-sided p-value of Page's L that the values rise in that order (ranked
    within each episode, ties at their mean rank), NaN for fewer than 2 episodes.
    """

    n: int
    means: tuple[float, ...]
    p: float


def trend(arms: Sequence[Mapping[Key, float]]) -> Trend:
    """Whether a quantity rises along ``arms`` (e.g. a swept option's values in order), each mapping
    episode identities to values: one test of the whole order, paired within each episode, where
    the k - 1 neighbouring comparisons would each need their own evidence and correction."""
    if len(arms) < 3:
        raise ValueError(f"a trend needs at least 3 arms, got {len(arms)}")
    keys = [k for k in arms[0] if all(k in a and math.isfinite(a[k]) for a in arms)]
    x = np.asarray([[a[k] for a in arms] for k in keys], dtype=np.float64).reshape(len(keys), len(arms))
    means = tuple(float(m) for m in x.mean(axis=0)) if len(keys) else (_NAN,) * len(arms)
    if len(keys) < 2:
        return Trend(len(keys), means, _NAN)
    from scipy.stats import page_trend_test

    return Trend(len(keys), means, float(page_trend_test(x).pvalue))


def holm(p_values: Sequence[float]) -> list[float]:
    """Holm-Bonferroni adjusted p-values, in the order given: the i-th smallest of m is multiplied
    by m - i + 1, kept non-decreasing and capped at 1. NaN stays NaN and is not counted in m, so a
    comparison that could not be made does not weaken the others."""
    finite = sorted((p, i) for i, p in enumerate(p_values) if math.isfinite(p))
    m = len(finite)
    out = [_NAN] * len(p_values)
    running = 0.0
    for rank, (p, i) in enumerate(finite):
        running = max(running, min(1.0, (m - rank) * p))
        out[i] = running
    return out
