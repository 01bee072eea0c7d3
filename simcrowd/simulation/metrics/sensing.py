"""What the robot's sensor knew of the people it touched."""

from __future__ import annotations

import math

import numpy as np

from simcrowd.core.timebase import TIME_EPS_S
from simcrowd.core.types import EpisodeLog
from simcrowd.simulation.metrics.contacts import ContactOnsets
from simcrowd.simulation.metrics.registry import SensingContacts

UNSEEN_WINDOW_S = 1.0  # a contact with someone not sensed for this long before it came unannounced


def measure_sensing(log: EpisodeLog, onsets: ContactOnsets) -> SensingContacts:
    """``contacts_unobserved_frac``: the share of contact events whose pedestrian the sensor had not
    sensed at any control step in the ``UNSEEN_WINDOW_S`` (1 s) up to the contact's onset;
    ``tracked_before_contact_s``: the median over contact events of how long the pedestrian had
    been tracked without a break (handed to the planner, sensed or held) when the contact began, 0
    for one not tracked then. Both NaN without contacts or without a sensing record."""
    s = log.sensing
    if s is None or not len(onsets):
        return SensingContacts(math.nan, math.nan)
    n = min(len(log.control_time_s), len(s.observed), len(s.tracked))
    ct = np.asarray(log.control_time_s, dtype=np.float64)[:n]
    if n == 0:
        return SensingContacts(math.nan, math.nan)
    unseen, tracked_s = [], []
    for t, p in zip(onsets.time_s, onsets.ped, strict=True):
        window = (ct >= t - UNSEEN_WINDOW_S - TIME_EPS_S) & (ct <= t + TIME_EPS_S)
        unseen.append(not s.observed[:n][window, p].any())
        c = int(np.searchsorted(ct, t + TIME_EPS_S, side="right")) - 1
        if c < 0 or not s.tracked[c, p]:
            tracked_s.append(0.0)
            continue
        gaps = np.flatnonzero(~s.tracked[: c + 1, p])
        first = int(gaps[-1]) + 1 if len(gaps) else 0
        tracked_s.append(float(t - ct[first]))
    return SensingContacts(float(np.mean(unseen)), float(np.median(tracked_s)))
