import math

import numpy as np
import pytest

from simcrowd.core.errors import ConfigError
from simcrowd.core.types import Forecast, History, Observation, PlanResult, PlanStatus
from simcrowd.simulation.planners.mpc.core import Solution, _rk4, simulate, steer
from simcrowd.simulation.planners.mpc.model import (
    Limits,
    MPCConfig,
    discrete_model,
    kappa,
    linearised_model,
    obstacles,
    step_numpy,
)
from simcrowd.simulation.planners.mpc.qp import Layout, OsqpBackend, build_problem, cost_matrix, make_mpc
from simcrowd.simulation.robots import DIFF_DRIVE
from simcrowd.simulation.robots.diff_drive import unicycle_step


def test_casadi_model_matches_numpy_and_its_jacobians_finite_differences() -> None:
    rng = np.random.default_rng(0)
    f = discrete_model(0.2)
    lin = linearised_model(0.2, 1)
    for _ in range(20):
        z, u = rng.normal(size=5), rng.normal(size=2)
        np.testing.assert_allclose(np.asarray(f(z, u)).ravel(), step_numpy(z, u, 0.2), atol=1e-12)
        _, a, b = (np.asarray(x) for x in lin(z, u))
        eps = 1e-6

        fd_a = np.column_stack([(step_numpy(z + d, u, 0.2) - step_numpy(z - d, u, 0.2)) / (2 * eps)
                                for d in eps * np.eye(5)])  # fmt: skip
        fd_b = np.column_stack([(step_numpy(z, u + d, 0.2) - step_numpy(z, u - d, 0.2)) / (2 * eps)
                                for d in eps * np.eye(2)])  # fmt: skip
        np.testing.assert_allclose(a, fd_a, atol=1e-7)
        np.testing.assert_allclose(b, fd_b, atol=1e-7)


def test_the_model_agrees_with_the_robots_unicycle() -> None:
    z = np.array([1.0, -2.0, 0.3, 0.8, 0.5])
    zn = step_numpy(z, np.zeros(2), 0.2)  # constant speeds: an arc
    np.testing.assert_allclose(zn[:3], unicycle_step(z[:3], 0.8, 0.5, 0.2), atol=1e-6)


def test_kappa_is_the_gaussian_quantile() -> None:
    assert kappa(0.05) == pytest.approx(1.6448536, abs=1e-6)
    assert kappa(0.01) == pytest.approx(2.3263479, abs=1e-6)
    assert kappa(0.0) == 0.0


def one_ped(pos, sigma: float, now=(0.0, 0.0, 0.0), vel=(0.0, 0.0)) -> tuple[Observation, Forecast]:
    p = np.asarray(pos, dtype=np.float64)
    v = np.asarray(vel, dtype=np.float64)
    hist = History.full((p + 0.4 * v * np.arange(-7, 1)[:, None])[None])
    t = 0.4 * np.arange(1, 13)
    mean = (p + v * t[:, None])[None]
    cov = np.broadcast_to(np.eye(2) * sigma**2, (1, 12, 2, 2)).copy()
    obs = Observation(
        0.0, np.asarray(now, float), np.zeros(2), np.array([8.0, 0.0]), np.array([1]), hist, 0.3, 0.3
    )
    return obs, Forecast(mean, cov)


