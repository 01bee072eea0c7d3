"""What the robot senses of the crowd, and the tracks it keeps of the people it has sensed.

Three sensors (``[robot.sensor]``, :class:`~simcrowd.simulation.scenario.SensorSpec`):

- ``perfect``: everyone within the scenario's ``sensing_radius_m``, through walls and people, with
  every step of their history. The episode keeps its own code for it, so the numbers of every
  scenario without a sensor table stay what they were.
- ``fov``: a person is sensed when their centre is within ``range_m`` and ``fov_deg`` of the
  heading and the straight line of sight from the robot's centre to theirs meets no obstacle and no
  other person's disc (a person half hidden behind another counts as hidden).
- ``lidar``: ``beams`` level rays cast by MuJoCo (:meth:`World.cast_rays`, ``mj_multiRay``) over
  ``fov_deg`` up to ``range_m``; a person is sensed when a beam hits their cylinder. The scan is
  the ranges, with Gaussian noise of ``noise_std_m`` drawn from the episode's sensor stream in the
  same shape every step (so a seed gives the same scans whatever the crowd does), clipped to
  ``[0, range_m]``; a beam that hits nothing reads ``range_m``.

Where a sensed person is comes from the simulation, not from the scan: the detector and its
association are taken as perfect, so what the sensors change is *whom* the robot knows about.

The tracker (:class:`Tracker`) gives the planner a history per person it has sensed, with the mask
False at the 0.4 s steps where the person was not sensed. A person's step counts as sensed when
the control step at or before it sensed them; steps before the episode began count as sensed when
the first control step sensed them (the robot stood at its start, watching). A person lost from
view is kept for ``hold_s`` (default 1 s) at their constant-velocity prediction from their last two
sensings, that prediction standing in for the present (which a History must hold), then dropped:
track loss. Seen again later, they start a new track.
"""

from __future__ import annotations

import math

import numpy as np

from simcrowd.core.obstacles import ObstacleMap
from simcrowd.core.types import History, Scan, SensingLog
from simcrowd.prediction.data import DT_S, OBS_LEN
from simcrowd.simulation.crowd import PRE, Crowd
from simcrowd.simulation.scenario import SensorSpec
from simcrowd.simulation.world import World

_EPS_S = 1e-9


def beam_angles(beams: int, fov_rad: float) -> np.ndarray:
    """``(beams,)`` angles from the heading (rad): a full turn without a repeated beam, else the
    field of view from edge to edge."""
    if fov_rad >= 2 * math.pi - 1e-12:
        return -math.pi + 2 * math.pi * np.arange(beams) / beams
    if beams == 1:
        return np.zeros(1)
    return np.linspace(-fov_rad / 2, fov_rad / 2, beams)


def in_view(pose: np.ndarray, xy: np.ndarray, range_m: float, fov_rad: float) -> np.ndarray:
    """Which of ``xy (P, 2)`` (NaN: absent) lie within ``range_m`` of the robot at ``pose (3,)`` and
    within ``fov_rad`` centred on its heading, ``(P,)`` bool."""
    rel = xy - pose[:2]
    with np.errstate(invalid="ignore"):
        near = np.hypot(rel[:, 0], rel[:, 1]) <= range_m
    if fov_rad >= 2 * math.pi - 1e-12:
        return near
    bearing = np.arctan2(rel[:, 1], rel[:, 0]) - pose[2]
    bearing = (bearing + math.pi) % (2 * math.pi) - math.pi
    return near & (np.abs(bearing) <= fov_rad / 2 + 1e-12)


