"""Sensing like a robot's: whom the fov and lidar sensors see past walls and people, the tracker's
holding and dropping of lost people, the scan's seeded noise, the sensor keys, the metrics, the
Gymnasium scan and the drawings."""

from __future__ import annotations

import dataclasses
import math
import re
from pathlib import Path

import numpy as np
import pytest
from conftest import write_scene

from simcrowd.core.errors import ConfigError
from simcrowd.core.types import PlanResult, PlanStatus
from simcrowd.prediction.data import DT_S, OBS_LEN
from simcrowd.simulation.episode import Episode
from simcrowd.simulation.scenario import Scenario, read_scenario
from simcrowd.simulation.sensing import Tracker

# Standing people around a robot at (-5, 0) facing +x: 1 behind a box, 2 in the open, 3 straight
# behind 2 (farther along the same bearing), 4 behind the robot, 5 ahead in the open.
STILL = {1: (0.0, 3.0), 2: (-3.0, -1.0), 3: (-1.0, -2.0), 4: (-7.0, 0.0), 5: (1.0, 0.0)}
SCENE = """time_limit_s = {limit}
[bounds]
min = [-10.0, -6.0]
max = [10.0, 6.0]
[robot]
start = [-5.0, 0.0]
goal = [5.0, 0.0]
{sensor}
[pedestrians]
source = "replay"
scene = "people.txt"
{obstacles}
"""
BOX = '[[obstacles]]\nkind = "box"\ncenter = [-2.5, 1.5]\nsize = [0.4, 1.0]\n'
STOP = PlanResult(PlanStatus.SOLVED, np.zeros(2))


def scenario(
    tmp_path: Path,
    sensor: str,
    *,
    people: dict[int, list[tuple[float, float]]] | None = None,
    obstacles: str = BOX,
    limit: float = 2.0,
) -> Scenario:
    """The scene with ``sensor`` (the body of a [robot.sensor] table; "" for none) and ``people``,
    each a position per 0.4 s frame (default: STILL, standing for 20 s)."""
    people = people or {i: [xy] * 50 for i, xy in STILL.items()}
    rows = [(10.0 * f, float(i), x, y) for i, track in people.items() for f, (x, y) in enumerate(track)]
    write_scene(tmp_path / "people.txt", sorted(rows))
    table = f"[robot.sensor]\n{sensor}" if sensor else ""
    path = tmp_path / "scene.toml"
    path.write_text(SCENE.format(limit=limit, sensor=table, obstacles=obstacles))
    return read_scenario(path)


def first_view(sc: Scenario, seed: int = 0) -> tuple[set[int], object]:
    ep = Episode(sc, None, seed=seed)
    obs = ep.next_observation()
    assert obs is not None
    return {int(i) for i in obs.ped_ids}, obs


@pytest.mark.parametrize(
    ("sensor", "seen"),
    [
        ("", {1, 2, 3, 4, 5}),  # perfect: through the box and through person 2
        ('kind = "fov"\nfov_deg = 180.0', {2, 5}),
        ('kind = "lidar"\nfov_deg = 180.0\nnoise_std_m = 0.02', {2, 5}),
        ('kind = "lidar"', {2, 4, 5}),  # a full turn sees behind the robot
        ('kind = "fov"\nrange_m = 5.0', {2, 4}),  # 1 and 5 are 5.8 and 6 m away, 3 behind 2
    ],
)
def test_walls_people_and_the_field_of_view_hide_people(tmp_path: Path, sensor: str, seen: set[int]) -> None:
    ids, obs = first_view(scenario(tmp_path, sensor))
    assert ids == seen
    assert obs.history.mask[:, -1].all()  # type: ignore[attr-defined]


def test_without_the_box_the_person_behind_it_is_seen(tmp_path: Path) -> None:
    ids, _ = first_view(scenario(tmp_path, 'kind = "lidar"', obstacles=""))
    assert ids == {1, 2, 4, 5}  # 3 stays hidden behind 2


def test_the_lidar_ranges_are_mujoco_hits_and_its_noise_is_seeded(tmp_path: Path) -> None:
    _, obs = first_view(scenario(tmp_path, 'kind = "lidar"\nbeams = 720', obstacles=""))
    scan = obs.scan  # type: ignore[attr-defined]
    assert scan.ranges_m.shape == scan.angles_rad.shape == (720,)
    ahead = int(np.argmin(np.abs(scan.angles_rad)))
    assert scan.ranges_m[ahead] == pytest.approx(6.0 - 0.3, abs=1e-6)  # person 5's surface
    behind = int(np.argmin(np.abs(np.abs(scan.angles_rad) - math.pi)))
    assert scan.ranges_m[behind] == pytest.approx(2.0 - 0.3, abs=1e-6)  # person 4
    assert (scan.ranges_m <= 8.0).all() and (scan.ranges_m == 8.0).sum() > 500  # open floor reads the range

    noisy = scenario(tmp_path, 'kind = "lidar"\nnoise_std_m = 0.05', obstacles="")
    a, b, c = (first_view(noisy, seed)[1].scan.ranges_m for seed in (1, 1, 2))  # type: ignore[attr-defined]
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    hit = a < 8.0
    assert 0.005 < np.abs(a[hit] - scan.ranges_m[::2][hit]).mean() < 0.1  # noise on the hits only...
    np.testing.assert_array_equal(a[~hit], 8.0)  # ...the misses read the range


