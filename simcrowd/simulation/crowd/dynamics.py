"""The simulated crowd against pedestrian dynamics: the fundamental diagram and bottleneck flow.

Two laboratory settings, each a scenario with ``[[obstacles]]`` walls, driven by the crowd classes
of :mod:`simcrowd.simulation.crowd.state` with no robot:

- **Fundamental diagram.** A corridor (walls along both sides) closed on itself: whoever walks out
  at one end walks in at the other, so the density stays what it was set to. Everyone walks the
  same way (uni-directional flow, the standard setting), at a preferred speed drawn from the
  recordings (:func:`simcrowd.simulation.crowd.people.draw_walking_speeds`). After a warm-up the
  mean speed along the corridor and the density are measured in a measurement area in its middle,
  and the speed is compared with Weidmann's fundamental diagram (Weidmann, "Transporttechnik der
  Fussgänger", Schriftenreihe des IVT Nr. 90, ETH Zürich, 1993):
  ``v(rho) = 1.34 (1 - exp(-1.913 (1/rho - 1/5.4)))`` m/s, rho in ped/m^2 (v0 = 1.34 m/s, gamma =
  1.913 ped/m^2, rho_max = 5.4 ped/m^2), evaluated at the measured density.
- **Bottleneck.** A waiting crowd in a room in front of a wall with an opening of width ``b``; its
  flow ``J`` (ped/s) through the opening, counted at the far face of the wall between the 10th and
  the last-but-tenth passage, and the specific flow ``J_s = J / b`` (ped/(m s)). Published figures:
  Seyfried et al., "New insights into pedestrian flow through bottlenecks", Transportation
  Science 43(3):395-406, 2009: the flow grows linearly with the width over their widths 0.8-1.2 m,
  the specific flow about 1.9 ped/(m s) (a reading of their plot of flow against width, not a value
  stated in a table); Kretz, Grünebohm and Schreckenberg, "Experimental study of pedestrian flow
  through a bottleneck", J. Stat. Mech. (2006) P10014: the specific flow falls with the width while
  only one person at a time passes and is constant beyond; over 0.4-1.2 m their total flow rises
  from about 1.3 to 2.5 ped/s and the specific flow of the wider openings is about 1.7-2.0 ped/(m s)
  (readings of their plots, not checked here against the paper's tables). The target band is
  that of Seyfried et al.; widths beyond 1.2 m are measured but no published figure above is held
  to them.

- **Counter-flow through a door.** Two groups in a hallway, one on each side of a wall with a
  door, each heading for the far side at once: how many get through within the time limit. A
  door narrower than two people abreast is passed in single file; without a rule for who goes
  first both sides push in and jam it (:func:`simcrowd.simulation.crowd.walls.yield_at_passages`).

The crowd keeps clear of the walls itself (it is handed the scenario's obstacles); each run
reports the deepest any pedestrian was inside one (``max_overlap_m``, at most 1 cm by the crowd's
guarantee). Neither setting changes any crowd parameter: the speeds, passing distances, headways
and avoidance are those the crowd has from the recordings and the published measurements.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from simcrowd.core.errors import ConfigError
from simcrowd.core.obstacles import Obstacle, ObstacleMap
from simcrowd.core.timebase import DT_S, OBS_LEN
from simcrowd.simulation.crowd.people import draw_walking_speeds
from simcrowd.simulation.crowd.state import NEVER, PRE, Crowd, CrowdModel
from simcrowd.simulation.scenario import CrowdSpec, RobotSpec, Scenario

WEIDMANN_V0_M_S = 1.34
WEIDMANN_GAMMA = 1.913  # ped/m^2
WEIDMANN_RHO_MAX = 5.4  # ped/m^2
SEYFRIED_JS = 1.9  # ped/(m s), over widths 0.8-1.2 m (a reading of their plot)
SEYFRIED_WIDTHS_M = (0.8, 1.2)
KRETZ_JS = (1.7, 2.0)  # ped/(m s), the wider openings up to 1.2 m (readings of their plots)
TOLERANCE = 0.25  # the target: within 25 % of the published values
# The disc radius whose densest (hexagonal) packing is Weidmann's jam density, 1 / (2 sqrt(3) r^2):
# the body his diagram implies (0.23 m, about half an adult's shoulder breadth), against the crowd's
# 0.3 m (CrowdNav's humans). The bench measures both; the crowd keeps its own.
JAM_RADIUS_M = math.sqrt(1 / (2 * math.sqrt(3) * WEIDMANN_RHO_MAX))

DENSITIES = (0.25, 0.5, 1.0, 1.5, 2.0, 3.0)  # ped/m^2
WIDTHS_M = (0.8, 1.0, 1.2, 1.6, 2.0)
DOOR_WIDTHS_M = (1.0, 1.2, 1.6)  # single file up to four radii (1.2 m), two abreast beyond
WALL_M = 0.2  # wall thickness
GOAL_AHEAD_M = 10.0  # a corridor walker always heads this far ahead along its lane
SKIP_PASSAGES = 10  # bottleneck passages left out at each end: the start and the last stragglers


def seyfried_covers(width_m: float) -> bool:
    """Whether a bottleneck width lies within Seyfried et al.'s (SEYFRIED_WIDTHS_M)."""
    return SEYFRIED_WIDTHS_M[0] - 1e-9 <= width_m <= SEYFRIED_WIDTHS_M[1] + 1e-9


