"""Planners that see the walls: the route past obstacles, the MPC's obstacle rows, the walled
conformance case, the feasibility search with obstacles, and real episodes in walled scenes."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
from conftest import REPO

from simcrowd import run_episode
from simcrowd.core.obstacles import Obstacle, ObstacleMap
from simcrowd.core.roadmap import Roadmap, roadmap_of
from simcrowd.core.types import History, Observation
from simcrowd.simulation.crowd.replay import Oracle
from simcrowd.simulation.factories import episode_planner
from simcrowd.simulation.feasibility import SearchConfig, check_scenario
from simcrowd.simulation.planners import PlannerConformanceError, check_planner, make_planner
from simcrowd.simulation.planners.mpc.model import Limits, MPCConfig
from simcrowd.simulation.planners.mpc.qp import Layout, Problem, build_problem, cost_matrix
from simcrowd.simulation.planners.route import next_waypoint
from simcrowd.simulation.robots.diff_drive import DIFF_DRIVE
from simcrowd.simulation.scenario import read_scenario

DATA = REPO / "tests" / "data"
SCENES = ("walled-hallway", "walled-doorway")
MOVERS = ("mpc", "orca", "dwa", "social-force", "stop-and-wait", "go-to-goal")
PILLAR = ObstacleMap([Obstacle("circle", center=(2.0, 0.0), radius_m=0.4)])


def _observation(
    pose: tuple[float, float, float], goal: tuple[float, float], walls: ObstacleMap
) -> Observation:
    hist = History(np.zeros((0, 8, 2)), np.zeros((0, 8), bool))
    return Observation(0.0, np.array(pose, float), np.zeros(2), np.array(goal, float), np.arange(0), hist,
                       DIFF_DRIVE.radius_m, 0.3, walls)  # fmt: skip


@pytest.mark.parametrize("planner", MOVERS)
@pytest.mark.parametrize("scene", SCENES)
def test_each_planner_reaches_the_goal_past_the_walls_without_touching_them(scene: str, planner: str) -> None:
    scenario = read_scenario(DATA / f"{scene}.toml")
    # The straight line runs into the pillar, or into the wall beside the doorway.
    walls = scenario.obstacle_map
    assert walls.blocked(np.array([scenario.robot.start]), np.array([scenario.robot.goal]))[0]
    result = run_episode(scenario, episode_planner(planner, scenario), Oracle(), seed=0, counterfactual=False)
    m = result.metrics
    assert m["obstacle_contact"] == 0.0, f"{planner} touched an obstacle at {m['obstacle_first_contact_s']} s"
    assert m["success"] == 1.0, f"{planner} did not reach the goal in {scene}"
    gap = walls.distance(result.log.robot_pose[:, :2])[0] - result.log.robot_radius_m
    assert gap.min() > 0.0


def test_without_the_route_go_to_goal_runs_into_the_pillar() -> None:
    # The same scene and planner with the map withheld from the planner: the check above can fail.
    scenario = read_scenario(DATA / "walled-hallway.toml")
    blind = episode_planner("go-to-goal", scenario)
    plan = blind.plan
    blind.plan = lambda obs, fc: plan(dataclasses.replace(obs, obstacles=ObstacleMap()), fc)  # type: ignore[method-assign, assignment]
    m = run_episode(scenario, blind, Oracle(), seed=0, counterfactual=False).metrics
    assert m["obstacle_contact"] == 1.0 and m["success"] == 0.0


def test_the_route_heads_for_a_corner_and_the_roadmap_is_built_once_per_map() -> None:
    wp, rest = next_waypoint(PILLAR, 0.3, np.array([0.0, 0.0]), np.array([4.0, 0.0]))
    assert abs(wp[1]) > 0.4 and 4.0 < rest < 4.5  # beside the pillar, a little longer than straight
    assert not PILLAR.blocked(np.zeros((1, 2)), wp[None], 0.3)[0]
    assert roadmap_of(PILLAR, 0.5) is roadmap_of(PILLAR, 0.5)
    np.testing.assert_array_equal(
        next_waypoint(ObstacleMap(), 0.3, np.zeros(2), np.array([4.0, 0.0]))[0], [4, 0]
    )
    corners = Roadmap(PILLAR, 0.5).route(np.zeros(2), np.array([4.0, 0.0]))
    assert len(corners) >= 2 and np.array_equal(corners[-1], [4.0, 0.0])
    legs = np.diff(np.vstack([np.zeros((1, 2)), corners]), axis=0)
    length = Roadmap(PILLAR, 0.5).route_length(np.zeros(2), np.array([4.0, 0.0]))
    assert np.linalg.norm(legs, axis=1).sum() == pytest.approx(length)


def test_the_qp_carries_the_obstacle_rows_and_the_plan_keeps_the_clearance() -> None:
    cfg = MPCConfig()
    lim = Limits.of(DIFF_DRIVE, cfg)
    lay, open_lay = Layout(cfg, lim, walls=True), Layout(cfg, lim)
    assert (
        lay.nrow - open_lay.nrow == 2 * cfg.obstacle_slots * cfg.horizon
    )  # the rows and their slacks' bounds
    n = cfg.horizon
    z_bar = np.zeros((n + 1, 5))
    z_bar[:, 0] = np.linspace(0.0, 8.0, n + 1)  # straight through the pillar at x = 2, and on
    z_bar[:, 3] = 1.0

    def past_the_pillar(c: MPCConfig) -> Problem:
        """The problem along z_bar with no pedestrian in view."""
        return build_problem(
            lay, c, lim, z_now=z_bar[0], u_prev=np.zeros(2), z_bar=z_bar, u_bar=np.zeros((n, 2)),
            ref=z_bar[1:, :2], mu=np.full((c.slots, n, 2), 1e3), cov=np.zeros((c.slots, n, 2, 2)),
            active=np.zeros(c.slots, bool), radius_m=0.7, kappa_row=0.0, P=cost_matrix(lay, c),
            obstacles=PILLAR, obstacle_radius_m=0.35,
        )  # fmt: skip

    prob = past_the_pillar(cfg)
    rows = lay.r_ob + cfg.obstacle_slots * np.arange(n)  # each step's first obstacle row
    lower = prob.lower[rows]
    near = np.linalg.norm(z_bar[1:, :2] - [2.0, 0.0], axis=1) - 0.4 <= cfg.obstacle_range_m
    assert near.any() and (~near).any()
    assert np.isfinite(lower[near]).all() and np.isneginf(lower[~near]).all()
    # Row = normal . p >= normal . c + r at the pillar's closest point c, in A as built.
    a = lay.to_csc(prob.A_data)
    k = int(np.flatnonzero(near)[0])
    normal = prob.obstacle_normal[k, 0]
    np.testing.assert_allclose(a[rows[k], lay.iz[k + 1, :2]].toarray()[0], normal, atol=1e-12)
    c = np.array([2.0, 0.0]) + 0.4 * normal  # the normal points from the surface toward p
    plain = normal @ c + 0.35
    # Raised by the room the robot has beyond the row now, decayed to the step's time: the plan may
    # close on the pillar at most at obstacle_approach_rate.
    room = normal @ z_bar[0, :2] - plain
    assert room > 0
    t = cfg.dt_s * (k + 1)
    assert lower[k] == pytest.approx(plain + room * np.exp(-cfg.obstacle_approach_rate * t))
    flat = past_the_pillar(dataclasses.replace(cfg, obstacle_approach_rate=0.0))
    assert flat.lower[rows[k]] == pytest.approx(plain)
    # The solved plan, from the robot facing the pillar, keeps the clearance (the exact distance).
    mpc = make_planner("mpc", robot=DIFF_DRIVE, control_dt_s=0.1)
    mpc.reset(goal=np.array([4.0, 0.0]), rng=np.random.default_rng(0))
    obs = _observation((0.0, 0.0, 0.0), (4.0, 0.0), PILLAR)
    for _ in range(3):
        res = mpc.plan(obs, None)
        assert not res.status.is_fallback
        clearance = PILLAR.distance(res.path)[0] - DIFF_DRIVE.radius_m - cfg.obstacle_margin_m
        assert clearance.min() > -cfg.slack_tol_m
        # Nor does it close on the pillar faster than the approach rate lets it.
        now = PILLAR.distance(obs.pose[None, :2])[0][0] - DIFF_DRIVE.radius_m - cfg.obstacle_margin_m
        times = cfg.dt_s * np.arange(1, n + 1)
        assert (clearance >= now * np.exp(-cfg.obstacle_approach_rate * times) - cfg.slack_tol_m).all()
        assert res.info["obstacle_clearance_min_m"] == pytest.approx(clearance.min())
        # As driven: one control step on, at the planned speed (the MPC's own first state).
        obs = dataclasses.replace(obs, pose=np.array([*res.path[0], 0.0]), twist=res.command)


@pytest.mark.parametrize("planner", ["go-to-goal", "stop-and-wait", "orca", "dwa", "social-force", "mpc",
                                     "mpc-mean", "mpc-ipopt"])  # fmt: skip
def test_the_walled_conformance_case(planner: str) -> None:
    check_planner(make_planner(planner, robot=DIFF_DRIVE, control_dt_s=0.1), DIFF_DRIVE, walls=True)


def test_the_walled_case_refuses_a_planner_that_does_not_move_in_one_line() -> None:
    with pytest.raises(PlannerConformanceError, match="walled case: the robot did not get through") as e:
        check_planner(make_planner("stand-still", robot=DIFF_DRIVE, control_dt_s=0.1), DIFF_DRIVE, walls=True)
    assert "\n" not in str(e.value)
    check_planner(
        make_planner("stand-still", robot=DIFF_DRIVE, control_dt_s=0.1), DIFF_DRIVE
    )  # the contract only


def test_the_feasibility_search_goes_through_the_doorway_and_not_through_a_wall(tmp_path: Path) -> None:
    scenario = read_scenario(DATA / "walled-doorway.toml")
    found = check_scenario(scenario)
    assert found.feasible, found.summary()
    gap = scenario.obstacle_map.distance(found.path[:, 1:3])[0] - DIFF_DRIVE.radius_m
    assert gap.min() >= 0.05 - 1e-9  # the search's margin
    crossing = found.path[int(np.argmin(np.abs(found.path[:, 1]))), 2]
    assert 1.0 < crossing < 2.4  # through the doorway
    # The doorway walled up: the goal is out of reach.
    closed = tmp_path / "closed.toml"
    text = (DATA / "walled-doorway.toml").read_text()
    closed.write_text(text + '\n[[obstacles]]\nkind = "box"\ncenter = [0.0, 1.7]\nsize = [0.2, 1.6]\n')
    shut = check_scenario(read_scenario(closed), config=SearchConfig(max_nodes=3000))
    assert not shut.feasible and math.isfinite(shut.closest_to_goal_m) and shut.closest_to_goal_m > 3.0


def _hallway_pass(seed: int, time_limit_s: float, **mpc: float) -> tuple[dict[str, float], np.ndarray, list]:
    """The shipped hallway-passing scene (six walkers coming head-on down a 2.4 m hallway) with the
    MPC on constant-velocity forecasts."""
    from simcrowd.simulation.factories import episode_predictor
    from simcrowd.simulation.scenario import load_scenario

    sc = dataclasses.replace(load_scenario("hallway-pass-medium"), time_limit_s=time_limit_s)
    res = run_episode(sc, episode_planner("mpc", sc, **mpc), episode_predictor("cv", sc), seed=seed,
                      counterfactual=False)  # fmt: skip
    return res.metrics, res.log.robot_pose[:, 0], res.log.plans


def _retreat_m(x: np.ndarray) -> float:
    """The farthest the robot ever went back along x from the farthest it had come."""
    return float((np.maximum.accumulate(x) - x).max())


def test_without_the_yield_people_coming_head_on_push_the_mpc_back_down_the_hallway() -> None:
    # People coming head-on leave no plan that keeps their back-off, and the cheapest feasible one
    # drives back ahead of them, for as long as they come: 8 m at seed 1, out of time.
    m, x, _ = _hallway_pass(1, 40.0, yield_retreat_m=0.0)
    assert _retreat_m(x) > 3.0 and m["success_no_robot_caused"] == 0.0


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_the_mpc_steps_aside_to_the_wall_rather_than_retreating_down_a_hallway(seed: int) -> None:
    m, x, plans = _hallway_pass(seed, 40.0)
    assert m["success_no_robot_caused"] == 1.0 and m["obstacle_contact"] == 0.0
    assert _retreat_m(x) < 0.6
    assert any(p.info.get("yield") == 1.0 for p in plans)
