"""Rerun recordings of an episode: a top-down 3-D scene (z = 0) on one ``sim_time`` timeline.

``write_recording(log, "out.rrd")`` writes a ``.rrd`` file to open with ``rerun out.rrd``. Rerun is
imported only inside it, so importing this module costs nothing where no recording is made.

Entity tree (world frame, metres; 3-D archetypes with z = 0 so the viewer shows a floor grid):

static
    ``world``                     ViewCoordinates RIGHT_HAND_Z_UP
    ``world/floor``               Boxes3D, solid, the scene bounds (given or derived from the data)
    ``world/bounds``              LineStrips3D, the bounds' outline
    ``world/start``               Points3D, labelled
    ``world/goal``                Points3D, labelled; ``world/goal/tolerance`` LineStrips3D circle
    ``world/obstacles``           LineStrips3D, each obstacle piece's outline at z = 0, labelled
                                  ``obstacles[i] (kind)`` (when the scene has obstacles)
    ``world/obstacles/solid``     Boxes3D (rectangles: boxes, wall segments) and
                                  ``world/obstacles/pillars`` Cylinders3D (circles), solid,
                                  ``OBSTACLE_DRAW_HEIGHT_M`` tall
    ``episode``                   TextDocument (markdown): name, end reason, durations, counts
    ``episode/metrics``           TextDocument (markdown table), when ``metrics`` is given
per frame
    ``world/robot``               Points3D, the robot's centre
    ``world/robot/heading``       Arrows3D
    ``world/robot/footprint``     LineStrips3D, circle of ``robot_radius_m``
    ``world/robot/trail``         LineStrips3D, the robot's positions at the frames so far (thinned
                                  to ``TRAIL_MAX_POINTS``)
    ``world/peds``                Points3D of ``ped_radius_m``, the pedestrians present; labels
                                  ``ped <id>``, class ids = pedestrian ids, one colour per pedestrian,
                                  handed-over ones (Social-PEC) in ``HANDED_OVER_COLOR``
    ``world/peds/history``        LineStrips3D, last 8 positions at 0.4 s of each present pedestrian
    ``world/forecast/mean``       LineStrips3D, one per forecast pedestrian: present, then H means
    ``world/forecast/sigma1``     LineStrips3D, 1-sigma ellipses, M*H of ``ELLIPSE_POINTS`` points
    ``world/forecast/sigma2``     LineStrips3D, 2-sigma ellipses
    ``world/plan``                LineStrips3D, the planned path, labelled with the plan status
    ``world/robot/fov``           LineStrips3D, the sensor's field of view (fov and lidar sensors)
    ``world/scan``                Points3D, where the latest lidar scan's beams hit (lidar)
per control step (columns)
    ``plan/status``               TextLog, status and message, level WARN/ERROR for fallbacks
    ``plan/solve_time_ms``        Scalars
    ``episode/end``               TextLog at the last physics time: the end reason
per caller series (columns)
    ``metrics/<name>``            Scalars (a "/" in a name nests entities)

Entities that are empty at a frame (no pedestrian, no forecast, empty plan) are logged empty, so
the viewer does not keep showing the previous frame's data.
"""

from __future__ import annotations

import math
import os
import uuid
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from simcrowd.core.errors import ConfigError
from simcrowd.core.paths import write_whole
from simcrowd.core.timebase import TIME_EPS_S, at_or_before
from simcrowd.core.types import EpisodeLog, Forecast, PlanStatus
from simcrowd.viz.video import fov_outline, physics_samples, scene_bounds, sigma_offsets, tick_samples

if TYPE_CHECKING:
    import rerun as rr

APPLICATION_ID = "simcrowd"
TIMELINE = "sim_time"
HISTORY_STEPS = 8  # pedestrian history shown, in 0.4 s ticks (what the predictors observe)
ELLIPSE_POINTS = 25  # closed strip: 24 segments
CIRCLE_POINTS = 49
TRAIL_MAX_POINTS = 1000  # the robot trail is thinned beyond this many frames

