"""Scenario files: plain frozen dataclasses read from TOML, validated on load, found by name.

A scenario says which robot goes from where to where, how long it may take, what moves the
pedestrians and at which rates the episode runs. Shipped scenarios live in ``scenarios/`` (the
package ``simcrowd.scenarios``) and are found by file stem; any other file is loaded by path.
"""

from __future__ import annotations

import functools
import itertools
import math
import os
from dataclasses import dataclass, field, fields
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from simcrowd.core.errors import ConfigError, UnknownNameError
from simcrowd.core.obstacles import OBSTACLE_KINDS, Obstacle, ObstacleMap
from simcrowd.core.tables import Table, read_toml
from simcrowd.core.timebase import DT_S, whole_steps
from simcrowd.prediction.data import ALL_SCENES
from simcrowd.prediction.predictors.weights import WEIGHT_NAMES
from simcrowd.simulation.robots.diff_drive import ROBOTS

SOURCES = ("replay", "social-pec", "hand-over")
SPAWNS = ("window", "circle", "corridor", "groups", "routes")
SAMPLING = ("sample", "mean")
# How simulated pedestrians move (simcrowd.simulation.crowd.state): Social-PEC's intent with goal and ORCA
# avoidance, Social-PEC alone, ORCA alone, constant velocity.
CROWD_MODELS = ("reactive", "social-pec", "orca", "cv")
DEFAULT_SCENARIO = "circle-10"
MAX_PEDS = 500  # spawned pedestrians: beyond this one episode's MuJoCo model and crowd get unwieldy
MAX_TIME_LIMIT_S = 3600.0
SUITE_DIR = "suite"  # the benchmark suite's folder of simcrowd.scenarios
MAX_SEED = 2**63 - 1  # seeds are hashed into numpy's SeedSequence and torch's generator (int64)
# 29.8 % of the pedestrians observed at road crossings were distracted (Thompson et al., Injury
# Prevention 19, 2013): the default share of those who notice the robot late or not at all.
INATTENTIVE_SHARE = 0.3
SENSOR_KINDS = ("perfect", "fov", "lidar")
MAX_BEAMS = 4096


@dataclass(frozen=True)
class SensorSpec:
    """What the robot senses people with (:mod:`simcrowd.simulation.sensing`).

    "perfect": everyone within the scenario's ``sensing_radius_m``, through walls and people;
    "fov": everyone within ``range_m`` and ``fov_deg`` (centred on the heading) whose line of sight
    is clear of obstacles and of other people's discs; "lidar": ``beams`` MuJoCo rays over
    ``fov_deg`` up to ``range_m``, ranges with Gaussian noise of ``noise_std_m``, a person seen when
    a beam hits them. ``hold_s``: how long the tracker keeps a person it has lost (fov, lidar).
    ``range_m`` defaults to the scenario's ``sensing_radius_m``.
    """

    kind: str = "perfect"
    range_m: float = 8.0
    fov_deg: float = 360.0
    beams: int = 360
    noise_std_m: float = 0.0
    hold_s: float = 1.0


@dataclass(frozen=True)
class RobotSpec:
    """Robot model by name, start and goal (m); ``start_heading_rad`` None faces the goal;
    ``sensor`` how it senses people (``[robot.sensor]``)."""

    start: tuple[float, float]
    goal: tuple[float, float]
    model: str = "diff-drive"
    start_heading_rad: float | None = None
    goal_tolerance_m: float = 0.3
    sensor: SensorSpec = SensorSpec()


@dataclass(frozen=True)
class Route:
    """One stream of a routes spawn: from ``start`` to ``goal`` (the file's ``from`` and ``to``),
    ``count`` pedestrians, or a ``share`` of the spawn's count, starting and ending within
    ``spread_m`` across the line between them (centred on it)."""

    start: tuple[float, float]
    goal: tuple[float, float]
    share: float | None = None
    count: int | None = None
    spread_m: float = 0.0


