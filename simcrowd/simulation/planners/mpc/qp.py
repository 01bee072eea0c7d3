"""Chance-constrained MPC by real-time iteration: one QP per control step, solved by OSQP.

The problem is built once with a fixed sparsity pattern (a fixed number of pedestrian slots);
each step only its values change: the dynamics linearised by casadi around the previous plan
shifted by one control period and re-simulated from the measured state, the linearised Gaussian
chance constraints of Zhu & Alonso-Mora (RA-L 2019), the reference and the bounds. OSQP is warm
started from the shifted primal and the previous dual solution. The slack penalty is exact, so
slack means the QP has no feasible point; then a relaxed back-off, and when no safe plan exists an
evasive QP with the same rows maximises clearance (``core.evade_targets``), its slack
weighted by how soon each row comes (``core.evade_slack_scale``). With ``qp_solver = "hpipm"``
the same QP, from the same linearisation (``model.linearise``), goes to HPIPM instead
(``hpipm.py``).

Static obstacles are rows of the same QP: per step a fixed number of half-planes, each at the
closest point of one of the pieces nearest the linearisation point (``model.obstacle_rows``),
with a slack each under the same exact penalty; unused rows are free.

Variables, in this order: states ``z_k = (x, y, theta, v, w)`` for k = 0..N, inputs ``u_k = (a,
alpha)`` for k = 0..N-1, slacks ``s_jk`` for slot j (the pedestrians' S, then the obstacles' O)
and k = 1..N. ``build_problem`` makes the QP
data as numpy and scipy arrays (testable without OSQP); ``MPC.plan`` solves it.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields, replace

import numpy as np
import osqp
import scipy.sparse as sp

from simcrowd.core.errors import ConfigError
from simcrowd.core.obstacles import EMPTY, ObstacleMap
from simcrowd.core.options import Option, check_options, declared
from simcrowd.simulation.planners.mpc.core import (
    ACCEPT_PRIMAL_RESIDUAL,
    ChanceMPC,
    Guess,
    Solution,
    Step,
    evade_slack_scale,
)
from simcrowd.simulation.planners.mpc.hpipm import HpipmBackend
from simcrowd.simulation.planners.mpc.model import (
    NU,
    NZ,
    Evaluator,
    Limits,
    MPCConfig,
    linearise,
    linearised_model,
    position_weights,
)
from simcrowd.simulation.robots.diff_drive import DiffDriveParams

INF = np.inf
_SOLVED = (osqp.SolverStatus.OSQP_SOLVED.value, osqp.SolverStatus.OSQP_SOLVED_INACCURATE.value)
_MAX_ITER = osqp.SolverStatus.OSQP_MAX_ITER_REACHED.value


class Layout:
    """Where each variable and constraint row lives, and the fixed sparsity of P and A.

    A's entries are kept in a fixed COO order; ``to_csc`` maps that order to CSC data (explicit
    zeros kept), so a step only writes new values and hands OSQP the same pattern. With ``walls``,
    ``cfg.obstacle_slots`` obstacle rows per step (and their slacks); without, none.
    """

    def __init__(self, cfg: MPCConfig, lim: Limits, walls: bool = False) -> None:
        n, m, mo = cfg.horizon, cfg.slots, (cfg.obstacle_slots if walls else 0)
        self.n, self.m, self.mo = n, m, mo
        self.n_slack = (m + mo) * n
        self.iz = np.arange(NZ * (n + 1)).reshape(n + 1, NZ)
        self.iu = NZ * (n + 1) + np.arange(NU * n).reshape(n, NU)
        self.islack = NZ * (n + 1) + NU * n + np.arange(self.n_slack).reshape(n, m + mo)  # [k - 1, j]
        self.nvar = NZ * (n + 1) + NU * n + self.n_slack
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
        add(cr, self.islack[:, :m], np.ones((n, m)))
        r += m * n
        # Obstacle half-planes: n_x x_k + n_y y_k + s_ok >= b_ok.
        self.r_ob = r
        orow = r + mo * np.arange(n)[:, None] + np.arange(mo)[None]  # (n, mo)
        self.ox_idx = add(orow, np.broadcast_to(self.iz[1:, 0:1], (n, mo)), np.zeros((n, mo)))
        self.oy_idx = add(orow, np.broadcast_to(self.iz[1:, 1:2], (n, mo)), np.zeros((n, mo)))
        add(orow, self.islack[:, m:], np.ones((n, mo)))
        r += mo * n
        self.r_slack = r
        add(r + np.arange(self.n_slack), self.islack, np.ones(self.n_slack))
        r += self.n_slack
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
        dyn[self.ox_idx : self.ox_idx + 2 * n * mo] = True  # ox then oy, adjacent
        self.dyn_csc = np.flatnonzero(dyn[self.order]).astype(np.int64)
        counts = np.bincount(self.cols, minlength=self.nvar)
        self.indptr = np.concatenate([[0], np.cumsum(counts)])
        # The dynamics linearised over the horizon, casadi's function on preallocated buffers.
        self.linearise = Evaluator(linearised_model(cfg.dt_s, n))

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
            lo[self.r_slack : self.r_slack + self.n_slack] = 0.0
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
    obstacle_normal: np.ndarray  # (N, O, 2) the obstacle rows' normals (0 for unused rows)
    obstacle_offset: np.ndarray  # (N, O) their right-hand sides (-inf for unused rows)


def cost_matrix(lay: Layout, cfg: MPCConfig, slack_scale: np.ndarray | None = None) -> sp.csc_matrix:
    """The constant, upper-triangular P (the weights never change between steps); ``slack_scale
    (N,)`` scales each step's slack weight (the evasive problem's, ``evade_slack_scale``)."""
    n = cfg.horizon
    diag = np.zeros(lay.nvar)
    pos_w = position_weights(n, cfg.w_ref, cfg.w_terminal)
    diag[lay.iz[1:, 0]] = pos_w
    diag[lay.iz[1:, 1]] = pos_w
    du = np.full(n, 4 * cfg.w_du)
    du[-1] = 2 * cfg.w_du  # the last input has one neighbour
    diag[lay.iu] = (2 * cfg.w_u + du)[:, None]
    diag[lay.islack] = 2 * cfg.w_slack2 * (1.0 if slack_scale is None else slack_scale[:, None])
    diag[lay.islack[:, lay.m :]] = 2 * cfg.w_slack2 * cfg.w_obstacle_slack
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
    obstacles: ObstacleMap = EMPTY,
    obstacle_radius_m: float = 0.0,
) -> Problem:
    """The QP linearised at ``z_bar (N+1, 5)``, ``u_bar (N, 2)``.

    ``ref (N, 2)`` reference positions; ``mu (S, N, 2)``, ``cov (S, N, 2, 2)``, ``active (S,)`` the
    pedestrian slots at the MPC's steps; ``radius_m`` the combined radius, ``kappa_row`` the back-off
    in standard deviations; ``obstacles`` kept ``obstacle_radius_m`` clear through half-planes at
    their pieces nearest ``z_bar``'s positions. Numpy and scipy only: testable without OSQP.
    """
    n, m, mo = cfg.horizon, cfg.slots, lay.mo
    lin = linearise(
        lay.linearise, cfg, z_now=z_now, z_bar=z_bar, u_bar=u_bar, mu=mu, cov=cov, active=active,
        radius_m=radius_m, kappa_row=kappa_row, obstacle_slots=mo, obstacles=obstacles,
        obstacle_radius_m=obstacle_radius_m,
    )  # fmt: skip
    vals = lay.coo_vals.copy()
    vals[lay.a_idx : lay.a_idx + lin.a_k.size] = -lin.a_k.ravel()
    vals[lay.b_idx : lay.b_idx + lin.b_k.size] = -lin.b_k.ravel()
    lo, hi = lay.static_bounds(lim)
    lo[lay.r_init : lay.r_init + NZ] = hi[lay.r_init : lay.r_init + NZ] = z_now
    lo[lay.r_dyn : lay.r_dyn + NZ * n] = hi[lay.r_dyn : lay.r_dyn + NZ * n] = lin.c_k.ravel()
    lo[lay.r_trust : lay.r_trust + 2 * n] = (lin.p_bar - cfg.trust_m).ravel()
    hi[lay.r_trust : lay.r_trust + 2 * n] = (lin.p_bar + cfg.trust_m).ravel()
    vals[lay.cx_idx : lay.cx_idx + n * m] = lin.normal[..., 0].T.ravel()
    vals[lay.cy_idx : lay.cy_idx + n * m] = lin.normal[..., 1].T.ravel()
    lo[lay.r_cc : lay.r_cc + n * m] = lin.offset.T.ravel()
    vals[lay.ox_idx : lay.ox_idx + n * mo] = lin.obstacle_normal[..., 0].ravel()
    vals[lay.oy_idx : lay.oy_idx + n * mo] = lin.obstacle_normal[..., 1].ravel()
    lo[lay.r_ob : lay.r_ob + n * mo] = lin.obstacle_offset.ravel()
    q = np.zeros(lay.nvar)
    pos_w = position_weights(n, cfg.w_ref, cfg.w_terminal)
    q[lay.iz[1:, 0]] = -pos_w * ref[:, 0]
    q[lay.iz[1:, 1]] = -pos_w * ref[:, 1]
    q[lay.iu[0]] = -2 * cfg.w_du * u_prev
    q[lay.islack] = cfg.w_slack1
    q[lay.islack[:, m:]] = cfg.w_slack1 * cfg.w_obstacle_slack
    return Problem(
        P, q, vals[lay.order], lo, hi, lin.normal, lin.margin, lin.obstacle_normal, lin.obstacle_offset
    )


class _Solver:
    """One OSQP problem, set up once and then only its values updated. Through the compiled
    solver of the installed osqp where it has one (``OSQP._solver``, private: its presence and its
    floats are checked in tests/test_private_apis.py): osqp's Python wrapper adds per-solve work
    this loop does not need (the bounds clipped through a module lookup, every info field copied,
    the infeasibility certificates copied), a noticeable share of the step's budget
    (``bench/mpc_speed.py`` measures it); the same calls, the same floats."""

    def __init__(self, P: sp.csc_matrix, q: np.ndarray, A: sp.csc_matrix, lower: np.ndarray,
                 upper: np.ndarray, settings: dict[str, float]) -> None:  # fmt: skip
        self.osqp = osqp.OSQP()
        self.osqp.setup(P=P, q=q, A=A, l=lower, u=upper, verbose=False, warm_starting=True, **settings)
        ext = getattr(self.osqp, "_solver", None)
        names = ("update_data_vec", "update_data_mat", "warm_start", "solve", "info", "solution")
        self.ext = ext if ext is not None and all(hasattr(ext, n) for n in names) else None
        self.infty = float(osqp.constant("OSQP_INFTY"))

    def update(
        self, q: np.ndarray, lower: np.ndarray, upper: np.ndarray, ax: np.ndarray, ax_idx: np.ndarray
    ) -> None:
        """New ``q``, bounds and A's values at ``ax_idx`` (that refactors)."""
        if self.ext is None:
            self.osqp.update(q=q, l=lower, u=upper, Ax=ax, Ax_idx=ax_idx)
            return
        # As osqp's wrapper does: bounds beyond OSQP_INFTY are infinite.
        self.ext.update_data_vec(q, np.maximum(lower, -self.infty), np.minimum(upper, self.infty))
        self.ext.update_data_mat(None, None, ax, ax_idx)

    def solve(self, x0: np.ndarray, y0: np.ndarray) -> tuple[int, np.ndarray, np.ndarray, float, int]:
        """``(status value, x, y, primal residual, iterations)`` from the warm start ``x0``, ``y0``."""
        if self.ext is None:
            self.osqp.warm_start(x=x0, y=y0)
            res = self.osqp.solve(raise_error=False)
            info = res.info
            return info.status_val, res.x, res.y, info.prim_res, info.iter
        self.ext.warm_start(x0, y0)
        self.ext.solve()
        info, sol = self.ext.info, self.ext.solution
        return info.status_val, sol.x, sol.y, info.prim_res, info.iter


