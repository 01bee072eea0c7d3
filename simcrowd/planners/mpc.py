"""Chance-constrained MPC by real-time iteration: one QP per control step, solved by OSQP.

The problem is built once with a fixed sparsity pattern (a fixed number of pedestrian slots);
each step only its values change: the dynamics linearised by casadi around the previous plan
shifted by one control period and re-simulated from the measured state, the linearised Gaussian
chance constraints of Zhu & Alonso-Mora (RA-L 2019), the reference and the bounds. OSQP is warm
started from the shifted primal and the previous dual solution. The slack penalty is exact, so
slack means the QP has no feasible point; then a relaxed back-off, and when no safe plan exists an
evasive QP with the same rows (:func:`evade_cost`) maximises clearance (see :class:`MPC`).

Variables, in this order: states ``z_k = (x, y, theta, v, w)`` for k = 0..N, inputs ``u_k = (a,
alpha)`` for k = 0..N-1, slacks ``s_jk`` for slot j and k = 1..N. ``build_problem`` makes the QP
data as numpy and scipy arrays (testable without OSQP); ``MPC.plan`` solves it.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, fields, replace
from typing import Any

import numpy as np
import osqp
import scipy.sparse as sp

from simcrowd.errors import ConfigError
from simcrowd.planners.mpc_model import (
    NU,
    NZ,
    Limits,
    MPCConfig,
    chance_margin,
    linearised_model,
    obstacles,
    reference,
    rollout_model,
    row_kappa,
)
from simcrowd.robots.diff_drive import DiffDriveParams, clip_command
from simcrowd.types import Forecast, Observation, PlanResult, PlanStatus

INF = np.inf
_SOLVED = (osqp.SolverStatus.OSQP_SOLVED.value, osqp.SolverStatus.OSQP_SOLVED_INACCURATE.value)
_MAX_ITER = osqp.SolverStatus.OSQP_MAX_ITER_REACHED.value
ACCEPT_PRIMAL_RESIDUAL = 0.05  # m (or m/s): a plan this close to feasible is used, marked inaccurate


class Layout:
    """Where each variable and constraint row lives, and the fixed sparsity of P and A.

    A's entries are kept in a fixed COO order; ``to_csc`` maps that order to CSC data (explicit
    zeros kept), so a step only writes new values and hands OSQP the same pattern.
    """

    def __init__(self, cfg: MPCConfig, lim: Limits) -> None:
        n, m = cfg.horizon, cfg.slots
        self.n, self.m = n, m
        self.iz = np.arange(NZ * (n + 1)).reshape(n + 1, NZ)
        self.iu = NZ * (n + 1) + np.arange(NU * n).reshape(n, NU)
        self.islack = NZ * (n + 1) + NU * n + np.arange(m * n).reshape(n, m)  # [k - 1, j]
        self.nvar = NZ * (n + 1) + NU * n + m * n
        rows: list[np.ndarray] = []
        cols: list[np.ndarray] = []
        vals: list[np.ndarray] = []
        r = 0

        def add(rr: np.ndarray, cc: np.ndarray, vv: np.ndarray) -> int:
            """Append entries; return the COO index of the first."""
            start = sum(len(x) for x in rows)
            rows.append(np.asarray(rr).ravel())
            cols.append(np.asarray(cc).ravel())
            vals.append(np.asarray(vv, dtype=np.float64).ravel())
            return start

        # Initial state: z_0 = z_now.
        self.r_init = r
        add(r + np.arange(NZ), self.iz[0], np.ones(NZ))
        r += NZ
        # Dynamics: z_{k+1} - A_k z_k - B_k u_k = c_k, A_k (5x5) and B_k (5x2) dense.
        self.r_dyn = r
        k_rows = r + NZ * np.arange(n)[:, None] + np.arange(NZ)[None]  # (n, 5)
        add(k_rows, self.iz[1:], np.ones((n, NZ)))
        ar = np.broadcast_to(k_rows[:, :, None], (n, NZ, NZ))
        ac = np.broadcast_to(self.iz[:-1][:, None, :], (n, NZ, NZ))
        self.a_idx = add(ar, ac, np.zeros((n, NZ, NZ)))  # [k, row i, col j] = -A_k[i, j]
        br = np.broadcast_to(k_rows[:, :, None], (n, NZ, NU))
        bc = np.broadcast_to(self.iu[:, None, :], (n, NZ, NU))
        self.b_idx = add(br, bc, np.zeros((n, NZ, NU)))
        r += NZ * n
        # Wheel speeds: v_k -/+ half_base w_k within the wheel limit; then v, w; then inputs.
        self.r_wheel = r
        wr = r + 2 * np.arange(n)[:, None] + np.arange(2)[None]  # (n, 2)
        hb = lim.half_base
        add(wr, np.repeat(self.iz[1:, 3:4], 2, axis=1), np.ones((n, 2)))
        add(wr, np.repeat(self.iz[1:, 4:5], 2, axis=1), np.broadcast_to([-hb, hb], (n, 2)))
        r += 2 * n
        self.r_vw = r
        add(r + np.arange(2 * n), self.iz[1:, 3:5], np.ones(2 * n))
        r += 2 * n
        self.r_u = r
        add(r + np.arange(NU * n), self.iu, np.ones(NU * n))
        r += NU * n
        # Trust region on positions around the linearisation point.
        self.r_trust = r
        add(r + np.arange(2 * n), self.iz[1:, 0:2], np.ones(2 * n))
        r += 2 * n
        # Chance constraints: a_x x_k + a_y y_k + s_jk >= b_jk.
        self.r_cc = r
        cr = r + m * np.arange(n)[:, None] + np.arange(m)[None]  # (n, m)
        self.cx_idx = add(cr, np.broadcast_to(self.iz[1:, 0:1], (n, m)), np.zeros((n, m)))
        self.cy_idx = add(cr, np.broadcast_to(self.iz[1:, 1:2], (n, m)), np.zeros((n, m)))
        add(cr, self.islack, np.ones((n, m)))
        r += m * n
        self.r_slack = r
        add(r + np.arange(m * n), self.islack, np.ones(m * n))
        r += m * n
        self.nrow = r
        self._static: tuple[Limits, np.ndarray, np.ndarray] | None = None
        self.rows, self.cols = np.concatenate(rows), np.concatenate(cols)
        self.coo_vals = np.concatenate(vals)
        self.order = np.lexsort((self.rows, self.cols))  # CSC: by column, then row
        # The entries that change between steps (dynamics Jacobians, chance-constraint normals),
        # as positions in CSC data: OSQP is handed only those.
        dyn = np.zeros(len(self.rows), bool)
        dyn[self.a_idx : self.a_idx + n * NZ * NZ] = True
        dyn[self.b_idx : self.b_idx + n * NZ * NU] = True
        dyn[self.cx_idx : self.cx_idx + 2 * n * m] = True  # cx then cy, adjacent
        self.dyn_csc = np.flatnonzero(dyn[self.order]).astype(np.int64)
        counts = np.bincount(self.cols, minlength=self.nvar)
        self.indptr = np.concatenate([[0], np.cumsum(counts)])

    def static_bounds(self, lim: Limits) -> tuple[np.ndarray, np.ndarray]:
        """Fresh ``(lower, upper)`` with the rows that never change (limits, slack >= 0) filled."""
        if self._static is None or self._static[0] != lim:
            n, lo, hi = self.n, np.full(self.nrow, -INF), np.full(self.nrow, INF)
            lo[self.r_wheel : self.r_wheel + 2 * n], hi[self.r_wheel : self.r_wheel + 2 * n] = (
                -lim.v_wheel,
                lim.v_wheel,
            )
            lo[self.r_vw : self.r_vw + 2 * n] = np.tile([lim.v_min, -lim.w_max], n)
            hi[self.r_vw : self.r_vw + 2 * n] = np.tile([lim.v_max, lim.w_max], n)
            lo[self.r_u : self.r_u + 2 * n] = np.tile([-lim.a_max, -lim.alpha_max], n)
            hi[self.r_u : self.r_u + 2 * n] = np.tile([lim.a_max, lim.alpha_max], n)
            lo[self.r_slack : self.r_slack + self.m * n] = 0.0
            self._static = (lim, lo, hi)
        return self._static[1].copy(), self._static[2].copy()

    def to_csc(self, csc_data: np.ndarray) -> sp.csc_matrix:
        """A from its values in CSC order (explicit zeros kept: the pattern never changes)."""
        return sp.csc_matrix((csc_data, self.rows[self.order], self.indptr), shape=(self.nrow, self.nvar))


@dataclass
class Problem:
    """One step's QP: minimise 1/2 x'Px + q'x subject to lower <= Ax <= upper."""

    P: sp.csc_matrix
    q: np.ndarray
    A_data: np.ndarray  # A's values in the layout's fixed CSC order (``Layout.to_csc`` makes A)
    lower: np.ndarray
    upper: np.ndarray
    normal: np.ndarray  # (S, N, 2) the chance rows' normals a_jk (0 for inactive slots)
    margin: np.ndarray  # (S, N) the linearised rows' value at the linearisation point (m)


