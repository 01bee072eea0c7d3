"""Forecasts in the loop: the forecasts the planner got against what the pedestrians then did, and
the chance constraints' empirical violation rate."""

from __future__ import annotations

import math
from typing import NoReturn

import numpy as np

from simcrowd.core.errors import ConfigError
from simcrowd.core.types import EpisodeLog
from simcrowd.prediction.forecast_scores import gaussian_nll
from simcrowd.simulation.metrics.geometry import interp_weights
from simcrowd.simulation.metrics.registry import ForecastInLoop


def measure_forecasts(log: EpisodeLog) -> ForecastInLoop:
    """Quality of the forecasts the planner got, against what the pedestrians then did.

    The forecast issued at ``control_time_s[c]`` for a pedestrian, step h (1-based) at
    ``control_time_s[c] + h * dt_s``, is compared with the pedestrian's logged position there,
    interpolated linearly between physics samples; a point counts only where that time lies within
    the log and the pedestrian is present at both neighbouring samples.

    ``forecast_ade_m``: mean displacement of the mean over all such points; ``forecast_fde_m``: mean
    displacement at the last step, over forecasts whose whole horizon counts; ``forecast_nll``: mean
    bivariate Gaussian NLL (nats, ``forecast_scores.gaussian_nll``); ``forecast_cov_1sigma`` /
    ``forecast_cov_2sigma``: fraction of points with squared Mahalanobis distance <= 1 / <= 4 (as
    ``forecast_scores.mahalanobis_sq``, covariance floored at (1 cm)^2) — a
    calibrated 2-D Gaussian gives 1 - exp(-1/2) = 0.393 and 1 - exp(-2) = 0.865; ``forecast_points``:
    the number of points compared. ``forecast_region_cover``: the share of points inside the region
    of the forecast's error law (``Forecast.law``) at the planner's level, 1 - ``cc_delta``, its
    radius times the plan's ``cc_scale_<h>`` per step where the regions adapt;
    ``forecast_region_scale``: the mean of those scales (1 for fixed regions). Both over the control
    steps whose plan reports a ``cc_delta`` above 0. ``cc_violation_rate`` and ``cc_nominal_delta``:
    the empirical chance-constraint violation rate and the planner's delta (see :func:`_chance`),
    NaN where no plan reports a ``cc_delta``. NaN throughout without forecasts.

    Raises ConfigError for a forecast of a pedestrian id that is not in ``log.ped_ids`` or with
    malformed shapes.
    """
    # Forecasts grouped by horizon H (one group in practice): (control step, ids, mean, cov, dt, the
    # region's squared radius per step at the planner's level (H,), NaN where it reports none).
    groups: dict[int, list[tuple[int, np.ndarray, np.ndarray, np.ndarray, float, np.ndarray]]] = {}
    scale_sum = scale_n = 0.0
    for c, entry in enumerate(log.forecasts):
        if entry is None:
            continue
        ids, fc = np.asarray(entry[0]).reshape(-1), entry[1]
        mean, cov = np.asarray(fc.mean, dtype=np.float64), np.asarray(fc.cov, dtype=np.float64)
        if mean.ndim != 3 or mean.shape[0] != len(ids) or mean.shape[2] != 2 or cov.shape != (*mean.shape, 2):
            raise ConfigError(
                f"forecast at control step {c}: expected ped_ids (M,), mean (M, H, 2), cov (M, H, 2, 2); "
                f"found {ids.shape}, {mean.shape}, {cov.shape}"
            )
        if len(ids) and mean.shape[1]:
            info = log.plans[c].info if c < len(log.plans) else {}
            scales = _scales(info, mean.shape[1])
            r2 = np.full(mean.shape[1], np.nan)
            if scales is not None:
                r2 = fc.law.radius_sq(1.0 - info["cc_delta"], mean.shape[1]) * scales**2
                scale_sum += float(scales.sum()) * len(ids)
                scale_n += mean.shape[1] * len(ids)
            groups.setdefault(mean.shape[1], []).append((c, ids, mean, cov, float(fc.dt_s), r2))
    index = _id_index(log)

    n_pts = n_full = 0
    sum_err = sum_fde = sum_nll = 0.0
    in_1sigma = in_2sigma = 0
    in_region = n_region = 0
    n_samples, n_peds = log.ped_positions.shape[:2]
    flat_pos = log.ped_positions.reshape(-1, 2)
    # np.take with flat indices: several times faster than fancy or boolean indexing here.
    for h, items in groups.items():
        steps = np.array([it[0] for it in items])
        dts = np.array([it[4] for it in items])
        # Interpolation weights once per (control step, horizon step), shared by its pedestrians.
        times = log.control_time_s[steps, None] + dts[:, None] * np.arange(1, h + 1)
        i, f, inside = interp_weights(log, times)  # (steps, H)
        step_of = np.repeat(np.arange(len(items)), [len(it[1]) for it in items])
        ids = np.concatenate([it[1] for it in items])
        found, unknown = _columns(index, ids)
        if unknown.any():
            _refuse(items[step_of[int(np.argmax(unknown))]][0], ids[unknown])
        cols = found[:, None]
        mean = np.concatenate([it[2] for it in items]).reshape(-1, 2)  # (N * H, 2)
        cov = np.concatenate([it[3] for it in items]).reshape(-1, 2, 2)
        k = (i[step_of] * n_peds + cols).ravel()  # flat index of sample i, (N * H,)
        truth = np.take(flat_pos, k, axis=0)
        # Between samples, blend in the next one. Forecast steps usually land on samples (w == 0),
        # and then the next sample is neither needed nor looked at (it may be absent).
        w = f[step_of].ravel()
        mid = np.flatnonzero(w)
        if len(mid):
            a = truth[mid]
            nxt = np.minimum(k[mid] + n_peds, n_samples * n_peds - 1)
            truth[mid] = a + w[mid, None] * (np.take(flat_pos, nxt, axis=0) - a)
        valid = inside[step_of].ravel() & ~np.isnan(truth[:, 0])
        full = valid.reshape(-1, h).all(axis=1)  # the whole horizon counts
        idx = np.flatnonzero(valid)
        mu, cv, tv = np.take(mean, idx, axis=0), np.take(cov, idx, axis=0), np.take(truth, idx, axis=0)
        last = np.flatnonzero(full) * h + h - 1
        nll = gaussian_nll(mu, cv, tv)
        # Squared Mahalanobis distance: twice the NLL above its minimum, at the mean. Same covariance
        # floor as gaussian_nll / mahalanobis_sq, and 3x faster than the latter's batched solve.
        m2 = 2.0 * (nll - gaussian_nll(mu, cv, mu))
        n_pts += len(idx)
        n_full += len(last)
        sum_err += float(_norms(mu - tv).sum())
        sum_fde += float(_norms(mean[last] - truth[last]).sum())
        sum_nll += float(nll.sum())
        in_1sigma += int((m2 <= 1.0).sum())
        in_2sigma += int((m2 <= 4.0).sum())
        r2 = np.concatenate([np.broadcast_to(it[5], (len(it[1]), h)) for it in items]).ravel()[idx]
        has = np.isfinite(r2)
        n_region += int(has.sum())
        in_region += int((m2[has] <= r2[has]).sum())
    violation_rate, nominal_delta = _chance(log, index)
    return ForecastInLoop(
        forecast_ade_m=sum_err / n_pts if n_pts else math.nan,
        forecast_fde_m=sum_fde / n_full if n_full else math.nan,
        forecast_nll=sum_nll / n_pts if n_pts else math.nan,
        forecast_cov_1sigma=in_1sigma / n_pts if n_pts else math.nan,
        forecast_cov_2sigma=in_2sigma / n_pts if n_pts else math.nan,
        forecast_points=float(n_pts),
        forecast_region_cover=in_region / n_region if n_region else math.nan,
        forecast_region_scale=scale_sum / scale_n if scale_n else math.nan,
        cc_violation_rate=violation_rate,
        cc_nominal_delta=nominal_delta,
    )