class OsqpBackend:
    """The solve as one QP (real-time iteration): the problem linearised at the guess
    (``sqp_iterations`` times), OSQP warm started from the guess and, for the previous plan
    shifted, from that plan's duals. Tracking and evading keep a solver each (their P differ).

    A scene without obstacles is solved without obstacle rows (``lay``), one with obstacles on a
    second layout with ``obstacle_slots`` rows per step (``lay_walls``, built on first use): open
    floor pays nothing for the walls."""

    _solver_class: type[_Solver] = _Solver  # the tests swap in osqp's wrapper path

    def __init__(self, cfg: MPCConfig, lim: Limits, settings: dict[str, float]) -> None:
        self.cfg, self.lim, self.settings = cfg, lim, settings
        self.evade_slack = evade_slack_scale(cfg)
        self._layouts: dict[bool, tuple[Layout, dict[bool, sp.csc_matrix]]] = {}
        self.lay = self.layout(False)[0]
        self.P = self.layout(False)[1]
        self.reset()

    def layout(self, walls: bool) -> tuple[Layout, dict[bool, sp.csc_matrix]]:
        """The QP's layout with obstacle rows (``walls``) or without, and its P for tracking and
        for evading."""
        if walls not in self._layouts:
            cfg = self.cfg
            lay = Layout(cfg, self.lim, walls)
            evade_cfg = replace(cfg, w_ref=cfg.w_evade, w_terminal=0.0)
            self._layouts[walls] = (
                lay,
                {False: cost_matrix(lay, cfg), True: cost_matrix(lay, evade_cfg, self.evade_slack)},
            )
        return self._layouts[walls]

    @property
    def lay_walls(self) -> Layout:
        return self.layout(True)[0]

    def reset(self) -> None:
        # Fresh solvers: no warm start leaks between episodes.
        self._solver: dict[tuple[bool, bool], _Solver] = {}
        self._y: dict[bool, np.ndarray | None] = {False: None, True: None}

    def taken(self, solution: Solution | None) -> None:
        if solution is None:
            self._y[False] = None
        else:
            self._y[solution.evade] = solution.duals

    def _qp(
        self, lay: Layout, prob: Problem, x0: np.ndarray, y0: np.ndarray | None, evade: bool
    ) -> tuple[int, np.ndarray | None, np.ndarray | None, int]:
        """One OSQP solve of ``prob`` on ``lay`` (set up on first use, else only its values updated)."""
        key = (evade, lay.mo > 0)
        solver = self._solver.get(key)
        if solver is None:
            settings = {**self.settings, "check_dualgap": self.cfg.qp_dualgap}
            solver = self._solver[key] = self._solver_class(
                prob.P, prob.q, lay.to_csc(prob.A_data), prob.lower, prob.upper, settings
            )
        else:
            dyn = lay.dyn_csc
            solver.update(prob.q, prob.lower, prob.upper, prob.A_data[dyn], dyn)
        if y0 is None or len(y0) != lay.nrow:  # no duals, or a previous plan's of the other layout
            y0 = np.zeros(lay.nrow)
        status, x, y, prim_res, iters = solver.solve(x0, y0)
        # Out of iterations but nearly primal feasible: a usable, inaccurate plan (this bounds the
        # worst-case solve time; the core checks the exact constraint on the plan either way).
        if status == _MAX_ITER and prim_res <= ACCEPT_PRIMAL_RESIDUAL:
            status = _SOLVED[1]
        ok = status in _SOLVED and x is not None and np.isfinite(x).all()
        return status, (x if ok else None), (y if ok else None), iters

    def solve(self, step: Step, guess: Guess, *, evade: bool = False) -> Solution | None:
        lay, P = self.layout(bool(step.obstacles) and self.cfg.obstacle_slots > 0)
        cfg = self.cfg
        z_bar, u_bar = guess.z, guess.u
        y0 = self._y[evade] if (guess.warm or evade) else None
        out, iters = None, 0
        for _ in range(cfg.sqp_iterations):
            prob = build_problem(
                lay, cfg, self.lim, z_now=step.z_now, u_prev=step.u_prev, z_bar=z_bar, u_bar=u_bar,
                ref=step.ref, mu=step.mu, cov=step.cov, active=step.active, radius_m=step.radius_m,
                kappa_row=step.kappa_row, P=P[evade], obstacles=step.obstacles,
                obstacle_radius_m=step.obstacle_radius_m,
            )  # fmt: skip
            if evade:  # pulled toward the targets; the terminal weight is 0 in this P
                prob.q[lay.iz[1:, 0]] = -2 * cfg.w_evade * step.ref[:, 0]
                prob.q[lay.iz[1:, 1]] = -2 * cfg.w_evade * step.ref[:, 1]
                prob.q[lay.islack[:, : lay.m]] = cfg.w_slack1 * self.evade_slack[:, None]  # the soonest lead
            x0 = np.concatenate([z_bar.ravel(), u_bar.ravel(), np.zeros(lay.n_slack)])
            status, x, y, it = self._qp(lay, prob, x0, y0, evade)
            iters += it
            if x is None or y is None:
                return None
            z_bar, u_bar, y0 = x[lay.iz], x[lay.iu], y
            out = Solution(z_bar, u_bar, x[lay.islack], status == _SOLVED[0], iters, y, evade)
        return out


