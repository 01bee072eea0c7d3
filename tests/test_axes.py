"""Study axes as data: the registry, the [sweep] table and its older forms, keys, run_one, the report.

Real study files, real scenarios; one tiny real batch (circle-5 cut to 2 simulated seconds, two
inattentive shares, two planners: 4 episodes) for the report's end to end.
"""

from __future__ import annotations

import csv
import dataclasses
from pathlib import Path
from typing import Any

import matplotlib.image
import pytest
from conftest import shared_toml

import simcrowd.tooling.batch.executors
from simcrowd.core.errors import ConfigError, UnknownNameError
from simcrowd.simulation.scenario import Scenario, load_scenario
from simcrowd.tooling.batch import AXES, EpisodeSpec, expand, load_study, run_batch, run_one
from simcrowd.tooling.batch.axes import BY_NAME, load_with, own_value, read_value
from simcrowd.tooling.report import markdown_table, paired_comparisons, report, summarise

STUDIES = Path(__file__).resolve().parents[1] / "scenarios" / "studies"
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"

HEAD = """
scenarios = ["circle-5"]
predictors = ["cv"]
seeds = [0]
time_limit_s = 2.0
"""
PLANNERS = """
[[planners]]
name = "go-to-goal"
"""

REPLAY = shared_toml("replay-biwi-eth.toml")


