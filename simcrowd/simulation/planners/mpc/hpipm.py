"""The MPC's QP solved by HPIPM, a structure-exploiting interior-point solver (Frison and Diehl,
IFAC 2020), through casadi's conic interface: the option ``qp_solver = "hpipm"`` beside OSQP.

The problem is the one ``qp.py`` hands OSQP (the same :func:`~simcrowd.simulation.planners.mpc.
model.linearise`, the same costs and bounds), laid out stage by stage as HPIPM takes it, variables
``[x_0 u_0 x_1 u_1 ... x_N]``:

- ``x_0 = z_0``, ``x_k = (z_k, a_{k-1})`` for 0 < k < N, ``x_N = z_N``: the last input rides along
  as a state, so the input-change cost is a cost of one stage;
- ``u_k = (a_k, s_{k+1})``: the inputs, and the slacks of the rows on step k+1;
- a stage's rows involve its own variables only: the rows on step k+1's position are written
  through the dynamics, ``n . (A_k z_k + B_k a_k + c_k)_xy + s >= b``, and the wheel-speed rows of
  z_k sit at stage k.

Each interior-point iteration is one Riccati recursion, linear in the horizon. HPIPM starts from
the guess's primal point only (casadi's interface takes no duals), so it is not warm started the
way OSQP is; ``bench/qp_solvers.py`` measures both on the same QPs.
"""

from __future__ import annotations

import functools
from dataclasses import replace
from typing import Any

import casadi as ca
import numpy as np
import scipy.sparse as sp

from simcrowd.simulation.planners.mpc.core import (
    ACCEPT_PRIMAL_RESIDUAL,
    Guess,
    Solution,
    Step,
    evade_slack_scale,
)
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

INF = np.inf
# HPIPM's own settings: its fastest preset, started from the guess's primal point, residuals to
# 1e-6: at 1e-4 plans land up to 3-5 cm from the exact one, for 8 % less time (bench/qp_solvers.py).
HPIPM_OPTIONS: dict[str, Any] = {
    "mode": "speed_abs",
    "warm_start": 1,
    "iter_max": 50,
    "res_g_max": 1e-6,
    "res_b_max": 1e-6,
    "res_d_max": 1e-6,
    "res_m_max": 1e-6,
}


# The interface bounds every variable and row, an infinite bound by this value: casadi's default
# (1e8) stalls HPIPM's iterations at its residual tolerances; this is beyond any position (m),
# speed (m/s) or slack a plan reaches.
BIG = 1e4


