"""TOML tables read with one-line errors: scenario and study files are both read through these.

:class:`Table` reads one table key by key, naming the file and the key when a value is missing or
malformed, and refuses keys nobody read (with the closest valid name); :func:`read_toml` parses a
file, refusing a missing, undecodable or malformed one in one line.
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path
from typing import Any

from simcrowd.core.errors import ConfigError, UnknownNameError


def read_toml(path: Path, what: str) -> dict[str, Any]:
    """The parsed table of a TOML file; a missing, undecodable or malformed one is one line."""
    if path.is_dir():
        raise ConfigError(f"{path}: is a folder, expected a {what} file (.toml)")
    if not path.is_file():
        raise ConfigError(f"{path}: {what} file not found")
    try:  # utf-8-sig: a byte-order mark some editors write is read past, not a TOML error
        return tomllib.loads(path.read_text(encoding="utf-8-sig"))
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{path}: not valid TOML: {e}") from None
    except UnicodeDecodeError as e:
        raise ConfigError(f"{path}: not UTF-8 text (byte {e.start})") from None


# The largest coordinate a scene may use (m): past it MuJoCo's float positions lose the millimetres
# contacts are measured in, and a typo of a few zeros should fail on load, not in the physics.
MAX_COORD_M = 1e4


def is_finite_number(v: Any) -> bool:
    """A real number (not a bool) that a float holds finitely (a 400-digit TOML integer does not)."""
    if isinstance(v, bool) or not isinstance(v, int | float):
        return False
    try:
        return math.isfinite(float(v))
    except OverflowError:
        return False


class Table:
    """One TOML table being read: every access names file and key on failure; unread keys are
    reported with the closest valid name."""

    def __init__(self, data: dict[str, Any], where: str, prefix: str = "") -> None:
        self.data, self.where, self.prefix = data, where, prefix
        self.read: set[str] = set()

    def qualified(self, key: str) -> str:
        return f"{self.prefix}{key}"

    def fail(self, key: str, expected: str, found: Any) -> ConfigError:
        text = repr(found)
        if len(text) > 80:  # a 400-digit integer is one line too, but not a readable one
            text = text[:60] + f"... ({len(text)} characters)"
        return ConfigError(f"{self.where}: key {self.qualified(key)!r}: expected {expected}, found {text}")

    def get(self, key: str, kind: str, default: Any = ..., *, choices: tuple[str, ...] = ()) -> Any:
        self.read.add(key)
        if key not in self.data:
            if default is ...:
                raise ConfigError(f"{self.where}: missing key {self.qualified(key)!r} ({kind})")
            return default
        v = self.data[key]
        if kind == "string":
            if not isinstance(v, str):
                raise self.fail(key, "a string", v)
            if choices and v not in choices:
                raise ConfigError(
                    f"{self.where}: key {self.qualified(key)!r}: {UnknownNameError(key, v, choices)}"
                )
            return v
        if kind == "integer":
            if isinstance(v, bool) or not isinstance(v, int):
                raise self.fail(key, "an integer", v)
            return v
        if kind == "boolean":
            if not isinstance(v, bool):
                raise self.fail(key, "true or false", v)
            return v
        if kind == "number":
            if not is_finite_number(v):
                raise self.fail(key, "a finite number", v)
            return float(v)
        if kind == "point":
            ok = isinstance(v, list) and len(v) == 2
            if not (ok and all(is_finite_number(x) and abs(x) <= MAX_COORD_M for x in v)):
                raise self.fail(key, f"a point [x, y] in metres, each within +-{MAX_COORD_M:g}", v)
            return (float(v[0]), float(v[1]))
        if kind == "strings":
            if not isinstance(v, list) or not all(isinstance(x, str) for x in v):
                raise self.fail(key, "a list of strings", v)
            return tuple(v)
        if kind == "table":
            if not isinstance(v, dict):
                raise self.fail(key, "a table", v)
            return Table(v, self.where, f"{self.qualified(key)}.")
        if kind == "tables":  # an array of tables, [[key]] in TOML
            if not isinstance(v, list) or not all(isinstance(x, dict) for x in v):
                raise self.fail(key, "an array of tables ([[" + self.qualified(key) + "]])", v)
            return [Table(x, self.where, f"{self.qualified(key)}[{i}].") for i, x in enumerate(v)]
        if kind == "points":
            ok = isinstance(v, list) and all(isinstance(x, list) and len(x) == 2 for x in v)
            if not (ok and all(is_finite_number(c) and abs(c) <= MAX_COORD_M for x in v for c in x)):
                raise self.fail(
                    key, f"a list of points [[x, y], ...] in metres, each within +-{MAX_COORD_M:g}", v
                )
            return tuple((float(x[0]), float(x[1])) for x in v)
        raise AssertionError(kind)

    def between(self, key: str, lo: float, hi: float, default: Any = ...) -> Any:
        """A number in ``[lo, hi]`` (a positive one when ``lo`` is 0: the bound is then open)."""
        v = self.get(key, "number", default)
        if v is not None and not ((v > 0 if lo == 0 else v >= lo) and v <= hi):
            raise self.fail(key, f"a number in {'(' if lo == 0 else '['}{lo:g}, {hi:g}]", v)
        return v

    def positive(self, key: str, default: Any = ...) -> Any:
        v = self.get(key, "number", default)
        if v is not None and v <= 0:
            raise self.fail(key, "a positive number", v)
        return v

    def done(self) -> None:
        """Refuse keys nobody read: almost always a typo."""
        for key in self.data:
            if key not in self.read:
                unknown = UnknownNameError("key", self.qualified(key), map(self.qualified, self.read))
                raise ConfigError(f"{self.where}: {unknown}")