def line_of_sight(
    origin: np.ndarray, xy: np.ndarray, candidates: np.ndarray, ped_radius_m: float, obstacles: ObstacleMap
) -> np.ndarray:
    """Which of the ``candidates`` (column indices into ``xy (P, 2)``) the straight line from
    ``origin (2,)`` reaches with no obstacle and no other present person's disc of ``ped_radius_m``
    in the way, ``(len(candidates),)`` bool."""
    if not len(candidates):
        return np.zeros(0, dtype=bool)
    b = xy[candidates]  # (M, 2)
    clear = ~obstacles.blocked(np.broadcast_to(origin, b.shape), b)
    others = np.flatnonzero(np.isfinite(xy[:, 0]))
    c = xy[others]  # (K, 2)
    seg = b - origin  # (M, 2)
    length2 = np.maximum((seg**2).sum(-1), 1e-24)
    along = np.clip(((c[None] - origin) * seg[:, None]).sum(-1) / length2[:, None], 0.0, 1.0)  # (M, K)
    nearest = origin + along[..., None] * seg[:, None]
    gap = np.hypot(*(c[None] - nearest).transpose(2, 0, 1))
    in_way = (gap < ped_radius_m) & (others[None] != candidates[:, None])
    return clear & ~in_way.any(axis=1)


class Sensor:
    """A ``fov`` or ``lidar`` sensor (module docstring) in ``world``; ``sense`` answers one control
    step: whom it senses and, for a lidar, its scan."""

    def __init__(
        self,
        spec: SensorSpec,
        *,
        world: World,
        obstacles: ObstacleMap,
        ped_radius_m: float,
        rng: np.random.Generator,
    ) -> None:
        if spec.kind not in ("fov", "lidar"):
            raise ValueError(f"Sensor: kind {spec.kind!r} is not sensed by rays")
        self.spec, self.world, self.obstacles = spec, world, obstacles
        self.ped_radius_m, self.rng = ped_radius_m, rng
        self.fov_rad = math.radians(spec.fov_deg)
        self.angles = _frozen(beam_angles(spec.beams, self.fov_rad)) if spec.kind == "lidar" else None

    def sense(self, pose: np.ndarray, xy: np.ndarray) -> tuple[np.ndarray, Scan | None]:
        """Whom the sensor senses of the people at ``xy (P, 2)`` (NaN: absent) from ``pose (3,)``,
        ``(P,)`` bool, and the scan (None for ``fov``)."""
        spec = self.spec
        if self.angles is None:
            cand = np.flatnonzero(in_view(pose, xy, spec.range_m, self.fov_rad))
            seen = np.zeros(len(xy), dtype=bool)
            seen[cand[line_of_sight(pose[:2], xy, cand, self.ped_radius_m, self.obstacles)]] = True
            return seen, None
        dist, ped = self.world.cast_rays(pose, xy, self.angles, spec.range_m)
        seen = np.zeros(len(xy), dtype=bool)
        seen[ped[ped >= 0]] = True
        hit = np.isfinite(dist)
        if spec.noise_std_m > 0:
            noise = self.rng.normal(0.0, spec.noise_std_m, len(dist))  # every step, hit or not
            dist = np.where(hit, np.clip(dist + noise, 0.0, spec.range_m), dist)
        ranges = np.where(hit, dist, spec.range_m)
        return seen, Scan(_frozen(ranges), self.angles, spec.range_m)


def _frozen(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=np.float64)
    a.flags.writeable = False
    return a