def cost_matrix(lay: Layout, cfg: MPCConfig) -> sp.csc_matrix:
    """The constant, upper-triangular P (the weights never change between steps)."""
    n = cfg.horizon
    diag = np.zeros(lay.nvar)
    pos_w = np.full(n, 2 * cfg.w_ref)
    pos_w[-1] += 2 * cfg.w_terminal
    diag[lay.iz[1:, 0]] = pos_w
    diag[lay.iz[1:, 1]] = pos_w
    du = np.full(n, 4 * cfg.w_du)
    du[-1] = 2 * cfg.w_du  # the last input has one neighbour
    diag[lay.iu] = (2 * cfg.w_u + du)[:, None]
    diag[lay.islack] = 2 * cfg.w_slack2
    diag += 1e-6  # strictly convex in every variable, so OSQP's solution is unique
    off_r = lay.iu[:-1].ravel()
    off_c = lay.iu[1:].ravel()
    upper = sp.coo_matrix((np.full(len(off_r), -2 * cfg.w_du), (off_r, off_c)), shape=(lay.nvar, lay.nvar))
    return (sp.diags(diag) + upper).tocsc()


def build_problem(
    lay: Layout,
    cfg: MPCConfig,
    lim: Limits,
    *,
    z_now: np.ndarray,
    u_prev: np.ndarray,
    z_bar: np.ndarray,
    u_bar: np.ndarray,
    ref: np.ndarray,
    mu: np.ndarray,
    cov: np.ndarray,
    active: np.ndarray,
    radius_m: float,
    kappa_row: float,
    P: sp.csc_matrix,
) -> Problem:
    """The QP linearised at ``z_bar (N+1, 5)``, ``u_bar (N, 2)``.

    ``ref (N, 2)`` reference positions; ``mu (S, N, 2)``, ``cov (S, N, 2, 2)``, ``active (S,)`` the
    pedestrian slots at the MPC's steps; ``radius_m`` the combined radius, ``kappa_row`` the back-off
    in standard deviations. Numpy and scipy only: testable without OSQP.
    """
    n, m = cfg.horizon, cfg.slots
    fz, a_jac, b_jac = linearised_model(cfg.dt_s, n)(z_bar[:-1].T, u_bar.T)
    fz = np.asarray(fz).T  # (n, 5)
    a_k = np.asarray(a_jac).reshape(NZ, n, NZ).transpose(1, 0, 2)  # (n, 5, 5)
    b_k = np.asarray(b_jac).reshape(NZ, n, NU).transpose(1, 0, 2)  # (n, 5, 2)
    c_k = fz - np.einsum("kij,kj->ki", a_k, z_bar[:-1]) - np.einsum("kij,kj->ki", b_k, u_bar)
    vals = lay.coo_vals.copy()
    vals[lay.a_idx : lay.a_idx + a_k.size] = -a_k.ravel()
    vals[lay.b_idx : lay.b_idx + b_k.size] = -b_k.ravel()
    lo, hi = lay.static_bounds(lim)
    lo[lay.r_init : lay.r_init + NZ] = hi[lay.r_init : lay.r_init + NZ] = z_now
    lo[lay.r_dyn : lay.r_dyn + NZ * n] = hi[lay.r_dyn : lay.r_dyn + NZ * n] = c_k.ravel()
    p_bar = z_bar[1:, :2]
    lo[lay.r_trust : lay.r_trust + 2 * n] = (p_bar - cfg.trust_m).ravel()
    hi[lay.r_trust : lay.r_trust + 2 * n] = (p_bar + cfg.trust_m).ravel()
    # Chance constraints, rows [k, j]: the normal from each slot's mean toward the plan's position.
    d = p_bar[None] - mu  # (m, n, 2)
    dist = np.linalg.norm(d, axis=-1, keepdims=True)
    a = np.where(dist > 1e-6, d / np.maximum(dist, 1e-6), np.array([1.0, 0.0]))
    a = np.where(active[:, None, None], a, 0.0)
    sig = np.sqrt(np.maximum(np.einsum("mki,mkij,mkj->mk", a, cov, a), 0.0))
    b = np.einsum("mki,mki->mk", a, mu) + radius_m + kappa_row * sig
    vals[lay.cx_idx : lay.cx_idx + n * m] = a[..., 0].T.ravel()
    vals[lay.cy_idx : lay.cy_idx + n * m] = a[..., 1].T.ravel()
    lo[lay.r_cc : lay.r_cc + n * m] = np.where(active[None, :], b.T, -INF).ravel()
    q = np.zeros(lay.nvar)
    pos_w = np.full(n, 2 * cfg.w_ref)
    pos_w[-1] += 2 * cfg.w_terminal
    q[lay.iz[1:, 0]] = -pos_w * ref[:, 0]
    q[lay.iz[1:, 1]] = -pos_w * ref[:, 1]
    q[lay.iu[0]] = -2 * cfg.w_du * u_prev
    q[lay.islack] = cfg.w_slack1
    margin = np.einsum("mki,ki->mk", a, p_bar) - b
    return Problem(P, q, vals[lay.order], lo, hi, a, np.where(active[:, None], margin, INF))


