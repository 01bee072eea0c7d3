"""Contact with the static obstacles, apart from contact with people."""

from __future__ import annotations

import math

import numpy as np

from simcrowd.core.types import EpisodeLog
from simcrowd.simulation.metrics.registry import ObstacleContact

# MuJoCo keeps the robot out of the walls by soft contacts that let it in by millimetres: a base
# within this much of an obstacle's surface is touching it.
CONTACT_TOLERANCE_M = 0.005


def obstacle_clearance_m(log: EpisodeLog) -> np.ndarray:
    """The robot base's distance to the nearest obstacle surface at each physics sample (``inf``
    without obstacles)."""
    return log.obstacles.distance(log.robot_pose[:, :2])[0] - log.robot_radius_m


def measure_obstacles(log: EpisodeLog) -> ObstacleContact:
    """``obstacle_contact``: 1.0 if the robot's base touched an obstacle (within
    ``CONTACT_TOLERANCE_M`` of its surface); ``obstacle_contact_count``: distinct contacts (each
    onset of touching); ``obstacle_first_contact_s``: elapsed time of the first (NaN: none);
    ``min_obstacle_clearance_m``: the base's smallest distance to an obstacle surface (NaN without
    obstacles)."""
    if not log.obstacles:
        return ObstacleContact(0.0, 0.0, math.nan, math.nan)
    clearance = obstacle_clearance_m(log)
    touching = clearance <= CONTACT_TOLERANCE_M
    onsets = np.flatnonzero(touching & ~np.r_[False, touching[:-1]])
    first = float(log.time_s[onsets[0]] - log.time_s[0]) if len(onsets) else math.nan
    return ObstacleContact(float(len(onsets) > 0), float(len(onsets)), first, float(clearance.min()))
