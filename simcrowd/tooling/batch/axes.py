"""Study axes: the per-episode settings a study may set or sweep, declared once in :data:`AXES`.

An axis is a scenario key (``pedestrians.robot_awareness``: written into every scenario of the
study as if its file said so) or an option of ``run_episode`` (``forecast_clock``). A study gives
each axis it uses a list of values in its ``[sweep]`` table, one episode per value and the values
of several axes crossed; one value sets the axis for the whole study. The study file
(:mod:`simcrowd.tooling.batch.study`), the episode keys, :func:`~simcrowd.tooling.batch.run_one`
and the report all read this registry, so a new axis is one entry.

A scenario key's value is judged by the scenario's own loader: the scenario file's table is read
again with the value written in (:func:`load_with`), so a study accepts exactly what a scenario
file would (the same types, ranges and sources: an awareness or inattentive share only for crowds
that react) and runs exactly the scenario that file would load.
"""

from __future__ import annotations

import copy
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from simcrowd.core.errors import ConfigError, UnknownNameError
from simcrowd.core.tables import read_toml
from simcrowd.simulation.checks import FORECAST_CLOCKS
from simcrowd.simulation.scenario import Scenario, load_scenario, scenario_from_dict

# A scenario file's table names that differ from the Scenario dataclass's field names.
_FIELDS = {"pedestrians": "crowd"}


@dataclass(frozen=True)
class Axis:
    """One per-episode setting.

    ``key``: how a study file names it, the scenario key's dotted path or the run option's name;
    its last part (:attr:`name`) names it in an episode's configuration and in the report's
    columns. ``scenario``: a scenario key, else an option of ``run_episode`` (one of ``choices``).
    ``unset``: an episode's value where the study leaves the axis alone (the scenario's or the
    run's own); an episode's key holds the axis only where its value differs from it, unless
    ``keyed_unset`` (``time_limit_s`` was always in the key, None for the scenario's own), so the
    keys of studies that do not use an axis stay as they were. ``top_level``: an older form a
    study may still use, the axis's name as a top-level key holding a list ("values") or one
    value ("value"). For the report: ``column`` "set" shows a column where any group sets the axis,
    "varies" where the groups' values differ; ``own_in_csv`` fills the CSV's column with the
    scenario's own value where the study leaves it; ``label`` names the value on a plot's axis,
    ``legend`` in a plot's legend ("{}" for the value).
    """

    key: str
    label: str
    legend: str
    scenario: bool = True
    choices: tuple[str, ...] = ()
    unset: Any = None
    keyed_unset: bool = False
    top_level: str | None = None
    column: str = "set"
    own_in_csv: bool = False

    @property
    def name(self) -> str:
        return self.key.rsplit(".", 1)[-1]

    @property
    def numeric(self) -> bool:
        return not self.choices

    def text(self, value: Any) -> str:
        """A value as a table cell shows it: numbers by %g, "–" for None."""
        if value is None:
            return "–"
        return f"{value:g}" if isinstance(value, int | float) and not isinstance(value, bool) else str(value)


# In the order of the report's columns and the episodes' expansion.
AXES: dict[str, Axis] = {
    a.key: a
    for a in (
        Axis(
            "time_limit_s", "time limit (s)", "limit={} s",
            keyed_unset=True, top_level="value", column="varies",
        ),
        Axis(
            "pedestrians.robot_awareness",
            "crowd's robot awareness (0 ignores the robot, 0.5 reciprocal, 1 gives way)",
            "awareness={}", top_level="values", own_in_csv=True,
        ),
        Axis(
            "pedestrians.inattentive_share",
            "share of pedestrians who notice the robot late or not at all",
            "inattentive={}", own_in_csv=True,
        ),
        Axis(
            "forecast_clock", "forecast clock", "{} clock",
            scenario=False, choices=FORECAST_CLOCKS, unset="control", top_level="value",
        ),
    )
}  # fmt: skip
BY_NAME: dict[str, Axis] = {a.name: a for a in AXES.values()}
if len(BY_NAME) != len(AXES):  # an episode's configuration names axes by their last part
    raise RuntimeError("two study axes share a name")


def axis_named(name: str) -> Axis:
    """The axis of an episode's configuration name (``robot_awareness``)."""
    if name not in BY_NAME:
        raise UnknownNameError("study axis", name, BY_NAME)
    return BY_NAME[name]


# ---------------------------------------------------------------- scenario keys