def evade_cost(prob: Problem, lay: Layout, cfg: MPCConfig, p_bar: np.ndarray) -> np.ndarray:
    """``q`` of the evasive QP, whose P is the tracking one with ``w_ref = w_evade`` and no terminal
    weight (:func:`cost_matrix`): no pull toward the goal; each planned position ``k`` is pulled to a
    target moved from ``p_bar (N, 2)`` (the linearisation point) along the sum of the constraint
    normals of the rows whose margin there is under ``evade_range_m`` (each weighted from 0 at that
    margin up to 2 at minus it), by up to ``trust_m``. A linear reward for clearance along the
    normals, capped quadratically so OSQP converges as fast as on the tracking QP; the slack penalty
    is kept, so the rows are still met first where they can be.
    """
    wt = np.clip(1.0 - prob.margin / cfg.evade_range_m, 0.0, 2.0)  # (S, N); inactive rows: 0
    push = np.einsum("mk,mki->ki", wt, prob.normal)  # (N, 2)
    size = np.linalg.norm(push, axis=1, keepdims=True)
    target = p_bar + cfg.trust_m * push / np.maximum(size, 1.0)
    q = prob.q.copy()
    q[lay.iz[1:, 0]] = -2 * cfg.w_evade * target[:, 0]
    q[lay.iz[1:, 1]] = -2 * cfg.w_evade * target[:, 1]
    return q