@dataclass(frozen=True)
class SpawnSpec:
    """Synthetic pedestrians with a straight 8-step history toward their goal.

    circle: ``count`` on a circle of ``radius_m`` around ``center``, each heading to the opposite
    point; corridor: ``count`` along a corridor of ``length_m`` x ``width_m`` on the x axis around
    ``center``, half each way, entering over ``enter_over_s``; groups: ``count`` pedestrians in
    ``n_groups`` tight groups crossing the robot's path at right angles, each on a line of its own
    or, with ``meet``, in pairs from opposite sides on one line, meeting head-on on it; routes: ``count``
    pedestrians split over ``routes`` (:class:`Route`), each entering at its route's start, over
    ``enter_over_s``. Speeds are drawn from the recordings, or from N(``speed_m_s``,
    ``speed_std_m_s``) clipped to 0.4-2.0 m/s.
    """

    kind: str
    count: int
    radius_m: float = 6.0
    length_m: float = 16.0
    width_m: float = 4.0
    n_groups: int = 2
    meet: bool = False
    center: tuple[float, float] = (0.0, 0.0)
    speed_m_s: float | None = None  # None: drawn from the recordings (simcrowd.simulation.crowd.people)
    speed_std_m_s: float = 0.15
    jitter_m: float = 0.3
    enter_over_s: float = 0.0
    routes: tuple[Route, ...] = ()


@dataclass(frozen=True)
class CrowdSpec:
    """What moves the pedestrians.

    ``source``: "replay" (recorded tracks of ``scene`` from ``start_s``; a scene name of the ETH/UCY
    folder, or any scene file's path ending in .txt, relative to the scenario file), "social-pec" (the model
    moves everyone: from a recorded window when ``spawn.kind == "window"`` — recorded pedestrians
    are replayed for their first 8 steps, then the model takes over, at once for one who comes
    within ``handover_distance_m`` of the robot — or from a synthetic spawn),
    or "hand-over" (replay until the robot comes within ``handover_distance_m`` of a pedestrian,
    which then continues under Social-PEC). ``sampling``: draw each step from Social-PEC's Gaussian
    with the episode's generator (its standard deviations times the checkpoint's calibrated
    ``sample_scale`` times ``noise_scale``), or take its mean.
    ``model``: how simulated pedestrians move, one of ``CROWD_MODELS`` ("reactive": Social-PEC's
    intent, a pull to the goal and ORCA avoidance); ``robot_awareness`` in [0, 1]: their share of
    avoiding the robot (0 ignores it as replayed people do, 0.5 treats it as a pedestrian, 1 gives
    way completely); ``inattentive_share`` in [0, 1]: the share of them who notice the robot late
    or not at all (:mod:`simcrowd.simulation.crowd.people`). ``weights``: the shipped fold to load.
    ``start_s``: seconds into the recording on the replay's clock, 0.4 s per recorded frame as the
    usual ETH/UCY loaders index time, but ETH's real 0.667 s (``data.at_real_speed``; a scene file
    is known by its stem, so ``.../biwi_eth.txt`` is ETH too). Hotel drops frames, so its clock can
    differ from real time.
    """

    source: str
    radius_m: float = 0.3
    scene: str | None = None
    start_s: float = 0.0
    spawn: SpawnSpec | None = None
    sampling: str = "sample"
    noise_scale: float = 1.0
    weights: str = "all"
    handover_distance_m: float = 2.0
    model: str = "reactive"
    robot_awareness: float = 0.5
    inattentive_share: float = INATTENTIVE_SHARE


@dataclass(frozen=True)
class Scenario:
    """One episode's setup. ``bounds`` ((xmin, ymin), (xmax, ymax)) in metres; None takes the
    recorded scene's extent (replay) or a box around everything with a margin (synthetic)."""

    name: str
    robot: RobotSpec
    crowd: CrowdSpec
    time_limit_s: float = 60.0
    physics_dt_s: float | None = None  # None: the robot model's own step
    control_rate_hz: float = 10.0
    sensing_radius_m: float = 8.0
    bounds: tuple[tuple[float, float], tuple[float, float]] | None = None
    obstacles: tuple[Obstacle, ...] = ()
    seed: int = 0
    tags: tuple[str, ...] = ()
    description: str = ""
    path: Path | None = field(default=None, compare=False)

    @functools.cached_property
    def obstacle_map(self) -> ObstacleMap:
        """The scenario's obstacles, ready for queries (one map per scenario: the roadmaps built on
        it are kept with it)."""
        return ObstacleMap(self.obstacles)

    @property
    def uses_data(self) -> bool:
        """Whether the episode needs the ETH/UCY recordings."""
        return self.crowd.scene is not None


