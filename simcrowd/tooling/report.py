"""Reports of batch runs: a social-cost headline with 95% intervals, paired comparisons, CSV/parquet
export, plots.

Reads ``OUTDIR/results.sqlite`` (written by :mod:`simcrowd.tooling.batch`) read-only through its store
(:mod:`simcrowd.tooling.batch.store`, the schema's one owner), keeps the finished ('done') episodes, each
configuration's newest (:func:`latest`), counts an episode repeated under other seeds once
(:func:`simcrowd.core.stats.distinct_episodes`: a blind replay with deterministic forecasts plays out the
same under every seed), groups them by planner, predictor, swept planner options and the value of
every study axis (:data:`~simcrowd.tooling.batch.axes.AXES`: the time limit, the crowd's robot awareness and
inattentive share, the forecast clock; over scenarios and seeds) and writes
``OUTDIR/report/``: ``report.md`` (the headline of safety, comfort and efficiency, then planner
health and forecasts, then paired comparisons), ``paired.csv``, ``results.csv`` (one line per
episode, with its scenario's tags, group, density and scene), ``results.parquet`` where pyarrow is
installed, and PNG plots: robot-caused contacts against social cost (``safety-social.png``), the
co-design trade-off curve (collision rate against path-length ratio across delta), solve-time
distributions, the empirical against nominal chance-constraint violation rate and, for each numeric
axis a study sweeps, collision and success rates against its value (``sweep-AXIS.png``).

Principles are reported apart, never blended into one score: safety (contacts, robot-caused
contacts), comfort (people displaced from their robot-free path, time to collision under 2 s,
intimate-zone time, the near-miss tail of the closest approach), efficiency (path ratio and time to
goal over successes, SPL). Rates get Wilson score intervals, means seeded bootstrap percentile
intervals (:mod:`simcrowd.core.stats`), so no interval leaves the range its quantity can take. A metric
without data in an episode (NaN, stored as null) is left out of that metric's mean, so each metric
has its own n. The report is titled with the study's name; the nominal δ shown is the option the
study wrote (0.2, not the per-step mean 0.19999999999999998).
"""

from __future__ import annotations

import csv
import functools
import itertools
import json
import math
import os
from collections import Counter
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

from simcrowd.core.errors import ConfigError, SimCrowdError
from simcrowd.core.stats import (
    CONFIDENCE,
    CONFIG_KEYS,
    bootstrap_interval,
    bootstrap_quantile,
    configuration,
    distinct_episodes,
    holm,
    outcome_signature,
    paired,
    t_interval,
    wilson_interval,
)
from simcrowd.simulation.metrics import METRICS
from simcrowd.simulation.scenario import load_scenario
from simcrowd.tooling.batch.axes import AXES, Axis, own_value
from simcrowd.tooling.batch.store import DB_NAME, read_finished, read_meta

REPORT_DIR = "report"

# The headline's per-episode success: success_no_robot_caused, or for a blind replay measured with
# the avoidability check, success_no_avoidable_contact (see episode_values).
HEADLINE_SUCCESS = "headline_success"
NEAR_MISS = "min_distance_m_p10"  # 10th percentile of per-episode minima where someone came near
NEAR_M = 2.0  # "came near": a surface distance under this
NEAR_QUANTILE = 0.1
HEADLINE_METRICS: tuple[str, ...] = (
    HEADLINE_SUCCESS,
    "collision",
    "collision_robot_caused",
    "peds_displaced_count",
    "max_displacement_m",
    "ttc_below_2s_frac",
    "proxemics_intimate_frac",
    "path_length_ratio",
    "time_to_goal_s",
    "spl",
    NEAR_MISS,
)
HEALTH_METRICS: tuple[str, ...] = (
    "success",
    "discomfort_frac",
    "solve_time_p50_ms",
    "solve_time_p99_ms",
    "cc_violation_rate",
)
SUMMARY_METRICS: tuple[str, ...] = (*HEADLINE_METRICS, *HEALTH_METRICS)
# Summarised too (for bench scripts and the CSV readers), not shown in a table.
EXTRA_METRICS: tuple[str, ...] = (
    "success_no_robot_caused",
    "success_no_avoidable_contact",
    "collision_shared",
)
# 0/1 per episode: Wilson intervals.
RATES: frozenset[str] = frozenset(
    {
        "success",
        "collision",
        HEADLINE_SUCCESS,
        "collision_robot_caused",
        "success_no_robot_caused",
        "success_no_avoidable_contact",
        "collision_shared",
    }
)
# Averaged over successes alone: a timeout's path (a stand-still's 0 m) says nothing of efficiency.
OVER_SUCCESSES: frozenset[str] = frozenset({"path_length_ratio", "time_to_goal_s"})
# Compared in pairs (NEAR_MISS is a quantile over episodes, not a per-episode number).
PAIRED_METRICS: tuple[str, ...] = tuple(m for m in HEADLINE_METRICS if m != NEAR_MISS)
ALL_PAIRS_UP_TO = 6  # planners in one setting compared each with each; beyond, each with a reference
REFERENCE_PLANNER = "go-to-goal"  # the planner that ignores people: the baseline a verdict needs

_NAN = float("nan")
Row = TypeVar("Row", bound=Mapping[str, Any])
_CONFIG_COLUMNS = ("key", "scenario", "planner", "predictor", "seed")  # then one per axis
_AXES: tuple[Axis, ...] = tuple(AXES.values())
# Axes simcrowd.core.stats.configuration does not tell apart: distinct episodes are counted within each
# of their values (_distinct).
_UNCOUNTED = tuple(a.name for a in _AXES if a.name not in CONFIG_KEYS)
SCENARIO_COLUMNS = ("tag", "group", "density", "scene")  # from the scenario file, beside the axes
_TAIL_COLUMNS = ("repeat_of_seed", "end_reason", "wall_s", "finished_at", "code_version")
BLIND_REPLAY = "blind replay"
STRUCTURED = "structured"  # the group of a synthetic crowd among static obstacles


# ---------------------------------------------------------------- loading


def load_results(outdir: str | os.PathLike[str]) -> list[dict[str, Any]]:
    """The finished episodes of ``outdir/results.sqlite``, opened read-only, in key order.

    Each row: key, scenario, planner, options (dict), predictor, seed, one value per study axis by
    its name (time_limit_s, robot_awareness, inattentive_share: None where the study left the
    scenario's own; forecast_clock: "control" or "ticks"), metrics (``{key: float}``, null read
    back as NaN), timings_s, end_reason, wall_s, finished_at, code_version.
    Raises ConfigError (one line) when the folder or database is missing, unreadable or holds no
    finished episode.
    """
    out = Path(outdir)
    if not out.is_dir():
        raise ConfigError(f"{out}: no such folder (the OUT folder of a `simcrowd batch` run)")
    db_path = out / DB_NAME
    if not db_path.is_file():
        raise ConfigError(f"{out}: no {DB_NAME} here; run `simcrowd batch STUDY --out {out}` first")
    counts, stored = read_finished(db_path)
    if not stored:
        raise ConfigError(
            f"{db_path}: no finished episodes ({counts.get('failed', 0)} failed); "
            "run or resume the batch first"
        )
    rows = []
    for ep in stored:
        cfg = ep.config
        rows.append(
            {
                "key": ep.key,
                "scenario": cfg["scenario"],
                "planner": cfg["planner"],
                "options": dict(cfg.get("options") or {}),
                "predictor": cfg["predictor"],
                "seed": cfg["seed"],
                **{a.name: cfg.get(a.name, a.unset) for a in _AXES},
                "metrics": {k: _float(v) for k, v in ep.metrics.items()},
                "timings_s": {k: _float(v) for k, v in ep.timings_s.items()},
                "end_reason": ep.end_reason,
                "wall_s": ep.wall_s,
                "finished_at": ep.finished_at,
                "code_version": ep.code_version,
            }
        )
    return rows


def latest(rows: Sequence[Mapping[str, Any]]) -> tuple[list[Mapping[str, Any]], int]:
    """Each configuration's newest finished episode, in the order of ``rows``, and how many older
    ones were left out. A store keeps an episode of every code version it ran (editing the code
    gives the same configuration a new key); pooled, one seed would count as two samples."""
    newest: dict[str, Mapping[str, Any]] = {}
    for r in rows:
        cfg = json.dumps({k: r.get(k) for k in (*_CONFIG_COLUMNS[1:], *_names(), "options")}, sort_keys=True)
        if cfg not in newest or str(r.get("finished_at")) > str(newest[cfg].get("finished_at")):
            newest[cfg] = r
    kept = {id(r) for r in newest.values()}
    return [r for r in rows if id(r) in kept], len(rows) - len(newest)