def braking_inputs(z0: np.ndarray, lim: Limits, dt_s: float, n: int) -> np.ndarray:
    """``(N, 2)`` inputs that bring ``v`` and ``w`` of ``z0`` to rest at the acceleration limits."""
    u = np.zeros((n, NU))
    v, w = float(z0[3]), float(z0[4])
    for k in range(n):
        a = -math.copysign(min(lim.a_max, abs(v) / dt_s), v)
        alpha = -math.copysign(min(lim.alpha_max, abs(w) / dt_s), w)
        u[k] = a, alpha
        v, w = v + a * dt_s, w + alpha * dt_s
    return u


def simulate(z0: np.ndarray, u: np.ndarray, dt_s: float) -> np.ndarray:
    """States ``(N+1, 5)`` from ``z0`` under inputs ``u (N, 2)`` (the casadi model, rolled out)."""
    z = np.asarray(rollout_model(dt_s, len(u))(z0, u.T)).T
    return np.vstack([np.asarray(z0, dtype=np.float64)[None], z])


def true_constraint_min(
    path: np.ndarray, mu: np.ndarray, cov: np.ndarray, active: np.ndarray, radius_m: float, kappa_row: float
) -> float:
    """The smallest value of the exact (nonlinear) chance constraint over the active rows;
    negative = violated (:func:`~simcrowd.planners.mpc_model.chance_margin`)."""
    if not active.any():
        return INF
    return float(chance_margin(path, mu[active], cov[active], kappa_row, radius_m).min())


# Which tier gave a plan (``info["tier"]``), in the order they are tried.
TIER_QP, TIER_RELAXED, TIER_PREVIOUS, TIER_EVADE, TIER_LEAST_VIOLATION, TIER_BRAKE = range(6)


@dataclass
class _Candidate:
    """One solved QP: its status, primal solution, duals and largest slack."""

    status: int
    x: np.ndarray
    y: np.ndarray
    slack_m: float
    tier: int
    slack_from_s: float = math.inf  # the first step (s) whose rows need slack above slack_tol_m


