"""The simulated crowd against the recordings it imitates.

Each held-out ETH/UCY test scene is simulated whole, at real walking speed (``at_real_speed``):
every recorded pedestrian is replayed for its first 8 ticks, then simulated by a crowd model (the
reactive one heading for its own recorded position 2 s on), with the leave-one-out Social-PEC
weights that never saw the scene.
Whenever the recording has someone standing (under 0.2 m/s for at least 2 s), the simulated one
stands too. The result is measured as the recording is, on the data's 0.4 s ticks:

- ``pairs_within_0.6m``: of the pairs ever present together, the share ever closer than 0.6 m
  centre to centre;
- ``encounters_reaching_0.6m``: of the pairs that come within 2 m, the share that reach 0.6 m;
- ``standing_contact``: of the walkers passing within 2 m of someone standing, the share reaching
  0.6 m;
- ``speed_w1_m_s``: Wasserstein-1 distance of the simulated pedestrians' speeds to their recorded
  speeds;
- ``ade_m``, ``fde_m``: displacement from the recording over the first 4.8 s after take-over;
- ``exit_time_ratio``: median time to the exit against the recorded time;
- ``speed_p10_m_s``, ``speed_p50_m_s``, ``speed_p90_m_s``: percentiles of the step speeds of the
  simulated pedestrians (recorded: of the same people on the same ticks);
- ``head_on_below_0.6m``, ``head_on_median_m``: of the head-on encounters that start on a collision
  course (:func:`head_on_closest`), the share whose closest centre distance is below 0.6 m, and its
  median;
- ``standing_share``: of the pedestrian ticks, the share within a stretch of standing;
- ``turn_p90_deg``, ``speed_change_p90_m_s``: the 90th percentiles of the change of heading and of
  speed from one tick to the next, over consecutive steps both walked at 0.5 m/s or more (below it
  a heading is mostly tracker noise); the median is no measure here, since the annotators of Zara
  and Univ interpolated straight lines between key frames.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from tqdm import tqdm

from simcrowd.core.errors import ConfigError, UnknownNameError
from simcrowd.prediction.data import (
    ALL_SCENES,
    DT_S,
    FOLD_SCENES,
    PRED_LEN,
    Scene,
    at_real_speed,
    held_out_fold,
    load_scene,
    resolve_data_dir,
)
from simcrowd.prediction.predictors.registry import SocialPEC
from simcrowd.simulation.crowd.build import build_crowd
from simcrowd.simulation.crowd.people import QUANTILES
from simcrowd.simulation.crowd.replay import recorded_crowd, standing, walking_speed
from simcrowd.simulation.crowd.state import GOAL_REACHED_M, NEVER, PRE, WALKING_M_S, Crowd, CrowdModel
from simcrowd.simulation.encounters import CONTACT_M, ENCOUNTER_M, NEAR_M, crossings, head_on_closest, herded
from simcrowd.simulation.scenario import CROWD_MODELS, Scenario, load_scenario

TEST_SCENES = tuple(s for scenes in FOLD_SCENES.values() for s in scenes)
METRICS = (
    "pairs_within_0.6m",
    "encounters_reaching_0.6m",
    "standing_contact",
    "speed_w1_m_s",
    "ade_m",
    "fde_m",
    "exit_time_ratio",
    "speed_p10_m_s",
    "speed_p50_m_s",
    "speed_p90_m_s",
    "head_on_below_0.6m",
    "head_on_median_m",
    "standing_share",
    "turn_p90_deg",
    "speed_change_p90_m_s",
)
TURN_MIN_SPEED_M_S = 0.5
# Which way is better for each metric: toward the recorded value, or lower.
TOWARD_RECORDED = ("pairs_within_0.6m", "encounters_reaching_0.6m")


def validation_fold(scene: str) -> str:
    """The fold whose test set ``scene`` is: its weights never saw it. Refuses a training-only or
    unknown scene, which no weights are held out from (``factories.weights_fold`` runs those on 'all')."""
    fold = held_out_fold(scene)
    if fold is not None:
        return fold
    if scene in ALL_SCENES:
        raise ConfigError(
            f"scene {scene!r} cannot be validated: every fold trains on it, so no weights are held out "
            f"from it (test scenes: {', '.join(TEST_SCENES)})"
        )
    raise UnknownNameError("test scene", scene, TEST_SCENES)


@dataclass
class SceneRun:
    """One scene, recorded and simulated on the same ticks: ``recorded, simulated (T, P, 2)`` (NaN
    absent), ``driven (T, P)`` the ticks at which a pedestrian is simulated, ``take_over (P,)``
    the tick at which its simulation starts (NEVER: replayed), ``stand (T, P)`` standing in the
    recording."""

    scene: str
    recorded: np.ndarray
    simulated: np.ndarray
    driven: np.ndarray
    take_over: np.ndarray
    stand: np.ndarray


def scene_crowd(scene: Scene, model: CrowdModel, net: Any) -> tuple[Crowd, np.ndarray]:
    """The whole of ``scene`` as a crowd at tick 0 (first recorded frame) and ``stand (T, P)``."""
    n_ticks = len(scene.frames) + PRED_LEN + 1  # room for pedestrians who leave late
    ids, pos, visible, goal, end = recorded_crowd(scene, start_s=0.0, n_ticks=n_ticks)
    recorded = np.where(visible[..., None], pos, np.nan)
    stand = standing(recorded)
    model_from = visible.argmax(axis=0).astype(
        np.int64
    )  # replay 8 ticks (to row = tick + PRE), then simulate
    pts = pos[visible]
    crowd = Crowd(
        ids,
        pos,
        visible,
        visible.copy(),
        goal,
        model_from,
        end,
        np.array([pts.min(0) - 1.0, pts.max(0) + 1.0]),
        0.3,
        net if model.uses_net else None,
        0.0,  # the mean: the deterministic crowd the shipped scenarios use
        model=model,
        pref_speed=walking_speed(pos, visible),
        stands=stand,
        recorded=recorded,
    )
    return crowd.reset(np.random.default_rng(0)), stand[PRE:]


def simulate_scene(scene: Scene, model: CrowdModel, net: Any) -> SceneRun:
    crowd, stand = scene_crowd(scene, model, net)
    recorded = np.where(crowd.visible[PRE:, :, None], crowd.pos[PRE:], np.nan)
    for _ in range(crowd.n_ticks - 1):
        crowd.step(None)
    sim = crowd.ticks()
    t = np.arange(len(sim))[:, None]
    driven = (t > crowd.model_from[None]) & np.isfinite(sim[..., 0])
    return SceneRun(scene.name, recorded[: len(sim)], sim, driven, crowd.model_from, stand[: len(sim)])


def _pair_minima(pos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``min_d (P, P)`` each pair's closest centre distance while both are present (inf never) and
    ``together (P, P)``, over ``pos (T, P, 2)``."""
    p = pos.shape[1]
    min_d = np.full((p, p), np.inf)
    for frame in pos:  # one tick at a time: the (T, P, P) array would not fit for Univ
        here = np.flatnonzero(np.isfinite(frame[:, 0]))
        if len(here) < 2:
            continue
        q = frame[here]
        d = np.linalg.norm(q[:, None] - q[None], axis=-1)
        sub = min_d[np.ix_(here, here)]
        min_d[np.ix_(here, here)] = np.minimum(sub, d)
    np.fill_diagonal(min_d, np.inf)
    together = np.isfinite(min_d)
    return min_d, together


