"""One episode: the runner owns the timing and wires world, crowd, predictor and planner together.

Three clocks, all whole multiples of the physics step: physics (a few ms), control (the scenario's
rate) and the crowd's 0.4 s ticks. At each control step the robot observes the pedestrians within
its sensing radius with their last 8 positions at 0.4 s, the predictor forecasts them (if the
planner asks), the planner returns a command and the wheels ramp toward it within their limits.
"""

from __future__ import annotations

import functools
import math
import numbers
import os
import time
import zlib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, NamedTuple

import numpy as np
from tqdm import tqdm

from simcrowd.crowd import PRE, Crowd, Oracle, build_crowd
from simcrowd.data import (
    DT_S,
    OBS_LEN,
    PRED_LEN,
    Scene,
    at_real_speed,
    held_out_fold,
    load_scene,
    resolve_data_dir,
)
from simcrowd.errors import ConfigError, ScenarioError, SimCrowdError, StorageError, UnknownNameError
from simcrowd.interfaces import Planner, Predictor
from simcrowd.metrics import episode_metrics, metric_series
from simcrowd.paths import check_output_path
from simcrowd.planners import make_planner
from simcrowd.predictors.registry import SocialPEC, make_predictor, predictor_plugin
from simcrowd.predictors.social_pec import SocialPECNet
from simcrowd.robots.diff_drive import DiffDriveParams, clip_command, make_robot, wheel_ramp, wheel_speeds
from simcrowd.scenario import MAX_SEED, Scenario
from simcrowd.timebase import whole_steps
from simcrowd.types import EpisodeLog, Forecast, History, Observation, PlanResult, read_only
from simcrowd.world import World

if TYPE_CHECKING:
    from simcrowd.video import Frames

# When the predictor runs: at every control step ("control"), or once per 0.4 s crowd tick with the
# last forecast shifted to the control step's time in between ("ticks", :func:`shift_forecast`).
FORECAST_CLOCKS = ("control", "ticks")
MAX_SAMPLES = 1000  # forecast samples an episode may ask for (the MPC's n_samples option, the CLI's)


def _kind(value: object) -> str:
    """How a refused argument is shown: its type and a short repr."""
    text = repr(value)
    return f"{type(value).__name__} {text if len(text) <= 60 else text[:57] + '...'}"


def check_scenario_arg(scenario: object, where: str) -> None:
    """Refuse, in one line, a scenario argument that is not a :class:`Scenario` (a name, a path)."""
    if not isinstance(scenario, Scenario):
        raise ConfigError(
            f"{where}: scenario: expected a Scenario (simcrowd.load_scenario(name) or read_scenario(path)), "
            f"found {_kind(scenario)}"
        )


def check_seed(seed: object, where: str) -> int | None:
    """``seed`` as a Python int (numpy integers accepted), None kept; refused in one line unless a
    whole number from 0 to 2**63 - 1."""
    if seed is None:
        return None
    if isinstance(seed, numbers.Integral) and not isinstance(seed, bool | np.bool_):
        if 0 <= int(seed) <= MAX_SEED:
            return int(seed)
    raise ConfigError(f"{where}: seed: expected a whole number from 0 to 2**63 - 1, found {_kind(seed)}")


def check_predictor_arg(predictor: object, where: str, *, optional: bool = False) -> None:
    """Refuse, in one line, what is not a predictor object (``name``, ``forecast()``)."""
    if predictor is None and optional:
        return
    if isinstance(predictor, str) or not (
        isinstance(getattr(predictor, "name", None), str) and callable(getattr(predictor, "forecast", None))
    ):
        hint = ""
        if isinstance(predictor, str):
            hint = f"; for a registered name use episode_predictor({predictor!r}, scenario)"
        raise ConfigError(
            f"{where}: predictor: expected a predictor object (name, forecast()), found "
            f"{_kind(predictor)}{hint}"
        )


def check_planner_arg(planner: object, where: str) -> None:
    """Refuse, in one line, what is not a planner object (``name``, ``uses_forecast``, ``reset()``,
    ``plan()``), naming what it lacks."""
    if isinstance(planner, str):
        raise ConfigError(
            f"{where}: planner: expected a planner object, found {_kind(planner)}; for a registered name "
            f"use episode_planner({planner!r}, scenario)"
        )
    lacks = [a for a in ("name", "uses_forecast") if not hasattr(planner, a)]
    lacks += [f"{a}()" for a in ("reset", "plan") if not callable(getattr(planner, a, None))]
    if lacks:
        raise ConfigError(
            f"{where}: planner: expected a planner object (name, uses_forecast, reset(), plan()), found "
            f"{_kind(planner)} without {', '.join(lacks)}"
        )


def check_forecast_clock(clock: object) -> None:
    """Refuse, in one line with the closest name, a clock not in FORECAST_CLOCKS."""
    if clock not in FORECAST_CLOCKS:
        raise UnknownNameError("forecast clock", clock, FORECAST_CLOCKS)


