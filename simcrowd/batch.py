"""Batch runs of studies: scenarios x planners (with option grids) x predictors x seeds, and
optionally x the simulated crowd's ``robot_awareness``.

A study file (TOML, validated on load like scenario files) expands to :class:`Episode` s, each with
a stable key from its full configuration, the scenario file's content and a digest of the code as it
is on disk (:func:`code_version`).
:func:`run_batch` runs the episodes not yet done in a folder's ``results.sqlite`` (one row per key,
written by the parent process only, one transaction per episode), so re-running the same study
resumes where a killed batch stopped and runs nothing twice.
"""

from __future__ import annotations

import dataclasses
import fcntl
import functools
import hashlib
import itertools
import json
import math
import multiprocessing
import os
import sqlite3
import sys
import time
import traceback
from collections import deque
from collections.abc import Iterator
from dataclasses import dataclass, field
from datetime import UTC, datetime
from multiprocessing.connection import Connection, wait
from pathlib import Path
from typing import Any

from tqdm import tqdm

from simcrowd.data import resolve_data_dir
from simcrowd.errors import ConfigError, DataError, SimCrowdError, UnknownNameError
from simcrowd.planners import OPTIONS, PLANNERS, validate_planner
from simcrowd.predictors.registry import shipped_weights
from simcrowd.robots.diff_drive import make_robot
from simcrowd.runner import EPISODE_PREDICTORS, episode_planner, episode_predictor, run_episode, scene_fold
from simcrowd.scenario import (
    MAX_SEED,
    MAX_TIME_LIMIT_S,
    Scenario,
    _shipped,
    _Table,
    list_scenarios,
    load_scenario,
    read_toml,
)
from simcrowd.video import frames_path, write_video

BACKENDS = ("local", "ray")
RECORD_MODES = ("none", "failures", "all")  # failures: collisions, timeouts, solver fallbacks
DB_NAME = "results.sqlite"
LOCK_NAME = ".lock"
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
    in [0, 1] replaces every scenario's ``pedestrians.robot_awareness``)."""

    name: str
    scenarios: tuple[str, ...]
    planners: tuple[PlannerSpec, ...]
    predictors: tuple[str, ...]
    seeds: tuple[int, ...]
    time_limit_s: float | None = None
    description: str = ""
    path: Path | None = None
    robot_awareness: tuple[float, ...] | None = None


def planner_options(name: str) -> tuple[str, ...]:
    """The option names ``episode_planner(name, ...)`` accepts (as :func:`make_planner` checks them)."""
    return tuple(OPTIONS[name])


def _planner(t: _Table) -> PlannerSpec:
    """A ``[[planners]]`` table; every grid value is checked against the option's declaration."""
    name = t.get("name", "string", choices=tuple(PLANNERS))
    grid_t = t.get("grid", "table", None)
    grid: list[tuple[str, tuple[OptionValue, ...]]] = []
    if grid_t is not None:
        valid = OPTIONS[name]
        for opt, values in grid_t.data.items():
            grid_t.read.add(opt)
            if opt not in valid:
                raise ConfigError(
                    f"{t.where}: key {grid_t._key(opt)!r}: "
                    f"{UnknownNameError(f'option of planner {name!r}', opt, valid)}"
                )
            if not isinstance(values, list) or not values:
                raise grid_t.fail(opt, "a non-empty list of values", values)
            for v in values:
                try:
                    valid[opt].check(v, owner=name, key=opt)
                except ConfigError as e:
                    raise ConfigError(f"{t.where}: key {grid_t._key(opt)!r}: {e}") from None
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


def _seeds(top: _Table) -> tuple[int, ...]:
    top.read.add("seeds")
    raw = top.data.get("seeds", [0])
    if isinstance(raw, dict):
        t = _Table(raw, top.where, "seeds.")
        n = t.get("count", "integer")
        t.done()
        if not 1 <= n <= MAX_EPISODES:
            raise t.fail("count", f"an integer from 1 to {MAX_EPISODES}", n)
        return tuple(range(n))
    ok = isinstance(raw, list) and raw and all(isinstance(s, int) and not isinstance(s, bool) for s in raw)
    if not ok or min(raw) < 0 or max(raw) > MAX_SEED or len(set(raw)) != len(raw):
        raise top.fail("seeds", "a non-empty list of distinct non-negative integers, or {count = N}", raw)
    return tuple(raw)


