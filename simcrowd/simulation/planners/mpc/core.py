"""The chance-constrained MPC's one core: everything but the solve.

Both MPCs, the real-time-iteration QP of ``qp.py`` (OSQP) and the nonlinear reference of
``ipopt.py`` (IPOPT), are a :class:`ChanceMPC` with its own :class:`Backend`. The core owns
the step's data (measured state, pedestrian slots, reference, back-off), the guesses that start
each solve, the choice between homotopy candidates, the check of every plan against the exact
chance constraints, the fallback chain and the ``info`` schema. A backend only solves one
problem from one guess: :meth:`Backend.solve`.

Homotopy candidates (T-MPC, de Groot et al. 2024): the first guess is the previous plan shifted
by one control period (on the first step, a heading controller's rollout toward the goal). When
that guess comes within ``HOMOTOPY_RANGE_M`` of a pedestrian's constraint, further guesses pass
the earliest such pedestrians on the other side (a via point beside the pedestrian, the rollout
steered through it). A local solver stays in the homotopy class of its start, so each guess
yields the best plan of its class; the planner takes the cheapest plan that needs no slack within
``evade_within_s``, and keeps the class it is in unless another is ``HYSTERESIS`` cheaper (so it
does not dither between two equal ways round).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any, Protocol

import numpy as np

from simcrowd.core.errors import ConfigError
from simcrowd.core.obstacles import EMPTY, ObstacleMap
from simcrowd.core.timebase import PRED_LEN, interp_uniform
from simcrowd.core.types import Forecast, Observation, PlanResult, PlanStatus
from simcrowd.simulation.planners.mpc.model import (
    NU,
    NZ,
    Limits,
    MPCConfig,
    chance_margin,
    obstacles,
    reference,
    rollout_model,
    row_kappa,
)
from simcrowd.simulation.planners.mpc.risk import AdaptiveRegions, scaled_rows
from simcrowd.simulation.planners.route import route_corners
from simcrowd.simulation.robots.diff_drive import DiffDriveParams, clip_command, wrap_angle

# Which tier gave a plan (``info["tier"]``), in the order they are tried.
TIER_QP, TIER_RELAXED, TIER_PREVIOUS, TIER_EVADE, TIER_LEAST_VIOLATION, TIER_BRAKE, TIER_YIELD = range(7)
HOMOTOPY_RANGE_M = 1.0  # a pedestrian whose constraint margin along the guess is below this conflicts
HOMOTOPY_CLEARANCE_M = 0.3  # the via point's distance beyond the constraint's edge
HYSTERESIS = 0.1  # another class must be this much cheaper (fraction of the cost) to switch to
HOMOTOPY_CLEAR_M = 0.1  # a first plan this far inside every exact constraint needs no other class
# The guess's heading controller: a via point this close counts as passed (the robot heads for the
# next, rather than circling a point its turn rate cannot hit), and a proportional turn rate that
# closes a heading error in about 1 / gain = 0.5 s, well inside the horizon.
STEER_PASSED_M = 0.3
STEER_GAIN_PER_S = 2.0
# Yielding among walls: the spot beside the robot, to the right of its way, it may step aside to
# (at most this far), and the gap it leaves to the wall beyond its obstacle clearance.
YIELD_LATERAL_M = 1.5
YIELD_WALL_GAP_M = 0.05
YIELD_RANGE_M = 4.0  # someone ahead within this (centre distance) is coming: a retreat is before them
YIELD_PASS_WIDTH_M = 0.8  # free width the robot leaves beside it: a walker's 0.5 m and room to pass


@dataclass
class Step:
    """One control step's problem: the measured state ``z_now (5,)``, the last applied input
    ``u_prev (2,)``, the reference ``ref (N, 2)``, the slots ``mu (S, N, 2)``, ``cov (S, N, 2, 2)``,
    ``active (S,)``, the combined radius and the back-off in standard deviations per row; the
    static ``obstacles``, the clearance the plan keeps from them (``obstacle_radius_m``: the
    robot's radius and ``obstacle_margin_m``) and the route's ``corners (K, 2)`` the reference
    follows (the goal last; None without obstacles)."""

    z_now: np.ndarray
    u_prev: np.ndarray
    ref: np.ndarray
    mu: np.ndarray
    cov: np.ndarray
    active: np.ndarray
    radius_m: float
    kappa_row: float
    obstacles: ObstacleMap = EMPTY
    obstacle_radius_m: float = 0.0
    corners: np.ndarray | None = None
    _min_cache: dict[bytes, float] = field(default_factory=dict, init=False, repr=False, compare=False)

    def margin(self, path: np.ndarray) -> np.ndarray:
        """The exact chance constraints along ``path (N, 2)``, ``(S_active, N)`` metres."""
        a = self.active
        return chance_margin(path, self.mu[a], self.cov[a], self.kappa_row, self.radius_m)

    def margin_min(self, path: np.ndarray) -> float:
        """The smallest exact constraint value on ``path``; +inf without pedestrians (remembered
        per path: the choice between candidates and the returned plan's info both ask)."""
        key = np.ascontiguousarray(path, dtype=np.float64).tobytes()
        if key not in self._min_cache:
            self._min_cache[key] = float(self.margin(path).min()) if self.active.any() else math.inf
        return self._min_cache[key]

    def obstacle_margin_min(self, path: np.ndarray) -> float:
        """The smallest clearance of ``path (N, 2)`` from the obstacles beyond ``obstacle_radius_m``
        (the exact distance, not the half-planes); +inf without obstacles."""
        if not self.obstacles:
            return math.inf
        return float(self.obstacles.distance(path)[0].min()) - self.obstacle_radius_m


# A backend's plan that ran out of iterations this close to feasible (m, or m/s) is used, marked
# inaccurate: it bounds the worst-case solve time, and the core checks the exact constraints anyway.
ACCEPT_PRIMAL_RESIDUAL = 0.05


@dataclass
class Guess:
    """Where a solve starts: states ``z (N+1, 5)`` and inputs ``u (N, 2)``; ``warm``: the
    backend may start from its duals of the last plan taken (the guess is that plan, shifted)."""

    z: np.ndarray
    u: np.ndarray
    warm: bool = False


@dataclass
class Solution:
    """A backend's plan: states ``z (N+1, 5)``, inputs ``u (N, 2)``, slacks ``slack (N, S)``;
    ``accurate`` False when the solver stopped early but nearly feasible; ``duals`` are the
    backend's own, handed back to it when the plan is taken (:meth:`Backend.taken`)."""

    z: np.ndarray
    u: np.ndarray
    slack: np.ndarray
    accurate: bool
    iterations: int
    duals: Any = None
    evade: bool = False


class Backend(Protocol):
    """The solve of one problem: track the reference, or, with ``evade``, pull each planned
    position toward ``step.ref`` with weight ``w_evade`` and no terminal weight; the chance rows
    and their exact slack penalty are the same. None when the solver gives no usable plan."""

    def solve(self, step: Step, guess: Guess, *, evade: bool = False) -> Solution | None: ...

    def taken(self, solution: Solution | None) -> None:
        """The plan the robot follows (its duals start the next warm solve); None: none."""

    def reset(self) -> None: ...


def plan_cost(
    cfg: MPCConfig, step: Step, z: np.ndarray, u: np.ndarray, slack: np.ndarray, *, evade: bool = False
) -> float:
    """The objective of a plan, as every backend minimises it (constants included, so plans from
    different guesses compare): tracking, or with ``evade`` the evasive problem's (the pull toward
    ``step.ref`` at ``w_evade`` with no terminal weight, the pedestrians' slacks weighted by how
    soon each step comes, ``evade_slack_scale``)."""
    e = z[1:, :2] - step.ref
    du = np.diff(np.vstack([step.u_prev[None], u]), axis=0)
    walls = slack[:, cfg.slots :]
    if walls.size:  # the obstacle rows' slack, at its own weight
        slack = slack[:, : cfg.slots]
        extra = cfg.w_obstacle_slack * (cfg.w_slack1 * walls.sum() + cfg.w_slack2 * (walls**2).sum())
    else:
        extra = 0.0
    if evade:
        scale = evade_slack_scale(cfg)[:, None]
        return extra + float(
            cfg.w_evade * (e**2).sum()
            + cfg.w_u * (u**2).sum()
            + cfg.w_du * (du**2).sum()
            + (scale * (cfg.w_slack1 * slack + cfg.w_slack2 * slack**2)).sum()
        )
    return extra + float(
        cfg.w_ref * (e**2).sum()
        + cfg.w_terminal * (e[-1] ** 2).sum()
        + cfg.w_u * (u**2).sum()
        + cfg.w_du * (du**2).sum()
        + cfg.w_slack1 * slack.sum()
        + cfg.w_slack2 * (slack**2).sum()
    )


def simulate(z0: np.ndarray, u: np.ndarray, dt_s: float) -> np.ndarray:
    """States ``(N+1, 5)`` from ``z0`` under inputs ``u (N, 2)`` (the casadi model, rolled out)."""
    z = np.asarray(rollout_model(dt_s, len(u))(z0, u.T)).T
    return np.vstack([np.asarray(z0, dtype=np.float64)[None], z])


def _rk4(x: float, y: float, th: float, v: float, w: float, a: float, al: float, dt: float) -> tuple:
    """The model's RK4 step on plain floats (:func:`~simcrowd.simulation.planners.mpc.model.step_numpy`,
    without its array overhead: guesses roll it out in the planning loop)."""
    h = dt / 2
    v2, w2 = v + h * a, w + h * al
    t1, t2 = th, th + h * w
    t3 = th + h * w2
    v4, w4 = v + dt * a, w + dt * al
    dx = (v * math.cos(t1) + 2 * v2 * math.cos(t2) + 2 * v2 * math.cos(t3) + v4 * math.cos(th + dt * w2)) / 6
    dy = (v * math.sin(t1) + 2 * v2 * math.sin(t2) + 2 * v2 * math.sin(t3) + v4 * math.sin(th + dt * w2)) / 6
    return x + dt * dx, y + dt * dy, th + dt * (w + 2 * w2 + 2 * w2 + w4) / 6, v4, w4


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


def steer(z0: np.ndarray, targets: list[tuple[float, np.ndarray]], lim: Limits, dt_s: float, n: int) -> Guess:
    """A dynamically consistent guess: a heading controller drives the model through
    ``targets`` (``(time s, point)``, the last held), each target left when its time has passed
    or the robot is within ``STEER_PASSED_M`` of it, slowing down to stop at the last one."""
    # Plain floats throughout (numpy scalars would dominate the loop); the arrays are filled once.
    times = [float(t) for t, _ in targets]
    points = [(float(p[0]), float(p[1])) for _, p in targets]
    gx, gy = points[-1]
    last = len(targets) - 1
    v_max, a_max, w_max, alpha_max = lim.v_max, lim.a_max, lim.w_max, lim.alpha_max
    x, y, th, v, w = (float(c) for c in z0)
    zs, us = [], []
    i = 0
    for k in range(n):
        while i < last and (
            k * dt_s >= times[i] or math.hypot(points[i][0] - x, points[i][1] - y) < STEER_PASSED_M
        ):
            i += 1
        tx, ty = points[i]
        err = wrap_angle(math.atan2(ty - y, tx - x) - th)
        dist = math.hypot(gx - x, gy - y) if i == last else math.inf
        v_des = min(v_max, math.sqrt(2 * a_max * dist)) * max(math.cos(err), 0.0)
        w_des = min(max(STEER_GAIN_PER_S * err, -w_max), w_max)
        a = min(max((v_des - v) / dt_s, -a_max), a_max)
        al = min(max((w_des - w) / dt_s, -alpha_max), alpha_max)
        us.append((a, al))
        x, y, th, v, w = _rk4(x, y, th, v, w, a, al, dt_s)
        zs.append((x, y, th, v, w))
    z = np.empty((n + 1, NZ))
    z[0] = z0
    z[1:] = zs
    return Guess(z, np.array(us, dtype=np.float64).reshape(n, NU))


def homotopy_guesses(
    step: Step, first: Guess, goal: np.ndarray, lim: Limits, cfg: MPCConfig, count: int
) -> list[Guess]:
    """Up to ``count`` guesses in other homotopy classes than ``first``: the i-th flips the side
    on which the plan passes the conflicting pedestrians named by i's bits (the earliest conflict
    is bit 0), keeping the other conflicts on ``first``'s side."""
    if count <= 0 or not step.active.any():
        return []
    path = first.z[1:, :2]
    margin = step.margin(path)  # (A, N)
    near = margin.min(axis=1) < HOMOTOPY_RANGE_M
    if not near.any():
        return []
    mu, cov = step.mu[step.active], step.cov[step.active]
    onset = np.where(near, np.argmax(margin < HOMOTOPY_RANGE_M, axis=1), cfg.horizon)
    conflicts = [int(j) for j in np.argsort(onset, kind="stable")[: int(near.sum())]]
    bits = min(len(conflicts), max(1, math.ceil(math.log2(count + 1))))
    conflicts = conflicts[:bits]
    z0 = step.z_now
    heading = goal - z0[:2]
    heading = heading / max(float(np.hypot(*heading)), 1e-9)
    left = np.array([-heading[1], heading[0]])
    vias = []
    for j in conflicts:
        k = int(np.argmin(margin[j]))  # where the guess comes closest to pedestrian j
        side = 1.0 if float(left @ (path[k] - mu[j, k])) >= 0 else -1.0
        sigma = math.sqrt(max(float(left @ cov[j, k] @ left), 0.0))
        reach = step.radius_m + step.kappa_row * sigma + HOMOTOPY_CLEARANCE_M
        vias.append((k, side, mu[j, k], reach))
    out = []
    for i in range(1, min(count, 2**bits - 1) + 1):
        targets = []
        for b, (k, side, centre, reach) in enumerate(vias):
            s = -side if (i >> b) & 1 else side
            targets.append(((k + 1) * cfg.dt_s, centre + s * reach * left))
        targets.sort(key=lambda t: t[0])
        # Past the pedestrians, along the route (its corners are left within STEER_PASSED_M).
        rest = [(math.inf, goal)] if step.corners is None else [(math.inf, c) for c in step.corners]
        out.append(steer(z0, [*targets, *rest], lim, cfg.dt_s, cfg.horizon))
    return out


def evade_targets(step: Step, cfg: MPCConfig, p_bar: np.ndarray) -> np.ndarray:
    """Where the evasive plan pulls each position: ``p_bar (N, 2)`` (the braking rollout) moved
    along the sum of the constraint normals of the rows whose margin there is under
    ``evade_range_m`` (each weighted from 0 at that margin up to 2 at minus it), by up to
    ``trust_m``: a reward for clearance, capped so the solve converges as fast as tracking."""
    if not step.active.any():
        return p_bar.copy()
    mu = step.mu[step.active]
    d = p_bar[None] - mu
    dist = np.linalg.norm(d, axis=-1, keepdims=True)
    normal = np.where(dist > 1e-6, d / np.maximum(dist, 1e-6), np.array([1.0, 0.0]))
    wt = np.clip(1.0 - step.margin(p_bar) / cfg.evade_range_m, 0.0, 2.0)  # (A, N)
    push = np.einsum("mk,mki->ki", wt, normal)
    size = np.linalg.norm(push, axis=1, keepdims=True)
    return p_bar + cfg.trust_m * push / np.maximum(size, 1.0)


def evade_slack_scale(cfg: MPCConfig) -> np.ndarray:
    """``(N,)`` the evasive problem's slack weights per step, relative to the tracking problem's:
    ``exp(-(t_k - dt) / evade_slack_decay_s)``, 1 at the first step. With no safe plan, the rows
    that need slack soonest are the contact to escape; rows seconds ahead are re-planned before
    then, and under a newcomer's spread they outweighed the imminent ones."""
    return np.exp(-cfg.dt_s * np.arange(cfg.horizon) / cfg.evade_slack_decay_s)


@dataclass
class ChanceMPC:
    """The chance-constrained MPC behind the Planner interface; ``backend`` solves.

    ``n_samples``: forecast samples asked of the predictor (0: its deterministic forecast, e.g.
    Social-PEC's mean rollout with its calibrated covariance; K: moment-matched Gaussians of K
    samples). ``config.candidates``: the homotopy candidates solved per step (1: only the
    previous plan's class).

    Each step solves from each candidate guess (see the module docstring). With the exact
    penalty, slack means a problem has no feasible point (``info["infeasible"] = 1``,
    ``info["slack_from_s"]`` the time of the first row that needs more than ``slack_tol_m``). The
    cheapest plan that needs no slack within ``evade_within_s`` is used: SOLVED (or INACCURATE:
    out of iterations but nearly feasible). Otherwise, when the rows have a back-off, the same
    problems with the back-off scaled by ``backoff_relaxed`` are tried (``info["risk_relaxed"] =
    1``: the step's risk is above delta). Otherwise no safe plan exists, and the same goes when
    every solve failed: the shifted previous plan while it still keeps every chance constraint,
    for up to ``fallback_steps`` failed steps in a row (FALLBACK_PREVIOUS, solver failures only);
    else the evasive problem, which maximises clearance within the robot's limits (FALLBACK_BRAKE
    with ``info["evade"] = 1``); else the plan with the least slack (FALLBACK_BRAKE); else braking
    in place (FALLBACK_BRAKE). Among walls, a plan of the QP, the relaxed back-off or evade that
    retreats along the route before people coming (:meth:`_retreat_way`) is replaced by stepping
    aside and standing where there is room (:meth:`_yield`, TIER_YIELD, SOLVED).
    ``info``: ``tier`` (``TIER_*``), ``candidates`` (guesses solved), ``homotopy`` (1: the plan
    came from another class than the previous plan's), ``infeasible``, ``slack_from_s``,
    ``risk_relaxed``, ``solver_failed`` (1: no solve gave a usable plan), ``evade``, ``yield``,
    ``true_constraint_min_m`` (the exact constraint on the returned path, without slack),
    ``cc_*`` (the risk and rows the metrics check the path against) and ``iterations``.
    """

    robot: DiffDriveParams
    control_dt_s: float
    config: MPCConfig = field(default_factory=MPCConfig)
    name: str = "mpc"
    n_samples: int = 0

    def __post_init__(self) -> None:
        cfg = self.config
        span = cfg.horizon * cfg.dt_s
        if not (isinstance(self.control_dt_s, int | float) and 0 < self.control_dt_s <= span):
            raise ConfigError(
                f"{self.name}: control_dt_s: expected a period in (0, {span:g}] s (the "
                f"horizon), found {self.control_dt_s!r}"
            )
        if not (
            isinstance(self.n_samples, int) and not isinstance(self.n_samples, bool) and self.n_samples >= 0
        ):
            raise ConfigError(f"{self.name}: n_samples: expected 0 or more samples, found {self.n_samples!r}")
        self.lim = Limits.of(self.robot, cfg)
        self.backend = self.make_backend()
        self.reset(goal=np.zeros(2), rng=np.random.default_rng(0))

    def make_backend(self) -> Backend:
        raise NotImplementedError

    @property
    def uses_forecast(self) -> bool:
        return True

    def reset(self, *, goal: np.ndarray, rng: np.random.Generator) -> None:
        self.goal = np.asarray(goal, dtype=np.float64)
        self._plan: Solution | None = None  # the plan the robot follows
        self._u_prev = np.zeros(NU)
        self._failures = 0
        self.backend.reset()
        cfg = self.config
        self._regions = (
            AdaptiveRegions(cfg.delta, cfg.adaptive_step, PRED_LEN)
            if cfg.adaptive_step > 0 and cfg.delta > 0
            else None
        )

    # -- the step's data ---------------------------------------------------------------------

    def _step(self, observation: Observation, forecast: Forecast | None) -> tuple[Step, Guess]:
        """The step's problem and the first guess, whose path ranks the pedestrians for the slots."""
        cfg, lim = self.config, self.lim
        v, w = clip_command(self.robot, float(observation.twist[0]), float(observation.twist[1]))
        pose = observation.pose
        z_now = np.array([pose[0], pose[1], pose[2], min(max(v, lim.v_min), lim.v_max),
                          min(max(w, -lim.w_max), lim.w_max)])  # fmt: skip
        robot_xy = z_now[:2]
        first = self._first_guess(z_now)
        path = first.z[1:, :2]
        if forecast is not None and observation.history.n_peds:
            now = observation.history.positions[:, -1]
            if cfg.modes > 1 and forecast.samples is not None:  # a mixture: one row per mode
                mean_k, cov_k, weight = forecast.modes(cfg.modes)
                mu, cov, active = obstacles(now, mean_k, cov_k, forecast.dt_s, robot_xy, cfg, weight, path)
            else:
                mu, cov, active = obstacles(
                    now, forecast.mean, forecast.cov, forecast.dt_s, robot_xy, cfg, path=path
                )
        else:
            mu, cov, active = obstacles(np.zeros((0, 2)), np.zeros((0, 1, 2)), np.zeros((0, 1, 2, 2)), 1.0,
                                        robot_xy, cfg)  # fmt: skip
        radius = observation.robot_radius_m + observation.ped_radius_m + cfg.margin_m
        walls = observation.obstacles
        corners = route_corners(walls, observation.robot_radius_m, robot_xy, self.goal) if walls else None
        if forecast is not None and observation.history.n_peds:
            scales = self._regions.scales if self._regions is not None else None
            cov, kap = scaled_rows(cov, active, forecast.law, forecast.dt_s, forecast.horizon, cfg, scales)
        else:
            kap = row_kappa(cfg, int(active.sum()))
        step = Step(z_now, self._u_prev.copy(), reference(robot_xy, self.goal, cfg, lim.v_max, corners), mu,
                    cov, active, radius, kap, walls,
                    observation.robot_radius_m + cfg.obstacle_margin_m, corners)  # fmt: skip
        return step, first

    def _first_guess(self, z_now: np.ndarray) -> Guess:
        """The previous plan one control period on (its heading on the measured yaw's branch),
        starting from ``z_now``; without one, the measured state rolled out with no input (a guess
        toward the goal would run through the pedestrians on the way, and the rows linearised along
        it face each other: infeasible)."""
        cfg = self.config
        n, dt = cfg.horizon, cfg.dt_s
        if self._plan is None:
            u = np.zeros((n, NU))
            return Guess(simulate(z_now, u, dt), u)
        t = np.clip((dt * np.arange(n + 1) + self.control_dt_s) / dt, 0, n)
        z = interp_uniform(self._plan.z, t)
        # The measured yaw is wrapped to [-pi, pi), the plan's heading is continuous: without this
        # the linearisation point jumps by 2 pi between z_0 and z_1 and the solve fails.
        z[:, 2] += 2 * math.pi * round((z_now[2] - z[0, 2]) / (2 * math.pi))
        z[0] = z_now
        u = self._plan.u[np.minimum(t[:-1].astype(np.int64), n - 1)]  # inputs are piecewise constant
        return Guess(z, u, warm=True)

    def _safe_within(self, sol: Solution) -> float:
        """The time (s) of the first row that needs more slack than ``slack_tol_m`` (inf: none)."""
        late = np.flatnonzero((sol.slack > self.config.slack_tol_m).any(axis=1))
        return (late[0] + 1) * self.config.dt_s if len(late) else math.inf

    def _best(
        self,
        step: Step,
        guesses: list[Guess],
        info: dict[str, float],
        more: Callable[[], list[Guess]] | None = None,
    ) -> tuple[Solution | None, Solution | None, bool]:
        """Solve from each guess: ``(the cheapest safe plan, the plan with the least slack, whether
        the safe plan left the first guess's class)``. ``more`` makes the guesses in other classes,
        appended to ``guesses`` after the first solve unless that plan is clear (:meth:`_clear`)."""
        cfg = self.config
        best: tuple[float, Solution, int] | None = None
        least: tuple[float, Solution] | None = None
        i = 0
        while i < len(guesses):
            sol = self.backend.solve(step, guesses[i])
            info["candidates"] = max(info["candidates"], float(i + 1))
            if sol is not None:
                info["iterations"] += sol.iterations
                slack = float(sol.slack.max(initial=0.0))
                if least is None or slack < least[0]:
                    least = (slack, sol)
                if self._safe_within(sol) > cfg.evade_within_s:
                    cost = plan_cost(cfg, step, sol.z, sol.u, sol.slack)
                    cost *= 1.0 - HYSTERESIS if i == 0 else 1.0
                    if best is None or cost < best[0]:
                        best = (cost, sol, i)
            if i == 0 and more is not None:
                if not (cfg.skip_clear_candidates and self._clear(step, best, guesses[0])):
                    guesses.extend(more())
            i += 1
        return (best[1] if best else None), (least[1] if least else None), bool(best and best[2] > 0)

    def _clear(self, step: Step, best: tuple[float, Solution, int] | None, guess: Guess) -> bool:
        """Whether the plan solved from the first guess (``best``, if it came from that guess)
        needs no other class: safe, every exact chance constraint at least ``HOMOTOPY_CLEAR_M``
        clear (no pedestrian shapes it) and every position inside its trust region around
        ``guess`` (not still on its way somewhere)."""
        if best is None or best[2] != 0:
            return False
        path = best[1].z[1:, :2]
        moved = float(np.abs(path - guess.z[1:, :2]).max())
        return moved < 0.99 * self.config.trust_m and step.margin_min(path) >= HOMOTOPY_CLEAR_M

    # -- planning ------------------------------------------------------------------------------

    def plan(self, observation: Observation, forecast: Forecast | None) -> PlanResult:
        t0 = time.perf_counter()
        cfg = self.config
        regions = self._regions
        if regions is not None:  # score the forecasts due now, before this step's scales are used
            hist = observation.history
            seen = (
                np.where(hist.mask[:, -1:], hist.positions[:, -1], np.nan)
                if hist.n_peds
                else np.zeros((0, 2))
            )
            regions.resolve(observation.time_s, observation.ped_ids, seen, 0.5 * self.control_dt_s)
        step, first = self._step(observation, forecast)
        if regions is not None and forecast is not None and len(forecast.mean):
            regions.issue(
                observation.time_s,
                observation.ped_ids,
                forecast.mean,
                forecast.cov,
                forecast.dt_s,
                forecast.law,
            )
        info = {
            "cc_delta": cfg.delta,
            "cc_radius_m": step.radius_m,
            "path_dt_s": cfg.dt_s,
            "cc_slots": float(cfg.max_peds),
            "modes": float(cfg.modes),
            "iterations": 0.0,
            "n_peds": float(step.active.sum()),
            "candidates": 0.0,
            "homotopy": 0.0,
            "infeasible": 0.0,
            "slack_from_s": math.inf,
            "risk_relaxed": 0.0,
            "solver_failed": 0.0,
            "evade": 0.0,
            "yield": 0.0,
        }
        if regions is not None:  # the regions' scale per forecast step, for the in-loop coverage
            info.update({f"cc_scale_{h + 1}": float(c) for h, c in enumerate(regions.scales)})
        guesses = [first]  # the other classes' guesses join after the first solve, if it needs them
        found, least, switched = self._best(
            step,
            guesses,
            info,
            lambda: homotopy_guesses(step, first, self.goal, self.lim, cfg, cfg.candidates - 1),
        )
        if least is not None:
            info["slack_from_s"] = self._safe_within(least) if found is None else self._safe_within(found)
            info["infeasible"] = float((found or least).slack.max(initial=0.0) > cfg.slack_tol_m)
        if found is not None:
            # Feasible, or rows only beyond evade_within_s need slack (say, a growing covariance's
            # back-off far ahead): the plan is used and re-planned before then.
            info["homotopy"] = float(switched)
            return self._take_or_yield(found, step, t0, info, TIER_QP)
        if cfg.backoff_relaxed < 1 and step.kappa_row > 0 and (step.cov[step.active] > 0).any():
            # The risk cannot be met: keep the forecast means clear by a smaller back-off. The
            # step's risk is then more than delta, and it says so.
            step = replace(step, kappa_row=cfg.backoff_relaxed * step.kappa_row)
            relaxed, least_relaxed, switched = self._best(step, guesses, info)
            if relaxed is not None:
                info["risk_relaxed"], info["homotopy"] = 1.0, float(switched)
                return self._take_or_yield(relaxed, step, t0, info, TIER_RELAXED)
            least = least_relaxed or least  # evading keeps the bodies apart, not the full back-off
        # No safe plan: every candidate needs slack within evade_within_s, or every solve failed.
        info["solver_failed"] = float(least is None)
        self._failures += 1
        if least is None and self._plan is not None and self._failures <= cfg.fallback_steps:
            z = simulate(step.z_now, first.u, cfg.dt_s)
            safe = min(step.margin_min(z[1:, :2]), step.obstacle_margin_min(z[1:, :2]))
            if safe >= -cfg.slack_tol_m:  # still safe against the new forecast and the walls
                prev = Solution(z, first.u, np.zeros_like(self._plan.slack), True, 0)
                self.backend.taken(None)
                return self._result(prev, step, t0, info, TIER_PREVIOUS, PlanStatus.FALLBACK_PREVIOUS)
        u_bar = braking_inputs(step.z_now, self.lim, cfg.dt_s, cfg.horizon)
        z_bar = simulate(step.z_now, u_bar, cfg.dt_s)
        evade_step = replace(step, ref=evade_targets(step, cfg, z_bar[1:, :2]))
        evade = self.backend.solve(evade_step, Guess(z_bar, u_bar), evade=True)
        if evade is not None:
            info["evade"] = 1.0
            info["iterations"] += evade.iterations
            return self._take_or_yield(evade, step, t0, info, TIER_EVADE, PlanStatus.FALLBACK_BRAKE)
        if least is not None:
            return self._take(least, step, t0, info, TIER_LEAST_VIOLATION, PlanStatus.FALLBACK_BRAKE)
        return self._brake(step, t0, info)

    # -- yielding among walls ------------------------------------------------------------------

    def _soon(self, sol: Solution) -> np.ndarray:
        """``sol``'s planned positions within ``evade_within_s``, ``(K, 2)``."""
        cfg = self.config
        return sol.z[1 : 1 + max(1, round(cfg.evade_within_s / cfg.dt_s)), :2]

    def _retreat_way(self, step: Step, sol: Solution) -> np.ndarray | None:
        """The route's first leg as a unit vector when ``sol`` goes more than ``yield_retreat_m``
        back along it within ``evade_within_s`` while someone is ahead within YIELD_RANGE_M, among
        walls; else None. People coming the other way in a passage leave no plan that keeps their
        back-off, and the cheapest feasible one drives back ahead of them, for as long as they come."""
        cfg = self.config
        if cfg.yield_retreat_m <= 0 or step.corners is None or not step.obstacles or not step.active.any():
            return None
        way = step.corners[0] - step.z_now[:2]
        length = float(np.hypot(*way))
        if length < 1e-6:
            return None
        way = way / length
        rel = step.mu[step.active, 0] - step.z_now[:2]
        if not ((rel @ way > 0) & (np.hypot(rel[:, 0], rel[:, 1]) < YIELD_RANGE_M)).any():
            return None
        back = float(((self._soon(sol) - step.z_now[:2]) @ way).min())
        return way if back < -cfg.yield_retreat_m else None

    def _yield(self, step: Step, way: np.ndarray, info: dict[str, float]) -> Solution | None:
        """A plan that steps aside to the right of ``way`` (a unit vector), or else to its left, up
        to the wall, and stands, so the people coming pass on its other side (:meth:`_aside`)."""
        right = np.array([way[1], -way[0]])
        return self._aside(step, right, info) or self._aside(step, -right, info)

    def _aside(self, step: Step, side_u: np.ndarray, info: dict[str, float]) -> Solution | None:
        """A plan that steps along ``side_u`` (a unit vector) up to the wall and stands; None where
        the other side leaves people less than YIELD_PASS_WIDTH_M (a passage too narrow for both:
        backing out of it is right), where the step aside would come within a body of a forecast
        mean (no back-off) within ``evade_within_s`` where standing still would not, or where the
        solve fails. It keeps the walls' rows. People who come close to a standing robot do so by
        their own step."""
        cfg, z_now = self.config, step.z_now
        walls, clearance = step.obstacles, step.obstacle_radius_m
        side = float(walls.ray_hits(z_now[None, :2], side_u[None])[0]) - clearance - YIELD_WALL_GAP_M
        if side > YIELD_LATERAL_M:  # no wall beside: open floor, where standing blocks no passage
            return None
        spot = z_now[:2] + max(side, 0.0) * side_u
        if float(walls.ray_hits(spot[None], -side_u[None])[0]) - clearance < YIELD_PASS_WIDTH_M:
            return None
        guess = steer(z_now, [(math.inf, spot)], self.lim, cfg.dt_s, cfg.horizon)
        aside = replace(
            step, ref=np.repeat(spot[None], cfg.horizon, axis=0), active=np.zeros_like(step.active)
        )
        sol = self.backend.solve(aside, guess)
        if sol is None:
            return None
        info["iterations"] += sol.iterations
        soon, a = self._soon(sol), step.active
        bodies = step.radius_m - cfg.margin_m
        mu, cov = step.mu[a, : len(soon)], step.cov[a, : len(soon)]
        clear = chance_margin(soon, mu, cov, 0.0, bodies)
        # Within a body of a forecast mean only where standing still would be as close: stepping
        # aside must not walk into anyone, but a walker heading for where the robot is now (the
        # forecast knows nothing of the walls or the robot) passes a robot at the wall either way.
        stand = chance_margin(np.repeat(z_now[None, :2], len(soon), axis=0), mu, cov, 0.0, bodies)
        walled = step.obstacle_margin_min(sol.z[1:, :2]) < -cfg.slack_tol_m
        if walled or (clear < np.minimum(stand, 0.0)).any():
            return None
        info["yield"] = 1.0
        return sol

    def _take_or_yield(
        self, sol: Solution, step: Step, t0: float, info: dict, tier: int, status: PlanStatus | None = None
    ) -> PlanResult:
        """Take ``sol``, or, when it retreats before people coming (:meth:`_retreat_way`), the plan
        that steps aside (:meth:`_yield`) where there is one."""
        way = self._retreat_way(step, sol)
        if way is not None:
            aside = self._yield(step, way, info)
            if aside is not None:
                return self._take(aside, step, t0, info, TIER_YIELD)
        return self._take(sol, step, t0, info, tier, status)

    def _take(
        self, sol: Solution, step: Step, t0: float, info: dict, tier: int, status: PlanStatus | None = None
    ) -> PlanResult:
        if tier in (TIER_QP, TIER_RELAXED, TIER_YIELD):
            self._failures = 0
        self.backend.taken(sol)
        if status is None:
            status = PlanStatus.SOLVED if sol.accurate else PlanStatus.INACCURATE
        return self._result(sol, step, t0, info, tier, status)

    def _result(
        self, sol: Solution, step: Step, t0: float, info: dict, tier: int, status: PlanStatus
    ) -> PlanResult:
        self._plan = sol
        self._u_prev = sol.u[0].copy()
        info["tier"] = float(tier)
        path = sol.z[1:, :2].copy()
        info["true_constraint_min_m"] = step.margin_min(path)
        info["obstacle_clearance_min_m"] = step.obstacle_margin_min(path)
        slots = self.config.slots  # the pedestrians' slacks, then the obstacle rows'
        slack = np.concatenate([sol.slack[:, :slots][:, step.active], sol.slack[:, slots:]], axis=1)
        used = float(slack.max(initial=0.0)) if (slack > self.config.slack_tol_m).any() else 0.0
        return PlanResult(status, self._command(sol.z, sol.u), path, time.perf_counter() - t0, used, info)

    def _command(self, z: np.ndarray, u: np.ndarray) -> np.ndarray:
        """The plan's speeds after one control period, within the wheel and turn limits."""
        dt, lim = self.control_dt_s, self.lim  # a solver's tolerance may put the plan past its bounds
        v = min(max(z[0, 3] + u[0, 0] * dt, lim.v_min), lim.v_max)
        v, w = clip_command(self.robot, v, min(max(z[0, 4] + u[0, 1] * dt, -lim.w_max), lim.w_max))
        return np.array([v, w])

    def _brake(self, step: Step, t0: float, info: dict[str, float]) -> PlanResult:
        """The last resort when nothing solved: brake at full deceleration."""
        self._plan = None
        self.backend.taken(None)
        info["tier"] = float(TIER_BRAKE)
        z_now = step.z_now
        v = math.copysign(max(abs(z_now[3]) - self.lim.a_max * self.control_dt_s, 0.0), z_now[3])
        path = np.repeat(z_now[None, :2], self.config.horizon, axis=0)
        info["true_constraint_min_m"] = step.margin_min(path)
        info["obstacle_clearance_min_m"] = step.obstacle_margin_min(path)
        self._u_prev = np.zeros(NU)
        return PlanResult(
            PlanStatus.FALLBACK_BRAKE, np.array([v, 0.0]), path, time.perf_counter() - t0, 0.0, info
        )
