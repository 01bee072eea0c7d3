"""Plugins: the registries open to register_planner / register_predictor, installed entry points and
package.module:attr, everywhere a name goes (run, studies and their keys, the batch inline and on a
real local Ray, predict evaluate, the Gymnasium env, simcrowd benchmark).

The example package (examples/plugin) is installed for real, by pip, into a folder of the test's own
(``--target``) that goes on the import path, so the venv itself is left as it was."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import textwrap
import warnings
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from simcrowd import DIFF_DRIVE, ConfigError, UnknownNameError, load_scenario, make_planner, make_predictor
from simcrowd.core.interfaces import Planner
from simcrowd.core.options import Option, check_fields, number
from simcrowd.core.plugins import PluginWarning
from simcrowd.core.types import Forecast, History, Observation, PlanResult, PlanStatus
from simcrowd.prediction.predictors.conformance import ConformanceError
from simcrowd.prediction.predictors.registry import REGISTRY as PREDICTORS_REG
from simcrowd.prediction.predictors.registry import register_predictor
from simcrowd.simulation.factories import episode_planner, episode_predictor
from simcrowd.simulation.planners import REGISTRY as PLANNERS_REG
from simcrowd.simulation.planners import PlannerConformanceError, planner_plugin, register_planner
from simcrowd.simulation.robots import DiffDriveParams
from simcrowd.tooling.batch import expand, load_study, run_batch, study_from_dict

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "plugin"
TINY_STUDY = {"scenarios": ["circle-5"], "seeds": [0], "time_limit_s": 3.0}


def pip_install(target: Path, *sources: Path) -> None:
    """A real pip install, without the network or a build environment (setuptools is in the venv)."""
    cmd = [sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--no-build-isolation", "--no-index"]
    subprocess.run([*cmd, "--target", str(target), *map(str, sources)], check=True, capture_output=True)


@pytest.fixture(scope="module")
def site(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Path]:
    """examples/plugin installed by pip into a folder on the import path; its plugins found again."""
    root = tmp_path_factory.mktemp("plugin")
    src = root / "src"
    shutil.copytree(EXAMPLE, src, ignore=shutil.ignore_patterns("build", "*.egg-info", "__pycache__"))
    target = root / "site"
    pip_install(target, src)
    sys.path.append(str(target))
    PLANNERS_REG.rescan()
    PREDICTORS_REG.rescan()
    yield target
    sys.path.remove(str(target))
    PLANNERS_REG.unregister("yield-right")
    PREDICTORS_REG.unregister("damped-cv")


def env_with(*paths: Path) -> dict[str, str]:
    """This process's environment with ``paths`` on the import path of a command run from it."""
    extra = os.pathsep.join(map(str, paths))
    return {**os.environ, "PYTHONPATH": extra + os.pathsep + os.environ.get("PYTHONPATH", "")}


def cli(*args: str, env: dict[str, str], cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    cmd = [sys.executable, "-m", "simcrowd.tooling.cli", *args]
    return subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=cwd)


# ---------------------------------------------------------------- planners of the test's own


@dataclass
class Spinner:
    """Turns on the spot at ``rate`` of the top turn rate; its option declared as simcrowd's are."""

    robot: DiffDriveParams
    control_dt_s: float
    rate: float = number(0.5, lo=0.0, hi=1.0, what="a share of the top turn rate")
    name: str = "test-spinner"
    uses_forecast = False
    n_samples = 0

    def __post_init__(self) -> None:
        check_fields(self, self.name)

    def reset(self, *, goal: np.ndarray, rng: np.random.Generator) -> None:
        pass

    def plan(self, observation: Observation, forecast: Forecast | None) -> PlanResult:
        w = self.rate * self.robot.max_turn_rate_rad_s
        return PlanResult(PlanStatus.SOLVED, np.array([0.0, w]), np.asarray(observation.pose[None, :2]))


class TooFast(Spinner):
    def plan(self, observation: Observation, forecast: Forecast | None) -> PlanResult:
        return PlanResult(PlanStatus.SOLVED, np.array([10.0, 0.0]), np.zeros((1, 2)))


