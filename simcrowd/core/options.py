"""Options declared once, beside their dataclass field, and checked by one code path.

A field declares its type and range with one of the helpers below, which return a
``dataclasses.field`` carrying an :class:`Option` in its metadata::

    @dataclass
    class DWA:
        v_samples: int = integer(11, lo=2, hi=200, unit="samples")
        sim_time_s: float = positive(2.0, unit="s")

``check_fields(obj, owner)`` (first line of ``__post_init__``) checks every declared field of an
instance, so the Python API is covered; ``check_value`` checks a value before the object exists
(a study grid), ``parse_value`` reads one from command-line text (``--option KEY=VALUE``). All three
go through :meth:`Option.check`, and every refusal is one line: ``owner: key: expected ..., found ...``.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import numbers
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from simcrowd.core.errors import ConfigError, UnknownNameError

META_KEY = "simcrowd.option"


@dataclass(frozen=True)
class Option:
    """What one option accepts: ``kind`` (bool, int, float or str), a range for numbers (``lo`` /
    ``hi``, open where ``lo_open`` / ``hi_open``; numbers are always finite), the ``choices`` of a
    string; ``what`` names the value in messages ("a risk"), ``unit`` follows the range."""

    kind: type
    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    hi_open: bool = False
    choices: tuple[str, ...] = ()
    what: str = ""
    unit: str = ""

    def expected(self) -> str:
        """The accepted values in words, e.g. ``a risk in [0, 0.5)`` or ``1 to 200 steps (an integer)``."""
        unit = f" {self.unit}" if self.unit else ""
        lo, hi = self.lo, self.hi
        if self.kind is bool:
            return "true or false"
        if self.kind is str:
            return f"one of {', '.join(self.choices)}" if self.choices else (self.what or "a non-empty name")
        if self.kind is int:  # integer ranges are closed
            if lo is not None and hi is not None:
                return f"{lo:g} to {hi:g}{unit} (an integer)"
            if lo is not None:
                return f"{lo:g} or more{unit} (an integer)"
            return "an integer" if hi is None else f"an integer of at most {hi:g}{unit}"
        what = self.what or "a number"
        top = "" if hi is None else f" {'below' if self.hi_open else 'of at most'} {hi:g}{unit}"
        if lo == 0 and not self.what:
            return ("a positive number" if self.lo_open else "a non-negative number") + top
        if lo is not None and hi is not None:
            left, right = "(" if self.lo_open else "[", ")" if self.hi_open else "]"
            return f"{what} in {left}{lo:g}, {hi:g}{right}{unit}"
        if lo is not None:
            return f"{what} {'above' if self.lo_open else 'of at least'} {lo:g}{unit}"
        if hi is not None:
            return f"{what}{top}"
        return "a finite number" if what == "a number" else f"{what} (a finite number)"

    def accepts(self, value: object) -> bool:
        if self.kind is bool:
            return isinstance(value, bool)
        if self.kind is str:
            return isinstance(value, str) and (value in self.choices if self.choices else bool(value.strip()))
        # numbers.Real and Integral: numpy's scalars (np.int64(30) from a grid) are numbers too.
        if isinstance(value, bool | np.bool_) or not isinstance(value, numbers.Real):
            return False
        if self.kind is int and not isinstance(value, numbers.Integral):
            return False
        value = int(value) if isinstance(value, numbers.Integral) else float(value)
        if isinstance(value, float) and not math.isfinite(value):  # an int is finite however long
            return False
        if self.lo is not None and (value <= self.lo if self.lo_open else value < self.lo):
            return False
        return not (self.hi is not None and (value >= self.hi if self.hi_open else value > self.hi))

    def check(self, value: object, *, owner: str, key: str) -> object:
        """``value`` if it is accepted, else a one-line :class:`ConfigError` naming owner, key and value."""
        if self.accepts(value):
            return value
        hint = ""
        if self.choices and isinstance(value, str):
            close = difflib.get_close_matches(value, self.choices, n=1)
            hint = f"; did you mean {close[0]!r}?" if close else ""
        raise ConfigError(f"{owner}: {key}: expected {self.expected()}, found {value!r}{hint}")

    def parse(self, text: str, *, owner: str, key: str) -> object:
        """The value of command-line ``text`` (``--option key=text``), read as this option's type."""
        value: object = text
        if self.kind is bool:
            value = {"true": True, "false": False}.get(text.strip().lower(), text)
        elif self.kind is int:
            try:
                value = int(text)
            except ValueError:
                pass
        elif self.kind is float:
            try:
                value = float(text)
            except ValueError:
                pass
        return self.check(value, owner=owner, key=key)


