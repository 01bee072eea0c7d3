"""``check_predictor``: what every predictor must do to be used by the world and the planners."""

from __future__ import annotations

import numpy as np

from simcrowd.core.errors import SimCrowdError
from simcrowd.core.interfaces import Predictor
from simcrowd.core.types import Forecast, History


class ConformanceError(SimCrowdError):
    """A predictor breaks the Predictor contract; the message says which rule."""


def _scene(m: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    start = rng.uniform(-4, 4, (m, 1, 2))
    vel = rng.normal(0, 0.5, (m, 1, 2))
    return start + vel * np.arange(8)[None, :, None]


def _check_forecast(name: str, fc: Forecast, m: int, horizon: int, k: int) -> None:
    def fail(msg: str) -> None:
        raise ConformanceError(f"{name}: {msg}")

    if fc.mean.shape != (m, horizon, 2):
        fail(f"mean has shape {fc.mean.shape}, expected {(m, horizon, 2)}")
    if fc.cov.shape != (m, horizon, 2, 2):
        fail(f"cov has shape {fc.cov.shape}, expected {(m, horizon, 2, 2)}")
    if not (np.isfinite(fc.mean).all() and np.isfinite(fc.cov).all()):
        fail("NaN or infinite mean or covariance")
    if not np.allclose(fc.cov, fc.cov.swapaxes(-1, -2), atol=1e-9):
        fail("covariances are not symmetric")
    if m and np.linalg.eigvalsh(fc.cov).min() < -1e-9:
        fail("covariances are not positive semi-definite")
    if k:
        if fc.samples is None or fc.samples.shape != (m, k, horizon, 2):
            got = None if fc.samples is None else fc.samples.shape
            fail(f"samples have shape {got}, expected {(m, k, horizon, 2)}")
    elif fc.samples is not None:
        fail("n_samples=0 must give no samples")


def check_predictor(predictor: Predictor, *, horizon: int = 12, n_samples: int = 5) -> None:
    """Raise :class:`ConformanceError` unless ``predictor`` keeps the Predictor contract.

    Shapes and finiteness, symmetric PSD covariances, the same numbers for the same seed, empty and
    single-pedestrian scenes, histories with unobserved steps, and independent groups.
    """
    name = predictor.name
    for m in (0, 1, 6):
        hist = History.full(_scene(m, 1))
        for k in (0, n_samples):
            fc = predictor.forecast(hist, horizon=horizon, n_samples=k, rng=np.random.default_rng(3))
            _check_forecast(name, fc, m, horizon, k)
    hist = History.full(_scene(6, 2))
    a = predictor.forecast(hist, horizon=horizon, n_samples=n_samples, rng=np.random.default_rng(7))
    b = predictor.forecast(hist, horizon=horizon, n_samples=n_samples, rng=np.random.default_rng(7))
    same_samples = a.samples is not None and b.samples is not None and np.array_equal(a.samples, b.samples)
    if not (np.array_equal(a.mean, b.mean) and same_samples):
        raise ConformanceError(f"{name}: the same rng seed gave different forecasts")
    mask = np.ones((6, 8), bool)
    mask[0, :5] = False  # appeared three steps ago
    mask[1, 2:4] = False  # occluded for two steps
    gappy = History(np.where(mask[..., None], hist.positions, np.nan), mask)
    fc = predictor.forecast(gappy, horizon=horizon, n_samples=0, rng=np.random.default_rng(0))
    _check_forecast(name, fc, 6, horizon, 0)
    # Two scenes stacked as groups forecast as each would alone.
    pos = np.concatenate([_scene(3, 4), _scene(2, 5) + 50.0])
    groups = np.array([0, 0, 0, 1, 1])
    both = predictor.forecast(
        History.full(pos), horizon=horizon, n_samples=0, rng=np.random.default_rng(0), groups=groups
    )
    alone = predictor.forecast(
        History.full(pos[:3]), horizon=horizon, n_samples=0, rng=np.random.default_rng(0)
    )
    if not np.allclose(both.mean[:3], alone.mean, atol=1e-4):
        raise ConformanceError(f"{name}: pedestrians of another group changed the forecast")
