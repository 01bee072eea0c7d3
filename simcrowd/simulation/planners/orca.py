"""The robot as an ORCA agent (van den Berg et al. 2011): CrowdNav's classic baseline.

Each control step the robot takes the velocity closest to its preferred one (toward the goal at
the speed limit, slowing to stop on it) among those ORCA permits against every observed
pedestrian, with the crowd's own vectorised avoidance code (:mod:`simcrowd.simulation.crowd.avoidance`):
one half-plane per pedestrian from its observed velocity (the last step of its history), the
robot's ``share`` of each avoidance (0.5: reciprocal, as CrowdNav's RVO2 agents assume; 1: the
robot avoids alone, right for pedestrians who do not see it). The chosen velocity, holonomic, is
then driven as a differential drive: turn toward it (``heading_gain``), forward speed its
projection on the heading (at least ``v_min_m_s``, 0 by default: no reversing, turn in place).

Static obstacles: the preferred velocity heads for the route's next waypoint
(:mod:`~simcrowd.simulation.planners.route`), and each of the ``obstacle_pieces`` pieces nearest the
robot within ``range_m`` adds ORCA's line for a static obstacle, taken at the piece's closest
point: the velocity toward it must not close the gap (less the robot's radius and ``safety_m``)
within ``obstacle_horizon_s`` (the robot avoids it alone, share 1), ``n . v <= gap / tau``; inside
the gap, the line pushes out within one control period. Each piece is convex, so the line at its
closest point keeps the whole piece clear. In a jam the walls' lines count ``OBSTACLE_WEIGHT``
times a person's: the robot leans on people, who can step aside, before it leans on a wall.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from simcrowd.core.options import integer, number, positive
from simcrowd.core.types import Observation
from simcrowd.simulation.crowd.avoidance import closest_permitted, orca_lines
from simcrowd.simulation.planners.baselines import (
    VelocityFollower,
    observed_velocity,
    own_velocity,
    preferred_velocity,
)
from simcrowd.simulation.planners.route import nearest_pieces

OBSTACLE_WEIGHT = 10.0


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
    obstacle_horizon_s: float = positive(2.0, hi=60.0, unit="s")
    obstacle_pieces: int = integer(8, lo=0, hi=100, unit="obstacle pieces")
    name: str = "orca"
    INFO_PREFIX = "orca"

    def velocity(self, observation: Observation) -> np.ndarray:
        """The ORCA velocity ``(2,)`` in the world frame for this step."""
        pos = np.asarray(observation.pose[:2], dtype=np.float64)
        vel = own_velocity(observation)
        v_pref = preferred_velocity(self.robot, pos, self.goal, observation.obstacles)
        v_max = np.array([self.robot.max_speed_m_s])
        normal, offset, weight = self._pedestrian_lines(observation, pos, vel)
        if observation.obstacles:
            on, oo = self._obstacle_lines(observation, pos)
            normal, offset = np.concatenate([normal, on]), np.concatenate([offset, oo])
            weight = np.concatenate([weight, np.where(np.isfinite(oo), OBSTACLE_WEIGHT, 0.0)])
        active = weight > 0
        if not active.any():
            return v_pref * min(1.0, float(v_max[0]) / max(float(np.hypot(*v_pref)), 1e-12))
        offset = np.where(active, offset, 1.0)
        return closest_permitted(v_pref[None], v_max, normal[None], offset[None], active[None],
                                 weight[None])[0]  # fmt: skip

    def _pedestrian_lines(
        self, observation: Observation, pos: np.ndarray, vel: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """ORCA's half-planes ``normal (K, 2) . v <= offset (K,)`` against the ``neighbours``
        nearest pedestrians within ``range_m``, K = ``neighbours`` (weight 1; 0: unused, last), as
        the crowd's :func:`~simcrowd.simulation.crowd.avoidance.avoid` builds them."""
        m, k = observation.history.n_peds, self.neighbours
        if m == 0:
            return np.zeros((0, 2)), np.zeros(0), np.zeros(0)
        rel = observation.history.positions[:, -1] - pos
        dist = np.linalg.norm(rel, axis=1)
        near = np.flatnonzero(dist <= self.range_m)
        near = np.sort(near[np.argsort(dist[near], kind="stable")][:k])  # by index: fixed arithmetic
        normal, offset, weight = np.zeros((k, 2)), np.ones(k), np.zeros(k)
        if len(near):
            radius = observation.robot_radius_m + observation.ped_radius_m + self.safety_m
            j = len(near)
            normal[:j], offset[:j] = orca_lines(
                rel[near], vel[None] - observed_velocity(observation)[near], np.repeat(vel[None], j, axis=0),
                np.full(j, radius), np.full(j, self.share), tau_s=self.time_horizon_s, dt_s=self.control_dt_s,
            )  # fmt: skip
            weight[:j] = 1.0
        return normal, offset, weight

    def _obstacle_lines(self, observation: Observation, pos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The static obstacles' half-planes (module docstring); offset inf where unused."""
        dist, _, normal = nearest_pieces(observation.obstacles, pos[None], self.obstacle_pieces, self.range_m)
        gap = dist[0] - observation.robot_radius_m - self.safety_m
        offset = np.where(gap > 0, gap / self.obstacle_horizon_s, gap / self.control_dt_s)
        # The normal points from the surface to the robot: moving toward the piece is -normal . v.
        return -normal[0], np.where(np.isfinite(dist[0]), offset, np.inf)
