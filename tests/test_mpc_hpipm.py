"""The MPC's HPIPM option: the QP that OSQP solves, laid out stage by stage, solves to the same plan."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from conftest import REPO
from test_mpc import closed_loop, one_ped

from simcrowd import run_episode
from simcrowd.core.errors import ConfigError
from simcrowd.core.obstacles import EMPTY, Obstacle, ObstacleMap
from simcrowd.core.types import PlanStatus
from simcrowd.simulation.crowd.replay import Oracle
from simcrowd.simulation.factories import episode_planner
from simcrowd.simulation.planners.mpc.core import (
    Guess,
    Step,
    plan_cost,
    simulate,
)
from simcrowd.simulation.planners.mpc.hpipm import HpipmBackend, StageLayout
from simcrowd.simulation.planners.mpc.model import Limits, MPCConfig, kappa, obstacles
from simcrowd.simulation.planners.mpc.qp import OsqpBackend, make_mpc
from simcrowd.simulation.robots import DIFF_DRIVE
from simcrowd.simulation.scenario import read_scenario

TIGHT = {"eps_abs": 1e-8, "eps_rel": 1e-8, "max_iter": 200000, "polishing": True}
PILLAR = ObstacleMap([Obstacle("circle", center=(2.5, 0.6), radius_m=0.4)])


def _problem(cfg: MPCConfig, seed: int, walls: ObstacleMap) -> tuple[Step, Guess]:
    """The robot at speed toward (8, 0) with three walkers crossing ahead, from a perturbed guess."""
    rng = np.random.default_rng(seed)
    n = cfg.horizon
    now = rng.uniform(-1, 1, (3, 2)) + np.array([[2.0, -1.5], [3.5, 1.5], [5.0, 0.0]])
    vel = rng.normal(0, 0.6, (3, 2))
    t = 0.4 * np.arange(1, 13)
    mean = now[:, None] + vel[:, None] * t[None, :, None]
    cov = np.broadcast_to(np.eye(2) * 0.04, (3, 12, 2, 2)) * (1 + t)[None, :, None, None]
    z_now = np.array([0.0, 0.0, rng.uniform(-0.3, 0.3), 0.8, 0.0])
    mu, cv, active = obstacles(now, mean, cov, 0.4, z_now[:2], cfg)
    u = rng.normal(0, 0.3, (n, 2))
    ref = np.stack([np.minimum(0.8 * cfg.dt_s * np.arange(1, n + 1), 8.0), np.zeros(n)], axis=1)
    step = Step(
        z_now=z_now, u_prev=rng.normal(0, 0.2, 2), ref=ref, mu=mu, cov=cv, active=active, radius_m=0.6,
        kappa_row=kappa(cfg.delta), obstacles=walls, obstacle_radius_m=0.4,
    )  # fmt: skip
    return step, Guess(simulate(z_now, u, cfg.dt_s), u)


@pytest.mark.parametrize("walls", [EMPTY, PILLAR], ids=["open", "pillar"])
@pytest.mark.parametrize("evade", [False, True], ids=["track", "evade"])
def test_hpipm_gives_the_plan_a_tight_osqp_gives_on_the_same_qp(walls: ObstacleMap, evade: bool) -> None:
    cfg = MPCConfig()
    lim = Limits.of(DIFF_DRIVE, cfg)
    hpipm = HpipmBackend(cfg, lim)  # one backend for every problem: its solver's buffers are reused
    gaps, costs, exact = [], [], 0
    for seed in range(5):
        step, guess = _problem(cfg, seed, walls)
        ref = OsqpBackend(cfg, lim, TIGHT).solve(step, guess, evade=evade)
        got = hpipm.solve(step, guess, evade=evade)
        assert ref is not None and got is not None and got.accurate
        c_ref, c_got = (plan_cost(cfg, step, s.z, s.u, s.slack, evade=evade) for s in (ref, got))
        costs.append(c_ref)
        if not ref.accurate:  # OSQP ran out of iterations short of 1e-8: HPIPM must do no worse
            assert c_got <= c_ref + 1e-4 * abs(c_ref) + 1e-3
            continue
        exact += 1
        gaps.append(np.abs(got.z[:, :2] - ref.z[:, :2]).max())
        # Optimal to HPIPM's tolerance (residuals 1e-6): the objective to 1e-4, the slacks to a
        # millimetre; where the slacks dominate, the objective is flat along the rows and the plans
        # may part by millimetres.
        assert c_got == pytest.approx(c_ref, rel=1e-4, abs=1e-3)
        np.testing.assert_allclose(got.slack, ref.slack, atol=1e-3)
    assert exact >= 4 and max(gaps) < 0.01  # m
    assert len(set(np.round(costs, 6))) == len(costs)  # five different problems, each solved afresh


@pytest.mark.parametrize("walls", [EMPTY, PILLAR], ids=["open", "pillar"])
def test_with_nobody_in_view_the_qp_has_no_pedestrian_rows_and_the_same_plan(walls: ObstacleMap) -> None:
    cfg = MPCConfig()
    lim = Limits.of(DIFF_DRIVE, cfg)
    step, guess = _problem(cfg, 0, walls)
    step = dataclasses.replace(step, active=np.zeros_like(step.active))
    hpipm = HpipmBackend(cfg, lim)
    got = hpipm.solve(step, guess)
    ref = OsqpBackend(cfg, lim, TIGHT).solve(step, guess)
    assert got is not None and ref is not None and got.slack.shape == ref.slack.shape
    assert hpipm.layout(0, bool(walls)).m == 0
    assert np.abs(got.z[:, :2] - ref.z[:, :2]).max() < 0.02


def test_re_linearised_twice_hpipm_follows_the_same_iterates_as_osqp() -> None:
    cfg = MPCConfig(sqp_iterations=2)
    lim = Limits.of(DIFF_DRIVE, cfg)
    step, guess = _problem(cfg, 2, EMPTY)
    got = HpipmBackend(cfg, lim).solve(step, guess)
    ref = OsqpBackend(cfg, lim, TIGHT).solve(step, guess)
    once = HpipmBackend(MPCConfig(), lim).solve(step, guess)
    assert got is not None and ref is not None and once is not None
    assert np.abs(got.z[:, :2] - ref.z[:, :2]).max() < 0.02
    assert np.abs(got.z[:, :2] - once.z[:, :2]).max() > 1e-4  # the second linearisation moved it


def test_the_stage_layout_keeps_each_row_within_its_stage() -> None:
    cfg = MPCConfig()
    lay = StageLayout(cfg, Limits.of(DIFF_DRIVE, cfg), peds=3, walls=True)
    nr = 3 + cfg.obstacle_slots
    assert lay.nvar == sum(lay.nx) + sum(lay.nu)
    assert lay.nrow == sum(lay.nx[1:]) + sum(lay.ng)
    assert lay.islack.shape == (cfg.horizon, nr) and lay.nu[0] == 2 + nr and lay.nu[-1] == 0
    # Every row of stage k touches stage k's variables, and a dynamics row also x_{k+1}.
    a = lay.matrix(np.ones(len(lay.order))).tocsr()
    starts = np.concatenate([[0], np.cumsum([lay.nx[k] + lay.nu[k] for k in range(cfg.horizon + 1)])])
    for k in range(cfg.horizon):
        for r in lay.r_rows[k]:
            cols = a[r].indices
            assert cols.min() >= starts[k] and cols.max() < starts[k + 1]


@pytest.mark.parametrize("qp_solver", ["osqp", "hpipm"])
def test_either_solver_keeps_the_collision_probability_at_most_delta(qp_solver: str) -> None:
    obs, fc = one_ped((3.0, 0.15), 0.3)
    p = make_mpc(DIFF_DRIVE, 0.1, delta=0.05, margin_m=0.0, qp_solver=qp_solver)
    p.reset(goal=obs.goal, rng=np.random.default_rng(0))
    plans, pose = closed_loop(p, obs, fc, 80)
    samples = np.random.default_rng(1).multivariate_normal([3.0, 0.15], 0.09 * np.eye(2), 20000)
    bound = 0.05 + 3 * np.sqrt(0.05 * 0.95 / len(samples))
    for res in plans:
        assert res.status == PlanStatus.SOLVED and res.max_slack_m < 1e-3
        hit = np.linalg.norm(samples[None] - res.path[:, None], axis=-1) < 0.6
        assert hit.mean(axis=1).max() <= bound
    assert pose[0] > 5.0


def test_an_unknown_qp_solver_is_refused_with_the_closest_name() -> None:
    with pytest.raises(ConfigError, match=r"qp_solver.*hpipm"):
        make_mpc(DIFF_DRIVE, 0.1, qp_solver="hpimp")


def test_the_hpipm_mpc_passes_the_walled_hallway_without_touching_a_wall() -> None:
    scenario = read_scenario(REPO / "tests" / "data" / "walled-hallway.toml")
    planner = episode_planner("mpc", scenario, qp_solver="hpipm")
    m = run_episode(scenario, planner, Oracle(), seed=0, counterfactual=False).metrics
    assert m["success"] == 1.0 and m["obstacle_contact"] == 0.0