def weidmann_speed(rho: np.ndarray | float) -> np.ndarray:
    """Weidmann's (1993) walking speed (m/s) at density ``rho`` (ped/m^2); 0 at and above rho_max."""
    r = np.asarray(rho, dtype=np.float64)
    with np.errstate(divide="ignore"):
        v = WEIDMANN_V0_M_S * (1 - np.exp(-WEIDMANN_GAMMA * (1 / r - 1 / WEIDMANN_RHO_MAX)))
    return np.maximum(v, 0.0)


# ---------------------------------------------------------------- the two settings as scenarios


def _scenario(name: str, bounds: tuple, walls: list[Obstacle], start: tuple, goal: tuple) -> Scenario:
    return Scenario(
        name=name,
        robot=RobotSpec(start=start, goal=goal),
        crowd=CrowdSpec(source="social-pec", sampling="mean"),
        bounds=bounds,
        obstacles=tuple(walls),
        description=name,
    )


def corridor_scenario(length_m: float, width_m: float) -> Scenario:
    """A corridor from x = 0 to ``length_m`` between walls along y = 0 and y = ``width_m`` (their
    inner faces). The robot's start and goal only satisfy the scenario's form: no robot walks."""
    t = WALL_M / 2
    walls = [
        Obstacle("wall", points=((0.0, -t), (length_m, -t)), thickness_m=WALL_M),
        Obstacle("wall", points=((0.0, width_m + t), (length_m, width_m + t)), thickness_m=WALL_M),
    ]
    bounds = ((-1.0, -1.0), (length_m + 1.0, width_m + 1.0))
    mid = (length_m / 2, width_m / 2)
    return _scenario(f"corridor-{length_m:g}x{width_m:g}", bounds, walls, mid, (mid[0] + 1, mid[1]))


def bottleneck_scenario(
    width_m: float, *, room_m: tuple[float, float] = (8.0, 8.0), wall_m: float = 0.4, exit_m: float = 6.0
) -> Scenario:
    """A room ``room_m`` (depth, width) from x = -depth to 0, closed at the back and the sides,
    whose front wall (x = 0 to ``wall_m``) has an opening of ``width_m`` centred on y = 0; beyond
    it open floor ``exit_m`` deep."""
    depth, w = room_m
    if not 0 < width_m < w:
        raise ConfigError(f"bottleneck width: expected between 0 and the room's {w:g} m, found {width_m:g}")
    t, h, half = WALL_M / 2, w / 2, width_m / 2
    walls = [
        Obstacle(
            "wall",
            points=((0.0, h + t), (-depth - t, h + t), (-depth - t, -h - t), (0.0, -h - t)),
            thickness_m=WALL_M,
        ),
        Obstacle("box", center=(wall_m / 2, (h + t + half) / 2), size=(wall_m, h + t - half)),
        Obstacle("box", center=(wall_m / 2, -(h + t + half) / 2), size=(wall_m, h + t - half)),
    ]
    bounds = ((-depth - 1.0, -h - 1.0), (wall_m + exit_m, h + 1.0))
    return _scenario(f"bottleneck-{width_m:g}", bounds, walls, (-depth / 2, 0.0), (wall_m + 2.0, 0.0))


