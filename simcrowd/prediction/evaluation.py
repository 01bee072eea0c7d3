"""Leave-one-out evaluation of predictors on the ETH/UCY test windows.

Best-of-K ADE/FDE in both conventions (per pedestrian, per scene), the Gaussian NLL of the truth
under the forecast's K-sample Gaussians, Social-NCE's collision rate (COL) of the sampled joint
forecasts and of the ground truth, and per-step calibration (1/2-sigma coverage, NLL, a reliability
grid) of the deterministic and the K-sample Gaussian forecasts, per fold and averaged over the folds.
Also the fit of Social-PEC's covariance calibration on validation windows (``fit_cov_calibration``).
"""

from __future__ import annotations

import dataclasses
import math
import multiprocessing
import os
import sys
import time
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm import tqdm

from simcrowd.core.errors import ConfigError, UnknownNameError
from simcrowd.core.interfaces import Predictor
from simcrowd.core.laws import FORMS as LAW_FORMS
from simcrowd.core.laws import GAUSSIAN, ErrorLaw
from simcrowd.core.timebase import DT_S, OBS_LEN, PRED_LEN
from simcrowd.core.types import Forecast, History
from simcrowd.prediction.data import FOLDS, Windows, check_fold, load_split, subset_windows
from simcrowd.prediction.error_laws import (
    fit_conformal,
    fit_mixture_spread,
    fit_student_t,
    mixture_coverage,
    mixture_log_pdf,
    online_coverage,
    standardise,
)
from simcrowd.prediction.forecast_scores import (
    COL_INTERP,
    COL_RADIUS_M,
    COL_STEPS,
    best_of_k,
    chi2_2dof_radius_sq,
    collisions,
    displacement_errors,
    expected_sample_coverage,
    gaussian_nll,
    mahalanobis_sq,
)
from simcrowd.prediction.predictors.registry import (
    SOCIAL_PEC_LAWS,
    SocialPEC,
    make_predictor,
    predictor_plugin,
)
from simcrowd.prediction.predictors.social_pec import (
    SocialPECConfig,
    SocialPECNet,
    check_inference,
    ego_frames,
    finite_k_factor,
)

METRICS = ("ade_ped", "fde_ped", "ade_scene", "fde_scene", "nll", "col_pct", "col_scene_pct")
# Calibration forms: the deterministic forecast (n_samples = 0, mean and cov as returned) and the
# Gaussian returned with K samples: their moment-matched Gaussian (Social-PEC's calibrated).
FORMS = ("deterministic", "sampled")
RELIABILITY_LEVELS = np.round(np.arange(0.1, 1.0, 0.1), 1)  # (L,) nominal coverage of the plot's grid
TABLE_STEPS = (1, 4, 8, 12)
# Levels at which each error law's regions are checked (``regions``), and the pedestrians the
# K-sample mixture's highest-density regions are estimated on (evenly spread; its threshold needs
# draws from the mixture, 100 per pedestrian and step).
REGION_LEVELS = (0.5, 0.8, 0.9, 0.95, 0.99)
# Adaptive regions over the test windows (``online_coverage``): each scored pedestrian's move of its
# region's log-scale. The default is the step of the sweep picked by the least worst deviation over
# four folds, for four of the five folds left out (``bench/error_laws.py`` makes the choice per fold).
ADAPTIVE_STEP = 0.2
ADAPTIVE_STEP_SWEEP = (0.03, 0.05, 0.1, 0.2, 0.3, 0.5)
MIXTURE_COVERAGE_PEDS = 2000  # prediction steps the text table and the plot show (1-based)
# Social-NCE's COL (qiyan98/social-nce-stgcnn README, five-fold average, %), the reference for ours.
COL_REFERENCE_PCT = {"Social-STGCNN (released weights)": 4.70, "Social-STGCNN + Social-NCE": 2.96}
# Bound on (pair count x samples) per forecast call, so memory stays near a few hundred MB on the
# densest Univ windows.
PAIR_BUDGET = 40_000


def window_batches(w: Windows, n_samples: int) -> list[tuple[int, int]]:
    """Consecutive window ranges ``[a, b)`` whose pairs x samples stay within ``PAIR_BUDGET``."""
    sizes = np.diff(w.offsets)
    cost = sizes * (sizes - 1) * max(n_samples, 1) + sizes
    out, a, acc = [], 0, 0
    for i, c in enumerate(cost):
        if acc and acc + c > PAIR_BUDGET:
            out.append((a, i))
            a, acc = i, 0
        acc += int(c)
    if a < len(cost):
        out.append((a, len(cost)))
    return out


def calibration(mean: np.ndarray, cov: np.ndarray, truth: np.ndarray) -> dict[str, list[Any]]:
    """Per-step calibration of Gaussians ``mean (M, H, 2)``, ``cov (M, H, 2, 2)`` against ``truth (M, H, 2)``.

    ``cover_1sigma_pct``, ``cover_2sigma_pct`` (H,): share of the truth inside the 1- and 2-sigma
    ellipses (squared Mahalanobis distance <= 1 resp. 4; nominal 39.3 % and 86.5 %); ``nll`` (H,) in
    nats; ``reliability_pct`` (H, L): coverage of the ellipse holding ``RELIABILITY_LEVELS``.
    """
    maha = mahalanobis_sq(mean, cov, truth)  # (M, H)
    inside = maha[..., None] <= chi2_2dof_radius_sq(RELIABILITY_LEVELS)  # (M, H, L)
    return {
        "cover_1sigma_pct": (100 * (maha <= 1).mean(0)).tolist(),
        "cover_2sigma_pct": (100 * (maha <= 4).mean(0)).tolist(),
        "nll": gaussian_nll(mean, cov, truth).mean(0).tolist(),
        "reliability_pct": (100 * inside.mean(0)).tolist(),
    }


def window_clock(w: Windows) -> np.ndarray:
    """Each window's present ``(W,)`` in forecast steps: its last observed frame over its scene's frame
    step, scenes' clocks set far apart (for ``online_coverage``)."""
    start = np.asarray(w.start_frame, dtype=np.float64)
    scenes = np.array(w.scene)
    out = np.zeros(len(start))
    for j, name in enumerate(sorted(set(w.scene))):
        on = scenes == name
        frames = np.unique(start[on])
        step = float(np.diff(frames).min()) if len(frames) > 1 else 1.0
        out[on] = start[on] / step + (OBS_LEN - 1) + j * 1e9
    return out


