"""Recorded tracks: the pedestrians of an ETH/UCY scene, and the oracle that knows their future."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from simcrowd.core.errors import ScenarioError
from simcrowd.core.timebase import DT_S, OBS_LEN, PRED_LEN
from simcrowd.core.types import Forecast, History
from simcrowd.prediction.data import Scene
from simcrowd.simulation.crowd.state import PRE, WALKING_M_S, Crowd
from simcrowd.simulation.robots import unicycle_step

STAND_TICKS = 5  # 2 s under WALKING_M_S counts as standing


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


def walking_speed(pos: np.ndarray, present: np.ndarray) -> np.ndarray:
    """``(P,)`` each track's median speed while walking (over 0.2 m/s; 0 if it never walks), from
    ``pos (T, P, 2)`` and ``present (T, P)``: the speed a simulated pedestrian prefers."""
    v = np.linalg.norm(np.diff(pos, axis=0), axis=-1) / DT_S
    v = np.where(present[1:] & present[:-1] & (v > WALKING_M_S), v, np.nan)
    out = np.zeros(pos.shape[1])
    ok = np.isfinite(v).any(0)
    out[ok] = np.nanmedian(v[:, ok], axis=0)
    return out


def standing(pos: np.ndarray) -> np.ndarray:
    """``(T, P)`` whether each pedestrian is within a stretch of at least ``STAND_TICKS`` ticks
    under ``WALKING_M_S``, from ``pos (T, P, 2)`` (NaN absent)."""
    v = np.linalg.norm(np.diff(pos, axis=0), axis=-1) / DT_S
    t, p = pos.shape[0], pos.shape[1]
    slow = np.zeros((t, p), bool)
    slow[1:] = v < WALKING_M_S  # NaN compares False: absent is not standing
    # Runs of slow ticks at least STAND_TICKS long: a window sum over the run.
    out = np.zeros_like(slow)
    c = np.concatenate([np.zeros((1, p), np.int64), np.cumsum(slow, 0)])
    full = (c[STAND_TICKS:] - c[:-STAND_TICKS]) == STAND_TICKS  # (T - S + 1, P): window s..s+S-1 slow
    for k in range(STAND_TICKS):
        out[k : k + len(full)] |= full
    return out


@dataclass(frozen=True)
class GroundTruth:
    """What the oracle forecasts from at a control step: the episode's ``crowd``, the ``slots`` the
    robot observes (in the observation's order), the time ``now_s``, and the robot: its positions at
    ticks ``0 .. crowd.tick - 1`` (``robot_ticks``) and its state now (``robot_state``: x, y,
    heading, v, w)."""

    crowd: Crowd
    slots: np.ndarray
    now_s: float
    robot_ticks: Sequence[np.ndarray]
    robot_state: np.ndarray


@dataclass(frozen=True)
class Oracle:
    """The true future: exact means, zero covariance.

    In a blind replay that is the recording. A crowd that reacts to the robot has no recorded
    future, so the oracle runs a copy of the episode's crowd forward (the same model and the same
    random draws, :meth:`Crowd.fork`) with the robot holding its measured speed and turn rate: the
    forecast is exact for as long as the robot does. It forecasts from the episode's
    :class:`GroundTruth` (:meth:`forecast_truth`), which only an episode has: its ``forecast``,
    from an observed history alone, is refused.
    """

    name: str = "oracle"

    def forecast(
        self,
        history: History,
        *,
        horizon: int,
        n_samples: int,
        rng: np.random.Generator,
        groups: np.ndarray | None = None,
    ) -> Forecast:
        raise ScenarioError(
            "the oracle predictor only works inside an episode, which hands it the ground truth "
            "(Oracle.forecast_truth)"
        )

    def forecast_truth(self, truth: GroundTruth, *, horizon: int, n_samples: int) -> Forecast:
        """The observed slots' true future over ``horizon`` ticks; ``n_samples`` copies of the mean."""
        times = truth.now_s + DT_S * np.arange(1, horizon + 1)
        if truth.crowd.reacts:
            mean = _simulated_future(truth, times)
        else:
            mean = truth.crowd.recorded_future(truth.slots, times)
        cov = np.zeros((*mean.shape, 2))
        samples = np.repeat(mean[:, None], n_samples, axis=1) if n_samples else None
        return Forecast(mean, cov, samples, DT_S)


def _simulated_future(truth: GroundTruth, times: np.ndarray) -> np.ndarray:
    """``(M, H, 2)`` the observed slots at ``times`` in a fork of the crowd, the robot on its arc;
    held where they were last seen once they leave (as the recorded future is)."""
    sim = truth.crowd.fork()
    pose, (v, w) = truth.robot_state[:3], truth.robot_state[3:]
    track = list(truth.robot_ticks)
    last = min(int(np.ceil(times[-1] / DT_S - 1e-9)), sim.n_ticks - 1)
    while sim.tick < last:  # the step to tick k + 1 sees the robot at ticks k - 7 .. k
        track.append(unicycle_step(pose, v, w, sim.tick * DT_S - truth.now_s)[:2])
        sim.step(np.array(([track[0]] * OBS_LEN + track)[-OBS_LEN:]))
    now = truth.crowd.at_times(np.array([truth.now_s]))[0, truth.slots]
    p = sim.at_times(np.minimum(times, last * DT_S))[:, truth.slots]  # (H, M, 2)
    out = np.empty_like(p)
    prev = now
    for h in range(len(times)):
        prev = out[h] = np.where(np.isfinite(p[h]), p[h], prev)
    return out.transpose(1, 0, 2)
