"""Episode metrics on hand-made logs whose right answers are known exactly."""

from __future__ import annotations

import math

import numpy as np
import pytest

from simcrowd.core.errors import ConfigError
from simcrowd.core.types import EpisodeLog, Forecast, PlanResult, PlanStatus
from simcrowd.prediction.forecast_scores import mahalanobis_sq
from simcrowd.simulation.metrics import (
    CAUSES,
    GROUPS,
    METRICS,
    appeared_near,
    collision_events,
    contact_onsets,
    episode_metrics,
    format_metrics,
    freezing_time_s,
    metric_series,
    path_length_m,
    surface_distances,
    swept_min_distances,
    time_to_collision_s,
)

# NaN arithmetic must never warn: absent pedestrians and empty groups are handled explicitly.
pytestmark = pytest.mark.filterwarnings("error")

R_ROBOT, R_PED = 0.3, 0.25
R = R_ROBOT + R_PED


def make_log(
    robot_xy: np.ndarray,
    peds: np.ndarray | None = None,
    *,
    dt: float = 0.01,
    goal: tuple[float, float] | None = None,
    start: tuple[float, float] | None = None,
    tol: float = 0.3,
    time_limit_s: float = 1000.0,
    control_every: int = 10,
    plans: list[PlanResult] | None = None,
    forecasts: list[tuple[np.ndarray, Forecast] | None] | None = None,
    ped_ticks_without_robot: np.ndarray | None = None,
    end_reason: str = "goal",
) -> EpisodeLog:
    """An EpisodeLog from a robot path ``(S, 2)`` and pedestrian paths ``(S, P, 2)`` sampled every ``dt``.

    Heading and the measured twist come from forward differences of the path (the heading is kept
    while the robot stands); ticks are every 0.4 s of the physics samples, control steps every
    ``control_every`` samples; goal defaults to the last robot position, start to the first.
    """
    robot_xy = np.asarray(robot_xy, dtype=np.float64)
    s = len(robot_xy)
    t = dt * np.arange(s)
    peds = np.zeros((s, 0, 2)) if peds is None else np.asarray(peds, dtype=np.float64)
    step = np.diff(robot_xy, axis=0)
    moving = np.hypot(step[:, 0], step[:, 1]) > 0
    heading = np.zeros(s)
    for i in range(1, s):
        heading[i] = math.atan2(step[i - 1, 1], step[i - 1, 0]) if moving[i - 1] else heading[i - 1]
    if s > 1:
        heading[0] = heading[1]  # facing the first step: no turn at the start
    v = np.hypot(step[:, 0], step[:, 1]) / dt
    w = np.angle(np.exp(1j * np.diff(heading))) / dt
    v, w = (np.append(x, x[-1:]) if s > 1 else np.zeros(s) for x in (v, w))  # the last sample keeps its twist
    tick_idx = np.arange(0, s, round(0.4 / dt))
    ctrl_idx = np.arange(0, s, control_every)
    c = len(ctrl_idx)
    return EpisodeLog(
        scenario="hand-made",
        physics_dt_s=dt,
        robot_radius_m=R_ROBOT,
        ped_radius_m=R_PED,
        start=np.asarray(start if start is not None else robot_xy[:1].reshape(-1)[:2], dtype=np.float64),
        goal=np.asarray(goal if goal is not None else robot_xy[-1:].reshape(-1)[:2], dtype=np.float64),
        goal_tolerance_m=tol,
        time_limit_s=time_limit_s,
        time_s=t,
        robot_pose=np.column_stack([robot_xy, heading]),
        robot_twist=np.column_stack([v, w]),
        ped_ids=np.arange(100, 100 + peds.shape[1]),
        ped_positions=peds,
        tick_time_s=t[tick_idx],
        ped_ticks=peds[tick_idx],
        ped_ticks_without_robot=ped_ticks_without_robot,
        handed_over_at_s=np.full(peds.shape[1], np.nan),
        control_time_s=t[ctrl_idx],
        plans=plans
        if plans is not None
        else [PlanResult(PlanStatus.SOLVED, np.zeros(2), solve_time_s=1e-3)] * c,
        forecasts=forecasts if forecasts is not None else [None] * c,
        end_reason=end_reason,
    )


def line(p0: tuple[float, float], p1: tuple[float, float], n: int) -> np.ndarray:
    """``n + 1`` evenly spaced points from p0 to p1, both included, (n + 1, 2)."""
    return np.linspace(p0, p1, n + 1)


# -- outcome and safety --------------------------------------------------------------------------


def test_head_on_collision() -> None:
    robot = line((0, 0), (10, 0), 1000)  # 1 m/s for 10 s
    ped = line((10, 0), (0, 0), 1000)[:, None]  # towards it at 1 m/s: centres meet at t = 5 s
    m = episode_metrics(make_log(robot, ped, goal=(10, 0)))
    assert m["collision"] == 1.0 and m["collision_count"] == 1.0
    assert m["success"] == 0.0 and math.isnan(m["time_to_goal_s"])  # reached the goal, but hit someone
    assert m["min_distance_m"] == pytest.approx(-R, abs=1e-9)  # centres coincide at the sample t = 5 s
    assert m["min_ttc_s"] == 0.0
    ttc = time_to_collision_s(make_log(robot, ped, goal=(10, 0)))
    assert ttc[0, 0] == pytest.approx((10 - R) / 2, abs=1e-9)  # gap / closing speed
    assert ttc[-1, 0] == np.inf  # moving apart after passing through
    # TTC < 2 s from gap 4 m (t = 2.725 s) until the contact ends (t = 5.275 s).
    assert m["ttc_below_2s_frac"] == pytest.approx(255 / 1001, abs=2 / 1001)


def test_a_pedestrian_walking_into_a_standing_robot_is_a_collision_at_rest() -> None:
    robot = np.zeros((1001, 2))
    ped = line((5, 0), (-5, 0), 1000)[:, None]
    m = episode_metrics(make_log(robot, ped, goal=(10, 0)))  # commands v = 0 throughout
    assert m["collision_count"] == 1.0 and m["collision_at_rest_count"] == 1.0
    drive = [PlanResult(PlanStatus.SOLVED, np.array([1.0, 0.0]))] * 101
    path, other = line((0, 0), (10, 0), 1000), line((10, 0), (0, 0), 1000)[:, None]
    moving = episode_metrics(make_log(path, other, plans=drive))
    assert moving["collision_count"] == 1.0 and moving["collision_at_rest_count"] == 0.0


