"""Every bad input refused before any work starts: one line on stderr, exit 2, through the CLI.

Each case runs ``simcrowd.tooling.cli.main`` in this process; none of them runs an episode (they are refused
before one starts), so the whole file takes a few seconds.
"""

from __future__ import annotations

import io
import os
import shutil
import sqlite3
from contextlib import redirect_stderr, redirect_stdout
from pathlib import Path

import pytest
from conftest import shared_toml

from simcrowd.core.errors import ConfigError, SimCrowdError
from simcrowd.simulation.planners import OPTIONS, PLANNERS, make_planner
from simcrowd.simulation.robots.diff_drive import DIFF_DRIVE
from simcrowd.tooling.cli import main

REPO = Path(__file__).resolve().parents[1]
CIRCLE5 = REPO / "simcrowd" / "scenarios" / "synthetic" / "circle-5.toml"


def cli(*argv: str) -> tuple[int, str, str]:
    """``simcrowd ARGV`` in this process: exit status, stdout, stderr (argparse's exits included)."""
    out, err = io.StringIO(), io.StringIO()
    with redirect_stdout(out), redirect_stderr(err):
        try:
            rc = main(list(argv))
        except SystemExit as e:
            rc = int(e.code or 0)
    return rc, out.getvalue(), err.getvalue()


def refused(*argv: str, match: tuple[str, ...] = ()) -> str:
    """Run ``argv``; assert exit 2, one stderr line containing every string of ``match``."""
    rc, _, err = cli(*argv)
    lines = err.strip().splitlines()
    assert rc == 2, (rc, err)
    assert len(lines) == 1, err
    assert "Traceback" not in err
    for m in match:
        assert m in lines[0], (m, lines[0])
    return lines[0]


# ---------------------------------------------------------------- planner options


@pytest.mark.parametrize(
    ("planner", "option", "expected"),
    [
        ("mpc", "horizon=abc", "1 to 200 steps (an integer)"),
        ("mpc", "delta=abc", "a risk in [0, 0.5)"),
        ("mpc", "n_samples=abc", "0 to 1000 forecast samples (an integer)"),
        ("mpc", "dt_s=abc", "a step in (0, 1] s"),
        ("mpc", "modes=abc", "1 to 5 mixture modes"),
        ("mpc", "sqp_iterations=abc", "1 to 100 iterations (an integer)"),
        ("mpc", "horizon=20.5", "1 to 200 steps (an integer)"),
        ("mpc", "max_peds=1.5", "0 to 100 slots (an integer)"),
        ("mpc", "n_samples=-1", "0 to 1000"),
        ("mpc", "v_min_m_s=5", "a speed of at most 0 m/s"),
        ("mpc", "w_ref=inf", "a non-negative number"),
        ("mpc", "delta=nan", "a risk"),
        ("mpc", "risk=per-rwo", "one of per-row, union, found 'per-rwo'; did you mean 'per-row'?"),
        ("mpc-mean", "delta=0.1", "0 (the mean-only MPC"),
        ("mpc-ipopt", "n_samples=abc", "0 to 1000 forecast samples (an integer)"),
        ("mpc-ipopt", "horizon=0", "1 to 200 steps"),
        ("mpc", "horizon=1" + "0" * 400, "1 to 200 steps"),  # no float holds it: compared as an int
        ("go-to-goal", "heading_gain=abc", "a positive number"),
        ("go-to-goal", "horizon_s=abc", "a positive number"),
        ("go-to-goal", "heading_gain=nan", "a positive number"),
        ("stand-still", "horizon_s=inf", "a positive number"),
        ("stop-and-wait", "stop_distance_m=abc", "a non-negative number"),
        ("stop-and-wait", "lookahead_s=-1", "a positive number"),
        ("dwa", "forecast=abc", "true or false"),
        ("dwa", "v_samples=2.5", "2 to 200 samples"),
        ("dwa", "heading_weight=inf", "a non-negative number"),
        ("orca", "time_horizon_s=inf", "a positive number"),
        ("orca", "share=0", "a share of the avoidance in (0, 1]"),
        ("orca", "neighbours=abc", "1 to 1000 pedestrians (an integer)"),
    ],
)
def test_a_bad_option_is_one_line_naming_key_and_value(
    planner: str, option: str, expected: str, tmp_path: Path
) -> None:
    key, _, value = option.partition("=")
    line = refused(
        "run", "--planner", planner, "--predictor", "cv", "--option", option, "--quiet",
        "--json-out", str(tmp_path / "r.json"),
        match=(f"{planner}: {key}: expected {expected}", "found"),
    )  # fmt: skip
    assert value in line
    assert not (tmp_path / "r.json").exists()


