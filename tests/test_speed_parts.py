"""Where an episode's time goes, and forecasts on the data's clock."""

import dataclasses
import json
import re
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from simcrowd.core.errors import ConfigError, UnknownNameError
from simcrowd.core.types import Forecast, History
from simcrowd.prediction.predictors.baselines import ConstantVelocity
from simcrowd.simulation.episode import TIMING_PARTS, Episode, run_episode
from simcrowd.simulation.factories import episode_planner
from simcrowd.simulation.forecast_shift import shift_forecast
from simcrowd.simulation.scenario import Scenario, load_scenario
from simcrowd.tooling.cli import main

REPO = Path(__file__).resolve().parents[1]


def short(name: str = "circle-5", limit_s: float = 6.0) -> Scenario:
    return dataclasses.replace(load_scenario(name), time_limit_s=limit_s)


def test_timings_are_every_part_non_negative_and_within_the_wall_time(tmp_path: Path) -> None:
    sc = short()
    t0 = time.perf_counter()
    res = run_episode(sc, episode_planner("stop-and-wait", sc), ConstantVelocity(), record=tmp_path / "r.rrd")
    wall = time.perf_counter() - t0
    assert set(res.timings_s) == set(TIMING_PARTS)
    assert all(v >= 0 for v in res.timings_s.values())
    assert sum(res.timings_s.values()) <= res.wall_s <= wall
    # Each part that ran took time: physics, the crowd's ticks, the forecasts, the plans, the
    # robot-free crowd (circle-5 reacts), the metrics and the recording.
    assert all(res.timings_s[p] > 0 for p in TIMING_PARTS), res.timings_s
    assert res.predictor_calls == len(res.log.control_time_s)


def test_run_json_holds_the_timings_and_wall_time(tmp_path: Path) -> None:
    text = (REPO / "scenarios" / "synthetic" / "circle-5.toml").read_text()
    sc = tmp_path / "short.toml"
    sc.write_text(re.sub(r"(?m)^time_limit_s = .*$", "time_limit_s = 3.0", text))
    out = tmp_path / "r.json"
    assert main(["run", str(sc), "--planner", "go-to-goal", "--quiet", "--json-out", str(out)]) == 0
    d = json.loads(out.read_text())
    assert set(d["timings_s"]) == set(TIMING_PARTS)
    assert all(v >= 0 for v in d["timings_s"].values())
    assert sum(d["timings_s"].values()) <= d["wall_s"]


def straight(m: int, t0: float = 0.0) -> History:
    """``m`` people walking straight lines at different velocities, observed from ``t0`` s on."""
    t = t0 + 0.4 * np.arange(8)
    v = np.stack([np.linspace(0.5, 1.5, m), np.linspace(-0.3, 0.4, m)], 1)
    start = np.stack([np.arange(m, dtype=float), np.zeros(m)], 1)
    return History.full(start[:, None] + v[:, None] * t[None, :, None])


def test_a_shifted_forecast_of_straight_walkers_is_the_forecast_made_later() -> None:
    cv = ConstantVelocity()
    rng = np.random.default_rng(0)
    early = cv.forecast(straight(4), horizon=12, n_samples=0, rng=rng)
    later = cv.forecast(straight(4, t0=0.1), horizon=12, n_samples=0, rng=rng)
    shifted = shift_forecast(early, 0.1)
    np.testing.assert_allclose(shifted.mean, later.mean, atol=1e-12)
    # The covariance is the older forecast's, 0.1 s further on: between its steps h and h + 1, and
    # wider than a fresh forecast's (which knows 0.1 s more).
    var, early_var = shifted.cov[..., 0, 0], early.cov[..., 0, 0]
    assert (var[:, :-1] > early_var[:, :-1]).all() and (var[:, :-1] < early_var[:, 1:]).all()
    assert (var > later.cov[..., 0, 0]).all()
    assert not np.allclose(early.mean, later.mean)
    same = shift_forecast(early, 0.0, rows=np.array([2, 0]))
    np.testing.assert_array_equal(same.mean, early.mean[[2, 0]])
    with pytest.raises(ConfigError, match="outside"):
        shift_forecast(early, 0.5)


def test_shifted_samples_keep_their_moments_and_covariances_stay_psd() -> None:
    cv = ConstantVelocity(name="cv-heading", heading_std_deg=25.0)
    fc = cv.forecast(straight(3), horizon=12, n_samples=30, rng=np.random.default_rng(1))
    s = shift_forecast(fc, 0.3)
    assert s.samples is not None and s.samples.shape == fc.samples.shape  # type: ignore[union-attr]
    np.testing.assert_allclose(s.samples.mean(axis=1), s.mean, atol=1e-12)
    assert (np.linalg.eigvalsh(s.cov) >= -1e-12).all()


