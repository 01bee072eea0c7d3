"""The time base every layer shares, at the bottom of the import layers (it imports only numpy).

The ETH/UCY recordings, the predictors and the crowd run on one 0.4 s step; a predictor sees
``OBS_LEN`` steps and forecasts ``PRED_LEN``. Values sampled on a uniform time grid (a forecast's
steps, a plan's path) are read between their points by :func:`interp_uniform`, and a period must
be a whole number of physics steps (:func:`whole_steps`); a frame shows the last sample at or before
its time (:func:`at_or_before`).
"""

from __future__ import annotations

import numpy as np

DT_S = 0.4  # time between two frames of the data (10 video frames at 25 fps)
OBS_LEN = 8  # observed steps a predictor sees (3.2 s, the present last)
PRED_LEN = 12  # steps a predictor forecasts (4.8 s)
TIME_EPS_S = 1e-9  # times built by adding steps land this close to the sample they mean


def interp_uniform(values: np.ndarray, u: np.ndarray, axis: int = 0) -> np.ndarray:
    """``values`` on a uniform grid (``n`` points along ``axis``) read at grid positions ``u (K,)``.

    Linear between points; ``u`` is clipped to ``[0, n - 1]``, so values are held at the ends. The
    result has ``values``' shape with ``axis`` of length K. The last point is read as the end of the
    last interval (weight 1).
    """
    lo, hi, f = uniform_weights(u, values.shape[axis])
    f = f.reshape(f.shape + (1,) * (values.ndim - axis - 1))
    return (1 - f) * np.take(values, lo, axis=axis) + f * np.take(values, hi, axis=axis)


def uniform_weights(u: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`interp_uniform`'s reading of ``n`` grid points at positions ``u (K,)``: the indices
    ``lo``, ``hi (K,)`` and the weight ``f (K,)`` of ``hi``, for a caller that reuses them."""
    u = np.clip(np.asarray(u, dtype=np.float64), 0, n - 1)
    lo = np.minimum(np.floor(u).astype(np.int64), max(n - 2, 0))
    hi = np.minimum(lo + 1, n - 1)
    return lo, hi, u - lo


def whole_steps(period_s: float, dt_s: float) -> int | None:
    """How many physics steps of ``dt_s`` make ``period_s``; None unless it is a whole number (to a
    relative 1e-9: control periods and pedestrian ticks must land on physics steps) of at least 1."""
    n = round(period_s / dt_s)
    return n if n >= 1 and abs(n * dt_s - period_s) <= 1e-9 * period_s else None


def at_or_before(times: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Index of the last of the sorted ``times`` at or before each ``t`` (to ``TIME_EPS_S``), -1
    where none is."""
    return np.searchsorted(times, t + TIME_EPS_S, side="right").astype(np.int64) - 1