@dataclass
class MPC:
    """The chance-constrained MPC behind the Planner interface (see the module docstring).

    ``n_samples``: forecast samples asked of the predictor (0: its deterministic forecast, e.g.
    Social-PEC's mean rollout with accumulated covariance; K: moment-matched Gaussians of K samples).

    Each step solves the QP linearised around the previous plan shifted by one control period (the
    first time, around the measured state rolled out). With the exact penalty, slack means the QP
    has no feasible point (``info["infeasible"] = 1``, ``info["slack_from_s"]`` the time of the first
    row that needs more than ``slack_tol_m``). A plan that needs no slack within ``evade_within_s``
    is used: SOLVED (or INACCURATE: out of iterations but nearly feasible). Otherwise, when the
    rows have a back-off, the same QP with the back-off scaled by ``backoff_relaxed`` is tried, and
    used when it needs no slack within that time (``info["risk_relaxed"] = 1``; the step's risk is
    above delta).
    Otherwise no safe plan exists, and the same goes when the solver fails: the shifted previous
    plan while it still keeps every chance constraint, for up to ``fallback_steps`` failed solves
    in a row (FALLBACK_PREVIOUS, solver failures only); else the evasive QP, which maximises
    clearance (at the relaxed back-off) within the robot's limits (FALLBACK_BRAKE with
    ``info["evade"] = 1``; its plan is the next step's linearisation point, seen from away from the
    pedestrians); else the infeasible plan (the least violation it found, FALLBACK_BRAKE); else
    braking in place (FALLBACK_BRAKE).
    ``info``: ``tier`` (``TIER_*``), ``infeasible`` (1: the QP had no feasible point, so the plan
    uses slack), ``slack_from_s``, ``risk_relaxed``, ``solver_failed`` (1: OSQP gave no usable
    solution), ``evade``,
    ``true_constraint_min_m`` (the exact constraint on the returned path, without slack) and the
    solver's figures.
    """

    robot: DiffDriveParams
    control_dt_s: float
    config: MPCConfig = field(default_factory=MPCConfig)
    name: str = "mpc"
    n_samples: int = 0
    osqp_settings: dict[str, float] = field(
        default_factory=lambda: {"eps_abs": 1e-2, "eps_rel": 1e-2, "max_iter": 400, "polishing": False}
    )

    def __post_init__(self) -> None:
        cfg = self.config
        span = cfg.horizon * cfg.dt_s
        if not (isinstance(self.control_dt_s, int | float) and 0 < self.control_dt_s <= span):
            raise ConfigError(
                f"{self.name}: control_dt_s: expected a period in (0, {span:g}] s (the "
                f"horizon), found {self.control_dt_s!r}"
            )
        if not (isinstance(self.n_samples, int) and self.n_samples >= 0):
            raise ConfigError(f"{self.name}: n_samples: expected 0 or more samples, found {self.n_samples!r}")
        self.lim = Limits.of(self.robot, cfg)
        self.lay = Layout(cfg, self.lim)
        self.P = cost_matrix(self.lay, cfg)
        self.P_evade = cost_matrix(self.lay, replace(cfg, w_ref=cfg.w_evade, w_terminal=0.0))
        self._solver: osqp.OSQP | None = None
        self._evader: osqp.OSQP | None = None
        self.reset(goal=np.zeros(2), rng=np.random.default_rng(0))

    @property
    def uses_forecast(self) -> bool:
        return True

    def reset(self, *, goal: np.ndarray, rng: np.random.Generator) -> None:
        self.goal = np.asarray(goal, dtype=np.float64)
        self._u_plan: np.ndarray | None = None  # the last plan's inputs (N, 2)
        self._z_plan: np.ndarray | None = None  # and states (N + 1, 5)
        self._u_prev = np.zeros(NU)
        self._y: np.ndarray | None = None
        self._failures = 0
        self._solver = None  # fresh solvers: no warm start leaks between episodes
        self._evader = None
        self._evade_y: np.ndarray | None = None

    def _shifted(self) -> np.ndarray:
        """The previous plan's inputs one control period on, the last held (N, 2)."""
        n, cfg = self.config.horizon, self.config
        if self._u_plan is None:
            return np.zeros((n, NU))
        t = cfg.dt_s * np.arange(n) + self.control_dt_s
        idx = np.minimum((t / cfg.dt_s).astype(np.int64), n - 1)  # inputs are piecewise constant
        return self._u_plan[idx]

    def _shifted_states(self, z_now: np.ndarray) -> np.ndarray:
        """The previous plan's states one control period on (linear in time, the last held),
        starting from ``z_now``: ``(N + 1, 5)``."""
        assert self._z_plan is not None
        n, dt = self.config.horizon, self.config.dt_s
        u = np.clip((dt * np.arange(n + 1) + self.control_dt_s) / dt, 0, n)
        lo = np.minimum(u.astype(np.int64), n - 1)
        f = (u - lo)[:, None]
        z = (1 - f) * self._z_plan[lo] + f * self._z_plan[lo + 1]
        # The measured yaw is wrapped to [-pi, pi), the plan's heading is continuous: move the plan
        # to the measured yaw's branch, else the linearisation point jumps by 2 pi between z_0 and
        # z_1 (the linearised x, y rows then carry a 2 pi v sin(theta) error and the QP fails).
        z[:, 2] += 2 * math.pi * round((z_now[2] - z[0, 2]) / (2 * math.pi))
        z[0] = z_now
        return z

    def _solve(
        self, solver: osqp.OSQP | None, prob: Problem, x0: np.ndarray, y0: np.ndarray | None, settings: dict
    ) -> tuple[osqp.OSQP, int, np.ndarray | None, np.ndarray | None, int]:
        """One OSQP solve of ``prob`` (set up on first use, else only its values updated)."""
        if solver is None:
            solver = osqp.OSQP()
            solver.setup(
                P=prob.P, q=prob.q, A=self.lay.to_csc(prob.A_data), l=prob.lower, u=prob.upper,
                verbose=False, warm_starting=True, **settings,
            )  # fmt: skip
        else:
            dyn = self.lay.dyn_csc
            solver.update(q=prob.q, l=prob.lower, u=prob.upper, Ax=prob.A_data[dyn], Ax_idx=dyn)
        solver.warm_start(x=x0, y=np.zeros(self.lay.nrow) if y0 is None else y0)
        res = solver.solve(raise_error=False)
        status = res.info.status_val
        # Out of iterations but nearly primal feasible: a usable, inaccurate plan (this bounds the
        # worst-case solve time; the true constraint is checked on the plan either way).
        if status == _MAX_ITER and res.info.prim_res <= ACCEPT_PRIMAL_RESIDUAL:
            status = _SOLVED[1]
        ok = status in _SOLVED and res.x is not None and np.isfinite(res.x).all()
        return solver, status, (res.x if ok else None), (res.y if ok else None), res.info.iter

    def _candidate(self, z_bar: np.ndarray, u_bar: np.ndarray, data: dict, info: dict) -> _Candidate | None:
        """The tracking QP linearised at ``z_bar``, ``u_bar`` (``sqp_iterations`` times), warm
        started from them and the previous step's duals; None when OSQP fails."""
        cfg, lay = self.config, self.lay
        out, y0 = None, self._y
        for _ in range(cfg.sqp_iterations):
            prob = build_problem(lay, cfg, self.lim, z_bar=z_bar, u_bar=u_bar, P=self.P, **data)
            x0 = np.concatenate([z_bar.ravel(), u_bar.ravel(), np.zeros(lay.m * lay.n)])
            self._solver, status, x, y, it = self._solve(self._solver, prob, x0, y0, self.osqp_settings)
            info["iterations"] += it
            info["osqp_status"] = float(status)
            if x is None or y is None:
                return None
            out = self._as_candidate(status, x, y, TIER_QP)
            z_bar, u_bar, y0 = x[lay.iz], x[lay.iu], y
        return out

    def _evade(self, z_now: np.ndarray, data: dict, info: dict) -> _Candidate | None:
        """The evasive QP (:func:`evade_cost`), linearised around the braking rollout: the
        half-planes as seen from where the robot would stop, so they push it away from the
        pedestrians coming at it, not along a pass that has closed."""
        cfg, lay = self.config, self.lay
        u_bar = braking_inputs(z_now, self.lim, cfg.dt_s, cfg.horizon)
        z_bar = simulate(z_now, u_bar, cfg.dt_s)
        prob = build_problem(lay, cfg, self.lim, z_bar=z_bar, u_bar=u_bar, P=self.P_evade, **data)
        prob.q = evade_cost(prob, lay, cfg, z_bar[1:, :2])
        x0 = np.concatenate([z_bar.ravel(), u_bar.ravel(), np.zeros(lay.m * lay.n)])
        # Evasion comes in runs of steps: its last duals start the next one.
        self._evader, status, x, y, it = self._solve(
            self._evader, prob, x0, self._evade_y, self.osqp_settings
        )
        info["iterations"] += it
        self._evade_y = y
        if x is None or y is None:
            return None
        return self._as_candidate(status, x, y, TIER_EVADE)

    def _as_candidate(self, status: int, x: np.ndarray, y: np.ndarray, tier: int) -> _Candidate:
        slack = x[self.lay.islack]  # (N, S)
        late = np.flatnonzero((slack > self.config.slack_tol_m).any(axis=1))
        first = (late[0] + 1) * self.config.dt_s if len(late) else math.inf
        # Slack within the solver's accuracy (eps_abs = slack_tol_m) is its rounding, not slack used.
        used = float(slack.max(initial=0.0)) if len(late) else 0.0
        return _Candidate(status, x, y, used, tier, float(first))

    def plan(self, observation: Observation, forecast: Forecast | None) -> PlanResult:
        t0 = time.perf_counter()
        cfg, lim = self.config, self.lim
        pose, twist = observation.pose, observation.twist
        z_now = np.array([pose[0], pose[1], pose[2], np.clip(twist[0], lim.v_min, lim.v_max),
                          np.clip(twist[1], -lim.w_max, lim.w_max)])  # fmt: skip
        robot_xy = z_now[:2]
        if forecast is not None and observation.history.n_peds:
            now = observation.history.positions[:, -1]
            if cfg.modes > 1 and forecast.samples is not None:  # a mixture: one row per mode
                mean_k, cov_k, weight = forecast.modes(cfg.modes)
                mu, cov, active = obstacles(now, mean_k, cov_k, forecast.dt_s, robot_xy, cfg, weight)
            else:
                mu, cov, active = obstacles(now, forecast.mean, forecast.cov, forecast.dt_s, robot_xy, cfg)
        else:
            mu, cov, active = obstacles(np.zeros((0, 2)), np.zeros((0, 1, 2)), np.zeros((0, 1, 2, 2)), 1.0,
                                        robot_xy, cfg)  # fmt: skip
        radius = observation.robot_radius_m + observation.ped_radius_m + cfg.margin_m
        kap = row_kappa(cfg, int(active.sum()))
        data = {
            "z_now": z_now, "u_prev": self._u_prev, "ref": reference(robot_xy, self.goal, cfg, lim.v_max),
            "mu": mu, "cov": cov, "active": active, "radius_m": radius, "kappa_row": kap,
        }  # fmt: skip
        info = {
            "cc_delta": cfg.delta,
            "cc_radius_m": radius,
            "path_dt_s": cfg.dt_s,
            "cc_slots": float(cfg.max_peds),
            "modes": float(cfg.modes),
            "iterations": 0.0,
            "osqp_status": 0.0,
            "n_peds": float(active.sum()),
            "infeasible": 0.0,
            "slack_from_s": math.inf,
            "risk_relaxed": 0.0,
            "solver_failed": 0.0,
            "evade": 0.0,
        }

        def margin(path: np.ndarray) -> float:
            return true_constraint_min(path, mu, cov, active, radius, kap)

        # Around the previous plan one control period on, from the measured state; the first time
        # (or after braking), around the measured state rolled out.
        u_bar = self._shifted()
        z_bar = simulate(z_now, u_bar, cfg.dt_s) if self._z_plan is None else self._shifted_states(z_now)
        found = self._candidate(z_bar, u_bar, data, info)
        if found is not None:
            info["infeasible"] = float(found.slack_m > cfg.slack_tol_m)
            info["slack_from_s"] = found.slack_from_s
        if found is not None and found.slack_from_s > cfg.evade_within_s:
            # Feasible, or rows only beyond evade_within_s need slack (say, a growing covariance's
            # back-off far ahead): the plan is used and re-planned before then.
            self._failures = 0
            return self._accept(found, t0, info, margin)
        if cfg.backoff_relaxed < 1 and kap > 0 and (cov[active] > 0).any():
            # The risk cannot be met: keep the forecast means clear by a smaller back-off, as the
            # same QP with other bounds. The step's risk is then more than delta, and it says so.
            relaxed_data = {**data, "kappa_row": cfg.backoff_relaxed * kap}
            relaxed = self._candidate(z_bar, u_bar, relaxed_data, info)
            if relaxed is not None and relaxed.slack_from_s > cfg.evade_within_s:
                info["risk_relaxed"] = 1.0
                self._failures = 0
                return self._accept(replace(relaxed, tier=TIER_RELAXED), t0, info, margin)
            data = relaxed_data  # evading keeps the bodies apart, not the full back-off
            found = relaxed if relaxed is not None else found
        # No safe plan: the QP needs slack within evade_within_s, or the solver failed.
        info["solver_failed"] = float(found is None)
        self._failures += 1
        if found is None and self._u_plan is not None and self._failures <= cfg.fallback_steps:
            u = self._shifted()
            z = simulate(z_now, u, cfg.dt_s)
            if margin(z[1:, :2]) >= -cfg.slack_tol_m:  # still safe against the new forecast
                self._u_plan, self._u_prev, self._z_plan, self._y = u, u[0].copy(), z, None
                info["tier"] = float(TIER_PREVIOUS)
                info["true_constraint_min_m"] = margin(z[1:, :2])
                return PlanResult(PlanStatus.FALLBACK_PREVIOUS, self._command(z, u), z[1:, :2],
                                  time.perf_counter() - t0, 0.0, info)  # fmt: skip
        evade = self._evade(z_now, data, info)
        if evade is not None:
            info["evade"] = 1.0
            res = self._accept(evade, t0, info, margin, PlanStatus.FALLBACK_BRAKE)
            if found is not None:  # its duals (slack rows priced at w_slack1) start the next solve
                self._y = found.y
            return res
        if found is not None:
            least = replace(found, tier=TIER_LEAST_VIOLATION)
            return self._accept(least, t0, info, margin, PlanStatus.FALLBACK_BRAKE)
        return self._brake(z_now, t0, info)

    def _command(self, z: np.ndarray, u: np.ndarray) -> np.ndarray:
        """The plan's speeds after one control period, within the wheel and turn limits."""
        dt = self.control_dt_s
        lim = self.lim  # OSQP's tolerance may put the plan a little past its bounds
        v = min(max(z[0, 3] + u[0, 0] * dt, lim.v_min), lim.v_max)
        v, w = clip_command(self.robot, v, min(max(z[0, 4] + u[0, 1] * dt, -lim.w_max), lim.w_max))
        return np.array([v, w])

    def _accept(
        self, c: _Candidate, t0: float, info: dict, margin: Any, status: PlanStatus | None = None
    ) -> PlanResult:
        lay = self.lay
        z, u = c.x[lay.iz], c.x[lay.iu]
        self._u_plan, self._u_prev, self._z_plan = u.copy(), u[0].copy(), z.copy()
        tracking = c.tier in (TIER_QP, TIER_RELAXED)
        self._y = c.y if tracking else None  # the tracking solver's duals, for its warm start
        info["tier"] = float(c.tier)
        info["true_constraint_min_m"] = margin(z[1:, :2])
        if status is None:
            status = PlanStatus.SOLVED if c.status == _SOLVED[0] else PlanStatus.INACCURATE
        path, elapsed = z[1:, :2].copy(), time.perf_counter() - t0
        return PlanResult(status, self._command(z, u), path, elapsed, c.slack_m, info)

    def _brake(self, z_now: np.ndarray, t0: float, info: dict[str, float]) -> PlanResult:
        """The last resort when no QP solved: brake at full deceleration."""
        self._u_plan = self._z_plan = None
        self._y = None
        info["tier"] = float(TIER_BRAKE)
        v = math.copysign(max(abs(z_now[3]) - self.lim.a_max * self.control_dt_s, 0.0), z_now[3])
        cmd = np.array([v, 0.0])
        path = np.repeat(z_now[None, :2], self.config.horizon, axis=0)
        return PlanResult(PlanStatus.FALLBACK_BRAKE, cmd, path, time.perf_counter() - t0, 0.0, info)


MPC_OPTIONS = (*(f.name for f in fields(MPCConfig)), "n_samples", "name")


def make_mpc(
    robot: DiffDriveParams, control_dt_s: float, *, mean_only: bool = False, **options: object
) -> MPC:
    """An MPC with ``MPCConfig`` fields and ``n_samples`` / ``name`` given as plain options."""
    cfg_kw = {k: v for k, v in options.items() if k in {f.name for f in fields(MPCConfig)}}
    if mean_only:
        cfg_kw["delta"] = 0.0
    rest = {k: v for k, v in options.items() if k not in cfg_kw}
    rest.setdefault("name", "mpc-mean" if mean_only else "mpc")
    return MPC(robot=robot, control_dt_s=control_dt_s, config=MPCConfig(**cfg_kw), **rest)  # type: ignore[arg-type]
