"""What a recorded episode writes: its rerun file and, beside it, the frames ``simcrowd render``
draws a video from, with what made a failure a failure drawn on them."""

from __future__ import annotations

import os
from collections.abc import Mapping

import numpy as np

from simcrowd.core.errors import SimCrowdError
from simcrowd.core.types import EpisodeLog
from simcrowd.simulation.metrics import CAUSES, contact_onsets, episode_outcome, metric_series
from simcrowd.viz.recording import write_recording
from simcrowd.viz.video import ContactMark, Frames, episode_frames, frames_path, save_frames

_CAUSE_WORDS = {"robot": "robot-caused", "pedestrian": "pedestrian-caused", "both": "shared"}


def video_frames(log: EpisodeLog, metrics: Mapping[str, float] | None = None) -> Frames:
    """The frames of ``log`` (:func:`simcrowd.viz.video.episode_frames`) with what makes a failure
    a failure drawn on them: each contact (:func:`simcrowd.simulation.metrics.contact_onsets`) marked where
    the robot's surface met the pedestrian at its onset and named by who caused it, and, given the
    episode's ``metrics``, how it ended in words (:func:`episode_outcome`, with its solver
    fallbacks). Only drawn: nothing here enters a metric."""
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


def save_episode_frames(
    log: EpisodeLog, record: str | os.PathLike[str], metrics: Mapping[str, float] | None = None
) -> None:
    """Beside a recording, what ``simcrowd render`` needs to draw the episode again as a video."""
    try:
        save_frames(video_frames(log, metrics), frames_path(record))
    except SimCrowdError:  # nothing to draw (no physics sample): the recording says so
        pass


def record_episode(
    log: EpisodeLog, path: str | os.PathLike[str], metrics: Mapping[str, float] | None = None
) -> None:
    """Write ``log``'s rerun file at ``path`` and its frames beside it. ``metrics`` None: the episode
    failed midway, and its metric series are drawn where the log allows."""
    series: dict[str, tuple[np.ndarray, np.ndarray]] | None
    if metrics is None:
        try:
            series = metric_series(log)
        except Exception:  # a log too short for series is still worth recording
            series = None
    else:
        series = metric_series(log)
    write_recording(log, path, series=series, metrics=metrics)
    save_episode_frames(log, path, metrics)