def test_the_problem_has_a_fixed_pattern_and_consistent_rows() -> None:
    cfg = MPCConfig()
    lim = Limits.of(DIFF_DRIVE, cfg)
    lay = Layout(cfg, lim)
    p_mat = cost_matrix(lay, cfg)
    obs, fc = one_ped((3.0, 0.2), 0.3)
    mu, cov, active = obstacles(obs.history.positions[:, -1], fc.mean, fc.cov, fc.dt_s, np.zeros(2), cfg)
    rng = np.random.default_rng(1)
    z0 = np.array([0.0, 0.0, 0.1, 0.5, 0.0])
    probs = []
    for _ in range(3):
        u_bar = rng.normal(0, 0.3, (cfg.horizon, 2))
        z_bar = simulate(z0, u_bar, cfg.dt_s)
        prob = build_problem(
            lay, cfg, lim, z_now=z0, u_prev=np.zeros(2), z_bar=z_bar, u_bar=u_bar,
            ref=np.zeros((cfg.horizon, 2)), mu=mu, cov=cov, active=active, radius_m=0.7,
            kappa_row=kappa(0.05), P=p_mat,
        )  # fmt: skip
        probs.append(prob)
        x = np.concatenate([z_bar.ravel(), u_bar.ravel(), np.zeros(lay.m * lay.n)])
        ax = lay.to_csc(prob.A_data) @ x
        dyn = slice(lay.r_dyn, lay.r_dyn + 5 * cfg.horizon)
        np.testing.assert_allclose(ax[dyn], prob.lower[dyn], atol=1e-9)  # z_bar is a rollout: exact
        # The first slot's chance rows: a' p - (a' mu + r + kappa sigma) is the linearised margin.
        cc = lay.r_cc + cfg.max_peds * np.arange(cfg.horizon)
        d = z_bar[1:, :2] - mu[0]
        a = d / np.linalg.norm(d, axis=1, keepdims=True)
        sigma = np.sqrt(np.einsum("ki,kij,kj->k", a, cov[0], a))  # grows from 0 at the present
        assert sigma[0] == pytest.approx(0.3 * np.sqrt(0.5)) and sigma[-1] == pytest.approx(0.3)
        expected = np.einsum("ki,ki->k", a, mu[0]) + 0.7 + kappa(0.05) * sigma
        np.testing.assert_allclose(prob.lower[cc], expected, atol=1e-9)
        assert np.isneginf(prob.lower[cc + 1]).all()  # inactive slots constrain nothing
    assert len({len(p.A_data) for p in probs}) == 1 and probs[0].A_data.shape == lay.rows.shape


def closed_loop(planner, obs, fc, steps: int):
    pose = obs.pose.copy()
    out: list[PlanResult] = []
    for k in range(steps):
        o = Observation(0.1 * k, pose, np.zeros(2) if not out else out[-1].command, obs.goal, obs.ped_ids,
                        obs.history, 0.3, 0.3)  # fmt: skip
        res = planner.plan(o, fc)
        out.append(res)
        pose = unicycle_step(pose, res.command[0], res.command[1], 0.1)
    return out, pose


@pytest.mark.parametrize("delta", [0.01, 0.05, 0.2])
def test_monte_carlo_collision_probability_is_at_most_delta(delta: float) -> None:
    """A pedestrian standing 0.15 m off the line to the goal with sigma = 0.3 m: for every plan and
    every planned position, the fraction of 20000 sampled pedestrian positions within the combined
    radius is at most delta plus three standard errors."""
    obs, fc = one_ped((3.0, 0.15), 0.3)
    p = make_mpc(DIFF_DRIVE, 0.1, delta=delta, margin_m=0.0)
    p.reset(goal=obs.goal, rng=np.random.default_rng(0))
    plans, pose = closed_loop(p, obs, fc, 80)
    samples = np.random.default_rng(1).multivariate_normal([3.0, 0.15], 0.09 * np.eye(2), 20000)
    bound = delta + 3 * np.sqrt(delta * (1 - delta) / len(samples))
    worst = 0.0
    for res in plans:
        assert res.status == PlanStatus.SOLVED and res.max_slack_m < 1e-3
        hit = np.linalg.norm(samples[None] - res.path[:, None], axis=-1) < 0.6  # (N, samples)
        worst = max(worst, hit.mean(axis=1).max())
    assert worst <= bound
    assert pose[0] > 5.0  # and it got past


def test_more_risk_passes_closer_and_mean_only_at_the_radius() -> None:
    obs, fc = one_ped((3.0, 0.15), 0.3)
    gaps = []
    for delta in (0.01, 0.2, 0.0):
        p = make_mpc(DIFF_DRIVE, 0.1, delta=delta, margin_m=0.0)
        p.reset(goal=obs.goal, rng=np.random.default_rng(0))
        plans, _ = closed_loop(p, obs, fc, 80)
        gaps.append(min(np.linalg.norm(r.path - [3.0, 0.15], axis=1).min() for r in plans))
    assert gaps[0] > gaps[1] > gaps[2]
    assert gaps[2] == pytest.approx(0.6, abs=0.05)  # delta = 0: the bare combined radius


