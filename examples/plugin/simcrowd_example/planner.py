"""``yield-right``: head for the goal; where someone is forecast to come close, slow down and bear
right (a polite robot's rule of the road). A dozen lines of policy on the Planner protocol."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from simcrowd.core.options import check_fields, number, positive
from simcrowd.core.types import Forecast, Observation, PlanResult, PlanStatus
from simcrowd.simulation.robots import DiffDriveParams


@dataclass
class YieldRight:
    """Options are declared beside their fields (type and range), so simcrowd checks ``--option
    slow_distance_m=...`` and study grids as it checks its own planners' options. ``robot`` and
    ``control_dt_s`` are what simcrowd always passes a planner factory."""

    robot: DiffDriveParams
    control_dt_s: float
    slow_distance_m: float = positive(1.5, hi=10.0, unit="m")
    look_ahead_s: float = positive(2.0, hi=4.8, unit="s")
    slow_fraction: float = number(0.4, lo=0.0, hi=1.0, what="a fraction of the top speed")
    bear_rad: float = number(0.5, lo=0.0, hi=1.5, what="a heading offset", unit="rad")
    name: str = "yield-right"
    goal: np.ndarray = field(default_factory=lambda: np.zeros(2), init=False)

    def __post_init__(self) -> None:
        check_fields(self, self.name)

    @property
    def uses_forecast(self) -> bool:  # the runner forecasts the people it sees
        return True

    @property
    def n_samples(self) -> int:  # the deterministic forecast: mean and covariance
        return 0

    def reset(self, *, goal: np.ndarray, rng: np.random.Generator) -> None:
        self.goal = np.asarray(goal, dtype=np.float64)

    def plan(self, observation: Observation, forecast: Forecast | None) -> PlanResult:
        t0 = time.perf_counter()
        x, y, heading = (float(v) for v in observation.pose)
        dx, dy = self.goal[0] - x, self.goal[1] - y
        speed = min(self.robot.max_speed_m_s, math.hypot(dx, dy))
        want = math.atan2(dy, dx)
        if forecast is not None and forecast.mean.shape[0]:
            steps = max(1, min(forecast.mean.shape[1], round(self.look_ahead_s / forecast.dt_s)))
            gap = np.linalg.norm(forecast.mean[:, :steps] - np.array([x, y]), axis=-1).min()
            if gap < self.slow_distance_m:  # someone will be near: slow down and bear right
                speed *= self.slow_fraction
                want -= self.bear_rad
        turn = math.remainder(want - heading, math.tau)
        w = float(np.clip(2.0 * turn, -self.robot.max_turn_rate_rad_s, self.robot.max_turn_rate_rad_s))
        v = speed if abs(turn) < 1.0 else 0.0  # turn on the spot when facing away
        path = np.array([[x, y], [x + v * math.cos(heading), y + v * math.sin(heading)]])
        return PlanResult(PlanStatus.SOLVED, np.array([v, w]), path, time.perf_counter() - t0)
