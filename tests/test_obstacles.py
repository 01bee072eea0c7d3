"""Static obstacles: their geometry, the roadmap around them, the scenario keys and the physics."""

from __future__ import annotations

import dataclasses
import math
import re
from pathlib import Path

import numpy as np
import pytest

from simcrowd.core.errors import ConfigError
from simcrowd.core.obstacles import Obstacle, ObstacleMap
from simcrowd.core.roadmap import Roadmap
from simcrowd.simulation.scenario import read_scenario

BOX = Obstacle("box", center=(1.0, 2.0), size=(2.0, 1.0), yaw_deg=90.0)
PILLAR = Obstacle("circle", center=(5.0, 0.0), radius_m=0.5)
WALL = Obstacle("wall", points=((-4.0, -3.0), (4.0, -3.0), (4.0, 3.0)), thickness_m=0.2)


def test_signed_distances_and_closest_points_match_the_shapes() -> None:
    m = ObstacleMap([BOX, PILLAR, WALL])
    pts = np.array([[1.0, 2.0], [2.5, 2.0], [5.0, 1.2], [0.0, -3.5], [4.0, -3.0], [1.0, 4.0]])
    d, c = m.distance(pts)
    # The box turned 90 degrees is 1 m wide along x and 2 m deep along y.
    np.testing.assert_allclose(d, [-0.5, 1.0, 0.7, 0.4, -0.1, 1.0], atol=1e-9)
    np.testing.assert_allclose(c[1], [1.5, 2.0], atol=1e-9)
    np.testing.assert_allclose(c[2], [5.0, 0.5], atol=1e-9)
    np.testing.assert_allclose(c[3], [0.0, -3.1], atol=1e-9)
    np.testing.assert_allclose(c[5], [1.0, 3.0], atol=1e-9)
    assert np.isinf(ObstacleMap().distance(pts)[0]).all()


def test_outward_normals_point_off_the_surface_inside_outside_and_on_it() -> None:
    m = ObstacleMap([BOX, PILLAR])
    # Beside the box's +x face (x = 1.5) outside, inside and on it; on the pillar's top.
    pts = np.array([[2.5, 2.0], [1.2, 2.0], [1.5, 2.0], [5.0, 0.5]])
    pieces = np.array([[0], [0], [0], [1]])
    d_all, c_all = m.piece_distances(pts)
    rows = np.arange(len(pts))[:, None]
    n = m.outward_normals(pts, pieces, d_all[rows, pieces], c_all[rows, pieces])[:, 0]
    np.testing.assert_allclose(n, [[1.0, 0.0], [1.0, 0.0], [1.0, 0.0], [0.0, 1.0]], atol=1e-6)


def test_rays_and_segments_stop_at_the_first_surface() -> None:
    m = ObstacleMap([BOX, PILLAR])
    hit = m.ray_hits(
        np.array([[-2.0, 2.0], [5.0, -3.0], [0.0, 10.0]]), np.array([[1.0, 0], [0, 1.0], [1.0, 0]])
    )
    np.testing.assert_allclose(hit[:2], [2.5, 2.5], atol=1e-9)
    assert math.isinf(hit[2])
    # Grown by 0.3 m, the pillar stops the ray 0.3 m earlier.
    assert m.ray_hits(np.array([[5.0, -3.0]]), np.array([[0, 1.0]]), 0.3)[0] == pytest.approx(2.2)
    blocked = m.blocked(np.array([[-2.0, 2.0], [-2.0, 0.0]]), np.array([[3.0, 2.0], [3.0, 0.0]]))
    assert blocked.tolist() == [True, False]


