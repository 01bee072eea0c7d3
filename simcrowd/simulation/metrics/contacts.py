"""Contact events and who caused them, at their onset; pedestrians who appeared beside the robot."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from simcrowd.core.types import EpisodeLog
from simcrowd.simulation.metrics.check import check_log
from simcrowd.simulation.metrics.geometry import Geometry, geometry

APPROACH_M_S = 0.1  # closing speed along the line of centres above which a body "drives into" the other
APPROACH_WINDOW_S = 0.1  # velocities at a contact onset: backward difference over this window
APPEAR_NEAR_M = 2.0  # centre distance: a pedestrian first seen closer than this appeared from nowhere
CAUSES: tuple[str, ...] = ("robot", "pedestrian", "both")  # ContactOnsets.cause codes 0, 1, 2
AT_REST_M_S = 0.05  # a contact that begins below this commanded speed: someone walked into it


def _events(d: np.ndarray, swept: np.ndarray) -> np.ndarray:
    """Contact events per pedestrian, (P,): a new one each time d goes from >= 0 (or absent) to < 0.

    One per onset of :func:`_onset_index`.
    """
    return np.bincount(_onset_index(d, swept)[1], minlength=d.shape[1])


def _onset_index(d: np.ndarray, swept: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Where each contact event begins: ``(index (N,), ped (N,), on_segment (N,) bool)``, in time order.

    An event begins on segment ``index`` (samples ``index`` and ``index + 1``) when the swept
    distance there is < 0 and it does not continue the contact of the segment before: the contact
    set within a segment is one interval (d is convex along it), so a contact on segment s continues
    that of segment s - 1 exactly when the sample s between them is in contact. A sample in contact
    that belongs to no valid segment (a pedestrian present for one sample, or a one-sample log) is
    an event of its own, at sample ``index`` with ``on_segment`` False.
    """
    contact = swept < 0  # NaN (absent) is no contact
    if len(d) < 2:
        i, p = np.nonzero(contact)
        return i, p, np.zeros(len(i), dtype=bool)
    begins = contact.copy()
    begins[1:] &= ~(contact[:-1] & (d[1:-1] < 0))
    valid = ~np.isnan(swept)
    no_row = np.zeros((1, d.shape[1]), dtype=bool)
    lonely = (d < 0) & ~np.vstack([no_row, valid]) & ~np.vstack([valid, no_row])
    s, p = np.nonzero(begins)
    ls, lp = np.nonzero(lonely)
    index, ped = np.concatenate([s, ls]), np.concatenate([p, lp])
    on_segment = np.concatenate([np.ones(len(s), dtype=bool), np.zeros(len(ls), dtype=bool)])
    order = np.lexsort((ped, index))
    return index[order], ped[order], on_segment[order]


@dataclass(frozen=True)
class ContactOnsets:
    """Every contact event of an episode at its onset, in time order; N events, arrays ``(N,)``.

    ``step``: the physics step during which the contact begins (from sample ``step`` to
    ``step + 1``; ``on_segment`` False where there is no such step: a pedestrian present at a single
    sample, or a one-sample log, and ``step`` is that sample); ``time_s``: the onset
    instant, where the surface distance crosses 0 along the step's straight segment; ``ped``: the
    pedestrian's column in ``log.ped_ids``; ``robot_approach_m_s`` / ``ped_approach_m_s``: how fast
    each body moves towards the other along the line of centres at the onset (m/s, < 0: away);
    ``cause``: index into :data:`CAUSES` ("robot", "pedestrian", "both"; see
    :func:`contact_onsets`); ``appeared_near``: the pedestrian appeared from nowhere beside the
    robot (see :func:`appeared_near`).
    """

    step: np.ndarray
    on_segment: np.ndarray
    time_s: np.ndarray
    ped: np.ndarray
    robot_approach_m_s: np.ndarray
    ped_approach_m_s: np.ndarray
    cause: np.ndarray
    appeared_near: np.ndarray

    def __len__(self) -> int:
        return len(self.step)


def collision_events(log: EpisodeLog) -> np.ndarray:
    """Number of distinct contact events per pedestrian, (P,) int, checked over the swept segments."""
    g = geometry(check_log(log))
    return _events(g.d, g.swept)


def contact_onsets(log: EpisodeLog) -> ContactOnsets:
    """Who caused each contact: every contact event (as counted by ``collision_events``) at its onset.

    The onset is the instant the surface distance first goes below 0, found on the swept segment
    of the physics step where the event begins. There ``u`` is the unit vector from the robot's
    centre to the pedestrian's; velocities are backward differences of the logged positions over
    ``APPROACH_WINDOW_S`` (0.1 s) ending at the end of that step (clipped to the log's start and,
    for the pedestrian, to the samples since it last appeared). The robot's approach speed is
    ``v_r . u``, the pedestrian's ``-v_h . u``; with ``A = 0.1 m/s`` (``APPROACH_M_S``):

    - both approach faster than A: "both";
    - only the robot does: "robot"; only the pedestrian does: "pedestrian";
    - neither does: "pedestrian" if its approach speed is strictly greater than the robot's, else
      "robot" (a tie, a slow graze between two nearly still bodies, is put on the robot).

    Degenerate cases: when the window has a single sample the robot's velocity is its measured
    twist (``v`` along its heading) and a pedestrian's is unknown, taken as 0; when the centres
    coincide at the onset ``u`` is undefined and both approach speeds are 0 (so "robot").
    """
    log = check_log(log)
    return find_onsets(log, geometry(log), appeared_mask(log))


