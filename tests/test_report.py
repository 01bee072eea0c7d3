"""Batch reports: a real tiny batch into a real results.sqlite, then the table, CSV, parquet, plots.

The batch (circle-5 cut to 3 simulated seconds: the MPC at two deltas and go-to-goal, cv forecasts,
two seeds; 6 episodes) runs once for the module, ~10 s.
"""

from __future__ import annotations

import csv
import math
import sqlite3
from pathlib import Path
from typing import Any

import pytest

from simcrowd.batch import DB_NAME, run_batch
from simcrowd.errors import ConfigError
from simcrowd.metrics import METRICS
from simcrowd.report import (
    SUMMARY_METRICS,
    bootstrap_interval,
    latest,
    load_results,
    markdown_table,
    plot_awareness,
    report,
    study_name,
    summarise,
    t_interval,
    tradeoff_figure,
    wilson_interval,
)

STUDY = """
scenarios = ["circle-5"]
predictors = ["cv"]
seeds = [0, 1]
time_limit_s = 3.0

[[planners]]
name = "mpc"
grid = { delta = [0.05, 0.2] }

[[planners]]
name = "go-to-goal"
"""

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def outdir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("report")
    study = root / "study.toml"
    study.write_text(STUDY)
    out = root / "out"
    summary = run_batch(study, out, progress=False)
    assert summary["done"] == 6 and summary["failed"] == 0
    return out


@pytest.fixture(scope="module")
def written(outdir: Path) -> dict[str, Any]:
    return report(outdir)


def test_wilson_interval_known_values() -> None:
    lo, hi = wilson_interval(5, 10)
    assert lo == pytest.approx(0.2366, abs=5e-4) and hi == pytest.approx(0.7634, abs=5e-4)
    lo, hi = wilson_interval(0, 10)  # never: the lower end at 0, the upper end z^2 / (n + z^2)
    assert lo == 0.0 and hi == pytest.approx(1.96**2 / (10 + 1.96**2), abs=1e-3)
    lo, hi = wilson_interval(10, 10)
    assert hi == 1.0 and lo == pytest.approx(1 - 0.2775, abs=1e-3)
    assert all(math.isnan(v) for v in wilson_interval(0, 0))


def test_t_interval_known_values() -> None:
    # mean 3, sd sqrt(2.5), t(0.975, 4) = 2.7764: half-width 2.7764 * 1.5811 / sqrt(5) = 1.9632
    mean, lo, hi = t_interval([1.0, 2.0, 3.0, 4.0, 5.0])
    assert mean == 3.0
    assert lo == pytest.approx(3 - 1.9632, abs=1e-3) and hi == pytest.approx(3 + 1.9632, abs=1e-3)
    mean, lo, hi = t_interval([1.0, float("nan"), 3.0])  # NaN skipped: n = 2, t(0.975, 1) = 12.706
    assert mean == 2.0 and hi - mean == pytest.approx(12.706, abs=1e-2)
    assert t_interval([7.0])[0] == 7.0 and math.isnan(t_interval([7.0])[1])
    assert all(math.isnan(v) for v in t_interval([float("nan")]))


def test_summarise_hand_made_rows() -> None:
    def row(planner: str, delta: float | None, seed: int, success: float, ttg: float) -> dict[str, Any]:
        return {
            "key": f"{planner}{delta}{seed}", "scenario": "s", "planner": planner, "predictor": "cv",
            "seed": seed, "options": {} if delta is None else {"delta": delta},
            "metrics": {"success": success, "collision": 1 - success, "time_to_goal_s": ttg},
        }  # fmt: skip

    nan = float("nan")
    rows = [row("mpc", 0.1, s, float(s < 5), 10.0 + s if s < 5 else nan) for s in range(10)]
    rows += [row("go-to-goal", None, 0, 1.0, 8.0)]
    summary = summarise(rows)
    assert [(g["planner"], g["options"], g["n"]) for g in summary] == [
        ("go-to-goal", {}, 1),
        ("mpc", {"delta": 0.1}, 10),
    ]
    mpc = summary[1]["metrics"]
    assert mpc["success"]["mean"] == 0.5
    assert (mpc["success"]["lo"], mpc["success"]["hi"]) == pytest.approx((0.2366, 0.7634), abs=5e-4)
    assert mpc["time_to_goal_s"]["n"] == 5 and mpc["time_to_goal_s"]["mean"] == 12.0
    assert mpc["path_length_ratio"]["n"] == 0  # a metric no row has: no data, not an error
    table = markdown_table(summary)
    assert "(n=5)" in table and "0.5 [0.237, 0.763]" in table


