"""One exception root for everything simcrowd refuses; messages say where and what was expected."""

from __future__ import annotations

import difflib
from collections.abc import Iterable


class SimCrowdError(Exception):
    """Root of all errors simcrowd raises on bad input."""


class ConfigError(SimCrowdError):
    """A configuration value is missing, malformed or out of range."""


class ScenarioError(SimCrowdError):
    """A scenario is inconsistent (start inside a pedestrian, goal out of bounds, ...)."""


class DataError(SimCrowdError):
    """A data or checkpoint file is missing, malformed or does not match what was expected."""


class StorageError(SimCrowdError):
    """An output cannot be written (a full disk, a file-size limit, a folder gone): names the path."""


class Interrupted(KeyboardInterrupt):
    """A run stopped by a signal: SIGINT (Ctrl-C) or SIGTERM (what schedulers send), handled alike;
    ``signum`` is the signal, the message (when given) says what was kept."""

    def __init__(self, signum: int, message: str = "") -> None:
        super().__init__(message)
        self.signum = signum


class UnknownNameError(SimCrowdError, KeyError):
    """A name that is not registered; the message suggests the closest valid one."""

    def __init__(self, kind: str, name: object, valid: Iterable[str]) -> None:
        valid = sorted(valid)
        close = difflib.get_close_matches(name, valid, n=1) if isinstance(name, str) else []
        hint = f"; did you mean {close[0]!r}?" if close else ""
        super().__init__(f"unknown {kind} {name!r}{hint} (valid: {', '.join(valid)})")

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0])