def test_one_pedestrian_touched_twice_counts_two_events() -> None:
    robot = np.concatenate([line((0, 0), (10, 0), 1000), line((10, 0), (0, 0), 1000)[1:]])
    ped = np.tile([[[5.0, 0.0]]], (len(robot), 1, 1))
    log = make_log(robot, ped, goal=(20, 0))
    assert collision_events(log).tolist() == [2]
    assert episode_metrics(log)["collision_count"] == 2.0


def test_near_miss_at_ten_centimetres() -> None:
    robot = line((0, 0), (10, 0), 1000)
    y = R + 0.1
    ped = np.tile([[[5.0, y]]], (1001, 1, 1))
    m = episode_metrics(make_log(robot, ped))
    assert m["collision"] == 0.0 and m["collision_count"] == 0.0 and m["success"] == 1.0
    assert m["min_distance_m"] == pytest.approx(0.1, abs=1e-6)
    dx = np.abs(robot[:, 0] - 5.0)
    # d < c  <=>  dx^2 < (R + c)^2 - y^2
    assert m["discomfort_frac"] == pytest.approx(np.mean(dx**2 < (R + 0.2) ** 2 - y**2), abs=1e-12)
    assert m["proxemics_intimate_frac"] == pytest.approx(np.mean(dx**2 < (R + 0.45) ** 2 - y**2), abs=1e-12)
    assert m["discomfort_frac"] > 0 and m["proxemics_intimate_frac"] > m["discomfort_frac"]
    closest = np.hypot(dx, y) - R
    assert m["mean_distance_m"] == pytest.approx(closest.mean(), abs=1e-12)
    personal = np.mean((closest >= 0.45) & (closest < 1.2))
    assert m["proxemics_personal_frac"] == pytest.approx(personal, abs=1e-12)


def test_fast_pass_between_samples_is_caught_by_the_swept_check() -> None:
    # 20 m/s at 0.1 s samples: the robot is at x = 4 and x = 6, the pedestrian at x = 5, 0.2 m aside.
    robot = line((0, 0), (10, 0), 5)
    ped = np.tile([[[5.0, 0.2]]], (6, 1, 1))
    log = make_log(robot, ped, dt=0.1)
    assert np.nanmin(surface_distances(log)) > 0.4  # sample-only checking would see no contact
    m = episode_metrics(log)
    assert m["collision"] == 1.0 and m["collision_count"] == 1.0
    assert m["min_distance_m"] == pytest.approx(0.2 - R, abs=1e-12)


def test_swept_minimum_and_event_count_against_dense_sampling() -> None:
    rng = np.random.default_rng(3)
    s, p, dense = 60, 4, 4001
    robot = np.cumsum(rng.normal(0, 0.4, (s, 2)), axis=0)
    peds = (
        robot[:, None, :] + rng.normal(0, 0.5, (1, p, 2)) + np.cumsum(rng.normal(0, 0.3, (s, p, 2)), axis=0)
    )
    peds[10:14, 1] = np.nan  # absent for a while
    log = make_log(robot, peds, dt=0.1)
    swept = swept_min_distances(log)
    f = np.linspace(0, 1, dense)[:, None, None, None]
    rel = robot[:, None, :] - peds
    path = rel[:-1] + f * (rel[1:] - rel[:-1])  # (dense, S - 1, P, 2)
    d_dense = np.hypot(path[..., 0], path[..., 1]) - R
    ref = d_dense.min(axis=0)
    assert np.array_equal(np.isnan(swept), np.isnan(ref))
    ok = ~np.isnan(ref)
    assert (swept[ok] <= ref[ok] + 1e-12).all()
    np.testing.assert_allclose(swept[ok], ref[ok], atol=1e-3)
    # Events: rising edges of contact along the dense path, a gap (absence) breaking the run.
    want = []
    for j in range(p):
        seq = np.concatenate([d_dense[:-1, i, j] for i in range(s - 1)])  # absent segments are NaN
        contact = seq < 0
        want.append(int((contact & ~np.concatenate([[False], contact[:-1]])).sum()))
    assert sum(want) > 0
    assert collision_events(log).tolist() == want


# -- who caused a contact -------------------------------------------------------------------------

BLAME = (
    "collision_robot_caused",
    "collision_shared",
    "collision_pedestrian_caused",
    "collision_excl_appeared",
    "contacts_robot_caused",
    "contacts_pedestrian_caused",
    "contacts_both",
    "contacts_appeared_near",
    "peds_appeared_near",
)


def blame(m: dict[str, float]) -> dict[str, float]:
    return {k: m[k] for k in BLAME}


def blame_of(
    robot_caused: int = 0, ped_caused: int = 0, both: int = 0, near: int = 0, peds_near: int = 0
) -> dict[str, float]:
    return {
        "collision_robot_caused": float(robot_caused > 0),
        "collision_shared": float(both > 0),
        "collision_pedestrian_caused": float(ped_caused > 0),
        "collision_excl_appeared": float(robot_caused + ped_caused + both > 0),
        "contacts_robot_caused": float(robot_caused),
        "contacts_pedestrian_caused": float(ped_caused),
        "contacts_both": float(both),
        "contacts_appeared_near": float(near),
        "peds_appeared_near": float(peds_near),
    }


def test_robot_driving_into_a_standing_pedestrian_is_robot_caused() -> None:
    robot = line((0, 0), (10, 0), 1000)  # 1 m/s
    ped = np.tile([[[5.0, 0.0]]], (1001, 1, 1))
    log = make_log(robot, ped)
    m = episode_metrics(log)
    assert m["collision"] == 1.0 and m["collision_count"] == 1.0
    assert blame(m) == blame_of(robot_caused=1)
    on = contact_onsets(log)
    assert len(on) == 1 and CAUSES[int(on.cause[0])] == "robot"
    assert on.time_s[0] == pytest.approx(5.0 - R, abs=1e-9)  # where d crosses 0, not a sample after
    assert on.robot_approach_m_s[0] == pytest.approx(1.0, abs=1e-9)
    assert on.ped_approach_m_s[0] == pytest.approx(0.0, abs=1e-12)


def test_pedestrian_walking_into_a_standing_robot_is_pedestrian_caused() -> None:
    robot = np.tile([[0.0, 0.0]], (1001, 1))
    ped = line((5, 0), (-5, 0), 1000)[:, None]  # 1 m/s towards the robot and through it
    log = make_log(robot, ped, goal=(10, 0))
    m = episode_metrics(log)
    assert m["collision_count"] == 1.0 and blame(m) == blame_of(ped_caused=1)
    on = contact_onsets(log)
    assert on.ped_approach_m_s[0] == pytest.approx(1.0, abs=1e-9)
    assert on.robot_approach_m_s[0] == pytest.approx(0.0, abs=1e-12)