class NoSamples:
    """Everything but n_samples."""

    name, uses_forecast = "no-samples", False

    def __init__(self, robot: DiffDriveParams, control_dt_s: float) -> None:
        pass

    def reset(self, *, goal: np.ndarray, rng: np.random.Generator) -> None:
        pass

    def plan(self, observation: Observation, forecast: Forecast | None) -> PlanResult:
        return PlanResult(PlanStatus.SOLVED, np.zeros(2))


@dataclass(frozen=True)
class WrongShape:
    """A predictor whose mean misses the horizon."""

    name: str = "wrong-shape"

    def forecast(
        self, history: History, *, horizon: int, n_samples: int, rng: np.random.Generator, groups: Any = None
    ) -> Forecast:
        m = history.n_peds
        return Forecast(np.zeros((m, 1, 2)), np.zeros((m, 1, 2, 2)), None, history.dt_s)


@pytest.fixture(scope="module")
def own() -> Iterator[None]:
    register_planner("test-spinner", Spinner)
    register_planner("test-too-fast", TooFast)
    register_planner("test-no-samples", NoSamples)  # type: ignore[arg-type]  # what the test is about
    register_predictor("test-wrong-shape", WrongShape)
    yield
    for name in ("test-spinner", "test-too-fast", "test-no-samples"):
        PLANNERS_REG.unregister(name)
    PREDICTORS_REG.unregister("test-wrong-shape")


def one_line(e: pytest.ExceptionInfo[BaseException]) -> str:
    text = str(e.value)
    assert "\n" not in text
    return text


# ---------------------------------------------------------------- the registry


@pytest.mark.usefixtures("own")
def test_a_registered_planner_takes_its_options_checked_as_simcrowds_own() -> None:
    p = make_planner("test-spinner", robot=DIFF_DRIVE, control_dt_s=0.1, rate=0.2)
    assert isinstance(p, Spinner) and p.rate == 0.2 and isinstance(p, Planner)
    with pytest.raises(ConfigError) as e:
        make_planner("test-spinner", robot=DIFF_DRIVE, control_dt_s=0.1, rate=2)
    assert one_line(e) == "test-spinner: rate: expected a share of the top turn rate in [0, 1], found 2"
    with pytest.raises(UnknownNameError, match="did you mean 'rate'"):
        make_planner("test-spinner", robot=DIFF_DRIVE, control_dt_s=0.1, rat=0.2)
    with pytest.raises(UnknownNameError) as unknown:  # the hint is over every registered name, plugins too
        make_planner("test-spinnr", robot=DIFF_DRIVE, control_dt_s=0.1)
    assert "did you mean 'test-spinner'?" in one_line(unknown) and "go-to-goal" in str(unknown.value)
    sc = load_scenario("circle-5")
    assert episode_planner("test-spinner", sc, rate=0.3).rate == 0.3  # type: ignore[attr-defined]


@pytest.mark.usefixtures("own")
def test_bad_registrations_are_refused_in_one_line() -> None:
    with pytest.raises(ConfigError, match=r"already registered .*replace=True") as e:
        register_planner("test-spinner", Spinner)
    one_line(e)
    with pytest.raises(ConfigError, match="already registered"):
        register_planner("orca", Spinner)  # simcrowd's own names too
    register_planner("test-spinner", Spinner, replace=True)
    with pytest.raises(ConfigError, match=r"'robot' reserved by simcrowd"):
        register_planner("test-clash", Spinner, options={"robot": Option(float)})
    with pytest.raises(ConfigError, match=r"'name' reserved by simcrowd"):
        register_predictor("test-clash", WrongShape, options={"name": Option(str)})
    with pytest.raises(ConfigError, match=r"expected a planner factory .*found int 42"):
        register_planner("test-int", 42)  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match=r"expected a planner factory taking robot=, control_dt_s="):
        register_planner("test-lambda", lambda: None)  # type: ignore[arg-type,return-value]
    with pytest.raises(ConfigError, match=r"options: 'rate': expected a simcrowd.core.options.Option"):
        register_planner("test-opts", Spinner, options={"rate": 0.5})  # type: ignore[dict-item]
    with pytest.raises(ConfigError, match="no ':' or spaces"):
        register_planner("my planner", Spinner)
    with pytest.raises(ConfigError, match="already registered"):
        register_predictor("oracle", WrongShape)
    assert "test-clash" not in PLANNERS_REG and "test-int" not in PLANNERS_REG


