import dataclasses

import numpy as np
import pytest

from simcrowd.core.errors import ConfigError, UnknownNameError
from simcrowd.core.types import History, Observation, PlanResult, PlanStatus
from simcrowd.prediction.predictors.baselines import ConstantVelocity
from simcrowd.simulation.planners import (
    DWA,
    ORCA,
    PLANNERS,
    GoToGoal,
    PlannerConformanceError,
    SocialForce,
    StandStill,
    StopAndWait,
    check_planner,
    make_planner,
)
from simcrowd.simulation.planners.social_force import repulsion
from simcrowd.simulation.robots import DIFF_DRIVE
from simcrowd.simulation.robots.diff_drive import unicycle_step


@pytest.mark.parametrize("name", sorted(PLANNERS))
def test_every_registered_planner_conforms(name: str) -> None:
    check_planner(make_planner(name, robot=DIFF_DRIVE, control_dt_s=0.1), DIFF_DRIVE)


def test_a_misspelt_option_names_the_closest_one() -> None:
    with pytest.raises(UnknownNameError, match="did you mean 'stop_distance_m'"):
        make_planner("stop-and-wait", robot=DIFF_DRIVE, control_dt_s=0.1, stop_distance=1.0)


@dataclasses.dataclass
class Raises(GoToGoal):
    name: str = "raises"

    def plan(self, observation, forecast):
        raise RuntimeError("solver blew up")


@dataclasses.dataclass
class Mutates(GoToGoal):
    name: str = "mutates"

    def plan(self, observation, forecast):
        observation.pose[0] += 1.0
        return super().plan(observation, forecast)


@dataclasses.dataclass
class Speeding(GoToGoal):
    name: str = "speeding"

    def plan(self, observation, forecast):
        return PlanResult(PlanStatus.SOLVED, np.array([5.0, 0.0]))


@pytest.mark.parametrize(
    ("planner", "message"),
    [
        (Raises, "a failed solve must come back as a PlanStatus"),
        (Mutates, "changed its observation"),
        (Speeding, "beyond the robot's limits"),
    ],
)
def test_the_checker_catches_broken_planners(planner, message) -> None:
    with pytest.raises(PlannerConformanceError, match=message):
        check_planner(planner(robot=DIFF_DRIVE, control_dt_s=0.1), DIFF_DRIVE)


def obs_with(ped_xy: tuple[float, float], ped_vel: tuple[float, float]) -> Observation:
    p = np.array(ped_xy) + 0.4 * np.array(ped_vel) * np.arange(-7, 1)[:, None]
    return Observation(
        0.0, np.array([0.0, 0.0, 0.0]), np.zeros(2), np.array([10.0, 0.0]), np.array([1]),
        History.full(p[None]), 0.3, 0.3,
    )  # fmt: skip


def test_stop_and_wait_stops_for_someone_ahead_not_behind() -> None:
    p = StopAndWait(robot=DIFF_DRIVE, control_dt_s=0.1)
    p.reset(goal=np.array([10.0, 0.0]), rng=np.random.default_rng(0))
    ahead = p.plan(obs_with((1.5, 0.0), (0.0, 0.0)), None)
    assert ahead.command[0] == 0.0 and ahead.info["waiting"] == 1.0
    leaving = obs_with((-0.8, 0.0), (-1.0, 0.0))  # close behind, walking away
    fc = ConstantVelocity().forecast(leaving.history, horizon=12, n_samples=0, rng=np.random.default_rng(0))
    behind = p.plan(leaving, fc)
    assert behind.command[0] > 0 and behind.info["waiting"] == 0.0
    far = p.plan(obs_with((0.0, 5.0), (0.0, 1.0)), None)
    assert far.command[0] > 0
    standing = p.plan(obs_with((-0.6, 0.0), (0.0, 0.0)), None)  # 0.1 m behind, surface to surface
    assert standing.command[0] > 0 and standing.info["waiting"] == 0.0
    touching = p.plan(obs_with((0.5, 0.0), (0.0, 0.0)), None)  # ahead and already in contact
    assert touching.command[0] == 0.0


def test_stop_and_wait_looks_as_far_as_its_lookahead_past_its_horizon() -> None:
    """Someone standing 6.5 m ahead: within a 6 s look-ahead (path to 7.2 m) even with the reported
    path 4 s long; not within the default 2 s."""
    obs = obs_with((6.5, 0.0), (0.0, 0.0))
    for lookahead, waits in ((2.0, 0.0), (6.0, 1.0)):
        p = StopAndWait(robot=DIFF_DRIVE, control_dt_s=0.1, lookahead_s=lookahead)
        p.reset(goal=np.array([10.0, 0.0]), rng=np.random.default_rng(0))
        res = p.plan(obs, None)
        assert res.info["waiting"] == waits and res.path.shape == (20, 2)  # horizon_s: 4 s of 0.2 s