def _standing_contact(pos: np.ndarray, stand: np.ndarray) -> tuple[int, int]:
    """(walkers passing within 2 m of someone standing, those reaching 0.6 m) over ``pos (T, P, 2)``."""
    speed = np.full(stand.shape, np.nan)
    speed[1:] = np.linalg.norm(np.diff(pos, axis=0), axis=-1) / DT_S
    p = pos.shape[1]
    min_d = np.full((p, p), np.inf)  # standing person x walker
    for t in np.flatnonzero(stand.any(1)):
        s = np.flatnonzero(stand[t] & np.isfinite(pos[t, :, 0]))
        w = np.flatnonzero(~stand[t] & (speed[t] >= WALKING_M_S))
        if len(s) == 0 or len(w) == 0:
            continue
        d = np.linalg.norm(pos[t][s][:, None] - pos[t][w][None], axis=-1)
        min_d[np.ix_(s, w)] = np.minimum(min_d[np.ix_(s, w)], d)
    np.fill_diagonal(min_d, np.inf)
    return int((min_d < ENCOUNTER_M).sum()), int((min_d < CONTACT_M).sum())


def _turns(pos: np.ndarray, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The heading changes (degrees) and speed changes (m/s) between consecutive steps of ``pos (T,
    P, 2)`` both walked at TURN_MIN_SPEED_M_S or more, over steps whose ends ``mask (T, P)`` allows."""
    v = np.diff(pos, axis=0) / DT_S
    speed = np.linalg.norm(v, axis=-1)
    heading = np.arctan2(v[..., 1], v[..., 0])
    turn = np.abs((np.diff(heading, axis=0) + np.pi) % (2 * np.pi) - np.pi)
    ok = mask[2:] & mask[1:-1] & mask[:-2] & (speed[1:] >= TURN_MIN_SPEED_M_S)
    ok &= speed[:-1] >= TURN_MIN_SPEED_M_S
    return np.degrees(turn[ok]), np.abs(np.diff(speed, axis=0))[ok]


def _speeds(pos: np.ndarray, mask: np.ndarray) -> np.ndarray:
    v = np.linalg.norm(np.diff(pos, axis=0), axis=-1) / DT_S
    ok = mask[1:] & mask[:-1] & np.isfinite(v)
    return v[ok]


def wasserstein1(a: np.ndarray, b: np.ndarray) -> float:
    """W1 between two samples of a scalar: the mean gap between their quantile functions."""
    if len(a) == 0 or len(b) == 0:
        return float("nan")
    q = (np.arange(1000) + 0.5) / 1000
    return float(np.abs(np.quantile(a, q) - np.quantile(b, q)).mean())


def _share(a: int, b: int) -> float:
    return a / b if b else float("nan")


@dataclass
class CrowdStats:
    """A crowd's own statistics pooled over runs, recorded or simulated alike: step speeds (of the
    ticks the caller picks), head-on passes and standing."""

    speeds: list[np.ndarray] = dataclasses.field(default_factory=list)
    head_on: list[np.ndarray] = dataclasses.field(default_factory=list)
    turns: list[np.ndarray] = dataclasses.field(default_factory=list)
    speed_changes: list[np.ndarray] = dataclasses.field(default_factory=list)
    ticks: int = 0
    standing_ticks: int = 0

    def add(self, pos: np.ndarray, speed_mask: np.ndarray) -> None:
        """``pos (T, P, 2)`` (NaN absent); ``speed_mask (T, P)``: the ticks whose speeds count."""
        present = np.isfinite(pos[..., 0])
        self.speeds.append(_speeds(pos, speed_mask & present))
        turn, dv = _turns(pos, speed_mask & present)
        self.turns.append(turn)
        self.speed_changes.append(dv)
        self.head_on.append(head_on_closest(pos))
        self.ticks += int(present.sum())
        self.standing_ticks += int((standing(pos) & present).sum())

    def metrics(self) -> dict[str, float]:
        speeds = np.concatenate(self.speeds) if self.speeds else np.zeros(0)
        p10, p50, p90 = np.quantile(speeds, [0.1, 0.5, 0.9]) if len(speeds) else [float("nan")] * 3
        head_on = np.concatenate(self.head_on) if self.head_on else np.zeros(0)

        def q90(xs: list[np.ndarray]) -> float:
            x = np.concatenate(xs) if xs else np.zeros(0)
            return float(np.quantile(x, 0.9)) if len(x) else float("nan")

        return {
            "speed_p10_m_s": float(p10),
            "speed_p50_m_s": float(p50),
            "speed_p90_m_s": float(p90),
            "head_on_below_0.6m": _share(int((head_on < CONTACT_M).sum()), len(head_on)),
            "head_on_median_m": float(np.median(head_on)) if len(head_on) else float("nan"),
            "standing_share": _share(self.standing_ticks, self.ticks),
            "turn_p90_deg": q90(self.turns),
            "speed_change_p90_m_s": q90(self.speed_changes),
            "head_on_encounters": float(len(head_on)),
        }


@dataclass
class Tally:
    """Counts and samples pooled over scenes, turned into the metrics at the end."""

    pairs: int = 0
    pairs_close: int = 0
    encounters: int = 0
    encounters_close: int = 0
    standing_near: int = 0
    standing_close: int = 0
    crowd: CrowdStats = dataclasses.field(default_factory=CrowdStats)
    ref_speeds: list[np.ndarray] = dataclasses.field(default_factory=list)
    ade: list[np.ndarray] = dataclasses.field(default_factory=list)
    fde: list[np.ndarray] = dataclasses.field(default_factory=list)
    exit_ratio: list[np.ndarray] = dataclasses.field(default_factory=list)
    min_dist: list[np.ndarray] = dataclasses.field(default_factory=list)

    def add(self, pos: np.ndarray, run: SceneRun, *, recorded: bool) -> None:
        min_d, together = _pair_minima(pos)
        iu = np.triu_indices(len(min_d), 1)
        md, tg = min_d[iu], together[iu]
        self.pairs += int(tg.sum())
        self.pairs_close += int((md < CONTACT_M).sum())
        self.encounters += int((md < ENCOUNTER_M).sum())
        self.encounters_close += int((md < CONTACT_M).sum())
        near, close = _standing_contact(pos, run.stand)
        self.standing_near += near
        self.standing_close += close
        self.min_dist.append(min_d.min(1)[np.isfinite(min_d.min(1))])
        # Speeds: the simulated pedestrians only, on the ticks they are simulated (recorded: the same).
        mask = run.driven | np.roll(run.driven, -1, axis=0)
        self.crowd.add(pos, mask)
        self.ref_speeds.append(_speeds(run.recorded, mask & np.isfinite(run.recorded[..., 0])))
        if recorded:
            return
        sim_peds = np.flatnonzero(run.take_over != NEVER)
        k0 = run.take_over[sim_peds]
        steps = k0[:, None] + np.arange(1, PRED_LEN + 1)[None]
        ok = steps[:, -1] < len(pos)
        peds, steps = sim_peds[ok], steps[ok]
        err = np.linalg.norm(pos[steps, peds[:, None]] - run.recorded[steps, peds[:, None]], axis=-1)
        full = np.isfinite(err).all(1)
        self.ade.append(err[full].mean(1))
        self.fde.append(err[full, -1])
        self.exit_ratio.append(_exit_ratio(pos, run, sim_peds))

    def metrics(self) -> dict[str, float]:
        def mean(xs: list[np.ndarray]) -> float:
            x = np.concatenate(xs) if xs else np.zeros(0)
            return float(x.mean()) if len(x) else float("nan")

        ratios = np.concatenate(self.exit_ratio) if self.exit_ratio else np.zeros(0)
        return {
            "pairs_within_0.6m": _share(self.pairs_close, self.pairs),
            "encounters_reaching_0.6m": _share(self.encounters_close, self.encounters),
            "standing_contact": _share(self.standing_close, self.standing_near),
            "speed_w1_m_s": wasserstein1(np.concatenate(self.crowd.speeds), np.concatenate(self.ref_speeds)),
            "ade_m": mean(self.ade),
            "fde_m": mean(self.fde),
            "exit_time_ratio": float(np.median(ratios)) if len(ratios) else float("nan"),
            **self.crowd.metrics(),
            "pairs": float(self.pairs),
            "encounters": float(self.encounters),
            "standing_passes": float(self.standing_near),
        }


def _exit_ratio(pos: np.ndarray, run: SceneRun, peds: np.ndarray) -> np.ndarray:
    """Per simulated pedestrian: ticks from take-over to leaving the simulation against ticks from
    take-over to the recording's first tick within ``GOAL_REACHED_M`` of its exit."""
    out = []
    for j in peds:  # one pedestrian at a time: a few hundred per scene
        k0 = run.take_over[j]
        rec = np.flatnonzero(np.isfinite(run.recorded[:, j, 0]))
        exit_pos = run.recorded[rec[-1], j]
        near = rec[(np.linalg.norm(run.recorded[rec, j] - exit_pos, axis=1) <= GOAL_REACHED_M) & (rec > k0)]
        sim = np.flatnonzero(np.isfinite(pos[:, j, 0]))
        if len(near) == 0 or len(sim) == 0:
            continue
        out.append((sim[-1] - k0) / max(near[0] - k0, 1))
    return np.asarray(out, dtype=np.float64)


