"""Synthetic pedestrians: circle, corridor and crossing-group spawns with straight histories."""

from __future__ import annotations

import numpy as np

from simcrowd.core.errors import ScenarioError
from simcrowd.core.timebase import DT_S, OBS_LEN
from simcrowd.simulation.crowd.people import SPEED_RANGE_M_S, draw_walking_speeds
from simcrowd.simulation.crowd.state import ENTRY_CLEARANCE_M, PRE
from simcrowd.simulation.scenario import Scenario, SpawnSpec

GROUP_SPACING_M = 0.8  # centre to centre within a crossing group


def _straight_history(start: np.ndarray, goal: np.ndarray, speed: np.ndarray) -> np.ndarray:
    """``(OBS_LEN, n, 2)``: walking straight toward ``goal`` and arriving at ``start`` now."""
    d = goal - start
    u = d / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-9)
    back = np.arange(-PRE, 1)[:, None, None] * DT_S
    return start[None] + back * speed[None, :, None] * u[None]


def spawn_pedestrians(
    spec: SpawnSpec,
    *,
    robot_start: np.ndarray,
    robot_goal: np.ndarray,
    clearance_m: float,
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Synthetic starts ``(n, 2)``, goals ``(n, 2)``, speeds ``(n,)`` and entry ticks ``(n,)``.

    Starts keep ``clearance_m`` (centre to centre) from the robot's start, so no episode begins in
    contact; the draw is retried with new randomness until they do.
    """
    c = np.asarray(spec.center)
    n = spec.count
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
            goal = c + np.stack([sign * half_l, y + spec.jitter_m * rng.standard_normal(n)], 1)
        else:  # groups crossing the robot's path at right angles
            path = robot_goal - robot_start
            length = float(np.linalg.norm(path))
            along, normal = path / length, np.array([-path[1], path[0]]) / length
            g = np.arange(n) % spec.n_groups
            speed = speed[g]  # a group walks at one pace
            frac = (g + 1) / (spec.n_groups + 1)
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
    """Arrays ``pos, visible, known, goal, speed`` for spawned pedestrians over ``n_ticks`` ticks."""
    start, goal, speed, enter = spawn_pedestrians(
        spec,
        robot_start=np.asarray(scenario.robot.start),
        robot_goal=np.asarray(scenario.robot.goal),
        clearance_m=clearance_m,
        rng=rng,
    )
    n = len(start)
    pos = np.full((PRE + n_ticks, n, 2), np.nan)
    visible = np.zeros((PRE + n_ticks, n), bool)
    known = np.zeros_like(visible)
    hist = _straight_history(start, goal, speed)  # (OBS_LEN, n, 2)
    for j in range(n):
        e = int(min(enter[j], n_ticks - 1))
        pos[e : e + OBS_LEN, j] = hist[:, j]
        known[e : e + OBS_LEN, j] = True
        # Present from the start: its history before tick 0 was seen, as a recording's would be.
        # A later entry's history lies inside the episode, before it is in the world: not seen.
        visible[e if e == 0 else e + PRE : e + OBS_LEN, j] = True
    return pos, visible, known, goal, speed
