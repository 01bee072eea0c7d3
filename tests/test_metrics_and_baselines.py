import numpy as np
import pytest
import torch

from simcrowd.core.types import Forecast, History
from simcrowd.prediction.forecast_scores import best_of_k, displacement_errors, gaussian_nll, mahalanobis_sq
from simcrowd.prediction.predictors.baselines import ConstantVelocity


def test_best_of_k_conventions_differ_as_defined() -> None:
    # Two pedestrians in one window, two samples: sample 0 is perfect for ped 0, sample 1 for ped 1.
    truth = np.zeros((2, 3, 2))
    samples = np.zeros((2, 2, 3, 2))
    samples[0, 1] += 1.0  # ped 0, sample 1 off by (1, 1)
    samples[1, 0] += 2.0  # ped 1, sample 0 off by (2, 2)
    ade, fde = displacement_errors(samples, truth)
    np.testing.assert_allclose(ade, [[0, np.sqrt(2)], [2 * np.sqrt(2), 0]])
    r = best_of_k(ade, fde, np.array([0, 2]))
    assert r["ade_ped"] == 0.0 and r["fde_ped"] == 0.0  # each pedestrian picks its own best sample
    assert r["ade_scene"] == pytest.approx(np.sqrt(2) / 2)  # one sample for the whole scene: sample 1


def test_gaussian_nll_and_mahalanobis_against_torch() -> None:
    rng = np.random.default_rng(0)
    a = rng.normal(size=(5, 2, 2))
    cov = a @ a.transpose(0, 2, 1) + 0.5 * np.eye(2)
    mean, truth = rng.normal(size=(5, 2)), rng.normal(size=(5, 2))
    ref = -torch.distributions.MultivariateNormal(
        torch.tensor(mean), torch.tensor(cov + 1e-4 * np.eye(2))
    ).log_prob(torch.tensor(truth))
    np.testing.assert_allclose(gaussian_nll(mean, cov, truth), ref.numpy(), rtol=1e-9)
    d = truth - mean
    want = np.einsum("bi,bij,bj->b", d, np.linalg.inv(cov + 1e-4 * np.eye(2)), d)
    np.testing.assert_allclose(mahalanobis_sq(mean, cov, truth), want, rtol=1e-9)


def test_history_fills_gaps_from_the_nearest_observation() -> None:
    pos = np.arange(10.0).reshape(1, 5, 2)
    mask = np.array([[False, True, False, True, True]])
    filled = History(pos, mask).filled()
    np.testing.assert_array_equal(filled[0, :, 0], [2, 2, 2, 6, 8])
    with pytest.raises(Exception, match="observed at the last step"):
        History(pos, np.array([[True, True, True, True, False]]))


def test_someone_just_in_view_was_walking_not_standing() -> None:
    """Social-PEC's input: a track's leading gap is walked backward at its first observed velocity
    (Social-PEC read a stand-then-walk track as someone starting off, slow, and the robot drove into
    people who had just come into view); with one observation there is no velocity, so standing."""
    pos = np.zeros((3, 6, 2))
    pos[0, 3:, 0] = [1.0, 1.5, 2.0]
    pos[1, 5] = [3.0, 3.0]
    pos[2, :, 1] = np.arange(6.0)
    mask = np.zeros((3, 6), bool)
    mask[0, 3:] = mask[1, 5] = mask[2] = True
    mask[2, 2] = False  # an inner gap keeps the last position before it
    walked = History(pos, mask).walked_in()
    np.testing.assert_allclose(walked[0, :, 0], [-0.5, 0.0, 0.5, 1.0, 1.5, 2.0])
    np.testing.assert_array_equal(walked[1], np.full((6, 2), 3.0))
    np.testing.assert_array_equal(walked[2], History(pos, mask).filled()[2])


def test_constant_velocity_extrapolates_straight_lines() -> None:
    hist = History.full(
        np.stack([np.c_[np.arange(8.0), np.zeros(8)], np.c_[np.zeros(8), -0.5 * np.arange(8.0)]])
    )
    fc = ConstantVelocity().forecast(hist, horizon=3, n_samples=0, rng=np.random.default_rng(0))
    np.testing.assert_allclose(fc.mean[0], [[8, 0], [9, 0], [10, 0]])
    np.testing.assert_allclose(fc.mean[1], [[0.0, -4.0], [0.0, -4.5], [0.0, -5.0]])
    assert np.all(np.diff(fc.cov[..., 0, 0], axis=1) > 0)  # uncertainty grows with time


def test_sampled_heading_spreads_as_asked() -> None:
    hist = History.full(np.c_[np.arange(8.0), np.zeros(8)][None])
    cvh = ConstantVelocity(name="cv-heading", heading_std_deg=25.0)
    fc = cvh.forecast(hist, horizon=12, n_samples=4000, rng=np.random.default_rng(0))
    assert fc.samples is not None and fc.samples.shape == (1, 4000, 12, 2)
    step = fc.samples[0, :, 0] - [7, 0]
    angle = np.degrees(np.arctan2(step[:, 1], step[:, 0]))
    assert angle.std() == pytest.approx(25.0, rel=0.05)
    np.testing.assert_allclose(np.linalg.norm(step, axis=1), 1.0)  # speed untouched
    again = cvh.forecast(hist, horizon=12, n_samples=4000, rng=np.random.default_rng(0))
    assert again.samples is not None and np.array_equal(fc.samples, again.samples)


def test_moment_matching() -> None:
    rng = np.random.default_rng(1)
    s = rng.normal(size=(2, 5000, 3, 2)) * [1.0, 2.0] + 3.0
    fc = Forecast.from_samples(s)
    np.testing.assert_allclose(fc.mean, 3.0, atol=0.1)
    np.testing.assert_allclose(fc.cov[..., 0, 0], 1.0, atol=0.1)
    np.testing.assert_allclose(fc.cov[..., 1, 1], 4.0, atol=0.3)