ROBOT_COLOR = (40, 110, 255, 255)
HANDED_OVER_COLOR = (235, 40, 160, 255)
GOAL_COLOR = (30, 190, 80, 255)
START_COLOR = (150, 150, 150, 255)
FLOOR_COLOR = (225, 225, 220, 255)
BOUNDS_COLOR = (90, 90, 90, 255)
OBSTACLE_COLOR = (120, 95, 70, 255)
OBSTACLE_OUTLINE_COLOR = (60, 45, 30, 255)
# Lower than the physical walls, so an oblique view still shows the people beside them.
OBSTACLE_DRAW_HEIGHT_M = 0.5
SENSOR_COLOR = (90, 140, 90, 200)
SCAN_COLOR = (210, 30, 100, 255)
_HANDED_PACKED = np.uint32(int.from_bytes(bytes(HANDED_OVER_COLOR), "big"))  # as 0xRRGGBBAA
_PLAN_COLORS = {
    PlanStatus.SOLVED: (20, 170, 220, 255),
    PlanStatus.INACCURATE: (230, 180, 20, 255),
    PlanStatus.FALLBACK_PREVIOUS: (240, 120, 20, 255),
    PlanStatus.FALLBACK_BRAKE: (220, 30, 30, 255),
}
_PLAN_LEVELS = {
    PlanStatus.SOLVED: "INFO",
    PlanStatus.INACCURATE: "WARN",
    PlanStatus.FALLBACK_PREVIOUS: "WARN",
    PlanStatus.FALLBACK_BRAKE: "ERROR",
}
_FLOOR_Z = -0.02  # floor top below z = 0 so lines drawn at z = 0 do not flicker into it


def viewer_command(path: str | os.PathLike[str]) -> str:
    """A shell command that opens ``path`` in the rerun viewer, without an activated venv: the
    ``rerun`` script beside this interpreter, else ``python -m rerun`` with this interpreter."""
    import shlex
    import sys

    exe = Path(sys.executable)
    script = exe.parent / "rerun"
    cmd = [str(script)] if script.is_file() else [str(exe), "-m", "rerun"]
    return shlex.join([*cmd, str(path)])


def recording_id(scenario: str, planner: str = "", predictor: str = "", seed: int = 0) -> str:
    """The recording id of an episode: a UUID derived from scenario, planner, predictor and seed.

    The same episode gives the same id (the viewer merges files that share one); different
    planners, predictors or seeds on one scenario stay separate recordings.
    """
    key = f"simcrowd/simulation/episode/{scenario}" + (
        f"/{planner}/{predictor}/{seed}" if planner or predictor else ""
    )
    return str(uuid.uuid5(uuid.NAMESPACE_URL, key))


@dataclass(frozen=True)
class _Frames:
    """Which samples each frame shows: ``times_s (F,)``; indices ``(F,)`` into the physics samples,
    the control steps and the pedestrian ticks, -1 where none is at or before the frame yet."""

    times_s: np.ndarray
    physics: np.ndarray
    control: np.ndarray
    tick: np.ndarray


