"""Whether a scenario can be solved at all: a search for a contact-free way to the goal.

The robot keeps its own limits and knows exactly where every pedestrian will be:

- limits: forward only (the robot parameters allow no reverse, and the planners drive forward
  only); each wheel within ``max_wheel_speed_rad_s`` and ramping at most ``max_wheel_accel_rad_s2``
  toward its command, as the runner's :func:`~simcrowd.simulation.robots.diff_drive.wheel_ramp` does, with
  commands clipped as :func:`~simcrowd.simulation.robots.diff_drive.clip_command` clips them (so speed <=
  ``max_speed_m_s``, acceleration <= ``max_accel_m_s2``, turn rate <= ``max_turn_rate_rad_s`` and
  less the faster it drives); the robot's centre stays inside the scenario's bounds (for a
  replay, the area where people were recorded walking);
- contact: a centre distance below ``robot.radius_m + crowd.radius_m`` at any moment, checked
  exactly for the straight motion of both over each 0.1 s (pedestrians move linearly between
  their 0.4 s ticks; the robot's arc over 0.1 s is taken as its chord, a few millimetres off).
  The search keeps ``SearchConfig.margin_m`` (5 cm) more than that, and reaches ``margin_m``
  inside the goal tolerance: the wheels in MuJoCo lag the ideal ramp by 1-4 cm over an episode
  and the runner sees the goal only at control steps, so without it a witness path played open
  loop in the runner grazed someone in 3 of the shipped replays (with it, none; set 0 for the
  bare definition);
- static obstacles: the robot's centre keeps its radius (plus ``SearchConfig.margin_m``) from every
  obstacle along each 0.1 s chord, and the heuristic measures the way to the goal along the
  shortest route around them (a :class:`~simcrowd.core.roadmap.Roadmap`, on a grid computed once);
- knowledge: the pedestrians' positions over time from the crowd. Replayed pedestrians do not
  depend on the robot. Simulated ones (source "social-pec", and "hand-over" near the robot) do:
  for them the crowd is stepped with the robot standing at its start throughout, the best
  estimate available without knowing the robot's way, and the result says so
  (``crowd_estimated``).

The search is a weighted A* in time, one step per 0.4 s tick: a node is (x, y, heading, wheel
speeds, tick); control primitives (speed command brake / slower / keep / faster / top speed, x
yaw-rate command up to 1.6 rad/s, within the robot's limit) are held for 0.4 s and checked against
every pedestrian that could come near (a conservative pre-filter), all at once (numpy over nodes,
primitives and pedestrians: no Python loop over pedestrians), in batches of the best ``batch``
nodes. The cost is the time; the heuristic is the time to the goal at top speed plus the time to
speed up and to turn toward it, weighted by ``weight``; a state cell (position, heading, speed,
tick) is entered once, and ``max_nodes`` bounds the work. The first primitive to come within
``goal_tolerance_m`` of the goal before the time limit ends it; that time to the goal is found,
so an upper bound on the best. When the node budget runs out first, a beam search over ticks that
keeps the nodes farthest from everyone asks whether the robot can stay clear at all.

A feasible result is a witness (:func:`check_scenario` returns its path). An infeasible one means
this bounded search found no way, so it says from when ("no survivors": the first moment after
which no node stayed clear; otherwise the moment from which no node got closer to the goal) and
which pedestrian stopped the most nodes around then.
"""

from __future__ import annotations

import heapq
import math
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from simcrowd.core.errors import ConfigError
from simcrowd.core.roadmap import roadmap_of
from simcrowd.core.types import EpisodeLog
from simcrowd.prediction.data import DT_S, OBS_LEN
from simcrowd.simulation.crowd import Crowd
from simcrowd.simulation.episode import EpisodeResult
from simcrowd.simulation.metrics import CAUSES, contact_onsets, goal_reached
from simcrowd.simulation.metrics.geometry import interior_closest_sq
from simcrowd.simulation.metrics.registry import Avoidability
from simcrowd.simulation.prepare import prepare
from simcrowd.simulation.robots.diff_drive import DiffDriveParams, make_robot, unicycle_step, wrap_angle
from simcrowd.simulation.scenario import Scenario

SAMPLE_DT_S = 0.1  # contact and goal checks
SAMPLES = round(DT_S / SAMPLE_DT_S)  # per primitive (4)
SUBSTEPS = 2  # integration steps per sample (0.05 s)
ROUTE_CELL_M = 0.25  # the grid of route lengths the heuristic reads around obstacles
PROGRESS_TOL_M = 0.1  # "stalled": the closest approach to the goal stays within this of its best
BLAME_WINDOW_S = 2.0  # the blocking pedestrian is counted over this long around the moment
REASONS = {
    "goal": "reached the goal",
    "no survivors": "no way stays clear past that moment",
    "stalled": "searched through: no way gets closer to the goal after that moment",
    "node budget": "no way closer to the goal after that moment within the node budget",
}


@dataclass(frozen=True)
class SearchConfig:
    """The search's knobs.

    ``speed_steps``: speed commands as multiples of one primitive's full speed change
    (``max_accel_m_s2 * 0.4 s``) from the current speed (-inf brakes to a stop, +inf asks for the
    top speed); ``turn_rates_rad_s``: yaw-rate commands (both scaled down together when a wheel
    would pass its limit). A state cell is ``cell_m`` x ``cell_m`` x ``2 pi / heading_bins`` x
    ``speed_bin_m_s`` x one tick. ``weight``: the heuristic's weight (1: plain A*, larger: greedier);
    ``batch``: nodes expanded together; ``max_nodes``: nodes the goal search expands before giving
    up (a robot that must wait out a stream of people at a doorway or a passage spends tens of
    thousands of nodes on the waits). The survival search (after a failed goal search) keeps
    ``survival_beam`` nodes per tick, at most ``per_cell`` per position cell. ``margin_m``: kept
    clear beyond contact, and reached inside the goal tolerance (at most half of it), for the
    simulator's tracking (module docstring).
    """

    speed_steps: tuple[float, ...] = (-math.inf, -0.5, 0.0, 0.5, math.inf)
    turn_rates_rad_s: tuple[float, ...] = (-1.6, -0.6, 0.0, 0.6, 1.6)
    cell_m: float = 0.2
    heading_bins: int = 16
    speed_bin_m_s: float = 0.2
    weight: float = 2.0
    batch: int = 32
    max_nodes: int = 80_000
    per_cell: int = 2
    survival_beam: int = 200
    margin_m: float = 0.05


