import dataclasses
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from simcrowd.core.errors import ConfigError, UnknownNameError
from simcrowd.core.types import History
from simcrowd.prediction.predictors.registry import SocialPEC
from simcrowd.prediction.predictors.social_pec import (
    PEC,
    SocialPECConfig,
    SocialPECNet,
    ego_frames,
    finite_k_factor,
    gaussian_nll_loss,
    joint_noise,
    params_cov,
    rollout,
    scale_cov,
    scene_pairs,
)


def random_scene(m: int, seed: int = 0) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    start = torch.rand(m, 1, 2, generator=g) * 8
    vel = torch.randn(m, 1, 2, generator=g) * 0.5
    steps = torch.arange(8.0)[None, :, None]
    return start + vel * steps + 0.05 * torch.randn(m, 8, 2, generator=g)


@torch.no_grad()
def test_pec_matches_its_definition() -> None:
    torch.manual_seed(0)
    pec = PEC(7, 2, 1e-3)
    with torch.no_grad():
        pec.log_scale.normal_()
        pec.bias.normal_()
    phi = torch.randn(5, 8, 2) * 3
    psi = pec(phi)
    assert psi.shape == (5, 7, 7)
    for b in range(5):
        for t in range(7):
            for j in range(7):
                dist = sum(
                    math.sqrt(float(((phi[b, t + k] - pec.patterns[j, k]) ** 2).sum()) + 1e-6)
                    for k in range(2)
                )
                want = -math.exp(float(pec.log_scale[j])) * math.log(dist) + float(pec.bias[j])
                assert abs(float(psi[b, t, j]) - want) < 1e-4


def test_pec_weights_kept_between_forecasts_follow_every_change_of_the_patterns() -> None:
    """Inference keeps the distance product's weights between calls; an optimiser step, a loaded
    state, new data, a dtype change or a replaced parameter must each be seen at the next call, as
    a fresh operator sees it."""
    torch.manual_seed(0)
    pec, phi = PEC(7, 2, 1e-3), torch.randn(5, 8, 2) * 3

    def fresh(dtype: torch.dtype = torch.float32) -> torch.Tensor:
        other = PEC(7, 2, 1e-3).to(dtype)
        other.load_state_dict(pec.state_dict())
        with torch.no_grad():
            return other(phi.to(dtype))

    with torch.inference_mode():
        before = pec(phi)
    opt = torch.optim.SGD(pec.parameters(), lr=0.5)
    pec(phi).sum().backward()  # with gradients: computed afresh, nothing kept
    opt.step()
    with torch.no_grad():
        after_step = pec(phi)
    assert not torch.equal(after_step, before)
    assert torch.equal(after_step, fresh())
    pec.load_state_dict({k: v + 0.25 for k, v in pec.state_dict().items()})
    want = fresh()
    with torch.inference_mode():
        assert torch.equal(pec(phi), want)
    with torch.no_grad():
        pec.patterns.data = pec.patterns.data * 1.5  # new storage, the version counter untouched
        assert torch.equal(pec(phi), fresh())
        pec.double()
        assert torch.equal(pec(phi.double()), fresh(torch.float64))
        pec.float()
    pec.patterns = torch.nn.Parameter(torch.randn(7, 2, 2))
    want = fresh()
    with torch.inference_mode():
        assert torch.equal(pec(phi), want)
        made_here = PEC(7, 2, 1e-3)  # inference tensors: no version counter, so never kept
        assert torch.equal(made_here(phi), made_here(phi))


def test_paper_sizes_and_empty_context() -> None:
    net = SocialPECNet()
    assert net.config.encoded_len == 3
    assert net.context_enc(torch.randn(4, 8, 2)).shape == (4, 160 * 3)  # the paper's (160, 3)
    assert net.target_enc(torch.randn(4, 8, 2)).shape == (4, 80 * 3)
    # No neighbour pools to -1, the identity of the max over tanh outputs: a neighbour that encodes
    # to -1 everywhere cannot be told apart, any other can.
    target = torch.randn(1, 8, 2)
    alone = net(target, torch.zeros(0, 8, 2), torch.zeros(0, dtype=torch.long))
    with_one = net(target, torch.randn(1, 8, 2), torch.zeros(1, dtype=torch.long))
    assert not torch.allclose(alone, with_one)