def read_value(scenario: Scenario, key: str) -> Any:
    """The scenario's value at a scenario key's dotted path (``pedestrians.robot_awareness``)."""
    obj: Any = scenario
    for part in key.split("."):
        obj = getattr(obj, _FIELDS.get(part, part))
    return obj


def _written(data: dict[str, Any], values: Mapping[str, Any]) -> dict[str, Any]:
    """A copy of a scenario file's table with each dotted key of ``values`` set."""
    data = copy.deepcopy(data)
    for key, value in values.items():
        *tables, last = key.split(".")
        table = data
        for t in tables:
            table = table.setdefault(t, {})
            if not isinstance(table, dict):  # the file's own loader refused this already
                raise ConfigError(f"key {t!r}: expected a table, found {table!r}")
        table[last] = value
    return data


def _reread(base: Scenario, data: dict[str, Any], values: Mapping[str, Any], where: str) -> Scenario:
    return scenario_from_dict(_written(data, values), name=base.name, where=where, path=base.path)


def _table(base: Scenario) -> dict[str, Any]:
    if base.path is None:
        raise ConfigError(f"scenario {base.name!r}: no file to write a study's values into")
    return read_toml(Path(base.path), "scenario")


def load_with(scenario: str, values: Mapping[str, Any]) -> Scenario:
    """The scenario ``scenario`` (a shipped name or a file) with each scenario key of ``values``
    (dotted key -> value) set, as its file would load with those keys written in; refused in one
    line, naming the file and the key, as the file would be."""
    base = load_scenario(scenario)
    if not values:
        return base
    return _reread(base, _table(base), values, str(base.path))


def own_value(scenario: Scenario, axis: Axis) -> Any:
    """The scenario's own value of a scenario-key axis, None where its file may not set the key (a
    blind replay's robot awareness: its people follow the recording)."""
    value = read_value(scenario, axis.key)
    try:
        _reread(scenario, _table(scenario), {axis.key: value}, str(scenario.path))
    except ConfigError:
        return None
    return value


# ---------------------------------------------------------------- a study's values


def _refusal(message: str, where: str, key: str) -> str:
    """The scenario loader's reason, less its own prefix (which the study's message replaces)."""
    for prefix in (f"{where}: key {key!r}: ", f"{where}: "):
        if message.startswith(prefix):
            return message[len(prefix) :]
    return message


def check_values(
    where: str, qualified: str, axis: Axis, raw: Any, scenarios: Mapping[str, Scenario]
) -> tuple[Any, ...]:
    """A study's values of ``axis`` (``raw``, as its file wrote them under the key ``qualified``),
    checked against every scenario of the study and returned as the scenario holds them (1 read as
    1.0); refused in one line naming the study file, the key, what was expected and what was found,
    and for a scenario key the scenario that refuses the value."""

    def fail(expected: str, found: Any) -> ConfigError:
        return ConfigError(f"{where}: key {qualified!r}: expected {expected}, found {found!r}")

    if not isinstance(raw, list) or not raw:
        raise fail("a non-empty list of values", raw)
    values: list[Any] = []
    if not axis.scenario:
        for v in raw:
            if not isinstance(v, str):
                raise fail("a string", v)
            if v not in axis.choices:
                raise ConfigError(
                    f"{where}: key {qualified!r}: {UnknownNameError(axis.name, v, axis.choices)}"
                )
        values = list(raw)
    else:
        tables = {name: _table(sc) for name, sc in scenarios.items()}
        for v in raw:
            read = None
            for name, sc in scenarios.items():
                here = f"scenario {name!r}"
                try:
                    got = read_value(_reread(sc, tables[name], {axis.key: v}, here), axis.key)
                except ConfigError as e:
                    why = _refusal(str(e), here, axis.key)
                    raise ConfigError(
                        f"{where}: key {qualified!r}: scenario {name!r} refuses {v!r}: {why}"
                    ) from None
                read = got if read is None else read
            values.append(read)
    if len({repr(v) for v in values}) != len(values):
        raise fail("a list without repeated values", raw)
    return tuple(values)


def flatten(table: Mapping[str, Any], prefix: str = "") -> Iterable[tuple[str, Any]]:
    """(dotted key, value) of a ``[sweep]`` table, whether the file quoted the dotted key
    (``"pedestrians.robot_awareness" = [...]``) or let TOML nest it (``pedestrians.robot_awareness
    = [...]``, ``[sweep.pedestrians]``)."""
    for key, value in table.items():
        if isinstance(value, dict):
            yield from flatten(value, f"{prefix}{key}.")
        else:
            yield f"{prefix}{key}", value
