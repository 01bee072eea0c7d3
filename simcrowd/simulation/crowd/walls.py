"""Static obstacles in the crowd: routes round them, steps kept out of them, and a last resort.

Three layers keep simulated pedestrians out of a scenario's obstacles (:class:`ObstacleMap`):

- routing: each heads for the next waypoint of a visibility roadmap (:class:`Roadmap`) built once
  per scene, rather than straight at a goal behind a wall (:func:`route_map`);
- avoidance: ORCA takes each pedestrian's nearest pieces as static obstacles it avoids alone
  (full responsibility, as RVO2 does; :func:`simcrowd.simulation.crowd.avoidance.obstacle_lines`),
  so it slides along a wall and round a pillar instead of walking into them; a step that comes
  from elsewhere (Social-PEC's intent, constant velocity) is kept within reach by :func:`keep_out`;
- a guarantee: after every tick whoever still overlaps a piece is pushed out (:func:`keep_out`,
  :func:`push_out`).

Where a passage lets one person through at a time (a doorway, a gap between pillars), walkers
coming from both sides would otherwise push in together and jam it: :func:`yield_at_passages`
has whoever is farther from it wait outside while someone coming the other way is in it or nearer.
"""

from __future__ import annotations

import numpy as np

from simcrowd.core.obstacles import ObstacleMap
from simcrowd.core.roadmap import Roadmap, roadmap_of
from simcrowd.simulation.crowd.avoidance import EPS
from simcrowd.simulation.crowd.people import HEADWAY_B_S

# The roadmap keeps walkers this much more than their radius from every obstacle: the world draws
# a straight chord between ticks, which cuts up to ~10 cm inside a 90 degree turn at walking speed
# round a corner waypoint 0.1 m out; the chord then still misses the corner.
ROUTE_MARGIN_M = 0.1
PUSH_ITERATIONS = 4  # a corner needs two pushes, a push into a neighbouring piece one more
# Two discs pass each other abreast where the free width is at least four radii; narrower, only
# one at a time (single file).
ABREAST_RADII = 4.0
PASSAGE_LOOK_AHEAD_M = 3.0  # how far ahead along its way a walker looks for a single-file passage
PASSAGE_STEP_M = 0.1
PASSAGE_FAN_DEG, PASSAGE_FAN_STEP_DEG = 60.0, 10.0  # the directions ahead it looks along
PASSAGE_SAMPLES = 6  # points along the way between two walkers' entrances, to tell it is one passage
STEP_BACK_M_S = 0.5
ONCOMING_COS = -0.5  # walking directions more than 120 degrees apart


def route_map(obstacles: ObstacleMap, radius_m: float, bounds: np.ndarray) -> Roadmap:
    """The roadmap pedestrians of ``radius_m`` walk by within ``bounds (2, 2)``."""
    return roadmap_of(obstacles, radius_m + ROUTE_MARGIN_M, bounds)


def toward_waypoints(
    roadmap: Roadmap, pos: np.ndarray, target: np.ndarray, v: np.ndarray, routes: np.ndarray | None = None
) -> np.ndarray:
    """``v (n, 2)``, the velocities that would take walkers at ``pos (n, 2)`` straight to ``target
    (n, 2)``, turned toward the next waypoint of the route there at the same speed (``routes``:
    :meth:`Roadmap.routes_to` of the targets, if known)."""
    wp, _ = roadmap.next_waypoints(pos, target, routes)
    d = wp - pos
    length = np.linalg.norm(d, axis=1)
    speed = np.linalg.norm(v, axis=1)
    # At a waypoint (or with nowhere to go) the direction is undefined: keep the straight one.
    ok = length > 1e-6
    return np.where(ok[:, None], d / np.maximum(length, EPS)[:, None] * speed[:, None], v)


def push_out(obstacles: ObstacleMap, pos: np.ndarray, radius_m: float) -> np.ndarray:
    """``pos (n, 2)`` with every disc of ``radius_m`` that overlaps a piece moved out along the
    distance's gradient until it touches, the deepest piece first (a copy)."""
    p = np.array(pos, dtype=float, copy=True)
    if not obstacles or not len(p):
        return p
    for _ in range(PUSH_ITERATIONS):
        dist, closest = obstacles.piece_distances(p)
        j = dist.argmin(axis=1)
        rows = np.arange(len(p))
        d = dist[rows, j]
        over = d < radius_m - 1e-6  # pushed to the radius exactly, a rounding short of it
        if not over.any():
            break
        # For a convex piece the closest point stays put along its normal, so one move suffices.
        jo = j[over][:, None]
        n = obstacles.outward_normals(
            p[over],
            jo,
            np.take_along_axis(dist[over], jo, axis=1),
            np.take_along_axis(closest[over], jo[..., None], axis=1),
        )[:, 0]
        p[over] += (radius_m - d[over])[:, None] * n
    return p