def _float(v: Any) -> float:
    return _NAN if v is None else float(v)


def study_name(outdir: str | os.PathLike[str]) -> str | None:
    """The name of the study that last wrote ``outdir/results.sqlite`` (its ``meta`` table), or None
    for a database written before batches recorded it (or none at all)."""
    return read_meta(Path(outdir) / DB_NAME, "study")


BENCHMARK_META = "benchmark"  # the store's meta key a benchmark writes (simcrowd/tooling/benchmark.py)


def benchmark_meta(outdir: str | os.PathLike[str]) -> dict[str, Any] | None:
    """What ``simcrowd benchmark`` recorded in ``outdir``'s store: the suite (name, file, version),
    simcrowd's version and code version, and the baseline planners; None for a plain study."""
    raw = read_meta(Path(outdir) / DB_NAME, BENCHMARK_META)
    if raw is None:
        return None
    try:
        meta = json.loads(raw)
    except ValueError:
        return None
    return meta if isinstance(meta, dict) and isinstance(meta.get("baselines"), list) else None


def benchmark_preface(meta: Mapping[str, Any]) -> str:
    """The lines a benchmark's report opens with: the suite's version and simcrowd's (two published
    tables compare where both match), and how its planners are paired."""
    return (
        f"Benchmark on the {meta.get('suite')} suite ({meta.get('suite_file')}, suite version "
        f"{meta.get('suite_version')}: {meta.get('scenarios')} scenarios, predictors "
        f"{', '.join(meta.get('predictors', []))}, seeds {meta.get('seeds')}), simcrowd "
        f"{meta.get('simcrowd_version')} (code {meta.get('code_version')}). Baselines: "
        f"{', '.join(meta['baselines'])}; every other planner is compared with each of them on the "
        "same episodes (Paired comparisons).\n"
    )


def _names() -> tuple[str, ...]:
    return tuple(a.name for a in _AXES)


def _value(r: Mapping[str, Any], axis: Axis) -> Any:
    """A row's (or group's) value of ``axis``; a number as a float (a swept 1 and 1.0 are one)."""
    v = r.get(axis.name, axis.unset)
    return float(v) if axis.numeric and v is not None else v


def _swept(rows: Iterable[Mapping[str, Any]], axis: Axis) -> list[Any]:
    """The distinct values ``rows`` (rows or summary groups) set ``axis`` to, sorted."""
    return sorted({v for r in rows if (v := _value(r, axis)) is not None and v != axis.unset})


def _shown(groups: Sequence[Mapping[str, Any]]) -> list[Axis]:
    """The axes a table or legend over ``groups`` names: those set in any group (``column`` "set"),
    or whose values differ between the groups ("varies": one time limit for all says nothing)."""
    shown = []
    for a in _AXES:
        values = {repr(_value(g, a)) for g in groups}
        if len(values) > 1 if a.column == "varies" else any(_value(g, a) != a.unset for g in groups):
            shown.append(a)
    return shown


def _distinct(rows: Sequence[Row]) -> tuple[list[Row], int]:
    """:func:`~simcrowd.core.stats.distinct_episodes` within each value of the axes it does not tell
    apart (:data:`_UNCOUNTED`), so two shares of inattentive people are never one episode."""
    parts: dict[tuple[str, ...], list[Row]] = {}
    for r in rows:
        parts.setdefault(tuple(repr(r.get(n)) for n in _UNCOUNTED), []).append(r)
    kept: set[int] = set()
    for part in parts.values():
        kept |= {id(r) for r in distinct_episodes(part)[0]}
    return [r for r in rows if id(r) in kept], len(rows) - len(kept)


# ---------------------------------------------------------------- scenarios and per-episode values


@dataclass(frozen=True)
class ScenarioInfo:
    """What the CSV and the headline need of a scenario file: ``tag`` (its tags, joined by ";"),
    ``group`` ("blind replay", "hand-over", "Social-PEC window", "structured": a synthetic crowd
    among obstacles, or "synthetic"), ``density`` (its low/medium/high tag, else a spawn's count),
    ``scene`` (the recording, or None), ``own`` ((axis name, value) of each scenario-key axis: the
    file's own value, None where the file may not set the key, as a blind replay's robot awareness:
    its people never see the robot)."""

    tag: str
    group: str
    density: str
    scene: str | None
    own: tuple[tuple[str, Any], ...] = ()

    def value(self, name: str) -> Any:
        """The scenario's own value of the axis ``name`` (None where it has none)."""
        return dict(self.own).get(name)


@functools.lru_cache(maxsize=4096)
def scenario_info(name: str) -> ScenarioInfo | None:
    """The :class:`ScenarioInfo` of the scenario ``name`` (a shipped name or a file), or None where
    it cannot be loaded any more (a file deleted or broken since the episode ran)."""
    try:
        sc = load_scenario(name)
    except (SimCrowdError, OSError):
        return None
    crowd = sc.crowd
    if crowd.source == "replay":
        group = BLIND_REPLAY
    elif crowd.source == "hand-over":
        group = "hand-over"
    elif crowd.spawn is not None and crowd.spawn.kind == "window":
        group = "Social-PEC window"
    elif sc.obstacles:  # walls, doorways, pillars: a scene of its own kind, not open floor
        group = STRUCTURED
    else:
        group = "synthetic"
    levels = [t for t in sc.tags if t in ("low", "medium", "high")]
    if levels:
        density = levels[0]
    elif crowd.spawn is not None and crowd.spawn.kind != "window":
        density = str(crowd.spawn.count)
    else:
        density = ""
    own = tuple((a.name, own_value(sc, a)) for a in _AXES if a.scenario)
    return ScenarioInfo(";".join(sc.tags), group, density, crowd.scene, own)


def _blind_replay(row: Mapping[str, Any]) -> bool:
    info = scenario_info(row["scenario"])
    return info is not None and info.group == BLIND_REPLAY


def success_no_robot_caused(row: Mapping[str, Any]) -> float:
    """The episode's ``success_no_robot_caused``: reached the goal in time with no contact the robot
    caused. A row stored without the key derives it: 1 where ``success`` (no contact at all); 0
    where ``collision_robot_caused`` or where the goal was not reached (no contact and no success,
    a timeout, an error, another end reason); 1 where the goal was reached (``time_to_goal_s``
    finite or end reason "goal") and ``collision_robot_caused`` is 0; NaN where these cannot tell.
    Stores older than the shared-contact count took a contact both approached as the robot's."""
    m = row["metrics"]
    stored = m.get("success_no_robot_caused", _NAN)
    if math.isfinite(stored):
        return float(stored)
    if m.get("success") == 1.0:
        return 1.0
    if m.get("collision_robot_caused") == 1.0:
        return 0.0
    end = row.get("end_reason")
    reached = math.isfinite(m.get("time_to_goal_s", _NAN)) or end == "goal"
    missed = m.get("collision") == 0.0 or m.get("timeout") == 1.0 or m.get("error") == 1.0
    if not reached and (missed or (end is not None and end != "goal")):
        return 0.0
    if reached and m.get("collision_robot_caused") == 0.0:
        return 1.0
    return _NAN


def episode_values(row: Mapping[str, Any]) -> dict[str, float]:
    """The per-episode numbers the tables average and the pairs compare: the stored metrics, with
    :data:`HEADLINE_SUCCESS` (a blind replay's ``success_no_avoidable_contact`` where measured,
    else :func:`success_no_robot_caused`) and the efficiency metrics of :data:`OVER_SUCCESSES` left
    out (NaN) unless ``success`` is 1."""
    m = row["metrics"]
    out = {k: float(v) for k, v in m.items()}
    clean = success_no_robot_caused(row)
    out["success_no_robot_caused"] = clean
    avoidable = m.get("success_no_avoidable_contact", _NAN)
    out[HEADLINE_SUCCESS] = avoidable if math.isfinite(avoidable) and _blind_replay(row) else clean
    if m.get("success") != 1.0:
        for k in OVER_SUCCESSES:
            out[k] = _NAN
    return out


# ---------------------------------------------------------------- statistics


