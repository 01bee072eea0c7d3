"""A robot told to do nothing stays put: pedestrians (mocap bodies of infinite mass) take no part in
MuJoCo contacts, so walking into the robot never throws it. Collisions stay geometric (metrics).

Limits: displacement from the start under 0.3 m over the whole episode, speed (measured, and from
consecutive poses) never over 1.3 m/s (the robot's 1.2 m/s limit + 0.1).
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Iterator
from pathlib import Path

import mujoco
import numpy as np
import pytest
import torch

from simcrowd.simulation.episode import run_episode
from simcrowd.simulation.factories import episode_planner, episode_predictor
from simcrowd.simulation.robots.diff_drive import DIFF_DRIVE, wheel_speeds
from simcrowd.simulation.scenario import Scenario, load_scenario, scenario_names
from simcrowd.simulation.world import World

MAX_DISPLACEMENT_M = 0.3
MAX_SPEED_M_S = DIFF_DRIVE.max_speed_m_s + 0.1
PED_RADIUS_M = 0.3


@pytest.fixture(scope="module", autouse=True)
def one_torch_thread() -> Iterator[None]:
    """Social-PEC crowds on one thread, as batch workers run them: tiny batches gain nothing from
    more, and on a busy 2-core machine the extra thread's contention made episodes 5-10x slower."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def walk(start: tuple[float, float], velocity: tuple[float, float], n: int, dt: float) -> np.ndarray:
    """Positions ``(n, 1, 2)`` of one pedestrian walking straight, one per physics step."""
    t = dt * np.arange(1, n + 1)[:, None]
    return (np.asarray(start) + np.asarray(velocity) * t)[:, None, :]


def test_a_pedestrian_walks_straight_through_a_standing_robot_in_the_world() -> None:
    dt = DIFF_DRIVE.timestep_s
    world = World(DIFF_DRIVE, n_peds=2, ped_radius_m=PED_RADIUS_M, physics_dt_s=dt)
    start = np.array([1.0, -2.0, 0.5])
    world.reset(start)
    n = round(4.0 / dt)
    ped = walk((4.0, -1.95), (-1.5, 0.0), n, dt)  # through the robot's centre at 1.5 m/s
    absent = np.full_like(ped, np.nan)
    xy = np.concatenate([ped, absent], axis=1)  # (n, 2, 2): the second slot stays parked
    gap = np.linalg.norm(ped[:, 0] - start[:2], axis=1) - DIFF_DRIVE.radius_m - PED_RADIUS_M
    assert gap.min() < -0.5 and gap[-1] > 0  # deep overlap, then out the other side

    poses, twists = world.advance(np.zeros((n, 2)), xy)
    np.testing.assert_allclose(poses, np.broadcast_to(start, poses.shape), atol=1e-3)
    assert np.abs(twists).max() < 1e-3
    # Mid-crossing, the only contacts are the wheels and casters on the floor.
    world.advance(np.zeros((1, 2)), np.concatenate([[[start[:2]]], absent[:1]], axis=1))
    data = world.sync()
    floor = world.model.geom("floor").id
    assert data.ncon == 4 and all(floor in (c.geom1, c.geom2) for c in data.contact[: data.ncon])
    assert not data.warning.number.any() and np.isfinite(data.qpos).all()


def test_a_driving_robot_is_not_pushed_past_its_speed_limit() -> None:
    dt = DIFF_DRIVE.timestep_s
    world = World(DIFF_DRIVE, n_peds=1, ped_radius_m=PED_RADIUS_M, physics_dt_s=dt)
    world.reset(np.zeros(3))
    n = round(3.0 / dt)
    ctrl = np.tile(wheel_speeds(DIFF_DRIVE, 1.0, 0.0), (n, 1))
    world.advance(ctrl, np.full((n, 1, 2), np.nan))  # up to speed, nobody about
    # Someone runs into it from behind at 3 m/s while it drives at 1 m/s and out through its front.
    x0 = world.pose[0]
    ped = walk((x0 - 2.0, 0.0), (3.0, 0.0), n, dt)
    poses, twists = world.advance(ctrl, ped)
    gap = np.linalg.norm(ped[:, 0] - poses[:, :2], axis=1) - DIFF_DRIVE.radius_m - PED_RADIUS_M
    assert gap.min() < -0.5 and gap[-1] > 0
    assert np.abs(twists[:, 0] - 1.0).max() < 0.02 and np.abs(twists[:, 1]).max() < 0.01