class Tracker:
    """Tracks of the people a sensor senses (module docstring), over ``n_cols`` crowd columns;
    ``hold_s``: how long a lost track is kept at its constant-velocity prediction."""

    def __init__(self, n_cols: int, hold_s: float) -> None:
        self.hold_s = hold_s
        self.last_seen_s = np.full(n_cols, -np.inf)
        self.last_xy = np.zeros((n_cols, 2))
        self.velocity = np.zeros((n_cols, 2))  # m/s, between the last two sensings of a track
        self.times = np.zeros(0)  # the control times so far, grown by doubling
        self.n = 0
        self.sensed: list[np.ndarray] = []

    def update(
        self, t: float, sensed: np.ndarray, xy: np.ndarray, hist: np.ndarray
    ) -> tuple[np.ndarray, History]:
        """One control step at ``t``: the people ``sensed (P,)`` at ``xy (P, 2)``, whose true
        positions at the history's 0.4 s steps are ``hist (T, P, 2)``. Returns the tracked columns
        ``(M,)`` and their History (mask False where not sensed; a lost track's present is its
        prediction)."""
        cols = np.flatnonzero(sensed)
        gap = t - self.last_seen_s[cols]
        going = gap <= self.hold_s + _EPS_S
        self.velocity[cols] = np.where(
            (going & (gap > _EPS_S))[:, None],
            (xy[cols] - self.last_xy[cols]) / np.maximum(gap, _EPS_S)[:, None],
            0.0,
        )
        self.last_seen_s[cols], self.last_xy[cols] = t, xy[cols]
        if self.n == len(self.times):
            self.times = np.concatenate([self.times, np.full(max(self.n, 64), np.inf)])
        self.times[self.n] = t
        self.n += 1
        self.sensed.append(sensed.copy())
        tracked = np.flatnonzero(t - self.last_seen_s <= self.hold_s + _EPS_S)
        steps = t - DT_S * np.arange(OBS_LEN - 1, -1, -1)
        row = np.searchsorted(self.times[: self.n], steps + _EPS_S, side="right") - 1
        mask = np.stack([self.sensed[r] for r in np.maximum(row, 0)])[:, tracked].T  # (M, T)
        p = hist[:, tracked].transpose(1, 0, 2).copy()
        mask &= np.isfinite(p[..., 0])
        lost = ~sensed[tracked]
        if lost.any():
            c = tracked[lost]
            p[lost, -1] = self.last_xy[c] + self.velocity[c] * (t - self.last_seen_s[c])[:, None]
        mask[:, -1] = True
        return tracked, History(np.where(mask[..., None], p, 0.0), mask)


class Sensing:
    """The robot's sensor and tracker in one episode: ``observe`` gives the planner's view of one
    control step and keeps what was sensed for the log."""

    def __init__(
        self,
        spec: SensorSpec,
        *,
        world: World,
        obstacles: ObstacleMap,
        crowd: Crowd,
        rng: np.random.Generator,
    ) -> None:
        self.spec = spec
        self.sensor = Sensor(spec, world=world, obstacles=obstacles, ped_radius_m=crowd.radius_m, rng=rng)
        self.tracker = Tracker(crowd.n_slots, spec.hold_s)
        self.tracked: list[np.ndarray] = []
        self.scans: list[np.ndarray] = []

    def observe(self, crowd: Crowd, t: float, pose: np.ndarray) -> tuple[np.ndarray, History, Scan | None]:
        """The tracked columns ``(M,)``, their History and the scan at control time ``t``."""
        times = t - DT_S * np.arange(OBS_LEN - 1, -1, -1)
        hist = crowd.at_times(np.maximum(times, -PRE * DT_S))  # (T, P, 2)
        sensed, scan = self.sensor.sense(pose, hist[-1])
        cols, history = self.tracker.update(t, sensed, hist[-1], hist)
        row = np.zeros(len(sensed), dtype=bool)
        row[cols] = True
        self.tracked.append(row)
        if scan is not None:
            self.scans.append(scan.ranges_m)
        return cols, history, scan

    def log(self, n_cols: int) -> SensingLog:
        """What was sensed and tracked at each control step so far."""
        return SensingLog(
            kind=self.spec.kind,
            range_m=self.spec.range_m,
            fov_rad=self.sensor.fov_rad,
            observed=_rows(self.tracker.sensed, n_cols),
            tracked=_rows(self.tracked, n_cols),
            scan_angles_rad=None if self.sensor.angles is None else self.sensor.angles.copy(),
            scan_ranges_m=None
            if self.sensor.angles is None
            else _scan_rows(self.scans, len(self.sensor.angles)),
        )


def perfect_log(spec: SensorSpec, range_m: float, observed: list[np.ndarray], n_cols: int) -> SensingLog:
    """The log of the perfect sensor, which tracks exactly whom it senses."""
    rows = _rows(observed, n_cols)
    return SensingLog(
        kind=spec.kind, range_m=range_m, fov_rad=2 * math.pi, observed=rows, tracked=rows.copy()
    )


def _rows(rows: list[np.ndarray], n_cols: int) -> np.ndarray:
    return np.stack(rows) if rows else np.zeros((0, n_cols), dtype=bool)


def _scan_rows(rows: list[np.ndarray], beams: int) -> np.ndarray:
    return np.stack(rows) if rows else np.zeros((0, beams))