@pytest.mark.usefixtures("own")
def test_a_plugin_failing_its_check_is_refused_before_any_episode_naming_the_check(tmp_path: Path) -> None:
    with pytest.raises(PlannerConformanceError) as e:
        make_planner("test-too-fast", robot=DIFF_DRIVE, control_dt_s=0.1)
    assert "planner 'test-too-fast'" in one_line(e) and "fails check_planner" in str(e.value)
    assert "beyond the robot's limits" in str(e.value)
    with pytest.raises(PlannerConformanceError, match=r"fails check_planner: .*has no n_samples"):
        make_planner("test-no-samples", robot=DIFF_DRIVE, control_dt_s=0.1)
    with pytest.raises(ConformanceError) as bad:
        make_predictor("test-wrong-shape")
    assert "fails check_predictor" in one_line(bad) and "mean has shape" in str(bad.value)
    study = {
        **TINY_STUDY,
        "predictors": ["cv"],
        "planners": [{"name": "go-to-goal"}, {"name": "test-too-fast"}],
    }
    with pytest.raises(ConfigError, match=r"t.toml: key 'planners\[1\]'.*fails check_planner") as refused:
        study_from_dict(study, name="t", where="t.toml")
    one_line(refused)
    study = {**TINY_STUDY, "predictors": ["test-wrong-shape"], "planners": [{"name": "go-to-goal"}]}
    with pytest.raises(ConfigError, match=r"t.toml: key 'predictors'.*fails check_predictor"):
        study_from_dict(study, name="t", where="t.toml")


# ---------------------------------------------------------------- installed and module:attr


def test_installed_entry_points_resolve_by_name_with_their_declared_options(site: Path) -> None:
    from simcrowd_example import DampedCV, YieldRight

    plugin = planner_plugin("yield-right")
    assert plugin.origin == "entry point" and plugin.factory is YieldRight
    assert "simcrowd_example.planner:YieldRight" in plugin.identity and "simcrowd" in plugin.identity
    assert set(plugin.options) == {"slow_distance_m", "look_ahead_s", "slow_fraction", "bear_rad"}
    sc = load_scenario("circle-5")
    assert isinstance(episode_planner("yield-right", sc, slow_fraction=0.5), YieldRight)
    assert isinstance(episode_predictor("damped-cv", sc), DampedCV)
    with pytest.raises(ConfigError) as e:
        episode_planner("yield-right", sc, slow_fraction=1.5)
    assert (
        one_line(e) == "yield-right: slow_fraction: expected a fraction of the top speed in [0, 1], found 1.5"
    )
    with pytest.raises(UnknownNameError, match="did you mean 'damped-cv'"):
        episode_predictor("damped-vc", sc)


