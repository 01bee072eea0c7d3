import dataclasses
import json

import numpy as np
import pytest

from simcrowd.core.errors import ConfigError, ScenarioError, UnknownNameError
from simcrowd.core.types import History
from simcrowd.prediction.data import DT_S, load_scene, scene_from_rows
from simcrowd.simulation.crowd import PRE, GroundTruth, Oracle, build_crowd
from simcrowd.simulation.crowd.avoidance import AvoidanceParams
from simcrowd.simulation.crowd.state import GOAL_REACHED_M, CrowdModel
from simcrowd.simulation.crowd.validation import (
    METRICS,
    Tally,
    simulate_scene,
    standing,
    validate,
    validate_scenes,
)
from simcrowd.simulation.factories import shared_social_pec
from simcrowd.simulation.scenario import CrowdSpec, RobotSpec, Scenario, SpawnSpec

INF = np.array([[-1e9, -1e9], [1e9, 1e9]])


def recorded_scene():
    """Pedestrian 1 walks +x through frames 0..59; 2 enters at frame 10 and leaves at 30; 3 stands."""
    rows = []
    for f in range(60):
        rows.append((10.0 * f, 1.0, -6.0 + 0.5 * f * DT_S * 2.5, 1.0))
        if 10 <= f <= 30:
            rows.append((10.0 * f, 2.0, 3.0, -4.0 + 0.4 * (f - 10)))
        rows.append((10.0 * f, 3.0, 8.0, 8.0))
    return scene_from_rows("toy", np.array(rows))


def scenario(source: str, **crowd) -> Scenario:
    spec = CrowdSpec(source=source, **crowd)
    return Scenario("toy", RobotSpec(start=(-8.0, -8.0), goal=(8.0, -8.0)), spec, time_limit_s=12.0)


def crowd_of(source: str, *, seed: int = 0, **kw):
    net = None if source == "replay" else shared_social_pec("all").net
    recorded = source != "social-pec" or kw["spawn"].kind == "window"
    sc = scenario(source, scene="biwi_eth" if recorded else None, **kw)
    scene = recorded_scene() if sc.crowd.scene else None
    c = build_crowd(sc, scene=scene, net=net, rng=np.random.default_rng(seed), bounds=INF, robot_radius_m=0.3)
    return c.reset(np.random.default_rng(seed + 100)), scene


def test_replay_follows_the_recording_and_pedestrians_come_and_go() -> None:
    crowd, scene = crowd_of("replay", start_s=2.0)
    for _ in range(20):
        crowd.step(np.zeros((8, 2)))
    ticks = crowd.ticks()  # (21, P, 2) from 2.0 s
    k0 = 5
    slot = {int(i): j for j, i in enumerate(crowd.ids)}
    np.testing.assert_allclose(ticks[:, slot[1]], scene.pos[k0 : k0 + 21, 0])
    present2 = np.isfinite(ticks[:, slot[2], 0])
    np.testing.assert_array_equal(present2, scene.present[k0 : k0 + 21, 1])
    mid = crowd.at_times(np.array([0.2]))[0, slot[1]]  # half-way between ticks
    np.testing.assert_allclose(mid, 0.5 * (ticks[0, slot[1]] + ticks[1, slot[1]]))


def test_oracle_returns_the_recorded_future() -> None:
    crowd, scene = crowd_of("replay")
    slots = np.array([0])
    truth = GroundTruth(crowd, slots, 0.0, robot_ticks=(), robot_state=np.zeros(5))
    fc = Oracle().forecast_truth(truth, horizon=12, n_samples=0)
    np.testing.assert_allclose(fc.mean[0], scene.pos[1:13, 0])
    assert (fc.cov == 0).all()
    # From an observed history alone there is no true future to read.
    with pytest.raises(ScenarioError, match="only works inside an episode"):
        Oracle().forecast(
            History.full(np.zeros((1, 8, 2))), horizon=12, n_samples=0, rng=np.random.default_rng(0)
        )