def _awareness(top: _Table, scenarios: dict[str, Scenario]) -> tuple[float, ...] | None:
    """The optional ``robot_awareness = [...]`` sweep: distinct numbers in [0, 1], and only over
    simulated crowds (replayed pedestrians follow their recording and never see the robot)."""
    top.read.add("robot_awareness")
    if "robot_awareness" not in top.data:
        return None
    raw = top.data["robot_awareness"]
    ok = isinstance(raw, list) and bool(raw)
    ok = ok and all(isinstance(v, int | float) and not isinstance(v, bool) for v in raw)
    ok = ok and all(math.isfinite(v) and 0.0 <= v <= 1.0 for v in raw)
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
    top = _Table(data, where)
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
    planners = tuple(_planner(_Table(p, where, f"planners[{i}].")) for i, p in enumerate(raw))
    if len(set(planners)) != len(planners):
        raise top.fail("planners", "distinct [[planners]] tables", [p.name for p in planners])
    for i, spec in enumerate(planners):
        _check_grid(where, i, spec, scenarios)

    predictors = top.get("predictors", "strings")
    for p in predictors:
        if p not in EPISODE_PREDICTORS:
            raise ConfigError(
                f"{where}: key 'predictors': {UnknownNameError('predictor', p, EPISODE_PREDICTORS)}"
            )
    if not predictors or len(set(predictors)) != len(predictors):
        raise top.fail("predictors", "a non-empty list of distinct predictor names", list(predictors))
    if "oracle" in predictors:  # the oracle needs a recording as the truth
        synthetic = [n for n, sc in scenarios.items() if sc.crowd.source != "replay"]
        if synthetic:
            raise ConfigError(
                f"{where}: key 'predictors': 'oracle' needs replayed pedestrians; scenario "
                f"{synthetic[0]!r} has source {scenarios[synthetic[0]].crowd.source!r}"
            )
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
    return f"{__version__}+{code_digest(Path(__file__).resolve().parent)[:16]}"


@functools.cache
def _scenario_digest(scenario: str) -> str:
    """sha256 of the scenario file: editing a scenario changes its episodes' keys."""
    path = Path(scenario) if scenario.endswith(".toml") or os.sep in scenario else _shipped()[scenario]
    return hashlib.sha256(path.read_bytes()).hexdigest()


@dataclass(frozen=True)
class Episode:
    """One episode of a study. ``options``: sorted (name, value) pairs for the planner;
    ``time_limit_s`` (s): the study's override, None for the scenario's own; ``robot_awareness``:
    the study's value for the simulated crowd, None for the scenario's own."""

    scenario: str
    planner: str
    options: tuple[tuple[str, OptionValue], ...]
    predictor: str
    seed: int
    time_limit_s: float | None = None
    robot_awareness: float | None = None
    # Where and when to record (not part of the configuration or the key): set by run_batch.
    record_to: str | None = field(default=None, compare=False)
    record_when: str = field(default="none", compare=False)
    # Where and when to write a top-down video (OUT/videos/KEY.mp4), the same way.
    video_to: str | None = field(default=None, compare=False)
    video_when: str = field(default="none", compare=False)

    def config(self) -> dict[str, Any]:
        """The configuration (stored, and hashed into the key). ``robot_awareness`` only when set,
        so the keys of studies without the sweep are those they always had (their stores resume)."""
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
        Episode(sc, p.name, opts, pred, seed, study.time_limit_s, robot_awareness=aware)
        for sc in study.scenarios
        for aware in study.robot_awareness or (None,)
        for p in study.planners
        for opts in p.option_sets()
        for pred in study.predictors
        for seed in study.seeds
    ]


