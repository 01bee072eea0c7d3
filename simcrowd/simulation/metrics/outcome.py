"""Outcome and efficiency: success, contacts and who caused them, timeout; path length, SPL, freezing."""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from simcrowd.core.roadmap import roadmap_of
from simcrowd.core.types import EpisodeLog
from simcrowd.simulation.metrics.check import check_log
from simcrowd.simulation.metrics.contacts import appeared_mask, at_rest_events, find_onsets
from simcrowd.simulation.metrics.geometry import Geometry, geometry
from simcrowd.simulation.metrics.registry import Efficiency, Outcome

FREEZE_V_M_S, FREEZE_W_RAD_S = 0.01, 0.02  # below both the robot counts as frozen


def measure_outcome(log: EpisodeLog, g: Geometry) -> Outcome:
    """``success``: within goal tolerance no later than ``time_limit_s`` after the start and no collision.

    ``collision``: any surface distance < 0, checked over the swept segment between samples;
    ``collision_count``: distinct contact events summed over pedestrians (see ``collision_events``);
    ``collision_at_rest_count``: those that began while the planner commanded under 0.05 m/s (a
    replayed pedestrian, who cannot see the robot, walking into it).
    Who caused each contact, at its onset (see ``contact_onsets``), leaving apart the contacts with
    pedestrians who appeared from nowhere within 2 m of the robot (see ``appeared_near``): a contact
    only the robot approached is the robot's, one only the pedestrian approached the pedestrian's,
    and one both approached is shared, the robot's no more than the pedestrian's.
    ``collision_robot_caused``: 1.0 if any such contact was the robot's alone;
    ``collision_shared``: 1.0 if any was shared; ``collision_pedestrian_caused``: 1.0 if any was the
    pedestrian's alone; ``contacts_robot_caused``, ``contacts_both`` (shared),
    ``contacts_pedestrian_caused``: their counts; ``contacts_appeared_near``: the contacts with
    those pedestrians (the four counts add up to ``collision_count``); ``peds_appeared_near``: how
    many pedestrians appeared so; ``collision_excl_appeared``: 1.0 if any contact was with another
    pedestrian (``collision`` counts every contact).
    ``success_no_robot_caused``: the goal reached in time with no contact the robot caused alone
    (those the pedestrian caused, shared ones and those with pedestrians who appeared beside the
    robot do not void it): the headline where someone may walk into the robot.
    ``timeout``: the goal was not reached in
    time and the log ran to the time limit (or says "timeout"); ``error``: the episode ended on an
    error; ``time_to_goal_s``: elapsed time of the first sample within tolerance, NaN unless
    ``success``; ``duration_s``: elapsed time of the log.
    """
    elapsed = log.time_s - log.time_s[0]
    near = appeared_mask(log)
    onsets = find_onsets(log, g, near)
    count = len(onsets)
    reached = _reached(log, g.goal_idx)
    success = reached and count == 0
    ran_out = elapsed[-1] >= log.time_limit_s - 0.5 * log.physics_dt_s or log.end_reason == "timeout"
    own = ~onsets.appeared_near  # contacts with pedestrians who appeared beside the robot are apart
    robot = own & (onsets.cause == 0)
    ped = own & (onsets.cause == 1)
    both = own & (onsets.cause == 2)
    return Outcome(
        success=float(success),
        success_no_robot_caused=float(reached and not robot.any()),
        collision=float(count > 0),
        collision_count=float(count),
        collision_at_rest_count=float(at_rest_events(log, onsets)),
        collision_robot_caused=float(robot.any()),
        collision_shared=float(both.any()),
        collision_pedestrian_caused=float(ped.any()),
        collision_excl_appeared=float(own.any()),
        contacts_robot_caused=float(robot.sum()),
        contacts_pedestrian_caused=float(ped.sum()),
        contacts_both=float(both.sum()),
        contacts_appeared_near=float(onsets.appeared_near.sum()),
        peds_appeared_near=float(near.sum()),
        timeout=float(not reached and ran_out),
        error=float(log.end_reason.startswith("error")),
        time_to_goal_s=float(elapsed[g.goal_idx]) if success and g.goal_idx is not None else math.nan,
        duration_s=float(elapsed[-1]),
    )


def goal_reached(log: EpisodeLog) -> bool:
    """Whether the robot came within goal tolerance no later than ``time_limit_s`` after the start,
    contacts or not."""
    log = check_log(log)
    return _reached(log, geometry(log).goal_idx)


