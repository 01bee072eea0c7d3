"""A forecast made at one time, read on a later clock: the ticks forecast clock's interpolation."""

from __future__ import annotations

import numpy as np

from simcrowd.core.errors import ConfigError
from simcrowd.core.types import Forecast


def rows_of(held: np.ndarray, wanted: np.ndarray) -> np.ndarray | None:
    """Rows of ``held`` (ids) holding each id of ``wanted``, in its order; None if one is missing."""
    if len(wanted) == 0:
        return np.zeros(0, dtype=np.int64)
    if len(held) == 0:
        return None
    order = np.argsort(held, kind="stable")
    at = np.minimum(np.searchsorted(held, wanted, sorter=order), len(held) - 1)
    rows = order[at]
    return rows if bool((held[rows] == wanted).all()) else None


def _extend(x: np.ndarray, axis: int) -> np.ndarray:
    """``x`` with one more step along ``axis``, continued linearly from its last two (or repeated)."""
    last = np.take(x, [-1], axis=axis)
    prev = np.take(x, [-2], axis=axis) if x.shape[axis] > 1 else last
    return np.concatenate([x, 2 * last - prev], axis=axis)


def shift_forecast(fc: Forecast, delay_s: float, rows: np.ndarray | None = None) -> Forecast:
    """Forecast ``fc``, made ``delay_s`` ago (``0 <= delay_s < fc.dt_s``), on the present's clock:
    step h at ``delay_s + (h + 1) dt`` after ``fc``'s present, linearly between its steps h and h+1
    (the last step continued by the last two); ``rows`` picks pedestrians (all when None).

    Means, covariances and samples are interpolated alike (the covariance past the last step grows
    by its last increment, kept positive semi-definite). ``delay_s = 0`` returns ``fc``'s rows as
    they are.
    """
    mean, cov, samples = fc.mean, fc.cov, fc.samples
    if rows is not None:
        mean, cov = mean[rows], cov[rows]
        samples = None if samples is None else samples[rows]
    u = float(delay_s) / fc.dt_s
    if not -1e-9 <= u < 1 + 1e-9:
        raise ConfigError(f"shift_forecast: delay {delay_s:g} s outside [0, {fc.dt_s:g}) s")
    if u <= 1e-9 or mean.shape[1] == 0:
        return Forecast(mean, cov, samples, fc.dt_s, fc.law)
    m = _extend(mean, 1)
    c = _extend(cov, 1)
    # 2 C_H - C_{H-1} may not be PSD where the covariance shrank: then hold the last one.
    nxt = c[:, -1]
    det = nxt[:, 0, 0] * nxt[:, 1, 1] - nxt[:, 0, 1] * nxt[:, 1, 0]
    bad = (nxt[:, 0, 0] < 0) | (nxt[:, 1, 1] < 0) | (det < 0)
    c[bad, -1] = cov[bad, -1]
    mean_s = (1 - u) * m[:, :-1] + u * m[:, 1:]
    cov_s = (1 - u) * c[:, :-1] + u * c[:, 1:]
    if samples is not None:
        sm = _extend(samples, 2)
        samples = (1 - u) * sm[:, :, :-1] + u * sm[:, :, 1:]
    return Forecast(mean_s, cov_s, samples, fc.dt_s, fc.law)
