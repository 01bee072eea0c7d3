"""Every ```python, ```bash and ```sh block of README.md and docs/ runs, as a reader would run it.

Python blocks run in this process, each in a fresh namespace; shell blocks run in bash (``-e -o
pipefail``), a page's blocks one after another, two pages at a time, while the Python blocks run.
Each page runs in a folder of its own laid out as the docs assume a checkout to be: ``.venv`` (this
interpreter's venv), ``scenarios/`` and ``examples/`` linked from the repository, and the ETH/UCY
copy at ``../shared/data/eth_ucy``; ``SIMCROWD_DATA`` is unset, so a block that needs the data says
where it is, as the docs do. Outputs (``runs/``) stay in that folder.

Marks, on the last non-blank line before a block:

- ``<!-- snippet: skip (REASON) -->``: not run. For installs (a venv, pip), the test suite itself,
  and commands of minutes (benches, the full studies, training, ``predict evaluate``, ``crowd
  validate``); each reason says why and, where one does, which test covers it. ``SKIPPED`` below
  lists them, so a new skip is a deliberate change here too.
- ``<!-- snippet: file NAME -->``: the block is the file NAME the page's later blocks use (it is
  written into the page's folder before any of them runs, and run as well).

Every fenced block names its language, so a shell block cannot escape by leaving it out.
"""

from __future__ import annotations

import concurrent.futures
import os
import pathlib
import re
import subprocess
import sys
import types
from collections.abc import Iterator
from dataclasses import dataclass

import pytest
from conftest import real_data_dir

ROOT = pathlib.Path(__file__).resolve().parents[1]
PAGES = sorted([ROOT / "README.md", *(ROOT / "docs").rglob("*.md")])
RUN = {"python", "bash", "sh"}
FENCE = re.compile(r"^(`{3,}|~{3,})(.*)$")
MARK = re.compile(r"^<!-- snippet: (skip \((?P<reason>.+)\)|file (?P<file>[\w.-]+)) -->$")

# page -> the first lines of its skipped blocks, in page order.
SKIPPED = {
    "README.md": [
        "python3 -m venv .venv && .venv/bin/pip install -q -c constra",
        "python3 -m venv .venv && .venv/bin/pip install -q -c constra",
        ".venv/bin/simcrowd scenarios list --tag replay        # the ",
        ".venv/bin/simcrowd batch scenarios/studies/inattention-sweep",
    ],
    "docs/evaluate-your-planner.md": [
        "mkdir my-planner && cd my-planner",
        ".venv/bin/simcrowd benchmark my_planner:Wary --suite quick -",
        ".venv/bin/simcrowd benchmark my_planner:Bolder      # 15 epi",
        ".venv/bin/pip install -e ../simcrowd/examples/plugin",
        "from simcrowd.tooling.gym.policy import policy_planner, sb3_",
        ".venv/bin/simcrowd benchmark my_policy:planner",
    ],
    "docs/getting-started.md": [
        "python3 -m venv .venv",
        ".venv/bin/simcrowd crowd validate --data ../shared/data/eth_",
        "python3 -m venv .venv && .venv/bin/pip install -q -c constra",
    ],
    "docs/gym.md": [
        ".venv/bin/python examples/planner_as_policy.py --scenario ci",
    ],
    "docs/planners.md": [
        ".venv/bin/python bench/mpc_closed_loop.py --data ../shared/d",
    ],
    "docs/predictors.md": [
        ".venv/bin/simcrowd predict calibrate --data ../shared/data/e",
        ".venv/bin/simcrowd predict calibrate --data ../shared/data/e",
        "for f in eth hotel univ zara1 zara2 all; do",
        ".venv/bin/simcrowd predict evaluate --data ../shared/data/et",
    ],
    "docs/studies.md": [
        ".venv/bin/simcrowd batch scenarios/studies/inattention-sweep",
        "ray start --head --port 6379                   # on the head",
    ],
}


@dataclass(frozen=True)
class Block:
    page: str
    line: int  # 1-based, the opening fence
    lang: str
    code: str
    skip: str | None  # the reason, when marked skip
    file: str | None  # the file name, when marked file

    @property
    def where(self) -> str:
        return f"{self.page}:{self.line}"


def blocks(text: str, page: str) -> list[Block]:
    """The fenced blocks of a markdown text (top-level fences; indented blocks are layouts and
    outputs, not commands)."""
    lines = text.splitlines()
    found: list[Block] = []
    i = 0
    while i < len(lines):
        m = FENCE.match(lines[i])
        if not m:
            i += 1
            continue
        fence, lang = m[1], m[2].strip().split(" ")[0]
        j = i + 1
        while j < len(lines) and lines[j].strip() != fence:
            j += 1
        above = next((x.strip() for x in reversed(lines[:i]) if x.strip()), "")
        mark = MARK.match(above)
        code = "\n".join(lines[i + 1 : j]) + "\n"
        found.append(Block(page, i + 1, lang, code, mark and mark["reason"], mark and mark["file"]))
        i = j + 1
    return found


def _rel(p: pathlib.Path) -> str:
    return p.relative_to(ROOT).as_posix()


ALL = [b for p in PAGES for b in blocks(p.read_text(), _rel(p))]
RUNNABLE = [b for b in ALL if b.lang in RUN and not b.skip]


def _unique(bs: list[Block]) -> list[list[Block]]:
    """Blocks grouped by their code: a block the README and a page share runs once."""
    groups: dict[tuple[str, str], list[Block]] = {}
    for b in bs:
        groups.setdefault((b.lang, b.code), []).append(b)
    return list(groups.values())


