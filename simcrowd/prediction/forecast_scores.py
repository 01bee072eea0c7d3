"""Forecast scores on arrays: best-of-K displacement errors in both conventions, Gaussian NLL,
coverage, collisions between forecasts. The episode metrics of the forecasts a planner got in the
loop (``simcrowd.simulation.metrics.forecast``) score with these."""

from __future__ import annotations

import numpy as np


def displacement_errors(samples: np.ndarray, truth: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """ADE and FDE (metres) of every sample: ``samples (M, K, H, 2)``, ``truth (M, H, 2)`` -> (M, K) each."""
    err = np.linalg.norm(samples - truth[:, None], axis=-1)  # (M, K, H)
    return err.mean(-1), err[..., -1]


def best_of_k(ade: np.ndarray, fde: np.ndarray, offsets: np.ndarray) -> dict[str, float]:
    """Best-of-K errors of ``ade, fde (M, K)`` over windows ``offsets (W + 1,)``.

    ``*_ped``: per pedestrian (Social-STGCNN), the minimum over samples of each pedestrian's error,
    ADE and FDE minimised separately, averaged over pedestrians. ``*_scene``: per scene
    (Social-GAN), each sample's errors summed over a window's pedestrians, the minimum over samples,
    summed over windows and divided by the number of pedestrians.
    """
    n = max(len(ade), 1)
    sums_ade = np.add.reduceat(ade, offsets[:-1], axis=0) if len(ade) else np.zeros((0, 1))
    sums_fde = np.add.reduceat(fde, offsets[:-1], axis=0) if len(fde) else np.zeros((0, 1))
    return {
        "ade_ped": float(ade.min(1).sum() / n),
        "fde_ped": float(fde.min(1).sum() / n),
        "ade_scene": float(sums_ade.min(1).sum() / n),
        "fde_scene": float(sums_fde.min(1).sum() / n),
    }


def gaussian_nll(mean: np.ndarray, cov: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """Negative log-likelihood (nats) of ``truth (..., 2)`` under ``N(mean (..., 2), cov (..., 2, 2))``.

    Covariances are floored at (1 cm)^2 on the diagonal so a degenerate forecast (all samples equal)
    gives a large, finite number rather than inf.
    """
    cov = cov + 1e-4 * np.eye(2)
    d = truth - mean
    det = cov[..., 0, 0] * cov[..., 1, 1] - cov[..., 0, 1] * cov[..., 1, 0]
    inv_quad = (
        cov[..., 1, 1] * d[..., 0] ** 2
        - 2 * cov[..., 0, 1] * d[..., 0] * d[..., 1]
        + cov[..., 0, 0] * d[..., 1] ** 2
    ) / det
    return 0.5 * inv_quad + np.log(2 * np.pi * np.sqrt(det))


def mahalanobis_sq(mean: np.ndarray, cov: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """Squared Mahalanobis distance of ``truth`` under each Gaussian (for 1/2-sigma coverage)."""
    cov = cov + 1e-4 * np.eye(2)
    d = (truth - mean)[..., None]
    return (d.swapaxes(-1, -2) @ np.linalg.solve(cov, d))[..., 0, 0]


# Social-NCE's collision measure (Liu et al., ICCV 2021; qiyan98/social-nce-stgcnn, test.py).
COL_RADIUS_M = 0.2  # centre-to-centre distance that counts as a collision
COL_STEPS = 4  # predicted steps checked (their COL is the cumulative rate up to step 4)
COL_INTERP = 4  # linearly interpolated points between consecutive predicted steps


def window_pairs(offsets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Every pair ``i < j`` of pedestrians in the same window of ``offsets (W + 1,)``: two (P,) arrays."""
    sizes = np.diff(offsets)
    win = np.repeat(np.arange(len(sizes)), sizes)  # (S,) window of each pedestrian
    count = sizes[win]  # candidate partners of each pedestrian, itself included
    i = np.repeat(np.arange(len(win)), count)
    rank = np.arange(len(i)) - np.repeat(np.cumsum(count) - count, count)
    j = np.repeat(offsets[:-1][win], count) + rank
    keep = i < j
    return i[keep], j[keep]


def interpolate_steps(paths: np.ndarray, n_interp: int) -> np.ndarray:
    """``paths (..., H, 2)`` with ``n_interp`` evenly spaced points inserted between consecutive steps:
    ``(..., (H - 1) * (n_interp + 1) + 1, 2)``; every ``n_interp + 1``-th point is an original step."""
    r = np.arange(1, n_interp + 2) / (n_interp + 1)  # (n_interp + 1,), ends on the next step
    seg = paths[..., :-1, None, :] * (1 - r)[:, None] + paths[..., 1:, None, :] * r[:, None]
    dense = seg.reshape(*paths.shape[:-2], -1, 2)
    return np.concatenate([paths[..., :1, :], dense], axis=-2)


def collisions(
    paths: np.ndarray,
    offsets: np.ndarray,
    *,
    radius_m: float = COL_RADIUS_M,
    n_steps: int = COL_STEPS,
    n_interp: int = COL_INTERP,
) -> np.ndarray:
    """Social-NCE collision flags ``(M, K)`` bool of joint forecasts ``paths (M, K, H, 2)`` (metres).

    Windows are ``offsets (W + 1,)`` over the M pedestrians; sample k of every pedestrian of a window
    is one joint forecast of the scene. Flag ``[i, k]``: pedestrian i's path in sample k comes closer
    than ``radius_m`` (centre to centre) to another pedestrian of its window in the same sample, at
    any of the first ``n_steps`` predicted steps or the ``n_interp`` linearly interpolated points
    between them (the span from the last observation to step 1 is not checked), as Social-NCE does.
    Social-NCE drops the primary pedestrian by a zero distance at step 1; here it is dropped by index.
    """
    dense = interpolate_steps(paths[:, :, :n_steps], n_interp)  # (M, K, D, 2)
    i, j = window_pairs(offsets)
    dist_sq = ((dense[i] - dense[j]) ** 2).sum(-1)  # (P, K, D)
    hit = (dist_sq < radius_m**2).any(-1)  # (P, K)
    flags = np.zeros(paths.shape[:2], dtype=bool)
    np.logical_or.at(flags, i, hit)  # a pair's collision counts for both of its pedestrians
    np.logical_or.at(flags, j, hit)
    return flags


def chi2_2dof_radius_sq(level: np.ndarray | float) -> np.ndarray:
    """Squared Mahalanobis radius of the ellipse holding probability ``level`` of a 2-D Gaussian:
    ``-2 ln(1 - level)`` (the chi-square with 2 dof has CDF ``1 - exp(-r^2 / 2)``)."""
    return -2.0 * np.log1p(-np.asarray(level, dtype=np.float64))


def expected_sample_coverage(radius_sq: np.ndarray | float, k: int) -> np.ndarray:
    """Coverage of the ``radius_sq`` ellipse of the moment-matched Gaussian of ``k`` samples (unbiased
    covariance) when truth and samples come from one 2-D Gaussian: what a perfectly calibrated sampler
    scores at finite K. Prediction-ellipse form of Hotelling's T^2: ``d^T S^-1 d K / (K + 1)`` is
    ``2 (K - 1) / (K - 2)`` times an F(2, K - 2) variable, whose CDF is ``1 - (1 + 2x / n)^(-n / 2)``.
    """
    c = np.asarray(radius_sq, dtype=np.float64)
    if k < 3:
        return np.full_like(c, np.nan)
    return 1.0 - (1.0 + c * k / ((k + 1) * (k - 1))) ** (-(k - 2) / 2)