def write(tmp_path: Path, text: str, name: str = "study.toml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def study(tmp_path: Path, top: str = "", sweep: str = "", name: str = "study.toml") -> Path:
    """A study of circle-5: ``top`` among the top-level keys, ``sweep`` as the [sweep] table."""
    return write(tmp_path, HEAD + top + PLANNERS + (f"\n[sweep]\n{sweep}" if sweep else ""), name)


# ---------------------------------------------------------------- the registry


def test_every_axis_names_a_value_of_a_shipped_scenario_or_a_run_option() -> None:
    sc = load_scenario("circle-5")
    assert list(BY_NAME) == ["time_limit_s", "robot_awareness", "inattentive_share", "forecast_clock"]
    for axis in AXES.values():
        assert BY_NAME[axis.name] is axis
        if axis.scenario:
            assert read_value(sc, axis.key) == own_value(sc, axis) is not None
        else:
            assert axis.choices and axis.unset in axis.choices


def test_a_scenario_axis_loads_the_scenario_its_file_would() -> None:
    """The value written into the file's table and read again is the dataclass with that field
    replaced: the same scenario, so the same episode and key."""
    base = load_scenario("circle-5")
    got = load_with("circle-5", {"pedestrians.inattentive_share": 0.6, "pedestrians.robot_awareness": 0})
    crowd = dataclasses.replace(base.crowd, inattentive_share=0.6, robot_awareness=0.0)
    assert got == dataclasses.replace(base, crowd=crowd) and got.path == base.path
    assert load_with("circle-5", {"time_limit_s": 7}) == dataclasses.replace(base, time_limit_s=7.0)
    assert load_with("circle-5", {}) == base


def test_a_blind_replay_has_no_value_of_the_crowds_axes(tmp_path: Path) -> None:
    replay = load_scenario(write(tmp_path, REPLAY, "replay.toml"))
    assert own_value(replay, AXES["pedestrians.robot_awareness"]) is None
    assert own_value(replay, AXES["pedestrians.inattentive_share"]) is None
    assert own_value(replay, AXES["time_limit_s"]) == 60.0


# ---------------------------------------------------------------- study files and keys


def test_the_sweep_table_and_the_old_key_give_the_very_same_episodes(tmp_path: Path) -> None:
    """Quoted dotted key, TOML's own nesting and the top-level key: one axis, the same keys."""
    old = expand(load_study(study(tmp_path, "robot_awareness = [0.0, 1.0]\n", name="old.toml")))
    quoted = expand(load_study(study(tmp_path, sweep='"pedestrians.robot_awareness" = [0, 1]\n')))
    nested = expand(
        load_study(study(tmp_path, sweep="pedestrians.robot_awareness = [0.0, 1.0]\n", name="n.toml"))
    )
    table = write(
        tmp_path, HEAD + PLANNERS + "\n[sweep.pedestrians]\nrobot_awareness = [0.0, 1.0]\n", "t.toml"
    )
    assert old == quoted == nested == expand(load_study(table))
    assert [e.key for e in old] == [e.key for e in quoted]
    assert [e.config()["robot_awareness"] for e in quoted] == [0.0, 1.0]  # 0 and 1 read as numbers


def test_an_inattentive_sweep_crosses_the_others_and_enters_the_key_only_when_swept(tmp_path: Path) -> None:
    sweep = '"pedestrians.inattentive_share" = [0.0, 0.3, 0.6]\n"pedestrians.robot_awareness" = [0.0, 1.0]\n'
    s = load_study(study(tmp_path, sweep=sweep))
    assert s.axes == (  # in the registry's order, the top-level time limit among them
        ("time_limit_s", (2.0,)),
        ("robot_awareness", (0.0, 1.0)),
        ("inattentive_share", (0.0, 0.3, 0.6)),
    )
    eps = expand(s)
    assert [(e.setting("robot_awareness"), e.setting("inattentive_share")) for e in eps] == [
        (a, i) for a in (0.0, 1.0) for i in (0.0, 0.3, 0.6)
    ]
    assert len({e.key for e in eps}) == 6
    assert all(e.config()["inattentive_share"] == e.setting("inattentive_share") for e in eps)
    (plain,) = expand(load_study(study(tmp_path, name="plain.toml")))
    assert "inattentive_share" not in plain.config() and plain.setting("inattentive_share") is None
    assert plain.key == EpisodeSpec("circle-5", "go-to-goal", (), "cv", 0, (("time_limit_s", 2.0),)).key
    assert dataclasses.replace(plain, settings=(*plain.settings, ("inattentive_share", 0.3))).key != plain.key


def test_the_old_single_value_keys_are_one_value_axes(tmp_path: Path) -> None:
    s = load_study(study(tmp_path, 'forecast_clock = "ticks"\n'))
    assert s.values("time_limit_s") == (2.0,) and s.time_limit_s == 2.0 and s.forecast_clock == "ticks"
    assert s.robot_awareness is None and s.values("inattentive_share") is None
    (ep,) = expand(s)
    assert ep.config()["forecast_clock"] == "ticks" and ep.config()["time_limit_s"] == 2.0
    sweep = "\n[sweep]\ntime_limit_s = [2, 3]\nforecast_clock = ['control', 'ticks']\n"
    swept = load_study(write(tmp_path, HEAD.replace("time_limit_s = 2.0\n", "") + PLANNERS + sweep, "t.toml"))
    assert [e.config().get("forecast_clock", "-") for e in expand(swept)] == ["-", "ticks"] * 2
    with pytest.raises(ConfigError, match="swept over 2 values"):
        _ = swept.time_limit_s


@pytest.mark.parametrize(
    ("top", "sweep", "expected"),
    [
        ("", '"pedestrians.inattentive_share" = [0.0, 1.5]',
         "key 'sweep.pedestrians.inattentive_share': scenario 'circle-5' refuses 1.5: expected a number "
         "in [0, 1], found 1.5"),
        ("", '"pedestrians.inattentive_share" = [0.3, "a"]',
         "key 'sweep.pedestrians.inattentive_share': scenario 'circle-5' refuses 'a': expected a finite "
         "number, found 'a'"),
        ("", '"pedestrians.inattentive_share" = 0.3',
         "key 'sweep.pedestrians.inattentive_share': expected a non-empty list of values, found 0.3"),
        ("", '"pedestrians.inattentive_share" = [0.3, 0.30]',
         "key 'sweep.pedestrians.inattentive_share': expected a list without repeated values, found "
         "[0.3, 0.3]"),
        ("", '"pedestrians.inattentive" = [0.3]',
         "key 'sweep.pedestrians.inattentive': unknown study axis 'pedestrians.inattentive'; did you mean "
         "'pedestrians.inattentive_share'?"),
        ("", "inattentive_share = [0.3]",
         "key 'sweep.inattentive_share': unknown study axis 'inattentive_share'; did you mean "
         "'pedestrians.inattentive_share'?"),
        ("", 'forecast_clock = ["tick"]',
         "key 'sweep.forecast_clock': unknown forecast_clock 'tick'; did you mean 'ticks'?"),
        ("inattentive_share = [0.3]\n", "",
         "key 'inattentive_share': a study sets it in its sweep table: [sweep] "
         '"pedestrians.inattentive_share" = [...]'),
        ("robot_awareness = [0.5]\n", '"pedestrians.robot_awareness" = [0.5]',
         "key 'robot_awareness': also given as 'sweep.pedestrians.robot_awareness'; give it once"),
    ],
)  # fmt: skip
def test_a_bad_sweep_is_refused_in_one_line(tmp_path: Path, top: str, sweep: str, expected: str) -> None:
    path = study(tmp_path, top, sweep)
    with pytest.raises(ConfigError) as err:
        load_study(path)
    msg = str(err.value)
    assert msg.startswith(f"{path}: {expected}") and "\n" not in msg


def test_an_inattentive_share_over_a_blind_replay_is_refused(tmp_path: Path) -> None:
    write(tmp_path, REPLAY, "replay.toml")
    path = write(tmp_path, HEAD.replace('"circle-5"', '"circle-5", "replay.toml"') + PLANNERS
                 + '\n[sweep]\n"pedestrians.inattentive_share" = [0.0, 0.6]\n')  # fmt: skip
    with pytest.raises(ConfigError) as err:
        load_study(path)
    assert str(err.value) == (
        f"{path}: key 'sweep.pedestrians.inattentive_share': scenario '{tmp_path / 'replay.toml'}' refuses "
        "0.0: replayed pedestrians follow their recording (only for source = 'social-pec' or 'hand-over')"
    )


def test_the_shipped_sweeps_load() -> None:
    inattention = load_study(STUDIES / "inattention-sweep.toml")
    assert inattention.values("inattentive_share") == (0.0, 0.3, 0.6)
    assert inattention.scenarios == ("circle-10", "circle-20", "corridor", "crossing-groups")
    assert [p.name for p in inattention.planners] == ["go-to-goal", "orca", "social-force", "mpc"]
    assert inattention.predictors == ("social-pec",) and inattention.seeds == (0, 1, 2, 3, 4)
    assert len(expand(inattention)) == 4 * 4 * 5 * 3 and "240 episodes" in inattention.description
    awareness = load_study(STUDIES / "awareness-sweep.toml")  # in the [sweep] form now
    assert awareness.robot_awareness == (0.0, 0.25, 0.5, 1.0)


# ---------------------------------------------------------------- running


def test_run_one_applies_every_setting(monkeypatch: pytest.MonkeyPatch) -> None:
    seen: list[tuple[float, float, float, str | None]] = []
    real = simcrowd.tooling.batch.executors.run_episode

    def spy(scenario: Scenario, *args: Any, **kwargs: Any) -> Any:
        crowd = scenario.crowd
        clock = kwargs.get("forecast_clock")
        seen.append((scenario.time_limit_s, crowd.robot_awareness, crowd.inattentive_share, clock))
        return real(scenario, *args, **kwargs)

    monkeypatch.setattr(simcrowd.tooling.batch.executors, "run_episode", spy)
    settings = (
        ("time_limit_s", 0.5),
        ("robot_awareness", 0.0),
        ("inattentive_share", 0.6),
        ("forecast_clock", "ticks"),
    )
    run_one(EpisodeSpec("circle-5", "go-to-goal", (), "cv", 0, settings))
    run_one(EpisodeSpec("circle-5", "go-to-goal", (), "cv", 0, (("time_limit_s", 0.5),)))
    assert seen == [(0.5, 0.0, 0.6, "ticks"), (0.5, 0.5, 0.3, None)]  # then the scenario's and run's own


def test_a_hand_made_episode_names_axes_the_registry_knows() -> None:
    with pytest.raises(UnknownNameError, match="did you mean 'inattentive_share'"):
        EpisodeSpec("circle-5", "go-to-goal", (), "cv", 0, (("inattentive", 0.3),))
    with pytest.raises(ConfigError, match="expected"):
        EpisodeSpec("circle-5", "go-to-goal", (), "cv", 0, 2.0)  # type: ignore[arg-type]  # a bare time limit, not settings


# ---------------------------------------------------------------- the report


def row(planner: str, share: float | None, seed: int, collision: float) -> dict[str, Any]:
    """A hand-made row as load_results gives it, of an inattentive-share sweep."""
    return {
        "key": f"{planner}{share}{seed}", "scenario": "circle-10", "planner": planner, "predictor": "cv",
        "seed": seed, "options": {}, "time_limit_s": None, "robot_awareness": None,
        "inattentive_share": share, "forecast_clock": "control", "end_reason": "goal",
        "metrics": {"success": 1 - collision, "collision": collision},
    }  # fmt: skip


def test_the_report_groups_and_pairs_by_the_inattentive_share() -> None:
    rows = [row(p, share, s, float(p == "go-to-goal" and share == 0.6)) for p in ("go-to-goal", "orca")
            for share in (0.0, 0.6) for s in range(3)]  # fmt: skip
    summary = summarise(rows)
    assert [(g["planner"], g["inattentive_share"], g["n"]) for g in summary] == [
        ("go-to-goal", 0.0, 3), ("go-to-goal", 0.6, 3), ("orca", 0.0, 3), ("orca", 0.6, 3),
    ]  # fmt: skip
    assert summary[1]["metrics"]["collision"]["mean"] == 1.0
    assert "| planner | predictor | options | inattentive_share | n |" in markdown_table(summary)
    assert "| go-to-goal | cv | – | 0.6 | 3 |" in markdown_table(summary)
    pairs = paired_comparisons(rows)
    assert {(c["inattentive_share"], c["pairs"]) for c in pairs} == {(0.0, 3), (0.6, 3)}


def test_identical_outcomes_at_two_shares_are_two_episodes() -> None:
    """The statistics' configuration has no inattentive share: the report keeps it apart itself."""
    from simcrowd.tooling.report import _distinct

    rows = [row("orca", share, s, 0.0) for share in (0.0, 0.6) for s in range(2)]
    kept, dropped = _distinct(rows)
    assert [(r["inattentive_share"], r["seed"]) for r in kept] == [(0.0, 0), (0.6, 0)] and dropped == 2


@pytest.fixture(scope="module")
def inattentive_outdir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("inattentive")
    path = root / "inattentive-tiny.toml"
    path.write_text(HEAD + PLANNERS + '\n[[planners]]\nname = "stop-and-wait"\n'
                    + '\n[sweep]\n"pedestrians.inattentive_share" = [0.0, 0.6]\n')  # fmt: skip
    out = root / "out"
    assert run_batch(path, out, progress=False)["done"] == 4
    return out


def test_a_real_inattentive_sweep_reports_a_column_and_a_plot(inattentive_outdir: Path) -> None:
    written = report(inattentive_outdir)
    assert [(g["planner"], g["inattentive_share"]) for g in written["summary"]] == [
        ("go-to-goal", 0.0), ("go-to-goal", 0.6), ("stop-and-wait", 0.0), ("stop-and-wait", 0.6),
    ]  # fmt: skip
    header = next(ln for ln in written["table"].splitlines() if ln.startswith("| planner"))
    assert header.startswith("| planner | predictor | options | inattentive_share | n |")
    with written["paths"]["csv"].open(newline="") as f:
        lines = list(csv.DictReader(f))
    assert sorted((ln["inattentive_share"], ln["robot_awareness"]) for ln in lines) == [
        ("0.0", "0.5"), ("0.0", "0.5"), ("0.6", "0.5"), ("0.6", "0.5"),
    ]  # fmt: skip
    with written["paths"]["paired"].open(newline="") as f:
        assert {ln["inattentive_share"] for ln in csv.DictReader(f)} == {"0.0", "0.6"}
    png = written["paths"]["sweep-inattentive_share"]
    assert png == inattentive_outdir / "report" / "sweep-inattentive_share.png"
    assert png.read_bytes()[:8] == PNG_SIGNATURE
    image = matplotlib.image.imread(png)
    assert image.shape[1] > image.shape[0] > 100 and image.std() > 0
    assert "sweep-robot_awareness" not in written["paths"] and "sweep-time_limit_s" not in written["paths"]
    assert all(g["robot_awareness"] is None for g in written["summary"])