def test_module_attr_goes_where_a_name_goes_and_bad_targets_say_what_failed(
    site: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from simcrowd_example import DampedCV, YieldRight

    sc = load_scenario("circle-5")
    assert isinstance(episode_planner("simcrowd_example.planner:YieldRight", sc), YieldRight)
    assert isinstance(episode_predictor("simcrowd_example.predictor:DampedCV", sc), DampedCV)
    (tmp_path / "boom_module.py").write_text("raise RuntimeError('boom at import')\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    cases = {
        "simcrowd_example.nosuch:X": "cannot import module 'simcrowd_example.nosuch' (ModuleNotFoundError",
        "boom_module:Planner": "cannot import module 'boom_module' (RuntimeError: boom at import)",
        "simcrowd_example.planner:Nope": "module 'simcrowd_example.planner' has no attribute 'Nope'",
        "simcrowd_example.planner:math": "expected a planner factory (a class or function returning a "
        "planner), found module",
        "simcrowd_example.planner:number": "expected a planner factory taking robot=, control_dt_s=",
        "simcrowd_example.planner:": "expected a registered name or package.module:attribute",
    }
    for target, expected in cases.items():
        with pytest.raises(ConfigError) as e:
            episode_planner(target, sc)
        assert expected in one_line(e), target


def test_an_entry_point_that_raises_on_load_is_named_and_the_others_still_load(
    site: Path, tmp_path: Path
) -> None:
    src = tmp_path / "broken"
    (src / "simcrowd_broken_plugin").mkdir(parents=True)
    (src / "simcrowd_broken_plugin" / "__init__.py").write_text("raise ImportError('a missing dependency')\n")
    (src / "pyproject.toml").write_text(
        textwrap.dedent("""\
        [project]
        name = "simcrowd-broken-plugin"
        version = "0.1.0"
        [project.entry-points."simcrowd.planners"]
        broken = "simcrowd_broken_plugin:Planner"
        [tool.setuptools]
        packages = ["simcrowd_broken_plugin"]
        """)
    )
    target = tmp_path / "broken-site"
    pip_install(target, src)
    sys.path.append(str(target))
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            PLANNERS_REG.rescan()
        lines = [str(w.message) for w in caught if issubclass(w.category, PluginWarning)]
        assert len(lines) == 1 and "'broken' of package simcrowd" in lines[0] and "broken" in lines[0]
        assert "ImportError: a missing dependency" in lines[0] and "\n" not in lines[0]
        assert "yield-right" in PLANNERS_REG.names() and "broken" not in PLANNERS_REG.names()
    finally:
        sys.path.remove(str(target))
    # The command line says so in one line and runs the installed planner all the same.
    out = tmp_path / "r.json"
    r = cli("run", "circle-5", "--planner", "yield-right", "--predictor", "damped-cv", "--quiet",
            "--json-out", str(out), env=env_with(site, target))  # fmt: skip
    assert r.returncode == 0, r.stderr
    warned = [line for line in r.stderr.splitlines() if line.strip()]
    assert len(warned) == 1 and warned[0].startswith("simcrowd: warning: planner entry point 'broken'")
    assert json.loads(out.read_text())["planner"] == "yield-right"


def test_the_gym_env_takes_a_plugin_predictor_by_name_or_module_attr(site: Path) -> None:
    gymnasium = pytest.importorskip("gymnasium")
    for predictor in ("damped-cv", "simcrowd_example.predictor:DampedCV"):
        env = gymnasium.make("simcrowd/circle-5-v0", predictor=predictor, time_limit_s=1.0)
        obs, _ = env.reset(seed=0)
        assert env.unwrapped.predictor.name == "damped-cv"
        obs, *_ = env.step(np.array([0.5, 0.0], np.float32))
        assert obs["forecast"].shape == (10, 12, 2)
        env.close()


# ---------------------------------------------------------------- studies, batches, keys


def test_a_study_runs_plugins_beside_baselines_and_editing_a_plugin_reruns_its_episodes(
    site: Path, tmp_path: Path
) -> None:
    study = tmp_path / "plugins.toml"
    study.write_text(
        textwrap.dedent("""\
        scenarios = ["circle-5"]
        predictors = ["damped-cv", "cv"]
        seeds = [0]
        time_limit_s = 3.0

        [[planners]]
        name = "yield-right"

        [[planners]]
        name = "go-to-goal"

        [[planners]]
        name = "simcrowd_example.planner:YieldRight"
        grid = { slow_distance_m = [1.0] }
        """)
    )
    env, out = env_with(site), tmp_path / "out"

    def batch() -> dict[str, Any]:
        r = cli("batch", str(study), "--out", str(out), "--quiet", env=env)
        assert r.returncode == 0, r.stderr
        return dict(json.loads(r.stdout))

    first = batch()
    assert (first["total"], first["done"], first["failed"]) == (6, 6, 0)
    assert batch()["skipped"] == 6  # nothing changed: nothing reruns
    planner_py = site / "simcrowd_example" / "planner.py"
    planner_py.write_text(
        planner_py.read_text() + "\n# edited: a plugin's code is part of its episodes' keys\n"
    )
    edited = batch()
    # Every episode using the package's code reruns (its planners, and go-to-goal with its predictor);
    # go-to-goal with CV forecasts is simcrowd's own throughout and is kept.
    assert (edited["done"], edited["skipped"]) == (5, 1)


@pytest.mark.xdist_group("ray")
def test_ray_workers_resolve_registered_installed_and_module_attr_plugins(
    site: Path, own: None, tmp_path: Path
) -> None:
    pytest.importorskip("ray")
    data = {
        **TINY_STUDY,
        "predictors": ["simcrowd_example.predictor:DampedCV"],
        "planners": [{"name": "test-spinner"}, {"name": "yield-right"}],
    }
    study = study_from_dict(data, name="ray-plugins", where="ray-plugins.toml")
    ray = run_batch(study, tmp_path / "ray", workers=2, progress=False, backend="ray")
    local = run_batch(study, tmp_path / "local", workers=1, progress=False)
    assert (ray["done"], ray["failed"], local["done"]) == (2, 0, 2)
    from simcrowd.tooling.report import load_results

    def metrics(out: Path) -> dict[str, Any]:
        return {r["planner"]: r["metrics"]["path_length_m"] for r in load_results(out)}

    assert metrics(tmp_path / "ray") == metrics(tmp_path / "local")


# ---------------------------------------------------------------- predict evaluate, benchmark


def test_predict_evaluate_scores_an_installed_predictor(site: Path, tiny_data: Path) -> None:
    r = cli("predict", "evaluate", "--data", str(tiny_data), "--fold", "zara1", "--predictor", "damped-cv",
            "--predictor", "cv", "--samples", "5", "--quiet", "--json", env=env_with(site))  # fmt: skip
    assert r.returncode == 0, r.stderr
    results = json.loads(r.stdout)["results"]
    assert set(results) == {"damped-cv", "cv"}
    assert 0 < results["damped-cv"]["zara1"]["ade_ped"] < 10 and results["damped-cv"] != results["cv"]


def test_the_quick_benchmark_reuses_a_stored_quick_suite_run_by_key(site: Path) -> None:
    from simcrowd.tooling.benchmark import benchmark_plan, suite_path

    plan = benchmark_plan(["yield-right"], "quick")
    quick = expand(load_study(suite_path("quick")))
    mine = [e for e in expand(plan.study) if e.planner == "yield-right"]
    assert len(mine) == 15 and len(expand(plan.study)) == len(quick) + 15 == 105
    # The baselines' episodes are the quick suite's own, key for key: a stored run of the quick
    # suite (or an earlier benchmark) is reused whole.
    assert {e.key for e in quick} == {e.key for e in expand(plan.study) if e.planner != "yield-right"}
    assert plan.baselines == tuple(p.name for p in load_study(suite_path("quick")).planners)


def test_a_second_benchmark_into_the_same_folder_runs_only_its_planners_episodes(
    site: Path, tmp_path: Path
) -> None:
    from simcrowd.tooling.benchmark import run_benchmark

    suite = tmp_path / "mini-suite.toml"
    suite.write_text(
        textwrap.dedent("""\
        description = "Two synthetic scenarios of the quick suite, two baselines, cut to 5 s"
        scenarios = ["suite-synthetic-groups-3-6", "suite-synthetic-circle-r4-6"]
        predictors = ["cv"]
        seeds = [0]
        time_limit_s = 5.0

        [[planners]]
        name = "stand-still"

        [[planners]]
        name = "go-to-goal"
        """)
    )
    out = tmp_path / "bench"
    first = run_benchmark(["yield-right"], out, suite=str(suite), progress=False)
    assert (first["total"], first["done"], first["skipped"]) == (6, 6, 0)
    second = run_benchmark(["simcrowd_example.planner:YieldRight"], out, suite=str(suite), progress=False)
    assert (second["total"], second["skipped"], second["done"]) == (6, 4, 2)  # only its own 2 episodes
    rep = second["report"]
    pairs = {(c["a"], c["b"]) for c in rep["paired"]}
    planners = ("yield-right", "simcrowd_example.planner:YieldRight")
    assert pairs == {(a, b) for a in ("stand-still", "go-to-goal") for b in planners}
    text = rep["markdown"]
    meta = second["meta"]
    assert f"suite version {meta['suite_version']}" in text and meta["code_version"] in text
    assert len(meta["suite_version"]) == 12 and meta["simcrowd_version"] in text
    assert "each planner but the baselines (stand-still, go-to-goal) is compared with each baseline" in text
    assert (out / "report" / "safety-social.png").is_file() and (out / "report" / "paired.csv").is_file()
    # Refusals before any episode: a baseline given as new, a module that does not import.
    with pytest.raises(ConfigError, match=r"benchmark: planner 'go-to-goal': already one of the suite's"):
        run_benchmark(["go-to-goal"], out, suite=str(suite), progress=False)
    r = cli("benchmark", "nosuch.module:P", "--suite", str(suite), "--out", str(out), env=env_with(site))
    assert r.returncode == 2 and r.stderr.strip() == (
        "simcrowd: error: benchmark: planner 'nosuch.module:P': cannot import module 'nosuch.module' "
        "(ModuleNotFoundError: No module named 'nosuch')"
    )
