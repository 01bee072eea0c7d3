"""The data that flows between the parts: histories and forecasts, observations and plans, the
episode log the metrics read."""

from __future__ import annotations

import enum
from dataclasses import dataclass, field

import numpy as np

from simcrowd.core.errors import ConfigError
from simcrowd.core.laws import GAUSSIAN, ErrorLaw
from simcrowd.core.obstacles import EMPTY, ObstacleMap
from simcrowd.core.timebase import DT_S


@dataclass(frozen=True)
class History:
    """Observed positions of M pedestrians over the last T steps of ``dt_s`` seconds.

    ``positions (M, T, 2)`` metres in the world frame, ``mask (M, T)`` True where observed; the last
    column is the present. Values where ``mask`` is False are ignored.
    """

    positions: np.ndarray
    mask: np.ndarray
    dt_s: float = DT_S

    def __post_init__(self) -> None:
        p, m = self.positions, self.mask
        if p.ndim != 3 or p.shape[2] != 2:
            raise ConfigError(f"History.positions: expected shape (M, T, 2), found {p.shape}")
        if m.shape != p.shape[:2]:
            raise ConfigError(f"History.mask: expected shape {p.shape[:2]}, found {m.shape}")
        if p.shape[0] and not m[:, -1].all():
            raise ConfigError("History.mask: every pedestrian must be observed at the last step")
        if not np.isfinite(p[m]).all():
            raise ConfigError("History.positions: NaN or infinite value at an observed step")

    @classmethod
    def full(cls, positions: np.ndarray, dt_s: float = DT_S) -> History:
        """A history with every step observed."""
        positions = np.asarray(positions, dtype=np.float64)
        return cls(positions, np.ones(positions.shape[:2], dtype=bool), dt_s)

    @property
    def n_peds(self) -> int:
        return int(self.positions.shape[0])

    def filled(self) -> np.ndarray:
        """Positions ``(M, T, 2)`` with unobserved steps copied from the nearest observed one.

        Leading gaps take the first observation (the pedestrian stood there), inner gaps the last
        one before them, so every model sees a complete, physically plausible track.
        """
        p, m = self.positions, self.mask
        t = np.arange(m.shape[1])
        last = np.maximum.accumulate(np.where(m, t, -1), axis=1)  # last observed index so far
        first = m.argmax(axis=1)
        idx = np.where(last < 0, first[:, None], last)
        return np.take_along_axis(p, idx[:, :, None], axis=1)

    def walked_in(self) -> np.ndarray:
        """Positions ``(M, T, 2)`` as :meth:`filled`, but leading gaps extrapolated backward at the
        velocity between the first two observations: someone who has just come into view was walking
        there, not standing (one observation: standing, as in :meth:`filled`)."""
        p, m = self.filled(), self.mask
        t = np.arange(m.shape[1])
        first = m.argmax(axis=1)
        second = np.where(m & (t > first[:, None]), t, m.shape[1]).min(axis=1)
        rows = np.flatnonzero((first > 0) & (second < m.shape[1]))
        if not len(rows):
            return p
        f, s = first[rows], second[rows]
        vel = (p[rows, s] - p[rows, f]) / (s - f)[:, None]  # per step
        lead = t[None] < f[:, None]  # (R, T)
        back = p[rows, f][:, None] + (t[None] - f[:, None])[..., None] * vel[:, None]
        p[rows] = np.where(lead[..., None], back, p[rows])
        return p


