import dataclasses
import itertools
import json
from pathlib import Path

import numpy as np
import pytest
import torch

from simcrowd.core.errors import UnknownNameError
from simcrowd.core.types import Forecast, History
from simcrowd.prediction.data import Windows, load_split, subset_windows
from simcrowd.prediction.evaluation import (
    COV_FLOOR_M2,
    RELIABILITY_LEVELS,
    calibrate_sample_scale,
    calibration,
    evaluate_windows,
    fit_axis_scales,
    fit_cov_calibration,
    window_batches,
)
from simcrowd.prediction.forecast_scores import (
    chi2_2dof_radius_sq,
    collisions,
    expected_sample_coverage,
    window_pairs,
)
from simcrowd.prediction.predictors.checkpoint import read_checkpoint, save_checkpoint
from simcrowd.prediction.predictors.registry import WEIGHT_NAMES, SocialPEC, shipped_weights
from simcrowd.prediction.predictors.social_pec import (
    MODEL_CONFIGS,
    SocialPECConfig,
    SocialPECNet,
    ego_frames,
    finite_k_factor,
    model_config,
    scale_cov,
)
from simcrowd.prediction.training import calibrate_checkpoint
from simcrowd.tooling.cli import main

SMALL = SocialPECConfig(
    target_patterns=6, target_channels=6, context_patterns=6, context_channels=6, hidden=(8,)
)


def test_batches_cover_every_window_once(tiny_data: Path) -> None:
    w = load_split(tiny_data, "univ", "test")
    batches = window_batches(w, 20)
    assert batches[0][0] == 0 and batches[-1][1] == w.n_windows
    assert all(a < b for a, b in batches) and all(b == c for (_, b), (c, _) in itertools.pairwise(batches))


def test_evaluation_is_reproducible_and_seed_dependent(tiny_data: Path, tmp_path: Path, capsys) -> None:
    torch.manual_seed(0)
    save_checkpoint(tmp_path / "w.safetensors", SocialPECNet(SMALL))
    args = ["predict", "evaluate", "--data", str(tiny_data), "--weights", str(tmp_path / "w.safetensors")]

    def run(*extra: str, folds: tuple[str, ...] = ("eth", "zara1")) -> dict:
        fold_args = [a for f in folds for a in ("--fold", f)]
        assert main([*args, "--json", "--quiet", *fold_args, *extra]) == 0
        return json.loads(capsys.readouterr().out)["results"]["social-pec"]

    first, again, other = run(), run(), run("--seed", "1")
    metrics = ("ade_ped", "fde_ped", "ade_scene", "fde_scene", "nll")
    for f in ("eth", "zara1"):
        for k in metrics:
            assert first[f][k] == again[f][k]
    assert first["eth"]["ade_ped"] != other["eth"]["ade_ped"]
    assert "average" not in first  # only over all five folds
    # A fold draws the same samples whichever folds run beside it: one fold reproduces its row of
    # a five-fold table.
    alone = run(folds=("zara1",))["zara1"]
    assert all(alone[k] == first["zara1"][k] for k in metrics)


def _without_seconds(x: object) -> object:
    if isinstance(x, dict):
        return {k: _without_seconds(v) for k, v in x.items() if k not in ("seconds", "workers")}
    return x


def test_workers_give_the_same_numbers_as_one_process(tiny_data: Path, tmp_path: Path, capsys) -> None:
    torch.manual_seed(0)
    save_checkpoint(tmp_path / "w.safetensors", SocialPECNet(SMALL))
    w = load_split(tiny_data, "univ", "test")
    assert len(window_batches(w, 200)) > 2  # the workers share the fold's batches between them
    args = [
        "predict", "evaluate", "--data", str(tiny_data), "--weights", str(tmp_path / "w.safetensors"),
        "--fold", "univ", "--fold", "zara1", "--predictor", "social-pec", "--predictor", "cv-heading",
        "--samples", "200", "--inference", "eager", "--json", "--quiet",
    ]  # fmt: skip

    def run(*extra: str) -> dict:
        assert main([*args, *extra]) == 0
        return json.loads(capsys.readouterr().out)

    one, two = run(), run("--workers", "2")
    assert two["protocol"]["workers"] == 2
    assert _without_seconds(one) == _without_seconds(two)
    assert one["results"]["social-pec"]["univ"]["col_pct"] > 0  # samples that meet: the flags compared


