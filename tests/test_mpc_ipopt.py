"""The IPOPT reference MPC against its contract, free space, one Gaussian pedestrian (the exact
chance constraint and a Monte-Carlo estimate of the collision probability), an infeasible start,
the fallback tiers and a short closed loop through ten pedestrians. Real IPOPT throughout.

Solve-time figures (N = 20, 10 pedestrians, warm-started closed loops; not asserted here)::

    .venv/bin/python tests/test_mpc_ipopt.py
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.typing import ArrayLike

from simcrowd.core.types import Forecast, History, Observation, PlanResult, PlanStatus
from simcrowd.simulation.planners.conformance import check_planner
from simcrowd.simulation.planners.mpc.ipopt import IpoptMPC, chance_margin
from simcrowd.simulation.planners.mpc.model import MPCConfig, kappa, obstacles
from simcrowd.simulation.robots import DIFF_DRIVE, unicycle_step

DT_C = 0.1  # control period, s
PED_R = 0.3
SIGMA = 0.3  # the static pedestrian's standard deviation, m
GOAL = np.array([8.0, 0.0])


def observe(
    peds: ArrayLike,
    *,
    pose: tuple[float, float, float] = (0.0, 0.0, 0.0),
    twist: tuple[float, float] = (0.0, 0.0),
    goal: np.ndarray = GOAL,
    t: float = 0.0,
) -> Observation:
    """Pedestrians ``peds (M, 2)`` standing still for the whole history."""
    peds = np.asarray(peds, dtype=np.float64).reshape(-1, 2)
    hist = History.full(np.repeat(peds[:, None], 8, axis=1))
    return Observation(
        t, np.array(pose), np.array(twist), goal, np.arange(len(peds)), hist, DIFF_DRIVE.radius_m, PED_R
    )


def static_forecast(peds: ArrayLike, sigma: float = SIGMA) -> Forecast:
    """Each pedestrian stays put with covariance ``sigma^2 I`` at every step."""
    peds = np.asarray(peds, dtype=np.float64).reshape(-1, 2)
    mean = np.repeat(peds[:, None], 12, axis=1)
    return Forecast(mean, np.broadcast_to(np.eye(2) * sigma**2, (*mean.shape, 2)).copy())


def planner(**cfg: float | int | str) -> IpoptMPC:
    p = IpoptMPC(robot=DIFF_DRIVE, control_dt_s=DT_C, config=MPCConfig(**cfg))  # type: ignore[arg-type]
    p.reset(goal=GOAL, rng=np.random.default_rng(0))
    return p


def test_conforms() -> None:
    check_planner(IpoptMPC(robot=DIFF_DRIVE, control_dt_s=DT_C), DIFF_DRIVE)


def test_the_nlp_is_built_once_per_config() -> None:
    assert planner().backend.nlp is planner().backend.nlp
    assert planner(delta=0.2).backend.nlp is not planner().backend.nlp


def test_free_space_goes_straight_at_the_speed_limit() -> None:
    p = planner()
    res = p.plan(observe(np.zeros((0, 2))), static_forecast(np.zeros((0, 2))))
    cfg, v_max, a_max = p.config, DIFF_DRIVE.max_speed_m_s, DIFF_DRIVE.max_accel_m_s2
    assert res.status == PlanStatus.SOLVED
    assert res.path.shape == (cfg.horizon, 2)
    assert np.abs(res.path[:, 1]).max() < 1e-3
    assert (np.diff(res.path[:, 0]) > 0).all()
    # From rest: full acceleration to the limit, then the limit; the ramp costs v^2 / (2 a).
    assert res.path[-1, 0] == pytest.approx(cfg.horizon * cfg.dt_s * v_max - v_max**2 / (2 * a_max), abs=0.05)
    assert (res.path[-1, 0] - res.path[-2, 0]) / cfg.dt_s == pytest.approx(v_max, abs=0.01)
    assert res.command == pytest.approx([a_max * DT_C, 0.0], abs=1e-3)
    assert res.max_slack_m == 0.0 and res.info["true_constraint_min_m"] == math.inf


def test_heading_across_pi_stays_solved() -> None:
    """The pose's yaw wraps at +-pi; the warm start must follow it (else IPOPT fails here)."""
    goal = np.array([-10.0, -1.0])
    p = planner()
    p.reset(goal=goal, rng=np.random.default_rng(0))
    pose, twist = np.array([0.0, 0.0, math.pi - 0.02]), (1.0, 0.0)
    crossed = False
    for c in range(15):
        res = p.plan(observe(np.zeros((0, 2)), pose=tuple(pose), twist=twist, goal=goal, t=c * DT_C), None)
        assert res.status == PlanStatus.SOLVED, c
        twist = (float(res.command[0]), float(res.command[1]))
        pose = unicycle_step(pose, *twist, DT_C)
        crossed |= pose[2] < 0
    assert crossed


