"""The data that flows between the parts: observed histories in, forecasts out."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from simcrowd.errors import ConfigError


@dataclass(frozen=True)
class History:
    """Observed positions of M pedestrians over the last T steps of ``dt_s`` seconds.

    ``positions (M, T, 2)`` metres in the world frame, ``mask (M, T)`` True where observed; the last
    column is the present. Values where ``mask`` is False are ignored.
    """

    positions: np.ndarray
    mask: np.ndarray
    dt_s: float = 0.4

    def __post_init__(self) -> None:
        p, m = self.positions, self.mask
        if p.ndim != 3 or p.shape[2] != 2:
            raise ConfigError(f"History.positions: expected shape (M, T, 2), found {p.shape}")
        if m.shape != p.shape[:2]:
            raise ConfigError(f"History.mask: expected shape {p.shape[:2]}, found {m.shape}")
        if p.shape[0] and not m[:, -1].all():
            raise ConfigError("History.mask: every pedestrian must be observed at the last step")
        if not np.isfinite(p[m]).all():
            raise ConfigError("History.positions: NaN or infinite value at an observed step")

    @classmethod
    def full(cls, positions: np.ndarray, dt_s: float = 0.4) -> History:
        """A history with every step observed."""
        positions = np.asarray(positions, dtype=np.float64)
        return cls(positions, np.ones(positions.shape[:2], dtype=bool), dt_s)

    @property
    def n_peds(self) -> int:
        return int(self.positions.shape[0])

    def filled(self) -> np.ndarray:
        """Positions ``(M, T, 2)`` with unobserved steps copied from the nearest observed one.

        Leading gaps take the first observation (the pedestrian stood there), inner gaps the last
        one before them, so every model sees a complete, physically plausible track.
        """
        p, m = self.positions, self.mask
        t = np.arange(m.shape[1])
        last = np.maximum.accumulate(np.where(m, t, -1), axis=1)  # last observed index so far
        first = m.argmax(axis=1)
        idx = np.where(last < 0, first[:, None], last)
        return np.take_along_axis(p, idx[:, :, None], axis=1)


@dataclass(frozen=True)
class Forecast:
    """Predicted positions of M pedestrians at H future steps of ``dt_s`` after the present.

    ``mean (M, H, 2)`` and ``cov (M, H, 2, 2)`` (metres, metres^2) per pedestrian and step;
    ``samples (M, K, H, 2)`` when the predictor drew K joint samples of the scene, else None.
    """

    mean: np.ndarray
    cov: np.ndarray
    samples: np.ndarray | None = None
    dt_s: float = 0.4

    @property
    def horizon(self) -> int:
        return int(self.mean.shape[1])

    @property
    def times_s(self) -> np.ndarray:
        """Time of each step after the present, shape (H,)."""
        return self.dt_s * np.arange(1, self.horizon + 1)

    @classmethod
    def from_samples(cls, samples: np.ndarray, dt_s: float = 0.4) -> Forecast:
        """Moment-matched Gaussians of ``samples (M, K, H, 2)``."""
        mean = samples.mean(axis=1)
        d = samples - mean[:, None]
        cov = np.einsum("mkhi,mkhj->mhij", d, d) / max(samples.shape[1] - 1, 1)
        return cls(mean, cov, samples, dt_s)