def run_one(episode: Episode, data_dir: str | os.PathLike[str] | None = None) -> dict[str, Any]:
    """Run one episode: its metrics, timings (s) and end reason."""
    scenario = load_scenario(episode.scenario)
    if episode.time_limit_s is not None:
        scenario = dataclasses.replace(scenario, time_limit_s=episode.time_limit_s)
    if episode.robot_awareness is not None:
        if scenario.crowd.source == "replay":  # a hand-made Episode: the study refuses this at load
            raise ConfigError(
                f"{episode.scenario}: robot_awareness: replayed pedestrians follow their recording"
            )
        crowd = dataclasses.replace(scenario.crowd, robot_awareness=episode.robot_awareness)
        scenario = dataclasses.replace(scenario, crowd=crowd)
    planner = episode_planner(episode.planner, scenario, **dict(episode.options))
    predictor = episode_predictor(episode.predictor, scenario)
    rec = episode.record_to if episode.record_when != "none" else None
    r = run_episode(scenario, planner, predictor, seed=episode.seed, data_dir=data_dir, record=rec)
    m = r.metrics
    failure = m["collision"] > 0 or m["timeout"] > 0 or m["fallback_count"] > 0
    if rec is not None and episode.record_when == "failures" and not failure:
        Path(rec).unlink(missing_ok=True)  # a run that raised keeps its recording (run_episode wrote it)
        frames_path(rec).unlink(missing_ok=True)
    wanted = episode.video_when == "all" or (episode.video_when == "failures" and failure)
    if episode.video_to is not None and wanted:
        write_video(r.log, episode.video_to)
    return {"metrics": m, "timings_s": r.timings_s, "end_reason": r.log.end_reason}


# ---------------------------------------------------------------- the store


def _json(x: Any) -> str:
    """Strict JSON: NaN and infinities (a metric without data) become null."""

    def clean(v: Any) -> Any:
        if isinstance(v, float) and not math.isfinite(v):
            return None
        if isinstance(v, dict):
            return {k: clean(u) for k, u in v.items()}
        return v

    return json.dumps(clean(x), sort_keys=True, allow_nan=False)