def test_a_failing_solver_falls_back_then_brakes() -> None:
    obs, fc = one_ped((3.0, 0.0), 0.3)
    p = make_mpc(DIFF_DRIVE, 0.1, fallback_steps=2, candidates=1)
    p.reset(goal=obs.goal, rng=np.random.default_rng(0))
    closed_loop(p, obs, fc, 5)  # a plan to fall back on
    p.osqp_settings["max_iter"] = 1
    p.backend.reset()  # solvers rebuilt with the new settings
    plans, _ = closed_loop(p, obs, fc, 4)
    assert [r.status for r in plans] == [
        PlanStatus.FALLBACK_PREVIOUS,
        PlanStatus.FALLBACK_PREVIOUS,
        PlanStatus.FALLBACK_BRAKE,
        PlanStatus.FALLBACK_BRAKE,
    ]


def test_a_two_mode_mixture_gets_one_row_per_mode_and_keeps_the_mixture_risk() -> None:
    """A pedestrian 3 m ahead who will step 1 m left (70 %) or right (30 %): the forecast's samples
    make a two-mode mixture; with ``modes = 2`` each mode is its own obstacle at delta / 2, and the
    planned positions' collision probability under the true mixture stays below delta."""
    rng = np.random.default_rng(0)
    t = 0.4 * np.arange(1, 13)
    side = np.where(np.arange(200) < 140, 1.0, -1.0)
    lateral = side[:, None] * np.minimum(t, 1.0)[None]  # (S, 12): reach the side in 1 s
    samples = np.stack([np.full((200, 12), 3.0), lateral], axis=-1) + rng.normal(0, 0.1, (200, 12, 2))
    fc = Forecast.from_samples(samples[None])
    obs, _ = one_ped((3.0, 0.0), 0.1)
    p = make_mpc(DIFF_DRIVE, 0.1, delta=0.05, modes=2, margin_m=0.0, n_samples=200)
    p.reset(goal=obs.goal, rng=np.random.default_rng(0))
    plans, pose = closed_loop(p, obs, fc, 80)
    assert all(r.info["modes"] == 2.0 for r in plans)
    # The forecast starts each plan from the pedestrian at (3, 0): close to it, no plan keeps every
    # row. Such a step says so and evades; every plan used as solved keeps its rows (the first 2 s).
    solved = [r for r in plans if not r.status.is_fallback]
    assert len(solved) >= 40
    assert all(r.max_slack_m <= p.config.slack_tol_m or r.info["slack_from_s"] > 2.0 for r in solved)
    others = [r for r in plans if r.status.is_fallback]
    assert all(
        r.info["infeasible"] + r.info["solver_failed"] == 1.0 and r.info["evade"] == 1.0 for r in others
    )
    # The mixture, sampled: 70 % around (3, 1), 30 % around (3, -1) once the step is made.
    truth = np.where(rng.random(20000)[:, None] < 0.7, [3.0, 1.0], [3.0, -1.0]) + rng.normal(
        0, 0.1, (20000, 2)
    )
    late = [r.path[5:] for r in solved]  # planned positions 1.2 s ahead and later: the step is made
    worst = max(
        (np.linalg.norm(truth[None] - path[:, None], axis=-1) < 0.6).mean(axis=1).max() for path in late
    )
    assert worst <= 0.05 + 3 * np.sqrt(0.05 * 0.95 / 20000)
    assert pose[0] > 1.0  # it approaches (the forecast never lets the pedestrian step aside)