PED = np.array([[2.0, 0.0]])  # on the straight line, 2 m ahead
DELTAS = (0.0, 0.01, 0.05, 0.2)


@pytest.fixture(scope="module")
def around() -> dict[float, tuple[PlanResult, np.ndarray, np.ndarray]]:
    """Per delta: the plan past the static pedestrian and that pedestrian's slot ``mu (N, 2)``,
    ``cov (N, 2, 2)`` at the MPC's steps."""
    out = {}
    for delta in DELTAS:
        p = planner(delta=delta)
        obs = observe(PED)
        res = p.plan(obs, static_forecast(PED))
        mu, cov, _ = obstacles(
            PED, static_forecast(PED).mean, static_forecast(PED).cov, 0.4, np.zeros(2), p.config
        )
        out[delta] = (res, mu[0], cov[0])
    return out


def radius() -> float:
    """The combined radius the rows keep, m: robot + pedestrian + the default margin."""
    return DIFF_DRIVE.radius_m + PED_R + MPCConfig().margin_m


@pytest.mark.parametrize("delta", DELTAS)
def test_the_plan_goes_around_within_the_exact_chance_constraint(
    around: dict[float, tuple[PlanResult, np.ndarray, np.ndarray]], delta: float
) -> None:
    res, mu, cov = around[delta]
    assert res.status == PlanStatus.SOLVED
    assert res.path[-1, 0] > PED[0, 0] + 0.5  # past the pedestrian, not stopped before it
    assert res.info["true_constraint_min_m"] >= -1e-3
    assert res.max_slack_m < 1e-4
    assert res.info["cc_radius_m"] == pytest.approx(radius()) and res.info["cc_delta"] == delta
    # Recomputed here, not trusted from info: the exact row at every step.
    assert chance_margin(res.path, mu[None], cov[None], kappa(delta), radius()).min() >= -1e-3


@pytest.mark.parametrize("delta", [0.01, 0.05, 0.2])
def test_monte_carlo_collision_probability_is_within_delta(
    around: dict[float, tuple[PlanResult, np.ndarray, np.ndarray]], delta: float
) -> None:
    res, mu, cov = around[delta]
    n = 20000
    rng = np.random.default_rng(1)
    bound = delta + 3 * math.sqrt(delta * (1 - delta) / n)
    worst = 0.0
    for k, p in enumerate(res.path):
        x = mu[k] + rng.standard_normal((n, 2)) @ np.linalg.cholesky(cov[k]).T
        frac = float((np.linalg.norm(x - p, axis=1) < radius()).mean())
        assert frac <= bound, (k, frac)
        worst = max(worst, frac)
    assert worst > delta / 10  # the constraint binds: the plan is not just far away


def test_larger_delta_passes_closer_and_delta_zero_at_the_radius(
    around: dict[float, tuple[PlanResult, np.ndarray, np.ndarray]],
) -> None:
    closest = {d: float(np.linalg.norm(around[d][0].path - PED, axis=1).min()) for d in DELTAS}
    assert closest[0.01] > closest[0.05] > closest[0.2] > closest[0.0]
    assert closest[0.0] == pytest.approx(radius(), abs=0.01)
    for d in (0.01, 0.05, 0.2):  # tight: at the back-off of sigma at the closest step
        assert closest[d] == pytest.approx(radius() + kappa(d) * SIGMA, abs=0.01)