def test_ego_frames_turn_the_last_displacement_to_plus_x() -> None:
    hist = torch.tensor([[[0.0, 0.0], [1.0, 1.0], [2.0, 2.0]]])
    origin, rot = ego_frames(hist, 0.01)
    assert torch.allclose(origin, torch.tensor([[2.0, 2.0]]))
    d = rot[0] @ torch.tensor([1.0, 1.0])
    assert torch.allclose(d, torch.tensor([math.sqrt(2), 0.0]), atol=1e-6)
    # Standing still at the end: the last real displacement decides.
    still = torch.tensor([[[0.0, 0.0], [0.0, 1.0], [0.0, 1.0], [0.0, 1.001]]])
    _, rot = ego_frames(still, 0.01)
    assert torch.allclose(rot[0] @ torch.tensor([0.0, 1.0]), torch.tensor([1.0, 0.0]), atol=1e-6)
    # Never moved: the world frame.
    _, rot = ego_frames(torch.zeros(1, 8, 2), 0.01)
    assert torch.allclose(rot[0], torch.eye(2))


def test_gaussian_nll_matches_torch_distributions() -> None:
    out = torch.randn(6, 5)
    y = torch.randn(6, 2)
    mu, cov, chol = params_cov(out)
    ref = -torch.distributions.MultivariateNormal(mu, scale_tril=chol).log_prob(y)
    assert torch.allclose(gaussian_nll_loss(out, y), ref, atol=1e-5)
    assert torch.allclose(chol @ chol.transpose(1, 2), cov, atol=1e-6)


def reference_rollout(
    net: SocialPECNet, hist: torch.Tensor, horizon: int, noise: torch.Tensor | None
) -> torch.Tensor:
    """The paper's Algorithm 1 written plainly: one pedestrian at a time, frames by hand."""
    k = 1 if noise is None else noise.shape[0]
    m = hist.shape[0]
    out = torch.zeros(k, m, horizon, 2)
    for s in range(k):
        window = hist.clone()
        for h in range(horizon):
            nxt = torch.zeros(m, 2)
            for i in range(m):
                o = window[i, -1]
                heading = torch.tensor([1.0, 0.0])
                for t in range(window.shape[1] - 1, 0, -1):
                    d = window[i, t] - window[i, t - 1]
                    if d.norm() > net.config.still_m:
                        heading = d / d.norm()
                        break
                c, sn = heading
                rot = torch.tensor([[c, sn], [-sn, c]])
                others = [(window[j] - o) @ rot.T for j in range(m) if j != i]
                ctx = torch.stack(others) if others else torch.zeros(0, 8, 2)
                target = ((window[i] - o) @ rot.T)[None]
                params = net(target, ctx, torch.zeros(len(others), dtype=torch.long))
                mu, _, chol = params_cov(params)
                p = mu[0] if noise is None else mu[0] + chol[0] @ noise[s, h, i]
                nxt[i] = o + rot.T @ p
            out[s, :, h] = nxt
            window = torch.cat([window[:, 1:], nxt[:, None]], 1)
    return out


@pytest.mark.parametrize("n_samples", [0, 3])
def test_vectorised_rollout_matches_per_pedestrian_loop(n_samples: int) -> None:
    torch.manual_seed(1)
    net = SocialPECNet().eval()
    hist = random_scene(5)
    hist[2] = hist[2, -1]  # one pedestrian standing still the whole time
    noise = torch.randn(n_samples, 4, 5, 2) if n_samples else None
    paths, covs = rollout(net, hist, horizon=4, n_samples=n_samples, noise=noise)
    with torch.no_grad():
        ref = reference_rollout(net, hist, 4, noise)
    assert paths.shape == (max(n_samples, 1), 5, 4, 2) and covs.shape == (max(n_samples, 1), 5, 4, 2, 2)
    assert torch.allclose(paths, ref, atol=1e-4)


