"""What moves the pedestrians: recorded tracks, Social-PEC in closed loop, or replay with hand-over.

The crowd lives on the data's 0.4 s ticks. Every pedestrian that will ever appear has a slot; a
slot is either replayed (its recorded position at each tick) or driven by Social-PEC (its next
position predicted from the last 8 ticks of everyone present, the robot included as one more
pedestrian). Between ticks the world interpolates linearly. Randomness comes from one generator
drawn in a fixed shape per tick, so the same seed gives the same crowd with or without the robot
(the counterfactual that pedestrian disturbance is measured against).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import torch

from simcrowd.data import DT_S, OBS_LEN, PRED_LEN, Scene
from simcrowd.errors import ScenarioError
from simcrowd.predictors.social_pec import SocialPECNet, rollout
from simcrowd.scenario import CrowdSpec, Scenario, SpawnSpec
from simcrowd.types import Forecast, History

PRE = OBS_LEN - 1  # ticks of history before the episode's first tick
GOAL_REACHED_M = 1.0  # a simulated pedestrian leaves when this close to its goal
OVERSTAY_TICKS = 25  # a handed-over pedestrian leaves at most 10 s after its recorded exit
NEVER = np.iinfo(np.int64).max
GROUP_SPACING_M = 0.8  # centre to centre within a crossing group


@dataclass
class Crowd:
    """Every pedestrian slot over the episode's ticks (tick ``k`` is row ``PRE + k``).

    ``pos (PRE + K, P, 2)`` positions (NaN unknown); ``visible (PRE + K, P)`` whether the
    pedestrian is in the world at that tick; ``known`` whether the model may use the position
    (synthetic pedestrians have an invisible straight history before they enter); ``goal (P, 2)``;
    ``model_from (P,)`` the tick from which Social-PEC predicts the next position (NEVER: replayed
    throughout); ``recorded`` whether ``pos`` beyond the present is a recording (replay) to keep.
    """

    ids: np.ndarray
    pos: np.ndarray
    visible: np.ndarray
    known: np.ndarray
    goal: np.ndarray
    model_from: np.ndarray
    recorded_end: np.ndarray  # (P,) last recorded tick (NEVER for synthetic)
    bounds: np.ndarray  # (2, 2)
    radius_m: float
    net: SocialPECNet | None = None
    noise_scale: float = 1.0  # 0: the mean
    handover_distance_m: float | None = None
    tick: int = 0
    handed_over_at: np.ndarray = field(default_factory=lambda: np.zeros(0))
    rng: np.random.Generator = field(default_factory=lambda: np.random.default_rng(0))

    @property
    def n_slots(self) -> int:
        return len(self.ids)

    @property
    def n_ticks(self) -> int:
        return self.pos.shape[0] - PRE

    def reset(self, rng: np.random.Generator) -> Crowd:
        """A fresh copy at tick 0 drawing from ``rng``."""
        return Crowd(
            self.ids,
            self.pos.copy(),
            self.visible.copy(),
            self.known.copy(),
            self.goal,
            self.model_from.copy(),
            self.recorded_end,
            self.bounds,
            self.radius_m,
            self.net,
            self.noise_scale,
            self.handover_distance_m,
            0,
            np.full(self.n_slots, np.nan),
            rng,
        )

    def step(self, robot_track: np.ndarray | None) -> None:
        """Advance from tick k to k + 1. ``robot_track (8, 2)``: the robot at ticks k-7..k (None:
        no robot in the world, as in the counterfactual crowd)."""
        k, i = self.tick, PRE + self.tick
        if i + 1 >= self.pos.shape[0]:
            raise ScenarioError(f"the crowd has only {self.n_ticks} ticks; the episode ran past them")
        noise = self.rng.standard_normal((self.n_slots, 2))  # fixed shape: same draws with or without robot
        vis = self.visible[i]
        replayed = vis & (self.model_from > k)
        if self.handover_distance_m is not None and robot_track is not None:
            near = np.linalg.norm(self.pos[i] - robot_track[-1], axis=1) <= self.handover_distance_m
            newly = replayed & near
            self.model_from[newly] = k
            self.handed_over_at[newly] = k * DT_S
            replayed &= ~newly
        driven = vis & ~replayed
        if driven.any():
            self._predict(i, driven, robot_track, noise)
        # Replayed slots keep their recording at i + 1; driven ones leave at their goal or the bounds.
        # A slot driven from k on owns its future: wipe the recording so it cannot reappear.
        self.visible[i + 1 :, driven] = False
        self.known[i + 1 :, driven] = False
        nxt = self.pos[i + 1, driven]
        stay = np.linalg.norm(nxt - self.goal[driven], axis=1) > GOAL_REACHED_M
        stay &= (nxt >= self.bounds[0]).all(axis=1) & (nxt <= self.bounds[1]).all(axis=1)
        stay &= k + 1 <= self.recorded_end[driven] + OVERSTAY_TICKS
        idx = np.flatnonzero(driven)
        self.visible[i + 1, idx[stay]] = True
        self.known[i + 1, idx] = True
        self.tick = k + 1

    def _predict(self, i: int, driven: np.ndarray, robot_track: np.ndarray | None, noise: np.ndarray) -> None:
        assert self.net is not None  # construction gives every driven crowd a model
        ctx = self.visible[i]  # everyone in the world is someone's context
        rows = np.flatnonzero(ctx)
        hist_p = self.pos[i - PRE : i + 1, rows].transpose(1, 0, 2)
        hist_m = self.known[i - PRE : i + 1, rows].T
        hist = History(np.where(hist_m[..., None], hist_p, 0.0), hist_m).filled()
        z = noise[rows]
        if robot_track is not None:
            hist = np.concatenate([hist, robot_track[None]], axis=0)
            z = np.concatenate([z, np.zeros((1, 2))], axis=0)
        with torch.inference_mode():
            paths, _ = rollout(
                self.net,
                torch.from_numpy(hist).float(),
                horizon=1,
                n_samples=1 if self.noise_scale else 0,
                noise=torch.from_numpy(z * self.noise_scale).float()[None, None]
                if self.noise_scale
                else None,
            )
        nxt = paths[0, : len(rows), 0].double().numpy()
        take = driven[rows]
        self.pos[i + 1, rows[take]] = nxt[take]

    # ------------------------------------------------------------ reading the crowd

    def at_times(self, times_s: np.ndarray) -> np.ndarray:
        """Positions ``(n, P, 2)`` at ``times_s (n,)`` by linear interpolation between ticks; NaN
        where a pedestrian is absent at either neighbouring tick. Times must not pass the last
        computed tick."""
        u = np.asarray(times_s) / DT_S + PRE
        lo = np.clip(np.floor(u + 1e-9).astype(np.int64), 0, self.pos.shape[0] - 1)
        hi = np.minimum(lo + 1, self.pos.shape[0] - 1)
        f = (u - lo)[:, None, None]
        on_tick = np.abs(f) < 1e-9
        p = (1 - f) * self.pos[lo] + f * self.pos[hi]
        ok = self.visible[lo] & (self.visible[hi] | on_tick[:, :, 0])
        p = np.where(on_tick, self.pos[lo], p)
        return np.where(ok[..., None], p, np.nan)

    def ticks(self) -> np.ndarray:
        """Positions ``(k + 1, P, 2)`` at ticks 0..k so far, NaN where absent."""
        sl = slice(PRE, PRE + self.tick + 1)
        return np.where(self.visible[sl, :, None], self.pos[sl], np.nan)

    def recorded_future(self, slots: np.ndarray, times_s: np.ndarray) -> np.ndarray:
        """The recorded positions ``(M, H, 2)`` of ``slots`` at ``times_s (H,)`` (the oracle), held at
        their last recorded position after they leave."""
        u = np.clip(np.asarray(times_s) / DT_S + PRE, 0, self.pos.shape[0] - 1)
        last = np.minimum(self.recorded_end[slots] + PRE, self.pos.shape[0] - 1)
        uu = np.minimum(u[None, :], last[:, None])  # (M, H)
        lo = np.floor(uu).astype(np.int64)
        hi = np.minimum(lo + 1, last[:, None])
        f = (uu - lo)[..., None]
        cols = slots[:, None]
        return (1 - f) * self.pos[lo, cols] + f * self.pos[hi, cols]


# ---------------------------------------------------------------- building crowds


def _straight_history(start: np.ndarray, goal: np.ndarray, speed: np.ndarray) -> np.ndarray:
    """``(OBS_LEN, n, 2)``: walking straight toward ``goal`` and arriving at ``start`` now."""
    d = goal - start
    u = d / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-9)
    back = np.arange(-PRE, 1)[:, None, None] * DT_S
    return start[None] + back * speed[None, :, None] * u[None]


def spawn_pedestrians(
    spec: SpawnSpec,
    *,
    robot_start: np.ndarray,
    robot_goal: np.ndarray,
    clearance_m: float,
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Synthetic starts ``(n, 2)``, goals ``(n, 2)``, speeds ``(n,)`` and entry ticks ``(n,)``.

    Starts keep ``clearance_m`` (centre to centre) from the robot's start, so no episode begins in
    contact; the draw is retried with new randomness until they do.
    """
    c = np.asarray(spec.center)
    n = spec.count
    for _ in range(200):
        speed = np.clip(spec.speed_m_s + spec.speed_std_m_s * rng.standard_normal(n), 0.4, 2.0)
        enter = np.floor(rng.uniform(0, spec.enter_over_s, n) / DT_S).astype(np.int64)
        if spec.kind == "circle":
            ang = rng.uniform(0, 2 * np.pi) + 2 * np.pi * np.arange(n) / n
            ring = np.stack([np.cos(ang), np.sin(ang)], 1) * spec.radius_m
            start = c + ring + spec.jitter_m * rng.standard_normal((n, 2))
            goal = c - ring + spec.jitter_m * rng.standard_normal((n, 2))
        elif spec.kind == "corridor":
            half_l, half_w = spec.length_m / 2, max(spec.width_m / 2 - 0.3, 0.0)
            sign = np.where(np.arange(n) % 2 == 0, 1.0, -1.0)
            y = rng.uniform(-half_w, half_w, n)
            # Entering over time: from the entrance; otherwise spread along the corridor already.
            x0 = np.where(enter > 0, -sign * half_l, rng.uniform(-half_l, half_l * 0.6, n) * sign)
            start = c + np.stack([x0, y], 1)
            goal = c + np.stack([sign * half_l, y + spec.jitter_m * rng.standard_normal(n)], 1)
        else:  # groups crossing the robot's path at right angles
            path = robot_goal - robot_start
            length = float(np.linalg.norm(path))
            along, normal = path / length, np.array([-path[1], path[0]]) / length
            g = np.arange(n) % spec.n_groups
            frac = (g + 1) / (spec.n_groups + 1)
            side = np.where(g % 2 == 0, 1.0, -1.0)
            member = np.arange(n) // spec.n_groups
            # Members alternate ahead of and behind the group's centre line, a shoulder apart.
            slot = np.ceil(member / 2) * np.where(member % 2 == 0, 1.0, -1.0)
            offset = GROUP_SPACING_M * slot[:, None] * along[None]
            cross = robot_start + frac[:, None] * path
            start = cross + side[:, None] * spec.radius_m * normal + offset
            start += spec.jitter_m * 0.3 * rng.standard_normal((n, 2))
            goal = cross - side[:, None] * spec.radius_m * normal + offset
        # Only those present at the start can touch the robot there; later entries walk in.
        gap = np.linalg.norm(start - robot_start, axis=1)[enter == 0]
        if (gap >= clearance_m).all():
            return start, goal, speed, enter
    raise ScenarioError(
        f"could not place {n} pedestrians ({spec.kind}) clear of the robot's start by {clearance_m:.2f} m "
        "(change pedestrians.spawn.count, radius_m or center, or robot.start)"
    )


