"""Pedestrians among static obstacles: nobody overlaps a wall by more than a centimetre, whatever
moves them; people who can walk to a goal route to it through a doorway and round a block; a step
into or through a wall is kept on the walker's side; and the whole episode logs them so.

The scenes are tests/data/obstacles-*.toml (a hallway with a pillar, a doorway, a block in a
circle crossing), each with a robot standing at its start. :func:`walk_scene` and
:func:`overlap_m` take any scenario, so the shipped scenes with obstacles run through the same
check (``test_shipped_scenes_with_obstacles``).
"""

from __future__ import annotations

import dataclasses
import functools
from pathlib import Path

import numpy as np
import pytest
from conftest import TEST_DATA

from simcrowd.core.obstacles import Obstacle, ObstacleMap
from simcrowd.core.timebase import DT_S
from simcrowd.simulation.crowd import PRE, Crowd
from simcrowd.simulation.crowd.avoidance import AvoidanceParams, walk
from simcrowd.simulation.crowd.state import GOAL_REACHED_M
from simcrowd.simulation.crowd.walls import keep_out, push_out
from simcrowd.simulation.prepare import prepare
from simcrowd.simulation.scenario import Scenario, list_scenarios, load_scenario, read_scenario

SCENES = ("hallway", "doorway", "corner")
MODELS = ("reactive", "orca", "social-pec", "cv")
SEEDS = (0, 1, 2)
TOLERANCE_M = 0.01  # the most anyone may overlap an obstacle at a tick
DOOR_HALF_WIDTH_M = 0.8  # obstacles-doorway.toml: the posts end at y = -0.8 and 0.8


def scene(name: str, model: str | None = None) -> Scenario:
    sc = read_scenario(TEST_DATA / f"obstacles-{name}.toml")
    return sc if model is None else dataclasses.replace(sc, crowd=dataclasses.replace(sc.crowd, model=model))


def walk_scene(scenario: Scenario, seed: int, data_dir: Path | None = None) -> Crowd:
    """The scenario's crowd stepped over its time limit, the robot standing at its start."""
    _, crowd, _, _ = prepare(scenario, seed=seed, data_dir=data_dir)
    track = np.repeat(np.asarray(scenario.robot.start, dtype=float)[None], 8, axis=0)
    for _ in range(round(scenario.time_limit_s / DT_S)):
        crowd.step(track)
    return crowd


@functools.cache
def walked(name: str, model: str, seed: int) -> Crowd:
    """:func:`walk_scene` of a test scene, once per session (the overlap and routing tests share it)."""
    return walk_scene(scene(name, model), seed)


def simulated(crowd: Crowd) -> np.ndarray:
    """``(T, P)`` whether each slot has a simulated position at each tick so far (leaving ticks too)."""
    rows = np.arange(crowd.tick + 1)
    return crowd.known[PRE : PRE + crowd.tick + 1] & (crowd.model_from[None] <= rows[:, None])


def overlap_m(scenario: Scenario, crowd: Crowd) -> np.ndarray:
    """``(T, P)`` how far each simulated pedestrian reaches into the nearest obstacle at each tick
    (negative: clear of it; NaN: not simulated then)."""
    pos = crowd.pos[PRE : PRE + crowd.tick + 1]
    mask = simulated(crowd)
    d = scenario.obstacle_map.distance(np.where(mask[..., None], pos, 0.0))[0]
    return np.where(mask, crowd.radius_m - d, np.nan)


def last_positions(crowd: Crowd) -> np.ndarray:
    """``(P, 2)`` where each slot was last (where a walker who arrived left the world)."""
    mask = simulated(crowd)
    last = mask.shape[0] - 1 - np.argmax(mask[::-1], axis=0)
    return crowd.pos[PRE + last, np.arange(crowd.n_slots)]


@pytest.mark.slow
@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("model", MODELS)
@pytest.mark.parametrize("name", SCENES)
def test_nobody_overlaps_an_obstacle(name: str, model: str, seed: int) -> None:
    sc = scene(name, model)
    crowd = walked(name, model, seed)
    over = overlap_m(sc, crowd)
    worst = np.nanmax(over)
    t, j = np.unravel_index(np.nanargmax(over), over.shape)
    assert worst <= TOLERANCE_M, f"pedestrian {j} {worst * 100:.1f} cm into an obstacle at tick {t}"
    # Not because nobody went anywhere: the crowd walked, and close past the obstacles.
    pos = np.where(simulated(crowd)[..., None], crowd.pos[PRE : PRE + crowd.tick + 1], np.nan)
    walked_m = np.nansum(np.linalg.norm(np.diff(pos, axis=0), axis=-1), axis=0)
    assert np.median(walked_m) > 3.0
    assert np.nanmin(-over) < 0.3  # someone came within 30 cm of an obstacle