@dataclass(frozen=True)
class FeasibilityResult:
    """What the search found for one scenario.

    ``path (N, 4)``: ``(t_s, x_m, y_m, yaw_rad)`` every 0.1 s from t = 0, to the goal when
    feasible, else to the end of the node that came closest to the goal. ``commands (K, 2)``: the
    ``(v_m_s, w_rad_s)`` command held over each 0.4 s of it (from t = 0.4 k), within the wheel
    limits, that drives it with the wheels ramping as the runner ramps them. ``time_to_goal_s``: when
    the path reaches the goal (None when infeasible). ``deepest_t_s``: the latest time any node
    survived to. ``reason``: "goal"; "no survivors" (every node was caught by t = ``deepest_t_s``);
    "stalled" (nodes survive, up to the time limit, but none after ``blocked_from_s`` gets within
    ``PROGRESS_TOL_M`` closer to the goal than ``closest_to_goal_m``; the state space was searched
    through); "node budget" (``max_nodes`` spent first; ``blocked_from_s`` as for "stalled").
    ``blocked_from_s``: for a failure, the first moment after which no node survived ("no
    survivors") or got closer to the goal (otherwise). ``blocking_pedestrian``: the id of the
    pedestrian that stopped the most nodes (those that would have come closer to the goal, unless
    none survived) in the ``BLAME_WINDOW_S`` before that moment and after it; None when
    pedestrians stopped none (bounds, time limit). ``crowd_estimated``: the crowd reacts to the
    robot, so its future was estimated with the robot standing at its start.
    """

    scenario: str
    file: Path | None
    feasible: bool
    time_to_goal_s: float | None
    path: np.ndarray
    commands: np.ndarray
    nodes_expanded: int
    deepest_t_s: float
    reason: str
    blocked_from_s: float | None
    blocking_pedestrian: int | None
    closest_to_goal_m: float
    crowd_estimated: bool
    wall_s: float = 0.0
    notes: tuple[str, ...] = field(default=())

    def summary(self) -> str:
        """``ok  12.4 s to the goal`` or ``INFEASIBLE from t = 8.4 s (pedestrian 37)``."""
        est = "  [crowd estimated with the robot standing at its start]" if self.crowd_estimated else ""
        if self.feasible:
            return f"ok  {self.time_to_goal_s:.1f} s to the goal{est}"
        who = (
            "no pedestrian" if self.blocking_pedestrian is None else f"pedestrian {self.blocking_pedestrian}"
        )
        return f"INFEASIBLE from t = {self.blocked_from_s:.1f} s ({who}){est}"

    def explain(self) -> str:
        """Who and why, for a failure: ``pedestrian 37 blocks most often; no way outlives t``."""
        who = (
            "no pedestrian blocks (bounds or time limit)"
            if self.blocking_pedestrian is None
            else f"pedestrian {self.blocking_pedestrian} blocks most often"
        )
        why = REASONS.get(self.reason, self.reason)
        return f"{who}; {why}; closest {self.closest_to_goal_m:.2f} m to the goal"

    def to_dict(self) -> dict[str, object]:
        """JSON-ready fields (the path as a list of [t, x, y, yaw] rows)."""
        return {
            "scenario": self.scenario,
            "file": None if self.file is None else str(self.file),
            "feasible": self.feasible,
            "time_to_goal_s": self.time_to_goal_s,
            "nodes_expanded": self.nodes_expanded,
            "deepest_t_s": self.deepest_t_s,
            "reason": self.reason,
            "blocked_from_s": self.blocked_from_s,
            "blocking_pedestrian": self.blocking_pedestrian,
            "closest_to_goal_m": self.closest_to_goal_m,
            "crowd_estimated": self.crowd_estimated,
            "wall_s": self.wall_s,
            "notes": list(self.notes),
            "path": np.round(self.path, 4).tolist(),
            "commands": np.round(self.commands, 4).tolist(),
        }


# --------------------------------------------------------------------------- pieces


def segment_contacts(robot: np.ndarray, peds: np.ndarray, radius_m: float) -> np.ndarray:
    """Contact ``(..., S, Q)`` of robot paths ``robot (..., S + 1, 2)`` with pedestrians
    ``peds (..., S + 1, Q, 2)`` at the same sample times (leading axes broadcast): whether the
    centre distance drops below ``radius_m`` on segment ``s`` (samples ``s`` to ``s + 1``), both
    moving straight and uniformly over it. A pedestrian absent (NaN) at one end of a segment is
    checked at the other end only; absent at both, never."""
    r2 = radius_m * radius_m
    d0 = robot[..., :-1, None, :] - peds[..., :-1, :, :]  # (..., S, Q, 2)
    d1 = robot[..., 1:, None, :] - peds[..., 1:, :, :]
    inner, sq = interior_closest_sq(d0[..., 0], d0[..., 1], d1[..., 0], d1[..., 1])
    with np.errstate(invalid="ignore"):  # NaN compares False
        hit = np.einsum("...i,...i->...", d0, d0) < r2
        hit |= np.einsum("...i,...i->...", d1, d1) < r2
    hit[inner] |= sq < r2
    return hit