def check_store(path: Path) -> None:
    """Refuse a ``results.sqlite`` that SQLite cannot read whole (truncated, overwritten): one line
    saying what to do; the file is left as it is, never overwritten."""
    if not path.exists() or path.stat().st_size == 0:
        return
    try:
        db = sqlite3.connect(f"{path.resolve().as_uri()}?mode=ro", uri=True)
        try:
            tables = {n for (n,) in db.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
            if tables and "episodes" not in tables:  # someone else's database: not ours to add to
                raise sqlite3.DatabaseError(f"no episodes table, but {', '.join(sorted(tables))}")
            if "episodes" in tables:  # reads every page of the table: a truncated file fails here
                db.execute("SELECT count(*), max(length(config)), max(length(traceback)) FROM episodes")
        finally:
            db.close()
    except sqlite3.Error as e:
        raise ConfigError(
            f"{path}: not a readable results store ({e}); move it aside, or pass another --out"
        ) from None


class Store:
    """``results.sqlite`` in WAL mode: one row per episode key, one transaction per write; a ``meta``
    table (key, value) says which study wrote it last (for the report's titles)."""

    def __init__(self, path: Path) -> None:
        check_store(path)  # a damaged store is refused, never written over
        self.db = sqlite3.connect(path, isolation_level=None, timeout=30)
        self.db.execute("PRAGMA journal_mode=WAL")
        self.db.execute("PRAGMA synchronous=NORMAL")  # WAL + NORMAL: a kill loses no committed row
        self.db.execute(
            """CREATE TABLE IF NOT EXISTS episodes (
                key TEXT PRIMARY KEY, scenario TEXT, planner TEXT, predictor TEXT, seed INTEGER,
                config TEXT NOT NULL, status TEXT NOT NULL CHECK (status IN ('done', 'failed')),
                metrics TEXT, timings TEXT, end_reason TEXT, traceback TEXT, wall_s REAL,
                finished_at TEXT NOT NULL, code_version TEXT)"""
        )
        self.db.execute("CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT)")

    def set_meta(self, values: dict[str, str]) -> None:
        with self.db:
            self.db.execute("BEGIN IMMEDIATE")
            self.db.executemany("INSERT OR REPLACE INTO meta VALUES (?, ?)", values.items())

    def done_keys(self) -> set[str]:
        return {k for (k,) in self.db.execute("SELECT key FROM episodes WHERE status = 'done'")}

    def done_metrics(self, keys: set[str]) -> list[dict[str, Any]]:
        """The stored metrics of the finished episodes among ``keys`` (null as NaN)."""
        rows = self.db.execute("SELECT key, metrics FROM episodes WHERE status = 'done'").fetchall()
        nan = float("nan")
        return [
            {k: nan if v is None else v for k, v in json.loads(m or "{}").items()}
            for key, m in rows
            if key in keys
        ]

    def write(
        self, ep: Episode, status: str, wall_s: float, result: dict[str, Any] | None, tb: str | None
    ) -> None:
        result = result or {}
        with self.db:  # one transaction: the row is there whole or not at all
            self.db.execute("BEGIN IMMEDIATE")
            self.db.execute(
                "INSERT OR REPLACE INTO episodes VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                (
                    ep.key, ep.scenario, ep.planner, ep.predictor, ep.seed, _json(ep.config()), status,
                    _json(result["metrics"]) if "metrics" in result else None,
                    _json(result["timings_s"]) if "timings_s" in result else None,
                    result.get("end_reason"), tb, wall_s,
                    datetime.now(UTC).isoformat(timespec="milliseconds"), code_version(),
                ),
            )  # fmt: skip

    def close(self) -> None:
        self.db.close()


