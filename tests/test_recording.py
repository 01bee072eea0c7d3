"""write_recording: real .rrd files read back with rerun's own chunk reader, no mocks."""

from __future__ import annotations

import subprocess
import sys
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from simcrowd.core.errors import ConfigError
from simcrowd.core.types import EpisodeLog, Forecast, PlanResult, PlanStatus
from simcrowd.viz.recording import ELLIPSE_POINTS, HANDED_OVER_COLOR, recording_id, write_recording

PHYSICS_DT = 0.005
CONTROL_DT = 0.1
TICK_DT = 0.4
HORIZON = 4


def make_log(
    duration_s: float = 2.5,
    n_peds: int = 3,
    horizon: int = HORIZON,
    end_reason: str = "timeout",
    n_control: int | None = None,
) -> EpisodeLog:
    """A robot driving straight along +x at 0.8 m/s among ``n_peds`` walking pedestrians.

    With the default 3: id 1 present throughout, id 2 appears at 1.2 s, id 7 is handed over to
    Social-PEC at 1.0 s. Forecasts (constant velocity, growing rotated covariances) from the
    second control step on; a plan path per control step, empty at step 5, a fallback at step 6.
    """
    t = np.round(np.arange(round(duration_s / PHYSICS_DT) + 1) * PHYSICS_DT, 9)
    pose = np.stack([0.8 * t, np.zeros_like(t), np.zeros_like(t)], axis=1)
    twist = np.tile([0.8, 0.0], (len(t), 1))
    if n_peds == 3:
        ids = np.array([1, 2, 7])
        p0 = np.array([[4.0, 1.0], [3.0, -2.0], [1.0, 2.0]])
        v = np.array([[-1.0, 0.0], [0.0, 1.0], [1.0, -0.2]])
        appear = np.array([0.0, 1.2, 0.0])
        handed = np.array([np.nan, np.nan, 1.0])
    else:
        rng = np.random.default_rng(0)
        ids = np.arange(n_peds) + 1
        p0 = rng.uniform(-5, 5, (n_peds, 2))
        v = rng.normal(0, 1, (n_peds, 2))
        appear = rng.uniform(0, duration_s / 2, n_peds)
        handed = np.where(rng.random(n_peds) < 0.3, rng.uniform(0, duration_s, n_peds), np.nan)
    peds = p0[None] + v[None] * t[:, None, None]
    peds[t[:, None] < appear[None] - 1e-9] = np.nan

    tick_time = np.round(np.arange(int(duration_s / TICK_DT + 1e-9) + 1) * TICK_DT, 9)
    ticks = peds[np.round(tick_time / PHYSICS_DT).astype(int)]
    control_time = np.round(np.arange(int(duration_s / CONTROL_DT + 1e-9)) * CONTROL_DT, 9)
    if n_control is not None:
        control_time = control_time[:n_control]

    plans: list[PlanResult] = []
    forecasts: list[tuple[np.ndarray, Forecast] | None] = []
    steps = np.arange(1, horizon + 1) * TICK_DT
    for c, tc in enumerate(control_time):
        i = round(tc / PHYSICS_DT)
        ahead = pose[i, :2] + np.outer(np.linspace(0, 2, 10), [0.8, 0.0])
        status = PlanStatus.FALLBACK_PREVIOUS if c == 6 else PlanStatus.SOLVED
        plans.append(PlanResult(status, np.array([0.8, 0.0]), ahead if c != 5 else np.zeros((0, 2)), 0.002))
        if c == 0:
            forecasts.append(None)
            continue
        present = np.flatnonzero(np.isfinite(peds[i]).all(axis=1))
        mean = peds[i, present][:, None] + v[present][:, None] * steps[None, :, None]
        rot = np.array([[np.cos(0.5), -np.sin(0.5)], [np.sin(0.5), np.cos(0.5)]])
        base = rot @ np.diag([0.04, 0.01]) @ rot.T
        cov = np.broadcast_to(base * (steps**2)[:, None, None], (len(present), horizon, 2, 2)).copy()
        forecasts.append((ids[present], Forecast(mean, cov)))

    return EpisodeLog(
        scenario="test/straight-line",
        physics_dt_s=PHYSICS_DT,
        robot_radius_m=0.3,
        ped_radius_m=0.25,
        start=np.array([0.0, 0.0]),
        goal=np.array([5.0, 0.0]),
        goal_tolerance_m=0.3,
        time_limit_s=30.0,
        time_s=t,
        robot_pose=pose,
        robot_twist=twist,
        ped_ids=ids,
        ped_positions=peds,
        tick_time_s=tick_time,
        ped_ticks=ticks,
        ped_ticks_without_robot=None,
        handed_over_at_s=handed,
        control_time_s=control_time,
        plans=plans,
        forecasts=forecasts,
        end_reason=end_reason,
    )


