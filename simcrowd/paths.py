"""Output paths, checked before the work that fills them (the command line's files and videos)."""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

from simcrowd.errors import ConfigError


def check_output_path(
    path: str | os.PathLike[str], what: str, *, suffixes: Sequence[str] = (), probe: bool = True
) -> Path:
    """``path`` as an output file named ``what`` in messages: ending in one of ``suffixes`` (any
    suffix when empty), not a folder, its folder made if missing and, with ``probe``, opened for
    writing now (and removed again where it was not there), so that a path that cannot be written
    fails before the work, not after. ConfigError (one line) otherwise."""
    p = Path(path)
    if p.is_dir():
        raise ConfigError(f"{p}: the {what} must be a file name, found a folder")
    if suffixes and p.suffix.lower() not in suffixes:
        raise ConfigError(f"{p}: a {what} must end in {' or '.join(suffixes)}")
    try:
        p.parent.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise ConfigError(f"{p}: cannot make the folder for the {what} ({e.strerror})") from None
    if probe:
        existed = p.exists()
        try:
            with p.open("ab"):
                pass
        except OSError as e:
            raise ConfigError(f"{p}: cannot write the {what} ({e.strerror})") from None
        if not existed:
            p.unlink()
    return p
