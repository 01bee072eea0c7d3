"""The reference chance-constrained MPC: the whole nonlinear program solved by IPOPT each step.

Same problem as the real-time-iteration MPC (``planners/mpc.py``), without its linearisations:
decision variables ``Z (5, N + 1)`` states ``(x, y, theta, v, w)``, ``U (2, N)`` inputs ``(a,
alpha)`` and ``S (M, N)`` slacks (M = ``cfg.max_peds`` slots), the RK4 model of
:func:`~simcrowd.planners.mpc_model.discrete_model` as equality constraints and, for every active
slot j and step k = 1..N, the exact distance form of the chance constraint

    ||p_k - mu_jk|| - r - kappa * sqrt(a^T Sigma_jk a) + s_jk >= 0,   a = (p_k - mu_jk) / ||p_k - mu_jk||

with the same back-off kappa = Phi^-1(1 - delta) as the linearised rows (``row_kappa``). The
probability that the pedestrian is within ``r`` of ``p_k`` is then at most delta: the disc lies
in the half-plane ``a^T (x - mu) >= ||p - mu|| - r``. The NLP is built once per (config, robot
limits) and reused with new parameters; each step warm-starts from the previous solution shifted
by one control period. It is the slow, trusted answer to compare the RTI planner against.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any

import casadi as ca
import numpy as np

from simcrowd.errors import ConfigError
from simcrowd.planners.mpc_model import (
    NU,
    NZ,
    Limits,
    MPCConfig,
    discrete_model,
    obstacles,
    reference,
    row_kappa,
    step_numpy,
)
from simcrowd.planners.mpc_model import chance_margin as _chance_margin
from simcrowd.robots.diff_drive import DiffDriveParams, clip_command
from simcrowd.types import Forecast, Observation, PlanResult, PlanStatus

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


@lru_cache(maxsize=16)
def _build(cfg: MPCConfig, lim: Limits) -> _NLP:
    """The NLP as a casadi ``nlpsol``, built once per (config, limits).

    x = ``[vec Z (5 (N+1)), vec U (2 N), vec S (M N)]`` (column-major: step by step);
    g = ``[z_0 - z0 (5), dynamics (5 N), wheel speeds (2 N), chance rows (M N, step-major)]``;
    p = ``[z0 (5), u_prev (2), reference (2 N), mu (2 M N), cov xx/xy/yy (3 M N), kappa, r]``.
    Inactive slots keep their rows, with ``lbg = -inf`` and the slack fixed at 0 by its bounds, so
    the structure never changes.
    """
    n, m = cfg.horizon, cfg.slots
    f = discrete_model(cfg.dt_s)
    z = ca.SX.sym("Z", NZ, n + 1)
    u = ca.SX.sym("U", NU, n)
    s = ca.SX.sym("S", m, n)
    z0, u_prev = ca.SX.sym("z0", NZ), ca.SX.sym("u_prev", NU)
    ref = ca.SX.sym("ref", 2, n)
    mu = ca.SX.sym("mu", 2, m * n)
    cov = ca.SX.sym("cov", 3, m * n)
    kap, r = ca.SX.sym("kappa"), ca.SX.sym("r")

    cost = ca.SX(0)
    for k in range(1, n + 1):
        e = z[0:2, k] - ref[:, k - 1]
        cost += cfg.w_ref * ca.sumsqr(e)
    cost += cfg.w_terminal * ca.sumsqr(z[0:2, n] - ref[:, n - 1])
    for k in range(n):
        du = u[:, k] - (u_prev if k == 0 else u[:, k - 1])
        cost += cfg.w_u * ca.sumsqr(u[:, k]) + cfg.w_du * ca.sumsqr(du)
    cost += cfg.w_slack1 * ca.sum1(ca.vec(s)) + cfg.w_slack2 * ca.sumsqr(s)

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

    x = ca.vertcat(ca.vec(z), ca.vec(u), ca.vec(s))
    g = ca.vertcat(*dyn, *wheel, *rows)
    p = ca.vertcat(z0, u_prev, ca.vec(ref), ca.vec(mu), ca.vec(cov), kap, r)
    prob: dict[str, ca.SX] = {"x": x, "f": cost, "g": g, "p": p}
    cold = ca.nlpsol("mpc_ipopt_cold", "ipopt", prob, IPOPT_OPTIONS)
    warm = ca.nlpsol("mpc_ipopt_warm", "ipopt", prob, {**IPOPT_OPTIONS, **IPOPT_WARM_OPTIONS})
    return _NLP(cold, warm, int(x.shape[0]), int(g.shape[0]), int(p.shape[0]), n, m)


def chance_margin(
    path: np.ndarray, mu: np.ndarray, cov: np.ndarray, kap: float, radius_m: float
) -> np.ndarray:
    """The exact chance-constraint value, smoothed as this planner's NLP rows are (see
    :func:`~simcrowd.planners.mpc_model.chance_margin`)."""
    return _chance_margin(path, mu, cov, kap, radius_m, eps=_EPS)


def _shift(a: np.ndarray, steps: float) -> np.ndarray:
    """Columns of ``a (R, C)`` read at ``c + steps`` (linear in between, held at the last)."""
    c = a.shape[1]
    t = np.minimum(np.arange(c) + steps, c - 1)
    lo = np.floor(t).astype(np.int64)
    hi = np.minimum(lo + 1, c - 1)
    f = t - lo
    return (1 - f) * a[:, lo] + f * a[:, hi]


@dataclass
class _Solution:
    """A solved step: the primal blocks and the multipliers, for warm starts and fallbacks."""

    z: np.ndarray  # (5, N + 1)
    u: np.ndarray  # (2, N)
    s: np.ndarray  # (M, N)
    lam_x: np.ndarray  # (n_x,)
    lam_g: np.ndarray  # (n_g,)


@dataclass
class IpoptMPC:
    """Chance-constrained MPC solved as a nonlinear program by IPOPT (the reference planner).

    ``config`` sets horizon, weights, risk and slots (see :class:`MPCConfig`); the robot's limits
    come from ``robot``. ``n_samples`` is read by the runner (forecast samples to ask for; this
    planner uses the Gaussians only). The command is the plan's speed after one control period,
    ``(v_0 + a_0 dt_c, w_0 + alpha_0 dt_c)``; the path is ``Z[0:2, 1:]`` at ``config.dt_s`` steps.
    When IPOPT fails the planner follows the shifted previous plan for up to
    ``config.fallback_steps`` steps, then brakes at ``a_max``.

    ``info``: ``cc_delta``, ``cc_radius_m`` (robot + pedestrian radius + margin), ``path_dt_s``,
    ``iterations`` (IPOPT's), ``true_constraint_min_m`` (the smallest exact chance-constraint
    value without slack over the active rows of the returned path; +inf without pedestrians).
    """

    robot: DiffDriveParams
    control_dt_s: float
    config: MPCConfig = field(default_factory=MPCConfig)
    name: str = "mpc-ipopt"
    n_samples: int = 0
    _nlp: _NLP = field(init=False, repr=False)
    _lim: Limits = field(init=False, repr=False)
    _goal: np.ndarray = field(init=False, repr=False)
    _prev: _Solution | None = field(init=False, repr=False, default=None)
    _since_prev: int = field(init=False, repr=False, default=0)  # control steps since _prev
    _u_applied: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if not self.control_dt_s > 0:
            raise ConfigError(
                f"{self.name}: control_dt_s: expected a positive period, found {self.control_dt_s}"
            )
        if self.n_samples < 0:
            raise ConfigError(f"{self.name}: n_samples: expected 0 or more, found {self.n_samples}")
        self._lim = Limits.of(self.robot, self.config)
        self._nlp = _build(self.config, self._lim)
        self.reset(goal=np.zeros(2), rng=np.random.default_rng(0))

    @property
    def uses_forecast(self) -> bool:
        return True

    def reset(self, *, goal: np.ndarray, rng: np.random.Generator) -> None:
        self._goal = np.array(goal, dtype=np.float64)
        self._prev = None
        self._since_prev = 0
        self._u_applied = np.zeros(NU)

    # -- the problem's data -------------------------------------------------------------------

    def _state(self, observation: Observation) -> np.ndarray:
        """``z0 (5,)``: the pose and the measured twist, clipped so the problem stays feasible."""
        lim = self._lim
        v, w = clip_command(self.robot, float(observation.twist[0]), float(observation.twist[1]))
        v = min(max(v, lim.v_min), lim.v_max)
        w = min(max(w, -lim.w_max), lim.w_max)
        x, y, th = (float(c) for c in observation.pose)
        return np.array([x, y, th, v, w])

    def _bounds(self, active: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``lbx, ubx, lbg, ubg``; inactive slots get a free row and a slack fixed at 0."""
        lim, n, m = self._lim, self.config.horizon, self.config.slots
        inf = np.inf
        lz, uz = np.full((NZ, n + 1), -inf), np.full((NZ, n + 1), inf)
        lz[3, 1:], uz[3, 1:] = lim.v_min, lim.v_max
        lz[4, 1:], uz[4, 1:] = -lim.w_max, lim.w_max
        amax = np.array([[lim.a_max], [lim.alpha_max]])
        lu, uu = np.broadcast_to(-amax, (NU, n)), np.broadcast_to(amax, (NU, n))
        ls = np.zeros((m, n))
        us = np.where(active[:, None], inf, 0.0) * np.ones((1, n))
        lbx = np.concatenate([lz.ravel("F"), lu.ravel("F"), ls.ravel("F")])
        ubx = np.concatenate([uz.ravel("F"), uu.ravel("F"), us.ravel("F")])
        lcc = np.where(np.tile(active, n), 0.0, -inf)
        lbg = np.concatenate([np.zeros(NZ * (n + 1)), np.full(2 * n, -lim.v_wheel), lcc])
        ubg = np.concatenate([np.zeros(NZ * (n + 1)), np.full(2 * n, lim.v_wheel), np.full(m * n, inf)])
        return lbx, ubx, lbg, ubg

    def _cold_guess(self, z0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``Z (5, N + 1)``, ``U (2, N)``: the model driven toward the goal by a heading controller.

        A guess near the intended motion matters: from the zero-input rollout (all points on the
        start when at rest) IPOPT found plans that loop back on themselves.
        """
        cfg, lim, n = self.config, self._lim, self.config.horizon
        z, u = np.empty((NZ, n + 1)), np.zeros((NU, n))
        z[:, 0] = z0
        for k in range(n):
            x, y, th, v, w = z[:, k]
            dx, dy = self._goal[0] - x, self._goal[1] - y
            err = (math.atan2(dy, dx) - th + math.pi) % (2 * math.pi) - math.pi
            v_des = min(lim.v_max, math.sqrt(2 * lim.a_max * math.hypot(dx, dy))) * max(math.cos(err), 0.0)
            w_des = min(max(2.0 * err, -lim.w_max), lim.w_max)
            u[0, k] = min(max((v_des - v) / cfg.dt_s, -lim.a_max), lim.a_max)
            u[1, k] = min(max((w_des - w) / cfg.dt_s, -lim.alpha_max), lim.alpha_max)
            z[:, k + 1] = step_numpy(z[:, k], u[:, k], cfg.dt_s)
        return z, u

    def _initial_guess(self, z0: np.ndarray) -> tuple[np.ndarray, tuple[np.ndarray, np.ndarray] | None]:
        """``x0`` and, when there is a previous solution, its multipliers ``(lam_x0, lam_g0)``, all
        shifted by the control steps since it; else the zero-input rollout from ``z0``."""
        n, m = self.config.horizon, self.config.slots
        prev = self._prev
        if prev is None:
            z, u = self._cold_guess(z0)
            return np.concatenate([z.ravel("F"), u.ravel("F"), np.zeros(m * n)]), None
        shift = self._since_prev * self.control_dt_s / self.config.dt_s

        def shifted(v: np.ndarray, shapes: list[tuple[int, int]]) -> np.ndarray:
            """``v`` cut into column-major blocks of ``shapes`` (as x and g are), each shifted."""
            out, at = [], 0
            for r, c in shapes:
                out.append(_shift(v[at : at + r * c].reshape(r, c, order="F"), shift).ravel("F"))
                at += r * c
            return np.concatenate(out)

        z = _shift(prev.z, shift)
        z[2] += 2 * math.pi * round((z0[2] - z[2, 0]) / (2 * math.pi))  # the pose's yaw is wrapped
        z[:, 0] = z0
        x0 = np.concatenate(
            [z.ravel("F"), _shift(prev.u, shift).ravel("F"), _shift(prev.s, shift).ravel("F")]
        )
        lam_x = shifted(prev.lam_x, [(NZ, n + 1), (NU, n), (m, n)])
        lam_g = np.concatenate([prev.lam_g[:NZ], shifted(prev.lam_g[NZ:], [(NZ, n), (2, n), (m, n)])])
        return x0, (lam_x, lam_g)

    # -- solving -------------------------------------------------------------------------------

    def _solve(self, args: dict[str, Any], warm: bool) -> tuple[str, dict[str, np.ndarray], int]:
        """One IPOPT call: ``(return status, solution, iterations)``; a casadi error is a status."""
        solver = self._nlp.warm if warm else self._nlp.cold
        try:
            sol = solver(**args)
        except RuntimeError as e:  # a NaN in an evaluation, for one
            return f"error: {e}", {}, 0
        stats = solver.stats()
        out = {k: np.asarray(v).ravel() for k, v in sol.items()}
        return str(stats["return_status"]), out, int(stats.get("iter_count", 0))

    def plan(self, observation: Observation, forecast: Forecast | None) -> PlanResult:
        t0 = time.perf_counter()
        cfg, lim, n, m = self.config, self._lim, self.config.horizon, self.config.slots
        z0 = self._state(observation)
        robot_xy = z0[:2]
        r = observation.robot_radius_m + observation.ped_radius_m + cfg.margin_m
        if forecast is None or observation.history.n_peds == 0:  # no pedestrian rows
            now, mean, cov_h, fdt = np.zeros((0, 2)), np.zeros((0, 1, 2)), np.zeros((0, 1, 2, 2)), 1.0
        else:
            now, mean, cov_h, fdt = (
                observation.history.positions[:, -1],
                forecast.mean,
                forecast.cov,
                forecast.dt_s,
            )
        mu, cov, active = obstacles(now, mean, cov_h, fdt, robot_xy, cfg)
        kap = row_kappa(cfg, int(active.sum()))
        ref = reference(robot_xy, np.asarray(self._goal, dtype=np.float64), cfg, v_ref=lim.v_max)
        cov3 = np.stack([cov[..., 0, 0], cov[..., 0, 1], cov[..., 1, 1]], axis=-1)  # (M, N, 3)
        p = np.concatenate(
            [
                z0,
                self._u_applied,
                ref.ravel(),
                mu.transpose(1, 0, 2).ravel(),  # step-major, as the rows
                cov3.transpose(1, 0, 2).ravel(),
                [kap, r],
            ]
        )
        lbx, ubx, lbg, ubg = self._bounds(active)
        x0, lam = self._initial_guess(z0)
        args: dict[str, Any] = {"x0": x0, "p": p, "lbx": lbx, "ubx": ubx, "lbg": lbg, "ubg": ubg}
        if lam is not None:
            args["lam_x0"], args["lam_g0"] = lam
        status_text, sol, iters = self._solve(args, warm=lam is not None)
        status = _SUCCESS.get(status_text)
        info = {"cc_delta": cfg.delta, "cc_radius_m": r, "path_dt_s": cfg.dt_s, "iterations": float(iters)}

        def margin(path: np.ndarray) -> float:
            if not active.any():
                return math.inf
            return float(chance_margin(path, mu[active], cov[active], kap, r).min())

        x = sol.get("x")
        if status is not None and x is not None and np.isfinite(x).all():
            nz, nu = NZ * (n + 1), NU * n
            z = x[:nz].reshape(NZ, n + 1, order="F")
            u = x[nz : nz + nu].reshape(NU, n, order="F")
            s = x[nz + nu :].reshape(m, n, order="F")
            self._prev = _Solution(z, u, s, sol["lam_x"], sol["lam_g"])
            self._since_prev = 1
            self._u_applied = u[:, 0].copy()
            v, w = clip_command(
                self.robot, z[3, 0] + u[0, 0] * self.control_dt_s, z[4, 0] + u[1, 0] * self.control_dt_s
            )
            path = z[0:2, 1:].T.copy()
            info["true_constraint_min_m"] = margin(path)
            slack = float(s[active].max()) if active.any() else 0.0
            return PlanResult(status, np.array([v, w]), path, time.perf_counter() - t0, max(slack, 0.0), info)
        return self._fallback(z0, t0, info, margin)

    def _fallback(self, z0: np.ndarray, t0: float, info: dict[str, float], margin: Any) -> PlanResult:
        """The shifted previous plan for ``fallback_steps`` failed steps, then braking."""
        cfg, lim, dtc = self.config, self._lim, self.control_dt_s
        prev = self._prev
        if prev is not None and self._since_prev <= cfg.fallback_steps:
            shift = self._since_prev * dtc / cfg.dt_s
            z = _shift(prev.z, shift)
            # The previous plan's speeds one control period on, as a solved step would command.
            v, w = (float(c) for c in _shift(prev.z[3:5], shift + dtc / cfg.dt_s)[:, 0])
            v, w = clip_command(self.robot, v, w)
            path = z[0:2, 1:].T.copy()
            status = PlanStatus.FALLBACK_PREVIOUS
            self._since_prev += 1
        else:
            v0 = z0[3]
            v = math.copysign(max(abs(v0) - lim.a_max * dtc, 0.0), v0)
            w = 0.0
            t = cfg.dt_s * np.arange(1, cfg.horizon + 1)
            stop = abs(v0) / lim.a_max if lim.a_max > 0 else 0.0
            tt = np.minimum(t, stop)
            along = math.copysign(1.0, v0) * (abs(v0) * tt - 0.5 * lim.a_max * tt**2)
            path = z0[None, :2] + along[:, None] * np.array([math.cos(z0[2]), math.sin(z0[2])])
            status = PlanStatus.FALLBACK_BRAKE
            if prev is not None:
                self._since_prev += 1
        self._u_applied = np.clip(
            (np.array([v, w]) - z0[3:5]) / dtc, [-lim.a_max, -lim.alpha_max], [lim.a_max, lim.alpha_max]
        )
        info["true_constraint_min_m"] = margin(path)
        return PlanResult(status, np.array([v, w]), path, time.perf_counter() - t0, 0.0, info)