def _scales(info: dict[str, float], horizon: int) -> np.ndarray | None:
    """What multiplies the radius of the regions a plan reports, per forecast step ``(horizon,)``;
    None without a risk."""
    if not info.get("cc_delta", 0.0) > 0:
        return None
    if "cc_scale_1" in info:
        got = [info[f"cc_scale_{h}"] for h in range(1, horizon + 1) if f"cc_scale_{h}" in info]
        return np.array(got + [got[-1]] * (horizon - len(got)))
    return np.ones(horizon)


def _chance(log: EpisodeLog, index: tuple[np.ndarray, np.ndarray]) -> tuple[float, float]:
    """Empirical chance-constraint violation rate in the loop, beside the nominal delta.

    For every control step whose plan reports ``cc_delta`` (with ``cc_radius_m``, ``path_dt_s`` and
    ``cc_slots``), every planned position k and every pedestrian the planner constrained (the
    ``cc_slots`` observed ones nearest the robot, as the MPC fills its slots): a violation when the
    pedestrian's actual position at that time is within ``cc_radius_m`` of the planned position.
    Rows whose time falls outside the log or whose pedestrian is absent are not counted. Returns
    ``(cc_violation_rate, cc_nominal_delta)``, NaN where nothing counts; raises ConfigError for a
    forecast of a pedestrian id not in ``log.ped_ids`` (which would otherwise be measured against
    some other pedestrian's track).
    """
    rows = hits = 0
    deltas = []
    for c, plan in enumerate(log.plans[: len(log.control_time_s)]):
        info = plan.info
        entry = log.forecasts[c] if c < len(log.forecasts) else None
        if "cc_delta" not in info or entry is None or len(plan.path) == 0 or len(entry[0]) == 0:
            continue
        deltas.append(info["cc_delta"])
        ids = np.asarray(entry[0]).reshape(-1)
        cols, unknown = _columns(index, ids)
        if unknown.any():
            _refuse(c, ids[unknown])
        t_c = log.control_time_s[c]
        i0, _, _ = interp_weights(log, np.array([t_c]))
        now = log.ped_positions[i0[0], cols]
        slots = int(info.get("cc_slots", len(ids)))
        near = np.argsort(np.linalg.norm(now - log.robot_pose[i0[0], :2], axis=1), kind="stable")[:slots]
        cols = cols[near]
        times = t_c + info.get("path_dt_s", 0.0) * np.arange(1, len(plan.path) + 1)
        i, f, inside = interp_weights(log, times)
        a, b = (
            log.ped_positions[i][:, cols],
            log.ped_positions[np.minimum(i + 1, len(log.time_s) - 1)][:, cols],
        )
        actual = a + f[:, None, None] * (b - a) if f.any() else a  # (N, M, 2)
        gap = np.linalg.norm(actual - np.asarray(plan.path)[:, None, :2], axis=-1)
        ok = inside[:, None] & np.isfinite(gap)
        rows += int(ok.sum())
        hits += int((ok & (gap < info["cc_radius_m"])).sum())
    return (hits / rows if rows else math.nan, float(np.mean(deltas)) if deltas else math.nan)