def test_groups_are_independent_scenes() -> None:
    torch.manual_seed(2)
    net = SocialPECNet().eval()
    a, b = random_scene(3, 1), random_scene(4, 2)
    together, _ = rollout(
        net, torch.cat([a, b]), horizon=3, n_samples=0, groups=np.array([0, 0, 0, 1, 1, 1, 1])
    )
    alone_a, _ = rollout(net, a, horizon=3, n_samples=0)
    alone_b, _ = rollout(net, b, horizon=3, n_samples=0)
    assert torch.allclose(together[:, :3], alone_a, atol=1e-5)
    assert torch.allclose(together[:, 3:], alone_b, atol=1e-5)


def test_context_radius_drops_far_neighbours() -> None:
    torch.manual_seed(3)
    net = SocialPECNet(SocialPECConfig(context_radius_m=2.0)).eval()
    near = random_scene(2, 4)
    far = near[:1] + torch.tensor([50.0, 0.0])
    with_far, _ = rollout(net, torch.cat([near, far]), horizon=2, n_samples=0)
    without, _ = rollout(net, near, horizon=2, n_samples=0)
    assert torch.allclose(with_far[:, :2], without, atol=1e-5)


def test_sampling_is_seeded() -> None:
    net = SocialPECNet().eval()
    hist = random_scene(4)

    def run(seed: int) -> torch.Tensor:
        return rollout(net, hist, horizon=3, n_samples=5, generator=torch.Generator().manual_seed(seed))[0]

    assert torch.equal(run(7), run(7))
    assert not torch.equal(run(7), run(8))


def test_scene_pairs_cover_each_group() -> None:
    owner, neigh = scene_pairs(np.array([0, 0, 1, 1, 1]))
    pairs = set(zip(owner.tolist(), neigh.tolist(), strict=True))
    assert pairs == {(0, 1), (1, 0), (2, 3), (2, 4), (3, 2), (3, 4), (4, 2), (4, 3)}
    assert list(owner) == sorted(owner)


def test_bf16_convolutions_move_forecasts_by_millimetres() -> None:
    torch.manual_seed(4)
    net = SocialPECNet().eval()
    hist = random_scene(12)
    exact, _ = rollout(net, hist, horizon=12, n_samples=0)
    noise = torch.randn(20, 12, 12, 2, generator=torch.Generator().manual_seed(0))
    exact_s, _ = rollout(net, hist, horizon=12, n_samples=20, noise=noise)
    fast, _ = rollout(net.set_precision("bf16"), hist, horizon=12, n_samples=0)
    assert not torch.equal(exact, fast) and (exact - fast).abs().max() < 5e-3
    # bf16-samples: the deterministic forecast fp32's to the bit, the sampled ones bf16's.
    net.set_precision("bf16-samples")
    assert torch.equal(rollout(net, hist, horizon=12, n_samples=0)[0], exact)
    fast_s, _ = rollout(net, hist, horizon=12, n_samples=20, noise=noise)
    assert not torch.equal(exact_s, fast_s) and (exact_s - fast_s).abs().max() < 5e-3
    again, _ = rollout(net.set_precision("fp32"), hist, horizon=12, n_samples=0)
    assert torch.equal(again, exact)
    with pytest.raises(Exception, match="did you mean 'bf16'"):
        net.set_precision("bf61")
    with pytest.raises(Exception, match="inference"):
        SocialPECNet().train().set_precision("bf16")