def read_rrd(path: Path) -> tuple[Any, dict[str, list[tuple[int | None, dict[str, Any]]]]]:
    """The recording's store entry and, per entity path, its rows as ``(sim_time ns or None, columns)``."""
    import rerun as rr

    reader = rr.chunk.RrdReader(path)
    (store,) = reader.recordings()
    rows: dict[str, list[tuple[int | None, dict[str, Any]]]] = defaultdict(list)
    for chunk in reader.stream(store=store):
        batch = chunk.to_record_batch()
        names = [n for n in batch.schema.names if ":" in n]  # Archetype:component columns
        times = (
            batch.column("sim_time").cast("int64").to_pylist() if "sim_time" in batch.schema.names else None
        )
        data = {n: batch.column(n).to_pylist() for n in names}
        for r in range(batch.num_rows):
            rows[chunk.entity_path].append(
                (None if times is None else times[r], {n: data[n][r] for n in names})
            )
    for entity_rows in rows.values():
        entity_rows.sort(key=lambda row: -1 if row[0] is None else row[0])
    return store, rows


def latest_at(rows: list[tuple[int | None, dict[str, Any]]], t_s: float, component: str) -> Any:
    """The last value of ``component`` logged at or before ``t_s``."""
    value = None
    for time_ns, cols in rows:
        if (time_ns is None or time_ns <= round(t_s * 1e9)) and cols.get(component) is not None:
            value = cols[component]
    return value


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory) -> tuple[int, Any, dict[str, Any], EpisodeLog]:
    log = make_log()
    path = tmp_path_factory.mktemp("rec") / "episode.rrd"
    t = np.linspace(0, 2.5, 26)
    frames = write_recording(
        log,
        path,
        series={"speed": (t, 0.8 * np.ones_like(t)), "clearance/min": (t, np.stack([t, 2 * t], axis=1))},
        metrics={"success": 1.0, "time_to_goal_s": 6.25},
    )
    store, rows = read_rrd(path)
    return frames, store, rows, log


def test_entity_tree_and_identity(recorded: tuple[int, Any, dict[str, Any], EpisodeLog]) -> None:
    _, store, rows, log = recorded
    assert store.application_id == "simcrowd"
    assert store.recording_id == recording_id(log.scenario) == recording_id("test/straight-line")
    expected = {
        "/world",
        "/world/floor",
        "/world/bounds",
        "/world/start",
        "/world/goal",
        "/world/goal/tolerance",
        "/episode",
        "/episode/metrics",
        "/episode/end",
        "/world/robot",
        "/world/robot/heading",
        "/world/robot/footprint",
        "/world/robot/trail",
        "/world/peds",
        "/world/peds/history",
        "/world/forecast/mean",
        "/world/forecast/sigma1",
        "/world/forecast/sigma2",
        "/world/plan",
        "/plan/status",
        "/plan/solve_time_ms",
        "/metrics/speed",
        "/metrics/clearance/min",
    }
    assert expected <= set(rows), sorted(expected - set(rows))
    metrics_doc = latest_at(rows["/episode/metrics"], 0, "TextDocument:text")[0]
    assert "| success | 1 |" in metrics_doc and "time_to_goal_s" in metrics_doc
    assert "test/straight-line" in latest_at(rows["/episode"], 0, "TextDocument:text")[0]


def test_one_frame_per_control_step(recorded: tuple[int, Any, dict[str, Any], EpisodeLog]) -> None:
    frames, _, rows, log = recorded
    assert frames == len(log.control_time_s) == 25
    robot_times = {t for t, _ in rows["/world/robot"]}
    assert len(robot_times) == frames
    assert None not in robot_times  # everything dynamic is on sim_time
    np.testing.assert_allclose(sorted(robot_times), np.round(log.control_time_s * 1e9))
    x = latest_at(rows["/world/robot"], 1.0, "Points3D:positions")[0][0]
    assert x == pytest.approx(0.8, abs=1e-5)