def appeared_near(log: EpisodeLog) -> np.ndarray:
    """Pedestrians who appeared from nowhere beside the robot, (P,) bool.

    A pedestrian absent at the first sample whose first present sample puts its centre less than
    ``APPEAR_NEAR_M`` (2 m) from the robot's centre at that sample (a tracking artefact of the
    recordings: someone materialising beside the robot, which no planner can avoid). Pedestrians
    present from the first sample, or never present, are not flagged.
    """
    return appeared_mask(check_log(log))


def appeared_mask(log: EpisodeLog) -> np.ndarray:
    pos = log.ped_positions
    present = ~np.isnan(pos[..., 0])  # (S, P)
    first = np.argmax(present, axis=0)  # 0 for a pedestrian never present
    cols = np.arange(pos.shape[1])
    gap = np.hypot(*(pos[first, cols] - log.robot_pose[first, :2]).T)
    return (first > 0) & (gap < APPEAR_NEAR_M)


def find_onsets(log: EpisodeLog, g: Geometry, near: np.ndarray) -> ContactOnsets:
    step, ped, on_segment = _onset_index(g.d, g.swept)
    t, pose, peds = log.time_s, log.robot_pose, log.ped_positions
    qx, qy = g.rx[step, ped], g.ry[step, ped]  # robot minus pedestrian at the step's start
    tau = np.zeros(len(step))  # onset within the step, fraction of it
    nxt = np.minimum(step + 1, len(t) - 1)
    cross = on_segment & (g.d[step, ped] >= 0)  # apart at the start: contact begins inside the step
    if cross.any():
        s, p = step[cross], ped[cross]
        dx, dy = g.rx[s + 1, p] - qx[cross], g.ry[s + 1, p] - qy[cross]
        a = dx * dx + dy * dy
        b = qx[cross] * dx + qy[cross] * dy
        c = qx[cross] ** 2 + qy[cross] ** 2 - g.radius**2
        root = (-b - np.sqrt(np.maximum(b * b - a * c, 0.0))) / np.where(a > 0, a, 1.0)
        tau[cross] = np.clip(np.where(a > 0, root, 0.0), 0.0, 1.0)
        qx[cross] += tau[cross] * dx
        qy[cross] += tau[cross] * dy
    norm = np.hypot(qx, qy)
    safe = np.where(norm > 0, norm, 1.0)
    ux, uy = np.where(norm > 0, -qx / safe, 0.0), np.where(norm > 0, -qy / safe, 0.0)  # robot -> ped

    end = np.where(on_segment, nxt, step)
    k = max(1, round(APPROACH_WINDOW_S / log.physics_dt_s))
    start = np.maximum(end - k, 0)
    vr = np.empty((len(step), 2))
    vh = np.zeros((len(step), 2))
    for j in range(len(step)):
        e, s0, p = int(end[j]), int(start[j]), int(ped[j])
        if e > s0:
            vr[j] = (pose[e, :2] - pose[s0, :2]) / (t[e] - t[s0])
        else:  # a one-sample window: the measured twist
            vr[j] = log.robot_twist[e, 0] * np.array([math.cos(pose[e, 2]), math.sin(pose[e, 2])])
        absent = np.flatnonzero(np.isnan(peds[s0 : e + 1, p, 0]))
        sp = s0 + int(absent[-1]) + 1 if len(absent) else s0  # since it last appeared
        if e > sp:
            vh[j] = (peds[e, p] - peds[sp, p]) / (t[e] - t[sp])
    robot_app = vr[:, 0] * ux + vr[:, 1] * uy
    ped_app = -(vh[:, 0] * ux + vh[:, 1] * uy)
    robot_fast, ped_fast = robot_app > APPROACH_M_S, ped_app > APPROACH_M_S
    cause = np.where(
        robot_fast & ped_fast,
        2,
        np.where(robot_fast, 0, np.where(ped_fast | (ped_app > robot_app), 1, 0)),
    ).astype(np.int8)
    return ContactOnsets(
        step=step,
        on_segment=on_segment,
        time_s=t[step] + tau * (t[nxt] - t[step]),
        ped=ped,
        robot_approach_m_s=robot_app,
        ped_approach_m_s=ped_app,
        cause=cause,
        appeared_near=near[ped],
    )


def at_rest_events(log: EpisodeLog, onsets: ContactOnsets) -> int:
    """Contact events that began while the robot was told to stand (|commanded v| below 0.05 m/s
    in the control step covering the start; the measured speed when there are no plans). Events
    on a step only: not a pedestrian present at a single sample, nor in a one-sample log."""
    i = onsets.step[onsets.on_segment]
    if log.plans:
        cmd = np.array([abs(float(p.command[0])) for p in log.plans])
        step = np.searchsorted(log.control_time_s[: len(cmd)], log.time_s[i], side="right") - 1
        speed = np.where(step >= 0, cmd[np.clip(step, 0, len(cmd) - 1)], 0.0)
    else:
        speed = np.abs(log.robot_twist[i, 0])
    return int((speed < AT_REST_M_S).sum())