def _id_index(log: EpisodeLog) -> tuple[np.ndarray, np.ndarray]:
    """``log.ped_ids``' stable sort order and the sorted ids, for :func:`_columns`."""
    order = np.argsort(log.ped_ids, kind="stable")
    return order, log.ped_ids[order]


def _columns(index: tuple[np.ndarray, np.ndarray], ids: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Columns of pedestrian ``ids (N,)`` in ``log.ped_ids`` and which of them are not there, (N,) each
    (the column of an unknown id is meaningless)."""
    order, sorted_ids = index
    pos = np.clip(np.searchsorted(sorted_ids, ids), 0, max(len(sorted_ids) - 1, 0))
    unknown = np.ones(len(ids), dtype=bool) if len(sorted_ids) == 0 else sorted_ids[pos] != ids
    return order[pos], unknown


def _refuse(step: int, unknown_ids: np.ndarray) -> NoReturn:
    raise ConfigError(
        f"forecast at control step {step}: pedestrian ids {np.unique(unknown_ids).tolist()} "
        "are not in log.ped_ids"
    )


def _norms(v: np.ndarray) -> np.ndarray:
    """Euclidean norms of the rows of ``v (N, 2)``; faster than np.linalg.norm or np.hypot."""
    sq = v * v
    return np.sqrt(sq[:, 0] + sq[:, 1])