def validate(
    *,
    data_dir: str | os.PathLike[str] | None = None,
    scenes: Sequence[str] = TEST_SCENES,
    models: Sequence[str] = CROWD_MODELS,
    model_options: dict[str, Any] | None = None,
    progress: bool = False,
) -> dict[str, Any]:
    """``{"models": {"recorded": {...}, NAME: {...}}, "scenes": {...}}``: the metrics pooled over
    ``scenes``, and per scene."""
    for s in scenes:
        validation_fold(s)  # an unknown or training-only scene is refused before any work
    for m in models:
        if m not in CROWD_MODELS:
            raise UnknownNameError("crowd model", m, CROWD_MODELS)
    if not scenes or not models:
        raise ConfigError("crowd validate: expected at least one scene and one model")
    root = resolve_data_dir(data_dir)
    loaded = {
        s: (at_real_speed(load_scene(root / "all_data" / f"{s}.txt")), validation_fold(s)) for s in scenes
    }
    return validate_scenes(loaded, models=models, model_options=model_options, progress=progress)


def validate_scenes(
    scenes: dict[str, tuple[Scene, str]],
    *,
    models: Sequence[str],
    model_options: dict[str, Any] | None = None,
    progress: bool = False,
) -> dict[str, Any]:
    """:func:`validate` over loaded ``scenes``: name -> (scene, the fold whose weights simulate it)."""
    pooled = {name: Tally() for name in ("recorded", *models)}
    per_scene: dict[str, dict[str, dict[str, float]]] = {}
    bar = tqdm(total=len(scenes) * len(models), disable=not progress, unit="run", leave=False)
    for s, (scene, fold) in scenes.items():
        net = SocialPEC.load(fold=fold).net
        per_scene[s] = {}
        for m in models:
            bar.set_description(f"{s} {m}")
            model = CrowdModel(m, **(model_options or {}))
            run = simulate_scene(scene, model, net)
            if m == models[0]:
                t = Tally()
                t.add(run.recorded, run, recorded=True)
                pooled["recorded"].add(run.recorded, run, recorded=True)
                per_scene[s]["recorded"] = t.metrics()
            t = Tally()
            t.add(run.simulated, run, recorded=False)
            pooled[m].add(run.simulated, run, recorded=False)
            per_scene[s][m] = t.metrics()
            bar.update()
    bar.close()
    out: dict[str, Any] = {"models": {k: v.metrics() for k, v in pooled.items()}, "scenes": per_scene}
    out["histograms"] = {
        k: {
            "speed_m_s": np.concatenate(v.crowd.speeds).tolist(),
            "closest_m": np.concatenate(v.min_dist).tolist(),
        }
        for k, v in pooled.items()
    }
    return out


