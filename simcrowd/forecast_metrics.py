"""Forecast quality: best-of-K displacement errors in both conventions, Gaussian NLL, coverage."""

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