class StageLayout:
    """Where each variable and row lives in HPIPM's stage order, and the fixed sparsity of the
    constraint matrix (entries in a fixed COO order, mapped to CSC as ``qp.Layout`` does), for
    ``peds`` pedestrian rows per stage and, with ``walls``, ``cfg.obstacle_slots`` obstacle rows."""

    def __init__(self, cfg: MPCConfig, lim: Limits, peds: int, walls: bool = False) -> None:
        n, m, mo = cfg.horizon, peds, (cfg.obstacle_slots if walls else 0)
        self.n, self.m, self.mo = n, m, mo
        nr = m + mo  # rows with a slack, per stage
        self.nx = [NZ] + [NZ + NU] * (n - 1) + [NZ]
        self.nu = [NU + nr] * n + [0]
        self.ng = [nr] + [nr + 2] * (n - 1) + [2]
        ox, ou, off = [], [], 0
        for k in range(n + 1):
            ox.append(off)
            off += self.nx[k]
            ou.append(off)
            off += self.nu[k]
        self.nvar = off
        self.iz = np.array([ox[k] + np.arange(NZ) for k in range(n + 1)])  # (n + 1, 5)
        self.ia = np.array([ou[k] + np.arange(NU) for k in range(n)])  # (n, 2)
        self.iw = np.array([ox[k] + NZ + np.arange(NU) for k in range(1, n)]).reshape(n - 1, NU)
        # [k, j]: the slack of row j on step k+1
        self.islack = np.array([ou[k] + NU + np.arange(nr) for k in range(n)]).reshape(n, nr)
        rg, rc, r = [], [], 0
        for k in range(n):
            rg.append(r)
            r += self.nx[k + 1]
            rc.append(r)
            r += self.ng[k]
        rc.append(r)
        r += self.ng[n]
        self.nrow = r
        self.r_gap = np.array(rg)
        self.r_rows = np.array(rc[:n])[:, None] + np.arange(nr)  # (n, nr): stage k's slack rows
        wheel = [rc[k] + (nr if k < n else 0) for k in range(1, n + 1)]  # after the slack rows
        self.r_wheel = np.array(wheel)[:, None] + np.arange(2)

        rows: list[np.ndarray] = []
        cols: list[np.ndarray] = []
        vals: list[np.ndarray] = []

        def add(rr: Any, cc: Any, vv: Any) -> slice:
            start = sum(len(x) for x in rows)
            rr, cc = np.broadcast_arrays(np.asarray(rr), np.asarray(cc))
            rows.append(rr.ravel())
            cols.append(cc.ravel())
            vals.append(np.broadcast_to(np.asarray(vv, dtype=np.float64), rr.shape).ravel())
            return slice(start, start + rr.size)

        self.r_dyn = gz = self.r_gap[:, None] + np.arange(NZ)  # (n, 5) the dynamics rows of z_{k+1}
        self.a_sl = add(gz[:, :, None], self.iz[:-1, None, :], 0.0)  # [k, i, j] = A_k[i, j]
        self.b_sl = add(gz[:, :, None], self.ia[:, None, :], 0.0)
        add(gz, self.iz[1:], -1.0)
        if n > 1:  # a_k carried into x_{k+1}
            gw = self.r_gap[:-1, None] + NZ + np.arange(NU)
            add(gw, self.ia[:-1], 1.0)
            add(gw, self.iw, -1.0)
        self.c_sl = add(self.r_rows[:, :, None], self.iz[:-1, None, :], 0.0)  # [k, j, :] = n_j A_k[:2]
        self.d_sl = add(self.r_rows[:, :, None], self.ia[:, None, :], 0.0)  # [k, j, :] = n_j B_k[:2]
        add(self.r_rows, self.islack, 1.0)
        hb = lim.half_base
        add(self.r_wheel, np.repeat(self.iz[1:, 3:4], 2, axis=1), 1.0)
        add(self.r_wheel, np.repeat(self.iz[1:, 4:5], 2, axis=1), np.array([-hb, hb]))
        r_all, c_all = np.concatenate(rows), np.concatenate(cols)
        self.coo_vals = np.concatenate(vals)
        self.order = np.lexsort((r_all, c_all))
        counts = np.bincount(c_all, minlength=self.nvar)
        indptr = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
        self.a_sparsity = ca.Sparsity(self.nrow, self.nvar, indptr.tolist(), r_all[self.order].tolist())
        self._csc = (r_all[self.order], indptr)
        self.linearise = Evaluator(linearised_model(cfg.dt_s, n))

        lo, hi = np.full(self.nrow, -INF), np.full(self.nrow, INF)
        if n > 1:
            lo[gw] = hi[gw] = 0.0
        lo[self.r_wheel], hi[self.r_wheel] = -lim.v_wheel, lim.v_wheel
        self.row_bounds = (lo, hi)
        lbx, ubx = np.full(self.nvar, -INF), np.full(self.nvar, INF)
        lbx[self.iz[1:, 3]], ubx[self.iz[1:, 3]] = lim.v_min, lim.v_max
        lbx[self.iz[1:, 4]], ubx[self.iz[1:, 4]] = -lim.w_max, lim.w_max
        lbx[self.ia[:, 0]], ubx[self.ia[:, 0]] = -lim.a_max, lim.a_max
        lbx[self.ia[:, 1]], ubx[self.ia[:, 1]] = -lim.alpha_max, lim.alpha_max
        lbx[self.islack] = 0.0
        self.var_bounds = (lbx, ubx)

    def matrix(self, csc_data: np.ndarray) -> sp.csc_matrix:
        """The constraint matrix from its values in CSC order."""
        return sp.csc_matrix((csc_data, *self._csc), shape=(self.nrow, self.nvar))


def stage_cost(lay: StageLayout, cfg: MPCConfig, slack_scale: np.ndarray | None = None) -> sp.csc_matrix:
    """The constant Hessian, whole and symmetric, with the weights of ``qp.cost_matrix`` (the input
    change as a stage cost between ``a_k`` and its copy in ``x_k``)."""
    n = cfg.horizon
    diag = np.zeros(lay.nvar)
    pos_w = position_weights(n, cfg.w_ref, cfg.w_terminal)
    diag[lay.iz[1:, 0]] = pos_w
    diag[lay.iz[1:, 1]] = pos_w
    diag[lay.ia] = 2 * cfg.w_u + 2 * cfg.w_du
    diag[lay.iw] = 2 * cfg.w_du
    diag[lay.islack] = 2 * cfg.w_slack2 * (1.0 if slack_scale is None else slack_scale[:, None])
    diag[lay.islack[:, lay.m :]] = 2 * cfg.w_slack2 * cfg.w_obstacle_slack
    diag[lay.iz.ravel()] += 1e-6  # as qp.cost_matrix's
    diag[lay.ia.ravel()] += 1e-6
    diag[lay.islack.ravel()] += 1e-6
    r, c = lay.ia[1:].ravel(), lay.iw.ravel()
    off = sp.coo_matrix((np.full(len(r), -2 * cfg.w_du), (r, c)), shape=(lay.nvar, lay.nvar))
    return (sp.diags(diag) + off + off.T).tocsc()