def test_more_samples_never_hurt_best_of_k(tiny_data: Path) -> None:
    net = SocialPECNet(SMALL).eval()
    w = load_split(tiny_data, "hotel", "test")
    r5 = evaluate_windows(SocialPEC(net), w, n_samples=5, rng=np.random.default_rng(0))
    r40 = evaluate_windows(SocialPEC(net), w, n_samples=40, rng=np.random.default_rng(0))
    assert r40["ade_ped"] <= r5["ade_ped"] and r40["fde_ped"] <= r5["fde_ped"]


def test_calibration_picks_the_best_candidate(tiny_data: Path) -> None:
    net = SocialPECNet(SMALL).eval()
    w = subset_windows(load_split(tiny_data, "eth", "val"), 10)
    scale, table = calibrate_sample_scale(net, w, scales=[0.5, 1.0, 3.0])
    assert [r["sample_scale"] for r in table] == [0.5, 1.0, 3.0]
    assert scale == min(table, key=lambda r: r["ade_ped"] + r["fde_ped"])["sample_scale"]
    assert net.config.sample_scale == 1.0  # the network is left as it was


def test_named_model_configs() -> None:
    assert model_config("paper") == SocialPECConfig()
    assert set(MODEL_CONFIGS) >= {"paper", "residual-r4"}
    with pytest.raises(UnknownNameError, match="did you mean 'paper'"):
        model_config("papr")


@pytest.mark.parametrize("name", WEIGHT_NAMES)
def test_shipped_weights_load_and_forecast(name: str) -> None:
    pec = SocialPEC.load(fold=name)
    assert pec.info["train"]["fold"] == name
    assert shipped_weights(name).name == f"social_pec_{name}.safetensors"
    hist = History.full(
        np.stack([np.c_[np.arange(8.0) * 0.5, np.zeros(8)], np.c_[np.zeros(8), 4 - np.arange(8.0) * 0.5]])
    )
    fc = pec.forecast(hist, horizon=12, n_samples=0, rng=np.random.default_rng(0))
    assert fc.mean.shape == (2, 12, 2) and np.isfinite(fc.cov).all()
    # Every shipped checkpoint carries its covariance calibration, fitted on its validation split.
    cfg = pec.net.config
    assert len(cfg.cov_scale) == len(cfg.sampled_cov_scale) == 12 and cfg.noise_corr > 0
    assert pec.info["cov_calibration"]["method"] == "nll"
    raw = SocialPEC(SocialPECNet(cfg.uncalibrated()).eval())
    raw.net.load_state_dict(pec.net.state_dict())
    base = raw.forecast(hist, horizon=12, n_samples=0, rng=np.random.default_rng(0))
    assert np.array_equal(base.mean, fc.mean)  # calibration leaves the mean alone
    # The running sum is far too narrow past the first steps: the calibration widens it there.
    assert (
        np.trace(fc.cov[:, -1], axis1=-2, axis2=-1).min()
        > 4 * np.trace(base.cov[:, -1], axis1=-2, axis2=-1).max()
    )
    # A walker alone on a straight line keeps walking forward at about its speed.
    assert 4.5 < fc.mean[0, -1, 0] < 10.5 and abs(fc.mean[0, -1, 1]) < 1.5


def test_shipped_model_beats_constant_velocity_on_the_eth_test_fold(real_data: Path, capsys) -> None:
    assert (
        main(
            [
                "predict",
                "evaluate",
                "--data",
                str(real_data),
                "--fold",
                "eth",
                "--predictor",
                "social-pec",
                "--predictor",
                "cv",
                "--json",
                "--quiet",
            ]
        )
        == 0
    )
    res = json.loads(capsys.readouterr().out)["results"]
    pec, cv = res["social-pec"]["eth"], res["cv"]["eth"]
    assert pec["n_peds"] == 181
    assert pec["ade_ped"] < cv["ade_ped"] and pec["fde_ped"] < cv["fde_ped"]
    assert pec["ade_scene"] < cv["ade_scene"] and pec["fde_scene"] < cv["fde_scene"]
    # With the covariance calibration (fitted on validation windows only) the K-sample Gaussian is
    # more likely than constant velocity's, and so is the deterministic forecast's.
    assert pec["nll"] < cv["nll"]
    det_nll = np.mean(pec["calibration"]["deterministic"]["nll"])
    assert det_nll < np.mean(cv["calibration"]["deterministic"]["nll"])


