import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch
from conftest import write_scene
from test_metrics import R_PED, R_ROBOT, make_log

from simcrowd.core.errors import ConfigError
from simcrowd.core.timebase import DT_S, OBS_LEN
from simcrowd.core.types import EpisodeLog
from simcrowd.simulation import feasibility
from simcrowd.simulation.feasibility import FeasibilityResult, SearchConfig, check_scenario, segment_contacts
from simcrowd.simulation.metrics import METRICS, contact_onsets, episode_metrics
from simcrowd.simulation.metrics.registry import Avoidability
from simcrowd.simulation.prepare import prepare
from simcrowd.simulation.robots.diff_drive import make_robot
from simcrowd.simulation.scenario import Scenario, load_scenario, read_scenario, scenario_names
from simcrowd.tooling.cli import main

SCENARIO = """description = "{what}"
time_limit_s = 12.0

[robot]
start = [-4.0, 0.0]
goal = [4.0, 0.0]

[bounds]
min = [-5.0, -2.0]
max = [5.0, 2.0]

[pedestrians]
source = "replay"
scene = "{scene}"
"""
WALL_Y = (-2.0, -1.2, -0.4, 0.4, 1.2, 2.0)  # 0.8 m apart: the robot needs 2 x (0.3 + 0.3) = 1.2 m


def scenario_file(tmp_path: Path, name: str, rows: list[tuple[float, float, float, float]]) -> Path:
    """A replay scenario across a 10 m x 4 m box with its own recorded scene file beside it."""
    write_scene(tmp_path / f"{name}.txt", sorted(rows))
    path = tmp_path / f"{name}.toml"
    path.write_text(SCENARIO.format(what=name, scene=f"{name}.txt"))
    return path


@pytest.fixture
def clear_way(tmp_path: Path) -> Path:
    # One pedestrian walks along the top edge, one stands in a corner: the middle is free.
    rows = [(10.0 * f, 1.0, -4.0 + 0.3 * f, 1.6) for f in range(40)]
    rows += [(10.0 * f, 2.0, 4.5, -1.7) for f in range(40)]
    return scenario_file(tmp_path, "clear", rows)


@pytest.fixture
def wall(tmp_path: Path) -> Path:
    """Six people standing across the whole width at x = 0 for the whole episode."""
    rows = [(10.0 * f, float(i + 1), 0.0, y) for f in range(40) for i, y in enumerate(WALL_Y)]
    return scenario_file(tmp_path, "wall", rows)


@pytest.fixture
def sweep(tmp_path: Path) -> Path:
    """The same wall walking at 1 m/s from x = 4.5 toward the robot, which can back off to x = -5."""
    rows = [(10.0 * f, float(i + 1), 4.5 - DT_S * f, y) for f in range(40) for i, y in enumerate(WALL_Y)]
    return scenario_file(tmp_path, "sweep", rows)