def check_sample_count(n_samples: object) -> None:
    """Refuse, in one line, a forecast sample count that is not a whole number from 0 to MAX_SAMPLES."""
    whole = isinstance(n_samples, numbers.Integral) and not isinstance(n_samples, bool)
    if not (whole and 0 <= n_samples <= MAX_SAMPLES):  # type: ignore[operator]  # Integral compares
        raise ConfigError(
            f"n_samples: expected a whole number of forecast samples from 0 to {MAX_SAMPLES}, "
            f"found {n_samples!r}"
        )


# The parts of an episode's wall time in ``EpisodeResult.timings_s`` (seconds): MuJoCo physics, the
# crowd (its ticks, the interpolation to the physics rate, observing it), the predictor, the
# planner, the robot-free counterfactual crowd, the metrics and, when asked, writing the recording.
TIMING_PARTS = ("physics", "crowd", "prediction", "planning", "counterfactual", "metrics", "recording")


@dataclass
class EpisodeResult:
    """Metrics of one episode, its full log, and where the wall time went (seconds).

    ``timings_s``: one entry per part of ``TIMING_PARTS``, each measured by its own clock, so their
    sum is at most ``wall_s`` (the rest: the loop itself, building the episode); ``wall_s`` from
    building the episode to the measured result (NaN where the episode was driven by hand).
    """

    scenario: str
    planner: str
    predictor: str
    seed: int
    metrics: dict[str, float]
    log: EpisodeLog
    timings_s: dict[str, float] = field(default_factory=dict)
    wall_s: float = math.nan
    predictor_calls: int = 0  # how many forecasts the predictor made (fewer on the ticks clock)
    # Why the recording asked for was not written (a full disk), or None: the metrics are kept.
    recording_error: str | None = None


def episode_seed(scenario: Scenario, seed: int) -> np.random.SeedSequence:
    """The episode's root seed: the scenario's name and the seed, nothing else."""
    return np.random.SeedSequence([seed, zlib.crc32(scenario.name.encode())])


class EpisodeStreams(NamedTuple):
    """The episode's random streams, each its own generator: the crowd's draws as it walks, the
    predictor's samples, the planner's draws and where the crowd is spawned."""

    crowd: np.random.Generator
    predictor: np.random.Generator
    planner: np.random.Generator
    spawn: np.random.Generator


def episode_streams(scenario: Scenario, seed: int) -> EpisodeStreams:
    """Fresh generators of the episode's streams, children of :func:`episode_seed` in this order
    (the order is part of every stored number: a new stream goes last)."""
    return EpisodeStreams(*(np.random.default_rng(s) for s in episode_seed(scenario, seed).spawn(4)))


@functools.lru_cache(maxsize=8)
def _social_pec(fold: str) -> SocialPEC:
    return SocialPEC.load(fold=fold)


def weights_fold(scene: str | None) -> str:
    """The leave-one-out fold whose weights never saw ``scene`` ('all' for synthetic crowds and
    the training-only scenes). A scene file is known by its stem: ``.../biwi_eth.txt`` is ETH's
    recording, named by path, and the weights that never saw it are those of fold eth."""
    if scene is not None and scene.endswith(".txt"):
        scene = Path(scene).stem
    return held_out_fold(scene) or "all"


def episode_predictor(name: str, scenario: Scenario) -> Predictor:
    """The predictor ``name`` for ``scenario``: Social-PEC with the weights that never saw the
    replayed scene; the oracle (the recording, or a look ahead in the crowd that reacts); any other
    registered or installed name, or ``package.module:attr`` (simcrowd/plugins.py)."""
    if not isinstance(name, str):
        raise ConfigError(f"episode_predictor: name: expected a predictor's name (str), found {_kind(name)}")
    check_scenario_arg(scenario, "episode_predictor")
    if name == "oracle":
        return Oracle()
    if name == "social-pec":
        return _social_pec(weights_fold(scenario.crowd.scene))
    predictor_plugin(name, also=("oracle",))  # an unknown name's hint lists the oracle too
    return make_predictor(name)


def episode_planner(name: str, scenario: Scenario, **overrides: object) -> Planner:
    """The planner ``name`` (registered, installed or ``package.module:attr``) for the scenario's
    robot and control rate; a plugin's passes check_planner first (once per configuration)."""
    if not isinstance(name, str):
        raise ConfigError(f"episode_planner: name: expected a planner's name (str), found {_kind(name)}")
    check_scenario_arg(scenario, "episode_planner")
    return make_planner(
        name, robot=make_robot(scenario.robot.model), control_dt_s=1.0 / scenario.control_rate_hz, **overrides
    )


def _steps(period_s: float, dt_s: float, what: str) -> int:
    n = whole_steps(period_s, dt_s)
    if n is None:  # near-exact: ticks must land on steps
        raise ConfigError(
            f"{what} ({period_s:g} s) must be a whole multiple of the physics step ({dt_s:g} s)"
        )
    return n


