import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from simcrowd.core.errors import ConfigError, ScenarioError
from simcrowd.core.types import Forecast, Observation, PlanResult, PlanStatus
from simcrowd.simulation.episode import run_episode
from simcrowd.simulation.factories import episode_planner, episode_predictor
from simcrowd.simulation.planners import PLANNERS
from simcrowd.simulation.scenario import load_scenario, read_scenario, scenario_names
from simcrowd.tooling.cli import main

REPLAY_TOML = """
description = "a standing pedestrian in the robot's way"
tags = ["test"]
time_limit_s = {limit}

[robot]
start = [-4.0, 0.0]
goal = [4.0, 0.0]

[pedestrians]
source = "replay"
scene = "biwi_eth"
"""


@pytest.fixture
def blocked(tmp_path: Path) -> tuple[Path, Path]:
    """A data folder whose biwi_eth has one pedestrian standing at the origin for 40 s."""
    data = tmp_path / "data"
    (data / "all_data").mkdir(parents=True)
    rows = [f"{10 * f}\t1\t0.0\t0.0\n" for f in range(100)] + ["0\t2\t-6.0\t-3.0\n", "0\t3\t6.0\t3.0\n"]
    (data / "all_data" / "biwi_eth.txt").write_text("".join(rows))
    sc = tmp_path / "blocked.toml"
    sc.write_text(REPLAY_TOML.format(limit=15.0))
    return sc, data


def run(scenario, planner="go-to-goal", predictor="cv", **kw):
    return run_episode(
        scenario, episode_planner(planner, scenario), episode_predictor(predictor, scenario), **kw
    )


def test_the_robot_drives_to_the_goal_on_its_wheels() -> None:
    sc = load_scenario("circle-5")
    assert sc.crowd.spawn is not None  # circle-5's crowd is spawned on its circle
    far = dataclasses.replace(sc.crowd.spawn, center=(0.0, 60.0), radius_m=3.0)
    sc = dataclasses.replace(sc, crowd=dataclasses.replace(sc.crowd, spawn=far))
    r = run(sc)
    m = r.metrics
    assert r.log.end_reason == "goal" and m["success"] == 1.0 and m["collision"] == 0.0
    assert m["path_length_ratio"] < 1.02
    # 13.7 m to the tolerance circle at 1.2 m/s, with a 1 m/s^2 ramp up and the braking curve from
    # 0.77 m out: 11.8 s for an ideal unicycle; wheels and motors may lag a few tenths.
    assert 11.8 < m["time_to_goal_s"] < 12.4
    assert np.abs(np.diff(r.log.robot_pose[:, :2], axis=0)).max() < 1.25 * 0.005 * 1.01  # no teleporting


def test_go_to_goal_hits_a_standing_pedestrian_and_stop_and_wait_does_not(blocked) -> None:
    sc, data = blocked
    scenario = read_scenario(sc)
    hit = run(scenario, "go-to-goal", data_dir=data).metrics
    assert hit["collision"] == 1.0 and hit["min_distance_m"] < 0 and hit["success"] == 0.0
    wait = run(scenario, "stop-and-wait", data_dir=data)
    assert wait.metrics["collision"] == 0.0 and wait.log.end_reason == "timeout"
    assert wait.metrics["min_distance_m"] > 0.3 and wait.metrics["freezing_time_s"] > 5.0


def test_oracle_forecasts_are_exact_in_replay(blocked) -> None:
    sc, data = blocked
    r = run(read_scenario(sc), "stop-and-wait", "oracle", data_dir=data)
    assert r.metrics["forecast_points"] > 0 and r.metrics["forecast_ade_m"] == pytest.approx(0.0, abs=1e-9)


class StandStillWatching:
    """A planner that asks for forecasts and stands still: its robot holds its speed (zero)."""

    name = "stand-still-watching"
    uses_forecast = True
    n_samples = 0

    def reset(self, *, goal: np.ndarray, rng: np.random.Generator) -> None:
        pass

    def plan(self, observation: Observation, forecast: Forecast | None) -> PlanResult:
        return PlanResult(PlanStatus.SOLVED, np.zeros(2))