def synthetic_crowd(
    spec: SpawnSpec, *, scenario: Scenario, clearance_m: float, rng: np.random.Generator, n_ticks: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Arrays ``pos, visible, known, goal`` for spawned pedestrians over ``n_ticks`` ticks."""
    start, goal, speed, enter = spawn_pedestrians(
        spec,
        robot_start=np.asarray(scenario.robot.start),
        robot_goal=np.asarray(scenario.robot.goal),
        clearance_m=clearance_m,
        rng=rng,
    )
    n = len(start)
    pos = np.full((PRE + n_ticks, n, 2), np.nan)
    visible = np.zeros((PRE + n_ticks, n), bool)
    known = np.zeros_like(visible)
    hist = _straight_history(start, goal, speed)  # (OBS_LEN, n, 2)
    for j in range(n):
        e = int(min(enter[j], n_ticks - 1))
        pos[e : e + OBS_LEN, j] = hist[:, j]
        known[e : e + OBS_LEN, j] = True
        # Present from the start: its history before tick 0 was seen, as a recording's would be.
        # A later entry's history lies inside the episode, before it is in the world: not seen.
        visible[e if e == 0 else e + PRE : e + OBS_LEN, j] = True
    return pos, visible, known, goal


def recorded_crowd(
    scene: Scene, *, start_s: float, n_ticks: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``ids, pos, visible, goal, last_tick`` of the pedestrians of ``scene`` seen in the ticks
    ``-PRE .. n_ticks - 1`` counted from ``start_s`` (consecutive recorded frames are 0.4 s apart)."""
    k0 = round(start_s / DT_S)
    if k0 >= len(scene.frames):
        span = (len(scene.frames) - 1) * DT_S
        raise ScenarioError(f"{scene.name}: start_s {start_s:g} is past the recording's end ({span:.1f} s)")
    need = k0 + n_ticks - PRED_LEN - 2  # the time limit; forecast ticks past the end may be empty
    if need >= len(scene.frames):
        span = (len(scene.frames) - 1) * DT_S
        raise ScenarioError(
            f"{scene.name}: the recording ends at {span:.1f} s, before start_s + time_limit_s "
            f"({need * DT_S:.1f} s)"
        )
    rows = np.arange(k0 - PRE, k0 + n_ticks)
    valid = (rows >= 0) & (rows < len(scene.frames))
    pres = np.zeros((len(rows), len(scene.ped_ids)), bool)
    pres[valid] = scene.present[rows[valid]]
    keep = pres.any(axis=0)
    pos = np.full((len(rows), int(keep.sum()), 2), np.nan)
    pos[valid] = scene.pos[rows[valid]][:, keep]
    pres = pres[:, keep]
    # Tracks with gaps: fill inner gaps linearly, so a replayed pedestrian never blinks.
    for j in range(pos.shape[1]):
        t = np.flatnonzero(pres[:, j])
        inner = np.arange(t[0], t[-1] + 1)
        for d in range(2):
            pos[inner, j, d] = np.interp(inner, t, pos[t, j, d])
        pres[inner, j] = True
    last = np.array([np.flatnonzero(pres[:, j])[-1] for j in range(pos.shape[1])], np.int64) - PRE
    goal = pos[last + PRE, np.arange(pos.shape[1])]
    return scene.ped_ids[keep].astype(np.int64), pos, pres, goal, last


def build_crowd(
    scenario: Scenario,
    *,
    scene: Scene | None,
    net: SocialPECNet | None,
    rng: np.random.Generator,
    bounds: np.ndarray,
    robot_radius_m: float,
) -> Crowd:
    """The crowd of ``scenario`` (ticks enough for its time limit plus a forecast horizon)."""
    spec: CrowdSpec = scenario.crowd
    n_ticks = math.ceil(scenario.time_limit_s / DT_S) + PRED_LEN + 2
    clearance = robot_radius_m + spec.radius_m + 0.3
    handover = spec.handover_distance_m if spec.source == "hand-over" else None
    if spec.spawn is not None and spec.spawn.kind != "window":
        pos, visible, known, goal = synthetic_crowd(
            spec.spawn, scenario=scenario, clearance_m=clearance, rng=rng, n_ticks=n_ticks
        )
        n = pos.shape[1]
        ids = np.arange(n, dtype=np.int64)
        model_from = np.full(n, -PRE, np.int64)
        end = np.full(n, NEVER // 2, np.int64)
    else:
        assert scene is not None  # validation makes recorded sources name a scene
        try:
            ids, pos, visible, goal, end = recorded_crowd(scene, start_s=spec.start_s, n_ticks=n_ticks)
        except ScenarioError as e:  # name the scenario and the keys to change
            raise ScenarioError(f"{scenario.name}: {e} (pedestrians.start_s, time_limit_s)") from None
        known = visible.copy()
        if spec.source == "social-pec":  # replay each pedestrian's first 8 ticks, then the model
            first = visible.argmax(axis=0) - PRE
            model_from = np.maximum(first + PRE, 0)
        else:
            model_from = np.full(len(ids), NEVER, np.int64)
    if spec.source != "replay" and net is None:
        raise ScenarioError(f"{scenario.name}: {spec.source!r} pedestrians need the Social-PEC model")
    return Crowd(
        ids,
        pos,
        visible,
        known,
        goal,
        model_from,
        end,
        bounds,
        spec.radius_m,
        net,
        spec.noise_scale if spec.sampling == "sample" else 0.0,
        handover,
        handed_over_at=np.full(len(ids), np.nan),
    )


# ---------------------------------------------------------------- the oracle


@dataclass
class Oracle:
    """The recorded future as a :class:`Predictor` (replay only): exact means, zero covariance.

    The runner binds it to the episode's crowd and the observed slots before each call.
    """

    name: str = "oracle"
    crowd: Crowd | None = None
    slots: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    now_s: float = 0.0

    def forecast(
        self,
        history: History,
        *,
        horizon: int,
        n_samples: int,
        rng: np.random.Generator,
        groups: np.ndarray | None = None,
    ) -> Forecast:
        if self.crowd is None or len(self.slots) != history.n_peds:
            raise ScenarioError("the oracle predictor only works inside a replayed episode")
        times = self.now_s + DT_S * np.arange(1, horizon + 1)
        mean = self.crowd.recorded_future(self.slots, times)
        cov = np.zeros((*mean.shape, 2))
        samples = np.repeat(mean[:, None], n_samples, axis=1) if n_samples else None
        return Forecast(mean, cov, samples, DT_S)