def test_planning_across_the_heading_wrap_never_falls_back() -> None:
    """Heading west and turning south-west, the measured yaw jumps from +pi to -pi; the plan's
    heading is continuous. Every step must solve (linearised across a 2 pi jump, the plan falls back)."""
    goal = np.array([-6.0, -3.0])
    p = make_mpc(DIFF_DRIVE, 0.1)
    p.reset(goal=goal, rng=np.random.default_rng(0))
    pose, twist = np.array([0.0, 0.0, np.pi - 0.1]), np.array([1.0, 0.0])
    empty = History.full(np.zeros((0, 8, 2)))
    yaws, plans = [], []
    for k in range(40):
        res = p.plan(Observation(0.1 * k, pose, twist, goal, np.zeros(0, int), empty, 0.3, 0.3), None)
        plans.append(res)
        pose, twist = unicycle_step(pose, res.command[0], res.command[1], 0.1), res.command
        yaws.append(pose[2])
    assert max(yaws) > 2.8 and min(yaws) < -2.8  # it crossed +-pi
    assert all(r.status == PlanStatus.SOLVED for r in plans), [r.status.value for r in plans]
    assert np.linalg.norm(pose[:2] - goal) < np.linalg.norm(goal) - 3.0


def walker_loop(planner, start, vel, steps: int = 40, *, speed=0.0, sd=None) -> tuple[float, list]:
    """The robot at the origin facing +x at ``speed``, goal (8, 0); pedestrians walking from
    ``start (2,)`` or ``(P, 2)`` at ``vel`` (blind), constant-velocity forecasts with standard
    deviations ``sd (P, 12)`` per axis (None: zero). Returns the smallest surface distance to any
    of them over 10 ms substeps, and the plans."""
    planner.reset(goal=np.array([8.0, 0.0]), rng=np.random.default_rng(0))
    pose, twist = np.zeros(3), np.array([speed, 0.0])
    start, vel = np.atleast_2d(np.asarray(start, float)), np.atleast_2d(np.asarray(vel, float))
    cov = (
        np.zeros((len(start), 12, 2, 2)) if sd is None else np.asarray(sd)[:, :, None, None] ** 2 * np.eye(2)
    )
    dmin, plans = np.inf, []
    for k in range(steps):
        t = 0.1 * k
        hist = History.full(
            start[:, None] + vel[:, None] * t + 0.4 * vel[:, None] * np.arange(-7, 1)[None, :, None]
        )
        fc = Forecast(hist.positions[:, -1:] + vel[:, None] * 0.4 * np.arange(1, 13)[None, :, None], cov)
        obs = Observation(t, pose, twist, np.array([8.0, 0.0]), np.arange(len(start)), hist, 0.3, 0.3)
        res = planner.plan(obs, fc)
        plans.append(res)
        for s in range(10):
            pose = unicycle_step(pose, res.command[0], res.command[1], 0.01)
            gap = np.linalg.norm(pose[:2] - start - vel * (t + 0.01 * (s + 1)), axis=1) - 0.6
            dmin = min(dmin, float(gap.min()))
        twist = res.command
    return dmin, plans


def test_with_no_safe_plan_it_evades_instead_of_parking() -> None:
    """A pedestrian 2 m ahead walks at the robot at 1.2 m/s, 0.2 m off its line: standing still
    collides (-0.4 m), and no plan keeps the constraint at first. The QP says it is infeasible
    (exact penalty: slack only then), and the evasive tier backs away and turns, reversing within
    v_min_m_s; the robot keeps clear. (Driving on with slack ends in a -0.05 m contact.)"""
    p = make_mpc(DIFF_DRIVE, 0.1, delta=0.0, candidates=1)  # one class: no way round to find
    dmin, plans = walker_loop(p, (2.0, 0.2), (-1.2, 0.0))
    assert dmin > 0.0
    evading = [r for r in plans if r.info["evade"] == 1.0]
    assert evading and all(r.status == PlanStatus.FALLBACK_BRAKE for r in evading)
    assert any(r.info["infeasible"] == 1.0 for r in evading)  # the QP solved, and needed slack
    assert all(r.max_slack_m <= p.config.slack_tol_m for r in plans if not r.status.is_fallback)
    v = np.array([r.command[0] for r in plans])
    assert v.min() < -0.3 and v.min() >= p.config.v_min_m_s - 1e-9
    forward_only = make_mpc(DIFF_DRIVE, 0.1, delta=0.0, v_min_m_s=0.0, candidates=1)
    _, plans = walker_loop(forward_only, (2.0, 0.2), (-1.2, 0.0))
    assert min(r.command[0] for r in plans) >= -1e-9