def test_social_pec_crowd_is_seeded_and_reacts_to_the_robot() -> None:
    spawn = SpawnSpec(kind="circle", count=6, radius_m=4.0)

    def run(seed: int, robot: np.ndarray | None):
        crowd, _ = crowd_of("social-pec", seed=seed, spawn=spawn, noise_scale=0.5)
        for _ in range(15):
            crowd.step(robot)
        return crowd.ticks()

    near = np.zeros((8, 2))  # the robot standing in the middle of the circle
    far = np.full((8, 2), 500.0)
    a, b = run(0, near), run(0, near)
    np.testing.assert_array_equal(a, b)  # same seed, same crowd
    assert not np.allclose(run(1, near), a, equal_nan=True)  # another seed, another crowd
    without = run(0, None)
    np.testing.assert_array_equal(run(0, far), without)  # out of everyone's context: no effect
    assert np.nanmax(np.abs(a - without)) > 0.05  # in the middle of them: they react


def test_a_window_newcomer_near_the_robot_stops_replaying_at_once() -> None:
    """Pedestrian 2 enters at tick 10 and would be replayed, blind, until tick 18. With the robot
    1.5 m ahead of it at tick 12 the model takes it over there (and its path leaves the recording);
    far from the robot, its replay runs the full 8 ticks."""
    slot2 = 1
    far = np.full((8, 2), -100.0)
    near, scene = crowd_of("social-pec", spawn=SpawnSpec(kind="window", count=0), sampling="mean")
    alone, _ = crowd_of("social-pec", spawn=SpawnSpec(kind="window", count=0), sampling="mean")
    for _ in range(12):
        near.step(far)
        alone.step(far)
    ahead = near.ticks()[-1, slot2] + [0.0, 1.5]
    near.step(np.repeat(ahead[None], 8, axis=0))
    alone.step(far)
    assert near.handed_over_at[slot2] == pytest.approx(12 * DT_S) and near.model_from[slot2] == 12
    assert np.isnan(alone.handed_over_at).all() and alone.model_from[slot2] == 10 + PRE
    for _ in range(3):
        near.step(far)
        alone.step(far)
    np.testing.assert_allclose(alone.ticks()[10:16, slot2], scene.pos[10:16, 1])  # still replayed
    assert np.abs(near.ticks()[13:16, slot2] - scene.pos[13:16, 1]).max() > 1e-3  # the model's


def test_hand_over_replays_until_the_robot_comes_close() -> None:
    crowd, scene = crowd_of("hand-over", handover_distance_m=2.0)
    slot1 = 0
    track = np.full((8, 2), -100.0)
    for _ in range(5):
        crowd.step(track)
    np.testing.assert_allclose(crowd.ticks()[:, slot1], scene.pos[:6, 0])
    assert np.isnan(crowd.handed_over_at).all()
    here = crowd.ticks()[-1, slot1]
    crowd.step(np.repeat(here[None] + [0.0, 1.5], 8, axis=0))  # the robot 1.5 m away
    assert crowd.handed_over_at[slot1] == pytest.approx(5 * DT_S)
    for _ in range(6):
        crowd.step(track)
    after = crowd.ticks()[7:, slot1]
    assert np.isfinite(after).all()
    assert np.abs(after - scene.pos[7:13, 0]).max() > 1e-3  # Social-PEC now, not the recording
    assert np.isnan(crowd.handed_over_at[1:]).all()


def test_nobody_enters_the_world_beside_the_robot() -> None:
    """Pedestrian 2's track begins at tick 10 at (3, -4). With the robot 0.5 m from there the entry
    waits, and happens at the same place once the robot has gone; far from the robot, on time."""
    slot2 = 1
    far = np.full((8, 2), -100.0)
    beside = np.repeat(np.array([[3.0, -4.5]]), 8, axis=0)
    on_time, scene = crowd_of("hand-over", handover_distance_m=0.1)
    held, _ = crowd_of("hand-over", handover_distance_m=0.1)
    for _ in range(14):
        on_time.step(far)
        held.step(beside)
    assert np.isnan(on_time.ticks()[:10, slot2]).all()
    np.testing.assert_allclose(on_time.ticks()[10, slot2], scene.pos[10, 1])
    assert np.isnan(held.ticks()[:15, slot2]).all()  # held while the robot stands there
    for _ in range(2):
        held.step(far)
    entered = held.ticks()[:, slot2]
    first = int(np.flatnonzero(np.isfinite(entered[:, 0]))[0])
    assert first == 15
    np.testing.assert_allclose(entered[first], scene.pos[10, 1])  # its recorded entry, later