def keep_out(
    obstacles: ObstacleMap, start: np.ndarray, end: np.ndarray, radius_m: float, *, swept: bool
) -> np.ndarray:
    """Where steps from ``start`` toward ``end (n, 2)`` end with discs of ``radius_m`` kept off the
    obstacles: the end pushed out of them (it slides along a wall), and a step that still runs into
    one cut where it meets it (it does not pass through a thin wall to its far side). ``swept``:
    the disc along the whole straight step (a step someone intends); otherwise only the centre
    (a step ORCA walked in several straight pieces, whose chord may clip a corner it went round)."""
    if not obstacles or not len(start):
        return np.array(end, dtype=float, copy=True)
    e = push_out(obstacles, end, radius_m)
    step = e - start
    length = np.linalg.norm(step, axis=1)
    u = step / np.maximum(length, EPS)[:, None]
    if swept:  # the disc as far in as it already is, no farther
        grow = np.clip(obstacles.distance(start)[0], 0.0, radius_m) - 1e-3
        grow = np.maximum(grow, 0.0)
    else:
        grow = np.zeros(len(start))
    hit = obstacles.ray_hits(start, u, grow)
    cut = (hit < length) & (length > 1e-9)
    e[cut] = start[cut] + np.maximum(hit[cut] - 1e-3, 0.0)[:, None] * u[cut]
    return push_out(obstacles, e, radius_m) if cut.any() else e


def passage_width(obstacles: ObstacleMap, points: np.ndarray, *, below: float = np.inf) -> np.ndarray:
    """``(...)`` the free width across the passage at each of ``points (..., 2)``: the clearance to
    the nearest piece plus the free distance straight away from it to the next (``inf`` with nothing
    on the far side, 0 inside a piece). Where the clearance alone is ``below`` or more the width is
    at least that and only the clearance is given (the ray to the far side is the cost)."""
    pts = np.asarray(points, dtype=float)
    flat = pts.reshape(-1, 2)
    d, q = obstacles.distance(flat)
    width = np.where(d > 1e-9, d, 0.0)
    far = (d > 1e-9) & (d < below)
    away = flat[far] - q[far]
    u = away / np.maximum(np.linalg.norm(away, axis=1), EPS)[:, None]
    width[far] += obstacles.ray_hits(flat[far], u)
    return width.reshape(pts.shape[:-1])


def _single_file(obstacles: ObstacleMap, points: np.ndarray, radius_m: float) -> np.ndarray:
    limit = ABREAST_RADII * radius_m
    w = passage_width(obstacles, points, below=limit)
    return (w > 0) & (w < limit)


