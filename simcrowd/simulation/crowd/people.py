"""Who the simulated pedestrians are: each draws a walking speed, a passing distance and whether it
pays attention, from the recordings and from published field figures.

The two distributions are quantile tables measured on the five held-out ETH/UCY test scenes by
:func:`simcrowd.simulation.crowd.validation.recorded_tables` (a test recomputes them from the data):

- walking speed: each recorded track's median speed while walking, the five scenes weighted
  equally (Univ's 849 slow students would otherwise outweigh Zara1's 148);
- passing distance: the closest centre distance of head-on encounters that start on a collision
  course (:func:`simcrowd.simulation.crowd.validation.head_on_closest`), pooled over encounters.

Attention: in a field study of road crossings 29.8 % of pedestrians were doing something
distracting (Thompson et al., "Impact of social and technological distraction on pedestrian
crossing behaviour", Injury Prevention 19, 2013), hence the default inattentive share of 0.3
(the scenario key ``pedestrians.inattentive_share``). An
inattentive pedestrian notices the robot only once it comes within a distance drawn uniformly
from 0 to :data:`NOTICE_MAX_M` (surface to surface), or never (a draw of 0).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from simcrowd.simulation.scenario import INATTENTIVE_SHARE

__all__ = ["HEADWAY_A_M", "HEADWAY_B_S", "INATTENTIVE_SHARE", "Traits", "draw_walking_speeds"]

QUANTILES = np.linspace(0.0, 1.0, 21)
WALKING_SPEED_M_S = np.array(
    [0.2, 0.46, 0.6, 0.74, 0.84, 0.94, 1.03, 1.09, 1.14, 1.19, 1.23,
     1.29, 1.33, 1.38, 1.43, 1.49, 1.55, 1.62, 1.71, 1.82, 3.63]
)  # fmt: skip
PASSING_DISTANCE_M = np.array(
    [0.25, 0.44, 0.51, 0.58, 0.65, 0.7, 0.76, 0.81, 0.87, 0.92, 0.99,
     1.07, 1.15, 1.24, 1.34, 1.46, 1.62, 1.83, 2.15, 2.66, 5.55]
)  # fmt: skip
NOTICE_MAX_M = 1.5
# The room a walker needs grows with its speed: in single file the centre distance to the one
# ahead is d = a + b v (Seyfried, Steffen, Klingsch and Boltes, "The fundamental diagram of
# pedestrian movement revisited", J. Stat. Mech. (2005) P10002: a = 0.36 m, b = 1.06 s). ORCA's
# constraints depend only on relative velocity and let a walker follow at its own speed at any
# spacing; capping the preferred speed at (d - a) / b gives the fundamental diagram its fall.
HEADWAY_A_M = 0.36
HEADWAY_B_S = 1.06
# The tables' tails are people who turned away or ran: a simulated walker keeps to these.
SPEED_RANGE_M_S = (0.3, 2.0)
PASSING_MAX_M = 2.0


def draw_quantiles(table: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Inverse-CDF draws from a quantile ``table`` at uniforms ``u`` (linear between quantiles)."""
    return np.interp(u, QUANTILES, table)


@dataclass(frozen=True)
class Traits:
    """Per pedestrian slot ``(P,)``: ``attentive`` (bool), ``notice_m`` (surface distance at which an
    inattentive one notices the robot; inf for the attentive), ``passing_m`` (the centre distance
    it keeps from a stranger walking the other way)."""

    attentive: np.ndarray
    notice_m: np.ndarray
    passing_m: np.ndarray

    @staticmethod
    def draw(n: int, inattentive_share: float, rng: np.random.Generator) -> Traits:
        """Traits of ``n`` pedestrians; always the same number of draws, whatever the share."""
        u = rng.uniform(size=(3, n))
        attentive = u[0] >= inattentive_share
        notice = np.where(attentive, np.inf, u[1] * NOTICE_MAX_M)
        passing = np.minimum(draw_quantiles(PASSING_DISTANCE_M, u[2]), PASSING_MAX_M)
        return Traits(attentive, notice, passing)

    @staticmethod
    def uniform(n: int) -> Traits:
        """Everyone attentive, no passing preference beyond the avoidance's own (before reset)."""
        return Traits(np.ones(n, bool), np.full(n, np.inf), np.zeros(n))


def draw_walking_speeds(n: int, rng: np.random.Generator) -> np.ndarray:
    """``(n,)`` preferred walking speeds from the recorded distribution, within SPEED_RANGE_M_S."""
    return np.clip(draw_quantiles(WALKING_SPEED_M_S, rng.uniform(size=n)), *SPEED_RANGE_M_S)