def standing_episode(sc: Scenario, data_dir: Path | None) -> dict[str, float]:
    """One seed-0 episode of ``sc`` with the stand-still planner, over its full time limit."""
    res = run_episode(
        sc,
        episode_planner("stand-still", sc),
        episode_predictor("cv", sc),
        seed=0,
        data_dir=data_dir,
        counterfactual=False,
    )
    log = res.log
    xy = log.robot_pose[:, :2]
    step = np.linalg.norm(np.diff(xy, axis=0), axis=1) / np.diff(log.time_s)
    # Time someone spent over the robot's start disc: the test is only as strong as this.
    gap = np.linalg.norm(log.ped_positions - xy[0], axis=-1) - log.robot_radius_m - log.ped_radius_m
    over = np.any(np.nan_to_num(gap, nan=np.inf) < 0, axis=1)
    return {
        "displacement_m": float(np.linalg.norm(xy - xy[0], axis=1).max()),
        "speed_m_s": float(np.abs(log.robot_twist[:, 0]).max()),
        "pose_speed_m_s": float(step.max()) if len(step) else 0.0,
        "overlap_s": float(over.sum() * log.physics_dt_s),
        "collision_count": res.metrics["collision_count"],
        "duration_s": float(log.time_s[-1] - log.time_s[0]),
        "time_limit_s": sc.time_limit_s,
    }


def assert_stayed_put(m: dict[str, float]) -> None:
    assert m["duration_s"] >= m["time_limit_s"] - 0.01, m  # the whole episode ran
    assert m["displacement_m"] < MAX_DISPLACEMENT_M, m
    assert m["speed_m_s"] < MAX_SPEED_M_S and m["pose_speed_m_s"] < MAX_SPEED_M_S, m
    if m["overlap_s"] > 0:  # someone walked through where it stands, and the metrics saw it
        assert m["collision_count"] > 0, m


@functools.cache
def stand_still(name: str, data_dir: Path | None) -> dict[str, float]:
    return standing_episode(load_scenario(name), data_dir)


def data_dir_for(name: str, request: pytest.FixtureRequest) -> Path | None:
    scene = load_scenario(name).crowd.scene
    needs_data = scene is not None and not scene.endswith(".txt")
    return request.getfixturevalue("real_data") if needs_data else None


@pytest.mark.slow
@pytest.mark.parametrize("name", scenario_names())
def test_a_robot_told_to_stand_still_stays_put(name: str, request: pytest.FixtureRequest) -> None:
    assert_stayed_put(stand_still(name, data_dir_for(name, request)))


@pytest.mark.slow
def test_recorded_walkers_do_cross_the_standing_robot(real_data: Path) -> None:
    """The test above is only as strong as the crowd's visits to the robot's start. Recorded
    pedestrians (blind replay) walk where they walked whatever the robot does, and in most replay
    scenarios someone crosses the start; simulated pedestrians mostly steer round the robot (the
    next test makes them walk through it)."""
    replay = [n for n in scenario_names() if load_scenario(n).crowd.source == "replay"]
    overlap = {n: stand_still(n, real_data)["overlap_s"] for n in replay}
    assert max(overlap.values()) > 5.0, overlap
    assert sum(s > 0 for s in overlap.values()) >= 2 * len(overlap) / 3, overlap


@pytest.mark.slow
@pytest.mark.parametrize("name", ["circle-10", "corridor"])
def test_simulated_walkers_blind_to_the_robot_cross_it_where_their_paths_meet(name: str) -> None:
    """The robot stands at the spawn's centre, where the circle's or the corridor's walkers cross,
    and they ignore it (robot_awareness 0): they walk through it for seconds, and it stays put.
    (Before pedestrians stopped touching the robot, they threw it 3.1 m, at 3.4 m/s, in circle-10.)"""
    sc = load_scenario(name)
    assert sc.crowd.spawn is not None
    sc = dataclasses.replace(
        sc,
        robot=dataclasses.replace(sc.robot, start=sc.crowd.spawn.center),
        crowd=dataclasses.replace(sc.crowd, robot_awareness=0.0),
    )
    m = standing_episode(sc, None)
    assert m["overlap_s"] > 1.0, m
    assert_stayed_put(m)


def test_pedestrian_geoms_are_visible_but_touch_nothing() -> None:
    world = World(DIFF_DRIVE, n_peds=3, ped_radius_m=PED_RADIUS_M, physics_dt_s=DIFF_DRIVE.timestep_s)
    for j in range(3):
        g = world.model.geom(f"ped{j}")
        assert g.type[0] == mujoco.mjtGeom.mjGEOM_CYLINDER and g.rgba[3] > 0
        assert (int(g.contype[0]), int(g.conaffinity[0])) == (0, 0)