def _stat(name: str, values: Sequence[float]) -> dict[str, float]:
    """{n, mean, lo, hi}: Wilson for a rate, bootstrap for a mean; for :data:`NEAR_MISS` the
    quantile of the per-episode closest approaches under :data:`NEAR_M` (in ``mean``)."""
    if name == NEAR_MISS:
        near = [v for v in values if math.isfinite(v) and v < NEAR_M]
        q, lo, hi = bootstrap_quantile(near, NEAR_QUANTILE)
        return {"n": len(near), "mean": q, "lo": lo, "hi": hi}
    finite = [v for v in values if math.isfinite(v)]
    if name in RATES:
        k = sum(finite)
        lo, hi = wilson_interval(k, len(finite))
        mean = k / len(finite) if finite else _NAN
    else:
        mean, lo, hi = bootstrap_interval(finite)
    return {"n": len(finite), "mean": mean, "lo": lo, "hi": hi}


def _as_written(v: float) -> float:
    """A mean of copies of one option value, back to the value as written (0.2, not
    0.19999999999999998): 12 significant digits, far beyond any option's own precision."""
    return float(f"{v:.12g}") if math.isfinite(v) else v


# planner, predictor, options, then the value of each axis in the order of AXES
_GroupKey = tuple[Any, ...]


def _group_key(row: Mapping[str, Any]) -> _GroupKey:
    return (row["planner"], row["predictor"], tuple(sorted(row["options"].items())), *_setting(row))


def _setting(row: Mapping[str, Any]) -> tuple[Any, ...]:
    """The row's value of every axis, in the order of AXES."""
    return tuple(_value(row, a) for a in _AXES)


def _setting_order(values: Sequence[Any]) -> tuple[Any, ...]:
    """Sorts axis values as _setting gives them: each axis by value, None (unset) last."""
    return tuple(
        (v is None, v if v is not None else (0.0 if a.numeric else ""))
        for a, v in zip(_AXES, values, strict=True)
    )


def summarise(
    rows: Sequence[Mapping[str, Any]], *, run: Sequence[Mapping[str, Any]] | None = None
) -> list[dict[str, Any]]:
    """One dict per (planner, predictor, planner options, value of each study axis) over scenarios
    and seeds, sorted by those.

    ``rows``: the episodes to average (the report passes its distinct ones); ``run``: every episode
    run (before repeats were counted once), for the seeds, the (scenario, seed) set and the count of
    repeats; ``rows`` itself where not given.
    Keys: planner, predictor, options (dict), one per axis by its name (the study's value; None,
    or "control" for the forecast clock, where it left the scenario's or the run's own), n
    (episodes averaged), scenarios,
    seeds (counts), repeats (episodes of ``run`` not in ``rows``), episode_set (sorted (scenario,
    seed) pairs run), crowd ({scenario group: scenarios}; "?" for a scenario that no longer loads),
    blind_replay (episodes of blind replays), metrics (``{metric: {n, mean, lo, hi}}`` for
    :data:`SUMMARY_METRICS` and :data:`EXTRA_METRICS`, 95% intervals: Wilson for the rates,
    bootstrap otherwise; :data:`NEAR_MISS` a quantile) and nominal_delta (the study's ``delta``
    option where it set one, else the mean ``cc_nominal_delta``; NaN for planners without a chance
    constraint).
    """
    groups: dict[_GroupKey, list[Mapping[str, Any]]] = {}
    for row in rows:
        groups.setdefault(_group_key(row), []).append(row)
    ran: dict[_GroupKey, list[Mapping[str, Any]]] = {}
    for row in rows if run is None else run:
        ran.setdefault(_group_key(row), []).append(row)
    out = []
    for key, members in sorted(groups.items(), key=lambda kv: _sort_key(kv[0])):
        planner, predictor, options, *setting = key
        values = [episode_values(r) for r in members]
        metrics = {
            m: _stat(m, [v.get("min_distance_m" if m == NEAR_MISS else m, _NAN) for v in values])
            for m in (*SUMMARY_METRICS, *EXTRA_METRICS)
        }
        nominal = [r["metrics"].get("cc_nominal_delta", _NAN) for r in members]
        reported = t_interval(nominal)[0]  # the planners' mean delta, as they reported it
        delta = dict(options).get("delta")
        everything = ran.get(key, members)
        crowd = Counter(
            info.group if (info := scenario_info(s)) is not None else "?"
            for s in sorted({r["scenario"] for r in members})
        )
        out.append(
            {
                "planner": planner,
                "predictor": predictor,
                "options": dict(options),
                **{a.name: v for a, v in zip(_AXES, setting, strict=True)},
                "n": len(members),
                "scenarios": len({r["scenario"] for r in members}),
                "seeds": len({r["seed"] for r in everything}),
                "repeats": max(0, len(everything) - len(members)),
                "episode_set": sorted({(str(r["scenario"]), int(r["seed"])) for r in everything}),
                "crowd": dict(sorted(crowd.items())),
                "blind_replay": sum(_blind_replay(r) for r in members),
                "metrics": metrics,
                # The study's own value where it set one; else the planner's, as it reported it.
                "nominal_delta": (
                    float(delta)
                    if isinstance(delta, int | float) and math.isfinite(reported)
                    else _as_written(reported)
                ),
            }
        )
    return out


def _sort_key(key: _GroupKey) -> tuple[Any, ...]:
    planner, predictor, options, *setting = key
    return planner, predictor, json.dumps([[k, v] for k, v in options]), *_setting_order(setting)


# ---------------------------------------------------------------- tables


def _num(v: float) -> str:
    if not math.isfinite(v):
        return "–"
    if v == 0:
        return "0"
    return f"{v:.3g}" if abs(v) < 1000 else f"{v:.0f}"


def _signed(v: float) -> str:
    return _num(v) if not math.isfinite(v) or v == 0 else ("+" if v > 0 else "") + _num(v)


def _options_text(options: Mapping[str, Any]) -> str:
    return ", ".join(f"{k}={v}" for k, v in sorted(options.items())) or "–"


def _config_columns(summary: Sequence[Mapping[str, Any]]) -> tuple[list[str], list[Axis]]:
    """The configuration columns of a table: planner, predictor, options, then a column per axis
    of :func:`_shown` (robot_awareness where any group sets it, forecast_clock where any forecast
    on the ticks clock, time_limit_s where the limits differ, ...)."""
    shown = _shown(summary)
    return ["planner", "predictor", "options", *(a.name for a in shown)], shown


def _config_cells(g: Mapping[str, Any], shown: Sequence[Axis]) -> list[str]:
    return [g["planner"], g["predictor"], _options_text(g["options"]), *(a.text(_value(g, a)) for a in shown)]


def _cell(s: Mapping[str, float], n: int, mark: str = "") -> str:
    text = _num(s["mean"]) + mark
    if math.isfinite(s["lo"]):
        text += f" [{_num(s['lo'])}, {_num(s['hi'])}]"
    if s["n"] != n:
        text += f" (n={s['n']})"
    return text


def _episode_sets(summary: Sequence[Mapping[str, Any]]) -> dict[int, str]:
    """Group index -> a letter naming its (scenario, seed) set, where the groups' sets differ;
    empty where they all share one. The most common set is A."""
    keys = [tuple(map(tuple, g.get("episode_set") or ())) for g in summary]
    counts = Counter(keys)
    if len(counts) <= 1:
        return {}
    order = sorted(counts, key=lambda k: (-counts[k], keys.index(k)))
    letter = {k: chr(ord("A") + i) if i < 26 else f"S{i}" for i, k in enumerate(order)}
    return {i: letter[k] for i, k in enumerate(keys)}


def _sets_line(sets: Mapping[int, str]) -> list[str]:
    """The one line above a table whose rows cover different (scenario, seed) sets; none otherwise."""
    if not sets:
        return []
    return [
        f"Rows over different (scenario, seed) sets ({len(set(sets.values()))} sets, column "
        "'episodes'): rows with different letters are not measured on the same episodes; compare "
        "them in the paired comparisons below, which use the common ones.",
        "",
    ]


def _crowd_text(g: Mapping[str, Any]) -> str:
    crowd: Mapping[str, int] = g.get("crowd") or {}
    return ", ".join(f"{name} {n}" for name, n in crowd.items()) or "–"


_HEADLINE_HEAD = {
    HEADLINE_SUCCESS: "success_no_robot_caused¹",
    "peds_displaced_count": "peds_displaced_count²",
    "max_displacement_m": "max_displacement_m²",
    "path_length_ratio": "path_length_ratio³",
    "time_to_goal_s": "time_to_goal_s³",
    NEAR_MISS: "min_distance_m p10⁴",
}
_DISPLACEMENT = ("peds_displaced_count", "max_displacement_m")


