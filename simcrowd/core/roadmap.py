"""Routes around static obstacles: a visibility roadmap built once per scene.

The nodes are the obstacles' corners pushed ``clearance_m`` out (:meth:`ObstacleMap.corners`), the
edges every pair of nodes that sees the other past the obstacles grown by a little less than the
clearance, and all-pairs shortest paths are computed once (Floyd-Warshall). A walker at ``p`` with
goal ``g`` heads straight for ``g`` when it sees it, else for the visible node ``n`` that minimises
``|p - n| + route(n, g)``: the shortest path around convex obstacles, in one array operation for
everyone at once. Free space is not checked for connectivity: a goal walled off entirely is
reported by :meth:`Roadmap.route_length` as ``inf``.
"""

from __future__ import annotations

import weakref

import numpy as np

from simcrowd.core.obstacles import ObstacleMap

SIGHT_SHRINK = 0.98  # sight lines are checked against obstacles grown by this share of the clearance

# Roadmaps by map, clearance and bounds: a scenario holds one map, which the spawn, the crowd, the
# planners and the metrics of every episode of it ask routes of.
_BUILT: weakref.WeakKeyDictionary[ObstacleMap, dict[tuple[float, bytes], Roadmap]] = (
    weakref.WeakKeyDictionary()
)


def roadmap_of(obstacles: ObstacleMap, clearance_m: float, bounds: np.ndarray | None = None) -> Roadmap:
    """The :class:`Roadmap` of ``obstacles`` for ``clearance_m`` within ``bounds``, built on first
    use and kept while the map lives."""
    key = (float(clearance_m), b"" if bounds is None else np.asarray(bounds, dtype=float).tobytes())
    per_map = _BUILT.setdefault(obstacles, {})
    if key not in per_map:
        per_map[key] = Roadmap(obstacles, clearance_m, bounds)
    return per_map[key]