def test_load_results_reads_only_done_rows(outdir: Path) -> None:
    rows = load_results(outdir)
    assert len(rows) == 6
    assert {(r["planner"], tuple(r["options"].items())) for r in rows} == {
        ("mpc", (("delta", 0.05),)),
        ("mpc", (("delta", 0.2),)),
        ("go-to-goal", ()),
    }
    assert all(set(METRICS) <= set(r["metrics"]) for r in rows)
    assert all(math.isnan(r["metrics"]["time_to_goal_s"]) for r in rows)  # null (3 s: nobody arrives)


def test_report_table_one_row_per_group(written: dict[str, Any], outdir: Path) -> None:
    md = written["paths"]["markdown"]
    assert md == outdir / "report" / "report.md"
    text = md.read_text()
    assert "95% confidence interval as [lo, hi]" in text and "Wilson" in text and "bootstrap" in text
    assert text.startswith("# study\n")  # titled with the study's name (the file's stem here)
    lines = [ln for ln in text.splitlines() if ln.startswith("| ")]
    header, body = lines[0], lines[1:]
    assert all(m in header for m in SUMMARY_METRICS)
    cells = [[c.strip() for c in ln.strip("|").split("|")] for ln in body]
    assert sorted((c[0], c[1], c[2], c[3]) for c in cells) == [
        ("go-to-goal", "cv", "–", "2"),
        ("mpc", "cv", "delta=0.05", "2"),
        ("mpc", "cv", "delta=0.2", "2"),
    ]
    assert written["table"] in text
    assert [g["n"] for g in written["summary"]] == [2, 2, 2]


def test_report_csv_one_line_per_episode(written: dict[str, Any]) -> None:
    with written["paths"]["csv"].open(newline="") as f:
        lines = list(csv.DictReader(f))
    assert len(lines) == 6
    assert set(METRICS) <= set(lines[0])
    assert {"key", "scenario", "planner", "predictor", "seed", "option.delta"} <= set(lines[0])
    assert sorted(ln["option.delta"] for ln in lines) == ["", "", "0.05", "0.05", "0.2", "0.2"]
    assert all(ln["time_to_goal_s"] == "" for ln in lines)  # no value: an empty cell, not "nan"
    assert all(0.0 <= float(ln["collision"]) <= 1.0 for ln in lines)


def test_report_parquet_or_skipped(written: dict[str, Any]) -> None:
    try:
        import pyarrow.parquet as pq
    except ImportError:
        assert written["paths"]["parquet"] is None
        assert any("pyarrow" in s for s in written["skipped"])
        return
    table = pq.read_table(written["paths"]["parquet"])
    assert table.num_rows == 6 and set(METRICS) <= set(table.column_names)
    assert table.column("time_to_goal_s").null_count == 6


@pytest.mark.parametrize("name", ["tradeoff", "solve_times", "violation"])
def test_report_plots_are_valid_pngs(written: dict[str, Any], name: str) -> None:
    import matplotlib.image

    path = written["paths"][name]
    assert path.parent.name == "report" and path.suffix == ".png"
    assert path.read_bytes()[:8] == PNG_SIGNATURE
    image = matplotlib.image.imread(path)
    assert image.ndim == 3 and image.shape[0] > 100 and image.shape[1] > 100
    assert image.std() > 0  # something drawn, not a blank canvas


def test_report_leaves_the_database_alone(written: dict[str, Any], outdir: Path) -> None:
    with sqlite3.connect(outdir / DB_NAME) as db:
        assert db.execute("SELECT COUNT(*) FROM episodes").fetchone() == (6,)


def test_missing_folder_or_database_is_one_line_config_error(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="no such folder") as e:
        report(tmp_path / "nowhere")
    assert "\n" not in str(e.value)
    with pytest.raises(ConfigError, match=DB_NAME) as e:
        load_results(tmp_path)
    assert "\n" not in str(e.value)
    assert not (tmp_path / DB_NAME).exists()  # read-only: opening did not create it