def test_pedestrian_veering_into_the_side_of_a_moving_robot_is_pedestrian_caused() -> None:
    # The robot drives at 1 m/s along x, across the line of centres: it is not driving into anyone.
    # The pedestrian walks beside it at the same pace, 2 m to its left, and drifts in at 0.5 m/s.
    robot = line((0, 0), (10, 0), 1000)
    ped = np.column_stack([robot[:, 0], np.linspace(2.0, -3.0, 1001)])[:, None]
    log = make_log(robot, ped)
    m = episode_metrics(log)
    assert m["collision_count"] == 1.0 and blame(m) == blame_of(ped_caused=1)
    on = contact_onsets(log)
    assert on.robot_approach_m_s[0] == pytest.approx(0.0, abs=1e-9)
    assert on.ped_approach_m_s[0] == pytest.approx(0.5, abs=1e-9)


def test_both_approaching_is_both() -> None:
    robot = line((0, 0), (10, 0), 1000)
    ped = line((10, 0), (0, 0), 1000)[:, None]  # head on, 1 m/s each
    log = make_log(robot, ped, goal=(10, 0))
    m = episode_metrics(log)
    assert m["collision_count"] == 1.0 and blame(m) == blame_of(both=1)
    # Shared: neither the robot's nor the pedestrian's alone.
    assert m["collision_shared"] == 1.0 and m["contacts_both"] == 1.0
    assert m["collision_robot_caused"] == 0.0 and m["collision_pedestrian_caused"] == 0.0
    on = contact_onsets(log)
    np.testing.assert_allclose([on.robot_approach_m_s[0], on.ped_approach_m_s[0]], [1.0, 1.0], atol=1e-9)


def _through(ped: np.ndarray, *, time_limit_s: float = 1000.0) -> dict[str, float]:
    """The metrics of the robot driving (0, 0) -> (10, 0) at 1 m/s, its goal, among ``ped (1001, P, 2)``."""
    return episode_metrics(
        make_log(line((0, 0), (10, 0), 1000), ped, goal=(10, 0), time_limit_s=time_limit_s)
    )


def test_success_without_a_robot_caused_contact_forgives_only_what_the_robot_did_not_do_alone() -> None:
    standing = np.tile([[[5.0, 0.0]]], (1001, 1, 1))  # driven into: the robot's
    head_on = line((10, 0), (0, 0), 1000)[:, None]  # both approach: shared
    robot_x = line((0, 0), (10, 0), 1000)[:, 0]
    veering = np.column_stack([robot_x, np.linspace(2.0, -3.0, 1001)])[:, None]  # the pedestrian's
    appears = np.full((1001, 1, 2), np.nan)
    appears[300:] = [4.0, 0.0]  # appears 1 m ahead, then driven into: counted apart
    clear = np.tile([[[5.0, 3.0]]], (1001, 1, 1))
    got = {
        name: (m["success"], m["success_no_robot_caused"])
        for name, m in {
            "robot": _through(standing),
            "shared": _through(head_on),
            "pedestrian": _through(veering),
            "appeared": _through(appears),
            "none": _through(clear),
            "robot and pedestrian": _through(np.concatenate([standing, veering], axis=1)),
            "late": _through(clear, time_limit_s=5.0),
        }.items()
    }
    assert got == {
        "robot": (0.0, 0.0),
        "shared": (0.0, 1.0),
        "pedestrian": (0.0, 1.0),
        "appeared": (0.0, 1.0),
        "none": (1.0, 1.0),
        "robot and pedestrian": (0.0, 0.0),
        "late": (0.0, 0.0),  # the goal at 10 s, after the 5 s limit
    }


@pytest.mark.parametrize(
    ("robot_speed", "ped_speed", "cause"), [(0.05, 0.0, 0), (0.0, 0.05, 1), (0.03, 0.06, 1)]
)
def test_slow_contacts_go_to_the_faster_approach(robot_speed: float, ped_speed: float, cause: int) -> None:
    # Neither above 0.1 m/s: the pedestrian is blamed only if it approaches faster than the robot.
    t = 0.01 * np.arange(2001)
    robot = np.column_stack([robot_speed * t, np.zeros_like(t)])
    ped = np.column_stack([R + 0.05 - ped_speed * t, np.zeros_like(t)])[:, None]
    on = contact_onsets(make_log(robot, ped))
    assert len(on) == 1 and on.cause.tolist() == [cause]
    np.testing.assert_allclose([on.robot_approach_m_s[0], on.ped_approach_m_s[0]], [robot_speed, ped_speed])


def test_fast_pass_between_samples_is_blamed_at_the_crossing() -> None:
    # 20 m/s at 0.1 s samples (see the swept check): at the sample after the step, the pedestrian is
    # already behind the robot; the line of centres is taken where the contact begins.
    robot = line((0, 0), (10, 0), 5)
    ped = np.tile([[[5.0, 0.2]]], (6, 1, 1))
    log = make_log(robot, ped, dt=0.1)
    on = contact_onsets(log)
    assert len(on) == 1 and on.step.tolist() == [2] and on.cause.tolist() == [0]
    ahead = math.sqrt(R**2 - 0.2**2)  # centre gap along x where d crosses 0
    assert on.time_s[0] == pytest.approx(0.2 + (1.0 - ahead) / 20.0, abs=1e-9)
    assert on.robot_approach_m_s[0] == pytest.approx(20.0 * ahead / R, abs=1e-9)


def test_pedestrian_appearing_beside_the_robot_is_counted_apart_and_not_blamed() -> None:
    robot = line((0, 0), (10, 0), 1000)  # 1 m/s: driving into it would be the robot's doing
    ped = np.full((1001, 1, 2), np.nan)
    ped[300:] = [4.0, 0.0]  # appears at t = 3 s, 1 m ahead of the robot (at x = 3), and stands
    log = make_log(robot, ped)
    assert appeared_near(log).tolist() == [True]
    m = episode_metrics(log)
    assert m["collision"] == 1.0 and m["collision_count"] == 1.0  # a collision all the same
    assert m["success"] == 0.0
    assert blame(m) == blame_of(near=1, peds_near=1)
    on = contact_onsets(log)
    assert on.appeared_near.tolist() == [True] and on.cause.tolist() == [0]  # the cause is still known


def test_pedestrian_appearing_far_from_the_robot_is_not_flagged() -> None:
    robot = line((0, 0), (10, 0), 1000)
    ped = np.full((1001, 1, 2), np.nan)
    ped[300:] = [8.0, 0.0]  # appears 5 m ahead of the robot
    log = make_log(robot, ped)
    assert appeared_near(log).tolist() == [False]
    m = episode_metrics(log)
    assert m["collision_count"] == 1.0 and blame(m) == blame_of(robot_caused=1)