def regions(
    mean: np.ndarray,
    cov: np.ndarray,
    truth: np.ndarray,
    laws: dict[str, ErrorLaw],
    clock: tuple[np.ndarray, np.ndarray] | None = None,
) -> dict[str, dict[str, Any]]:
    """Per error law: ``cover_pct (H, L)``, the share of ``truth (M, H, 2)`` inside the law's region at
    each of ``REGION_LEVELS``; ``nll (H,)`` (nats; None for the conformal law, which has no density);
    ``worst_dev_pt``, the largest |coverage - nominal| over steps and levels (points). With ``clock``
    (each pedestrian's window, each window's present: ``window_clock``) also ``"<law> adaptive"``:
    the same regions with their scales adapted online over the windows (``online_coverage``, step
    ``ADAPTIVE_STEP``), with ``worst_dev_pt_at_step``, the worst deviation at each step of
    ``ADAPTIVE_STEP_SWEEP``."""
    u, log_det = standardise(mean, cov, truth)
    r2 = (u**2).sum(-1)  # (M, H)
    h = r2.shape[1]
    nominal = 100 * np.asarray(REGION_LEVELS)
    out = {}
    for name, law in laws.items():
        radius = np.stack([law.radius_sq(p, h) for p in REGION_LEVELS], axis=-1)  # (H, L)
        cover = 100 * (r2[..., None] <= radius[None]).mean(0)
        nll = -law.log_pdf(r2, log_det).mean(0)
        out[name] = {
            "cover_pct": cover.round(2).tolist(),
            "nll": None if np.isnan(nll).any() else nll.round(4).tolist(),
            "worst_dev_pt": round(float(np.abs(cover - nominal).max()), 2),
        }
    if clock is not None:
        steps = sorted({ADAPTIVE_STEP, *ADAPTIVE_STEP_SWEEP})
        for name, law in laws.items():
            swept = online_coverage(r2, clock[0], clock[1], law, np.asarray(REGION_LEVELS), steps)
            covers = dict(zip(steps, swept, strict=True))
            worst = {step: round(float(np.abs(c - nominal).max()), 2) for step, c in covers.items()}
            out[f"{name} adaptive"] = {
                "cover_pct": covers[ADAPTIVE_STEP].round(2).tolist(),
                "nll": None,
                "worst_dev_pt": worst[ADAPTIVE_STEP],
                "worst_dev_pt_at_step": {f"{s:g}": worst[s] for s in ADAPTIVE_STEP_SWEEP},
            }
    return out


def mixture_regions(
    samples: np.ndarray, spread_m: np.ndarray, truth: np.ndarray, rng: np.random.Generator
) -> dict[str, Any]:
    """``regions``' entry for the K-sample mixture with per-sample spread ``spread_m (H,)``: NLL over
    every pedestrian, coverage of its highest-density regions on ``MIXTURE_COVERAGE_PEDS`` of them."""
    nll = -mixture_log_pdf(samples, spread_m, truth).mean(0)
    pick = np.unique(np.linspace(0, len(truth) - 1, min(MIXTURE_COVERAGE_PEDS, len(truth))).astype(int))
    inside = mixture_coverage(
        samples[pick], spread_m, truth[pick], np.asarray(REGION_LEVELS), draws=100, rng=rng
    )
    cover = 100 * inside.mean(0)
    return {
        "cover_pct": cover.round(2).tolist(),
        "nll": nll.round(4).tolist(),
        "worst_dev_pt": round(float(np.abs(cover - 100 * np.asarray(REGION_LEVELS)).max()), 2),
        "coverage_peds": len(pick),
    }


def predictor_laws(predictor: Predictor, form: str) -> dict[str, ErrorLaw]:
    """The error laws to check for ``predictor``'s ``form``: Social-PEC's fitted ones beside the
    Gaussian (in ``core.laws.FORMS`` order); empty for any other predictor (its forecasts' own law
    is checked)."""
    if isinstance(predictor, SocialPEC):
        found = {n: predictor.net.config.law(form, n) for n in LAW_FORMS}
        return {n: law for n, law in found.items() if law is not None}
    return {}


def batch_plan(
    w: Windows, n_samples: int, rng: np.random.Generator
) -> list[tuple[int, int, np.random.Generator]]:
    """The batches ``[a, b)`` of ``window_batches`` each with its own generator, spawned from ``rng``
    (``Generator.spawn``): in one process or many, each batch draws the same samples."""
    batches = window_batches(w, n_samples)
    return [(a, b, g) for (a, b), g in zip(batches, rng.spawn(len(batches)), strict=True)]


def fold_rng(seed: int, fold: str) -> np.random.Generator:
    """The generator of ``fold``'s evaluation, keyed by the fold, not its place in the list of folds
    evaluated: `--fold zara1` alone draws what zara1 draws in the five-fold table."""
    return np.random.default_rng([seed, FOLDS.index(fold)])


def score_batch(
    predictor: Predictor,
    w: Windows,
    a: int,
    b: int,
    *,
    n_samples: int,
    rng: np.random.Generator,
    extras: bool,
) -> dict[str, Any]:
    """The per-pedestrian scores of windows ``[a, b)`` of ``w`` (one forecast call), for
    :func:`combine_batches`: displacement errors and NLL; with ``extras`` the COL flags, both forms'
    Gaussians and law, the truth, the largest sample spread and (for a predictor with a mixture
    spread) the samples."""
    lo, hi = w.offsets[a], w.offsets[b]
    groups = w.window_index()[lo:hi]
    obs, truth = w.traj[lo:hi, :OBS_LEN], w.traj[lo:hi, OBS_LEN:].astype(np.float64)
    hist = History.full(obs, DT_S)
    fc = predictor.forecast(hist, horizon=PRED_LEN, n_samples=n_samples, rng=rng, groups=groups)
    samples = fc.samples if fc.samples is not None else fc.mean[:, None]
    e_ade, e_fde = displacement_errors(samples, truth)
    out: dict[str, Any] = {"ade": e_ade, "fde": e_fde, "nll": gaussian_nll(fc.mean, fc.cov, truth).mean(-1)}
    if not extras:
        return out
    # Own generator: the deterministic call must not shift the sampled call's random stream.
    det = predictor.forecast(hist, horizon=PRED_LEN, n_samples=0, rng=np.random.default_rng(0), groups=groups)
    # The predictor's own Gaussian of its samples (Social-PEC's is calibrated), else theirs.
    mm = fc if fc.samples is not None else Forecast.from_samples(samples, DT_S)
    out.update(
        col=collisions(samples, w.offsets[a : b + 1] - lo),
        forms={form: (f.mean, f.cov, f.law) for form, f in (("deterministic", det), ("sampled", mm))},
        truth=truth,
        spread_m=float(np.ptp(samples, axis=1).max(initial=0.0)),
        samples=samples if _mixture_spread(predictor) else None,
    )
    return out