def test_go_to_goal_turns_toward_the_goal_and_brakes_on_it() -> None:
    p = GoToGoal(robot=DIFF_DRIVE, control_dt_s=0.1)
    p.reset(goal=np.array([0.0, 5.0]), rng=np.random.default_rng(0))
    v, w = p.command(np.array([0.0, 0.0, 0.0]))  # goal 90 degrees to the left
    assert v == pytest.approx(0.0, abs=1e-12) and w > 0
    v, _ = p.command(np.array([0.0, 4.99, np.pi / 2]))
    assert v == 0.0  # within 5 cm: stop
    v, _ = p.command(np.array([0.0, 0.0, np.pi / 2]))
    assert v == pytest.approx(DIFF_DRIVE.max_speed_m_s)


def test_stand_still_commands_zero_and_plans_to_stay_put() -> None:
    assert "stand-still" in PLANNERS
    p = make_planner("stand-still", robot=DIFF_DRIVE, control_dt_s=0.1)
    assert isinstance(p, StandStill) and not p.uses_forecast
    p.reset(goal=np.array([10.0, 0.0]), rng=np.random.default_rng(0))
    for obs in (obs_with((1.0, 0.0), (-1.0, 0.0)), obs_with((0.0, 5.0), (0.0, 1.0))):
        obs = dataclasses.replace(obs, pose=np.array([2.0, -1.0, 0.7]))
        res = p.plan(obs, None)
        assert res.status is PlanStatus.SOLVED
        np.testing.assert_array_equal(res.command, [0.0, 0.0])
        assert res.path.shape == (20, 2)  # horizon_s 4 s at the drawn path's 0.2 s steps
        np.testing.assert_array_equal(res.path, np.tile([2.0, -1.0], (20, 1)))


def walk_past(planner, ped_start, ped_vel, steps: int = 100) -> tuple[float, np.ndarray]:
    """The robot from (0, 0) facing its goal (8, 0); one pedestrian walking from ``ped_start`` at
    ``ped_vel`` (blind), constant-velocity forecasts. Smallest surface distance (10 ms substeps) and
    the final pose."""
    planner.reset(goal=np.array([8.0, 0.0]), rng=np.random.default_rng(0))
    pose, twist = np.zeros(3), np.zeros(2)
    start, vel = np.asarray(ped_start, float), np.asarray(ped_vel, float)
    dmin = np.inf
    for k in range(steps):
        t = 0.1 * k
        hist = History.full((start + vel * t + 0.4 * vel * np.arange(-7, 1)[:, None])[None])
        obs = Observation(t, pose.copy(), twist.copy(), np.array([8.0, 0.0]), np.array([1]), hist, 0.3, 0.3)
        fc = ConstantVelocity().forecast(hist, horizon=12, n_samples=0, rng=np.random.default_rng(0))
        res = planner.plan(obs, fc if planner.uses_forecast else None)
        for s in range(10):
            pose = unicycle_step(pose, res.command[0], res.command[1], 0.01)
            dmin = min(dmin, float(np.linalg.norm(pose[:2] - start - vel * (t + 0.01 * (s + 1)))) - 0.6)
        twist = res.command
    return dmin, pose


@pytest.mark.parametrize("name", ["orca", "dwa"])
@pytest.mark.parametrize(
    ("ped_start", "ped_vel"),
    [((3.0, 0.1), (0.0, 0.0)), ((7.0, 0.2), (-1.0, 0.0)), ((4.0, -3.0), (0.0, 1.0))],
    ids=["standing", "head-on", "crossing"],
)
def test_orca_and_dwa_get_past_a_pedestrian_without_contact(name, ped_start, ped_vel) -> None:
    p = make_planner(name, robot=DIFF_DRIVE, control_dt_s=0.1)
    dmin, pose = walk_past(p, ped_start, ped_vel)
    assert dmin > 0.0
    assert np.hypot(pose[0] - 8.0, pose[1]) < 1.0  # and it got (nearly) there in 10 s


def test_orca_reuses_the_crowds_avoidance_and_steers_the_diff_drive() -> None:
    p = make_planner("orca", robot=DIFF_DRIVE, control_dt_s=0.1)
    assert isinstance(p, ORCA)  # for its command(), which the Planner protocol does not have
    p.reset(goal=np.array([10.0, 0.0]), rng=np.random.default_rng(0))
    free = p.plan(obs_with((0.0, 8.0), (0.0, 0.0)), None)  # nobody near: straight to the goal
    np.testing.assert_allclose(free.info["orca_vx"], DIFF_DRIVE.max_speed_m_s)
    blocked = p.plan(obs_with((1.5, 0.0), (-1.0, 0.0)), None)  # walking at it: ORCA sidesteps
    assert abs(blocked.info["orca_vy"]) > 0.1 and blocked.command[1] != 0.0
    v, w = p.command(np.zeros(3), np.array([0.0, -1.0]))  # velocity to the right: turn in place
    assert abs(v) < 1e-9 and w < 0


