"""Encounters between walkers, and between walkers and a robot, measured the same way on recordings,
simulated crowds and episodes: head-on passes, crossings of a robot's path, and herding.

Pure geometry on the data's 0.4 s ticks, below both the crowd (whose validation uses it) and the
episode metrics (which measure herding in every episode).
"""

from __future__ import annotations

import numpy as np

from simcrowd.core.timebase import DT_S

CONTACT_M = 0.6  # two radii of 0.3 m, centre to centre
ENCOUNTER_M = 2.0
# A head-on encounter: two walkers (over HEAD_ON_SPEED_M_S) heading within 30 degrees of opposite,
# over 2 m apart, whose straight paths would pass within CONTACT_M within HEAD_ON_HORIZON_S.
HEAD_ON_SPEED_M_S = 0.5
HEAD_ON_COS = -np.cos(np.radians(30.0))
HEAD_ON_HORIZON_S = 6.0
HEAD_ON_AFTER_S = 3.0  # the closest distance is looked for until this long after the straight-line one
NEAR_M = 2.0  # surface distance at which a pedestrian is near the robot
DISPLACED_M = 0.5  # departure from the robot-free path beyond which someone was displaced, or herded
MOVING_M_S = 0.1  # a robot slower than this over a tick has no direction of travel
CROSSING_SIN = np.sin(np.radians(45.0))  # crossing: headings at least 45 degrees apart (and not head-on)
CROSSING_RANGE_M = 5.0
HEADING_TICKS = 5  # 2 s: a walker's heading, as opposed to a step aside


def head_on_closest(pos: np.ndarray) -> np.ndarray:
    """The closest centre distance ``(E,)`` of each head-on encounter that starts on a collision
    course in ``pos (T, P, 2)`` (NaN absent), each pair counted at its first such tick: both walk,
    their headings are within 30 degrees of opposite, they are over ENCOUNTER_M apart, and at their
    velocities they would pass within CONTACT_M within HEAD_ON_HORIZON_S. The closest distance is
    taken over the ticks until HEAD_ON_AFTER_S past that straight-line closest approach.

    An encounter whose end is not seen is left out: one of the two leaves the data (a track ends,
    a simulation stops) before they pass each other (their separation along the line between them
    at the first tick changes sign) and before that window ends. Its last seen distance is no
    closest distance, only an upper bound on it."""
    vel = np.full(pos.shape, np.nan)
    vel[1:] = np.diff(pos, axis=0) / DT_S
    seen: set[tuple[int, int]] = set()
    out = []
    for t in range(1, len(pos)):
        here = np.flatnonzero(np.isfinite(vel[t, :, 0]))
        if len(here) < 2:
            continue
        p, v = pos[t, here], vel[t, here]
        speed = np.linalg.norm(v, axis=1)
        a, b = np.triu_indices(len(here), 1)
        ok = (speed[a] > HEAD_ON_SPEED_M_S) & (speed[b] > HEAD_ON_SPEED_M_S)
        ok &= (v[a] * v[b]).sum(1) < HEAD_ON_COS * speed[a] * speed[b]
        dp, dv = p[b] - p[a], v[b] - v[a]
        t_cpa = -(dp * dv).sum(1) / np.maximum((dv**2).sum(1), 1e-9)
        cpa = np.linalg.norm(dp + t_cpa[:, None] * dv, axis=1)
        ok &= (np.linalg.norm(dp, axis=1) > ENCOUNTER_M) & (t_cpa > 0) & (t_cpa < HEAD_ON_HORIZON_S)
        ok &= cpa < CONTACT_M
        for e in np.flatnonzero(ok):
            pair = (int(here[a[e]]), int(here[b[e]]))
            if pair in seen:
                continue
            seen.add(pair)
            n = int(np.ceil((t_cpa[e] + HEAD_ON_AFTER_S) / DT_S))
            sep = pos[t : t + n, pair[1]] - pos[t : t + n, pair[0]]
            seen_through = len(sep) == n and bool(np.isfinite(sep).all())
            if not (seen_through or bool((sep @ dp[e] < 0).any())):  # NaN compares False
                continue
            out.append(float(np.nanmin(np.linalg.norm(sep, axis=1))))
    return np.asarray(out, dtype=np.float64)