@pytest.mark.slow
@pytest.mark.parametrize("model", ["reactive", "orca"])
@pytest.mark.parametrize("name", SCENES)
def test_walkers_route_to_goals_behind_obstacles(name: str, model: str) -> None:
    """Pooled over the seeds, two in three of those whose straight line to the goal is blocked
    reach it anyway; in the doorway each one who crosses passes between the posts."""
    sc = scene(name, model)
    omap = sc.obstacle_map
    needed = reached = 0
    for seed in SEEDS:
        crowd = walked(name, model, seed)
        mask = simulated(crowd)
        first = crowd.pos[PRE + np.argmax(mask, axis=0), np.arange(crowd.n_slots)]
        blocked = omap.blocked(first, crowd.goal, crowd.radius_m)
        arrived = np.linalg.norm(last_positions(crowd) - crowd.goal, axis=1) <= GOAL_REACHED_M
        needed += int(blocked.sum())
        reached += int((blocked & arrived).sum())
        if name == "doorway":
            pos = crowd.pos[PRE : PRE + crowd.tick + 1]
            both = mask[1:] & mask[:-1]
            a, b = pos[:-1], pos[1:]
            crossing = both & (np.sign(a[..., 0]) != np.sign(b[..., 0]))
            f = a[..., 0] / np.where(crossing, a[..., 0] - b[..., 0], 1.0)
            y = a[..., 1] + f * (b[..., 1] - a[..., 1])
            assert (np.abs(y[crossing]) < DOOR_HALF_WIDTH_M).all(), "someone crossed the wall beside the door"
            assert crossing.any()
    assert needed >= 10, f"only {needed} walkers had a wall in the way: the scene tests no routing"
    assert reached >= 2 / 3 * needed, f"{reached} of {needed} walkers with a wall in the way arrived"


SHIPPED = [s.name for s in list_scenarios() if s.obstacles]
NONE_SHIPPED = pytest.param(None, marks=pytest.mark.skip(reason="no shipped scenario has obstacles"))


@pytest.mark.slow
@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("name", SHIPPED or [NONE_SHIPPED])
def test_shipped_scenes_with_obstacles(name: str, seed: int, request: pytest.FixtureRequest) -> None:
    sc = load_scenario(name)
    data_dir = request.getfixturevalue("real_data") if sc.uses_data else None
    over = overlap_m(sc, walk_scene(sc, seed, data_dir))
    if np.isfinite(over).any():
        assert np.nanmax(over) <= TOLERANCE_M


@pytest.mark.slow
def test_an_episode_logs_everyone_clear_of_the_walls() -> None:
    """Through the run loop, with a robot driving through the doorway: the logged ticks, with the
    robot and without it (the counterfactual crowd), keep out of the walls."""
    from simcrowd import run_episode
    from simcrowd.simulation.crowd.replay import Oracle
    from simcrowd.simulation.factories import episode_planner

    sc = dataclasses.replace(scene("doorway"), time_limit_s=20.0)
    result = run_episode(sc, episode_planner("go-to-goal", sc), Oracle(), seed=0)
    for ticks in (result.log.ped_ticks, result.log.ped_ticks_without_robot):
        assert ticks is not None
        pos = np.asarray(ticks, dtype=float)
        seen = np.isfinite(pos[..., 0])
        assert seen.sum() > 50
        d = sc.obstacle_map.distance(np.where(seen[..., None], pos, 0.0))[0]
        assert (sc.crowd.radius_m - d[seen]).max() <= TOLERANCE_M


# ---------------------------------------------------------------- the pieces


WALL = ObstacleMap([Obstacle("wall", points=((0.0, -5.0), (0.0, 5.0)), thickness_m=0.2)])


def test_a_step_into_a_wall_slides_along_it_and_one_through_it_stays_on_this_side() -> None:
    start = np.array([[-1.0, 0.0], [-0.5, 0.0]])
    end = np.array([[0.0, 1.0], [0.05, 0.0]])  # diagonally into it; straight in past its middle
    out = keep_out(WALL, start, end, 0.3, swept=True)
    np.testing.assert_allclose(out[0], [-0.4, 1.0], atol=1e-6)  # its whole sideways part kept
    assert -0.41 <= out[1, 0] <= -0.4 + 1e-6  # stopped at the wall, not pushed out on the far side
    # A centre past the wall's middle would be pushed to the far side by the gradient alone.
    assert push_out(WALL, end[1:], 0.3)[0, 0] == pytest.approx(0.4)
    assert keep_out(WALL, start[1:], end[1:], 0.3, swept=False)[0, 0] <= -0.4 + 1e-6


def test_orca_walks_along_a_wall_it_is_sent_into() -> None:
    """Sent at 45 degrees into a wall, a walker ends beside it, never in it, having kept walking."""
    pos, vel = np.array([[-1.5, 0.0]]), np.array([[1.0, 1.0]])
    p = pos
    for _ in range(10):
        p, vel = walk(
            p, vel, np.array([[1.0, 1.0]]), np.array([1.8]), p, vel, np.full((1, 1), np.nan),
            np.zeros((1, 1)), me=np.array([0]), params=AvoidanceParams(), dt_s=DT_S, obstacles=WALL,
            obstacle_radius_m=0.3,
        )  # fmt: skip
        assert WALL.distance(p)[0][0] >= 0.3 - 1e-6
    assert p[0, 0] > -0.45 and p[0, 1] > 3.0  # at the wall and well along it
