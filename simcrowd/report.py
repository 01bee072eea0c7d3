"""Reports of batch runs: summary tables with 95% confidence intervals, CSV/parquet export, plots.

Reads ``OUTDIR/results.sqlite`` (written by :mod:`simcrowd.batch`) read-only through its store
(:mod:`simcrowd.batch.store`, the schema's one owner), keeps the finished ('done') episodes, each
configuration's newest, groups them by planner, predictor, swept planner options, the crowd's swept
robot awareness, the forecast clock and the time limit (over scenarios and seeds) and writes
``OUTDIR/report/``: ``report.md`` (the table), ``results.csv`` (one line per episode),
``results.parquet`` where pyarrow is installed, and PNG plots — the co-design trade-off curve
(collision rate against path-length ratio across delta), solve-time distributions, the empirical
against nominal chance-constraint violation rate and, for a study that sweeps ``robot_awareness``,
collision and success rates against it.

Confidence intervals: the Wilson score interval for the 0/1 rates (success, collision), a bootstrap
percentile interval (:data:`BOOTSTRAP` resamples, seeded) for the means of the other metrics, so no
interval leaves the range its quantity can take (a solve time, a time or a rate is never negative,
a fraction never above 1), as a Student t interval can on skewed, small samples. A metric without
data in an episode (NaN, stored as null) is left out of that metric's mean, so each metric has its
own n. The report is titled with the study's name; the nominal δ shown is the option the study
wrote (0.2, not the per-step mean 0.19999999999999998).
"""

from __future__ import annotations

import csv
import itertools
import json
import math
import os
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from simcrowd.batch.store import DB_NAME, read_finished, read_meta
from simcrowd.errors import ConfigError
from simcrowd.metrics import METRICS

REPORT_DIR = "report"
CONFIDENCE = 0.95
BOOTSTRAP = 4000  # resamples of a bootstrap interval; seeded, so a report is reproducible

SUMMARY_METRICS: tuple[str, ...] = (
    "success",
    "collision",
    "time_to_goal_s",
    "path_length_ratio",
    "min_distance_m",
    "discomfort_frac",
    "solve_time_p50_ms",
    "cc_violation_rate",
)
RATES: frozenset[str] = frozenset({"success", "collision"})  # 0/1 per episode: Wilson intervals

_NAN = float("nan")
_CONFIG_COLUMNS = ("key", "scenario", "planner", "predictor", "seed", "time_limit_s")
AWARENESS = "robot_awareness"  # the column, where any row has a swept value
CLOCK = "forecast_clock"  # the column, where any row has the "ticks" clock
_TAIL_COLUMNS = ("end_reason", "wall_s", "finished_at", "code_version")


# ---------------------------------------------------------------- loading


