"""The robot as a social-force agent (Helbing & Molnár 1995), a classic crowd-navigation baseline.

Each control step the robot's velocity ``v`` (along its heading) is accelerated by

    (v0 e - v) / tau  +  sum_j w_j * (-grad V(b_j)),     V(b) = strength * exp(-b / sigma)

over ``control_dt_s`` and capped at the speed limit: the pull toward the goal at the preferred
speed ``v0`` (slowing to stop on it) and a repulsion from each observed pedestrian ``j``. ``b_j``
is the paper's elliptical distance, the semi-minor axis of the ellipse through the robot with foci
at the pedestrian and at where the pedestrian's step ``s = v_j step_s`` takes them,

    2 b = sqrt((|r| + |r - s|)^2 - |s|^2),     r = robot position - pedestrian position,

so people are avoided more along their way than behind them. The paper's pedestrians are points;
here ``b`` is measured between the bodies (less the two radii and ``safety_m``), since the robot
is bigger than the people the parameters were fitted to. A pedestrian outside the robot's field
of view (``fov_deg`` about its direction to the goal) pushes with weight ``behind_weight``. On the
stretch a pedestrian will walk in ``step_s`` the ellipse is degenerate and the gradient cancels;
there the push is square to their way, to their left. The defaults are the paper's: ``strength``
2.1 m^2/s^2, ``sigma_m`` 0.3 m, ``step_s`` 2 s, ``tau_s`` 0.5 s, a 200-degree view, 0.5 behind.
(Kreiss's socialforce package takes a 0.4 s step; here that brings the robot into contact with
someone walking straight at it.) The velocity, holonomic, is driven as a differential drive, as
ORCA's is.

Static obstacles: the goal term pulls toward the route's next waypoint
(:mod:`~simcrowd.simulation.planners.route`), and each of the ``obstacle_pieces`` pieces nearest the
robot within ``obstacle_range_m`` pushes it away from the piece's closest point with a border
potential ``U(d) = obstacle_strength * exp(-d / obstacle_sigma_m)``, ``d`` the gap to the surface
less the robot's radius and ``safety_m``. The paper's border potential (10 m^2/s^2, 0.2 m) pushes
harder than the goal pulls at the route's corners, so the robot settled in front of a pillar;
1 m^2/s^2 and 0.05 m make a short-range barrier, about the goal's pull 0.15 m out
(``ROUTE_MARGIN_M`` less ``safety_m``) and ten times it at contact.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from simcrowd.core.options import integer, non_negative, number, positive
from simcrowd.core.types import Observation
from simcrowd.simulation.planners.baselines import (
    VelocityFollower,
    observed_velocity,
    own_velocity,
    preferred_velocity,
    require,
)
from simcrowd.simulation.planners.route import nearest_pieces


def repulsion(
    r: np.ndarray, step: np.ndarray, clearance_m: float, strength: float, sigma_m: float
) -> np.ndarray:
    """``-grad_r V(b)`` ``(M, 2)`` for displacements ``r (M, 2)`` (robot minus pedestrian) and the
    pedestrians' steps ``(M, 2)``, with ``b`` less ``clearance_m``: the module docstring's force."""
    q = r - step
    nr = np.maximum(np.linalg.norm(r, axis=1), 1e-9)
    nq = np.maximum(np.linalg.norm(q, axis=1), 1e-9)
    ns2 = np.einsum("ij,ij->i", step, step)
    b = 0.5 * np.sqrt(np.maximum((nr + nq) ** 2 - ns2, 0.0))
    # d(2b)/dr = (|r| + |q|) (r/|r| + q/|q|) / (2b): away from the pedestrian and their step.
    toward = r / nr[:, None] + q / nq[:, None]
    grad_b = ((nr + nq) / (4 * np.maximum(b, 1e-9)))[:, None] * toward
    # On the segment the pedestrian will walk (the ellipse's degenerate core, b = 0) the two unit
    # vectors cancel and the gradient vanishes, though b grows fastest sideways there (at unit rate
    # midway): push square to their step, to their left, so the robot keeps to its right.
    on_path = np.linalg.norm(toward, axis=1) < 1e-9
    if on_path.any():
        side = np.stack([-step[:, 1], step[:, 0]], -1) / np.maximum(np.sqrt(ns2), 1e-9)[:, None]
        grad_b = np.where(on_path[:, None], side, grad_b)
    return (strength / sigma_m * np.exp(-(b - clearance_m) / sigma_m))[:, None] * grad_b


@dataclass
class SocialForce(VelocityFollower):
    """The social force model for the robot (see the module docstring).

    ``tau_s`` the relaxation time toward the preferred velocity; ``strength`` (m^2/s^2) and
    ``sigma_m`` the repulsive potential; ``step_s`` the pedestrians' step in the elliptical
    distance; ``fov_deg`` and ``behind_weight`` the field of view; the rest as
    :class:`~simcrowd.simulation.planners.baselines.VelocityFollower`'s.
    """

    tau_s: float = positive(0.5, hi=60.0, unit="s")
    strength: float = non_negative(2.1, hi=1000.0, unit="m^2/s^2")
    sigma_m: float = positive(0.3, hi=100.0, unit="m")
    step_s: float = non_negative(2.0, hi=60.0, unit="s")
    fov_deg: float = number(200.0, lo=0.0, hi=360.0, what="an angle", unit="degrees")
    behind_weight: float = number(0.5, lo=0.0, hi=1.0, what="a weight")
    obstacle_strength: float = non_negative(1.0, hi=1000.0, unit="m^2/s^2")
    obstacle_sigma_m: float = positive(0.05, hi=100.0, unit="m")
    obstacle_range_m: float = positive(2.0, hi=100.0, unit="m")
    obstacle_pieces: int = integer(4, lo=0, hi=100, unit="obstacle pieces")
    name: str = "social-force"
    INFO_PREFIX = "sf"

    def __post_init__(self) -> None:
        super().__post_init__()
        # One Euler step of the relaxation a control period: past tau it would overshoot.
        require(self.tau_s >= self.control_dt_s, self.name, "tau_s",
                f"at least the control period ({self.control_dt_s:g} s)", self.tau_s)  # fmt: skip

    def forces(self, observation: Observation, vel: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(goal, social)`` accelerations ``(2,)`` in the world frame for this step, the robot
        moving at ``vel (2,)`` (social: the pedestrians' push and the obstacles')."""
        pos = np.asarray(observation.pose[:2], dtype=np.float64)
        v_pref = preferred_velocity(self.robot, pos, self.goal, observation.obstacles)
        goal = (v_pref - vel) / self.tau_s
        walls = self.obstacle_force(observation, pos)
        if observation.history.n_peds == 0:
            return goal, walls
        clearance = observation.robot_radius_m + observation.ped_radius_m + self.safety_m
        r = pos[None] - observation.history.positions[:, -1]
        f = repulsion(r, observed_velocity(observation) * self.step_s, clearance, self.strength, self.sigma_m)
        # In view: the pedestrian (where -f points) within fov_deg / 2 of the way to the goal.
        to_goal = self.goal - pos
        e = to_goal / max(float(np.hypot(*to_goal)), 1e-9)
        in_view = -(f @ e) >= np.linalg.norm(f, axis=1) * math.cos(math.radians(self.fov_deg / 2))
        return goal, (np.where(in_view, 1.0, self.behind_weight)[:, None] * f).sum(0) + walls

    def obstacle_force(self, observation: Observation, pos: np.ndarray) -> np.ndarray:
        """``(2,)`` the push away from the nearest obstacle pieces (the module docstring)."""
        if not observation.obstacles:
            return np.zeros(2)
        dist, _, normal = nearest_pieces(
            observation.obstacles, pos[None], self.obstacle_pieces, self.obstacle_range_m
        )
        gap = dist[0] - observation.robot_radius_m - self.safety_m  # inf where unused: no push
        push = self.obstacle_strength / self.obstacle_sigma_m * np.exp(-gap / self.obstacle_sigma_m)
        return (push[:, None] * normal[0]).sum(0)

    def velocity(self, observation: Observation) -> np.ndarray:
        """The velocity ``(2,)`` the forces give after one control period, within the speed limit."""
        vel = own_velocity(observation)
        goal, social = self.forces(observation, vel)
        new = vel + self.control_dt_s * (goal + social)
        speed = float(np.hypot(*new))
        return new * (self.robot.max_speed_m_s / speed) if speed > self.robot.max_speed_m_s else new
