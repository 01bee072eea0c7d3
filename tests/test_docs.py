"""The documentation refers only to code that exists: every ``simcrowd.x.y`` dotted name in README.md
and docs/*.md imports (module, then attributes), every ``path/to/file.py`` exists, every metric key
and scenario key is documented, and the README stays a front page."""

from __future__ import annotations

import dataclasses
import importlib
import pathlib
import re

import pytest

import simcrowd

ROOT = pathlib.Path(__file__).resolve().parents[1]
PAGES = sorted([ROOT / "README.md", *(ROOT / "docs").rglob("*.md")])

DOTTED = re.compile(r"(?<![\w./-])simcrowd(?:\.[A-Za-z_]\w*)+")
PY_PATH = re.compile(r"(?<![\w./-])((?:\.\./)?[\w.-]+(?:/[\w.-]+)+\.py)\b")
# A bench's provenance line names the files that were uncommitted when it ran: not a reference.
PROVENANCE = re.compile(r"^(Commit|Host|Command|Written by)\b|uncommitted changes")


def _lines(page: pathlib.Path) -> list[str]:
    return [line for line in page.read_text().splitlines() if not PROVENANCE.search(line)]


def _references(pattern: re.Pattern[str]) -> list[tuple[str, str]]:
    found = set()
    for page in PAGES:
        for line in _lines(page):
            for m in pattern.finditer(line):
                found.add((page.relative_to(ROOT).as_posix(), m.group(1) if m.groups() else m.group(0)))
    return sorted(found)


def _has_attribute(obj: object, name: str) -> bool:
    if hasattr(obj, name):
        return True
    # A dataclass or NamedTuple field without a class-level default is still a documented attribute.
    fields = getattr(obj, "__dataclass_fields__", None) or {}
    return name in fields or name in getattr(obj, "__annotations__", {})


def resolves(dotted: str) -> bool:
    """Whether ``dotted`` names a module, or an attribute chain below the longest importable one."""
    parts = dotted.split(".")
    for cut in range(len(parts), 0, -1):
        try:
            obj: object = importlib.import_module(".".join(parts[:cut]))
        except ModuleNotFoundError:
            continue
        for name in parts[cut:]:
            if not _has_attribute(obj, name):
                return False
            obj = getattr(obj, name, None)
        return True
    return False


def test_the_pages_hold_references_to_check() -> None:
    assert _references(DOTTED) and _references(PY_PATH)


def _entry_point_groups() -> set[str]:
    """The plugin registries' entry-point groups: names a plugin's pyproject.toml holds, not modules."""
    from simcrowd.prediction.predictors.registry import REGISTRY as PREDICTORS
    from simcrowd.simulation.planners import REGISTRY as PLANNERS

    return {PLANNERS.group, PREDICTORS.group}


@pytest.mark.parametrize(("page", "name"), _references(DOTTED))
def test_every_dotted_name_in_the_docs_resolves(page: str, name: str) -> None:
    assert resolves(name) or name in _entry_point_groups(), f"{page}: {name} does not import"


@pytest.mark.parametrize(("page", "path"), _references(PY_PATH))
def test_every_python_file_the_docs_name_exists(page: str, path: str) -> None:
    assert (ROOT / path).is_file(), f"{page}: {path} does not exist"


def test_the_resolver_refuses_what_does_not_exist() -> None:
    assert resolves("simcrowd.simulation.metrics.safety.measure_safety")
    assert resolves("simcrowd.core.types.Observation.pose")  # a dataclass field
    assert not resolves("simcrowd.simulation.metrics.safety.measure_nothing")
    assert not resolves("simcrowd.no_such_module")


def test_every_metric_key_is_documented() -> None:
    text = (ROOT / "docs" / "metrics.md").read_text()
    documented = set(re.findall(r"`([a-z0-9_]+)`", text))
    assert [k for k in simcrowd.METRICS if k not in documented] == []


def test_every_scenario_key_is_documented() -> None:
    from simcrowd.simulation.scenario import CrowdSpec, RobotSpec, Scenario, SpawnSpec

    text = (ROOT / "docs" / "scenarios.md").read_text()
    documented = set(re.findall(r"`\[?([a-z_.]+)\]?`", text))
    internal = {"name", "robot", "crowd", "path", "spawn"}  # tables, or not keys of the file
    keys = {f.name for spec in (Scenario, RobotSpec, CrowdSpec, SpawnSpec) for f in dataclasses.fields(spec)}
    assert sorted(keys - internal - documented) == []


def test_the_readme_is_a_front_page() -> None:
    text = (ROOT / "README.md").read_text()
    assert len(text.encode()) <= 15_000
    assert "<!-- test-command -->" in text and "<!-- /test-command -->" in text
    assert not re.search(r"\bissue \d+|\bcommit [0-9a-f]{7}\b|before this change", text, re.I)
    # Every install command uses the constraints file, so the tested torch is the one installed.
    for line in text.splitlines():
        if "bin/pip install" in line:
            assert "-c constraints.txt" in line, line
