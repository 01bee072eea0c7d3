"""simcrowd.core.stats: Holm's correction by hand, paired intervals and tests on synthetic samples, and
distinct episodes among seeds that replayed one episode."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from simcrowd.core.stats import bootstrap_quantile, distinct_episodes, holm, paired, trend


def test_holm_against_a_hand_worked_example() -> None:
    # Sorted: 0.005 x 4 = 0.02, 0.01 x 3 = 0.03, 0.03 x 2 = 0.06, 0.04 x 1 = 0.04 -> kept at 0.06.
    assert holm([0.01, 0.04, 0.03, 0.005]) == pytest.approx([0.03, 0.06, 0.06, 0.02])
    out = holm([0.01, float("nan"), 0.04])  # NaN passes through and is not counted: m = 2
    assert out[0] == pytest.approx(0.02) and math.isnan(out[1]) and out[2] == pytest.approx(0.04)
    assert holm([0.5, 0.6]) == [1.0, 1.0]  # capped at 1, never decreasing
    assert holm([]) == []


def _sample(
    shift: float, n: int, seed: int
) -> tuple[dict[tuple[str, int], float], dict[tuple[str, int], float]]:
    """Episodes that differ a lot from one another (sd 3) and a planner effect small beside it."""
    rng = np.random.default_rng(seed)
    base = rng.normal(10.0, 3.0, n)
    other = base + shift + rng.normal(0.0, 0.3, n)
    keys = [(f"scene-{i % 7}", i) for i in range(n)]
    return dict(zip(keys, base, strict=True)), dict(zip(keys, other, strict=True))


def test_paired_interval_covers_the_true_mean_difference() -> None:
    a, b = _sample(0.5, 40, seed=1)
    r = paired(a, b)
    assert r.n == 40 and r.lo < 0.5 < r.hi and r.hi - r.lo < 0.4  # the spread between episodes cancels
    assert r.diff == pytest.approx(r.mean_b - r.mean_a)
    assert paired(a, b) == r  # seeded
    covered = 0
    for rep in range(200):
        a, b = _sample(0.5, 40, seed=100 + rep)
        r = paired(a, b, resamples=1000, seed=rep)
        covered += r.lo <= 0.5 <= r.hi
    assert 0.88 <= covered / 200 <= 0.99


def test_paired_p_small_for_a_clear_shift_large_for_none() -> None:
    a, b = _sample(0.5, 40, seed=2)
    assert paired(a, b).p < 1e-4
    a, b = _sample(0.0, 40, seed=2)
    assert paired(a, b).p > 0.2
    assert paired(a, a).p == 1.0 and paired(a, a).diff == 0.0  # every difference 0


def test_paired_uses_only_common_finite_episodes() -> None:
    a = {("s", 0): 1.0, ("s", 1): 2.0, ("s", 2): float("nan"), ("t", 0): 5.0}
    b = {("s", 0): 2.0, ("s", 1): 4.0, ("s", 2): 9.0, ("u", 0): 7.0}
    r = paired(a, b)
    assert (r.n, r.mean_a, r.mean_b, r.diff) == (2, 1.5, 3.0, 1.5)
    one = paired({("s", 0): 1.0}, {("s", 0): 2.0})
    assert one.n == 1 and one.diff == 1.0 and math.isnan(one.p) and math.isnan(one.lo)
    assert paired({}, b).n == 0 and math.isnan(paired({}, b).diff)


def test_trend_against_page_by_hand_and_on_common_episodes() -> None:
    """Two episodes, each rising over three arms: Page's L takes its largest value, 28 (ranks 1, 2, 3
    in both), which 1 of the 36 equally likely rank layouts reaches: p = 1/36."""
    arms = [{"e1": 0.1, "e2": 5.0}, {"e1": 0.2, "e2": 6.0}, {"e1": 0.9, "e2": 7.0}]
    r = trend(arms)
    assert r.n == 2 and r.means == pytest.approx((2.55, 3.1, 3.95)) and r.p == pytest.approx(1 / 36)
    assert trend(arms[::-1]).p == pytest.approx(1.0)  # falling: no evidence of a rise
    # Only episodes every arm has, with finite values, are ranked.
    extra = [{**arms[0], "e3": 9.0, "e4": 1.0}, {**arms[1], "e3": float("nan")}, {**arms[2], "e4": 0.0}]
    assert trend(extra).n == 2 and trend(extra).p == pytest.approx(1 / 36)
    rng = np.random.default_rng(0)
    noise = [dict(enumerate(rng.normal(size=40) + shift)) for shift in (0.0, 0.5, 1.0)]
    assert trend(noise).p < 1e-3 and trend(noise[::-1]).p > 0.99
    assert math.isnan(trend([{"e1": 1.0}] * 3).p)
    with pytest.raises(ValueError, match="at least 3 arms"):
        trend(arms[:2])


def _row(seed: int, planner: str = "go-to-goal", **metrics: float) -> dict[str, Any]:
    return {
        "scenario": "zara1-along-low", "planner": planner, "options": {}, "predictor": "cv",
        "seed": seed, "time_limit_s": None, "robot_awareness": None, "forecast_clock": "control",
        "metrics": {"success": 1.0, "min_distance_m": 0.4, **metrics},
    }  # fmt: skip


def test_distinct_episodes_keeps_one_of_three_identical_seeds() -> None:
    # Identical outcomes; only the solve times (the host's clock) differ between the runs.
    rows = [_row(s, solve_time_p50_ms=1.0 + s) for s in (2, 0, 1)]
    kept, dropped = distinct_episodes(rows)
    assert dropped == 2 and [r["seed"] for r in kept] == [0]  # the lowest seed
    nan = float("nan")
    same_nan = [_row(s, time_to_goal_s=nan) for s in range(3)]
    assert distinct_episodes(same_nan)[1] == 2  # NaN equals NaN here


def test_distinct_episodes_keeps_all_three_when_they_differ() -> None:
    rows = [_row(s, min_distance_m=0.4 + 0.1 * s) for s in range(3)]
    kept, dropped = distinct_episodes(rows)
    assert dropped == 0 and kept == rows
    # Another configuration with the same numbers is another episode.
    rows = [_row(0), _row(0, planner="orca"), _row(1, planner="orca")]
    kept, dropped = distinct_episodes(rows)
    assert dropped == 1 and [(r["planner"], r["seed"]) for r in kept] == [("go-to-goal", 0), ("orca", 0)]


def test_bootstrap_quantile_stays_in_the_tail() -> None:
    values = [0.1 * i for i in range(50)]
    est, lo, hi = bootstrap_quantile(values, 0.1)
    assert est == pytest.approx(np.quantile(values, 0.1)) and 0.0 <= lo <= est <= hi < 1.5
    assert all(math.isnan(v) for v in bootstrap_quantile([], 0.1))
