"""How the robot disturbs the crowd: speed loss and heading change near it, the counterfactual crowd."""

from __future__ import annotations

import math

import numpy as np

from simcrowd.core.types import EpisodeLog
from simcrowd.simulation import encounters
from simcrowd.simulation.encounters import DISPLACED_M, NEAR_M
from simcrowd.simulation.metrics.geometry import Geometry
from simcrowd.simulation.metrics.registry import CrowdDisturbance

HEADING_MIN_SPEED_M_S = 0.1  # a slower step has no meaningful heading


def measure_crowd(log: EpisodeLog, g: Geometry) -> CrowdDisturbance:
    """How the robot disturbs the pedestrians, from the 0.4 s ticks and the robot-free crowd.

    ``peds_near_count``: pedestrians whose surface distance to the robot went below 2 m
    (``NEAR_M``) at some physics sample: the people the robot could disturb.

    From the robot-free path of each pedestrian: ``ped_ticks_without_robot`` (the same seeded crowd
    stepped without the robot) where the runner ran it; for a crowd that does not react
    (``log.reacts`` False: a blind replay) the logged path itself, so that every displacement below
    is 0 by construction (the recording is its own counterfactual); NaN for a crowd that reacts but
    was run without its counterfactual. The *departure* of pedestrian j at tick k is
    ``e = ||p - p_without||``, at the ticks where it is present in both runs.
    ``peds_displaced_count``: pedestrians whose departure exceeded 0.5 m (``DISPLACED_M``) at some
    tick; ``max_displacement_m``: the largest departure (0.0 when nobody is present in both).
    ``peds_herded_count``: pedestrians pushed along in front of the robot (nobody should be
    pushed more than 0.5 m along the robot's direction beyond their robot-free path), as
    :func:`simcrowd.simulation.encounters.herded` defines it (the robot positions interpolated at the ticks):
    the forward travel along the robot's heading that j made beyond its robot-free path's, summed
    over the ticks on which it was ahead of the moving robot and within 2 m of it, exceeds 0.5 m.
    A pedestrian moved sideways out of the way is displaced, not herded; one walking toward the
    robot who slows down gives way.
    ``crowd_displacement_m``: mean departure over pedestrians and ticks present in both;
    ``crowd_speed_diff_m_s``: mean step speed with the robot minus without (< 0: slowed); both NaN
    where nobody is present in both.

    A step is one tick to the next; it is *near* when the pedestrian's surface distance to the robot
    (robot position interpolated at the tick) is below 2 m at the step's first tick.
    ``ped_speed_loss_m_s``: per pedestrian, mean step speed when far minus when near, averaged over
    pedestrians with both kinds of step (> 0: people slow down near the robot).
    ``ped_heading_change_rad``: the same for the absolute turn between consecutive steps (rad per
    tick; steps slower than 0.1 m/s have no heading and are skipped), near minus far, the turn
    being near when the tick between the two steps is.
    """
    near_count = float((np.fmin.reduce(g.d, axis=0, initial=np.inf) < NEAR_M).sum())
    w = log.ped_ticks_without_robot
    if w is None and not log.reacts:
        w = log.ped_ticks  # the recording: its own robot-free path
    nan = math.nan
    heading_change = speed_loss = displacement = speed_diff = nan
    displaced = herded = max_disp = nan if w is None else 0.0
    ticks, tt = log.ped_ticks, log.tick_time_s
    if len(tt) == 0 or ticks.shape[1] == 0:
        return CrowdDisturbance(near_count, displaced, max_disp, herded, nan, nan, nan, nan)
    robot = np.stack([np.interp(tt, log.time_s, log.robot_pose[:, i]) for i in (0, 1)], axis=-1)
    rel = ticks - robot[:, None, :]
    d = np.hypot(rel[..., 0], rel[..., 1]) - log.robot_radius_m - log.ped_radius_m  # (K, P)

    if w is not None:
        off = ticks - w  # (K, P, 2)
        e = np.hypot(off[..., 0], off[..., 1])
        both = ~np.isnan(e)
        if both.any():
            max_disp = float(e[both].max())
            displacement = float(e[both].mean())
            displaced = float((np.where(both, e, 0.0) > DISPLACED_M).any(axis=0).sum())
            herded = float(encounters.herded(ticks, w, robot, log.robot_radius_m + log.ped_radius_m).sum())

    if len(tt) < 2:
        return CrowdDisturbance(near_count, displaced, max_disp, herded, nan, nan, displacement, nan)
    step = np.diff(ticks, axis=0)  # (K - 1, P, 2)
    speed = np.hypot(step[..., 0], step[..., 1]) / np.diff(tt)[:, None]

    def near_minus_far(x: np.ndarray, dist: np.ndarray) -> float:
        ok = ~np.isnan(x)
        near, far = ok & (dist < NEAR_M), ok & (dist >= NEAR_M)
        n_near, n_far = near.sum(0), far.sum(0)
        both = (n_near > 0) & (n_far > 0)
        if not both.any():
            return math.nan
        x0 = np.where(ok, x, 0.0)
        mean_near = (x0 * near).sum(0)[both] / n_near[both]
        mean_far = (x0 * far).sum(0)[both] / n_far[both]
        return float((mean_near - mean_far).mean())

    speed_loss = -near_minus_far(speed, d[:-1])
    if len(tt) >= 3:
        s0, s1 = step[:-1], step[1:]
        turn = np.abs(
            np.arctan2(
                s0[..., 0] * s1[..., 1] - s0[..., 1] * s1[..., 0],
                (s0 * s1).sum(-1),
            )
        )
        moving = (speed[:-1] >= HEADING_MIN_SPEED_M_S) & (speed[1:] >= HEADING_MIN_SPEED_M_S)
        heading_change = near_minus_far(np.where(moving, turn, np.nan), d[1:-1])

    if w is not None:
        step_w = np.diff(w, axis=0)
        dv = speed - np.hypot(step_w[..., 0], step_w[..., 1]) / np.diff(tt)[:, None]
        dv = dv[~np.isnan(dv)]
        speed_diff = float(dv.mean()) if len(dv) else math.nan
    return CrowdDisturbance(
        peds_near_count=near_count,
        peds_displaced_count=displaced,
        max_displacement_m=max_disp,
        peds_herded_count=herded,
        ped_speed_loss_m_s=speed_loss,
        ped_heading_change_rad=heading_change,
        crowd_displacement_m=displacement,
        crowd_speed_diff_m_s=speed_diff,
    )