@pytest.fixture(autouse=True)
def one_thread():
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def verify_path(scenario: Scenario, result: FeasibilityResult, data_dir: Path | None = None) -> None:
    """A slow reference, independent of the search: the path every 0.01 s (straight between its
    0.1 s samples) against each pedestrian in turn, the crowd stepped as the search says it was,
    and the robot's limits from the path's own differences."""
    robot, crowd, bounds, _ = prepare(scenario, seed=scenario.seed, data_dir=data_dir)
    path = result.path
    t = path[:, 0]
    assert t[0] == 0.0 and np.allclose(np.diff(t), 0.1)
    assert np.allclose(path[0, 1:3], scenario.robot.start)
    end = t[-1]
    still = np.repeat(np.asarray(scenario.robot.start, float)[None], OBS_LEN, axis=0)
    while crowd.tick < math.ceil(end / DT_S - 1e-9) + 1:
        crowd.step(still)
    fine = np.linspace(0.0, end, round(end / 0.01) + 1)
    xy = np.column_stack([np.interp(fine, t, path[:, 1]), np.interp(fine, t, path[:, 2])])
    peds = crowd.at_times(fine)
    contact = robot.radius_m + crowd.radius_m
    for j in range(crowd.n_slots):
        d = np.linalg.norm(xy - peds[:, j], axis=1)
        ok = np.isfinite(d)
        assert not (d[ok] < contact - 1e-6).any(), f"contact with pedestrian {crowd.ids[j]}"
    assert (xy >= bounds[0] - 1e-9).all() and (xy <= bounds[1] + 1e-9).all()
    step = np.diff(path[:, 1:3], axis=0)
    speed = np.linalg.norm(step, axis=1) / 0.1
    assert speed.max() <= robot.max_speed_m_s + 1e-6
    assert np.abs(np.diff(speed)).max() <= robot.max_accel_m_s2 * 0.1 + 1e-3
    mid_yaw = path[:-1, 3] + 0.5 * np.angle(np.exp(1j * np.diff(path[:, 3])))
    forward = step[:, 0] * np.cos(mid_yaw) + step[:, 1] * np.sin(mid_yaw)
    assert (forward >= -1e-9).all()  # never backwards
    yaw_rate = np.abs(np.angle(np.exp(1j * np.diff(path[:, 3])))) / 0.1
    assert yaw_rate.max() <= robot.max_turn_rate_rad_s + 1e-6
    if result.feasible:
        gap = np.linalg.norm(path[-1, 1:3] - np.asarray(scenario.robot.goal))
        assert gap <= scenario.robot.goal_tolerance_m and end <= scenario.time_limit_s + 1e-9
        assert result.time_to_goal_s == pytest.approx(end)


def test_the_contact_check_matches_a_per_pedestrian_loop() -> None:
    rng = np.random.default_rng(3)
    robot = rng.uniform(-2, 2, (50, 5, 2)).cumsum(axis=1) * 0.3
    peds = rng.uniform(-2, 2, (5, 40, 2)).cumsum(axis=0) * 0.3
    peds[2:, 7] = np.nan  # leaves after sample 1
    peds[:3, 8] = np.nan  # arrives at sample 3
    radius = 0.6
    hit = segment_contacts(robot, peds, radius)
    assert hit.shape == (50, 4, 40)
    s = np.linspace(0.0, 1.0, 2001)[:, None]
    checked = 0
    for j in range(peds.shape[1]):
        for seg in range(4):
            r = robot[:, seg, None] + s * (robot[:, seg + 1] - robot[:, seg])[:, None]  # (50, 2001, 2)
            p0, p1 = peds[seg, j], peds[seg + 1, j]
            if np.isnan(p0).any() and np.isnan(p1).any():
                assert not hit[:, seg, j].any()
                continue
            if np.isnan(p0).any() or np.isnan(p1).any():  # only the end where it is present
                p, at = (p1, -1) if np.isnan(p0).any() else (p0, 0)
                d = np.linalg.norm(r[:, at] - p, axis=-1)
            else:
                d = np.linalg.norm(r - (p0 + s * (p1 - p0)), axis=-1).min(axis=1)
            sure = np.abs(d - radius) > 1e-3
            assert (hit[sure, seg, j] == (d[sure] < radius)).all()
            checked += int(sure.sum())
    assert checked > 7000