# ---------------------------------------------------------------- validation


# The keys each synthetic spawn kind reads beside these (a window takes everything from the scene).
_SPAWN_COMMON = frozenset({"kind", "count", "speed_m_s", "speed_std_m_s", "jitter_m", "enter_over_s"})
_SPAWN_KEYS = {
    "circle": frozenset({"radius_m", "center"}),
    "corridor": frozenset({"length_m", "width_m", "center"}),
    "groups": frozenset({"n_groups", "radius_m", "meet"}),  # placed along the robot's path, not at a centre
    "routes": frozenset({"routes"}),
}
# Common keys a kind does not read: a route's spread_m bounds where its people start and end, and
# an unbounded jitter would put some of them inside a wall beside the route at some seed.
_SPAWN_UNUSED = {"routes": frozenset({"jitter_m"})}


def _route(t: Table) -> Route:
    start, goal = t.get("from", "point"), t.get("to", "point")
    share = t.get("share", "number", None)
    count = t.get("count", "integer", None)
    spread = t.get("spread_m", "number", 0.0)
    t.done()
    if (share is None) == (count is None):
        raise ConfigError(f"{t.where}: key {t.qualified('share')!r}: give a route either share or count")
    if share is not None and share <= 0:
        raise t.fail("share", "a positive number", share)
    if count is not None and not 1 <= count <= MAX_PEDS:
        raise t.fail("count", f"an integer from 1 to {MAX_PEDS}", count)
    if spread < 0:
        raise t.fail("spread_m", "a non-negative number", spread)
    if math.dist(start, goal) < 1.0:  # under a metre nobody walks a route, and no heading is defined
        raise t.fail("to", f"a point at least 1 m from 'from' {list(start)}", list(goal))
    return Route(start, goal, share=share, count=count, spread_m=spread)


def route_counts(spec: SpawnSpec) -> tuple[int, ...]:
    """How many pedestrians each route of a routes spawn gets: its ``count``, or its share of the
    spawn's ``count`` (largest remainders, so they add up)."""
    if not spec.routes or spec.routes[0].count is not None:
        return tuple(int(r.count or 0) for r in spec.routes)
    shares = np.array([float(r.share or 0.0) for r in spec.routes])
    exact = spec.count * shares / shares.sum()
    counts = np.floor(exact).astype(int)
    # Ties go to the earlier route: the split is a function of the file alone.
    order = sorted(range(len(exact)), key=lambda i: (-(exact[i] - counts[i]), i))
    for i in order[: spec.count - int(counts.sum())]:
        counts[i] += 1
    return tuple(int(c) for c in counts)


def _routes(t: Table) -> tuple[tuple[Route, ...], int]:
    """A routes spawn's routes and its whole count (the top-level count with shares, their sum
    with counts)."""
    routes = tuple(_route(r) for r in t.get("routes", "tables", []))
    if not routes:
        raise ConfigError(
            f"{t.where}: key {t.qualified('routes')!r}: a routes spawn needs "
            f"[[{t.qualified('routes')}]] tables (from, to, share or count, spread_m)"
        )
    by_count = [r.count is not None for r in routes]
    if any(by_count) and not all(by_count):
        k = by_count.index(not by_count[0])
        raise ConfigError(
            f"{t.where}: key {t.qualified(f'routes[{k}]')!r}: every route gives a share, or every "
            "route a count, not some of each"
        )
    if all(by_count):
        if "count" in t.data:
            raise ConfigError(
                f"{t.where}: key {t.qualified('count')!r}: the routes give their own counts "
                "(a count here is for routes with shares)"
            )
        return routes, sum(int(r.count or 0) for r in routes)
    if "count" not in t.data:
        raise ConfigError(f"{t.where}: missing key {t.qualified('count')!r}: routes with shares split it")
    return routes, t.get("count", "integer")


