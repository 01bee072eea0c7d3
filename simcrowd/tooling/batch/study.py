"""Study files and their episodes: a study (TOML, validated on load like scenario files) is
scenarios x planners (with option grids) x predictors x seeds, and x the values of each axis it
sweeps (:mod:`simcrowd.tooling.batch.axes`: scenario keys such as the crowd's robot awareness and
inattentive share, the time limit, the forecast clock); it expands to :class:`EpisodeSpec` s, each
with a stable key from its full configuration, the scenario file's content and a digest of the code
as it is on disk (:func:`code_version`; a plugin's identity and code digest too, :func:`plugin_keys`).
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

from simcrowd.core.errors import ConfigError, DataError, SimCrowdError, UnknownNameError
from simcrowd.core.plugins import Plugin
from simcrowd.core.tables import Table, read_toml
from simcrowd.prediction.data import resolve_data_dir
from simcrowd.prediction.predictors.registry import REGISTRY as PREDICTOR_PLUGINS
from simcrowd.prediction.predictors.registry import (
    SOCIAL_PEC_LAWS,
    make_predictor,
    predictor_plugin,
    shipped_weights,
)
from simcrowd.simulation.factories import weights_fold
from simcrowd.simulation.planners import REGISTRY as PLANNER_PLUGINS
from simcrowd.simulation.planners import planner_options, planner_plugin, validate_planner
from simcrowd.simulation.robots.diff_drive import make_robot
from simcrowd.simulation.scenario import (
    MAX_SEED,
    Scenario,
    list_scenarios,
    load_scenario,
    shipped_scenarios,
)
from simcrowd.tooling.batch.axes import AXES, axis_named, check_values, flatten
from simcrowd.tooling.batch.store import DB_NAME, check_store

# Grid points a study's check builds (an MPC takes ~10 ms); past it, one option at a time.
MAX_GRID_CHECKS = 2000
MAX_EPISODES = 1_000_000  # a grid typo (an extra zero in a count) should fail fast, not fill a disk

OptionValue = bool | int | float | str
Settings = tuple[tuple[str, Any], ...]  # (axis name, value) pairs, in the order of AXES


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
    """A parsed, validated study file. ``axes``: (axis name, values) for each axis of
    :data:`~simcrowd.tooling.batch.axes.AXES` the study sets, in that order; each value is an episode of its
    own, the values of several axes crossed; one value sets the axis for every episode."""

    name: str
    scenarios: tuple[str, ...]
    planners: tuple[PlannerSpec, ...]
    predictors: tuple[str, ...]
    seeds: tuple[int, ...]
    description: str = ""
    path: Path | None = None
    axes: tuple[tuple[str, tuple[Any, ...]], ...] = ()

    def values(self, name: str) -> tuple[Any, ...] | None:
        """The study's values of the axis ``name`` (``robot_awareness``), None where it leaves it."""
        axis_named(name)
        return dict(self.axes).get(name)

    def settings(self) -> list[Settings]:
        """Every combination of the axes' values (one empty one for a study that sets none)."""
        return list(itertools.product(*([(n, v) for v in values] for n, values in self.axes)))

    def _one(self, name: str) -> Any:
        values = self.values(name)
        if values is None:
            return axis_named(name).unset
        if len(values) > 1:
            raise ConfigError(f"{self.name}: {name} is swept over {len(values)} values; read Study.values")
        return values[0]

    # The axes a study may also set at its top level, outside [sweep], by their top-level names.
    @property
    def time_limit_s(self) -> float | None:
        """The time limit (s) for every episode; None for the scenarios' own."""
        return self._one("time_limit_s")

    @property
    def forecast_clock(self) -> str:
        """When the predictor is asked ("control" or "ticks", see ``run_episode``)."""
        return self._one("forecast_clock")

    @property
    def robot_awareness(self) -> tuple[float, ...] | None:
        """The crowd's robot-awareness values swept; None for the scenarios' own."""
        return self.values("robot_awareness")


def _planner(t: Table) -> PlannerSpec:
    """A ``[[planners]]`` table; every grid value is checked against the option's declaration."""
    name = t.get("name", "string")
    try:  # a registered or installed name, or package.module:attr (simcrowd/core/plugins.py)
        valid = planner_options(name)
    except SimCrowdError as e:
        raise ConfigError(f"{t.where}: key {t.qualified('name')!r}: {e}") from None
    grid_t = t.get("grid", "table", None)
    grid: list[tuple[str, tuple[OptionValue, ...]]] = []
    if grid_t is not None:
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


