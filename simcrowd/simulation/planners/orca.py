"""The robot as an ORCA agent (van den Berg et al. 2011): CrowdNav's classic baseline.

Each control step the robot takes the velocity closest to its preferred one (toward the goal at
the speed limit, slowing to stop on it) among those ORCA permits against every observed
pedestrian, with the crowd's own vectorised avoidance code (:mod:`simcrowd.simulation.crowd.avoidance`):
one half-plane per pedestrian from its observed velocity (the last step of its history), the
robot's ``share`` of each avoidance (0.5: reciprocal, as CrowdNav's RVO2 agents assume; 1: the
robot avoids alone, right for pedestrians who do not see it). The chosen velocity, holonomic, is
then driven as a differential drive: turn toward it (``heading_gain``), forward speed its
projection on the heading (at least ``v_min_m_s``, 0 by default: no reversing, turn in place).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from simcrowd.core.options import integer, number, positive
from simcrowd.core.types import Observation
from simcrowd.simulation.crowd.avoidance import AvoidanceParams, avoid
from simcrowd.simulation.planners.baselines import (
    VelocityFollower,
    observed_velocity,
    own_velocity,
    preferred_velocity,
)


@dataclass
class ORCA(VelocityFollower):
    """ORCA for the robot (see the module docstring).

    ``time_horizon_s``, ``neighbours``, ``range_m``: ORCA's look-ahead and who counts (CrowdNav:
    5 s, 10, 10 m); ``share`` the robot's part of each avoidance; the rest as
    :class:`~simcrowd.simulation.planners.baselines.VelocityFollower`'s.
    """

    time_horizon_s: float = positive(5.0, hi=60.0, unit="s")
    neighbours: int = integer(10, lo=1, hi=1000, unit="pedestrians")
    range_m: float = positive(10.0, hi=1000.0, unit="m")
    share: float = number(0.5, lo=0.0, lo_open=True, hi=1.0, what="a share of the avoidance")
    name: str = "orca"
    INFO_PREFIX = "orca"

    def __post_init__(self) -> None:
        super().__post_init__()
        self._params = AvoidanceParams(
            tau_s=self.time_horizon_s, range_m=self.range_m, neighbours=self.neighbours
        )

    def velocity(self, observation: Observation) -> np.ndarray:
        """The ORCA velocity ``(2,)`` in the world frame for this step."""
        pos = np.asarray(observation.pose[:2], dtype=np.float64)
        vel = own_velocity(observation)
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
