"""Output paths, checked before the work that fills them (the command line's files and videos)."""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

from simcrowd.core.errors import ConfigError, StorageError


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


def partial_path(path: str | os.PathLike[str]) -> Path:
    """Where an output is written before it is renamed into place: ``NAME.partial``, or for a
    file whose writer picks the format by suffix ``STEM.partial.SUFFIX``."""
    p = Path(path)
    return p.with_name(f"{p.stem}.partial{p.suffix}")


def write_whole(path: str | os.PathLike[str], data: bytes, what: str) -> Path:
    """``data`` into ``path`` whole or not at all: written to :func:`partial_path` and renamed, so a
    full disk or a file-size limit leaves no truncated file under the name. StorageError (one line
    naming the path) when it cannot be written; the partial file is removed."""
    path = Path(path)
    partial = partial_path(path)
    try:
        with partial.open("wb") as fh:
            fh.write(data)
        os.replace(partial, path)
    except OSError as e:
        partial.unlink(missing_ok=True)
        raise StorageError(
            f"{path}: cannot write the {what} ({e.strerror or e}); no partial file was kept"
        ) from None
    return path