def test_window_source_replays_the_first_eight_steps_then_predicts() -> None:
    crowd, scene = crowd_of("social-pec", spawn=SpawnSpec(kind="window", count=0), sampling="mean")
    for _ in range(20):
        crowd.step(np.full((8, 2), -100.0))
    # Each recorded pedestrian is replayed for its first 8 ticks, then Social-PEC takes over.
    assert crowd.model_from[0] == PRE and crowd.model_from[1] == 10 + PRE
    ticks = crowd.ticks()
    np.testing.assert_allclose(ticks[:8, 0], scene.pos[:8, 0])
    np.testing.assert_allclose(ticks[10:18, 1], scene.pos[10:18, 1])
    assert np.isfinite(ticks[8:, 0]).all() and np.abs(ticks[9:, 0] - scene.pos[9:21, 0]).max() > 1e-3


def test_spawned_pedestrians_keep_clear_of_the_robot_start() -> None:
    sc = scenario("social-pec", spawn=SpawnSpec(kind="circle", count=20, radius_m=6.0))
    sc = dataclasses.replace(sc, robot=RobotSpec(start=(-6.0, 0.0), goal=(6.0, 0.0)))
    for seed in range(5):
        c = build_crowd(
            sc,
            scene=None,
            net=shared_social_pec("all").net,
            rng=np.random.default_rng(seed),
            bounds=INF,
            robot_radius_m=0.3,
        )
        now = c.at_times(np.zeros(1))[0]
        assert (np.linalg.norm(now - [-6.0, 0.0], axis=1) >= 0.9).all()


# ---------------------------------------------------------------- the reactive crowd


def _walkers(tracks: dict[int, list[tuple[float, float]]], n_frames: int = 60):
    """A recorded scene: each id's (x, y) at every frame (a straight line from its first two)."""
    rows = []
    for pid, pts in tracks.items():
        a, b = np.array(pts[0]), np.array(pts[1])
        for f in range(n_frames):
            p = a + (b - a) * f / (n_frames - 1)
            rows.append((10.0 * f, float(pid), *p))
    return scene_from_rows("toy", np.array(rows))


def _closest(model: str, scene, **options) -> float:
    run = simulate_scene(scene, CrowdModel(model, **options), shared_social_pec("all").net)
    sim = run.simulated
    d = np.linalg.norm(sim[:, :, None] - sim[:, None], axis=-1)
    d[:, np.arange(sim.shape[1]), np.arange(sim.shape[1])] = np.inf
    return float(np.nanmin(d))


def test_a_walker_aimed_at_someone_standing_goes_around_them() -> None:
    """Social-PEC's crowd deviates by at most 1 cm and passes 2 cm centre to centre; the reactive one
    goes around."""
    scene = _walkers({1: [(-8.0, 0.02), (16.0, 0.02)], 2: [(0.0, 0.0), (0.0, 0.0)]})
    assert _closest("social-pec", scene) < 0.4
    assert _closest("reactive", scene) >= 0.6


def test_two_walkers_head_on_pass_apart() -> None:
    """Walkers pass as close as the recordings show strangers do (two radii + gap_m), no closer."""
    scene = _walkers({1: [(-10.0, 0.05), (14.0, 0.05)], 2: [(10.0, -0.05), (-14.0, -0.05)]})
    passing = 2 * 0.3 + AvoidanceParams().gap_m
    assert _closest("social-pec", scene) < 0.4
    assert _closest("reactive", scene) >= passing - 0.01
    assert _closest("orca", scene) >= passing - 0.01


def test_a_group_walks_together_while_strangers_keep_their_distance() -> None:
    """Two side by side 0.5 m apart stay that close; ORCA alone would push them to 0.6 m."""
    scene = _walkers({1: [(-10.0, 0.25), (10.0, 0.25)], 2: [(-10.0, -0.25), (10.0, -0.25)]}, n_frames=40)
    run = simulate_scene(scene, CrowdModel("reactive"), shared_social_pec("all").net)
    d = np.linalg.norm(run.simulated[:, 0] - run.simulated[:, 1], axis=-1)
    assert np.nanmax(d[8:20]) < 0.6 and np.nanmin(d) > 0.3


@pytest.mark.parametrize("awareness, touched", [(0.0, True), (1.0, False)])
def test_robot_awareness_sets_who_gives_way(awareness: float, touched: bool) -> None:
    """Ten walkers cross a circle through a robot standing at its centre."""
    spawn = SpawnSpec(kind="circle", count=10, radius_m=4.0)
    crowd, _ = crowd_of("social-pec", spawn=spawn, robot_awareness=awareness, sampling="mean")
    robot = np.zeros((8, 2))
    for _ in range(25):
        crowd.step(robot)
    gap = np.nanmin(np.linalg.norm(crowd.ticks(), axis=-1))  # centre distance to the robot at (0, 0)
    assert (gap < 0.6) == touched, gap