def _spawn(t: Table) -> SpawnSpec:
    d = {f.name: f.default for f in fields(SpawnSpec)}
    kind = t.get("kind", "string", choices=SPAWNS)
    routes: tuple[Route, ...] = ()
    if kind == "routes":
        routes, count = _routes(t)
    else:
        count = t.get("count", "integer", 0)
    spec = SpawnSpec(
        kind=kind,
        count=count,
        radius_m=t.positive("radius_m", d["radius_m"]),
        length_m=t.positive("length_m", d["length_m"]),
        width_m=t.positive("width_m", d["width_m"]),
        n_groups=t.get("n_groups", "integer", d["n_groups"]),
        meet=t.get("meet", "boolean", d["meet"]),
        center=t.get("center", "point", d["center"]),
        speed_m_s=t.between("speed_m_s", 0.3, 2.0, d["speed_m_s"]),
        speed_std_m_s=t.get("speed_std_m_s", "number", d["speed_std_m_s"]),
        jitter_m=t.get("jitter_m", "number", d["jitter_m"]),
        enter_over_s=t.get("enter_over_s", "number", d["enter_over_s"]),
        routes=routes,
    )
    t.get("routes", "tables", [])  # read, so a stray routes key is refused below, naming the kind
    t.done()
    if spec.kind == "window" and set(t.data) != {"kind"}:
        extra = sorted(set(t.data) - {"kind"})
        raise ConfigError(
            f"{t.where}: key {t.qualified(extra[0])!r}: a window spawn takes its pedestrians from the scene"
        )
    if spec.kind != "window":
        common = _SPAWN_COMMON - _SPAWN_UNUSED.get(spec.kind, frozenset())
        unused = sorted(set(t.data) - common - _SPAWN_KEYS[spec.kind])
        if unused:
            uses = ", ".join(sorted(_SPAWN_KEYS[spec.kind]))
            raise ConfigError(
                f"{t.where}: key {t.qualified(unused[0])!r}: a {spec.kind} spawn does not use it "
                f"(its own keys: {uses})"
            )
    if spec.kind != "window" and not 1 <= spec.count <= MAX_PEDS:
        raise t.fail("count", f"an integer from 1 to {MAX_PEDS}", spec.count)
    if spec.kind == "groups" and not 1 <= spec.n_groups <= spec.count:
        raise t.fail("n_groups", f"between 1 and count ({spec.count})", spec.n_groups)
    for key in ("speed_std_m_s", "jitter_m", "enter_over_s"):
        if getattr(spec, key) < 0:
            raise t.fail(key, "a non-negative number", getattr(spec, key))
    if "speed_std_m_s" in t.data and spec.speed_m_s is None:
        raise ConfigError(
            f"{t.where}: key {t.qualified('speed_std_m_s')!r}: only with speed_m_s (without it, speeds "
            "are drawn from the recordings)"
        )
    if spec.speed_m_s is not None and spec.speed_m_s - 3 * spec.speed_std_m_s < 0:
        raise t.fail(
            "speed_std_m_s",
            f"at most speed_m_s / 3 = {spec.speed_m_s / 3:.3g} (a normal distribution of speeds with "
            "more spread puts people at negative speeds)",
            spec.speed_std_m_s,
        )
    return spec


# The keys each obstacle kind reads beside ``kind``.
_OBSTACLE_KEYS = {
    "box": ("center", "size", "yaw_deg"),
    "circle": ("center", "radius_m"),
    "wall": ("points", "thickness_m"),
}


def _obstacle(t: Table) -> Obstacle:
    kind = t.get("kind", "string", choices=OBSTACLE_KINDS)
    unused = sorted(set(t.data) - {"kind", *_OBSTACLE_KEYS[kind]})
    if unused:
        raise ConfigError(
            f"{t.where}: key {t.qualified(unused[0])!r}: a {kind} obstacle does not use it "
            f"(its own keys: {', '.join(_OBSTACLE_KEYS[kind])})"
        )
    if kind == "box":
        size = t.get("size", "point")
        if min(size) <= 0:
            raise t.fail("size", "a positive [width, depth] in metres", list(size))
        ob = Obstacle(
            kind, center=t.get("center", "point"), size=size, yaw_deg=t.get("yaw_deg", "number", 0.0)
        )
    elif kind == "circle":
        ob = Obstacle(kind, center=t.get("center", "point"), radius_m=t.between("radius_m", 0, 100.0))
    else:
        points = t.get("points", "points")
        if len(points) < 2:
            raise t.fail("points", "a polyline of at least two points", [list(p) for p in points])
        for a, b in itertools.pairwise(points):
            if math.dist(a, b) <= 0:
                raise t.fail("points", "consecutive points apart (a segment of length 0)", list(a))
        ob = Obstacle(kind, points=points, thickness_m=t.between("thickness_m", 0, 10.0, 0.2))
    t.done()
    return ob