def test_compiled_inference_stays_within_a_tenth_of_a_millimetre_of_eager() -> None:
    """The shipped weights on a dense scene (chunks of context pairs, neighbours at every range):
    the compiled kernels' deterministic forecast within 1e-4 m of eager at every step (the
    tolerance of issue 35), and sampled paths with the same noise as close."""
    pred = SocialPEC.load()
    hist = random_scene(40, seed=5) * 1.5
    noise = torch.randn(20, 12, 40, 2, generator=torch.Generator().manual_seed(0))
    eager = rollout(pred.net, hist, horizon=12, n_samples=0)[0]
    eager_s = rollout(pred.net, hist, horizon=12, n_samples=20, noise=noise)[0]
    assert pred.net.set_inference("compiled") is pred.net
    fused = rollout(pred.net, hist, horizon=12, n_samples=0)[0]
    fused_s = rollout(pred.net, hist, horizon=12, n_samples=20, noise=noise)[0]
    assert not torch.equal(eager, fused)  # the compiled kernels really ran
    assert (eager - fused).abs().max() < 1e-4
    assert (eager_s - fused_s).abs().max() < 1e-3
    assert torch.equal(fused, rollout(pred.net, hist, horizon=12, n_samples=0)[0])  # reproducible
    # bf16-samples in the compiled kernels: the deterministic forecast the compiled fp32 one.
    pred.net.set_precision("bf16-samples")
    assert torch.equal(rollout(pred.net, hist, horizon=12, n_samples=0)[0], fused)
    bf16_s = rollout(pred.net, hist, horizon=12, n_samples=20, noise=noise)[0]
    # The samples move by centimetres where they spread by metres (bench/evaluation_speed.py checks
    # that their scores stay within the seed-to-seed spread).
    spread = fused_s[:, :, -1].std(0).mean()
    assert not torch.equal(bf16_s, fused_s) and (bf16_s - fused_s).abs().max() < 0.05 * spread, spread
    pred.net.set_precision("fp32").set_inference("eager")
    assert torch.equal(rollout(pred.net, hist, horizon=12, n_samples=0)[0], eager)
    with pytest.raises(UnknownNameError, match="did you mean 'compiled'"):
        pred.net.set_inference("compild")


def test_compiled_inference_without_a_compiler_is_one_line_at_load(tmp_path: Path) -> None:
    code = (
        "import simcrowd\n"
        "from simcrowd.prediction.predictors.registry import SocialPEC\n"
        "SocialPEC.load(inference='compiled')\n"
    )
    env = {**os.environ, "CXX": str(tmp_path / "no-such-c++"), "TORCHINDUCTOR_CACHE_DIR": str(tmp_path / "c")}
    r = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=300)
    assert r.returncode != 0
    last = r.stderr.strip().splitlines()[-1]
    assert "inference 'compiled': torch.compile failed here" in last and "use 'eager'" in last, r.stderr[
        -2000:
    ]


def rotation(theta: float) -> np.ndarray:
    """World -> ego rotation of a pedestrian heading at angle ``theta``."""
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[c, s], [-s, c]])


def test_scale_cov_scales_along_and_across_the_heading() -> None:
    rng = np.random.default_rng(0)
    a = rng.normal(size=(3, 4, 2, 2))
    cov = a @ a.swapaxes(-1, -2) + 0.1 * np.eye(2)  # (M=3, H=4) symmetric positive definite
    rot = np.stack([rotation(t) for t in (0.3, -2.0, 1.2)])
    scale = np.array([[2.0, 0.5], [1.0, 3.0]])  # two rows: steps 3 and 4 take the last one
    out = scale_cov(cov, rot, scale)
    ego_in = np.einsum("mij,mhjk,mlk->mhil", rot, cov, rot)
    ego_out = np.einsum("mij,mhjk,mlk->mhil", rot, out, rot)
    full = scale[[0, 1, 1, 1]]  # (H, 2)
    np.testing.assert_allclose(ego_out, ego_in * full[None, :, :, None] * full[None, :, None, :], atol=1e-12)
    assert np.array_equal(out, out.swapaxes(-1, -2)) and np.linalg.eigvalsh(out).min() > 0
    # Equal axes are a plain variance factor in any frame; no calibration is the covariance itself.
    np.testing.assert_allclose(scale_cov(cov, rot, [[3.0, 3.0]]), 9 * cov, rtol=1e-12)
    assert scale_cov(cov, rot, np.zeros((0, 2))) is cov


def test_finite_k_factor_makes_a_perfect_samplers_2_sigma_ellipse_nominal() -> None:
    from simcrowd.prediction.forecast_scores import expected_sample_coverage

    for k in (3, 5, 20, 100):
        c = finite_k_factor(k)
        assert expected_sample_coverage(4.0 * c, k) == pytest.approx(1 - math.exp(-2), abs=1e-9)
    assert finite_k_factor(20) == pytest.approx(1.241, abs=1e-3)
    assert finite_k_factor(10**6) == pytest.approx(1.0, abs=1e-4)
    assert finite_k_factor(1) == finite_k_factor(2) == 1.0


