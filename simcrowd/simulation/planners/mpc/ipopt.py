"""The reference chance-constrained MPC: the whole nonlinear program solved by IPOPT each step.

Same problem as the real-time-iteration MPC (``planners/mpc/qp.py``), without its linearisations:
decision variables ``Z (5, N + 1)`` states ``(x, y, theta, v, w)``, ``U (2, N)`` inputs ``(a,
alpha)`` and ``S (M, N)`` slacks (M = ``cfg.max_peds`` slots), the RK4 model of
:func:`~simcrowd.simulation.planners.mpc.model.discrete_model` as equality constraints and, for every active
slot j and step k = 1..N, the exact distance form of the chance constraint

    ||p_k - mu_jk|| - r - kappa * sqrt(a^T Sigma_jk a) + s_jk >= 0,   a = (p_k - mu_jk) / ||p_k - mu_jk||

with the same back-off kappa = Phi^-1(1 - delta) as the linearised rows (``row_kappa``). The
probability that the pedestrian is within ``r`` of ``p_k`` is then at most delta: the disc lies
in the half-plane ``a^T (x - mu) >= ||p - mu|| - r``. The NLP is built once per (config, robot
limits) and reused with new parameters; each step warm-starts from the previous solution shifted
by one control period. It is the slow, trusted answer to compare the RTI planner against.

Static obstacles are the RTI planner's rows exactly: per step, ``obstacle_slots`` half-planes
``n . p_k + s_ok >= b_ok`` at the closest points of the pieces nearest the guess's positions
(``model.obstacle_rows``), with slacks under the same penalty. They are linear already, and a
distance to a rectangle is not smooth at its corners, so the NLP takes them as they are (a scene
without obstacles is solved by an NLP without their rows).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from functools import lru_cache
from typing import Any

import casadi as ca
import numpy as np

from simcrowd.core.timebase import interp_uniform
from simcrowd.core.types import PlanStatus
from simcrowd.simulation.planners.mpc.core import ChanceMPC, Guess, Solution, Step, evade_slack_scale
from simcrowd.simulation.planners.mpc.model import NU, NZ, Limits, MPCConfig, discrete_model, obstacle_rows
from simcrowd.simulation.planners.mpc.model import chance_margin as _chance_margin

_EPS = 1e-9  # keeps the norms smooth at zero (the problem statement's regulariser)
_SUCCESS = {"Solve_Succeeded": PlanStatus.SOLVED, "Solved_To_Acceptable_Level": PlanStatus.INACCURATE}


IPOPT_OPTIONS: dict[str, Any] = {
    "print_time": False,
    "ipopt.print_level": 0,
    "ipopt.sb": "yes",
    "ipopt.tol": 1e-4,
    "ipopt.acceptable_tol": 1e-3,
    "ipopt.acceptable_iter": 5,
    "ipopt.max_iter": 100,
    "ipopt.linear_solver": "mumps",
}
# From the shifted previous solution, primal and multipliers: a small barrier parameter and small
# bound pushes, so IPOPT does not throw the start back into the interior (half the iterations).
IPOPT_WARM_OPTIONS: dict[str, Any] = {
    "ipopt.warm_start_init_point": "yes",
    "ipopt.warm_start_bound_push": 1e-6,
    "ipopt.warm_start_mult_bound_push": 1e-6,
    "ipopt.mu_init": 1e-3,
}


@dataclass(frozen=True)
class _NLP:
    """The built problem: the same NLP with IPOPT set for a cold and for a warm start."""

    cold: ca.Function
    warm: ca.Function
    n_x: int
    n_g: int
    n_p: int
    horizon: int
    slots: int
    obstacle_slots: int


@lru_cache(maxsize=16)
def _build(cfg: MPCConfig, lim: Limits) -> _NLP:
    """The NLP as a casadi ``nlpsol``, built once per (config, limits).

    x = ``[vec Z (5 (N+1)), vec U (2 N), vec S ((M + O) N)]`` (column-major: step by step; the
    pedestrians' M slacks, then the O = ``cfg.obstacle_slots`` obstacle rows');
    g = ``[z_0 - z0 (5), dynamics (5 N), wheel speeds (2 N), chance rows (M N, step-major),
    obstacle rows (O N, step-major)]``;
    p = ``[z0 (5), u_prev (2), reference (2 N), mu (2 M N), cov xx/xy/yy (3 M N), kappa, r, w_ref,
    w_terminal, slack scale (N), obstacle normals (2 O N), obstacle offsets (O N)]``.
    Inactive slots keep their rows, with ``lbg = -inf`` and the slack fixed at 0 by its bounds, so
    the structure never changes.
    """
    n, m, mo = cfg.horizon, cfg.slots, cfg.obstacle_slots
    f = discrete_model(cfg.dt_s)
    z = ca.SX.sym("Z", NZ, n + 1)
    u = ca.SX.sym("U", NU, n)
    s = ca.SX.sym("S", m + mo, n)
    ob_n, ob_b = ca.SX.sym("ob_n", 2, mo * n), ca.SX.sym("ob_b", mo * n)
    z0, u_prev = ca.SX.sym("z0", NZ), ca.SX.sym("u_prev", NU)
    ref = ca.SX.sym("ref", 2, n)
    mu = ca.SX.sym("mu", 2, m * n)
    cov = ca.SX.sym("cov", 3, m * n)
    kap, r = ca.SX.sym("kappa"), ca.SX.sym("r")
    w_ref, w_terminal = ca.SX.sym("w_ref"), ca.SX.sym("w_terminal")  # parameters: evading re-weights
    slack_scale = ca.SX.sym("slack_scale", n)  # and scales each step's slack (evade_slack_scale)

    cost = ca.SX(0)
    for k in range(1, n + 1):
        e = z[0:2, k] - ref[:, k - 1]
        cost += w_ref * ca.sumsqr(e)
    cost += w_terminal * ca.sumsqr(z[0:2, n] - ref[:, n - 1])
    for k in range(n):
        du = u[:, k] - (u_prev if k == 0 else u[:, k - 1])
        cost += cfg.w_u * ca.sumsqr(u[:, k]) + cfg.w_du * ca.sumsqr(du)
    for k in range(n):
        sp, so = s[:m, k], s[m:, k]  # the pedestrians' slacks fade when evading, the walls' do not
        cost += slack_scale[k] * (cfg.w_slack1 * ca.sum1(sp) + cfg.w_slack2 * ca.sumsqr(sp))
        if mo:
            cost += cfg.w_obstacle_slack * (cfg.w_slack1 * ca.sum1(so) + cfg.w_slack2 * ca.sumsqr(so))

    dyn = [z[:, 0] - z0] + [z[:, k + 1] - f(z[:, k], u[:, k]) for k in range(n)]
    hb = lim.half_base
    wheel = [ca.vertcat(z[3, k] - hb * z[4, k], z[3, k] + hb * z[4, k]) for k in range(1, n + 1)]
    rows = []
    for k in range(n):
        pos = z[0:2, k + 1]
        for j in range(m):
            c = k * m + j
            d = pos - mu[:, c]
            dist = ca.sqrt(ca.sumsqr(d) + _EPS)
            a = d / dist
            var = cov[0, c] * a[0] ** 2 + 2 * cov[1, c] * a[0] * a[1] + cov[2, c] * a[1] ** 2
            rows.append(dist - r - kap * ca.sqrt(var + _EPS) + s[j, k])
    for k in range(n):
        for o in range(mo):
            c = k * mo + o
            rows.append(ca.dot(ob_n[:, c], z[0:2, k + 1]) - ob_b[c] + s[m + o, k])

    x = ca.vertcat(ca.vec(z), ca.vec(u), ca.vec(s))
    g = ca.vertcat(*dyn, *wheel, *rows)
    p = ca.vertcat(z0, u_prev, ca.vec(ref), ca.vec(mu), ca.vec(cov), kap, r, w_ref, w_terminal, slack_scale,
                   ca.vec(ob_n), ob_b)  # fmt: skip
    prob: dict[str, ca.SX] = {"x": x, "f": cost, "g": g, "p": p}
    cold = ca.nlpsol("mpc_ipopt_cold", "ipopt", prob, IPOPT_OPTIONS)
    warm = ca.nlpsol("mpc_ipopt_warm", "ipopt", prob, {**IPOPT_OPTIONS, **IPOPT_WARM_OPTIONS})
    return _NLP(cold, warm, int(x.shape[0]), int(g.shape[0]), int(p.shape[0]), n, m, mo)


def chance_margin(
    path: np.ndarray, mu: np.ndarray, cov: np.ndarray, kap: float, radius_m: float
) -> np.ndarray:
    """The exact chance-constraint value, smoothed as this planner's NLP rows are (see
    :func:`~simcrowd.simulation.planners.mpc.model.chance_margin`)."""
    return _chance_margin(path, mu, cov, kap, radius_m, eps=_EPS)


def _shift(a: np.ndarray, steps: float) -> np.ndarray:
    """Columns of ``a (R, C)`` read at ``c + steps`` (linear in between, held at the last)."""
    return interp_uniform(a, np.arange(a.shape[1]) + steps, axis=1)


class IpoptBackend:
    """The solve as the whole NLP: IPOPT from the guess and, for the previous plan shifted, from
    that plan's multipliers shifted by one control period (a warm start)."""

    def __init__(self, cfg: MPCConfig, lim: Limits, control_dt_s: float) -> None:
        self.cfg, self.lim, self.control_dt_s = cfg, lim, control_dt_s
        self.nlp = _build(replace(cfg, obstacle_slots=0), lim)  # the NLP with obstacle rows: on first use
        self.reset()

    def _nlp(self, walls: bool) -> _NLP:
        return _build(self.cfg, self.lim) if walls else self.nlp

    def reset(self) -> None:
        self._duals: tuple[np.ndarray, np.ndarray] | None = None

    def taken(self, solution: Solution | None) -> None:
        self._duals = None if solution is None or solution.evade else solution.duals

    def _bounds(
        self, active: np.ndarray, obstacle_active: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``lbx, ubx, lbg, ubg``; inactive slots and obstacle rows (``obstacle_active (N, O)``)
        get a free row and a slack fixed at 0."""
        lim, n, m = self.lim, self.cfg.horizon, self.cfg.slots
        mo = obstacle_active.shape[1]
        inf = np.inf
        lz, uz = np.full((NZ, n + 1), -inf), np.full((NZ, n + 1), inf)
        lz[3, 1:], uz[3, 1:] = lim.v_min, lim.v_max
        lz[4, 1:], uz[4, 1:] = -lim.w_max, lim.w_max
        amax = np.array([[lim.a_max], [lim.alpha_max]])
        lu, uu = np.broadcast_to(-amax, (NU, n)), np.broadcast_to(amax, (NU, n))
        ls = np.zeros((m + mo, n))
        us = np.vstack([np.where(active[:, None], inf, 0.0) * np.ones((1, n)),
                        np.where(obstacle_active.T, inf, 0.0)])  # fmt: skip
        lbx = np.concatenate([lz.ravel("F"), lu.ravel("F"), ls.ravel("F")])
        ubx = np.concatenate([uz.ravel("F"), uu.ravel("F"), us.ravel("F")])
        lcc = np.where(np.tile(active, n), 0.0, -inf)
        lob = np.where(obstacle_active.ravel(), 0.0, -inf)
        lbg = np.concatenate([np.zeros(NZ * (n + 1)), np.full(2 * n, -lim.v_wheel), lcc, lob])
        rows_up = np.full((m + mo) * n, inf)
        ubg = np.concatenate([np.zeros(NZ * (n + 1)), np.full(2 * n, lim.v_wheel), rows_up])
        return lbx, ubx, lbg, ubg

    def _shifted_duals(self, mo: int) -> tuple[np.ndarray, np.ndarray]:
        """The last plan's multipliers one control period on, block by block (as x and g are),
        for an NLP with ``mo`` obstacle rows per step."""
        assert self._duals is not None
        n, m = self.cfg.horizon, self.cfg.slots
        steps = self.control_dt_s / self.cfg.dt_s

        def shifted(v: np.ndarray, shapes: list[tuple[int, int]]) -> np.ndarray:
            out, at = [], 0
            for r, c in shapes:
                out.append(_shift(v[at : at + r * c].reshape(r, c, order="F"), steps).ravel("F"))
                at += r * c
            return np.concatenate(out)

        lam_x, lam_g = self._duals
        return (
            shifted(lam_x, [(NZ, n + 1), (NU, n), (m + mo, n)]),
            np.concatenate([lam_g[:NZ], shifted(lam_g[NZ:], [(NZ, n), (2, n), (m, n), (mo, n)])]),
        )

    def solve(self, step: Step, guess: Guess, *, evade: bool = False) -> Solution | None:
        cfg, n, m = self.cfg, self.cfg.horizon, self.cfg.slots
        walls = bool(step.obstacles) and cfg.obstacle_slots > 0
        nlp, mo = self._nlp(walls), (cfg.obstacle_slots if walls else 0)
        if walls:  # linearised at the guess, as the RTI planner's rows
            o_normal, o_offset, o_active = obstacle_rows(step.obstacles, guess.z[1:, :2], cfg,
                                                         step.obstacle_radius_m, step.z_now[:2])  # fmt: skip
        else:
            o_normal, o_offset, o_active = np.zeros((n, 0, 2)), np.zeros((n, 0)), np.zeros((n, 0), bool)
        cov3 = np.stack([step.cov[..., 0, 0], step.cov[..., 0, 1], step.cov[..., 1, 1]], axis=-1)
        weights = [cfg.w_evade, 0.0] if evade else [cfg.w_ref, cfg.w_terminal]
        p = np.concatenate([
            step.z_now, step.u_prev, step.ref.ravel(),
            step.mu.transpose(1, 0, 2).ravel(), cov3.transpose(1, 0, 2).ravel(),  # step-major, as the rows
            [step.kappa_row, step.radius_m], weights, evade_slack_scale(cfg) if evade else np.ones(n),
            o_normal.reshape(-1, 2).ravel(), np.where(o_active, o_offset, 0.0).ravel(),
        ])  # fmt: skip
        lbx, ubx, lbg, ubg = self._bounds(step.active, o_active)
        x0 = np.concatenate([guess.z.T.ravel("F"), guess.u.T.ravel("F"), np.zeros((m + mo) * n)])
        args: dict[str, Any] = {"x0": x0, "p": p, "lbx": lbx, "ubx": ubx, "lbg": lbg, "ubg": ubg}
        warm = guess.warm and not evade and self._duals is not None and len(self._duals[0]) == nlp.n_x
        if warm:
            args["lam_x0"], args["lam_g0"] = self._shifted_duals(mo)
        solver = nlp.warm if warm else nlp.cold
        try:
            sol = solver(**args)
        except RuntimeError:  # a NaN in an evaluation, for one: no usable plan
            return None
        stats = solver.stats()
        status = _SUCCESS.get(str(stats["return_status"]))
        x = np.asarray(sol["x"]).ravel()
        if status is None or not np.isfinite(x).all():
            return None
        nz, nu = NZ * (n + 1), NU * n
        z = x[:nz].reshape(NZ, n + 1, order="F").T
        u = x[nz : nz + nu].reshape(NU, n, order="F").T
        s = np.maximum(x[nz + nu :].reshape(m + mo, n, order="F").T, 0.0)
        duals = (np.asarray(sol["lam_x"]).ravel(), np.asarray(sol["lam_g"]).ravel())
        return Solution(z, u, s, status is PlanStatus.SOLVED, int(stats.get("iter_count", 0)), duals, evade)


@dataclass
class IpoptMPC(ChanceMPC):
    """Chance-constrained MPC solved as a nonlinear program by IPOPT (the reference planner):
    the core of :class:`~simcrowd.simulation.planners.mpc.core.ChanceMPC` (guesses, homotopy candidates,
    checks, fallbacks, ``info``) with the NLP of :func:`_build` as its solve."""

    name: str = "mpc-ipopt"
    backend: IpoptBackend = field(init=False, repr=False)

    def make_backend(self) -> IpoptBackend:
        return IpoptBackend(self.config, self.lim, self.control_dt_s)
