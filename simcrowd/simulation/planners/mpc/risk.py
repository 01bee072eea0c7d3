"""What a chance row backs off by under a forecast's error law, and adaptive conformal regions.

The QP's rows back off ``kappa_row * sqrt(a^T Sigma a)`` (``model.row_kappa``: the Gaussian's
``Phi^-1(1 - delta_row)``). Another law, or a region widened or narrowed online, is the same row
with each step's covariance scaled by ``(b_h / kappa_row)^2``, where ``b_h`` is that law's back-off
at that step (times the region's scale); so every backend, the exact check and the homotopy keep
one form.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from simcrowd.core.laws import ErrorLaw
from simcrowd.prediction.error_laws import AdaptiveScale, standardise
from simcrowd.simulation.planners.mpc.model import MPCConfig, row_kappa


def step_backoffs(law: ErrorLaw, levels: np.ndarray, rows: str) -> np.ndarray:
    """Per forecast step ``(H,)``: the back-off in standard deviations at ``levels (H,)``: the law's
    quantile along the row's normal (``rows = "normal"``), or the half-width of its region at that
    level along any direction (``"region"``: the robot keeps out of the whole region)."""
    if rows == "region":
        return np.sqrt(law.radius_sq(levels, len(levels)))
    return law.backoff(levels, len(levels))


def scaled_rows(
    cov: np.ndarray, active: np.ndarray, law: ErrorLaw, forecast_dt_s: float, horizon: int, cfg: MPCConfig,
    scales: np.ndarray | None = None,
) -> tuple[np.ndarray, float]:  # fmt: skip
    """The slots' covariances ``cov (S, N, 2, 2)`` at the MPC's steps, scaled so that the rows back off
    as ``law`` says at their share of delta (:func:`delta_share`), times ``scales (H,)`` per forecast
    step where the regions adapt (:class:`AdaptiveRegions`), and the rows' ``kappa_row``."""
    kap = row_kappa(cfg, int(active.sum()))
    if kap <= 0 or not active.any():
        return cov, kap
    levels = np.full(horizon, 1.0 - cfg.delta * delta_share(cfg, int(active.sum())))
    f = cov_factors(law, levels, cfg.chance_rows, kap)
    if scales is not None:
        per_forecast_step = np.asarray(scales)[np.minimum(np.arange(horizon), len(scales) - 1)]
        f = (np.ones(horizon) if f is None else f) * per_forecast_step**2
    if f is None:
        return cov, kap
    per_step = np.interp(
        cfg.dt_s * np.arange(1, cfg.horizon + 1), forecast_dt_s * np.arange(1, horizon + 1), f
    )
    return cov * per_step[None, :, None, None], kap


def delta_share(cfg: MPCConfig, n_active: int) -> float:
    """A row's share of delta (``model.row_kappa``'s allocation): 1 / modes, over the active
    pedestrians too for the union bound."""
    share = 1.0 / cfg.modes
    if cfg.risk == "union" and n_active > 0:
        share /= max(n_active // cfg.modes, 1)
    return share


def cov_factors(law: ErrorLaw, levels: np.ndarray, rows: str, kappa_row: float) -> np.ndarray | None:
    """Per forecast step ``(H,)``: what multiplies the covariance so that the Gaussian rows at
    ``kappa_row`` back off as :func:`step_backoffs` says; None when nothing changes (the Gaussian
    along the normal at the row's own level) or the rows have no back-off (``kappa_row = 0``)."""
    if kappa_row <= 0:
        return None
    b = step_backoffs(law, levels, rows)
    if law.form == "gaussian" and rows == "normal" and np.allclose(b, kappa_row):
        return None
    return (b / kappa_row) ** 2


@dataclass
class AdaptiveRegions:
    """Adaptive conformal regions in the loop, one scale per forecast step (``AdaptiveScale``).

    A forecast issued at t for step h resolves at t + h dt: each pedestrian still seen then is a
    miss when outside the region at 1 - delta, times the scale in force for step h when it was
    issued. Each of them is one step of the stream (those resolved together, summed), so the share
    that counts is that of the pedestrian-steps, as the in-loop coverage counts it. The rows back off
    as with fixed regions, times the scale: a scale of 1 is the fixed MPC.
    """

    delta: float
    step: float
    horizon: int
    adapt: AdaptiveScale = field(init=False)
    pending: list[tuple[float, int, np.ndarray, np.ndarray, np.ndarray, float]] = field(init=False)

    def __post_init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        self.adapt = AdaptiveScale(np.full(self.horizon, float(self.delta)), self.step)
        self.pending = []

    @property
    def scales(self) -> np.ndarray:
        """What multiplies each forecast step's region now, ``(H,)``."""
        return self.adapt.scales

    def resolve(self, time_s: float, ids: np.ndarray, positions: np.ndarray, tol_s: float) -> None:
        """Score the forecasts due at ``time_s`` (within ``tol_s``) against the pedestrians ``ids (M,)``
        seen now at ``positions (M, 2)`` (NaN: not seen), and drop those past due."""
        keep = []
        where = {int(i): k for k, i in enumerate(ids)}  # pedestrian id -> row of positions
        for item in self.pending:
            due, h, f_ids, mean, cov, r2 = item
            if due > time_s + tol_s:
                keep.append(item)
                continue
            if due < time_s - tol_s:
                continue  # its moment passed between control steps
            rows = [(j, where[int(i)]) for j, i in enumerate(f_ids) if int(i) in where]
            rows = [(j, k) for j, k in rows if np.isfinite(positions[k]).all()]
            if not rows:
                continue
            j, k = np.array(rows).T
            u, _ = standardise(mean[j], cov[j], positions[k])
            self.adapt.update(float(((u**2).sum(-1) > r2).sum()), len(j), at=h)
        self.pending = keep

    def issue(self, time_s: float, ids: np.ndarray, mean: np.ndarray, cov: np.ndarray, dt_s: float,
              law: ErrorLaw) -> None:  # fmt: skip
        """Remember a forecast ``mean (M, H, 2)``, ``cov (M, H, 2, 2)`` issued now, with each step's
        region at the scale in force now."""
        h = min(mean.shape[1], self.horizon)
        r2 = self.adapt.radius_sq(law)[:h]
        for k in range(h):
            self.pending.append(
                (time_s + (k + 1) * dt_s, k, np.asarray(ids), mean[:, k], cov[:, k], float(r2[k]))
            )
