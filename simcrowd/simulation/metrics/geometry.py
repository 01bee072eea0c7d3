"""Geometry and time bases shared by several families: robot-pedestrian distances (sampled and swept
over each physics step), finite-difference velocities, control-period bins, interpolation weights."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from simcrowd.core.types import EpisodeLog

FALLBACK_GRID_S = 0.1  # resampling period when a log has no control steps


@dataclass(frozen=True)
class Geometry:
    """Robot-pedestrian geometry of a checked log, computed once for the families that share it."""

    # Components are kept as separate (S, P) arrays: numpy reduces a trailing axis of 2 slowly.
    rx: np.ndarray  # (S, P) robot minus pedestrian position, x (m), NaN while absent
    ry: np.ndarray  # (S, P) the same, y
    d: np.ndarray  # (S, P) surface distance
    swept: np.ndarray  # (G, P) minimum surface distance over each segment, G = max(S - 1, 1)
    closest: np.ndarray  # (S,) closest surface distance, inf where nobody is present
    goal_dist: np.ndarray  # (S,) centre distance to the goal
    goal_idx: int | None  # first sample within goal tolerance
    radius: float  # r_r + r_h


def geometry(log: EpisodeLog) -> Geometry:
    pose = log.robot_pose
    rx = pose[:, :1] - log.ped_positions[..., 0]
    ry = pose[:, 1:2] - log.ped_positions[..., 1]
    radius = log.robot_radius_m + log.ped_radius_m
    d = rx * rx
    d += ry * ry
    np.sqrt(d, out=d)
    d -= radius
    goal_dist = np.hypot(pose[:, 0] - log.goal[0], pose[:, 1] - log.goal[1])
    within = np.flatnonzero(goal_dist <= log.goal_tolerance_m)
    return Geometry(
        rx=rx,
        ry=ry,
        d=d,
        swept=_swept(rx, ry, d, radius),
        closest=np.fmin.reduce(d, axis=1, initial=np.inf),
        goal_dist=goal_dist,
        goal_idx=int(within[0]) if len(within) else None,
        radius=radius,
    )


def _swept(rx: np.ndarray, ry: np.ndarray, d: np.ndarray, radius: float) -> np.ndarray:
    """Minimum surface distance over the straight segment between consecutive samples, (G, P).

    Both bodies move linearly between physics samples, so the minimum is at an end unless
    :func:`interior_closest_sq` finds it inside. NaN where the pedestrian is absent at either end;
    one sample gives one degenerate segment.
    """
    if len(d) < 2:
        return d.copy()
    swept = np.minimum(d[:-1], d[1:])  # NaN if either end is absent
    inner, sq = interior_closest_sq(rx[:-1], ry[:-1], rx[1:], ry[1:])
    swept[inner] = np.sqrt(sq) - radius
    return swept


def interior_closest_sq(
    x0: np.ndarray, y0: np.ndarray, x1: np.ndarray, y1: np.ndarray
) -> tuple[tuple[np.ndarray, ...], np.ndarray]:
    """The segments from ``q0 = (x0, y0)`` to ``q1 = (x1, y1)`` (relative positions, arrays of one
    shape) that come closest to the origin strictly inside, and ``|q|^2`` there: the closest
    approach of two bodies moving straight and uniformly over each segment.

    ``||q||`` is convex along a segment, so the minimum is at an end unless the origin's projection
    falls inside (``q1.dq > 0 > q0.dq``, i.e. ``0 < -q0.dq < |dq|^2``), which happens on few segments:
    only those are computed, the caller takes the ends. NaN (an absent end) is never inside.
    """
    dx, dy = x1 - x0, y1 - y0
    q0dq = np.multiply(x0, dx)  # in place: these arrays are large
    q0dq += y0 * dy
    q1dq = np.multiply(x1, dx)
    q1dq += y1 * dy
    inner = np.nonzero((q0dq < 0) & (q1dq > 0))
    ddx, ddy = dx[inner], dy[inner]
    t = -q0dq[inner] / (ddx**2 + ddy**2)
    cx, cy = x0[inner] + t * ddx, y0[inner] + t * ddy
    return inner, cx * cx + cy * cy


def velocities(x: np.ndarray, time_s: np.ndarray) -> np.ndarray:
    """Finite-difference rate of ``x (S, ...)`` per second, central; one-sided beside a gap.

    NaN where ``x`` is NaN or present at a single sample; zeros for a single-sample log.
    """
    if len(x) < 2:
        return np.zeros_like(x)
    f = np.diff(x, axis=0) / np.diff(time_s).reshape((-1,) + (1,) * (x.ndim - 1))
    v = np.empty_like(x)
    v[0], v[-1] = f[0], f[-1]
    np.add(f[:-1], f[1:], out=v[1:-1])
    v[1:-1] *= 0.5
    # At the edge of a presence gap one side is NaN: take the other (few entries, fixed one by one).
    edge = np.nonzero(np.isnan(v[1:-1]) & ~np.isnan(x[1:-1]))
    back = f[:-1][edge]
    v[1:-1][edge] = np.where(np.isnan(back), f[1:][edge], back)
    return v


def control_bins(log: EpisodeLog) -> tuple[np.ndarray, np.ndarray]:
    """First physics sample of each control period that has samples, and that period's control time.

    Periods run from one control time to the next; a log without control steps is binned every
    ``FALLBACK_GRID_S``.
    """
    t = log.time_s
    ct = log.control_time_s
    if len(ct) == 0:
        ct = t[0] + FALLBACK_GRID_S * np.arange(int((t[-1] - t[0]) / FALLBACK_GRID_S + 1e-9) + 1)
    # Control times fall on physics samples; half a step of slack absorbs rounding.
    starts = np.searchsorted(t, ct - 0.5 * log.physics_dt_s, side="left")
    keep = starts < len(t)
    keep[1:] &= np.diff(starts) > 0
    return starts[keep], ct[keep]


def bin_reduce(ufunc: np.ufunc, x: np.ndarray, starts: np.ndarray) -> np.ndarray:
    return ufunc.reduceat(x, starts, axis=0) if len(starts) else np.zeros((0, *x.shape[1:]))


def bin_means(x: np.ndarray, starts: np.ndarray, n: int) -> np.ndarray:
    counts = np.diff(np.append(starts, n)).reshape((-1,) + (1,) * (x.ndim - 1))
    return bin_reduce(np.add, x, starts) / counts


def interp_weights(log: EpisodeLog, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Sample index ``i``, weight ``f`` of sample ``i + 1`` and whether inside the log, for times ``t``.

    Positions at ``t`` are ``(1 - f) p[i] + f p[i + 1]``; ``f`` is exactly 0 for a time within a
    rounding error of a sample (times built by adding steps land a little off), so a time on a
    sample does not need the next one, which may be absent.
    """
    ts = log.time_s
    n = len(ts)
    inside = (t >= ts[0] - 1e-6 * log.physics_dt_s) & (t <= ts[-1] + 1e-6 * log.physics_dt_s)
    tc = np.clip(t, ts[0], ts[-1])
    i = np.clip(np.searchsorted(ts, tc, side="right") - 1, 0, n - 1)
    nxt = np.minimum(i + 1, n - 1)
    span = ts[nxt] - ts[i]
    f = np.where(span > 0, (tc - ts[i]) / np.where(span > 0, span, 1.0), 0.0)
    up = f >= 1 - 1e-6
    i = np.where(up, nxt, i)
    f = np.where(up | (f <= 1e-6), 0.0, f)
    return i, f, inside