@dataclass
class MPC(ChanceMPC):
    """The chance-constrained MPC by real-time iteration (the module docstring; the planning
    logic is :class:`~simcrowd.simulation.planners.mpc.core.ChanceMPC`'s)."""

    osqp_settings: dict[str, float] = field(
        default_factory=lambda: {"eps_abs": 1e-2, "eps_rel": 1e-2, "max_iter": 400, "polishing": False}
    )
    backend: OsqpBackend | HpipmBackend = field(init=False, repr=False)

    def make_backend(self) -> OsqpBackend | HpipmBackend:
        if self.config.qp_solver == "hpipm":
            return HpipmBackend(self.config, self.lim)
        return OsqpBackend(self.config, self.lim, self.osqp_settings)


# make_mpc's options: MPCConfig's fields (declared there, one line each) and the planner's own.
MPC_OPTIONS: dict[str, Option] = {
    **declared(MPCConfig),
    "n_samples": Option(int, lo=0, hi=1000, unit="forecast samples"),
    "name": Option(str),
}


def make_mpc(
    robot: DiffDriveParams, control_dt_s: float, *, mean_only: bool = False, **options: object
) -> MPC:
    """An MPC with ``MPCConfig`` fields and ``n_samples`` / ``name`` given as plain options, each
    checked against ``MPC_OPTIONS`` first (one line naming the option, the value and what it takes)."""
    label = "mpc-mean" if mean_only else "mpc"
    check_options(MPC_OPTIONS, options, owner=label)
    if mean_only and options.get("delta", 0.0) != 0.0:
        raise ConfigError(f"{label}: delta: expected 0 (the mean-only MPC; planner 'mpc' takes a risk), "
                          f"found {options['delta']!r}")  # fmt: skip
    cfg_kw = {k: v for k, v in options.items() if k in {f.name for f in fields(MPCConfig)}}
    if mean_only:
        cfg_kw["delta"] = 0.0
    rest = {k: v for k, v in options.items() if k not in cfg_kw}
    rest.setdefault("name", label)
    return MPC(robot=robot, control_dt_s=control_dt_s, config=MPCConfig(**cfg_kw), **rest)  # type: ignore[arg-type]