@dataclass(frozen=True)
class Forecast:
    """Predicted positions of M pedestrians at H future steps of ``dt_s`` after the present.

    ``mean (M, H, 2)`` and ``cov (M, H, 2, 2)`` (metres, metres^2) per pedestrian and step;
    ``samples (M, K, H, 2)`` when the predictor drew K joint samples of the scene, else None.
    ``law``: how the errors spread around each Gaussian (``simcrowd.core.laws``): the region that
    holds the truth with probability p, and a chance constraint's back-off, at any p.
    """

    mean: np.ndarray
    cov: np.ndarray
    samples: np.ndarray | None = None
    dt_s: float = DT_S
    law: ErrorLaw = GAUSSIAN

    @property
    def horizon(self) -> int:
        return int(self.mean.shape[1])

    @property
    def times_s(self) -> np.ndarray:
        """Time of each step after the present, shape (H,)."""
        return self.dt_s * np.arange(1, self.horizon + 1)

    @classmethod
    def from_samples(cls, samples: np.ndarray, dt_s: float = DT_S) -> Forecast:
        """Moment-matched Gaussians of ``samples (M, K, H, 2)``."""
        mean = samples.mean(axis=1)
        d = samples - mean[:, None]
        cov = np.einsum("mkhi,mkhj->mhij", d, d) / max(samples.shape[1] - 1, 1)
        return cls(mean, cov, samples, dt_s)

    def modes(self, k: int, iterations: int = 10) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """A K-mode Gaussian mixture of the samples: ``mean (M, K, H, 2)``, ``cov (M, K, H, 2, 2)``,
        ``weight (M, K)``.

        Each pedestrian's samples are clustered by their whole paths (k-means, deterministic
        farthest-point start), each cluster moment-matched. Without samples, or for K = 1, the
        single Gaussian with weight 1 in every mode slot (empty modes weigh 0).
        """
        m, h = self.mean.shape[:2]
        if self.samples is None or k <= 1 or self.samples.shape[1] < 2:
            mean = np.repeat(self.mean[:, None], max(k, 1), axis=1)
            cov = np.repeat(self.cov[:, None], max(k, 1), axis=1)
            weight = np.zeros((m, max(k, 1)))
            weight[:, 0] = 1.0
            return mean, cov, weight
        x = self.samples.reshape(m, self.samples.shape[1], h * 2)  # (M, S, D)
        centres = [x[:, 0]]
        for _ in range(1, k):  # farthest point from the centres so far
            d = np.min([((x - c[:, None]) ** 2).sum(-1) for c in centres], axis=0)  # (M, S)
            centres.append(x[np.arange(m), d.argmax(axis=1)])
        c = np.stack(centres, axis=1)  # (M, K, D)
        for _ in range(iterations):
            label = ((x[:, :, None] - c[:, None]) ** 2).sum(-1).argmin(axis=2)  # (M, S)
            one = label[..., None] == np.arange(k)  # (M, S, K)
            count = one.sum(axis=1)  # (M, K)
            c = np.where(
                count[..., None] > 0, np.einsum("msk,msd->mkd", one, x) / np.maximum(count, 1)[..., None], c
            )
        w = one / np.maximum(count, 1)[:, None, :]  # (M, S, K) per-cluster averaging weights
        mean = np.einsum("msk,msd->mkd", w, x).reshape(m, k, h, 2)
        d = self.samples[:, :, None] - mean[:, None]  # (M, S, K, H, 2)
        cov = np.einsum("msk,mskhi,mskhj->mkhij", one, d, d) / np.maximum(count - 1, 1)[..., None, None, None]
        return mean, cov, count / self.samples.shape[1]


def read_only(a: np.ndarray) -> np.ndarray:
    """A read-only float64 copy: what a planner is handed must not be changed under the runner."""
    a = np.array(a, dtype=np.float64)
    a.flags.writeable = False
    return a


@dataclass(frozen=True)
class Scan:
    """One lidar sweep: ``ranges_m (B,)`` along beams at ``angles_rad (B,)`` in the robot's frame
    (0 ahead, counter-clockwise), ``range_m`` where a beam that hit nothing reads."""

    ranges_m: np.ndarray
    angles_rad: np.ndarray
    range_m: float


@dataclass(frozen=True)
class Observation:
    """What the robot knows at one control step.

    ``pose (3,)`` x, y (m) and heading (rad); ``twist (2,)`` measured v (m/s) and w (rad/s);
    ``goal (2,)``; the pedestrians the robot's sensor tracks (all within the sensing radius for the
    perfect sensor): ``ped_ids (M,)`` and their last observed positions ``history`` (M, T, 2) at
    0.4 s, the present last (mask False where a tracked person was not seen); the static
    ``obstacles`` (the map, known in advance as a robot's map is); ``scan`` the lidar's sweep
    (None without a lidar).
    """

    time_s: float
    pose: np.ndarray
    twist: np.ndarray
    goal: np.ndarray
    ped_ids: np.ndarray
    history: History
    robot_radius_m: float
    ped_radius_m: float
    obstacles: ObstacleMap = EMPTY
    scan: Scan | None = None


@dataclass
class SensingLog:
    """What the robot's sensor saw, per control step (C steps, P pedestrian columns of the log).

    ``kind`` the sensor ("perfect", "fov", "lidar"), ``range_m`` and ``fov_rad`` its reach;
    ``observed (C, P)`` whom it sensed at each step, ``tracked (C, P)`` whom the planner was given
    (the sensed and the lost ones still held); for a lidar ``scan_angles_rad (B,)`` and
    ``scan_ranges_m (C, B)``, else None.
    """

    kind: str
    range_m: float
    fov_rad: float
    observed: np.ndarray
    tracked: np.ndarray
    scan_angles_rad: np.ndarray | None = None
    scan_ranges_m: np.ndarray | None = None