class _Crowd:
    """The pedestrians per tick interval, the crowd stepped lazily with the robot standing still.

    ``interval(k)``: positions ``(SAMPLES + 1, P, 2)`` at ``k * 0.4 s + 0, 0.1, ..., 0.4 s`` of
    the ``P`` slots present then, their slot indices ``(P,)`` and the longest 0.1 s move [m]."""

    def __init__(self, crowd: Crowd, start: np.ndarray) -> None:
        self.crowd = crowd
        self.track = np.repeat(np.asarray(start, dtype=np.float64)[None], OBS_LEN, axis=0)
        self.offsets = SAMPLE_DT_S * np.arange(SAMPLES + 1)
        self.cache: dict[int, tuple[np.ndarray, np.ndarray, float]] = {}

    def interval(self, k: int) -> tuple[np.ndarray, np.ndarray, float]:
        if k not in self.cache:
            while self.crowd.tick < k + 1:
                self.crowd.step(self.track)
            pos = self.crowd.at_times(k * DT_S + self.offsets)
            slots = np.flatnonzero(np.isfinite(pos[..., 0]).any(axis=0))
            pos = pos[:, slots]
            step = np.hypot(*np.diff(pos, axis=0).transpose(2, 0, 1))
            self.cache[k] = (pos, slots, float(np.nanmax(step, initial=0.0)))
        return self.cache[k]

    def near(self, k: np.ndarray, xy: np.ndarray, reach_m: float) -> tuple[np.ndarray, np.ndarray]:
        """For nodes at ticks ``k (n,)`` and positions ``xy (n, 2)``: the pedestrians that could come
        within ``reach_m`` of them over the interval, ``(n, SAMPLES + 1, Q, 2)`` (NaN padding), and
        their slots ``(n, Q)`` (-1 padding)."""
        picks: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = []  # rows, pos, slots, close
        for tick in np.unique(k):
            rows = np.flatnonzero(k == tick)
            pos, slots, step = self.interval(int(tick))
            d = np.hypot(*(xy[rows, None, None, :] - pos[None]).transpose(3, 0, 1, 2))  # (r, S+1, P)
            with np.errstate(invalid="ignore"):
                close = np.fmin.reduce(d, axis=1) < reach_m + 0.5 * step  # (r, P)
            picks.append((rows, pos, slots[None].repeat(len(rows), 0), close))
        q = max((int(c.sum(1).max(initial=0)) for *_, c in picks), default=0)
        out = np.full((len(k), SAMPLES + 1, q, 2), np.nan)
        out_slots = np.full((len(k), q), -1, np.int64)
        for rows, pos, slots, close in picks:
            order = np.argsort(~close, axis=1, kind="stable")[:, :q]  # the close ones first
            ok = np.take_along_axis(close, order, axis=1)
            cols = order.shape[1]  # fewer than q where fewer are present at this tick
            sel = np.where(ok[:, None, :, None], pos[:, order].transpose(1, 0, 2, 3), np.nan)
            out[rows, :, :cols] = sel
            out_slots[rows, :cols] = np.where(ok, np.take_along_axis(slots, order, axis=1), -1)
        return out, out_slots


def _primitives(
    robot: DiffDriveParams, wheels: np.ndarray, cfg: SearchConfig, reverse: bool = False
) -> np.ndarray:
    """Rim-speed targets ``(n, C, 2)`` [m/s], left and right, of every primitive from rim speeds
    ``wheels (n, 2)``, each command clipped as ``clip_command`` does (one factor on both wheels).
    Forward only unless ``reverse`` (then -inf asks for the top speed backward)."""
    vmax, dv = robot.max_speed_m_s, robot.max_accel_m_s2 * DT_S
    steps = np.array(cfg.speed_steps)
    steps = np.where(np.isfinite(steps), steps, np.sign(steps) * 1e6)
    v_cmd = np.clip(wheels.mean(axis=1)[:, None] + steps * dv, -vmax if reverse else 0.0, vmax)
    v = np.repeat(v_cmd, len(cfg.turn_rates_rad_s), axis=1)  # (n, C)
    w = np.tile(np.array(cfg.turn_rates_rad_s), (len(wheels), len(steps)))
    half = 0.5 * robot.wheel_base_m * w
    peak = np.maximum(np.abs(v - half), np.abs(v + half))
    scale = np.minimum(1.0, vmax / np.maximum(peak, 1e-12))
    return np.stack([(v - half) * scale, (v + half) * scale], axis=-1)