def robot_headings(robot: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``u (K, 2)`` the robot's direction of travel over the tick ending at each of ``robot (K, 2)``
    (the first tick: the next one's) and ``moving (K,)`` whether it moved at least MOVING_M_S.
    Where it stands, ``u`` is its last direction of travel (before it first moves, its first): a
    robot waiting, or parked at its goal, still has a line of travel that people cross ahead of or
    behind it; zero there would put everyone on the line at once."""
    travel = np.diff(robot, axis=0, prepend=robot[:1])
    if len(robot) > 1:
        travel[0] = travel[1]
    dist = np.hypot(travel[:, 0], travel[:, 1])
    moving = dist >= MOVING_M_S * DT_S
    u = np.zeros_like(travel)
    if moving.any():
        last = np.maximum.accumulate(np.where(moving, np.arange(len(robot)), -1))
        last = np.where(last < 0, int(np.flatnonzero(moving)[0]), last)
        u = travel[last] / dist[last][:, None]
    return u, moving


def herded(ped: np.ndarray, without: np.ndarray, robot: np.ndarray, radius_m: float) -> np.ndarray:
    """``(P,)`` which pedestrians were pushed along in front of the robot: over the ticks on which
    the robot moved (direction ``u``) with the pedestrian ahead of it (``(p - r) . u > 0``) and near
    (surface distance below NEAR_M, ``radius_m`` the two radii, at the tick's start), it went
    forward along ``u`` more than DISPLACED_M beyond its robot-free path's own forward travel
    (each tick: ``max(min(step . u, robot_step . u), 0) - max(step_without . u, 0)``): it was
    carried over 0.5 m along the robot's way. ``ped, without (K, P, 2)`` (NaN absent), ``robot
    (K, 2)``, all at the ticks. Only what it gained while in front and within the robot's own step
    counts, so a crowd that merely went another way (a jam resolved otherwise) is not herding, nor
    is someone walking away ahead of the robot faster than it goes; someone moved sideways is
    displaced, not herded, and someone walking toward the robot who slows down is giving way."""
    if len(robot) < 2:
        return np.zeros(ped.shape[1], dtype=bool)
    u, moving = robot_headings(robot)
    rel = ped - robot[:, None]
    d = np.hypot(rel[..., 0], rel[..., 1]) - radius_m
    ahead = (rel * u[:, None]).sum(-1)
    forward = (np.diff(ped, axis=0) * u[1:, None]).sum(-1)  # (K - 1, P)
    forward_without = (np.diff(without, axis=0) * u[1:, None]).sum(-1)
    # The robot carries someone at most as far as it goes itself: a walker pulling away ahead of it
    # walks at their own pace, however far their robot-free copy fell behind in another jam.
    robot_forward = (np.diff(robot, axis=0) * u[1:]).sum(-1)
    carried = np.minimum(forward, robot_forward[:, None])
    gain = np.maximum(carried, 0.0) - np.maximum(forward_without, 0.0)
    with np.errstate(invalid="ignore"):  # NaN compares False
        front = moving[1:, None] & (ahead[:-1] > 0) & (d[:-1] < NEAR_M) & np.isfinite(gain)
    return np.where(front, gain, 0.0).sum(axis=0) > DISPLACED_M


def crossings(ped: np.ndarray, robot: np.ndarray, radius_m: float) -> tuple[int, int]:
    """(walkers who met the moving robot on a crossing course, those who passed behind it) over
    ``ped (K, P, 2)`` and ``robot (K, 2)`` at the ticks, ``radius_m`` the two radii. A walker meets
    it on a crossing course at the first tick where it is within CROSSING_RANGE_M, has walked at
    least 45 degrees off the robot's heading (and not head-on) over the last HEADING_TICKS, and at
    that velocity the two would pass
    within ``radius_m`` + 0.3 m within HEAD_ON_HORIZON_S: Vassallo et al.'s conflict. It passed
    behind if, where it next crossed the robot's line of travel, it was behind the robot along its
    heading; a walker who never crossed the line is not counted."""
    u, moving = robot_headings(robot)
    rel = ped - robot[:, None]
    side = u[:, None, 0] * rel[..., 1] - u[:, None, 1] * rel[..., 0]  # (K, P) left of the line > 0
    along = (rel * u[:, None]).sum(-1)
    # Headings over the last HEADING_TICKS: a walker's side-step out of a head-on meeting is no
    # crossing of the robot's way.
    vel = np.full(ped.shape, np.nan)
    vel[HEADING_TICKS:] = (ped[HEADING_TICKS:] - ped[:-HEADING_TICKS]) / (HEADING_TICKS * DT_S)
    v_robot = np.diff(robot, axis=0, prepend=robot[:1]) / DT_S
    speed = np.hypot(vel[..., 0], vel[..., 1])
    sin = np.abs(u[:, None, 0] * vel[..., 1] - u[:, None, 1] * vel[..., 0]) / np.maximum(speed, 1e-9)
    dv = vel - v_robot[:, None]
    t_cpa = -(rel * dv).sum(-1) / np.maximum((dv**2).sum(-1), 1e-9)
    cpa = np.hypot(*(rel + t_cpa[..., None] * dv).transpose(2, 0, 1))
    with np.errstate(invalid="ignore"):  # NaN (absent) compares False
        course = moving[:, None] & (speed > MOVING_M_S) & (sin >= CROSSING_SIN)
        course &= (np.hypot(rel[..., 0], rel[..., 1]) < CROSSING_RANGE_M) & (t_cpa > 0)
        course &= (t_cpa < HEAD_ON_HORIZON_S) & (cpa < radius_m + 0.3)
        flip = (np.sign(side[1:]) != np.sign(side[:-1])) & np.isfinite(side[1:] * side[:-1])
    n = behind = 0
    for j in np.flatnonzero(course.any(axis=0)):
        k0 = int(np.flatnonzero(course[:, j])[0])
        later = np.flatnonzero(flip[k0:, j])
        if len(later):
            n += 1
            behind += int(along[k0 + later[0] + 1, j] < 0)
    return n, behind
