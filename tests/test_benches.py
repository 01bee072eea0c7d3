"""Each bench's smallest case, run for real (issue 31): the script's own code path on the tiniest
inputs (one scenario cut to a second or three, one seed, one repeat, tiny synthetic data), with
its output checked for the rows and figures it should print or write, so a bench cannot rot.

The benches run in this process (``main()`` with ``sys.argv`` as ``python bench/NAME.py ARGS``
sets it, from the repository root): a fresh interpreter costs 2-3 s of imports, more than most
of these cases. Those that start processes of their own (the fault battery's batches, the plugin
lookups) still do. Pages go to ``tmp_path``, never into docs/.
"""

from __future__ import annotations

import importlib
import json
import math
import re
import sys
import tomllib
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
import torch
from conftest import REPO, TEST_DATA

from simcrowd.simulation.scenario import shipped_scenarios

BENCH = REPO / "bench"
PNG = b"\x89PNG\r\n\x1a\n"

Bench = Callable[..., tuple[Any, str]]


@pytest.fixture
def bench(monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> Iterator[Bench]:
    """``bench(NAME, *ARGS)``: bench/NAME.py's ``main()`` as ``python bench/NAME.py ARGS`` runs it;
    returns what main returned and what it printed."""
    monkeypatch.syspath_prepend(str(BENCH))  # as a script finds its neighbours (docs_page, ...)
    monkeypatch.chdir(REPO)
    threads = torch.get_num_threads()  # most benches pin torch to one thread

    def run(name: str, *args: object) -> tuple[Any, str]:
        module = importlib.import_module(name)
        monkeypatch.setattr(sys, "argv", [f"bench/{name}.py", *map(str, args)])
        capsys.readouterr()
        rc = module.main()
        return rc, capsys.readouterr().out

    yield run
    torch.set_num_threads(threads)


def module(name: str) -> Any:
    """bench/NAME.py as a module, imported as the script imports its neighbours."""
    sys.path.insert(0, str(BENCH))
    try:
        return importlib.import_module(name)
    finally:
        sys.path.remove(str(BENCH))


def tables(text: str) -> list[dict[str, Any]]:
    """The markdown tables of ``text``: section, columns, rows (docs_page's parser)."""
    return module("docs_page").markdown_tables(text)


def cut(tmp_path: Path, name: str, seconds: float) -> Path:
    """The shipped scenario ``name`` with its time limit cut to ``seconds``, as a file of its own."""
    text = shipped_scenarios()[name].read_text()
    text, n = re.subn(r"(?m)^time_limit_s = .*$", f"time_limit_s = {seconds}", text)
    assert n == 1, f"{name}: one time_limit_s expected"
    path = tmp_path / f"{name}-{seconds:g}s.toml"
    path.write_text(text)
    return path


def page_json(page: Path) -> dict[str, Any]:
    """The JSON a bench writes beside its docs page, with the provenance every page carries."""
    doc = json.loads(page.with_suffix(".json").read_text())
    assert {"command", "host", "commit", "date", "tables"} <= set(doc)
    assert doc["command"].startswith("python bench/")
    return doc


# ---------------------------------------------------------------- episodes and their tables


def test_baselines_table(bench: Bench, tmp_path: Path) -> None:
    sc = cut(tmp_path, "circle-5", 3.0)
    _, out = bench(
        "baselines_table", "--scenario", sc, "--planner", "go-to-goal", "--planner", "stop-and-wait"
    )
    (t,) = tables(out)
    assert len(t["columns"]) == 15 and t["columns"][:4] == ["scenarios", "planner", "episodes", "success"]
    assert [r[:3] for r in t["rows"]] == [
        [sc.stem, "go-to-goal", "1"], [sc.stem, "stop-and-wait", "1"],
        ["all", "go-to-goal", "1"], ["all", "stop-and-wait", "1"],
    ]  # fmt: skip
    timeout = t["columns"].index("timeout")
    assert all(r[timeout] == "1.00" for r in t["rows"])  # 14 m is out of reach in 3 s


def test_mpc_closed_loop(bench: Bench, tmp_path: Path) -> None:
    sc = cut(tmp_path, "circle-5", 1.0)
    _, out = bench(
        "mpc_closed_loop", "--scenario", sc, "--planner", "mpc", "--planner", "go-to-goal@cv",
        "--seeds", "0", "--workers", "1",
    )  # fmt: skip
    (t,) = tables(out)
    assert len(t["columns"]) == 15 and "homotopy switch" in t["columns"]
    assert [r[:3] for r in t["rows"]] == [
        ["synthetic", "mpc", "1"], ["synthetic", "go-to-goal@cv", "1"],
        ["all reactive", "mpc", "1"], ["all reactive", "go-to-goal@cv", "1"],
    ]  # fmt: skip
    solve = t["columns"].index("solve p50 / p99 ms")
    p50, p99 = map(float, t["rows"][0][solve].split(" / "))
    assert 0 < p50 <= p99  # the MPC's own solve times, every step but the first


@pytest.mark.slow  # the real ETH/UCY data, or several seconds
def test_avoidability_speed(bench: Bench, tmp_path: Path, real_data: Path) -> None:
    # The first 3 s of this blind replay hold a contact with a robot heading straight for its goal.
    sc = cut(tmp_path, "eth-across-high", 3.0)
    _, out = bench("avoidability_speed", "--data", real_data, "--scenario", sc, "--planner", "go-to-goal")
    m = re.search(r"^1 episodes \(1 scenarios x go-to-goal\), (\d+) contacts$", out, re.M)
    assert m and int(m[1]) >= 1, out
    assert re.search(r"^per contact: median \d+ ms, p90 \d+ ms, max \d+ ms$", out, re.M)
    assert re.search(r"^episodes with contacts: 1, contacts each median \d+", out, re.M)


def test_forecast_clock(bench: Bench, tmp_path: Path) -> None:
    sc = cut(tmp_path, "circle-5", 1.0)  # the default planner and predictor: the MPC on Social-PEC
    page = tmp_path / "fc.md"
    _, out = bench("forecast_clock", "--seeds", "0", "--scenarios", sc, "--page", page)
    seeds = re.findall(rf"^  {re.escape(str(sc))}\s+seed 0\s+(control|ticks)\s+wall ", out, re.M)
    assert seeds == ["control", "ticks"]
    assert re.search(r"^  speed-up ticks/control: wall [\d.]+x, prediction [\d.]+x$", out, re.M)
    forecast_clock = module("forecast_clock")
    rows = re.findall(r"^  (\w+)\s+\S+\s+\S+\s+\S+$", out.split("mean |diff|")[1], re.M)
    assert rows == list(forecast_clock.METRICS)
    (table,) = tables(page.read_text())
    assert [r[1] for r in table["rows"]] == ["control", "ticks"]
    targets = page_json(page)["data"]["targets"]
    assert [t["target"].split(": ")[1] for t in targets] == [
        "at least 15x real time",
        "at least 25x real time",
    ]


def test_standing_robot(bench: Bench, tmp_path: Path) -> None:
    sc = cut(tmp_path, "circle-5", 3.0)
    _, out = bench("standing_robot", "--seeds", "1", "--scenario", sc, "--awareness", "0", "--awareness", "1")
    row = rf"^{re.escape(str(sc))}\s+reactive\s+([\d.]+)\s+(\d+)/1\s+([\d.]+)\s+([\d.]+)\s+([\d.]+)$"
    rows = re.findall(row, out, re.M)  # awareness, touched, median and min closest, pushed
    assert [r[0] for r in rows] == ["0.00", "1.00"]
    assert all(float(r[4]) < 1e-3 for r in rows)  # a standing robot is never pushed
    assert len(re.findall(r"^all 1: reactive awareness [\d.]+: touched in \d/1 episodes", out, re.M)) == 2


def test_episode_speed(bench: Bench) -> None:
    _, out = bench("episode_speed", "--repeats", "1", "--peds", "2", "--seconds", "1")
    assert out.startswith("1 s episode, 2 simulated pedestrians, 1 thread, median of 1\n")
    rows = [line.split() for line in out.splitlines()[2:]]
    episode_speed = module("episode_speed")
    assert len(rows) == 6 and all(r[-3:] == ["(simulated", "1.0", "s)"] for r in rows)
    assert [r[:3] for r in rows] == [
        ["go-to-goal", "cv", "control"], ["go-to-goal", "cv", "control"], ["go-to-goal", "cv", "control"],
        ["stop-and-wait", "cv", "control"], ["stop-and-wait", "social-pec", "control"],
        ["stop-and-wait", "social-pec", "ticks"],
    ]  # fmt: skip
    assert episode_speed.bench_scenario(20).time_limit_s == 60.0  # the published case is unchanged
    prediction = 9  # after planner, predictor, clock, cf, crowd model, wall s, x real, physics, crowd
    assert float(rows[4][prediction]) > 0 and float(rows[0][prediction]) < float(rows[4][prediction])


def test_lidar_cost(bench: Bench) -> None:
    _, out = bench("lidar_cost", "--repeats", "1", "--peds", "2", "--seconds", "1", "--beams", "36")
    lines = out.splitlines()
    assert lines[0].startswith("1 s episode, 2 simulated pedestrians, 14 pillars, 10 Hz control")
    assert [line.split()[0] for line in lines[2:4]] == ["perfect", "lidar"]
    assert re.fullmatch(r"lidar \(36 beams\) costs -?[0-9.]+ % of its episode's wall time by its sensing "
                        r"clock \((within|over) the 10 % target\); by the wall-time difference -?[0-9.]+ %, "
                        r"ratio lidar / perfect [0-9.]+", lines[4])  # fmt: skip


# ---------------------------------------------------------------- speed benches


@pytest.mark.slow  # the real ETH/UCY data, or several seconds
def test_mpc_speed(bench: Bench, tmp_path: Path, real_data: Path) -> None:
    # 5 control steps each: the IPOPT reference is slow. Two scenes: their closest approaches differ.
    scs = [cut(tmp_path, name, 0.5) for name in ("eth-across-high", "zara2-along-high")]
    page = tmp_path / "mpc-speed.md"
    _, out = bench(
        "mpc_speed", "--data", real_data, "--scenario", scs[0], "--scenario", scs[1], "--planner", "mpc",
        "--planner", "mpc-ipopt", "--page", page,
    )  # fmt: skip
    rows = re.findall(r"^(mpc\S*)\s+(\d+)\s+([\d.]+)\s+[\d.]+\s+[\d.]+\s+[\d.]+\s+(\d+)  ", out, re.M)
    assert [(r[0], r[1]) for r in rows] == [("mpc", "8"), ("mpc-ipopt", "8")]  # every step but the first
    assert re.search(r"^median solve time: IPOPT / OSQP = [\d.]+x$", out, re.M)
    (table,) = tables(page.read_text())
    assert [(r[0], r[1]) for r in table["rows"]] == [("mpc", "8"), ("mpc-ipopt", "8")]
    assert [float(r[2]) for r in table["rows"]] == [float(r[2]) for r in rows]
    # The page's min distance is the smallest over the episodes, as printed (not their mean).
    worst = re.findall(r"^mpc\S*\s.*  [\d.]+, [\d.]+, (-?[\d.]+), ", out, re.M)
    assert [r[9] for r in table["rows"]] == worst
    targets = page_json(page)["data"]["targets"]
    assert [t["target"] for t in targets] == [
        "IPOPT at least 10x slower", "2 candidates, median at most 2.5 ms", "2 candidates, p99 at most 12 ms"
    ]  # fmt: skip


def test_predictor_speed(bench: Bench, tmp_path: Path) -> None:
    page = tmp_path / "ps.md"
    _, out = bench(
        "predictor_speed", "--peds", "3", "--repeats", "1", "--samples", "2", "--matmul-size", "64",
        "--page", page,
    )  # fmt: skip
    assert "threads 1, 3 pedestrians, 12 steps" in out  # and the plain transcription agreed (its assert)
    for label in ("fp32", "bf16", "fp32, compiled"):
        block = out.split(f"[{label}]")[1]
        assert re.search(r"deterministic\s+median\s+[\d.]+ ms", block)
        assert re.search(r"2 samples\s+median\s+[\d.]+ ms", block)
    assert "a 64^2 matmul on the same threads: fp32" in out
    assert len(re.findall(r"target <= .* (met|MISSED)$", out, re.M)) == 3
    kernels, *exported, laws = tables(page.read_text())
    assert [r[0] for r in kernels["rows"]] == ["fp32", "bf16", "fp32, compiled"]
    assert [r[0] for r in laws["rows"]] == ["social-pec", "social-pec-t", "social-pec-conformal"]
    # ONNX Runtime and OpenVINO, where installed (neither is a dependency): within the 1e-4 m of eager
    # that faster kernels may differ by.
    installed = module("predictor_speed").runtimes()
    assert [r[0] for t in exported for r in t["rows"]] == installed
    for name in installed:
        assert page_json(page)["data"]["exported"][name]["max_diff_m"] < 1e-4
    assert len(page_json(page)["data"]["targets"]) == 3


@pytest.mark.slow  # the real ETH/UCY data, or several seconds
def test_gym_speed(bench: Bench, real_data: Path) -> None:
    _, out = bench("gym_speed", "--repeats", "1", "--steps", "5", "--data", real_data)
    rows = re.findall(r"^(simcrowd/\S+)\s+(.+?)\s+(\d+)$", out, re.M)
    assert [(r[0], r[1]) for r in rows] == [
        ("simcrowd/circle-10-v0", "state + pedestrians"),
        ("simcrowd/circle-10-v0", "+ cv forecasts"),
        ("simcrowd/circle-10-v0", "+ social-pec forecasts"),
        ("simcrowd/zara1-along-medium-v0", "state + pedestrians"),
    ]
    assert all(int(r[2]) > 0 for r in rows)


@pytest.mark.slow  # the real ETH/UCY data
def test_evaluation_speed_holds_the_compiled_kernels_to_the_tolerance(
    bench: Bench, tmp_path: Path, real_data: Path
) -> None:
    # The smallest fold, 4 samples: eager once, compiled at three seeds
    # (two give each score a single difference for its spread); the bench fails unless the
    # deterministic forecasts agree within 1e-4 m and every sampled score within its seed spread.
    page = tmp_path / "evaluation-speed.md"
    args = ("--data", real_data, "--folds", "eth", "--seeds", "3", "--samples", "4", "--page", page)
    rc, out = bench("evaluation_speed", *args)
    assert rc == 0 and "within tolerance: True" in out
    assert re.search(r"^eager [\d.]+ s, compiled median [\d.]+ s over 3 seeds: [\d.]+x$", out, re.M)
    data = page_json(page)["data"]
    assert data["within_tolerance"] is True and 0 < data["deterministic_gap_m"] <= 1e-4
    assert data["workers"] == 2 and data["workers_gap_rel"] < 1e-6  # the same draws, threads' rounding
    assert isinstance(data["bf16_samples_within_tolerance"], bool) and data["bf16_samples_s"] > 0


def test_oracle_cost(bench: Bench, tmp_path: Path) -> None:
    page = tmp_path / "oracle-cost.md"
    _, out = bench("oracle_cost", "--seconds", "2", "--repeats", "1", "--page", page)
    rows = re.findall(r"^(\S+)\s+(oracle|social-pec|cv)\s+(\d+)\s+([\d.]+)\s+([\d.]+)%", out, re.M)
    assert [(r[0], r[1]) for r in rows] == [
        (scene, p) for scene in ("circle-20", "bench-corridor") for p in ("oracle", "social-pec", "cv")
    ]
    assert all(int(r[2]) > 0 and float(r[3]) > 0 for r in rows)  # forecasts made, and timed
    assert len(re.findall(r"^fork alone, \S+: [\d.]+ ms$", out, re.M)) == 2
    assert len(page_json(page)["data"]["rows"]) == 6


def test_crowd_obstacles_speed(bench: Bench) -> None:
    scene = TEST_DATA / "obstacles-doorway.toml"
    _, out = bench("crowd_obstacles_speed", "--seconds", "0.8", "--models", "orca", "cv", "--scenes", scene)
    lines = out.splitlines()
    assert lines[0] == "crowd step with and without obstacles, same states, 0.8 s per scene, 1 thread"
    rows = [line.split() for line in lines[2:]]
    assert [r[:2] for r in rows] == [["obstacles-doorway", "orca"], ["obstacles-doorway", "cv"]]
    for r in rows:
        with_ms, without_ms, ratio = map(float, r[2:])
        assert with_ms > 0 and without_ms > 0 and ratio == pytest.approx(with_ms / without_ms, rel=0.1)


def test_batch_speed(bench: Bench) -> None:
    _, out = bench("batch_speed", "--seeds", "1", "--seconds", "1")
    assert re.search(r"^1 worker : 2 episodes in .* ms an episode; batch overhead [\d.]+ %", out, re.M)
    assert re.search(r"^2 workers: 2 episodes in .* = [\d.]+ episodes/s", out, re.M)
    assert re.search(r"^speed-up with 2 workers: [\d.]+x \(target 1.8x\)$", out, re.M)


def test_counterfactual_reuse(bench: Bench, tmp_path: Path) -> None:
    page = tmp_path / "counterfactual-reuse.md"
    args = ("--seeds", "1", "--seconds", "1.2", "--planners", "go-to-goal,orca", "--scenarios", "circle-5")
    rc, out = bench("counterfactual_reuse", *args, "--workers", "1", "--page", page)
    assert rc == 0
    line = (
        r"^1 worker : 2 episodes, before +[\d.]+ s, after +[\d.]+ s: -?[\d.]+ % saved; "
        r"the counterfactual was [\d.]+ % of the episodes' time, [\d.]+ s -> [\d.]+ s; metrics identical$"
    )
    assert re.search(line, out, re.M)
    [t] = tables(page.read_text())
    assert t["rows"][0][0] == "1" and t["rows"][0][-1] == "yes"
    assert json.loads(page.with_suffix(".json").read_text())["data"][0]["metrics_identical"] is True


@pytest.mark.slow  # the real ETH/UCY data, or several seconds
def test_training_speed(bench: Bench, tiny_data: Path) -> None:
    from simcrowd.prediction.predictors.registry import WEIGHT_NAMES

    _, out = bench("training_speed", "--data", tiny_data, "--fold", "eth", "--epochs", "1", "--threads", "1")
    assert re.search(r"^fold eth, 1 threads, residual-r4: [\d.]+ s per epoch \(incl. validation\), "
                     r"calibration \d+ s$", out, re.M)  # fmt: skip
    assert re.search(r"^  projected 100-epoch run: [\d.]+ min$", out, re.M)
    shipped = re.findall(r"^  shipped (\w+): (\d+) epochs in [\d.]+ min", out, re.M)
    assert [s[0] for s in shipped] == list(WEIGHT_NAMES)  # every shipped log read


@pytest.mark.slow  # the real ETH/UCY data, or several seconds
def test_plugin_startup_installs_and_finds_its_plugins(tmp_path: Path) -> None:
    """Its smallest case, ``--repeats 1``, is 18 s of fresh processes: here its parts once each, the
    three packages installed into a folder, every name they register found in one process."""
    ps = module("plugin_startup")
    site = ps.install(tmp_path)
    every = "; ".join(
        [*(code for _, code in ps.LOOKUPS), 'p.planner_plugin("bench-1")', 'p.planner_plugin("bench-2")']
    )
    ms = ps.lookup_ms(every, site, 1)  # a name not found fails the lookup's process
    rows = [("a shipped planner's name", 1.0), *((what, ms) for what, _ in ps.LOOKUPS)]
    text = ps.tables(1, rows, ps.help_s(None, 1), ps.help_s(site, 1))
    lookups, helps = tables(text)
    assert lookups["columns"][:2] == ["first lookup of", "ms"] and len(lookups["rows"]) == 4
    assert [r[0] for r in helps["rows"]] == [
        "without plugins",
        "with the three plugin packages on the import path (target < 1.5 s)",
    ]
    assert all(float(r[1]) > 0 for r in lookups["rows"] + helps["rows"])


# ---------------------------------------------------------------- benches that write docs pages


def test_crowd_validation(bench: Bench, tmp_path: Path, tiny_data: Path) -> None:
    from simcrowd.simulation.crowd.validation import METRICS, ROBOT_METRICS
    from simcrowd.simulation.scenario import CROWD_MODELS

    page, plot, js = tmp_path / "cv.md", tmp_path / "cv.png", tmp_path / "result.json"  # cv.json: the page's
    _, out = bench(
        "crowd_validation", "--data", tiny_data, "--scene", "crowds_zara01", "--robot-scenario", "circle-10",
        "--robot-seeds", "1", "--other-seeds", "1", "--page", page, "--plot", plot, "--json", js,
    )  # fmt: skip
    models, scenes, robot, other = tables(page.read_text())
    assert models["columns"] == ["model", *METRICS]
    assert [r[0] for r in models["rows"]] == ["recorded", *CROWD_MODELS]
    assert [r[0] for r in scenes["rows"]] == ["crowds_zara01 recorded", "crowds_zara01 reactive"]
    assert robot["columns"] == ["scenario", *ROBOT_METRICS]
    assert [r[0] for r in robot["rows"]] == ["circle-10", "all"]
    assert "## The same walks at seed 1" in page.read_text()
    assert other["columns"] == robot["columns"] and [r[0] for r in other["rows"]] == ["circle-10", "all"]
    targets = page_json(page)["data"]["targets"]
    assert len(targets) == 12 and all(isinstance(t["met"], bool) for t in targets)
    assert [t["target"].endswith("(seed 1)") for t in targets[-2:]] == [True, True]
    assert len(re.findall(r"^- (met|\*\*missed\*\*): ", out, re.M)) == 12
    assert set(json.loads(js.read_text())) == {"models", "scenes", "robot"}
    assert plot.read_bytes().startswith(PNG)


def test_pedestrian_dynamics(bench: Bench, tmp_path: Path) -> None:
    page, plot = tmp_path / "pd.md", tmp_path / "pd.png"
    bench("pedestrian_dynamics", "--density", "0.5", "--width", "1.0", "--door", "1.6", "--warmup-s", "0.8",
          "--measure-s", "0.8", "--door-seeds", "2", "--page", page, "--plot", plot)  # fmt: skip
    fd, bn, door, body = tables(page.read_text())
    assert fd["columns"][0].startswith("density") and [r[0] for r in fd["rows"]] == ["0.50"]
    assert bn["columns"][0] == "width (m)" and [r[0] for r in bn["rows"]] == ["1.00"]
    assert int(bn["rows"][0][1]) > 40  # most of the waiting 80 got through
    assert door["columns"][0] == "door width (m)" and [r[:3] for r in door["rows"]] == [["1.60", "12", "2"]]
    # The body-size sensitivity reruns only the covered settings: the 1.0 m opening, no density under 1.
    assert [r[0] for r in body["rows"]] == ["bottleneck, 1.00 m, J_s (ped/(m s))"]
    assert body["rows"][0][1] == bn["rows"][0][3]  # the default body's figure is the table's
    data = page_json(page)["data"]
    assert set(data) == {"corridor", "bottleneck", "doorway", "jam_radius"}
    assert plot.read_bytes().startswith(PNG)


def test_predictor_on_simulated_crowd(bench: Bench, tmp_path: Path, tiny_data: Path) -> None:
    sc, page = cut(tmp_path, "circle-5", 1.0), tmp_path / "pos.md"
    bench(
        "predictor_on_simulated_crowd", "--data", tiny_data, "--scene", "crowds_zara01", "--scenario", sc,
        "--seeds", "0", "--planner", "go-to-goal", "--max-windows", "2", "--jobs", "1", "--samples", "2",
        "--docs", page,
    )  # fmt: skip
    text = page.read_text()
    assert [h for h in re.findall(r"^## (\(\w\)|Verdict)", text, re.M)] == ["(a)", "(c)", "Verdict"]
    verdicts = re.findall(r"^- \((a|b|c)\) .*: Social-PEC >= CV (holds|DOES NOT HOLD)", text, re.M)
    assert [v[0] for v in verdicts] == ["a", "a", "b", "b", "c", "c"]
    loop = next(t for t in page_json(page)["tables"] if t["section"].startswith("(c)"))
    assert [r[:2] for r in loop["rows"]] == [[str(sc), "0"]]


@pytest.mark.slow  # the real ETH/UCY data, or several seconds
def test_fault_battery_one_fault(bench: Bench, tmp_path: Path) -> None:
    """One fault (kill -9) dealt to a real 2-worker batch of 9 two-second episodes, then resumed."""
    page = tmp_path / "fb.md"
    rc, out = bench("fault_battery", "--seeds", "3", "--seconds", "2", "--fault", "kill -9", "--page", page)
    assert re.search(r"^uninterrupted: 9 of 9 episodes in ", out, re.M)
    assert rc == 0, out  # every fault dealt resumed to the uninterrupted run's rows
    (t,) = tables(page.read_text())
    assert t["columns"] == ["fault", "result"] and [r[0] for r in t["rows"]] == ["kill -9"]
    assert t["rows"][0][1].startswith("resumed, identical (exit -9")
    assert page_json(page)["data"]["episodes"] == 9


def test_sanity_orderings_on_a_tiny_store(bench: Bench, tmp_path: Path) -> None:
    """Its smallest run (``--quick``) is minutes of episodes: here its analysis of a store holding
    go-to-goal and ORCA on one chosen synthetic file for 2 s, and the page it writes, which keeps
    its hand-written part."""
    from simcrowd.tooling.batch import run_batch

    so = module("sanity_orderings")
    (synthetic,) = so.choose(1)[so.SYNTHETIC]
    out = tmp_path / "store"
    study = tmp_path / "tiny.toml"
    study.write_text(
        f'scenarios = ["{synthetic.name}"]\npredictors = ["cv"]\nseeds = [0]\ntime_limit_s = 2.0\n'
        '\n[[planners]]\nname = "go-to-goal"\n\n[[planners]]\nname = "orca"\n'
    )
    assert run_batch(study, out, progress=False)["done"] == 2
    from simcrowd.tooling.batch.study import code_version

    # Its runtimes log: a run of this code, and one of other code whose episodes the page leaves out.
    run = {"study": "tiny", "total": 2, "skipped": 0, "done": 2, "failed": 0, "wall_s": 90.0, "workers": 2}
    (out / "runtimes.jsonl").write_text(
        json.dumps({**run, "code": code_version()}) + "\n" + json.dumps({**run, "code": "0.1.0+old"}) + "\n"
    )
    page = tmp_path / "so.md"
    page.write_text(f"# old\n\n{so.HAND_MARKER}\n\nkept by hand\n")
    rc, printed = bench(
        "sanity_orderings", "--episodes-per-group", "1", "--out", out, "--no-run", "--page", page,
        "--json", tmp_path / "rows.json",
    )  # fmt: skip
    assert rc == 0
    (printed_table,) = tables(printed)
    rows = json.loads((tmp_path / "rows.json").read_text())
    assert len(printed_table["rows"]) == len(rows)
    assert len(rows) == len(so.comparisons())
    tested = [(r["a"], r["metric"], r["n"]) for r in rows if r["n"]]
    assert tested == [("ORCA", m, 1) for m in so.ORDERING1]  # the one pair the store holds
    assert all(r["verdict"] == "untested" for r in rows)  # one pair is no test
    written = page.read_text()
    assert written.endswith(f"{so.HAND_MARKER}\n\nkept by hand\n")
    assert "## The orderings" in written
    assert (
        "the logged runs of this code: 1.5 min for 2 episodes run (1 study runs, 2 workers; 1 logged"
        in written
    )
    same = json.dumps(page_json(page)["data"]) == json.dumps(rows)  # as text: NaN != NaN
    assert same  # the page's JSON holds the rows --json wrote


# ---------------------------------------------------------------- the design scripts


@pytest.mark.slow  # the real ETH/UCY data, or several seconds
def test_design_replay_scenarios_reproduces_the_shipped_files(bench: Bench, real_data: Path) -> None:
    rc, out = bench("design_replay_scenarios", "--data", real_data, "--dry-run")
    assert rc == 0
    rows = re.findall(r"^(\w+-(?:along|across|handover)-(?:low|medium|high))\s+\w+\s+\w+\s+\[(.*?)\]\s+"
                      r"\[(.*?)\]\s+[\d.]+\s+([\d.]+)", out, re.M)  # fmt: skip
    assert len(rows) == 5 * 9  # per scene: 2 paths x 3 densities, and 3 hand-overs
    for name, start, goal, start_s in rows:
        shipped = tomllib.loads((REPO / "scenarios" / "replay" / f"{name}.toml").read_text())
        assert math.isclose(shipped["pedestrians"]["start_s"], float(start_s)), name
        assert shipped["robot"]["start"] == [float(v) for v in start.split(",")], name
        assert shipped["robot"]["goal"] == [float(v) for v in goal.split(",")], name


@pytest.mark.slow  # the real ETH/UCY data, or several seconds
def test_design_suite_reproduces_the_shipped_moments(bench: Bench, real_data: Path) -> None:
    rc, out = bench("design_suite", "--data", real_data, "--dry-run")
    assert rc == 0
    lines = re.findall(r"^  (\w+)\s+(along|across)\s.* chosen (\d+) .*at \[(.*)\]$", out, re.M)
    assert len(lines) == 5 * 2
    for short, kind, n, starts in lines:
        chosen = [float(s) for s in starts.split(",")]
        assert len(chosen) == int(n)
        for s in chosen:  # each chosen moment is a shipped suite file, from that start
            path = REPO / "scenarios" / "suite" / f"suite-replay-{short}-{kind}-{round(s)}s.toml"
            assert math.isclose(tomllib.loads(path.read_text())["pedestrians"]["start_s"], s), path


def test_structured_closed_loop(bench: Bench, tmp_path: Path) -> None:
    page = tmp_path / "scl.md"
    bench("structured_closed_loop", "--only", "doorway-1.4m", "--quick", "--time-limit-s", "1.5",
          "--workers", "1", "--option", "qp_solver=hpipm", "--page", page)  # fmt: skip
    assert "The MPC (`mpc`, `qp_solver = hpipm`)" in page.read_text()
    (t,) = tables(page.read_text())
    assert t["section"] == "Layouts the project does not ship"
    assert [r[:3] for r in t["rows"]] == [["doorway-1.4m", "1", "0"], ["**all unshipped**", "1", "0"]]
    timeout = t["columns"].index("timeout")
    assert t["rows"][0][timeout] == "1"  # 10 m is out of reach in 1.5 s
    p50, p99 = map(float, t["rows"][0][-1].split(" / "))
    assert 0 < p50 <= p99
    data = page_json(page)["data"]
    assert data["episodes"][0]["scenario"] == "doorway-1.4m" and data["seeds"]["unshipped"] == [0]
    scl = module("structured_closed_loop")
    assert len(scl.scenes("unshipped", None, None)) == len(scl.VARIANTS)  # every layout validates
    goal = scl.blind_corner(60.0)["robot"]["goal"]  # 60 degrees between the legs: a 120-degree turn
    assert math.isclose(math.degrees(math.atan2(goal[1], goal[0])), 120.0)


def test_the_mpc_gets_through_a_narrower_hallway_than_shipped_without_touching_its_walls() -> None:
    # The bench's 2.0 m hallway (the shipped one is 2.4 m), six walkers coming head-on, constant-
    # velocity forecasts: the wall margin has to cover the base's tracking error, and a robot left
    # of the walkers has to be able to yield to its left rather than retreat out of time.
    from simcrowd import run_episode
    from simcrowd.simulation.factories import episode_planner, episode_predictor
    from simcrowd.simulation.scenario import scenario_from_dict

    sc = scenario_from_dict(
        module("structured_closed_loop").hallway(2.0), name="hallway-pass-2.0m", where="test"
    )
    for seed in (0, 1):
        res = run_episode(sc, episode_planner("mpc", sc), episode_predictor("cv", sc), seed=seed,
                          counterfactual=False)  # fmt: skip
        m = res.metrics
        assert m["obstacle_contact"] == 0.0 and m["success_no_robot_caused"] == 1.0, (seed, m["timeout"])


def test_uncertainty_in_the_loop_on_a_tiny_store(bench: Bench, tmp_path: Path) -> None:
    """Its study is 768 episodes: here its report (``--report-only``) of a store holding the MPC at
    three deltas, fixed and adaptive, with two error laws on one synthetic suite scene for 2 s, its
    page and plot."""
    from simcrowd.tooling.batch import run_batch

    out = tmp_path / "store"
    study = tmp_path / "tiny.toml"
    study.write_text(
        'scenarios = ["suite-synthetic-circle-r4-12"]\npredictors = ["social-pec", "social-pec-t"]\n'
        'seeds = [0]\ntime_limit_s = 2.0\n\n[[planners]]\nname = "mpc"\ngrid = { delta = [0.05, 0.1, 0.2], '
        "adaptive_step = [0.0, 0.02] }\n"
    )
    assert run_batch(study, out, progress=False)["done"] == 12
    page, png = tmp_path / "u.md", tmp_path / "u.png"
    args = ("--out", out, "--report-only", "--page", page, "--plot", png)
    _, printed = bench("uncertainty_in_the_loop", *args)
    cover, sweep, loop = tables(printed)
    # the closed loop per configuration: rates out of its one episode, the rows' slack and fallbacks
    assert [r[:4] for r in loop["rows"]] == [[*r[:3], "1"] for r in cover["rows"]]
    assert all(r[4].split()[0] in ("0.00", "1.00") and float(r[6]) >= 0 for r in loop["rows"])
    assert [r[:3] for r in cover["rows"]] == [
        [law, delta, step] for law in ("social-pec", "social-pec-t") for delta in ("0.05", "0.1", "0.2")
        for step in ("0", "0.02")
    ]  # fmt: skip
    # the adaptive rows say their regions' mean scale; a fixed region's is 1 and goes unsaid
    assert all(("scale" in c) == (r[2] == "0.02") for r in cover["rows"] for c in r[3:6])
    # Per law: the two ordered metrics (Page's test over three deltas), then the violation rates at
    # every delta; one episode is no test.
    assert [(r[0], r[1], r[2]) for r in sweep["rows"]] == [
        (law, step, m) for law in ("social-pec", "social-pec-t") for step in ("0", "0.02")
        for m in ("`min_distance_m`", "`path_length_ratio`", "cc_violation_rate")
    ]  # fmt: skip
    assert all(r[-1] == "no" and r[6] == "Page" for r in sweep["rows"] if r[2] != "cc_violation_rate")
    assert png.read_bytes().startswith(PNG)
    data = page_json(page)["data"]
    assert len(data["closed_loop"]) == 12 and "## Closed loop" in page.read_text()
    assert len(data["coverage"]) == 12 * 3  # replay, reactive, all: for each config
    scales = {(d["adaptive_step"], d["scale"]) for d in data["coverage"] if d["episodes"]}
    assert {s for a, s in scales if a == 0} == {1.0} and {s for a, s in scales if a > 0} - {1.0}
    metrics = ["min_distance_m", "path_length_ratio", "cc_violation_rate"]
    assert [d["metric"] for d in data["sweep"]] == metrics * 4
    assert all(list(d["means"]) == ["0.05", "0.1", "0.2"] for d in data["sweep"] if d["n"])
    # A study sweeping two deltas: each metric by the Wilcoxon test of the pair.
    from simcrowd.tooling.report import load_results

    u = module("uncertainty_in_the_loop")
    by = {k: v for k, v in u.rows_by_config(load_results(out)).items() if k[1] != 0.2}
    md, two = u.sweep_table(by)
    assert [d["test"] for d in two if "test" in d] == ["Wilcoxon"] * 8
    assert [r[6] for r in tables(md)[0]["rows"] if r[2] != "cc_violation_rate"] == ["Wilcoxon"] * 8
    assert all(0.0 <= d["cover"] <= 1.0 for d in data["coverage"] if d["episodes"])


def test_qp_solvers_on_a_short_walled_episode(bench: Bench, tmp_path: Path) -> None:
    """Every QP of 3 s of a walled hallway, solved by OSQP, HPIPM and the tight reference: the two
    solvers' rows over the same QPs, and HPIPM's plans within centimetres of the reference's."""
    page = tmp_path / "qs.md"
    _, printed = bench("qp_solvers", "--scenario", cut(tmp_path, "hallway-pass-medium", 3.0), "--page", page)
    (t,) = tables(page.read_text())
    assert [r[0] for r in t["rows"]] == ["osqp", "hpipm"]
    assert int(t["rows"][0][1]) == int(t["rows"][1][1]) > 10  # the same QPs, each solved by both
    assert "HPIPM / OSQP: p50" in printed
    osqp, hpipm = page_json(page)["data"]["rows"]
    assert osqp["p50_ms"] > 0 and hpipm["p50_ms"] > 0
    assert hpipm["dpos_p90_m"] < 0.01 and abs(hpipm["gap_p50"]) < 1e-3


@pytest.mark.parametrize("grid", ["qp_dualgap = [true, false]", 'qp_solver = ["osqp", "hpipm"]'])
def test_qp_termination_on_a_tiny_study(bench: Bench, tmp_path: Path, grid: str) -> None:
    """Its studies are the whole suite twice: here two scenes (synthetic, structured) for 2 s, with
    both settings of the option paired, the quality and solve-time tables and the page."""
    study = tmp_path / "tiny.toml"
    study.write_text(
        'scenarios = ["suite-synthetic-circle-r4-6", "hallway-pass-low"]\npredictors = ["cv"]\n'
        'seeds = [0]\ntime_limit_s = 2.0\n\n[[planners]]\nname = "mpc"\n'
        f"grid = {{ {grid} }}\n"
    )
    page = tmp_path / "qpt.md"
    _, printed = bench("qp_termination", "--study", study, "--out", tmp_path / "store", "--workers", "1",
                       "--page", page)  # fmt: skip
    quality, times = tables(page.read_text())
    assert [(r[0], r[1], r[2]) for r in quality["rows"]] == [
        (g, f"`{m}`", n) for g, n in (("synthetic", "1"), ("structured", "1"), ("all", "2"))
        for m in ("headline_success", "collision_robot_caused")
    ]  # fmt: skip
    assert [r[-1] for r in quality["rows"] if r[0] != "all"] == ["no"] * 4  # one pair: no interval
    assert [(r[0], r[1]) for r in times["rows"]] == [("synthetic", "1"), ("structured", "1"), ("all", "2")]
    assert all(float(x) > 0 for r in times["rows"] for x in (r[2], r[3], r[5], r[6]))
    assert "4 run, 0 failed" in printed
    key = grid.split()[0]
    assert f"{key} = " in quality["columns"][3] and "(today)" in quality["columns"][3]


def test_error_laws_picks_each_folds_adaptive_step_on_the_other_four() -> None:
    """bench/error_laws.py's step table (the full evaluation runs for minutes): each fold's worst
    deviation at each swept step, over forms and laws, and each fold's step picked by the worst over
    the other four folds, never by its own; the sampling floor shrinks with the fold's size."""
    el = module("error_laws")
    folds = ("a", "b", "c")
    worst = {"a": {"0.1": 9.0, "0.2": 1.0}, "b": {"0.1": 2.0, "0.2": 5.0}, "c": {"0.1": 1.0, "0.2": 3.0}}
    per = {
        f: {
            "n_peds": 100 if f == "a" else 10_000,
            "regions": {
                "deterministic": {"gaussian adaptive": {"worst_dev_pt_at_step": worst[f]}},
                "sampled": {"gaussian adaptive": {"worst_dev_pt_at_step": {s: 0.0 for s in worst[f]}}},
            },
        }
        for f in folds
    }
    text, picks = el.step_choice(per, folds, 0.2)
    assert "| 0.2 (default) | 1.0 | 5.0 | 3.0 | 5.0 |" in text
    # a's own 9.0 at 0.1 does not decide a's pick: b and c are worst 5.0 at 0.2, 2.0 at 0.1
    assert [(p["held_out"], p["picked"], p["held_out_worst_pt"]) for p in picks] == [
        ("a", 0.1, 9.0),
        ("b", 0.2, 5.0),
        ("c", 0.2, 3.0),
    ]
    floor = el.sampling_floor(per, folds, [0.5, 0.8, 0.9, 0.95, 0.99], 12)
    assert floor["a"] > 3 * floor["b"] > 0
