"""Every family at once, the time series for a viewer, the grouped table."""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from simcrowd.core.types import EpisodeLog
from simcrowd.simulation.metrics.check import check_log
from simcrowd.simulation.metrics.contacts import appeared_mask, find_onsets
from simcrowd.simulation.metrics.crowd import measure_crowd
from simcrowd.simulation.metrics.forecast import measure_forecasts
from simcrowd.simulation.metrics.geometry import bin_means, bin_reduce, control_bins, geometry
from simcrowd.simulation.metrics.obstacles import measure_obstacles
from simcrowd.simulation.metrics.outcome import measure_efficiency, measure_outcome
from simcrowd.simulation.metrics.planner_health import measure_planner
from simcrowd.simulation.metrics.registry import GROUPS, METRICS, Avoidability
from simcrowd.simulation.metrics.safety import measure_safety, ttc_matrix
from simcrowd.simulation.metrics.sensing import measure_sensing
from simcrowd.simulation.metrics.smoothness import measure_smoothness


def episode_metrics(log: EpisodeLog) -> dict[str, float]:
    """Every metric of the episode as ``{key: float}`` in the order of :data:`METRICS`.

    Units are in the key (see :mod:`simcrowd.simulation.metrics.registry`); flags are 0.0 / 1.0. Each family's
    ``measure_*`` function defines its keys: ``outcome.measure_outcome``,
    ``outcome.measure_efficiency``, ``obstacles.measure_obstacles`` (a contact with an obstacle
    voids ``success`` as one with a person does), ``sensing.measure_sensing``,
    ``safety.measure_safety``, ``smoothness.measure_smoothness``,
    ``crowd.measure_crowd``, ``planner_health.measure_planner``, ``forecast.measure_forecasts``.
    The avoidability keys are NaN here: whether a contact was avoidable takes the robot's limits and
    a search per contact, which :func:`simcrowd.simulation.feasibility.measure_avoidability` runs (the batch
    and ``simcrowd run`` fill them in). Raises ConfigError on an empty or malformed log.
    """
    log = check_log(log)
    g = geometry(log)
    outcome = measure_outcome(log, g)
    walls = measure_obstacles(log)
    if walls.obstacle_contact:  # touching a wall is no success either
        outcome = outcome._replace(success=0.0, success_no_robot_caused=0.0, time_to_goal_s=math.nan)
    families = (
        outcome,
        Avoidability(math.nan, math.nan, math.nan),
        measure_efficiency(log, g, outcome.success),
        walls,
        measure_sensing(log, find_onsets(log, g, appeared_mask(log))),
        measure_safety(log, g),
        measure_smoothness(log),
        measure_crowd(log, g),
        measure_planner(log),
        measure_forecasts(log),
    )
    out = {k: v for family in families for k, v in family._asdict().items()}
    return {k: float(out[k]) for k in METRICS}


def metric_series(log: EpisodeLog) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Time series for a replay viewer: ``name -> (times_s (N,), values (N,))``.

    Physics-rate series are reduced over each control period and stamped with its control time
    (every 0.1 s without control steps): ``closest_distance_m`` and ``min_ttc_s`` take the period's
    minimum (a close call is never averaged away), ``robot_speed_m_s``, ``yaw_rate_rad_s`` (measured
    twist) and ``goal_distance_m`` its mean. Where nobody is present (distance inf) or no one is on
    a collision course (TTC inf) the value is NaN, which plots as a gap. Per control step, at
    ``control_time_s``: ``solve_time_ms``, ``max_slack_m`` and ``fallback`` (0/1).
    """
    log = check_log(log)
    g = geometry(log)
    starts, times = control_bins(log)
    n = len(log.time_s)
    ttc = np.fmin.reduce(ttc_matrix(log, g), axis=1, initial=np.inf)

    def finite(x: np.ndarray) -> np.ndarray:
        return np.where(np.isfinite(x), x, np.nan)

    ct = log.control_time_s
    return {
        "closest_distance_m": (times, finite(bin_reduce(np.minimum, g.closest, starts))),
        "min_ttc_s": (times, finite(bin_reduce(np.minimum, ttc, starts))),
        "robot_speed_m_s": (times, bin_means(log.robot_twist[:, 0], starts, n)),
        "yaw_rate_rad_s": (times, bin_means(log.robot_twist[:, 1], starts, n)),
        "goal_distance_m": (times, bin_means(g.goal_dist, starts, n)),
        "solve_time_ms": (ct, 1e3 * np.array([p.solve_time_s for p in log.plans], dtype=np.float64)),
        "max_slack_m": (ct, np.array([p.max_slack_m for p in log.plans], dtype=np.float64)),
        "fallback": (ct, np.array([float(p.status.is_fallback) for p in log.plans], dtype=np.float64)),
    }


def format_metrics(metrics: Mapping[str, float]) -> str:
    """A two-column table of ``metrics``, grouped by kind in the order of :data:`GROUPS`.

    Keys not in :data:`METRICS` are listed last under "other"; whole numbers print without a
    decimal point, others with 4 significant digits (10000 and above: to the unit, no exponent);
    a value within :data:`PRINT_ZERO` of zero (floating-point noise such as ``2e-15``) prints as 0.
    Only the printing rounds: the metrics themselves, and the JSON, keep every digit.
    """
    groups = {name: [k for k in keys if k in metrics] for name, keys in GROUPS.items()}
    known = set(METRICS)
    groups["other"] = [k for k in metrics if k not in known]
    width = max((len(k) for k in metrics), default=0)
    lines: list[str] = []
    for name, keys in groups.items():
        if not keys:
            continue
        lines.append(name)
        lines.extend(f"  {k:<{width}}  {_fmt(metrics[k])}" for k in keys)
    return "\n".join(lines)


PRINT_ZERO = 1e-9  # below any metric's resolution (metres, seconds, radians and their rates)


def _fmt(v: float) -> str:
    v = float(v)
    if math.isnan(v) or math.isinf(v):
        return str(v)
    if abs(v) < PRINT_ZERO:
        return "0"  # also -0.0
    if v.is_integer() and abs(v) < 1e15:
        return str(int(v))
    if abs(v) >= 1e4:
        return f"{v:.0f}"
    return f"{v:.4g}"