def _check_obstacles(
    where: str, obstacles: tuple[Obstacle, ...], robot: RobotSpec, bounds: tuple | None
) -> None:
    """Each obstacle inside the bounds, the robot's start and goal clear of every one."""
    if not obstacles:
        return
    omap = ObstacleMap(obstacles)
    if bounds is not None:
        lo, hi = np.array(bounds[0]), np.array(bounds[1])
        for i, outline in enumerate(omap.outlines()):
            if not ((outline >= lo - 1e-9).all() and (outline <= hi + 1e-9).all()):
                k = int(omap.piece_of[i])
                raise ConfigError(
                    f"{where}: key 'obstacles[{k}]': the {obstacles[k].kind} reaches outside the bounds "
                    f"{[list(bounds[0]), list(bounds[1])]}"
                )
    radius = ROBOTS[robot.model].radius_m
    for key, p in (("robot.start", robot.start), ("robot.goal", robot.goal)):
        d, _ = omap.piece_distances(np.array([p]))
        k = int(d[0].argmin())
        if d[0, k] < radius:
            i = int(omap.piece_of[k])
            raise ConfigError(
                f"{where}: key {key!r}: {list(p)} is {d[0, k]:.2f} m from obstacles[{i}] "
                f"({obstacles[i].kind}), closer than the robot's radius ({radius:g} m)"
            )


# The keys each sensor kind reads beside ``kind``.
_SENSOR_KEYS = {
    "perfect": (),
    "fov": ("range_m", "fov_deg", "hold_s"),
    "lidar": ("beams", "range_m", "noise_std_m", "fov_deg", "hold_s"),
}
_ALL_SENSOR_KEYS = frozenset(k for keys in _SENSOR_KEYS.values() for k in keys)


def _sensor(t: Table, range_m: float) -> SensorSpec:
    kind = t.get("kind", "string", "perfect", choices=SENSOR_KINDS)
    # Another kind's key is named as such; any other stray key is a typo, which done() names.
    unused = sorted(set(t.data) & _ALL_SENSOR_KEYS - set(_SENSOR_KEYS[kind]))
    if unused:
        own = ", ".join(_SENSOR_KEYS[kind]) or "none: it uses sensing_radius_m"
        raise ConfigError(
            f"{t.where}: key {t.qualified(unused[0])!r}: a {kind} sensor does not use it "
            f"(its own keys: {own})"
        )
    d = SensorSpec()
    spec = SensorSpec(
        kind=kind,
        range_m=t.between("range_m", 0, 100.0, range_m),
        fov_deg=t.between("fov_deg", 0, 360.0, d.fov_deg),
        beams=t.get("beams", "integer", d.beams),
        noise_std_m=t.get("noise_std_m", "number", d.noise_std_m),
        hold_s=t.get("hold_s", "number", d.hold_s),
    )
    t.done()
    if not 1 <= spec.beams <= MAX_BEAMS:
        raise t.fail("beams", f"an integer from 1 to {MAX_BEAMS}", spec.beams)
    for key in ("noise_std_m", "hold_s"):
        if getattr(spec, key) < 0:
            raise t.fail(key, "a non-negative number", getattr(spec, key))
    return spec