class Roadmap:
    """Shortest routes past ``obstacles`` for a disc that keeps ``clearance_m`` from them, within
    ``bounds`` ((xmin, ymin), (xmax, ymax)) when given."""

    def __init__(self, obstacles: ObstacleMap, clearance_m: float, bounds: np.ndarray | None = None) -> None:
        self.obstacles, self.clearance_m = obstacles, clearance_m
        self._inflate = SIGHT_SHRINK * clearance_m
        nodes = obstacles.corners(clearance_m)
        if len(nodes):
            keep = obstacles.clear(nodes, self._inflate)
            if bounds is not None:
                lo, hi = np.asarray(bounds, dtype=float)
                keep &= ((nodes >= lo + clearance_m) & (nodes <= hi - clearance_m)).all(axis=1)
            nodes = nodes[keep]
        self.nodes = nodes
        k = len(nodes)
        i, j = np.triu_indices(k, 1)
        seen = ~obstacles.blocked(nodes[i], nodes[j], self._inflate) if k else np.zeros(0, bool)
        dist = np.full((k, k), np.inf)
        np.fill_diagonal(dist, 0.0)
        length = np.linalg.norm(nodes[i] - nodes[j], axis=1)
        dist[i[seen], j[seen]] = length[seen]
        dist[j[seen], i[seen]] = length[seen]
        for m in range(k):  # Floyd-Warshall, one row-and-column relaxation per node
            dist = np.minimum(dist, dist[:, m : m + 1] + dist[m : m + 1, :])
        self.node_dist = dist
        self._to_goal_cache: dict[bytes, np.ndarray] = {}  # route()'s, for the last few goals

    def _grow(self, points: np.ndarray) -> np.ndarray:
        """The obstacles' growth for sight lines from each point: less for a point already closer
        than the clearance (pressed against a wall), which would otherwise see nothing."""
        d = self.obstacles.distance(points)[0]
        return np.clip(d - 1e-3, 0.0, self._inflate)

    def _sight(self, points: np.ndarray, grow: np.ndarray | None = None) -> np.ndarray:
        """``(N, K)`` whether each point sees each node (``grow``: :meth:`_grow` of the points)."""
        n, k = len(points), len(self.nodes)
        if not k:
            return np.zeros((n, 0), bool)
        a = np.repeat(points, k, axis=0)
        b = np.tile(self.nodes, (n, 1))
        grow = self._grow(points) if grow is None else grow
        return ~self.obstacles.blocked(a, b, np.repeat(grow, k)).reshape(n, k)

    def _to_goal(self, goals: np.ndarray) -> np.ndarray:
        """``(N, K)`` route length from every node to each goal."""
        sight = self._sight(goals)
        last = np.where(sight, np.linalg.norm(self.nodes[None] - goals[:, None], axis=-1), np.inf)  # (N, K)
        return (self.node_dist[None] + last[:, None, :]).min(-1)  # via the node that sees the goal

    def routes_to(self, goals: np.ndarray) -> np.ndarray:
        """``(N, K)`` the route length from every node to each of ``goals (N, 2)``; for goals that
        stay put, computed once and passed to :meth:`next_waypoints` at every step."""
        g = np.asarray(goals, dtype=float).reshape(-1, 2)
        return self._to_goal(g) if len(self.nodes) else np.zeros((len(g), 0))

    def next_waypoints(
        self, points: np.ndarray, goals: np.ndarray, routes: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Where each walker at ``points (N, 2)`` heads next on its way to ``goals (N, 2)``, and the
        route length that remains ``(N,)`` (``inf`` where no route is found; the waypoint is then
        the goal itself). ``routes``: :meth:`routes_to` of these goals, if already known."""
        p = np.asarray(points, dtype=float).reshape(-1, 2)
        g = np.asarray(goals, dtype=float).reshape(-1, 2)
        direct = np.linalg.norm(g - p, axis=1)
        if not self.obstacles:
            return g.copy(), direct
        grow = self._grow(p)
        sees_goal = ~self.obstacles.blocked(p, g, np.minimum(grow, self._grow(g)))
        out, remaining = g.copy(), np.where(sees_goal, direct, np.inf)
        rows = np.flatnonzero(~sees_goal)
        if len(rows) and len(self.nodes):
            first = np.where(
                self._sight(p[rows], grow[rows]),
                np.linalg.norm(self.nodes[None] - p[rows, None], axis=-1),
                np.inf,
            )
            total = first + (self._to_goal(g[rows]) if routes is None else routes[rows])
            best = total.argmin(axis=1)
            length = total[np.arange(len(rows)), best]
            found = np.isfinite(length)
            out[rows[found]] = self.nodes[best[found]]
            remaining[rows] = length
        return out, remaining

    def route_length(self, start: np.ndarray, goal: np.ndarray) -> float:
        """The shortest route's length from ``start`` to ``goal`` (``inf``: none found)."""
        return float(self.next_waypoints(np.asarray(start)[None], np.asarray(goal)[None])[1][0])

    def route(self, start: np.ndarray, goal: np.ndarray) -> np.ndarray:
        """The corners of the shortest route from ``start`` to ``goal``, ``(K, 2)``: the nodes it
        passes in order, then the goal (the goal alone where it is in sight or no route is found).
        The route lengths from the nodes to a goal are kept for the last few goals asked: a robot
        asks for the same goal at every control step."""
        p = np.asarray(start, dtype=float).reshape(2)
        g = np.asarray(goal, dtype=float).reshape(2)
        if not self.obstacles or not len(self.nodes):
            return g[None].copy()
        grow = min(self._grow(p[None])[0], self._grow(g[None])[0])
        if not self.obstacles.blocked(p[None], g[None], grow)[0]:
            return g[None].copy()
        key = g.tobytes()
        cache = self._to_goal_cache
        if key not in cache:
            if len(cache) >= 8:
                cache.pop(next(iter(cache)))
            cache[key] = self._to_goal(g[None])[0]  # (K,)
        to_goal = cache[key]
        first = np.where(self._sight(p[None])[0], np.linalg.norm(self.nodes - p, axis=1), np.inf) + to_goal
        i = int(np.argmin(first))
        if not np.isfinite(first[i]):
            return g[None].copy()
        corners = [self.nodes[i]]
        others = np.arange(len(self.nodes))
        for _ in range(len(self.nodes)):
            # The next hop lies on a shortest path from node i (its distance plus the rest equals
            # node i's route) and is the nearest such node; none: node i sees the goal. Two walls
            # meeting at a corner give it one node each: a node at no distance is no hop (the route
            # would step between the two for ever).
            on_path = np.isclose(self.node_dist[i] + to_goal, to_goal[i], rtol=0.0, atol=1e-9) & (
                self.node_dist[i] > 1e-9
            )
            if not on_path.any():
                break
            i = int(others[on_path][np.argmin(self.node_dist[i, on_path])])
            corners.append(self.nodes[i])
        return np.vstack([*corners, g])