def test_only_first_appearances_after_the_start_within_2m_are_flagged() -> None:
    robot = np.tile([[0.0, 0.0]], (501, 1))
    peds = np.full((501, 4, 2), np.nan)
    peds[:, 0] = [1.0, 0.0]  # 1 m away from the first sample: part of the scene, not an artefact
    peds[100:, 1] = [0.0, 1.9]  # appears 1.9 m away (centre to centre): flagged
    peds[100:, 2] = [0.0, -2.1]  # appears 2.1 m away: not flagged
    peds[100:200, 3] = [6.0, 0.0]  # first seen 6 m away, then reappears 1 m away: not flagged
    peds[300:, 3] = [0.0, 1.0]
    log = make_log(robot, peds, goal=(5, 0))
    assert appeared_near(log).tolist() == [False, True, False, False]
    m = episode_metrics(log)
    assert m["peds_appeared_near"] == 1.0 and m["collision"] == 0.0 and blame(m) == blame_of(peds_near=1)


def test_contact_counts_by_cause_add_up_to_the_collision_count() -> None:
    rng = np.random.default_rng(5)
    s, p = 400, 6
    robot = np.cumsum(rng.normal(0, 0.05, (s, 2)), axis=0)
    peds = (
        robot[:, None, :] + rng.normal(0, 1.0, (1, p, 2)) + np.cumsum(rng.normal(0, 0.05, (s, p, 2)), axis=0)
    )
    peds[:50, 2] = np.nan  # appears later, somewhere near the robot
    peds[100:130, 4] = np.nan  # absent for a while
    log = make_log(robot, peds, dt=0.02)
    m = episode_metrics(log)
    on = contact_onsets(log)
    assert len(on) == m["collision_count"] == collision_events(log).sum() > 3
    assert np.bincount(on.ped, minlength=p).tolist() == collision_events(log).tolist()
    parts = ("contacts_robot_caused", "contacts_pedestrian_caused", "contacts_both", "contacts_appeared_near")
    assert sum(m[k] for k in parts) == m["collision_count"]
    assert (np.diff(on.time_s) >= 0).all()


# -- efficiency ----------------------------------------------------------------------------------


def test_rectangle_detour_has_known_length_ratio_and_spl() -> None:
    legs = [line((0, 0), (0, 1), 10), line((0, 1), (4, 1), 40)[1:], line((4, 1), (4, 0), 10)[1:]]
    tail = line((4, 0), (4, -1), 10)[1:]  # after the goal: not counted
    robot = np.concatenate([*legs, tail])
    log = make_log(robot, dt=0.1, goal=(4, 0), tol=0.05)
    assert path_length_m(log) == pytest.approx(6.0, abs=1e-6)
    m = episode_metrics(log)
    assert m["success"] == 1.0
    assert m["path_length_m"] == pytest.approx(6.0, abs=1e-6)
    assert m["straight_line_m"] == pytest.approx(4.0, abs=1e-12)
    assert m["path_length_ratio"] == pytest.approx(1.5, abs=1e-6)
    assert m["spl"] == pytest.approx(4.0 / 6.0, abs=1e-6)
    assert m["time_to_goal_s"] == pytest.approx(6.0, abs=1e-9)  # 60 steps of 0.1 m at 0.1 s


def test_time_to_goal_is_the_first_sample_within_tolerance() -> None:
    robot = line((0, 0), (6, 0), 600)
    m = episode_metrics(make_log(robot, goal=(5, 0), tol=0.255))
    assert m["success"] == 1.0 and m["timeout"] == 0.0
    assert m["time_to_goal_s"] == pytest.approx(4.75, abs=1e-9)  # x = 4.75 is the first within 0.255 m
    assert m["path_length_m"] == pytest.approx(4.75, abs=1e-9)
    assert m["spl"] == 1.0  # the path stops short of the goal centre: length < straight line


def test_timeout() -> None:
    robot = line((0, 0), (1, 0), 1000)  # 0.1 m/s for 10 s towards a goal 10 m away
    m = episode_metrics(make_log(robot, goal=(10, 0), time_limit_s=10.0, end_reason="timeout"))
    assert m["timeout"] == 1.0 and m["success"] == 0.0 and m["collision"] == 0.0
    assert math.isnan(m["time_to_goal_s"]) and m["spl"] == 0.0
    assert m["path_length_m"] == pytest.approx(1.0, abs=1e-9)
    assert m["duration_s"] == pytest.approx(10.0, abs=1e-9)


def test_goal_reached_after_the_time_limit_is_a_timeout() -> None:
    robot = line((0, 0), (5, 0), 500)
    m = episode_metrics(make_log(robot, goal=(5, 0), tol=0.1, time_limit_s=4.0))
    assert m["success"] == 0.0 and m["timeout"] == 1.0


def test_freezing_time_excludes_waiting_at_the_goal() -> None:
    dt = 0.01
    robot = np.concatenate(
        [
            line((0, 0), (2, 0), 200),  # 2 s at 1 m/s
            np.tile([[2.0, 0.0]], (300, 1)),  # 3 s frozen
            line((2, 0), (4, 0), 200)[1:],  # 2 s at 1 m/s
            np.tile([[4.0, 0.0]], (200, 1)),  # 2 s standing at the goal: not freezing
        ]
    )
    log = make_log(robot, dt=dt, goal=(4, 0))
    assert abs(freezing_time_s(log) - 3.0) <= dt
    m = episode_metrics(log)
    assert abs(m["freezing_time_s"] - 3.0) <= dt
    # The stop: 1 m/s to 0 within a control period, seen in the period means.
    assert m["accel_max_abs_m_s2"] == pytest.approx(1.0 / 0.1, rel=0.2)


def test_start_equal_to_goal() -> None:
    robot = np.tile([[1.0, 2.0]], (101, 1))
    m = episode_metrics(make_log(robot, goal=(1, 2)))
    assert m["success"] == 1.0 and m["time_to_goal_s"] == 0.0
    assert m["path_length_m"] == 0.0 and m["straight_line_m"] == 0.0
    assert math.isnan(m["path_length_ratio"]) and m["spl"] == 1.0
    assert m["freezing_time_s"] == 0.0  # at the goal from the start


