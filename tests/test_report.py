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

import numpy as np
import pytest
from conftest import shared_toml

from simcrowd.core.errors import ConfigError
from simcrowd.simulation.metrics import METRICS
from simcrowd.tooling.batch import DB_NAME, run_batch
from simcrowd.tooling.report import (
    HEALTH_METRICS,
    bootstrap_interval,
    health_table,
    latest,
    load_results,
    markdown_table,
    paired_comparisons,
    paired_markdown,
    plot_sweep,
    report,
    scenario_info,
    study_name,
    success_no_robot_caused,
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
HEADLINE_COLUMNS = [
    "success_no_robot_caused¹", "collision", "collision_robot_caused", "peds_displaced_count²",
    "max_displacement_m²", "ttc_below_2s_frac", "proxemics_intimate_frac", "path_length_ratio³",
    "time_to_goal_s³", "spl", "min_distance_m p10⁴",
]  # fmt: skip


def tables(text: str) -> list[list[list[str]]]:
    """The markdown tables of ``text`` in order, each as its rows of cells (the header first, the
    alignment row left out)."""
    out: list[list[list[str]]] = []
    block: list[list[str]] = []
    for ln in [*text.splitlines(), ""]:
        if ln.startswith("| "):
            block.append([c.strip() for c in ln.strip("|").split("|")])
        elif not ln.startswith("|") and block:
            out.append(block)
            block = []
    return out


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
    assert written["progress"] is None  # a whole study, no batch writing: no "not final" note
    md = written["paths"]["markdown"]
    assert md == outdir / "report" / "report.md"
    text = md.read_text()
    assert "95% confidence interval as [lo, hi]" in text and "Wilson" in text and "bootstrap" in text
    assert text.startswith("# study\n")  # titled with the study's name (the file's stem here)
    headline, health, pairs = tables(text)
    assert text.index("## Headline") < text.index("## Planner health") < text.index("## Paired comparisons")
    assert headline[0] == [
        "planner",
        "predictor",
        "options",
        "n",
        "scenarios",
        "seeds",
        "crowd",
        *HEADLINE_COLUMNS,
    ]
    assert health[0] == ["planner", "predictor", "options", "n", *HEALTH_METRICS, "nominal δ"]
    for table in (headline, health):
        assert sorted((c[0], c[1], c[2], c[3]) for c in table[1:]) == [
            ("go-to-goal", "cv", "–", "2"),
            ("mpc", "cv", "delta=0.05", "2"),
            ("mpc", "cv", "delta=0.2", "2"),
        ]
    assert [(c[4], c[5], c[6]) for c in headline[1:]] == [("1", "2", "synthetic 1")] * 3  # scenarios, seeds
    assert written["table"] in text and written["markdown"] == text
    assert [g["n"] for g in written["summary"]] == [2, 2, 2]
    assert "6 finished episodes; all 6 distinct" in text
    # Every pair of the three planners, go-to-goal as a, with the two common episodes.
    assert [(c[0], c[1], c[2]) for c in pairs[1:]] == [
        ("cv", "mpc (delta=0.05) − go-to-goal", "2"),
        ("cv", "mpc (delta=0.2) − go-to-goal", "2"),
        ("cv", "mpc (delta=0.2) − mpc (delta=0.05)", "2"),
    ]
    with written["paths"]["paired"].open(newline="") as f:
        lines = list(csv.DictReader(f))
    assert len(lines) == 3 * 10 and {ln["pairs"] for ln in lines} == {"2"}
    assert all(float(ln["p_holm"]) >= float(ln["p"]) for ln in lines if ln["p"])


def test_report_csv_one_line_per_episode(written: dict[str, Any]) -> None:
    with written["paths"]["csv"].open(newline="") as f:
        lines = list(csv.DictReader(f))
    assert len(lines) == 6
    assert set(METRICS) <= set(lines[0])
    assert {"key", "scenario", "planner", "predictor", "seed", "option.delta"} <= set(lines[0])
    assert sorted(ln["option.delta"] for ln in lines) == ["", "", "0.05", "0.05", "0.2", "0.2"]
    assert all(ln["time_to_goal_s"] == "" for ln in lines)  # no value: an empty cell, not "nan"
    assert all(0.0 <= float(ln["collision"]) <= 1.0 for ln in lines)
    # The scenario's own columns: circle-5 is a synthetic circle of 5, its crowd aware at 0.5.
    assert {(ln["tag"], ln["group"], ln["density"], ln["scene"], ln["robot_awareness"]) for ln in lines} == {
        ("social-pec;circle;synthetic", "synthetic", "5", "", "0.5")
    }
    assert all(ln["repeat_of_seed"] == "" for ln in lines)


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


@pytest.mark.parametrize("name", ["safety_social", "tradeoff", "solve_times", "violation"])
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


def test_a_study_without_the_awareness_sweep_has_no_awareness_column_in_the_table_or_plot(
    written: dict[str, Any], outdir: Path
) -> None:
    """Not swept: no table column and no plot; the CSV's column holds each scenario's own value."""
    assert all(r["robot_awareness"] is None for r in load_results(outdir))
    assert all(g["robot_awareness"] is None for g in written["summary"])
    assert "robot_awareness" not in written["table"]
    assert not any(name.startswith("sweep-") for name in written["paths"])
    with written["paths"]["csv"].open(newline="") as f:
        lines = list(csv.DictReader(f))
    assert [(ln["robot_awareness"], ln["inattentive_share"]) for ln in lines] == [("0.5", "0.3")] * 6
    assert not list((outdir / "report").glob("sweep-*.png"))


# ---------------------------------------------------------------- robot-awareness sweeps

AWARE_STUDY = shared_toml("aware-study.toml")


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
    cells = tables(written["table"])[0]
    assert cells[0][:5] == ["planner", "predictor", "options", "robot_awareness", "n"]
    assert [c[3] for c in cells[1:]] == ["0", "1"]
    with written["paths"]["csv"].open(newline="") as f:
        assert sorted(ln["robot_awareness"] for ln in csv.DictReader(f)) == ["0.0", "1.0"]
    png = written["paths"]["sweep-robot_awareness"]
    assert png == aware_outdir / "report" / "sweep-robot_awareness.png" and png.stat().st_size > 0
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
    cells = tables(ticks["table"])[0]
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
    # The trade-off plot's path ratio is over successes; 3 s is too short to arrive, so the rows
    # are taken as successes here, for the legend.
    arrived = [
        {**r, "metrics": {**r["metrics"], "success": 1.0}}
        for r in [*load_results(outdir), *load_results(out)]
    ]
    fig = tradeoff_figure(summarise(arrived))
    legend = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    assert "go-to-goal, cv (ticks clock)" in legend and "go-to-goal, cv" in legend
    assert "chance-constrained MPC (mpc), cv (ticks clock)" in legend


def test_a_configuration_run_again_is_reported_once_by_its_newest_episode(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Edited code gives the same configuration a new key; the store keeps both episodes, the
    report counts the newest alone (and says so). Another time limit is another group."""
    import simcrowd.tooling.batch.study

    study = tmp_path / "tiny.toml"
    study.write_text(AWARE_STUDY.replace("robot_awareness = [0.0, 1.0]\n", ""))
    out = tmp_path / "out"
    for version in ("0+old", "0+new"):
        monkeypatch.setattr(simcrowd.tooling.batch.study, "code_version", lambda v=version: v)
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


def test_plot_sweep_draws_each_planner(tmp_path: Path) -> None:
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
    path = plot_sweep(summary, tmp_path / "aw.png", "robot_awareness", study="hand-made")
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
            if math.isfinite(st["lo"]) and not name.startswith(
                "min_distance_m"
            ):  # surface distance may be < 0
                assert st["lo"] >= 0, (g["planner"], name)
            fractions = {"success", "collision", "discomfort_frac", "cc_violation_rate", "headline_success"}
            fractions |= {"collision_robot_caused", "ttc_below_2s_frac", "proxemics_intimate_frac"}
            if name in fractions and math.isfinite(st["hi"]):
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


# ---------------------------------------------------------------- the headline, distinct episodes, pairs


def episode(
    planner: str,
    seed: int,
    scenario: str = "circle-10",
    options: dict[str, Any] | None = None,
    *,
    predictor: str = "cv",
    end: str | None = "goal",
    **metrics: float,
) -> dict[str, Any]:
    """A hand-made row as load_results gives it."""
    return {
        "key": f"{planner}{scenario}{seed}{options}{predictor}", "scenario": scenario, "planner": planner,
        "options": options or {}, "predictor": predictor, "seed": seed, "time_limit_s": None,
        "robot_awareness": None, "forecast_clock": "control", "end_reason": end,
        "metrics": metrics,
    }  # fmt: skip


def test_success_without_a_robot_caused_contact_is_read_or_derived() -> None:
    nan = float("nan")
    stored = episode("p", 0, success=0.0, success_no_robot_caused=1.0, collision=1.0)
    assert success_no_robot_caused(stored) == 1.0
    assert success_no_robot_caused(episode("p", 0, success=1.0, collision=0.0)) == 1.0
    # Reached the goal, walked into by someone: a success here, not a plain success.
    walked_into = episode("p", 0, success=0.0, collision=1.0, collision_robot_caused=0.0)
    assert success_no_robot_caused(walked_into) == 1.0
    assert (
        success_no_robot_caused(episode("p", 0, success=0.0, collision=1.0, collision_robot_caused=1.0)) == 0
    )
    timeout = episode("p", 0, success=0.0, collision=1.0, collision_robot_caused=0.0, end="timeout")
    assert success_no_robot_caused(timeout) == 0.0
    assert success_no_robot_caused(episode("p", 0, success=0.0, collision=0.0, end="timeout")) == 0.0
    unknown = episode("p", 0, success=0.0, collision=1.0, end=None)
    assert math.isnan(success_no_robot_caused(unknown))
    assert math.isnan(success_no_robot_caused(episode("p", 0, success=nan, end=None)))


def test_blind_replays_are_scored_by_avoidable_contacts_and_say_displacement_is_by_construction() -> None:
    rows = [
        episode("stand-still", s, "zara1-along-low", success=0.0, collision=1.0, collision_robot_caused=0.0,
                success_no_avoidable_contact=1.0, success_no_robot_caused=0.0, peds_displaced_count=0.0)
        for s in range(3)
    ]  # fmt: skip
    (g,) = summarise(rows)
    assert g["metrics"]["headline_success"]["mean"] == 1.0  # the avoidability check's verdict
    assert g["metrics"]["success_no_robot_caused"]["mean"] == 0.0
    assert g["blind_replay"] == 3 and g["crowd"] == {"blind replay": 1}
    table = markdown_table([g])
    (row,) = tables(table)[0][1:]
    assert row[6] == "blind replay 1" and row[10].startswith("0ʳ")
    assert "ʳ: the row has blind replays, where the robot-free path is the recording itself" in table


def test_path_ratio_and_time_average_over_successes_only() -> None:
    stand = [episode("stand-still", s, success=0.0, collision=0.0, path_length_ratio=6e-10, end="timeout")
             for s in range(4)]  # fmt: skip
    moving = [episode("go-to-goal", s, success=float(s < 2), collision=0.0, path_length_ratio=1.0 + s,
                      time_to_goal_s=10.0 + s) for s in range(4)]  # fmt: skip
    gtg, still = summarise([*stand, *moving])
    assert still["metrics"]["path_length_ratio"]["n"] == 0  # no 6e-10 "ideal" path
    assert (
        gtg["metrics"]["path_length_ratio"]["mean"] == 1.5 and gtg["metrics"]["path_length_ratio"]["n"] == 2
    )
    assert gtg["metrics"]["time_to_goal_s"]["mean"] == 10.5
    assert still["metrics"]["headline_success"]["mean"] == 0.0 and still["metrics"]["spl"]["n"] == 0


def test_the_near_miss_column_is_a_tail_over_episodes_where_someone_came_near() -> None:
    near = [0.05 * i for i in range(20)]  # 0 .. 0.95 m
    rows = [episode("p", i, min_distance_m=d) for i, d in enumerate([*near, *[5.0] * 80])]
    (g,) = summarise(rows)
    st = g["metrics"]["min_distance_m_p10"]
    assert st["n"] == 20 and st["mean"] == pytest.approx(np.quantile(near, 0.1))
    assert st["lo"] <= st["mean"] <= st["hi"] < 0.5  # the 80 empty episodes (5 m) do not wash it out


def test_repeated_seeds_are_counted_once_and_the_report_says_so() -> None:
    from simcrowd.core.stats import distinct_episodes
    from simcrowd.tooling.report import _repeats_text

    rows = [
        episode(
            "go-to-goal", s, "zara1-along-low", success=1.0, min_distance_m=0.7, solve_time_p50_ms=0.1 * s
        )
        for s in range(5)
    ]
    rows += [episode("orca", s, "circle-10", success=1.0, min_distance_m=0.5 + 0.1 * s) for s in range(5)]
    distinct, repeats = distinct_episodes(rows)
    assert repeats == 4
    assert _repeats_text(rows, distinct, repeats) == (
        "6 distinct: 4 seed repeats of blind replays that played out identically to a lower seed (the "
        "same outcome metrics) counted once"
    )
    summary = summarise(distinct, run=rows)
    assert [(g["planner"], g["n"], g["seeds"], g["repeats"]) for g in summary] == [
        ("go-to-goal", 1, 5, 4),
        ("orca", 5, 5, 0),
    ]
    head = tables(markdown_table(summary))[0]
    assert head[0][3:8] == ["n", "scenarios", "seeds", "repeats", "episodes"]
    assert [r[3:8] for r in head[1:]] == [["1", "1", "5", "4", "A"], ["5", "1", "5", "0", "B"]]


def test_rows_over_different_episode_sets_are_said_to_be_so() -> None:
    rows = [episode("go-to-goal", s, sc, success=1.0) for sc in ("circle-5", "circle-10") for s in range(2)]
    rows += [episode("orca", s, "circle-10", success=1.0, min_distance_m=s) for s in range(2)]
    table = markdown_table(summarise(rows))
    assert "Rows over different (scenario, seed) sets (2 sets" in table
    head = tables(table)[0]
    assert head[0][6] == "episodes" and [r[6] for r in head[1:]] == ["A", "B"]
    health = health_table(summarise(rows))
    assert "Rows over different (scenario, seed) sets (2 sets" in health
    assert [r[3:5] for r in tables(health)[0]] == [["n", "episodes"], ["4", "A"], ["2", "B"]]
    shared = markdown_table(summarise([r for r in rows if r["scenario"] == "circle-10"]))
    assert "different (scenario, seed) sets" not in shared and "episodes" not in tables(shared)[0][0]


def test_paired_comparisons_pair_common_episodes_and_correct_for_all_of_them() -> None:
    rng = np.random.default_rng(0)
    base = rng.uniform(0.0, 0.2, 30)
    rows = []
    for s, b in enumerate(base):  # go-to-goal spends ~0.1 more of its time in people's intimate zone
        rows.append(
            episode("go-to-goal", s, proxemics_intimate_frac=b + 0.1 + rng.normal(0, 0.01), success=1.0)
        )
        rows.append(episode("orca", s, proxemics_intimate_frac=b, success=1.0))
    rows.append(episode("orca", 99, proxemics_intimate_frac=5.0, success=1.0))  # no partner: not paired
    rows.append(episode("orca", 0, predictor="oracle", success=1.0))  # alone under its predictor
    comparisons = paired_comparisons(rows)
    assert {(c["a"], c["b"], c["predictor"]) for c in comparisons} == {("go-to-goal", "orca", "cv")}
    (c,) = [c for c in comparisons if c["metric"] == "proxemics_intimate_frac"]
    assert c["pairs"] == 30 and c["n"] == 30
    assert c["diff"] == pytest.approx(-0.1, abs=0.01) and c["lo"] < c["diff"] < c["hi"] < 0
    tested = [x for x in comparisons if math.isfinite(x["p"])]
    assert c["p"] < 1e-6 and c["p_holm"] == pytest.approx(min(1.0, c["p"] * len(tested)))
    success = next(x for x in comparisons if x["metric"] == "headline_success")
    assert success["diff"] == 0 and success["p"] == 1.0
    md = paired_markdown(comparisons)
    (row,) = tables(md)[0][1:]
    assert row[:3] == ["cv", "orca − go-to-goal", "30"]
    assert row[3 + 6].startswith("-0.1") and row[3 + 6].endswith("*")  # proxemics_intimate_frac
    assert "No two planners" in paired_markdown([])


def test_many_planners_are_compared_with_go_to_goal() -> None:
    names = ["go-to-goal", "orca", "dwa", "social-force", "mpc", "mpc-mean", "stop-and-wait"]
    rows = [episode(n, s, collision=float((s + i) % 3 == 0)) for i, n in enumerate(names) for s in range(4)]
    pairs = {(c["a"], c["b"]) for c in paired_comparisons(rows)}
    assert pairs == {("go-to-goal", n) for n in names[1:]}
    few = {(c["a"], c["b"]) for c in paired_comparisons([r for r in rows if r["planner"] in names[:3]])}
    assert few == {("go-to-goal", "orca"), ("go-to-goal", "dwa"), ("dwa", "orca")}


def test_scenario_info_names_group_density_and_scene(tmp_path: Path) -> None:
    replay = scenario_info("zara1-along-low")
    assert replay is not None and (replay.group, replay.density, replay.scene) == (
        "blind replay",
        "low",
        "crowds_zara01",
    )
    assert replay.tag == "replay;zara1;along;low" and replay.value("robot_awareness") is None
    assert replay.value("inattentive_share") is None  # replayed people never see the robot
    handover = scenario_info("zara1-handover-low")
    assert handover is not None and handover.group == "hand-over"
    assert (handover.value("robot_awareness"), handover.value("inattentive_share")) == (0.5, 0.3)
    window = scenario_info("eth-socialpec-along")
    assert window is not None and (window.group, window.density, window.scene) == (
        "Social-PEC window",
        "",
        "biwi_eth",
    )
    circle = scenario_info("circle-10")
    assert circle is not None and (circle.group, circle.density, circle.scene) == ("synthetic", "10", None)
    doorway = scenario_info("doorway-medium")  # walls make it a group of its own
    assert doorway is not None and (doorway.group, doorway.density) == ("structured", "medium")
    assert doorway.tag == "structured;doorway;medium"
    gone = tmp_path / "gone.toml"
    gone.write_text((Path(__file__).parents[1] / "scenarios" / "synthetic" / "circle-5.toml").read_text())
    assert scenario_info(str(gone)) is not None
    assert scenario_info(str(tmp_path / "deleted.toml")) is None


def test_a_scenario_that_no_longer_loads_leaves_its_csv_cells_empty(tmp_path: Path) -> None:
    from simcrowd.tooling.report import write_csv

    rows = [episode("orca", 0, str(tmp_path / "deleted.toml"), success=1.0), episode("orca", 0, success=1.0)]
    with write_csv(rows, tmp_path / "r.csv").open(newline="") as f:
        lines = list(csv.DictReader(f))
    assert [(ln["tag"], ln["group"], ln["density"], ln["scene"], ln["robot_awareness"]) for ln in lines] == [
        ("", "", "", "", ""),
        ("social-pec;circle;synthetic;default", "synthetic", "10", "", "0.5"),
    ]
    (g,) = summarise(rows[:1])
    assert g["crowd"] == {"?": 1}


def test_safety_social_plot_draws_every_group(tmp_path: Path) -> None:
    import matplotlib.image

    from simcrowd.tooling.report import plot_safety_social, safety_social_figure

    rng = np.random.default_rng(1)
    rows = [
        episode(name, s, sc, predictor="cv", collision_robot_caused=float(rng.random() < rate),
                peds_displaced_count=float(rng.poisson(pushes)), proxemics_intimate_frac=0.01 * pushes,
                success=1.0)
        for name, rate, pushes in (("go-to-goal", 0.4, 3.0), ("orca", 0.1, 1.0), ("mpc", 0.05, 0.5))
        for sc in ("circle-10", "zara1-along-low")
        for s in range(6)
    ]  # fmt: skip
    summary = summarise(rows)
    fig = safety_social_figure(summary, study="hand-made")
    assert len(fig.axes) == 2 and all(len(ax.lines) > 0 for ax in fig.axes)
    legend = [t.get_text() for t in fig.axes[1].get_legend().get_texts()]
    assert {"go-to-goal", "orca", "mpc", "cv forecasts"} <= set(legend)
    import matplotlib.pyplot as plt

    plt.close(fig)
    path = plot_safety_social(summary, tmp_path / "safety-social.png", study="hand-made")
    image = matplotlib.image.imread(path)
    assert (
        path.read_bytes()[:8] == PNG_SIGNATURE and image.shape[1] > image.shape[0] > 100 and image.std() > 0
    )


REPLAY_STUDY = """
scenarios = ["zara1-along-low"]
predictors = ["cv"]
seeds = [0, 1, 2]
time_limit_s = 2.0

[[planners]]
name = "go-to-goal"

[[planners]]
name = "stand-still"
"""


@pytest.mark.slow
def test_a_blind_replay_counts_once_however_many_seeds(tmp_path: Path, real_data: Path) -> None:
    """A recording with a deterministic planner and forecasts plays out the same under every seed:
    the report counts it once per planner, says how many repeats it left out, and the CSV names
    the seed each repeat repeats."""
    study = tmp_path / "replay-tiny.toml"
    study.write_text(REPLAY_STUDY)
    out = tmp_path / "out"
    assert run_batch(study, out, progress=False, data_dir=real_data)["done"] == 6
    written = report(out)
    assert (written["episodes"], written["distinct"], written["repeats"]) == (6, 2, 4)
    assert [(g["planner"], g["n"], g["seeds"], g["repeats"]) for g in written["summary"]] == [
        ("go-to-goal", 1, 3, 2),
        ("stand-still", 1, 3, 2),
    ]
    assert "6 finished episodes; 2 distinct: 4 seed repeats of blind replays" in written["markdown"]
    with written["paths"]["csv"].open(newline="") as f:
        lines = list(csv.DictReader(f))
    assert sorted(ln["repeat_of_seed"] for ln in lines) == ["", "", "0", "0", "0", "0"]
    assert {ln["group"] for ln in lines} == {"blind replay"} and {ln["robot_awareness"] for ln in lines} == {
        ""
    }
    assert [c["pairs"] for c in written["paired"]][:1] == [1]  # one distinct episode to pair