@pytest.mark.parametrize(("offset_m", "spread_m_s"), [(0.3, 1.0), (0.5, 0.5)])
def test_evading_escapes_the_imminent_contact_before_a_wide_spread_ahead(offset_m, spread_m_s) -> None:
    """The robot at 1.2 m/s meets a walker head-on 3 m ahead (``offset_m`` off its line, 1.3 m/s),
    while a second walker 4 m ahead and 1 m to the side walks the same way at 1 m/s, forecast with
    a newcomer's spread (``spread_m_s`` x t per axis). No plan keeps every row, so the robot evades.
    With the slack weighted by how soon each row comes (``evade_slack_decay_s`` = 1 s) it clears
    the first walker; with uniform weights (the planner before) the rows 2-4 s ahead under the
    spread outweighed the imminent ones: contacts of -0.34 and -0.25 m."""
    t_f = 0.4 * np.arange(1, 13)
    sd = np.stack([0.05 + 0.05 * t_f, spread_m_s * t_f])  # a tracked walker's spread, a newcomer's
    p = make_mpc(DIFF_DRIVE, 0.1, candidates=1)  # one class: no way round to find
    dmin, plans = walker_loop(
        p, [[3.0, offset_m], [4.0, -1.0]], [[-1.3, 0.0], [-1.0, 0.0]], 30, speed=1.2, sd=sd
    )
    assert any(r.info["evade"] == 1.0 for r in plans)
    assert dmin > 0.0, dmin


def test_reversing_changes_bounds_not_the_pattern() -> None:
    lays = [
        Layout(MPCConfig(v_min_m_s=v), Limits.of(DIFF_DRIVE, MPCConfig(v_min_m_s=v))) for v in (0.0, -0.5)
    ]
    assert all(np.array_equal(getattr(lays[0], k), getattr(lays[1], k)) for k in ("rows", "cols", "indptr"))
    lo = [
        lay.static_bounds(Limits.of(DIFF_DRIVE, MPCConfig(v_min_m_s=v)))[0]
        for lay, v in zip(lays, (0.0, -0.5), strict=True)
    ]
    assert set(lo[1][lays[1].r_vw : lays[1].r_vw + 40 : 2]) == {-0.5}


@pytest.mark.parametrize(
    ("options", "message"),
    [
        ({"v_min_m_s": 0.3}, "v_min_m_s: expected a speed of at most 0"),
        ({"v_min_m_s": -2.0}, "v_min_m_s: expected at least -1.2"),
        ({"w_slack1": -1.0}, "w_slack1: expected a non-negative number"),
        ({"w_evade": -1.0}, "w_evade: expected a non-negative number"),
        ({"slack_tol_m": 0.0}, "slack_tol_m: expected a positive number"),
        ({"backoff_relaxed": 1.5}, r"backoff_relaxed: expected a fraction of the back-off in \[0, 1\]"),
        ({"horizon": 0}, "horizon: expected 1 to 200"),
        ({"candidates": 0}, "candidates: expected 1 to 8 homotopy candidates"),
        ({"n_samples": -1}, "n_samples: expected 0 to 1000"),
    ],
)
def test_an_option_that_cannot_work_is_refused_in_one_line(options, message) -> None:
    with pytest.raises(ConfigError, match=message) as e:
        make_mpc(DIFF_DRIVE, 0.1, **options)
    assert "\n" not in str(e.value)


def test_a_control_period_beyond_the_horizon_is_refused() -> None:
    with pytest.raises(ConfigError, match="control_dt_s: expected a period in"):
        make_mpc(DIFF_DRIVE, 5.0)


