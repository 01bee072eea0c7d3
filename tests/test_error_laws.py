"""Error laws: regions at any level and back-offs that hold what they say, their fits, the MPC's rows
under them, adaptive conformal regions, and the in-loop region coverage."""

from __future__ import annotations

import math

import numpy as np
import pytest
from test_metrics import make_log

from simcrowd.core.errors import ConfigError, UnknownNameError
from simcrowd.core.laws import CONFORMAL_LEVELS, GAUSSIAN, ErrorLaw
from simcrowd.core.types import Forecast, History, PlanResult, PlanStatus
from simcrowd.prediction.error_laws import fit_conformal, fit_mixture_spread, fit_student_t
from simcrowd.prediction.predictors.registry import SocialPEC, make_predictor
from simcrowd.simulation.metrics import episode_metrics
from simcrowd.simulation.planners.mpc.model import MPCConfig, kappa
from simcrowd.simulation.planners.mpc.risk import AdaptiveRegions, scaled_rows

LEVELS = (0.5, 0.8, 0.9, 0.95, 0.99)


def student_t_draws(n: int, h: int, nu: float, c: float, rng: np.random.Generator) -> np.ndarray:
    """``(n, h, 2)`` bivariate Student-t errors: a Gaussian of scale c over sqrt(chi2_nu / nu)."""
    z = rng.standard_normal((n, h, 2))
    w = rng.chisquare(nu, size=(n, h, 1)) / nu
    return c * z / np.sqrt(w)


def test_the_gaussian_law_is_the_chi_square_ellipse_and_the_normal_quantile() -> None:
    h = 3
    for p in LEVELS:
        assert GAUSSIAN.radius_sq(p, h) == pytest.approx(np.full(h, -2 * math.log(1 - p)))
        assert GAUSSIAN.backoff(p, h) == pytest.approx(np.full(h, kappa(1 - p)))
    u = np.random.default_rng(0).standard_normal((200_000, 1, 2))
    for p in LEVELS:  # the region holds p of the draws
        assert ((u**2).sum(-1) <= GAUSSIAN.radius_sq(p, 1)).mean() == pytest.approx(p, abs=0.003)


def test_a_student_t_fit_recovers_its_law_and_its_regions_hold_at_every_level() -> None:
    rng = np.random.default_rng(1)
    nu, c = np.array([0.8, 1.5, 4.0]), np.array([0.3, 0.5, 1.0])
    u = np.concatenate([student_t_draws(20_000, 1, n, s, rng) for n, s in zip(nu, c, strict=True)], axis=1)
    law = fit_student_t(u)
    assert law.form == "student_t"
    np.testing.assert_allclose(law.dof, nu, rtol=0.08)
    np.testing.assert_allclose(law.scale, c, rtol=0.05)
    fresh = np.concatenate(
        [student_t_draws(50_000, 1, n, s, rng) for n, s in zip(nu, c, strict=True)], axis=1
    )
    r2 = (fresh**2).sum(-1)
    e = rng.normal(size=(50_000, 3, 2))
    along = (fresh * e).sum(-1) / np.linalg.norm(e, axis=-1)  # the error along random directions
    for p in LEVELS:
        np.testing.assert_allclose((r2 <= law.radius_sq(p, 3)).mean(0), p, atol=0.01)
        np.testing.assert_allclose((along <= law.backoff(p, 3)).mean(0), p, atol=0.01)
    # Heavier tails than a Gaussian of the same bulk: the 99 % region is wider than the 50 % one
    # by far more than the Gaussian's ratio (6.6).
    assert law.radius_sq(0.99, 1)[0] / law.radius_sq(0.5, 1)[0] > 20


def test_gaussian_errors_fit_the_largest_dof_and_a_degenerate_fit_is_refused() -> None:
    rng = np.random.default_rng(2)
    law = fit_student_t(rng.standard_normal((20_000, 2, 2)))
    assert min(law.dof) > 50  # the Gaussian limit
    np.testing.assert_allclose(law.scale, 1.0, rtol=0.03)
    spike = np.zeros((1000, 1, 2))
    spike[:3] = 1.0  # almost every error exactly 0: the scale's likelihood grows without bound
    with pytest.raises(ConfigError, match=r"^fold eth: step 1: the degrees-of-freedom fit did not converge"):
        fit_student_t(spike, where="fold eth")