def recorded_tables(data_dir: str | os.PathLike[str] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The quantile tables of :mod:`simcrowd.simulation.crowd.people`, measured on the five held-out test
    scenes: walking speeds (each track's median while walking; the five scenes, Univ's two files
    as one, weighted equally) and head-on passing distances (:func:`head_on_closest`, pooled), each
    at ``people.QUANTILES``, rounded to the centimetre."""
    root = resolve_data_dir(data_dir)
    speeds, weights, passes = [], [], []
    for scenes in FOLD_SCENES.values():
        fold = []
        for name in scenes:
            scene = at_real_speed(load_scene(root / "all_data" / f"{name}.txt"))
            _, pos, visible, _, _ = recorded_crowd(scene, start_s=0.0, n_ticks=len(scene.frames))
            w = walking_speed(pos, visible)
            fold.append(w[w > 0])
            passes.append(head_on_closest(np.where(visible[..., None], pos, np.nan)[PRE:]))
        speeds.append(np.concatenate(fold))
        weights.append(np.full(len(speeds[-1]), 1.0 / len(speeds[-1])))
    v, wt = np.concatenate(speeds), np.concatenate(weights)
    order = np.argsort(v, kind="stable")
    cdf = np.cumsum(wt[order]) / wt.sum()
    walking = np.interp(QUANTILES, cdf, v[order])
    walking[0] = v.min()
    return walking.round(2), np.quantile(np.concatenate(passes), QUANTILES).round(2)


# ---------------------------------------------------------------- a robot walking through


ROBOT_SPEED_M_S = 1.0  # the scripted robot: straight to its goal, ignoring everyone (go-to-goal's way)
ROBOT_SCENARIOS = (
    "circle-10",
    "circle-20",
    "corridor",
    "crossing-groups",
    "meeting-groups",
    "eth-socialpec-along",
    "hotel-socialpec-along",
    "univ-socialpec-along",
    "zara1-socialpec-along",
    "zara2-socialpec-along",
)
ROBOT_METRICS = (
    "herded_share",
    "pass_behind_share",
    "speed_p10_m_s",
    "speed_p50_m_s",
    "speed_p90_m_s",
    "head_on_below_0.6m",
    "head_on_median_m",
    "standing_share",
    "turn_p90_deg",
    "speed_change_p90_m_s",
)


def robot_walk(
    scenario: Scenario, *, seed: int, scene: Scene | None, net: Any, robot_radius_m: float = 0.3
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``robot (K, 2)``, the crowd with it and without it ``(K, P, 2)`` (NaN absent) at the ticks of
    ``scenario`` (seeded by ``seed``), the robot walking straight to its goal at ROBOT_SPEED_M_S
    through everyone: the case in which a crowd that yields to anything gets herded."""
    rng = np.random.default_rng([seed, 28])
    inf = np.array([[-np.inf] * 2, [np.inf] * 2])
    crowd = build_crowd(scenario, scene=scene, net=net, rng=rng, bounds=inf, robot_radius_m=robot_radius_m)
    if scenario.bounds is not None:
        crowd.bounds = np.array(scenario.bounds, dtype=np.float64)
    else:  # as an episode's: the scene's extent + 1 m, or around the spawn + 2 m
        pts = (
            scene.pos[scene.present]
            if scene is not None
            else np.concatenate([crowd.pos[crowd.visible], crowd.goal])
        )
        pad = 1.0 if scene is not None else 2.0
        ends = np.array([scenario.robot.start, scenario.robot.goal])
        crowd.bounds = np.array(
            [np.minimum(pts.min(0), ends.min(0)) - pad, np.maximum(pts.max(0), ends.max(0)) + pad]
        )
    with_robot = crowd.reset(np.random.default_rng([seed, 29]))
    without = crowd.reset(np.random.default_rng([seed, 29]))
    start, goal = np.asarray(scenario.robot.start, float), np.asarray(scenario.robot.goal, float)
    length = float(np.linalg.norm(goal - start))
    n = min(with_robot.n_ticks - 1, int(np.ceil(length / ROBOT_SPEED_M_S / DT_S)) + 10)
    t = np.arange(-PRE, n + 1) * DT_S
    travelled = np.clip(t * ROBOT_SPEED_M_S, 0.0, length)
    robot = start + travelled[:, None] * (goal - start) / length
    for k in range(n):
        with_robot.step(robot[k : k + PRE + 1])
        without.step(None)
    return robot[PRE:], with_robot.ticks(), without.ticks()


@dataclass
class RobotTally:
    """Counts pooled over robot walks (:func:`robot_walk`), turned into ROBOT_METRICS."""

    near: int = 0
    herded: int = 0
    crossings: int = 0
    behind: int = 0
    crowd: CrowdStats = dataclasses.field(default_factory=CrowdStats)

    def add(self, robot: np.ndarray, with_robot: np.ndarray, without: np.ndarray, radius_m: float) -> None:
        d = np.linalg.norm(with_robot - robot[:, None], axis=-1) - radius_m
        self.near += int((np.fmin.reduce(d, axis=0, initial=np.inf) < NEAR_M).sum())
        self.herded += int(herded(with_robot, without, robot, radius_m).sum())
        n, behind = crossings(with_robot, robot, radius_m)
        self.crossings += n
        self.behind += behind
        # The crowd's own statistics, robot-free: a synthetic crowd is held to the recordings too.
        self.crowd.add(without, np.ones(without.shape[:2], bool))

    def metrics(self) -> dict[str, float]:
        return {
            "herded_share": _share(self.herded, self.near),
            "pass_behind_share": _share(self.behind, self.crossings),
            **self.crowd.metrics(),
            "near": float(self.near),
            "crossings": float(self.crossings),
        }


def validate_robot(
    *,
    scenarios: Sequence[str] = ROBOT_SCENARIOS,
    seeds: Sequence[int] = (0, 1, 2),
    data_dir: str | os.PathLike[str] | None = None,
    progress: bool = False,
) -> dict[str, dict[str, float]]:
    """Per scenario, the scripted robot's encounters (:class:`RobotTally`) over ``seeds``, and
    "all" pooled: herding, passing behind, and the robot-free crowd's speeds, head-on passes and
    standing. Recorded windows run with the weights that never saw their scene."""
    loaded = [load_scenario(name) for name in scenarios]
    root = resolve_data_dir(data_dir) if any(sc.crowd.scene for sc in loaded) else None
    pooled, out = RobotTally(), {}
    bar = tqdm(total=len(loaded) * len(seeds), disable=not progress, unit="walk", leave=False)
    for sc in loaded:
        scene = None
        if sc.crowd.scene is not None:
            assert root is not None
            scene = at_real_speed(load_scene(root / "all_data" / f"{sc.crowd.scene}.txt"))
        fold = held_out_fold(sc.crowd.scene) or "all" if sc.crowd.scene else "all"
        net = SocialPEC.load(fold=fold).net
        tally = RobotTally()
        for seed in seeds:
            bar.set_description(f"{sc.name} seed {seed}")
            robot, with_robot, without = robot_walk(sc, seed=seed, scene=scene, net=net)
            for t in (tally, pooled):
                t.add(robot, with_robot, without, sc.crowd.radius_m + 0.3)
            bar.update()
        out[sc.name] = tally.metrics()
    bar.close()
    out["all"] = pooled.metrics()
    return out


def format_robot_table(rows: dict[str, dict[str, float]]) -> str:
    head = f"{'scenario':24s}" + "".join(f"{m:>20s}" for m in ROBOT_METRICS)
    lines = [head]
    for name, r in rows.items():
        lines.append(f"{name:24s}" + "".join(f"{r[m]:>20.3f}" for m in ROBOT_METRICS))
    return "\n".join(lines)


def format_validation(result: dict[str, Any]) -> str:
    """The crowd validation's metrics, one fixed-width row per crowd model."""
    rows = result["models"]
    head = f"{'model':12s}" + "".join(f"{m:>26s}" for m in METRICS)
    lines = [head]
    for name, r in rows.items():
        lines.append(f"{name:12s}" + "".join(f"{r[m]:>26.3f}" for m in METRICS))
    return "\n".join(lines)


def plot(result: dict[str, Any], path: str | os.PathLike[str]) -> None:
    """Speed and closest-distance histograms, each model against the recording."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    hists = result["histograms"]
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for key, ax, bins, label in (
        ("speed_m_s", axes[0], np.linspace(0, 2.5, 51), "speed (m/s)"),
        ("closest_m", axes[1], np.linspace(0, 4, 41), "closest distance to anyone (m)"),
    ):
        for name, h in hists.items():
            style = {"color": "k", "lw": 2.5} if name == "recorded" else {"lw": 1.4}
            ax.hist(h[key], bins=bins, density=True, histtype="step", label=name, **style)
        ax.set_xlabel(label)
        ax.set_ylabel("density")
    axes[1].axvline(CONTACT_M, color="grey", ls=":")
    axes[0].legend()
    fig.suptitle("simulated crowds against the ETH/UCY recordings (held-out scenes)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
