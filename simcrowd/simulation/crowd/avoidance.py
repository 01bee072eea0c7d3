"""Reciprocal collision avoidance (ORCA, van den Berg et al. 2011), vectorised over pedestrians.

Each pedestrian gets one half-plane of permitted velocities per neighbour (the ORCA line of RVO2's
``computeNewVelocity``) and takes the permitted velocity closest to the one it prefers, within
its speed limit. ``share`` is how much of the avoidance a pedestrian takes on toward a neighbour:
0.5 is ORCA's reciprocal split, 1 avoids alone, 0 ignores the neighbour.

The small quadratic program ``min |v - v_pref|^2`` over the half-planes and the speed disc is
solved exactly by enumeration instead of RVO2's incremental linear program: its optimum is the
preferred velocity itself, a projection onto one line or onto the disc, or a vertex where two lines
or a line and the disc meet. All candidates for all pedestrians are one array, so there is no Python
loop over pedestrians or pairs. When no velocity satisfies every half-plane (a dense jam), the
candidate with the least worst violation is taken, as RVO2's third linear program does.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from simcrowd.core.obstacles import ObstacleMap

EPS = 1e-9
CHORD_M = 0.03  # the world's straight line between ticks cuts up to ~3 cm off ORCA's curved path
# Pieces avoided at once: a doorway's two posts and the walls on either side.
OBSTACLE_LINES = 4
# Farther than this (surface to centre) a piece cannot bind within OBSTACLE_TAU_S at any walking
# speed ORCA permits (2.6 m/s at most).
OBSTACLE_RANGE_M = 3.0
# A wall does not move, so a pedestrian needs only the time it takes to stop: a second at walking
# pace. The pedestrians' own horizon (2 s) would have people veer off a wall they walk beside.
OBSTACLE_TAU_S = 1.0
# RVO2 never relaxes an obstacle's line in a jam; here it outweighs every other line (the robot's
# disc 10, herding 100), so when something has to give it is never the wall.
OBSTACLE_JAM_WEIGHT = 1000.0


@dataclass(frozen=True)
class AvoidanceParams:
    """ORCA's settings for pedestrians (CrowdNav's humans: 0.3 m, 10 neighbours, 10 m).

    ``tau_s``: how far ahead a pedestrian looks for collisions; ``range_m`` and ``neighbours``:
    who is considered; ``gap_m``: added to the combined radius two strangers keep (negative: they
    pass closer than their discs, as people do in a dense crowd; fitted to the recordings by
    ``simcrowd crowd validate``); ``group_gap_m``: the centre-to-centre distance group members
    still keep from each other; ``passing_offset_m``: taken off a pair's passing distance (ORCA
    keeps at least its radius and overshoots it: fitted to the recordings' head-on encounters by
    ``simcrowd crowd validate``); ``substeps``: ORCA steps per 0.4 s tick.
    """

    tau_s: float = 2.0
    range_m: float = 6.0
    neighbours: int = 8
    gap_m: float = -0.1
    group_gap_m: float = 0.35
    passing_offset_m: float = 0.2
    substeps: int = 4


@dataclass(frozen=True)
class Line:
    """One half-plane of permitted velocities per pedestrian: ``normal (N, 2) . v <= offset (N,)``,
    counted in a jam with ``weight (N,)``; a weight of 0 switches it off. Several per pedestrian:
    ``normal (N, L, 2)``, ``offset, weight (N, L)``."""

    normal: np.ndarray
    offset: np.ndarray
    weight: np.ndarray


def _det(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def orca_lines(
    rel_pos: np.ndarray,
    rel_vel: np.ndarray,
    vel: np.ndarray,
    radius_m: np.ndarray,
    share: np.ndarray,
    *,
    tau_s: float | np.ndarray,
    dt_s: float,
) -> tuple[np.ndarray, np.ndarray]:
    """ORCA half-planes as ``normal (..., 2)`` and ``offset (...)``: permitted ``v`` has
    ``normal . v <= offset``.

    ``rel_pos (..., 2)`` neighbour minus self, ``rel_vel (..., 2)`` self minus neighbour, ``vel
    (..., 2)`` own velocity, ``radius_m (...)`` combined radius, ``share (...)`` own share,
    ``tau_s`` the time horizon (a number, or per line).
    """
    dist_sq = (rel_pos**2).sum(-1)
    r_sq = radius_m**2
    apart = dist_sq > r_sq
    # Apart: the velocity obstacle truncated at tau; touching: resolve within one step.
    inv_t = np.where(apart, 1.0 / tau_s, 1.0 / dt_s)[..., None]
    w = rel_vel - inv_t * rel_pos
    w_len = np.sqrt(np.maximum((w**2).sum(-1), EPS))
    unit_w = w / w_len[..., None]
    dot1 = (w * rel_pos).sum(-1)
    on_circle = ~apart | ((dot1 < 0) & (dot1**2 > r_sq * w_len**2))
    circ_dir = np.stack([unit_w[..., 1], -unit_w[..., 0]], -1)
    circ_u = (radius_m * inv_t[..., 0] - w_len)[..., None] * unit_w
    # Otherwise the nearer leg of the cone.
    leg = np.sqrt(np.maximum(dist_sq - r_sq, 0.0))
    x, y = rel_pos[..., 0], rel_pos[..., 1]
    d2 = np.maximum(dist_sq, EPS)[..., None]
    left = np.stack([x * leg - y * radius_m, x * radius_m + y * leg], -1) / d2
    right = -np.stack([x * leg + y * radius_m, -x * radius_m + y * leg], -1) / d2
    leg_dir = np.where((_det(rel_pos, w) > 0)[..., None], left, right)
    leg_u = (rel_vel * leg_dir).sum(-1)[..., None] * leg_dir - rel_vel
    direction = np.where(on_circle[..., None], circ_dir, leg_dir)
    u = np.where(on_circle[..., None], circ_u, leg_u)
    point = vel + share[..., None] * u
    # RVO2 permits v with det(direction, point - v) <= 0, i.e. normal . v <= normal . point.
    normal = np.stack([direction[..., 1], -direction[..., 0]], -1)
    return normal, (normal * point).sum(-1)


def closest_permitted(
    v_pref: np.ndarray,
    v_max: np.ndarray,
    normal: np.ndarray,
    offset: np.ndarray,
    active: np.ndarray,
    weight: np.ndarray | None = None,
) -> np.ndarray:
    """The velocity ``(N, 2)`` closest to ``v_pref (N, 2)`` with ``|v| <= v_max (N,)`` and
    ``normal . v <= offset`` for every ``active`` line (``normal (N, K, 2)``, ``offset, active (N, K)``).
    Where no velocity satisfies them all, the one whose worst violation, times the line's ``weight
    (N, K)`` (default 1), is least."""
    nrm = np.where(active[..., None], normal, 0.0)
    off = np.where(active, offset, 1.0)  # an inactive line, 0 . v <= 1, holds everywhere
    speed = np.linalg.norm(v_pref, axis=1)
    out = v_pref * np.minimum(1.0, v_max / np.maximum(speed, EPS))[:, None]
    # Most pedestrians most of the time: the preferred velocity is permitted, and so the answer.
    bound = (np.einsum("nkd,nd->nk", nrm, out) - off).max(-1) > 1e-7
    if bound.any():
        w = None if weight is None else weight[bound]
        out[bound] = _closest_bound(v_pref[bound], v_max[bound], nrm[bound], off[bound], out[bound], w)
    return out


def _closest_bound(
    v_pref: np.ndarray,
    v_max: np.ndarray,
    nrm: np.ndarray,
    off: np.ndarray,
    clipped: np.ndarray,
    weight: np.ndarray | None,
) -> np.ndarray:
    """:func:`closest_permitted` where some line binds: every candidate of the optimum at once."""
    n, k = off.shape
    cands = [clipped[:, None]]
    # Projections onto each line.
    cands.append(v_pref[:, None] - ((nrm * v_pref[:, None]).sum(-1) - off)[..., None] * nrm)
    # Vertices of two lines.
    a, b = np.triu_indices(k, 1)
    na, nb, oa, ob = nrm[:, a], nrm[:, b], off[:, a], off[:, b]
    det = _det(na, nb)
    ok = np.abs(det) > 1e-9
    det = np.where(ok, det, 1.0)
    vx = (oa * nb[..., 1] - ob * na[..., 1]) / det
    vy = (na[..., 0] * ob - nb[..., 0] * oa) / det
    cands.append(np.where(ok[..., None], np.stack([vx, vy], -1), np.nan))
    # Where each line crosses the speed circle.
    foot = off[..., None] * nrm
    tangent = np.stack([-nrm[..., 1], nrm[..., 0]], -1)
    h = np.sqrt(np.maximum(v_max[:, None] ** 2 - off**2, 0.0))[..., None]
    cross = (v_max[:, None] ** 2 >= off**2)[..., None]
    cands.append(np.where(cross, foot + h * tangent, np.nan))
    cands.append(np.where(cross, foot - h * tangent, np.nan))
    c = np.concatenate(cands, axis=1)  # (N, C, 2)
    viol = np.einsum("nkd,ncd->nck", nrm, c) - off[:, None]  # (N, C, K)
    worst = np.nan_to_num(viol.max(-1), nan=np.inf)
    over = np.linalg.norm(c, axis=-1) - v_max[:, None]
    dist = np.nan_to_num(np.linalg.norm(c - v_pref[:, None], axis=-1), nan=np.inf)
    feasible = (worst <= 1e-7) & (over <= 1e-7)
    best = np.where(feasible, dist, np.inf).argmin(1)
    out = c[np.arange(n), best]
    jam = ~feasible.any(1)
    if jam.any():
        w = np.ones((n, k)) if weight is None else weight
        wj = w[jam][..., None]
        out[jam] = _least_violation(v_pref[jam], v_max[jam], nrm[jam] * wj, off[jam] * wj[..., 0])
    return out


def _least_violation(v_pref: np.ndarray, v_max: np.ndarray, nrm: np.ndarray, off: np.ndarray) -> np.ndarray:
    """Within the speed disc, the velocity whose worst half-plane violation ``max_j nrm_j . v -
    off_j`` is least (RVO2's third program), by enumeration as well: the optimum of this small
    linear program in (v, t) is a vertex where three lines are violated equally, a point of the
    circle where two are, or the point of the circle deepest inside one line. Ties go to the
    candidate nearest ``v_pref``."""
    n, k = off.shape
    cands = [-v_max[:, None, None] * nrm]  # deepest point of the disc for each line
    # Equal violation of lines a and b: (n_a - n_b) . v = off_a - off_b, crossing the circle.
    a, b = np.triu_indices(k, 1)
    dn, do = nrm[:, a] - nrm[:, b], off[:, a] - off[:, b]
    ln = np.maximum(np.linalg.norm(dn, axis=-1), EPS)
    unit, dist = dn / ln[..., None], do / ln
    h = np.sqrt(np.maximum(v_max[:, None] ** 2 - dist**2, 0.0))[..., None]
    tangent = np.stack([-unit[..., 1], unit[..., 0]], -1)
    cands += [dist[..., None] * unit + h * tangent, dist[..., None] * unit - h * tangent]
    # Equal violation of three lines: [n_j, -1] (v, t) = off_j for j in a triple.
    if k >= 3:
        tri = np.array([(i, j, m) for i in range(k) for j in range(i + 1, k) for m in range(j + 1, k)])
        m3 = np.concatenate([nrm[:, tri], -np.ones((n, len(tri), 3, 1))], -1)  # (N, T, 3, 3)
        det = np.linalg.det(m3)
        ok = np.abs(det) > 1e-9
        m3[~ok] = np.eye(3)
        sol = np.linalg.solve(m3, off[:, tri][..., None])[..., :2, 0]
        cands.append(np.where(ok[..., None], sol, 0.0))
    c = np.concatenate(cands, axis=1)
    norm = np.maximum(np.linalg.norm(c, axis=-1, keepdims=True), EPS)
    c = c * np.minimum(1.0, v_max[:, None, None] / norm)  # a vertex outside the disc: its radial point
    worst = (np.einsum("nkd,ncd->nck", nrm, c) - off[:, None]).max(-1)
    score = worst + 1e-6 * np.linalg.norm(c - v_pref[:, None], axis=-1)
    return c[np.arange(n), score.argmin(1)]


def obstacle_lines(
    obstacles: ObstacleMap,
    pos: np.ndarray,
    vel: np.ndarray,
    radius_m: float,
    *,
    dt_s: float,
    tau_s: float = OBSTACLE_TAU_S,
    count: int = OBSTACLE_LINES,
) -> Line:
    """ORCA's half-planes ``normal (N, count, 2) . v <= offset (N, count)`` that keep discs of
    ``radius_m`` at ``pos, vel (N, 2)`` off their ``count`` nearest pieces within OBSTACLE_RANGE_M
    for ``tau_s`` (touching: out within ``dt_s``), with full responsibility.

    A circle is a static agent of the combined radius: ORCA's own line (the cone's legs, truncated
    at ``tau_s``). A rectangle is convex, so it lies beyond the tangent at its closest point:
    keeping the disc on this side, ``-n . v <= (d - r) / tau``, is the cut-off line of van den
    Berg et al.'s obstacle velocity obstacle, exact against a wall's face and a little cautious
    round a corner, where RVO2 would use the legs. Lines never far enough in reach to bind are off
    (weight 0); the count is fixed, so the arithmetic does not depend on who is near a wall.
    """
    n, p = len(pos), obstacles.n_pieces
    dist, closest = obstacles.piece_distances(pos)  # (N, P), (N, P, 2)
    k = min(count, p)
    near = np.argpartition(dist, k - 1, axis=1)[:, :k] if p > k else np.broadcast_to(np.arange(p), (n, p))
    near = np.sort(near, axis=1)  # by piece, as the neighbours' lines are by column
    rows = np.arange(n)[:, None]
    d = dist[rows, near]
    out = obstacles.outward_normals(pos, near, d, closest[rows, near])
    touching = d <= radius_m
    offset = (d - radius_m) / np.where(touching, dt_s, tau_s)
    normal = -out
    n_rect = len(obstacles.rect_yaw)
    circle = near >= n_rect
    # Past a rectangle's corner the nearest part is that point: a static disc of no radius there,
    # whose cone legs let a walker round the corner into a doorway (the tangent line would hold
    # back everyone heading past it).
    corner = np.zeros_like(circle)
    if n_rect:
        beside = obstacles.beside_corner(pos)  # (N, R)
        corner = ~circle & beside[rows, np.minimum(near, n_rect - 1)]
    if circle.any() or corner.any():
        ci = np.where(circle, near - n_rect, 0)
        # Circles' centres (a corner's point where there are none: any row of the same shape).
        circles = obstacles.circle_center if len(obstacles.circle_radius) else np.zeros((1, 2))
        radii = obstacles.circle_radius if len(obstacles.circle_radius) else np.zeros(1)
        centre = np.where(circle[..., None], circles[ci], closest[rows, near])
        reach = np.where(circle, radii[ci], 0.0) + radius_m
        cn, co = orca_lines(
            centre - pos[:, None],
            np.repeat(vel[:, None], k, axis=1),
            np.repeat(vel[:, None], k, axis=1),
            reach,
            np.ones((n, k)),
            tau_s=tau_s,
            dt_s=dt_s,
        )
        disc = circle | corner
        normal = np.where(disc[..., None], cn, normal)
        offset = np.where(disc, co, offset)
    weight = np.where(d <= OBSTACLE_RANGE_M, OBSTACLE_JAM_WEIGHT, 0.0)
    if k < count:  # fewer pieces than lines: the rest off
        pad = ((0, 0), (0, count - k))
        normal = np.pad(normal, (*pad, (0, 0)))
        offset, weight = np.pad(offset, pad, constant_values=1.0), np.pad(weight, pad)
    return Line(normal, offset, weight)


def avoid(
    pos: np.ndarray,
    vel: np.ndarray,
    v_pref: np.ndarray,
    v_max: np.ndarray,
    others_pos: np.ndarray,
    others_vel: np.ndarray,
    radius_m: np.ndarray,
    share: np.ndarray,
    *,
    params: AvoidanceParams,
    dt_s: float,
    tau_s: np.ndarray | None = None,
    weight: np.ndarray | None = None,
    extra: Line | None = None,
    walls: Line | None = None,
) -> np.ndarray:
    """New velocities ``(N, 2)`` of the pedestrians at ``pos, vel (N, 2)`` who would rather walk at
    ``v_pref (N, 2)``, among agents at ``others_pos, others_vel (M, 2)``, for one step of ``dt_s``.

    ``radius_m (N, M)``: the combined radius to keep from each agent (NaN: ignore it, e.g.
    oneself); ``share (N, M)``: the pedestrian's share of avoiding it; ``tau_s (N, M)``: the time
    horizon per agent (default ``params.tau_s``); ``weight (N, M)``: how much more a violation
    counts in a jam (default 1). Only the ``params.neighbours`` nearest within ``params.range_m``
    count. ``extra``: one more half-plane per pedestrian (:class:`Line`), beside the neighbours';
    ``walls``: a fixed number of them per pedestrian (``normal (N, L, 2)``, :func:`obstacle_lines`).
    """
    n = len(pos)
    if n == 0 or (len(others_pos) == 0 and walls is None):
        return v_pref * np.minimum(1.0, v_max / np.maximum(np.linalg.norm(v_pref, axis=1), EPS))[:, None]
    if len(others_pos) == 0:  # nobody else: the walls' lines alone, beside one agent that is ignored
        others_pos, others_vel = np.zeros((1, 2)), np.zeros((1, 2))
        radius_m, share, tau_s, weight = np.full((n, 1), np.nan), np.zeros((n, 1)), None, None
    rel = others_pos[None] - pos[:, None]  # (N, M, 2)
    dist = np.linalg.norm(rel, axis=-1)
    usable = np.isfinite(radius_m) & (share > 0) & (dist <= params.range_m)
    dist = np.where(usable, dist, np.inf)
    k = params.neighbours
    if dist.shape[1] < k:  # always K lines: the result must not depend on how many agents are out of range
        dist = np.pad(dist, ((0, 0), (0, k - dist.shape[1])), constant_values=np.inf)
    nearest = np.argpartition(dist, k - 1, axis=1)[:, :k]
    rows = np.arange(n)[:, None]
    active = np.isfinite(dist[rows, nearest])
    # Lines in a fixed order (by column, unused ones last), so the arithmetic is too.
    nearest = np.take_along_axis(nearest, np.argsort(np.where(active, nearest, len(dist.T)), axis=1), axis=1)
    active = np.isfinite(dist[rows, nearest])
    nearest = np.where(active, nearest, 0)
    normal, offset = orca_lines(
        rel[rows, nearest],
        vel[:, None] - others_vel[nearest],
        np.repeat(vel[:, None], nearest.shape[1], axis=1),
        np.nan_to_num(radius_m[rows, nearest], nan=0.0),
        share[rows, nearest],
        tau_s=params.tau_s if tau_s is None else tau_s[rows, nearest],
        dt_s=dt_s,
    )
    w = np.ones(active.shape) if weight is None else weight[rows, nearest]
    if extra is not None:
        normal = np.concatenate([normal, extra.normal[:, None]], axis=1)
        offset = np.concatenate([offset, extra.offset[:, None]], axis=1)
        active = np.concatenate([active, (extra.weight > 0)[:, None]], axis=1)
        w = np.concatenate([w, extra.weight[:, None]], axis=1)
    if walls is not None:
        normal = np.concatenate([normal, walls.normal], axis=1)
        offset = np.concatenate([offset, walls.offset], axis=1)
        active = np.concatenate([active, walls.weight > 0], axis=1)
        w = np.concatenate([w, walls.weight], axis=1)
    return closest_permitted(v_pref, v_max, normal, offset, active, w)


def walk(
    pos: np.ndarray,
    vel: np.ndarray,
    v_pref: np.ndarray,
    v_max: np.ndarray,
    others_pos: np.ndarray,
    others_vel: np.ndarray,
    radius_m: np.ndarray,
    share: np.ndarray,
    *,
    me: np.ndarray,
    params: AvoidanceParams,
    dt_s: float,
    tau_s: np.ndarray | None = None,
    weight: np.ndarray | None = None,
    extra: Line | None = None,
    obstacles: ObstacleMap | None = None,
    obstacle_radius_m: float = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Positions and velocities ``(N, 2)`` after ``dt_s`` of ORCA in ``params.substeps`` steps.

    ORCA resolves a jam only at its own step: at the data's 0.4 s a dense crossing ends in deep
    overlaps, at 0.1 s in a few centimetres. ``me (N,)``: each pedestrian's column among the
    others (they move with the solution); every other agent keeps ``others_vel`` over the step.
    ``obstacles``: static pieces each pedestrian (a disc of ``obstacle_radius_m``) avoids alone
    (:func:`obstacle_lines`). Their lines are drawn once, where it starts: a static piece's line
    with a horizon no shorter than ``dt_s`` holds for the whole step whatever the substeps do, as
    their mean velocity lies in the same half-plane; neighbours, who move, are looked at each time.
    """
    h = dt_s / params.substeps
    p, v = pos.copy(), vel.copy()
    walls = obstacle_lines(obstacles, pos, vel, obstacle_radius_m, dt_s=dt_s) if obstacles else None
    for s in range(params.substeps):
        op = others_pos + (s * h) * others_vel
        ov = others_vel.copy()
        op[me], ov[me] = p, v
        v = avoid(
            p, v, v_pref, v_max, op, ov, radius_m, share, params=params, dt_s=h, tau_s=tau_s, weight=weight,
            extra=extra, walls=walls,
        )  # fmt: skip
        p = p + h * v
    return p, v


