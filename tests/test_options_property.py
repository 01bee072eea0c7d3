"""Random values at every option of every planner, random edits at scenario and study files: every
outcome is a clean validation pass or one line on stderr with exit 2, never a traceback.

Through the CLI, validating without running episodes (``simcrowd batch --check``; ``simcrowd run``
with a scenario that is not there, so a valid option goes no further than the scenario's lookup).
Examples are capped so the file runs in a few seconds.
"""

from __future__ import annotations

import io
import json
import math
import tomllib
from contextlib import redirect_stderr, redirect_stdout
from pathlib import Path
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from simcrowd.core.errors import ConfigError
from simcrowd.simulation.planners import OPTIONS, make_planner
from simcrowd.simulation.robots.diff_drive import DIFF_DRIVE
from simcrowd.tooling.cli import main

REPO = Path(__file__).resolve().parents[1]
SCENARIO = REPO / "simcrowd" / "scenarios" / "synthetic" / "circle-5.toml"
FAST = settings(
    max_examples=40,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)
PER_PLANNER = settings(FAST, max_examples=12)  # x 8 planners x 3 tests
STUDY: dict[str, Any] = {
    "scenarios": ["scenario.toml"],
    "predictors": ["cv"],
    "seeds": [0, 1],
    "time_limit_s": 2.0,
    "planners": [{"name": "go-to-goal", "grid": {"heading_gain": [1.0, 2.0]}}, {"name": "stop-and-wait"}],
}
KEYS = sorted({k for opts in OPTIONS.values() for k in opts} | {"count", "kind", "source", "seed", "start"})

ALPHABET = st.characters(min_codepoint=32, max_codepoint=126, exclude_characters='"\\')
SCALARS = st.one_of(
    st.booleans(),
    st.integers(-(10**20), 10**20),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(ALPHABET, max_size=10),
)
VALUES = st.one_of(
    SCALARS,
    st.lists(SCALARS, max_size=3),
    st.dictionaries(st.sampled_from(KEYS), SCALARS, max_size=2),
)


def cli(*argv: str) -> tuple[int, str]:
    """``simcrowd ARGV`` in this process: exit status and stderr; an uncaught exception fails the test."""
    err = io.StringIO()
    with redirect_stdout(io.StringIO()), redirect_stderr(err):
        try:
            rc = main(list(argv))
        except SystemExit as e:
            rc = int(e.code or 0)
    return rc, err.getvalue()


def clean(rc: int, err: str) -> None:
    """A pass, or exactly one line and exit 2."""
    assert "Traceback" not in err
    assert (rc, err) == (0, "") or (rc == 2 and len(err.strip().splitlines()) == 1), (rc, err)


