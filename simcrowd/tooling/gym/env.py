"""The Gymnasium environment: a simcrowd episode, one control step per ``step``.

The episode, physics, crowd, metrics and recording are those of :func:`simcrowd.run_episode`: both
drive the same :class:`simcrowd.simulation.episode.Episode`, so a policy that answers as a planner would gets
the very episode ``run_episode`` gives that planner (:class:`PlannerPolicy`; tested).

**Action** ``Box((2,), float32)``: ``(v, w)``, forward speed (m/s) and turn rate (rad/s), each
within the robot's limits (``max_speed_m_s``, ``max_turn_rate_rad_s``). As in ``run_episode`` the
command is then scaled down along its curvature so neither wheel passes its speed limit, and the
wheels ramp toward it within their acceleration limit. ``step`` also takes a
:class:`~simcrowd.core.types.PlanResult` (what a simcrowd planner returns), which is logged whole (path,
status, solve time) so a planner's health metrics are measured too.

**Observation** ``Dict``, float32, everything in the robot's frame (x ahead, y to the left) unless
said otherwise, for the ``k`` pedestrians nearest the robot within its sensing radius (nearest
first; empty slots zero and masked):

- ``robot (6,)``: x, y (m, world frame), cos and sin of the heading, measured v (m/s), w (rad/s);
  positions are clipped to ±``POS_LIMIT_M`` (1 km), speeds to twice the robot's limits;
- ``goal (3,)``: the goal's x, y (m) and its distance (m);
- ``peds (k, 8, 2)``: each pedestrian's last 8 positions at 0.4 s, the present last (m);
- ``peds_mask (k, 8)`` (MultiBinary): 1 where that position was observed;
- with ``predictor=``: ``forecast (k, 12, 2)``, the predictor's mean positions over the next
  12 steps of 0.4 s (m), and ``forecast_cov (k, 12, 3)``, their covariance (var_x, cov_xy,
  var_y in m²); slots follow ``peds``;
- with ``scan=True`` (a scenario whose ``[robot.sensor]`` is a lidar): ``scan (B,)``, the lidar's
  ranges (m) over its beams, in the order of its angles (``Observation.scan.angles_rad``, from the
  heading counter-clockwise); a beam that hits nothing reads the lidar's range.

With a ``fov`` or ``lidar`` sensor, ``peds`` holds the people the robot's tracker holds, not
everyone within the radius (:mod:`simcrowd.simulation.sensing`).

``gymnasium.wrappers.FlattenObservation`` makes it one flat Box.

**Reward**: CrowdNav's by default (Chen et al., 2019; :class:`CrowdNavReward`): +1 on reaching the
goal, -0.25 on a collision, ``(d_min - 0.2) * 0.5 * dt`` while the closest surface distance
``d_min`` over the step is below 0.2 m, 0 otherwise; ``reward=`` takes another CrowdNavReward or any
callable of a :class:`StepOutcome`.

**Ends**: ``terminated`` on reaching the goal, or on a collision (any physics sample with surface
distance below 0) when ``terminate_on_collision`` (default, as CrowdNav); ``truncated`` at the
scenario's time limit. The last step's ``info`` holds ``metrics`` (``episode_metrics``, the same
dict ``run_episode`` returns) and ``end_reason`` ("goal", "collision", "timeout"); every step's
``info`` has ``time_s``, ``min_distance_m`` and ``collision``.

**Seeds**: ``reset(seed=s)`` runs episode seed ``s``, the episode ``simcrowd run --seed s`` runs;
``reset()`` draws the next episode seed from the environment's generator.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, SupportsFloat

import gymnasium
import numpy as np
from gymnasium import spaces

from simcrowd.core.errors import ConfigError
from simcrowd.core.interfaces import Planner, Predictor
from simcrowd.core.types import Forecast, Observation, PlanResult, PlanStatus
from simcrowd.prediction.data import OBS_LEN, PRED_LEN
from simcrowd.simulation.checks import check_forecast_clock, check_sample_count
from simcrowd.simulation.episode import Episode, EpisodeResult
from simcrowd.simulation.factories import episode_planner, episode_predictor
from simcrowd.simulation.prepare import load_episode_scene
from simcrowd.simulation.robots.diff_drive import DiffDriveParams, make_robot
from simcrowd.simulation.scenario import Scenario, load_scenario

DEFAULT_K = 10
POS_LIMIT_M = 1000.0  # observed positions are clipped to this (a finite Box: learners normalise by it)
COV_LIMIT_M2 = 1e4


@dataclass(frozen=True)
class StepOutcome:
    """What one step did, for a reward: ``min_distance_m`` the closest surface distance to anyone
    over the step's physics samples (inf with nobody there), ``progress_m`` how much closer to the
    goal the robot got, ``dt_s`` the step's length."""

    reached_goal: bool
    collision: bool
    timeout: bool
    min_distance_m: float
    progress_m: float
    dt_s: float