def doorway_scenario(width_m: float, *, length_m: float = 10.0, hall_m: float = 4.0) -> Scenario:
    """A hallway ``length_m`` x ``hall_m`` (x from -length/2 to length/2 between walls along its
    sides) split at x = 0 by a wall WALL_M thick with a door ``width_m`` wide centred on y = 0."""
    if not 0 < width_m < hall_m:
        raise ConfigError(f"door width: expected between 0 and the hallway's {hall_m:g} m, found {width_m:g}")
    t, h, half, x = WALL_M / 2, hall_m / 2, width_m / 2, length_m / 2
    walls = [
        Obstacle("wall", points=((-x, h + t), (x, h + t)), thickness_m=WALL_M),
        Obstacle("wall", points=((-x, -h - t), (x, -h - t)), thickness_m=WALL_M),
        Obstacle("box", center=(0.0, (h + half) / 2), size=(WALL_M, h - half)),
        Obstacle("box", center=(0.0, -(h + half) / 2), size=(WALL_M, h - half)),
    ]
    bounds = ((-x - 0.5, -h - 1.0), (x + 0.5, h + 1.0))
    return _scenario(f"doorway-{width_m:g}", bounds, walls, (-x + 1.0, 0.0), (x - 1.0, 0.0))


# ---------------------------------------------------------------- driving a crowd among walls