def test_smoothness_of_a_constant_acceleration() -> None:
    dt, a = 0.01, 0.5
    t = dt * np.arange(1000)  # whole control periods: the period means all cover 10 samples
    robot = np.column_stack([0.5 * a * t**2, np.zeros_like(t)])
    log = make_log(robot, dt=dt)
    log.robot_twist[:, 0] = a * t  # the exact speed (forward differences lag by half a step)
    m = episode_metrics(log)
    assert m["accel_mean_abs_m_s2"] == pytest.approx(a, abs=1e-6)
    assert m["accel_max_abs_m_s2"] == pytest.approx(a, abs=1e-6)
    assert m["jerk_max_abs_m_s3"] == pytest.approx(0.0, abs=1e-6)
    assert m["ang_accel_max_abs_rad_s2"] == pytest.approx(0.0, abs=1e-9)


# -- crowd ---------------------------------------------------------------------------------------


def test_pedestrian_disturbance_speed_loss_heading_change_and_displacement() -> None:
    dt, k_ticks = 0.01, 60
    robot_at = np.array([12.0, 0.0])
    stand = np.tile(robot_at, (40 * (k_ticks - 1) + 1, 1))

    def near(p: np.ndarray) -> bool:
        return bool(np.hypot(*(p - robot_at)) - R < 2.0)

    # Ped 0 walks straight and halves its speed near the robot; ped 1 keeps 1 m/s and zig-zags by
    # 0.3 rad per tick near the robot.
    p0, p1 = [np.array([0.0, 1.0])], [np.array([0.0, -1.0])]
    heading, sign = 0.0, 1.0
    for _ in range(k_ticks - 1):
        p0.append(p0[-1] + 0.4 * (0.5 if near(p0[-1]) else 1.0) * np.array([1.0, 0.0]))
        if near(p1[-1]) and len(p1) > 1:
            heading += sign * 0.3
            sign = -sign
        p1.append(p1[-1] + 0.4 * np.array([math.cos(heading), math.sin(heading)]))
    ticks = np.stack([np.array(p0), np.array(p1)], axis=1)  # (K, 2, 2)
    tt = 0.4 * np.arange(k_ticks)
    t = dt * np.arange(len(stand))
    peds = np.stack([np.stack([np.interp(t, tt, ticks[:, j, i]) for i in (0, 1)], -1) for j in (0, 1)], 1)
    log = make_log(stand, peds, dt=dt, ped_ticks_without_robot=ticks + np.array([0.3, 0.4]))
    np.testing.assert_allclose(log.ped_ticks, ticks, atol=1e-12)
    m = episode_metrics(log)
    assert m["ped_speed_loss_m_s"] == pytest.approx((0.5 + 0.0) / 2, abs=1e-9)
    assert m["ped_heading_change_rad"] == pytest.approx((0.0 + 0.3) / 2, abs=1e-9)
    assert m["crowd_displacement_m"] == pytest.approx(0.5, abs=1e-12)
    assert m["crowd_speed_diff_m_s"] == pytest.approx(0.0, abs=1e-12)


