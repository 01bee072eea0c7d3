"""Episode videos: a headless top-down drawing of an episode, encoded as MP4 (ffmpeg) or GIF.

``write_video(log, "out.mp4")`` draws one frame every ``1 / fps`` seconds of simulated time and
encodes it with the ffmpeg that imageio-ffmpeg ships (H.264, yuv420p; plays in browsers and slide
software); a ``.gif`` is written by Pillow. Each frame shows the scene bounds, the start and the
goal with its tolerance circle, the robot's footprint, heading and trail, the pedestrians present
(handed-over ones, moved by the model since, in magenta with a black rim) with their last 8 ticks,
the latest forecast's means and 2-sigma ellipses, the latest planned path (coloured by plan
status), the sensor's field of view and the lidar's hits (fov and lidar sensors), and a clock.
Given the episode's contacts and outcome (``simcrowd.simulation.record.video_frames`` measures
them), every contact is marked where it happened from its onset on, named while it is
recent, and the title says how the episode ended (what made a failure a failure).

What a frame needs is kept in :class:`Frames`, built from a log by :func:`episode_frames` and
saved beside a recording or a run's JSON (``save_frames``, a compressed ``.npz`` of a few MB for a
minute), so ``simcrowd render`` can redraw a finished episode without running it again.
The drawing uses matplotlib's Agg canvas directly (no pyplot, no display), with its artists made
once and updated per frame.
"""

from __future__ import annotations

import io
import math
import os
import textwrap
from collections.abc import Sequence
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from simcrowd.core.errors import ConfigError, StorageError
from simcrowd.core.paths import check_output_path, partial_path, write_whole
from simcrowd.core.timebase import TIME_EPS_S, at_or_before
from simcrowd.core.types import EpisodeLog, PlanStatus

VIDEO_SUFFIXES = (".mp4", ".gif")
FRAMES_SUFFIX = ".frames.npz"
DEFAULT_FPS = 10.0
HISTORY_TICKS = 8
SIZE_PX = 720  # even, as yuv420p needs
_CIRCLE = 24
BOUNDS_MARGIN_M = 1.0  # around the data when the scene bounds are infinite

ROBOT_COLOR = "#2870ff"
PED_COLOR = "#f0a030"
HANDED_COLOR = "#eb28a0"
GOAL_COLOR = "#1ebe50"
FORECAST_COLOR = "#7a4bd0"
CONTACT_COLOR = "#e00000"
OBSTACLE_COLOR = "#786046"
FOV_COLOR = "#5a8a5a"
SCAN_COLOR = "#d02060"
CONTACT_SHOWN_S = 1.5  # how long a contact stays named in the corner after its onset
PLAN_COLORS = {
    PlanStatus.SOLVED: "#14aadc",
    PlanStatus.INACCURATE: "#e6b414",
    PlanStatus.FALLBACK_PREVIOUS: "#f07814",
    PlanStatus.FALLBACK_BRAKE: "#dc1e1e",
}
_STATUS = list(PlanStatus)


@dataclass(frozen=True)
class ContactMark:
    """One contact to mark: its onset ``time_s`` (the log's clock), where the robot's surface met the
    pedestrian (``x``, ``y``), and how it is named (``"shared, pedestrian 3"``)."""

    time_s: float
    x: float
    y: float
    label: str


