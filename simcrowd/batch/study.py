"""Study files and their episodes: a study (TOML, validated on load like scenario files) is
scenarios x planners (with option grids) x predictors x seeds, and optionally x the simulated crowd's
``robot_awareness``, with one ``forecast_clock`` for all; it expands to :class:`Episode` s, each
with a stable key from its full configuration, the scenario file's content and a digest of the code
as it is on disk (:func:`code_version`).
"""

from __future__ import annotations

import functools
import hashlib
import itertools
import json
import math
import os
import sys
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from simcrowd.batch.store import DB_NAME, check_store
from simcrowd.data import resolve_data_dir
from simcrowd.errors import ConfigError, DataError, SimCrowdError, UnknownNameError
from simcrowd.planners import PLANNERS, planner_options, validate_planner
from simcrowd.predictors.registry import shipped_weights
from simcrowd.robots.diff_drive import make_robot
from simcrowd.runner import EPISODE_PREDICTORS, FORECAST_CLOCKS, scene_fold
from simcrowd.scenario import (
    MAX_SEED,
    MAX_TIME_LIMIT_S,
    Scenario,
    list_scenarios,
    load_scenario,
    shipped_scenarios,
)
from simcrowd.tables import Table, read_toml

# Grid points a study's check builds (an MPC takes ~10 ms); past it, one option at a time.
MAX_GRID_CHECKS = 2000
MAX_EPISODES = 1_000_000  # a grid typo (an extra zero in a count) should fail fast, not fill a disk

OptionValue = bool | int | float | str


# ---------------------------------------------------------------- study files


@dataclass(frozen=True)
class PlannerSpec:
    """A planner by name and a grid: option -> the values to sweep (expanded as a cartesian product)."""

    name: str
    grid: tuple[tuple[str, tuple[OptionValue, ...]], ...] = ()

    def option_sets(self) -> Iterator[tuple[tuple[str, OptionValue], ...]]:
        keys = [k for k, _ in self.grid]
        for values in itertools.product(*(v for _, v in self.grid)):
            yield tuple(sorted(zip(keys, values, strict=True)))


@dataclass(frozen=True)
class Study:
    """A parsed, validated study file. ``time_limit_s`` (s) overrides every scenario's when set;
    ``robot_awareness``, when set, sweeps the simulated crowd's awareness of the robot (each value
    in [0, 1] replaces every scenario's ``pedestrians.robot_awareness``); ``forecast_clock``:
    "control" (a forecast at every control step) or "ticks" (one per 0.4 s crowd tick, shifted in
    between: ``run_episode``'s option of that name), for every episode."""

    name: str
    scenarios: tuple[str, ...]
    planners: tuple[PlannerSpec, ...]
    predictors: tuple[str, ...]
    seeds: tuple[int, ...]
    time_limit_s: float | None = None
    description: str = ""
    path: Path | None = None
    robot_awareness: tuple[float, ...] | None = None
    forecast_clock: str = "control"


def _planner(t: Table) -> PlannerSpec:
    """A ``[[planners]]`` table; every grid value is checked against the option's declaration."""
    name = t.get("name", "string", choices=tuple(PLANNERS))
    grid_t = t.get("grid", "table", None)
    grid: list[tuple[str, tuple[OptionValue, ...]]] = []
    if grid_t is not None:
        valid = planner_options(name)
        for opt, values in grid_t.data.items():
            grid_t.read.add(opt)
            if opt not in valid:
                raise ConfigError(
                    f"{t.where}: key {grid_t.qualified(opt)!r}: "
                    f"{UnknownNameError(f'option of planner {name!r}', opt, valid)}"
                )
            if not isinstance(values, list) or not values:
                raise grid_t.fail(opt, "a non-empty list of values", values)
            for v in values:
                try:
                    valid[opt].check(v, owner=name, key=opt)
                except ConfigError as e:
                    raise ConfigError(f"{t.where}: key {grid_t.qualified(opt)!r}: {e}") from None
            if len({json.dumps(v) for v in values}) != len(values):
                raise grid_t.fail(opt, "a list without repeated values", values)
            grid.append((opt, tuple(values)))
    t.done()
    return PlannerSpec(name, tuple(sorted(grid)))