def _axes(top: Table, scenarios: dict[str, Scenario]) -> tuple[tuple[str, tuple[Any, ...]], ...]:
    """The axes a study sets: its ``[sweep]`` table (scenario keys by their dotted path, run options
    by name: a list of values each), and the older top-level forms (``robot_awareness = [...]``,
    ``time_limit_s = 60``, ``forecast_clock = "ticks"``) that mean the same; each checked by
    :func:`~simcrowd.tooling.batch.axes.check_values` against every scenario."""
    given: dict[str, tuple[str, Any]] = {}  # axis key -> (the key as the file wrote it, its values)
    top.read.update(a.name for a in AXES.values() if a.top_level)  # valid keys, for a typo's hint
    sweep = top.get("sweep", "table", None)
    if sweep is not None:
        for key, raw in flatten(sweep.data):
            qualified = sweep.qualified(key)
            if key in given:
                raise ConfigError(f"{top.where}: key {qualified!r}: given twice")
            if key not in AXES:
                raise ConfigError(
                    f"{top.where}: key {qualified!r}: {UnknownNameError('study axis', key, AXES)}"
                )
            given[key] = (qualified, raw)
        sweep.read.update(sweep.data)
    for axis in AXES.values():
        if axis.name not in top.data:
            continue
        if axis.top_level is None:
            raise ConfigError(
                f"{top.where}: key {axis.name!r}: a study sets it in its sweep table: "
                f'[sweep] "{axis.key}" = [...]'
            )
        top.read.add(axis.name)
        if axis.key in given:
            raise ConfigError(
                f"{top.where}: key {axis.name!r}: also given as {given[axis.key][0]!r}; give it once"
            )
        raw = top.data[axis.name]
        given[axis.key] = (axis.name, raw if axis.top_level == "values" else [raw])
    return tuple(
        (axis.name, check_values(top.where, given[key][0], axis, given[key][1], scenarios))
        for key, axis in AXES.items()
        if key in given
    )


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
        try:  # a plugin is made once here, so check_predictor refuses it before any episode
            if p != "oracle" and not predictor_plugin(p, also=("oracle",)).builtin:
                make_predictor(p)
        except SimCrowdError as e:
            raise ConfigError(f"{where}: key 'predictors': {e}") from None
    if not predictors or len(set(predictors)) != len(predictors):
        raise top.fail("predictors", "a non-empty list of distinct predictor names", list(predictors))
    study = Study(
        name=top.get("name", "string", name),
        scenarios=tuple(scenarios),
        planners=planners,
        predictors=tuple(predictors),
        seeds=_seeds(top),
        description=top.get("description", "string", ""),
        path=path,
        axes=_axes(top, scenarios),
    )
    top.done()
    n = len(study.scenarios) * len(study.predictors) * len(study.seeds)
    n *= math.prod(len(values) for _, values in study.axes)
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
            if SOCIAL_PEC_LAWS.keys() & set(study.predictors):
                shipped_weights(weights_fold(scene))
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
    n *= math.prod(len(values) for _, values in study.axes)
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
    return f"{__version__}+{code_digest(Path(__file__).resolve().parents[2])[:16]}"


@functools.cache
def _scenario_digest(scenario: str) -> str:
    """sha256 of the scenario file: editing a scenario changes its episodes' keys."""
    by_path = scenario.endswith(".toml") or os.sep in scenario
    path = Path(scenario) if by_path else shipped_scenarios()[scenario]
    return hashlib.sha256(path.read_bytes()).hexdigest()


def plugin_keys(planner: str, predictor: str) -> dict[str, str]:
    """What an episode's key holds of its plugins: for each of its planner and predictor that is
    not simcrowd's own, its identity and a digest of its code (:meth:`Plugin.key`)."""
    keys = {"planner": planner_plugin(planner).key()}
    if predictor != "oracle":
        keys["predictor"] = predictor_plugin(predictor).key()
    return {kind: k for kind, k in keys.items() if k is not None}