def load_results(outdir: str | os.PathLike[str]) -> list[dict[str, Any]]:
    """The finished episodes of ``outdir/results.sqlite``, opened read-only, in key order.

    Each row: key, scenario, planner, options (dict), predictor, seed, time_limit_s,
    robot_awareness (None for episodes of a study that does not sweep it), forecast_clock
    ("control" or "ticks"), metrics (``{key: float}``, null read back as NaN), timings_s,
    end_reason, wall_s, finished_at, code_version.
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
                "time_limit_s": cfg.get("time_limit_s"),
                AWARENESS: cfg.get(AWARENESS),
                CLOCK: cfg.get(CLOCK, "control"),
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
        cfg = json.dumps(
            {k: r.get(k) for k in (*_CONFIG_COLUMNS[1:], AWARENESS, CLOCK, "options")}, sort_keys=True
        )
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


def _awareness_values(rows: Iterable[Mapping[str, Any]]) -> list[float]:
    """The distinct swept robot-awareness values of ``rows`` (rows or summary groups), sorted."""
    return sorted({float(v) for r in rows if (v := r.get(AWARENESS)) is not None})


def _on_ticks(rows: Iterable[Mapping[str, Any]]) -> bool:
    """Whether any of ``rows`` (rows or summary groups) forecast on the ticks clock."""
    return any(r.get(CLOCK, "control") != "control" for r in rows)


# ---------------------------------------------------------------- statistics


def wilson_interval(successes: float, n: int, confidence: float = CONFIDENCE) -> tuple[float, float]:
    """The Wilson score interval of a binomial proportion ``successes / n``; (NaN, NaN) for n = 0."""
    if n <= 0:
        return _NAN, _NAN
    from scipy.stats import norm

    z = float(norm.ppf(0.5 + confidence / 2))
    p = successes / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z / (1 + z * z / n) * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    lo = 0.0 if successes <= 0 else max(0.0, centre - half)  # exact ends, not 1 - 1e-16
    hi = 1.0 if successes >= n else min(1.0, centre + half)
    return lo, hi


def t_interval(values: Iterable[float], confidence: float = CONFIDENCE) -> tuple[float, float, float]:
    """(mean, lo, hi): the Student t interval of the mean of the finite ``values``. The mean alone
    (interval NaN) for one value; all NaN for none."""
    x = np.asarray([v for v in values if math.isfinite(v)], dtype=np.float64)
    if len(x) == 0:
        return _NAN, _NAN, _NAN
    mean = float(x.mean())
    if len(x) == 1:
        return mean, _NAN, _NAN
    from scipy.stats import t

    half = float(t.ppf(0.5 + confidence / 2, len(x) - 1)) * float(x.std(ddof=1)) / math.sqrt(len(x))
    return mean, mean - half, mean + half


def bootstrap_interval(
    values: Iterable[float], confidence: float = CONFIDENCE, *, resamples: int = BOOTSTRAP, seed: int = 0
) -> tuple[float, float, float]:
    """(mean, lo, hi): the bootstrap percentile interval of the mean of the finite ``values``.

    Each end is a mean of values drawn from the data, so the interval stays within the data's range
    (never below 0 for a non-negative quantity). The mean alone (interval NaN) for one value; all
    NaN for none. Seeded: the same values give the same interval.
    """
    x = np.asarray([v for v in values if math.isfinite(v)], dtype=np.float64)
    if len(x) == 0:
        return _NAN, _NAN, _NAN
    mean = float(x.mean())
    if len(x) == 1:
        return mean, _NAN, _NAN
    rng = np.random.default_rng(seed)
    means = x[rng.integers(0, len(x), (resamples, len(x)))].mean(axis=1)
    lo, hi = np.quantile(means, [0.5 - confidence / 2, 0.5 + confidence / 2])
    return mean, float(max(lo, x.min())), float(min(hi, x.max()))


def _stat(name: str, values: Sequence[float]) -> dict[str, float]:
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


_GroupKey = tuple[str, str, tuple[tuple[str, Any], ...], float | None, str, float | None]


def _group_key(row: Mapping[str, Any]) -> _GroupKey:
    aware = row.get(AWARENESS)
    return (
        row["planner"],
        row["predictor"],
        tuple(sorted(row["options"].items())),
        None if aware is None else float(aware),
        row.get(CLOCK, "control"),
        row.get("time_limit_s"),
    )


def summarise(rows: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """One dict per (planner, predictor, planner options, robot awareness, forecast clock, time limit)
    over scenarios and seeds, sorted by those.

    Keys: planner, predictor, options (dict), robot_awareness (None where not swept), forecast_clock,
    time_limit_s (the study's, None for the scenarios' own), n
    (episodes), scenarios, seeds (counts), metrics
    (``{metric: {n, mean, lo, hi}}`` for :data:`SUMMARY_METRICS` and solve_time_p99_ms, 95%
    intervals: Wilson for the rates, bootstrap otherwise) and nominal_delta (the study's ``delta``
    option where it set one, else the mean ``cc_nominal_delta``; NaN for planners without a chance
    constraint).
    """
    groups: dict[_GroupKey, list[Mapping[str, Any]]] = {}
    for row in rows:
        groups.setdefault(_group_key(row), []).append(row)
    out = []
    for (planner, predictor, options, aware, clock, limit), members in sorted(
        groups.items(), key=lambda kv: _sort_key(kv[0])
    ):
        metrics = {
            m: _stat(m, [r["metrics"].get(m, _NAN) for r in members])
            for m in (*SUMMARY_METRICS, "solve_time_p99_ms")
        }
        nominal = [r["metrics"].get("cc_nominal_delta", _NAN) for r in members]
        reported = t_interval(nominal)[0]  # the planners' mean delta, as they reported it
        delta = dict(options).get("delta")
        out.append(
            {
                "planner": planner,
                "predictor": predictor,
                "options": dict(options),
                AWARENESS: aware,
                CLOCK: clock,
                "time_limit_s": limit,
                "n": len(members),
                "scenarios": len({r["scenario"] for r in members}),
                "seeds": len({r["seed"] for r in members}),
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


def _sort_key(key: _GroupKey) -> tuple[str, str, str, bool, float, str, bool, float]:
    planner, predictor, options, aware, clock, limit = key
    opts = json.dumps([[k, v] for k, v in options])
    return planner, predictor, opts, aware is None, aware or 0.0, clock, limit is None, limit or 0.0


# ---------------------------------------------------------------- table and exports


def _num(v: float) -> str:
    if not math.isfinite(v):
        return "–"
    if v == 0:
        return "0"
    return f"{v:.3g}" if abs(v) < 1000 else f"{v:.0f}"


def _options_text(options: Mapping[str, Any]) -> str:
    return ", ".join(f"{k}={v}" for k, v in sorted(options.items())) or "–"


def markdown_table(summary: Sequence[Mapping[str, Any]]) -> str:
    """The summary as a markdown table: mean [lo, hi] (95% interval) per metric, a header line first;
    a robot_awareness column after the options where any group has a swept value, a forecast_clock
    column where any group forecast on the ticks clock, and a time_limit_s column where the groups'
    time limits differ (a study rerun into the same folder with another)."""
    lines = [
        f"Mean over episodes (scenarios x seeds) with its {CONFIDENCE:.0%} confidence interval as "
        "[lo, hi]: Wilson score interval for the success and collision rates, bootstrap percentile for "
        "the other means (within each quantity's range); episodes without a value are left out (the "
        "metric's own n shown where smaller); "
        "nominal δ is the chance constraint's risk bound.",
        "",
    ]
    aware, ticks = bool(_awareness_values(summary)), _on_ticks(summary)
    limits = len({g.get("time_limit_s") for g in summary}) > 1
    config = [
        "planner",
        "predictor",
        "options",
        *([AWARENESS] if aware else []),
        *([CLOCK] if ticks else []),
        *(["time_limit_s"] if limits else []),
        "n",
    ]
    head = [*config, *SUMMARY_METRICS, "nominal δ"]
    lines.append("| " + " | ".join(head) + " |")
    lines.append("|" + "|".join(["---"] * (len(config) - 1) + ["---:"] * (len(head) - len(config) + 1)) + "|")
    for g in summary:
        cells = [g["planner"], g["predictor"], _options_text(g["options"])]
        if aware:
            cells.append("–" if g.get(AWARENESS) is None else f"{g[AWARENESS]:g}")
        if ticks:
            cells.append(g[CLOCK])
        if limits:
            cells.append("–" if g.get("time_limit_s") is None else f"{g['time_limit_s']:g}")
        cells.append(str(g["n"]))
        for m in SUMMARY_METRICS:
            s = g["metrics"][m]
            text = _num(s["mean"])
            if math.isfinite(s["lo"]):
                text += f" [{_num(s['lo'])}, {_num(s['hi'])}]"
            if s["n"] != g["n"]:
                text += f" (n={s['n']})"
            cells.append(text)
        cells.append(_num(g["nominal_delta"]))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _columns(rows: Sequence[Mapping[str, Any]]) -> tuple[list[str], list[str], list[str]]:
    options = sorted({k for r in rows for k in r["options"]})
    seen = {k for r in rows for k in r["metrics"]}
    metrics = [*METRICS, *sorted(seen - set(METRICS))]
    timings = sorted({k for r in rows for k in r.get("timings_s", {})})
    return options, metrics, timings


def _records(rows: Sequence[Mapping[str, Any]]) -> tuple[list[str], list[list[Any]]]:
    """Flat columns: config (robot_awareness too where any row has it, forecast_clock where any row
    is on the ticks clock), ``option.NAME``, every metric, ``timing_s.NAME``, the rest."""
    options, metrics, timings = _columns(rows)
    config = (
        *_CONFIG_COLUMNS,
        *((AWARENESS,) if _awareness_values(rows) else ()),
        *((CLOCK,) if _on_ticks(rows) else ()),
    )
    header = [
        *config,
        *(f"option.{k}" for k in options),
        *metrics,
        *(f"timing_s.{k}" for k in timings),
        *_TAIL_COLUMNS,
    ]
    table = []
    for r in rows:
        table.append(
            [
                *(r.get(c) for c in config),
                *(r["options"].get(k) for k in options),
                *(_tidy(k, r["metrics"].get(k, _NAN)) for k in metrics),
                *(r.get("timings_s", {}).get(k, _NAN) for k in timings),
                *(r.get(c) for c in _TAIL_COLUMNS),
            ]
        )
    return header, table


def _tidy(metric: str, v: float) -> float:
    """``cc_nominal_delta`` is a mean of the option's copies: stored as the option was written."""
    return _as_written(v) if metric == "cc_nominal_delta" else v