def test_options_that_only_fail_together_are_refused_with_the_robot(tmp_path: Path) -> None:
    # ORCA may reverse at most at the robot's top speed; the MPC's horizon must span a control period.
    refused("run", "--planner", "orca", "--option", "v_min_m_s=-3", "--quiet", match=("[-1.2, 0] m/s",))
    refused(
        "run", "--planner", "mpc", "--option", "horizon=1", "--option", "dt_s=0.05", "--quiet",
        match=("control_dt_s: expected a period in (0, 0.05] s",),
    )  # fmt: skip


@pytest.mark.parametrize(
    ("option", "match"),
    [
        ("horizn=3", "did you mean 'horizon'?"),
        ("name=x", "unknown option of planner 'mpc' 'name'"),
        ("delta", "expected KEY=VALUE"),
        ("=1", "expected KEY=VALUE"),
    ],
)
def test_unknown_or_malformed_options(option: str, match: str) -> None:
    refused("run", "--planner", "mpc", "--option", option, "--quiet", match=(match,))


def test_an_option_given_twice_is_refused() -> None:
    refused(
        "run", "--planner", "mpc", "--option", "delta=0.1", "--option", "delta=0.2", "--quiet",
        match=("delta: given twice",),
    )  # fmt: skip


def test_a_planner_spec_reads_its_options_as_declared_and_refuses_as_the_cli_does() -> None:
    """The benches' ``NAME[:KEY=VALUE,...]``: the same reading and refusals as ``--option``."""
    from simcrowd.simulation.planners import planner_spec

    name, options = planner_spec("mpc:candidates=4,qp_solver=hpipm,qp_dualgap=false", {"delta": "0.1"})
    assert (name, options) == (
        "mpc",
        {"delta": 0.1, "candidates": 4, "qp_solver": "hpipm", "qp_dualgap": False},
    )
    assert planner_spec("mpc:delta=0.2", {"delta": "0.1"})[1] == {"delta": 0.2}  # its own over the shared
    assert planner_spec("go-to-goal") == ("go-to-goal", {})
    for text, match in (("mpc:delta", "expected KEY=VALUE"), ("mpc:detla=0.1", "did you mean 'delta'"),
                        ("mpc:delta=0.1,delta=0.2", "delta: given twice")):  # fmt: skip
        with pytest.raises(SimCrowdError, match=match):
            planner_spec(text)


def test_every_planner_field_is_a_declared_option() -> None:
    """Declared once: each init field a user can set carries its type and range (the robot, the
    control period and the label come from elsewhere)."""
    import dataclasses

    for name, factory in PLANNERS.items():
        if dataclasses.is_dataclass(factory):
            settable = {f.name for f in dataclasses.fields(factory) if f.init} - {
                "robot",
                "control_dt_s",
                "name",
            }
            assert settable == set(OPTIONS[name]), name
    assert set(OPTIONS["mpc"]) >= {"horizon", "delta", "n_samples"}


def test_the_python_api_goes_through_the_same_check() -> None:
    with pytest.raises(
        ConfigError, match=r"^dwa: v_samples: expected 2 to 200 samples \(an integer\), found 2\.5$"
    ):
        make_planner("dwa", robot=DIFF_DRIVE, control_dt_s=0.1, v_samples=2.5)
    with pytest.raises(ConfigError, match=r"^mpc: w_ref: expected a non-negative number, found inf$"):
        make_planner("mpc", robot=DIFF_DRIVE, control_dt_s=0.1, w_ref=float("inf"))
    with pytest.raises(ConfigError, match="mpc-ipopt: horizon: expected 1 to 200 steps"):
        make_planner("mpc-ipopt", robot=DIFF_DRIVE, control_dt_s=0.1, horizon="20")
    # ints are numbers for a float option, and the defaults pass
    assert make_planner("go-to-goal", robot=DIFF_DRIVE, control_dt_s=0.1, heading_gain=3).name == "go-to-goal"


# ---------------------------------------------------------------- studies

STUDY = """
scenarios = ["circle-5"]
predictors = ["cv"]
seeds = [0]
time_limit_s = 2.0

[[planners]]
name = "mpc"
grid = {{ {grid} }}
"""


def study(tmp_path: Path, grid: str = "delta = [0.05]", name: str = "study.toml", text: str = STUDY) -> Path:
    p = tmp_path / name
    p.write_text(text.format(grid=grid))
    return p


