"""Baseline planners: stand-still (the robot does nothing), go-to-goal (ignores people) and
stop-and-wait (brakes when someone is near the path ahead); the helpers every baseline shares, and
:class:`VelocityFollower`, the frame of the planners that choose a holonomic velocity (ORCA,
social force)."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from simcrowd.core.errors import ConfigError
from simcrowd.core.obstacles import EMPTY, ObstacleMap
from simcrowd.core.options import check_fields, non_negative, number, positive
from simcrowd.core.timebase import interp_uniform
from simcrowd.core.types import Forecast, Observation, PlanResult, PlanStatus
from simcrowd.simulation.planners.route import WAYPOINT_REACHED_M, next_waypoint, route_corners
from simcrowd.simulation.robots.diff_drive import DiffDriveParams, clip_command, wrap_angle

PATH_DT_S = 0.2  # step of the drawn path


def path_steps(horizon_s: float) -> int:
    """Steps of ``PATH_DT_S`` in a drawn path ``horizon_s`` long (at least one)."""
    return max(1, round(horizon_s / PATH_DT_S))


@dataclass
class StandStill:
    """Command zero (v = 0, w = 0) throughout: the baseline of "the robot does nothing".

    It uses no forecast; the reported path is the present position repeated over ``horizon_s``.
    The robot then moves only if something pushes it; pedestrians take no part in MuJoCo contacts,
    and tests/test_stand_still.py checks over every shipped scenario that it stays put.
    """

    robot: DiffDriveParams
    control_dt_s: float
    horizon_s: float = positive(4.0, hi=60.0, unit="s")
    name: str = "stand-still"

    def __post_init__(self) -> None:
        check_fields(self, self.name)
        require(self.control_dt_s > 0, self.name, "control_dt_s", "a positive period", self.control_dt_s)

    @property
    def uses_forecast(self) -> bool:
        return False

    @property
    def n_samples(self) -> int:  # reads no forecast samples (the Planner protocol)
        return 0

    def reset(self, *, goal: np.ndarray, rng: np.random.Generator) -> None:
        pass

    def plan(self, observation: Observation, forecast: Forecast | None) -> PlanResult:
        t0 = time.perf_counter()
        steps = path_steps(self.horizon_s)
        path = np.repeat(np.asarray(observation.pose, dtype=np.float64)[None, :2], steps, axis=0)
        return PlanResult(PlanStatus.SOLVED, np.zeros(2), path, time.perf_counter() - t0)


@dataclass
class GoToGoal:
    """Turn toward the goal and drive at the speed limit, slowing to stop on it.

    ``heading_gain`` (1/s) turns the heading error into a turn rate; forward speed falls with the
    cosine of the heading error (no driving away from the goal) and with the distance left, so the
    robot can stop within ``max_accel`` of the goal. ``horizon_s`` only shapes the reported path.
    With obstacles it heads for the next waypoint of the route around them
    (:mod:`~simcrowd.simulation.planners.route`), the speed following the route's length left: it
    ignores people, not walls.
    """

    robot: DiffDriveParams
    control_dt_s: float
    heading_gain: float = positive(2.0, hi=100.0, unit="1/s")
    horizon_s: float = positive(4.0, hi=60.0, unit="s")
    name: str = "go-to-goal"
    goal: np.ndarray = field(default_factory=lambda: np.zeros(2), init=False)
    obstacles: ObstacleMap = field(default=EMPTY, init=False, repr=False)  # the last observation's

    def __post_init__(self) -> None:
        check_fields(self, self.name)  # a subclass's own options too
        require(self.control_dt_s > 0, self.name, "control_dt_s", "a positive period", self.control_dt_s)

    @property
    def uses_forecast(self) -> bool:
        return False

    @property
    def n_samples(self) -> int:  # reads no forecast samples (the Planner protocol)
        return 0

    def reset(self, *, goal: np.ndarray, rng: np.random.Generator) -> None:
        self.goal = np.asarray(goal, dtype=np.float64)

    def command(self, pose: np.ndarray | tuple[float, float, float]) -> tuple[float, float]:
        """The (v, w) that heads for the goal (or the route's next waypoint) from ``pose (3,)``,
        within the robot's limits."""
        if self.obstacles:
            target, dist = next_waypoint(self.obstacles, self.robot.radius_m, np.asarray(pose[:2]), self.goal)
        else:
            target = self.goal
            dist = math.hypot(float(self.goal[0]) - float(pose[0]), float(self.goal[1]) - float(pose[1]))
        return self._steer(pose, target, dist)

    def _steer(
        self, pose: np.ndarray | tuple[float, float, float], target: np.ndarray, dist: float
    ) -> tuple[float, float]:
        """The (v, w) that turns toward ``target`` at the speed of ``dist`` left to the goal."""
        dx, dy = float(target[0]) - float(pose[0]), float(target[1]) - float(pose[1])
        err = wrap_angle(math.atan2(dy, dx) - float(pose[2]))
        v = goal_speed(self.robot, dist) * max(math.cos(err), 0.0)
        return clip_command(self.robot, v, self.heading_gain * err)

    def rollout(
        self, pose: np.ndarray, command: tuple[float, float], horizon_s: float | None = None
    ) -> np.ndarray:
        """Positions ``(N, 2)`` the robot would follow re-planning this way, at ``PATH_DT_S`` steps,
        over ``horizon_s`` (default the planner's own).

        Plain floats and Euler steps: this runs at every control step and only shapes the drawn path.
        With obstacles it follows the route's corners as found from ``pose`` (one roadmap query, not
        one a step), each left once within ``WAYPOINT_REACHED_M``.
        """
        steps = path_steps(self.horizon_s if horizon_s is None else horizon_s)
        path = np.empty((steps, 2))
        x, y, th = (float(c) for c in pose)
        v, w = command
        corners = None
        if self.obstacles:
            corners = route_corners(self.obstacles, self.robot.radius_m, pose, self.goal)
        for k in range(steps):
            x, y, th = x + v * math.cos(th) * PATH_DT_S, y + v * math.sin(th) * PATH_DT_S, th + w * PATH_DT_S
            path[k] = x, y
            if corners is None:
                v, w = self.command((x, y, th))
                continue
            while len(corners) > 1 and math.hypot(corners[0, 0] - x, corners[0, 1] - y) < WAYPOINT_REACHED_M:
                corners = corners[1:]
            rest = float(np.linalg.norm(np.diff(corners, axis=0), axis=1).sum())
            to_first = math.hypot(corners[0, 0] - x, corners[0, 1] - y)
            v, w = self._steer((x, y, th), corners[0], to_first + rest)
        return path

    def plan(self, observation: Observation, forecast: Forecast | None) -> PlanResult:
        t0 = time.perf_counter()
        self.obstacles = observation.obstacles
        cmd = self.command(observation.pose)
        path = self.rollout(observation.pose, cmd)
        return PlanResult(PlanStatus.SOLVED, np.array(cmd), path, time.perf_counter() - t0)


@dataclass
class StopAndWait(GoToGoal):
    """Go-to-goal that brakes while a pedestrian is within ``stop_distance_m`` (surface to
    surface) of the path it would drive over the next ``lookahead_s``, ahead of it — checked
    against where the forecast puts each pedestrian at the same time (or the present position
    without a forecast). While waiting it may still turn in place toward the goal."""

    stop_distance_m: float = non_negative(0.5, hi=20.0, unit="m")
    lookahead_s: float = positive(2.0, hi=60.0, unit="s")
    name: str = "stop-and-wait"

    @property
    def uses_forecast(self) -> bool:
        return True

    def blocked(self, observation: Observation, forecast: Forecast | None, path: np.ndarray) -> bool:
        """Whether someone ahead of the robot (along its heading) comes within ``stop_distance_m`` of
        ``path`` (from the next step on, over ``lookahead_s``) at the same time."""
        if observation.history.n_peds == 0:
            return False
        n = max(1, min(len(path), round(self.lookahead_s / PATH_DT_S)))
        t = PATH_DT_S * np.arange(1, n + 1)
        now = observation.history.positions[:, -1]  # (M, 2)
        if forecast is None:
            peds = np.repeat(now[:, None], n, axis=1)
        else:  # the forecast at the path's times, from the present position at t = 0
            fm = np.concatenate([now[:, None], forecast.mean], axis=1)  # (M, H + 1, 2) from t = 0
            peds = interp_uniform(fm, t / forecast.dt_s, axis=1)
        # The way ahead only: someone behind the robot (whom stopping would have walk into it), or
        # beside and walking away, is no reason to stop.
        r = observation.robot_radius_m + observation.ped_radius_m
        th = float(observation.pose[2])
        ahead = (peds - observation.pose[:2]) @ np.array([math.cos(th), math.sin(th)]) >= 0.0
        gap = np.linalg.norm(peds - path[None, :n], axis=-1) - r
        return bool(((gap < self.stop_distance_m) & ahead).any())

    def plan(self, observation: Observation, forecast: Forecast | None) -> PlanResult:
        t0 = time.perf_counter()
        self.obstacles = observation.obstacles
        v, w = self.command(observation.pose)
        path = self.rollout(observation.pose, (v, w), max(self.horizon_s, self.lookahead_s))
        blocked = self.blocked(observation, forecast, path)
        path = path[: path_steps(self.horizon_s)]  # the reported path: horizon_s long
        if blocked:
            cmd = np.array([0.0, w])
            path = np.repeat(observation.pose[None, :2], len(path), axis=0)
            return PlanResult(PlanStatus.SOLVED, cmd, path, time.perf_counter() - t0, info={"waiting": 1.0})
        return PlanResult(
            PlanStatus.SOLVED, np.array([v, w]), path, time.perf_counter() - t0, info={"waiting": 0.0}
        )


def goal_speed(robot: DiffDriveParams, dist_m: float) -> float:
    """The preferred speed ``dist_m`` from the goal: the speed limit, or slower where braking at
    ``max_accel`` must stop the robot on it (within 5 cm)."""
    return min(robot.max_speed_m_s, math.sqrt(2 * robot.max_accel_m_s2 * max(dist_m - 0.05, 0.0)))


def preferred_velocity(
    robot: DiffDriveParams, pos: np.ndarray, goal: np.ndarray, obstacles: ObstacleMap = EMPTY
) -> np.ndarray:
    """``(2,)`` toward the goal at :func:`goal_speed` (0 on it); with ``obstacles``, toward the
    route's next waypoint at the speed of the route's length left."""
    target, dist = next_waypoint(obstacles, robot.radius_m, pos, goal)
    to_target = target - pos
    length = float(np.hypot(*to_target))
    return to_target / length * goal_speed(robot, dist) if length > 1e-9 else np.zeros(2)


def follow_velocity(
    robot: DiffDriveParams, pose: np.ndarray, velocity: np.ndarray, heading_gain: float, v_min_m_s: float
) -> tuple[float, float]:
    """The differential-drive ``(v, w)`` that follows a holonomic ``velocity (2,)``: turn toward it
    (``heading_gain``, 1/s), forward speed its projection on the heading, at least ``v_min_m_s``
    (0: no reversing, turn in place; negative: back along it, turning the tail toward it)."""
    speed = float(np.hypot(*velocity))
    if speed < 1e-9:
        return 0.0, 0.0
    err = wrap_angle(math.atan2(velocity[1], velocity[0]) - float(pose[2]))
    proj = speed * math.cos(err)  # the velocity along the heading
    if proj < 0 and v_min_m_s < 0:
        err = wrap_angle(err + math.pi)
    v = min(max(proj, v_min_m_s), robot.max_speed_m_s)
    w = max(-robot.max_turn_rate_rad_s, min(robot.max_turn_rate_rad_s, heading_gain * err))
    return clip_command(robot, v, w)


@dataclass
class VelocityFollower:
    """A planner that chooses a holonomic velocity each control step (:meth:`velocity`) and drives it
    as a differential drive (:func:`follow_velocity`): ORCA and social force.

    ``safety_m`` is added to the combined radius; ``heading_gain`` (1/s) turns the heading error
    into a turn rate; ``v_min_m_s`` the slowest forward speed (negative: reversing along the
    heading allowed); ``horizon_s`` only shapes the reported path (the command held). Its
    ``info`` holds the velocity as ``{name}_vx`` and ``{name}_vy`` (``INFO_PREFIX``).
    """

    robot: DiffDriveParams
    control_dt_s: float
    safety_m: float = non_negative(0.05, hi=5.0, unit="m")
    heading_gain: float = positive(3.0, hi=100.0, unit="1/s")
    v_min_m_s: float = number(0.0, hi=0.0, what="a speed", unit="m/s (negative: reversing allowed)")
    horizon_s: float = positive(4.0, hi=60.0, unit="s")
    name: str = "velocity-follower"
    goal: np.ndarray = field(default_factory=lambda: np.zeros(2), init=False)
    INFO_PREFIX = "velocity"

    def __post_init__(self) -> None:
        check_fields(self, self.name)  # a subclass's own options too
        require(self.control_dt_s > 0, self.name, "control_dt_s", "a positive period", self.control_dt_s)
        v_top = self.robot.max_speed_m_s
        require(-v_top <= self.v_min_m_s <= 0, self.name, "v_min_m_s", f"a speed in [-{v_top:g}, 0] m/s",
                self.v_min_m_s)  # fmt: skip

    @property
    def uses_forecast(self) -> bool:
        return False

    @property
    def n_samples(self) -> int:  # reads no forecast samples (the Planner protocol)
        return 0

    def reset(self, *, goal: np.ndarray, rng: np.random.Generator) -> None:
        self.goal = np.asarray(goal, dtype=np.float64)

    def velocity(self, observation: Observation) -> np.ndarray:
        """The velocity ``(2,)`` in the world frame to drive this step."""
        raise NotImplementedError

    def command(self, pose: np.ndarray, velocity: np.ndarray) -> tuple[float, float]:
        """The differential-drive ``(v, w)`` that follows the holonomic ``velocity (2,)``."""
        return follow_velocity(self.robot, pose, velocity, self.heading_gain, self.v_min_m_s)

    def plan(self, observation: Observation, forecast: Forecast | None) -> PlanResult:
        t0 = time.perf_counter()
        vel = self.velocity(observation)
        v, w = self.command(observation.pose, vel)
        steps = path_steps(self.horizon_s)
        path = arc_positions(np.asarray(observation.pose), np.array([v]), np.array([w]),
                             PATH_DT_S * np.arange(1, steps + 1))[0]  # fmt: skip
        info = {f"{self.INFO_PREFIX}_vx": float(vel[0]), f"{self.INFO_PREFIX}_vy": float(vel[1])}
        return PlanResult(PlanStatus.SOLVED, np.array([v, w]), path, time.perf_counter() - t0, info=info)


def arc_positions(pose: np.ndarray, v: np.ndarray, w: np.ndarray, t_s: np.ndarray) -> np.ndarray:
    """Positions ``(S, K, 2)`` after driving each of ``v, w (S,)`` (held) for ``t_s (K,)`` seconds
    from ``pose (3,)``: exact arcs (the chord written with sinc, so ``w = 0`` is the straight line)."""
    half = 0.5 * np.asarray(w, dtype=np.float64)[:, None] * t_s[None]
    chord = np.asarray(v, dtype=np.float64)[:, None] * t_s[None] * np.sinc(half / np.pi)
    heading = float(pose[2]) + half
    return np.stack([pose[0] + chord * np.cos(heading), pose[1] + chord * np.sin(heading)], axis=-1)


def pedestrians_at(observation: Observation, forecast: Forecast | None, t_s: np.ndarray) -> np.ndarray:
    """Where the observed pedestrians will be at ``t_s (K,)`` seconds from now, ``(M, K, 2)``: the
    forecast's means interpolated from the present (held after its last step), or without a
    forecast, constant velocity from the last two observed steps (standing where there is one)."""
    hist = observation.history
    now = hist.positions[:, -1]
    if forecast is not None:
        fm = np.concatenate([now[:, None], forecast.mean], axis=1)  # (M, H + 1, 2) from t = 0
        return interp_uniform(fm, t_s / forecast.dt_s, axis=1)
    return now[:, None] + observed_velocity(observation)[:, None] * t_s[None, :, None]


def own_velocity(observation: Observation) -> np.ndarray:
    """``(2,)`` the robot's velocity in the world frame: its forward speed along its heading."""
    pose = observation.pose
    return float(observation.twist[0]) * np.array([math.cos(pose[2]), math.sin(pose[2])])


def observed_velocity(observation: Observation) -> np.ndarray:
    """``(M, 2)`` each pedestrian's velocity over its last observed step (0 when seen once)."""
    hist = observation.history
    if hist.positions.shape[1] < 2:
        return np.zeros((hist.n_peds, 2))
    step = hist.positions[:, -1] - hist.positions[:, -2]
    both = np.logical_and(hist.mask[:, -1], hist.mask[:, -2])
    return np.where(both[:, None], step / hist.dt_s, 0.0)


def require(ok: bool, planner: str, key: str, expected: str, found: object) -> None:
    """Refuse an option that cannot work, in one line: ``planner: key: expected ..., found ...``."""
    if not ok:
        raise ConfigError(f"{planner}: {key}: expected {expected}, found {found!r}")