def test_weights_folder_gives_each_fold_its_own(tmp_path: Path) -> None:
    from simcrowd.prediction.evaluation import fold_weights

    assert fold_weights(None, "eth") is None
    assert fold_weights(tmp_path, "zara1") == tmp_path / "social_pec_zara1.safetensors"
    assert fold_weights(tmp_path / "one.safetensors", "eth") == tmp_path / "one.safetensors"


def walk(start: tuple[float, float], step_m: tuple[float, float], horizon: int = 12) -> np.ndarray:
    """A straight path ``(horizon, 2)`` from ``start`` (at step 1) moving ``step_m`` per step."""
    return np.asarray(start) + np.arange(horizon)[:, None] * np.asarray(step_m)


def test_col_flags_a_close_crossing_and_not_a_distant_one() -> None:
    # A walks along x, B along y offset by dx; both pass the origin at step 3.
    def paths(dx: float) -> np.ndarray:
        return np.stack([walk((-1.0, 0.0), (0.5, 0.0)), walk((dx, -1.0), (0.0, 0.5))])[:, None]

    offsets = np.array([0, 2])
    assert collisions(paths(0.1), offsets).tolist() == [[True], [True]]
    assert collisions(paths(1.0), offsets).tolist() == [[False], [False]]
    # The same two paths in different windows never meet.
    assert not collisions(paths(0.1), np.array([0, 1, 2])).any()


def test_col_checks_between_steps_and_only_the_first_four() -> None:
    offsets = np.array([0, 2])
    # Closest approach (0.05 m) half-way between steps 2 and 3; at the steps they are 0.39 m apart.
    between = np.stack([walk((-0.75, 0.0), (0.5, 0.0)), walk((0.05, -0.75), (0.0, 0.5))])[:, None]
    assert collisions(between, offsets).all()
    assert not collisions(between, offsets, n_interp=0).any()
    # They meet at step 6: outside Social-NCE's four steps, inside all twelve.
    late = np.stack([walk((-2.5, 0.0), (0.5, 0.0)), walk((0.0, -2.5), (0.0, 0.5))])[:, None]
    assert not collisions(late, offsets).any()
    assert collisions(late, offsets, n_steps=12).all()


def test_col_is_per_joint_sample_and_per_pedestrian() -> None:
    # Window of three; sample 0: A meets B, C far away; sample 1: nobody meets.
    a, b, c = walk((-1.0, 0.0), (0.5, 0.0)), walk((0.0, -1.0), (0.0, 0.5)), walk((5.0, 5.0), (0.0, 0.5))
    s0 = np.stack([a, b, c])
    s1 = np.stack([a, b + 2.0, c])
    flags = collisions(np.stack([s0, s1], axis=1), np.array([0, 3]))
    assert flags.tolist() == [[True, False], [True, False], [False, False]]


