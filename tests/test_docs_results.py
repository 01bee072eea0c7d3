"""Every table of measured figures in README.md and docs/ names the command that made it, and every
results page a bench wrote has its JSON beside it.

The rule (docs/results/index.md states it for authors):

- A table holds measured figures when it is on a page of ``docs/results/`` other than its index, or,
  on any page, when one of its body rows has two or more cells that are numbers with a fractional
  part (``0.55``, ``0.55/0.99``, ``12.3 %``, ``**0.43**``; code spans do not count). Reference
  tables (keys with one default each, names, definitions) hold none or one per row.
- Such a table names its command when its page's header (the text before the first ``## ``) says
  ``Written by `CMD``` or ``Command: `CMD```, or when its section (the text from the nearest
  heading above it down to it) shows a command: a code span, or an indented or fenced line, that
  starts with ``python ``, ``simcrowd `` or ``.venv/bin/``.
- A table that no command reproduces (a one-off study) says so on the line above it,
  ``<!-- table: no command (REASON) -->``; those are listed in ``UNREPRODUCIBLE`` below, so a new
  one is a deliberate change here too.
"""

from __future__ import annotations

import importlib.util
import json
import pathlib
import re
from dataclasses import dataclass

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
RESULTS = ROOT / "docs" / "results"
PAGES = sorted([ROOT / "README.md", *(ROOT / "docs").rglob("*.md")])

_spec = importlib.util.spec_from_file_location("docs_page", ROOT / "bench" / "docs_page.py")
assert _spec and _spec.loader
docs_page = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(docs_page)

# page -> how many of its tables carry the no-command mark.
UNREPRODUCIBLE = {"docs/results/predictor-evaluation.md": 3}

FIGURE = re.compile(r"^\**[-+−]?\d+\.\d+\**(\s*%)?(\s*/\s*[-+−]?\d+(\.\d+)?)*\**$")
COMMAND = re.compile(r"^(?:\$ )?(?:python3? |simcrowd |\.venv/bin/)")
NO_COMMAND = re.compile(r"^<!-- table: no command \((.+)\) -->$")
DELIM = re.compile(r"\|(\s*:?-+:?\s*\|)+")


@dataclass(frozen=True)
class Table:
    page: str
    line: int  # 1-based, the header row
    rows: list[list[str]]
    section: list[str]  # the lines from the nearest heading above down to the table
    mark: str | None  # the no-command reason, when marked


def tables(text: str, page: str) -> list[Table]:
    lines = text.splitlines()
    found: list[Table] = []
    start, fenced, i = 0, False, 0
    while i < len(lines):
        line = lines[i]
        if line.lstrip().startswith("```"):
            fenced = not fenced
        elif not fenced and line.startswith("#"):
            start = i
        nxt = lines[i + 1].strip() if i + 1 < len(lines) else ""
        if not fenced and line.startswith("|") and DELIM.fullmatch(nxt):
            j = i + 2
            while j < len(lines) and lines[j].startswith("|"):
                j += 1
            rows = [[c.strip() for c in r.strip().strip("|").split("|")] for r in lines[i + 2 : j]]
            above = next((x for x in reversed(lines[:i]) if x.strip()), "")
            mark = m[1] if (m := NO_COMMAND.match(above.strip())) else None
            found.append(Table(page, i + 1, rows, lines[start:i], mark))
            i = j
            continue
        i += 1
    return found


def measured(t: Table) -> bool:
    if t.page.startswith("docs/results/") and not t.page.endswith("index.md"):
        return True
    return any(sum(bool(FIGURE.match(c)) for c in row[1:] if "`" not in c) >= 2 for row in t.rows)


def header_command(text: str) -> str | None:
    prov = docs_page.page_provenance(text)
    return prov["command"] if prov else None


def section_command(section: list[str]) -> str | None:
    fenced, prose, candidates = False, [], []
    for line in section:
        if line.lstrip().startswith("```"):
            fenced = not fenced
        elif fenced or line.startswith("    "):
            candidates.append(line.strip())
        else:
            prose.append(line)
    # A code span may wrap over lines of its paragraph.
    candidates += [" ".join(c.split()) for c in re.findall(r"`([^`]+)`", " ".join(prose))]
    return next((c for c in candidates if COMMAND.match(c)), None)


def violations(text: str, page: str) -> list[str]:
    """Measured tables of ``text`` that name no command and carry no mark, as ``page:line``."""
    named = header_command(text)
    return [
        f"{t.page}:{t.line}"
        for t in tables(text, page)
        if measured(t) and not named and not t.mark and not section_command(t.section)
    ]