def test_synthetic_pedestrians_cross_the_circle_and_leave() -> None:
    spawn = SpawnSpec(kind="circle", count=10, radius_m=5.0, speed_m_s=1.2)
    crowd, _ = crowd_of("social-pec", spawn=spawn, sampling="mean")
    for _ in range(35):  # 14 s: 9 m at 1.2 m/s is 7.5 s, the jam at the centre aside
        crowd.step(None)
    assert not crowd.visible[PRE + crowd.tick].any()  # everyone reached the far side and left
    assert np.isfinite(crowd.ticks()[10]).all()  # and they were all walking at 4 s


def test_a_simulated_recorded_walker_keeps_to_its_recorded_curve() -> None:
    """A walker recorded on a quarter circle of 8 m, simulated from its ninth tick: heading for its
    own recorded position 2 s on, it keeps to the arc (its exit alone would have it cut the corner,
    2.3 m inside at the middle) and is still walking until the recording comes within a metre of
    the exit (where it leaves)."""
    angle = np.linspace(0.0, np.pi / 2, 60)
    rows = [(10.0 * f, 1.0, 8 * np.cos(a), 8 * np.sin(a)) for f, a in enumerate(angle)]
    scene = scene_from_rows("arc", np.array(rows))
    run = simulate_scene(scene, CrowdModel("reactive"), shared_social_pec("all").net)
    both = np.isfinite(run.simulated[:, 0, 0]) & np.isfinite(run.recorded[:, 0, 0])
    off = np.linalg.norm(run.simulated[both, 0] - run.recorded[both, 0], axis=-1)
    assert off.max() < 0.5, off.max()
    rec = run.recorded[:, 0]
    walking = np.linalg.norm(rec - rec[np.isfinite(rec[:, 0])][-1], axis=-1) > GOAL_REACHED_M
    assert both.sum() >= walking.sum()


def test_synthetic_walkers_wander_as_recorded_people_turn() -> None:
    """Far apart, nobody avoids anybody: what turns them is their wander, whose tick-to-tick turns
    are of the recordings' size (their 90th percentile 7-14 deg in the five scenes), and the same
    for the same seed."""
    from simcrowd.simulation.crowd.validation import CrowdStats

    spawn = SpawnSpec(kind="circle", count=6, radius_m=40.0, speed_m_s=1.2)
    runs = []
    for seed in (0, 0, 1):
        crowd, _ = crowd_of("social-pec", spawn=spawn, sampling="mean", seed=seed)
        for _ in range(40):
            crowd.step(None)
        runs.append(crowd.ticks())
    np.testing.assert_array_equal(runs[0], runs[1])
    assert not np.array_equal(runs[0], runs[2], equal_nan=True)
    stats = CrowdStats()
    stats.add(runs[0], np.ones(runs[0].shape[:2], bool))
    assert 5.0 < stats.metrics()["turn_p90_deg"] < 20.0


def test_turn_and_speed_change_are_measured_between_walked_steps() -> None:
    from simcrowd.simulation.crowd.validation import CrowdStats

    heading = np.radians(10.0) * np.arange(11)
    speed = np.r_[np.full(6, 1.0), np.full(5, 1.2)]
    step = DT_S * speed[:, None] * np.stack([np.cos(heading), np.sin(heading)], axis=1)
    pos = np.concatenate([np.zeros((1, 2)), np.cumsum(step, axis=0)])[:, None]  # (12, 1, 2)
    slow = np.repeat(pos[:1], 12, axis=0)  # someone standing: no heading to turn
    stats = CrowdStats()
    stats.add(np.concatenate([pos, slow], axis=1), np.ones((12, 2), bool))
    m = stats.metrics()
    assert m["turn_p90_deg"] == pytest.approx(10.0)
    assert m["speed_change_p90_m_s"] == pytest.approx(0.2 * 0.9 + 0.0, abs=0.2)


def test_crowd_models_and_awareness_are_checked() -> None:
    with pytest.raises(UnknownNameError, match="did you mean 'reactive'"):
        CrowdModel("reactiv")
    with pytest.raises(ConfigError, match=r"robot_awareness.*\[0, 1\]"):
        CrowdModel(robot_awareness=1.5)