@dataclass
class Frames:
    """What the frames of one episode show, F frames of P pedestrians.

    ``time_s (F,)``; ``robot_pose (F, 3)``; ``peds (F, P, 2)`` (NaN while absent); ``handed (F, P)``
    whether each was handed over by then; ``history (F, P, HISTORY_TICKS, 2)`` the last ticks (NaN
    where none); ``forecast_mean (F, M, H, 2)`` and ``forecast_cov (F, M, H, 2, 2)`` the latest
    forecast (NaN-padded to the most pedestrians any forecast held); ``plan (F, N, 2)`` the latest
    planned path (NaN-padded) and ``plan_status (F,)`` its PlanStatus index (-1: none). The rest is
    the episode's static setup, and what it came to: ``contact_time_s (K,)`` (on the frames' clock),
    ``contact_xy (K, 2)`` and ``contact_label (K,)`` of its contacts, ``outcome`` in words (empty
    where not given; frames saved before these existed load with none), and the scene's static
    obstacles as closed outlines ``obstacles (K, V, 2)``, one per piece, NaN-padded to the longest
    (frames saved before obstacles existed load with none).
    """

    time_s: np.ndarray
    robot_pose: np.ndarray
    peds: np.ndarray
    handed: np.ndarray
    history: np.ndarray
    forecast_mean: np.ndarray
    forecast_cov: np.ndarray
    plan: np.ndarray
    plan_status: np.ndarray
    bounds: np.ndarray
    start: np.ndarray
    goal: np.ndarray
    goal_tolerance_m: float
    robot_radius_m: float
    ped_radius_m: float
    time_limit_s: float
    title: str
    end_reason: str
    contact_time_s: np.ndarray = field(default_factory=lambda: np.zeros(0))
    contact_xy: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    contact_label: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype="<U1"))
    outcome: str = ""
    obstacles: np.ndarray = field(default_factory=lambda: np.zeros((0, 0, 2)))
    # The sensor (fov, lidar; 0: the perfect one, nothing drawn): its reach and, per frame, where
    # the latest scan's beams hit ``(F, B, 2)`` (NaN where a beam hit nothing).
    sensor_range_m: float = 0.0
    sensor_fov_rad: float = 0.0
    scan_xy: np.ndarray = field(default_factory=lambda: np.zeros((0, 0, 2), dtype=np.float32))

    @property
    def n_frames(self) -> int:
        return len(self.time_s)


def physics_samples(log: EpisodeLog) -> int:
    """Physics samples the log holds in full (time, robot pose and pedestrians)."""
    return min(len(log.time_s), len(log.robot_pose), len(log.ped_positions))


def tick_samples(log: EpisodeLog) -> int:
    """Pedestrian ticks the log holds in full (time and positions)."""
    return min(len(log.tick_time_s), len(log.ped_ticks))


def scene_bounds(log: EpisodeLog, margin_m: float = BOUNDS_MARGIN_M) -> np.ndarray:
    """``(2, 2)`` bounds: the log's, infinite sides replaced by the data's extent + ``margin_m``
    (a box of 10 m around the origin where the log has no finite point)."""
    bounds = np.asarray(log.bounds, dtype=np.float64).reshape(2, 2)
    if np.isfinite(bounds).all():
        return bounds
    n = physics_samples(log)
    pts = np.concatenate(
        [
            np.asarray(log.robot_pose, dtype=np.float64)[:n, :2].reshape(-1, 2),
            np.asarray(log.ped_positions, dtype=np.float64)[:n].reshape(-1, 2),
            np.asarray(log.start, dtype=np.float64).reshape(-1)[:2][None],
            np.asarray(log.goal, dtype=np.float64).reshape(-1)[:2][None],
        ]
    )
    pts = pts[np.isfinite(pts).all(axis=1)]
    extent = (
        np.stack([pts.min(0) - margin_m, pts.max(0) + margin_m])
        if len(pts)
        else np.array([[-5.0] * 2, [5.0] * 2])
    )
    return np.where(np.isfinite(bounds), bounds, extent)


def sigma_offsets(cov: np.ndarray, unit: np.ndarray) -> np.ndarray:
    """Offsets ``(M, H, Q, 2)`` from the mean of the 1-sigma contour of ``N(mean, cov (M, H, 2, 2))``
    at the unit-circle points ``unit (Q, 2)``: ``V sqrt(L) u`` (``k`` times them: the k-sigma one)."""
    vals, vecs = np.linalg.eigh(0.5 * (cov + np.swapaxes(cov, -1, -2)))
    axes = vecs * np.sqrt(np.clip(vals, 0.0, None))[..., None, :]  # (M, H, 2, 2), columns scaled
    # axes @ u for every circle point, broadcast (einsum is slower at these sizes)
    return axes[:, :, None, :, 0] * unit[:, 0, None] + axes[:, :, None, :, 1] * unit[:, 1, None]