def markdown_table(summary: Sequence[Mapping[str, Any]]) -> str:
    """The headline as a markdown table: per group, safety, comfort and efficiency, each as mean
    [lo, hi] (95% interval), a line saying what each averages over first, footnotes after; the
    configuration columns of :func:`_config_columns`, then n (distinct episodes), scenarios, seeds,
    repeats (where any seed repeated an episode), the episode set (where the groups' (scenario,
    seed) sets differ, said in one line above the table) and the scenario groups the row covers."""
    lines = [
        "## Headline: safety, comfort, efficiency",
        "",
        f"Each row: the distinct episodes (n: scenarios x seeds, an episode repeated under another "
        f"seed counted once) of one configuration. Mean over them with its {CONFIDENCE:.0%} confidence "
        "interval as [lo, hi]: Wilson score interval for the rates (success_no_robot_caused, "
        "collision, collision_robot_caused: fractions of episodes), seeded bootstrap percentile for "
        "the means (within each quantity's range); the _frac columns are fractions of each episode's "
        "time, averaged over episodes; episodes without a value are left out (the metric's own n "
        "shown where smaller). The mean of per-episode minimum distances is not shown: empty scenes "
        "dominate it (⁴ instead).",
        "",
    ]
    config, shown = _config_columns(summary)
    sets = _episode_sets(summary)
    lines += _sets_line(sets)
    repeats = any(g.get("repeats") for g in summary)
    counts = ["n", "scenarios", "seeds", *(["repeats"] if repeats else []), *(["episodes"] if sets else [])]
    head = [*config, *counts, "crowd", *(_HEADLINE_HEAD.get(m, m) for m in HEADLINE_METRICS)]
    lines.append("| " + " | ".join(head) + " |")
    align = ["---"] * len(config) + ["---:"] * len(counts) + ["---"] + ["---:"] * len(HEADLINE_METRICS)
    lines.append("|" + "|".join(align) + "|")
    replayed = False
    for i, g in enumerate(summary):
        cells = _config_cells(g, shown)
        cells += [str(g["n"]), str(g.get("scenarios", "–")), str(g.get("seeds", "–"))]
        if repeats:
            cells.append(str(g.get("repeats", 0)))
        if sets:
            cells.append(sets[i])
        cells.append(_crowd_text(g))
        for m in HEADLINE_METRICS:
            mark = "ʳ" if m in _DISPLACEMENT and g.get("blind_replay") else ""
            replayed |= bool(mark)
            cells.append(_cell(g["metrics"][m], g["n"], mark))
        lines.append("| " + " | ".join(cells) + " |")
    lines += [
        "",
        "¹ Reached the goal in time with no contact the robot caused (contacts the pedestrian caused, "
        "or both approached, do not void it); for blind replays measured by the avoidability check, "
        "success_no_avoidable_contact: reached it without a contact the robot could have avoided. A "
        "row stored without success_no_robot_caused derives it from success, time_to_goal_s or the "
        "end reason 'goal', collision_robot_caused and timeout (left out where they cannot tell).",
        "² People pushed more than 0.5 m from their robot-free path (the same seeded crowd run without "
        "the robot): the mean count per episode, and the mean of each episode's largest displacement "
        "(m); – where the episodes did not measure it."
        + (
            " ʳ: the row has blind replays, where the robot-free path is the recording itself, which "
            "replayed people follow whatever the robot does: 0 there by construction."
            if replayed
            else ""
        ),
        "³ Over successes only (success = 1: the goal reached with no contact at all, the episodes "
        "time_to_goal_s is defined for): a timeout's path says nothing of efficiency. spl is over all "
        "episodes (0 for a failure).",
        f"⁴ The {NEAR_QUANTILE:.0%} quantile of the per-episode closest surface distance (m) over the "
        f"episodes where someone came within {NEAR_M:g} m (their count as n), with a bootstrap "
        "interval: how close the near misses get.",
    ]
    return "\n".join(lines) + "\n"


def health_table(summary: Sequence[Mapping[str, Any]]) -> str:
    """Planner health and forecasts as a markdown table: success (no contact at all), discomfort,
    solve times, the empirical chance-constraint violation rate and the nominal δ; the episode sets
    marked as in :func:`markdown_table`."""
    lines = [
        "## Planner health and forecasts",
        "",
        "success: the goal reached in time with no contact at all, whoever caused it (Wilson "
        "interval); discomfort_frac: fraction of the episode's time with someone within 0.2 m; the "
        "per-episode median and 99th-percentile solve time (ms); cc_violation_rate: the empirical "
        "violation rate of the chance constraints (bootstrap intervals); nominal δ is their risk bound.",
        "",
    ]
    config, shown = _config_columns(summary)
    sets = _episode_sets(summary)
    lines += _sets_line(sets)
    head = [*config, "n", *(["episodes"] if sets else []), *HEALTH_METRICS, "nominal δ"]
    lines.append("| " + " | ".join(head) + " |")
    lines.append("|" + "|".join(["---"] * len(config) + ["---:"] * (len(head) - len(config))) + "|")
    for i, g in enumerate(summary):
        cells = [*_config_cells(g, shown), str(g["n"]), *([sets[i]] if sets else [])]
        cells += [_cell(g["metrics"][m], g["n"]) for m in HEALTH_METRICS]
        cells.append(_num(g["nominal_delta"]))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


# ---------------------------------------------------------------- paired comparisons

_Setting = tuple[Any, ...]  # predictor, then the value of each axis in the order of AXES
_Arm = tuple[str, tuple[tuple[str, Any], ...]]  # planner, options


def _arm_text(arm: _Arm) -> str:
    planner, options = arm
    return planner + (f" ({_options_text(dict(options))})" if options else "")


def _pairs(arms: Sequence[_Arm], baselines: Sequence[str] | None = None) -> list[tuple[_Arm, _Arm]]:
    """(a, b) to compare as b - a: with ``baselines`` (a benchmark's), each other planner with each
    baseline, a the baseline; else each with each up to :data:`ALL_PAIRS_UP_TO` planners, else
    each with the reference; a is the reference (:data:`REFERENCE_PLANNER`, else the first) where
    it is one of the two, else the first in sort order."""
    if baselines is not None:
        base = [a for a in arms if a[0] in baselines]
        return [(a, b) for b in arms if b[0] not in baselines for a in base]
    ref = next((a for a in arms if a[0] == REFERENCE_PLANNER), arms[0])
    if len(arms) <= ALL_PAIRS_UP_TO:
        pairs = list(itertools.combinations(arms, 2))
    else:
        pairs = [(ref, b) for b in arms if b != ref]
    return [(b, a) if b == ref else (a, b) for a, b in pairs]


def paired_comparisons(
    rows: Sequence[Mapping[str, Any]], baselines: Sequence[str] | None = None
) -> list[dict[str, Any]]:
    """Planners compared on the episodes they share: for each setting (predictor and the value of
    every study axis), each pair of planners with their options (:func:`_pairs`) that ran
    a common (scenario, seed), every metric of :data:`PAIRED_METRICS` by :func:`simcrowd.core.stats.paired`
    (b - a), the p-values Holm-corrected over every comparison returned.

    One dict per (pair, metric): predictor, one value per axis by its name, a, b
    (the planner and options text), pairs (the common episodes), metric, n, mean_a, mean_b, diff,
    lo, hi, p, p_holm. ``rows`` are distinct episodes (a planner's repeats already counted once).
    ``baselines``: a benchmark's baseline planners; each other planner is compared with each of them.
    """
    by: dict[_Setting, dict[_Arm, dict[tuple[str, int], dict[str, float]]]] = {}
    for r in rows:
        _, predictor, options, *values = _group_key(r)
        arms = by.setdefault((predictor, *values), {})
        arms.setdefault((r["planner"], options), {})[(str(r["scenario"]), int(r["seed"]))] = episode_values(r)
    out: list[dict[str, Any]] = []
    for setting in sorted(by, key=lambda s: (s[0], *_setting_order(s[1:]))):
        arms = by[setting]
        order = sorted(arms, key=lambda a: (a[0], json.dumps(a[1])))
        if len(order) < 2:
            continue
        for a, b in _pairs(order, baselines):
            common = arms[a].keys() & arms[b].keys()
            if not common:
                continue
            for metric in PAIRED_METRICS:
                va = {k: arms[a][k].get(metric, _NAN) for k in common}
                vb = {k: arms[b][k].get(metric, _NAN) for k in common}
                res = paired(va, vb)
                predictor, *values = setting
                out.append(
                    {
                        "predictor": predictor,
                        **{ax.name: v for ax, v in zip(_AXES, values, strict=True)},
                        "a": _arm_text(a),
                        "b": _arm_text(b),
                        "pairs": len(common),
                        "metric": metric,
                        "n": res.n,
                        "mean_a": res.mean_a,
                        "mean_b": res.mean_b,
                        "diff": res.diff,
                        "lo": res.lo,
                        "hi": res.hi,
                        "p": res.p,
                    }
                )
    for c, p in zip(out, holm([c["p"] for c in out]), strict=True):
        c["p_holm"] = p
    return out