@dataclass(frozen=True)
class CrowdNavReward:
    """CrowdNav's reward (Chen et al., ICRA 2019; their defaults), plus an optional potential term
    ``progress`` per metre gained toward the goal (CrowdNav++ style; 0 leaves CrowdNav's)."""

    success: float = 1.0
    collision: float = -0.25
    discomfort_dist_m: float = 0.2
    discomfort_factor: float = 0.5
    progress: float = 0.0

    def __call__(self, o: StepOutcome) -> float:
        r = self.progress * o.progress_m
        if o.collision:
            return r + self.collision
        if o.reached_goal:
            return r + self.success
        if o.min_distance_m < self.discomfort_dist_m:
            r += (o.min_distance_m - self.discomfort_dist_m) * self.discomfort_factor * o.dt_s
        return r


def action_space(robot: DiffDriveParams) -> spaces.Box:
    """``(v, w)`` within the robot's limits."""
    hi = np.array([robot.max_speed_m_s, robot.max_turn_rate_rad_s], dtype=np.float32)
    return spaces.Box(-hi, hi, dtype=np.float32)


def observation_space(
    robot: DiffDriveParams, k: int, *, forecast: bool, scan_beams: int = 0, scan_range_m: float = 0.0
) -> spaces.Dict:
    """The observation space (module docstring) for ``k`` pedestrian slots, with the forecast keys
    when ``forecast`` and the lidar's ``scan_beams`` ranges up to ``scan_range_m`` when given."""
    lim, twist = POS_LIMIT_M, 2.0 * action_space(robot).high  # measured speeds may overshoot a command
    robot_hi = np.array([lim, lim, 1.0, 1.0, *twist], dtype=np.float32)
    goal_lo, goal_hi = np.array([-lim, -lim, 0.0], np.float32), np.array([lim, lim, 2 * lim], np.float32)
    cov_hi = np.broadcast_to(np.array([COV_LIMIT_M2] * 3, np.float32), (k, PRED_LEN, 3))
    cov_lo = cov_hi * np.array([0.0, -1.0, 0.0], np.float32)
    obs: dict[str, spaces.Space[Any]] = {
        "robot": spaces.Box(-robot_hi, robot_hi, dtype=np.float32),
        "goal": spaces.Box(goal_lo, goal_hi, dtype=np.float32),
        "peds": spaces.Box(-lim, lim, (k, OBS_LEN, 2), np.float32),
        "peds_mask": spaces.MultiBinary([k, OBS_LEN]),
    }
    if forecast:
        obs["forecast"] = spaces.Box(-lim, lim, (k, PRED_LEN, 2), np.float32)
        obs["forecast_cov"] = spaces.Box(cov_lo, cov_hi.copy(), dtype=np.float32)
    if scan_beams:
        obs["scan"] = spaces.Box(0.0, scan_range_m, (scan_beams,), np.float32)
    return spaces.Dict(obs)


def _clip(out: dict[str, np.ndarray], space: spaces.Dict) -> dict[str, np.ndarray]:
    for key, sub in space.spaces.items():
        if isinstance(sub, spaces.Box):
            np.clip(out[key], sub.low, sub.high, out=out[key])
    return out