def write_recording(
    log: EpisodeLog,
    path: str | os.PathLike[str],
    *,
    series: Mapping[str, tuple[np.ndarray, np.ndarray]] | None = None,
    metrics: Mapping[str, float] | None = None,
    frame_dt_s: float | None = None,
) -> int:
    """Write ``log`` as a rerun recording to ``path`` (a ``.rrd`` file) and return the frames written.

    Frames: one per control step, at ``log.control_time_s``, unless ``frame_dt_s`` (seconds) is
    given: then one every ``frame_dt_s`` from the first to the last physics sample. Each frame shows
    the physics sample at or before its time and the latest plan and forecast at or before it.
    A partial log (a run that stopped on an error) records what it has: arrays of one rate are cut
    to their common length, control steps without a plan or forecast show none.

    ``series`` maps a name to ``(times_s (N,), values (N,) or (N, k))``, logged as scalars under
    ``metrics/<name>``; ``metrics`` maps a name to a number, shown as a markdown table.

    Raises ConfigError when ``path``'s directory does not exist, ``frame_dt_s`` is not a positive
    number, a series is malformed, or rerun logging is switched off (``RERUN=off``).
    """
    path = Path(path)
    if not path.parent.is_dir():
        raise ConfigError(f"write_recording: directory {str(path.parent)!r} of {str(path)!r} does not exist")
    if path.is_dir():
        raise ConfigError(f"write_recording: {str(path)!r} is a directory, expected a .rrd file path")
    if frame_dt_s is not None and not (math.isfinite(frame_dt_s) and frame_dt_s > 0):
        raise ConfigError(
            f"write_recording: frame_dt_s must be a positive number of seconds, got {frame_dt_s}"
        )
    checked_series = _check_series(series or {})
    frames = _plan_frames(log, frame_dt_s)

    import rerun as rr  # lazily: importing rerun is slow and only recording needs it

    rec = rr.RecordingStream(
        APPLICATION_ID, recording_id=recording_id(log.scenario, log.planner, log.predictor, log.seed)
    )
    if not rr.is_enabled(rec):
        raise ConfigError("write_recording: rerun logging is disabled (the RERUN environment variable)")
    rec.set_log_time_enabled(False)  # sim_time is the only timeline
    # Into memory, then written here: rerun's own file sink fails on a full disk in a thread of its
    # own ("File-writer thread shut down prematurely") and leaves a truncated file with no error.
    memory = rec.memory_recording()
    try:
        rec.send_recording_name(log.scenario)
        _log_static(rec, log, metrics)
        _log_obstacles(rec, log)
        _log_frames(rec, log, frames)
        _log_sensing(rec, log, frames)
        _log_control_columns(rec, log)
        for name, (times, values) in checked_series.items():
            _send_scalars(rec, "metrics/" + _entity_path(name), times, values)
    finally:
        rec.flush()
        data = memory.drain_as_bytes()
        rec.disconnect()
    write_whole(path, data, "recording")
    return len(frames.times_s)


# -- frames ------------------------------------------------------------------------------------


def _plan_frames(log: EpisodeLog, frame_dt_s: float | None) -> _Frames:
    n = physics_samples(log)
    time_s = np.asarray(log.time_s, dtype=np.float64)[:n]
    if n == 0:  # nothing was simulated: only the static scene
        times = np.zeros(0)
    elif frame_dt_s is None:
        times = np.asarray(log.control_time_s, dtype=np.float64).reshape(-1)
    else:
        count = math.floor((time_s[-1] - time_s[0]) / frame_dt_s + 1e-6) + 1
        times = time_s[0] + frame_dt_s * np.arange(count)
    physics = np.clip(at_or_before(time_s, times), 0, max(n - 1, 0))
    control = at_or_before(np.asarray(log.control_time_s, dtype=np.float64).reshape(-1), times)
    tick = at_or_before(np.asarray(log.tick_time_s, dtype=np.float64)[: tick_samples(log)], times)
    return _Frames(times, physics, control, tick)


