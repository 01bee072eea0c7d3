"""Constant-velocity baselines (Schöller et al., RA-L 2020, "What the constant velocity model can
teach us about pedestrian motion prediction"), behind the same interface as Social-PEC."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from simcrowd.core.errors import ConfigError
from simcrowd.core.types import Forecast, History


def _last_velocity(history: History) -> tuple[np.ndarray, np.ndarray]:
    """Last position ``(M, 2)`` and last step's velocity ``(M, 2)`` in m/s."""
    p = history.filled()
    if p.shape[1] < 2:
        return p[:, -1], np.zeros_like(p[:, -1])
    return p[:, -1], (p[:, -1] - p[:, -2]) / history.dt_s


@dataclass(frozen=True)
class ConstantVelocity:
    """Constant velocity, optionally with sampled heading and speed noise.

    ``heading_std_deg``: each sample turns the velocity by N(0, std) once (Schöller's 25 deg).
    ``speed_std``: each sample scales the speed by N(1, std), clipped at 0.
    Without noise the covariance grows as ``(sigma0_m + growth_m_per_s * t)^2 I``, the spread a
    deterministic predictor has to claim for chance constraints.
    """

    name: str = "cv"
    heading_std_deg: float = 0.0
    speed_std: float = 0.0
    sigma0_m: float = 0.05
    growth_m_per_s: float = 0.25

    def __post_init__(self) -> None:
        for f in ("heading_std_deg", "speed_std", "sigma0_m", "growth_m_per_s"):
            if not getattr(self, f) >= 0:
                raise ConfigError(f"{self.name}: {f} must be >= 0, found {getattr(self, f)}")

    def forecast(
        self,
        history: History,
        *,
        horizon: int,
        n_samples: int,
        rng: np.random.Generator,
        groups: np.ndarray | None = None,
    ) -> Forecast:
        x, v = _last_velocity(history)
        t = history.dt_s * np.arange(1, horizon + 1)  # (H,)
        noisy = self.heading_std_deg > 0 or self.speed_std > 0
        if n_samples and noisy:
            m = len(x)
            theta = np.deg2rad(self.heading_std_deg) * rng.standard_normal((m, n_samples))
            scale = np.clip(1 + self.speed_std * rng.standard_normal((m, n_samples)), 0, None)
            c, s = np.cos(theta) * scale, np.sin(theta) * scale
            vk = np.stack([c * v[:, None, 0] - s * v[:, None, 1], s * v[:, None, 0] + c * v[:, None, 1]], -1)
            samples = x[:, None, None] + vk[:, :, None] * t[None, None, :, None]  # (M, K, H, 2)
            return Forecast.from_samples(samples, history.dt_s)
        mean = x[:, None] + v[:, None] * t[None, :, None]
        sigma = self.sigma0_m + self.growth_m_per_s * t
        cov = np.broadcast_to(sigma[None, :, None, None] ** 2 * np.eye(2), (len(x), horizon, 2, 2)).copy()
        samples = np.repeat(mean[:, None], n_samples, axis=1) if n_samples else None
        return Forecast(mean, cov, samples, history.dt_s)