def _mixture_spread(predictor: Predictor) -> tuple[float, ...]:
    """The K-sample mixture's spread per step, when the predictor has one (only then are the samples
    kept)."""
    return predictor.net.config.mixture_spread_m if isinstance(predictor, SocialPEC) else ()


def combine_batches(
    predictor: Predictor, w: Windows, parts: Sequence[dict[str, Any]], *, extras: bool
) -> dict[str, Any]:
    """The metrics of ``w`` from its batches' :func:`score_batch` parts, in window order."""
    out: dict[str, Any] = dict(
        best_of_k(
            np.concatenate([p["ade"] for p in parts]), np.concatenate([p["fde"] for p in parts]), w.offsets
        )
    )
    out["nll"] = float(np.concatenate([p["nll"] for p in parts]).mean())
    if not extras:
        return out
    flags = np.concatenate([p["col"] for p in parts])  # (S, K)
    out["col_pct"] = float(100 * flags.mean())
    out["col_scene_pct"] = float(100 * np.logical_or.reduceat(flags, w.offsets[:-1], axis=0).mean())
    truth_all = np.concatenate([p["truth"] for p in parts])
    spread_m = max(p["spread_m"] for p in parts)  # largest spread of any pedestrian's samples at any step
    means = {f: np.concatenate([p["forms"][f][0] for p in parts]) for f in FORMS}
    covs = {f: np.concatenate([p["forms"][f][1] for p in parts]) for f in FORMS}
    own_law = {f: parts[-1]["forms"][f][2] for f in FORMS}  # the law each form's forecasts carried
    out["calibration"] = {
        f: None if f == "sampled" and spread_m == 0.0 else calibration(means[f], covs[f], truth_all)
        for f in FORMS
    }
    out["regions"] = {}
    for form in FORMS:
        if out["calibration"][form] is None:
            out["regions"][form] = None
            continue
        laws = predictor_laws(predictor, form) or {own_law[form].form: own_law[form]}
        out["regions"][form] = regions(
            means[form], covs[form], truth_all, laws, clock=(w.window_index(), window_clock(w))
        )
    spread_fit = _mixture_spread(predictor)
    if spread_fit and out["regions"]["sampled"] is not None:
        spread = np.asarray(spread_fit)[np.minimum(np.arange(PRED_LEN), len(spread_fit) - 1)]
        out["regions"]["sampled"]["mixture"] = mixture_regions(
            np.concatenate([p["samples"] for p in parts]), spread, truth_all, np.random.default_rng(0)
        )
    return out


def evaluate_windows(
    predictor: Predictor,
    w: Windows,
    *,
    n_samples: int,
    rng: np.random.Generator,
    bar: tqdm | None = None,
    extras: bool = False,
) -> dict[str, Any]:
    """Metrics of ``predictor`` over every window of ``w`` (K = ``n_samples``, >= 1).

    Always best-of-K ADE/FDE and the NLL; with ``extras`` (off: training's per-epoch validation
    and the sample-scale search need only ADE/FDE) also COL (Social-NCE, see
    ``forecast_scores.collisions``) in two conventions and ``calibration`` of both ``FORMS``.
    ``col_pct``: share of (pedestrian, sample) pairs where that pedestrian's sampled path collides with
    another's in the same joint sample (Social-NCE's convention, pedestrians of every window pooled);
    ``col_scene_pct``: share of (window, sample) pairs with any collision. The sampled form is None when
    the samples carry no spread (plain cv repeats its mean): a zero covariance has no calibration.
    Each batch draws from its own generator (``batch_plan``), so the numbers do not depend on which
    process scores which batch.
    """
    parts = []
    for a, b, g in batch_plan(w, n_samples, rng):
        parts.append(score_batch(predictor, w, a, b, n_samples=n_samples, rng=g, extras=extras))
        if bar is not None:
            bar.update(b - a)
    return combine_batches(predictor, w, parts, extras=extras)


def truth_collisions(w: Windows) -> dict[str, float]:
    """COL of the recorded future of every window of ``w`` (one "sample": the truth), both conventions."""
    flags = collisions(w.traj[:, None, OBS_LEN:].astype(np.float64), w.offsets)  # (S, 1)
    return {
        "col_pct": float(100 * flags.mean()),
        "col_scene_pct": float(100 * np.logical_or.reduceat(flags, w.offsets[:-1], axis=0).mean()),
    }


def mean_calibration(cals: Sequence[dict[str, Any] | None]) -> dict[str, Any] | None:
    """Element-wise mean of per-fold ``calibration`` entries (None when any fold has none)."""
    if not cals or any(c is None for c in cals):
        return None
    return {k: np.mean([c[k] for c in cals if c is not None], axis=0).tolist() for k in cals[0] or {}}


def mean_regions(per_fold: Sequence[dict[str, Any] | None]) -> dict[str, Any] | None:
    """``regions`` entries of several folds (one form) combined: coverage and NLL averaged, the worst
    deviation the largest over the folds; a law missing in any fold is left out."""
    if any(r is None for r in per_fold):
        return None
    out = {}
    for n in [n for n in per_fold[0] if all(n in r for r in per_fold)]:  # type: ignore[union-attr, operator]
        rows = [r[n] for r in per_fold]  # type: ignore[index]
        nll = (
            None
            if any(x["nll"] is None for x in rows)
            else np.mean([x["nll"] for x in rows], axis=0).tolist()
        )
        out[n] = {
            "cover_pct": np.mean([x["cover_pct"] for x in rows], axis=0).round(2).tolist(),
            "nll": nll,
            "worst_dev_pt": max(x["worst_dev_pt"] for x in rows),
        }
        if all("worst_dev_pt_at_step" in x for x in rows):
            out[n]["worst_dev_pt_at_step"] = {
                s: max(x["worst_dev_pt_at_step"][s] for x in rows) for s in rows[0]["worst_dev_pt_at_step"]
            }
    return out


def calibrate_sample_scale(
    net: SocialPECNet,
    windows: Windows,
    *,
    scales: Sequence[float],
    n_samples: int = 20,
    seed: int = 0,
    progress: bool = False,
) -> tuple[float, list[dict[str, float]]]:
    """The sampling scale with the lowest best-of-K ADE + FDE (per pedestrian) on ``windows``.

    Meant for validation windows only. Returns the scale and one row of metrics per candidate.
    """
    table = []
    base = net.config
    for s in tqdm(scales, desc="sample scale", disable=not progress):
        net.config = dataclasses.replace(base, sample_scale=float(s))
        r = evaluate_windows(SocialPEC(net), windows, n_samples=n_samples, rng=np.random.default_rng(seed))
        table.append({"sample_scale": float(s), **r})
    net.config = base
    best = min(table, key=lambda r: r["ade_ped"] + r["fde_ped"])
    return best["sample_scale"], table


# --- Covariance calibration, fitted on validation windows only -------------------------------------

