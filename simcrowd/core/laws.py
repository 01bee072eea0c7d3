"""The law of a forecast's errors around its Gaussian: regions at any level, back-offs along any
direction.

A forecast gives each pedestrian and step a mean ``mu`` and covariance ``Sigma``. Its error law says
how the standardised error ``u = L^-1 (x - mu)`` (``L L^T = Sigma``) is spread, per step:

- ``gaussian``: ``u`` standard normal (the paper's form);
- ``student_t``: ``u`` bivariate Student-t with ``dof`` degrees of freedom and scale ``scale`` (the
  heavy tails of Social-PEC's errors: a Gaussian's 1- and 2-sigma coverages cannot both match);
- ``conformal``: split-conformal quantiles, per step, of ``|u|^2`` (the region) and of ``e . u`` over
  directions ``e`` (the back-off), fitted on validation windows.

Two questions are asked of a law at a level ``p`` in (0, 1), both without a new forward pass:
``radius_sq(p)``, the squared Mahalanobis radius of the ellipse that holds the truth with
probability ``p``; and ``backoff(p)``, the ``p``-quantile of ``a^T (x - mu) / sqrt(a^T Sigma a)`` for a
unit vector ``a``, which is what a chance constraint linearised along ``a`` needs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy import special, stats

from simcrowd.core.errors import ConfigError, UnknownNameError

FORMS = ("gaussian", "student_t", "conformal")
# The largest scale adaptive regions use, a multiple of the law's own region at the target level
# (``simcrowd.prediction.error_laws.AdaptiveScale``): it keeps an adapted back-off finite, far above
# the mean scales the uncertainty studies adapt to.
ADAPTIVE_SCALE_MAX = 10.0
# Levels of a conformal law's quantile tables (interpolated linearly between, 0 at level 0).
CONFORMAL_LEVELS: tuple[float, ...] = (*(round(0.01 * k, 2) for k in range(1, 99)), 0.99, 0.995, 0.999)


def check_level(p: float, what: str = "level") -> float:
    """``p`` as a float in (0, 1), else one ConfigError line."""
    if isinstance(p, bool) or not isinstance(p, (int, float)) or not 0.0 < float(p) < 1.0:
        raise ConfigError(f"{what}: expected a probability in (0, 1), found {p!r}")
    return float(p)


def check_levels(p: float | np.ndarray, horizon: int) -> np.ndarray:
    """``p`` (one level, or one per step) as levels ``(horizon,)`` in (0, 1), else one ConfigError line."""
    if np.ndim(p) == 0:
        return np.full(horizon, check_level(p))  # type: ignore[arg-type]
    q = np.asarray(p, dtype=np.float64)
    if q.shape != (horizon,) or not ((q > 0) & (q < 1)).all():
        raise ConfigError(
            f"level: expected {horizon} probabilities in (0, 1), found {np.round(q, 4).tolist()}"
        )
    return q


@dataclass(frozen=True)
class ErrorLaw:
    """A forecast's error law (see the module). Per-step rows; steps past the last take the last."""

    form: str = "gaussian"
    dof: tuple[float, ...] = ()
    scale: tuple[float, ...] = ()
    region_sq: tuple[tuple[float, ...], ...] = ()
    along: tuple[tuple[float, ...], ...] = ()
    # Pedestrians behind the conformal tables (the n of the finite-sample rank), for the report.
    n_fit: int = field(default=0, compare=False)

    def __post_init__(self) -> None:
        if self.form not in FORMS:
            raise UnknownNameError("error law", self.form, FORMS)
        if self.form == "student_t":
            if not self.dof or len(self.dof) != len(self.scale):
                raise ConfigError(
                    f"ErrorLaw student_t: expected dof and scale per step, found {self.dof!r}, {self.scale!r}"
                )
            if not all(math.isfinite(v) and v > 0 for v in (*self.dof, *self.scale)):
                raise ConfigError(
                    f"ErrorLaw student_t: expected positive dof and scale, found {self.dof!r}, {self.scale!r}"
                )
        if self.form == "conformal":
            n = len(CONFORMAL_LEVELS)
            rows = (*self.region_sq, *self.along)
            if not self.region_sq or len(self.region_sq) != len(self.along) or any(len(r) != n for r in rows):
                raise ConfigError(
                    f"ErrorLaw conformal: expected region_sq and along rows of {n} quantiles per step"
                )
            if any(np.any(np.diff(r) < 0) for r in rows):
                raise ConfigError("ErrorLaw conformal: quantile rows must not decrease with the level")

    def _rows(self, values: tuple, horizon: int) -> np.ndarray:
        a = np.asarray(values, dtype=np.float64)
        return a[np.minimum(np.arange(horizon), len(a) - 1)]

    def _table(self, table: tuple, p: np.ndarray, horizon: int, at_zero: float | None) -> np.ndarray:
        """Each step's row of ``table`` interpolated at its level ``p (H,)``; level 0 maps to
        ``at_zero`` (None: the row's first value)."""
        if p.max() > CONFORMAL_LEVELS[-1]:
            raise ConfigError(
                f"conformal law: level {p.max():g} is beyond its table's last level {CONFORMAL_LEVELS[-1]}"
            )
        rows = self._rows(table, horizon)  # (H, L)
        levels = np.r_[0.0, CONFORMAL_LEVELS]
        return np.array(
            [
                np.interp(q, levels, np.r_[r[0] if at_zero is None else at_zero, r])
                for q, r in zip(p, rows, strict=True)
            ]
        )

    def radius_sq(self, p: float | np.ndarray, horizon: int) -> np.ndarray:
        """Per step ``(horizon,)``: the squared Mahalanobis radius (in ``Sigma``'s units) of the ellipse
        that holds the truth with probability ``p`` (one level, or one per step ``(horizon,)``)."""
        q = check_levels(p, horizon)
        if self.form == "gaussian":
            return -2.0 * np.log1p(-q)
        if self.form == "student_t":
            nu, c = self._rows(self.dof, horizon), self._rows(self.scale, horizon)
            return c**2 * nu * ((1.0 - q) ** (-2.0 / nu) - 1.0)
        return self._table(self.region_sq, q, horizon, 0.0)

    def backoff(self, p: float | np.ndarray, horizon: int) -> np.ndarray:
        """Per step ``(horizon,)``: the ``p``-quantile of the error along any unit direction, in that
        direction's standard deviations (``Phi^-1(p)`` for the Gaussian); ``p`` as for ``radius_sq``."""
        q = check_levels(p, horizon)
        if self.form == "gaussian":
            return math.sqrt(2.0) * special.erfinv(2.0 * q - 1.0)
        if self.form == "student_t":
            nu, c = self._rows(self.dof, horizon), self._rows(self.scale, horizon)
            return c * stats.t.ppf(q, nu)
        if q.min() < 0.5:
            raise ConfigError(
                f"conformal error law: back-off at level {q.min():g}: expected a level of 0.5 or more"
            )
        return self._table(self.along, q, horizon, None)

    def log_pdf(self, maha_sq: np.ndarray, log_det: np.ndarray) -> np.ndarray:
        """Log density of points at squared Mahalanobis distance ``maha_sq (..., H)`` from the mean, with
        ``log_det (..., H)`` the log-determinant of ``Sigma``; NaN for the conformal law (it has none)."""
        h = maha_sq.shape[-1]
        if self.form == "gaussian":
            return -0.5 * maha_sq - 0.5 * log_det - math.log(2 * math.pi)
        if self.form == "student_t":
            nu, c = self._rows(self.dof, h), self._rows(self.scale, h)
            return (
                special.gammaln(0.5 * (nu + 2)) - special.gammaln(0.5 * nu) - np.log(nu * math.pi * c**2)
                - 0.5 * log_det - 0.5 * (nu + 2) * np.log1p(maha_sq / (nu * c**2))
            )  # fmt: skip
        return np.full(np.shape(maha_sq), np.nan)

    def to_dict(self) -> dict:
        return {"form": self.form, "dof": list(self.dof), "scale": list(self.scale),
                "region_sq": [list(r) for r in self.region_sq], "along": [list(r) for r in self.along],
                "n_fit": self.n_fit}  # fmt: skip

    @classmethod
    def from_dict(cls, d: dict, *, where: str = "error law") -> ErrorLaw:
        try:
            return cls(
                form=str(d.get("form", "gaussian")),
                dof=tuple(float(v) for v in d.get("dof", ())),
                scale=tuple(float(v) for v in d.get("scale", ())),
                region_sq=tuple(tuple(float(v) for v in r) for r in d.get("region_sq", ())),
                along=tuple(tuple(float(v) for v in r) for r in d.get("along", ())),
                n_fit=int(d.get("n_fit", 0)),
            )
        except (TypeError, ValueError, AttributeError) as e:
            raise ConfigError(f"{where}: expected an error law's fields, found {d!r} ({e})") from None
        except ConfigError as e:
            raise ConfigError(f"{where}: {e}") from None


GAUSSIAN = ErrorLaw()
