"""Fitting a forecast's error law on validation windows (``simcrowd.core.laws``), and the K-sample
mixture the laws are compared with.

Everything here takes the standardised errors of a calibrated Gaussian forecast: ``u (S, H, 2)``
with ``u = L^-1 (truth - mean)``, ``L L^T = Sigma`` (:func:`standardise`), so a law's fit never
sees the test scene.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy import special

from simcrowd.core.errors import ConfigError
from simcrowd.core.laws import ADAPTIVE_SCALE_MAX, CONFORMAL_LEVELS, ErrorLaw

COV_FLOOR_M2 = 1e-4  # as forecast_scores.gaussian_nll: (1 cm)^2 on each variance
DOF_RANGE = (0.2, 200.0)  # degrees of freedom searched; a best fit on either end has not converged
SCALE_RANGE = (1e-3, 1e3)
# Directions (in the standardised frame) whose projections pool into a conformal law's back-off
# table: the error's spread along a constraint's normal, whatever the normal.
PROJECTIONS = 8
MIXTURE_SPREAD_RANGE_M = (0.005, 5.0)


def standardise(mean: np.ndarray, cov: np.ndarray, truth: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``u (..., 2)`` with ``u = L^-1 (truth - mean)`` under ``cov + floor`` (Cholesky ``L``), and the
    log-determinant ``(...)`` of that covariance."""
    c = np.asarray(cov, dtype=np.float64) + COV_FLOOR_M2 * np.eye(2)
    a, b, e = c[..., 0, 0], c[..., 0, 1], c[..., 1, 1]
    l11 = np.sqrt(a)
    l21 = b / l11
    l22 = np.sqrt(np.maximum(e - l21 * l21, 1e-300))
    d = np.asarray(truth, dtype=np.float64) - mean
    u0 = d[..., 0] / l11
    u1 = (d[..., 1] - l21 * u0) / l22
    return np.stack([u0, u1], axis=-1), 2.0 * (np.log(l11) + np.log(l22))


