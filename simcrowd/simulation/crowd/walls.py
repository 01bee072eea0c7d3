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
"""

from __future__ import annotations

import numpy as np

from simcrowd.core.obstacles import ObstacleMap
from simcrowd.core.roadmap import Roadmap
from simcrowd.simulation.crowd.avoidance import EPS, outward_normals, piece_centres

# The roadmap keeps walkers this much more than their radius from every obstacle: the world draws
# a straight chord between ticks, which cuts up to ~10 cm inside a 90 degree turn at walking speed
# round a corner waypoint 0.1 m out; the chord then still misses the corner.
ROUTE_MARGIN_M = 0.1
PUSH_ITERATIONS = 4  # a corner needs two pushes, a push into a neighbouring piece one more


def route_map(obstacles: ObstacleMap, radius_m: float, bounds: np.ndarray) -> Roadmap:
    """The roadmap pedestrians of ``radius_m`` walk by within ``bounds (2, 2)``."""
    return Roadmap(obstacles, radius_m + ROUTE_MARGIN_M, bounds=bounds)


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
        n = outward_normals(
            p[over],
            np.take_along_axis(dist[over], jo, axis=1),
            np.take_along_axis(closest[over], jo[..., None], axis=1),
            piece_centres(obstacles)[jo],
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