def test_the_pedestrians_near_each_node_are_all_those_that_could_touch_it(tmp_path: Path) -> None:
    # One pedestrian throughout, three more for ticks 10-20 only: a batch across ticks pads.
    rows = [(10.0 * f, 1.0, -3.0 + 0.2 * f, 1.0) for f in range(40)]
    rows += [(10.0 * f, float(i), 2.0 - 0.1 * f, -1.5 + i) for f in range(10, 21) for i in (2, 3, 4)]
    sc = read_scenario(scenario_file(tmp_path, "few", rows))
    _, crowd, _, _ = prepare(sc, seed=0)
    peds = feasibility._Crowd(crowd, np.asarray(sc.robot.start))
    k = np.array([0, 12, 12, 30, 15])
    xy = np.array([[-3.0, 0.5], [0.8, 1.0], [-4.5, -1.9], [3.0, 1.0], [4.5, 1.8]])
    reach = 1.1
    near, slots = peds.near(k, xy, reach)
    assert near.shape[2] >= 2  # more than tick 0 holds: its rows are padded
    assert near.shape[:2] == (5, feasibility.SAMPLES + 1) and slots.shape == (5, near.shape[2])
    for n in range(5):
        times = k[n] * DT_S + 0.1 * np.arange(feasibility.SAMPLES + 1)
        every = crowd.at_times(times)  # (S + 1, P, 2)
        step = np.nanmax(np.linalg.norm(np.diff(every, axis=0), axis=-1), initial=0.0)
        d = np.linalg.norm(every - xy[n], axis=-1)
        want = {
            j
            for j in range(crowd.n_slots)
            if np.isfinite(d[:, j]).any() and np.nanmin(d[:, j]) < reach + step / 2
        }
        got = [int(j) for j in slots[n] if j >= 0]
        assert set(got) == want and len(got) == len(want)
        for q, j in enumerate(slots[n]):
            if j >= 0:
                np.testing.assert_array_equal(near[n, :, q], every[:, j])
            else:
                assert np.isnan(near[n, :, q]).all()


def test_a_clear_way_is_feasible_and_the_path_is_contact_free(clear_way: Path) -> None:
    sc = read_scenario(clear_way)
    r = check_scenario(sc)
    assert r.feasible and r.reason == "goal" and not r.crowd_estimated
    assert r.blocked_from_s is None and r.blocking_pedestrian is None
    # 7.7 m to the tolerance circle at 1.2 m/s after a 1.2 s ramp at 1 m/s^2: 7.0 s at the very best.
    assert r.time_to_goal_s is not None and 7.0 <= r.time_to_goal_s < 8.0
    verify_path(sc, r)


def test_a_wall_across_the_whole_width_is_infeasible_from_when_the_robot_reaches_it(wall: Path) -> None:
    sc = read_scenario(wall)
    r = check_scenario(sc, config=SearchConfig(max_nodes=4000))
    assert not r.feasible and r.time_to_goal_s is None
    assert r.reason in ("node budget", "stalled")  # it can wait in front of the wall until the limit
    # At top speed from rest the robot reaches the wall (x = -0.45 between the middle two) at ~4 s.
    assert r.blocked_from_s is not None and 2.5 <= r.blocked_from_s <= 5.0
    assert r.blocking_pedestrian in (3, 4)  # the two in the middle, at y = -0.4 and 0.4
    assert r.closest_to_goal_m == pytest.approx(4.45, abs=0.15)
    verify_path(sc, r)


def test_a_walking_wall_catches_the_robot_at_the_moment_it_must(sweep: Path) -> None:
    sc = read_scenario(sweep)
    r = check_scenario(sc, config=SearchConfig(max_nodes=4000))
    assert not r.feasible and r.reason == "no survivors"
    # The wall's front (x = 4.5 - t) meets a robot backed up to x = -5 when 4.5 - t + 5 < 0.6
    # (+ the 5 cm margin): after 8.85 s, so the last tick anyone survives to is 8.8 s.
    assert r.blocked_from_s == pytest.approx(8.8) and r.deepest_t_s == pytest.approx(8.8)
    assert r.blocking_pedestrian in range(1, len(WALL_Y) + 1)


def test_the_cli_check_prints_one_line_each_and_exits_2_naming_the_file(
    clear_way: Path, wall: Path, capsys
) -> None:
    assert main(["scenarios", "check", str(clear_way)]) == 0
    out = capsys.readouterr()
    assert out.out.startswith("clear  ok  ") and out.out.count("\n") == 1 and out.err == ""
    assert main(["scenarios", "check", str(clear_way), str(wall)]) == 2
    out = capsys.readouterr()
    lines = out.out.splitlines()
    assert lines[0].startswith("clear ") and " ok " in lines[0]
    assert lines[1].startswith("wall ") and "INFEASIBLE from t = " in lines[1] and "(pedestrian " in lines[1]
    err = out.err.strip().splitlines()
    assert len(err) == 1
    assert err[0].startswith(f"{wall}: no contact-free way to the goal from t = ") and "pedestrian " in err[0]
    assert main(["scenarios", "check", str(clear_way), "--json"]) == 0
    (row,) = json.loads(capsys.readouterr().out)
    assert row["feasible"] is True and row["scenario"] == "clear" and len(row["path"]) > 10
    assert main(["scenarios", "check", "circel-10"]) == 2
    assert "did you mean 'circle-10'" in capsys.readouterr().err