def test_the_roadmap_routes_through_a_doorway_and_measures_the_detour() -> None:
    # A wall across x = 0 with a 1.2 m doorway at y in [2.4, 3.6].
    door = ObstacleMap([
        Obstacle("wall", points=((0.0, -6.0), (0.0, 2.5)), thickness_m=0.2),
        Obstacle("wall", points=((0.0, 3.5), (0.0, 12.0)), thickness_m=0.2),
    ])  # fmt: skip
    road = Roadmap(door, clearance_m=0.3)
    start, goal = np.array([-3.0, 0.0]), np.array([3.0, 0.0])
    length = road.route_length(start, goal)
    # Through the doorway past the lower post's corners, each pushed 0.3 m out on both axes (the
    # post ends at y = 2.6 with the thickness), not around the wall's far end.
    assert length == pytest.approx(2 * math.hypot(3.0 - 0.4, 2.9) + 0.8)
    wp, _ = road.next_waypoints(start[None], goal[None])
    assert 2.4 <= wp[0, 1] <= 3.6 and not door.blocked(start[None], wp, 0.25)[0]
    # A goal that is seen is headed for directly.
    wp, rest = road.next_waypoints(np.array([[-3.0, 1.0]]), np.array([[-1.0, 1.0]]))
    np.testing.assert_allclose(wp[0], [-1.0, 1.0])
    assert rest[0] == pytest.approx(2.0)
    # Walled off from one bound to the other: no route, and none around the wall's ends outside.
    closed = ObstacleMap([Obstacle("box", center=(0.0, 0.0), size=(0.4, 40.0))])
    assert math.isinf(Roadmap(closed, 0.3, bounds=np.array([[-10, -20], [10, 20]])).route_length(start, goal))
    assert Roadmap(closed, 0.3).route_length(start, goal) > 40.0


HALLWAY = """
[robot]
start = [-6.0, 0.0]
goal = [6.0, 0.0]
[pedestrians]
source = "social-pec"
[pedestrians.spawn]
kind = "circle"
count = 1
radius_m = 3.0
"""


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        ('[[obstacles]]\nkind = "box"\ncenter = [0.0, 0.0]\nsize = [1.0, -1.0]', "key 'obstacles[0].size'"),
        ('[[obstacles]]\nkind = "circle"\ncenter = [-6.0, 0.2]\nradius_m = 0.3', "key 'robot.start'"),
        ('[[obstacles]]\nkind = "wall"\npoints = [[0.0, 0.0]]', "key 'obstacles[0].points'"),
        ('[[obstacles]]\nkind = "circle"\ncenter = [0.0, 4.0]\nsize = [1.0, 1.0]', "does not use it"),
        ('[[obstacles]]\nkind = "boks"', "unknown kind 'boks' (valid: box, circle, wall)"),
        ('[bounds]\nmin = [-8.0, -5.0]\nmax = [8.0, 5.0]\n[[obstacles]]\nkind = "circle"\n'
         'center = [0.0, 4.8]\nradius_m = 0.5', "reaches outside the bounds"),
    ],
)  # fmt: skip
def test_bad_obstacles_are_refused_in_one_line(tmp_path: Path, extra: str, message: str) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(HALLWAY + extra + "\n")
    with pytest.raises(ConfigError, match=re.escape(message)) as e:
        read_scenario(path)
    assert "\n" not in str(e.value) and str(path) in str(e.value)


def test_the_robot_is_stopped_by_a_wall_and_the_contact_is_measured(tmp_path: Path) -> None:
    from simcrowd import run_episode
    from simcrowd.simulation.crowd.replay import Oracle
    from simcrowd.simulation.factories import episode_planner

    path = tmp_path / "wall.toml"
    path.write_text(
        "time_limit_s = 12\n"
        + HALLWAY.replace("radius_m = 3.0", "radius_m = 9.0")
        + '[[obstacles]]\nkind = "wall"\npoints = [[0.0, -3.0], [0.0, 3.0]]\nthickness_m = 0.3\n'
    )
    scenario = read_scenario(path)
    # Go-to-goal follows the route around walls it is shown; shown none, it drives into this one.
    blind = episode_planner("go-to-goal", scenario)
    plan = blind.plan
    blind.plan = lambda obs, fc: plan(dataclasses.replace(obs, obstacles=ObstacleMap()), fc)  # type: ignore[method-assign, assignment]
    result = run_episode(scenario, blind, Oracle(), seed=0)
    log, m = result.log, result.metrics
    # Physics keeps the base out of the wall (millimetres of soft contact at most).
    assert log.robot_pose[:, 0].max() < -0.15 - log.robot_radius_m + 0.01
    assert m["obstacle_contact"] == 1.0 and m["obstacle_contact_count"] >= 1
    assert m["obstacle_first_contact_s"] == pytest.approx((6.0 - 0.15 - log.robot_radius_m) / 1.0, abs=3.0)
    assert m["success"] == 0.0
    assert m["straight_line_m"] > 12.0  # the route around the wall's end, not through it
