"""``damped-cv``: constant velocity that slows down over the horizon (people rarely keep walking
straight for five seconds), with a covariance that grows with time. The Predictor protocol: a
``name`` and ``forecast``."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from simcrowd.core.options import check_fields, non_negative, number
from simcrowd.core.types import Forecast, History


@dataclass(frozen=True)
class DampedCV:
    """``damping``: the share of its speed a person keeps per 0.4 s step; ``sigma0_m`` and
    ``growth_m_per_s``: the forecast's standard deviation, ``sigma0_m + growth_m_per_s * t``."""

    damping: float = number(0.9, lo=0.0, hi=1.0, what="a share of the speed kept per step")
    sigma0_m: float = non_negative(0.05, hi=5.0, unit="m")
    growth_m_per_s: float = non_negative(0.3, hi=5.0, unit="m/s")
    name: str = "damped-cv"

    def __post_init__(self) -> None:
        check_fields(self, self.name)

    def forecast(
        self,
        history: History,
        *,
        horizon: int,
        n_samples: int,
        rng: np.random.Generator,
        groups: np.ndarray | None = None,  # each person is forecast alone: groups change nothing
    ) -> Forecast:
        p = history.filled()  # (M, T, 2), gaps filled
        last = p[:, -1]
        vel = (p[:, -1] - p[:, -2]) / history.dt_s if p.shape[1] > 1 else np.zeros_like(last)
        keep = self.damping ** np.arange(1, horizon + 1)  # (H,)
        travelled = np.cumsum(keep) * history.dt_s  # seconds of walking at the last velocity
        mean = last[:, None] + vel[:, None] * travelled[None, :, None]  # (M, H, 2)
        t = history.dt_s * np.arange(1, horizon + 1)
        sigma = self.sigma0_m + self.growth_m_per_s * t
        cov = np.broadcast_to((sigma**2)[None, :, None, None] * np.eye(2), (len(last), horizon, 2, 2)).copy()
        samples = None
        if n_samples:
            noise = rng.standard_normal((len(last), n_samples, horizon, 2)) * sigma[None, None, :, None]
            samples = mean[:, None] + noise  # (M, K, H, 2)
        return Forecast(mean, cov, samples, history.dt_s)
