"""Planner health over the control steps: solve times, fallbacks, slack."""

from __future__ import annotations

import math

import numpy as np

from simcrowd.core.types import EpisodeLog
from simcrowd.simulation.metrics.registry import PlannerHealth

SLACK_EPS_M = 1e-6  # slack above this counts as used


def measure_planner(log: EpisodeLog) -> PlannerHealth:
    """Planner health over the control steps.

    Solve time percentiles p50 / p99 and max (ms, linear interpolation between steps);
    ``fallback_count`` / ``fallback_frac``: steps whose status is a fallback; ``max_slack_m`` and
    ``slack_frac``: the largest slack and the fraction of steps with slack > 1e-6 m. NaN (counts 0)
    without control steps.
    """
    plans = log.plans
    if not plans:
        nan = math.nan
        return PlannerHealth(
            nan, nan, nan, fallback_count=0.0, fallback_frac=nan, max_slack_m=nan, slack_frac=nan
        )
    ms = 1e3 * np.array([p.solve_time_s for p in plans], dtype=np.float64)
    fallback = np.array([p.status.is_fallback for p in plans])
    slack = np.array([p.max_slack_m for p in plans], dtype=np.float64)
    p50, p99 = np.percentile(ms, [50, 99])
    return PlannerHealth(
        solve_time_p50_ms=float(p50),
        solve_time_p99_ms=float(p99),
        solve_time_max_ms=float(ms.max()),
        fallback_count=float(fallback.sum()),
        fallback_frac=float(fallback.mean()),
        max_slack_m=float(slack.max()),
        slack_frac=float((slack > SLACK_EPS_M).mean()),
    )