def test_calibration_rows_are_checked_and_read_from_json() -> None:
    cfg = SocialPECConfig.from_dict({"cov_scale": [[1, 2.5]] * 3, "sampled_cov_scale": [[0.5, 1.0]]})
    assert cfg.cov_scale == ((1.0, 2.5),) * 3 and cfg.sampled_cov_scale == ((0.5, 1.0),)
    assert SocialPECConfig.from_dict(cfg.to_dict()) == cfg
    assert cfg.uncalibrated() == SocialPECConfig()
    for bad in (((1.0,),), ((1.0, -2.0),), ((1.0, float("nan")),)):
        with pytest.raises(ConfigError, match="cov_scale"):
            SocialPECConfig(cov_scale=bad)  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="two numbers"):
        SocialPECConfig.from_dict({"cov_scale": [1.0, 2.0]})


def test_joint_noise_correlates_people_who_walk_together_only() -> None:
    cfg = SocialPECConfig(noise_corr=0.9, noise_corr_m=1.0, noise_corr_mps=0.3)
    # 0 and 1 walk side by side (0.5 m apart, same velocity), 2 walks the other way beside them,
    # 3 is far off; 4 is alone in another group at the same place as 0.
    last = np.array([[0.0, 0.0], [0.0, 0.5], [0.0, -0.5], [30.0, 0.0], [0.0, 0.0]])
    vel = np.array([[0.5, 0.0], [0.5, 0.0], [-0.5, 0.0], [0.5, 0.0], [0.5, 0.0]])  # per 0.4 s step
    hist = np.stack([last - vel, last], axis=1)
    groups = np.array([0, 0, 0, 0, 1])
    eps = torch.randn(4000, 3, 5, 2, generator=torch.Generator().manual_seed(0))
    z = joint_noise(eps, hist, groups, cfg, 0.4).double().numpy()
    x = z.reshape(-1, 5, 2).transpose(0, 2, 1).reshape(-1, 5)  # (draws, pedestrians)
    np.testing.assert_allclose(x.std(0), 1.0, atol=0.03)  # marginals stay standard normal
    corr = np.corrcoef(x.T)
    want_01 = 0.9 * math.exp(-0.25 / 2)
    assert corr[0, 1] == pytest.approx(want_01, abs=0.03)
    assert abs(corr[0, 2]) < 0.05 and abs(corr[0, 3]) < 0.05 and abs(corr[0, 4]) < 0.05
    assert np.array_equal(z[:, :, 4], eps[:, :, 4].double().numpy())  # a group of one is untouched
    assert joint_noise(eps, hist, groups, SocialPECConfig(), 0.4) is eps
    with pytest.raises(ConfigError, match="noise_corr"):
        SocialPECConfig(noise_corr=1.0)


# Reference forecasts, recorded once, on real windows: circle-20 at
# 3 s (20 people), 30 people of students003 (univ) and eth-across-high at 2 s (5 people, partly
# observed), with the shipped weights of folds all and eth. Faster code must reproduce them (to 1e-5).
REFERENCE = Path(__file__).parent / "data" / "social_pec_reference.npz"
REFERENCE_WINDOWS = ("circle-20_30", "univ_30", "eth-across-high_20")