def _reached(log: EpisodeLog, goal_idx: int | None) -> bool:
    return goal_idx is not None and float(log.time_s[goal_idx] - log.time_s[0]) <= log.time_limit_s


def measure_efficiency(log: EpisodeLog, g: Geometry, success: float) -> Efficiency:
    """Path length until the goal (m), straight line start to goal (m), their ratio, SPL, freezing time.

    Among obstacles ``straight_line_m`` is the shortest route past them for the robot's disc
    (:class:`~simcrowd.core.roadmap.Roadmap`), the straight line where it sees its goal.
    ``path_length_ratio`` = length / straight (NaN when start == goal); ``spl`` = success *
    straight / max(length, straight), taken as ``success`` when both are 0. The path stops at the
    goal tolerance, so a direct path has a ratio a little below 1 (down to 1 - tolerance / straight).
    """
    length = _path_length(log, g.goal_idx)
    straight = float(np.hypot(*(log.goal[:2] - log.start[:2])))
    if log.obstacles:
        route = roadmap_of(log.obstacles, log.robot_radius_m, log.bounds).route_length(
            log.start[:2], log.goal[:2]
        )
        straight = route if math.isfinite(route) else straight
    longest = max(length, straight)
    return Efficiency(
        path_length_m=length,
        straight_line_m=straight,
        path_length_ratio=length / straight if straight > 0 else math.nan,
        spl=success * (straight / longest if longest > 0 else 1.0),
        freezing_time_s=_freezing(log, g.goal_idx),
    )


def path_length_m(log: EpisodeLog) -> float:
    """Length (m) of the robot's path until it first reaches the goal tolerance, or to the end."""
    log = check_log(log)
    return _path_length(log, geometry(log).goal_idx)


def _path_length(log: EpisodeLog, goal_idx: int | None) -> float:
    end = len(log.time_s) - 1 if goal_idx is None else goal_idx
    steps = np.diff(log.robot_pose[: end + 1, :2], axis=0)
    return float(np.hypot(steps[:, 0], steps[:, 1]).sum())


def freezing_time_s(log: EpisodeLog) -> float:
    """Seconds with ``|v| < 0.01 m/s`` and ``|w| < 0.02 rad/s`` (measured twist) before reaching the goal.

    Samples from the first one within goal tolerance on are excluded: waiting at the goal is not freezing.
    """
    log = check_log(log)
    return _freezing(log, geometry(log).goal_idx)


def _freezing(log: EpisodeLog, goal_idx: int | None) -> float:
    end = len(log.time_s) if goal_idx is None else goal_idx
    tw = log.robot_twist[:end]
    frozen = (np.abs(tw[:, 0]) < FREEZE_V_M_S) & (np.abs(tw[:, 1]) < FREEZE_W_RAD_S)
    return float(frozen.sum() * log.physics_dt_s)


def episode_outcome(metrics: Mapping[str, float], end_reason: str) -> str:
    """How an episode ended, in words: "goal ...", "collision ...", "obstacle contact ...", "time
    limit ..." or "error: ...".

    A collision outranks the end reason (the episode goes on after it, and success needs none), so
    a run that reached its goal after touching someone says both.
    """
    if end_reason.startswith("error"):
        return end_reason
    count = int(metrics.get("collision_count", 0) or 0)
    duration = float(metrics.get("duration_s", float("nan")))
    if end_reason == "collision":
        return f"collision at {duration:.1f} s"
    if metrics.get("collision", 0) > 0:
        then = (
            f"goal reached at {duration:.1f} s" if end_reason == "goal" else f"time limit ({duration:.1f} s)"
        )
        return f"collision ({count} contact{'s' * (count != 1)}), then {then}: no success"
    if metrics.get("obstacle_contact", 0) > 0:
        first = float(metrics.get("obstacle_first_contact_s", float("nan")))
        then = (
            f"goal reached at {duration:.1f} s" if end_reason == "goal" else f"time limit ({duration:.1f} s)"
        )
        return f"obstacle contact at {first:.1f} s, then {then}: no success"
    if end_reason == "goal":
        return f"goal reached at {duration:.1f} s"
    if end_reason == "timeout":
        return f"time limit ({duration:.1f} s) before the goal"
    return end_reason
