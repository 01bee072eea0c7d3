"""The header every docs page a bench script writes starts with: the command that wrote it, the host
and the commit, so a figure can always be traced to what produced it; and the JSON beside the page
(``PAGE.json`` for ``PAGE.md``) holding the same provenance, the page's tables and, where the bench
passes them, its figures in structured form.

    python bench/docs_page.py docs/results/*.md   # the JSON of pages written before it existed
"""

from __future__ import annotations

import datetime
import json
import os
import platform
import re
import shlex
import subprocess
import sys
from pathlib import Path
from typing import Any


def _cpu() -> str:
    """The CPU's model and its widest vector units: hosts of one model name differ in them (a bf16
    matrix product runs at a few hundred GFLOP/s with AVX-512 BF16, below one without)."""
    try:
        info = Path("/proc/cpuinfo").read_text().splitlines()
    except OSError:
        return platform.processor() or platform.machine()
    model = next(
        (ln.split(":", 1)[1].strip() for ln in info if ln.startswith("model name")), platform.machine()
    )
    flags = set(next((ln.split(":", 1)[1].split() for ln in info if ln.startswith("flags")), []))
    for flag, isa in (("avx512_bf16", "AVX-512 BF16"), ("avx512f", "AVX-512"), ("avx2", "AVX2")):
        if flag in flags:
            return f"{model}, {isa}"
    return model


def _commit() -> str:
    def git(*args: str) -> str:
        out = subprocess.run(["git", *args], capture_output=True, text=True, cwd=Path(__file__).parent)
        return out.stdout.strip()

    sha = git("rev-parse", "--short", "HEAD") or "unknown"
    # The results pages are what benches write (a plot before its page): not the code that ran.
    changed = git("status", "--porcelain", "--untracked-files=no", "--", ":/", ":(exclude,top)docs/results")
    return sha + (" (with uncommitted changes)" if changed else "")


def provenance() -> dict[str, str]:
    """This run's command, host, commit and date."""
    return {
        "command": "python "
        + " ".join(shlex.quote(a) for a in [os.path.relpath(sys.argv[0]), *sys.argv[1:]]),
        "host": f"{platform.node() or 'an unnamed host'} ({_cpu()}, {os.cpu_count()} cores)",
        "commit": _commit(),
        "date": datetime.date.today().isoformat(),
    }


def header(title: str, prov: dict[str, str] | None = None) -> str:
    """A markdown title and the provenance lines: command, host, commit, date."""
    p = prov or provenance()
    return (
        f"# {title}\n\n"
        f"Written by `{p['command']}` on {p['host']}, commit {p['commit']}, {p['date']}. "
        "Rerun it to update this page.\n\n"
    )


# The two header forms the results pages use: this module's, and predictor_on_simulated_crowd's.
_WRITTEN_BY = re.compile(
    r"^Written by `(?P<command>[^`]+)` on (?P<host>.+), commit (?P<commit>.+), (?P<date>[\d-]+)\. "
)
_FIELD = re.compile(r"^(Command|Host|Commit): (.+)$")


def page_provenance(text: str) -> dict[str, str] | None:
    """The provenance a page's header states (the lines before its first section), or None when it
    names no command."""
    head = text.split("\n## ", 1)[0].splitlines()
    for line in head:
        if m := _WRITTEN_BY.match(line):
            return {k: m[k] for k in ("command", "host", "commit", "date")}
    fields = {m[1].lower(): m[2] for line in head if (m := _FIELD.match(line))}
    if "command" not in fields:
        return None
    host, _, date = fields.get("host", "").rpartition(", ")
    return {
        "command": fields["command"].strip("`"),
        "host": host or fields.get("host", ""),
        "commit": fields.get("commit", ""),
        "date": date,
    }


def _cells(line: str) -> list[str]:
    return [c.strip() for c in line.strip().strip("|").split("|")]


def markdown_tables(text: str) -> list[dict[str, Any]]:
    """Every table of a markdown text: its section heading, columns and rows (cells as written)."""
    tables: list[dict[str, Any]] = []
    lines = text.splitlines()
    section, i = "", 0
    while i < len(lines):
        line = lines[i]
        if line.startswith("#"):
            section = line.lstrip("#").strip()
        nxt = lines[i + 1] if i + 1 < len(lines) else ""
        if line.startswith("|") and re.fullmatch(r"\|(\s*:?-+:?\s*\|)+", nxt.strip()):
            rows = []
            i += 2
            while i < len(lines) and lines[i].startswith("|"):
                rows.append(_cells(lines[i]))
                i += 1
            tables.append({"section": section, "columns": _cells(line), "rows": rows})
            continue
        i += 1
    return tables


def write_json(page: str | os.PathLike[str], prov: dict[str, str], data: Any = None) -> Path:
    """``PAGE.json`` beside ``page``: its provenance, its tables and ``data`` (when given)."""
    page = Path(page)
    doc: dict[str, Any] = {**prov, "page": page.name, "tables": markdown_tables(page.read_text())}
    if data is not None:
        doc["data"] = data
    out = page.with_suffix(".json")
    out.write_text(json.dumps(_plain(doc), indent=1) + "\n")
    return out


def _plain(obj: Any) -> Any:
    """``obj`` as JSON values: mappings with string keys, tuples as lists, numpy values as numbers,
    anything else (paths, enums) as its text."""
    if isinstance(obj, dict):
        return {str(k): _plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_plain(v) for v in obj]
    if obj is None or isinstance(obj, (str, bool, int, float)):
        return obj
    if hasattr(obj, "tolist"):
        return _plain(obj.tolist())
    return str(obj)


Target = tuple[str, bool, str]  # what is asked, whether it was met, the figure measured


def targets_md(checks: list[Target]) -> str:
    """A page's list of targets, one line each: met or **missed**, what, the figure."""
    return "\n".join(f"- {'met' if ok else '**missed**'}: {what}: {fig}" for what, ok, fig in checks)


def targets_data(checks: list[Target]) -> list[dict[str, Any]]:
    """The same targets for the page's JSON."""
    return [{"target": what, "met": ok, "figure": fig} for what, ok, fig in checks]


def write(path: str | os.PathLike[str], title: str, body: str, data: Any = None) -> Path:
    """Write ``path``: the header, then ``body`` (markdown); and its JSON beside it."""
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    prov = provenance()
    out.write_text(header(title, prov) + body.rstrip() + "\n")
    write_json(out, prov, data)
    return out


def main(argv: list[str]) -> int:
    for name in argv:
        prov = page_provenance(Path(name).read_text())
        if prov is None:
            print(f"{name}: no `Written by` or `Command:` header; skipped", file=sys.stderr)
            continue
        print(write_json(name, prov))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