def test_conformal_regions_hold_at_least_their_level_on_exchangeable_errors() -> None:
    rng = np.random.default_rng(3)
    law = fit_conformal(student_t_draws(4000, 2, 1.2, 0.4, rng))
    fresh = student_t_draws(100_000, 2, 1.2, 0.4, rng)
    r2 = (fresh**2).sum(-1)
    along = fresh[..., 0]
    for p in LEVELS:
        # Split conformal holds p on average over calibration sets; one set of n = 4000 is off by
        # its sampling error, sqrt(p (1 - p) / n), and at most 1 / (n + 1) above by the rank.
        sd = math.sqrt(p * (1 - p) / 4000)
        cover = (r2 <= law.radius_sq(p, 2)).mean(0)
        assert (cover >= p - 3 * sd).all() and (cover <= p + 3 * sd + 1 / 4001).all(), (p, cover)
        assert ((along <= law.backoff(p, 2)).mean(0) >= p - 3 * sd).all()
    with pytest.raises(ConfigError, match=r"beyond its table.s last level 0\.999"):
        law.radius_sq(0.9995, 2)
    with pytest.raises(ConfigError, match=r"^level: expected a probability in \(0, 1\), found 1.5$"):
        law.radius_sq(1.5, 2)
    with pytest.raises(ConfigError, match=r"expected a probability in \(0, 1\), found 0"):
        GAUSSIAN.backoff(0, 2)


def test_a_law_survives_its_dict_and_a_bad_one_is_refused() -> None:
    rng = np.random.default_rng(4)
    law = fit_conformal(rng.standard_normal((500, 2, 2)))
    assert ErrorLaw.from_dict(law.to_dict()) == law
    bad = dict(law.to_dict(), region_sq=[list(reversed(r)) for r in law.region_sq])
    with pytest.raises(ConfigError, match="must not decrease with the level"):
        ErrorLaw.from_dict(bad)
    with pytest.raises(UnknownNameError, match="unknown error law 'student'; did you mean 'student_t'"):
        ErrorLaw("student")
    assert len(law.region_sq[0]) == len(CONFORMAL_LEVELS)


def test_the_mixture_spread_of_maximum_likelihood_is_the_one_the_truth_was_drawn_with() -> None:
    rng = np.random.default_rng(5)
    samples = rng.normal(size=(3000, 20, 2, 2))
    spread = np.array([0.1, 0.4])
    pick = rng.integers(20, size=3000)
    truth = samples[np.arange(3000), pick] + rng.normal(size=(3000, 2, 2)) * spread[None, :, None]
    np.testing.assert_allclose(fit_mixture_spread(samples, truth), spread, rtol=0.06)


def test_shipped_social_pec_forecasts_carry_the_law_asked_for() -> None:
    pred = make_predictor("social-pec-t", fold="zara1")
    hist_xy = np.stack([np.linspace([0, 0], [2.8, 0], 8), np.linspace([5, 1], [5, 3.8], 8)])

    fc = pred.forecast(History.full(hist_xy), horizon=12, n_samples=0, rng=np.random.default_rng(0))
    assert fc.law.form == "student_t" and len(fc.law.dof) == 12
    sampled = pred.forecast(History.full(hist_xy), horizon=12, n_samples=5, rng=np.random.default_rng(0))
    assert sampled.law.form == "student_t" and sampled.law != fc.law  # each form has its own fit
    assert (
        make_predictor("social-pec", fold="zara1")
        .forecast(History.full(hist_xy), horizon=12, n_samples=0, rng=np.random.default_rng(0))
        .law
        == GAUSSIAN
    )
    bare = SocialPEC.load(fold="zara1")
    bare.net.config = bare.net.config.uncalibrated()
    with pytest.raises(ConfigError, match=r"has no conformal law .*simcrowd predict calibrate --laws-only"):
        SocialPEC(bare.net, law="conformal")


def test_the_mpc_rows_back_off_by_the_law_at_their_level() -> None:
    cfg = MPCConfig(delta=0.05)
    cov = np.tile(np.eye(2), (cfg.slots, cfg.horizon, 1, 1))
    active = np.zeros(cfg.slots, bool)
    active[:2] = True
    same, kap = scaled_rows(cov, active, GAUSSIAN, 0.4, 12, cfg)
    assert same is cov and kap == pytest.approx(kappa(0.05))  # today's rows, untouched
    law = ErrorLaw("student_t", dof=(1.0,) * 12, scale=(0.5,) * 12)
    scaled, _ = scaled_rows(cov, active, law, 0.4, 12, cfg)
    # sqrt of the scaled variance times kappa is the law's own quantile at 1 - delta
    want = float(law.backoff(0.95, 12)[0])
    assert np.sqrt(scaled[0, :, 0, 0]) * kap == pytest.approx(np.full(cfg.horizon, want))
    region, _ = scaled_rows(cov, active, law, 0.4, 12, MPCConfig(delta=0.05, chance_rows="region"))
    assert np.sqrt(region[0, 0, 0, 0]) * kap == pytest.approx(math.sqrt(law.radius_sq(0.95, 12)[0]))
    with pytest.raises(ConfigError, match="adaptive_step"):
        MPCConfig(adaptive_step=0.9)
    with pytest.raises(ConfigError, match="chance_rows"):
        MPCConfig(chance_rows="regions")