def episode_frames(
    log: EpisodeLog,
    fps: float = DEFAULT_FPS,
    *,
    contacts: Sequence[ContactMark] = (),
    outcome: str = "",
) -> Frames:
    """One frame every ``1 / fps`` s of simulated time, from the first to the last physics sample;
    each shows the physics sample at or before its time and the latest plan and forecast.
    ``contacts`` are marked from their onset on; ``outcome`` (how it ended, in words) is shown in
    the title."""
    if not (math.isfinite(fps) and 0 < fps <= 120):
        raise ConfigError(f"video: fps must be in (0, 120], found {fps}")
    n = physics_samples(log)
    if n == 0:
        raise ConfigError(f"{log.scenario}: the episode has no physics sample to draw")
    time_s = np.asarray(log.time_s, dtype=np.float64)[:n]
    count = math.floor((time_s[-1] - time_s[0]) * fps + 1e-6) + 1
    times = time_s[0] + np.arange(count) / fps
    phys = np.clip(at_or_before(time_s, times), 0, n - 1)
    peds = np.asarray(log.ped_positions, dtype=np.float64)[:n][phys]
    handed_at = np.asarray(log.handed_over_at_s, dtype=np.float64).reshape(-1)
    handed = np.isfinite(handed_at)[None] & (handed_at[None] <= times[:, None] + TIME_EPS_S)
    n_ticks = tick_samples(log)
    ticks = np.asarray(log.ped_ticks, dtype=np.float64)[:n_ticks]
    k = at_or_before(np.asarray(log.tick_time_s, dtype=np.float64)[:n_ticks], times)
    p = peds.shape[1]
    history = np.full((count, p, HISTORY_TICKS, 2), np.nan)
    for f, kf in enumerate(k):
        if kf >= 0:
            window = ticks[max(0, kf - HISTORY_TICKS + 1) : kf + 1].transpose(1, 0, 2)
            history[f, :, HISTORY_TICKS - window.shape[1] :] = window
    n_ctrl = min(len(log.control_time_s), len(log.plans))
    c = at_or_before(np.asarray(log.control_time_s, dtype=np.float64)[:n_ctrl], times)
    fcs = [log.forecasts[i] if i < len(log.forecasts) else None for i in range(n_ctrl)]
    m = max((len(e[1].mean) for e in fcs if e is not None), default=0)
    h = max((e[1].mean.shape[1] for e in fcs if e is not None and len(e[1].mean)), default=0)
    nmax = max((len(pl.path) for pl in log.plans[:n_ctrl]), default=0)
    mean = np.full((count, m, h, 2), np.nan, dtype=np.float32)
    cov = np.full((count, m, h, 2, 2), np.nan, dtype=np.float32)
    plan = np.full((count, nmax, 2), np.nan, dtype=np.float32)
    status = np.full(count, -1, dtype=np.int8)
    for f, cf in enumerate(c):
        if cf < 0:
            continue
        entry = fcs[cf]
        if entry is not None and len(entry[1].mean):
            fm = entry[1].mean
            mean[f, : len(fm), : fm.shape[1]] = fm
            cov[f, : len(fm), : fm.shape[1]] = entry[1].cov
        pl = log.plans[cf]
        path = np.asarray(pl.path, dtype=np.float64).reshape(
            -1, np.asarray(pl.path).shape[-1] if len(pl.path) else 2
        )
        plan[f, : len(path)] = path[:, :2]
        status[f] = _STATUS.index(pl.status)
    title = " · ".join(x for x in (log.scenario, log.planner, log.predictor) if x) + f" · seed {log.seed}"
    return Frames(
        time_s=times - time_s[0],
        robot_pose=np.asarray(log.robot_pose, dtype=np.float64)[:n][phys],
        peds=peds.astype(np.float32),
        handed=handed,
        history=history.astype(np.float32),
        forecast_mean=mean,
        forecast_cov=cov,
        plan=plan,
        plan_status=status,
        bounds=scene_bounds(log),
        start=np.asarray(log.start, dtype=np.float64).reshape(2),
        goal=np.asarray(log.goal, dtype=np.float64).reshape(2),
        goal_tolerance_m=float(log.goal_tolerance_m),
        robot_radius_m=float(log.robot_radius_m),
        ped_radius_m=float(log.ped_radius_m),
        time_limit_s=float(log.time_limit_s),
        title=title,
        end_reason=log.end_reason,
        contact_time_s=np.array([c.time_s - time_s[0] for c in contacts], dtype=np.float64),
        contact_xy=np.array([(c.x, c.y) for c in contacts], dtype=np.float64).reshape(-1, 2),
        contact_label=np.array([c.label for c in contacts], dtype=str).reshape(-1),
        outcome=outcome,
        obstacles=obstacle_outlines(log),
        **_sensing_frames(log, c, n),
    )