class PlanStatus(enum.Enum):
    """How a planning step ended; ``message`` says it in words."""

    SOLVED = "solved"
    INACCURATE = "inaccurate"  # the solver stopped early; its command is used
    FALLBACK_PREVIOUS = "fallback-previous"  # no solution: following the shifted previous plan
    FALLBACK_BRAKE = "fallback-brake"  # no solution for too long: braking

    @property
    def message(self) -> str:
        return _PLAN_STATUS_MESSAGES[self]

    @property
    def is_fallback(self) -> bool:
        return self in (PlanStatus.FALLBACK_PREVIOUS, PlanStatus.FALLBACK_BRAKE)


_PLAN_STATUS_MESSAGES = {
    PlanStatus.SOLVED: "the planner solved its problem",
    PlanStatus.INACCURATE: "the solver stopped before full accuracy; its solution is used",
    PlanStatus.FALLBACK_PREVIOUS: "the solve failed; the robot follows the shifted previous plan",
    PlanStatus.FALLBACK_BRAKE: "the solve failed repeatedly; the robot brakes",
}


@dataclass(frozen=True)
class PlanResult:
    """A planner's answer: a failed solve is a status, never an exception.

    ``command (2,)`` v (m/s), w (rad/s) for the next control period; ``path (N, 2)`` planned
    positions in the world frame (may be empty); ``solve_time_s`` wall time of the step, data
    building included; ``max_slack_m`` the largest constraint slack used (0 without constraints).
    """

    status: PlanStatus
    command: np.ndarray
    path: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    solve_time_s: float = 0.0
    max_slack_m: float = 0.0
    info: dict[str, float] = field(default_factory=dict)


@dataclass
class EpisodeLog:
    """Everything that happened in one episode; metrics are pure functions of it.

    Physics rate, S samples of ``physics_dt_s``: ``time_s (S,)``, ``robot_pose (S, 3)`` (x, y,
    heading), ``robot_twist (S, 2)`` measured (v, w), ``ped_positions (S, P, 2)`` for every
    pedestrian that ever appeared (NaN while absent), ``ped_ids (P,)``.
    Pedestrian rate, K ticks of 0.4 s: ``tick_time_s (K,)``, ``ped_ticks (K, P, 2)`` (NaN while
    absent) and, for simulated crowds, ``ped_ticks_without_robot`` — the same seeded crowd run
    without the robot — else None. ``handed_over_at_s (P,)`` when each pedestrian passed from
    replay to Social-PEC (NaN: never).
    Control rate, C steps: ``control_time_s (C,)``, ``plans`` (one PlanResult each) and
    ``forecasts`` (the observed ``ped_ids (M,)`` and the Forecast the planner got; None when the
    planner uses none).
    ``end_reason``: "goal", "timeout" or "error: ...". ``crowd_reacts``: whether any pedestrian is
    or may become simulated, and so may react to the robot (the crowd's ``reacts``); None where the
    log's maker did not say, and :attr:`reacts` reads it off the log. Conventions:
    ``forecasts[c]`` is issued at ``control_time_s[c]`` and its step h is at ``+ h * dt_s``;
    ``time_limit_s`` counts from ``time_s[0]``; ``plans``, ``forecasts`` and ``control_time_s`` have
    one entry per control step. ``obstacles``: the scene's static obstacles. ``sensing``: what the
    sensor saw at each control step (None where the log's maker did not record it).
    """

    scenario: str
    physics_dt_s: float
    robot_radius_m: float
    ped_radius_m: float
    start: np.ndarray
    goal: np.ndarray
    goal_tolerance_m: float
    time_limit_s: float
    time_s: np.ndarray
    robot_pose: np.ndarray
    robot_twist: np.ndarray
    ped_ids: np.ndarray
    ped_positions: np.ndarray
    tick_time_s: np.ndarray
    ped_ticks: np.ndarray
    ped_ticks_without_robot: np.ndarray | None
    handed_over_at_s: np.ndarray
    control_time_s: np.ndarray
    plans: list[PlanResult]
    forecasts: list[tuple[np.ndarray, Forecast] | None]
    end_reason: str
    bounds: np.ndarray = field(default_factory=lambda: np.array([[-np.inf, -np.inf], [np.inf, np.inf]]))
    planner: str = ""
    predictor: str = ""
    seed: int = 0
    crowd_reacts: bool | None = None
    obstacles: ObstacleMap = EMPTY
    sensing: SensingLog | None = None

    @property
    def reacts(self) -> bool:
        """Whether the crowd may react to the robot: ``crowd_reacts`` where set, else whether the log
        shows a robot-free counterfactual crowd or a hand-over (a replay shows neither)."""
        if self.crowd_reacts is not None:
            return self.crowd_reacts
        return self.ped_ticks_without_robot is not None or bool(np.isfinite(self.handed_over_at_s).any())
