"""The dynamic window approach (Fox, Burgard & Thrun 1997), ROS navigation's default local planner.

Each control step samples ``(v, w)`` on a grid over the dynamic window, the speeds reachable within
one control period under the acceleration limits (and within the wheel-speed limit), rolls each out
as an arc held for ``sim_time_s``, and scores it against where the pedestrians will be at the same
instants (by default each keeps its last observed velocity; with ``forecast``, the predictor's
means). A sample that comes within ``safety_m`` (surface to surface) of a pedestrian during its
rollout is inadmissible (held at a low speed, a sample travels less: Fox's "can stop before the
obstacle" within the rollout). Among the admissible ones the planner maximises

    heading_weight  * (1 - |heading error to the goal at the rollout's end| / pi)
  + progress_weight * (distance to the goal gained) / (v_max * sim_time_s)
  + clearance_weight * min(clearance, clearance_cap_m) / clearance_cap_m
  + velocity_weight * v / v_max

(ROS's ``path_distance_bias`` / ``goal_distance_bias`` / ``occdist_scale`` in Fox's form). When
no sample is admissible it takes the one whose clearance over the rollout is largest
(``info["admissible"] = 0``). Everything is one numpy array over samples x steps x pedestrians.

Static obstacles count as pedestrians do: a rollout's clearance is the smaller of its gap to the
pedestrians and its gap to the obstacles (the robot's centre to the nearest surface, less its
radius), so a sample that comes within ``safety_m`` of a wall is inadmissible, and the heading and
progress terms aim at the route's next waypoint (:mod:`~simcrowd.simulation.planners.route`)
instead of the goal.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from simcrowd.core.options import check_fields, flag, integer, non_negative, number, positive
from simcrowd.core.types import Forecast, Observation, PlanResult, PlanStatus
from simcrowd.simulation.planners.baselines import (
    PATH_DT_S,
    arc_positions,
    path_steps,
    pedestrians_at,
    require,
)
from simcrowd.simulation.planners.route import next_waypoint
from simcrowd.simulation.robots.diff_drive import DiffDriveParams, wrap_angle

NEAR_GOAL_M = 0.3  # within this of the goal the heading term is off: any heading does there


@dataclass
class DWA:
    """The dynamic window approach (see the module docstring).

    ``v_samples`` x ``w_samples`` the grid over the window; ``sim_time_s`` / ``sim_dt_s`` the rollout;
    ``v_min_m_s`` the slowest forward speed (ROS's ``min_vel_x``, 0: no reversing); the weights
    and ``clearance_cap_m`` as in the module docstring; ``safety_m`` the clearance below which a
    sample is inadmissible. ``forecast``: ask the runner's predictor where the pedestrians will be
    (False, the default, as ROS's DWA, which has no predictor: each pedestrian keeps the velocity of
    its last observed step).
    """

    robot: DiffDriveParams
    control_dt_s: float
    v_samples: int = integer(11, lo=2, hi=200, unit="samples")
    w_samples: int = integer(21, lo=2, hi=200, unit="samples")
    sim_time_s: float = positive(2.0, hi=30.0, unit="s")
    sim_dt_s: float = positive(0.1, hi=1.0, unit="s")
    v_min_m_s: float = number(0.0, hi=0.0, what="a speed", unit="m/s (negative: reversing allowed)")
    heading_weight: float = non_negative(0.4)
    progress_weight: float = non_negative(1.0)
    clearance_weight: float = non_negative(0.4)
    velocity_weight: float = non_negative(0.1)
    clearance_cap_m: float = positive(1.0)
    safety_m: float = non_negative(0.05, hi=5.0, unit="m")
    forecast: bool = flag(False)
    name: str = "dwa"
    goal: np.ndarray = field(default_factory=lambda: np.zeros(2), init=False)

    def __post_init__(self) -> None:
        check_fields(self, self.name)
        require(self.control_dt_s > 0, self.name, "control_dt_s", "a positive period", self.control_dt_s)
        fine = self.sim_time_s / 1000  # the rollout's arrays grow with sim_time_s / sim_dt_s
        require(self.sim_dt_s >= fine, self.name, "sim_dt_s", f"at least sim_time_s / 1000 ({fine:g} s)",
                self.sim_dt_s)  # fmt: skip
        v_top = self.robot.max_speed_m_s
        require(-v_top <= self.v_min_m_s <= 0, self.name, "v_min_m_s", f"a speed in [-{v_top:g}, 0] m/s",
                self.v_min_m_s)  # fmt: skip
        self._t = self.sim_dt_s * np.arange(1, max(1, round(self.sim_time_s / self.sim_dt_s)) + 1)

    @property
    def uses_forecast(self) -> bool:
        return self.forecast

    @property
    def n_samples(self) -> int:  # reads no forecast samples (the Planner protocol)
        return 0

    def reset(self, *, goal: np.ndarray, rng: np.random.Generator) -> None:
        self.goal = np.asarray(goal, dtype=np.float64)

    def window(self, twist: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The sampled ``v, w (S,)``: the grid over the speeds reachable in one control period,
        those past the wheel-speed limit left out (the grid always holds the present speeds)."""
        r, dt = self.robot, self.control_dt_s
        v0 = min(max(float(twist[0]), self.v_min_m_s), r.max_speed_m_s)
        w0 = min(max(float(twist[1]), -r.max_turn_rate_rad_s), r.max_turn_rate_rad_s)
        vs = np.linspace(
            max(v0 - r.max_accel_m_s2 * dt, self.v_min_m_s), min(v0 + r.max_accel_m_s2 * dt, r.max_speed_m_s),
            self.v_samples,
        )  # fmt: skip
        ws = np.linspace(
            max(w0 - r.max_turn_accel_rad_s2 * dt, -r.max_turn_rate_rad_s),
            min(w0 + r.max_turn_accel_rad_s2 * dt, r.max_turn_rate_rad_s),
            self.w_samples,
        )
        v, w = (a.ravel() for a in np.meshgrid(vs, ws, indexing="ij"))
        v, w = np.append(v, v0), np.append(w, w0)
        wheel = (np.abs(v) + 0.5 * r.wheel_base_m * np.abs(w)) / r.wheel_radius_m
        keep = wheel <= r.max_wheel_speed_rad_s * (1 + 1e-9)
        keep[-1] = True  # the present speeds, scaled into the limit below if need be
        v, w = v[keep], w[keep]
        scale = np.minimum(1.0, r.max_wheel_speed_rad_s * r.wheel_radius_m
                           / np.maximum(np.abs(v) + 0.5 * r.wheel_base_m * np.abs(w), 1e-12))  # fmt: skip
        return v * scale, w * scale

    def scores(
        self, observation: Observation, forecast: Forecast | None, v: np.ndarray, w: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(score, admissible, clearance)`` per sample ``(S,)``: clearance is the smallest surface
        distance to a pedestrian or an obstacle over the rollout (inf without either)."""
        pose = np.asarray(observation.pose, dtype=np.float64)
        t = self._t
        path = arc_positions(pose, v, w, t)  # (S, K, 2)
        if observation.history.n_peds:
            peds = pedestrians_at(observation, forecast, t)  # (M, K, 2)
            gap = np.linalg.norm(path[:, :, None] - peds.transpose(1, 0, 2)[None], axis=-1)
            gap = gap.min(-1) - observation.robot_radius_m - observation.ped_radius_m  # (S, K)
        else:
            gap = np.full(path.shape[:2], np.inf)
        obstacles = observation.obstacles
        if obstacles:
            wall = obstacles.distance(path.reshape(-1, 2))[0].reshape(path.shape[:2])
            gap = np.minimum(gap, wall - observation.robot_radius_m)
        clearance = gap.min(1)
        admissible = clearance >= self.safety_m  # held for the rollout, a slow sample travels less
        end = path[:, -1]
        heading = pose[2] + w * t[-1]
        target, _ = next_waypoint(obstacles, observation.robot_radius_m, pose[:2], self.goal)
        to_goal = target[None] - end
        err = np.abs(wrap_angle(np.arctan2(to_goal[:, 1], to_goal[:, 0]) - heading))
        d_now = float(np.hypot(*(target - pose[:2])))
        progress = (d_now - np.linalg.norm(to_goal, axis=1)) / (self.robot.max_speed_m_s * t[-1])
        near_goal = float(np.hypot(*(self.goal - pose[:2]))) < NEAR_GOAL_M
        score = (
            self.heading_weight * (0.0 if near_goal else 1.0) * (1 - err / math.pi)
            + self.progress_weight * progress
            + self.clearance_weight * np.minimum(clearance, self.clearance_cap_m) / self.clearance_cap_m
            + self.velocity_weight * v / self.robot.max_speed_m_s
        )
        return score, admissible, clearance

    def plan(self, observation: Observation, forecast: Forecast | None) -> PlanResult:
        t0 = time.perf_counter()
        v, w = self.window(observation.twist)
        score, admissible, clearance = self.scores(observation, forecast if self.forecast else None, v, w)
        if admissible.any():
            best = int(np.argmax(np.where(admissible, score, -np.inf)))
        else:  # nothing safe: the sample that keeps farthest from everyone
            best = int(np.argmax(clearance + 1e-6 * score))
        steps = path_steps(self.sim_time_s)
        path = arc_positions(np.asarray(observation.pose, dtype=np.float64), v[best : best + 1],
                             w[best : best + 1], PATH_DT_S * np.arange(1, steps + 1))[0]  # fmt: skip
        info = {"admissible": float(admissible.any()), "samples": float(len(v)),
                "clearance_m": float(min(clearance[best], 1e9))}  # fmt: skip
        cmd = np.array([v[best], w[best]])
        return PlanResult(PlanStatus.SOLVED, cmd, path, time.perf_counter() - t0, info=info)