def obstacle_outlines(log: EpisodeLog) -> np.ndarray:
    """The log's obstacle pieces as closed outlines ``(K, V, 2)``, NaN-padded to the longest."""
    outlines = log.obstacles.outlines()
    v = max((len(o) for o in outlines), default=0)
    out = np.full((len(outlines), v, 2), np.nan)
    for k, o in enumerate(outlines):
        out[k, : len(o)] = o
    return out


# -- the sensor ------------------------------------------------------------------------------------


def _sensing_frames(log: EpisodeLog, control: np.ndarray, n: int) -> dict[str, Any]:
    """The sensor's fields of :class:`Frames` for frames showing control steps ``control (F,)``
    (-1: none yet): its reach, and each frame's scan hits from where the robot stood at that step."""
    s = log.sensing
    if s is None or s.kind == "perfect":
        return {}
    out: dict[str, Any] = {"sensor_range_m": float(s.range_m), "sensor_fov_rad": float(s.fov_rad)}
    if s.scan_ranges_m is None or s.scan_angles_rad is None:
        return out
    control_t = np.asarray(log.control_time_s, dtype=np.float64)
    m = min(len(control_t), len(s.scan_ranges_m))  # a log cut short by an error may disagree
    ranges, control_t = np.asarray(s.scan_ranges_m, dtype=np.float64)[:m], control_t[:m]
    angles = np.asarray(s.scan_angles_rad, dtype=np.float64)
    phys = np.clip(at_or_before(np.asarray(log.time_s, dtype=np.float64)[:n], control_t), 0, n - 1)
    pose = np.asarray(log.robot_pose, dtype=np.float64)[:n][phys]  # (C, 3) where each scan was taken
    beam = pose[:, None, 2] + angles[None]
    hits = np.where(ranges < s.range_m, ranges, np.nan)
    xy = pose[:, None, :2] + hits[..., None] * np.stack([np.cos(beam), np.sin(beam)], -1)  # (C, B, 2)
    scan_xy = np.full((len(control), len(angles), 2), np.nan, dtype=np.float32)
    shown = (control >= 0) & (control < len(xy))
    scan_xy[shown] = xy[control[shown]]
    out["scan_xy"] = scan_xy
    return out


def fov_outline(pose: np.ndarray, range_m: float, fov_rad: float, points: int = 33) -> np.ndarray:
    """The field of view's outline ``(V, 2)`` from the robot at ``pose (3,)``: a closed wedge, or a
    circle for a full turn."""
    if fov_rad >= 2 * math.pi - 1e-9:
        theta = pose[2] + np.linspace(-math.pi, math.pi, points)
        return pose[:2] + range_m * np.stack([np.cos(theta), np.sin(theta)], -1)
    theta = pose[2] + np.linspace(-fov_rad / 2, fov_rad / 2, points)
    arc = pose[:2] + range_m * np.stack([np.cos(theta), np.sin(theta)], -1)
    return np.concatenate([pose[None, :2], arc, pose[None, :2]])


def frames_path(path: str | os.PathLike[str]) -> Path:
    """Where the frames of the recording or run result ``path`` are kept: beside it."""
    p = Path(path)
    return p.with_name(p.name.removesuffix(p.suffix) + FRAMES_SUFFIX)


def video_beside(path: str | os.PathLike[str], suffix: str = ".mp4") -> Path:
    """Where ``simcrowd render`` draws the recording, run result or frames file ``path`` when no
    video is named: beside it, under its name (``runs/x.json`` -> ``runs/x.mp4``)."""
    p = Path(path)
    stem = p.name.removesuffix(FRAMES_SUFFIX) if p.name.endswith(FRAMES_SUFFIX) else p.stem
    return p.with_name(stem + suffix)


def save_frames(frames: Frames, path: str | os.PathLike[str]) -> Path:
    """``frames`` as a compressed ``.npz`` (``load_frames`` reads it back)."""
    arrays = {f.name: np.asarray(getattr(frames, f.name)) for f in fields(Frames)}
    buf = io.BytesIO()  # a file object: numpy would append .npz to a name
    np.savez_compressed(buf, **arrays)  # type: ignore[arg-type]  # numpy's stub types **kwds badly
    return write_whole(path, buf.getvalue(), "episode frames")