def test_no_finished_episodes_is_config_error(tmp_path: Path) -> None:
    with sqlite3.connect(tmp_path / DB_NAME) as db:
        db.execute("CREATE TABLE episodes (key TEXT, config TEXT, status TEXT, metrics TEXT, timings TEXT,"
                   " end_reason TEXT, wall_s REAL, finished_at TEXT, code_version TEXT)")  # fmt: skip
        db.execute("INSERT INTO episodes VALUES ('k', '{}', 'failed', NULL, NULL, NULL, 0, 'now', 'v')")
    db.close()
    with pytest.raises(ConfigError, match=r"no finished episodes \(1 failed\)") as e:
        load_results(tmp_path)
    assert "\n" not in str(e.value)
    (tmp_path / "junk").mkdir()
    (tmp_path / "junk" / DB_NAME).write_text("not a database")
    with pytest.raises(ConfigError, match="not a simcrowd results database"):
        load_results(tmp_path / "junk")


def test_a_study_without_the_awareness_sweep_has_no_awareness_column_or_plot(
    written: dict[str, Any], outdir: Path
) -> None:
    assert all(r["robot_awareness"] is None for r in load_results(outdir))
    assert all(g["robot_awareness"] is None for g in written["summary"])
    assert "robot_awareness" not in written["table"] and "awareness" not in written["paths"]
    with written["paths"]["csv"].open(newline="") as f:
        assert "robot_awareness" not in next(csv.reader(f))
    assert not (outdir / "report" / "awareness.png").exists()


# ---------------------------------------------------------------- robot-awareness sweeps

AWARE_STUDY = """
scenarios = ["circle-5"]
predictors = ["cv"]
seeds = [0]
time_limit_s = 2.0
robot_awareness = [0.0, 1.0]

[[planners]]
name = "go-to-goal"
"""


@pytest.fixture(scope="module")
def aware_outdir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("aware")
    study = root / "aware-tiny.toml"
    study.write_text(AWARE_STUDY)
    out = root / "out"
    summary = run_batch(study, out, progress=False)
    assert summary["done"] == 2 and summary["failed"] == 0
    return out


def test_awareness_rows_group_and_plot(aware_outdir: Path) -> None:
    import matplotlib.image

    rows = load_results(aware_outdir)
    assert sorted(r["robot_awareness"] for r in rows) == [0.0, 1.0]
    assert study_name(aware_outdir) == "aware-tiny"
    written = report(aware_outdir)
    assert [(g["planner"], g["robot_awareness"], g["n"]) for g in written["summary"]] == [
        ("go-to-goal", 0.0, 1),
        ("go-to-goal", 1.0, 1),
    ]
    lines = [ln for ln in written["table"].splitlines() if ln.startswith("| ")]
    cells = [[c.strip() for c in ln.strip("|").split("|")] for ln in lines]
    assert cells[0][:5] == ["planner", "predictor", "options", "robot_awareness", "n"]
    assert [c[3] for c in cells[1:]] == ["0", "1"]
    with written["paths"]["csv"].open(newline="") as f:
        assert sorted(ln["robot_awareness"] for ln in csv.DictReader(f)) == ["0.0", "1.0"]
    png = written["paths"]["awareness"]
    assert png == aware_outdir / "report" / "awareness.png" and png.stat().st_size > 0
    assert png.read_bytes()[:8] == PNG_SIGNATURE
    image = matplotlib.image.imread(png)
    assert image.shape[0] > 100 and image.shape[1] > 100 and image.std() > 0


def test_summarise_groups_by_awareness_hand_made() -> None:
    def row(planner: str, aware: float | None, seed: int, collision: float) -> dict[str, Any]:
        return {
            "key": f"{planner}{aware}{seed}", "scenario": "s", "planner": planner, "predictor": "cv",
            "seed": seed, "options": {}, "robot_awareness": aware,
            "metrics": {"success": 1 - collision, "collision": collision},
        }  # fmt: skip

    rows = [row("mpc", a, s, float(a == 0.0 and s < 3)) for a in (1.0, 0.0) for s in range(4)]
    rows += [row("go-to-goal", 0.5, 0, 1.0), row("go-to-goal", None, 0, 0.0)]
    summary = summarise(rows)
    assert [(g["planner"], g["robot_awareness"], g["n"]) for g in summary] == [
        ("go-to-goal", 0.5, 1),
        ("go-to-goal", None, 1),  # not swept: after the swept values
        ("mpc", 0.0, 4),
        ("mpc", 1.0, 4),
    ]
    assert summary[2]["metrics"]["collision"]["mean"] == 0.75
    assert summary[3]["metrics"]["collision"]["mean"] == 0.0
    assert "| go-to-goal | cv | – | – | 1 |" in markdown_table(summary)