def test_a_pedestrian_on_top_of_the_robot_gives_a_result() -> None:
    p = planner()
    for c in range(3):
        res = p.plan(observe([[0.0, 0.0]], t=c * DT_C), static_forecast([[0.0, 0.0]]))
        assert isinstance(res, PlanResult)
        assert np.isfinite(res.command).all() and np.isfinite(res.path).all()
        assert abs(res.command[0]) <= DIFF_DRIVE.max_speed_m_s + 1e-9
        assert res.status.is_fallback or res.max_slack_m > 0.5  # r = 0.7 m cannot be met
        assert res.info["true_constraint_min_m"] < 0


def test_failed_solves_follow_the_previous_plan_then_brake(monkeypatch: pytest.MonkeyPatch) -> None:
    p = planner(fallback_steps=3)
    first = p.plan(observe(np.zeros((0, 2))), None)
    assert first.status == PlanStatus.SOLVED
    monkeypatch.setattr(p.backend, "solve", lambda step, guess, evade=False: None)  # IPOPT fails
    a_max = DIFF_DRIVE.max_accel_m_s2
    for c in range(1, 4):  # the plan from rest accelerates at a_max: its speed one period on
        res = p.plan(observe(np.zeros((0, 2)), twist=(0.1 * c, 0.0), t=c * DT_C), None)
        assert res.status == PlanStatus.FALLBACK_PREVIOUS
        assert res.command == pytest.approx([a_max * DT_C * (c + 1), 0.0], abs=0.01)
        assert res.path.shape == first.path.shape
    res = p.plan(observe(np.zeros((0, 2)), twist=(0.4, 0.2), t=0.4), None)
    assert res.status == PlanStatus.FALLBACK_BRAKE
    assert res.command == pytest.approx([0.4 - a_max * DT_C, 0.0])
    assert np.isfinite(res.path).all() and res.path.shape == first.path.shape
    monkeypatch.undo()
    assert p.plan(observe(np.zeros((0, 2)), twist=(0.3, 0.0), t=0.5), None).status == PlanStatus.SOLVED


def crowd_loop(
    p: IpoptMPC, seed: int, steps: int = 50, m: int = 10
) -> tuple[list[PlanResult], np.ndarray, np.ndarray]:
    """A closed loop of ``steps`` control periods through ``m`` pedestrians near the straight path
    (60 % walking at constant velocity, the rest standing), with constant-velocity Gaussian
    forecasts (sigma 0.1 m + 0.08 m/s). The robot moves by the command (exact unicycle). Returns
    the results, the robot positions ``(steps, 2)`` and the pedestrians' ``(steps, m, 2)``."""
    rng = np.random.default_rng(seed)
    pos0 = np.column_stack([rng.uniform(1.5, 9.0, m), rng.uniform(-1.5, 1.5, m)])
    vel = rng.normal(0, 0.6, (m, 2)) * (rng.random(m) < 0.6)[:, None]
    goal = np.array([10.0, 0.0])
    p.reset(goal=goal, rng=rng)
    pose, twist = np.zeros(3), (0.0, 0.0)
    lead = 0.4 * np.arange(1, 13)
    sig2 = (0.1 + 0.08 * lead) ** 2
    results, robot, peds = [], [], []
    for c in range(steps):
        t = c * DT_C
        hist = pos0[:, None] + vel[:, None] * (t + 0.4 * np.arange(-7, 1))[None, :, None]
        now = hist[:, -1]
        mean = now[:, None] + vel[:, None] * lead[None, :, None]
        cov = np.eye(2) * sig2[:, None, None] * np.ones((m, 1, 1, 1))
        obs = Observation(
            t,
            pose.copy(),
            np.array(twist),
            goal,
            np.arange(m),
            History.full(hist),
            DIFF_DRIVE.radius_m,
            PED_R,
        )
        res = p.plan(obs, Forecast(mean, cov))
        results.append(res)
        robot.append(pose[:2].copy())
        peds.append(now)
        twist = (float(res.command[0]), float(res.command[1]))
        pose = unicycle_step(pose, *twist, DT_C)
    return results, np.array(robot), np.array(peds)


