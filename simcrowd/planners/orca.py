"""The robot as an ORCA agent (van den Berg et al. 2011): CrowdNav's classic baseline.

Each control step the robot takes the velocity closest to its preferred one (toward the goal at
the speed limit, slowing to stop on it) among those ORCA permits against every observed
pedestrian, with the crowd's own vectorised avoidance code (:mod:`simcrowd.crowd.avoidance`):
one half-plane per pedestrian from its observed velocity (the last step of its history), the
robot's ``share`` of each avoidance (0.5: reciprocal, as CrowdNav's RVO2 agents assume; 1: the
robot avoids alone, right for pedestrians who do not see it). The chosen velocity, holonomic, is
then driven as a differential drive: turn toward it (``heading_gain``), forward speed its
projection on the heading (at least ``v_min_m_s``, 0 by default: no reversing, turn in place).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from simcrowd.crowd.avoidance import AvoidanceParams, avoid
from simcrowd.options import check_fields, integer, non_negative, number, positive
from simcrowd.planners.baselines import (
    PATH_DT_S,
    arc_positions,
    follow_velocity,
    observed_velocity,
    preferred_velocity,
    require,
)
from simcrowd.robots.diff_drive import DiffDriveParams
from simcrowd.types import Forecast, Observation, PlanResult, PlanStatus


@dataclass
class ORCA:
    """ORCA for the robot (see the module docstring).

    ``time_horizon_s``, ``neighbours``, ``range_m``: ORCA's look-ahead and who counts (CrowdNav:
    5 s, 10, 10 m); ``safety_m`` is added to the combined radius; ``share`` the robot's part of each
    avoidance; ``heading_gain`` (1/s) turns the heading error into a turn rate; ``v_min_m_s`` the
    slowest forward speed (negative: reversing along the heading allowed); ``horizon_s`` only
    shapes the reported path (the command held).
    """

    robot: DiffDriveParams
    control_dt_s: float
    time_horizon_s: float = positive(5.0, hi=60.0, unit="s")
    neighbours: int = integer(10, lo=1, hi=1000, unit="pedestrians")
    range_m: float = positive(10.0, hi=1000.0, unit="m")
    safety_m: float = non_negative(0.05, hi=5.0, unit="m")
    share: float = number(0.5, lo=0.0, lo_open=True, hi=1.0, what="a share of the avoidance")
    heading_gain: float = positive(3.0, hi=100.0, unit="1/s")
    v_min_m_s: float = number(0.0, hi=0.0, what="a speed", unit="m/s (negative: reversing allowed)")
    horizon_s: float = positive(4.0, hi=60.0, unit="s")
    name: str = "orca"
    goal: np.ndarray = field(default_factory=lambda: np.zeros(2), init=False)

    def __post_init__(self) -> None:
        check_fields(self, self.name)
        require(self.control_dt_s > 0, self.name, "control_dt_s", "a positive period", self.control_dt_s)
        v_top = self.robot.max_speed_m_s
        require(-v_top <= self.v_min_m_s <= 0, self.name, "v_min_m_s", f"a speed in [-{v_top:g}, 0] m/s",
                self.v_min_m_s)  # fmt: skip
        self._params = AvoidanceParams(
            tau_s=self.time_horizon_s, range_m=self.range_m, neighbours=self.neighbours
        )

    @property
    def uses_forecast(self) -> bool:
        return False

    def reset(self, *, goal: np.ndarray, rng: np.random.Generator) -> None:
        self.goal = np.asarray(goal, dtype=np.float64)

    def velocity(self, observation: Observation) -> np.ndarray:
        """The ORCA velocity ``(2,)`` in the world frame for this step."""
        pose, twist = observation.pose, observation.twist
        pos = np.asarray(pose[:2], dtype=np.float64)
        vel = float(twist[0]) * np.array([math.cos(pose[2]), math.sin(pose[2])])
        v_pref = preferred_velocity(self.robot, pos, self.goal)
        m = observation.history.n_peds
        if m == 0:
            return v_pref
        radius = np.full((1, m), observation.robot_radius_m + observation.ped_radius_m + self.safety_m)
        out = avoid(
            pos[None], vel[None], v_pref[None], np.array([self.robot.max_speed_m_s]),
            observation.history.positions[:, -1], observed_velocity(observation), radius,
            np.full((1, m), self.share), params=self._params, dt_s=self.control_dt_s,
        )  # fmt: skip
        return out[0]

    def command(self, pose: np.ndarray, velocity: np.ndarray) -> tuple[float, float]:
        """The differential-drive ``(v, w)`` that follows the holonomic ``velocity (2,)``."""
        return follow_velocity(self.robot, pose, velocity, self.heading_gain, self.v_min_m_s)

    def plan(self, observation: Observation, forecast: Forecast | None) -> PlanResult:
        t0 = time.perf_counter()
        vel = self.velocity(observation)
        v, w = self.command(observation.pose, vel)
        steps = max(1, round(self.horizon_s / PATH_DT_S))
        path = arc_positions(np.asarray(observation.pose), np.array([v]), np.array([w]),
                             PATH_DT_S * np.arange(1, steps + 1))[0]  # fmt: skip
        info = {"orca_vx": float(vel[0]), "orca_vy": float(vel[1])}
        return PlanResult(PlanStatus.SOLVED, np.array([v, w]), path, time.perf_counter() - t0, info=info)