def _log_frames(rec: rr.RecordingStream, log: EpisodeLog, frames: _Frames) -> None:
    import rerun as rr

    n_phys = physics_samples(log)
    if len(frames.times_s) == 0:
        return
    robot_pose = np.asarray(log.robot_pose, dtype=np.float64)[:n_phys, :3]
    peds = np.asarray(log.ped_positions, dtype=np.float64)[:n_phys]
    ticks = np.asarray(log.ped_ticks, dtype=np.float64)[: tick_samples(log)]
    ped_ids = np.asarray(log.ped_ids).reshape(-1)
    handed_at = np.asarray(log.handed_over_at_s, dtype=np.float64).reshape(-1)
    column_of = {int(pid): j for j, pid in enumerate(ped_ids)}
    colors = _id_colors(ped_ids)
    labels = np.array([f"ped {int(p)}" for p in ped_ids], dtype=object)
    labels_handed = np.array([f"ped {int(p)} (Social-PEC)" for p in ped_ids], dtype=object)
    class_ids = ped_ids.astype(np.int64) if _fits_class_ids(ped_ids) else None
    footprint = _circle(log.robot_radius_m, CIRCLE_POINTS)
    arrow_len = max(1.5 * log.robot_radius_m, 0.3)
    control_time = np.asarray(log.control_time_s, dtype=np.float64).reshape(-1)
    control_physics = np.clip(at_or_before(np.asarray(log.time_s)[:n_phys], control_time), 0, n_phys - 1)
    empty_strips = np.zeros((0, 2, 3), dtype=np.float32)
    cached_control, forecast_geometry = -2, None

    for f, t in enumerate(frames.times_s):
        rec.set_time(TIMELINE, duration=float(t))
        i = int(frames.physics[f])
        if np.isfinite(robot_pose[i]).all():
            x, y, th = robot_pose[i]
            rec.log("world/robot", rr.Points3D([[x, y, 0.0]], radii=0.05, colors=[ROBOT_COLOR]))
            vector = [arrow_len * math.cos(th), arrow_len * math.sin(th), 0.0]
            rec.log(
                "world/robot/heading",
                rr.Arrows3D(origins=[[x, y, 0.0]], vectors=[vector], colors=[ROBOT_COLOR]),
            )
            circle = _xyz(footprint + robot_pose[i, :2])
            rec.log("world/robot/footprint", rr.LineStrips3D([circle], colors=[ROBOT_COLOR]))
        else:  # a diverged simulation: show no robot rather than NaNs
            rec.log("world/robot", rr.Points3D(np.zeros((0, 3), np.float32)))
            rec.log("world/robot/heading", rr.Arrows3D(vectors=np.zeros((0, 3), np.float32)))
            rec.log("world/robot/footprint", rr.LineStrips3D(empty_strips))
        past = frames.physics[: f + 1]
        if len(past) > TRAIL_MAX_POINTS:  # bounded, so a fine frame_dt_s stays linear in frames
            past = past[np.linspace(0, f, TRAIL_MAX_POINTS).astype(np.int64)]
        trail = robot_pose[past, :2]
        trail = trail[np.isfinite(trail).all(axis=1)]
        rec.log(
            "world/robot/trail",
            rr.LineStrips3D([_xyz(trail)] if len(trail) >= 2 else empty_strips, colors=[ROBOT_COLOR]),
        )

        # pedestrians present now; the handed-over ones in their own colour
        present = np.flatnonzero(np.isfinite(peds[i]).all(axis=1))
        handed = np.isfinite(handed_at[present]) & (handed_at[present] <= t + TIME_EPS_S)
        ped_colors = np.where(handed, _HANDED_PACKED, colors[present])
        rec.log(
            "world/peds",
            rr.Points3D(
                _xyz(peds[i, present]),
                radii=log.ped_radius_m,
                colors=ped_colors,
                labels=list(np.where(handed, labels_handed[present], labels[present])),
                class_ids=None if class_ids is None else class_ids[present],
            ),
        )
        strips, strip_colors = _histories(ticks, int(frames.tick[f]), present, ped_colors)
        rec.log("world/peds/history", rr.LineStrips3D(strips, colors=strip_colors, radii=0.02))

        # the latest forecast and plan; recomputed only when a new control step is reached
        c = int(frames.control[f])
        if c != cached_control:
            cached_control = c
            entry = log.forecasts[c] if 0 <= c < len(log.forecasts) else None
            forecast_geometry = None
            if entry is not None:
                present_c = peds[control_physics[c]]
                forecast_geometry = _forecast_geometry(
                    entry[0], entry[1], present_c, column_of, colors, handed_at, float(control_time[c])
                )
        if forecast_geometry is None:
            for name in ("mean", "sigma1", "sigma2"):
                rec.log(f"world/forecast/{name}", rr.LineStrips3D(empty_strips))
        else:
            mean, mean_colors, sigma1, sigma2, ellipse_colors = forecast_geometry
            rec.log("world/forecast/mean", rr.LineStrips3D(mean, colors=mean_colors, radii=0.015))
            rec.log("world/forecast/sigma1", rr.LineStrips3D(sigma1, colors=ellipse_colors[0]))
            rec.log("world/forecast/sigma2", rr.LineStrips3D(sigma2, colors=ellipse_colors[1]))
        plan = log.plans[c] if 0 <= c < len(log.plans) else None
        path = np.asarray(plan.path, dtype=np.float64) if plan is not None else np.zeros((0, 2))
        if plan is not None and path.ndim == 2 and len(path) >= 2 and np.isfinite(path).all():
            rec.log(
                "world/plan",
                rr.LineStrips3D(
                    [_xyz(path[:, :2])],
                    colors=[_PLAN_COLORS[plan.status]],
                    labels=[plan.status.value],
                    radii=0.025,
                ),
            )
        else:
            rec.log("world/plan", rr.LineStrips3D(empty_strips))