def encode_observation(
    ob: Observation, fc: Forecast | None, space: spaces.Dict, k: int
) -> dict[str, np.ndarray]:
    """What :class:`SimcrowdEnv` observes of ``ob`` (and of its forecast ``fc`` where ``space`` has
    the forecast keys): the one encoding, shared with :class:`PolicyPlanner`, so a policy trained in
    the environment sees the same numbers when it runs as a planner."""
    rot, origin = _frame(ob.pose)
    goal = rot @ (ob.goal - origin)
    out: dict[str, np.ndarray] = {
        "robot": np.array(
            [ob.pose[0], ob.pose[1], np.cos(ob.pose[2]), np.sin(ob.pose[2]), *ob.twist], dtype=np.float32
        ),
        "goal": np.array([goal[0], goal[1], np.linalg.norm(goal)], dtype=np.float32),
        "peds": np.zeros((k, OBS_LEN, 2), np.float32),
        "peds_mask": np.zeros((k, OBS_LEN), np.int8),
    }
    hist = ob.history
    if hist.n_peds:
        order = np.argsort(np.linalg.norm(hist.positions[:, -1] - origin, axis=1), kind="stable")[:k]
        m = len(order)
        mask = hist.mask[order]
        local = (hist.positions[order] - origin) @ rot.T
        out["peds"][:m] = np.where(mask[..., None], local, 0.0)
        out["peds_mask"][:m] = mask
    if "forecast" in space.spaces:
        out["forecast"] = np.zeros((k, PRED_LEN, 2), np.float32)
        out["forecast_cov"] = np.zeros((k, PRED_LEN, 3), np.float32)
        if fc is not None and hist.n_peds:
            h = min(PRED_LEN, fc.horizon)
            out["forecast"][:m, :h] = (fc.mean[order, :h] - origin) @ rot.T
            cov = rot @ fc.cov[order, :h] @ rot.T  # R Σ Rᵀ per pedestrian and step
            out["forecast_cov"][:m, :h] = np.stack([cov[..., 0, 0], cov[..., 0, 1], cov[..., 1, 1]], -1)
    if "scan" in space.spaces:
        out["scan"] = _scan(ob, space)
    return _clip(out, space)


def _scan(ob: Observation | None, space: spaces.Dict) -> np.ndarray:
    """The scan's ranges, or every beam at the lidar's range where there is none (the episode is over)."""
    box = space.spaces["scan"]
    assert isinstance(box, spaces.Box)
    if ob is None or ob.scan is None:
        return np.array(box.high, dtype=np.float32)
    return np.asarray(ob.scan.ranges_m, dtype=np.float32)