def test_closed_loop_through_ten_pedestrians() -> None:
    results, robot, peds = crowd_loop(planner(), seed=0)
    assert all(r.status == PlanStatus.SOLVED for r in results)
    for r in results:  # whatever the exact rows miss, the reported slack accounts for
        assert r.info["true_constraint_min_m"] >= -r.max_slack_m - 1e-4
    gap = np.linalg.norm(peds - robot[:, None], axis=-1).min()
    assert gap > DIFF_DRIVE.radius_m + PED_R  # never touching a pedestrian's mean position
    assert robot[-1, 0] > 4.0  # and it got through


if __name__ == "__main__":
    import time

    p = planner()
    first, warm, iters, statuses = [], [], [], []
    t0 = time.perf_counter()
    for seed in range(10):
        results, _, _ = crowd_loop(p, seed)
        first.append(results[0].solve_time_s)
        warm += [r.solve_time_s for r in results[1:]]
        iters += [r.info["iterations"] for r in results[1:]]
        statuses += [r.status.value for r in results]
    w = 1e3 * np.array(warm)
    print(
        f"N = {p.config.horizon}, 10 pedestrians, {len(warm)} warm-started plans over 10 closed loops: "
        f"median {np.median(w):.1f} ms, p99 {np.percentile(w, 99):.1f} ms, max {w.max():.1f} ms, "
        f"IPOPT iterations median {np.median(iters):.0f} p99 {np.percentile(iters, 99):.0f}; "
        f"cold first plans median {1e3 * np.median(first):.1f} ms; statuses "
        f"{ {v: statuses.count(v) for v in sorted(set(statuses))} } ({time.perf_counter() - t0:.1f} s)"
    )


def test_the_two_backends_agree_on_the_same_problem() -> None:
    """One core, two solves: the QP backend iterated to convergence (SQP, tight OSQP tolerances)
    and IPOPT on the same step and guess reach the same plan and cost. At an SQP fixed point the
    linearised rows are the exact rows' tangents, so both meet the same KKT conditions; what is
    left is the solvers' tolerances (OSQP 1e-6, IPOPT 1e-4 on scaled residuals), which move the
    plan by well under a millimetre (measured: 4e-5 m, cost 1.5e-5 relative). Tolerances: 1 mm,
    0.1 % of the cost."""
    from simcrowd.simulation.planners import make_mpc
    from simcrowd.simulation.planners.mpc.core import plan_cost, steer

    osqp_mpc = make_mpc(DIFF_DRIVE, DT_C, sqp_iterations=30, candidates=1)
    osqp_mpc.osqp_settings.update(eps_abs=1e-6, eps_rel=1e-6, max_iter=20000)
    osqp_mpc.backend = osqp_mpc.make_backend()
    ipopt = planner(candidates=1)
    goal = np.array([8.0, 0.0])
    for p in (osqp_mpc, ipopt):
        p.reset(goal=goal, rng=np.random.default_rng(0))
    obs = observe([[3.0, 0.15]], twist=(0.8, 0.0))
    step, _ = osqp_mpc._step(obs, static_forecast([[3.0, 0.15]], sigma=0.2))
    guess = steer(step.z_now, [(1.6, np.array([3.0, -0.8])), (math.inf, goal)], osqp_mpc.lim, 0.2, 20)
    a, b = osqp_mpc.backend.solve(step, guess), ipopt.backend.solve(step, guess)
    assert a is not None and b is not None and a.accurate and b.accurate
    assert np.abs(a.z[:, :2] - b.z[:, :2]).max() < 1e-3
    ca, cb = (
        plan_cost(osqp_mpc.config, step, a.z, a.u, a.slack),
        plan_cost(ipopt.config, step, b.z, b.u, b.slack),
    )
    assert ca == pytest.approx(cb, rel=1e-3)
    assert min(step.margin_min(a.z[1:, :2]), step.margin_min(b.z[1:, :2])) > -1e-4  # the constraint holds