def test_a_reacting_crowd_is_estimated_with_the_robot_standing_still() -> None:
    sc = load_scenario("circle-5")
    r = check_scenario(sc)
    assert r.feasible and r.crowd_estimated
    assert "robot standing at its start" in r.summary()
    verify_path(sc, r)


@pytest.mark.slow
def test_every_shipped_scenario_is_feasible(real_data: Path) -> None:
    """Each shipped scenario has a contact-free way to its goal, and the path found holds up
    against the slow reference (replayed scenes need the data)."""
    failed = {}
    for name in scenario_names():
        sc = load_scenario(name)
        r = check_scenario(sc, data_dir=real_data)
        if not r.feasible:
            failed[name] = f"from t = {r.blocked_from_s:.1f} s ({r.explain()})"
            continue
        verify_path(sc, r, real_data)
    assert failed == {}, failed


# --------------------------------------------------------------------------- one contact


def head_on(gap_m: float, ped_speed: float, *, appear_at_s: float | None = None) -> EpisodeLog:
    """The robot driving at 1 m/s along +x into a pedestrian walking at it, starting ``gap_m``
    apart, logged every 0.02 s for 6 s (the pedestrian absent before ``appear_at_s``)."""
    t = 0.02 * np.arange(301)
    robot = np.column_stack([t, np.zeros_like(t)])
    ped = np.column_stack([gap_m - ped_speed * t, np.zeros_like(t)])[:, None]
    if appear_at_s is not None:
        ped[t < appear_at_s - 1e-9] = np.nan
    return make_log(robot, ped, dt=0.02)


def first_onset_s(log: EpisodeLog) -> float:
    return float(contact_onsets(log).time_s[0] - log.time_s[0])


def test_a_walker_seen_from_afar_could_have_been_avoided_and_the_witness_is_clear() -> None:
    log = head_on(6.0, 1.0)
    onset = first_onset_s(log)
    found = feasibility.contact_avoidable(log, make_robot("diff-drive"), onset)
    assert found.avoidable and found.from_s == pytest.approx(onset - 2.0, abs=0.02)
    assert found.clear_until_s == found.until_s >= onset + 1.0 - 0.4
    # The witness, checked on its own against the logged pedestrian at the same times.
    idx = np.round((found.from_s + 0.1 * np.arange(len(found.path))) / log.physics_dt_s).astype(int)
    assert not segment_contacts(found.path[:, :2], log.ped_positions[idx], R_ROBOT + R_PED).any()
    assert np.hypot(*(found.path[-1, :2] - found.path[0, :2])) > 0.5  # it moved, not a stale pose


def test_a_walker_who_appears_just_ahead_could_not_have_been_avoided() -> None:
    log = head_on(3.2, 1.5, appear_at_s=0.8)  # appears 1.2 m ahead, closing at 2.5 m/s
    onset = first_onset_s(log)
    found = feasibility.contact_avoidable(log, make_robot("diff-drive"), onset, ped=0, sensing_radius_m=8.0)
    assert not found.avoidable
    assert found.from_s == pytest.approx(0.8, abs=0.021)  # from when it came into view
    assert found.clear_until_s < onset


def test_what_the_robot_could_not_yet_see_is_not_held_against_it() -> None:
    log, robot = head_on(6.0, 1.0), make_robot("diff-drive")
    onset = first_onset_s(log)
    assert feasibility.contact_avoidable(log, robot, onset, ped=0).avoidable
    late = feasibility.contact_avoidable(log, robot, onset, ped=0, sensing_radius_m=1.0)
    assert not late.avoidable and late.from_s == pytest.approx((6.0 - 1.0) / 2.0, abs=0.03)