def toml_value(v: Any) -> str:
    """``v`` as a TOML value (inline tables and arrays; nan and inf as TOML spells them)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return ("-" if v < 0 else "") + "inf" if math.isinf(v) else "nan" if math.isnan(v) else repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    return "{" + ", ".join(f"{json.dumps(k)} = {toml_value(x)}" for k, x in v.items()) + "}"


def toml(d: dict[str, Any]) -> str:
    return "".join(f"{json.dumps(k)} = {toml_value(v)}\n" for k, v in d.items())


def paths(d: Any, prefix: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    """Every key path into nested tables and arrays."""
    items = d.items() if isinstance(d, dict) else enumerate(d) if isinstance(d, list) else ()
    out = []
    for k, v in items:
        out.append((*prefix, k))
        out.extend(paths(v, (*prefix, k)))
    return out


@st.composite
def edited(draw: st.DrawFn, base: dict[str, Any]) -> dict[str, Any]:
    """``base`` with one to three edits: a value replaced, a key removed or a key added."""
    d = json.loads(json.dumps(base))
    for _ in range(draw(st.integers(1, 3))):
        where = draw(st.sampled_from(paths(d)))
        parent: Any = d
        for k in where[:-1]:
            parent = parent[k]
        op = draw(st.sampled_from(("replace", "replace", "delete", "add")))
        if op == "replace":
            parent[where[-1]] = draw(VALUES)
        elif op == "delete":
            del parent[where[-1]]
        elif isinstance(parent, dict):
            parent[draw(st.sampled_from(KEYS))] = draw(VALUES)
        if not paths(d):
            break
    return d


@pytest.mark.parametrize("planner", sorted(OPTIONS))
@PER_PLANNER
@given(data=st.data())
def test_random_values_at_every_option_through_a_study_grid(
    planner: str, data: st.DataObject, tmp_path: Path
) -> None:
    key = data.draw(st.sampled_from(sorted(OPTIONS[planner])), label="key")
    value = data.draw(SCALARS, label="value")
    (tmp_path / "scenario.toml").write_text(SCENARIO.read_text())
    study = {**STUDY, "planners": [{"name": planner, "grid": {key: [value]}}]}
    path = tmp_path / "study.toml"
    path.write_text(toml(study))
    rc, err = cli("batch", str(path), "--out", str(tmp_path / "out"), "--check")
    clean(rc, err)
    if rc:
        assert key in err


@pytest.mark.parametrize("planner", sorted(OPTIONS))
@PER_PLANNER
@given(data=st.data())
def test_random_text_at_every_option_through_run(planner: str, data: st.DataObject, tmp_path: Path) -> None:
    key = data.draw(st.sampled_from(sorted(OPTIONS[planner])), label="key")
    text = data.draw(st.one_of(st.text(ALPHABET, max_size=8), SCALARS.map(str)), label="text")
    missing = str(tmp_path / "no-such-scenario.toml")
    rc, err = cli("run", missing, "--planner", planner, "--option", f"{key}={text}", "--quiet")
    assert rc == 2 and len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert f"{planner}: {key}: expected" in err or "no-such-scenario.toml: scenario file not found" in err


@pytest.mark.parametrize("planner", sorted(OPTIONS))
@PER_PLANNER
@given(data=st.data())
def test_random_values_through_the_python_api(planner: str, data: st.DataObject) -> None:
    options = data.draw(st.dictionaries(st.sampled_from(sorted(OPTIONS[planner])), SCALARS, max_size=3))
    if planner == "mpc-ipopt":  # building its NLP takes a second: the same checks, without the build
        from simcrowd.simulation.planners import validate_planner

        build: Any = validate_planner
    else:
        build = make_planner
    try:
        build(planner, robot=DIFF_DRIVE, control_dt_s=0.1, **options)
    except ConfigError as e:
        assert "\n" not in str(e) and any(k in str(e) for k in options), str(e)


@FAST
@given(scenario=edited(tomllib.loads(SCENARIO.read_text())))
def test_random_edits_of_a_scenario_file(scenario: dict[str, Any], tmp_path: Path) -> None:
    (tmp_path / "scenario.toml").write_text(toml(scenario))
    path = tmp_path / "study.toml"
    path.write_text(toml(STUDY))
    clean(*cli("batch", str(path), "--out", str(tmp_path / "out"), "--check"))


@FAST
@given(study=edited(STUDY))
def test_random_edits_of_a_study_file(study: dict[str, Any], tmp_path: Path) -> None:
    (tmp_path / "scenario.toml").write_text(SCENARIO.read_text())
    path = tmp_path / "study.toml"
    path.write_text(toml(study))
    clean(*cli("batch", str(path), "--out", str(tmp_path / "out"), "--check"))


@FAST
@given(at=st.integers(0, 10**6), text=st.text(max_size=4), cut=st.integers(0, 3))
def test_random_bytes_in_a_scenario_file(at: int, text: str, cut: int, tmp_path: Path) -> None:
    raw = SCENARIO.read_text()
    at %= len(raw)
    (tmp_path / "scenario.toml").write_text(raw[:at] + text + raw[at + cut :])
    path = tmp_path / "study.toml"
    path.write_text(toml(STUDY))
    clean(*cli("batch", str(path), "--out", str(tmp_path / "out"), "--check"))