@pytest.mark.parametrize(
    ("grid", "match"),
    [
        (
            "delta = [1.5, -0.1]",
            "key 'planners[0].grid.delta': mpc: delta: expected a risk in [0, 0.5), found 1.5",
        ),
        ('delta = ["abc"]', "found 'abc'"),
        ("horizon = [0]", "horizon: expected 1 to 200 steps (an integer), found 0"),
        ("horizon = [20.5]", "found 20.5"),
        ("w_ref = [inf]", "w_ref: expected a non-negative number, found inf"),
        ("delta = [nan]", "found nan"),
        ("horizon = [1], dt_s = [0.05]", "key 'planners[0]' (dt_s = 0.05, horizon = 1): mpc: control_dt_s"),
    ],
)
def test_a_bad_grid_value_refuses_the_study_before_any_episode(tmp_path: Path, grid: str, match: str) -> None:
    path, out = study(tmp_path, grid), tmp_path / "out"
    line = refused("batch", str(path), "--out", str(out), "--quiet", match=(match,))
    assert line.startswith(f"simcrowd: error: {path}: ")
    assert not out.exists()  # nothing made, nothing run


def test_a_replay_study_without_data_is_refused_before_any_episode(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.delenv("SIMCROWD_DATA", raising=False)
    text = STUDY.replace('["circle-5"]', '["zara1-along-medium"]')
    path, out = study(tmp_path, text=text), tmp_path / "out"
    refused("batch", str(path), "--out", str(out), "--quiet", match=("zara1-along-medium", "no data folder"))
    assert not out.exists()
    empty = tmp_path / "empty"
    empty.mkdir()
    refused(
        "batch", str(path), "--out", str(out), "--data", str(empty), match=("no all_data/crowds_zara01.txt",)
    )


def test_repeated_scenarios_are_refused_like_repeated_planners(tmp_path: Path) -> None:
    path = study(tmp_path, text=STUDY.replace('["circle-5"]', '["circle-5", "circle-5"]'))
    refused(
        "batch", str(path), "--check", match=("key 'scenarios': expected a list without repeated scenarios",)
    )
    (tmp_path / "c.toml").write_text(CIRCLE5.read_text())
    path = study(tmp_path, text=STUDY.replace('["circle-5"]', '["c.toml", "./c.toml"]'), name="s2.toml")
    refused("batch", str(path), "--check", match=("repeated scenarios",))


def test_check_validates_the_whole_study_and_runs_nothing(tmp_path: Path) -> None:
    out = tmp_path / "out"
    rc, stdout, err = cli("batch", str(study(tmp_path)), "--out", str(out), "--check")
    assert (rc, err) == (0, "") and ": valid; 1 episode; at most" in stdout
    assert not out.exists()


@pytest.mark.parametrize(
    ("flag", "value", "expected"),
    [
        ("--backend", "rya", "unknown backend 'rya'; did you mean 'ray'?"),
        ("--record", "failurs", "unknown recordings mode 'failurs'; did you mean 'failures'?"),
        ("--video", "al", "unknown videos mode 'al'; did you mean 'all'?"),
    ],
)
def test_check_refuses_the_flags_the_run_would_refuse(
    tmp_path: Path, flag: str, value: str, expected: str
) -> None:
    """``--check`` answers for the whole command: a flag the batch would refuse is refused there too."""
    out = tmp_path / "out"
    refused("batch", str(study(tmp_path)), "--out", str(out), "--check", flag, value, match=(expected,))
    refused("batch", str(study(tmp_path)), "--out", str(out), "--quiet", flag, value, match=(expected,))
    assert not out.exists()


@pytest.mark.parametrize("damage", ["overwritten", "truncated", "foreign"])
def test_a_damaged_store_is_refused_and_left_as_it_is(tmp_path: Path, damage: str) -> None:
    out = tmp_path / "out"
    out.mkdir()
    db = out / "results.sqlite"
    if damage == "overwritten":
        db.write_bytes(os.urandom(5000))
    elif damage == "foreign":
        with sqlite3.connect(db) as c:
            c.execute("CREATE TABLE notes (x TEXT)")
    else:  # a real store with rows, cut in half
        with sqlite3.connect(db) as c:
            c.execute("CREATE TABLE episodes (key TEXT PRIMARY KEY, config TEXT, traceback TEXT)")
            c.executemany(
                "INSERT INTO episodes VALUES (?, ?, ?)", [(str(i), "x" * 3000, None) for i in range(200)]
            )
        os.truncate(db, db.stat().st_size // 2)
    before = db.read_bytes()
    refused(
        "batch", str(study(tmp_path)), "--out", str(out), "--quiet",
        match=(str(db), "move it aside, or pass another --out"),
    )  # fmt: skip
    assert db.read_bytes() == before


def test_an_output_folder_that_is_a_file_is_refused(tmp_path: Path) -> None:
    out = tmp_path / "out"
    out.write_text("")
    refused("batch", str(study(tmp_path)), "--out", str(out), "--check", match=("output folder is a file",))


@pytest.mark.parametrize("value", ["nan", "-1", "0", "abc"])
def test_a_bad_timeout_is_refused(tmp_path: Path, value: str) -> None:
    refused(
        "batch", str(study(tmp_path)), "--timeout", value, match=("--timeout", "positive number of seconds")
    )


# ---------------------------------------------------------------- output paths and messages


@pytest.mark.parametrize("flag", ["--json-out", "--record"])
def test_unwritable_outputs_are_refused_before_the_episode(tmp_path: Path, flag: str) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("")
    rc, stdout, err = cli("run", "--planner", "stand-still", "--quiet", flag, str(blocker / "x"))
    assert rc == 2 and stdout == "" and len(err.strip().splitlines()) == 1 and str(blocker) in err
    rc, stdout, err = cli("run", "--planner", "stand-still", "--quiet", flag, str(tmp_path))
    assert rc == 2 and stdout == "" and "found a folder" in err


def test_scenario_path_messages(tmp_path: Path) -> None:
    refused("run", str(tmp_path), match=(f"{tmp_path}: is a folder, expected a scenario file",))
    refused("run", str(tmp_path / "none.toml"), match=("none.toml: scenario file not found",))


def test_a_byte_order_mark_is_read_past(tmp_path: Path) -> None:
    bom = tmp_path / "bom.toml"
    bom.write_bytes(b"\xef\xbb\xbf" + CIRCLE5.read_bytes())
    text = STUDY.replace('["circle-5"]', '["bom.toml"]')
    rc, _, err = cli("batch", str(study(tmp_path, text=text)), "--check")
    assert (rc, err) == (0, "")


@pytest.mark.parametrize("seed", ["-1", "1e23", "100000000000000000000000", "x"])
def test_seed_messages(seed: str) -> None:
    refused("run", "--seed", seed, match=("argument --seed: expected an integer from 0 to 2**63 - 1",))


def test_a_missing_checkpoint_is_refused_before_the_progress_bar(tmp_path: Path) -> None:
    line = refused(
        "predict", "evaluate", "--fold", "eth", "--weights", str(tmp_path / "nope.safetensors"),
        match=("nope.safetensors: --weights: no such checkpoint",),
    )  # fmt: skip
    assert line.startswith("simcrowd: error:")  # nothing of a progress bar before it


def test_a_scenario_error_from_the_episode_names_the_file(tmp_path: Path) -> None:
    crowded = tmp_path / "crowded.toml"
    crowded.write_text(shared_toml("crowded.toml"))  # the spawn cannot place its pedestrian
    refused(
        "run",
        str(crowded),
        "--quiet",
        "--json-out",
        str(tmp_path / "r.json"),
        match=(f"{crowded}: could not place",),
    )
    # Raised once the episode builds its world: a robot that starts inside a recorded pedestrian.
    data = tmp_path / "data"
    (data / "all_data").mkdir(parents=True)
    standing = [f"{10 * f}\t1\t0.0\t0.0\n" for f in range(100)]  # and two who set the bounds
    (data / "all_data" / "biwi_eth.txt").write_text(
        "".join([*standing, "0\t2\t-6.0\t-3.0\n", "0\t3\t6.0\t3.0\n"])
    )
    inside = tmp_path / "inside.toml"
    inside.write_text(
        "time_limit_s = 10.0\n\n[robot]\nstart = [0.2, 0.0]\ngoal = [4.0, 0.0]\n\n"
        '[pedestrians]\nsource = "replay"\nscene = "biwi_eth"\n'
    )
    refused(
        "run",
        str(inside),
        "--data",
        str(data),
        "--quiet",
        match=(f"{inside}: ", "the robot starts inside pedestrian 1"),
    )


def test_predictor_keywords_go_through_the_same_check() -> None:
    from simcrowd.prediction.predictors.registry import make_predictor

    with pytest.raises(ConfigError, match=r"^social-pec: fold: expected one of .*; did you mean 'eth'\?$"):
        make_predictor("social-pec", fold="ehh")
    with pytest.raises(ConfigError, match=r"^cv: takes no options, found 'x'$"):
        make_predictor("cv", x=1)


def test_a_spawn_outside_explicit_bounds_is_refused_and_named_once(tmp_path: Path) -> None:
    """The crowd drops whoever leaves the bounds, so a spawn that starts people outside them would
    quietly lose them: refused by run and by scenarios check, the scenario named once."""
    path = tmp_path / "outside.toml"
    path.write_text(
        '[robot]\nstart = [-4.0, 0.0]\ngoal = [4.0, 0.0]\n[pedestrians]\nsource = "social-pec"\n'
        '[pedestrians.spawn]\nkind = "circle"\ncount = 10\nradius_m = 6.0\n'
        "[bounds]\nmin = [-5.0, -5.0]\nmax = [5.0, 5.0]\n"
    )
    line = refused(
        "run", str(path), "--quiet", match=("pedestrians.spawn (circle) starts or sends people outside",)
    )
    assert line.startswith(f"simcrowd: error: {path}: pedestrians.spawn")
    rc, out, err = cli("scenarios", "check", str(path))
    assert rc == 2 and "outside  ERROR  pedestrians.spawn (circle)" in out
    assert f"{path}: pedestrians.spawn (circle)" in out + err and "outside: " not in out + err
    wide = path.read_text().replace("5.0, 5.0]", "12.0, 12.0]").replace("[-5.0, -5.0]", "[-12.0, -12.0]")
    path.write_text(wide)
    rc, out, _ = cli("scenarios", "check", str(path))
    assert "ERROR" not in out


@pytest.mark.parametrize(
    ("argv", "expected"),
    [
        (
            ["predict", "evaluate", "--fold", "eth", "--predictor", "cv", "--plot", "out.txtx"],
            "must end in .png",
        ),
        (["crowd", "validate", "--plot", "out.txtx"], "a plot must end in .png"),
        (["crowd", "validate", "--density", "6"], "expected a density in (0, 5.4) ped/m^2, found 6"),
        (["crowd", "validate", "--width", "0.1"], "expected a bottleneck width in [0.3, 4] m, found 0.1"),
        (["run", "circle-5", "--record", "x.mp4"], "a recording must end in .rrd"),
        (
            ["predict", "train", "--fold", "hotel", "--out", "model.pt"],
            "a checkpoint must end in .safetensors",
        ),
        (["predict", "train", "--fold", "hotel", "--max-minutes", "nan"], "a positive number of minutes"),
        (["predict", "train", "--fold", "hotel", "--epochs", "0"], "--epochs: expected an integer from 1 to"),
        (["predict", "evaluate", "--fold", "all", "--fold", "eth"], "'all' is every fold; give it alone"),
        (
            ["predict", "evaluate", "--inference", "compild"],
            "unknown inference 'compild'; did you mean 'compiled'?",
        ),
        (
            ["predict", "evaluate", "--precision", "bf16-sample"],
            "unknown precision 'bf16-sample'; did you mean 'bf16-samples'?",
        ),
        (["scenarios", "list", "--tag", "replayy"], "unknown scenario tag 'replayy'; did you mean 'replay'?"),
    ],
)
def test_flags_are_refused_before_the_work(
    argv: list[str], expected: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Each refused in one line, before any episode, epoch or evaluation (each would run minutes)."""
    monkeypatch.chdir(tmp_path)
    refused(*argv, match=(expected,))
    assert not (tmp_path / "x.mp4").exists() and not (tmp_path / "model.pt").exists()


def test_batch_address_needs_the_ray_backend(tmp_path: Path) -> None:
    refused("batch", str(study(tmp_path)), "--address", "10.0.0.1:6379", "--check", match=("--backend ray",))


def test_calibrate_refuses_another_folds_checkpoint_and_bad_scales(tmp_path: Path) -> None:
    """Another fold's validation split holds the checkpoint's own test scene."""
    ckpt = tmp_path / "hotel.safetensors"
    shutil.copy(REPO / "simcrowd" / "weights" / "social_pec_hotel.safetensors", ckpt)
    before = ckpt.read_bytes()
    refused(
        "predict", "calibrate", "--fold", "eth", "--weights", str(ckpt),
        match=("trained on fold 'hotel'", "--fold hotel"),
    )  # fmt: skip
    refused("predict", "calibrate", "--fold", "hotel", "--weights", str(ckpt), "--scales", "1", "nan",
            match=("--scales: expected positive finite scales, found nan",))  # fmt: skip
    assert ckpt.read_bytes() == before  # refused before anything was rewritten