def test_the_oracle_of_a_crowd_that_reacts_is_its_future_while_the_robot_holds_its_speed() -> None:
    """No recording is the truth of a reacting crowd; the oracle looks ahead in a fork of it (same
    model, same draws), so while the robot holds its speed and turn rate the forecast is what the
    crowd then does, and looking ahead leaves the episode's crowd as it would have been."""
    sc = dataclasses.replace(load_scenario("circle-10-sampled"), time_limit_s=8.0)  # noisy steps
    watched = run_episode(sc, StandStillWatching(), episode_predictor("oracle", sc), seed=1)
    assert watched.metrics["forecast_points"] > 500
    assert watched.metrics["forecast_ade_m"] < 1e-9 and watched.metrics["forecast_fde_m"] < 1e-9
    # CV forecasts of the same crowd are wrong by far more, and the crowd did not notice the oracle.
    cv = run_episode(sc, StandStillWatching(), episode_predictor("cv", sc), seed=1)
    assert cv.metrics["forecast_ade_m"] > 0.05
    np.testing.assert_array_equal(watched.log.ped_ticks, cv.log.ped_ticks)
    # A robot that changes its speed is not foreseen exactly: the oracle holds today's.
    mpc = run_episode(sc, episode_planner("mpc", sc), episode_predictor("oracle", sc), seed=1)
    assert mpc.metrics["forecast_ade_m"] > 1e-6


def test_bad_setups_are_refused_with_one_line(blocked, tmp_path: Path) -> None:
    sc, data = blocked
    scenario = read_scenario(sc)
    inside = dataclasses.replace(scenario, robot=dataclasses.replace(scenario.robot, start=(0.2, 0.0)))
    with pytest.raises(ScenarioError, match="starts inside pedestrian 1"):
        run(inside, data_dir=data)
    outside = dataclasses.replace(scenario, robot=dataclasses.replace(scenario.robot, goal=(40.0, 0.0)))
    with pytest.raises(ScenarioError, match=r"robot.goal .* outside the scene's bounds"):
        run(outside, data_dir=data)
    odd = dataclasses.replace(load_scenario("circle-5"), control_rate_hz=7.0)
    with pytest.raises(ConfigError, match="whole multiple of the physics step"):
        run(odd)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["circle-1O"], "unknown scenario 'circle-1O'; did you mean 'circle-10'"),
        (["--planner", "go-to-gaol"], "unknown planner 'go-to-gaol'; did you mean 'go-to-goal'"),
        (["--predictor", "socialpec"], "unknown predictor 'socialpec'; did you mean 'social-pec'"),
        (["eth-along-low", "--data", "/nonexistent"], "data folder not found"),
        (["--seed", "-1"], "argument --seed: expected an integer from 0 to 2**63 - 1, found -1"),
        (["--threads", "0"], "argument --threads: expected an integer from 1 to 256, found 0"),
        (["--samples", "x"], "argument --samples: expected an integer from 0 to 1000, found 'x'"),
        (["--json-out", "/"], "JSON result must be a file name, found a folder"),
        (["--record", "/dev/null/r.rrd"], "cannot make the folder for the recording"),
        (
            ["--planner", "mpc", "--option", "delat=0.1"],
            "unknown option of planner 'mpc' 'delat'; did you mean 'delta'",
        ),
        (["--planner", "mpc", "--option", "delta=0.7"], "mpc: delta: expected a risk in [0, 0.5), found 0.7"),
        (["--planner", "mpc", "--option", "delta"], "expected KEY=VALUE"),
    ],
)
def test_cli_errors_are_one_line_and_exit_2(args, message, capsys) -> None:
    code: str | int | None
    try:
        code = main(["run", *args])
    except SystemExit as e:  # argparse refuses before the command runs
        code = e.code
    assert code == 2
    err = capsys.readouterr().err.strip()
    assert message in err and "\n" not in err and "Traceback" not in err


def test_cli_reports_a_malformed_data_file(blocked, capsys) -> None:
    sc, data = blocked
    with (data / "all_data" / "biwi_eth.txt").open("a") as f:
        f.write("1000\t1\t0.0\n")
    assert main(["run", str(sc), "--data", str(data)]) == 2
    err = capsys.readouterr().err.strip()
    assert "biwi_eth.txt:103: expected 4 columns" in err and "\n" not in err


def test_cli_runs_the_default_and_records_it(tmp_path: Path) -> None:
    out, rrd = tmp_path / "r.json", tmp_path / "r.rrd"
    cmd = [sys.executable, "-m", "simcrowd.tooling.cli", "run", "--predictor", "cv", "--json-out", str(out)]
    cmd += ["--record", str(rrd)]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    result = json.loads(out.read_text())
    assert result["scenario"] == "circle-10" and "success" in result["metrics"]
    assert "path_length_ratio" in res.stdout and rrd.stat().st_size > 10_000


def short(scenario, seconds: float = 6.0):
    return dataclasses.replace(scenario, time_limit_s=min(scenario.time_limit_s, seconds))