class _Conic:
    """One casadi HPIPM solver on preallocated buffers (``Function.buffer``), the Hessian set once."""

    def __init__(self, lay: StageLayout, H: sp.csc_matrix, options: dict[str, Any]) -> None:
        H.sort_indices()
        h_sp = ca.Sparsity(lay.nvar, lay.nvar, H.indptr.tolist(), H.indices.tolist())
        self.fun = ca.conic(
            "mpc_hpipm", "hpipm", {"h": h_sp, "a": lay.a_sparsity},
            {"N": lay.n, "nx": lay.nx, "nu": lay.nu, "ng": lay.ng, "inf": BIG, "error_on_fail": False,
             "hpipm": options},
        )  # fmt: skip
        self.buffer, self.evaluate = self.fun.buffer()
        self.args = {name: np.zeros(self.fun.nnz_in(name)) for name in self.fun.name_in()}
        self.args["h"][:] = H.data
        self.res = {name: np.zeros(self.fun.nnz_out(name)) for name in self.fun.name_out()}
        for name, a in self.args.items():
            self.buffer.set_arg(self.fun.index_in(name), a.data)  # type: ignore[call-arg]

    def solve(self, **arrays: np.ndarray) -> tuple[bool, np.ndarray, int]:
        """``(converged, x, iterations)`` for the given inputs (``g``, ``a``, ``lba``, ...)."""
        for name, a in arrays.items():
            self.args[name][:] = a
        # The outputs are handed over again each time: after a solve the interface writes its
        # results elsewhere (casadi 3.8.2; the reused backend in tests/test_mpc_hpipm.py fails
        # without this).
        for name, a in self.res.items():
            self.buffer.set_res(self.fun.index_out(name), a.data)  # type: ignore[call-arg]
        self.evaluate()
        stats = self.buffer.stats()
        return bool(stats["success"]), self.res["x"].copy(), int(stats["iter_count"])


@functools.lru_cache(maxsize=256)
def stage_layout(cfg: MPCConfig, lim: Limits, peds: int, walls: bool) -> StageLayout:
    """The layout for ``peds`` pedestrian rows, built once per process."""
    return StageLayout(cfg, lim, peds, walls)


@functools.lru_cache(maxsize=256)
def stage_solver(
    cfg: MPCConfig, lim: Limits, peds: int, walls: bool, evade: bool, options: tuple[tuple[str, Any], ...]
) -> _Conic:
    """The solver of one layout, tracking or evading, built once per process and shared by every
    MPC in it (a few milliseconds each; a solve sets every input but the constant Hessian)."""
    lay = stage_layout(cfg, lim, peds, walls)
    if evade:
        H = stage_cost(lay, replace(cfg, w_ref=cfg.w_evade, w_terminal=0.0), evade_slack_scale(cfg))
    else:
        H = stage_cost(lay, cfg)
    return _Conic(lay, H, dict(options))