def col_reference(paths: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """Slow reference for ``collisions``: Social-NCE's loop, one primary pedestrian and sample at a time."""
    flags = np.zeros(paths.shape[:2], dtype=bool)
    for w in range(len(offsets) - 1):
        for i in range(offsets[w], offsets[w + 1]):
            for k in range(paths.shape[1]):
                for jj in range(offsets[w], offsets[w + 1]):
                    if jj == i:
                        continue
                    for h in range(3):  # segments between steps 1..4, 4 inner points each
                        for t in np.linspace(0, 1, 6):
                            p = (1 - t) * paths[i, k, h] + t * paths[i, k, h + 1]
                            q = (1 - t) * paths[jj, k, h] + t * paths[jj, k, h + 1]
                            flags[i, k] |= bool(np.linalg.norm(p - q) < 0.2)
    return flags


def test_col_matches_the_slow_reference() -> None:
    rng = np.random.default_rng(3)
    sizes = rng.integers(2, 6, size=12)
    offsets = np.r_[0, np.cumsum(sizes)]
    # Pedestrians of a window start within a metre and a half and wander: some pairs collide.
    start = np.repeat(rng.uniform(-20, 20, (len(sizes), 2)), sizes, axis=0) + rng.uniform(
        -0.75, 0.75, (offsets[-1], 2)
    )
    paths = start[:, None, None] + np.cumsum(rng.normal(0, 0.25, (offsets[-1], 5, 12, 2)), axis=2)
    fast = collisions(paths, offsets)
    assert 0 < fast.mean() < 1
    np.testing.assert_array_equal(fast, col_reference(paths, offsets))
    pairs = window_pairs(offsets)
    assert len(pairs[0]) == (sizes * (sizes - 1) // 2).sum()


def known_gaussians(rng: np.random.Generator, m: int) -> tuple[np.ndarray, np.ndarray]:
    """Means ``(m, 12, 2)`` and correlated, anisotropic, growing covariances ``(m, 12, 2, 2)``."""
    mean = rng.normal(0, 3, (m, 12, 2))
    sx, sy, rho = np.linspace(0.3, 2.0, 12), np.linspace(0.2, 1.0, 12), 0.6
    cov = np.stack([np.stack([sx**2, rho * sx * sy], -1), np.stack([rho * sx * sy, sy**2], -1)], -2)
    return mean, np.broadcast_to(cov, (m, 12, 2, 2))


def test_coverage_of_the_true_gaussian_is_nominal() -> None:
    rng = np.random.default_rng(0)
    mean, cov = known_gaussians(rng, 4000)
    truth = mean + np.einsum("mhij,mhj->mhi", np.linalg.cholesky(cov), rng.standard_normal(mean.shape))
    cal = calibration(mean, cov, truth)
    assert len(cal["cover_1sigma_pct"]) == 12 and np.shape(cal["reliability_pct"]) == (12, 9)
    # 4000 draws per step: a binomial standard error under 0.8 points.
    np.testing.assert_allclose(cal["cover_1sigma_pct"], 100 * (1 - np.exp(-0.5)), atol=3)
    np.testing.assert_allclose(cal["cover_2sigma_pct"], 100 * (1 - np.exp(-2)), atol=3)
    np.testing.assert_allclose(
        cal["reliability_pct"], np.broadcast_to(100 * RELIABILITY_LEVELS, (12, 9)), atol=3
    )
    # The NLL of the truth is the Gaussian's entropy, log(2 pi e sqrt(det)).
    entropy = np.log(2 * np.pi * np.e * np.sqrt(np.linalg.det(cov[0])))
    np.testing.assert_allclose(cal["nll"], entropy, atol=0.1)
    # A forecast twice too wide covers far more than nominal.
    assert np.all(np.asarray(calibration(mean, 4 * cov, truth)["cover_1sigma_pct"]) > 75)


def test_coverage_of_moment_matched_samples_is_the_finite_k_value() -> None:
    # Truth and K samples from one Gaussian: the samples' moment-matched Gaussian covers what
    # Hotelling's T^2 says (35.6 / 80.7 % for K = 20), a little under nominal; near nominal for large K.
    rng = np.random.default_rng(1)
    for k, m in ((20, 4000), (400, 300)):
        mean, cov = known_gaussians(rng, m)
        chol = np.linalg.cholesky(cov)
        noise = rng.standard_normal((m, k + 1, 12, 2))
        draws = mean[:, None] + np.einsum("mhij,mkhj->mkhi", chol, noise)  # the truth, then K samples
        truth = draws[:, 0]
        fc = Forecast.from_samples(draws[:, 1:])
        cal = calibration(fc.mean, fc.cov, truth)
        expect = 100 * expected_sample_coverage(np.array([1.0, 4.0]), k)
        # Pooled over the 12 steps: at least 3600 draws, a standard error under 0.9 points.
        assert np.mean(cal["cover_1sigma_pct"]) == pytest.approx(expect[0], abs=2.5)
        assert np.mean(cal["cover_2sigma_pct"]) == pytest.approx(expect[1], abs=2.5)
    assert expected_sample_coverage(1.0, 20) == pytest.approx(0.356, abs=1e-3)
    assert expected_sample_coverage(1.0, 10**6) == pytest.approx(1 - np.exp(-0.5), abs=1e-5)
    assert chi2_2dof_radius_sq(1 - np.exp(-2)) == pytest.approx(4.0)


def test_cli_prints_col_and_calibration_and_plots(tiny_data: Path, tmp_path: Path, capsys) -> None:
    args = ["predict", "evaluate", "--data", str(tiny_data), "--fold", "zara1", "--fold", "univ", "--quiet"]
    args += ["--predictor", "cv", "--predictor", "cv-heading"]
    plot = tmp_path / "plots" / "reliability.png"
    assert main([*args, "--plot", str(plot)]) == 0
    out = capsys.readouterr().out
    assert "COL (%)" in out and "| ground truth |" in out and "4.70 %" in out and "2.96 %" in out
    assert "| cv-heading | sampled |" in out and "| cv | sampled | n/a |" in out
    assert plot.stat().st_size > 10_000 and plot.read_bytes()[:4] == b"\x89PNG"
    assert main([*args, "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    cvh = res["results"]["cv-heading"]["univ"]
    assert 0 <= cvh["col_pct"] <= cvh["col_scene_pct"] <= 100
    assert res["results"]["cv"]["univ"]["calibration"]["sampled"] is None
    for form in ("deterministic", "sampled"):
        assert len(cvh["calibration"][form]["cover_2sigma_pct"]) == 12
    assert set(res["ground_truth"]) == {"zara1", "univ"}
    assert res["protocol"]["col_reference_pct"]["Social-STGCNN + Social-NCE"] == 2.96
    # A plot path that is a folder is refused before any work.
    assert main([*args, "--plot", str(tmp_path)]) == 2


def test_extras_leave_the_sampled_metrics_unchanged(tiny_data: Path) -> None:
    # The deterministic forecast for calibration has its own generator: same samples, same ADE/FDE.
    net = SocialPECNet(SMALL).eval()
    w = load_split(tiny_data, "zara2", "test")
    plain = evaluate_windows(SocialPEC(net), w, n_samples=8, rng=np.random.default_rng(4))
    full = evaluate_windows(SocialPEC(net), w, n_samples=8, rng=np.random.default_rng(4), extras=True)
    assert {k: full[k] for k in plain} == plain
    assert set(full["calibration"]) == {"deterministic", "sampled"} and 0 <= full["col_pct"] <= 100


def scaled_gaussian_residuals(
    rng: np.random.Generator, m: int, scale: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Ego-frame residuals ``(m, H, 2)`` drawn from ``N(0, S C S + floor)`` and the model's ``C``."""
    h = len(scale)
    sx, sy, rho = np.linspace(0.05, 1.0, h), np.linspace(0.04, 0.6, h), 0.4
    cov = np.stack([np.stack([sx**2, rho * sx * sy], -1), np.stack([rho * sx * sy, sy**2], -1)], -2)
    s = scale[:, :, None] * np.eye(2)  # (H, 2, 2) diagonal
    true = s @ cov @ s + COV_FLOOR_M2 * np.eye(2)
    resid = np.einsum("hij,mhj->mhi", np.linalg.cholesky(true), rng.standard_normal((m, h, 2)))
    return resid, np.broadcast_to(cov, (m, h, 2, 2))


def test_fitting_recovers_the_scale_of_a_known_gaussian() -> None:
    rng = np.random.default_rng(0)
    scale = np.c_[np.linspace(0.5, 3.0, 5), np.linspace(2.0, 1.0, 5)]  # along, across
    resid, cov = scaled_gaussian_residuals(rng, 3000, scale)
    fit = fit_axis_scales(resid, cov)
    assert fit.shape == (5, 2)
    np.testing.assert_allclose(fit, scale, rtol=0.04)  # 3000 draws: a few per cent
    # One scale per step, when both axes share it.
    same = np.repeat(scale[:, :1], 2, axis=1)
    resid, cov = scaled_gaussian_residuals(rng, 3000, same)
    iso = fit_axis_scales(resid, cov, isotropic=True)
    assert np.array_equal(iso[:, 0], iso[:, 1])
    np.testing.assert_allclose(iso, same, rtol=0.04)
    # Split-conformal: the 2-sigma ellipse holds at least 86.5 % of the fitted residuals, and the
    # scale is near the true one (the residuals are Gaussian).
    conf = fit_axis_scales(resid, cov, method="conformal")
    cal = calibration(np.zeros_like(resid), cov * conf[None, :, :1, None] ** 2, resid)
    assert min(cal["cover_2sigma_pct"]) >= 100 * (1 - np.exp(-2))
    np.testing.assert_allclose(conf, same, rtol=0.06)
    with pytest.raises(UnknownNameError, match="calibration method"):
        fit_axis_scales(resid, cov, method="isotonic")


def test_the_fitted_calibration_maximises_the_likelihood_of_its_windows(tiny_data: Path) -> None:
    torch.manual_seed(0)
    net = SocialPECNet(SMALL).eval()
    w = load_split(tiny_data, "eth", "val")
    config, report = fit_cov_calibration(net, w, n_samples=6, sample_windows=8)
    assert net.config == SMALL  # the network is left as it was
    assert len(config.cov_scale) == len(config.sampled_cov_scale) == 12
    assert report["windows"] == {"deterministic": w.n_windows, "sampled": 8}
    for form in ("deterministic", "sampled"):
        before, after = report[form]["before"], report[form]["after"]
        assert sum(after["nll"]) <= sum(before["nll"]) + 1e-9
        assert len(after["cover_2sigma_pct"]) == 12
    # Stored for K -> infinity: the fitted K-sample scales divided by sqrt(finite_k_factor(K)).
    np.testing.assert_allclose(
        np.asarray(config.sampled_cov_scale) * np.sqrt(finite_k_factor(6)),
        report["sampled"]["scale"],
        rtol=1e-4,
    )
    # The calibrated forecast: the same mean and samples, and the calibrated covariances.
    hist = History.full(w.traj[:5, :8])
    raw, cal = SocialPEC(net), SocialPEC(SocialPECNet(config).eval())
    cal.net.load_state_dict(net.state_dict())
    for k in (0, 6):
        a = raw.forecast(hist, horizon=12, n_samples=k, rng=np.random.default_rng(1))
        b = cal.forecast(hist, horizon=12, n_samples=k, rng=np.random.default_rng(1))
        assert np.array_equal(a.mean, b.mean)
        if a.samples is None or b.samples is None:
            assert a.samples is None and b.samples is None
        else:
            assert np.array_equal(a.samples, b.samples)
        rows = np.asarray(config.sampled_cov_scale if k else config.cov_scale)
        factor = np.sqrt(finite_k_factor(k)) if k else 1.0
        rot = ego_frames(torch.from_numpy(hist.positions).float(), SMALL.still_m)[1].double().numpy()
        np.testing.assert_allclose(b.cov, scale_cov(a.cov, rot, rows * factor), rtol=1e-9, atol=1e-15)


def test_calibrate_command_writes_the_calibration_and_keeps_the_weights(
    tiny_data: Path, tmp_path: Path, capsys
) -> None:
    torch.manual_seed(0)
    path = tmp_path / "w.safetensors"
    net = SocialPECNet(dataclasses.replace(SMALL, sample_scale=1.25))
    save_checkpoint(path, net, {"train": {"fold": "hotel"}})
    args = ["predict", "calibrate", "--data", str(tiny_data), "--fold", "hotel", "--weights", str(path)]
    assert main([*args, "--keep-sample-scale", "--samples", "5", "--quiet"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["sample_scale"] == 1.25 and out["cov_calibration"]["samples"] == 5
    back, info = read_checkpoint(path)
    for k, v in net.state_dict().items():
        assert torch.equal(back.state_dict()[k], v), k  # bit for bit
    assert back.config.sample_scale == 1.25 and len(back.config.cov_scale) == 12
    assert info["train"] == {"fold": "hotel"} and info["cov_calibration"]["method"] == "nll"
    assert main([*args, "--keep-sample-scale", "--scales", "1", "--quiet"]) == 2  # one or the other
    assert main([*args, "--keep-sample-scale", "--samples", "5", "--joint-noise", "0.9", "1", "0.3"]) == 0
    capsys.readouterr()
    back, _ = read_checkpoint(path)
    assert (back.config.noise_corr, back.config.noise_corr_m, back.config.noise_corr_mps) == (0.9, 1.0, 0.3)
    assert main([*args, "--keep-sample-scale", "--joint-noise", "1.5", "1", "0.3", "--quiet"]) == 2


def test_the_sampled_form_is_the_predictors_own_gaussian(tiny_data: Path) -> None:
    # A sampled calibration that doubles every standard deviation covers more than the raw one.
    net = SocialPECNet(SMALL).eval()
    w = load_split(tiny_data, "zara1", "test")
    doubled = SocialPECNet(dataclasses.replace(SMALL, sampled_cov_scale=((2.0, 2.0),))).eval()
    doubled.load_state_dict(net.state_dict())
    a = evaluate_windows(SocialPEC(net), w, n_samples=8, rng=np.random.default_rng(0), extras=True)
    b = evaluate_windows(SocialPEC(doubled), w, n_samples=8, rng=np.random.default_rng(0), extras=True)
    assert a["ade_ped"] == b["ade_ped"] and a["col_pct"] == b["col_pct"]
    assert a["calibration"]["deterministic"] == b["calibration"]["deterministic"]
    cover_a = np.asarray(a["calibration"]["sampled"]["cover_2sigma_pct"])
    cover_b = np.asarray(b["calibration"]["sampled"]["cover_2sigma_pct"])
    assert (cover_b >= cover_a).all() and (cover_b > cover_a).any()


def test_calibrate_checkpoint_fits_the_scales_the_truth_was_drawn_with(
    tiny_data: Path, tmp_path: Path
) -> None:
    """Futures drawn from the raw forecast's own Gaussians with the standard deviations doubled
    along each pedestrian's heading and halved across it: the checkpoint is rewritten with those
    scales at every step (the deterministic form's maximum likelihood, to sampling error), its
    weights and sampling scale untouched."""
    torch.set_num_threads(1)
    torch.manual_seed(0)
    net = SocialPECNet(SMALL).eval()
    path = tmp_path / "w.safetensors"
    save_checkpoint(path, net, {"train": {"fold": "eth"}})
    val = load_split(tiny_data, "eth", "val")
    copies = 8  # the same observations, each with its own future: 736 residuals a step
    obs = np.concatenate([val.traj[:, :8]] * copies)
    offsets = np.concatenate([[0], *(val.offsets[1:] + c * val.n_peds for c in range(copies))])
    groups = np.repeat(np.arange(len(offsets) - 1), np.diff(offsets))
    fc = SocialPEC(net).forecast(
        History.full(obs), horizon=12, n_samples=0, rng=np.random.default_rng(0), groups=groups
    )
    rot = ego_frames(torch.from_numpy(obs).float(), SMALL.still_m)[1].double().numpy()
    true_scale = np.array([[2.0, 0.5]] * 12)
    chol = np.linalg.cholesky(scale_cov(fc.cov, rot, true_scale))
    z = np.random.default_rng(1).standard_normal(fc.mean.shape)
    future = fc.mean + np.einsum("mhij,mhj->mhi", chol, z)
    drawn = Windows(
        np.concatenate([obs, future], axis=1).astype(np.float32),
        offsets,
        val.scene * copies,
        np.concatenate([val.start_frame] * copies),
    )
    # An untrained net's 3 samples give a degenerate sampled form, whose error laws do not fit (the
    # test below); the scales are what is checked here.
    scale, _, report = calibrate_checkpoint(path, drawn, scales=None, n_samples=3, progress=False, laws=False)
    back, info = read_checkpoint(path)
    fitted = np.asarray(back.config.cov_scale)
    np.testing.assert_allclose(fitted, true_scale, rtol=0.12)  # each step: ~3 % sampling error
    np.testing.assert_allclose(np.exp(np.log(fitted).mean(0)), true_scale[0], rtol=0.03)  # pooled over steps
    assert info["cov_calibration"]["deterministic"]["scale"] == report["deterministic"]["scale"]
    assert scale == back.config.sample_scale == SMALL.sample_scale
    for k, v in net.state_dict().items():
        assert torch.equal(back.state_dict()[k], v), k
