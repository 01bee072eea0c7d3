import math

import numpy as np
import pytest
import torch

from simcrowd.predictors.social_pec import (
    PEC,
    SocialPECConfig,
    SocialPECNet,
    ego_frames,
    gaussian_nll,
    params_cov,
    rollout,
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
    assert torch.allclose(gaussian_nll(out, y), ref, atol=1e-5)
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
    fast, _ = rollout(net.set_precision("bf16"), hist, horizon=12, n_samples=0)
    assert net.context_enc.conv_dtype == torch.bfloat16
    assert not torch.equal(exact, fast) and (exact - fast).abs().max() < 5e-3
    again, _ = rollout(net.set_precision("fp32"), hist, horizon=12, n_samples=0)
    assert torch.equal(again, exact)
    with pytest.raises(Exception, match="did you mean 'bf16'"):
        net.set_precision("bf61")
    with pytest.raises(Exception, match="inference"):
        SocialPECNet().train().set_precision("bf16")