def _log_sensing(rec: rr.RecordingStream, log: EpisodeLog, frames: _Frames) -> None:
    """The sensor's field of view around the robot and the latest scan's hits, per frame; nothing
    for the perfect sensor, which has no field of view to show."""
    import rerun as rr

    s = log.sensing
    n_phys = physics_samples(log)
    if s is None or s.kind == "perfect" or len(frames.times_s) == 0:
        return
    pose = np.asarray(log.robot_pose, dtype=np.float64)[:n_phys, :3]
    control_t = np.asarray(log.control_time_s, dtype=np.float64).reshape(-1)
    scan_phys = np.clip(at_or_before(np.asarray(log.time_s)[:n_phys], control_t), 0, n_phys - 1)
    ranges = None if s.scan_ranges_m is None else np.asarray(s.scan_ranges_m, dtype=np.float64)
    angles = None if s.scan_angles_rad is None else np.asarray(s.scan_angles_rad, dtype=np.float64)
    for f, t in enumerate(frames.times_s):
        rec.set_time(TIMELINE, duration=float(t))
        p = pose[int(frames.physics[f])]
        if np.isfinite(p).all():
            outline = _xyz(fov_outline(p, s.range_m, s.fov_rad))
            rec.log("world/robot/fov", rr.LineStrips3D([outline], colors=[SENSOR_COLOR], radii=0.01))
        if ranges is None or angles is None:
            continue
        c = int(frames.control[f])
        if not 0 <= c < len(ranges):
            rec.log("world/scan", rr.Points3D(np.zeros((0, 3), np.float32)))
            continue
        at = pose[scan_phys[c]]
        hit = ranges[c] < s.range_m
        beam = at[2] + angles[hit]
        xy = at[:2] + ranges[c, hit, None] * np.stack([np.cos(beam), np.sin(beam)], -1)
        rec.log("world/scan", rr.Points3D(_xyz(xy), radii=0.03, colors=[SCAN_COLOR]))


def _histories(
    ticks: np.ndarray, k: int, present: np.ndarray, ped_colors: np.ndarray
) -> tuple[list[np.ndarray] | np.ndarray, np.ndarray]:
    """Line strips of the last ``HISTORY_STEPS`` ticks up to tick ``k`` of the ``present`` columns."""
    if k < 0 or len(present) == 0:
        return np.zeros((0, 2, 3), np.float32), np.zeros(0, np.uint32)
    window = ticks[max(0, k - HISTORY_STEPS + 1) : k + 1, present]  # (L, Mp, 2)
    finite = np.isfinite(window).all(axis=2)
    if finite.all():  # the usual case: one (Mp, L, 3) array, rerun's fast path
        if len(window) < 2:
            return np.zeros((0, 2, 3), np.float32), np.zeros(0, np.uint32)
        return _xyz(window.transpose(1, 0, 2)), ped_colors
    keep = np.flatnonzero(finite.sum(axis=0) >= 2)
    return [_xyz(window[finite[:, j], j]) for j in keep], ped_colors[keep]