# ---------------------------------------------------------------- validation against recordings


def test_the_validation_metrics_on_a_hand_made_recording() -> None:
    """A and B pass 0.5 m apart; C is there but never within 2 m; S stands while W passes 1 m away."""
    scene = _walkers(
        {
            1: [(-10.0, 0.2), (10.0, 0.2)],
            2: [(10.0, -0.2), (-10.0, -0.2)],
            3: [(-10.0, 20.0), (10.0, 20.0)],
            4: [(0.0, -10.0), (0.0, -10.0)],
            5: [(-10.0, -11.0), (10.0, -11.0)],
        }
    )
    run = simulate_scene(scene, CrowdModel("cv"), None)
    t = Tally()
    t.add(run.recorded, run, recorded=True)
    m = t.metrics()
    assert m["pairs"] == 10  # everyone is there together
    assert m["pairs_within_0.6m"] == pytest.approx(1 / 10)
    assert m["encounters"] == 2 and m["encounters_reaching_0.6m"] == pytest.approx(1 / 2)  # A-B, S-W
    assert m["standing_passes"] == 1 and m["standing_contact"] == 0.0
    # The simulation of constant velocity is the recording here: the same numbers, zero error.
    t = Tally()
    t.add(run.simulated, run, recorded=False)
    sim = t.metrics()
    assert sim["pairs_within_0.6m"] == m["pairs_within_0.6m"]
    assert sim["ade_m"] < 1e-9 and sim["speed_w1_m_s"] < 1e-9


def test_standing_is_two_seconds_under_walking_speed() -> None:
    pos = np.zeros((12, 2, 2))
    pos[:, 0, 0] = np.r_[np.zeros(6), 0.5 * np.arange(1, 7)]  # stands 2 s (5 slow ticks), then walks
    pos[:, 1, 0] = np.r_[np.zeros(4), 0.5 * np.arange(1, 9)]  # stands 1.2 s only
    s = standing(pos)
    assert s[1:6, 0].all() and not s[6:, 0].any()
    assert not s[:, 1].any()


def test_validation_refuses_what_it_cannot_validate() -> None:
    with pytest.raises(ConfigError, match="no weights are held out"):
        validate(scenes=["crowds_zara03"])
    with pytest.raises(UnknownNameError, match="did you mean 'biwi_eth'"):
        validate(scenes=["biwi_et"])


@pytest.mark.slow
def test_on_a_real_scene_the_reactive_crowd_comes_closer_to_the_recording(real_data) -> None:
    """Zara1 whole with its held-out weights: the reactive crowd's close pairs and head-on passes
    are nearer the recording than the Social-PEC crowd's, and its speeds far nearer. (Its first 80
    s alone hold 180 pairs, twice the scene's share of close ones: too few to judge a share by.)"""
    scene = load_scene(real_data / "all_data" / "crowds_zara01.txt")
    r = validate_scenes({"zara1": (scene, "zara1")}, models=["reactive", "social-pec"])["models"]
    for key in ("pairs_within_0.6m", "head_on_below_0.6m", "head_on_median_m"):
        rec = r["recorded"][key]
        err = {m: abs(r[m][key] - rec) for m in ("reactive", "social-pec")}
        assert err["reactive"] < err["social-pec"], (key, rec, err)
    assert r["reactive"]["speed_w1_m_s"] < 0.5 * r["social-pec"]["speed_w1_m_s"]
    assert r["reactive"]["ade_m"] < 1.1 * r["social-pec"]["ade_m"]


def test_crowd_validate_through_the_cli(real_data, capsys, tmp_path) -> None:
    from simcrowd.tooling.cli import main

    rc = main(["crowd", "validate", "--data", str(real_data), "--scene", "biwi_hotel", "--model", "cv",
               "--json", "--quiet", "--plot", str(tmp_path / "h.png"), "--robot-seeds", "0",
               "--dynamics-seeds", "0"])  # fmt: skip

    def strict(name: str) -> None:  # NaN is not JSON: a strict parser refuses it
        raise ValueError(f"bare {name} in the JSON")

    out = json.loads(capsys.readouterr().out, parse_constant=strict)
    assert rc == 0 and set(out["models"]) == {"recorded", "cv"}
    assert set(METRICS) <= set(out["models"]["cv"])
    assert out["models"]["cv"]["speed_w1_m_s"] < 0.2  # constant velocity keeps the recorded speeds
    assert (tmp_path / "h.png").stat().st_size > 10_000
    assert main(["crowd", "validate", "--data", str(real_data), "--scene", "crowds_zara03"]) == 2
    assert "no weights are held out" in capsys.readouterr().err
    assert main(["crowd", "validate", "--data", str(real_data), "--model", "orcca"]) == 2
    assert "did you mean 'orca'" in capsys.readouterr().err