def test_the_tracker_holds_a_lost_person_at_constant_velocity_then_drops_them() -> None:
    tracker = Tracker(1, hold_s=1.0)

    def step(t: float, sensed: bool) -> tuple[np.ndarray, object]:
        steps = t - DT_S * np.arange(OBS_LEN - 1, -1, -1)
        hist = np.stack([steps, np.zeros_like(steps)], -1)[:, None]  # walking +x at 1 m/s
        return tracker.update(t, np.array([sensed]), hist[-1], hist)

    for c in range(31):  # sensed from 0 to 3 s
        cols, h = step(0.1 * c, True)
    assert cols.tolist() == [0] and h.mask.all()  # type: ignore[attr-defined]
    for c in range(31, 41):  # lost from 3.1 s: held for 1 s at its prediction
        t = 0.1 * c
        cols, h = step(t, False)
        assert cols.tolist() == [0], t
        assert h.positions[0, -1, 0] == pytest.approx(t)  # type: ignore[attr-defined]
        assert h.mask[0, -1] and h.mask[0, -2] == (t - 0.4 <= 3.0 + 1e-9)  # type: ignore[attr-defined]
    cols, _ = step(4.1, False)
    assert cols.tolist() == []  # dropped: track loss
    cols, h = step(5.0, True)  # seen again: a new track, its history only what was sensed
    assert cols.tolist() == [0]
    # 2.2, 2.6 and 3.0 s were sensed before the loss; 3.4 to 4.6 s were not.
    assert h.mask[0].tolist() == [True, True, True, False, False, False, False, True]  # type: ignore[attr-defined]


def test_a_walker_behind_a_wall_is_lost_held_and_dropped_in_an_episode(tmp_path: Path) -> None:
    walk = [(-8.0 + 0.4 * f, 3.0) for f in range(50)]  # 1 m/s along y = 3, behind the wall from x ~ -1
    wall = '[[obstacles]]\nkind = "wall"\npoints = [[-3.0, 1.5], [0.0, 1.5]]\nthickness_m = 0.2\n'
    sc = scenario(tmp_path, 'kind = "fov"', people={1: walk}, obstacles=wall, limit=16.0)
    ep = Episode(sc, None, seed=0)
    while (obs := ep.next_observation()) is not None:
        ep.apply(STOP, None)
    s = ep.log().sensing
    assert s is not None and s.kind == "fov"
    observed, tracked = s.observed[:, 0], s.tracked[:, 0]
    lost = int(np.flatnonzero(~observed)[0])
    # Seen up to x ~ -1.2 (6.8 s), then behind the wall, then out of range for good.
    assert observed[:lost].all() and not observed[lost:].any() and 6.0 < lost * 0.1 < 7.0
    np.testing.assert_array_equal(tracked[: lost + 10], True)  # held 1 s
    np.testing.assert_array_equal(tracked[lost + 11 :], False)  # then dropped
    assert obs is None


def test_contacts_with_someone_never_seen_are_measured(tmp_path: Path) -> None:
    # Someone walks into the standing robot from behind: a narrow field of view never sees them.
    walk = [(-9.0 + 0.4 * f, 0.0) for f in range(50)]
    metrics = {}
    for sensor in ("", 'kind = "fov"\nfov_deg = 90.0'):
        sc = scenario(tmp_path, sensor, people={1: walk}, obstacles="", limit=8.0)
        ep = Episode(sc, None, seed=0)
        while ep.next_observation() is not None:
            ep.apply(STOP, None)
        metrics[sensor or "perfect"] = ep.finish(counterfactual=False).metrics
    perfect, fov = metrics["perfect"], metrics['kind = "fov"\nfov_deg = 90.0']
    assert perfect["collision"] == fov["collision"] == 1.0
    assert perfect["contacts_unobserved_frac"] == 0.0
    assert perfect["tracked_before_contact_s"] > 1.0  # within 8 m from the start
    assert fov["contacts_unobserved_frac"] == 1.0 and fov["tracked_before_contact_s"] == 0.0


def test_perfect_sensing_leaves_observations_as_they_were(tmp_path: Path) -> None:
    sc = scenario(tmp_path, "")
    _, a = first_view(sc)
    _, b = first_view(dataclasses.replace(sc, robot=dataclasses.replace(sc.robot, sensor=sc.robot.sensor)))
    assert a.scan is None  # type: ignore[attr-defined]
    np.testing.assert_array_equal(a.history.positions, b.history.positions)  # type: ignore[attr-defined]
    assert sc.robot.sensor.kind == "perfect" and sc.robot.sensor.range_m == sc.sensing_radius_m