def _forecast_geometry(
    ids: np.ndarray,
    forecast: Forecast,
    present: np.ndarray,
    column_of: dict[int, int],
    colors: np.ndarray,
    handed_at: np.ndarray,
    t: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, tuple[np.ndarray, np.ndarray]] | None:
    """Mean strips ``(M, H+1, 3)`` and 1-, 2-sigma ellipse strips ``(M*H, ELLIPSE_POINTS, 3)``.

    ``present (P, 2)`` are all pedestrians' positions at the forecast's control step; a forecast
    pedestrian without one starts its mean strip at its first predicted step.
    """
    mean = np.asarray(forecast.mean, dtype=np.float64)
    cov = np.asarray(forecast.cov, dtype=np.float64)
    ids = np.asarray(ids).reshape(-1)
    ok = np.isfinite(mean).all(axis=(1, 2)) & np.isfinite(cov).all(axis=(1, 2, 3))  # drop broken rows
    mean, cov, ids = mean[ok], cov[ok], ids[ok]
    if mean.shape[0] == 0 or mean.shape[1] == 0:
        return None
    cols = np.array([column_of.get(int(p), -1) for p in ids])
    known = cols >= 0
    start = mean[:, 0].copy()
    if known.any():
        at = present[cols[known]]
        start[known] = np.where(np.isfinite(at), at, start[known])
    mean_strips = _xyz(np.concatenate([start[:, None], mean], axis=1))

    base = np.where(known, colors[np.maximum(cols, 0)], _id_colors(ids))
    handed = known & (
        np.isfinite(handed_at[np.maximum(cols, 0)]) & (handed_at[np.maximum(cols, 0)] <= t + TIME_EPS_S)
    )
    base = np.where(handed, _HANDED_PACKED, base)

    theta = np.linspace(0.0, 2.0 * np.pi, ELLIPSE_POINTS)
    offsets = sigma_offsets(cov, np.stack([np.cos(theta), np.sin(theta)], axis=1))  # (M, H, Q, 2)
    m, h = mean.shape[:2]
    sigma1 = _xyz((mean[:, :, None] + offsets).reshape(m * h, ELLIPSE_POINTS, 2))
    sigma2 = _xyz((mean[:, :, None] + 2.0 * offsets).reshape(m * h, ELLIPSE_POINTS, 2))
    rgb = np.repeat(base, h) & np.uint32(0xFFFFFF00)
    return mean_strips, base, sigma1, sigma2, (rgb | np.uint32(170), rgb | np.uint32(80))  # 2-sigma fainter


# -- static and columns ------------------------------------------------------------------------


def _log_static(rec: rr.RecordingStream, log: EpisodeLog, metrics: Mapping[str, float] | None) -> None:
    import rerun as rr

    (xmin, ymin), (xmax, ymax) = scene_bounds(log)
    derived = not np.isfinite(np.asarray(log.bounds, dtype=np.float64)).all()
    rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    rec.log(
        "world/floor",
        rr.Boxes3D(
            centers=[[(xmin + xmax) / 2, (ymin + ymax) / 2, _FLOOR_Z - 0.005]],
            half_sizes=[[(xmax - xmin) / 2, (ymax - ymin) / 2, 0.005]],
            colors=[FLOOR_COLOR],
            fill_mode=rr.components.FillMode.Solid,
        ),
        static=True,
    )
    corners = np.array([[xmin, ymin], [xmax, ymin], [xmax, ymax], [xmin, ymax], [xmin, ymin]])
    rec.log(
        "world/bounds",
        rr.LineStrips3D(
            [_xyz(corners)], colors=[BOUNDS_COLOR], labels=["bounds (derived)" if derived else "bounds"]
        ),
        static=True,
    )
    start = np.asarray(log.start, dtype=np.float64).reshape(-1)[:2]
    goal = np.asarray(log.goal, dtype=np.float64).reshape(-1)[:2]
    rec.log(
        "world/start",
        rr.Points3D(_xyz(start[None]), radii=0.08, colors=[START_COLOR], labels=["start"]),
        static=True,
    )
    rec.log(
        "world/goal",
        rr.Points3D(_xyz(goal[None]), radii=0.08, colors=[GOAL_COLOR], labels=["goal"]),
        static=True,
    )
    rec.log(
        "world/goal/tolerance",
        rr.LineStrips3D([_xyz(goal + _circle(log.goal_tolerance_m, CIRCLE_POINTS))], colors=[GOAL_COLOR]),
        static=True,
    )
    rec.log(
        "episode",
        rr.TextDocument(_episode_markdown(log, derived), media_type=rr.MediaType.MARKDOWN),
        static=True,
    )
    if metrics:
        rows = "".join(f"| {_md_cell(k)} | {_format_number(v)} |\n" for k, v in metrics.items())
        text = f"| metric | value |\n|---|---|\n{rows}"
        rec.log("episode/metrics", rr.TextDocument(text, media_type=rr.MediaType.MARKDOWN), static=True)