def _rollout(
    robot: DiffDriveParams, pose: np.ndarray, wheels: np.ndarray, target: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Poses ``(m, SAMPLES, 3)`` at 0.1 .. 0.4 s and the end rim speeds ``(m, 2)`` from poses
    ``(m, 3)`` and rim speeds ``(m, 2)`` ramping toward ``target (m, 2)`` at the wheels' limit."""
    a = robot.max_accel_m_s2
    dt = SAMPLE_DT_S / SUBSTEPS
    delta = target - wheels
    out = np.empty((len(pose), SAMPLES, 3))
    p = pose
    for j in range(SAMPLES * SUBSTEPS):
        u = wheels + np.clip(delta, -a * (j + 0.5) * dt, a * (j + 0.5) * dt)  # mid-step speeds
        v = 0.5 * (u[:, 0] + u[:, 1])
        w = (u[:, 1] - u[:, 0]) / robot.wheel_base_m
        p = unicycle_step(p, v, w, dt)
        if (j + 1) % SUBSTEPS == 0:
            out[:, (j + 1) // SUBSTEPS - 1] = p
    return out, wheels + np.clip(delta, -a * DT_S, a * DT_S)


def _cost_to_go(
    robot: DiffDriveParams, pose: np.ndarray, v: np.ndarray, goal: np.ndarray, tol_m: float, w_turn: float
) -> tuple[np.ndarray, np.ndarray]:
    """Estimated time to the goal ``(m,)`` [s] and distance to it ``(m,)`` [m] from poses ``(m, 3)``
    at speeds ``v (m,)``: straight at top speed, plus speeding up and turning toward it."""
    to = goal - pose[:, :2]
    dist = np.hypot(to[:, 0], to[:, 1])
    d = np.maximum(dist - tol_m, 0.0)
    vmax = robot.max_speed_m_s
    turn = np.abs(wrap_angle(np.arctan2(to[:, 1], to[:, 0]) - pose[:, 2])) / w_turn
    speed_up = (vmax - v) ** 2 / (2 * robot.max_accel_m_s2 * vmax)
    return d / vmax + np.where(d > 0, speed_up + turn, 0.0), dist


class _Nodes:
    """Growable node store: pose (x, y, yaw), rim speeds, tick, parent and the primitive's target."""

    def __init__(self, capacity: int = 4096) -> None:
        self.n = 0
        self.pose = np.empty((capacity, 3))
        self.wheels = np.empty((capacity, 2))
        self.target = np.empty((capacity, 2))
        self.tick = np.empty(capacity, np.int64)
        self.parent = np.empty(capacity, np.int64)

    def add(
        self, pose: np.ndarray, wheels: np.ndarray, target: np.ndarray, tick: np.ndarray, parent: np.ndarray
    ) -> np.ndarray:
        m = len(pose)
        while self.n + m > len(self.tick):
            for name in ("pose", "wheels", "target", "tick", "parent"):
                old = getattr(self, name)
                new = np.empty((2 * len(old), *old.shape[1:]), old.dtype)
                new[: self.n] = old[: self.n]
                setattr(self, name, new)
        sl = slice(self.n, self.n + m)
        self.pose[sl], self.wheels[sl], self.target[sl] = pose, wheels, target
        self.tick[sl], self.parent[sl] = tick, parent
        self.n += m
        return np.arange(sl.start, sl.stop)

    def trace(self, robot: DiffDriveParams, node: int) -> tuple[np.ndarray, np.ndarray]:
        """Poses ``(SAMPLES * tick, 3)`` every 0.1 s from 0.1 s to ``node``'s tick, re-driven, and
        the rim-speed targets ``(tick, 2)`` that drove them."""
        chain = []
        while self.parent[node] >= 0:
            chain.append(node)
            node = int(self.parent[node])
        parts = []
        for i in reversed(chain):
            p = int(self.parent[i])
            smp, _ = _rollout(robot, self.pose[p : p + 1], self.wheels[p : p + 1], self.target[i : i + 1])
            parts.append(smp[0])
        targets = self.target[chain[::-1]].reshape(-1, 2)
        return (np.concatenate(parts) if parts else np.zeros((0, 3))), targets


# --------------------------------------------------------------------------- the search


@dataclass
class _Expansion:
    """Every primitive from ``n`` nodes: ``targets (n, C, 2)``, ``samples (n, C, S, 3)`` poses at
    0.1 .. 0.4 s, ``end_wheels (n, C, 2)``, ``clear (n, C, S)`` contact-free and in bounds up to
    each sample, ``stopped_by (n, C)`` the slot of the first pedestrian touched (-1: none) and
    ``clearance (n, C)`` the distance [m] to the nearest pedestrian at the end (capped)."""

    targets: np.ndarray
    samples: np.ndarray
    end_wheels: np.ndarray
    clear: np.ndarray
    stopped_by: np.ndarray
    clearance: np.ndarray


class _Problem:
    """One scenario's search space: robot, pedestrians, bounds, time and the state cells."""

    def __init__(
        self, scenario: Scenario, robot: DiffDriveParams, crowd: Crowd, bounds: np.ndarray, cfg: SearchConfig
    ) -> None:
        self.robot, self.crowd, self.bounds, self.cfg = robot, crowd, bounds, cfg
        self.start = np.asarray(scenario.robot.start, dtype=np.float64)
        self.goal = np.asarray(scenario.robot.goal, dtype=np.float64)
        tol = scenario.robot.goal_tolerance_m
        self.tol_m = max(tol - cfg.margin_m, 0.5 * tol)
        self.limit_s = scenario.time_limit_s
        heading = scenario.robot.start_heading_rad
        if heading is None:
            heading = math.atan2(self.goal[1] - self.start[1], self.goal[0] - self.start[0])
        self.pose0 = np.array([[*self.start, float(wrap_angle(heading))]])
        self.contact_m = robot.radius_m + crowd.radius_m + cfg.margin_m
        self.peds = _Crowd(crowd, self.start)
        self.n_ticks = min(math.ceil(self.limit_s / DT_S - 1e-9), crowd.n_ticks - 1)
        self.w_turn = max(abs(w) for w in cfg.turn_rates_rad_s) or robot.max_turn_rate_rad_s
        self.reach_m = robot.max_speed_m_s * DT_S + self.contact_m
        self.n_cells = np.ceil((bounds[1] - bounds[0]) / cfg.cell_m).astype(np.int64) + 1
        self.n_speeds = math.ceil(robot.max_speed_m_s / cfg.speed_bin_m_s) + 2
        self.obstacles = scenario.obstacle_map
        self.wall_m = robot.radius_m + cfg.margin_m
        self.route: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        if self.obstacles and np.isfinite(bounds).all():
            self.route = self._route_grid(bounds)

    def _route_grid(self, bounds: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The route length left to the goal and the next waypoint at every cell centre of a
        ``ROUTE_CELL_M`` grid over the bounds (NaN where no route is found), and its origin."""
        lo, hi = bounds
        shape = np.ceil((hi - lo) / ROUTE_CELL_M).astype(np.int64) + 1
        gx, gy = np.meshgrid(*(lo[i] + ROUTE_CELL_M * np.arange(shape[i]) for i in (0, 1)), indexing="ij")
        pts = np.stack([gx.ravel(), gy.ravel()], -1)
        road = roadmap_of(self.obstacles, self.wall_m, bounds)
        wp, rest = road.next_waypoints(pts, np.broadcast_to(self.goal, pts.shape))
        rest = np.where(np.isfinite(rest), rest, np.nan)
        return rest.reshape(*shape), wp.reshape(*shape, 2), lo

    def cost_to_go(self, pose: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The heuristic ``(m,)`` [s] and the straight distance to the goal ``(m,)`` [m]; with
        obstacles, the heuristic drives the route (toward its next waypoint, its length left)."""
        h, dist = _cost_to_go(self.robot, pose, v, self.goal, self.tol_m, self.w_turn)
        if self.route is None:
            return h, dist
        rest, wp, origin = self.route
        cell = np.clip(np.rint((pose[:, :2] - origin) / ROUTE_CELL_M).astype(np.int64), 0,
                       np.array(rest.shape) - 1)  # fmt: skip
        length, target = rest[cell[:, 0], cell[:, 1]], wp[cell[:, 0], cell[:, 1]]
        routed = np.isfinite(length) & (length > dist + 1e-6)  # around something: not straight there
        if not routed.any():
            return h, dist
        hr, _ = _cost_to_go(self.robot, pose[routed], v[routed], target[routed], 0.0, self.w_turn)
        to_wp = np.hypot(*(target[routed] - pose[routed, :2]).T)
        extra = (length[routed] - to_wp - self.tol_m) / self.robot.max_speed_m_s  # beyond the waypoint
        h = h.copy()
        h[routed] = hr + np.maximum(extra, 0.0)
        return h, dist

    def expand(self, pose: np.ndarray, wheels: np.ndarray, k: np.ndarray) -> _Expansion:
        targets = _primitives(self.robot, wheels, self.cfg)  # (n, C, 2)
        n, c = targets.shape[:2]
        samples, end = _rollout(self.robot, pose.repeat(c, 0), wheels.repeat(c, 0), targets.reshape(-1, 2))
        samples = samples.reshape(n, c, SAMPLES, 3)
        near, slots = self.peds.near(k, pose[:, :2], self.reach_m)  # (n, S + 1, Q, 2), (n, Q)
        xy = np.concatenate(
            [np.broadcast_to(pose[:, None, None, :2], (n, c, 1, 2)), samples[..., :2]], axis=2
        )
        hit = segment_contacts(xy, near[:, None], self.contact_m)  # (n, C, S, Q)
        seg_hit = hit.any(axis=-1)
        inside = ((samples[..., :2] >= self.bounds[0]) & (samples[..., :2] <= self.bounds[1])).all(axis=-1)
        if self.obstacles:  # each 0.1 s chord against the obstacles grown by the robot's radius and margin
            a, b = xy[:, :, :-1].reshape(-1, 2), xy[:, :, 1:].reshape(-1, 2)
            inside &= ~self.obstacles.blocked(a, b, self.wall_m).reshape(inside.shape)
        clear = ~np.logical_or.accumulate(seg_hit | ~inside, axis=-1)
        stopped_by = np.full((n, c), -1, np.int64)
        if slots.shape[1]:  # the first pedestrian touched on the first segment with contact
            first = seg_hit.argmax(axis=-1)  # (n, C)
            q = np.take_along_axis(hit, first[..., None, None], axis=2)[:, :, 0].argmax(axis=-1)
            stopped_by = np.where(seg_hit.any(axis=-1), np.take_along_axis(slots, q, axis=1), -1)
        gap = np.hypot(*(samples[:, :, None, -1, :2] - near[:, None, -1]).transpose(3, 0, 1, 2))  # (n, C, Q)
        clearance = np.fmin.reduce(gap, axis=-1, initial=self.reach_m)
        return _Expansion(targets, samples, end.reshape(n, c, 2), clear, stopped_by, clearance)

    def position_cells(self, pose: np.ndarray) -> np.ndarray:
        """Position cells ``(m,)`` int64 of poses ``(m, 3)``."""
        cell = np.floor((pose[:, :2] - self.bounds[0]) / self.cfg.cell_m).astype(np.int64)
        return cell[:, 0] * self.n_cells[1] + cell[:, 1]

    def keys(self, pose: np.ndarray, v: np.ndarray, k: np.ndarray) -> np.ndarray:
        """State cells ``(m,)`` int64 of poses ``(m, 3)``, speeds ``(m,)`` and ticks ``(m,)``."""
        cfg = self.cfg
        ih = (
            np.floor((pose[:, 2] + np.pi) * cfg.heading_bins / (2 * np.pi)).astype(np.int64)
            % cfg.heading_bins
        )
        iv = np.round(v / cfg.speed_bin_m_s).astype(np.int64)
        key = (k * self.n_cells[0] * self.n_cells[1] + self.position_cells(pose)) * cfg.heading_bins + ih
        return key * self.n_speeds + iv


@dataclass
class _Outcome:
    reason: str
    expanded: int
    deepest: int  # tick
    path: np.ndarray  # (N, 3) poses at 0.1 s .. (goal, or the node closest to it)
    targets: np.ndarray  # (K, 2) the rim-speed targets held for 0.4 s each along it
    best_d: float
    closest_at: np.ndarray  # (n_ticks + 1,) per tick, the survivors' closest approach to the goal
    blocks: np.ndarray  # (n_ticks + 1, P) children stopped, per tick and slot
    progress_blocks: np.ndarray  # ... of those that would have come closer to the goal than the best


def _tally(blocks: np.ndarray, ex: _Expansion, k: np.ndarray, mask: np.ndarray | None = None) -> None:
    stopped = ex.stopped_by >= 0 if mask is None else (ex.stopped_by >= 0) & mask
    rows, cols = np.nonzero(stopped)
    np.add.at(blocks, (k[rows], ex.stopped_by[rows, cols]), 1)


def _goal_search(pb: _Problem) -> _Outcome:
    """Weighted A* over (state cell, tick) toward the goal, ``batch`` nodes at a time."""
    cfg = pb.cfg
    nodes = _Nodes()
    h0, d0 = pb.cost_to_go(pb.pose0, np.zeros(1))
    nodes.add(pb.pose0, np.zeros((1, 2)), np.zeros((1, 2)), np.zeros(1, np.int64), np.full(1, -1))
    heap: list[tuple[float, int]] = [(cfg.weight * float(h0[0]), 0)]
    seen: set[int] = set()
    blocks = np.zeros((pb.n_ticks + 1, pb.crowd.n_slots), np.int64)
    progress_blocks = np.zeros_like(blocks)
    closest_at = np.full(pb.n_ticks + 1, np.inf)
    closest_at[0] = d0[0]
    best_d, best_node, deepest, expanded = float(d0[0]), 0, 0, 0
    while heap:
        if expanded >= cfg.max_nodes:
            reason = "node budget"
            break
        ids = np.array([heapq.heappop(heap)[1] for _ in range(min(cfg.batch, len(heap)))])
        expanded += len(ids)
        k = nodes.tick[ids]
        ex = pb.expand(nodes.pose[ids], nodes.wheels[ids], k)
        n, c = ex.targets.shape[:2]
        t_s = k[:, None, None] * DT_S + SAMPLE_DT_S * np.arange(1, SAMPLES + 1)  # (n, 1, S)
        gd = np.hypot(ex.samples[..., 0] - pb.goal[0], ex.samples[..., 1] - pb.goal[1])
        at_goal = (gd <= pb.tol_m) & ex.clear & (t_s <= pb.limit_s + 1e-9)
        if at_goal.any():
            hits = np.argwhere(at_goal)  # (h, 3): node, primitive, sample
            r, p, s = hits[int(np.argmin(t_s[hits[:, 0], 0, hits[:, 2]]))]
            before, targets = nodes.trace(pb.robot, int(ids[r]))
            path = np.concatenate([before, ex.samples[r, p, : s + 1]])
            targets = np.concatenate([targets, ex.targets[r, p][None]])
            return _Outcome(
                "goal", expanded, int(k[r]) + 1, path, targets, 0.0, closest_at, blocks, progress_blocks
            )
        end_pose, end_v = ex.samples[:, :, -1].reshape(-1, 3), ex.end_wheels.mean(-1).ravel()
        h, dist = pb.cost_to_go(end_pose, end_v)
        _tally(blocks, ex, k)
        _tally(progress_blocks, ex, k, dist.reshape(n, c) < best_d - 1e-9)
        k_next = np.repeat(k + 1, c)
        live = np.flatnonzero(ex.clear[..., -1].ravel() & (k_next < pb.n_ticks))
        if not len(live):
            continue
        key = pb.keys(end_pose[live], end_v[live], k_next[live])
        _, first_of = np.unique(key, return_index=True)
        fresh = [j for j in np.sort(first_of).tolist() if int(key[j]) not in seen]
        if not fresh:
            continue
        seen.update(int(key[j]) for j in fresh)
        sel = live[fresh]
        new = nodes.add(
            end_pose[sel], ex.end_wheels.reshape(-1, 2)[sel], ex.targets.reshape(-1, 2)[sel], k_next[sel],
            ids[sel // c],
        )  # fmt: skip
        f = k_next[sel] * DT_S + cfg.weight * h[sel]
        for fi, ni in zip(f.tolist(), new.tolist(), strict=True):
            heapq.heappush(heap, (fi, ni))
        deepest = max(deepest, int(k_next[sel].max()))
        np.minimum.at(closest_at, k_next[sel], dist[sel])
        j = int(np.argmin(dist[sel]))
        if dist[sel][j] < best_d:
            best_d, best_node = float(dist[sel][j]), int(new[j])
    else:
        reason = "no survivors" if deepest < pb.n_ticks - 1 else "stalled"
    path, targets = nodes.trace(pb.robot, best_node)
    return _Outcome(reason, expanded, deepest, path, targets, best_d, closest_at, blocks, progress_blocks)


def _survival_search(pb: _Problem) -> tuple[int, int, np.ndarray]:
    """How long the robot can stay clear at all, ignoring the goal: a beam over ticks keeping
    ``survival_beam`` nodes, the farthest from pedestrians, at most ``per_cell`` per position cell.
    Returns the last tick any node survived to, the nodes expanded, and the stopped children per
    tick and slot ``(n_ticks + 1, P)``."""
    cfg = pb.cfg
    blocks = np.zeros((pb.n_ticks + 1, pb.crowd.n_slots), np.int64)
    pose, wheels = pb.pose0, np.zeros((1, 2))
    expanded = 0
    for k in range(pb.n_ticks - 1):
        ks = np.full(len(pose), k)
        ex = pb.expand(pose, wheels, ks)
        expanded += len(pose)
        _tally(blocks, ex, ks)
        live = np.flatnonzero(ex.clear[..., -1].ravel())
        if not len(live):
            return k, expanded, blocks
        end_pose = ex.samples[:, :, -1].reshape(-1, 3)[live]
        end_wheels = ex.end_wheels.reshape(-1, 2)[live]
        order = np.argsort(-ex.clearance.ravel()[live], kind="stable")
        key = pb.keys(end_pose[order], end_wheels[order].mean(-1), np.zeros(len(order), np.int64))
        kept = order[_beam(key, pb.position_cells(end_pose[order]), cfg)]
        pose, wheels = end_pose[kept], end_wheels[kept]
    return pb.n_ticks - 1, expanded, blocks


def _beam(state: np.ndarray, cell: np.ndarray, cfg: SearchConfig) -> np.ndarray:
    """Which of the nodes, best first, with state cells ``state (m,)`` and position cells
    ``cell (m,)`` the survival beam keeps: the first of each state cell, at most ``per_cell`` per
    position cell, ``survival_beam`` in all. Indices, best first."""
    _, first_of = np.unique(state, return_index=True)
    kept = np.sort(first_of)  # one per state cell, the best first
    cs_kept = cell[kept]
    rank = np.zeros(len(kept), np.int64)  # place within its position cell
    by_cell = np.argsort(cs_kept, kind="stable")
    cs = cs_kept[by_cell]
    starts = np.r_[0, np.flatnonzero(np.diff(cs)) + 1]
    rank[by_cell] = np.arange(len(cs)) - np.repeat(starts, np.diff(np.r_[starts, len(cs)]))
    return kept[rank < cfg.per_cell][: cfg.survival_beam]


def _blame(counts: np.ndarray, k_at: int, ids: np.ndarray) -> int | None:
    """The pedestrian id with the most stopped children within ``BLAME_WINDOW_S`` of tick ``k_at``."""
    w = round(BLAME_WINDOW_S / DT_S)
    window = counts[max(k_at - w, 0) : k_at + w + 1].sum(axis=0)
    if not window.any():
        window = counts.sum(axis=0)
    return int(ids[int(np.argmax(window))]) if window.any() else None


def check_scenario(
    scenario: Scenario,
    *,
    seed: int | None = None,
    data_dir: str | os.PathLike[str] | None = None,
    config: SearchConfig | None = None,
) -> FeasibilityResult:
    """Search for a contact-free way from the scenario's start to its goal within its time limit,
    knowing where the pedestrians will be (see the module docstring). ``seed``: the episode seed
    the crowd is built with (default: the scenario's).

    When the goal search fails without having searched its space through, a second search asks
    how long the robot can stay clear at all: if no node outlives some moment, that moment is
    reported ("no survivors"); else the moment the goal search stopped getting closer."""
    t_wall = time.perf_counter()
    cfg = config or SearchConfig()
    seed = scenario.seed if seed is None else seed
    robot, crowd, bounds, _ = prepare(scenario, seed=seed, data_dir=data_dir)
    pb = _Problem(scenario, robot, crowd, bounds, cfg)
    notes: list[str] = []
    if pb.n_ticks * DT_S < pb.limit_s - 1e-9:
        notes.append(f"the crowd covers only {pb.n_ticks * DT_S:.1f} s of the {pb.limit_s:g} s limit")
    out = _goal_search(pb)
    feasible = out.reason == "goal"
    reason, expanded, deepest = out.reason, out.expanded, out.deepest
    blocked_from: float | None = None
    blocker: int | None = None
    if not feasible:
        if reason == "node budget":  # not searched through: can the robot stay clear at all?
            survived, more, survival_blocks = _survival_search(pb)
            expanded += more
            if survived < pb.n_ticks - 1:
                reason = "no survivors"
                blocked_from, blocker = survived * DT_S, _blame(survival_blocks, survived, crowd.ids)
            deepest = max(deepest, survived)
        if reason == "no survivors" and blocked_from is None:
            blocked_from, blocker = deepest * DT_S, _blame(out.blocks, deepest, crowd.ids)
        elif blocked_from is None:  # the first tick whose closest approach came near the best
            k_at = int(np.flatnonzero(out.closest_at <= out.best_d + PROGRESS_TOL_M)[0])
            counts = out.progress_blocks if out.progress_blocks.any() else out.blocks
            blocked_from, blocker = k_at * DT_S, _blame(counts, k_at, crowd.ids)
    times = SAMPLE_DT_S * np.arange(len(out.path) + 1)
    path = np.column_stack([times, np.concatenate([pb.pose0, out.path])])
    v = out.targets.mean(axis=1)
    w = (out.targets[:, 1] - out.targets[:, 0]) / robot.wheel_base_m
    return FeasibilityResult(
        scenario=scenario.name,
        file=scenario.path,
        feasible=feasible,
        time_to_goal_s=round(float(path[-1, 0]), 6) if feasible else None,
        path=path,
        commands=np.column_stack([v, w]),
        nodes_expanded=expanded,
        deepest_t_s=round(float(path[-1, 0]) if feasible else deepest * DT_S, 6),
        reason=reason,
        blocked_from_s=None if blocked_from is None else round(blocked_from, 6),
        blocking_pedestrian=blocker,
        closest_to_goal_m=0.0 if feasible else out.best_d,
        crowd_estimated=crowd.reacts,
        wall_s=time.perf_counter() - t_wall,
        notes=tuple(notes),
    )


# --------------------------------------------------------------------------- one contact


@dataclass(frozen=True)
class Avoidance:
    """Whether the robot could have avoided a contact (:func:`contact_avoidable`).

    ``from_s`` and ``until_s``: the window searched, in episode time (from the log's first
    sample); ``clear_until_s``: how long the best motion stayed clear of everyone (``until_s``
    when ``avoidable``); ``path (N, 3)``: its poses every 0.1 s from ``from_s``.
    """

    avoidable: bool
    from_s: float
    until_s: float
    clear_until_s: float
    path: np.ndarray


def contact_avoidable(
    log: EpisodeLog,
    robot: DiffDriveParams,
    onset_s: float,
    *,
    ped: int | None = None,
    lookback_s: float = 2.0,
    after_s: float = 1.0,
    sensing_radius_m: float = math.inf,
    config: SearchConfig | None = None,
) -> Avoidance:
    """Could any motion within the robot's limits have kept clear of every pedestrian from
    ``lookback_s`` before a contact's onset (``onset_s``, episode time) to ``after_s`` past it?

    The search starts from the logged robot state (pose, measured twist as rim speeds) at the
    latest of the onset minus ``lookback_s``, the log's start and, with ``ped`` (a column of
    ``log.ped_positions``), the moment that pedestrian last came within ``sensing_radius_m``: a
    contact with someone the robot could not yet see is not held against it. The pedestrians are
    the logged ones, so this holds only for a crowd that does not react to the robot (blind
    replay; a crowd that reacts would have moved otherwise), and is refused where the log shows a
    crowd that reacts (a counterfactual crowd, or someone handed over to the model).
    Motions: the survival beam of :func:`check_scenario` (``config``, by default with no margin),
    reversing included (the wheels are symmetric), the robot kept inside ``log.bounds``.
    Pedestrians already in contact at the start are left out (that contact is another one's),
    except ``ped`` when its contact began less than a physics step before the start: that is this
    contact, begun as the pedestrian came into view (or as the log began), so not avoidable.
    """
    if log.reacts:
        raise ConfigError(
            f"{log.scenario}: contact_avoidable: the crowd reacts to the robot, so its logged "
            "future does not say where it would have walked; expected a blind replay"
        )
    cfg = config or SearchConfig(margin_m=0.0)
    t, dt = log.time_s - log.time_s[0], log.physics_dt_s
    from_s = max(onset_s - lookback_s, 0.0)
    if ped is not None and math.isfinite(sensing_radius_m):
        d = np.hypot(*(log.ped_positions[:, ped] - log.robot_pose[:, :2]).T)
        seen = np.flatnonzero((t <= onset_s) & ~(d <= sensing_radius_m))  # NaN (absent): not seen
        if len(seen):
            from_s = max(from_s, float(t[seen[-1]]) + dt)
    s0 = min(round(from_s / dt), len(t) - 1)
    from_s = float(t[s0])
    n_levels = max(1, math.ceil((min(onset_s + after_s, float(t[-1])) - from_s) / DT_S - 1e-9))
    idx = np.minimum(
        s0 + np.round(SAMPLE_DT_S * np.arange(n_levels * SAMPLES + 1) / dt).astype(int), len(t) - 1
    )
    peds = log.ped_positions[idx].copy()  # (J + 1, P, 2), NaN while absent
    contact_m = log.robot_radius_m + log.ped_radius_m + cfg.margin_m
    pose = log.robot_pose[s0][None].astype(np.float64)
    if (
        ped is not None
        and abs(onset_s - from_s) < dt
        and bool(np.hypot(*(peds[0, ped] - pose[0, :2])) < contact_m)
    ):
        return Avoidance(False, from_s, from_s, from_s, pose.copy())
    with np.errstate(invalid="ignore"):
        peds[:, np.hypot(*(peds[0] - pose[0, :2]).T) < contact_m] = np.nan
    v, w = log.robot_twist[s0]
    wheels = np.array([[v - 0.5 * robot.wheel_base_m * w, v + 0.5 * robot.wheel_base_m * w]])
    lo, hi = log.bounds
    reach_m = robot.max_speed_m_s * DT_S + contact_m  # how far a node can come over one level
    levels: list[tuple[np.ndarray, np.ndarray]] = []  # per level: parent of each kept node, its samples
    for k in range(n_levels):
        targets = _primitives(robot, wheels, cfg, reverse=True)
        c = targets.shape[1]
        samples, end = _rollout(robot, pose.repeat(c, 0), wheels.repeat(c, 0), targets.reshape(-1, 2))
        xy = np.concatenate([pose[:, None, :2].repeat(c, 0), samples[..., :2]], axis=1)  # (n c, S + 1, 2)
        window = peds[k * SAMPLES : (k + 1) * SAMPLES + 1]
        hit = segment_contacts(xy, _reachable(window, pose, reach_m)[None], contact_m).any(axis=(-1, -2))
        inside = ((samples[..., :2] >= lo) & (samples[..., :2] <= hi)).all(axis=(-1, -2))
        live = np.flatnonzero(~hit & inside)
        if not len(live):
            return Avoidance(
                False,
                from_s,
                from_s + n_levels * DT_S,
                from_s + k * DT_S,
                _trace(levels, pose0=log.robot_pose[s0]),
            )
        end_pose = samples[live, -1]
        with np.errstate(invalid="ignore"):
            gap = np.fmin.reduce(
                np.hypot(*(end_pose[:, None, :2] - window[-1][None]).transpose(2, 0, 1)), axis=1, initial=10.0
            )
        order = live[np.argsort(-gap, kind="stable")]
        state, cell = _local_cells(samples[order, -1], end[order].mean(-1), pose[0], cfg)
        keep = order[_beam(state, cell, cfg)]
        levels.append((keep // c, samples[keep]))
        pose, wheels = samples[keep, -1], end[keep]
    until = from_s + n_levels * DT_S
    return Avoidance(True, from_s, until, until, _trace(levels, pose0=log.robot_pose[s0]))


AVOIDABLE_MAX_ONSETS = 20  # contacts searched per episode (tens of ms each: bench/avoidability_speed.py)


def measure_avoidability(
    log: EpisodeLog,
    robot: DiffDriveParams,
    *,
    sensing_radius_m: float = math.inf,
    max_onsets: int = AVOIDABLE_MAX_ONSETS,
) -> Avoidability:
    """Which of an episode's contacts the robot could have avoided: the avoidability keys.

    For each contact event (every cause, with pedestrians who appeared beside the robot too: the
    search starts no earlier than when the pedestrian came within ``sensing_radius_m``, so a track
    that begins at the robot is judged on what the robot could see), :func:`contact_avoidable`
    with its defaults (from 2 s before the onset to 1 s after it, no margin). Only the first
    ``max_onsets`` in time order are searched, to bound an episode's cost (a blind replay of a
    robot that stands gets walked into again and again); the rest are counted by cause: avoidable
    when the robot approached (cause "robot" or "both") and the pedestrian had not just appeared
    beside it.

    ``contacts_avoidable``: contacts the robot could have avoided; ``collision_avoidable``: 1.0 if
    any; ``success_no_avoidable_contact``: the goal reached in time (``goal_reached``) with no
    avoidable contact, the headline for blind replay, where people who cannot see the robot walk
    into it. All NaN for a crowd that reacts to the robot (``log.reacts``): its logged future is
    not what it would have done had the robot moved otherwise.
    """
    if log.reacts:
        return Avoidability(math.nan, math.nan, math.nan)
    on = contact_onsets(log)
    by_cause = ~on.appeared_near & (on.cause != CAUSES.index("pedestrian"))
    count = 0
    for i in range(len(on)):
        if i < max_onsets:
            onset_s = float(on.time_s[i] - log.time_s[0])
            found = contact_avoidable(
                log, robot, onset_s, ped=int(on.ped[i]), sensing_radius_m=sensing_radius_m
            )
            count += found.avoidable
        else:
            count += bool(by_cause[i])
    return Avoidability(
        success_no_avoidable_contact=float(goal_reached(log) and count == 0),
        collision_avoidable=float(count > 0),
        contacts_avoidable=float(count),
    )


def add_avoidability(result: EpisodeResult, scenario: Scenario) -> None:
    """Put :func:`measure_avoidability` of ``result``'s episode into its metrics (in place), with the
    scenario's robot and sensing radius; its time counts under ``timings_s["metrics"]`` and in
    ``wall_s``."""
    t0 = time.perf_counter()
    robot = make_robot(scenario.robot.model)
    found = measure_avoidability(result.log, robot, sensing_radius_m=scenario.sensing_radius_m)
    result.metrics.update(found._asdict())
    spent = time.perf_counter() - t0
    result.timings_s["metrics"] = result.timings_s.get("metrics", 0.0) + spent
    result.wall_s += spent


def _reachable(window: np.ndarray, pose: np.ndarray, reach_m: float) -> np.ndarray:
    """The pedestrians of ``window (S + 1, P, 2)`` that some node at ``pose (n, 3)`` could touch
    over it, ``(S + 1, Q, 2)``: those that come within ``reach_m`` (plus their longest step, as they
    move straight between samples) of a node's start. The others cannot, so leaving them out of the
    contact check changes no answer, and most of a recorded scene's slots are far or absent."""
    with np.errstate(invalid="ignore"):  # absent (NaN): no step, never close
        step = np.fmax.reduce(np.hypot(*np.diff(window, axis=0).transpose(2, 0, 1)), axis=None, initial=0.0)
        gap = np.hypot(*(pose[:, None, None, :2] - window[None]).transpose(3, 0, 1, 2))  # (n, S + 1, P)
        close = np.fmin.reduce(gap, axis=(0, 1), initial=np.inf) < reach_m + step
    return window[:, close]


def _local_cells(
    pose: np.ndarray, v: np.ndarray, origin: np.ndarray, cfg: SearchConfig
) -> tuple[np.ndarray, np.ndarray]:
    """State and position cells ``(m,)`` of poses ``(m, 3)`` and speeds ``(m,)`` on a grid around
    ``origin`` (a log's bounds may be infinite, so not on :class:`_Problem`'s grid over them; only
    cells of one level are compared, so any origin will do)."""
    ix, iy = (np.floor((pose[:, :2] - origin[:2]) / cfg.cell_m).astype(np.int64) + 10_000).T
    ih = np.floor((pose[:, 2] + np.pi) * cfg.heading_bins / (2 * np.pi)).astype(np.int64) % cfg.heading_bins
    iv = np.round(v / cfg.speed_bin_m_s).astype(np.int64) + 100
    cell = ix * 20_000 + iy
    return (cell * cfg.heading_bins + ih) * 1000 + iv, cell


def _trace(levels: list[tuple[np.ndarray, np.ndarray]], pose0: np.ndarray) -> np.ndarray:
    """The poses every 0.1 s of the first node kept at the last level, back to the start."""
    parts, node = [], 0
    for parent, samples in reversed(levels):
        parts.append(samples[node])
        node = int(parent[node])
    return np.concatenate([pose0[None], *reversed(parts)]) if parts else pose0[None].copy()