def _crowd(t: Table) -> CrowdSpec:
    d = {f.name: f.default for f in fields(CrowdSpec)}
    source = t.get("source", "string", choices=SOURCES)
    scene = t.get("scene", "string", None)
    if scene is not None and not scene.endswith(".txt") and scene not in ALL_SCENES:
        raise ConfigError(
            f"{t.where}: key 'pedestrians.scene': {UnknownNameError('scene', scene, ALL_SCENES)}, "
            "or a path to a scene file ending in .txt"
        )
    spawn_t = t.get("spawn", "table", None)
    spawn = _spawn(spawn_t) if spawn_t is not None else None
    spec = CrowdSpec(
        source=source,
        radius_m=t.between("radius_m", 0.05, 1.0, d["radius_m"]),
        scene=scene,
        start_s=t.get("start_s", "number", d["start_s"]),
        spawn=spawn,
        sampling=t.get("sampling", "string", d["sampling"], choices=SAMPLING),
        noise_scale=t.positive("noise_scale", d["noise_scale"]),
        weights=t.get("weights", "string", d["weights"], choices=WEIGHT_NAMES),
        handover_distance_m=t.positive("handover_distance_m", d["handover_distance_m"]),
        model=t.get("model", "string", d["model"], choices=CROWD_MODELS),
        robot_awareness=t.get("robot_awareness", "number", d["robot_awareness"]),
        inattentive_share=t.get("inattentive_share", "number", d["inattentive_share"]),
    )
    t.done()
    for key in ("robot_awareness", "inattentive_share"):
        if not 0.0 <= getattr(spec, key) <= 1.0:
            raise t.fail(key, "a number in [0, 1]", getattr(spec, key))
    for key in ("model", "robot_awareness", "inattentive_share", "weights", "sampling", "noise_scale"):
        if key in t.data and source == "replay":
            raise ConfigError(
                f"{t.where}: key 'pedestrians.{key}': replayed pedestrians follow their recording "
                "(only for source = 'social-pec' or 'hand-over')"
            )
    if "noise_scale" in t.data and spec.sampling != "sample":
        raise ConfigError(
            f"{t.where}: key 'pedestrians.noise_scale': only for sampling = 'sample' "
            f"(sampling = {spec.sampling!r} walks each step's mean)"
        )
    needs_scene = source in ("replay", "hand-over") or (spawn is not None and spawn.kind == "window")
    if needs_scene and scene is None:
        raise ConfigError(f"{t.where}: key 'pedestrians.scene': {source!r} needs a recorded scene")
    if source == "social-pec" and spawn is None:
        raise ConfigError(f"{t.where}: key 'pedestrians.spawn': 'social-pec' needs a spawn table")
    if source != "social-pec" and spawn is not None:
        raise ConfigError(f"{t.where}: key 'pedestrians.spawn': only 'social-pec' spawns pedestrians")
    if scene is not None and not needs_scene:
        raise ConfigError(f"{t.where}: key 'pedestrians.scene': a synthetic spawn uses no recorded scene")
    window = source == "social-pec" and spawn is not None and spawn.kind == "window"
    if "handover_distance_m" in t.data and source != "hand-over" and not window:
        raise ConfigError(
            f"{t.where}: key 'pedestrians.handover_distance_m': only for source = 'hand-over' "
            "or a 'social-pec' window (spawn kind 'window')"
        )
    if spec.start_s < 0:
        raise t.fail("start_s", "a non-negative number", spec.start_s)
    return spec