def _log_obstacles(rec: rr.RecordingStream, log: EpisodeLog) -> None:
    """The scene's static obstacles, once: outlines on the floor and solid shapes above them."""
    import rerun as rr

    omap = log.obstacles
    if not omap:
        return
    kinds = [ob.kind for ob in omap.obstacles]
    labels = [f"obstacles[{int(i)}] ({kinds[int(i)]})" for i in omap.piece_of]
    rec.log(
        "world/obstacles",
        rr.LineStrips3D([_xyz(o) for o in omap.outlines()], colors=[OBSTACLE_OUTLINE_COLOR], labels=labels),
        static=True,
    )
    half_h = OBSTACLE_DRAW_HEIGHT_M / 2
    n_rect = len(omap.rect_yaw)
    if n_rect:
        centers = np.zeros((n_rect, 3), dtype=np.float32)
        centers[:, :2], centers[:, 2] = omap.rect_center, half_h
        half = np.full((n_rect, 3), half_h, dtype=np.float32)
        half[:, :2] = omap.rect_half
        rec.log(
            "world/obstacles/solid",
            rr.Boxes3D(
                centers=centers,
                half_sizes=half,
                rotation_axis_angles=[
                    rr.RotationAxisAngle(axis=[0, 0, 1], radians=float(y)) for y in omap.rect_yaw
                ],
                colors=[OBSTACLE_COLOR],
                fill_mode=rr.components.FillMode.Solid,
                labels=labels[:n_rect],
                show_labels=False,
            ),
            static=True,
        )
    if len(omap.circle_radius):
        centers = np.zeros((len(omap.circle_radius), 3), dtype=np.float32)
        centers[:, :2], centers[:, 2] = omap.circle_center, half_h
        rec.log(
            "world/obstacles/pillars",
            rr.Cylinders3D(
                lengths=np.full(len(omap.circle_radius), OBSTACLE_DRAW_HEIGHT_M, dtype=np.float32),
                radii=omap.circle_radius.astype(np.float32),
                centers=centers,
                colors=[OBSTACLE_COLOR],
                fill_mode=rr.components.FillMode.Solid,
                labels=labels[n_rect:],
                show_labels=False,
            ),
            static=True,
        )


def _log_control_columns(rec: rr.RecordingStream, log: EpisodeLog) -> None:
    """Plan status and solve time per control step, and the end reason, sent as columns."""
    import rerun as rr

    n = min(len(log.control_time_s), len(log.plans))
    if n:
        times = np.asarray(log.control_time_s, dtype=np.float64)[:n]
        plans = log.plans[:n]
        text = [
            f"{p.status.value}: {p.status.message}; solve {1e3 * p.solve_time_s:.1f} ms, "
            f"max slack {p.max_slack_m:.3g} m"
            for p in plans
        ]
        rec.send_columns(
            "plan/status",
            indexes=[rr.TimeColumn(TIMELINE, duration=times)],
            columns=rr.TextLog.columns(text=text, level=[_PLAN_LEVELS[p.status] for p in plans]),
        )
        _send_scalars(rec, "plan/solve_time_ms", times, np.array([1e3 * p.solve_time_s for p in plans]))
    n_phys = physics_samples(log)
    end_time = float(log.time_s[n_phys - 1]) if n_phys else 0.0
    rec.set_time(TIMELINE, duration=end_time)
    level = "ERROR" if log.end_reason.startswith("error") else "INFO"
    rec.log("episode/end", rr.TextLog(f"end: {log.end_reason}", level=level))


def _send_scalars(rec: rr.RecordingStream, entity: str, times: np.ndarray, values: np.ndarray) -> None:
    import rerun as rr

    columns = rr.Scalars.columns(scalars=values.reshape(-1))
    if values.ndim == 2:  # k series on one entity: k scalars per row
        columns = columns.partition(np.full(len(values), values.shape[1]))
    rec.send_columns(entity, indexes=[rr.TimeColumn(TIMELINE, duration=times)], columns=columns)


def _check_series(
    series: Mapping[str, tuple[np.ndarray, np.ndarray]],
) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    out = {}
    for name, pair in series.items():
        if not name or not isinstance(pair, tuple) or len(pair) != 2:
            raise ConfigError(f"series {name!r}: expected a non-empty name and (times_s, values)")
        times = np.asarray(pair[0], dtype=np.float64)
        values = np.asarray(pair[1], dtype=np.float64)
        if times.ndim != 1 or values.ndim not in (1, 2) or len(values) != len(times):
            raise ConfigError(
                f"series {name!r}: expected times (N,) and values (N,) or (N, k), "
                f"found {times.shape} and {values.shape}"
            )
        if not np.isfinite(times).all():
            raise ConfigError(f"series {name!r}: NaN or infinite time")
        out[name] = (times, values)
    return out