def test_a_second_homotopy_candidate_finds_the_shorter_way_round() -> None:
    """A pedestrian stands 0.25 m left of the line to the goal and the robot's plan passes it on
    the left (1 m out). With one candidate the planner stays in that class; with two it also
    solves from a guess round the right, takes it (cheaper by more than the hysteresis) and says
    so (``info["homotopy"]``). Both plans keep the chance constraint."""
    obs, fc = one_ped((3.0, 0.25), 0.1)
    lim = Limits.of(DIFF_DRIVE, MPCConfig())
    left = steer(np.zeros(5), [(3.0, np.array([3.0, 1.3])), (math.inf, obs.goal)], lim, 0.2, 20)
    sides = {}
    for count in (1, 2):
        p = make_mpc(DIFF_DRIVE, 0.1, candidates=count)
        p.reset(goal=obs.goal, rng=np.random.default_rng(0))
        p._plan = Solution(left.z, left.u, np.zeros((20, p.config.slots)), True, 0)
        res = p.plan(obs, fc)
        assert res.status == PlanStatus.SOLVED and res.info["true_constraint_min_m"] > -0.01
        k = int(np.argmin(np.abs(res.path[:, 0] - 3.0)))  # where the plan passes the pedestrian
        sides[count] = (res.path[k, 1] > 0.25, res.info["homotopy"], res.info["candidates"])
    assert sides[1] == (True, 0.0, 1.0)
    assert sides[2] == (False, 1.0, 2.0)


def test_the_guesses_float_rk4_is_the_models_step() -> None:
    """``steer`` rolls guesses out with a plain-float copy of the RK4 step (array overhead would
    dominate the planning loop); it must stay the model's step."""
    rng = np.random.default_rng(0)
    for _ in range(20):
        z, u = rng.normal(size=5), rng.normal(size=2)
        x, y, th, v, w = (float(c) for c in z)
        got = _rk4(x, y, th, v, w, float(u[0]), float(u[1]), 0.2)
        np.testing.assert_allclose(got, step_numpy(z, u, 0.2), rtol=0, atol=1e-12)


def test_a_first_plan_clear_of_everyone_solves_no_other_class() -> None:
    """A pedestrian 1.1 m off the line to the goal conflicts with the guess (within 1 m of its
    constraint) but does not shape the plan: the first plan keeps its constraint more than
    ``HOMOTOPY_CLEAR_M`` clear, so the other class is not solved (once the plan stays inside its
    trust region); solving it
    (``skip_clear_candidates=False``) leaves every plan the same (to rounding: the other solve
    passes through the shared OSQP solver and leaves its state slightly different)."""
    from simcrowd.simulation.planners.mpc.core import HOMOTOPY_CLEAR_M

    obs, fc = one_ped((3.0, 1.1), 0.05)
    runs = []
    for skip in (True, False):
        p = make_mpc(DIFF_DRIVE, 0.1, skip_clear_candidates=skip)
        p.reset(goal=obs.goal, rng=np.random.default_rng(0))
        runs.append(closed_loop(p, obs, fc, 10)[0])
    skipped, solved = runs
    assert all(r.info["true_constraint_min_m"] > HOMOTOPY_CLEAR_M for r in skipped)
    # The guess conflicts from step 2 on; at steps 2 and 3 the plan still runs to its trust region's edge
    # (the robot sets off), so the other class is solved there.
    assert [r.info["candidates"] for r in solved] == [1.0, 1.0] + [2.0] * 8
    assert [r.info["candidates"] for r in skipped] == [1.0, 1.0, 2.0, 2.0] + [1.0] * 6
    for a, b in zip(skipped, solved, strict=True):
        assert b.info["homotopy"] == 0.0
        np.testing.assert_allclose(a.path, b.path, rtol=0, atol=1e-9)


def test_the_buffered_casadi_evaluation_gives_the_same_floats() -> None:
    """``Evaluator`` (casadi's function on preallocated buffers, sparse outputs scattered to dense)
    against the plain casadi call: the linearisation and the rollout, bit for bit."""
    from simcrowd.simulation.planners.mpc.model import Evaluator, rollout_model

    rng = np.random.default_rng(0)
    lin, roll = linearised_model(0.2, 20), rollout_model(0.2, 20)
    fast_lin, fast_roll = Evaluator(lin), Evaluator(roll)
    for _ in range(10):
        z, u, z0 = rng.normal(size=(20, 5)), rng.normal(size=(20, 2)), rng.normal(size=5)
        for got, want in zip(fast_lin(z.T, u.T), lin(z.T, u.T), strict=True):
            np.testing.assert_array_equal(got, np.asarray(want))
        np.testing.assert_array_equal(fast_roll(z0, u.T)[0], np.asarray(roll(z0, u.T)))