def scenario_from_dict(data: dict[str, Any], *, name: str, where: str, path: Path | None = None) -> Scenario:
    """Validate a parsed scenario table; ``where`` names it in errors (usually the file)."""
    top = Table(data, where)
    rob = top.get("robot", "table")
    sensing_radius_m = top.between("sensing_radius_m", 0, 100.0, 8.0)
    sensor_t = rob.get("sensor", "table", None)
    robot = RobotSpec(
        start=rob.get("start", "point"),
        goal=rob.get("goal", "point"),
        model=rob.get("model", "string", "diff-drive", choices=tuple(ROBOTS)),
        start_heading_rad=rob.get("start_heading_rad", "number", None),
        goal_tolerance_m=rob.positive("goal_tolerance_m", 0.3),
        sensor=SensorSpec(range_m=sensing_radius_m)
        if sensor_t is None
        else _sensor(sensor_t, sensing_radius_m),
    )
    rob.done()
    crowd = _crowd(top.get("pedestrians", "table"))
    bounds_raw = top.get("bounds", "table", None)
    bounds = None
    if bounds_raw is not None:
        lo, hi = bounds_raw.get("min", "point"), bounds_raw.get("max", "point")
        bounds_raw.done()
        if not (lo[0] < hi[0] and lo[1] < hi[1]):
            raise top.fail("bounds", "min below max on both axes", f"min={lo}, max={hi}")
        bounds = (lo, hi)
    obstacles = tuple(_obstacle(o) for o in top.get("obstacles", "tables", []))
    seed = top.get("seed", "integer", 0)
    if not 0 <= seed <= MAX_SEED:
        raise top.fail("seed", "an integer from 0 to 2**63 - 1", seed)
    scenario = Scenario(
        name=name,
        robot=robot,
        crowd=crowd,
        time_limit_s=top.between("time_limit_s", 0, MAX_TIME_LIMIT_S, 60.0),
        physics_dt_s=top.between("physics_dt_s", 1e-4, 0.02, None),
        control_rate_hz=top.between("control_rate_hz", 1.0, 50.0, 10.0),
        sensing_radius_m=sensing_radius_m,
        bounds=bounds,
        obstacles=obstacles,
        seed=seed,
        tags=top.get("tags", "strings", ()),
        description=top.get("description", "string", ""),
        path=path,
    )
    top.done()
    gap = math.dist(robot.start, robot.goal)
    if gap <= robot.goal_tolerance_m:
        raise ConfigError(
            f"{where}: key 'robot.goal': {gap:.2f} m from the start, within goal_tolerance_m "
            f"({robot.goal_tolerance_m:g}): the episode would succeed before it began"
        )
    dt = scenario.physics_dt_s or ROBOTS[robot.model].timestep_s
    step = f"physics_dt_s = {dt:g} s" if scenario.physics_dt_s else f"the {robot.model} robot's {dt:g} s step"
    for what, period in (
        ("the control period", 1.0 / scenario.control_rate_hz),
        ("the pedestrian tick", DT_S),
    ):
        if whole_steps(period, dt) is None:
            # The key to change: the step where the file set it, else the rate (the tick is fixed).
            key = (
                "physics_dt_s"
                if scenario.physics_dt_s or what == "the pedestrian tick"
                else "control_rate_hz"
            )
            raise ConfigError(
                f"{where}: key {key!r}: {what} ({period:g} s) must be a whole number of physics steps "
                f"({step})"
            )
    _check_obstacles(where, obstacles, robot, bounds)
    if bounds is not None:
        for key, p in (("robot.start", robot.start), ("robot.goal", robot.goal)):
            if not (bounds[0][0] <= p[0] <= bounds[1][0] and bounds[0][1] <= p[1] <= bounds[1][1]):
                raise ConfigError(f"{where}: key {key!r}: {p} is outside the bounds {bounds}")
    return scenario


def read_scenario(path: str | os.PathLike[str]) -> Scenario:
    """Load and validate one scenario file."""
    path = Path(path)
    data = read_toml(path, "scenario")
    return scenario_from_dict(data, name=path.stem, where=str(path), path=path)


def shipped_scenarios() -> dict[str, Path]:
    """The shipped scenario files by name (file stem), studies left out, the suite's included."""
    root = Path(str(resources.files("simcrowd.scenarios")))
    return {p.stem: p for p in sorted(root.rglob("*.toml")) if "studies" not in p.parts}


def scenario_names() -> tuple[str, ...]:
    """The example scenarios: every shipped one but the benchmark suite's (``scenarios/suite``, found
    by name and by its tags), which is data for studies, not a scenario per feature. These are what
    the conformance tests, ``simcrowd scenarios check`` and the Gymnasium ids cover."""
    return tuple(name for name, p in shipped_scenarios().items() if SUITE_DIR not in p.parts)


def load_scenario(name_or_path: str | os.PathLike[str]) -> Scenario:
    """A shipped scenario by name (``simcrowd scenarios list``), or any scenario file by path."""
    s = str(name_or_path)
    if s.endswith(".toml") or os.sep in s:
        return read_scenario(s)
    shipped = shipped_scenarios()
    if s not in shipped:
        raise UnknownNameError("scenario", s, shipped)
    return read_scenario(shipped[s])


def list_scenarios(tag: str | None = None) -> list[Scenario]:
    """Every shipped scenario, or those carrying ``tag``."""
    out = [read_scenario(p) for p in shipped_scenarios().values()]
    return [s for s in out if tag is None or tag in s.tags]