@pytest.mark.parametrize("fold", ["all", "eth"])
@pytest.mark.parametrize("window", REFERENCE_WINDOWS)
def test_forecasts_equal_the_reference_code(fold: str, window: str) -> None:
    ref = np.load(REFERENCE)
    pred = SocialPEC.load(fold=fold)
    # The reference code saw partial tracks filled (standing until they came into view); the
    # predictor now walks them in (History.walked_in, tested on its own), so the arithmetic is
    # compared on the reference's input.
    hist = History.full(History(ref[f"{window}|pos"], ref[f"{window}|mask"]).filled())
    det = pred.forecast(hist, horizon=12, n_samples=0, rng=np.random.default_rng(0))
    np.testing.assert_allclose(det.mean, ref[f"{fold}|{window}|det_mean"], rtol=0, atol=1e-5)
    np.testing.assert_allclose(det.cov, ref[f"{fold}|{window}|det_cov"], rtol=1e-5, atol=1e-7)
    smp = pred.forecast(hist, horizon=12, n_samples=20, rng=np.random.default_rng(0))
    assert smp.samples is not None
    np.testing.assert_allclose(smp.samples[:, :5], ref[f"{fold}|{window}|k20_samples5"], rtol=0, atol=1e-5)
    np.testing.assert_allclose(smp.mean, ref[f"{fold}|{window}|k20_mean"], rtol=0, atol=1e-5)
    filled = torch.from_numpy(hist.filled()).float()
    # Every neighbour in context (the same weights without the radius), and the crowd's noisy step.
    cfg = pred.net.config
    pred.net.config = dataclasses.replace(cfg, context_radius_m=None)
    try:
        paths, _ = rollout(pred.net, filled, horizon=12, n_samples=0)
    finally:
        pred.net.config = cfg
    np.testing.assert_allclose(paths.numpy(), ref[f"{fold}|{window}|all_neighbours"], rtol=0, atol=1e-5)
    z = np.random.default_rng(1).standard_normal((1, 1, hist.n_peds, 2)) * 0.25
    step, _ = rollout(pred.net, filled, horizon=1, n_samples=1, noise=torch.from_numpy(z).float())
    np.testing.assert_allclose(step.numpy(), ref[f"{fold}|{window}|crowd_step"], rtol=0, atol=1e-5)


def test_inference_pools_before_the_last_tanh_as_training_after_it() -> None:
    net = SocialPECNet(SocialPECConfig(context_radius_m=3.0))
    hist = random_scene(9, seed=3)
    net.train()
    with torch.no_grad():
        a, _ = rollout(net, hist, horizon=4, n_samples=0)
    net.eval()
    b, _ = rollout(net, hist, horizon=4, n_samples=0)
    assert torch.equal(a, b)


def test_someone_observed_once_is_forecast_with_an_unknown_velocitys_spread() -> None:
    """Seen once, a walker's velocity is unknown: the model alone reads them as standing, sure of
    it; the forecast adds the spread of a 1 m/s-per-axis velocity. Seen twice or more: untouched."""
    pred = SocialPEC.load()
    rng = np.random.default_rng(0)
    t = 0.4 * np.arange(8)
    walkers = np.stack([np.column_stack([1.3 * t, np.zeros(8)]), np.column_stack([4.0 - 1.3 * t, 3 + 0 * t])])
    mask = np.ones((3, 8), bool)
    mask[2, :7] = False  # the third came into view at the last step
    pos = np.concatenate([walkers, np.full((1, 8, 2), 2.0)])
    hist = History(np.where(mask[..., None], pos, 0.0), mask)
    fc = pred.forecast(hist, horizon=12, n_samples=0, rng=rng)
    model_alone = dataclasses.replace(pred, newcomer_speed_std_m_s=0.0)
    raw = model_alone.forecast(hist, horizon=12, n_samples=0, rng=rng)
    np.testing.assert_array_equal(fc.mean, raw.mean)
    np.testing.assert_array_equal(fc.cov[:2], raw.cov[:2])
    added = (1.0 * 0.4 * np.arange(1, 13)) ** 2
    np.testing.assert_allclose(fc.cov[2] - raw.cov[2], added[:, None, None] * np.eye(2), atol=1e-9)
    assert np.sqrt(raw.cov[2, 2, 0, 0]) < 0.3  # what the model alone says 1.2 s ahead
    smp = pred.forecast(hist, horizon=12, n_samples=8, rng=np.random.default_rng(0))
    smp_raw = model_alone.forecast(hist, horizon=12, n_samples=8, rng=np.random.default_rng(0))
    np.testing.assert_allclose(smp.cov[2] - smp_raw.cov[2], added[:, None, None] * np.eye(2), atol=1e-9)
    np.testing.assert_array_equal(smp.cov[:2], smp_raw.cov[:2])