def give_way(
    pos: np.ndarray,
    v_pref: np.ndarray,
    robot_pos: np.ndarray,
    robot_vel: np.ndarray,
    clearance_m: np.ndarray,
    *,
    horizon_s: float = 5.0,
    first_gap_s: float = 1.0,
) -> np.ndarray:
    """Preferred velocities ``(N, 2)`` of walkers at ``pos (N, 2)`` who would cross the path of a
    robot moving at ``robot_vel (2,)`` from ``robot_pos (2,)`` together with it: they slow down to
    reach the crossing point only once the robot is ``clearance_m (N,)`` past it, so they pass behind.

    People crossing a robot's path tend to give way and pass behind it, even when they could pass
    first (Vassallo et al., Gait & Posture 2017); they do it by slowing rather than turning. A
    crossing is a meeting of the two straight paths at more than 30 degrees, ahead of both, reached
    by the robot within ``horizon_s``, where the two would be within ``clearance_m`` of the meeting
    point at overlapping times, or the walker would leave it less than ``first_gap_s`` before the
    robot arrives. Parallel and head-on meetings are left to the avoidance.
    """
    out = v_pref.copy()
    s_r = float(np.hypot(*robot_vel))
    speed = np.linalg.norm(v_pref, axis=1)
    if s_r < 0.2 or not len(pos):
        return out
    u_r = robot_vel / s_r
    d = v_pref / np.maximum(speed, EPS)[:, None]
    cross = _det(d, np.broadcast_to(u_r, d.shape))
    ok = (speed > 0.2) & (np.abs(cross) > 0.5)  # sin 30 degrees
    cross = np.where(ok, cross, 1.0)
    rel = robot_pos - pos  # p + a d = r + b u_r
    a = _det(rel, np.broadcast_to(u_r, d.shape)) / cross
    b = _det(rel, d) / cross
    c = clearance_m
    with np.errstate(divide="ignore", invalid="ignore"):
        robot_in, robot_out = (b - c) / s_r, (b + c) / s_r
        me_in, me_out = (a - c) / speed, (a + c) / speed
    # Passing first only with time to spare: otherwise they wait, as Vassallo et al. saw them do.
    conflict = ok & (a > 0) & (b > -c) & (robot_in < horizon_s) & (me_in < robot_out)
    conflict &= robot_in < me_out + first_gap_s
    slow = np.where(conflict, np.clip((a - c) * s_r / np.maximum(b + c, EPS), 0.0, speed), speed)
    return d * slow[:, None]
