"""Batch runs of studies: scenarios x planners (with option grids) x predictors x seeds, and x the
values of each study axis swept (:data:`AXES`: the crowd's robot awareness and inattentive share,
the time limit, the forecast clock).

A study file (TOML, validated on load like scenario files) expands to :class:`EpisodeSpec` s, each with
a stable key from its full configuration, the scenario file's content and a digest of the code as it
is on disk (:func:`code_version`).
:func:`run_batch` runs the episodes not yet done in a folder's ``results.sqlite`` (one row per key,
written by the parent process only, one transaction per episode), so re-running the same study
resumes where a killed batch stopped and runs nothing twice.

One module per concern, each importing only those after it: ``run`` (:func:`run_batch`: the lock,
the store, resuming), ``executors`` (running episodes: in this process, in worker processes, on
Ray; the progress bar), ``study`` (study files, episodes and their keys), ``axes`` (the registry of
study axes: how each is named, checked, applied and keyed), ``store`` (the SQLite
store, the one owner of its schema; the report reads through it too).
"""

from __future__ import annotations

from simcrowd.tooling.batch.axes import AXES, Axis
from simcrowd.tooling.batch.executors import run_one
from simcrowd.tooling.batch.run import (
    BACKENDS,
    LOCK_NAME,
    RAY_CONNECT_TIMEOUT_S,
    RECORD_MODES,
    check_batch,
    lock_holder,
    run_batch,
)
from simcrowd.tooling.batch.store import DB_NAME, Store, StoredEpisode, check_store, read_finished, read_meta
from simcrowd.tooling.batch.study import (
    CODE_SUFFIXES,
    MAX_EPISODES,
    MAX_GRID_CHECKS,
    EpisodeSpec,
    OptionValue,
    PlannerSpec,
    Study,
    check_study,
    code_digest,
    code_version,
    expand,
    load_study,
    study_from_dict,
)

__all__ = [
    "AXES",
    "BACKENDS",
    "CODE_SUFFIXES",
    "DB_NAME",
    "LOCK_NAME",
    "MAX_EPISODES",
    "MAX_GRID_CHECKS",
    "RAY_CONNECT_TIMEOUT_S",
    "RECORD_MODES",
    "Axis",
    "EpisodeSpec",
    "OptionValue",
    "PlannerSpec",
    "Store",
    "StoredEpisode",
    "Study",
    "check_batch",
    "check_store",
    "check_study",
    "code_digest",
    "code_version",
    "expand",
    "load_study",
    "lock_holder",
    "read_finished",
    "read_meta",
    "run_batch",
    "run_one",
    "study_from_dict",
]