def runtime_plugins() -> tuple[list[str], list[Plugin]]:
    """What a fresh process (a Ray worker) needs to resolve the plugins this one resolves: this
    process's import path (``module:attr`` names a module found on it) and the plugins registered
    here by ``register_planner`` / ``register_predictor`` (installed entry points it reads itself)."""
    return [p for p in sys.path if p and os.path.isdir(p)], [
        *PLANNER_PLUGINS.runtime(),
        *PREDICTOR_PLUGINS.runtime(),
    ]


def adopt_import_path(path: list[str]) -> None:
    """Append the entries of another process's import path this one lacks (those that exist here)."""
    sys.path.extend(p for p in path if p not in sys.path and os.path.isdir(p))


def adopt_plugins(plugins: list[Plugin]) -> None:
    """Register another process's runtime plugins (:func:`runtime_plugins`) here, replacing none."""
    PLANNER_PLUGINS.adopt([p for p in plugins if p.kind == "planner"])
    PREDICTOR_PLUGINS.adopt([p for p in plugins if p.kind == "predictor"])


@dataclass(frozen=True)
class EpisodeSpec:
    """One episode of a study. ``options``: sorted (name, value) pairs for the planner;
    ``settings``: (axis name, value) pairs for each axis of :data:`~simcrowd.tooling.batch.axes.AXES` the
    study sets (a scenario key written into the scenario, a ``run_episode`` option passed to it),
    in that order; an axis left out takes the scenario's or the run's own (:meth:`setting`)."""

    scenario: str
    planner: str
    options: tuple[tuple[str, OptionValue], ...]
    predictor: str
    seed: int
    settings: Settings = ()
    # Where and when to record (not part of the configuration or the key): set by run_batch.
    record_to: str | None = field(default=None, compare=False)
    record_when: str = field(default="none", compare=False)
    # Where and when to write a top-down video (OUT/videos/SCENARIO_PLANNER_sSEED.mp4), the same way.
    video_to: str | None = field(default=None, compare=False)
    video_when: str = field(default="none", compare=False)

    def __post_init__(self) -> None:
        ok = isinstance(self.settings, tuple) and all(
            isinstance(s, tuple) and len(s) == 2 for s in self.settings
        )
        if not ok:
            raise ConfigError(
                f"EpisodeSpec.settings: expected ((axis name, value), ...), found {self.settings!r}"
            )
        for name, _ in self.settings:
            axis_named(name)

    def setting(self, name: str) -> Any:
        """The episode's value of the axis ``name``: the study's, else the axis's ``unset``."""
        return dict(self.settings).get(name, axis_named(name).unset)

    def config(self) -> dict[str, Any]:
        """The configuration (stored, and hashed into the key). An axis enters it only where the
        episode's value differs from the axis's ``unset`` (``time_limit_s`` always, None for the
        scenario's own), so the keys of studies that use no axis are those they always had and
        their stores resume."""
        config: dict[str, Any] = {
            "scenario": self.scenario,
            "planner": self.planner,
            "options": dict(self.options),
            "predictor": self.predictor,
            "seed": self.seed,
        }
        for axis in AXES.values():
            value = self.setting(axis.name)
            if axis.keyed_unset or value != axis.unset:
                config[axis.name] = value
        return config

    @property
    def key(self) -> str:
        """sha256 (hex) of the canonical JSON of the configuration, scenario file and code version."""
        material = {
            **self.config(),
            "scenario_sha256": _scenario_digest(self.scenario),
            "code": code_version(),
        }
        plugins = plugin_keys(self.planner, self.predictor)
        if plugins:  # a plugin's identity and code digest (simcrowd's own: keys as they always were)
            material["plugins"] = plugins
        return hashlib.sha256(
            json.dumps(material, sort_keys=True, separators=(",", ":")).encode()
        ).hexdigest()


def expand(study: Study) -> list[EpisodeSpec]:
    """Every episode of ``study``: scenario-major, then the axes' values (crossed, in the order of
    AXES), planner (grid point), predictor, seed."""
    return [
        EpisodeSpec(sc, p.name, opts, pred, seed, settings)
        for sc in study.scenarios
        for settings in study.settings()
        for p in study.planners
        for opts in p.option_sets()
        for pred in study.predictors
        for seed in study.seeds
    ]