def test_adaptive_regions_bring_the_long_run_miss_rate_to_delta() -> None:
    """Forecasts whose Gaussians are half as wide as the errors: at a fixed 90 % level their regions
    miss over half the time; adapted, the long-run share of misses comes within a point of delta and
    each step's scale settles near the 2 the errors need (a level moved toward 1 could not get
    there: at 0.999 these regions still miss 18 %)."""
    rng = np.random.default_rng(6)
    delta, h, m = 0.1, 3, 4
    aci = AdaptiveRegions(delta, 0.01, h)
    var = 1 / 2.0**2
    mean, cov = np.zeros((m, h, 2)), np.tile(var * np.eye(2), (m, h, 1, 1))
    ids = np.arange(m)
    misses, fixed, scales = [], [], []
    for t in range(3000):
        truth = rng.standard_normal((m, 2))  # where everyone is now, whatever was forecast
        r2_due = [item[5] for item in aci.pending if item[0] == t]  # the regions due now
        aci.resolve(float(t), ids, truth, 0.01)
        far = (truth**2).sum(-1) / var
        misses += [(far > r2).mean() for r2 in r2_due]
        fixed.append((far > GAUSSIAN.radius_sq(1 - delta, 1)[0]).mean())
        aci.issue(float(t), ids, mean, cov, 1.0, GAUSSIAN)
        scales.append(aci.scales.copy())
    assert len(misses) == 3 * 3000 - 6  # every step resolved once, but the last ticks' forecasts
    assert np.mean(fixed) > 0.5
    assert np.mean(misses) == pytest.approx(delta, abs=0.01)
    np.testing.assert_allclose(np.mean(scales[1500:], axis=0), 2.0, atol=0.1)
    # a pedestrian not seen when its forecast comes due is not scored
    before = aci.adapt.log_scale.copy()
    aci.resolve(3000.0, ids, np.full((m, 2), np.nan), 0.01)
    np.testing.assert_array_equal(aci.adapt.log_scale, before)


def test_adapted_regions_scale_the_rows_back_off() -> None:
    """A scale per forecast step multiplies each MPC step's back-off: 1 is the fixed MPC's rows."""
    cfg = MPCConfig(delta=0.05)
    cov = np.tile(0.04 * np.eye(2), (1, cfg.horizon, 1, 1))
    active = np.array([True])
    fixed, kap = scaled_rows(cov, active, GAUSSIAN, cfg.dt_s, cfg.horizon, cfg)
    same, _ = scaled_rows(cov, active, GAUSSIAN, cfg.dt_s, cfg.horizon, cfg, np.ones(cfg.horizon))
    np.testing.assert_allclose(same, fixed)
    scales = np.linspace(0.5, 2.0, cfg.horizon)
    wide, kap2 = scaled_rows(cov, active, GAUSSIAN, cfg.dt_s, cfg.horizon, cfg, scales)
    assert kap2 == kap
    np.testing.assert_allclose(np.sqrt(wide[0, :, 0, 0] / fixed[0, :, 0, 0]), scales)


def test_the_region_coverage_in_the_loop_counts_the_regions_at_the_planners_level() -> None:
    rng = np.random.default_rng(7)
    dt, h, p = 0.01, 12, 20
    t = dt * np.arange(1001)
    home = rng.uniform(-5, 5, (p, 2))
    peds = np.broadcast_to(home, (len(t), p, 2)).copy()
    law = ErrorLaw("student_t", dof=(1.5,) * h, scale=(0.6,) * h)
    forecasts: list[tuple[np.ndarray, Forecast] | None] = []
    plans, m2s = [], []
    for c, tc in enumerate(t[::10]):
        err = student_t_draws(p, h, 1.5, 0.6, rng) * 0.3  # cov = 0.09 I: u = err / 0.3
        mean = home[:, None] - err
        cov = np.broadcast_to(0.09 * np.eye(2) - 1e-4 * np.eye(2), (p, h, 2, 2)).copy()
        forecasts.append((np.arange(100, 100 + p), Forecast(mean, cov, dt_s=0.4, law=law)))
        info = {"cc_delta": 0.1} if c % 2 == 0 else {}  # only plans with a risk count
        plans.append(PlanResult(PlanStatus.SOLVED, np.zeros(2), info=info))
        inside = tc + 0.4 * np.arange(1, h + 1) <= t[-1] + 1e-9
        if c % 2 == 0:
            m2s.append((err[:, inside] ** 2).sum(-1).ravel() / 0.09)
    log = make_log(np.tile([[30.0, 30.0]], (len(t), 1)), peds, dt=dt, forecasts=forecasts, plans=plans)
    m = episode_metrics(log)
    m2 = np.concatenate(m2s)
    assert m["forecast_region_scale"] == pytest.approx(1.0)
    assert m["forecast_region_cover"] == pytest.approx(np.mean(m2 <= law.radius_sq(0.9, h)[0]), abs=1e-9)
    assert m["forecast_region_cover"] == pytest.approx(0.9, abs=0.03)
    # the Gaussian's 2-sigma ellipse misjudges the same heavy-tailed errors
    assert abs(m["forecast_cov_2sigma"] - (1 - math.exp(-2))) > 0.05


