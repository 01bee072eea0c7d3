"""Episode metrics: pure functions of an :class:`~simcrowd.core.types.EpisodeLog`.

Everything about people is measured in *surface distance* ``d = ||p_r - p_h|| - r_r - r_h``
(metres; negative while the robot and a pedestrian overlap), at physics rate (S samples of
``physics_dt_s``). "Fraction of time" is the fraction of physics samples, which are uniform in time.
Elapsed times are counted from the first sample, ``time_s[0]``.

Every contact event (d going below 0 on a swept segment) is also put on whoever approached at its
onset, the robot, the pedestrian or both (``contact_onsets``; a contact both approached is shared,
not the robot's); pedestrians who appear from nowhere within 2 m of the robot, a tracking artefact
of the recordings, are flagged (``appeared_near``) and their contacts are counted apart. Whether
the robot could have avoided a contact at all is a search over its motions, for a crowd that does
not react (:func:`simcrowd.simulation.feasibility.measure_avoidability`); ``episode_metrics`` leaves those
keys NaN.

Conventions for missing data:

- a pedestrian absent at a sample (NaN in ``ped_positions``) has NaN distance there and is ignored;
- the closest-person distance at a sample where nobody is present is ``+inf`` (nobody is near), so
  ``min_distance_m`` is ``inf`` for an episode without pedestrians while ``mean_distance_m`` (a mean
  over samples where someone is present) is NaN; likewise ``min_ttc_s`` is ``inf`` when the robot is
  never on a collision course;
- a metric whose inputs are missing (no forecasts, no control steps, a reacting crowd run without
  its robot-free counterfactual, no successful episode for ``time_to_goal_s``) is NaN, never an
  exception; a crowd that does not react is its own robot-free counterfactual (displacement 0).

A log with no physics sample raises :class:`~simcrowd.core.errors.ConfigError`; so do arrays whose shapes
disagree, except in a log that ended on an error (``end_reason`` "error: ..."), whose arrays of one
rate are cut to their common length, as the recorder does.

``episode_metrics(log)`` returns every metric under the keys of :data:`METRICS` (flags as 0.0/1.0);
``format_metrics`` prints them as a grouped table and ``metric_series`` gives time series at the
control rate for a replay viewer.

The modules, by family: ``outcome`` (outcome, efficiency), ``contacts`` (contact events and who
caused them), ``safety`` (distances, proxemics, time to collision), ``smoothness``, ``crowd``
(disturbance), ``planner_health``, ``forecast`` (forecasts in the loop, chance constraints), on
``geometry`` and ``check`` (the input check); ``registry`` declares every key once, ``episode``
puts the families together.
"""

from simcrowd.simulation.metrics.check import check_log
from simcrowd.simulation.metrics.contacts import (
    CAUSES,
    ContactOnsets,
    appeared_near,
    collision_events,
    contact_onsets,
)
from simcrowd.simulation.metrics.episode import episode_metrics, format_metrics, metric_series
from simcrowd.simulation.metrics.outcome import episode_outcome, freezing_time_s, goal_reached, path_length_m
from simcrowd.simulation.metrics.registry import GROUPS, METRICS
from simcrowd.simulation.metrics.safety import surface_distances, swept_min_distances, time_to_collision_s

__all__ = [
    "CAUSES",
    "GROUPS",
    "METRICS",
    "ContactOnsets",
    "appeared_near",
    "check_log",
    "collision_events",
    "contact_onsets",
    "episode_metrics",
    "episode_outcome",
    "format_metrics",
    "freezing_time_s",
    "goal_reached",
    "metric_series",
    "path_length_m",
    "surface_distances",
    "swept_min_distances",
    "time_to_collision_s",
]
