"""``check_planner``: what every planner must do to run in an episode."""

from __future__ import annotations

import dataclasses
import math
from typing import NoReturn

import numpy as np

from simcrowd.core.errors import SimCrowdError
from simcrowd.core.interfaces import Planner
from simcrowd.core.obstacles import Obstacle, ObstacleMap
from simcrowd.core.timebase import DT_S, OBS_LEN, PRED_LEN
from simcrowd.core.types import Forecast, History, Observation, PlanResult, PlanStatus, read_only
from simcrowd.simulation.robots.diff_drive import DiffDriveParams, clip_command, unicycle_step

# The walled case: a wall across x = 0 with a 1.4 m doorway at y in [0.3, 1.7], off the straight
# line from the start to the goal, which the robot must drive through without touching it.
DOORWAY = (
    Obstacle("wall", points=((0.0, -4.0), (0.0, 0.3)), thickness_m=0.2),
    Obstacle("wall", points=((0.0, 1.7), (0.0, 4.0)), thickness_m=0.2),
)
DOORWAY_START, DOORWAY_GOAL = np.array([-3.0, -1.0, 0.0]), np.array([3.0, -1.0])
DOORWAY_LIMIT_S, DOORWAY_TOLERANCE_M = 30.0, 0.3


class PlannerConformanceError(SimCrowdError):
    """A planner breaks the Planner contract; the message says which rule."""


def _observation(m: int, seed: int, robot: DiffDriveParams, t: float = 0.0) -> Observation:
    """M pedestrians walking near the robot; the first appeared three steps ago (masked, zeros
    before, as the runner hands them out). Arrays are read-only, as in episodes."""
    rng = np.random.default_rng(seed)
    start = rng.uniform(-4, 4, (m, 1, 2))
    vel = rng.normal(0, 0.5, (m, 1, 2))
    pos = start + DT_S * vel * np.arange(OBS_LEN)[None, :, None]
    mask = np.ones((m, OBS_LEN), bool)
    if m:
        mask[0, :5] = False
    hist = History(read_only(np.where(mask[..., None], pos, 0.0)), mask)
    pose, twist, goal = (
        read_only(np.array([-5.0, 0.3, 0.1])),
        read_only(np.zeros(2)),
        read_only(np.array([5.0, 0.0])),
    )
    return Observation(t, pose, twist, goal, np.arange(m), hist, robot.radius_m, 0.3)


def _forecast(obs: Observation, horizon: int = PRED_LEN) -> Forecast:
    last = obs.history.positions[:, -1]
    vel = (last - obs.history.positions[:, -2]) / DT_S
    steps = np.arange(1, horizon + 1)[None, :, None] * DT_S
    mean = last[:, None] + vel[:, None] * steps
    cov = np.eye(2)[None, None] * (0.05 * steps[..., None]) ** 2
    return Forecast(mean, np.broadcast_to(cov, (*mean.shape, 2)).copy())


def _walled_drive(planner: Planner, robot: DiffDriveParams) -> str | None:
    """Drive ``planner`` through :data:`DOORWAY` in closed loop (the unicycle integrated at 10 ms
    steps, the command held over each control period, the twist measured as commanded): what went
    wrong in words, or None when the robot reached the goal without touching a wall."""
    walls = ObstacleMap(DOORWAY)
    dt = float(getattr(planner, "control_dt_s", 0.1))
    sub = max(1, math.ceil(dt / 0.01))
    pose, twist = DOORWAY_START.copy(), np.zeros(2)
    hist = History(read_only(np.zeros((0, OBS_LEN, 2))), np.zeros((0, OBS_LEN), bool))
    planner.reset(goal=DOORWAY_GOAL.copy(), rng=np.random.default_rng(0))
    empty = Forecast(np.zeros((0, PRED_LEN, 2)), np.zeros((0, PRED_LEN, 2, 2)))
    for k in range(round(DOORWAY_LIMIT_S / dt)):
        if float(np.hypot(*(pose[:2] - DOORWAY_GOAL))) <= DOORWAY_TOLERANCE_M:
            return None
        obs = Observation(k * dt, read_only(pose.copy()), read_only(twist.copy()),
                          read_only(DOORWAY_GOAL.copy()), np.arange(0), hist, robot.radius_m, 0.3,
                          walls)  # fmt: skip
        res = planner.plan(obs, empty if planner.uses_forecast else None)
        v, w = clip_command(robot, float(res.command[0]), float(res.command[1]))
        for _ in range(sub):
            pose = unicycle_step(pose[None], np.array([v]), np.array([w]), dt / sub)[0]
            gap = float(walls.distance(pose[None, :2])[0][0]) - robot.radius_m
            if gap < 0:
                return f"touched the wall at t = {k * dt:.1f} s, at ({pose[0]:.2f}, {pose[1]:.2f})"
        twist = np.array([v, w])
    return (f"did not get through the doorway to the goal within {DOORWAY_LIMIT_S:g} s (ended at "
            f"({pose[0]:.2f}, {pose[1]:.2f}))")  # fmt: skip


