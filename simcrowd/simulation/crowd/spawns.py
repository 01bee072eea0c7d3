"""Synthetic pedestrians: circle, corridor, crossing-group and route spawns with straight histories."""

from __future__ import annotations

import numpy as np

from simcrowd.core.errors import ScenarioError
from simcrowd.core.obstacles import EMPTY, ObstacleMap
from simcrowd.core.roadmap import Roadmap, roadmap_of
from simcrowd.core.timebase import DT_S, OBS_LEN
from simcrowd.simulation.crowd.people import SPEED_RANGE_M_S, draw_walking_speeds
from simcrowd.simulation.crowd.state import ENTRY_CLEARANCE_M, PRE
from simcrowd.simulation.scenario import Scenario, SpawnSpec, route_counts

GROUP_SPACING_M = 0.8  # centre to centre within a crossing group


def _unit(d: np.ndarray) -> np.ndarray:
    return d / np.maximum(np.linalg.norm(d, axis=-1, keepdims=True), 1e-9)


def route_ends(
    spec: SpawnSpec, roadmap: Roadmap | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Each route's start ``(R, 2)`` and goal ``(R, 2)`` and the unit directions ``(R, 2)`` its
    spread lies across there: across the route's first and last legs, which past obstacles
    (``roadmap``) are not the straight line between its ends (around a corner, that one points
    into the wall)."""
    a = np.array([r.start for r in spec.routes], dtype=float).reshape(-1, 2)
    b = np.array([r.goal for r in spec.routes], dtype=float).reshape(-1, 2)
    first, last = b, a
    if roadmap is not None:
        first, last = roadmap.next_waypoints(a, b)[0], roadmap.next_waypoints(b, a)[0]
    ua, ub = _unit(first - a), _unit(b - last)
    return a, b, np.stack([-ua[:, 1], ua[:, 0]], 1), np.stack([-ub[:, 1], ub[:, 0]], 1)


def route_of_pedestrian(spec: SpawnSpec) -> np.ndarray:
    """``(count,)`` the route index of each pedestrian of a routes spawn, in spawn order."""
    return np.repeat(np.arange(len(spec.routes)), route_counts(spec))


def _straight_history(start: np.ndarray, goal: np.ndarray, speed: np.ndarray) -> np.ndarray:
    """``(OBS_LEN, n, 2)``: walking straight toward ``goal`` and arriving at ``start`` now."""
    u = _unit(goal - start)
    back = np.arange(-PRE, 1)[:, None, None] * DT_S
    return start[None] + back * speed[None, :, None] * u[None]


def _kept_off(hist: np.ndarray, obstacles: ObstacleMap, radius_m: float) -> np.ndarray:
    """``hist (T, n, 2)`` with each walked-in line stopped where, traced back from the present, it
    would first reach into an obstacle: the pedestrian stood at the last clear point before that (a
    start beside a wall has no way in through it)."""
    clear = obstacles.distance(hist)[0] >= radius_m  # (T, n)
    t = np.arange(len(hist))[:, None]
    blocked_upto = np.where(~clear, t, -1).max(axis=0)  # the latest step inside, -1: none
    first_clear = np.minimum(blocked_upto + 1, len(hist) - 1)
    held = hist[first_clear, np.arange(hist.shape[1])]  # (n, 2)
    return np.where((t <= blocked_upto[None])[..., None], held[None], hist)


def spawn_pedestrians(
    spec: SpawnSpec,
    *,
    robot_start: np.ndarray,
    robot_goal: np.ndarray,
    clearance_m: float,
    rng: np.random.Generator,
    roadmap: Roadmap | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Synthetic starts ``(n, 2)``, goals ``(n, 2)``, speeds ``(n,)`` and entry ticks ``(n,)``.

    Starts keep ``clearance_m`` (centre to centre) from the robot's start, so no episode begins in
    contact; the draw is retried with new randomness until they do. ``roadmap``: the routes past
    the scene's obstacles, which set the directions a route's spread lies across.
    """
    c = np.asarray(spec.center)
    n = spec.count
    if spec.kind == "routes":
        route = route_of_pedestrian(spec)
        ra, rb, na, nb = route_ends(spec, roadmap)
        half = np.array([r.spread_m / 2 for r in spec.routes])[route]
    for _ in range(200):
        if spec.speed_m_s is None:  # the recorded distribution (simcrowd.simulation.crowd.people)
            speed = draw_walking_speeds(n, rng)
        else:
            speed = np.clip(spec.speed_m_s + spec.speed_std_m_s * rng.standard_normal(n), *SPEED_RANGE_M_S)
        enter = np.floor(rng.uniform(0, spec.enter_over_s, n) / DT_S).astype(np.int64)
        if spec.kind == "circle":
            ang = rng.uniform(0, 2 * np.pi) + 2 * np.pi * np.arange(n) / n
            ring = np.stack([np.cos(ang), np.sin(ang)], 1) * spec.radius_m
            start = c + ring + spec.jitter_m * rng.standard_normal((n, 2))
            goal = c - ring + spec.jitter_m * rng.standard_normal((n, 2))
        elif spec.kind == "corridor":
            half_l, half_w = spec.length_m / 2, max(spec.width_m / 2 - 0.3, 0.0)
            sign = np.where(np.arange(n) % 2 == 0, 1.0, -1.0)
            y = rng.uniform(-half_w, half_w, n)
            # Entering over time: from the entrance; otherwise spread along the corridor already.
            x0 = np.where(enter > 0, -sign * half_l, rng.uniform(-half_l, half_l * 0.6, n) * sign)
            start = c + np.stack([x0, y], 1)
            # The jitter aims people across the corridor, never into its walls.
            y_goal = np.clip(y + spec.jitter_m * rng.standard_normal(n), -half_w, half_w)
            goal = c + np.stack([sign * half_l, y_goal], 1)
        elif spec.kind == "routes":  # each enters at its route's start, wherever it is by then
            start = ra[route] + rng.uniform(-1.0, 1.0, n)[:, None] * half[:, None] * na[route]
            goal = rb[route] + rng.uniform(-1.0, 1.0, n)[:, None] * half[:, None] * nb[route]
        else:  # groups crossing the robot's path at right angles
            path = robot_goal - robot_start
            length = float(np.linalg.norm(path))
            along, normal = path / length, np.array([-path[1], path[0]]) / length
            g = np.arange(n) % spec.n_groups
            speed = speed[g]  # a group walks at one pace
            # Meeting groups share a line two by two, one from each side.
            line, lines = (g // 2, (spec.n_groups + 1) // 2) if spec.meet else (g, spec.n_groups)
            frac = (line + 1) / (lines + 1)
            side = np.where(g % 2 == 0, 1.0, -1.0)
            member = np.arange(n) // spec.n_groups
            # Members alternate ahead of and behind the group's centre line, a shoulder apart.
            slot = np.ceil(member / 2) * np.where(member % 2 == 0, 1.0, -1.0)
            offset = GROUP_SPACING_M * slot[:, None] * along[None]
            cross = robot_start + frac[:, None] * path
            start = cross + side[:, None] * spec.radius_m * normal + offset
            start += spec.jitter_m * 0.3 * rng.standard_normal((n, 2))
            goal = cross - side[:, None] * spec.radius_m * normal + offset
        # Later entries must not appear from nowhere beside the robot: they keep ENTRY_CLEARANCE_M.
        gap = np.linalg.norm(start - robot_start, axis=1)
        if (gap >= np.where(enter == 0, clearance_m, max(clearance_m, ENTRY_CLEARANCE_M))).all():
            return start, goal, speed, enter
    raise ScenarioError(
        f"could not place {n} pedestrians ({spec.kind}) clear of the robot's start by {clearance_m:.2f} m "
        "(change pedestrians.spawn.count, radius_m or center, or robot.start)"
    )


def synthetic_crowd(
    spec: SpawnSpec, *, scenario: Scenario, clearance_m: float, rng: np.random.Generator, n_ticks: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Arrays ``pos, visible, known, goal, speed`` for spawned pedestrians over ``n_ticks`` ticks.

    Past obstacles, each history comes straight toward the pedestrian's first waypoint around them
    rather than its goal, which may lie behind a wall."""
    obstacles: ObstacleMap = scenario.obstacle_map if scenario.obstacles else EMPTY
    bounds = None if scenario.bounds is None else np.array(scenario.bounds, dtype=float)
    roadmap = roadmap_of(obstacles, scenario.crowd.radius_m, bounds) if obstacles else None
    start, goal, speed, enter = spawn_pedestrians(
        spec,
        robot_start=np.asarray(scenario.robot.start),
        robot_goal=np.asarray(scenario.robot.goal),
        clearance_m=clearance_m,
        rng=rng,
        roadmap=roadmap,
    )
    n = len(start)
    pos = np.full((PRE + n_ticks, n, 2), np.nan)
    visible = np.zeros((PRE + n_ticks, n), bool)
    known = np.zeros_like(visible)
    toward = goal if roadmap is None else roadmap.next_waypoints(start, goal)[0]
    hist = _straight_history(start, toward, speed)  # (OBS_LEN, n, 2)
    if obstacles:
        hist = _kept_off(hist, obstacles, scenario.crowd.radius_m)
    for j in range(n):
        e = int(min(enter[j], n_ticks - 1))
        pos[e : e + OBS_LEN, j] = hist[:, j]
        known[e : e + OBS_LEN, j] = True
        # Present from the start: its history before tick 0 was seen, as a recording's would be.
        # A later entry's history lies inside the episode, before it is in the world: not seen.
        visible[e if e == 0 else e + PRE : e + OBS_LEN, j] = True
    return pos, visible, known, goal, speed