PYTHON = _unique([b for b in RUNNABLE if b.lang == "python"])
SHELL = [b for b in RUNNABLE if b.lang != "python"]


def test_every_fenced_block_names_its_language() -> None:
    assert [b.where for b in ALL if not b.lang] == []


def test_the_skipped_blocks_are_the_listed_ones_each_with_its_reason() -> None:
    got: dict[str, list[str]] = {}
    for b in ALL:
        if b.skip:
            assert len(b.skip) > 10, f"{b.where}: say why it is skipped"
            got.setdefault(b.page, []).append(b.code.splitlines()[0][:60])
    assert got == SKIPPED


def test_the_collector_finds_code_marks_and_languages() -> None:
    md = (
        "# P\n\n```python\nprint(1)\n```\n\n<!-- snippet: skip (takes an hour) -->\n\n````bash\necho ```\n"
        "````\n\n<!-- snippet: file a.py -->\n```python\nx = 1\n```\n\n```\nls\n```\n\n    indented\n"
    )
    got = [(b.line, b.lang, b.code, b.skip, b.file) for b in blocks(md, "p.md")]
    assert got == [
        (3, "python", "print(1)\n", None, None),
        (9, "bash", "echo ```\n", "takes an hour", None),
        (14, "python", "x = 1\n", None, "a.py"),
        (18, "", "ls\n", None, None),
    ]


def test_the_collector_finds_the_docs_blocks() -> None:
    # Not vacuous: the README's Python example and the getting-started episode are run.
    assert any(b.page == "README.md" and "run_episode(" in b.code for b in RUNNABLE)
    assert any(b.page == "docs/getting-started.md" and "simcrowd report" in b.code for b in RUNNABLE)
    assert any(b.page == "docs/getting-started.md" and "simcrowd run" in b.code for b in SHELL)


@pytest.fixture(scope="session")
def snippet_root(tmp_path_factory: pytest.TempPathFactory) -> pathlib.Path:
    data = real_data_dir()
    venv = pathlib.Path(sys.prefix)
    if data is None or not (venv / "bin" / "simcrowd").exists():
        if os.environ.get("CI"):
            pytest.fail("the docs' snippets need the ETH/UCY data and a venv with simcrowd installed")
        pytest.skip("the docs' snippets need the ETH/UCY data and this interpreter's venv")
    root = tmp_path_factory.mktemp("snippets")
    (root / "shared" / "data").mkdir(parents=True)
    (root / "shared" / "data" / "eth_ucy").symlink_to(data)
    for page in {b.page for b in ALL}:
        folder = page_folder(root, page)
        folder.mkdir()
        (folder / ".venv").symlink_to(venv)
        for name in ("scenarios", "examples"):
            (folder / name).symlink_to(ROOT / name)
        for b in ALL:
            if b.page == page and b.file:
                (folder / b.file).write_text(b.code)
    return root


def page_folder(root: pathlib.Path, page: str) -> pathlib.Path:
    return root / re.sub(r"\W", "-", page)


def _env() -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k != "SIMCROWD_DATA"}
    return {**env, "PYTHONUNBUFFERED": "1"}


Runs = dict[str, "concurrent.futures.Future[list[subprocess.CompletedProcess[str]]]"]


@pytest.fixture(scope="session")
def shell_runs(snippet_root: pathlib.Path) -> Iterator[Runs]:
    """Each page's shell blocks, started at once two pages at a time; by page."""

    def run_page(page: str) -> list[subprocess.CompletedProcess[str]]:
        done = []
        for b in (b for b in SHELL if b.page == page):
            cmd = ["bash", "-e", "-o", "pipefail", "-c", b.code]
            folder = page_folder(snippet_root, page)
            r = subprocess.run(cmd, cwd=folder, env=_env(), capture_output=True, text=True, timeout=600)
            done.append(r)
            if r.returncode:
                break  # the page's later blocks may build on this one
        return done

    pool = concurrent.futures.ThreadPoolExecutor(max_workers=2)
    pages = sorted({b.page for b in SHELL}, key=lambda p: -sum(len(b.code) for b in SHELL if b.page == p))
    runs = {page: pool.submit(run_page, page) for page in pages}
    yield runs
    pool.shutdown(wait=True)


@pytest.mark.parametrize("group", PYTHON, ids=lambda g: "+".join(b.where for b in g))
def test_a_python_block_runs(
    group: list[Block],
    snippet_root: pathlib.Path,
    shell_runs: object,  # started first: the shell blocks run while this one does
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    import torch

    b = group[0]
    monkeypatch.chdir(page_folder(snippet_root, b.page))
    monkeypatch.delenv("SIMCROWD_DATA", raising=False)
    module = types.ModuleType("snippet_" + re.sub(r"\W", "_", b.where))
    monkeypatch.setitem(sys.modules, module.__name__, module)  # dataclasses look their module up
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # as the CLI runs: beside the shell blocks, more threads only contend
    try:
        exec(compile(b.code, b.where, "exec"), module.__dict__)
    finally:
        torch.set_num_threads(threads)
    assert "Traceback" not in capsys.readouterr().err


@pytest.mark.parametrize("block", SHELL, ids=lambda b: b.where)
def test_a_shell_block_runs(block: Block, shell_runs: Runs) -> None:
    results = shell_runs[block.page].result()
    index = [b for b in SHELL if b.page == block.page].index(block)
    assert index < len(results), f"{block.where}: not run, an earlier block of the page failed"
    r = results[index]
    tail = "\n".join((r.stdout + r.stderr).splitlines()[-15:])
    assert r.returncode == 0, f"{block.where}: exit {r.returncode}\n{block.code}\n{tail}"
    assert "Traceback" not in r.stderr, f"{block.where}:\n{tail}"