def check_planner(planner: Planner, robot: DiffDriveParams, *, walls: bool = False) -> None:
    """Raise :class:`PlannerConformanceError` unless ``planner`` keeps the Planner contract.

    The protocol's attributes (name, uses_forecast, n_samples, reset, plan); a PlanResult with a
    PlanStatus, a finite command within the robot's limits, a path of shape (N, 2), a non-negative
    solve time; no exception and no change to the observation; empty and crowded scenes, a
    pedestrian seen for three steps only, the same scenes beside a wall with a doorway; the same
    answers after a reset with the same seed. With ``walls``, also the walled case: from a start
    whose straight line to the goal runs into a wall, the robot must reach the goal through a
    doorway without touching the wall (a planner that sees obstacles; not the stand-still
    baseline, nor one that, like a plugin may, ignores them).
    """

    label = getattr(planner, "name", None)

    def fail(msg: str) -> NoReturn:
        raise PlannerConformanceError(f"{label if isinstance(label, str) else type(planner).__name__}: {msg}")

    # The attributes the runner reads (the Planner protocol), before anything calls them.
    if not isinstance(label, str) or not label.strip():
        fail(f"name must be a non-empty string, got {label!r}")
    for attr, ok, want in (
        ("uses_forecast", lambda v: isinstance(v, bool), "True or False"),
        ("n_samples", lambda v: isinstance(v, int) and not isinstance(v, bool) and 0 <= v <= 1000,
         "a whole number of forecast samples from 0 to 1000 (0 unless it reads Forecast.samples)"),
        ("reset", callable, "a method reset(*, goal, rng)"),
        ("plan", callable, "a method plan(observation, forecast)"),
    ):  # fmt: skip
        if not hasattr(planner, attr):
            fail(f"has no {attr} (the Planner protocol: {want})")
        if not ok(getattr(planner, attr)):
            fail(f"{attr} must be {want}, got {getattr(planner, attr)!r}")

    def run() -> list[PlanResult]:
        planner.reset(goal=np.array([5.0, 0.0]), rng=np.random.default_rng(0))
        out = []
        for k, m in enumerate((0, 1, 8, 8, 0, 8)):
            obs = _observation(m, k, robot, t=0.1 * k)
            if k >= 4:  # the same observations beside a wall with a doorway
                obs = dataclasses.replace(obs, obstacles=ObstacleMap(DOORWAY))
            try:
                out.append(planner.plan(obs, _forecast(obs) if planner.uses_forecast else None))
            except ValueError as e:
                if "read-only" in str(e):
                    fail("plan() changed its observation (the runner logs and checks it)")
                fail(f"plan() raised {e!r}; a failed solve must come back as a PlanStatus")
            except Exception as e:
                fail(f"plan() raised {e!r}; a failed solve must come back as a PlanStatus")
        return out

    first = run()
    for res in first:
        if not isinstance(res, PlanResult) or not isinstance(res.status, PlanStatus):
            fail(f"plan() must return a PlanResult with a PlanStatus, got {type(res).__name__}")
        try:
            cmd = np.asarray(res.command, dtype=np.float64)
            path = np.asarray(res.path, dtype=np.float64)
            solve = float(res.solve_time_s)
        except (TypeError, ValueError):
            fail(f"command, path and solve_time_s must be numbers, got {res.command!r}, {res.solve_time_s!r}")
        if cmd.shape != (2,) or not np.isfinite(cmd).all():
            fail(f"command must be two finite numbers (v, w), got {res.command!r}")
        if abs(cmd[0]) > robot.max_speed_m_s + 1e-9 or abs(cmd[1]) > robot.max_turn_rate_rad_s + 1e-9:
            fail(f"command {cmd.tolist()} is beyond the robot's limits")
        if path.ndim != 2 or path.shape[1] != 2 or not np.isfinite(path).all():
            fail(f"path must be finite (N, 2), got shape {path.shape}")
        if not solve >= 0:
            fail(f"solve_time_s must be non-negative, got {res.solve_time_s}")
    second = run()
    for a, b in zip(first, second, strict=True):
        same = (
            a.status == b.status and np.array_equal(a.command, b.command) and np.array_equal(a.path, b.path)
        )
        if not same:
            fail("the same observations after reset with the same seed gave different plans")
    if walls:
        try:
            wrong = _walled_drive(planner, robot)
        except Exception as e:
            fail(f"walled case: plan() raised {e!r}; a failed solve must come back as a PlanStatus")
        if wrong is not None:
            fail(f"walled case: the robot {wrong}")