def paired_markdown(
    comparisons: Sequence[Mapping[str, Any]], alpha: float = 0.05, baselines: Sequence[str] | None = None
) -> str:
    """The paired comparisons as one markdown table, a row per pair of planners in a setting and a
    column per metric: b - a [lo, hi] and the Holm-corrected p, * where it is below ``alpha``;
    ``baselines`` as for :func:`paired_comparisons`."""
    tests = sum(math.isfinite(c["p"]) for c in comparisons)
    who = (
        f"each planner is compared with each (up to {ALL_PAIRS_UP_TO}; beyond, each with "
        f"{REFERENCE_PLANNER} where it ran, else the first), a being {REFERENCE_PLANNER} where it "
        "is one of the two"
        if baselines is None
        else f"each planner but the baselines ({', '.join(baselines)}) is compared with each baseline, "
        "a being the baseline"
    )
    lines = [
        "## Paired comparisons",
        "",
        "Planners compared on the episodes both ran (the same scenario and seed, predictor and "
        "setting; distinct episodes): each cell is the mean of the per-episode differences b − a "
        f"with its {CONFIDENCE:.0%} seeded bootstrap interval, and the two-sided Wilcoxon "
        "signed-rank p (zero differences by Pratt's method), Holm-corrected over all "
        f"{tests} tests in this report (pairs x metrics with 2 episodes or more; fewer get no p); * where "
        f"the corrected p < {alpha:g}. Footnotes as in the headline. Within a setting "
        f"{who}. n: the common episodes; a metric's own n where fewer have it "
        "(path_length_ratio and time_to_goal_s pair the episodes both succeeded in). Also in "
        "paired.csv.",
        "",
    ]
    if not comparisons:
        lines.append("No two planners share an episode under one predictor and setting: nothing to pair.")
        return "\n".join(lines) + "\n"
    rows: dict[tuple[Any, ...], dict[str, Mapping[str, Any]]] = {}
    first: dict[tuple[Any, ...], Mapping[str, Any]] = {}
    for c in comparisons:
        key = (c["predictor"], *(repr(_value(c, a)) for a in _AXES), c["a"], c["b"], c["pairs"])
        rows.setdefault(key, {})[c["metric"]] = c
        first.setdefault(key, c)
    shown = _shown(list(first.values()))
    config = ["predictor", *(a.name for a in shown)]
    head = [*config, "b − a", "n", *(_HEADLINE_HEAD.get(m, m) for m in PAIRED_METRICS)]
    lines.append("| " + " | ".join(head) + " |")
    lines.append("|" + "|".join(["---"] * (len(config) + 1) + ["---:"] * (len(head) - len(config) - 1)) + "|")
    for key, cells_by in rows.items():
        c0 = first[key]
        cells = [c0["predictor"], *(ax.text(_value(c0, ax)) for ax in shown)]
        cells += [f"{c0['b']} − {c0['a']}", str(c0["pairs"])]
        for m in PAIRED_METRICS:
            got = cells_by.get(m)
            if got is None or got["n"] == 0:
                cells.append("–")
                continue
            c = got
            text = _signed(c["diff"])
            if math.isfinite(c["lo"]):
                text += f" [{_signed(c['lo'])}, {_signed(c['hi'])}]"
            if math.isfinite(c["p_holm"]):
                text += f" p={c['p_holm']:.2g}" + ("*" if c["p_holm"] < alpha else "")
            if c["n"] != c0["pairs"]:
                text += f" (n={c['n']})"
            cells.append(text)
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


PAIRED_COLUMNS = (
    "predictor", *(a.name for a in _AXES), "a", "b", "pairs", "metric", "n",
    "mean_a", "mean_b", "diff", "lo", "hi", "p", "p_holm",
)  # fmt: skip