def test_the_direct_osqp_calls_match_the_wrapper() -> None:
    """The backend calls osqp's compiled solver directly (``_Solver``); through osqp's Python
    wrapper (the path taken where the installed osqp has no such solver) every plan is the same."""
    from simcrowd.simulation.planners.mpc import qp as mpc

    obs, fc = one_ped((3.0, 0.15), 0.3)
    paths = []
    for direct in (True, False):
        p = make_mpc(DIFF_DRIVE, 0.1)
        p.reset(goal=obs.goal, rng=np.random.default_rng(0))
        if not direct:
            init = mpc._Solver.__init__

            def wrapper_only(self, *args, _init=init, **kwargs):
                _init(self, *args, **kwargs)
                self.ext = None

            assert isinstance(p.backend, mpc.OsqpBackend)
            p.backend._solver_class = type("WrapperSolver", (mpc._Solver,), {"__init__": wrapper_only})
        plans, _ = closed_loop(p, obs, fc, 20)
        assert {r.status for r in plans} <= {PlanStatus.SOLVED, PlanStatus.INACCURATE}
        paths.append(np.stack([r.path for r in plans]))
    np.testing.assert_array_equal(paths[0], paths[1])


def test_the_slots_go_to_those_who_come_closest_to_the_plan() -> None:
    """With more people in view than slots, a walker still far away who crosses the robot's path
    takes a slot from nearer people who stay off it (in the univ scenes such a walker was left out
    of the 10 nearest until the problem had no feasible point, and was then walked into)."""
    cfg = MPCConfig()
    n = cfg.horizon
    standing = np.c_[np.linspace(-2.0, 3.0, cfg.max_peds + 2), np.full(cfg.max_peds + 2, 2.5)]
    start, vel = np.array([3.0, -4.5]), np.array([0.0, 1.5])  # at (3, 0) at 3 s, with the robot
    t = 0.4 * np.arange(1, 13)
    now = np.vstack([standing, start])
    mean = np.concatenate([np.repeat(standing[:, None], 12, 1), (start + vel * t[:, None])[None]])
    cov = np.zeros((len(now), 12, 2, 2))
    path = np.c_[cfg.dt_s * np.arange(1, n + 1), np.zeros(n)]  # 1 m/s along +x
    crossing = start + vel * cfg.dt_s  # the walker's first MPC step

    def has_walker(mu: np.ndarray, active: np.ndarray) -> bool:
        return bool(np.isclose(mu[active, 0], crossing).all(axis=1).any())

    mu, _, active = obstacles(now, mean, cov, 0.4, np.zeros(2), cfg, path=path)
    assert active.sum() == cfg.max_peds and has_walker(mu, active)
    mu, _, active = obstacles(now, mean, cov, 0.4, np.zeros(2), cfg)  # by distance now: left out
    assert active.sum() == cfg.max_peds and not has_walker(mu, active)


def test_without_the_duality_gap_test_osqp_stops_sooner_at_a_solved_plan() -> None:
    """``qp_dualgap=False`` reaches OSQP (its residual tests only): the same passing manoeuvre
    takes fewer ADMM iterations in all, every plan still solved, and passes as wide as with it."""
    obs, fc = one_ped((3.0, 0.15), 0.3)
    iters, gaps = [], []
    for dualgap in (True, False):
        p = make_mpc(DIFF_DRIVE, 0.1, qp_dualgap=dualgap)
        p.reset(goal=obs.goal, rng=np.random.default_rng(0))
        plans, _ = closed_loop(p, obs, fc, 40)
        assert isinstance(p.backend, OsqpBackend)
        assert {bool(s.osqp.settings.check_dualgap) for s in p.backend._solver.values()} == {dualgap}
        assert {r.status for r in plans} <= {PlanStatus.SOLVED, PlanStatus.INACCURATE}
        iters.append(sum(r.info["iterations"] for r in plans))
        gaps.append(min(np.linalg.norm(r.path - [3.0, 0.15], axis=1).min() for r in plans))
    assert iters[1] < 0.8 * iters[0]
    assert gaps[1] == pytest.approx(gaps[0], abs=0.05)