def test_a_ticks_clock_study_groups_apart_and_says_so(
    tmp_path: Path, outdir: Path, written: dict[str, Any]
) -> None:
    """A study on the ticks clock gets a forecast_clock column (table and CSV) and its own groups
    and legend entries; a study on the control clock (the module's) has neither column."""
    study = tmp_path / "ticks.toml"
    study.write_text(STUDY.replace("time_limit_s = 3.0\n", 'time_limit_s = 3.0\nforecast_clock = "ticks"\n'))
    out = tmp_path / "out"
    assert run_batch(study, out, progress=False)["done"] == 6
    ticks = report(out)
    assert {g["forecast_clock"] for g in ticks["summary"]} == {"ticks"}
    lines = [ln for ln in ticks["table"].splitlines() if ln.startswith("| ")]
    cells = [[c.strip() for c in ln.strip("|").split("|")] for ln in lines]
    assert cells[0][:5] == ["planner", "predictor", "options", "forecast_clock", "n"]
    assert [c[3] for c in cells[1:]] == ["ticks"] * 3
    with ticks["paths"]["csv"].open(newline="") as f:
        assert [ln["forecast_clock"] for ln in csv.DictReader(f)] == ["ticks"] * 6
    with written["paths"]["csv"].open(newline="") as f:
        assert "forecast_clock" not in next(csv.reader(f))
    assert "forecast_clock" not in written["table"]
    # Both clocks in one store (a study rerun into the same folder on the other clock): apart.
    both = summarise([*load_results(outdir), *load_results(out)])
    assert [(g["planner"], g["options"], g["forecast_clock"]) for g in both][:2] == [
        ("go-to-goal", {}, "control"),
        ("go-to-goal", {}, "ticks"),
    ]
    assert len(both) == 6
    fig = tradeoff_figure(both)
    legend = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    assert "go-to-goal, cv (ticks clock)" in legend and "go-to-goal, cv" in legend
    assert "chance-constrained MPC (mpc), cv (ticks clock)" in legend