def _crowd(
    start: np.ndarray,
    goal: np.ndarray,
    speed: np.ndarray,
    *,
    n_ticks: int,
    model: CrowdModel,
    net: Any,
    bounds: np.ndarray,
    radius_m: float,
    obstacles: ObstacleMap,
    rng: np.random.Generator,
    hidden: int = 0,
) -> Crowd:
    """A synthetic crowd of ``start, goal (n, 2)`` walking at ``speed (n,)``, in the world from tick 0
    with straight histories toward their goals; ``hidden`` more slots (the harness's images of
    walkers across a periodic seam) replayed and out of the world until the harness places them."""
    n = len(start)
    u = goal - start
    u /= np.maximum(np.linalg.norm(u, axis=1, keepdims=True), 1e-9)
    back = np.arange(-PRE, 1)[:, None, None] * DT_S
    p = n + hidden
    pos = np.full((PRE + n_ticks, p, 2), np.nan)
    pos[:OBS_LEN, :n] = start[None] + back * speed[None, :, None] * u[None]
    visible = np.zeros(pos.shape[:2], bool)
    visible[:OBS_LEN, :n] = True
    model_from = np.full(p, NEVER, np.int64)
    model_from[:n] = -PRE
    crowd = Crowd(
        np.arange(p, dtype=np.int64),
        pos,
        visible,
        visible.copy(),
        np.vstack([goal, np.zeros((hidden, 2))]),
        model_from,
        np.full(p, NEVER // 2, np.int64),
        bounds,
        radius_m,
        net if model.uses_net else None,
        0.0,  # the mean: the deterministic crowd the shipped scenarios use
        model=model,
        pref_speed=np.concatenate([speed, np.zeros(hidden)]),
        obstacles=obstacles,
    )
    return crowd.reset(rng)


def _overlap(obstacles: ObstacleMap, p: np.ndarray, radius_m: float) -> float:
    """The deepest any disc of ``radius_m`` at ``p (n, 2)`` reaches into an obstacle (m, 0 if none)."""
    if not obstacles or not len(p):
        return 0.0
    return float(max(0.0, radius_m - obstacles.distance(p)[0].min()))


def _place(rng: np.random.Generator, n: int, lo: np.ndarray, hi: np.ndarray, gap_m: float) -> np.ndarray:
    """``n`` points in the box ``lo``-``hi`` on a jittered grid of the box's aspect, at least about
    ``gap_m`` apart where the box allows."""
    size = hi - lo
    cols = max(1, round(math.sqrt(n * size[0] / max(size[1], 1e-9))))
    rows = math.ceil(n / cols)
    while cols * rows < n:
        cols += 1
    cell = size / np.array([cols, rows])
    k = rng.permutation(cols * rows)[:n]
    centre = lo + (np.stack([k % cols, k // cols], 1) + 0.5) * cell
    slack = np.maximum(cell - gap_m, 0.0) / 2
    return centre + rng.uniform(-1, 1, (n, 2)) * slack


@dataclass(frozen=True)
class CorridorResult:
    """One corridor run: the ``density`` set (ped/m^2), the ``measured_density`` and mean speed along
    the corridor ``speed_m_s`` in the measurement area, Weidmann's speed at the measured density,
    the pedestrians' mean preferred speed, and ``max_overlap_m`` (see the module docstring)."""

    density: float
    n_peds: int
    measured_density: float
    speed_m_s: float
    weidmann_m_s: float
    pref_speed_m_s: float
    max_overlap_m: float

    @property
    def rel_error(self) -> float:
        return self.speed_m_s / self.weidmann_m_s - 1 if self.weidmann_m_s > 0 else math.nan


def corridor_run(
    density: float,
    *,
    net: Any,
    model: CrowdModel | None = None,
    length_m: float = 26.0,
    width_m: float = 4.0,
    measure_m: float = 6.0,
    warmup_s: float = 20.0,
    measure_s: float = 30.0,
    seed: int = 0,
    radius_m: float = 0.3,
) -> CorridorResult:
    """Uni-directional flow in the periodic corridor of :func:`corridor_scenario` at ``density``.

    Walkers within the crowd's sight of a seam (the avoidance's range, Social-PEC's context) see
    the images of those across it, so the seam is not an edge of the crowd."""
    if density <= 0 or density >= WEIDMANN_RHO_MAX:
        raise ConfigError(f"corridor density: expected in (0, {WEIDMANN_RHO_MAX}) ped/m^2, found {density:g}")
    model = model or CrowdModel()
    sc = corridor_scenario(length_m, width_m)
    walls = sc.obstacle_map
    rng = np.random.default_rng([seed, 33])
    n = max(2, round(density * length_m * width_m))
    margin = radius_m + 0.02
    start = _place(rng, n, np.array([0.0, margin]), np.array([length_m, width_m - margin]), 2 * radius_m)
    speed = draw_walking_speeds(n, rng)
    goal = start + np.array([GOAL_AHEAD_M, 0.0])
    warm, meas = round(warmup_s / DT_S), round(measure_s / DT_S)
    n_ticks = warm + meas + 2
    band = max(model.avoidance.range_m, 4.0)  # 4 m: Social-PEC's context radius
    inf = np.array([[-np.inf] * 2, [np.inf] * 2])
    crowd = _crowd(start, goal, speed, n_ticks=n_ticks, model=model, net=net, bounds=inf,
                   radius_m=radius_m, obstacles=walls, rng=rng, hidden=2 * n)  # fmt: skip
    real, left, right = np.arange(n), np.arange(n, 2 * n), np.arange(2 * n, 3 * n)
    shift = np.array([length_m, 0.0])
    x0, x1 = (length_m - measure_m) / 2, (length_m + measure_m) / 2
    speeds, counts, overlap = [], [], 0.0
    for k in range(n_ticks - 1):
        i = PRE + k
        rows = slice(0, i + 1)
        crowd.goal[real] = crowd.pos[i, real] + [GOAL_AHEAD_M, 0.0]
        for img, s in ((left, -shift), (right, shift)):
            crowd.pos[rows, img] = crowd.pos[rows, real] + s
            crowd.known[rows, img] = crowd.known[rows, real]
            x = crowd.pos[i, img, 0]
            crowd.visible[i, img] = (x > -band) & (x < length_m + band)
        p0 = crowd.pos[i, real].copy()
        crowd.step(None)
        p1 = crowd.pos[i + 1, real]
        overlap = max(overlap, _overlap(walls, p1, radius_m))
        if k >= warm:
            v = (p1 - p0) / DT_S
            mid = (p1[:, 0] + p0[:, 0]) / 2
            inside = (mid >= x0) & (mid < x1)
            speeds.append(v[inside, 0])
            counts.append(int(inside.sum()))
        # Across a seam: the walker and its whole history move by one corridor length.
        for sel, s in ((p1[:, 0] >= length_m, -shift), (p1[:, 0] < 0, shift)):
            j = real[sel]
            crowd.pos[: i + 2, j] += s
    v_all = np.concatenate(speeds) if speeds else np.zeros(0)
    rho = float(np.mean(counts)) / (measure_m * width_m) if counts else math.nan
    return CorridorResult(
        density=float(density),
        n_peds=n,
        measured_density=rho,
        speed_m_s=float(v_all.mean()) if len(v_all) else math.nan,
        weidmann_m_s=float(weidmann_speed(rho)),
        pref_speed_m_s=float(speed.mean()),
        max_overlap_m=overlap,
    )


@dataclass(frozen=True)
class BottleneckResult:
    """One bottleneck run: ``width_m``, the waiting crowd's size, those who passed, the flow (ped/s)
    and specific flow (ped/(m s)) between the SKIP_PASSAGES-th first and last passages,
    ``max_overlap_m`` (see the module docstring), and what sets the flow: ``opening_speed_m_s``, the
    median speed of those inside the opening, and ``passage_spacing_m``, that speed over the flow
    (in single file, how far apart successive passers walk through it)."""

    width_m: float
    n_peds: int
    passed: int
    flow_per_s: float
    specific_flow: float
    max_overlap_m: float
    opening_speed_m_s: float
    passage_spacing_m: float

    @property
    def rel_error(self) -> float:
        return self.specific_flow / SEYFRIED_JS - 1

    @property
    def covered(self) -> bool:
        """Whether Seyfried et al.'s widths cover this one."""
        return seyfried_covers(self.width_m)


def bottleneck_run(
    width_m: float,
    *,
    net: Any,
    model: CrowdModel | None = None,
    n_peds: int = 80,
    room_m: tuple[float, float] = (8.0, 8.0),
    wall_m: float = 0.4,
    time_limit_s: float = 120.0,
    seed: int = 0,
    radius_m: float = 0.3,
) -> BottleneckResult:
    """``n_peds`` people waiting in the room of :func:`bottleneck_scenario`, packed toward the
    opening, all heading for the far side of the opening at once."""
    if n_peds < 2 * SKIP_PASSAGES + 2:
        raise ConfigError(
            f"bottleneck crowd: expected at least {2 * SKIP_PASSAGES + 2} people, found {n_peds}"
        )
    model = model or CrowdModel()
    sc = bottleneck_scenario(width_m, room_m=room_m, wall_m=wall_m)
    walls = sc.obstacle_map
    rng = np.random.default_rng([seed, 34])
    depth, w = room_m
    margin = radius_m + 0.05
    # Waiting: packed at about 2 ped/m^2 against the front wall, as far back as that takes.
    fill = min(depth - margin, n_peds / (2.0 * (w - 2 * margin)))
    lo, hi = np.array([-fill, -w / 2 + margin]), np.array([-margin, w / 2 - margin])
    start = _place(rng, n_peds, lo, hi, 2 * radius_m)
    speed = draw_walking_speeds(n_peds, rng)
    # Beyond the bounds: people leave the world there, past the opening.
    exit_goal = np.array([wall_m + 6.0 + 5.0, 0.0])
    goal = np.broadcast_to(exit_goal, (n_peds, 2)).copy()
    n_ticks = round(time_limit_s / DT_S) + 2
    bounds = np.array(sc.bounds, dtype=np.float64)
    crowd = _crowd(start, goal, speed, n_ticks=n_ticks, model=model, net=net, bounds=bounds,
                   radius_m=radius_m, obstacles=walls, rng=rng)  # fmt: skip
    passed_at = np.full(n_peds, np.nan)
    overlap = 0.0
    speeds: list[np.ndarray] = []
    for k in range(n_ticks - 1):
        i = PRE + k
        if not crowd.visible[i].any():
            break
        x_before = crowd.pos[i, :, 0].copy()
        crowd.step(None)
        inside = (x_before >= 0) & (x_before <= wall_m) & (np.abs(crowd.pos[i, :, 1]) < width_m / 2)
        inside &= crowd.visible[i + 1]
        speeds.append(np.linalg.norm(crowd.pos[i + 1, inside] - crowd.pos[i, inside], axis=1) / DT_S)
        overlap = max(overlap, _overlap(walls, crowd.pos[i + 1, crowd.visible[i + 1]], radius_m))
        x_after = crowd.pos[i + 1, :, 0]
        crossed = np.isnan(passed_at) & (x_before < wall_m) & (x_after >= wall_m)
        # Linear within the tick: the time the disc's centre crossed the wall's far face.
        f = (wall_m - x_before[crossed]) / np.maximum(x_after[crossed] - x_before[crossed], 1e-9)
        passed_at[crossed] = (k + f) * DT_S
    t = np.sort(passed_at[np.isfinite(passed_at)])
    if len(t) > 2 * SKIP_PASSAGES + 1:
        a, b = t[SKIP_PASSAGES - 1], t[-SKIP_PASSAGES]
        n_between = len(t) - 2 * SKIP_PASSAGES + 1
        flow = (n_between - 1) / (b - a) if b > a else math.nan
    else:
        flow = math.nan
    inside_speed = np.concatenate(speeds) if speeds else np.zeros(0)
    opening_speed = float(np.median(inside_speed)) if len(inside_speed) else math.nan
    return BottleneckResult(
        width_m=float(width_m),
        n_peds=n_peds,
        passed=len(t),
        flow_per_s=float(flow),
        specific_flow=float(flow / width_m),
        max_overlap_m=overlap,
        opening_speed_m_s=opening_speed,
        passage_spacing_m=float(opening_speed / flow) if flow > 0 else math.nan,
    )


@dataclass(frozen=True)
class DoorwayResult:
    """One counter-flow run: the door's ``width_m``, the walkers on each side, how many reached the
    far side within the time limit, the time the last of them took (NaN if any did not), and
    ``max_overlap_m`` (see the module docstring)."""

    width_m: float
    n_peds: int
    reached: int
    last_s: float
    max_overlap_m: float

    @property
    def reached_share(self) -> float:
        return self.reached / self.n_peds


def doorway_run(
    width_m: float,
    *,
    net: Any,
    model: CrowdModel | None = None,
    per_side: int = 6,
    length_m: float = 10.0,
    hall_m: float = 4.0,
    time_limit_s: float = 40.0,
    seed: int = 0,
    radius_m: float = 0.3,
) -> DoorwayResult:
    """``per_side`` walkers on each side of the door of :func:`doorway_scenario`, spread over the
    half of the hallway from 1 m before the door to 0.5 m before its end, each heading for the
    mirror image of its start on the other side, all at once."""
    model = model or CrowdModel()
    sc = doorway_scenario(width_m, length_m=length_m, hall_m=hall_m)
    walls = sc.obstacle_map
    rng = np.random.default_rng([seed, 35])
    x, h, margin = length_m / 2, hall_m / 2, radius_m + 0.05
    west = _place(
        rng, per_side, np.array([-x + 0.5, -h + margin]), np.array([-1.0, h - margin]), 2 * radius_m
    )
    east = _place(rng, per_side, np.array([1.0, -h + margin]), np.array([x - 0.5, h - margin]), 2 * radius_m)
    start = np.vstack([west, east])
    goal = start * np.array([-1.0, 1.0])
    n = len(start)
    speed = draw_walking_speeds(n, rng)
    n_ticks = round(time_limit_s / DT_S) + 2
    bounds = np.array(sc.bounds, dtype=np.float64)
    crowd = _crowd(start, goal, speed, n_ticks=n_ticks, model=model, net=net, bounds=bounds,
                   radius_m=radius_m, obstacles=walls, rng=rng)  # fmt: skip
    overlap, left_at = 0.0, np.full(n, np.nan)
    for k in range(n_ticks - 1):
        i = PRE + k
        if not crowd.visible[i].any():
            break
        crowd.step(None)
        here = crowd.visible[i + 1]
        overlap = max(overlap, _overlap(walls, crowd.pos[i + 1, here], radius_m))
        # Leaving the world on the far side: at the goal, or past the hallway's end.
        gone = crowd.visible[i] & ~here & np.isnan(left_at)
        far = np.sign(crowd.pos[i + 1, :, 0]) == np.sign(goal[:, 0])
        left_at[gone & far] = (k + 1) * DT_S
    reached = np.isfinite(left_at)
    return DoorwayResult(
        width_m=float(width_m),
        n_peds=n,
        reached=int(reached.sum()),
        last_s=float(left_at.max()) if reached.all() else math.nan,
        max_overlap_m=overlap,
    )


def pedestrian_dynamics(
    *,
    net: Any,
    densities: Sequence[float] = DENSITIES,
    widths_m: Sequence[float] = WIDTHS_M,
    door_widths_m: Sequence[float] = DOOR_WIDTHS_M,
    model: str = "reactive",
    seeds: Sequence[int] = (0,),
    door_seeds: Sequence[int] | None = None,
    **options: Any,
) -> dict[str, list[dict[str, float]]]:
    """``{"corridor": [...], "bottleneck": [...], "doorway": [...]}``: one row per density and per
    width, averaged over ``seeds`` (the doorway over ``door_seeds``, default ``seeds``: a few seconds a
    run, and a door either clears or jams, so one seed says little; its rows add ``all_through``, the
    share of runs in which everyone reached the far side). ``options``: ``corridor_*``,
    ``bottleneck_*`` and ``doorway_*`` keywords of the three runs."""
    m = CrowdModel(model)
    corr = {k.removeprefix("corridor_"): v for k, v in options.items() if k.startswith("corridor_")}
    neck = {k.removeprefix("bottleneck_"): v for k, v in options.items() if k.startswith("bottleneck_")}
    door = {k.removeprefix("doorway_"): v for k, v in options.items() if k.startswith("doorway_")}
    out: dict[str, list[dict[str, float]]] = {"corridor": [], "bottleneck": [], "doorway": []}
    for rho in densities:
        runs = [corridor_run(rho, net=net, model=m, seed=s, **corr) for s in seeds]
        row = _mean_rows([dataclasses.asdict(r) for r in runs])
        row["weidmann_m_s"] = float(weidmann_speed(row["measured_density"]))
        row["rel_error"] = row["speed_m_s"] / row["weidmann_m_s"] - 1 if row["weidmann_m_s"] > 0 else math.nan
        out["corridor"].append(row)
    for b in widths_m:
        runs_b = [bottleneck_run(b, net=net, model=m, seed=s, **neck) for s in seeds]
        row = _mean_rows([dataclasses.asdict(r) for r in runs_b])
        row["rel_error"] = row["specific_flow"] / SEYFRIED_JS - 1
        row["covered"] = float(runs_b[0].covered)
        out["bottleneck"].append(row)
    for b in door_widths_m:
        runs_d = [
            doorway_run(b, net=net, model=m, seed=s, **door)
            for s in (seeds if door_seeds is None else door_seeds)
        ]
        row = _mean_rows([dataclasses.asdict(r) for r in runs_d])
        row["reached_share"] = float(np.mean([r.reached_share for r in runs_d]))
        row["all_through"] = float(np.mean([r.reached == r.n_peds for r in runs_d]))
        row["runs"] = float(len(runs_d))
        out["doorway"].append(row)
    return out


def _mean_rows(rows: list[dict[str, float]]) -> dict[str, float]:
    """The runs' mean of each field over the runs that have it (NaN: none), but the deepest overlap of
    any of them."""

    def mean(xs: list[float]) -> float:
        finite = [x for x in xs if math.isfinite(x)]
        return float(np.mean(finite)) if finite else math.nan

    out = {k: mean([r[k] for r in rows]) for k in rows[0]}
    out["max_overlap_m"] = max(r["max_overlap_m"] for r in rows)
    return out


# ---------------------------------------------------------------- tables and the plot


def format_dynamics(result: dict[str, list[dict[str, float]]]) -> str:
    """The two comparisons as fixed-width tables."""
    lines = [
        "fundamental diagram (uni-directional, periodic corridor) against Weidmann (1993):",
        f"{'rho set':>8s}{'rho measured':>14s}{'speed m/s':>11s}{'Weidmann':>10s}{'error':>8s}"
        f"{'overlap m':>11s}",
    ]
    for r in result["corridor"]:
        lines.append(
            f"{r['density']:>8.2f}{r['measured_density']:>14.2f}{r['speed_m_s']:>11.2f}"
            f"{r['weidmann_m_s']:>10.2f}{r['rel_error']:>+8.0%}{r['max_overlap_m']:>11.3f}"
        )
    lines += [
        "",
        f"bottleneck flow against Seyfried et al. (2009), J_s about {SEYFRIED_JS} ped/(m s) over 0.8-1.2 m:",
        f"{'width m':>8s}{'passed':>8s}{'J ped/s':>9s}{'J_s ped/(m s)':>15s}{'error':>8s}{'overlap m':>11s}",
    ]
    for r in result["bottleneck"]:
        err = f"{r['rel_error']:>+8.0%}" if r["covered"] else f"{'(n/a)':>8s}"
        lines.append(
            f"{r['width_m']:>8.2f}{r['passed']:>8.0f}{r['flow_per_s']:>9.2f}{r['specific_flow']:>15.2f}"
            f"{err}{r['max_overlap_m']:>11.3f}"
        )
    lines += ["", "counter-flow through a door (walkers from both sides at once):",
              f"{'width m':>8s}{'walkers':>9s}{'reached':>9s}{'all through':>13s}{'last s':>8s}"
              f"{'overlap m':>11s}"]  # fmt: skip
    for r in result.get("doorway", []):
        lines.append(
            f"{r['width_m']:>8.2f}{r['n_peds']:>9.0f}{r['reached']:>9.1f}{r['all_through']:>13.0%}"
            f"{r['last_s']:>8.1f}{r['max_overlap_m']:>11.3f}"
        )
    return "\n".join(lines)


def plot_dynamics(result: dict[str, list[dict[str, float]]], path: Any) -> None:
    """Speed against density beside Weidmann's curve, and specific flow against width beside the
    published band."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    ax = axes[0]
    rho = np.linspace(0.1, WEIDMANN_RHO_MAX, 200)
    ax.plot(rho, weidmann_speed(rho), "k", lw=2, label="Weidmann (1993)")
    ax.fill_between(rho, (1 - TOLERANCE) * weidmann_speed(rho), (1 + TOLERANCE) * weidmann_speed(rho),
                    color="grey", alpha=0.2, label="±25 %")  # fmt: skip
    c = result["corridor"]
    ax.plot([r["measured_density"] for r in c], [r["speed_m_s"] for r in c], "o-", label="simulated")
    ax.set_xlabel("density (ped/m²)")
    ax.set_ylabel("mean speed along the corridor (m/s)")
    ax.set_ylim(0, 1.6)
    ax.legend()
    ax = axes[1]
    b = result["bottleneck"]
    ax.axhspan(
        (1 - TOLERANCE) * SEYFRIED_JS, (1 + TOLERANCE) * SEYFRIED_JS, xmin=0, xmax=1, color="grey", alpha=0.2
    )
    ax.hlines(SEYFRIED_JS, *SEYFRIED_WIDTHS_M, color="k", lw=2, label="Seyfried et al. (2009), ±25 %")
    ax.fill_between([0.8, 1.2], *KRETZ_JS, color="tab:orange", alpha=0.3, label="Kretz et al. (2006), read")
    ax.plot([r["width_m"] for r in b], [r["specific_flow"] for r in b], "o-", label="simulated")
    ax.set_xlabel("bottleneck width (m)")
    ax.set_ylabel("specific flow (ped/(m s))")
    ax.set_ylim(0, 3.5)
    ax.legend()
    fig.suptitle("the simulated crowd against pedestrian dynamics")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