def test_pedestrians_present_and_handed_over(recorded: tuple[int, Any, dict[str, Any], EpisodeLog]) -> None:
    _, _, rows, _ = recorded
    peds = rows["/world/peds"]
    # ped 2 appears at 1.2 s; ped 7 is handed over at 1.0 s
    assert sorted(latest_at(peds, 0.5, "Points3D:class_ids")) == [1, 7]
    assert sorted(latest_at(peds, 2.0, "Points3D:class_ids")) == [1, 2, 7]
    assert len(latest_at(peds, 2.0, "Points3D:positions")) == 3
    magenta = int.from_bytes(bytes(HANDED_OVER_COLOR), "big")  # Rgba32 as 0xRRGGBBAA
    ids_after, colors_after = (
        latest_at(peds, 2.0, "Points3D:class_ids"),
        latest_at(peds, 2.0, "Points3D:colors"),
    )
    assert [c == magenta for c in colors_after] == [i == 7 for i in ids_after]
    assert magenta not in latest_at(peds, 0.5, "Points3D:colors")
    history = latest_at(rows["/world/peds/history"], 2.0, "LineStrips3D:strips")
    assert len(history) == 3 and all(2 <= len(s) <= 8 for s in history)


def test_forecasts_and_plans(recorded: tuple[int, Any, dict[str, Any], EpisodeLog]) -> None:
    _, _, rows, _ = recorded
    for name in ("sigma1", "sigma2"):
        strips = latest_at(rows[f"/world/forecast/{name}"], 2.0, "LineStrips3D:strips")
        assert len(strips) == 3 * HORIZON and all(len(s) == ELLIPSE_POINTS for s in strips)
        assert latest_at(rows[f"/world/forecast/{name}"], 0.0, "LineStrips3D:strips") == []  # step 0: none
    s1 = np.array(latest_at(rows["/world/forecast/sigma1"], 2.0, "LineStrips3D:strips")[0])
    s2 = np.array(latest_at(rows["/world/forecast/sigma2"], 2.0, "LineStrips3D:strips")[0])
    centre = s1[:-1].mean(axis=0)
    # the 2-sigma contour is the 1-sigma one scaled by 2 about the mean
    np.testing.assert_allclose(s2 - centre, 2 * (s1 - centre), atol=1e-5)
    means = latest_at(rows["/world/forecast/mean"], 2.0, "LineStrips3D:strips")
    assert len(means) == 3 and all(len(m) == HORIZON + 1 for m in means)
    assert len(latest_at(rows["/world/plan"], 0.4, "LineStrips3D:strips")[0]) == 10
    assert latest_at(rows["/world/plan"], 0.5, "LineStrips3D:strips") == []  # empty plan path at step 5
    statuses = [cols["TextLog:text"][0] for _, cols in rows["/plan/status"]]
    assert len(statuses) == 25 and statuses[6].startswith("fallback-previous")


def test_series(recorded: tuple[int, Any, dict[str, Any], EpisodeLog]) -> None:
    _, _, rows, _ = recorded
    speed = rows["/metrics/speed"]
    assert len(speed) == 26 and all(cols["Scalars:scalars"] == [pytest.approx(0.8)] for _, cols in speed)
    two = rows["/metrics/clearance/min"]
    assert latest_at(two, 1.0, "Scalars:scalars") == pytest.approx([1.0, 2.0])