def _frame(pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The rotation world -> robot ``(2, 2)`` and the origin."""
    c, s = np.cos(pose[2]), np.sin(pose[2])
    return np.array([[c, s], [-s, c]]), pose[:2]


class SimcrowdEnv(gymnasium.Env[dict[str, np.ndarray], np.ndarray]):
    """A simcrowd scenario as a Gymnasium environment (see the module docstring for the spaces).

    ``scenario``: a shipped name, a ``.toml`` path or a Scenario. ``predictor``: None, a predictor
    name (``social-pec``, ``cv``, ..., ``oracle``) or a Predictor, adds its forecasts to the
    observation (``n_samples`` samples each). ``k``: pedestrian slots. ``time_limit_s``: replaces the
    scenario's. ``record``: a folder; each finished episode is written there as a rerun recording
    (``<scenario>_s<seed>.rrd``, with the frames for ``simcrowd render``). ``counterfactual``: run the
    crowd without the robot at the end, for the disturbance metrics (as run_episode does).
    ``forecast_clock``: "control" (a forecast at every step) or "ticks" (one per 0.4 s crowd tick,
    shifted in between), as in run_episode. ``scan``: add the lidar's ranges to the observation
    (the scenario's ``[robot.sensor]`` must be a lidar).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}  # noqa: RUF012 (as gymnasium.Env declares it)

    def __init__(
        self,
        scenario: str | os.PathLike[str] | Scenario | None = None,
        *,
        predictor: str | Predictor | None = None,
        n_samples: int = 0,
        k: int = DEFAULT_K,
        reward: Callable[[StepOutcome], float] | None = None,
        terminate_on_collision: bool = True,
        time_limit_s: float | None = None,
        data_dir: str | os.PathLike[str] | None = None,
        record: str | os.PathLike[str] | None = None,
        counterfactual: bool = True,
        forecast_clock: str = "control",
        render_mode: str | None = None,
        render_size_px: int = 480,
        policy_name: str = "policy",
        scan: bool = False,
    ) -> None:
        if scenario is None:
            raise ConfigError(
                "simcrowd/Scenario-v0: give scenario= (a shipped name, a .toml file or a Scenario)"
            )
        _check_args(
            scenario=scenario, predictor=predictor, reward=reward, time_limit_s=time_limit_s, k=k,
            terminate_on_collision=terminate_on_collision, counterfactual=counterfactual,
            render_size_px=render_size_px, policy_name=policy_name, record=record, scan=scan,
        )  # fmt: skip
        k, render_size_px = int(k), int(render_size_px)
        sc = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
        if time_limit_s is not None:
            if not time_limit_s > 0:
                raise ConfigError(
                    f"time_limit_s: expected a positive number of seconds, found {time_limit_s}"
                )
            sc = dataclasses.replace(sc, time_limit_s=float(time_limit_s))
        check_forecast_clock(forecast_clock)
        check_sample_count(n_samples)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ConfigError(f"render_mode: expected None or 'rgb_array', found {render_mode!r}")
        if record is not None and not Path(record).is_dir():
            raise ConfigError(f"{record}: the folder to record into does not exist")
        self.scenario = sc
        self.scene = load_episode_scene(sc, data_dir)  # once: every reset replays the same recording
        self.predictor = episode_predictor(predictor, sc) if isinstance(predictor, str) else predictor
        self.n_samples, self.k = n_samples, k
        self.reward_fn = reward if reward is not None else CrowdNavReward()
        self.terminate_on_collision = terminate_on_collision
        self.data_dir, self.record, self.counterfactual = data_dir, record, counterfactual
        self.forecast_clock = forecast_clock
        self.render_mode, self.render_size_px, self.policy_name = render_mode, render_size_px, policy_name
        self.robot = make_robot(sc.robot.model)
        self.box = action_space(self.robot)
        self.action_space = self.box
        sensor = sc.robot.sensor
        if scan and sensor.kind != "lidar":
            raise ConfigError(
                f"{sc.name}: scan=True needs a lidar: the scenario's [robot.sensor] kind is {sensor.kind!r} "
                "(set kind = 'lidar')"
            )
        self.obs_space = observation_space(
            self.robot, k, forecast=self.predictor is not None,
            scan_beams=sensor.beams if scan else 0, scan_range_m=sensor.range_m,
        )  # fmt: skip
        self.observation_space = self.obs_space  # type: ignore[assignment]  # gymnasium types it loosely
        self.episode: Episode | None = None
        self.result: EpisodeResult | None = None
        self.raw_observation: Observation | None = None  # what a simcrowd planner would be handed
        self.forecast: Forecast | None = None  # the predictor's forecast of raw_observation
        self._renderer: Any = None

    # -- the API -------------------------------------------------------------------------------

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        super().reset(seed=seed)
        episode_seed = seed if seed is not None else int(self.np_random.integers(0, 2**31 - 1))
        self.episode = Episode(
            self.scenario, self.predictor, seed=episode_seed, data_dir=self.data_dir,
            n_samples=self.n_samples, planner_name=self.policy_name, scene=self.scene,
            forecast_clock=self.forecast_clock,
        )  # fmt: skip
        self.result, self._renderer = None, None
        if not self._observe():  # a robot that starts at its goal: refused by the scenario check
            raise ConfigError(f"{self.scenario.name}: the episode ended before its first step")
        return self._obs(), {"time_s": 0.0, "seed": episode_seed}

    def step(
        self, action: np.ndarray | PlanResult
    ) -> tuple[dict[str, np.ndarray], SupportsFloat, bool, bool, dict[str, Any]]:
        ep = self.episode
        if ep is None or self.raw_observation is None:
            raise gymnasium.error.ResetNeeded("step() before reset(), or after the episode ended")
        if isinstance(action, PlanResult):
            plan = action
        else:
            a = np.asarray(action, dtype=np.float64).reshape(-1)
            if a.shape != (2,) or not np.isfinite(a).all():
                raise ConfigError(f"action: expected two finite numbers (v, w), found {action!r}")
            plan = PlanResult(PlanStatus.SOLVED, np.clip(a, self.box.low, self.box.high))
        i0, t0 = len(ep.poses), ep.time_s
        before = float(np.linalg.norm(ep.pose[:2] - ep.goal))
        ep.apply(plan, self.forecast)
        going = self._observe()
        pose = np.concatenate(ep.poses[i0:])
        peds = np.concatenate(ep.peds[i0:])
        with np.errstate(invalid="ignore"):
            gap = np.linalg.norm(peds - pose[:, None, :2], axis=-1) - ep.robot.radius_m - ep.crowd.radius_m
        d_min = float(np.nanmin(gap)) if np.isfinite(gap).any() else float("inf")
        collision = d_min < 0
        if collision and self.terminate_on_collision:
            if going:
                ep.stop("collision")
                self.raw_observation, going = None, False
            else:  # the same step reached the time limit or the goal: a collision, as in CrowdNav
                ep.end_reason = "collision"
        outcome = StepOutcome(
            reached_goal=ep.end_reason == "goal" and not going,
            collision=collision,
            timeout=ep.end_reason == "timeout" and not going,
            min_distance_m=d_min,
            progress_m=before - float(np.linalg.norm(ep.pose[:2] - ep.goal)),
            dt_s=ep.time_s - t0,
        )
        info: dict[str, Any] = {"time_s": ep.time_s, "min_distance_m": d_min, "collision": collision}
        obs = self._obs() if going else self._last_obs(pose[-1])
        if not going:
            record = None
            if self.record is not None:
                record = Path(self.record) / f"{self.scenario.name}_s{ep.seed}.rrd"
            self.result = ep.finish(counterfactual=self.counterfactual, record=record)
            info["metrics"] = dict(self.result.metrics)
            info["end_reason"] = ep.end_reason
        terminated = not going and ep.end_reason in ("goal", "collision")
        truncated = not going and ep.end_reason == "timeout"
        return obs, float(self.reward_fn(outcome)), terminated, truncated, info

    def render(self) -> np.ndarray | None:
        if self.render_mode is None:
            gymnasium.logger.warn("render() without a render_mode: make the env with render_mode='rgb_array'")
            return None
        if self.episode is None:
            raise gymnasium.error.ResetNeeded("render() before reset()")
        from simcrowd.viz.video import Renderer, episode_frames

        frames = episode_frames(self.episode.log(), fps=self.scenario.control_rate_hz)
        if self._renderer is None:
            self._renderer = Renderer(frames, size_px=self.render_size_px)
        self._renderer.frames = frames
        return np.asarray(self._renderer.draw(frames.n_frames - 1))

    def close(self) -> None:
        self._renderer = None

    # -- observations --------------------------------------------------------------------------

    def _observe(self) -> bool:
        """Run to the next control step: its observation and forecast; False once the episode ended."""
        assert self.episode is not None
        self.raw_observation = self.episode.next_observation()
        self.forecast = None
        if self.raw_observation is None:
            return False
        if self.predictor is not None:
            self.forecast = self.episode.forecast(self.raw_observation)
        return True

    def _frame(self, pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return _frame(pose)

    def _obs(self) -> dict[str, np.ndarray]:
        assert self.raw_observation is not None
        return encode_observation(self.raw_observation, self.forecast, self.obs_space, self.k)

    def _clip(self, out: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        return _clip(out, self.obs_space)

    def _last_obs(self, pose: np.ndarray) -> dict[str, np.ndarray]:
        """The final observation: the robot where it ended, pedestrian slots empty (the episode is
        over; Gymnasium's vector envs discard it on their reset)."""
        assert self.episode is not None
        rot, origin = self._frame(pose)
        goal = rot @ (self.episode.goal - origin)
        twist = self.episode.twist
        out: dict[str, np.ndarray] = {
            "robot": np.array([pose[0], pose[1], np.cos(pose[2]), np.sin(pose[2]), *twist], dtype=np.float32),
            "goal": np.array([goal[0], goal[1], np.linalg.norm(goal)], dtype=np.float32),
            "peds": np.zeros((self.k, OBS_LEN, 2), np.float32),
            "peds_mask": np.zeros((self.k, OBS_LEN), np.int8),
        }
        if self.predictor is not None:
            out["forecast"] = np.zeros((self.k, PRED_LEN, 2), np.float32)
            out["forecast_cov"] = np.zeros((self.k, PRED_LEN, 3), np.float32)
        if "scan" in self.obs_space.spaces:
            out["scan"] = _scan(None, self.obs_space)
        return self._clip(out)


class PlannerPolicy:
    """Any simcrowd planner as a policy for :class:`SimcrowdEnv`: it answers each step with the
    planner's PlanResult, so the episode is the one ``run_episode`` gives the planner (when the env's
    predictor and samples are the run's) and the MPC is scored exactly as a learned policy is.

    ``planner``: a registered name (with ``options``) or a Planner. Call ``reset()`` after each
    ``env.reset()`` (it seeds the planner from the episode, as run_episode does), then
    ``env.step(policy())``.
    """

    def __init__(self, env: gymnasium.Env[Any, Any], planner: str | Planner, **options: object) -> None:
        inner = env.unwrapped
        if not isinstance(inner, SimcrowdEnv):
            raise ConfigError(f"PlannerPolicy: expected a simcrowd environment, found {type(inner).__name__}")
        self.env = inner
        self.planner = (
            episode_planner(planner, inner.scenario, **options) if isinstance(planner, str) else planner
        )
        if self.planner.uses_forecast and inner.predictor is None:
            raise ConfigError(
                f"PlannerPolicy: planner {self.planner.name!r} uses forecasts; make the env with predictor="
            )

    def reset(self) -> None:
        ep = self.env.episode
        if ep is None:
            raise gymnasium.error.ResetNeeded("PlannerPolicy.reset() before env.reset()")
        self.planner.reset(goal=ep.goal, rng=ep.plan_rng)

    def __call__(self, obs: object = None) -> PlanResult:
        if self.env.raw_observation is None:
            raise gymnasium.error.ResetNeeded("PlannerPolicy: the episode has ended; reset the env")
        fc = self.env.forecast if self.planner.uses_forecast else None
        return self.planner.plan(self.env.raw_observation, fc)


def _check_args(**args: object) -> None:
    """The environment's arguments, each refused in one line naming it and what it takes (a
    reward given by name, a count as text), before anything is loaded."""

    def refuse(key: str, expected: str) -> ConfigError:
        value = args[key]
        return ConfigError(
            f"simcrowd env: {key}: expected {expected}, found {type(value).__name__} {value!r}"
        )

    def whole(v: object) -> bool:
        return isinstance(v, numbers.Integral) and not isinstance(v, bool | np.bool_)

    if not isinstance(args["scenario"], str | os.PathLike | Scenario):
        raise refuse("scenario", "a shipped scenario's name, a .toml path or a Scenario")
    predictor = args["predictor"]
    if (
        predictor is not None
        and not isinstance(predictor, str)
        and not callable(getattr(predictor, "forecast", None))
    ):
        raise refuse("predictor", "None, a predictor's name or a predictor object (forecast())")
    if args["reward"] is not None and not callable(args["reward"]):
        raise refuse("reward", "None (CrowdNav's reward) or a function of the step's StepOutcome")
    t = args["time_limit_s"]
    if t is not None and (isinstance(t, bool) or not isinstance(t, numbers.Real) or not math.isfinite(t)):
        raise refuse("time_limit_s", "None or a positive number of seconds")
    if not (whole(args["k"]) and args["k"] >= 1):  # type: ignore[operator]  # whole() checked it
        raise refuse("k", "a positive number of pedestrian slots")
    for key in ("terminate_on_collision", "counterfactual", "scan"):
        if not isinstance(args[key], bool | np.bool_):
            raise refuse(key, "True or False")
    if not (whole(args["render_size_px"]) and 16 <= args["render_size_px"] <= 4096):  # type: ignore[operator]
        raise refuse("render_size_px", "a whole number of pixels from 16 to 4096")
    if not isinstance(args["policy_name"], str):
        raise refuse("policy_name", "a name (str)")
    if args["record"] is not None and not isinstance(args["record"], str | os.PathLike):
        raise refuse("record", "None or a folder to record into")
