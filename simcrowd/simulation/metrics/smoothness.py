"""Smoothness of the robot's motion: linear acceleration, jerk, angular acceleration."""

from __future__ import annotations

import math

import numpy as np

from simcrowd.core.types import EpisodeLog
from simcrowd.simulation.metrics.geometry import bin_means, control_bins
from simcrowd.simulation.metrics.registry import Smoothness


def measure_smoothness(log: EpisodeLog) -> Smoothness:
    """Linear acceleration (m/s^2), jerk (m/s^3) and angular acceleration (rad/s^2): mean |.| and max |.|.

    Differencing the measured twist at physics rate amplifies its noise (jerk by 1/dt^2), so the
    twist is first averaged over each control period (a boxcar low-pass at the rate the commands
    change) and differenced between period centres. NaN with fewer than 3 periods (jerk) or 2
    (accelerations).
    """
    starts, _ = control_bins(log)
    n = len(log.time_s)
    tw = bin_means(log.robot_twist, starts, n)  # (B, 2)
    tc = bin_means(log.time_s, starts, n)  # period centres
    acc = np.diff(tw, axis=0) / np.diff(tc)[:, None]  # (B - 1, 2): linear, angular
    jerk = np.diff(acc[:, 0]) / np.diff(0.5 * (tc[1:] + tc[:-1]))

    def mean_max(x: np.ndarray) -> tuple[float, float]:
        return (float(np.abs(x).mean()), float(np.abs(x).max())) if len(x) else (math.nan, math.nan)

    a_mean, a_max = mean_max(acc[:, 0])
    j_mean, j_max = mean_max(jerk)
    w_mean, w_max = mean_max(acc[:, 1])
    return Smoothness(
        accel_mean_abs_m_s2=a_mean,
        accel_max_abs_m_s2=a_max,
        jerk_mean_abs_m_s3=j_mean,
        jerk_max_abs_m_s3=j_max,
        ang_accel_mean_abs_rad_s2=w_mean,
        ang_accel_max_abs_rad_s2=w_max,
    )