class Counting:
    """The constant-velocity predictor, counting its calls."""

    def __init__(self) -> None:
        self.cv, self.calls, self.name = ConstantVelocity(), 0, "cv"

    def forecast(
        self,
        history: History,
        *,
        horizon: int,
        n_samples: int,
        rng: np.random.Generator,
        groups: np.ndarray | None = None,
    ) -> Forecast:
        self.calls += 1
        return self.cv.forecast(history, horizon=horizon, n_samples=n_samples, rng=rng, groups=groups)


def test_ticks_clock_asks_the_predictor_once_per_tick_and_shifts_between() -> None:
    sc = short("circle-5", 4.0)
    planner = episode_planner("stop-and-wait", sc)
    logs = {}
    for clock in ("control", "ticks"):
        pred = Counting()
        res = run_episode(sc, planner, pred, forecast_clock=clock)
        steps = len(res.log.control_time_s)
        assert res.predictor_calls == pred.calls
        logs[clock] = (res, steps)
    (ctl, n_ctl), (tck, n_tck) = logs["control"], logs["ticks"]
    assert ctl.predictor_calls == n_ctl
    ticks = int(np.ceil(tck.log.control_time_s[-1] / 0.4 + 1e-9))
    # 10 Hz control, 2.5 Hz ticks: one call per tick, a few more where someone new comes into view.
    assert ticks <= tck.predictor_calls < n_tck / 2
    # On a tick the forecast is the predictor's own; in between, it is shifted from the tick's.
    entry = tck.log.forecasts[1]
    first = tck.log.forecasts[0]
    assert entry is not None and first is not None
    if np.array_equal(entry[0], first[0]):
        np.testing.assert_allclose(entry[1].mean, shift_forecast(first[1], 0.1).mean, atol=1e-12)


def test_unknown_forecast_clock_and_bad_sample_counts_are_refused() -> None:
    with pytest.raises(UnknownNameError, match="unknown forecast clock 'sometimes'"):
        Episode(short(), ConstantVelocity(), forecast_clock="sometimes")
    with pytest.raises(UnknownNameError, match="unknown forecast clock 3 "):
        Episode(short(), ConstantVelocity(), forecast_clock=3)  # type: ignore[arg-type]
    sc = short()
    for bad in (-1, 2.5):
        with pytest.raises(ConfigError, match="n_samples: expected a whole number of forecast samples"):
            run_episode(sc, episode_planner("stop-and-wait", sc), ConstantVelocity(), n_samples=bad)  # type: ignore[arg-type]
    numpy_int: Any = np.int64(2)  # a numpy integer is a whole number too
    assert run_episode(
        sc, episode_planner("stop-and-wait", sc), ConstantVelocity(), n_samples=numpy_int
    ).metrics


def test_run_on_the_ticks_clock_from_the_command_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    """``simcrowd run --forecast-clock ticks``: the JSON says which clock and how many forecasts;
    a misspelt clock is refused in one line, naming the flag and the closest clock."""
    text = (REPO / "scenarios" / "synthetic" / "circle-5.toml").read_text()
    sc = tmp_path / "short.toml"
    sc.write_text(re.sub(r"(?m)^time_limit_s = .*$", "time_limit_s = 3.0", text))
    calls = {}
    for clock in ("control", "ticks"):
        out = tmp_path / f"{clock}.json"
        argv = ["run", str(sc), "--planner", "stop-and-wait", "--predictor", "cv", "--quiet"]
        assert main([*argv, "--forecast-clock", clock, "--json-out", str(out)]) == 0
        d = json.loads(out.read_text())
        assert d["forecast_clock"] == clock
        calls[clock] = d["predictor_calls"]
    assert calls["control"] == 30 and 8 <= calls["ticks"] < 15  # 3 s: 30 control steps, 8 ticks
    monkeypatch.chdir(tmp_path)  # the default result files: one per clock, neither overwrites the other
    for clock in ("control", "ticks"):
        argv = ["run", str(sc), "--planner", "stop-and-wait", "--predictor", "cv", "--quiet"]
        assert main([*argv, "--forecast-clock", clock, "--seed", "0"]) == 0
    assert sorted(p.name for p in (tmp_path / "runs").glob("*.json")) == [
        "short_stop-and-wait_cv_s0.json",
        "short_stop-and-wait_cv_s0_ticks.json",
    ]
    capsys.readouterr()
    assert main(["run", str(sc), "--forecast-clock", "tick"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.endswith(
        "--forecast-clock: unknown forecast clock 'tick'; did you mean 'ticks'? (valid: control, ticks)"
    )
    assert "\n" not in err