def load_frames(path: str | os.PathLike[str]) -> Frames:
    """Frames saved by :func:`save_frames`; a missing or foreign file is one ConfigError line."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{path}: no saved frames here (written beside each run result and recording)")
    try:
        with np.load(path, allow_pickle=False) as z:
            # The contacts and the outcome came later: frames saved before load without them.
            kw: dict[str, Any] = {f.name: z[f.name] for f in fields(Frames) if f.name in z.files}
            missing = [f.name for f in fields(Frames) if f.name not in kw and f.name not in _LATER]
            if missing:
                raise KeyError(f"no {missing[0]}")
    except (OSError, ValueError, KeyError) as e:
        raise ConfigError(f"{path}: not a simcrowd frames file ({e})") from None
    for key in ("goal_tolerance_m", "robot_radius_m", "ped_radius_m", "time_limit_s", *_SENSOR_NUMBERS):
        if key in kw:
            kw[key] = float(kw[key])
    for key in ("title", "end_reason", "outcome"):
        if key in kw:
            kw[key] = str(kw[key])
    return Frames(**kw)


_SENSOR_NUMBERS = ("sensor_range_m", "sensor_fov_rad")
_LATER = (
    "contact_time_s",
    "contact_xy",
    "contact_label",
    "outcome",
    "obstacles",
    *_SENSOR_NUMBERS,
    "scan_xy",
)


class Renderer:
    """Draws frames of one episode onto an Agg canvas, ``size_px`` square; ``draw(i)`` gives the
    RGB image ``(size_px, size_px, 3) uint8`` of frame ``i``."""

    def __init__(self, frames: Frames, *, size_px: int = SIZE_PX, dpi: int = 100) -> None:
        from matplotlib.artist import Artist
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.collections import LineCollection, PolyCollection
        from matplotlib.figure import Figure
        from matplotlib.lines import Line2D
        from matplotlib.patches import Circle, Patch

        if size_px < 64 or size_px % 2:
            raise ConfigError(
                f"video: the frame size must be an even number of pixels >= 64, found {size_px}"
            )
        self.frames = frames
        self.size_px = size_px
        fig = Figure(figsize=(size_px / dpi, size_px / dpi), dpi=dpi)
        self.canvas = FigureCanvasAgg(fig)
        ax = fig.add_axes((0.1, 0.21, 0.86, 0.73))
        (x0, y0), (x1, y1) = frames.bounds
        span = max(x1 - x0, y1 - y0)
        cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
        ax.set_xlim(cx - span / 2, cx + span / 2)
        ax.set_ylim(cy - span / 2, cy + span / 2)
        ax.set_aspect("equal")
        ax.set_xlabel("x (m)", fontsize=8)
        ax.set_ylabel("y (m)", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.add_patch(
            Circle(tuple(frames.goal), frames.goal_tolerance_m, fill=False, color=GOAL_COLOR, linewidth=1.2)
        )
        ax.plot(*frames.goal, marker="*", markersize=14, color=GOAL_COLOR, linestyle="none", zorder=5)
        ax.plot(*frames.start, marker="o", markersize=5, color="#999999", linestyle="none")
        ax.plot([x0, x1, x1, x0, x0], [y0, y0, y1, y1, y0], color="#777777", linewidth=0.8)
        ax.set_title(frames.title + (f"\n{frames.outcome}" if frames.outcome else ""), fontsize=9)
        self._draw_obstacles(ax)
        theta = np.linspace(0, 2 * np.pi, _CIRCLE, endpoint=False)
        self._unit = np.stack([np.cos(theta), np.sin(theta)], axis=1)
        self.hist = LineCollection([], linewidths=0.8, zorder=2)
        self.ellipses = LineCollection([], colors=FORECAST_COLOR, linewidths=0.5, alpha=0.25, zorder=2)
        self.means = LineCollection([], colors=FORECAST_COLOR, linewidths=1.2, alpha=0.9, zorder=3)
        self.peds = PolyCollection([], edgecolors="none", zorder=4)
        self.ped_rims = PolyCollection([], facecolors="none", edgecolors="black", linewidths=1.4, zorder=4)
        self.robot = PolyCollection([], facecolors=ROBOT_COLOR, edgecolors="#103070", zorder=6)
        for c in (self.hist, self.ellipses, self.means, self.peds, self.ped_rims, self.robot):
            ax.add_collection(c)
        (self.trail,) = ax.plot([], [], color=ROBOT_COLOR, linewidth=1.0, alpha=0.6, zorder=3)
        (self.plan,) = ax.plot([], [], linewidth=2.0, zorder=5)
        (self.heading,) = ax.plot([], [], color="white", linewidth=2.0, zorder=7)
        # Contacts: a red ring and cross where each happened, numbered, from its onset on.
        self.contact_rings = LineCollection([], colors=CONTACT_COLOR, linewidths=2.0, zorder=9)
        ax.add_collection(self.contact_rings)
        (self.contact_marks,) = ax.plot(
            [], [], marker="X", markersize=9, color=CONTACT_COLOR, mec="white", ls="none", zorder=9
        )
        self.contact_numbers = [
            ax.text(x, y, f" {k + 1}", color=CONTACT_COLOR, fontsize=9, fontweight="bold", zorder=9,
                    va="bottom", ha="left", visible=False)
            for k, (x, y) in enumerate(frames.contact_xy)
        ]  # fmt: skip
        self.contact_text = ax.text(
            0.02, 0.03, "", transform=ax.transAxes, fontsize=9, va="bottom", color=CONTACT_COLOR,
            bbox={"facecolor": "white", "alpha": 0.85, "edgecolor": CONTACT_COLOR}, zorder=10,
        )  # fmt: skip
        self.clock = ax.text(
            0.02, 0.97, "", transform=ax.transAxes, fontsize=10, va="top", family="monospace",
            bbox={"facecolor": "white", "alpha": 0.8, "edgecolor": "none"}, zorder=8,
        )  # fmt: skip
        handles: list[Artist] = [
            Line2D([], [], marker="o", color=ROBOT_COLOR, linestyle="none", label="robot"),
            Line2D([], [], marker="o", color=PED_COLOR, linestyle="none", label="pedestrian"),
            Line2D([], [], marker="o", color=HANDED_COLOR, mec="black", ls="none", label="handed over"),
            Line2D([], [], color=FORECAST_COLOR, label="forecast mean, 2σ"),
            Line2D([], [], color=PLAN_COLORS[PlanStatus.SOLVED], linewidth=2, label="planned path"),
            Line2D([], [], marker="*", color=GOAL_COLOR, linestyle="none", markersize=10, label="goal"),
        ]
        if len(frames.obstacles):
            handles.append(Patch(facecolor=OBSTACLE_COLOR, edgecolor="none", label="obstacle"))
        if len(frames.contact_time_s):
            handles.append(
                Line2D([], [], marker="X", color=CONTACT_COLOR, mec="white", ls="none", label="contact")
            )
        handles += self._init_sensing(ax)
        fig.legend(handles=handles, loc="lower center", ncol=3, fontsize=7, frameon=False)  # off the scene
        self.ax = ax
        # Blitting: the static scene is drawn once, each frame restores it and draws only what moves.
        self.dynamic = [
            self.hist, self.ellipses, self.means, self.trail, self.plan, self.peds, self.ped_rims,
            self.robot, self.heading, self.clock, self.contact_rings, self.contact_marks,
            self.contact_text, *self.contact_numbers, *self.sensing_artists,
        ]  # fmt: skip
        for a in self.dynamic:
            a.set_animated(True)
        self.canvas.draw()
        self.background = self.canvas.copy_from_bbox(fig.bbox)

    def _draw_obstacles(self, ax: Any) -> None:
        """The static obstacles, filled, into the background drawn once."""
        from matplotlib.collections import PolyCollection

        polygons = [o[np.isfinite(o).all(axis=1)] for o in np.asarray(self.frames.obstacles)]
        if polygons:
            ax.add_collection(
                PolyCollection(
                    polygons, facecolors=OBSTACLE_COLOR, edgecolors=OBSTACLE_COLOR, linewidths=0.5, zorder=1
                )
            )

    def _draw_contacts(self, i: int) -> None:
        fr = self.frames
        t = fr.time_s[i]
        shown = np.flatnonzero(fr.contact_time_s <= t + TIME_EPS_S)  # every contact begun by now
        xy = fr.contact_xy[shown]
        self.contact_marks.set_data(xy[:, 0], xy[:, 1])
        rings = self._discs(xy, 2.0 * fr.robot_radius_m)
        self.contact_rings.set_segments(list(np.concatenate([rings, rings[:, :1]], axis=1)))  # closed
        for k, number in enumerate(self.contact_numbers):
            number.set_visible(bool(fr.contact_time_s[k] <= t + TIME_EPS_S))
        recent = [k for k in shown if t - fr.contact_time_s[k] <= CONTACT_SHOWN_S or i == fr.n_frames - 1]
        lines = [f"contact {k + 1} at {fr.contact_time_s[k]:.1f} s: {fr.contact_label[k]}" for k in recent]
        self.contact_text.set_text("\n".join(lines))
        self.contact_text.set_visible(bool(lines))

    def _init_sensing(self, ax: Any) -> list[Any]:
        """The field of view's outline and the scan's hits (none for the perfect sensor); returns
        their legend handles."""
        from matplotlib.lines import Line2D

        fr = self.frames
        self.sensing_artists: list[Any] = []
        if not fr.sensor_range_m > 0:
            return []
        (self.fov,) = ax.plot([], [], color=FOV_COLOR, linewidth=0.9, alpha=0.7, zorder=1)
        (self.scan,) = ax.plot([], [], marker=".", markersize=2.5, color=SCAN_COLOR, ls="none", zorder=3)
        self.sensing_artists = [self.fov, self.scan]
        handles = [Line2D([], [], color=FOV_COLOR, label="field of view")]
        if fr.scan_xy.size:
            handles.append(Line2D([], [], marker=".", color=SCAN_COLOR, ls="none", label="lidar hits"))
        return handles

    def _draw_sensing(self, i: int) -> None:
        fr = self.frames
        if not self.sensing_artists:
            return
        outline = fov_outline(fr.robot_pose[i].astype(np.float64), fr.sensor_range_m, fr.sensor_fov_rad)
        self.fov.set_data(outline[:, 0], outline[:, 1])
        if fr.scan_xy.size:
            xy = fr.scan_xy[i]
            xy = xy[np.isfinite(xy).all(axis=1)]
            self.scan.set_data(xy[:, 0], xy[:, 1])

    def _discs(self, centres: np.ndarray, radius: float) -> np.ndarray:
        return centres[:, None, :] + radius * self._unit[None]

    def draw(self, i: int) -> np.ndarray:
        fr = self.frames
        x, y, th = fr.robot_pose[i]
        self.robot.set_verts(list(self._discs(np.array([[x, y]]), fr.robot_radius_m)))
        r = fr.robot_radius_m
        self.heading.set_data([x, x + r * math.cos(th)], [y, y + r * math.sin(th)])
        trail = fr.robot_pose[: i + 1, :2]
        self.trail.set_data(trail[:, 0], trail[:, 1])
        present = np.flatnonzero(np.isfinite(fr.peds[i]).all(axis=1))
        handed = fr.handed[i, present]
        discs = self._discs(fr.peds[i, present].astype(np.float64), fr.ped_radius_m)
        self.peds.set_verts(list(discs))
        self.peds.set_facecolor([HANDED_COLOR if h else PED_COLOR for h in handed])
        self.ped_rims.set_verts(list(discs[handed]))
        hist = fr.history[i, present]
        self.hist.set_segments([h[np.isfinite(h).all(axis=1)] for h in hist])
        self.hist.set_colors([HANDED_COLOR if h else PED_COLOR for h in handed])
        mean, cov = fr.forecast_mean[i].astype(np.float64), fr.forecast_cov[i].astype(np.float64)
        ok = np.isfinite(mean).all(axis=(1, 2)) & np.isfinite(cov).all(axis=(1, 2, 3))
        mean, cov = mean[ok], cov[ok]
        self.means.set_segments(list(mean))
        if len(mean):
            ring = 2.0 * sigma_offsets(cov, self._unit) + mean[:, :, None]
            ring = np.concatenate([ring, ring[:, :, :1]], axis=2)  # closed
            self.ellipses.set_segments(list(ring.reshape(-1, ring.shape[2], 2)))
        else:
            self.ellipses.set_segments([])
        path = fr.plan[i]
        path = path[np.isfinite(path).all(axis=1)]
        self.plan.set_data(path[:, 0], path[:, 1])
        if fr.plan_status[i] >= 0:
            self.plan.set_color(PLAN_COLORS[_STATUS[int(fr.plan_status[i])]])
        text = f"t = {fr.time_s[i]:5.1f} s / {fr.time_limit_s:g} s"
        if i == fr.n_frames - 1:
            text += "\n" + textwrap.fill(f"end: {fr.outcome or fr.end_reason}", 44, subsequent_indent="     ")
        self.clock.set_text(text)
        self._draw_contacts(i)
        self._draw_sensing(i)
        self.canvas.restore_region(self.background)
        for a in self.dynamic:
            self.ax.draw_artist(a)
        return np.asarray(self.canvas.buffer_rgba())[..., :3].copy()


def render_frames(frames: Frames, *, size_px: int = SIZE_PX) -> list[np.ndarray]:
    """Every frame as an RGB image."""
    r = Renderer(frames, size_px=size_px)
    return [r.draw(i) for i in range(frames.n_frames)]


def check_video_path(path: str | os.PathLike[str]) -> Path:
    """``path`` if it ends in .mp4 or .gif and a file can be written there now (``/proc/x.mp4``
    fails here, before the episode it would show); ConfigError otherwise."""
    return check_output_path(path, "video", suffixes=VIDEO_SUFFIXES)


def write_video(
    episode: EpisodeLog | Frames,
    path: str | os.PathLike[str],
    *,
    fps: float = DEFAULT_FPS,
    size_px: int = SIZE_PX,
    speed: float = 1.0,
) -> int:
    """Draw ``episode`` (a log, or saved frames) and encode it to ``path`` (.mp4 or .gif); returns
    the frames written. ``fps``: frames per second of simulated time (for a log); ``speed``: playback
    speed (2 plays twice as fast as real time)."""
    path = check_video_path(path)
    if not (math.isfinite(speed) and speed > 0):
        raise ConfigError(f"video: speed must be a positive number, found {speed}")
    frames = episode_frames(episode, fps) if isinstance(episode, EpisodeLog) else episode
    step = float(np.median(np.diff(frames.time_s))) if frames.n_frames > 1 else 1.0 / fps
    play_fps = speed / step if step > 0 else fps
    renderer = Renderer(frames, size_px=size_px)
    # Encoded beside the name and renamed when whole: a full disk leaves no truncated video, and
    # ffmpeg's many-line complaint becomes one line naming the file.
    partial = partial_path(path)
    try:
        n = _encode(frames, renderer, partial, play_fps, size_px)
        os.replace(partial, path)
    except (OSError, RuntimeError) as e:
        partial.unlink(missing_ok=True)
        lines = [ln.strip() for ln in str(e).splitlines() if ln.strip()] or [type(e).__name__]
        why = next((ln for ln in lines if "No space left" in ln), lines[0])  # ffmpeg's own reason
        raise StorageError(f"{path}: cannot write the video ({why}); no partial file was kept") from None
    return n


def _encode(frames: Frames, renderer: Renderer, path: Path, play_fps: float, size_px: int) -> int:
    if path.suffix.lower() == ".gif":
        from PIL import Image

        images = [Image.fromarray(renderer.draw(i)).quantize(colors=64) for i in range(frames.n_frames)]
        images[0].save(
            path,
            save_all=True,
            append_images=images[1:],
            duration=round(1000 / play_fps),
            loop=0,
            optimize=True,
        )
        return len(images)
    import imageio_ffmpeg

    writer = imageio_ffmpeg.write_frames(
        str(path), (size_px, size_px), fps=play_fps, codec="libx264", pix_fmt_out="yuv420p", quality=6,
        macro_block_size=2, ffmpeg_log_level="error",
    )  # fmt: skip
    writer.send(None)  # start ffmpeg
    try:
        for i in range(frames.n_frames):
            writer.send(np.ascontiguousarray(renderer.draw(i)))
    finally:
        writer.close()
    return frames.n_frames


def count_video_frames(path: str | os.PathLike[str]) -> int:
    """Frames in a video file, decoded (mp4 by ffmpeg, gif by Pillow): what a player would show."""
    path = Path(path)
    if path.suffix.lower() == ".gif":
        from PIL import Image

        with Image.open(path) as im:
            return int(getattr(im, "n_frames", 1))
    import imageio_ffmpeg

    reader = imageio_ffmpeg.read_frames(str(path))
    next(reader)  # the metadata
    return sum(1 for _ in reader)
