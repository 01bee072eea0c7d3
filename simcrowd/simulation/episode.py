"""One episode: the loop that owns the timing and wires world, crowd, predictor and planner together.

Three clocks, all whole multiples of the physics step: physics (a few ms), control (the scenario's
rate) and the crowd's 0.4 s ticks. At each control step the robot observes the pedestrians its
sensor tracks (:mod:`simcrowd.simulation.sensing`; by default everyone within its sensing radius)
with their last 8 positions at 0.4 s, the predictor forecasts them (if the planner asks), the
planner returns a command and the wheels ramp toward it within their limits.
"""

from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass, field

import numpy as np
from tqdm import tqdm

from simcrowd.core.errors import ConfigError, StorageError
from simcrowd.core.interfaces import Planner, Predictor
from simcrowd.core.paths import check_output_path
from simcrowd.core.timebase import whole_steps
from simcrowd.core.types import EpisodeLog, Forecast, History, Observation, PlanResult, SensingLog, read_only
from simcrowd.prediction.data import DT_S, OBS_LEN, PRED_LEN, Scene
from simcrowd.simulation.checks import (
    check_forecast_clock,
    check_planner_arg,
    check_predictor_arg,
    check_sample_count,
    check_scenario_arg,
    check_seed,
    kind_of,
)
from simcrowd.simulation.counterfactual import CounterfactualCache, counterfactual_key
from simcrowd.simulation.crowd import PRE, Crowd, GroundTruth, Oracle
from simcrowd.simulation.forecast_shift import rows_of, shift_forecast
from simcrowd.simulation.metrics import episode_metrics
from simcrowd.simulation.prepare import episode_streams, prepare
from simcrowd.simulation.robots.diff_drive import DiffDriveParams, clip_command, wheel_ramp, wheel_speeds
from simcrowd.simulation.scenario import Scenario
from simcrowd.simulation.sensing import Sensing, perfect_log
from simcrowd.simulation.world import World

# The parts of an episode's wall time in ``EpisodeResult.timings_s`` (seconds): MuJoCo physics, the
# crowd (its ticks, the interpolation to the physics rate), sensing it (the sensor and the tracker),
# the predictor, the planner, the robot-free counterfactual crowd, the metrics and, when asked,
# writing the recording.
TIMING_PARTS = (
    "physics", "crowd", "sensing", "prediction", "planning", "counterfactual", "metrics", "recording",
)  # fmt: skip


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