def _rel(p: pathlib.Path) -> str:
    return p.relative_to(ROOT).as_posix()


def test_every_measured_table_names_the_command_that_made_it() -> None:
    bad = [v for p in PAGES for v in violations(p.read_text(), _rel(p))]
    assert bad == [], f"tables of measured figures without their command (see {__name__}): {bad}"


def test_the_unreproducible_tables_are_the_listed_ones() -> None:
    marked: dict[str, int] = {}
    for p in PAGES:
        for t in tables(p.read_text(), _rel(p)):
            if t.mark:
                assert "no command reproduces it" in t.mark or "one-off" in t.mark, f"{t.page}:{t.line}"
                marked[t.page] = marked.get(t.page, 0) + 1
    assert marked == UNREPRODUCIBLE


def test_the_rule_tells_results_from_reference_tables() -> None:
    results = "| model | ade | fde |\n|---|---:|---:|\n| cv | 0.52 | 1.14 |\n"
    reference = "| key | type | default |\n|---|---|---|\n| `radius_m` | number in [0.05, 1] | 0.3 |\n"
    assert violations(f"# Page\n\nSome figures:\n\n{results}", "docs/x.md") == ["docs/x.md:5"]
    assert violations(f"# Page\n\n{reference}", "docs/x.md") == []
    # Any table on a results page counts, figures or not; its header, or its section, names it.
    words = "| fault | result |\n|---|---|\n| kill -9 | resumed |\n"
    assert violations(f"# Faults\n\n{words}", "docs/results/f.md") == ["docs/results/f.md:3"]
    head = "Written by `python bench/f.py` on h (c, 2 cores), commit abc, 2026-01-01. Rerun it."
    assert violations(f"# F\n\n{head}\n\n{words}", "docs/results/f.md") == []
    run = "## Run\n\n    simcrowd predict evaluate --json x"
    assert violations(f"# P\n\n{run}\n\n{results}", "docs/x.md") == []
    # A command in another section does not name this table.
    assert violations(f"# P\n\n`python bench/a.py`\n\n## B\n\n{results}", "docs/x.md") == ["docs/x.md:7"]
    marked = f"# P\n\n<!-- table: no command (a one-off study) -->\n\n{results}"
    assert violations(marked, "docs/x.md") == []


def test_the_readme_headline_table_is_a_measured_one() -> None:
    # The rule is not vacuous: the README's results table counts, and names the bench above it.
    (t,) = [t for t in tables((ROOT / "README.md").read_text(), "README.md") if measured(t)]
    assert "bench/crowd_validation.py" in (section_command(t.section) or "")


BENCH_PAGES = [p for p in sorted(RESULTS.glob("*.md")) if header_command(p.read_text())]


def test_the_bench_pages_are_the_results_pages() -> None:
    # Every results page but the index and the hand-written predictor evaluation names its bench.
    assert {p.name for p in BENCH_PAGES} == {
        "counterfactual-reuse.md",
        "crowd-validation.md",
        "fault-battery.md",
        "install-keeps-torch.md",
        "plugin-startup.md",
        "predictor-on-simulated-crowd.md",
        "sanity-orderings.md",
    }


@pytest.mark.parametrize("page", BENCH_PAGES, ids=lambda p: p.name)
def test_a_bench_page_has_its_json_beside_it(page: pathlib.Path) -> None:
    """``PAGE.json`` holds the page's provenance and its tables cell for cell (rerun
    ``python bench/docs_page.py PAGE`` after editing a page by hand)."""
    text = page.read_text()
    doc = json.loads(page.with_suffix(".json").read_text())
    assert doc["command"] == header_command(text) and doc["page"] == page.name
    assert doc["commit"] and doc["date"] and doc["host"]
    assert doc["tables"] == docs_page.markdown_tables(text) and doc["tables"]


def test_docs_page_writes_the_page_and_its_json(tmp_path: pathlib.Path) -> None:
    page = tmp_path / "results" / "x.md"
    body = "## Figures\n\n| arm | ade_m |\n|---|---:|\n| cv | 0.520 |\n"
    docs_page.write(page, "X", body, {"cv": {"ade_m": 0.52}, ("a", 1): [1, 2]})
    text = page.read_text()
    doc = json.loads(page.with_suffix(".json").read_text())
    assert text.startswith("# X\n\nWritten by `python ") and header_command(text) == doc["command"]
    assert doc["tables"] == [{"section": "Figures", "columns": ["arm", "ade_m"], "rows": [["cv", "0.520"]]}]
    assert doc["data"] == {"cv": {"ade_m": 0.52}, "('a', 1)": [1, 2]}
    assert violations(text, "docs/results/x.md") == []
