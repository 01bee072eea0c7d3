"""The MPC's robot model and problem settings, written once in casadi.

State ``z = (x, y, theta, v, w)`` (m, m, rad, m/s, rad/s), input ``u = (a, alpha)`` (m/s^2,
rad/s^2): the unicycle of ``robots/`` with its speeds as states, so the plans are smooth in speed
and the accelerations are what the cost penalises. One RK4 step of ``dt_s`` gives the discrete
model; casadi differentiates it for the linearisation (and the IPOPT reference uses it whole).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import casadi as ca
import numpy as np

from simcrowd.core.errors import ConfigError
from simcrowd.core.obstacles import ObstacleMap
from simcrowd.core.options import check_fields, choice, flag, integer, non_negative, number, positive
from simcrowd.core.timebase import uniform_weights
from simcrowd.simulation.planners.route import nearest_pieces
from simcrowd.simulation.robots.diff_drive import DiffDriveParams

NZ, NU = 5, 2
RISK_ALLOCATIONS = ("per-row", "union")
CHANCE_ROWS = ("normal", "region")
QP_SOLVERS = ("osqp", "hpipm")


@dataclass(frozen=True)
class MPCConfig:
    """The problem: horizon, weights, risk and limits (robot limits come from the robot model).

    ``delta``: the chance-constraint risk per row (``risk = "per-row"``) or per step shared over the
    pedestrians by the union bound (``"union"``); ``delta = 0`` is the mean-only baseline (no
    back-off). ``margin_m`` is added to the combined radius. ``v_min_m_s`` is the slowest forward
    speed, negative to allow reversing (at most 0: the robot starts at rest; at least minus the
    robot's top speed). ``trust_m`` bounds each position's change from the linearisation point.
    Weights: ``w_ref`` tracking of the reference (the straight line to the goal at ``v_ref``),
    ``w_terminal`` the last step, ``w_u`` accelerations, ``w_du`` their change between steps,
    ``w_slack1`` / ``w_slack2`` the L1 / L2 slack penalty. ``w_slack1`` makes the penalty exact:
    it is far above the chance rows' Lagrange multipliers (planners/README.md has the figures), so
    a plan uses slack only when the QP has no feasible point. A plan whose largest slack is above
    ``slack_tol_m`` (the solver's own accuracy) is "infeasible". When a row within
    ``evade_within_s`` needs slack the planner first scales the back-off by ``backoff_relaxed``
    (1: never), and when that still needs slack it evades: a QP linearised around the braking rollout
    that pulls the plan (weight ``w_evade``) along the constraint normals of the rows whose margin
    is under ``evade_range_m``, with no pull toward the goal (``core.evade_targets``); its slack
    penalty is weighted by ``exp(-(t_k - dt) / evade_slack_decay_s)``, so the soonest rows lead.
    ``candidates``: homotopy candidates solved per step; with ``skip_clear_candidates`` the others
    are not solved when the first plan is safe, keeps every exact chance constraint
    ``HOMOTOPY_CLEAR_M`` clear and stays inside its trust region (``planners/mpc/core.py``).
    """

    # Each option's type and range, declared once (simcrowd/core/options.py): make_planner, --option and
    # study grids check values against these before anything is built. A new option is one line here.
    horizon: int = integer(20, lo=1, hi=200, unit="steps")
    dt_s: float = number(0.2, lo=0.0, lo_open=True, hi=1.0, what="a step", unit="s")
    max_peds: int = integer(10, lo=0, hi=100, unit="slots")
    delta: float = number(0.05, lo=0.0, hi=0.5, hi_open=True, what="a risk")
    risk: str = choice("per-row", RISK_ALLOCATIONS)
    margin_m: float = non_negative(0.1)
    v_min_m_s: float = number(-0.5, hi=0.0, what="a speed", unit="m/s (negative: reversing allowed)")
    trust_m: float = non_negative(1.0)
    w_ref: float = non_negative(1.0)
    w_terminal: float = non_negative(5.0)
    w_u: float = non_negative(0.1)
    w_du: float = non_negative(1.0)
    w_slack1: float = non_negative(1.0e4)
    w_slack2: float = non_negative(2000.0)
    slack_tol_m: float = positive(0.01)
    w_evade: float = non_negative(1.0)
    evade_range_m: float = positive(1.0)
    evade_within_s: float = positive(2.0)
    evade_slack_decay_s: float = positive(1.0, unit="s")
    backoff_relaxed: float = number(0.5, lo=0.0, hi=1.0, what="a fraction of the back-off")
    sqp_iterations: int = integer(1, lo=1, hi=100, unit="iterations")
    fallback_steps: int = integer(3, lo=0, hi=1000, unit="steps")
    modes: int = integer(1, lo=1, hi=5, unit="mixture modes per pedestrian")
    candidates: int = integer(2, lo=1, hi=8, unit="homotopy candidates")
    # Off: it saved 4 % of the median step but raised blind-replay robot-caused contacts 3 -> 7 %.
    skip_clear_candidates: bool = flag(False)
    # OSQP's duality-gap termination test (OSQP 1.x's default, on top of its residual tests):
    # off, a warm-started step stops at the residual tests, in about half the iterations, but the
    # looser plans lose successes (bench/qp_termination.py).
    qp_dualgap: bool = flag(True)
    # The QP's solver: OSQP, warm started from the last plan's duals, or HPIPM on the same QP laid
    # out stage by stage (``planners/mpc/hpipm.py``; bench/qp_solvers.py compares them).
    qp_solver: str = choice("osqp", QP_SOLVERS)
    obstacle_slots: int = integer(4, lo=0, hi=32, unit="obstacle half-planes per step")
    # The base tracks a sideways step with up to ~5 cm of error, which the margin keeps off the
    # walls (bench/structured_closed_loop.py's narrow hallways).
    obstacle_margin_m: float = non_negative(0.1)
    obstacle_range_m: float = positive(2.0)
    # A plan may close the room it has beyond a wall's margin at most at this rate, ``h(t) >= h(0)
    # exp(-rate t)`` (a discrete-time control barrier function on each wall row, Zeng, Zhang and
    # Sreenath, ACC 2021): coming at a wall fast, the plan keeps the room to brake that a re-plan
    # at the margin no longer has (0: the plain half-planes).
    obstacle_approach_rate: float = number(1.5, lo=0.0, what="a rate", unit="1/s")
    # Among walls, a plan going this far back along the route within evade_within_s is a retreat
    # before people coming the other way: the robot steps aside to the wall and stands instead
    # (``core.ChanceMPC._yield``; 0: never).
    yield_retreat_m: float = non_negative(0.2)
    # A wall is where it is, a pedestrian's row is a forecast with a back-off: when both cannot be
    # kept, the plan gives way on the pedestrians' rows first (the evasive plan included, where the
    # walls' rows do not fade with time either).
    w_obstacle_slack: float = number(100.0, lo=1.0, what="a multiple of the slack penalty")
    # How a row backs off from a forecast with a non-Gaussian error law (``Forecast.law``): "normal",
    # the law's quantile at 1 - delta along the row's normal (the linearised chance constraint);
    # "region", the half-width of the law's region at 1 - delta (the robot keeps out of the region).
    chance_rows: str = choice("normal", CHANCE_ROWS)
    # Adaptive conformal regions (``risk.AdaptiveRegions``): how far each resolved pedestrian moves
    # its forecast step's region scale, in multiples of the law's own radius (0: off, the regions
    # stay the law's at 1 - delta). The rows back off as ``chance_rows`` says, times the scale.
    adaptive_step: float = number(0.0, lo=0.0, hi=0.5, what="an adaptive conformal step size")

    @property
    def slots(self) -> int:
        """Chance-constraint slots per step: one per pedestrian and mixture mode."""
        return self.max_peds * self.modes

    def __post_init__(self) -> None:
        check_fields(self, "mpc")


@lru_cache(maxsize=1024)
def kappa(delta: float) -> float:
    """``Phi^-1(1 - delta) = sqrt(2) erfinv(1 - 2 delta)``: the back-off in standard deviations
    (0 for ``delta = 0``, the mean-only convention here, not an infinite one)."""
    if delta <= 0:
        return 0.0
    from scipy.special import erfinv

    return float(math.sqrt(2.0) * erfinv(1.0 - 2.0 * delta))


def _continuous(z: ca.SX, u: ca.SX) -> ca.SX:
    return ca.vertcat(z[3] * ca.cos(z[2]), z[3] * ca.sin(z[2]), z[4], u[0], u[1])


@lru_cache(maxsize=16)
def discrete_model(dt_s: float) -> ca.Function:
    """``F(z, u) -> z_next``: one RK4 step of ``dt_s``."""
    z, u = ca.SX.sym("z", NZ), ca.SX.sym("u", NU)
    k1 = _continuous(z, u)
    k2 = _continuous(z + dt_s / 2 * k1, u)
    k3 = _continuous(z + dt_s / 2 * k2, u)
    k4 = _continuous(z + dt_s * k3, u)
    return ca.Function("F", [z, u], [z + dt_s / 6 * (k1 + 2 * k2 + 2 * k3 + k4)], ["z", "u"], ["z_next"])


@lru_cache(maxsize=16)
def linearised_model(dt_s: float, horizon: int) -> ca.Function:
    """``L(Z, U) -> (Fz, A, B)`` over a whole horizon at once: ``Z (5, N)``, ``U (2, N)`` the
    linearisation points; ``Fz (5, N)`` the next states, ``A (5, 5N)`` and ``B (5, 2N)`` the
    Jacobians side by side (one casadi call per control step)."""
    f = discrete_model(dt_s)
    z, u = ca.SX.sym("z", NZ), ca.SX.sym("u", NU)
    zn = f(z, u)
    one = ca.Function("L1", [z, u], [zn, ca.jacobian(zn, z), ca.jacobian(zn, u)])
    return one.map(horizon)


class Evaluator:
    """A casadi function evaluated on preallocated numpy buffers (``Function.buffer``: no argument
    conversion or allocation per call, the same floats as calling it). ``__call__`` takes each
    input's values as an array (read in column-major order) and returns each output as a new
    dense ``(rows, cols)`` array. Not thread-safe: one per user."""

    def __init__(self, fun: ca.Function) -> None:
        self._buffer, self._evaluate = fun.buffer()
        self._args = [np.zeros(fun.nnz_in(i)) for i in range(fun.n_in())]
        self._res = [np.zeros(fun.nnz_out(i)) for i in range(fun.n_out())]
        for i, a in enumerate(self._args):
            if fun.nnz_in(i) != fun.numel_in(i):
                raise ValueError(f"{fun.name()}: input {i} is not dense")
            self._buffer.set_arg(i, a.data)  # type: ignore[call-arg]  # the stub wants a size, casadi infers it
        self._out = []
        for i, r in enumerate(self._res):
            self._buffer.set_res(i, r.data)  # type: ignore[call-arg]
            sp_out = fun.sparsity_out(i)
            rows, cols = sp_out.get_triplet()
            # Each nonzero's place in the dense output, read row-major (numpy's order).
            self._out.append(
                ((sp_out.size1(), sp_out.size2()), np.asarray(rows) * sp_out.size2() + np.asarray(cols))
            )

    def __call__(self, *args: np.ndarray) -> list[np.ndarray]:
        for buf, a in zip(self._args, args, strict=True):
            buf[:] = np.ravel(a, order="F")
        self._evaluate()
        if self._buffer.ret() != 0:
            raise RuntimeError("casadi evaluation failed")
        out = []
        for r, (shape, idx) in zip(self._res, self._out, strict=True):
            dense = np.zeros(shape[0] * shape[1])
            dense[idx] = r
            out.append(dense.reshape(shape))
        return out


@lru_cache(maxsize=16)
def rollout_model(dt_s: float, horizon: int) -> ca.Function:
    """``R(z0, U) -> Z``: ``U (2, N)`` applied from ``z0 (5,)``; ``Z (5, N)`` the states after each
    step (one casadi call instead of N)."""
    return discrete_model(dt_s).mapaccum(horizon)


def step_numpy(z: np.ndarray, u: np.ndarray, dt_s: float) -> np.ndarray:
    """The same RK4 step in numpy (the test reference for the casadi model)."""

    def fc(z: np.ndarray) -> np.ndarray:
        return np.array([z[3] * np.cos(z[2]), z[3] * np.sin(z[2]), z[4], u[0], u[1]])

    k1 = fc(z)
    k2 = fc(z + dt_s / 2 * k1)
    k3 = fc(z + dt_s / 2 * k2)
    k4 = fc(z + dt_s * k3)
    return z + dt_s / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


@dataclass(frozen=True)
class Limits:
    """The robot's limits as the MPC sees them: wheel-speed (so |v| + |w| b / 2 <= v_wheel),
    forward speed, and accelerations."""

    v_wheel: float
    half_base: float
    v_min: float
    v_max: float
    w_max: float
    a_max: float
    alpha_max: float

    @classmethod
    def of(cls, robot: DiffDriveParams, cfg: MPCConfig) -> Limits:
        """The limits of ``robot`` with the config's slowest speed; a ``v_min_m_s`` the robot cannot
        drive (faster in reverse than its top speed) is a :class:`ConfigError`."""
        if cfg.v_min_m_s < -robot.max_speed_m_s:
            raise ConfigError(
                f"mpc: v_min_m_s: expected at least -{robot.max_speed_m_s:g} m/s (the top speed of "
                f"{robot.name} in reverse), found {cfg.v_min_m_s:g}"
            )
        return cls(
            v_wheel=robot.max_speed_m_s,
            half_base=robot.wheel_base_m / 2,
            v_min=cfg.v_min_m_s,
            v_max=robot.max_speed_m_s,
            w_max=robot.max_turn_rate_rad_s,
            a_max=robot.max_accel_m_s2,
            alpha_max=robot.max_turn_accel_rad_s2,
        )


@lru_cache(maxsize=64)
def _slot_grid(
    dt_s: float, horizon: int, forecast_dt_s: float, points: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`~simcrowd.core.timebase.interp_uniform`'s indices and weights for reading ``points``
    forecast points (the present first, ``forecast_dt_s`` apart) at the MPC's steps ``k dt_s``,
    k = 1..N: ``(lo, hi, f (N, 1))``, the same floats, computed once."""
    lo, hi, f = uniform_weights(dt_s * np.arange(1, horizon + 1) / forecast_dt_s, points)
    f = f[:, None]
    for a in (lo, hi, f):
        a.flags.writeable = False
    return lo, hi, f


def obstacles(
    history_now: np.ndarray,
    forecast_mean: np.ndarray,
    forecast_cov: np.ndarray,
    forecast_dt_s: float,
    robot_xy: np.ndarray,
    cfg: MPCConfig,
    weight: np.ndarray | None = None,
    path: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The pedestrians as the MPC's fixed slots, at its own steps.

    ``history_now (M, 2)`` present positions, ``forecast_mean (M, H, 2)`` / ``forecast_cov (M, H, 2,
    2)`` at ``forecast_dt_s`` steps, or a mixture: ``(M, K, H, 2)``, ``(M, K, H, 2, 2)`` and
    ``weight (M, K)``, one slot per mode. The ``cfg.max_peds`` who come closest fill the slots:
    closest now, or to the robot's ``path (N, 2)`` (its positions at the MPC's steps) at the same
    time over the horizon when it is given (in a crowd of more people than slots, the 10 nearest
    left out walkers who crossed the path fast until the problem had no feasible point); each is
    interpolated linearly (mean and covariance, from the present with zero covariance) to the
    MPC's steps ``k * dt_s``, k = 1..N, held at the forecast's last step beyond it. Returns ``mu
    (S, N, 2)``, ``cov (S, N, 2, 2)`` and ``active (S,)`` with S = ``cfg.slots``; unused slots
    are inactive (and far away).
    """
    s, n = cfg.slots, cfg.horizon
    mu = np.full((s, n, 2), 1e3)
    cov = np.zeros((s, n, 2, 2))
    active = np.zeros(s, bool)
    m = len(history_now)
    if m == 0 or s == 0:
        return mu, cov, active
    if forecast_mean.ndim == 3:  # one Gaussian per pedestrian: a mixture of one mode
        forecast_mean, forecast_cov = forecast_mean[:, None], forecast_cov[:, None]
        weight = np.ones((m, 1))
    k = forecast_mean.shape[1]
    if weight is None:
        weight = np.full((m, k), 1.0 / k)
    h = forecast_mean.shape[2]
    lo, hi, f = _slot_grid(cfg.dt_s, n, float(forecast_dt_s), h + 1)  # interp_uniform's, cached
    rel = history_now - robot_xy
    gap = np.sqrt(np.add.reduce(rel * rel, axis=1))
    if path is not None:
        # How close each comes to the robot's path at the same times, any mode: someone far off
        # now who walks across the path ranks before someone near who stays off it.
        pts = np.concatenate([np.repeat(history_now[:, None, None], k, axis=1), forecast_mean], axis=2)
        d = (1 - f) * pts[:, :, lo] + f * pts[:, :, hi] - path  # (M, K, N, 2)
        gap = np.minimum(gap, np.sqrt(np.add.reduce(d * d, axis=-1)).min(axis=(1, 2)))
    near = np.argsort(gap, kind="stable")[: cfg.max_peds]
    # Slots are (pedestrian, mode) pairs, the pedestrian's modes side by side.
    fm = forecast_mean[near, :k].reshape(-1, h, 2)
    fc = forecast_cov[near, :k].reshape(-1, h, 2, 2)
    now = np.repeat(history_now[near], k, axis=0)
    means = np.concatenate([now[:, None], fm], axis=1)  # (s', H + 1, 2)
    covs = np.concatenate([np.zeros((len(fm), 1, 2, 2)), fc], axis=1)
    used = len(fm)
    mu[:used] = (1 - f) * means[:, lo] + f * means[:, hi]
    cov[:used] = (1 - f[..., None]) * covs[:, lo] + f[..., None] * covs[:, hi]
    active[:used] = weight[near, :k].reshape(-1) > 0  # an empty mode constrains nothing
    return mu, cov, active


def reference(
    robot_xy: np.ndarray, goal: np.ndarray, cfg: MPCConfig, v_ref: float, corners: np.ndarray | None = None
) -> np.ndarray:
    """``(N, 2)`` the straight line to the goal at ``v_ref``, stopping on it; with ``corners (K,
    2)`` (a route, the goal last), along the polyline through them."""
    if corners is not None and len(corners) > 1:
        pts = np.vstack([robot_xy[None], corners])
        cum = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
        s = np.minimum(v_ref * cfg.dt_s * np.arange(1, cfg.horizon + 1), cum[-1])
        return np.stack([np.interp(s, cum, pts[:, 0]), np.interp(s, cum, pts[:, 1])], axis=-1)
    d = goal - robot_xy
    dist = float(np.hypot(*d))
    unit = d / dist if dist > 1e-9 else np.zeros(2)
    along = np.minimum(v_ref * cfg.dt_s * np.arange(1, cfg.horizon + 1), dist)
    return robot_xy + along[:, None] * unit


def obstacle_rows(
    obstacles: ObstacleMap, p_bar: np.ndarray, cfg: MPCConfig, radius_m: float, p_now: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The static obstacles as half-planes ``normal . p >= offset`` per step, linearised at the
    positions ``p_bar (N, 2)``: ``normal (N, O, 2)``, ``offset (N, O)``, ``active (N, O)`` with O =
    ``cfg.obstacle_slots``. Row ``(k, o)`` is the o-th nearest piece to ``p_bar[k]`` within
    ``obstacle_range_m``, its tangent at the closest surface point ``c`` moved out by ``radius_m``:
    ``n . p >= n . c + radius_m``, ``n`` the outward normal at ``c``. Each piece is convex, so every
    point of the half-plane keeps ``radius_m`` from the whole piece (a conservative row, exact along
    a straight wall). Each row is raised by the room the robot has beyond it now, at ``p_now (2,)``,
    decayed at ``cfg.obstacle_approach_rate`` to the step's time."""
    dist, closest, normal = nearest_pieces(obstacles, p_bar, cfg.obstacle_slots, cfg.obstacle_range_m)
    active = np.isfinite(dist)
    offset = np.einsum("noi,noi->no", normal, closest) + radius_m
    if cfg.obstacle_approach_rate > 0:
        room = np.maximum(np.where(active, normal @ p_now - offset, 0.0), 0.0)
        t = cfg.dt_s * np.arange(1, len(p_bar) + 1)
        offset = offset + room * np.exp(-cfg.obstacle_approach_rate * t)[:, None]
    return np.where(active[..., None], normal, 0.0), np.where(active, offset, -np.inf), active


@lru_cache(maxsize=16)
def position_weights(n: int, w_ref: float, w_terminal: float) -> np.ndarray:
    """The positions' weights in the QP's Hessian, ``2 w_ref`` and ``2 (w_ref + w_terminal)`` at the
    last step (read only: shared between calls)."""
    pos_w = np.full(n, 2 * w_ref)
    pos_w[-1] += 2 * w_terminal
    pos_w.flags.writeable = False
    return pos_w


@dataclass
class Linearised:
    """One step's problem at its linearisation point, stage by stage, before a solver lays it out:
    the dynamics ``z_{k+1} = A_k z_k + B_k u_k + c_k`` (``a_k (N, 5, 5)``, ``b_k (N, 5, 2)``,
    ``c_k (N, 5)``, k = 0..N-1) and, on the positions ``p_k`` of k = 1..N, the chance rows ``normal
    . p_k >= offset`` (``normal (S, N, 2)``, 0 for inactive slots; ``offset (S, N)``, -inf there),
    the obstacle rows (``obstacle_normal (N, O, 2)``, ``obstacle_offset (N, O)``, -inf for unused
    rows) and the trust region's centres ``p_bar (N, 2)``; ``margin (S, N)`` is each chance row's
    value at ``p_bar`` (+inf for inactive slots)."""

    a_k: np.ndarray
    b_k: np.ndarray
    c_k: np.ndarray
    p_bar: np.ndarray
    normal: np.ndarray
    offset: np.ndarray
    margin: np.ndarray
    obstacle_normal: np.ndarray
    obstacle_offset: np.ndarray


def linearise(
    dynamics: Evaluator,
    cfg: MPCConfig,
    *,
    z_now: np.ndarray,
    z_bar: np.ndarray,
    u_bar: np.ndarray,
    mu: np.ndarray,
    cov: np.ndarray,
    active: np.ndarray,
    radius_m: float,
    kappa_row: float,
    obstacle_slots: int,
    obstacles: ObstacleMap | None = None,
    obstacle_radius_m: float = 0.0,
) -> Linearised:
    """The problem linearised at ``z_bar (N+1, 5)``, ``u_bar (N, 2)``: ``dynamics`` is an
    :class:`Evaluator` of :func:`linearised_model`; ``mu (S, N, 2)``, ``cov (S, N, 2, 2)``, ``active
    (S,)`` the pedestrian slots; ``radius_m`` the combined radius, ``kappa_row`` the back-off in
    standard deviations; ``obstacles`` kept ``obstacle_radius_m`` clear through ``obstacle_slots``
    half-planes per step at their pieces nearest ``z_bar``'s positions."""
    n = cfg.horizon
    fz, a_jac, b_jac = dynamics(z_bar[:-1].T, u_bar.T)
    fz = fz.T  # (n, 5)
    a_k = a_jac.reshape(NZ, n, NZ).transpose(1, 0, 2)  # (n, 5, 5)
    b_k = b_jac.reshape(NZ, n, NU).transpose(1, 0, 2)  # (n, 5, 2)
    c_k = fz - np.einsum("kij,kj->ki", a_k, z_bar[:-1]) - np.einsum("kij,kj->ki", b_k, u_bar)
    p_bar = z_bar[1:, :2]
    # Chance rows [j, k]: the normal from each slot's mean toward the plan's position.
    d = p_bar[None] - mu  # (m, n, 2)
    dist = np.sqrt(np.add.reduce(d * d, axis=-1, keepdims=True))  # np.linalg.norm's floats, less overhead
    a = np.where(dist > 1e-6, d / np.maximum(dist, 1e-6), np.array([1.0, 0.0]))
    a = np.where(active[:, None, None], a, 0.0)
    sig = np.sqrt(np.maximum(np.einsum("mki,mkij,mkj->mk", a, cov, a), 0.0))
    b = np.einsum("mki,mki->mk", a, mu) + radius_m + kappa_row * sig
    margin = np.where(active[:, None], np.einsum("mki,ki->mk", a, p_bar) - b, np.inf)
    mo = obstacle_slots
    if mo and obstacles:
        o_normal, o_offset, _ = obstacle_rows(obstacles, p_bar, cfg, obstacle_radius_m, z_now[:2])
    else:
        o_normal, o_offset = np.zeros((n, mo, 2)), np.full((n, mo), -np.inf)
    offset = np.where(active[:, None], b, -np.inf)
    return Linearised(a_k, b_k, c_k, p_bar, a, offset, margin, o_normal, o_offset)


def row_kappa(cfg: MPCConfig, n_active: int) -> float:
    """The back-off per chance-constraint row: delta per row, or delta / (active pedestrians) per
    row when the step's risk is shared over the pedestrians (union bound); with a K-mode mixture
    each mode's row gets delta / K, so a pedestrian's mode risks sum to its delta."""
    delta = cfg.delta / cfg.modes
    if cfg.risk == "union" and n_active > 0:
        peds = max(n_active // cfg.modes, 1)
        return kappa(delta / peds)
    return kappa(delta)


def chance_margin(
    path: np.ndarray, mu: np.ndarray, cov: np.ndarray, kap: float, radius_m: float, eps: float = 0.0
) -> np.ndarray:
    """The exact (nonlinear) chance-constraint value without slack, ``(S, N)`` metres (>= 0:
    satisfied): ``||p - mu|| - r - kap sqrt(a' Sigma a)`` with ``a`` along ``p - mu``.

    ``path (N, 2)`` planned positions at the MPC's steps; ``mu (S, N, 2)``, ``cov (S, N, 2, 2)``
    the slots as :func:`obstacles` gives them. ``eps`` smooths both square roots at zero, as the
    IPOPT reference's constraint rows do (0: the plain value).
    """
    d = path[None] - mu
    dist = np.sqrt((d**2).sum(-1) + eps)
    a = d / np.maximum(dist, 1e-9)[..., None]
    var = np.maximum(np.einsum("sni,snij,snj->sn", a, cov, a), 0.0)
    return dist - radius_m - kap * np.sqrt(var + eps)