# One scenario of each crowd source (synthetic, a Social-PEC window, hand-over, blind replay), the
# densest of each: a planner's draws and solves meet every kind of crowd here, while go-to-goal
# walks every shipped scenario, so the crowd and the world are checked on each of them.
EACH_CROWD = ("circle-20", "zara1-socialpec-along", "univ-handover-high", "univ-across-high")


@pytest.mark.parametrize("planner", sorted(PLANNERS))
def test_every_scenario_is_deterministic(planner: str, real_data: Path) -> None:
    # Optimisers cost more a step; the IPOPT reference most (10 control steps still cover its
    # candidates and fallbacks).
    seconds = {"go-to-goal": 6.0, "stop-and-wait": 6.0, "mpc-ipopt": 1.0}.get(planner, 2.0)
    names = scenario_names() if planner == "go-to-goal" else EACH_CROWD
    assert set(EACH_CROWD) <= set(scenario_names())
    for name in names:
        sc = short(load_scenario(name), seconds)
        predictor = "social-pec" if sc.crowd.source == "social-pec" else "cv"
        a, b = (run(sc, planner, predictor, data_dir=real_data).metrics for _ in range(2))
        assert a["duration_s"] > 0
        wall_clock = [k for k in a if k.startswith("solve_time")]  # the only thing allowed to vary
        for m in (a, b):
            for k in wall_clock:
                m.pop(k)
        assert json.dumps(a, sort_keys=True) == json.dumps(b, sort_keys=True), name


def test_a_recorded_episode_has_one_frame_per_control_step(tmp_path: Path) -> None:
    from test_recording import read_rrd

    sc = short(load_scenario("circle-5"), 4.0)
    path = tmp_path / "runs" / "ep.rrd"  # a folder not made yet: made, as the command line makes it
    res = run(sc, "stop-and-wait", "social-pec", record=path)
    _, rows = read_rrd(path)
    robot_times = {t for t, _ in rows["/world/robot"] if t is not None}
    assert len(robot_times) == len(res.log.control_time_s) == 40
    for entity in (
        "/world/peds",
        "/world/forecast/mean",
        "/world/forecast/sigma2",
        "/world/plan",
        "/episode/metrics",
    ):
        assert entity in rows, entity
    assert any(e.startswith("/metrics/closest_distance_m") for e in rows)


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (("start = [-4.0, 0.0]", "start = [0.1, 0.0]"), "the robot starts inside pedestrian 1"),
        (("goal = [4.0, 0.0]", "goal = [30.0, 0.0]"), "robot.goal (30.0, 0.0) is outside the scene's bounds"),
    ],
)
def test_cli_refuses_inconsistent_scenarios(blocked, edit, message, capsys) -> None:
    sc, data = blocked
    sc.write_text(sc.read_text().replace(*edit))
    assert main(["run", str(sc), "--data", str(data), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and "\n" not in err


def test_any_scene_file_replays_by_path(blocked, tmp_path: Path) -> None:
    sc, data = blocked
    (tmp_path / "mine.txt").write_text((data / "all_data" / "biwi_eth.txt").read_text())
    sc.write_text(sc.read_text().replace('scene = "biwi_eth"', 'scene = "mine.txt"'))
    r = run(read_scenario(sc), "stop-and-wait")
    assert r.metrics["collision"] == 0.0 and len(r.log.ped_ids) == 3


def test_a_recording_named_by_path_replays_as_named_by_scene(real_data: Path) -> None:
    """``scene = ".../biwi_eth.txt"`` is ETH's recording: at its real frame rate, scored by the
    weights that never saw it, the episode the same as ``scene = "biwi_eth"`` gives."""
    from simcrowd.simulation.factories import weights_fold
    from simcrowd.simulation.prepare import load_episode_scene

    by_name = short(load_scenario("eth-along-low"), 6.0)
    path = str((real_data / "all_data" / "biwi_eth.txt").resolve())
    by_path = dataclasses.replace(by_name, crowd=dataclasses.replace(by_name.crowd, scene=path))
    a, b = load_episode_scene(by_name, real_data), load_episode_scene(by_path, real_data)
    assert a is not None and b is not None
    np.testing.assert_array_equal(a.frames, b.frames)
    np.testing.assert_array_equal(a.pos, b.pos)
    assert weights_fold(path) == weights_fold("biwi_eth") == "eth"
    ra, rb = (run(sc, "stop-and-wait", "social-pec", data_dir=real_data, seed=0) for sc in (by_name, by_path))
    assert np.array_equal(ra.log.robot_pose, rb.log.robot_pose)
    steady = [{k: v for k, v in r.metrics.items() if not k.startswith("solve_time")} for r in (ra, rb)]
    assert json.dumps(steady[0]) == json.dumps(steady[1])
