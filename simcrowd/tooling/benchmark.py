"""``simcrowd benchmark PLANNER...``: your planners on the standard suite, beside the shipped baselines.

The suite is a shipped study (``suite.toml``, or ``suite-quick.toml`` for a minutes-long subset; or
any study file): its scenarios, predictors, seeds and planners, the latter the baselines. The given
planners (registered names, installed plugins or ``package.module:attr``) join them, the whole runs
as one resumable batch into the output folder, and the report pairs each given planner with each
baseline on the same episodes. An episode's key is its configuration, scenario file and code
(:meth:`simcrowd.tooling.batch.EpisodeSpec.key`), so baseline episodes already in the folder's
store are reused: benchmarking a second planner into the same folder runs only that planner's
episodes.
"""

from __future__ import annotations

import hashlib
import json
import os
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

from simcrowd.core.errors import ConfigError, SimCrowdError
from simcrowd.core.tables import read_toml
from simcrowd.simulation.factories import episode_planner
from simcrowd.simulation.planners import planner_plugin
from simcrowd.simulation.scenario import load_scenario
from simcrowd.tooling.batch import DB_NAME, Store, Study, code_version, expand, run_batch, study_from_dict
from simcrowd.tooling.batch.study import _scenario_digest
from simcrowd.tooling.report import BENCHMARK_META, report

# The shipped suites by name (simcrowd/scenarios/studies/).
SUITES = {"full": "suite.toml", "quick": "suite-quick.toml"}


@dataclass(frozen=True)
class Benchmark:
    """A suite with planners to benchmark: the study to run (the suite's baselines, then the given
    planners) and what the report states of it (``meta``)."""

    suite: str
    path: Path
    study: Study
    baselines: tuple[str, ...]
    planners: tuple[str, ...]
    version: str

    def meta(self) -> dict[str, Any]:
        return {
            "suite": self.suite,
            "suite_file": self.path.name,
            "suite_version": self.version,
            "scenarios": len(self.study.scenarios),
            "predictors": list(self.study.predictors),
            "seeds": list(self.study.seeds),
            "baselines": list(self.baselines),
            "simcrowd_version": str(getattr(sys.modules.get("simcrowd"), "__version__", "unknown")),
            "code_version": code_version(),
        }


def suite_path(suite: str) -> Path:
    """The study file of a shipped suite (``quick``, ``full``) or a study file of one's own."""
    if suite in SUITES:
        return Path(str(resources.files("simcrowd.scenarios") / "studies" / SUITES[suite]))
    path = Path(suite)
    if path.suffix == ".toml" and path.is_file():
        return path
    raise ConfigError(f"--suite: expected {', '.join(SUITES)} or a study file (.toml), found {suite!r}")


def suite_version(path: Path, study: Study) -> str:
    """sha256 (12 hex digits) of the suite's study file and every scenario file it runs: two
    reports with the same version ran the very same episodes' configurations."""
    h = hashlib.sha256(path.read_bytes())
    for name in sorted(study.scenarios):
        h.update(name.encode() + b"\0" + _scenario_digest(name).encode())
    return h.hexdigest()[:12]


def benchmark_plan(planners: Sequence[str], suite: str = "quick") -> Benchmark:
    """The benchmark of ``planners`` on ``suite``, validated whole before any episode runs: each
    planner resolved and built once (a plugin through check_planner), then the study checked."""
    if not planners:
        raise ConfigError("benchmark: give one or more planners (names, installed plugins or module:attr)")
    path = suite_path(suite)
    data = read_toml(path, "study")
    raw = data.get("planners")
    if not isinstance(raw, list) or not all(
        isinstance(p, dict) and isinstance(p.get("name"), str) for p in raw
    ):
        raise ConfigError(f"{path}: key 'planners': expected [[planners]] tables with a name")
    baselines = tuple(str(p["name"]) for p in raw)
    scenarios = data.get("scenarios") or []
    first = load_scenario(scenarios[0]) if scenarios else None
    for name in planners:
        if list(planners).count(name) > 1:
            raise ConfigError(f"benchmark: planner {name!r}: given twice")
        if name in baselines:
            raise ConfigError(
                f"benchmark: planner {name!r}: already one of the suite's baselines ({', '.join(baselines)})"
            )
        try:
            planner_plugin(name)
            if first is not None:  # built once: a plugin is refused here, naming the failed check
                episode_planner(name, first)
        except SimCrowdError as e:
            raise ConfigError(f"benchmark: {e}") from None  # it names the planner
    data = {**data, "planners": [*raw, *({"name": n} for n in planners)]}
    label = suite if suite in SUITES else path.stem
    study = study_from_dict(data, name=f"benchmark-{label}", where=str(path), path=path)
    return Benchmark(label, path, study, baselines, tuple(planners), suite_version(path, study))


def run_benchmark(
    planners: Sequence[str],
    outdir: str | os.PathLike[str],
    *,
    suite: str = "quick",
    workers: int = 1,
    data_dir: str | os.PathLike[str] | None = None,
    progress: bool = True,
    episode_timeout_s: float | None = None,
    backend: str = "local",
    address: str | None = None,
) -> dict[str, Any]:
    """Run the benchmark's episodes not yet in ``outdir``'s store, then write its report. Returns the
    batch summary (``total``, ``skipped``: stored already, ``done``, ``failed``), ``episodes``: how
    many each planner has in the suite, the benchmark's ``meta`` and the report's result."""
    plan = benchmark_plan(planners, suite)
    summary = run_batch(
        plan.study, outdir, workers=workers, data_dir=data_dir, progress=progress,
        episode_timeout_s=episode_timeout_s, backend=backend, address=address,
    )  # fmt: skip
    meta = plan.meta()
    store = Store(Path(outdir) / DB_NAME)
    try:  # baselines kept from earlier benchmarks into this folder: one list, the suite's
        store.set_meta({BENCHMARK_META: json.dumps(meta, sort_keys=True)})
    finally:
        store.close()
    counts: dict[str, int] = {}
    for ep in expand(plan.study):
        counts[ep.planner] = counts.get(ep.planner, 0) + 1
    return {**summary, "episodes": counts, "meta": meta, "report": report(outdir)}
