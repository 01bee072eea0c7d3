"""Static obstacles: the shapes a scenario declares and the geometry every part asks of them.

A scenario's obstacles are boxes, circles and walls (polylines with a thickness). The
:class:`ObstacleMap` holds them as two kinds of piece, rotated rectangles (a box, or one per wall
segment, stretched by half the thickness at both ends so the joints of a polyline close) and
circles, and answers the questions the crowd, the planners, the sensors and the metrics ask:
signed distance and the closest surface point (per piece or overall), whether a straight segment
is blocked, and where a ray first hits. Everything is vectorised over query points and pieces.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np

OBSTACLE_KINDS = ("box", "circle", "wall")


@dataclass(frozen=True)
class Obstacle:
    """One declared obstacle (metres, degrees).

    box: ``center``, full ``size`` (x, y) before rotation by ``yaw_deg``; circle: ``center``,
    ``radius_m``; wall: a polyline through ``points`` of ``thickness_m``.
    """

    kind: str
    center: tuple[float, float] = (0.0, 0.0)
    size: tuple[float, float] = (0.0, 0.0)
    yaw_deg: float = 0.0
    radius_m: float = 0.0
    points: tuple[tuple[float, float], ...] = ()
    thickness_m: float = 0.2

    def rectangles(self) -> list[tuple[tuple[float, float], tuple[float, float], float]]:
        """The rectangles ``(center, half extents, yaw_rad)`` this obstacle is made of."""
        if self.kind == "box":
            return [(self.center, (self.size[0] / 2, self.size[1] / 2), math.radians(self.yaw_deg))]
        if self.kind == "wall":
            out = []
            half_t = self.thickness_m / 2
            for a, b in itertools.pairwise(self.points):
                length = math.dist(a, b)
                mid = ((a[0] + b[0]) / 2, (a[1] + b[1]) / 2)
                out.append((mid, (length / 2 + half_t, half_t), math.atan2(b[1] - a[1], b[0] - a[0])))
            return out
        return []


class ObstacleMap:
    """Rotated rectangles and circles, queried in bulk.

    ``rect_center (R, 2)``, ``rect_half (R, 2)``, ``rect_yaw (R,)``; ``circle_center (C, 2)``,
    ``circle_radius (C,)``. Pieces are numbered rectangles first, then circles; ``piece_of (R + C,)``
    maps each piece to the index of the obstacle it came from.
    """

    def __init__(self, obstacles: tuple[Obstacle, ...] | list[Obstacle] = ()) -> None:
        self.obstacles = tuple(obstacles)
        rects, circles, piece_of, circle_of = [], [], [], []
        for i, ob in enumerate(self.obstacles):
            for r in ob.rectangles():
                rects.append(r)
                piece_of.append(i)
            if ob.kind == "circle":
                circles.append((ob.center, ob.radius_m))
                circle_of.append(i)
        self.rect_center = np.array([r[0] for r in rects], dtype=float).reshape(-1, 2)
        self.rect_half = np.array([r[1] for r in rects], dtype=float).reshape(-1, 2)
        self.rect_yaw = np.array([r[2] for r in rects], dtype=float)
        self.circle_center = np.array([c[0] for c in circles], dtype=float).reshape(-1, 2)
        self.circle_radius = np.array([c[1] for c in circles], dtype=float)
        self.piece_of = np.array(piece_of + circle_of, dtype=int)
        self._cos, self._sin = np.cos(self.rect_yaw), np.sin(self.rect_yaw)

    def __bool__(self) -> bool:
        return bool(self.obstacles)

    def __len__(self) -> int:
        return len(self.obstacles)

    def __repr__(self) -> str:
        return f"ObstacleMap({len(self.obstacles)} obstacles, {self.n_pieces} pieces)"

    @property
    def n_pieces(self) -> int:
        return len(self.rect_yaw) + len(self.circle_radius)

    # ------------------------------------------------------------ frames

    def _to_local(self, points: np.ndarray) -> np.ndarray:
        """``points (N, 2)`` in each rectangle's frame: ``(N, R, 2)``."""
        d = points[:, None, :] - self.rect_center[None]
        return np.stack(
            [self._cos * d[..., 0] + self._sin * d[..., 1], -self._sin * d[..., 0] + self._cos * d[..., 1]],
            -1,
        )

    # ------------------------------------------------------------ distances

    def piece_distances(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Signed distance ``(N, R + C)`` from each point to each piece's surface (negative inside)
        and the closest surface point ``(N, R + C, 2)``."""
        p = np.asarray(points, dtype=float).reshape(-1, 2)
        q, rect_dist, v, norm, circ_dist = self._pieces(p)
        h = self.rect_half[None]
        rect_closest = _rect_surface(q, h, rect_dist, self._cos, self._sin, self.rect_center)
        circ_closest = _circle_surface(v, norm, self.circle_center, self.circle_radius[:, None])
        return (
            np.concatenate([rect_dist, circ_dist], axis=1),
            np.concatenate([rect_closest, circ_closest], axis=1),
        )

    def _pieces(self, p: np.ndarray) -> tuple[np.ndarray, ...]:
        """For ``p (N, 2)``: the points in each rectangle's frame ``(N, R, 2)`` and their signed
        distances ``(N, R)``; their offsets from each circle's centre ``(N, C, 2)``, its length and
        the signed distances ``(N, C)``."""
        q = self._to_local(p)  # (N, R, 2)
        d = np.abs(q) - self.rect_half[None]
        rect_dist = np.linalg.norm(np.maximum(d, 0.0), axis=-1) + np.minimum(d.max(-1), 0.0)
        v = p[:, None, :] - self.circle_center[None]
        norm = np.linalg.norm(v, axis=-1)
        return q, rect_dist, v, norm, norm - self.circle_radius

    def outward_normals(
        self, points: np.ndarray, pieces: np.ndarray, dist: np.ndarray, closest: np.ndarray
    ) -> np.ndarray:
        """``(N, K, 2)`` the unit normals out of ``pieces (N, K)`` (indices in
        :meth:`piece_distances`' order) at their closest surface points ``closest (N, K, 2)`` to
        ``points (N, 2)``, ``dist (N, K)`` the signed distances: from the surface toward a point
        outside, from a point inside toward the surface. Each piece is convex, so the half-plane
        ``normal . (x - closest) >= 0`` holds it whole on its far side."""
        p = np.asarray(points, dtype=float).reshape(-1, 2)
        away = p[:, None] - closest
        length = np.linalg.norm(away, axis=-1)
        out = np.where((dist < 0)[..., None], -away, away) / np.maximum(length, 1e-300)[..., None]
        flat = length < 1e-9
        if flat.any():  # on the surface the direction is undefined: the distance's gradient there
            rows, cols = np.nonzero(flat)
            piece, h = pieces[rows, cols], 1e-6
            grad = np.zeros((len(rows), 2))
            for axis in (0, 1):
                step = np.zeros(2)
                step[axis] = h
                hi = self.piece_distances(p[rows] + step)[0][np.arange(len(rows)), piece]
                lo = self.piece_distances(p[rows] - step)[0][np.arange(len(rows)), piece]
                grad[:, axis] = (hi - lo) / (2 * h)
            out[rows, cols] = grad / np.maximum(np.linalg.norm(grad, axis=1), 1e-300)[:, None]
        return out

    def beside_corner(self, points: np.ndarray) -> np.ndarray:
        """``(N, R)`` whether each rectangle's nearest surface point to each point is one of its
        corners (the point lies outside both of its slabs), where the rectangle looks like a point."""
        q = self._to_local(np.asarray(points, dtype=float).reshape(-1, 2))
        return (np.abs(q) > self.rect_half[None]).all(-1)

    def distance(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Signed distance from each of ``points (..., 2)`` to the nearest obstacle (``inf`` without
        any) and the closest surface point ``(..., 2)`` (NaN without any)."""
        p = np.asarray(points, dtype=float)
        shape = p.shape[:-1]
        if not self.n_pieces:
            return np.full(shape, np.inf), np.full((*shape, 2), np.nan)
        # The closest point of the nearest piece only: the others' are most of the cost.
        q, rect_dist, v, norm, circ_dist = self._pieces(p.reshape(-1, 2))
        dist = np.concatenate([rect_dist, circ_dist], axis=1)
        k = dist.argmin(axis=1)
        rows = np.arange(len(k))
        closest = np.empty((len(k), 2))
        r = k < len(self.rect_yaw)
        kr, kc = k[r], k[~r] - len(self.rect_yaw)
        closest[r] = _rect_surface(q[rows[r], kr], self.rect_half[kr], rect_dist[rows[r], kr], self._cos[kr],
                                   self._sin[kr], self.rect_center[kr])  # fmt: skip
        closest[~r] = _circle_surface(v[rows[~r], kc], norm[rows[~r], kc], self.circle_center[kc],
                                      self.circle_radius[kc][:, None])  # fmt: skip
        return dist[rows, k].reshape(shape), closest.reshape((*shape, 2))

    def clear(self, points: np.ndarray, margin_m: float) -> np.ndarray:
        """Whether each point keeps at least ``margin_m`` from every obstacle."""
        return self.distance(points)[0] >= margin_m

    # ------------------------------------------------------------ segments and rays

    def ray_hits(
        self, origin: np.ndarray, direction: np.ndarray, inflate_m: float | np.ndarray = 0.0
    ) -> np.ndarray:
        """Distance along each ray ``origin (N, 2) + t * direction (N, 2)`` (unit directions) to
        the first obstacle surface, each piece grown by ``inflate_m`` (a number, or one per ray);
        ``inf`` where nothing is hit, 0 where the origin is inside."""
        o = np.asarray(origin, dtype=float).reshape(-1, 2)
        u = np.asarray(direction, dtype=float).reshape(-1, 2)
        n = len(o)
        grow = np.broadcast_to(np.asarray(inflate_m, dtype=float), (n,))[:, None]
        best = np.full(n, np.inf)
        if len(self.rect_yaw):
            q = self._to_local(o)  # (N, R, 2)
            du = np.stack([self._cos * u[:, None, 0] + self._sin * u[:, None, 1],
                           -self._sin * u[:, None, 0] + self._cos * u[:, None, 1]], -1)  # fmt: skip
            h = self.rect_half[None] + grow[..., None]
            with np.errstate(divide="ignore", invalid="ignore"):
                t1, t2 = (-h - q) / du, (h - q) / du
            # A ray parallel to a slab: inside it for all t, or never.
            parallel = np.abs(du) < 1e-12
            inside_slab = np.abs(q) <= h
            lo = np.where(parallel, np.where(inside_slab, -np.inf, np.inf), np.minimum(t1, t2))
            hi = np.where(parallel, np.where(inside_slab, np.inf, -np.inf), np.maximum(t1, t2))
            t_in, t_out = lo.max(-1), hi.min(-1)
            hit = (t_in <= t_out) & (t_out >= 0)
            best = np.minimum(best, np.where(hit, np.maximum(t_in, 0.0), np.inf).min(axis=1))
        if len(self.circle_radius):
            w = o[:, None, :] - self.circle_center[None]  # (N, C, 2)
            b = (w * u[:, None, :]).sum(-1)
            c = (w**2).sum(-1) - (self.circle_radius + grow) ** 2
            disc = b**2 - c
            root = np.sqrt(np.maximum(disc, 0.0))
            t_near, t_far = -b - root, -b + root
            hit = (disc >= 0) & (t_far >= 0)
            best = np.minimum(best, np.where(hit, np.maximum(t_near, 0.0), np.inf).min(axis=1))
        return best

    def blocked(self, a: np.ndarray, b: np.ndarray, inflate_m: float | np.ndarray = 0.0) -> np.ndarray:
        """Whether the straight segment from each of ``a (N, 2)`` to ``b (N, 2)`` meets an obstacle
        grown by ``inflate_m`` (a number, or one per segment)."""
        a = np.asarray(a, dtype=float).reshape(-1, 2)
        b = np.asarray(b, dtype=float).reshape(-1, 2)
        if not self.n_pieces:
            return np.zeros(len(a), dtype=bool)
        d = b - a
        length = np.linalg.norm(d, axis=1)
        u = np.where(length[:, None] > 1e-12, d / np.maximum(length, 1e-12)[:, None], np.array([1.0, 0.0]))
        return self.ray_hits(a, u, inflate_m) <= length

    # ------------------------------------------------------------ outlines

    def outlines(self) -> list[np.ndarray]:
        """Each piece's outline as a closed polygon ``(V, 2)`` (circles as 32-gons), for drawing."""
        out = []
        corners = np.array([[1, 1], [-1, 1], [-1, -1], [1, -1], [1, 1]], dtype=float)
        for i in range(len(self.rect_yaw)):
            local = corners * self.rect_half[i]
            c, s = self._cos[i], self._sin[i]
            out.append(local @ np.array([[c, s], [-s, c]]) + self.rect_center[i])
        ang = np.linspace(0, 2 * np.pi, 33)
        for c, r in zip(self.circle_center, self.circle_radius, strict=True):
            out.append(c + r * np.stack([np.cos(ang), np.sin(ang)], -1))
        return out

    def corners(self, margin_m: float) -> np.ndarray:
        """Waypoints ``(K, 2)`` around every piece, ``margin_m`` clear of it: each rectangle's corners
        pushed out diagonally, eight points around each circle. The nodes of a roadmap."""
        pts = []
        diag = np.array([[1, 1], [-1, 1], [-1, -1], [1, -1]], dtype=float)
        for i in range(len(self.rect_yaw)):
            local = diag * (self.rect_half[i] + margin_m)
            c, s = self._cos[i], self._sin[i]
            pts.append(local @ np.array([[c, s], [-s, c]]) + self.rect_center[i])
        ang = np.arange(8) * np.pi / 4 + np.pi / 8
        for c, r in zip(self.circle_center, self.circle_radius, strict=True):
            pts.append(c + (r + margin_m) / math.cos(math.pi / 8) * np.stack([np.cos(ang), np.sin(ang)], -1))
        return np.concatenate(pts) if pts else np.zeros((0, 2))


EMPTY = ObstacleMap()


def _rect_surface(
    q: np.ndarray, h: np.ndarray, dist: np.ndarray, cos: np.ndarray, sin: np.ndarray, center: np.ndarray
) -> np.ndarray:
    """The closest surface points (world frame) of rectangles to points ``q (..., 2)`` in their
    frames, ``h`` their half sizes, ``dist`` the signed distances, ``cos``, ``sin`` and ``center``
    their poses (all broadcast alike): outside, clamped into the box; inside, pushed out through
    the nearest face."""
    d = np.abs(q) - h
    clamped = np.clip(q, -h, h)
    face = d.argmax(-1)  # the axis whose face is nearest
    pushed = q.copy()
    for axis in (0, 1):
        sel = face == axis
        pushed[..., axis] = np.where(sel, np.sign(q[..., axis] + 1e-300) * h[..., axis], q[..., axis])
    local = np.where((dist < 0)[..., None], pushed, clamped)
    x, y = local[..., 0], local[..., 1]
    return np.stack([cos * x - sin * y, sin * x + cos * y], -1) + center


def _circle_surface(v: np.ndarray, norm: np.ndarray, center: np.ndarray, radius: np.ndarray) -> np.ndarray:
    """The closest surface points of circles to points at offsets ``v (..., 2)`` from their
    centres (``norm`` their lengths): along the offset, or +x from the centre itself."""
    unit = np.where(norm[..., None] > 1e-12, v / np.maximum(norm, 1e-12)[..., None], np.array([1.0, 0.0]))
    return center + unit * radius
