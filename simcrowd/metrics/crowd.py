"""How the robot disturbs the crowd: speed loss and heading change near it, the counterfactual crowd."""

from __future__ import annotations

import math

import numpy as np

from simcrowd.metrics.registry import CrowdDisturbance
from simcrowd.types import EpisodeLog

NEAR_M = 2.0  # surface distance at which a pedestrian counts as near the robot (disturbance)
HEADING_MIN_SPEED_M_S = 0.1  # a slower step has no meaningful heading


def measure_crowd(log: EpisodeLog) -> CrowdDisturbance:
    """How the robot disturbs the pedestrians, from the 0.4 s ticks.

    A step is one tick to the next; it is *near* when the pedestrian's surface distance to the robot
    (robot position interpolated at the tick) is below 2 m at the step's first tick.

    ``ped_speed_loss_m_s``: per pedestrian, mean step speed when far minus when near, averaged over
    pedestrians with both kinds of step (> 0: people slow down near the robot).
    ``ped_heading_change_rad``: the same for the absolute turn between consecutive steps (rad per
    tick; steps slower than 0.1 m/s have no heading and are skipped), near minus far, the turn
    being near when the tick between the two steps is.
    With ``ped_ticks_without_robot`` (the same seeded crowd without the robot), else NaN:
    ``crowd_displacement_m``: mean of ``||p - p_without||`` over pedestrians present in both at a
    tick; ``crowd_speed_diff_m_s``: mean step speed with the robot minus without (< 0: slowed).
    """
    heading_change = displacement = speed_diff = math.nan
    ticks, tt = log.ped_ticks, log.tick_time_s
    if len(tt) < 2 or ticks.shape[1] == 0:
        return CrowdDisturbance(math.nan, heading_change, displacement, speed_diff)
    step = np.diff(ticks, axis=0)  # (K - 1, P, 2)
    speed = np.hypot(step[..., 0], step[..., 1]) / np.diff(tt)[:, None]
    robot = np.stack([np.interp(tt, log.time_s, log.robot_pose[:, i]) for i in (0, 1)], axis=-1)
    rel = ticks - robot[:, None, :]
    d = np.hypot(rel[..., 0], rel[..., 1]) - log.robot_radius_m - log.ped_radius_m  # (K, P)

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

    w = log.ped_ticks_without_robot
    if w is not None:
        off = ticks - w
        disp = np.hypot(off[..., 0], off[..., 1])
        disp = disp[~np.isnan(disp)]
        displacement = float(disp.mean()) if len(disp) else math.nan
        step_w = np.diff(w, axis=0)
        dv = speed - np.hypot(step_w[..., 0], step_w[..., 1]) / np.diff(tt)[:, None]
        dv = dv[~np.isnan(dv)]
        speed_diff = float(dv.mean()) if len(dv) else math.nan
    return CrowdDisturbance(
        ped_speed_loss_m_s=speed_loss,
        ped_heading_change_rad=heading_change,
        crowd_displacement_m=displacement,
        crowd_speed_diff_m_s=speed_diff,
    )