def _check_grid(where: str, index: int, spec: PlannerSpec, scenarios: dict[str, Scenario]) -> None:
    """Every grid point of ``spec`` built (or, for the IPOPT reference, checked) for each robot and
    control rate of the study's scenarios: what only a combination refuses (a control period beyond
    the MPC's horizon, a reversing speed past the robot's top speed) is refused before any episode."""
    robots = sorted({(sc.robot.model, sc.control_rate_hz) for sc in scenarios.values()})
    points: Iterator[tuple[tuple[str, OptionValue], ...]] = spec.option_sets()
    if math.prod(len(v) for _, v in spec.grid) > MAX_GRID_CHECKS:  # each value, the others at their first
        first = {k: v[0] for k, v in spec.grid}
        points = (tuple(sorted({**first, k: x}.items())) for k, v in spec.grid for x in v)
    for opts in points:
        for model, rate in robots:
            try:
                validate_planner(spec.name, robot=make_robot(model), control_dt_s=1.0 / rate, **dict(opts))
            except SimCrowdError as e:
                at = ", ".join(f"{k} = {v!r}" for k, v in opts) or "its defaults"
                raise ConfigError(f"{where}: key 'planners[{index}]' ({at}): {e}") from None


def _check_overlap(where: str, planners: tuple[PlannerSpec, ...]) -> None:
    """Two tables of one planner whose grids share a point would run its episodes twice (and count
    them twice): refused, naming both tables and the point."""
    seen: dict[tuple[str, tuple[tuple[str, OptionValue], ...]], int] = {}
    names = [p.name for p in planners]
    for i, spec in enumerate(planners):
        if names.count(spec.name) < 2:
            continue
        for opts in spec.option_sets():
            j = seen.setdefault((spec.name, opts), i)
            if j != i:
                at = ", ".join(f"{k} = {v!r}" for k, v in opts) or "its defaults"
                raise ConfigError(
                    f"{where}: key 'planners[{i}]': repeats the {spec.name!r} episodes of "
                    f"'planners[{j}]' at {at}; give each grid point once"
                )


def _seeds(top: Table) -> tuple[int, ...]:
    top.read.add("seeds")
    raw = top.data.get("seeds", [0])
    if isinstance(raw, dict):
        t = Table(raw, top.where, "seeds.")
        n = t.get("count", "integer")
        t.done()
        if not 1 <= n <= MAX_EPISODES:
            raise t.fail("count", f"an integer from 1 to {MAX_EPISODES}", n)
        return tuple(range(n))
    ok = isinstance(raw, list) and raw and all(isinstance(s, int) and not isinstance(s, bool) for s in raw)
    if not ok or min(raw) < 0 or max(raw) > MAX_SEED or len(set(raw)) != len(raw):
        raise top.fail("seeds", "a non-empty list of distinct non-negative integers, or {count = N}", raw)
    return tuple(raw)


def _awareness(top: Table, scenarios: dict[str, Scenario]) -> tuple[float, ...] | None:
    """The optional ``robot_awareness = [...]`` sweep: distinct numbers in [0, 1], and only over
    simulated crowds (replayed pedestrians follow their recording and never see the robot)."""
    top.read.add("robot_awareness")
    if "robot_awareness" not in top.data:
        return None
    raw = top.data["robot_awareness"]
    ok = isinstance(raw, list) and bool(raw)
    ok = ok and all(isinstance(v, int | float) and not isinstance(v, bool) for v in raw)
    ok = ok and all(0.0 <= v <= 1.0 for v in raw)  # NaN fails it; an int of any length compares
    if not ok or len({float(v) for v in raw}) != len(raw):
        raise top.fail("robot_awareness", "a non-empty list of distinct numbers in [0, 1]", raw)
    replay = [n for n, sc in scenarios.items() if sc.crowd.source == "replay"]
    if replay:
        raise ConfigError(
            f"{top.where}: key 'robot_awareness': only simulated pedestrians (source 'social-pec' or "
            f"'hand-over') react to the robot; scenario {replay[0]!r} has source 'replay'"
        )
    return tuple(float(v) for v in raw)