def yield_at_passages(
    obstacles: ObstacleMap,
    pos: np.ndarray,
    v_pref: np.ndarray,
    others_pos: np.ndarray,
    others_vel: np.ndarray,
    me: np.ndarray,
    radius_m: float,
) -> np.ndarray:
    """``v_pref (n, 2)`` of walkers at ``pos (n, 2)`` with those who must wait for a single-file
    passage slowed to a stop outside it.

    Everyone in the world (``others_pos, others_vel (M, 2)``; the walkers are the columns ``me
    (n,)``, heading along their preferred velocity) has a claim on the first single-file point
    (free width under ABREAST_RADII radii, :func:`passage_width`) within PASSAGE_LOOK_AHEAD_M along
    its way: the distance to it, 0 inside. A walker waits for someone coming the other way whose
    entrance joins its own through the passage, whose claim is smaller (ties: the lower slot) and
    who does not wait itself, so the nearest of those who meet in it goes first. It stops the
    width of two abreast (ABREAST_RADII radii) before its entrance, leaving room for the one coming
    out to step out beside it, and slows
    toward that point as it would behind someone standing there (HEADWAY_B_S: the headway's time
    per metre)."""
    n, m = len(pos), len(others_pos)
    if not n or m < 2:
        return v_pref
    heading = others_vel.copy()
    heading[me] = v_pref
    speed = np.linalg.norm(heading, axis=1)
    u = heading / np.maximum(speed, EPS)[:, None]
    moving = speed > 1e-6
    # A fan ahead, not the straight line: the way to a door often bends at a waypoint by its jamb.
    ang = np.radians(np.arange(-PASSAGE_FAN_DEG, PASSAGE_FAN_DEG + 1e-9, PASSAGE_FAN_STEP_DEG))
    c, sn = np.cos(ang), np.sin(ang)
    rays = np.stack([c * u[:, None, 0] - sn * u[:, None, 1], sn * u[:, None, 0] + c * u[:, None, 1]], -1)
    t = np.arange(0.0, PASSAGE_LOOK_AHEAD_M + 1e-9, PASSAGE_STEP_M)
    ahead = others_pos[:, None, None] + t[None, None, :, None] * rays[:, :, None]  # (M, A, S, 2)
    reach = obstacles.ray_hits(np.repeat(others_pos, len(ang), axis=0), rays.reshape(-1, 2)).reshape(m, -1)
    # Only the points in sight along a moving walker's rays are looked at (the widths are the cost).
    narrow = (t[None, None] <= reach[..., None]) & moving[:, None, None]
    narrow[narrow] = _single_file(obstacles, ahead[narrow], radius_m)
    dist = np.where(narrow, t[None, None], np.inf).reshape(m, -1)
    k = dist.argmin(axis=1)
    claim = dist[np.arange(m), k]
    u = np.where(np.isfinite(claim)[:, None], rays.reshape(m, -1, 2)[np.arange(m), k // len(t)], u)
    entry = others_pos + np.where(np.isfinite(claim), claim, 0.0)[:, None] * u
    # Who comes first: the smaller claim, ties to the lower slot; only walkers can wait.
    rank = np.empty(m, np.int64)
    rank[np.lexsort((np.arange(m), claim))] = np.arange(m)
    can_wait = np.zeros(m, bool)
    can_wait[me] = True
    pairs = np.isfinite(claim)[:, None] & np.isfinite(claim)[None, :] & can_wait[:, None]
    pairs &= (u @ u.T < ONCOMING_COS) & (rank[None, :] < rank[:, None])
    if not pairs.any():
        return v_pref
    a, b = np.nonzero(pairs)
    f = np.linspace(0.0, 1.0, PASSAGE_SAMPLES)
    between = entry[a, None] + f[None, :, None] * (entry[b] - entry[a])[:, None]
    joined = _single_file(obstacles, between, radius_m).all(axis=1)
    # Coming the other way through it, not toward the same entrance from either side along a wall:
    # their headings along the passage's axis (across the width, between their entrances) differ.
    mid = (entry[a] + entry[b]) / 2
    _, q = obstacles.distance(mid)
    across = mid - q
    axis = np.stack([-across[:, 1], across[:, 0]], 1)
    opposite = ((u[a] * axis).sum(1) * (u[b] * axis).sum(1)) < 0
    a, b = a[joined & opposite], b[joined & opposite]
    # Nobody waits for someone who waits: behind one in the passage, those from its side follow it
    # through while the other side waits, and the way the flow goes turns only at a gap (the
    # oscillation seen at narrow bottlenecks with counter-flow, Helbing et al., Transportation
    # Science 39(1), 2005). A waiter depends only on those ranked before it, so this settles
    # within as many rounds as the longest such chain.
    waiting = np.zeros(m, bool)
    for _ in range(m):
        now = np.zeros(m, bool)
        now[a[~waiting[b]]] = True
        if (now == waiting).all():
            break
        waiting = now
    waits = waiting[me]
    if not waits.any():
        return v_pref
    mine = claim[me]
    out = v_pref.copy()
    room = (mine[waits] - ABREAST_RADII * radius_m) / HEADWAY_B_S
    s = np.linalg.norm(out[waits], axis=1)
    out[waits] *= (np.clip(room, 0.0, s) / np.maximum(s, EPS))[:, None]
    # Someone already nearer steps back to it: standing at the mouth it would narrow the way out.
    back = np.flatnonzero(waits)[room < 0]
    out[back] = u[me[back]] * np.maximum(room[room < 0], -STEP_BACK_M_S)[:, None]
    return out
