"""The results store, ``OUTDIR/results.sqlite``: the one owner of its schema.

The batch writes it through :class:`Store` (one row per episode key, written by the parent process
only, one transaction per episode); the report reads it, read-only, through :func:`read_finished`
and :func:`read_meta`. Metrics and timings are stored as strict JSON (NaN and infinities as null).
"""

from __future__ import annotations

import contextlib
import json
import math
import sqlite3
from collections.abc import Iterator
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, NamedTuple

from simcrowd.core.errors import ConfigError, StorageError

DB_NAME = "results.sqlite"


def _json(x: Any) -> str:
    """Strict JSON: NaN and infinities (a metric without data) become null."""

    def clean(v: Any) -> Any:
        if isinstance(v, float) and not math.isfinite(v):
            return None
        if isinstance(v, dict):
            return {k: clean(u) for k, u in v.items()}
        return v

    return json.dumps(clean(x), sort_keys=True, allow_nan=False)


def _read_only(path: Path) -> sqlite3.Connection:
    """``path`` opened read-only: a missing file is an error, never created."""
    return sqlite3.connect(f"{path.resolve().as_uri()}?mode=ro", uri=True)


def check_store(path: Path) -> None:
    """Refuse a ``results.sqlite`` that SQLite cannot read whole (truncated, overwritten): one line
    saying what to do; the file is left as it is, never overwritten."""
    if not path.exists() or path.stat().st_size == 0:
        return
    try:
        db = _read_only(path)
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
        self.path = path
        with self._writing():
            self._open()

    @contextlib.contextmanager
    def _writing(self) -> Iterator[None]:
        """SQLite's write errors (a full disk, a file-size limit, a read-only folder) as one line
        naming the store; the transaction in progress is rolled back, the rows before it kept."""
        try:
            yield
        except sqlite3.OperationalError as e:
            raise StorageError(
                f"{self.path}: cannot write the results store ({e}); the episodes stored before are "
                "kept: make room and run the same command again to resume"
            ) from None

    def _open(self) -> None:
        path = self.path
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
        with self._writing(), self.db:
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
        self,
        key: str,
        config: dict[str, Any],
        status: str,
        wall_s: float,
        result: dict[str, Any] | None,
        tb: str | None,
        *,
        code_version: str,
    ) -> None:
        """One episode's row: ``config`` (its scenario, planner, predictor and seed are columns too),
        ``result`` (metrics, timings_s, end_reason) when it ran, ``tb`` the reason when it failed."""
        result = result or {}
        with self._writing(), self.db:  # one transaction: the row is there whole or not at all
            self.db.execute("BEGIN IMMEDIATE")
            self.db.execute(
                "INSERT OR REPLACE INTO episodes VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                (
                    key, config["scenario"], config["planner"], config["predictor"], config["seed"],
                    _json(config), status,
                    _json(result["metrics"]) if "metrics" in result else None,
                    _json(result["timings_s"]) if "timings_s" in result else None,
                    result.get("end_reason"), tb, wall_s,
                    datetime.now(UTC).isoformat(timespec="milliseconds"), code_version,
                ),
            )  # fmt: skip

    def close(self) -> None:
        self.db.close()


# ---------------------------------------------------------------- reading (the report)


class StoredEpisode(NamedTuple):
    """A finished episode as stored: ``config`` as the batch wrote it, ``metrics`` and ``timings_s``
    (s) as ``{key: value}`` with null (a value without data) as None."""

    key: str
    config: dict[str, Any]
    metrics: dict[str, Any]
    timings_s: dict[str, Any]
    end_reason: str | None
    wall_s: float | None
    finished_at: str
    code_version: str | None


def read_finished(path: Path) -> tuple[dict[str, int], list[StoredEpisode]]:
    """The number of stored episodes by status ('done', 'failed') and the finished ones in key
    order, from ``path`` opened read-only. ConfigError (one line) when it cannot be opened or is no
    results store."""
    try:
        db = _read_only(path)
    except sqlite3.Error as e:
        raise ConfigError(f"{path}: cannot open the database ({e})") from None
    try:
        counts = dict(db.execute("SELECT status, COUNT(*) FROM episodes GROUP BY status").fetchall())
        raw = db.execute(
            "SELECT key, config, metrics, timings, end_reason, wall_s, finished_at, code_version "
            "FROM episodes WHERE status = 'done' ORDER BY key"
        ).fetchall()
    except sqlite3.Error as e:
        raise ConfigError(f"{path}: not a simcrowd results database ({e})") from None
    finally:
        db.close()
    return counts, [
        StoredEpisode(
            key,
            json.loads(config),
            json.loads(metrics or "{}"),
            json.loads(timings or "{}"),
            end_reason,
            wall_s,
            finished_at,
            version,
        )
        for key, config, metrics, timings, end_reason, wall_s, finished_at, version in raw
    ]


def read_meta(path: Path, key: str) -> str | None:
    """The ``meta`` value of ``key`` in the store at ``path`` (read-only), or None where it has none
    (no such file, an older store without the table, an empty value)."""
    if not path.is_file():
        return None
    try:
        db = _read_only(path)
        try:
            found = db.execute("SELECT value FROM meta WHERE key = ?", (key,)).fetchone()
        finally:
            db.close()
    except sqlite3.Error:  # no meta table: an older database
        return None
    return str(found[0]) if found and found[0] else None
