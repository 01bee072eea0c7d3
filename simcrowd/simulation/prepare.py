"""Everything an episode starts from: its random streams, the recorded scene, the robot, the crowd
at tick 0 and the bounds, with the scenario's consistency checked."""

from __future__ import annotations

import os
import zlib
from pathlib import Path
from typing import NamedTuple

import numpy as np

from simcrowd.core.errors import ScenarioError
from simcrowd.prediction.data import Scene, at_real_speed, load_scene, resolve_data_dir
from simcrowd.prediction.predictors.social_pec import SocialPECNet
from simcrowd.simulation.crowd import PRE, Crowd, build_crowd
from simcrowd.simulation.crowd.spawns import route_of_pedestrian
from simcrowd.simulation.factories import shared_social_pec
from simcrowd.simulation.robots.diff_drive import DiffDriveParams, make_robot
from simcrowd.simulation.scenario import Scenario


def episode_seed(scenario: Scenario, seed: int) -> np.random.SeedSequence:
    """The episode's root seed: the scenario's name and the seed, nothing else."""
    return np.random.SeedSequence([seed, zlib.crc32(scenario.name.encode())])


class EpisodeStreams(NamedTuple):
    """The episode's random streams, each its own generator: the crowd's draws as it walks, the
    predictor's samples, the planner's draws, where the crowd is spawned and the sensor's noise."""

    crowd: np.random.Generator
    predictor: np.random.Generator
    planner: np.random.Generator
    spawn: np.random.Generator
    sensor: np.random.Generator


def episode_streams(scenario: Scenario, seed: int) -> EpisodeStreams:
    """Fresh generators of the episode's streams, children of :func:`episode_seed` in this order
    (the order is part of every stored number: a new stream goes last)."""
    return EpisodeStreams(*(np.random.default_rng(s) for s in episode_seed(scenario, seed).spawn(5)))


def _bounds(scenario: Scenario, scene: Scene | None, crowd_extent: np.ndarray) -> np.ndarray:
    """The scenario's bounds, else the recorded scene's extent + 1 m (replay: a goal outside where
    people walk is an error), else a box around the robot's and the spawned crowd's points + 2 m."""
    if scenario.bounds is not None:
        return np.array(scenario.bounds, dtype=np.float64)
    if scene is not None:
        pts = scene.pos[scene.present]
        return np.array([pts.min(0) - 1.0, pts.max(0) + 1.0])
    pts = np.concatenate([np.array([scenario.robot.start, scenario.robot.goal]), crowd_extent])
    return np.array([pts.min(0) - 2.0, pts.max(0) + 2.0])


def _load_scene(scenario: Scenario, data_dir: str | os.PathLike[str] | None) -> Scene | None:
    if scenario.crowd.scene is None:
        return None
    if scenario.crowd.scene.endswith(".txt"):  # a file of its own, beside the scenario or absolute
        base = scenario.path.parent if scenario.path is not None else Path.cwd()
        return at_real_speed(load_scene(base / scenario.crowd.scene))  # by its stem, as by name
    root = resolve_data_dir(data_dir)
    return at_real_speed(load_scene(root / "all_data" / f"{scenario.crowd.scene}.txt"))


def _check_spawn_clear(scenario: Scenario, crowd: Crowd) -> None:
    """Every spawned pedestrian's start (where it enters the world) and goal at least its radius
    from every obstacle: one placed inside a wall would have to be pushed out of it, and its goal
    could never be reached. Checked per seed, since a spawn is drawn per seed."""
    spawn = scenario.crowd.spawn
    if not scenario.obstacles or spawn is None or spawn.kind == "window":
        return
    omap = scenario.obstacle_map
    n = crowd.pos.shape[1]
    cols = np.arange(n)
    start = crowd.pos[crowd.known.argmax(axis=0) + PRE, cols]  # the last row of each history
    key = "pedestrians.spawn"
    for what, points in (("starts at", start), ("walks to", crowd.goal)):
        dist, _ = omap.piece_distances(points)
        piece = dist.argmin(axis=1)
        gap = dist[cols, piece]
        bad = np.flatnonzero(gap < crowd.radius_m)
        if len(bad):
            j = int(bad[np.argmin(gap[bad])])
            i = int(omap.piece_of[piece[j]])
            if spawn.kind == "routes":
                key += f".routes[{int(route_of_pedestrian(spawn)[j])}]"
            raise ScenarioError(
                f"{scenario.path or scenario.name}: key {key!r}: pedestrian {int(crowd.ids[j])} {what} "
                f"{points[j].round(2).tolist()}, {gap[j]:.2f} m from obstacles[{i}] "
                f"({scenario.obstacles[i].kind}), closer than the pedestrian radius ({crowd.radius_m:g} m)"
            )