def _bounds(scenario: Scenario, scene: Scene | None, crowd_extent: np.ndarray) -> np.ndarray:
    """The scenario's bounds, else the recorded scene's extent + 1 m (replay: a goal outside where
    people walk is an error), else a box around the robot's and the spawned crowd's points + 2 m."""
    if scenario.bounds is not None:
        return np.array(scenario.bounds, dtype=np.float64)
    if scene is not None:
        pts = scene.pos[scene.present]
        return np.array([pts.min(0) - 1.0, pts.max(0) + 1.0])
    pts = np.concatenate([np.array([scenario.robot.start, scenario.robot.goal]), crowd_extent])
    return np.array([pts.min(0) - 2.0, pts.max(0) + 2.0])


def _load_scene(scenario: Scenario, data_dir: str | os.PathLike[str] | None) -> Scene | None:
    if scenario.crowd.scene is None:
        return None
    if scenario.crowd.scene.endswith(".txt"):  # a file of its own, beside the scenario or absolute
        base = scenario.path.parent if scenario.path is not None else Path.cwd()
        return at_real_speed(load_scene(base / scenario.crowd.scene))  # by its stem, as by name
    root = resolve_data_dir(data_dir)
    return at_real_speed(load_scene(root / "all_data" / f"{scenario.crowd.scene}.txt"))


def load_episode_scene(scenario: Scenario, data_dir: str | os.PathLike[str] | None = None) -> Scene | None:
    """The recorded scene ``scenario`` replays (None for a synthetic crowd), as episodes load it."""
    return _load_scene(scenario, data_dir)


def prepare(
    scenario: Scenario,
    *,
    seed: int,
    data_dir: str | os.PathLike[str] | None = None,
    scene: Scene | None = None,
) -> tuple[DiffDriveParams, Crowd, np.ndarray, EpisodeStreams]:
    """Robot, crowd (at tick 0), bounds and the episode's random streams (EpisodeStreams),
    with the scenario's consistency checked. ``scene``: the recorded scene, already loaded
    (:func:`load_episode_scene`), for many episodes of one scenario."""
    robot = make_robot(scenario.robot.model)
    streams = episode_streams(scenario, seed)
    if scene is None:
        scene = _load_scene(scenario, data_dir)
    net: SocialPECNet | None = None
    if scenario.crowd.source != "replay" and scenario.crowd.model in ("reactive", "social-pec"):
        net = _social_pec(scenario.crowd.weights).net
    # Bounds first without the crowd (replay), or around the spawn (synthetic): build twice is cheap.
    crowd = build_crowd(
        scenario,
        scene=scene,
        net=net,
        rng=streams.spawn,
        bounds=np.array([[-np.inf] * 2, [np.inf] * 2]),
        robot_radius_m=robot.radius_m,
    )
    extent = np.concatenate([crowd.pos[crowd.visible], crowd.goal])  # where they are and are going
    bounds = _bounds(scenario, scene, extent)
    crowd.bounds = bounds
    spawn = scenario.crowd.spawn
    if spawn is not None and spawn.kind != "window":  # the crowd drops whoever leaves the bounds
        # From tick 0 on: the straight histories behind people already in the corridor are the
        # model's context, walked by nobody, and a fast walker's reaches past the entrance.
        entered = np.concatenate([crowd.pos[PRE:][crowd.visible[PRE:]], crowd.goal])
        out = ~((bounds[0] <= entered) & (entered <= bounds[1])).all(axis=1)
        if out.any():
            raise ScenarioError(
                f"{scenario.name}: pedestrians.spawn ({spawn.kind}) starts or sends people outside the "
                f"bounds {bounds.round(2).tolist()}, e.g. at {entered[out][0].round(2).tolist()}: widen "
                "[bounds] or bring the spawn in"
            )
    for key, p in (("robot.start", scenario.robot.start), ("robot.goal", scenario.robot.goal)):
        if not ((bounds[0] <= p).all() and (p <= bounds[1]).all()):
            raise ScenarioError(
                f"{scenario.name}: {key} {p} is outside the scene's bounds {bounds.round(2).tolist()}"
            )
    crowd = crowd.reset(streams.crowd)
    now = crowd.at_times(np.zeros(1))[0]
    gap = np.linalg.norm(now - np.asarray(scenario.robot.start), axis=1) - robot.radius_m - crowd.radius_m
    if (gap < 0).any():
        j = int(np.nanargmin(gap))
        raise ScenarioError(
            f"{scenario.name}: the robot starts inside pedestrian {crowd.ids[j]} "
            f"(overlap {-gap[j]:.2f} m at t = 0)"
        )
    return robot, crowd, bounds, streams