def test_online_coverage_adapts_to_a_scene_whose_errors_are_wider_and_never_looks_ahead() -> None:
    """A test scene whose errors are 1.5 times what the Gaussian law says: fixed regions cover up to
    29 points less than their level (at 99 %, 87.1 %; a level moved toward 1 would hold 95.4 % even
    at 0.999); adapted over the windows, each level within 1.5 points. Changing the last window's
    truth changes only that window's own share, not its regions."""
    from simcrowd.prediction.error_laws import online_coverage

    rng = np.random.default_rng(8)
    w, m, h = 3000, 3, 2
    r2 = ((1.5 * rng.standard_normal((w * m, h, 2))) ** 2).sum(-1)
    window = np.repeat(np.arange(w), m)
    present = np.arange(w, dtype=float)
    levels = np.array(LEVELS)
    (cover,) = online_coverage(r2, window, present, GAUSSIAN, levels, [0.05])
    fixed = np.stack([(r2 <= GAUSSIAN.radius_sq(p, h)).mean(0) for p in levels], axis=-1)
    assert (100 * levels - 100 * fixed > 25).any()
    np.testing.assert_allclose(cover, 100 * levels[None].repeat(h, 0), atol=1.5)
    later = r2.copy()
    later[-m:] = 1e6  # the last window's truth far outside every region
    (moved,) = online_coverage(later, window, present, GAUSSIAN, levels, [0.05])
    np.testing.assert_allclose(moved, cover, atol=100 * m / (w * m) + 1e-9)


def test_evaluations_adaptive_rows_correct_a_law_too_wide_or_too_narrow_alike_on_a_short_scene() -> None:
    """A scene as short as eth's test fold (200 pedestrians per step) whose errors are a third or
    three times what the Gaussian law says: its fixed regions are 50-75 points off nominal. Adapted
    at the evaluation's step, which moves the log of the scale, each comes within 4 points at every
    level and step, the too-wide law as the too-narrow one; the sweep reports every step's worst
    deviation, smaller steps too slow for this scene, and the folds' summary keeps the worst."""
    from simcrowd.prediction.evaluation import ADAPTIVE_STEP, ADAPTIVE_STEP_SWEEP, mean_regions, regions

    rng = np.random.default_rng(3)
    w, h = 200, 12
    window, present = np.arange(w), 3.0 * np.arange(w)
    mean, cov = np.zeros((w, h, 2)), np.tile(np.eye(2), (w, h, 1, 1))
    folds = []
    for spread in (1 / 3, 3.0):
        truth = spread * rng.standard_normal((w, h, 2))
        out = regions(mean, cov, truth, {"gaussian": GAUSSIAN}, clock=(window, present))
        fixed, adapted = out["gaussian"], out["gaussian adaptive"]
        assert fixed["worst_dev_pt"] > 45
        assert adapted["worst_dev_pt"] <= 4.0
        sweep = adapted["worst_dev_pt_at_step"]
        assert list(sweep) == [f"{s:g}" for s in ADAPTIVE_STEP_SWEEP]
        assert sweep[f"{ADAPTIVE_STEP:g}"] == adapted["worst_dev_pt"]
        assert sweep["0.03"] > 15  # a step of 0.03 has not caught up by the scene's end
        folds.append(out)
    both = mean_regions(folds)
    assert both is not None
    for s in both["gaussian adaptive"]["worst_dev_pt_at_step"]:
        assert both["gaussian adaptive"]["worst_dev_pt_at_step"][s] == max(
            f["gaussian adaptive"]["worst_dev_pt_at_step"][s] for f in folds
        )
