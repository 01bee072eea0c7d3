"""Safety and comfort: distances to the closest pedestrian, proxemic zones, time to collision."""

from __future__ import annotations

import math

import numpy as np

from simcrowd.core.types import EpisodeLog
from simcrowd.simulation.metrics.check import check_log
from simcrowd.simulation.metrics.geometry import Geometry, geometry, velocities
from simcrowd.simulation.metrics.registry import Safety

DISCOMFORT_M = 0.2  # surface distance below which a person is uncomfortably close
INTIMATE_M, PERSONAL_M, SOCIAL_M = 0.45, 1.2, 3.6  # Hall's proxemic zones, applied to surface distance
TTC_WARN_S = 2.0  # time to collision counted as "imminent"


def measure_safety(log: EpisodeLog, g: Geometry) -> Safety:
    """Distances and time to collision; all on the closest pedestrian's surface distance.

    ``min_distance_m``: minimum over the swept segments (so < 0 exactly when there was a collision),
    inf without pedestrians; ``mean_distance_m``: mean closest distance over samples where someone
    is present; ``discomfort_frac``: fraction of time with closest d < 0.2 m; ``proxemics_*_frac``:
    fraction of time with closest d in intimate [-inf, 0.45), personal [0.45, 1.2), social
    [1.2, 3.6) m (surface distance, so the zones start at the bodies' edges; intimate includes
    contact); ``min_ttc_s``: minimum constant-velocity TTC over time and pedestrians (0 on contact,
    inf if never on a collision course); ``ttc_below_2s_frac``: fraction of time some pedestrian's
    TTC is below 2 s.
    """
    c = g.closest
    present = np.isfinite(c)
    ttc = np.fmin.reduce(ttc_matrix(log, g), axis=1, initial=np.inf)
    return Safety(
        min_distance_m=float(min(np.fmin.reduce(g.swept, axis=None, initial=np.inf), c.min())),
        mean_distance_m=float(c[present].mean()) if present.any() else math.nan,
        discomfort_frac=float((c < DISCOMFORT_M).mean()),
        proxemics_intimate_frac=float((c < INTIMATE_M).mean()),
        proxemics_personal_frac=float(((c >= INTIMATE_M) & (c < PERSONAL_M)).mean()),
        proxemics_social_frac=float(((c >= PERSONAL_M) & (c < SOCIAL_M)).mean()),
        min_ttc_s=float(ttc.min()),
        ttc_below_2s_frac=float((ttc < TTC_WARN_S).mean()),
    )


def surface_distances(log: EpisodeLog) -> np.ndarray:
    """Surface distance ``||p_r - p_h|| - r_r - r_h`` (m) per physics sample and pedestrian, (S, P).

    NaN while the pedestrian is absent.
    """
    return geometry(check_log(log)).d


def swept_min_distances(log: EpisodeLog) -> np.ndarray:
    """Minimum surface distance (m) over each segment between consecutive samples, (max(S - 1, 1), P).

    NaN where the pedestrian is absent at either end of the segment.
    """
    return geometry(check_log(log)).swept


def time_to_collision_s(log: EpisodeLog) -> np.ndarray:
    """Constant-velocity time to collision (s) of the robot with each pedestrian, (S, P).

    Velocities are finite differences of the logged positions (central, one-sided at gaps). TTC is
    the first t >= 0 with ``||rel + t * u|| = r_r + r_h``: 0 while in contact, inf when the pair is
    not on a collision course, NaN while the pedestrian is absent.
    """
    log = check_log(log)
    return ttc_matrix(log, geometry(log))


def ttc_matrix(log: EpisodeLog, g: Geometry) -> np.ndarray:
    """Constant-velocity time to collision (s), (S, P); see ``time_to_collision_s``."""
    ux, uy = velocities(g.rx, log.time_s), velocities(g.ry, log.time_s)  # relative velocity
    b = g.rx * ux + g.ry * uy
    c = (g.d + 2 * g.radius) * g.d  # ||q||^2 - R^2
    ttc = np.where(c <= 0, 0.0, np.inf)
    ttc[np.isnan(c)] = np.nan
    # Approaching (b < 0) while apart (c > 0), and the line passes within R (disc >= 0): first root.
    # Flat indices and np.take: much faster than 2-D fancy indexing on these (S, P) arrays.
    k = np.flatnonzero((b < 0) & (c > 0))
    bs, cs, us, vs = (np.take(x, k) for x in (b, c, ux, uy))
    a = us * us + vs * vs
    disc = bs * bs - a * cs
    hit = disc >= 0
    np.put(ttc, k[hit], (-bs[hit] - np.sqrt(disc[hit])) / a[hit])
    return ttc