def write_csv(rows: Sequence[Mapping[str, Any]], path: str | os.PathLike[str]) -> Path:
    """One line per episode: config columns (robot_awareness where swept, forecast_clock where
    any is "ticks"), ``option.NAME`` per
    swept option, every metric of :data:`METRICS` (empty where the episode has no value),
    ``timing_s.NAME``, end reason and more."""
    path = Path(path)
    header, table = _records(rows)
    with path.open("w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(header)
        for line in table:
            w.writerow(
                ["" if v is None or (isinstance(v, float) and not math.isfinite(v)) else v for v in line]
            )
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
    """Asymmetric error bars (2, N) from {mean, lo, hi}; 0 where the interval is undefined."""
    lo = np.array([s["mean"] - s["lo"] for s in stats], dtype=np.float64)
    hi = np.array([s["hi"] - s["mean"] for s in stats], dtype=np.float64)
    return np.nan_to_num(np.vstack([lo, hi]), nan=0.0)


def _ok(s: Mapping[str, float]) -> bool:
    return math.isfinite(s["mean"])


def _group_text(g: Mapping[str, Any], *, awareness: bool = True) -> str:
    """ "awareness=A" for a group of a robot-awareness sweep (where ``awareness``), "ticks clock" for
    one forecast on the ticks, both joined by a comma; "" for neither."""
    parts = []
    if awareness and g.get(AWARENESS) is not None:
        parts.append(f"awareness={g[AWARENESS]:g}")
    if g.get(CLOCK, "control") != "control":
        parts.append(f"{g[CLOCK]} clock")
    return ", ".join(parts)


def _label(g: Mapping[str, Any], *, awareness: bool = True) -> str:
    """ "planner, predictor (options[, awareness=A][, ticks clock])": one legend entry per group."""
    extra = [x for x in (_options_text(g["options"]) if g["options"] else "",) if x]
    if _group_text(g, awareness=awareness):
        extra.append(_group_text(g, awareness=awareness))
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

    def color(g: Mapping[str, Any]) -> Any:  # one per predictor (and swept robot awareness)
        return colors.setdefault((g["predictor"], _group_text(g)), f"C{len(colors) % 10}")

    curves: dict[tuple[str, str], list[tuple[float, Mapping[str, Any]]]] = {}
    mean_only: list[Mapping[str, Any]] = []
    others = []
    for g in summary:
        opts = dict(g["options"])
        aware = _group_text(g)  # a robot-awareness sweep, the ticks clock: one curve each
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
        aware = _group_text(g)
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
            linestyle="none", capsize=3, color=color(g), label=_label(g),
        )  # fmt: skip
    if not ax.lines:
        ax.text(0.5, 0.5, "no episodes with a path-length ratio", ha="center", transform=ax.transAxes)
    ax.set_xlabel("mean path-length ratio (path / straight line, dimensionless)")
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
    """Collision rate against mean path-length ratio: one line per predictor (and other swept
    options) for the chance-constrained MPC across delta, each point labelled with its δ where no
    other label is; the mean-only MPC (mpc-mean) as a hollow square, named so in the legend; other
    planners as markers."""
    return _save(tradeoff_figure(summary, study=study), path)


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
            key = (g["planner"], g["predictor"], _group_text(g))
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