def load_episode_scene(scenario: Scenario, data_dir: str | os.PathLike[str] | None = None) -> Scene | None:
    """The recorded scene ``scenario`` replays (None for a synthetic crowd), as episodes load it."""
    return _load_scene(scenario, data_dir)


def prepare(
    scenario: Scenario,
    *,
    seed: int,
    data_dir: str | os.PathLike[str] | None = None,
    scene: Scene | None = None,
) -> tuple[DiffDriveParams, Crowd, np.ndarray, EpisodeStreams]:
    """Robot, crowd (at tick 0), bounds and the episode's random streams (EpisodeStreams),
    with the scenario's consistency checked. ``scene``: the recorded scene, already loaded
    (:func:`load_episode_scene`), for many episodes of one scenario."""
    robot = make_robot(scenario.robot.model)
    streams = episode_streams(scenario, seed)
    if scene is None:
        scene = _load_scene(scenario, data_dir)
    net: SocialPECNet | None = None
    if scenario.crowd.source != "replay" and scenario.crowd.model in ("reactive", "social-pec"):
        net = shared_social_pec(scenario.crowd.weights).net
    # Bounds first without the crowd (replay), or around the spawn (synthetic): build twice is cheap.
    crowd = build_crowd(
        scenario,
        scene=scene,
        net=net,
        rng=streams.spawn,
        bounds=np.array([[-np.inf] * 2, [np.inf] * 2]),
        robot_radius_m=robot.radius_m,
    )
    _check_spawn_clear(scenario, crowd)
    extent = np.concatenate([crowd.pos[crowd.visible], crowd.goal])  # where they are and are going
    bounds = _bounds(scenario, scene, extent)
    crowd.bounds = bounds
    spawn = scenario.crowd.spawn
    if spawn is not None and spawn.kind != "window":  # the crowd drops whoever leaves the bounds
        # From tick 0 on: the straight histories behind people already in the corridor are the
        # model's context, walked by nobody, and a fast walker's reaches past the entrance.
        entered = np.concatenate([crowd.pos[PRE:][crowd.visible[PRE:]], crowd.goal])
        out = ~((bounds[0] <= entered) & (entered <= bounds[1])).all(axis=1)
        if out.any():
            raise ScenarioError(
                f"{scenario.name}: pedestrians.spawn ({spawn.kind}) starts or sends people outside the "
                f"bounds {bounds.round(2).tolist()}, e.g. at {entered[out][0].round(2).tolist()}: widen "
                "[bounds] or bring the spawn in"
            )
    for key, p in (("robot.start", scenario.robot.start), ("robot.goal", scenario.robot.goal)):
        if not ((bounds[0] <= p).all() and (p <= bounds[1]).all()):
            raise ScenarioError(
                f"{scenario.name}: {key} {p} is outside the scene's bounds {bounds.round(2).tolist()}"
            )
    crowd = crowd.reset(streams.crowd)
    now = crowd.at_times(np.zeros(1))[0]
    gap = np.linalg.norm(now - np.asarray(scenario.robot.start), axis=1) - robot.radius_m - crowd.radius_m
    if (gap < 0).any():
        j = int(np.nanargmin(gap))
        raise ScenarioError(
            f"{scenario.name}: the robot starts inside pedestrian {crowd.ids[j]} "
            f"(overlap {-gap[j]:.2f} m at t = 0)"
        )
    return robot, crowd, bounds, streams
