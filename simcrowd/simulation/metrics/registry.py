"""The metric keys, each declared once: one NamedTuple per family, whose fields are its keys.

A family's ``measure_*`` function returns its NamedTuple, built by keyword, so a key that is
misspelt, missing or extra fails there (and under mypy), and :data:`GROUPS` and :data:`METRICS`
are read off the fields. Units are in the key (``_m``, ``_s``, ``_ms``, ``_m_s``, ``_m_s2``,
``_m_s3``, ``_rad``, ``_rad_s2``); ``_frac`` keys are fractions of physics samples (time) or of
control steps; flags are 0.0 / 1.0. Each ``measure_*`` docstring defines its family's keys.
"""

from __future__ import annotations

from typing import NamedTuple


class Outcome(NamedTuple):
    """:func:`simcrowd.simulation.metrics.outcome.measure_outcome`."""

    success: float
    success_no_robot_caused: float
    collision: float
    collision_count: float
    collision_at_rest_count: float
    collision_robot_caused: float
    collision_shared: float
    collision_pedestrian_caused: float
    collision_excl_appeared: float
    contacts_robot_caused: float
    contacts_pedestrian_caused: float
    contacts_both: float
    contacts_appeared_near: float
    peds_appeared_near: float
    timeout: float
    error: float
    time_to_goal_s: float
    duration_s: float


class Avoidability(NamedTuple):
    """:func:`simcrowd.simulation.feasibility.measure_avoidability` (NaN in ``episode_metrics``, which has
    neither the robot's limits nor the search; the batch and ``simcrowd run`` measure them)."""

    success_no_avoidable_contact: float
    collision_avoidable: float
    contacts_avoidable: float


class Efficiency(NamedTuple):
    """:func:`simcrowd.simulation.metrics.outcome.measure_efficiency`."""

    path_length_m: float
    straight_line_m: float
    path_length_ratio: float
    spl: float
    freezing_time_s: float


class ObstacleContact(NamedTuple):
    """:func:`simcrowd.simulation.metrics.obstacles.measure_obstacles`."""

    obstacle_contact: float
    obstacle_contact_count: float
    obstacle_first_contact_s: float
    min_obstacle_clearance_m: float


class SensingContacts(NamedTuple):
    """:func:`simcrowd.simulation.metrics.sensing.measure_sensing`."""

    contacts_unobserved_frac: float
    tracked_before_contact_s: float


class Safety(NamedTuple):
    """:func:`simcrowd.simulation.metrics.safety.measure_safety`."""

    min_distance_m: float
    mean_distance_m: float
    discomfort_frac: float
    proxemics_intimate_frac: float
    proxemics_personal_frac: float
    proxemics_social_frac: float
    min_ttc_s: float
    ttc_below_2s_frac: float


class Smoothness(NamedTuple):
    """:func:`simcrowd.simulation.metrics.smoothness.measure_smoothness`."""

    accel_mean_abs_m_s2: float
    accel_max_abs_m_s2: float
    jerk_mean_abs_m_s3: float
    jerk_max_abs_m_s3: float
    ang_accel_mean_abs_rad_s2: float
    ang_accel_max_abs_rad_s2: float


class CrowdDisturbance(NamedTuple):
    """:func:`simcrowd.simulation.metrics.crowd.measure_crowd`."""

    peds_near_count: float
    peds_displaced_count: float
    max_displacement_m: float
    peds_herded_count: float
    ped_speed_loss_m_s: float
    ped_heading_change_rad: float
    crowd_displacement_m: float
    crowd_speed_diff_m_s: float


class PlannerHealth(NamedTuple):
    """:func:`simcrowd.simulation.metrics.planner_health.measure_planner`."""

    solve_time_p50_ms: float
    solve_time_p99_ms: float
    solve_time_max_ms: float
    fallback_count: float
    fallback_frac: float
    max_slack_m: float
    slack_frac: float


class ForecastInLoop(NamedTuple):
    """:func:`simcrowd.simulation.metrics.forecast.measure_forecasts`."""

    forecast_ade_m: float
    forecast_fde_m: float
    forecast_nll: float
    forecast_cov_1sigma: float
    forecast_cov_2sigma: float
    forecast_points: float
    forecast_region_cover: float
    forecast_region_scale: float
    cc_violation_rate: float
    cc_nominal_delta: float


# The table's groups, in the order episode_metrics returns them and format_metrics prints them.
GROUPS: dict[str, tuple[str, ...]] = {
    "outcome": Outcome._fields,
    "avoidability": Avoidability._fields,
    "efficiency": Efficiency._fields,
    "obstacles": ObstacleContact._fields,
    "sensing": SensingContacts._fields,
    "safety/comfort": Safety._fields,
    "smoothness": Smoothness._fields,
    "crowd": CrowdDisturbance._fields,
    "planner": PlannerHealth._fields,
    "forecast": ForecastInLoop._fields,
}
METRICS: tuple[str, ...] = tuple(k for keys in GROUPS.values() for k in keys)