class HpipmBackend:
    """The solve as one QP per SQP iteration (real-time iteration, as ``qp.OsqpBackend``), by
    HPIPM. A QP carries the active pedestrian slots only: a slack is an input of its stage, and
    each interior-point iteration costs about the cube of a stage's size, so the inactive slots
    that OSQP keeps for its fixed pattern would cost HPIPM most of its time. Each number of active
    slots, with or without walls, tracking or evading, has a solver of its own (``stage_solver``)."""

    def __init__(self, cfg: MPCConfig, lim: Limits, options: dict[str, Any] | None = None) -> None:
        self.cfg, self.lim = cfg, lim
        self.options = tuple(sorted((HPIPM_OPTIONS if options is None else options).items()))
        self.evade_slack = evade_slack_scale(cfg)

    def layout(self, peds: int, walls: bool) -> StageLayout:
        return stage_layout(self.cfg, self.lim, peds, walls)

    def solver(self, peds: int, walls: bool, evade: bool) -> _Conic:
        return stage_solver(self.cfg, self.lim, peds, walls, evade, self.options)

    def reset(self) -> None:
        """Nothing carries between solves: HPIPM starts from the guess alone."""

    def taken(self, solution: Solution | None) -> None:
        """No duals to keep (see :meth:`reset`)."""

    def solve(self, step: Step, guess: Guess, *, evade: bool = False) -> Solution | None:
        cfg = self.cfg
        walls = bool(step.obstacles) and cfg.obstacle_slots > 0
        used = np.flatnonzero(step.active)
        lay, conic = self.layout(len(used), walls), self.solver(len(used), walls, evade)
        n, m = cfg.horizon, lay.m
        z_bar, u_bar = guess.z, guess.u
        out, iters = None, 0
        for _ in range(cfg.sqp_iterations):
            lin = linearise(
                lay.linearise, cfg, z_now=step.z_now, z_bar=z_bar, u_bar=u_bar, mu=step.mu, cov=step.cov,
                active=step.active, radius_m=step.radius_m, kappa_row=step.kappa_row,
                obstacle_slots=lay.mo, obstacles=step.obstacles, obstacle_radius_m=step.obstacle_radius_m,
            )  # fmt: skip
            # The rows on step k+1, pedestrians' then obstacles': (n, nr, 2) and (n, nr).
            normal = np.concatenate([lin.normal[used].transpose(1, 0, 2), lin.obstacle_normal], axis=1)
            offset = np.concatenate([lin.offset[used].T, lin.obstacle_offset], axis=1)
            vals = lay.coo_vals.copy()
            vals[lay.a_sl] = lin.a_k.ravel()
            vals[lay.b_sl] = lin.b_k.ravel()
            vals[lay.c_sl] = np.einsum("kri,kij->krj", normal, lin.a_k[:, :2]).ravel()
            vals[lay.d_sl] = np.einsum("kri,kij->krj", normal, lin.b_k[:, :2]).ravel()
            lba, uba = lay.row_bounds[0].copy(), lay.row_bounds[1].copy()
            lba[lay.r_dyn] = uba[lay.r_dyn] = -lin.c_k
            lba[lay.r_rows] = offset - np.einsum("kri,ki->kr", normal, lin.c_k[:, :2])
            lbx, ubx = lay.var_bounds[0].copy(), lay.var_bounds[1].copy()
            lbx[lay.iz[0]] = ubx[lay.iz[0]] = step.z_now
            lbx[lay.iz[1:, :2]] = lin.p_bar - cfg.trust_m
            ubx[lay.iz[1:, :2]] = lin.p_bar + cfg.trust_m
            g = np.zeros(lay.nvar)
            w_pos = (
                position_weights(n, cfg.w_evade, 0.0)
                if evade
                else position_weights(n, cfg.w_ref, cfg.w_terminal)
            )
            g[lay.iz[1:, 0]] = -w_pos * step.ref[:, 0]
            g[lay.iz[1:, 1]] = -w_pos * step.ref[:, 1]
            g[lay.ia[0]] = -2 * cfg.w_du * step.u_prev
            g[lay.islack[:, :m]] = cfg.w_slack1 * (self.evade_slack[:, None] if evade else 1.0)
            g[lay.islack[:, m:]] = cfg.w_slack1 * cfg.w_obstacle_slack
            x0 = np.zeros(lay.nvar)
            x0[lay.iz] = z_bar
            x0[lay.ia] = u_bar
            x0[lay.iw] = u_bar[:-1]
            a_csc = vals[lay.order]
            ok, x, it = conic.solve(g=g, a=a_csc, lba=lba, uba=uba, lbx=lbx, ubx=ubx, x0=x0)
            iters += it
            if not np.isfinite(x).all():
                return None
            if not ok:  # out of iterations: usable only when nearly feasible (qp.py's rule)
                ax = lay.matrix(a_csc) @ x
                worst = max(
                    float(np.max(np.maximum(lba - ax, ax - uba))), float(np.max(np.maximum(lbx - x, x - ubx)))
                )
                if worst > ACCEPT_PRIMAL_RESIDUAL:
                    return None
            z_bar, u_bar = x[lay.iz], x[lay.ia]
            slack = np.zeros((n, cfg.slots + lay.mo))  # every slot's, as the OSQP backend gives them
            slack[:, used] = x[lay.islack[:, :m]]
            slack[:, cfg.slots :] = x[lay.islack[:, m:]]
            out = Solution(z_bar, u_bar, slack, ok, iters, None, evade)
        return out
