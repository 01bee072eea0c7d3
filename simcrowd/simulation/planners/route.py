"""The global route every planner follows past static obstacles, and the obstacle queries they share.

A planner heads for the next waypoint of the shortest route to its goal (a visibility
:class:`~simcrowd.core.roadmap.Roadmap` for a disc of the robot's radius plus ``ROUTE_MARGIN_M``)
rather than for the goal, whenever the observation carries obstacles; its speed still follows the
distance left along the route, so it brakes on the goal and not on a corner. The roadmap is built
once per obstacle map and clearance (:func:`~simcrowd.core.roadmap.roadmap_of`).
"""

from __future__ import annotations

import numpy as np

from simcrowd.core.obstacles import ObstacleMap
from simcrowd.core.roadmap import roadmap_of

# Beyond the robot's radius: the route's corners keep this from every obstacle, more than the
# planners' own obstacle margins, so a robot that cuts a corner a little still keeps clear.
ROUTE_MARGIN_M = 0.2
# A waypoint this close counts as reached: the next corner is headed for when in sight. The
# roadmap's sight lines graze the obstacles grown by almost the clearance, so from a point a few
# centimetres short of a corner node the next one is hidden, and a follower that slows on its
# waypoint (DWA's progress term) would creep toward that node for ever.
WAYPOINT_REACHED_M = 0.15


def route_clearance(robot_radius_m: float) -> float:
    return robot_radius_m + ROUTE_MARGIN_M


def next_waypoint(
    obstacles: ObstacleMap, robot_radius_m: float, position: np.ndarray, goal: np.ndarray
) -> tuple[np.ndarray, float]:
    """Where to head from ``position (2,)`` toward ``goal (2,)``, and the route length left (m):
    the goal and the straight distance without obstacles, or where no route is found."""
    p = np.asarray(position, dtype=np.float64)[:2]
    g = np.asarray(goal, dtype=np.float64)
    direct = float(np.hypot(*(g - p)))
    if not obstacles:
        return g.copy(), direct
    corners = roadmap_of(obstacles, route_clearance(robot_radius_m)).route(p, g)
    if len(corners) == 1:  # in sight, or no route found
        return corners[0], direct
    rest = float(np.linalg.norm(np.diff(corners, axis=0), axis=1).sum())
    if float(np.hypot(*(corners[0] - p))) < WAYPOINT_REACHED_M:
        if not obstacles.blocked(p[None], corners[1][None], robot_radius_m)[0]:
            return corners[1], rest
    return corners[0], float(np.hypot(*(corners[0] - p))) + rest


def route_corners(
    obstacles: ObstacleMap, robot_radius_m: float, position: np.ndarray, goal: np.ndarray
) -> np.ndarray:
    """The route's corners from ``position`` to ``goal``, ``(K, 2)``, the goal last (the goal alone
    without obstacles, in sight, or with no route found)."""
    g = np.asarray(goal, dtype=np.float64)
    if not obstacles:
        return g[None].copy()
    return roadmap_of(obstacles, route_clearance(robot_radius_m)).route(np.asarray(position)[:2], g)


def nearest_pieces(
    obstacles: ObstacleMap, points: np.ndarray, count: int, range_m: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The ``count`` obstacle pieces nearest each of ``points (N, 2)`` within ``range_m``: signed
    distance ``(N, count)`` (inf where unused), the closest surface point ``(N, count, 2)`` and the
    outward unit normal there ``(N, count, 2)`` (from the surface toward the point: the half-plane
    ``normal . (p - closest) >= 0`` holds the whole piece on its far side, each piece being convex)."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    n = len(p)
    dist = np.full((n, count), np.inf)
    closest = np.zeros((n, count, 2))
    normal = np.zeros((n, count, 2))
    normal[..., 0] = 1.0
    if not obstacles.n_pieces or count == 0:
        return dist, closest, normal
    d_all, c_all = obstacles.piece_distances(p)
    take = min(count, d_all.shape[1])
    order = np.argsort(d_all, axis=1, kind="stable")[:, :take]
    d = np.take_along_axis(d_all, order, axis=1)
    c = np.take_along_axis(c_all, order[..., None], axis=1)
    nrm = obstacles.outward_normals(p, order, d, c)
    near = d <= range_m
    dist[:, :take] = np.where(near, d, np.inf)
    closest[:, :take] = c
    normal[:, :take] = np.where(near[..., None], nrm, normal[:, :take])
    return dist, closest, normal