# The (1 cm)^2 that forecast_scores.gaussian_nll and mahalanobis_sq add to every covariance: the fit
# optimises the NLL that the evaluation reports.
COV_FLOOR_M2 = 1e-4
CAL_METHODS = ("nll", "conformal")
CAL_SAMPLE_WINDOWS = 200  # validation windows for the sampled form's fit (K rollouts each)


def ego_residuals(
    mean: np.ndarray, cov: np.ndarray, truth: np.ndarray, rot: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Errors ``truth - mean (M, H, 2)`` and covariances ``(M, H, 2, 2)`` in each pedestrian's ego frame
    (``rot (M, 2, 2)``, world -> ego): x along its heading at the last observed step, y across."""
    resid = np.einsum("mij,mhj->mhi", rot, truth - mean)
    return resid, np.einsum("mij,mhjk,mlk->mhil", rot, cov, rot)


def _scaled_maha(
    resid: np.ndarray, cov: np.ndarray, sx: np.ndarray, sy: np.ndarray
) -> tuple[np.ndarray, ...]:
    """Squared Mahalanobis distances and determinants ``(G, M, H)`` of ego-frame ``resid (M, H, 2)``
    under ``diag(sx, sy) cov diag(sx, sy) + floor`` for candidate scales ``sx, sy (G, H)``."""
    a = sx[:, None] ** 2 * cov[..., 0, 0] + COV_FLOOR_M2
    b = (sx * sy)[:, None] * cov[..., 0, 1]
    e = sy[:, None] ** 2 * cov[..., 1, 1] + COV_FLOOR_M2
    det = a * e - b * b
    x, y = resid[..., 0], resid[..., 1]
    return (e * x * x - 2 * b * x * y + a * y * y) / det, det


def fit_axis_scales(
    resid: np.ndarray, cov: np.ndarray, *, method: str = "nll", isotropic: bool = False
) -> np.ndarray:
    """Per prediction step, multipliers ``(H, 2)`` of the standard deviations along and across the
    heading (ego-frame ``resid (M, H, 2)`` and ``cov (M, H, 2, 2)``, see :func:`ego_residuals`).

    ``method='nll'``: the scales that minimise the mean Gaussian NLL of the residuals (maximum
    likelihood, with the evaluation's (1 cm)^2 floor), found by coordinate search on log scales,
    independently per step; ``isotropic`` ties the two axes (one scale per step).
    ``method='conformal'``: one scale per step (both axes), the smallest that puts the split-conformal
    quantile of the squared Mahalanobis distances, the ``ceil((n + 1) (1 - e^-2))``-th smallest, inside
    the 2-sigma ellipse: 2-sigma coverage of at least 86.5 % on data exchangeable with these
    (Lindemann et al., RA-L 2023, with the Mahalanobis distance as the score).
    """
    if method not in CAL_METHODS:
        raise UnknownNameError("calibration method", method, CAL_METHODS)
    n, h = resid.shape[:2]
    if n == 0:
        return np.ones((h, 2))
    if method == "conformal":
        rank = min(math.ceil((n + 1) * (1 - math.exp(-2.0))), n)
        lo, hi = np.full(h, math.log(1e-3)), np.full(h, math.log(1e3))
        for _ in range(60):  # bisection on log s: coverage only grows with the scale
            mid = 0.5 * (lo + hi)
            s = np.exp(mid)[None]
            maha, _ = _scaled_maha(resid, cov, s, s)
            ok = (maha[0] <= 4.0).sum(0) >= rank
            hi, lo = np.where(ok, mid, hi), np.where(ok, lo, mid)
        return np.repeat(np.exp(hi)[:, None], 2, axis=1)
    log_s = np.zeros((h, 2))
    grid = np.linspace(-1.0, 1.0, 21)[:, None]  # (G, 1)
    width = math.log(100.0)
    for _ in range(24):
        for axes in ((0, 1),) if isotropic else ((0,), (1,)):
            cand = np.repeat(log_s[None], len(grid), axis=0)  # (G, H, 2)
            for a in axes:
                cand[..., a] += width * grid
            maha, det = _scaled_maha(resid, cov, np.exp(cand[..., 0]), np.exp(cand[..., 1]))
            nll = (0.5 * maha + 0.5 * np.log(det)).mean(1)  # (G, H)
            log_s = cand[np.argmin(nll, axis=0), np.arange(h)]
        width *= 0.6
    return np.exp(log_s)


def _forecasts(
    predictor: Predictor, w: Windows, *, n_samples: int, rng: np.random.Generator, samples: bool = False
) -> tuple[np.ndarray, ...]:
    """Mean ``(S, H, 2)``, covariance ``(S, H, 2, 2)``, truth ``(S, H, 2)`` of every pedestrian of ``w``
    (and with ``samples`` the samples ``(S, K, H, 2)`` last)."""
    groups = w.window_index()
    means, covs, draws = [], [], []
    for a, b in window_batches(w, n_samples):
        lo, hi = w.offsets[a], w.offsets[b]
        hist = History.full(w.traj[lo:hi, :OBS_LEN], DT_S)
        fc = predictor.forecast(hist, horizon=PRED_LEN, n_samples=n_samples, rng=rng, groups=groups[lo:hi])
        means.append(fc.mean)
        covs.append(fc.cov)
        if samples and fc.samples is not None:
            draws.append(fc.samples)
    out = (np.concatenate(means), np.concatenate(covs), w.traj[:, OBS_LEN:].astype(np.float64))
    return (*out, np.concatenate(draws)) if samples else out


def _ego_rotations(net: SocialPECNet, w: Windows) -> np.ndarray:
    """World -> ego rotations ``(S, 2, 2)`` at the last observed step, as the forecast computes them."""
    hist = torch.from_numpy(History.full(w.traj[:, :OBS_LEN], DT_S).filled()).float()
    return ego_frames(hist[:, -net.config.obs_len :], net.config.still_m)[1].double().numpy()


def _cal_summary(resid: np.ndarray, cov: np.ndarray, scale: np.ndarray) -> dict[str, list[float]]:
    """Per-step 1/2-sigma coverage (%) and NLL of ego-frame residuals under the scaled covariances."""
    maha, det = _scaled_maha(resid, cov, scale[None, :, 0], scale[None, :, 1])
    nll = 0.5 * maha[0] + np.log(2 * np.pi * np.sqrt(det[0]))
    return {
        "cover_1sigma_pct": [round(float(v), 2) for v in 100 * (maha[0] <= 1).mean(0)],
        "cover_2sigma_pct": [round(float(v), 2) for v in 100 * (maha[0] <= 4).mean(0)],
        "nll": [round(float(v), 4) for v in nll.mean(0)],
    }


def fit_cov_calibration(
    net: SocialPECNet,
    windows: Windows,
    *,
    n_samples: int = 20,
    sample_windows: int = CAL_SAMPLE_WINDOWS,
    method: str = "nll",
    isotropic: bool = False,
    seed: int = 0,
    where: str = "validation windows",
    laws: bool = True,
) -> tuple[SocialPECConfig, dict[str, Any]]:
    """Fit Social-PEC's covariance calibration on ``windows`` (validation windows only), then (with
    ``laws``) the error laws around it (:func:`fit_error_laws`).

    The deterministic form (``n_samples = 0``, running-sum covariance) is fitted on every window,
    the moment-matched Gaussian of ``n_samples`` samples on ``sample_windows`` of them evenly spread;
    both with :func:`fit_axis_scales` on the raw (uncalibrated) model. The sampled scales are stored
    for K -> infinity, divided by ``sqrt(finite_k_factor(n_samples))``, which the predictor multiplies
    back for its own K. Returns ``net.config`` with ``cov_scale`` and ``sampled_cov_scale`` set (``net``
    is left as it was) and a report: the scales and the fitted windows' per-step coverage and NLL
    before and after.
    """
    if n_samples < 3:
        raise ConfigError(
            f"covariance calibration needs >= 3 samples for the sampled form, found {n_samples}"
        )
    base = net.config
    net.config = base.uncalibrated()
    try:
        raw = SocialPEC(net)
        rng = np.random.default_rng(seed)
        det = _forecasts(raw, windows, n_samples=0, rng=rng)
        sub = subset_windows(windows, sample_windows)
        smp = _forecasts(raw, sub, n_samples=n_samples, rng=rng)
    finally:
        net.config = base
    report: dict[str, Any] = {
        "method": method,
        "isotropic": isotropic,
        "samples": n_samples,
        "finite_k_factor": finite_k_factor(n_samples),
        "windows": {"deterministic": windows.n_windows, "sampled": sub.n_windows},
        "pedestrians": {"deterministic": windows.n_peds, "sampled": sub.n_peds},
    }
    fitted = {}
    for form, (mean, cov, truth), w in (("deterministic", det, windows), ("sampled", smp, sub)):
        resid, cov_ego = ego_residuals(mean, cov, truth, _ego_rotations(net, w))
        scale = fit_axis_scales(resid, cov_ego, method=method, isotropic=isotropic)
        fitted[form] = scale
        report[form] = {
            "scale": scale.round(5).tolist(),
            "before": _cal_summary(resid, cov_ego, np.ones_like(scale)),
            "after": _cal_summary(resid, cov_ego, scale),
        }
    k_inf = fitted["sampled"] / math.sqrt(finite_k_factor(n_samples))

    def rows(a: np.ndarray) -> tuple[tuple[float, float], ...]:
        return tuple((float(f"{x:.6g}"), float(f"{y:.6g}")) for x, y in a)

    config = dataclasses.replace(base, cov_scale=rows(fitted["deterministic"]), sampled_cov_scale=rows(k_inf))
    if not laws:
        return config, report
    config, report["laws"] = fit_error_laws(
        net,
        windows,
        config=config,
        n_samples=n_samples,
        sample_windows=sample_windows,
        seed=seed,
        where=where,
    )
    return config, report


def fit_error_laws(
    net: SocialPECNet,
    windows: Windows,
    *,
    config: SocialPECConfig | None = None,
    n_samples: int = 20,
    sample_windows: int = CAL_SAMPLE_WINDOWS,
    seed: int = 0,
    where: str = "validation windows",
) -> tuple[SocialPECConfig, dict[str, Any]]:
    """Fit the error laws around the calibrated Gaussians of ``config`` (default ``net.config``) on
    ``windows`` (validation windows only): Student-t and conformal for the deterministic form on every
    window and for the sampled form (K = ``n_samples``) on ``sample_windows`` of them, and the
    K-sample mixture's per-step spread. Returns the configuration with ``error_laws`` and
    ``mixture_spread_m`` set (``net`` is left as it was) and a report; a fit that does not converge
    is a ConfigError naming ``where``."""
    base = net.config
    net.config = config or base
    try:
        cal = SocialPEC(net)
        rng = np.random.default_rng(seed)
        det = _forecasts(cal, windows, n_samples=0, rng=rng)
        sub = subset_windows(windows, sample_windows)
        smp = _forecasts(cal, sub, n_samples=n_samples, rng=rng, samples=True)
        fitted = net.config
    finally:
        net.config = base
    laws: list[tuple[str, ErrorLaw]] = []
    report: dict[str, Any] = {}
    spread = fit_mixture_spread(smp[3], smp[2])
    report["mixture_spread_m"] = [round(float(v), 5) for v in spread]
    for form, (mean, cov, truth) in (("deterministic", det), ("sampled", smp[:3])):
        u, log_det = standardise(mean, cov, truth)
        r2 = (u**2).sum(-1)
        t_law = fit_student_t(u, where=f"{where}: {form} forecast")
        laws += [(form, t_law), (form, fit_conformal(u))]
        # The laws' likelihood on the windows they were fitted on (nats per pedestrian-step); the
        # conformal law has no density.
        nll = {
            n: float(-law.log_pdf(r2, log_det).mean())
            for n, law in (("gaussian", GAUSSIAN), ("student_t", t_law))
        }
        if form == "sampled":
            nll["mixture"] = float(-mixture_log_pdf(smp[3], spread, smp[2]).mean())
        report[form] = {
            "pedestrians": int(u.shape[0]),
            "dof": list(t_law.dof),
            "t_scale": list(t_law.scale),
            "validation_nll": {n: round(v, 4) for n, v in nll.items()},
            "best_by_likelihood": min(nll, key=nll.__getitem__),
        }
    config = dataclasses.replace(
        fitted, error_laws=tuple(laws), mixture_spread_m=tuple(float(f"{v:.6g}") for v in spread)
    )
    return config, report


def fold_weights(weights: str | os.PathLike[str] | None, fold: str) -> Path | None:
    """The checkpoint for ``fold``: ``weights`` itself, or its ``social_pec_<fold>.safetensors``
    when it is a folder (None: the shipped one)."""
    if weights is None:
        return None
    p = Path(weights)
    return p / f"social_pec_{fold}.safetensors" if p.is_dir() else p


def load_predictor(
    name: str,
    fold: str,
    *,
    weights: str | os.PathLike[str] | None = None,
    precision: str = "fp32",
    inference: str = "eager",
) -> Predictor:
    """The predictor ``name`` as the evaluation of ``fold`` runs it: Social-PEC with the weights
    trained without the fold (see :func:`fold_weights`), any other predictor as registered."""
    if name in SOCIAL_PEC_LAWS:
        return SocialPEC.load(
            fold_weights(weights, fold),
            fold=fold,
            precision=precision,
            law=SOCIAL_PEC_LAWS[name],
            inference=inference,
        )
    return make_predictor(name)


# One evaluation worker process's state: its job's settings, the test windows and predictors it has
# loaded (each fold's are loaded once, on its first batch there).
_WORKER: dict[str, Any] = {}


def _worker_start(data_dir: str | None, load: dict[str, Any]) -> None:
    torch.set_num_threads(1)  # N workers on N cores: more threads each only oversubscribe
    _WORKER.update(data_dir=data_dir, load=load, windows={}, predictors={})


def _worker_batch(
    name: str, fold: str, a: int, b: int, n_samples: int, rng: np.random.Generator
) -> tuple[dict[str, Any], float]:
    """One batch's :func:`score_batch` part in a worker, and the seconds it took."""
    windows, predictors = _WORKER["windows"], _WORKER["predictors"]
    if fold not in windows:
        windows[fold] = load_split(_WORKER["data_dir"], fold, "test")
    if (name, fold) not in predictors:
        predictors[name, fold] = load_predictor(name, fold, **_WORKER["load"])
    t0 = time.perf_counter()
    part = score_batch(predictors[name, fold], windows[fold], a, b, n_samples=n_samples, rng=rng, extras=True)
    return part, time.perf_counter() - t0


def _score_in_workers(
    jobs: Sequence[tuple[str, str]],
    tests: dict[str, Windows],
    *,
    data_dir: str | os.PathLike[str] | None,
    load: dict[str, Any],
    n_samples: int,
    seed: int,
    workers: int,
    bar: tqdm,
) -> dict[tuple[str, str], tuple[list[dict[str, Any]], float]]:
    """Each (predictor, fold) job's batches scored in ``workers`` processes: its parts in window
    order and the seconds they took, summed over the workers. Each batch draws from the generator
    the serial evaluation gives it, so the numbers are the same for any number of workers."""
    tasks = [
        (name, fold, i, a, b, g)
        for name, fold in jobs
        for i, (a, b, g) in enumerate(batch_plan(tests[fold], n_samples, fold_rng(seed, fold)))
    ]
    parts: dict[tuple[str, str], dict[int, dict[str, Any]]] = {job: {} for job in jobs}
    seconds = dict.fromkeys(jobs, 0.0)
    # Forked on Linux, as the batch runner's workers (simcrowd/tooling/batch/executors.py): safe with
    # torch loaded, as each worker runs it on one thread; macOS's fork is unsafe with its frameworks.
    ctx = multiprocessing.get_context("fork" if sys.platform == "linux" else "forkserver")
    dd = None if data_dir is None else str(data_dir)
    with ProcessPoolExecutor(workers, mp_context=ctx, initializer=_worker_start, initargs=(dd, load)) as pool:
        futures = {
            pool.submit(_worker_batch, name, fold, a, b, n_samples, g): (name, fold, i, b - a)
            for name, fold, i, a, b, g in tasks
        }
        for fut in as_completed(futures):
            name, fold, i, n = futures[fut]
            parts[name, fold][i], sec = fut.result()
            seconds[name, fold] += sec
            bar.update(n)
    return {job: ([p[i] for i in range(len(p))], seconds[job]) for job, p in parts.items()}


def evaluate(
    data_dir: str | os.PathLike[str] | None,
    *,
    folds: Sequence[str] | None = None,
    predictors: Sequence[str] | None = None,
    n_samples: int = 20,
    seed: int = 0,
    weights: str | os.PathLike[str] | None = None,
    precision: str = "fp32",
    inference: str = "compiled",
    workers: int = 1,
    progress: bool = True,
) -> dict[str, Any]:
    """Evaluate each predictor on each fold's test split; ``folds`` None or ['all'] is all five.

    Social-PEC uses the shipped weights trained without the fold; ``weights`` a checkpoint for
    every fold, or a folder holding ``social_pec_<fold>.safetensors`` for each. ``inference`` and
    ``precision``: its kernels and its convolutions' dtypes (``SocialPECNet.set_inference``,
    ``set_precision``); the defaults, compiled in fp32, are the fastest within issue 35's tolerance
    (``bench/evaluation_speed.py``).
    ``workers`` > 1 scores the batches of windows in that many processes of one torch thread each,
    with the numbers of one process on one thread (each fold's ``seconds`` are then summed over the
    workers; torch's threads move the last digits).
    Returns ``{"protocol": ..., "results": {predictor: {fold: {metric: value}, "average": ...}},
    "ground_truth": {fold: {"col_pct": ..., "col_scene_pct": ...}, "average": ...}}``; each fold's
    ``calibration`` maps a form of ``FORMS`` to per-step lists (see :func:`calibration`) or None,
    its ``regions`` each error law's coverage at ``REGION_LEVELS`` (see :func:`regions`);
    ``"regions"`` holds their summary over the evaluated folds.
    The average is over the five folds and only given when all five were evaluated.
    """
    if folds and "all" in folds and list(folds) != ["all"]:
        raise ConfigError(f"folds: 'all' is every fold; give it alone or name the folds, found {list(folds)}")
    fold_list = list(FOLDS) if not folds or list(folds) == ["all"] else [check_fold(f) for f in folds]
    check_inference(inference, precision)  # before the data loads and the progress bar starts
    names = list(predictors or ["social-pec"])
    for n in names:  # refuse a bad name, or a plugin failing check_predictor, before any work
        if not predictor_plugin(n).builtin:
            make_predictor(n)
    if n_samples < 1:
        raise ConfigError(f"--samples: expected >= 1, found {n_samples}")
    if workers < 1:
        raise ConfigError(f"--workers: expected >= 1, found {workers}")
    tests = {f: load_split(data_dir, f, "test") for f in fold_list}
    total = sum(t.n_windows for t in tests.values()) * len(names)
    bar = tqdm(total=total, disable=not progress, unit="window", dynamic_ncols=True)
    load: dict[str, Any] = {"weights": weights, "precision": precision, "inference": inference}
    jobs = [(name, fold) for name in names for fold in fold_list]
    scored = {}
    if workers > 1:
        scored = _score_in_workers(
            jobs,
            tests,
            data_dir=data_dir,
            load=load,
            n_samples=n_samples,
            seed=seed,
            workers=workers,
            bar=bar,
        )
    results: dict[str, Any] = {}
    region_summary: dict[str, Any] = {}
    for name in names:
        per: dict[str, Any] = {}
        for fold in fold_list:
            bar.set_description(f"{name} {fold}")
            if (name, fold) in scored:  # the workers' forecasts: here only the laws and spread are read
                pred = load_predictor(name, fold, **{**load, "inference": "eager"})
                parts, seconds = scored[name, fold]
                per[fold] = combine_batches(pred, tests[fold], parts, extras=True)
            else:
                t0 = time.perf_counter()
                pred = load_predictor(name, fold, **load)
                per[fold] = evaluate_windows(
                    pred, tests[fold], n_samples=n_samples, rng=fold_rng(seed, fold), bar=bar, extras=True
                )
                seconds = time.perf_counter() - t0
            per[fold].update(n_windows=tests[fold].n_windows, n_peds=tests[fold].n_peds, seconds=seconds)
        if len(fold_list) == len(FOLDS):
            per["average"] = {m: float(np.mean([per[f][m] for f in fold_list])) for m in METRICS}
            per["average"]["calibration"] = {
                form: mean_calibration([per[f]["calibration"][form] for f in fold_list]) for form in FORMS
            }
            per["average"]["seconds"] = float(sum(per[f]["seconds"] for f in fold_list))
        region_summary[name] = {
            form: mean_regions([per[f]["regions"][form] for f in fold_list]) for form in FORMS
        }
        results[name] = per
    bar.close()
    truth: dict[str, Any] = {f: truth_collisions(tests[f]) for f in fold_list}
    if len(fold_list) == len(FOLDS):
        truth["average"] = {m: float(np.mean([truth[f][m] for f in fold_list])) for m in truth[fold_list[0]]}
    perfect_pct = 100 * expected_sample_coverage(np.array([1.0, 4.0]), n_samples)
    protocol = {
        "obs_len": OBS_LEN,
        "pred_len": PRED_LEN,
        "dt_s": DT_S,
        "samples": n_samples,
        "seed": seed,
        "precision": precision,
        "inference": inference,
        "workers": workers,
        "ade_ped/fde_ped": "best-of-K per pedestrian (Social-STGCNN)",
        "ade_scene/fde_scene": "best-of-K per scene (Social-GAN)",
        "nll": (
            "nats per pedestrian-step under the Gaussian returned with the K samples (their "
            "moment-matched Gaussian; Social-PEC's with its covariance calibration)"
        ),
        "col_pct": (
            f"Social-NCE COL, % of (pedestrian, sample) pairs whose sampled path comes within "
            f"{COL_RADIUS_M} m of another pedestrian's path in the same joint sample at predicted steps "
            f"1..{COL_STEPS} (with {COL_INTERP} interpolated points between steps)"
        ),
        "col_scene_pct": "% of (window, sample) pairs with any such collision",
        "col_reference_pct": COL_REFERENCE_PCT,
        "calibration": (
            "per prediction step; deterministic: the n_samples=0 forecast's mean and cov; sampled: the "
            "Gaussian returned with the K samples, their moment-matched Gaussian (Social-PEC's with its "
            "covariance calibration; null when the samples have no spread); coverage: truth "
            "inside the ellipse, squared Mahalanobis distance <= 1 (1 sigma) or 4 (2 sigma)"
        ),
        "nominal_1sigma_pct": float(100 * (1 - np.exp(-0.5))),
        "nominal_2sigma_pct": float(100 * (1 - np.exp(-2.0))),
        # What a perfectly calibrated sampler's K-sample Gaussian covers (null for K < 3).
        "sampled_expected_1sigma_pct": None if n_samples < 3 else float(perfect_pct[0]),
        "sampled_expected_2sigma_pct": None if n_samples < 3 else float(perfect_pct[1]),
        "reliability_levels": RELIABILITY_LEVELS.tolist(),
    }
    protocol["regions"] = (
        f"per form and error law: truth inside the region at each of {list(REGION_LEVELS)} "
        "per step (cover_pct, steps x levels), NLL per step (none for conformal), and the worst "
        "|coverage - nominal| over steps and levels; the summary averages coverage over the folds and "
        f"takes the worst deviation over them. The mixture's regions: on {MIXTURE_COVERAGE_PEDS} evenly "
        "spread pedestrians of each fold"
    )
    protocol["region_levels"] = list(REGION_LEVELS)
    return {"protocol": protocol, "results": results, "ground_truth": truth, "regions": region_summary}


def fold_mean_calibration(per: dict[str, Any]) -> dict[str, dict[str, Any] | None]:
    """Each form's calibration averaged over the folds in ``per`` (one predictor's results)."""
    folds = [f for f in per if f != "average"]
    return {form: mean_calibration([per[f]["calibration"][form] for f in folds]) for form in FORMS}


def format_evaluation(result: dict[str, Any]) -> str:
    """Markdown tables, one row per predictor (and form): per-pedestrian and per-scene ADE/FDE, NLL,
    COL with the ground truth's, and per-step calibration at ``TABLE_STEPS`` averaged over folds."""
    res = result["results"]
    proto = result["protocol"]
    cols = list(next(iter(res.values())).keys())
    folds = [c for c in cols if c != "average"]
    k = proto["samples"]
    head = ["| predictor | " + " | ".join(cols) + " |", "|---" * (len(cols) + 1) + "|"]
    lines = []
    for title, a, b in (("per pedestrian", "ade_ped", "fde_ped"), ("per scene", "ade_scene", "fde_scene")):
        lines += [f"Best-of-{k} ADE/FDE (m), {title}:", "", *head]
        for name, per in res.items():
            lines.append(f"| {name} | " + " | ".join(f"{per[c][a]:.2f}/{per[c][b]:.2f}" for c in cols) + " |")
        lines.append("")
    lines += ["Gaussian NLL (nats per pedestrian-step):", "", *head]
    for name, per in res.items():
        lines.append(f"| {name} | " + " | ".join(f"{per[c]['nll']:.2f}" for c in cols) + " |")
    lines += [
        "",
        f"COL (%), Social-NCE's collision rate of the {k} sampled joint forecasts: per pedestrian "
        f"(Social-NCE's convention) / per scene. A pedestrian collides when it comes within "
        f"{COL_RADIUS_M} m of another of its window at predicted steps 1-{COL_STEPS} (interpolated):",
        "",
        *head,
    ]
    rows = [*res.items(), ("ground truth", result["ground_truth"])]
    for name, per in rows:
        cells = " | ".join(f"{per[c]['col_pct']:.2f} / {per[c]['col_scene_pct']:.2f}" for c in cols)
        lines.append(f"| {name} | {cells} |")
    ref = ", ".join(f"{n} {v:.2f} %" for n, v in COL_REFERENCE_PCT.items())
    lines += [
        "",
        f"Reference, per pedestrian, five-fold average (Social-NCE, qiyan98/social-nce-stgcnn): {ref}.",
    ]
    steps = " | ".join(f"step {s}" for s in TABLE_STEPS)
    cal_head = [f"| predictor | form | {steps} |", "|---" * (len(TABLE_STEPS) + 2) + "|"]
    cals = {name: fold_mean_calibration(per) for name, per in res.items()}
    perfect = (
        ""
        if proto["sampled_expected_1sigma_pct"] is None
        else f"; a perfectly calibrated sampler's {k}-sample Gaussian: "
        f"{proto['sampled_expected_1sigma_pct']:.1f} / {proto['sampled_expected_2sigma_pct']:.1f}"
    )
    where = "the five folds" if len(folds) == len(FOLDS) else ", ".join(folds)
    for title, cell in (
        (
            "1-sigma / 2-sigma ellipse coverage (%) "
            f"(nominal {proto['nominal_1sigma_pct']:.1f} / {proto['nominal_2sigma_pct']:.1f}{perfect})",
            lambda c, h: f"{c['cover_1sigma_pct'][h]:.1f} / {c['cover_2sigma_pct'][h]:.1f}",
        ),
        ("Gaussian NLL (nats)", lambda c, h: f"{c['nll'][h]:.2f}"),
    ):
        lines += ["", f"Calibration per prediction step, mean over {where}: {title}:", "", *cal_head]
        for name, by_form in cals.items():
            for form, c in by_form.items():
                vals = " | ".join("n/a" if c is None else cell(c, s - 1) for s in TABLE_STEPS)
                lines.append(f"| {name} | {form} | {vals} |")
    lines += [
        "",
        f"deterministic: the forecast without samples; sampled: the Gaussian returned with its {k} "
        "samples, their moment-matched Gaussian (Social-PEC's with its covariance calibration; n/a: the "
        "samples have no spread). Every step is in the JSON output (--json).",
    ]
    levels = result["protocol"]["region_levels"]
    lines += [
        "",
        f"Regions at any level, per error law, over {where}: coverage (%) at nominal "
        + ", ".join(f"{100 * p:g}" for p in levels)
        + " (mean over steps and folds), the worst |coverage - nominal| at any step, level and fold "
        "(points), and the NLL (nats, mean over steps and folds):",
        "",
        "| predictor | form | law | " + " | ".join(f"{100 * p:g} %" for p in levels) + " | worst | NLL |",
        "|---" * (len(levels) + 5) + "|",
    ]
    for name, by_form in result.get("regions", {}).items():
        for form, laws in by_form.items():
            for law, r in (laws or {}).items():
                cover = np.asarray(r["cover_pct"]).mean(0)
                nll = "n/a" if r["nll"] is None else f"{np.mean(r['nll']):.2f}"
                cells = " | ".join(f"{v:.1f}" for v in cover)
                lines.append(f"| {name} | {form} | {law} | {cells} | {r['worst_dev_pt']:.1f} | {nll} |")
    seconds = ", ".join(f"{n} {sum(per[c]['seconds'] for c in folds):.0f} s" for n, per in res.items())
    lines += ["", f"Evaluation time: {seconds}."]
    return "\n".join(lines)


def plot_reliability(
    result: dict[str, Any], path: str | os.PathLike[str], *, steps: Sequence[int] = TABLE_STEPS
) -> Path:
    """Reliability diagram: nominal against empirical coverage of the forecast ellipses, one panel per
    predictor, one colour per prediction step of ``steps`` (1-based), solid for the sampled form and
    dashed for the deterministic one, averaged over the evaluated folds; written as PNG to ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    res = result["results"]
    levels = 100 * np.asarray(result["protocol"]["reliability_levels"])
    k = result["protocol"]["samples"]
    perfect = 100 * expected_sample_coverage(chi2_2dof_radius_sq(levels / 100), k)
    fig, axes = plt.subplots(1, len(res), figsize=(4 * len(res), 5.2), squeeze=False, sharey=True)
    for ax, (name, per) in zip(axes[0], res.items(), strict=True):
        ax.plot([0, 100], [0, 100], color="0.6", lw=1, label="nominal")
        ax.plot(levels, perfect, color="0.6", lw=1, ls=":", label=f"perfect sampler, K={k}")
        for form, c in fold_mean_calibration(per).items():
            if c is None:
                continue
            rel = np.asarray(c["reliability_pct"])  # (H, L)
            for n, s in enumerate(steps):
                ls = "-" if form == "sampled" else "--"
                ax.plot(levels, rel[s - 1], color=f"C{n}", ls=ls, marker=".", label=f"{form}, step {s}")
        ax.set(title=name, xlabel="nominal coverage (%)", xlim=(0, 100), ylim=(0, 100))
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("empirical coverage (%)")
    labels: dict[str, Any] = {}  # one legend for all panels, below them, so no curve is hidden
    for ax in axes[0]:
        for h, lab in zip(*ax.get_legend_handles_labels(), strict=True):
            labels.setdefault(lab, h)
    fig.legend(labels.values(), labels.keys(), loc="lower center", ncol=5, fontsize=8, frameon=False)
    path = Path(path)
    try:
        fig.tight_layout(rect=(0, 0.05 + 0.035 * -(-len(labels) // 5), 1, 1))
        fig.savefig(path, dpi=120)
    finally:
        plt.close(fig)
    return path


def plot_regions(result: dict[str, Any], path: str | os.PathLike[str]) -> Path:
    """Reliability of the regions at any level: nominal against empirical coverage of each error
    law's regions at ``REGION_LEVELS``, one panel per predictor and form, the line the mean over steps
    and folds, the band the range over steps; written as PNG to ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = [(n, f, laws) for n, by in result["regions"].items() for f, laws in by.items() if laws]
    levels = 100 * np.asarray(result["protocol"]["region_levels"])
    fig, axes = plt.subplots(1, max(len(panels), 1), figsize=(4.2 * max(len(panels), 1), 4.4), squeeze=False)
    for ax, (name, form, laws) in zip(axes[0], panels, strict=False):
        ax.plot([40, 100], [40, 100], color="0.6", lw=1, label="nominal")
        for i, (law, r) in enumerate(laws.items()):
            cover = np.asarray(r["cover_pct"])  # (H, L)
            ax.plot(
                levels,
                cover.mean(0),
                color=f"C{i}",
                marker=".",
                label=f"{law} (worst {r['worst_dev_pt']:.0f} pt)",
            )
            ax.fill_between(levels, cover.min(0), cover.max(0), color=f"C{i}", alpha=0.15)
        ax.set(title=f"{name}, {form}", xlabel="nominal coverage (%)", ylabel="empirical coverage (%)",
               xlim=(45, 100), ylim=(0, 100))  # fmt: skip
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="lower right")
    path = Path(path)
    try:
        fig.tight_layout()
        fig.savefig(path, dpi=120)
    finally:
        plt.close(fig)
    return path