def test_avoidability_is_refused_for_a_crowd_that_reacts() -> None:
    log = head_on(6.0, 1.0)
    log.ped_ticks_without_robot = log.ped_ticks.copy()
    with pytest.raises(ConfigError, match="reacts to the robot"):
        feasibility.contact_avoidable(log, make_robot("diff-drive"), first_onset_s(log))


# --------------------------------------------------------------------------- avoidability as metrics


def walked_into(appear_at_s: float | None = None, at_x: float = 2.0) -> EpisodeLog:
    """The robot standing at the origin, 6 s at 0.02 s, walked into by a pedestrian along -x at
    1 m/s from ``at_x`` (absent before ``appear_at_s``)."""
    t = 0.02 * np.arange(301)
    ped = np.column_stack([at_x - t, np.zeros_like(t)])[:, None]
    if appear_at_s is not None:
        ped[t < appear_at_s - 1e-9] = np.nan
    return make_log(np.zeros((301, 2)), ped, dt=0.02)


def test_a_contact_the_robot_could_have_avoided_voids_the_blind_replay_headline() -> None:
    robot = make_robot("diff-drive")
    seen = head_on(6.0, 1.0)  # shared (both approach), seen from 6 m: avoidable
    assert feasibility.measure_avoidability(seen, robot, sensing_radius_m=8.0) == (0.0, 1.0, 1.0)
    late = head_on(3.2, 1.5, appear_at_s=0.8)  # appears 1.2 m ahead: the goal reached, no avoidable contact
    assert feasibility.measure_avoidability(late, robot, sensing_radius_m=8.0) == (1.0, 0.0, 0.0)
    for log in (seen, late):
        assert episode_metrics(log)["success_no_robot_caused"] == 1.0  # neither contact was the robot's alone
    # Walked into while standing, seen 2 s ahead: the robot could have stepped out of the way.
    standing = feasibility.measure_avoidability(walked_into(), robot, sensing_radius_m=8.0)
    assert standing.collision_avoidable == 1.0 and standing.contacts_avoidable == 1.0


def test_a_pedestrian_appearing_inside_the_robot_is_not_an_avoidable_contact() -> None:
    log = walked_into(appear_at_s=1.0, at_x=1.2)  # in view from t = 1 s at x = 0.2: already overlapping
    robot = make_robot("diff-drive")
    onset = first_onset_s(log)
    assert onset == pytest.approx(1.0)
    assert not feasibility.contact_avoidable(log, robot, onset, ped=0, sensing_radius_m=8.0).avoidable
    assert feasibility.measure_avoidability(log, robot, sensing_radius_m=8.0).contacts_avoidable == 0.0


def test_contacts_past_the_search_bound_are_counted_by_cause() -> None:
    robot = make_robot("diff-drive")
    both, ped = head_on(6.0, 1.0), walked_into()
    assert feasibility.measure_avoidability(both, robot, max_onsets=0).contacts_avoidable == 1.0
    assert feasibility.measure_avoidability(ped, robot, max_onsets=0).contacts_avoidable == 0.0
    assert feasibility.measure_avoidability(ped, robot, max_onsets=1).contacts_avoidable == 1.0  # searched


def test_avoidability_is_not_computable_for_a_crowd_that_reacts() -> None:
    log = head_on(6.0, 1.0)
    log.crowd_reacts = True
    assert all(math.isnan(v) for v in feasibility.measure_avoidability(log, make_robot("diff-drive")))
    assert all(math.isnan(episode_metrics(log)[k]) for k in Avoidability._fields)  # NaN until measured


def test_the_batch_measures_avoidability_on_blind_replay(wall: Path) -> None:
    from simcrowd.tooling.batch import EpisodeSpec, run_one

    out = run_one(EpisodeSpec(str(wall), "go-to-goal", (), "cv", 0))["metrics"]
    assert list(out) == list(METRICS)
    assert out["collision"] == 1.0 and out["collision_robot_caused"] == 1.0
    assert out["contacts_avoidable"] >= 1.0 and out["collision_avoidable"] == 1.0  # it could have stopped
    assert out["success_no_avoidable_contact"] == 0.0