def _t_loglik(r2: np.ndarray, nu: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Mean log density (without the covariance's determinant) of ``r2 (S,)`` under bivariate t
    laws of candidate ``nu, c (G,)``: ``(G,)``."""
    nu, c = nu[:, None], c[:, None]
    return (
        special.gammaln(0.5 * (nu + 2)) - special.gammaln(0.5 * nu) - np.log(nu * math.pi * c**2)
        - 0.5 * (nu + 2) * np.log1p(r2[None] / (nu * c**2))
    ).mean(axis=1)  # fmt: skip


def fit_student_t(u: np.ndarray, *, where: str = "student-t fit") -> ErrorLaw:
    """Per step, the degrees of freedom and scale of the bivariate Student-t of maximum likelihood
    for the standardised errors ``u (S, H, 2)``: a log-spaced grid, refined three times around its
    best point. Gaussian errors take the largest dof searched; a best fit on the smallest, or on
    either edge of ``SCALE_RANGE``, has not converged: ConfigError naming ``where`` and the step."""
    r2 = (u**2).sum(-1)
    dofs, scales = [], []
    for h in range(r2.shape[1]):
        x = r2[:, h]
        lo = np.log([DOF_RANGE[0], SCALE_RANGE[0]])
        hi = np.log([DOF_RANGE[1], SCALE_RANGE[1]])
        for _ in range(4):
            g_nu, g_c = np.meshgrid(np.linspace(lo[0], hi[0], 25), np.linspace(lo[1], hi[1], 25))
            ll = _t_loglik(x, np.exp(g_nu.ravel()), np.exp(g_c.ravel()))
            best = np.array([g_nu.ravel()[ll.argmax()], g_c.ravel()[ll.argmax()]])
            width = (hi - lo) / 6
            lo, hi = (
                np.maximum(best - width, np.log([DOF_RANGE[0], SCALE_RANGE[0]])),
                np.minimum(best + width, np.log([DOF_RANGE[1], SCALE_RANGE[1]])),
            )
        nu, c = np.exp(best)
        # Up against the largest dof is the Gaussian limit, a fit like any other; against the
        # smallest, or a scale's edge, the likelihood was still rising.
        if not (nu > DOF_RANGE[0] * 1.01 and SCALE_RANGE[0] * 1.01 < c < SCALE_RANGE[1] / 1.01):
            raise ConfigError(
                f"{where}: step {h + 1}: the degrees-of-freedom fit did not converge "
                f"(best dof {nu:.3g}, scale {c:.3g} on the edge of dof {DOF_RANGE}, scale {SCALE_RANGE})"
            )
        dofs.append(float(f"{nu:.6g}"))
        scales.append(float(f"{c:.6g}"))
    return ErrorLaw("student_t", dof=tuple(dofs), scale=tuple(scales), n_fit=int(r2.shape[0]))


def conformal_quantiles(scores: np.ndarray, n: int) -> np.ndarray:
    """Split-conformal quantiles of ``scores (N,)`` at ``CONFORMAL_LEVELS``: at level g the
    ``ceil((n + 1) g)``-th smallest of n exchangeable scores (the largest when that rank exceeds n),
    which holds a new score with probability at least g (for g up to n / (n + 1); above, the largest
    score, with no such guarantee). Pooled scores (N a multiple of n) take the
    same share of their sorted values."""
    s = np.sort(scores)
    rank = np.minimum(np.ceil((n + 1) * np.asarray(CONFORMAL_LEVELS)), n) / n  # a share of the n
    idx = np.clip(np.ceil(rank * len(s)).astype(int) - 1, 0, len(s) - 1)
    return np.maximum.accumulate(s[idx])


def fit_conformal(u: np.ndarray) -> ErrorLaw:
    """Per step, split-conformal tables of the standardised errors ``u (S, H, 2)``: ``|u|^2`` (the
    region) and ``e . u`` pooled over ``PROJECTIONS`` directions (the back-off)."""
    n, h = u.shape[:2]
    if n == 0:
        raise ConfigError("conformal fit: expected standardised errors of one pedestrian or more, found none")
    ang = np.pi * np.arange(PROJECTIONS) * 2 / PROJECTIONS
    e = np.stack([np.cos(ang), np.sin(ang)], axis=-1)  # (D, 2)
    region, along = [], []
    for k in range(h):
        region.append(tuple(float(f"{v:.6g}") for v in conformal_quantiles((u[:, k] ** 2).sum(-1), n)))
        along.append(tuple(float(f"{v:.6g}") for v in conformal_quantiles((u[:, k] @ e.T).ravel(), n)))
    return ErrorLaw("conformal", region_sq=tuple(region), along=tuple(along), n_fit=int(n))


def mixture_log_pdf(samples: np.ndarray, spread_m: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Log density ``(S, H)`` at ``x (S, H, 2)`` of the equal-weight mixture of isotropic Gaussians of
    standard deviation ``spread_m (H,)`` around each of the K samples ``samples (S, K, H, 2)``."""
    d2 = ((samples - x[:, None]) ** 2).sum(-1)  # (S, K, H)
    var = np.asarray(spread_m, dtype=np.float64) ** 2
    lk = -0.5 * d2 / var - np.log(2 * math.pi * var)
    return special.logsumexp(lk, axis=1) - math.log(samples.shape[1])


def fit_mixture_spread(samples: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """Per step ``(H,)``: the per-sample spread (m) of maximum likelihood for ``truth (S, H, 2)`` under
    the mixture of ``samples (S, K, H, 2)`` (golden-section search on the log spread)."""
    lo, hi = np.log(MIXTURE_SPREAD_RANGE_M[0]), np.log(MIXTURE_SPREAD_RANGE_M[1])
    a = np.full(truth.shape[1], lo)
    b = np.full(truth.shape[1], hi)
    g = (math.sqrt(5) - 1) / 2

    def nll(ls: np.ndarray) -> np.ndarray:
        return -mixture_log_pdf(samples, np.exp(ls), truth).mean(0)

    c, d = b - g * (b - a), a + g * (b - a)
    fc, fd = nll(c), nll(d)
    for _ in range(40):
        left = fc < fd
        b = np.where(left, d, b)
        a = np.where(left, a, c)
        c, d = b - g * (b - a), a + g * (b - a)
        fc, fd = nll(c), nll(d)
    return np.exp(0.5 * (a + b))


def mixture_coverage(
    samples: np.ndarray, spread_m: np.ndarray, truth: np.ndarray, levels: np.ndarray, *, draws: int = 200,
    rng: np.random.Generator,
) -> np.ndarray:  # fmt: skip
    """Whether ``truth (S, H, 2)`` lies in the mixture's highest-density region at each of ``levels
    (L,)``: ``(S, H, L)``. The region's density threshold at level p is the (1 - p)-quantile of the
    density at ``draws`` points drawn from the mixture itself."""
    s, k = samples.shape[:2]
    pick = rng.integers(k, size=(s, draws))
    centres = samples[np.arange(s)[:, None], pick]  # (S, R, H, 2)
    pts = centres + rng.standard_normal(centres.shape) * np.asarray(spread_m)[None, None, :, None]
    dens = np.stack(
        [mixture_log_pdf(samples, spread_m, pts[:, r]) for r in range(draws)], axis=1
    )  # (S, R, H)
    tau = np.quantile(dens, 1.0 - np.asarray(levels), axis=1)  # (L, S, H)
    own = mixture_log_pdf(samples, spread_m, truth)  # (S, H)
    return np.moveaxis(own[None] >= tau, 0, -1)


@dataclass
class AdaptiveScale:
    """Adaptive conformal regions by quantile tracking (Angelopoulos, Candès & Tibshirani, NeurIPS
    2023): each region is its law's own at level ``1 - miss_rate`` with its radius times a scale, one
    per entry of ``miss_rate`` (a forecast step, or a level and a step; leading axes may also run
    several ``step`` sizes side by side, ``step`` then broadcasting against an entry's leading axes).

    The tracker runs on the log of the scale: each pedestrian scored moves its entry's log-scale by
    ``step * (miss - miss_rate)``, so a miss widens the region by the factor ``exp(step * (1 -
    miss_rate))`` and a hold narrows it by ``exp(-step * miss_rate)``. Regions that miss more often
    than ``miss_rate`` widen, those that never miss narrow, and in the long run the share of misses
    approaches ``miss_rate`` whatever the law (their Prop. 1 holds for any score, here the log of a
    pedestrian's standardised error over the law's radius, when it is bounded). In the log a step is
    relative: a region half what the errors need and one twice it adapt equally fast, where a step in
    the scale itself is too slow for a large mismatch on a short stream (a test scene of 181
    pedestrians per step) or too coarse for a small one. This is Gibbs & Candès's adaptive conformal
    inference (NeurIPS 2021) moved from the level to the radius: a run of misses grows a region by a
    factor per miss, where moving the level toward 1 grows it as the law's tail does, without bound
    at level 1 (a Student-t's radius at 0.999 is tens of sigmas). The regions use the scale up to
    ``core.laws.ADAPTIVE_SCALE_MAX`` while the log-scale itself moves freely, as the guarantee needs.
    """

    miss_rate: np.ndarray
    step: float | np.ndarray
    log_scale: np.ndarray = field(init=False)
    _base: tuple[ErrorLaw, np.ndarray] | None = field(init=False, default=None, repr=False)

    def __post_init__(self) -> None:
        self.miss_rate = np.asarray(self.miss_rate, dtype=np.float64)
        self.log_scale = np.zeros_like(self.miss_rate)

    @property
    def scales(self) -> np.ndarray:
        """What multiplies each region's radius now (the shape of ``miss_rate``)."""
        return np.exp(np.minimum(self.log_scale, np.log(ADAPTIVE_SCALE_MAX)))

    def radius_sq(self, law: ErrorLaw) -> np.ndarray:
        """The adapted regions' squared Mahalanobis radii now, the shape of ``miss_rate`` (its last axis
        the forecast steps)."""
        if self._base is None or self._base[0] is not law:  # the law's own radii, kept: they never move
            rate = self.miss_rate.reshape(-1, self.miss_rate.shape[-1])
            base = np.stack([law.radius_sq(1.0 - r, len(r)) for r in rate]).reshape(self.miss_rate.shape)
            self._base = (law, base)
        return self._base[1] * self.scales**2

    def update(self, misses: np.ndarray | float, count: float, at: int) -> None:
        """Score ``count`` pedestrians of forecast step ``at`` (the last axis), ``misses`` of them
        outside their regions."""
        self.log_scale[..., at] += self.step * (np.asarray(misses) - count * self.miss_rate[..., at])


def online_coverage(
    r2: np.ndarray,
    window: np.ndarray,
    present: np.ndarray,
    law: ErrorLaw,
    levels: np.ndarray,
    steps: Sequence[float],
) -> np.ndarray:
    """Coverage ``(K, H, L)`` of regions that adapt online (:class:`AdaptiveScale`, as the MPC's
    ``adaptive_step``), one target level of ``levels (L,)`` at a time, for each of ``steps (K,)``
    (run side by side, in one pass over the windows).

    ``r2 (S, H)``: each pedestrian's squared standardised error per step; ``window (S,)`` its
    window; ``present (W,)`` each window's present, in forecast steps (windows of one scene share a
    clock; scenes' clocks apart). Windows are taken in the order of their present; the forecast of
    a window's step h is scored once its moment has come (``present + h + 1``), never earlier, so no
    window's region is set by its own or a later truth. Each pedestrian scored moves that step's
    log-scale by ``step * (miss - (1 - level))``.
    """
    h = r2.shape[1]
    rate = np.repeat((1.0 - np.asarray(levels, dtype=np.float64))[:, None], h, axis=1)  # (L, H)
    adapt = AdaptiveScale(np.broadcast_to(rate, (len(steps), *rate.shape)).copy(), np.asarray(steps)[:, None])
    rows = np.split(np.arange(len(r2)), np.cumsum(np.bincount(window, minlength=len(present)))[:-1])
    due: list[list[tuple[float, np.ndarray, int]]] = [[] for _ in range(h)]  # per step, FIFO by moment
    heads = [0] * h
    inside_sum = np.zeros((len(steps), h, len(levels)))
    count = 0
    for i in np.argsort(present, kind="stable"):
        now = present[i]
        for k in range(h):
            q = due[k]
            while heads[k] < len(q) and q[heads[k]][0] <= now:
                adapt.update(q[heads[k]][1], q[heads[k]][2], at=k)
                heads[k] += 1
        idx = rows[i]
        if len(idx) == 0:
            continue
        inside = r2[idx][:, None, None, :] <= adapt.radius_sq(law)[None]  # (m, K, L, H)
        held = inside.sum(0)  # (K, L, H)
        inside_sum += held.swapaxes(1, 2)
        count += len(idx)
        misses = len(idx) - held
        for k in range(h):
            due[k].append((now + k + 1, misses[..., k], len(idx)))
    return 100 * inside_sum / max(count, 1)