def test_a_robot_walking_through_herds_nobody() -> None:
    """A robot that ignores people walks through circle-10 (seed 0): those who see it step aside or
    stop rather than be driven ahead of it (two walkers pushed 6 m east is the failure to catch)."""
    from simcrowd.simulation.crowd.validation import validate_robot

    rows = validate_robot(scenarios=["circle-10"], seeds=[0])
    r = rows["circle-10"]
    assert r["near"] >= 5  # the robot did meet people
    assert r["herded_share"] == 0.0
    assert set(rows) == {"circle-10", "all"} and rows["all"] == r


def test_people_ahead_of_a_robot_walk_no_faster_than_they_would_without_it() -> None:
    """In circle-20 (seed 0) the people ahead of the robot meet the jam in the circle's centre: they
    must slow for it as they would robot-free rather than keep their pace before the robot (three of
    them were carried on ahead of it when only their own pace and intent bounded them)."""
    from simcrowd.simulation.crowd.validation import validate_robot

    r = validate_robot(scenarios=["circle-20"], seeds=[0])["circle-20"]
    assert r["near"] >= 10
    assert round(r["herded_share"] * r["near"]) <= 1


@pytest.mark.slow
def test_the_traits_tables_are_what_the_recordings_say(real_data) -> None:
    """people.py's quantile tables are measured, not chosen: recomputed from the data, they agree."""
    from simcrowd.simulation.crowd import people
    from simcrowd.simulation.crowd.validation import recorded_tables

    walking, passing = recorded_tables(real_data)
    np.testing.assert_allclose(walking, people.WALKING_SPEED_M_S, atol=0.005)
    np.testing.assert_allclose(passing, people.PASSING_DISTANCE_M, atol=0.005)


def test_traits_are_drawn_from_the_seed_and_the_share() -> None:
    from simcrowd.simulation.crowd.people import NOTICE_MAX_M, PASSING_MAX_M, Traits, draw_walking_speeds

    a, b = Traits.draw(4000, 0.3, np.random.default_rng(1)), Traits.draw(4000, 0.3, np.random.default_rng(1))
    np.testing.assert_array_equal(a.passing_m, b.passing_m)
    assert abs((~a.attentive).mean() - 0.3) < 0.03
    assert np.isinf(a.notice_m[a.attentive]).all() and (a.notice_m[~a.attentive] <= NOTICE_MAX_M).all()
    assert a.passing_m.max() <= PASSING_MAX_M and abs(np.median(a.passing_m) - 1.01) < 0.05
    assert Traits.draw(100, 0.0, np.random.default_rng(0)).attentive.all()
    speeds = draw_walking_speeds(4000, np.random.default_rng(2))
    assert 0.3 <= speeds.min() and speeds.max() <= 2.0 and abs(np.median(speeds) - 1.23) < 0.05


def test_scenario_refuses_bad_inattention_and_speed_spreads(tmp_path) -> None:
    from simcrowd.simulation.scenario import read_scenario

    base = (
        '[robot]\nstart = [-7.0, 0.0]\ngoal = [7.0, 0.0]\n[pedestrians]\nsource = "social-pec"\n{crowd}'
        '[pedestrians.spawn]\nkind = "circle"\ncount = 4\n{spawn}'
    )
    cases = [
        ("inattentive_share = 1.5\n", "", r"'pedestrians.inattentive_share': expected a number in \[0, 1\]"),
        ("", "speed_m_s = 0.6\nspeed_std_m_s = 0.5\n", r"speed_std_m_s': expected at most speed_m_s / 3"),
        ("", "speed_std_m_s = 0.2\n", r"speed_std_m_s': only with speed_m_s"),
    ]
    for crowd, spawn, message in cases:
        path = tmp_path / "s.toml"
        path.write_text(base.format(crowd=crowd, spawn=spawn))
        with pytest.raises(ConfigError, match=message):
            read_scenario(path)