def test_partial_log_and_resampling(tmp_path: Path) -> None:
    # a run that failed at its 8th control step: physics stopped just after it
    log = make_log(end_reason="error: solver crashed", n_control=8)
    n = round(0.72 / PHYSICS_DT) + 1
    log.time_s, log.robot_pose, log.ped_positions = log.time_s[:n], log.robot_pose[:n], log.ped_positions[:n]
    log.plans = log.plans[:7]  # the failing step produced no plan
    log.robot_pose[round(0.7 / PHYSICS_DT) :] = np.nan  # and the state diverged
    path = tmp_path / "partial.rrd"
    assert write_recording(log, path) == 8
    _, rows = read_rrd(path)
    assert len({t for t, _ in rows["/world/robot"]}) == 8
    assert latest_at(rows["/world/plan"], 0.7, "LineStrips3D:strips") == []
    assert latest_at(rows["/world/robot"], 0.7, "Points3D:positions") == []  # no NaN robot drawn
    assert len(latest_at(rows["/world/robot"], 0.6, "Points3D:positions")) == 1
    assert "error: solver crashed" in latest_at(rows["/episode/end"], 1.0, "TextLog:text")[0]

    resampled = tmp_path / "resampled.rrd"
    assert write_recording(make_log(), resampled, frame_dt_s=0.05) == 51  # 0, 0.05, ..., 2.5 s
    _, rows = read_rrd(resampled)
    assert len({t for t, _ in rows["/world/robot"]}) == 51


def test_bad_paths_and_arguments(tmp_path: Path) -> None:
    log = make_log(duration_s=0.5)
    with pytest.raises(ConfigError, match="no-such-dir"):
        write_recording(log, tmp_path / "no-such-dir" / "out.rrd")
    with pytest.raises(ConfigError, match="frame_dt_s"):
        write_recording(log, tmp_path / "out.rrd", frame_dt_s=0.0)
    with pytest.raises(ConfigError, match="series 'speed'"):
        write_recording(log, tmp_path / "out.rrd", series={"speed": (np.arange(3.0), np.arange(4.0))})
    assert not (tmp_path / "out.rrd").exists()


def test_import_does_not_import_rerun() -> None:
    code = (
        "import sys, simcrowd.viz.recording; "
        "sys.exit('rerun' in sys.modules or 'rerun_bindings' in sys.modules)"
    )
    assert subprocess.run([sys.executable, "-c", code], check=False).returncode == 0


def test_rerun_switched_off_is_an_error(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("RERUN", "off")
    with pytest.raises(ConfigError, match="RERUN"):
        write_recording(make_log(duration_s=0.5), tmp_path / "off.rrd")
    assert not (tmp_path / "off.rrd").exists()


def test_a_walled_scenario_records_its_obstacles_once(tmp_path: Path) -> None:
    import dataclasses

    from simcrowd.core.obstacles import Obstacle, ObstacleMap
    from simcrowd.simulation.episode import run_episode
    from simcrowd.simulation.factories import episode_planner, episode_predictor
    from simcrowd.simulation.scenario import load_scenario

    sc = dataclasses.replace(load_scenario("doorway-low"), time_limit_s=1.0)
    r = run_episode(sc, episode_planner("go-to-goal", sc), episode_predictor("cv", sc), seed=0)
    write_recording(r.log, tmp_path / "walls.rrd")
    _, rows = read_rrd(tmp_path / "walls.rrd")
    (outline,) = rows["/world/obstacles"]  # logged once, static (no time)
    assert outline[0] is None
    strips = outline[1]["LineStrips3D:strips"]
    assert len(strips) == sc.obstacle_map.n_pieces == 4
    door_wall = np.array(strips[2])  # the dividing wall's upper half: x within its 0.2 m thickness
    assert np.abs(door_wall[:, 0]).max() == pytest.approx(0.1) and door_wall[:, 1].min() == pytest.approx(0.5)
    assert outline[1]["LineStrips3D:labels"][2] == "obstacles[2] (wall)"
    (solid,) = rows["/world/obstacles/solid"]
    assert solid[0] is None and len(solid[1]["Boxes3D:half_sizes"]) == 4
    assert "/world/obstacles/pillars" not in rows  # no circle in this scene
    # Circles as cylinders; an open floor logs no obstacle entity at all.
    pillar = ObstacleMap([Obstacle("circle", center=(2.0, 1.0), radius_m=0.4)])
    write_recording(dataclasses.replace(make_log(), obstacles=pillar), tmp_path / "pillar.rrd")
    _, rows = read_rrd(tmp_path / "pillar.rrd")
    (cyl,) = rows["/world/obstacles/pillars"]
    assert cyl[1]["Cylinders3D:radii"] == [pytest.approx(0.4)]
    assert "/world/obstacles/solid" not in rows
    write_recording(make_log(), tmp_path / "open.rrd")
    assert not any(e.startswith("/world/obstacles") for e in read_rrd(tmp_path / "open.rrd")[1])