def _observe(crowd: Crowd, t: float, pose: np.ndarray, sensing_radius_m: float) -> tuple[np.ndarray, History]:
    times = t - DT_S * np.arange(OBS_LEN - 1, -1, -1)
    hist = crowd.at_times(np.maximum(times, -PRE * DT_S))  # (T, P, 2)
    now = hist[-1]
    seen = np.flatnonzero(np.linalg.norm(now - pose[:2], axis=1) <= sensing_radius_m)
    p = hist[:, seen].transpose(1, 0, 2)
    mask = np.isfinite(p[..., 0])
    return seen, History(np.where(mask[..., None], p, 0.0), mask)


class Episode:
    """One episode as a steppable object: the loop of :func:`run_episode`, paused at every control
    step for a command. ``run_episode`` drives it with a planner; :mod:`simcrowd.gym` with a policy.

    ``next_observation()`` runs the world (physics, crowd ticks) up to the next control step and
    returns what the robot observes there, or None once the episode has ended (``end_reason``:
    "goal", "timeout", or whatever ``stop(reason)`` said); ``forecast(obs)`` is the
    predictor's forecast of the observed pedestrians; ``apply(plan, forecast)`` sets the wheels'
    target for the next control period and logs both. ``finish()`` measures the ended episode.

    ``forecast_clock``: "control" (the default) asks the predictor at every control step; "ticks"
    asks it once per 0.4 s crowd tick and, at the control steps in between, shifts that forecast
    to the present (:func:`shift_forecast`) unless someone is observed whom it does not hold (then
    the predictor is asked again). The oracle is always asked: it reads the recording.
    """

    def __init__(
        self,
        scenario: Scenario,
        predictor: Predictor | None,
        *,
        seed: int | None = None,
        data_dir: str | os.PathLike[str] | None = None,
        n_samples: int = 0,
        planner_name: str = "",
        progress: bool = False,
        scene: Scene | None = None,
        forecast_clock: str = "control",
    ) -> None:
        check_scenario_arg(scenario, "Episode")  # before the world is built
        check_predictor_arg(predictor, "Episode", optional=True)
        seed = check_seed(seed, "Episode")
        check_forecast_clock(forecast_clock)
        check_sample_count(n_samples)
        if data_dir is not None and not isinstance(data_dir, str | os.PathLike):
            raise ConfigError(f"Episode: data_dir: expected a folder (str or path), found {_kind(data_dir)}")
        self.scenario, self.predictor = scenario, predictor
        self.seed = scenario.seed if seed is None else seed
        self.planner_name = planner_name
        self.robot, self.crowd, self.bounds, streams = prepare(
            scenario, seed=self.seed, data_dir=data_dir, scene=scene
        )
        self.pred_rng, self.plan_rng = streams.predictor, streams.planner
        # The crowd without the robot (counterfactual): the same crowd on a fresh copy of its stream.
        self.base_crowd = self.crowd.reset(episode_streams(scenario, self.seed).crowd)
        dt = self.dt = scenario.physics_dt_s or self.robot.timestep_s
        self.ctrl_n = _steps(1.0 / scenario.control_rate_hz, dt, "the control period")
        self.tick_n = _steps(DT_S, dt, "the pedestrian tick (0.4 s)")
        self.limit_n = math.ceil(scenario.time_limit_s / dt - 1e-9)
        self.n_samples = n_samples
        self.goal = np.asarray(scenario.robot.goal, dtype=np.float64)
        start = np.asarray(scenario.robot.start, dtype=np.float64)
        heading = scenario.robot.start_heading_rad
        if heading is None:
            heading = math.atan2(self.goal[1] - start[1], self.goal[0] - start[0])
        self.world = World(
            self.robot, n_peds=self.crowd.n_slots, ped_radius_m=self.crowd.radius_m, physics_dt_s=dt
        )
        self.world.reset(np.array([*start, heading]))
        self.timings = dict.fromkeys(TIMING_PARTS, 0.0)
        self.forecast_clock = forecast_clock
        # The last forecast the predictor made (ticks clock): its crowd tick, time, ids and forecast.
        self._last_forecast: tuple[int, float, np.ndarray, Forecast] | None = None
        self.predictor_calls = 0
        self.poses, self.twists = [self.world.pose[None]], [self.world.twist[None]]
        self.peds = [self.crowd.at_times(np.zeros(1))]
        self.robot_ticks = [start.copy()]
        self.plans: list[PlanResult] = []
        self.forecasts: list[tuple[np.ndarray, Forecast] | None] = []
        self.control_t: list[float] = []
        self.wheels = np.zeros(2)
        self.target = np.zeros(2)
        self.end_reason = "timeout"
        self.ended = False
        self.s = 0  # physics steps taken
        self._seen = np.zeros(0, dtype=np.int64)
        self._awaiting = False  # an observation was handed out; apply() must answer it
        self.bar = tqdm(
            total=round(scenario.time_limit_s, 1),
            unit="sim s",
            disable=not progress,
            leave=True,  # the bar stays: at 100 %, over the time the episode lasted
            bar_format="{l_bar}{bar}| {n:.1f}/{total:.1f} sim s [{elapsed}<{remaining}]",
        )

    @property
    def time_s(self) -> float:
        return self.s * self.dt

    @property
    def pose(self) -> np.ndarray:
        """The robot's pose (3,) x, y (m), heading (rad) now."""
        return self.poses[-1][-1]

    @property
    def twist(self) -> np.ndarray:
        return self.twists[-1][-1]

    def next_observation(self) -> Observation | None:
        """Run to the next control step and observe; None (and ``ended``) once the episode is over."""
        if self.ended:
            return None
        if self._awaiting:
            raise RuntimeError("Episode.next_observation: apply() the last observation's plan first")
        timings, crowd, dt = self.timings, self.crowd, self.dt
        ctrl_n, tick_n, limit_n = self.ctrl_n, self.tick_n, self.limit_n
        while True:
            s = self.s
            t = s * dt
            pose = self.poses[-1][-1]
            if s % ctrl_n == 0:
                if np.linalg.norm(pose[:2] - self.goal) <= self.scenario.robot.goal_tolerance_m:
                    self._end("goal")
                    return None
            if s >= limit_n:
                self._end("timeout")
                return None
            if s % tick_n == 0:
                t0 = time.perf_counter()
                if s:
                    self.robot_ticks.append(pose[:2].copy())
                track = np.array(([self.robot_ticks[0]] * OBS_LEN + self.robot_ticks)[-OBS_LEN:])
                crowd.step(track)
                timings["crowd"] += time.perf_counter() - t0
            if s % ctrl_n == 0:  # apply() moves past this step, so each is observed once
                t0 = time.perf_counter()
                seen, hist = _observe(crowd, t, pose, self.scenario.sensing_radius_m)
                obs = Observation(
                    t, read_only(pose), read_only(self.twists[-1][-1]), read_only(self.goal), crowd.ids[seen],
                    hist, self.robot.radius_m, crowd.radius_m,
                )  # fmt: skip
                timings["crowd"] += time.perf_counter() - t0
                self._seen, self._awaiting = seen, True
                return obs
            self._advance()

    def forecast(self, obs: Observation) -> Forecast:
        """The predictor's forecast ``(M, PRED_LEN)`` of the pedestrians ``obs`` holds."""
        if self.predictor is None:
            raise ConfigError("Episode.forecast: the episode has no predictor")
        t0 = time.perf_counter()
        oracle = isinstance(self.predictor, Oracle)
        if isinstance(self.predictor, Oracle):
            o = self.predictor
            o.crowd, o.slots, o.now_s = self.crowd, self._seen, obs.time_s
            o.robot_ticks, o.robot_state = self.robot_ticks, np.r_[obs.pose, obs.twist]
        fc = None
        tick = self.s // self.tick_n
        last = self._last_forecast
        if self.forecast_clock == "ticks" and not oracle and last is not None and last[0] == tick:
            rows = _rows_of(last[2], obs.ped_ids)
            if rows is not None:
                fc = shift_forecast(last[3], obs.time_s - last[1], rows)
        if fc is None:
            fc = self.predictor.forecast(
                obs.history, horizon=PRED_LEN, n_samples=self.n_samples, rng=self.pred_rng
            )
            self.predictor_calls += 1
            self._last_forecast = (tick, obs.time_s, np.asarray(obs.ped_ids), fc)
        self.timings["prediction"] += time.perf_counter() - t0
        return fc

    def apply(self, plan: PlanResult, forecast: Forecast | None) -> None:
        """Answer the last observation: the wheels ramp toward ``plan.command`` (clipped to the
        robot's limits) over the next control period; ``plan`` and ``forecast`` are logged."""
        if not self._awaiting:
            raise RuntimeError("Episode.apply: no observation awaits a plan")
        if not isinstance(plan, PlanResult):
            raise ConfigError(
                f"Episode.apply: plan: expected a PlanResult (simcrowd.PlanResult(status, command)), found "
                f"{_kind(plan)}"
            )
        v, w = clip_command(self.robot, float(plan.command[0]), float(plan.command[1]))
        self.target = wheel_speeds(self.robot, v, w)
        self.plans.append(plan)
        self.forecasts.append(None if forecast is None else (self.crowd.ids[self._seen], forecast))
        t = self.s * self.dt
        self.control_t.append(t)
        self.bar.update(round(t, 1) - self.bar.n)
        self._awaiting = False
        self._advance()

    def _advance(self) -> None:
        """Physics up to the next control step, crowd tick or the time limit, whichever is first."""
        s, dt, timings = self.s, self.dt, self.timings
        n = min(self.ctrl_n - s % self.ctrl_n, self.tick_n - s % self.tick_n, self.limit_n - s)
        t0 = time.perf_counter()
        xy = self.crowd.at_times((s + 1 + np.arange(n)) * dt)
        timings["crowd"] += time.perf_counter() - t0
        t0 = time.perf_counter()
        ramp = wheel_ramp(self.robot, self.wheels, self.target, n, dt)
        self.wheels = ramp[-1]
        p, tw = self.world.advance(ramp, xy)
        timings["physics"] += time.perf_counter() - t0
        self.poses.append(p)
        self.twists.append(tw)
        self.peds.append(xy)
        self.s = s + n

    def stop(self, reason: str) -> None:
        """End the episode now with ``reason`` (the gym environment's "collision")."""
        self._awaiting = False
        self._end(reason)

    def _end(self, reason: str) -> None:
        self.end_reason, self.ended = reason, True
        t = round(self.time_s, 1)
        if t < (self.bar.total or 0):  # an early end: the bar's whole is the time simulated, 100 %
            self.bar.total = t
        self.bar.update(t - self.bar.n)
        self.bar.close()

    def log(self) -> EpisodeLog:
        """The log so far (the whole episode once it has ended)."""
        log = _make_log(
            self.scenario, self.robot, self.crowd, self.bounds, self.dt, self.poses, self.twists, self.peds,
            self.control_t, self.plans, self.forecasts, self.end_reason,
        )  # fmt: skip
        log.planner = self.planner_name
        log.predictor = "" if self.predictor is None else self.predictor.name
        log.seed = self.seed
        return log

    def fail(self, error: BaseException, record: str | os.PathLike[str] | None = None) -> EpisodeLog:
        """End on ``error``: the log so far, with end reason "error: ...", recorded when asked."""
        self.ended = True
        self.bar.close()
        log = self.log()
        log.end_reason = f"error: {error}" if str(error) else f"error: {type(error).__name__}"
        if record is not None:
            from simcrowd.recording import write_recording

            try:
                series: dict[str, tuple[np.ndarray, np.ndarray]] | None = metric_series(log)
            except Exception:  # a log too short for series is still worth recording
                series = None
            try:
                write_recording(log, record, series=series)
                _save_frames(log, record)
            except StorageError:  # the episode's own error is the one to report
                pass
        return log

    def finish(
        self, *, counterfactual: bool = True, record: str | os.PathLike[str] | None = None
    ) -> EpisodeResult:
        """Measure the ended episode (``counterfactual``: also run the crowd without the robot, for
        the disturbance metrics) and record it when asked."""
        if not self.ended:
            raise RuntimeError("Episode.finish: the episode has not ended")
        self.bar.close()
        log = self.log()
        t0 = time.perf_counter()
        if counterfactual and self.crowd.reacts:
            for _ in range(self.crowd.tick):
                self.base_crowd.step(None)
            log.ped_ticks_without_robot = self.base_crowd.ticks()
        self.timings["counterfactual"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        metrics = episode_metrics(log)
        self.timings["metrics"] = time.perf_counter() - t0
        recording_error = None
        if record is not None:  # after the metrics: a recording that cannot be written loses only itself
            from simcrowd.recording import write_recording

            t0 = time.perf_counter()
            try:
                write_recording(log, record, series=metric_series(log), metrics=metrics)
                _save_frames(log, record, metrics)
            except StorageError as e:
                recording_error = str(e)
            self.timings["recording"] = time.perf_counter() - t0
        return EpisodeResult(
            self.scenario.name, log.planner, log.predictor, self.seed, metrics, log, dict(self.timings),
            predictor_calls=self.predictor_calls, recording_error=recording_error,
        )  # fmt: skip


def _rows_of(held: np.ndarray, wanted: np.ndarray) -> np.ndarray | None:
    """Rows of ``held`` (ids) holding each id of ``wanted``, in its order; None if one is missing."""
    if len(wanted) == 0:
        return np.zeros(0, dtype=np.int64)
    if len(held) == 0:
        return None
    order = np.argsort(held, kind="stable")
    at = np.minimum(np.searchsorted(held, wanted, sorter=order), len(held) - 1)
    rows = order[at]
    return rows if bool((held[rows] == wanted).all()) else None


def _extend(x: np.ndarray, axis: int) -> np.ndarray:
    """``x`` with one more step along ``axis``, continued linearly from its last two (or repeated)."""
    last = np.take(x, [-1], axis=axis)
    prev = np.take(x, [-2], axis=axis) if x.shape[axis] > 1 else last
    return np.concatenate([x, 2 * last - prev], axis=axis)


def shift_forecast(fc: Forecast, delay_s: float, rows: np.ndarray | None = None) -> Forecast:
    """Forecast ``fc``, made ``delay_s`` ago (``0 <= delay_s < fc.dt_s``), on the present's clock:
    step h at ``delay_s + (h + 1) dt`` after ``fc``'s present, linearly between its steps h and h+1
    (the last step continued by the last two); ``rows`` picks pedestrians (all when None).

    Means, covariances and samples are interpolated alike (the covariance past the last step grows
    by its last increment, kept positive semi-definite). ``delay_s = 0`` returns ``fc``'s rows as
    they are.
    """
    mean, cov, samples = fc.mean, fc.cov, fc.samples
    if rows is not None:
        mean, cov = mean[rows], cov[rows]
        samples = None if samples is None else samples[rows]
    u = float(delay_s) / fc.dt_s
    if not -1e-9 <= u < 1 + 1e-9:
        raise ConfigError(f"shift_forecast: delay {delay_s:g} s outside [0, {fc.dt_s:g}) s")
    if u <= 1e-9 or mean.shape[1] == 0:
        return Forecast(mean, cov, samples, fc.dt_s)
    m = _extend(mean, 1)
    c = _extend(cov, 1)
    # 2 C_H - C_{H-1} may not be PSD where the covariance shrank: then hold the last one.
    nxt = c[:, -1]
    det = nxt[:, 0, 0] * nxt[:, 1, 1] - nxt[:, 0, 1] * nxt[:, 1, 0]
    bad = (nxt[:, 0, 0] < 0) | (nxt[:, 1, 1] < 0) | (det < 0)
    c[bad, -1] = cov[bad, -1]
    mean_s = (1 - u) * m[:, :-1] + u * m[:, 1:]
    cov_s = (1 - u) * c[:, :-1] + u * c[:, 1:]
    if samples is not None:
        sm = _extend(samples, 2)
        samples = (1 - u) * sm[:, :, :-1] + u * sm[:, :, 1:]
    return Forecast(mean_s, cov_s, samples, fc.dt_s)


def episode_outcome(metrics: Mapping[str, float], end_reason: str) -> str:
    """How an episode ended, in words: "goal ...", "collision ...", "time limit ..." or "error: ...".

    A collision outranks the end reason (the episode goes on after it, and success needs none), so
    a run that reached its goal after touching someone says both.
    """
    if end_reason.startswith("error"):
        return end_reason
    count = int(metrics.get("collision_count", 0) or 0)
    duration = float(metrics.get("duration_s", float("nan")))
    if end_reason == "collision":
        return f"collision at {duration:.1f} s"
    if metrics.get("collision", 0) > 0:
        then = (
            f"goal reached at {duration:.1f} s" if end_reason == "goal" else f"time limit ({duration:.1f} s)"
        )
        return f"collision ({count} contact{'s' * (count != 1)}), then {then}: no success"
    if end_reason == "goal":
        return f"goal reached at {duration:.1f} s"
    if end_reason == "timeout":
        return f"time limit ({duration:.1f} s) before the goal"
    return end_reason


_CAUSE_WORDS = {"robot": "robot-caused", "pedestrian": "pedestrian-caused", "both": "shared"}


def video_frames(log: EpisodeLog, metrics: Mapping[str, float] | None = None) -> Frames:
    """The frames of ``log`` (:func:`simcrowd.video.episode_frames`) with what makes a failure
    a failure drawn on them: each contact (:func:`simcrowd.metrics.contact_onsets`) marked where
    the robot's surface met the pedestrian at its onset and named by who caused it, and, given the
    episode's ``metrics``, how it ended in words (:func:`episode_outcome`, with its solver
    fallbacks). Only drawn: nothing here enters a metric."""
    from simcrowd.metrics import CAUSES, contact_onsets
    from simcrowd.video import ContactMark, episode_frames

    marks: list[ContactMark] = []
    try:
        onsets = contact_onsets(log)
    except SimCrowdError:  # a log too short to measure: drawn without contacts
        onsets = None
    if onsets is not None:
        times = np.asarray(log.time_s, dtype=np.float64)
        robot = np.asarray(log.robot_pose, dtype=np.float64)[:, :2]
        peds = np.asarray(log.ped_positions, dtype=np.float64)
        for k in range(len(onsets)):
            step, p = int(onsets.step[k]), int(onsets.ped[k])
            r, h = robot[step], peds[step, p]
            if onsets.on_segment[k] and step + 1 < len(times) and np.isfinite(peds[step + 1, p]).all():
                a = (onsets.time_s[k] - times[step]) / max(times[step + 1] - times[step], 1e-12)
                a = min(max(float(a), 0.0), 1.0)
                r, h = r + a * (robot[step + 1] - r), h + a * (peds[step + 1, p] - h)
            d = float(np.hypot(*(h - r)))
            u = (h - r) / d if d > 0 else np.array([1.0, 0.0])
            x, y = r + float(log.robot_radius_m) * u
            who = _CAUSE_WORDS.get(CAUSES[int(onsets.cause[k])], CAUSES[int(onsets.cause[k])])
            label = f"{who}, pedestrian {log.ped_ids[p]}"
            marks.append(ContactMark(float(onsets.time_s[k]), float(x), float(y), label))
    outcome = ""
    if metrics is not None:
        outcome = episode_outcome(metrics, log.end_reason)
        fallbacks = int(metrics.get("fallback_count", 0) or 0)
        if fallbacks:
            outcome += f"; {fallbacks} solver fallback{'s' * (fallbacks != 1)}"
    return episode_frames(log, contacts=marks, outcome=outcome)


def _save_frames(
    log: EpisodeLog, record: str | os.PathLike[str], metrics: Mapping[str, float] | None = None
) -> None:
    """Beside a recording, what ``simcrowd render`` needs to draw the episode again as a video."""
    from simcrowd.video import frames_path, save_frames

    try:
        save_frames(video_frames(log, metrics), frames_path(record))
    except SimCrowdError:  # nothing to draw (no physics sample): the recording says so
        pass


def run_episode(
    scenario: Scenario,
    planner: Planner,
    predictor: Predictor,
    *,
    seed: int | None = None,
    data_dir: str | os.PathLike[str] | None = None,
    record: str | os.PathLike[str] | None = None,
    n_samples: int | None = None,
    counterfactual: bool = True,
    progress: bool = False,
    forecast_clock: str = "control",
) -> EpisodeResult:
    """Run one episode headless and measure it; ``record`` also writes a rerun file (its folder made
    if missing; kept, with whatever was logged, when the episode fails midway). ``n_samples``:
    forecast samples (default: the planner's ``n_samples``, part of the Planner protocol). ``counterfactual``:
    also run a simulated crowd without the robot, for the disturbance metrics. ``progress``: a bar
    over simulated time. ``forecast_clock``: "control" or "ticks" (see :class:`Episode`)."""
    t_start = time.perf_counter()
    check_scenario_arg(scenario, "run_episode")  # the arguments' types first, each in one line
    check_planner_arg(planner, "run_episode")
    check_predictor_arg(predictor, "run_episode", optional=not planner.uses_forecast)
    seed = check_seed(seed, "run_episode")
    if n_samples is not None:
        check_sample_count(n_samples)
    if record is not None and not isinstance(record, str | os.PathLike):
        raise ConfigError(f"run_episode: record: expected a .rrd path, found {_kind(record)}")
    if record is not None:  # its folder made, as the command line does; refused now if unwritable
        check_output_path(record, "recording", suffixes=(".rrd",))
    samples = int(planner.n_samples) if n_samples is None else n_samples
    ep = Episode(
        scenario, predictor, seed=seed, data_dir=data_dir, n_samples=samples, planner_name=planner.name,
        progress=progress, forecast_clock=forecast_clock,
    )  # fmt: skip
    planner.reset(goal=ep.goal, rng=ep.plan_rng)
    try:
        while (obs := ep.next_observation()) is not None:
            forecast = ep.forecast(obs) if planner.uses_forecast else None
            t0 = time.perf_counter()
            plan = planner.plan(obs, forecast)
            ep.timings["planning"] += time.perf_counter() - t0
            if not isinstance(plan, PlanResult):  # a plugin's bug, named as such
                raise ConfigError(
                    f"run_episode: planner {planner.name!r}: plan() returned {_kind(plan)}, expected a "
                    "PlanResult (a failed solve too: PlanResult(PlanStatus.FALLBACK_BRAKE, command))"
                )
            ep.apply(plan, forecast)
    except BaseException as e:  # Ctrl-C included: what was logged is still recorded
        ep.fail(e, record)
        raise
    result = ep.finish(counterfactual=counterfactual, record=record)
    result.wall_s = time.perf_counter() - t_start
    return result


def _make_log(
    scenario: Scenario,
    robot: DiffDriveParams,
    crowd: Crowd,
    bounds: np.ndarray,
    dt: float,
    poses: list[np.ndarray],
    twists: list[np.ndarray],
    peds: list[np.ndarray],
    control_t: list[float],
    plans: list[PlanResult],
    forecasts: list[tuple[np.ndarray, Forecast] | None],
    end_reason: str,
) -> EpisodeLog:
    pose = np.concatenate(poses)
    ticks = crowd.ticks()
    return EpisodeLog(
        scenario=scenario.name,
        physics_dt_s=dt,
        robot_radius_m=robot.radius_m,
        ped_radius_m=crowd.radius_m,
        start=np.asarray(scenario.robot.start, dtype=np.float64),
        goal=np.asarray(scenario.robot.goal, dtype=np.float64),
        goal_tolerance_m=scenario.robot.goal_tolerance_m,
        time_limit_s=scenario.time_limit_s,
        time_s=dt * np.arange(len(pose)),
        robot_pose=pose,
        robot_twist=np.concatenate(twists),
        ped_ids=crowd.ids,
        ped_positions=np.concatenate(peds),
        tick_time_s=DT_S * np.arange(len(ticks)),
        ped_ticks=ticks,
        ped_ticks_without_robot=None,
        handed_over_at_s=crowd.handed_over_at,
        control_time_s=np.asarray(control_t),
        plans=plans,
        forecasts=forecasts,
        end_reason=end_reason,
        bounds=bounds,
        crowd_reacts=crowd.reacts,
    )