def _pushed_crowd(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Six pedestrians at times ``t (N,)`` with the robot of :func:`_pushing_log`, and without it,
    ``(N, 6, 2)`` each: A herded (kept 1 m ahead of the robot, 9 m along its way in the end), B
    stepping 1 m aside as it comes, C 0.3 m aside, E pushed 1 m along but 6 m off the robot's line,
    F pushed 1 m along once the robot has passed it, G pushed 0.8 m along ahead of the robot
    creeping on at 0.05 m/s, too slow to have a direction of travel."""
    robot_x = _robot_x(t)
    one = np.ones_like(t)
    without = np.stack(
        [
            np.column_stack([4.0 * one, 0.0 * one]),
            np.column_stack([8.0 * one, 0.0 * one]),
            np.column_stack([10.0 * one, 2.0 * one]),
            np.column_stack([6.0 * one, 6.0 * one]),
            np.column_stack([3.0 * one, 0.8 * one]),
            np.column_stack([13.5 * one, -1.0 * one]),
        ],
        axis=1,
    )
    moved = np.zeros_like(without)
    moved[:, 0, 0] = np.maximum(4.0, robot_x + 1.0) - 4.0
    moved[:, 1, 1] = np.where(t >= 4.0, 1.0, 0.0)
    moved[:, 2, 1] = 0.3
    moved[:, 3, 0] = np.where(t >= 5.0, 1.0, 0.0)
    moved[:, 4, 0] = np.where(t >= 5.0, 1.0, 0.0)
    moved[:, 5, 0] = np.where(t >= 13.0, 0.8, 0.0)
    return without + moved, without


def _robot_x(t: np.ndarray) -> np.ndarray:
    return np.minimum(t, 12.0) + 0.05 * np.maximum(t - 12.0, 0.0)


def _pushing_log(*, counterfactual: bool = True, reacts: bool | None = None) -> EpisodeLog:
    """The robot driving (0, 0) -> (12, 0) at 1 m/s, then creeping on at 0.05 m/s, 15 s in all,
    among :func:`_pushed_crowd`."""
    t = 0.01 * np.arange(1501)
    with_robot, _ = _pushed_crowd(t)
    tt = t[::40]
    log = make_log(
        np.column_stack([_robot_x(t), np.zeros_like(t)]),
        with_robot,
        goal=(12.0, 0.0),
        ped_ticks_without_robot=_pushed_crowd(tt)[1] if counterfactual else None,
    )
    np.testing.assert_allclose(log.tick_time_s, tt)
    log.crowd_reacts = reacts
    return log


DISPLACEMENT = ("peds_near_count", "peds_displaced_count", "max_displacement_m", "peds_herded_count")


def test_displaced_and_herded_pedestrians_from_the_robot_free_crowd() -> None:
    log = _pushing_log()
    m = episode_metrics(log)
    assert m["collision"] == 0.0  # nobody touched: pushed ahead, not run over
    # Near (within 2 m): A, B, C (1.75 m), F (0.73 m as the robot passes), G (1.25 m); not E (5.45 m).
    # Displaced (> 0.5 m from the robot-free path): A, B, E, F, G; not C (0.3 m).
    # Herded (> 0.5 m along the robot's travel, ahead of it and near): A only. B moved sideways, E
    # is far, F was behind the robot, G was pushed while the robot crept.
    assert {k: m[k] for k in DISPLACEMENT} == {
        "peds_near_count": 5.0,
        "peds_displaced_count": 5.0,
        "max_displacement_m": pytest.approx(_robot_x(log.tick_time_s[-1]) + 1.0 - 4.0, abs=1e-9),
        "peds_herded_count": 1.0,
    }


@pytest.mark.parametrize(("shift", "displaced"), [((1.0, 0.0), 1.0), ((0.0, 1.0), 1.0), ((0.3, 0.0), 0.0)])
def test_a_pedestrian_counts_as_displaced_beyond_half_a_metre(
    shift: tuple[float, float], displaced: float
) -> None:
    robot = np.tile([[0.0, 0.0]], (401, 1))
    ped = np.tile([[[3.0, 0.0]]], (401, 1, 1))
    log = make_log(robot, ped + np.array(shift), ped_ticks_without_robot=ped[::40])
    m = episode_metrics(log)
    assert m["peds_displaced_count"] == displaced and m["peds_herded_count"] == 0.0  # a standing robot
    assert m["max_displacement_m"] == pytest.approx(math.hypot(*shift), abs=1e-12)


def test_a_crowd_that_cannot_react_is_its_own_robot_free_crowd() -> None:
    blind = episode_metrics(_pushing_log(counterfactual=False))  # a replay: nobody moved for the robot
    assert {k: blind[k] for k in DISPLACEMENT} == {
        "peds_near_count": 5.0,
        "peds_displaced_count": 0.0,
        "max_displacement_m": 0.0,
        "peds_herded_count": 0.0,
    }
    assert blind["crowd_displacement_m"] == 0.0 and blind["crowd_speed_diff_m_s"] == 0.0
    unknown = episode_metrics(_pushing_log(counterfactual=False, reacts=True))  # reacts, not run without
    assert unknown["peds_near_count"] == 5.0
    assert all(math.isnan(unknown[k]) for k in DISPLACEMENT[1:])
    assert math.isnan(unknown["crowd_displacement_m"])


# -- planner -------------------------------------------------------------------------------------


def test_planner_health_on_known_solve_times() -> None:
    statuses = [PlanStatus.SOLVED] * 100
    for i in (3, 30, 60):
        statuses[i] = PlanStatus.FALLBACK_PREVIOUS
    for i in (61, 62):
        statuses[i] = PlanStatus.FALLBACK_BRAKE
    statuses[7] = PlanStatus.INACCURATE  # its command is used: not a fallback
    slack = np.zeros(100)
    slack[[5, 6, 9]] = [0.1, 0.2, 0.05]
    slack[10] = 1e-7  # numerical noise, not slack use
    plans = [
        PlanResult(st, np.zeros(2), solve_time_s=(i + 1) * 1e-3, max_slack_m=float(slack[i]))
        for i, st in enumerate(statuses)
    ]
    m = episode_metrics(make_log(line((0, 0), (1, 0), 999), plans=plans))
    assert m["solve_time_p50_ms"] == pytest.approx(50.5, abs=1e-9)
    assert m["solve_time_p99_ms"] == pytest.approx(99.01, abs=1e-9)
    assert m["solve_time_max_ms"] == pytest.approx(100.0, abs=1e-9)
    assert m["fallback_count"] == 5.0 and m["fallback_frac"] == pytest.approx(0.05)
    assert m["max_slack_m"] == pytest.approx(0.2) and m["slack_frac"] == pytest.approx(0.03)


# -- forecast ------------------------------------------------------------------------------------


def _walker(t: np.ndarray) -> np.ndarray:
    return np.array([1.0, 3.0]) + np.multiply.outer(t, [0.5, 0.2])


def _forecast_log(offset: tuple[float, float], absent_after_s: float | None = None) -> EpisodeLog:
    dt, h, fdt, var = 0.01, 12, 0.4, 0.04
    t = dt * np.arange(1001)
    ped = _walker(t)[:, None, :]
    if absent_after_s is not None:
        ped[t > absent_after_s + 1e-9] = np.nan
    forecasts: list[tuple[np.ndarray, Forecast] | None] = []
    for tc in t[::10]:
        mean = _walker(tc + fdt * np.arange(1, h + 1))[None] + np.asarray(offset)
        cov = np.broadcast_to(var * np.eye(2), (1, h, 2, 2)).copy()
        forecasts.append((np.array([100]), Forecast(mean, cov, dt_s=fdt)))
    forecasts[3] = None  # a step without a forecast
    robot = np.tile([[-20.0, -20.0]], (1001, 1))
    return make_log(robot, ped, dt=dt, forecasts=forecasts, goal=(20, 20))


def _expected_points(last_s: float) -> tuple[int, int]:
    """Points with a time inside [0, last_s] and forecasts whose whole horizon is, by brute force."""
    points, full = 0, 0
    for c, tc in enumerate(0.1 * np.arange(101)):
        if c == 3:
            continue
        inside = [tc + 0.4 * k <= last_s + 1e-9 for k in range(1, 13)]
        points += sum(inside)
        full += all(inside)
    return points, full


def test_perfect_forecast_has_zero_error() -> None:
    m = episode_metrics(_forecast_log((0.0, 0.0)))
    assert m["forecast_ade_m"] == pytest.approx(0.0, abs=1e-9)
    assert m["forecast_fde_m"] == pytest.approx(0.0, abs=1e-9)
    assert m["forecast_points"] == _expected_points(10.0)[0]
    # NLL at the mean: log(2 pi sqrt(det)) with the (1 cm)^2 floor of gaussian_nll.
    assert m["forecast_nll"] == pytest.approx(math.log(2 * math.pi * (0.04 + 1e-4)), abs=1e-6)
    assert m["forecast_cov_1sigma"] == 1.0 and m["forecast_cov_2sigma"] == 1.0
    assert math.isnan(m["cc_violation_rate"]) and math.isnan(m["cc_nominal_delta"])


def test_forecast_with_a_known_offset_and_an_absent_pedestrian() -> None:
    m = episode_metrics(_forecast_log((0.3, 0.4), absent_after_s=7.0))
    assert m["forecast_ade_m"] == pytest.approx(0.5, abs=1e-9)
    assert m["forecast_fde_m"] == pytest.approx(0.5, abs=1e-9)
    assert m["forecast_points"] == _expected_points(7.0)[0]
    # squared Mahalanobis distance 0.25 / 0.0401 > 4: outside both ellipses
    assert m["forecast_cov_1sigma"] == 0.0 and m["forecast_cov_2sigma"] == 0.0


def test_fde_counts_only_forecasts_whose_whole_horizon_is_in_the_log() -> None:
    # Make the last step's error tell the forecasts apart: only those ending inside the log count.
    log = _forecast_log((0.0, 0.0))
    full = 0
    for c, entry in enumerate(log.forecasts):
        if entry is None:
            continue
        fc = entry[1]
        fc.mean[:, -1] += np.array([float(c), 0.0])  # final-step error of c metres
        if log.control_time_s[c] + 4.8 <= 10.0 + 1e-9:
            full += c
    m = episode_metrics(log)
    assert m["forecast_fde_m"] == pytest.approx(full / _expected_points(10.0)[1], abs=1e-9)


def test_forecast_steps_between_samples_are_interpolated() -> None:
    # Physics at 0.1 s, forecast steps of 0.25 s: every other step falls between two samples.
    dt, h = 0.1, 8
    t = dt * np.arange(101)
    ped = _walker(t)[:, None, :]
    ped[52] = np.nan  # absent at t = 5.2: the points at 5.25 cannot be interpolated
    forecasts: list[tuple[np.ndarray, Forecast] | None] = []
    expected = 0
    for tc in t[::10]:
        ft = tc + 0.25 * np.arange(1, h + 1)
        mean = _walker(ft)[None] + np.array([0.0, 0.2])
        forecasts.append(
            (np.array([100]), Forecast(mean, np.tile(0.01 * np.eye(2), (1, h, 1, 1)), dt_s=0.25))
        )
        expected += int(np.sum((ft <= 10.0 + 1e-9) & ~((ft > 5.1 + 1e-9) & (ft < 5.3 - 1e-9))))
    log = make_log(np.tile([[-20.0, -20.0]], (101, 1)), ped, dt=dt, forecasts=forecasts, goal=(20, 20))
    m = episode_metrics(log)
    assert m["forecast_points"] == expected
    assert m["forecast_ade_m"] == pytest.approx(0.2, abs=1e-9)  # linear interpolation is exact here
    assert m["forecast_fde_m"] == pytest.approx(0.2, abs=1e-9)


def test_coverage_of_a_calibrated_gaussian() -> None:
    rng = np.random.default_rng(0)
    dt, h, p = 0.01, 12, 20
    t = dt * np.arange(2001)
    home = rng.uniform(-5, 5, (p, 2))
    peds = np.broadcast_to(home, (len(t), p, 2)).copy()  # standing pedestrians: the truth is home
    forecasts: list[tuple[np.ndarray, Forecast] | None] = []
    m2_inside = []
    for tc in t[::10]:
        a = rng.normal(0, 0.4, (p, h, 2, 2))
        cov = a @ a.swapaxes(-1, -2) + 0.05 * np.eye(2)
        chol = np.linalg.cholesky(cov + 1e-4 * np.eye(2))  # the covariance gaussian_nll uses
        z = rng.normal(size=(p, h, 2, 1))
        mean = home[:, None, :] - (chol @ z)[..., 0]  # truth = mean + L z: Mahalanobis^2 = |z|^2
        forecasts.append((np.arange(100, 100 + p), Forecast(mean, cov, dt_s=0.4)))
        inside = tc + 0.4 * np.arange(1, h + 1) <= t[-1] + 1e-9
        m2_inside.append(mahalanobis_sq(mean, cov, np.broadcast_to(home[:, None], mean.shape))[:, inside])
    m = episode_metrics(make_log(np.tile([[30.0, 30.0]], (len(t), 1)), peds, dt=dt, forecasts=forecasts))
    m2 = np.concatenate([x.ravel() for x in m2_inside])
    assert m["forecast_points"] == len(m2) > 40000
    # Exactly what forecast_scores.mahalanobis_sq gives, and close to the calibrated values.
    assert m["forecast_cov_1sigma"] == pytest.approx(np.mean(m2 <= 1.0), abs=1e-12)
    assert m["forecast_cov_2sigma"] == pytest.approx(np.mean(m2 <= 4.0), abs=1e-12)
    assert m["forecast_cov_1sigma"] == pytest.approx(1 - math.exp(-0.5), abs=0.01)  # 0.393
    assert m["forecast_cov_2sigma"] == pytest.approx(1 - math.exp(-2.0), abs=0.01)  # 0.865


def test_forecast_of_an_unknown_pedestrian_is_refused() -> None:
    log = _forecast_log((0.0, 0.0))
    entry = log.forecasts[0]
    assert entry is not None
    log.forecasts[0] = (np.array([7]), entry[1])
    with pytest.raises(ConfigError, match=r"\[7\] are not in log.ped_ids"):
        episode_metrics(log)


# -- edge cases ----------------------------------------------------------------------------------


def test_chance_constraint_violation_rate_counts_planned_positions_near_the_truth() -> None:
    # A pedestrian standing at (5, 0); each control step plans 4 positions 0.5 s apart along y = 0.3
    # from x = 4.4 on: the first two are within 0.65 m of it (violations), the other two are not.
    s = 201
    robot = np.zeros((s, 2))
    ped = np.tile([[[5.0, 0.0]]], (s, 1, 1))
    path = np.array([[4.8, 0.3], [5.2, 0.3], [6.0, 0.3], [7.0, 0.3]])
    info = {"cc_delta": 0.05, "cc_radius_m": 0.65, "path_dt_s": 0.5, "cc_slots": 10.0}
    plans = [PlanResult(PlanStatus.SOLVED, np.zeros(2), path, info=info)] * 21
    fc = Forecast(np.zeros((1, 12, 2)), np.zeros((1, 12, 2, 2)))
    log = make_log(robot, ped, plans=plans, forecasts=[(np.array([100]), fc)] * 21, goal=(9, 0))
    m = episode_metrics(log)
    assert m["cc_nominal_delta"] == pytest.approx(0.05)
    # Steps late in the log lose the rows past its end: count the rows that fit exactly.
    t_c = 0.1 * np.arange(21)
    fits = (t_c[:, None] + 0.5 * np.arange(1, 5)[None]) <= 2.0 + 1e-9  # (21, 4)
    hits = fits[:, :2].sum()
    assert m["cc_violation_rate"] == pytest.approx(hits / fits.sum())


def test_chance_constraints_refuse_a_forecast_of_an_unknown_pedestrian() -> None:
    # A horizon-0 forecast is skipped by the forecast errors but still names the pedestrians the
    # planner constrained: an unknown id must be refused, not measured against another's track.
    s = 201
    ped = np.tile([[[5.0, 0.0]]], (s, 1, 1))
    info = {"cc_delta": 0.05, "cc_radius_m": 0.65, "path_dt_s": 0.5, "cc_slots": 10.0}
    plans = [PlanResult(PlanStatus.SOLVED, np.zeros(2), np.array([[4.8, 0.3]]), info=info)] * 21
    fc = Forecast(np.zeros((1, 0, 2)), np.zeros((1, 0, 2, 2)))
    log = make_log(np.zeros((s, 2)), ped, plans=plans, forecasts=[(np.array([7]), fc)] * 21, goal=(9, 0))
    with pytest.raises(ConfigError, match=r"control step 0: pedestrian ids \[7\] are not in log.ped_ids"):
        episode_metrics(log)


def test_no_pedestrians() -> None:
    log = make_log(line((0, 0), (5, 0), 500))
    m = episode_metrics(log)
    assert m["success"] == 1.0 and m["collision"] == 0.0 and m["collision_count"] == 0.0
    assert m["min_distance_m"] == math.inf and math.isnan(m["mean_distance_m"])
    assert m["discomfort_frac"] == 0.0 and m["proxemics_intimate_frac"] == 0.0
    assert m["min_ttc_s"] == math.inf and m["ttc_below_2s_frac"] == 0.0
    # Nobody to disturb: no one near, displaced or herded; the means over nobody are undefined.
    assert [m[k] for k in ("peds_near_count", "peds_displaced_count", "max_displacement_m")] == [0, 0, 0]
    assert m["peds_herded_count"] == 0.0
    assert all(math.isnan(m[k]) for k in GROUPS["crowd"] if "count" not in k and k != "max_displacement_m")
    assert math.isnan(m["forecast_ade_m"]) and m["forecast_points"] == 0.0
    assert surface_distances(log).shape == (501, 0)
    assert collision_events(log).shape == (0,)
    series = metric_series(log)
    assert np.isnan(series["closest_distance_m"][1]).all()
    assert "inf" in format_metrics(m)


def test_pedestrian_present_only_part_of_the_time() -> None:
    robot = line((0, 0), (10, 0), 1000)
    ped = np.tile([[[5.0, R + 0.5]]], (1001, 1, 1))
    ped[:300] = np.nan
    ped[700:] = np.nan
    ped_single = ped.copy()
    ped_single[:] = np.nan
    ped_single[500] = [[5.0, 0.0]]  # present (and overlapping) for one sample only
    m = episode_metrics(make_log(robot, np.concatenate([ped, ped_single], axis=1)))
    assert m["min_distance_m"] == pytest.approx(-R, abs=1e-12)
    assert m["collision_count"] == 1.0
    present = ~np.isnan(ped[:, 0, 0])
    closest = np.hypot(robot[:, 0] - 5.0, R + 0.5) - R
    closest[500] = -R
    assert m["mean_distance_m"] == pytest.approx(closest[present].mean(), abs=1e-12)


def test_time_to_collision_of_a_pedestrian_that_appears() -> None:
    robot = line((0, 0), (10, 0), 1000)  # 1 m/s
    ped = np.full((1001, 1, 2), np.nan)
    ped[300:800] = [8.0, 0.0]  # standing in the way from t = 3 s to t = 7.99 s
    ttc = time_to_collision_s(make_log(robot, ped))
    assert np.isnan(ttc[299, 0]) and np.isnan(ttc[800, 0])
    assert ttc[300, 0] == pytest.approx(8.0 - 3.0 - R, abs=1e-9)  # one-sided velocity at the edge
    assert ttc[400, 0] == pytest.approx(8.0 - 4.0 - R, abs=1e-9)
    assert ttc[799, 0] == 0.0  # in contact by then


def test_empty_log_is_refused() -> None:
    log = make_log(np.zeros((0, 2)))
    with pytest.raises(ConfigError, match="no physics samples"):
        episode_metrics(log)


def test_mismatched_lengths_are_refused_unless_the_run_errored() -> None:
    log = make_log(line((0, 0), (5, 0), 500))
    log.robot_twist = log.robot_twist[:-3]
    with pytest.raises(ConfigError, match="robot_twist 498"):
        episode_metrics(log)
    log.end_reason = "error: solver crashed"
    m = episode_metrics(log)  # an errored log is cut to the common length
    assert m["error"] == 1.0 and m["duration_s"] == pytest.approx(4.97, abs=1e-9)


def test_single_sample_log() -> None:
    ped = np.array([[[0.2, 0.0]]])
    m = episode_metrics(make_log(np.zeros((1, 2)), ped, goal=(5, 0)))
    assert m["collision"] == 1.0 and m["collision_count"] == 1.0 and m["duration_s"] == 0.0
    assert m["min_distance_m"] == pytest.approx(0.2 - R)


# -- keys, table, series -------------------------------------------------------------------------


def test_keys_are_stable_and_the_table_lists_every_group() -> None:
    robot = line((0, 0), (10, 0), 1000)
    ped = np.tile([[[5.0, 1.0]]], (1001, 1, 1))
    m = episode_metrics(make_log(robot, ped))
    assert tuple(m) == METRICS and len(set(METRICS)) == len(METRICS)
    assert all(type(v) is float for v in m.values())
    table = format_metrics({**m, "extra_thing": 2.5})
    lines = table.splitlines()
    for group in (*GROUPS, "other"):
        assert group in lines
    for k in (*METRICS, "extra_thing"):
        assert sum(line.split()[0] == k for line in lines if line.startswith("  ")) == 1
    assert "  success " in table and lines[lines.index("outcome") + 1].split() == ["success", "1"]


def test_the_table_prints_floating_point_noise_as_zero() -> None:
    # A robot that never turns has angular accelerations of ~1e-15 from the finite differences:
    # the table prints them as 0 (the metrics keep them), and real values to 4 significant digits.
    table = format_metrics(
        {"ang_accel_mean_abs_rad_s2": 4.852e-16, "ang_accel_max_abs_rad_s2": -1.375e-14,
         "min_distance_m": -0.026764, "duration_s": 12.1, "path_length_m": 123456.78,
         "solve_time_p50_ms": 3.2e-05, "spl": -0.0}
    )  # fmt: skip
    printed = dict(line.split() for line in table.splitlines() if line.startswith("  "))
    assert printed == {
        "ang_accel_mean_abs_rad_s2": "0", "ang_accel_max_abs_rad_s2": "0", "min_distance_m": "-0.02676",
        "duration_s": "12.1", "path_length_m": "123457", "solve_time_p50_ms": "3.2e-05", "spl": "0",
    }  # fmt: skip
    assert "e-1" not in table


def test_metric_series_are_at_the_control_rate() -> None:
    robot = line((0, 0), (10, 0), 1000)
    ped = np.tile([[[5.0, 1.0]]], (1001, 1, 1))
    log = make_log(robot, ped)
    series = metric_series(log)
    c = len(log.control_time_s)
    for name in ("closest_distance_m", "robot_speed_m_s", "yaw_rate_rad_s", "solve_time_ms", "min_ttc_s"):
        times, values = series[name]
        assert len(times) == len(values) == c
        np.testing.assert_array_equal(times, log.control_time_s)
    d = np.hypot(robot[:, 0] - 5.0, 1.0) - R
    want = [d[i : i + 10].min() for i in range(0, 1001, 10)]
    np.testing.assert_allclose(series["closest_distance_m"][1], want, atol=1e-12)
    np.testing.assert_allclose(series["robot_speed_m_s"][1][:-1], 1.0, atol=1e-9)
    np.testing.assert_allclose(series["solve_time_ms"][1], 1.0)