def study_from_dict(data: dict[str, Any], *, name: str, where: str, path: Path | None = None) -> Study:
    """Validate a parsed study table; ``where`` names it in errors (usually the file). Every scenario
    is loaded, so a broken scenario file is refused here too, before any episode runs."""
    top = Table(data, where)
    names = list(top.get("scenarios", "strings", ()))
    tags = top.get("tags", "strings", ())
    base = path.parent if path is not None else Path.cwd()
    scenarios: dict[str, Scenario] = {}
    for i, s in enumerate(names):
        if s.endswith(".toml") and not os.path.isabs(s):  # a file beside the study
            s = names[i] = str((base / s).resolve())
        try:
            scenarios[s] = load_scenario(s)
        except SimCrowdError as e:
            raise ConfigError(f"{where}: key 'scenarios': {e}") from None
    if len(scenarios) != len(names):  # refused, as repeated planners and predictors are
        raise top.fail("scenarios", "a list without repeated scenarios", names)
    if tags:
        shipped = list_scenarios()
        known = {tag for sc in shipped for tag in sc.tags}
        for tag in tags:
            if tag not in known:
                raise ConfigError(f"{where}: key 'tags': {UnknownNameError('scenario tag', tag, known)}")
            scenarios.update((sc.name, sc) for sc in shipped if tag in sc.tags)
    if not scenarios:
        raise ConfigError(
            f"{where}: no scenarios: give 'scenarios = [...]' (names or files) or 'tags = [...]'"
        )

    top.read.add("planners")
    raw = data.get("planners")
    if not isinstance(raw, list) or not raw or not all(isinstance(p, dict) for p in raw):
        raise top.fail("planners", "one or more [[planners]] tables", raw)
    planners = tuple(_planner(Table(p, where, f"planners[{i}].")) for i, p in enumerate(raw))
    if len(set(planners)) != len(planners):
        raise top.fail("planners", "distinct [[planners]] tables", [p.name for p in planners])
    for i, spec in enumerate(planners):
        _check_grid(where, i, spec, scenarios)
    _check_overlap(where, planners)

    predictors = top.get("predictors", "strings")
    for p in predictors:
        if p not in EPISODE_PREDICTORS:
            raise ConfigError(
                f"{where}: key 'predictors': {UnknownNameError('predictor', p, EPISODE_PREDICTORS)}"
            )
    if not predictors or len(set(predictors)) != len(predictors):
        raise top.fail("predictors", "a non-empty list of distinct predictor names", list(predictors))
    study = Study(
        name=top.get("name", "string", name),
        scenarios=tuple(scenarios),
        planners=planners,
        predictors=tuple(predictors),
        seeds=_seeds(top),
        time_limit_s=top.between("time_limit_s", 0, MAX_TIME_LIMIT_S, None),
        description=top.get("description", "string", ""),
        path=path,
        robot_awareness=_awareness(top, scenarios),
        forecast_clock=top.get("forecast_clock", "string", "control", choices=FORECAST_CLOCKS),
    )
    top.done()
    n = len(study.scenarios) * len(study.predictors) * len(study.seeds)
    n *= len(study.robot_awareness or (None,))
    n *= sum(math.prod(len(v) for _, v in p.grid) for p in planners)
    if n > MAX_EPISODES:
        raise ConfigError(f"{where}: expands to {n} episodes, more than {MAX_EPISODES}")
    return study


def load_study(path: str | os.PathLike[str]) -> Study:
    """Load and validate one study file."""
    path = Path(path)
    data = read_toml(path, "study")
    return study_from_dict(data, name=path.stem, where=str(path), path=path)


def check_study(
    study: Study,
    outdir: str | os.PathLike[str] | None = None,
    *,
    data_dir: str | os.PathLike[str] | None = None,
) -> int:
    """Refuse, in one line and before any episode, what :func:`load_study` cannot see on its own: the
    recordings the scenarios replay (the data folder and each scene file), the Social-PEC weights the
    predictors and the simulated crowds load, and the output folder with its results store. Returns
    the number of episodes."""
    where = str(study.path) if study.path is not None else study.name
    for name in study.scenarios:
        sc = load_scenario(name)
        scene, file = sc.crowd.scene, sc.path or name
        try:
            if scene is not None and scene.endswith(".txt"):  # a file of its own, beside the scenario
                base = sc.path.parent if sc.path is not None else Path.cwd()
                if not (base / scene).is_file():
                    raise DataError(f"{base / scene}: scene file not found")
            elif scene is not None:
                root = resolve_data_dir(data_dir)
                if not (root / "all_data" / f"{scene}.txt").is_file():
                    raise DataError(f"{root}: no all_data/{scene}.txt in this data folder")
            if "social-pec" in study.predictors:
                shipped_weights(scene_fold(scene))
            if sc.crowd.source != "replay" and sc.crowd.model in ("reactive", "social-pec"):
                shipped_weights(sc.crowd.weights)
        except SimCrowdError as e:
            raise ConfigError(f"{where}: scenario {str(file)!r}: {e}") from None
    if outdir is not None:
        out = Path(outdir)
        if out.exists() and not out.is_dir():
            raise ConfigError(f"{out}: the output folder is a file")
        probe = out
        while not probe.exists() and probe != probe.parent:  # the folder that would hold it
            probe = probe.parent
        if probe.is_dir() and not os.access(probe, os.W_OK | os.X_OK):
            raise ConfigError(f"{out}: cannot write the output folder (permission denied in {probe})")
        check_store(out / DB_NAME)
    n = len(study.scenarios) * len(study.predictors) * len(study.seeds)
    n *= len(study.robot_awareness or (None,))
    return n * sum(math.prod(len(v) for _, v in p.grid) for p in study.planners)