def plot_awareness(
    summary: Sequence[Mapping[str, Any]], path: str | os.PathLike[str], *, study: str | None = None
) -> Path:
    """Collision rate (left) and success rate (right), each with its 95% Wilson interval, against
    the crowd's robot awareness (0: pedestrians ignore the robot, 0.5: reciprocal avoidance, 1: they
    give way completely), one line per (planner, predictor, options): how the planners' ranking
    changes when people notice the robot less. Groups without a swept awareness are left out;
    ``study`` (its name) titles the figure."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    lines: dict[str, list[Mapping[str, Any]]] = {}
    for g in summary:
        if g.get(AWARENESS) is not None:
            lines.setdefault(_label(g, awareness=False), []).append(g)
    xs_all = _awareness_values(summary)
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
            pts = sorted((g for g in groups if _ok(g["metrics"][metric])), key=lambda g: g[AWARENESS])
            if not pts:
                continue
            offset = (i - (len(lines) - 1) / 2) * step
            stats = [g["metrics"][metric] for g in pts]
            ax.errorbar(
                [g[AWARENESS] + offset for g in pts], [st["mean"] for st in stats], yerr=_err(stats),
                marker=markers[i % len(markers)], capsize=3, color=f"C{i % 10}", label=label,
            )  # fmt: skip
        if not ax.lines:
            ax.text(
                0.5, 0.5, "no robot-awareness sweep in these episodes", ha="center", transform=ax.transAxes
            )
        ax.set_xticks(xs_all or [0.0, 0.5, 1.0])
        ax.set_xlabel("crowd's robot awareness (0 ignores the robot, 0.5 reciprocal, 1 gives way)")
        ax.set_ylabel(f"{what} (fraction of episodes)")
        ax.set_ylim(-0.04, 1.04)
        ax.set_title(f"{what.capitalize()} (mean, {CONFIDENCE:.0%} Wilson CI)")
        ax.grid(alpha=0.3)
    if axes[1].get_legend_handles_labels()[0]:
        axes[1].legend(fontsize=8, title="planner, predictor (options)", title_fontsize=8)
    fig.suptitle(f"{study}: robot awareness sweep" if study else "Robot awareness sweep")
    return _save(fig, path)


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


def report(outdir: str | os.PathLike[str]) -> dict[str, Any]:
    """Load, summarise and write ``outdir/report/``: report.md, results.csv, results.parquet (with
    pyarrow), tradeoff.png, solve_times.png, violation.png, and awareness.png where the episodes
    sweep the crowd's robot awareness over more than one value (``paths["awareness"]`` only then).

    Each configuration is reported by its newest episode (:func:`latest`; ``skipped`` counts those
    left out). Returns ``{"table": markdown, "summary": [...], "episodes": n, "paths": {name:
    path}, "skipped": [why, ...]}``; ``paths["parquet"]`` is None (and ``skipped`` says so) without
    pyarrow.
    """
    rows, superseded = latest(load_results(outdir))
    summary = summarise(rows)
    table = markdown_table(summary)
    folder = Path(outdir) / REPORT_DIR
    try:
        folder.mkdir(exist_ok=True)
    except OSError as e:
        raise ConfigError(f"{folder}: cannot make the report folder ({e.strerror})") from None
    md = folder / "report.md"
    title = study_name(outdir) or Path(outdir).resolve().name  # an old store without meta: the folder
    older = f" ({superseded} superseded by a later run of their configuration left out)" if superseded else ""
    md.write_text(f"# {title}\n\n{len(rows)} finished episodes{older}.\n\n{table}")
    paths: dict[str, Path | None] = {
        "markdown": md,
        "csv": write_csv(rows, folder / "results.csv"),
        "parquet": write_parquet(rows, folder / "results.parquet"),
        "tradeoff": plot_tradeoff(summary, folder / "tradeoff.png", study=title),
        "solve_times": plot_solve_times(rows, folder / "solve_times.png"),
        "violation": plot_violation(summary, folder / "violation.png"),
    }
    if len(_awareness_values(rows)) > 1:
        paths["awareness"] = plot_awareness(summary, folder / "awareness.png", study=study_name(outdir))
    skipped = [] if paths["parquet"] is not None else ["results.parquet: pyarrow is not installed"]
    if superseded:
        skipped.append(
            f"{superseded} superseded episodes: their configuration finished again later (with other "
            "code or an edited scenario file), and only its newest episode is reported"
        )
    return {"table": table, "summary": summary, "episodes": len(rows), "paths": paths, "skipped": skipped}