@pytest.mark.parametrize(
    ("sensor", "message"),
    [
        ('kind = "lidr"', "unknown kind 'lidr'; did you mean 'lidar'?"),
        ('kind = "lidar"\nbeams = 0', "key 'robot.sensor.beams': expected an integer from 1 to 4096"),
        ('kind = "fov"\nfov_deg = 400.0', "key 'robot.sensor.fov_deg': expected a number in (0, 360]"),
        ('kind = "lidar"\nnoise_std_m = -0.1', "key 'robot.sensor.noise_std_m': expected a non-negative"),
        ('kind = "fov"\nbeams = 90', "key 'robot.sensor.beams': a fov sensor does not use it"),
        ("range_m = 5.0", "key 'robot.sensor.range_m': a perfect sensor does not use it"),
        ('kind = "lidar"\nrange = 5.0', "did you mean 'robot.sensor.range_m'?"),
        ('kind = "fov"\nrange_m = "far"', "key 'robot.sensor.range_m': expected a finite number"),
    ],
)
def test_bad_sensor_keys_are_refused_in_one_line(tmp_path: Path, sensor: str, message: str) -> None:
    with pytest.raises(ConfigError, match=re.escape(message)) as e:
        scenario(tmp_path, sensor)
    assert "\n" not in str(e.value) and str(tmp_path / "scene.toml") in str(e.value)


def test_the_gym_observation_holds_the_scan_when_asked(tmp_path: Path) -> None:
    from simcrowd.tooling.gym.env import SimcrowdEnv

    sc = scenario(tmp_path, 'kind = "lidar"\nbeams = 180\nrange_m = 6.0')
    env = SimcrowdEnv(sc, scan=True, counterfactual=False)
    obs, _ = env.reset(seed=0)
    assert obs in env.observation_space and obs["scan"].shape == (180,)
    assert env.raw_observation is not None and env.raw_observation.scan is not None
    np.testing.assert_allclose(obs["scan"], env.raw_observation.scan.ranges_m, rtol=1e-6)
    assert obs["scan"].min() < 6.0 and obs["scan"].max() == pytest.approx(6.0)
    done = False
    while not done:
        obs, _, terminated, truncated, _ = env.step(np.zeros(2))
        done = terminated or truncated
        assert obs in env.observation_space
    assert "scan" not in SimcrowdEnv(sc, counterfactual=False).reset(seed=0)[0]  # off by default
    with pytest.raises(ConfigError, match="scan=True needs a lidar"):
        SimcrowdEnv(scenario(tmp_path, 'kind = "fov"'), scan=True)
    with pytest.raises(ConfigError, match="scan: expected True or False"):
        SimcrowdEnv(sc, scan="yes")  # type: ignore[arg-type]


def test_recordings_and_videos_draw_the_field_of_view_and_the_scan(tmp_path: Path) -> None:
    from test_recording import read_rrd

    from simcrowd.simulation.record import record_episode, video_frames
    from simcrowd.viz.video import Renderer, load_frames, save_frames

    sc = scenario(tmp_path, 'kind = "lidar"\nfov_deg = 180.0', limit=1.0)
    ep = Episode(sc, None, seed=0)
    while ep.next_observation() is not None:
        ep.apply(STOP, None)
    log = ep.log()
    frames = video_frames(log)
    assert frames.sensor_fov_rad == pytest.approx(math.pi) and frames.sensor_range_m == 8.0
    hits = frames.scan_xy[0][np.isfinite(frames.scan_xy[0]).all(axis=1)]
    # The hits lie on the box or the surfaces of persons 2 and 5 (the only ones in view).
    centres = np.array([STILL[2], STILL[5]])
    on_people = np.abs(np.linalg.norm(hits[:, None] - centres[None], axis=-1).min(axis=1) - 0.3) < 1e-3
    on_box = np.abs(sc.obstacle_map.distance(hits)[0]) < 1e-3
    assert on_people.sum() > 5 and on_box.sum() > 5 and (on_people | on_box).all()
    again = load_frames(save_frames(frames, tmp_path / "f.frames.npz"))
    np.testing.assert_array_equal(again.scan_xy, frames.scan_xy)
    with_sensor = Renderer(again, size_px=128).draw(0)
    plain = Renderer(dataclasses.replace(again, sensor_range_m=0.0), size_px=128).draw(0)
    assert (with_sensor != plain).any()

    record_episode(log, tmp_path / "e.rrd")
    _, rows = read_rrd(tmp_path / "e.rrd")
    assert {"/world/robot/fov", "/world/scan"} <= set(rows)
    (positions,) = [c["Points3D:positions"] for _, c in rows["/world/scan"][:1]]
    assert len(positions) == len(hits)
