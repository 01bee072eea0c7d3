"""ORCA, vectorised: against brute force, against its own guarantee, and on the classic cases."""

import numpy as np
import pytest

from simcrowd.simulation.crowd.avoidance import CHORD_M, AvoidanceParams, closest_permitted, orca_lines, walk

DT = 0.4


def test_the_exact_solution_beats_a_dense_grid_on_random_programs() -> None:
    """The enumerated optimum is feasible and no feasible grid point is closer to v_pref."""
    rng = np.random.default_rng(0)
    n, k = 200, 6
    v_pref = rng.normal(size=(n, 2))
    v_max = rng.uniform(0.8, 2.0, n)
    ang = rng.uniform(0, 2 * np.pi, (n, k))
    normal = np.stack([np.cos(ang), np.sin(ang)], -1)
    offset = rng.uniform(-0.3, 1.0, (n, k))
    active = rng.random((n, k)) < 0.8
    v = closest_permitted(v_pref, v_max, normal, offset, active)
    g = np.linspace(-2, 2, 401)
    grid = np.stack(np.meshgrid(g, g), -1).reshape(-1, 2)  # 1 cm spacing
    checked = 0
    for i in range(n):  # the slow reference: every grid point of every program
        ok = np.linalg.norm(grid, axis=1) <= v_max[i]
        for j in np.flatnonzero(active[i]):
            ok &= grid @ normal[i, j] <= offset[i, j]
        if not ok.any():
            continue  # infeasible: the least-violation branch, tested below
        checked += 1
        assert np.linalg.norm(v[i]) <= v_max[i] + 1e-6
        assert (normal[i, active[i]] @ v[i] <= offset[i, active[i]] + 1e-6).all()
        best_grid = np.linalg.norm(grid[ok] - v_pref[i], axis=1).min()
        assert np.linalg.norm(v[i] - v_pref[i]) <= best_grid + 1e-6
    assert checked > 100


def test_an_infeasible_program_takes_the_least_violation() -> None:
    """Two opposite half-planes that exclude each other: the answer sits half-way between."""
    normal = np.array([[[1.0, 0.0], [-1.0, 0.0]]])
    offset = np.array([[-0.5, -0.5]])  # v_x <= -0.5 and v_x >= 0.5
    v = closest_permitted(np.array([[0.0, 1.0]]), np.array([1.5]), normal, offset, np.ones((1, 2), bool))
    assert abs(v[0, 0]) < 0.1  # equal violation of both, about 0.5 each


def test_a_velocity_inside_the_half_plane_is_collision_free_for_tau() -> None:
    """ORCA's guarantee with the whole share (1): any permitted velocity, the neighbour keeping its
    own, keeps the two discs apart for tau seconds."""
    rng = np.random.default_rng(1)
    tau, r = 2.0, 0.6
    bad = 0
    for _ in range(300):
        rel = rng.uniform(-4, 4, 2)
        if np.linalg.norm(rel) <= r + 0.05:
            continue
        vel, other = rng.normal(size=2), rng.normal(size=2)
        normal, offset = orca_lines(rel, vel - other, vel, np.array(r), np.array(1.0), tau_s=tau, dt_s=DT)
        for cand in rng.uniform(-2, 2, (20, 2)):
            if normal @ cand > offset:
                continue
            t = np.linspace(0, tau, 200)[:, None]
            gap = np.linalg.norm(rel[None] + t * (other - cand)[None], axis=1)
            bad += int(gap.min() < r - 1e-6)
    assert bad == 0


PARAMS = AvoidanceParams()


def _walk(pos, goal, *, share, static=None, steps=40, params=PARAMS):
    """Pedestrians walking to ``goal`` at 1.2 m/s with ORCA; the closest approach over every step
    (checked between ticks too, as the world interpolates)."""
    pos, goal = np.array(pos, float), np.array(goal, float)
    vel = np.zeros_like(pos)
    n = len(pos)
    closest = np.inf
    for _ in range(steps):
        d = goal - pos
        v_pref = 1.2 * d / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-9)
        others_p, others_v = pos.copy(), vel.copy()
        radius = np.full((n, n), 0.6 + CHORD_M)
        np.fill_diagonal(radius, np.nan)
        share_m = np.full((n, n), share)
        if static is not None:
            others_p = np.vstack([others_p, static])
            others_v = np.vstack([others_v, [0.0, 0.0]])
            radius = np.hstack([radius, np.full((n, 1), 0.6 + CHORD_M)])
            share_m = np.hstack([share_m, np.full((n, 1), share)])
        me = np.arange(n)
        p1, _ = walk(
            pos,
            vel,
            v_pref,
            np.full(n, 1.6),
            others_p,
            others_v,
            radius,
            share_m,
            me=me,
            params=params,
            dt_s=DT,
        )
        for f in np.linspace(0, 1, 9):  # the world interpolates linearly between ticks
            q = pos + f * (p1 - pos)
            allp = np.vstack([q, static]) if static is not None else q
            dd = np.linalg.norm(allp[:, None] - allp[None], axis=-1)
            np.fill_diagonal(dd, np.inf)
            closest = min(closest, dd.min())
        pos, vel = p1, (p1 - pos) / DT
    return pos, closest


def test_two_walkers_head_on_pass_each_other_apart() -> None:
    end, closest = _walk([[-5, 0.05], [5, -0.05]], [[5, 0.05], [-5, -0.05]], share=0.5)
    assert closest >= 0.6  # today's Social-PEC crowd: 4 cm
    assert end[0, 0] > 3 and end[1, 0] < -3  # and both get where they are going


@pytest.mark.parametrize("share", [0.5, 1.0])
def test_a_walker_aimed_at_someone_standing_goes_around(share: float) -> None:
    end, closest = _walk([[-5, 0.05]], [[5, 0.0]], share=share, static=[[0.0, 0.0]])
    assert closest >= 0.6  # today's Social-PEC crowd: 2 cm
    assert end[0, 0] > 3


def test_a_zero_share_ignores_the_neighbour() -> None:
    _, closest = _walk([[-5, 0.05]], [[5, 0.0]], share=0.0, static=[[0.0, 0.0]])
    assert closest < 0.1


def test_twenty_on_a_circle_cross_without_contact() -> None:
    ang = np.linspace(0, 2 * np.pi, 20, endpoint=False) + 0.05 * np.random.default_rng(0).normal(size=20)
    ring = 6 * np.stack([np.cos(ang), np.sin(ang)], 1)
    end, closest = _walk(ring, -ring, share=0.5, steps=60)
    assert closest >= 0.55  # a jam: no velocity is permitted by every line, a few cm given up
    assert np.linalg.norm(end + ring, axis=1).max() < 3.0  # everyone made it most of the way across