def test_a_configuration_run_again_is_reported_once_by_its_newest_episode(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Edited code gives the same configuration a new key; the store keeps both episodes, the
    report counts the newest alone (and says so). Another time limit is another group."""
    import simcrowd.batch.study

    study = tmp_path / "tiny.toml"
    study.write_text(AWARE_STUDY.replace("robot_awareness = [0.0, 1.0]\n", ""))
    out = tmp_path / "out"
    for version in ("0+old", "0+new"):
        monkeypatch.setattr(simcrowd.batch.study, "code_version", lambda v=version: v)
        assert run_batch(study, out, progress=False)["done"] == 1
    assert len(load_results(out)) == 2  # both kept in the store
    written = report(out)
    (group,) = written["summary"]
    assert group["n"] == 1 and written["episodes"] == 1
    assert any(note.startswith("1 superseded episodes") for note in written["skipped"])
    newest = max(load_results(out), key=lambda r: r["finished_at"])
    with written["paths"]["csv"].open(newline="") as f:
        assert [ln["key"] for ln in csv.DictReader(f)] == [newest["key"]]
    assert "1 finished episodes (1 superseded" in written["paths"]["markdown"].read_text()
    # A time limit of its own: kept, and grouped apart, with the column the table then needs.
    study.write_text(AWARE_STUDY.replace("robot_awareness = [0.0, 1.0]\n", "").replace("2.0", "3.0"))
    assert run_batch(study, out, progress=False)["done"] == 1
    written = report(out)
    assert [(g["time_limit_s"], g["n"]) for g in written["summary"]] == [(2.0, 1), (3.0, 1)]
    header = next(ln for ln in written["table"].splitlines() if ln.startswith("| planner"))
    assert header.startswith("| planner | predictor | options | time_limit_s | n |")


def test_latest_keeps_each_configurations_newest_row() -> None:
    def row(seed: int, version: str, at: str, **cfg: Any) -> dict[str, Any]:
        base = {"scenario": "s", "planner": "p", "predictor": "cv", "seed": seed, "time_limit_s": None,
                "robot_awareness": None, "forecast_clock": "control", "options": {}}  # fmt: skip
        return {**base, **cfg, "code_version": version, "finished_at": at, "key": version + str(seed)}

    rows = [
        row(0, "b", "2026-01-02"), row(0, "a", "2026-01-01"), row(1, "a", "2026-01-01"),
        row(0, "a", "2026-01-01", forecast_clock="ticks"), row(0, "a", "2026-01-01", options={"x": 1}),
    ]  # fmt: skip
    kept, left_out = latest(rows)
    assert left_out == 1 and [r["key"] for r in kept] == ["b0", "a1", "a0", "a0"]


def test_plot_awareness_draws_each_planner(tmp_path: Path) -> None:
    """A hand-made summary of three planners over four values: a valid, non-blank PNG."""
    import matplotlib.image

    def group(planner: str, aware: float, p: float) -> dict[str, Any]:
        lo, hi = wilson_interval(p * 12, 12)
        stat = {"n": 12, "mean": p, "lo": lo, "hi": hi}
        flip = {"n": 12, "mean": 1 - p, "lo": 1 - hi, "hi": 1 - lo}
        return {"planner": planner, "predictor": "cv", "options": {}, "robot_awareness": aware,
                "metrics": {"collision": stat, "success": flip}}  # fmt: skip

    summary = [
        group(name, a, max(0.0, base - a * slope))
        for name, base, slope in (("go-to-goal", 0.9, 0.8), ("mpc", 0.4, 0.4), ("stop-and-wait", 0.0, 0.0))
        for a in (0.0, 0.25, 0.5, 1.0)
    ]
    path = plot_awareness(summary, tmp_path / "aw.png", study="hand-made")
    assert path.read_bytes()[:8] == PNG_SIGNATURE
    image = matplotlib.image.imread(path)
    assert image.shape[1] > image.shape[0] > 100 and image.std() > 0


def test_intervals_never_leave_the_quantitys_range() -> None:
    # Skewed, small and non-negative, as solve times are: Student t would go below 0 here.
    times = [0.1, 0.1, 0.2, 0.1, 9.0]
    assert t_interval(times)[1] < 0
    mean, lo, hi = bootstrap_interval(times)
    assert 0.1 <= lo < mean < hi <= 9.0
    assert bootstrap_interval(times) == (mean, lo, hi)  # seeded: the same report twice
    mean, lo, hi = bootstrap_interval([1.0, 2.0, 3.0, 4.0, 5.0] * 8)
    assert lo < 3.0 < hi and hi - lo == pytest.approx(2 * 1.96 * 1.4142 / math.sqrt(40), rel=0.2)


def test_summary_intervals_stay_within_bounds(written: dict[str, Any]) -> None:
    for g in written["summary"]:
        for name, st in g["metrics"].items():
            if math.isfinite(st["lo"]) and name != "min_distance_m":  # surface distance may be < 0
                assert st["lo"] >= 0, (g["planner"], name)
            if name in ("success", "collision", "discomfort_frac", "cc_violation_rate") and math.isfinite(
                st["hi"]
            ):
                assert st["hi"] <= 1, (g["planner"], name)


def test_the_nominal_delta_is_the_value_the_study_wrote(written: dict[str, Any]) -> None:
    deltas = sorted(g["nominal_delta"] for g in written["summary"] if g["planner"] == "mpc")
    assert deltas == [0.05, 0.2]
    text = (written["paths"]["csv"]).read_text()
    assert "0.19999999999999998" not in text and "0.04999999999999999" not in text


def tradeoff_group(planner: str, options: dict[str, Any], x: float, y: float) -> dict[str, Any]:
    def stat(m: float) -> dict[str, float]:
        return {"n": 4, "mean": m, "lo": max(0.0, m - 0.05), "hi": m + 0.05}

    metrics = {"path_length_ratio": stat(x), "collision": stat(y)}
    return {
        "planner": planner,
        "predictor": "cv",
        "options": options,
        "robot_awareness": None,
        "metrics": metrics,
    }


def test_tradeoff_labels_never_overlap_and_the_legend_names_the_mean_only_mpc() -> None:
    summary = [tradeoff_group("mpc", {"delta": d}, 1.05, 0.0) for d in (0.01, 0.02, 0.05, 0.1, 0.2)]
    summary += [tradeoff_group("mpc-mean", {}, 1.05, 0.0), tradeoff_group("go-to-goal", {}, 1.0, 0.5)]
    fig = tradeoff_figure(summary, study="the-study")
    ax = fig.axes[0]
    renderer = fig.canvas.get_renderer()
    boxes = [t.get_window_extent(renderer) for t in ax.texts]
    assert len(boxes) == 6  # five deltas and the mean-only point, all at one spot
    assert not any(a.overlaps(b) for i, a in enumerate(boxes) for b in boxes[i + 1 :])
    legend = [t.get_text() for t in ax.get_legend().get_texts()]
    assert "mean-only MPC (mpc-mean), cv" in legend and ax.get_title().startswith("the-study")
    import matplotlib.pyplot as plt

    plt.close(fig)