def write_paired_csv(comparisons: Sequence[Mapping[str, Any]], path: str | os.PathLike[str]) -> Path:
    """One line per (pair of planners, metric) of :func:`paired_comparisons`; empty cells for NaN."""
    path = Path(path)
    with path.open("w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(PAIRED_COLUMNS)
        for c in comparisons:
            w.writerow([_cell_value(c.get(k)) for k in PAIRED_COLUMNS])
    return path


def _cell_value(v: Any) -> Any:
    return "" if v is None or (isinstance(v, float) and not math.isfinite(v)) else v


# ---------------------------------------------------------------- exports


def _columns(rows: Sequence[Mapping[str, Any]]) -> tuple[list[str], list[str], list[str]]:
    options = sorted({k for r in rows for k in r["options"]})
    seen = {k for r in rows for k in r["metrics"]}
    metrics = [*METRICS, *sorted(seen - set(METRICS))]
    timings = sorted({k for r in rows for k in r.get("timings_s", {})})
    return options, metrics, timings


def _repeat_of(rows: Sequence[Mapping[str, Any]]) -> dict[int, int]:
    """id(row) -> the seed whose episode it repeats (the lowest seed of identical ones), for the
    rows :func:`_distinct` drops."""

    def key(r: Mapping[str, Any]) -> tuple[Any, ...]:
        return (configuration(r), *(repr(r.get(n)) for n in _UNCOUNTED), outcome_signature(r))

    lowest: dict[tuple[Any, ...], int] = {}
    for r in rows:
        lowest[key(r)] = min(lowest.get(key(r), int(r["seed"])), int(r["seed"]))
    kept, _ = _distinct(rows)
    first = {id(r) for r in kept}
    return {id(r): lowest[key(r)] for r in rows if id(r) not in first}


def _records(rows: Sequence[Mapping[str, Any]]) -> tuple[list[str], list[list[Any]]]:
    """Flat columns: config, then one per axis (a scenario key always, a run option where any row
    sets it: forecast_clock where any is on the ticks clock), the study's value, else for an axis
    with ``own_in_csv`` the scenario's own (robot_awareness, inattentive_share: empty for a blind
    replay, whose people never see the robot), the scenario's tag, group, density and scene (empty
    where it no longer loads), ``option.NAME``, every metric, ``timing_s.NAME``, repeat_of_seed (the
    seed whose identical episode this one repeats, empty for a distinct one) and the rest."""
    options, metrics, timings = _columns(rows)
    axes = [a for a in _AXES if a.scenario or _swept(rows, a)]
    header = [
        *_CONFIG_COLUMNS,
        *(a.name for a in axes),
        *SCENARIO_COLUMNS,
        *(f"option.{k}" for k in options),
        *metrics,
        *(f"timing_s.{k}" for k in timings),
        *_TAIL_COLUMNS,
    ]
    repeats = _repeat_of(rows)
    table = []
    for r in rows:
        info = scenario_info(r["scenario"])
        setting = [r.get(a.name, a.unset) for a in axes]
        if info is not None:
            own = [info.value(a.name) if a.own_in_csv else None for a in axes]
            setting = [o if v is None else v for v, o in zip(setting, own, strict=True)]
        tail = {**{c: r.get(c) for c in _TAIL_COLUMNS}, "repeat_of_seed": repeats.get(id(r))}
        table.append(
            [
                *(r.get(k) for k in _CONFIG_COLUMNS),
                *setting,
                *((info.tag, info.group, info.density, info.scene) if info else (None,) * 4),
                *(r["options"].get(k) for k in options),
                *(_tidy(k, r["metrics"].get(k, _NAN)) for k in metrics),
                *(r.get("timings_s", {}).get(k, _NAN) for k in timings),
                *(tail[c] for c in _TAIL_COLUMNS),
            ]
        )
    return header, table


def _tidy(metric: str, v: float) -> float:
    """``cc_nominal_delta`` is a mean of the option's copies: stored as the option was written."""
    return _as_written(v) if metric == "cc_nominal_delta" else v


def write_csv(rows: Sequence[Mapping[str, Any]], path: str | os.PathLike[str]) -> Path:
    """One line per episode run (a repeat of an identical episode too, named by repeat_of_seed):
    config columns (an axis's: the time limit, robot_awareness and inattentive_share always,
    forecast_clock where any is "ticks"), the scenario's
    tag, group, density and scene, ``option.NAME`` per swept option, every metric of
    :data:`METRICS` (empty where the episode has no value), ``timing_s.NAME``, end reason and more."""
    path = Path(path)
    header, table = _records(rows)
    with path.open("w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(header)
        for line in table:
            w.writerow([_cell_value(v) for v in line])
    return path


def write_parquet(rows: Sequence[Mapping[str, Any]], path: str | os.PathLike[str]) -> Path | None:
    """The CSV's columns as parquet (NaN metrics as nulls); None, writing nothing, without pyarrow."""
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        return None
    path = Path(path)
    header, table = _records(rows)
    columns = {}
    for i, name in enumerate(header):
        values = [line[i] for line in table]
        values = [None if isinstance(v, float) and not math.isfinite(v) else v for v in values]
        if len({type(v) for v in values if v is not None}) > 1:  # an option swept over mixed types
            values = [None if v is None else str(v) for v in values]
        columns[name] = values
    pq.write_table(pa.table(columns), path)
    return path


# ---------------------------------------------------------------- plots


def _err(stats: Sequence[Mapping[str, float]]) -> np.ndarray:
    """Asymmetric error bars (2, N) from {mean, lo, hi}; 0 where the interval is undefined, or where
    rounding puts an end a hair past the mean (a bootstrap of identical values)."""
    lo = np.array([s["mean"] - s["lo"] for s in stats], dtype=np.float64)
    hi = np.array([s["hi"] - s["mean"] for s in stats], dtype=np.float64)
    return np.maximum(np.nan_to_num(np.vstack([lo, hi]), nan=0.0), 0.0)


def _ok(s: Mapping[str, float]) -> bool:
    return math.isfinite(s["mean"])


def _group_text(g: Mapping[str, Any], shown: Sequence[Axis], *, leave_out: str | None = None) -> str:
    """The group's value of each axis of ``shown`` (:func:`_shown` over the plot's groups) it sets,
    ``leave_out`` (the plot's own x axis) aside, as a legend writes it ("awareness=0.5", "ticks
    clock"), joined by commas; "" for none."""
    return ", ".join(
        a.legend.format(a.text(v))
        for a in shown
        if a.name != leave_out and (v := _value(g, a)) is not None and v != a.unset
    )


def _label(g: Mapping[str, Any], shown: Sequence[Axis], *, leave_out: str | None = None) -> str:
    """ "planner, predictor (options[, awareness=A][, ticks clock])": one legend entry per group."""
    extra = [x for x in (_options_text(g["options"]) if g["options"] else "",) if x]
    if text := _group_text(g, shown, leave_out=leave_out):
        extra.append(text)
    return f"{g['planner']}, {g['predictor']}" + (f" ({', '.join(extra)})" if extra else "")


def _place_labels(ax: Any, points: Sequence[tuple[float, float, str, Any]], fontsize: float = 8) -> list[Any]:
    """Annotate each ``(x, y, text, color)`` beside its point where it overlaps no label placed
    before it and no other point: candidate offsets in rings of growing radius, the first free one
    taken (a leader line when it lands far), so coincident points get readable, separate labels."""
    fig = ax.figure
    fig.canvas.draw()  # the final layout: pixel positions are only right after it
    renderer = fig.canvas.get_renderer()
    to_px = ax.transData.transform
    marks = [to_px((x, y)) for x, y, _, _ in points]
    placed: list[Any] = []  # bounding boxes, in pixels
    texts = []
    angles = np.deg2rad([45, 135, -45, -135, 0, 180, 90, -90])
    for (x, y, text, color), (px, py) in zip(points, marks, strict=True):
        best = None
        for radius in (6, 14, 24, 36, 50, 66, 84):
            for a in angles:
                dx, dy = radius * math.cos(a), radius * math.sin(a)
                leader = {"arrowstyle": "-", "color": color, "alpha": 0.5, "linewidth": 0.6}
                t = ax.annotate(
                    text, (x, y), textcoords="offset points", xytext=(dx, dy), fontsize=fontsize, color=color,
                    ha="left" if dx >= 0 else "right", va="bottom" if dy >= 0 else "top",
                    arrowprops=leader if radius > 14 else None,
                )  # fmt: skip
                box = t.get_window_extent(renderer).expanded(1.05, 1.1)
                clash = any(box.overlaps(b) for b in placed) or any(box.contains(*m) for m in marks)
                if not clash:
                    best = (t, box, radius)
                    break
                t.remove()
            if best is not None:
                break
        if best is None:  # no room anywhere near: stack it below the others, with a leader line
            low = min((b.y0 for b in placed), default=py) - 14
            t = ax.annotate(text, (x, y), xycoords="data", xytext=(px, low), textcoords="figure pixels",
                            fontsize=fontsize, color=color)  # fmt: skip
            best = (t, t.get_window_extent(renderer), 99)
        t, box, _ = best
        placed.append(box)
        texts.append(t)
    return texts


def tradeoff_figure(summary: Sequence[Mapping[str, Any]], *, study: str | None = None) -> Any:
    """The figure of :func:`plot_tradeoff` (a matplotlib Figure, not saved)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.5, 5.5))
    colors: dict[tuple[str, str], Any] = {}
    shown = _shown(summary)

    def color(g: Mapping[str, Any]) -> Any:  # one per predictor (and setting of the swept axes)
        return colors.setdefault((g["predictor"], _group_text(g, shown)), f"C{len(colors) % 10}")

    curves: dict[tuple[str, str], list[tuple[float, Mapping[str, Any]]]] = {}
    mean_only: list[Mapping[str, Any]] = []
    others = []
    for g in summary:
        opts = dict(g["options"])
        aware = _group_text(g, shown)  # each setting of the swept axes: a curve of its own
        if g["planner"] == "mpc" and "delta" in opts:
            delta = float(opts.pop("delta"))
            extra = ", ".join(x for x in (_options_text(opts) if opts else "", aware) if x)
            curves.setdefault((g["predictor"], extra), []).append((delta, g))
        elif g["planner"] == "mpc-mean" and not opts:
            mean_only.append(g)
        else:
            others.append(g)
    labels: list[tuple[float, float, str, Any]] = []
    for (predictor, extra), points in sorted(curves.items()):
        points = sorted((p for p in points if _ok(p[1]["metrics"]["path_length_ratio"])), key=lambda p: p[0])
        if not points:
            continue
        xs = [p[1]["metrics"]["path_length_ratio"] for p in points]
        ys = [p[1]["metrics"]["collision"] for p in points]
        label = f"chance-constrained MPC (mpc), {predictor}" + (f" ({extra})" if extra else "")
        ax.errorbar(
            [s["mean"] for s in xs], [s["mean"] for s in ys], xerr=_err(xs), yerr=_err(ys),
            marker="o", capsize=3, color=color(points[0][1]), label=label,
        )  # fmt: skip
        for (delta, g), x, y in zip(points, xs, ys, strict=True):
            labels.append((x["mean"], y["mean"], f"δ={delta:g}", color(g)))
    for g in mean_only:  # the MPC on forecast means alone: no chance constraint, its own marker
        x, y = g["metrics"]["path_length_ratio"], g["metrics"]["collision"]
        if not (_ok(x) and _ok(y)):
            continue
        aware = _group_text(g, shown)
        ax.errorbar(
            [x["mean"]], [y["mean"]], xerr=_err([x]), yerr=_err([y]), marker="s", markersize=8,
            markerfacecolor="white", linestyle="none", capsize=3, color=color(g),
            label=f"mean-only MPC (mpc-mean), {g['predictor']}" + (f" ({aware})" if aware else ""),
        )  # fmt: skip
        labels.append((x["mean"], y["mean"], "mean only", color(g)))
    markers = "^vD<>pPX*"
    planner_marker: dict[str, str] = {}
    for g in others:
        x, y = g["metrics"]["path_length_ratio"], g["metrics"]["collision"]
        if not (_ok(x) and _ok(y)):
            continue
        marker = planner_marker.setdefault(g["planner"], markers[len(planner_marker) % len(markers)])
        ax.errorbar(
            [x["mean"]], [y["mean"]], xerr=_err([x]), yerr=_err([y]), marker=marker, markersize=8,
            linestyle="none", capsize=3, color=color(g), label=_label(g, shown),
        )  # fmt: skip
    if not ax.lines:
        ax.text(
            0.5,
            0.5,
            "no successful episodes (path-length ratio over successes)",
            ha="center",
            transform=ax.transAxes,
        )
    ax.set_xlabel("mean path-length ratio over successes (path / straight line, dimensionless)")
    ax.set_ylabel("collision rate (fraction of episodes)")
    title = f"Co-design trade-off across δ (mean, {CONFIDENCE:.0%} CI)"
    ax.set_title(f"{study}: {title}" if study else title, fontsize=10)
    ax.grid(alpha=0.3)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=8)
    fig.tight_layout()
    ax.margins(0.12)  # room for the labels inside the axes
    _place_labels(ax, labels)
    return fig


def plot_tradeoff(
    summary: Sequence[Mapping[str, Any]], path: str | os.PathLike[str], *, study: str | None = None
) -> Path:
    """Collision rate against mean path-length ratio over successes: one line per predictor (and
    other swept options) for the chance-constrained MPC across delta, each point labelled with its δ
    where no other label is; the mean-only MPC (mpc-mean) as a hollow square, named so in the legend; other
    planners as markers."""
    return _save(tradeoff_figure(summary, study=study), path)


SOCIAL_AXES = (
    ("peds_displaced_count", "people displaced > 0.5 m from their robot-free path (mean per episode)"),
    ("proxemics_intimate_frac", "time with someone in the intimate zone (mean fraction of the episode)"),
)


def safety_social_figure(summary: Sequence[Mapping[str, Any]], *, study: str | None = None) -> Any:
    """The figure of :func:`plot_safety_social` (a matplotlib Figure, not saved)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D

    fig, axes = plt.subplots(1, len(SOCIAL_AXES), figsize=(13, 5.5), sharey=True)
    planners = sorted({g["planner"] for g in summary})
    predictors = sorted({g["predictor"] for g in summary})
    color = {p: f"C{i % 10}" for i, p in enumerate(planners)}
    markers = "osD^v<>pPX*"
    marker = {p: markers[i % len(markers)] for i, p in enumerate(predictors)}
    hollow_used = False
    shown = _shown(summary)
    for ax, (metric, what) in zip(axes, SOCIAL_AXES, strict=True):
        labels: list[tuple[float, float, str, Any]] = []
        for g in summary:
            x, y = g["metrics"][metric], g["metrics"]["collision_robot_caused"]
            if not (_ok(x) and _ok(y)):
                continue
            hollow = bool(g.get("blind_replay")) and g.get("blind_replay") == g["n"]
            hollow_used |= hollow and metric == "peds_displaced_count"
            c = color[g["planner"]]
            ax.errorbar(
                [x["mean"]], [y["mean"]], xerr=_err([x]), yerr=_err([y]), marker=marker[g["predictor"]],
                markersize=8, linestyle="none", capsize=3, color=c, alpha=0.9,
                markerfacecolor="white" if hollow else c,
            )  # fmt: skip
            extra = ", ".join(
                t for t in (_options_text(g["options"]) if g["options"] else "", _group_text(g, shown)) if t
            )
            if extra:
                labels.append((x["mean"], y["mean"], extra, c))
        if not ax.lines:
            ax.text(
                0.5, 0.5, f"{metric}: not measured in these episodes", ha="center", transform=ax.transAxes
            )
        ax.set_xlabel(what, fontsize=9)
        ax.grid(alpha=0.3)
        ax.margins(0.15)
        ax.set_title(f"robot-caused contacts against {metric}", fontsize=9)
        fig.tight_layout()
        if labels:
            _place_labels(ax, labels, fontsize=7)
    axes[0].set_ylabel("robot-caused contact rate (fraction of episodes, Wilson CI)")
    handles = [Line2D([], [], color=color[p], marker="o", linestyle="none", label=p) for p in planners]
    handles += [
        Line2D([], [], color="black", marker=marker[p], linestyle="none", markerfacecolor="none",
               label=f"{p} forecasts")
        for p in predictors
    ]  # fmt: skip
    if hollow_used:
        handles.append(
            Line2D([], [], color="grey", marker="o", markerfacecolor="white", linestyle="none",
                   label="hollow: blind replay only (nobody leaves a recording)")
        )  # fmt: skip
    axes[-1].legend(handles=handles, fontsize=8, loc="best")
    title = f"Safety against social cost, lower left is better (mean, {CONFIDENCE:.0%} CI)"
    fig.suptitle(f"{study}: {title}" if study else title, fontsize=10)
    return fig


def plot_safety_social(
    summary: Sequence[Mapping[str, Any]], path: str | os.PathLike[str], *, study: str | None = None
) -> Path:
    """Robot-caused contact rate against social cost: people displaced from their robot-free path
    (left) and intimate-zone time (right), each group a point with its intervals, one colour per
    planner and one marker per predictor, options and swept settings beside their points; a blind
    replay's point hollow (nobody is displaced from a recording)."""
    return _save(safety_social_figure(summary, study=study), path)


def plot_solve_times(rows: Sequence[Mapping[str, Any]], path: str | os.PathLike[str]) -> Path:
    """Box plots of the per-episode median and 99th-percentile solve time (ms) for each planner."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Patch

    planners = sorted({r["planner"] for r in rows})
    fig, ax = plt.subplots(figsize=(max(5.0, 1.6 * len(planners) + 2), 4.5))
    series = (("solve_time_p50_ms", "per-episode p50", "C0"), ("solve_time_p99_ms", "per-episode p99", "C1"))
    positive = True
    drawn = []
    for j, (metric, label, c) in enumerate(series):
        data, pos = [], []
        for i, p in enumerate(planners):
            v = [
                x
                for r in rows
                if r["planner"] == p
                for x in [r["metrics"].get(metric, _NAN)]
                if math.isfinite(x)
            ]
            if v:
                data.append(v)
                pos.append(i + (j - 0.5) * 0.35)
                positive &= min(v) > 0
        if data:
            ax.boxplot(
                data, positions=pos, widths=0.3, patch_artist=True,
                boxprops={"facecolor": c, "alpha": 0.6}, medianprops={"color": "black"},
            )  # fmt: skip
            drawn.append(Patch(facecolor=c, alpha=0.6, label=label))
    if drawn and positive:
        ax.set_yscale("log")
    if not drawn:
        ax.text(0.5, 0.5, "no solve times recorded", ha="center", transform=ax.transAxes)
    ax.set_xticks(range(len(planners)), planners)
    ax.set_xlim(-0.7, len(planners) - 0.3)
    ax.set_xlabel("planner")
    ax.set_ylabel("solve time per control step (ms)")
    ax.set_title("Planner solve-time distributions over episodes")
    ax.grid(alpha=0.3, axis="y")
    ax.legend(handles=drawn or [Patch(facecolor="none", label="no data")], fontsize=8)
    return _save(fig, path)


def plot_violation(summary: Sequence[Mapping[str, Any]], path: str | os.PathLike[str]) -> Path:
    """Mean empirical chance-constraint violation rate (95% t interval) against the nominal delta,
    one series per planner and predictor, with the y = x line."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 5))
    series: dict[tuple[str, str, str], list[tuple[float, Mapping[str, float]]]] = {}
    for g in summary:
        s = g["metrics"]["cc_violation_rate"]
        if math.isfinite(g["nominal_delta"]) and _ok(s):
            key = (g["planner"], g["predictor"], _group_text(g, _shown(summary)))
            series.setdefault(key, []).append((g["nominal_delta"], s))
    top = 0.0
    for i, ((planner, predictor, aware), pts) in enumerate(sorted(series.items())):
        pts.sort(key=lambda p: p[0])
        stats = [s for _, s in pts]
        ax.errorbar(
            [d for d, _ in pts], [s["mean"] for s in stats], yerr=_err(stats), marker="o", capsize=3,
            linestyle="none", color=f"C{i % 10}",
            label=f"{planner}, {predictor}" + (f" ({aware})" if aware else ""),
        )  # fmt: skip
        top = max(
            top, *(d for d, _ in pts), *(s["hi"] if math.isfinite(s["hi"]) else s["mean"] for s in stats)
        )
    top = 1.1 * top if top > 0 else 0.25
    ax.plot([0, top], [0, top], "k--", linewidth=1, label="y = x (violations at the nominal rate)")
    if not series:
        ax.text(0.5, 0.6, "no chance-constrained episodes", ha="center", transform=ax.transAxes)
    ax.set_xlim(-0.02 * top, top)
    ax.set_ylim(-0.02 * top, top)  # a margin: points at 0 are not cut by the axes
    ax.set_xlabel("nominal risk bound δ (probability per constraint)")
    ax.set_ylabel("empirical violation rate (fraction of constrained pairs)")
    ax.set_title(f"Chance constraints: empirical vs nominal (mean, {CONFIDENCE:.0%} CI)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return _save(fig, path)


def sweep_figure(summary: Sequence[Mapping[str, Any]], axis: str, *, study: str | None = None) -> Any:
    """The figure of :func:`plot_sweep` (a matplotlib Figure, not saved)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ax_ = next((a for a in _AXES if a.name == axis and a.numeric), None)
    if ax_ is None:
        raise ConfigError(f"plot_sweep: {axis!r} is not a numeric study axis")
    shown = _shown(summary)
    lines: dict[str, list[Mapping[str, Any]]] = {}
    for g in summary:
        if _value(g, ax_) is not None:
            lines.setdefault(_label(g, shown, leave_out=axis), []).append(g)
    xs_all = _swept(summary, ax_)
    fig, axes = plt.subplots(1, 2, figsize=(12, 5), sharex=True)
    # Lines side by side around each value, so equal rates (all 0 or all 1) stay apart.
    span = min((b - a for a, b in itertools.pairwise(xs_all)), default=1.0)
    step = 0.25 * span / max(len(lines), 1)
    markers = "os^vD<>pPX*"
    for ax, metric, what in (
        (axes[0], "collision", "collision rate"),
        (axes[1], "success", "success rate"),
    ):
        for i, (label, groups) in enumerate(sorted(lines.items())):
            pts = sorted((g for g in groups if _ok(g["metrics"][metric])), key=lambda g: _value(g, ax_))
            if not pts:
                continue
            offset = (i - (len(lines) - 1) / 2) * step
            stats = [g["metrics"][metric] for g in pts]
            ax.errorbar(
                [_value(g, ax_) + offset for g in pts], [st["mean"] for st in stats], yerr=_err(stats),
                marker=markers[i % len(markers)], capsize=3, color=f"C{i % 10}", label=label,
            )  # fmt: skip
        if not ax.lines:
            ax.text(0.5, 0.5, f"no {axis} sweep in these episodes", ha="center", transform=ax.transAxes)
        if xs_all:
            ax.set_xticks(xs_all)
        ax.set_xlabel(ax_.label)
        ax.set_ylabel(f"{what} (fraction of episodes)")
        ax.set_ylim(-0.04, 1.04)
        ax.set_title(f"{what.capitalize()} (mean, {CONFIDENCE:.0%} Wilson CI)")
        ax.grid(alpha=0.3)
    if axes[1].get_legend_handles_labels()[0]:
        axes[1].legend(fontsize=8, title="planner, predictor (options, other axes)", title_fontsize=8)
    title = f"{ax_.key} sweep"
    fig.suptitle(f"{study}: {title}" if study else title[0].upper() + title[1:])
    return fig


def plot_sweep(
    summary: Sequence[Mapping[str, Any]], path: str | os.PathLike[str], axis: str, *, study: str | None = None
) -> Path:
    """Collision rate (left) and success rate (right), each with its 95% Wilson interval, against
    the value of the numeric study axis ``axis`` (its name: ``robot_awareness``,
    ``inattentive_share``, ...), one line per planner, predictor, options and setting of the other
    swept axes: how the planners' ranking changes along the axis. Groups that leave the axis to the
    scenario are left out; ``study`` (its name) titles the figure."""
    return _save(sweep_figure(summary, axis, study=study), path)


def _save(fig: Any, path: str | os.PathLike[str]) -> Path:
    import matplotlib.pyplot as plt

    path = Path(path)
    try:
        fig.tight_layout()
        fig.savefig(path, dpi=120)
    finally:
        plt.close(fig)
    return path


# ---------------------------------------------------------------- the report


def study_progress(outdir: str | os.PathLike[str], finished: int) -> str | None:
    """A line on a study not yet whole: still being written by a batch (its pid), or stopped short
    of the episode count its last batch expanded to; None for a whole study (or an older store that
    did not record its count)."""
    from simcrowd.tooling.batch import lock_holder

    total_text = read_meta(Path(outdir) / DB_NAME, "episodes")
    total = int(total_text) if total_text and total_text.isdigit() else None
    of = f" of {total}" if total is not None else ""
    holder = lock_holder(outdir)
    if holder is not None:
        return (
            f"the study is still running (batch pid {holder}): {finished}{of} episodes finished so far; "
            "this report is of those"
        )
    if total is not None and finished < total:
        return (
            f"the study is incomplete: {finished} of {total} episodes finished (failed ones and those "
            "not yet run are missing); rerun its batch to resume"
        )
    return None


def report(outdir: str | os.PathLike[str]) -> dict[str, Any]:
    """Load, summarise and write ``outdir/report/``: report.md, paired.csv, results.csv,
    results.parquet (with pyarrow), safety-social.png, tradeoff.png, solve_times.png, violation.png,
    and sweep-AXIS.png for each numeric study axis the episodes set to more than one value
    (``paths["sweep-AXIS"]``: sweep-robot_awareness, sweep-inattentive_share, ...).

    Each configuration is reported by its newest episode (:func:`latest`; ``skipped`` counts those
    left out), and an episode repeated under other seeds once (:func:`_distinct`; ``repeats``
    counts those). Returns ``{"table": the headline, "markdown": report.md's text, "summary": [...],
    "paired": [...], "episodes": n run, "distinct": n distinct, "repeats": n, "paths": {name: path},
    "skipped": [why, ...], "progress": :func:`study_progress`'s line or None}``;
    ``paths["parquet"]`` is None (and ``skipped`` says so) without pyarrow.
    """
    rows, superseded = latest(load_results(outdir))
    distinct, repeats = _distinct(rows)
    summary = summarise(distinct, run=rows)
    table = markdown_table(summary)
    bench = benchmark_meta(outdir)
    comparisons = paired_comparisons(distinct, None if bench is None else bench["baselines"])  # a benchmark's
    folder = Path(outdir) / REPORT_DIR
    try:
        folder.mkdir(exist_ok=True)
    except OSError as e:
        raise ConfigError(f"{folder}: cannot make the report folder ({e.strerror})") from None
    md = folder / "report.md"
    title = study_name(outdir) or Path(outdir).resolve().name  # an old store without meta: the folder
    older = f" ({superseded} superseded by a later run of their configuration left out)" if superseded else ""
    progress = study_progress(outdir, len(rows))
    text = f"# {title}\n\n" + (f"**Not final**: {progress}.\n\n" if progress else "")
    text += f"{len(rows)} finished episodes{older}; {_repeats_text(rows, distinct, repeats)}.\n\n"
    if bench is not None:
        text += benchmark_preface(bench) + "\n"
    baselines = None if bench is None else bench["baselines"]
    text += f"{table}\n{health_table(summary)}\n{paired_markdown(comparisons, baselines=baselines)}"
    md.write_text(text)
    paths: dict[str, Path | None] = {
        "markdown": md,
        "paired": write_paired_csv(comparisons, folder / "paired.csv"),
        "csv": write_csv(rows, folder / "results.csv"),
        "parquet": write_parquet(rows, folder / "results.parquet"),
        "safety_social": plot_safety_social(summary, folder / "safety-social.png", study=title),
        "tradeoff": plot_tradeoff(summary, folder / "tradeoff.png", study=title),
        "solve_times": plot_solve_times(rows, folder / "solve_times.png"),
        "violation": plot_violation(summary, folder / "violation.png"),
    }
    for a in _AXES:
        if a.numeric and len(_swept(rows, a)) > 1:
            name = f"sweep-{a.name}"
            paths[name] = plot_sweep(summary, folder / f"{name}.png", a.name, study=study_name(outdir))
    skipped = [] if paths["parquet"] is not None else ["results.parquet: pyarrow is not installed"]
    if superseded:
        skipped.append(
            f"{superseded} superseded episodes: their configuration finished again later (with other "
            "code or an edited scenario file), and only its newest episode is reported"
        )
    return {
        "table": table,
        "markdown": text,
        "summary": summary,
        "paired": comparisons,
        "episodes": len(rows),
        "distinct": len(distinct),
        "repeats": repeats,
        "paths": paths,
        "skipped": skipped,
        "progress": progress,
    }


def _repeats_text(
    rows: Sequence[Mapping[str, Any]], distinct: Sequence[Mapping[str, Any]], repeats: int
) -> str:
    """How many episodes are distinct, and what the repeats were: "40 seed repeats of deterministic
    blind replays counted once" reads as what was measured."""
    if not repeats:
        return f"all {len(distinct)} distinct (no seed repeated another's episode)"
    kept = {id(r) for r in distinct}
    dropped = [r for r in rows if id(r) not in kept]
    replays = sum(_blind_replay(r) for r in dropped)
    what = (
        "blind replays"
        if replays == len(dropped)
        else f"episodes ({replays} of blind replays)"
        if replays
        else "episodes"
    )
    return (
        f"{len(distinct)} distinct: {repeats} seed repeats of {what} that played out identically to "
        "a lower seed (the same outcome metrics) counted once"
    )