def _lock(outdir: Path) -> int:
    """Hold ``OUTDIR/.lock`` (flock, released by the kernel even on SIGKILL) or refuse."""
    fd = os.open(outdir / LOCK_NAME, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        holder = os.read(fd, 32).decode(errors="replace").strip() or "?"
        os.close(fd)
        raise ConfigError(
            f"{outdir}: another batch (pid {holder}) is writing to this folder; wait for it or use another"
        ) from None
    os.ftruncate(fd, 0)
    os.write(fd, str(os.getpid()).encode())
    return fd


# ---------------------------------------------------------------- workers


def _worker_main(conn: Connection, data_dir: str | None) -> None:
    """A worker process: one torch thread, then episodes until told to stop (None)."""
    import torch

    torch.set_num_threads(1)  # N workers on N cores: more threads each only oversubscribe
    try:
        conn.send(("ready", None))
        while (ep := conn.recv()) is not None:
            t0 = time.perf_counter()
            try:
                result: tuple[str, Any] = ("done", (run_one(ep, data_dir), time.perf_counter() - t0))
            except Exception:
                result = ("failed", (traceback.format_exc(), time.perf_counter() - t0))
            conn.send(result)
    except (BrokenPipeError, EOFError, ConnectionResetError):
        # The batch process is gone (killed): nobody to report to, and the next run redoes this episode.
        return


class _Worker:
    """One worker process with a pipe; the deadline starts when an episode is sent to a ready worker,
    so the worker's start-up (imports, ~1-2 s) never counts against the episode."""

    def __init__(self, ctx: Any, data_dir: str | None) -> None:
        self.conn, child = ctx.Pipe()
        self.proc = ctx.Process(target=_worker_main, args=(child, data_dir), daemon=True)
        self.proc.start()
        child.close()
        self.ready = False
        self.episode: Episode | None = None
        self.sent_at = 0.0

    def send(self, ep: Episode) -> None:
        self.episode, self.sent_at = ep, time.perf_counter()
        self.conn.send(ep)

    def kill(self) -> None:
        if self.proc.is_alive():
            self.proc.kill()
        self.proc.join(5)
        self.conn.close()


# ---------------------------------------------------------------- the batch


class _Progress:
    """The bar: done/total, rate, ETA, and running success and collision rates of finished episodes."""

    def __init__(self, total: int, initial: int, enabled: bool) -> None:
        self.bar = tqdm(total=total, initial=initial, unit="ep", disable=not enabled, dynamic_ncols=True)
        self.n = self.success = self.collision = self.failed = 0

    def stored(self, metrics: list[dict[str, Any]]) -> None:
        """Count the episodes a resumed batch finds done, so the rates are over all of them."""
        for m in metrics:
            self._count(m)
        if metrics:
            self._show()

    def _count(self, m: dict[str, Any]) -> None:
        self.n += 1
        self.success += m.get("success", 0.0) == 1.0
        self.collision += m.get("collision", 0.0) == 1.0

    def add(self, status: str, result: dict[str, Any] | None) -> None:
        if status == "done" and result is not None:
            self._count(result["metrics"])
        else:
            self.failed += 1
        self._show()
        self.bar.update(1)

    def _show(self) -> None:
        n = max(self.n, 1)
        self.bar.set_postfix(
            success=f"{self.success / n:.0%}", collision=f"{self.collision / n:.0%}", failed=self.failed
        )


def run_batch(
    study: Study | str | os.PathLike[str],
    outdir: str | os.PathLike[str],
    *,
    workers: int = 1,
    data_dir: str | os.PathLike[str] | None = None,
    progress: bool = True,
    episode_timeout_s: float | None = None,
    backend: str = "local",
    address: str | None = None,
    recordings: str = "none",
    videos: str = "none",
) -> dict[str, Any]:
    """Run every episode of ``study`` not already done in ``outdir/results.sqlite``.

    ``backend = "ray"`` runs the same episodes as Ray tasks, ``workers`` at a time: on the cluster
    at ``address`` (every node needs simcrowd installed), or on a local Ray instance started for
    the batch when ``address`` is None. Results are stored by this process either way.
    ``recordings``: rerun recordings in ``outdir/recordings/KEY.rrd`` of every episode ("all"), of
    those with a collision, a timeout or a solver fallback ("failures"), or none. ``videos``: the same
    choice for top-down videos, ``outdir/videos/KEY.mp4``.

    ``workers`` > 1 runs them in that many spawned worker processes (one torch thread each); 1 runs
    them in this process, unless ``episode_timeout_s`` (wall seconds) is set, which needs a process
    to kill. An episode that raises, a worker that dies and an episode past its timeout are each
    stored as 'failed' with the reason, and the batch goes on; failed episodes are retried by the
    next run. Returns a summary: counts, wall seconds and paths.
    """
    if not isinstance(study, Study):
        study = load_study(study)
    if workers < 1:
        raise ConfigError(f"workers: expected a positive integer, found {workers}")
    if backend not in BACKENDS:
        raise UnknownNameError("backend", backend, BACKENDS)
    if recordings not in RECORD_MODES:
        raise UnknownNameError("recordings mode", recordings, RECORD_MODES)
    if videos not in RECORD_MODES:
        raise UnknownNameError("videos mode", videos, RECORD_MODES)
    if episode_timeout_s is not None and not episode_timeout_s > 0:
        raise ConfigError(
            f"episode_timeout_s: expected a positive number of seconds, found {episode_timeout_s}"
        )
    check_study(study, outdir, data_dir=data_dir)  # before any episode runs, or any file is made
    out = Path(outdir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise ConfigError(f"{out}: cannot make the output folder ({e.strerror})") from None
    episodes = expand(study)
    t0 = time.perf_counter()
    fd = _lock(out)
    store = Store(out / DB_NAME)
    try:
        store.set_meta({"study": study.name, "description": study.description})
        done = store.done_keys()
        todo = [ep for ep in episodes if ep.key not in done]
        if recordings != "none":  # recordings beside the database, named by episode key
            (out / "recordings").mkdir(exist_ok=True)
            rec_dir = (out / "recordings").resolve()
            todo = [
                dataclasses.replace(ep, record_to=str(rec_dir / f"{ep.key[:16]}.rrd"), record_when=recordings)
                for ep in todo
            ]
        if videos != "none":
            (out / "videos").mkdir(exist_ok=True)
            video_dir = (out / "videos").resolve()
            todo = [
                dataclasses.replace(ep, video_to=str(video_dir / f"{ep.key[:16]}.mp4"), video_when=videos)
                for ep in todo
            ]
        bar = _Progress(len(episodes), len(episodes) - len(todo), progress)
        bar.stored(store.done_metrics({ep.key for ep in episodes} & done))  # a resumed batch's rates
        counts = {"done": 0, "failed": 0}

        def record(
            ep: Episode, status: str, wall_s: float, result: dict[str, Any] | None, tb: str | None
        ) -> None:
            store.write(ep, status, wall_s, result, tb)
            counts[status] += 1
            bar.add(status, result)

        try:
            if backend == "ray":
                _run_ray(todo, workers, data_dir, episode_timeout_s, address, record)
            elif workers == 1 and episode_timeout_s is None:
                _run_inline(todo, data_dir, record)
            else:
                _run_pool(todo, workers, data_dir, episode_timeout_s, record)
        finally:
            bar.bar.close()
        return {
            "study": study.name,
            "total": len(episodes),
            "skipped": len(episodes) - len(todo),
            **counts,
            "wall_s": time.perf_counter() - t0,
            "outdir": str(out),
            "database": str(out / DB_NAME),
        }
    finally:
        store.close()
        os.close(fd)  # releases the lock


def _ray_episode(episode: Episode, data_dir: str | None) -> dict[str, Any]:
    """One episode inside a Ray worker: one torch thread, as in the local workers."""
    import torch

    torch.set_num_threads(1)
    return run_one(episode, data_dir)


def _run_ray(
    todo: list[Episode],
    n_workers: int,
    data_dir: str | os.PathLike[str] | None,
    timeout_s: float | None,
    address: str | None,
    record: Any,
) -> None:
    """The episodes as Ray tasks, at most ``n_workers`` in flight (so a task's clock starts about
    when it runs); a task past ``timeout_s`` is cancelled and stored as failed."""
    import ray  # lazily: only this backend needs it

    started = not ray.is_initialized()
    if started:
        try:
            ray.init(address=address, num_cpus=None if address else n_workers, include_dashboard=False,
                     log_to_driver=False, configure_logging=False)  # fmt: skip
        except Exception as e:  # an unreachable address, a broken install: one line, not a traceback
            raise ConfigError(
                f"ray: cannot start or reach the cluster at {address or 'local'} ({e})"
            ) from None
    task = ray.remote(num_cpus=1, max_retries=0)(_ray_episode)
    root = None if data_dir is None else str(Path(data_dir).resolve())
    queue = list(todo)
    pending: dict[Any, tuple[Episode, float]] = {}
    try:
        while queue or pending:
            while queue and len(pending) < n_workers:
                ep = queue.pop(0)
                pending[task.remote(ep, root)] = (ep, time.perf_counter())
            ready, _ = ray.wait(list(pending), num_returns=1, timeout=0.5)
            for ref in ready:
                ep, t0 = pending.pop(ref)
                try:
                    result = ray.get(ref)
                except ray.exceptions.RayTaskError as e:  # the episode raised: its traceback
                    record(ep, "failed", time.perf_counter() - t0, None, str(e))
                except ray.exceptions.RayError as e:  # the worker died, the node went away
                    record(ep, "failed", time.perf_counter() - t0, None, f"ray worker failed: {e}")
                else:
                    record(ep, "done", time.perf_counter() - t0, result, None)
            if timeout_s is not None:
                now = time.perf_counter()
                for ref, (ep, t0) in list(pending.items()):
                    if now - t0 > timeout_s:
                        ray.cancel(ref, force=True)
                        pending.pop(ref)
                        record(ep, "failed", now - t0, None, f"timed out after {timeout_s:g} s")
    finally:
        for ref in pending:
            ray.cancel(ref, force=True)
        if started:
            ray.shutdown()


def _run_inline(todo: list[Episode], data_dir: str | os.PathLike[str] | None, record: Any) -> None:
    import torch

    # One thread, as in the workers and on Ray: torch's sums depend on the thread count, and an
    # episode must give the same numbers wherever it runs.
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        _run_each(todo, data_dir, record)
    finally:
        torch.set_num_threads(threads)


def _run_each(todo: list[Episode], data_dir: str | os.PathLike[str] | None, record: Any) -> None:
    for ep in todo:
        t0 = time.perf_counter()
        try:
            result = run_one(ep, data_dir)
        except Exception:
            record(ep, "failed", time.perf_counter() - t0, None, traceback.format_exc())
        else:
            record(ep, "done", time.perf_counter() - t0, result, None)


def _run_pool(
    todo: list[Episode],
    n_workers: int,
    data_dir: str | os.PathLike[str] | None,
    timeout_s: float | None,
    record: Any,
) -> None:
    """Own worker processes rather than a ProcessPoolExecutor: an executor can neither kill one hung
    worker nor say which episode killed a broken pool (it fails every pending future)."""
    # Workers fork from a server that imported the simulator once (no MuJoCo or torch state of
    # this process leaks in, and a worker starts in milliseconds instead of seconds of imports).
    ctx = multiprocessing.get_context("forkserver")
    ctx.set_forkserver_preload(["simcrowd.runner"])
    dd = None if data_dir is None else str(data_dir)
    pending = deque(todo)
    pool = [_Worker(ctx, dd) for _ in range(min(n_workers, len(todo)))]
    try:
        while pending or any(w.episode is not None for w in pool):
            for w in pool:
                if w.ready and w.episode is None and pending:
                    w.send(pending.popleft())
            timeout = None
            if timeout_s is not None:
                busy = [w.sent_at + timeout_s for w in pool if w.episode is not None]
                timeout = max(min(busy) - time.perf_counter(), 0.0) if busy else None
            wait([w.conn for w in pool] + [w.proc.sentinel for w in pool], timeout)
            dead: set[int] = set()
            for i, w in enumerate(pool):
                replace = False
                if w.conn.poll():
                    try:
                        kind, payload = w.conn.recv()
                    except (EOFError, OSError):
                        kind, payload = "died", None
                    if kind == "ready":
                        w.ready = True
                    elif kind in ("done", "failed") and w.episode is not None:
                        ep, w.episode = w.episode, None
                        if kind == "done":
                            record(ep, "done", payload[1], payload[0], None)
                        else:
                            record(ep, "failed", payload[1], None, payload[0])
                    else:
                        replace = True
                elif not w.proc.is_alive():
                    replace = True
                elif w.episode is not None and timeout_s is not None:
                    if time.perf_counter() - w.sent_at >= timeout_s:
                        why = f"timed out: still running after {timeout_s:g} s; the worker was killed"
                        record(w.episode, "failed", time.perf_counter() - w.sent_at, None, why)
                        w.episode = None
                        replace = True
                if replace:
                    w.kill()
                    if w.episode is not None:
                        code = w.proc.exitcode
                        why = f"the worker process died (exit code {code}) running this episode"
                        record(w.episode, "failed", time.perf_counter() - w.sent_at, None, why)
                    elif not w.ready:  # died starting up: respawning would loop forever
                        raise SimCrowdError(f"a batch worker failed to start (exit code {w.proc.exitcode})")
                    dead.add(i)
            # A dead worker is replaced only while there is work left for it.
            pool = [
                _Worker(ctx, dd) if i in dead else w for i, w in enumerate(pool) if pending or i not in dead
            ]
    finally:
        for w in pool:
            if w.proc.is_alive() and w.episode is None and w.ready:
                try:
                    w.conn.send(None)
                except OSError:
                    pass
        for w in pool:
            w.proc.join(2)
            w.kill()