def _steps(period_s: float, dt_s: float, what: str) -> int:
    n = whole_steps(period_s, dt_s)
    if n is None:  # near-exact: ticks must land on steps
        raise ConfigError(
            f"{what} ({period_s:g} s) must be a whole multiple of the physics step ({dt_s:g} s)"
        )
    return n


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
    step for a command. ``run_episode`` drives it with a planner; :mod:`simcrowd.tooling.gym` with a policy.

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
        scene: Scene | None = None,
        forecast_clock: str = "control",
    ) -> None:
        check_scenario_arg(scenario, "Episode")  # before the world is built
        check_predictor_arg(predictor, "Episode", optional=True)
        seed = check_seed(seed, "Episode")
        check_forecast_clock(forecast_clock)
        check_sample_count(n_samples)
        if data_dir is not None and not isinstance(data_dir, str | os.PathLike):
            raise ConfigError(
                f"Episode: data_dir: expected a folder (str or path), found {kind_of(data_dir)}"
            )
        self.scenario, self.predictor = scenario, predictor
        self.seed = scenario.seed if seed is None else seed
        self.planner_name = planner_name
        self.robot, self.crowd, self.bounds, streams = prepare(
            scenario, seed=self.seed, data_dir=data_dir, scene=scene
        )
        self.pred_rng, self.plan_rng = streams.predictor, streams.planner
        # The crowd without the robot (counterfactual): the same crowd on a fresh copy of its stream.
        self.base_crowd = self.crowd.reset(episode_streams(scenario, self.seed).crowd)
        self._data_dir, self._scene = data_dir, scene  # what a cached counterfactual is keyed by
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
        self.obstacles = scenario.obstacle_map
        self.world = World(
            self.robot, n_peds=self.crowd.n_slots, ped_radius_m=self.crowd.radius_m, physics_dt_s=dt,
            obstacles=self.obstacles,
        )  # fmt: skip
        self.world.reset(np.array([*start, heading]))
        sensor = scenario.robot.sensor
        self.sensing = None  # the perfect sensor keeps _observe, and every stored number with it
        if sensor.kind != "perfect":
            self.sensing = Sensing(
                sensor, world=self.world, obstacles=self.obstacles, crowd=self.crowd, rng=streams.sensor
            )
        self._observed: list[np.ndarray] = []  # the perfect sensor's, per control step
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
                scan = None
                if self.sensing is None:
                    seen, hist = _observe(crowd, t, pose, self.scenario.sensing_radius_m)
                    row = np.zeros(crowd.n_slots, dtype=bool)
                    row[seen] = True
                    self._observed.append(row)
                else:
                    seen, hist, scan = self.sensing.observe(crowd, t, pose)
                obs = Observation(
                    t, read_only(pose), read_only(self.twists[-1][-1]), read_only(self.goal), crowd.ids[seen],
                    hist, self.robot.radius_m, crowd.radius_m, self.obstacles, scan,
                )  # fmt: skip
                timings["sensing"] += time.perf_counter() - t0
                self._seen, self._awaiting = seen, True
                return obs
            self._advance()

    def forecast(self, obs: Observation) -> Forecast:
        """The predictor's forecast ``(M, PRED_LEN)`` of the pedestrians ``obs`` holds."""
        if self.predictor is None:
            raise ConfigError("Episode.forecast: the episode has no predictor")
        t0 = time.perf_counter()
        fc = None
        tick = self.s // self.tick_n
        last = self._last_forecast
        if isinstance(self.predictor, Oracle):  # the true future, which only the episode knows
            truth = GroundTruth(
                self.crowd, self._seen, obs.time_s, self.robot_ticks, np.r_[obs.pose, obs.twist]
            )
            fc = self.predictor.forecast_truth(truth, horizon=PRED_LEN, n_samples=self.n_samples)
            self.predictor_calls += 1
        elif self.forecast_clock == "ticks" and last is not None and last[0] == tick:
            rows = rows_of(last[2], obs.ped_ids)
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
                f"{kind_of(plan)}"
            )
        v, w = clip_command(self.robot, float(plan.command[0]), float(plan.command[1]))
        self.target = wheel_speeds(self.robot, v, w)
        self.plans.append(plan)
        self.forecasts.append(None if forecast is None else (self.crowd.ids[self._seen], forecast))
        self.control_t.append(self.s * self.dt)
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

    def log(self, *, end_reason: str | None = None, without_robot: np.ndarray | None = None) -> EpisodeLog:
        """The log so far (the whole episode once it has ended); ``end_reason`` in place of the
        episode's own, ``without_robot`` the counterfactual crowd's ticks."""
        return _make_log(
            self.scenario, self.robot, self.crowd, self.bounds, self.dt, self.poses, self.twists, self.peds,
            self.control_t, self.plans, self.forecasts, end_reason or self.end_reason,
            planner=self.planner_name, predictor="" if self.predictor is None else self.predictor.name,
            seed=self.seed, without_robot=without_robot, sensing=self._sensing_log(),
        )  # fmt: skip

    def _sensing_log(self) -> SensingLog:
        n = self.crowd.n_slots
        if self.sensing is None:
            return perfect_log(self.scenario.robot.sensor, self.scenario.sensing_radius_m, self._observed, n)
        return self.sensing.log(n)

    def fail(self, error: BaseException, record: str | os.PathLike[str] | None = None) -> EpisodeLog:
        """End on ``error``: the log so far, with end reason "error: ...", recorded when asked."""
        self.ended = True
        log = self.log(end_reason=f"error: {error}" if str(error) else f"error: {type(error).__name__}")
        if record is not None:
            from simcrowd.simulation.record import (
                record_episode,  # rerun loads only when a recording is asked
            )

            try:
                record_episode(log, record)
            except StorageError:  # the episode's own error is the one to report
                pass
        return log

    def finish(
        self,
        *,
        counterfactual: bool = True,
        record: str | os.PathLike[str] | None = None,
        counterfactual_cache: CounterfactualCache | None = None,
    ) -> EpisodeResult:
        """Measure the ended episode (``counterfactual``: also run the crowd without the robot, for
        the disturbance metrics; ``counterfactual_cache``: take it from there, and leave it there,
        for the other episodes of this scenario and seed) and record it when asked."""
        if not self.ended:
            raise RuntimeError("Episode.finish: the episode has not ended")
        t0 = time.perf_counter()
        without = None
        if counterfactual and self.crowd.reacts and counterfactual_cache is not None:
            key = counterfactual_key(self.scenario, self.seed, self._data_dir, self._scene)
            without = counterfactual_cache.ticks(key, self.base_crowd, self.crowd.tick, keep=self._scene)
        elif counterfactual and self.crowd.reacts:
            for _ in range(self.crowd.tick):
                self.base_crowd.step(None)
            without = self.base_crowd.ticks()
        self.timings["counterfactual"] = time.perf_counter() - t0
        log = self.log(without_robot=without)
        t0 = time.perf_counter()
        metrics = episode_metrics(log)
        self.timings["metrics"] = time.perf_counter() - t0
        recording_error = None
        if record is not None:  # after the metrics: a recording that cannot be written loses only itself
            from simcrowd.simulation.record import record_episode

            t0 = time.perf_counter()
            try:
                record_episode(log, record, metrics)
            except StorageError as e:
                recording_error = str(e)
            self.timings["recording"] = time.perf_counter() - t0
        return EpisodeResult(
            self.scenario.name, log.planner, log.predictor, self.seed, metrics, log, dict(self.timings),
            predictor_calls=self.predictor_calls, recording_error=recording_error,
        )  # fmt: skip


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
    counterfactual_cache: CounterfactualCache | None = None,
) -> EpisodeResult:
    """Run one episode headless and measure it; ``record`` also writes a rerun file (its folder made
    if missing; kept, with whatever was logged, when the episode fails midway). ``n_samples``:
    forecast samples (default: the planner's ``n_samples``, part of the Planner protocol). ``counterfactual``:
    also run a simulated crowd without the robot, for the disturbance metrics. ``progress``: a bar
    over simulated time. ``forecast_clock``: "control" or "ticks" (see :class:`Episode`).
    ``counterfactual_cache``: reuse the counterfactual of an earlier episode of the same scenario
    and seed (the same numbers; a batch passes one per process)."""
    t_start = time.perf_counter()
    check_scenario_arg(scenario, "run_episode")  # the arguments' types first, each in one line
    check_planner_arg(planner, "run_episode")
    check_predictor_arg(predictor, "run_episode", optional=not planner.uses_forecast)
    seed = check_seed(seed, "run_episode")
    if n_samples is not None:
        check_sample_count(n_samples)
    if record is not None and not isinstance(record, str | os.PathLike):
        raise ConfigError(f"run_episode: record: expected a .rrd path, found {kind_of(record)}")
    if record is not None:  # its folder made, as the command line does; refused now if unwritable
        check_output_path(record, "recording", suffixes=(".rrd",))
    samples = int(planner.n_samples) if n_samples is None else n_samples
    ep = Episode(
        scenario, predictor, seed=seed, data_dir=data_dir, n_samples=samples, planner_name=planner.name,
        forecast_clock=forecast_clock,
    )  # fmt: skip
    planner.reset(goal=ep.goal, rng=ep.plan_rng)
    bar = tqdm(
        total=round(scenario.time_limit_s, 1),
        unit="sim s",
        disable=not progress,
        leave=True,  # the bar stays: at 100 %, over the time the episode lasted
        bar_format="{l_bar}{bar}| {n:.1f}/{total:.1f} sim s [{elapsed}<{remaining}]",
    )
    try:
        while (obs := ep.next_observation()) is not None:
            forecast = ep.forecast(obs) if planner.uses_forecast else None
            t0 = time.perf_counter()
            plan = planner.plan(obs, forecast)
            ep.timings["planning"] += time.perf_counter() - t0
            if not isinstance(plan, PlanResult):  # a plugin's bug, named as such
                raise ConfigError(
                    f"run_episode: planner {planner.name!r}: plan() returned {kind_of(plan)}, expected a "
                    "PlanResult (a failed solve too: PlanResult(PlanStatus.FALLBACK_BRAKE, command))"
                )
            ep.apply(plan, forecast)
            bar.update(round(obs.time_s, 1) - bar.n)
    except BaseException as e:  # Ctrl-C included: what was logged is still recorded
        bar.close()
        ep.fail(e, record)
        raise
    t = round(ep.time_s, 1)
    if t < (bar.total or 0):  # an early end: the bar's whole is the time simulated, 100 %
        bar.total = t
    bar.update(t - bar.n)
    bar.close()
    result = ep.finish(
        counterfactual=counterfactual, record=record, counterfactual_cache=counterfactual_cache
    )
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
    *,
    planner: str,
    predictor: str,
    seed: int,
    without_robot: np.ndarray | None,
    sensing: SensingLog | None = None,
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
        ped_ticks_without_robot=without_robot,
        handed_over_at_s=crowd.handed_over_at,
        control_time_s=np.asarray(control_t),
        plans=plans,
        forecasts=forecasts,
        end_reason=end_reason,
        bounds=bounds,
        crowd_reacts=crowd.reacts,
        obstacles=scenario.obstacle_map,
        sensing=sensing,
        planner=planner,
        predictor=predictor,
        seed=seed,
    )