# ---------------------------------------------------------------- episodes and keys


CODE_SUFFIXES = (".py", ".xml", ".safetensors", ".jsonl")  # code, the robot model, shipped weights


def code_digest(root: Path) -> str:
    """sha256 over the files under ``root`` that decide an episode's numbers, as they are on disk
    (uncommitted edits included): every file ending in CODE_SUFFIXES, by relative path, caches left
    out. Scenario files are not in it; each episode's key holds its own scenario's digest."""
    h = hashlib.sha256()
    files = (p for p in root.rglob("*") if p.suffix in CODE_SUFFIXES and "__pycache__" not in p.parts)
    for path in sorted(files, key=lambda p: p.relative_to(root).as_posix()):
        h.update(path.relative_to(root).as_posix().encode() + b"\0" + path.read_bytes() + b"\0")
    return h.hexdigest()


@functools.cache
def code_version() -> str:
    """``simcrowd.__version__`` plus the digest of the package's code as it is on disk
    (:func:`code_digest`): a researcher who edits a planner, committed or not, and reruns a study
    gets new episodes, not the stored rows of the old code."""
    # The package is imported before any of its modules; reading it from sys.modules keeps this layer
    # from importing the root package (which imports every layer, training and cli's helpers too).
    __version__ = str(getattr(sys.modules.get("simcrowd"), "__version__", "unknown"))
    return f"{__version__}+{code_digest(Path(__file__).resolve().parents[1])[:16]}"


@functools.cache
def _scenario_digest(scenario: str) -> str:
    """sha256 of the scenario file: editing a scenario changes its episodes' keys."""
    by_path = scenario.endswith(".toml") or os.sep in scenario
    path = Path(scenario) if by_path else shipped_scenarios()[scenario]
    return hashlib.sha256(path.read_bytes()).hexdigest()


@dataclass(frozen=True)
class Episode:
    """One episode of a study. ``options``: sorted (name, value) pairs for the planner;
    ``time_limit_s`` (s): the study's override, None for the scenario's own; ``robot_awareness``:
    the study's value for the simulated crowd, None for the scenario's own; ``forecast_clock``: when
    the predictor is asked ("control" or "ticks", see ``run_episode``)."""

    scenario: str
    planner: str
    options: tuple[tuple[str, OptionValue], ...]
    predictor: str
    seed: int
    time_limit_s: float | None = None
    robot_awareness: float | None = None
    forecast_clock: str = "control"
    # Where and when to record (not part of the configuration or the key): set by run_batch.
    record_to: str | None = field(default=None, compare=False)
    record_when: str = field(default="none", compare=False)
    # Where and when to write a top-down video (OUT/videos/KEY.mp4), the same way.
    video_to: str | None = field(default=None, compare=False)
    video_when: str = field(default="none", compare=False)

    def config(self) -> dict[str, Any]:
        """The configuration (stored, and hashed into the key). ``robot_awareness`` only when set and
        ``forecast_clock`` only when not "control", so the keys of studies that set neither are
        those they always had (their stores resume)."""
        config: dict[str, Any] = {
            "scenario": self.scenario,
            "planner": self.planner,
            "options": dict(self.options),
            "predictor": self.predictor,
            "seed": self.seed,
            "time_limit_s": self.time_limit_s,
        }
        if self.robot_awareness is not None:
            config["robot_awareness"] = self.robot_awareness
        if self.forecast_clock != "control":
            config["forecast_clock"] = self.forecast_clock
        return config

    @property
    def key(self) -> str:
        """sha256 (hex) of the canonical JSON of the configuration, scenario file and code version."""
        material = {
            **self.config(),
            "scenario_sha256": _scenario_digest(self.scenario),
            "code": code_version(),
        }
        return hashlib.sha256(
            json.dumps(material, sort_keys=True, separators=(",", ":")).encode()
        ).hexdigest()


def expand(study: Study) -> list[Episode]:
    """Every episode of ``study``: scenario-major, then robot awareness (when swept), planner (grid
    point), predictor, seed."""
    return [
        Episode(sc, p.name, opts, pred, seed, study.time_limit_s, aware, study.forecast_clock)
        for sc in study.scenarios
        for aware in study.robot_awareness or (None,)
        for p in study.planners
        for opts in p.option_sets()
        for pred in study.predictors
        for seed in study.seeds
    ]