# -- helpers -----------------------------------------------------------------------------------


def _episode_markdown(log: EpisodeLog, derived_bounds: bool) -> str:
    n_phys = physics_samples(log)
    duration = float(log.time_s[n_phys - 1]) if n_phys else 0.0
    handed = int(np.isfinite(np.asarray(log.handed_over_at_s, dtype=np.float64)).sum())
    return (
        f"# {_md_cell(log.scenario)}\n\n"
        f"- planner **{_md_cell(log.planner or '?')}**, predictor **{_md_cell(log.predictor or '?')}**, "
        f"seed {log.seed}\n"
        f"- end: **{_md_cell(log.end_reason)}**\n"
        f"- simulated {duration:.2f} s of a {log.time_limit_s:g} s limit; physics dt {log.physics_dt_s:g} s\n"
        f"- control steps: {len(log.control_time_s)} ({len(log.plans)} plans)\n"
        f"- pedestrians: {len(log.ped_ids)}, {handed} handed over to Social-PEC\n"
        f"- robot radius {log.robot_radius_m:g} m, pedestrian radius {log.ped_radius_m:g} m, "
        f"goal tolerance {log.goal_tolerance_m:g} m\n"
        f"- bounds: {'derived from the data' if derived_bounds else 'from the scenario'}\n"
    )


def _md_cell(text: str) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def _format_number(value: float) -> str:
    try:
        return f"{float(value):.6g}"
    except (TypeError, ValueError):
        return _md_cell(str(value))


def _entity_path(name: str) -> str:
    """``name`` as an entity path below ``metrics/``: "/" nests, other characters are escaped."""
    from rerun import escape_entity_path_part

    return "/".join(escape_entity_path_part(part) for part in name.split("/") if part)


def _xyz(xy: np.ndarray) -> np.ndarray:
    """``(..., 2)`` -> ``(..., 3)`` float32 with z = 0."""
    xy = np.asarray(xy)
    out = np.zeros((*xy.shape[:-1], 3), dtype=np.float32)
    out[..., :2] = xy[..., :2]
    return out


def _circle(radius: float, n: int) -> np.ndarray:
    """A closed circle of ``n`` points ``(n, 2)`` around the origin."""
    theta = np.linspace(0.0, 2.0 * np.pi, n)
    return radius * np.stack([np.cos(theta), np.sin(theta)], axis=1)


def _id_colors(ids: np.ndarray) -> np.ndarray:
    """A stable colour per id, packed ``(P,) uint32`` 0xRRGGBBAA: golden-ratio hues, so neighbours differ."""
    hue = (np.asarray(ids, dtype=np.float64).reshape(-1) * 0.618033988749895 + 0.1) % 1.0
    s, v = 0.65, 0.9
    k = (np.array([5.0, 3.0, 1.0])[None] + 6.0 * hue[:, None]) % 6.0  # HSV -> RGB, vectorised
    rgb = v - v * s * np.clip(np.minimum(k, 4.0 - k), 0.0, 1.0)
    rgba = np.full((len(hue), 4), 255, dtype=np.uint8)
    rgba[:, :3] = np.round(255 * rgb).astype(np.uint8)
    return _pack(rgba)


def _pack(rgba: np.ndarray) -> np.ndarray:
    """``(..., 4) uint8`` -> ``(...) uint32`` 0xRRGGBBAA, rerun's native colour (no per-call conversion)."""
    rgba = np.asarray(rgba, dtype=np.uint32)
    return (rgba[..., 0] << 24) | (rgba[..., 1] << 16) | (rgba[..., 2] << 8) | rgba[..., 3]


def _fits_class_ids(ids: np.ndarray) -> bool:
    """Rerun class ids are uint16; larger or fractional ids are shown by label only."""
    ids = np.asarray(ids)
    return bool(len(ids) == 0 or (np.all(ids == np.round(ids)) and ids.min() >= 0 and ids.max() < 2**16))