def _field(default: Any, option: Option) -> Any:
    return dataclasses.field(default=default, metadata={META_KEY: option})


def number(
    default: float,
    *,
    lo: float | None = None,
    hi: float | None = None,
    lo_open: bool = False,
    hi_open: bool = False,
    what: str = "",
    unit: str = "",
) -> Any:
    """A finite float field, optionally within ``[lo, hi]`` (open ends with ``lo_open`` / ``hi_open``)."""
    return _field(default, Option(float, lo, hi, lo_open, hi_open, what=what, unit=unit))


def positive(default: float, *, hi: float | None = None, what: str = "", unit: str = "") -> Any:
    """A finite float above 0 (and at most ``hi``)."""
    return number(default, lo=0.0, lo_open=True, hi=hi, what=what, unit=unit)


def non_negative(default: float, *, hi: float | None = None, what: str = "", unit: str = "") -> Any:
    """A finite float of at least 0 (and at most ``hi``)."""
    return number(default, lo=0.0, hi=hi, what=what, unit=unit)


def integer(default: int, *, lo: int | None = None, hi: int | None = None, unit: str = "") -> Any:
    """An int field (never a float, never a bool) within ``[lo, hi]``."""
    return _field(default, Option(int, lo, hi, unit=unit))


def flag(default: bool) -> Any:
    """A bool field: ``true`` / ``false`` on the command line."""
    return _field(default, Option(bool))


def choice(default: str, choices: tuple[str, ...]) -> Any:
    """A string field, one of ``choices`` (a near miss is answered with the closest one)."""
    return _field(default, Option(str, choices=choices))


def text(default: str, *, what: str = "") -> Any:
    """A free, non-empty string field (a label)."""
    return _field(default, Option(str, what=what))


def declared(cls: type) -> dict[str, Option]:
    """The declared options of dataclass ``cls`` by field name, in field order."""
    return {f.name: f.metadata[META_KEY] for f in dataclasses.fields(cls) if META_KEY in f.metadata}


def check_fields(obj: object, owner: str) -> None:
    """Check every declared field of the dataclass instance ``obj`` (call it first in ``__post_init__``)."""
    for key, option in declared(type(obj)).items():
        option.check(getattr(obj, key), owner=owner, key=key)


def check_options(
    options: Mapping[str, Option], values: Mapping[str, object], *, owner: str, noun: str = "planner"
) -> None:
    """Check every ``key = value`` of ``values`` against ``options``: an unknown key names the closest
    declared one, a refused value names the key, the value and what is expected."""
    for key, value in values.items():
        if not options:
            raise ConfigError(f"{owner}: takes no options, found {key!r}")
        if key not in options:
            raise UnknownNameError(f"option of {noun} {owner!r}", key, options)
        options[key].check(value, owner=owner, key=key)


def check_value(options: Mapping[str, Option], owner: str, key: str, value: object) -> object:
    """Check ``value`` for option ``key`` of ``options`` (an unknown key is a caller's concern)."""
    return options[key].check(value, owner=owner, key=key)


def parse_value(options: Mapping[str, Option], owner: str, key: str, text: str) -> object:
    """Read option ``key`` of ``options`` from command-line ``text``."""
    return options[key].parse(text, owner=owner, key=key)


def plain(value: object) -> object:
    """``value`` with a numpy scalar as the Python number it holds (``np.int64(30)`` -> ``30``), so
    that what was checked is also what a solver and a stored key receive."""
    return value.item() if isinstance(value, np.generic) else value