def test_dwa_samples_only_the_dynamic_window() -> None:
    p = make_planner("dwa", robot=DIFF_DRIVE, control_dt_s=0.1)
    assert isinstance(p, DWA)  # for its window(), which the Planner protocol does not have
    v, w = p.window(np.array([0.5, 0.0]))
    a, alpha = DIFF_DRIVE.max_accel_m_s2 * 0.1, DIFF_DRIVE.max_turn_accel_rad_s2 * 0.1
    assert v.min() >= 0.5 - a - 1e-9 and v.max() <= 0.5 + a + 1e-9
    assert np.abs(w).max() <= alpha + 1e-9
    wheel = (np.abs(v) + 0.5 * DIFF_DRIVE.wheel_base_m * np.abs(w)) / DIFF_DRIVE.wheel_radius_m
    assert wheel.max() <= DIFF_DRIVE.max_wheel_speed_rad_s + 1e-9


@pytest.mark.parametrize(
    ("name", "options", "message"),
    [
        ("orca", {"share": 0.0}, "share: expected a share of the avoidance in"),
        ("orca", {"v_min_m_s": 0.5}, "v_min_m_s: expected a speed of at most 0 m/s"),
        ("orca", {"v_min_m_s": -2.0}, r"v_min_m_s: expected a speed in \[-1.2, 0\]"),
        ("dwa", {"v_samples": 1}, "v_samples: expected 2 to 200 samples"),
        ("dwa", {"clearance_weight": -1.0}, "clearance_weight: expected a non-negative number"),
        ("dwa", {"sim_time_s": 0.0}, "sim_time_s: expected a positive number"),
        ("social-force", {"sigma_m": 0.0}, "sigma_m: expected a positive number"),
        ("social-force", {"fov_deg": 400.0}, "fov_deg: expected an angle in"),
        ("social-force", {"tau_s": 0.05}, r"tau_s: expected at least the control period \(0.1 s\)"),
        ("social-force", {"v_min_m_s": -2.0}, r"v_min_m_s: expected a speed in \[-1.2, 0\]"),
    ],
)
def test_baseline_options_that_cannot_work_are_refused(name, options, message) -> None:
    with pytest.raises(ConfigError, match=message):
        make_planner(name, robot=DIFF_DRIVE, control_dt_s=0.1, **options)


@pytest.mark.parametrize(
    ("ped_start", "ped_vel"),
    [
        ((3.0, 0.1), (0.0, 0.0)),
        ((7.0, 0.2), (-1.0, 0.0)),
        ((8.0, 0.0), (-1.0, 0.0)),
        ((4.0, -3.0), (0.0, 1.0)),
        ((2.5, 0.0), (-1.4, 0.0)),  # the robot already on the stretch they walk in step_s
    ],
    ids=["standing", "head-on", "dead-ahead", "crossing", "on-its-line"],
)
def test_social_force_gets_past_a_pedestrian_without_contact(ped_start, ped_vel) -> None:
    p = make_planner("social-force", robot=DIFF_DRIVE, control_dt_s=0.1)
    dmin, pose = walk_past(p, ped_start, ped_vel, steps=200)
    assert dmin > 0.0
    assert np.hypot(pose[0] - 8.0, pose[1]) < 0.3  # slowed where the forces balance, but there in 20 s


def test_social_force_pushes_away_most_from_who_walks_at_the_robot_and_is_in_view() -> None:
    r = np.array([[1.0, 0.0], [1.0, 0.0], [1.0, 0.0]])  # the robot 1 m along +x of each pedestrian
    steps = np.array([[0.8, 0.0], [0.0, 0.0], [-0.8, 0.0]])  # walking at it, standing, walking away
    f = repulsion(r, steps, 0.6, 2.1, 0.3)
    assert (f[:, 0] > 0).all() and np.allclose(f[:, 1], 0.0)  # straight away from the pedestrian
    assert f[0, 0] > f[1, 0] > f[2, 0]
    # Standing, b is the centre distance: V0 / sigma exp(-(d - clearance) / sigma).
    assert f[1, 0] == pytest.approx(2.1 / 0.3 * np.exp(-(1.0 - 0.6) / 0.3))
    # On the stretch they will walk in step_s (the ellipse's core, where the gradient of b cancels):
    # pushed square to their way, to their left, so that robot and pedestrian each keep right.
    (on_line,) = repulsion(np.array([[1.0, 0.0]]), np.array([[2.0, 0.0]]), 0.6, 2.1, 0.3)
    assert on_line[0] == pytest.approx(0.0, abs=1e-12) and on_line[1] == pytest.approx(
        2.1 / 0.3 * np.exp(2.0)
    )
    p = SocialForce(robot=DIFF_DRIVE, control_dt_s=0.1)
    p.reset(goal=np.array([10.0, 0.0]), rng=np.random.default_rng(0))
    _, ahead = p.forces(obs_with((1.5, 0.0), (0.0, 0.0)), np.zeros(2))  # the robot at rest
    _, behind = p.forces(obs_with((-1.5, 0.0), (0.0, 0.0)), np.zeros(2))
    assert ahead[0] < 0 < behind[0]  # pushed back from who is ahead, on from who is behind
    assert behind[0] == pytest.approx(-0.5 * ahead[0])  # out of the 200-degree view: half
