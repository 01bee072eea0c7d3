"""The repository's layout: every Python file is seen once by the linters CI runs."""

from __future__ import annotations

import ast
import importlib.metadata
import io
import os
import pathlib
import re
import shutil
import subprocess
import sys
import tomllib

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]


def tracked_python_files() -> set[str]:
    """Python files git tracks (or would: untracked, not ignored), the top-level symbolic links into
    the package left out, and so are tracked files deleted in the working tree (a move not yet
    committed)."""
    out = subprocess.run(
        ["git", "ls-files", "--cached", "--others", "--exclude-standard", "*.py"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=True,
    ).stdout.split()
    return {
        f
        for f in out
        if (ROOT / f).exists() and not (ROOT / f).is_symlink() and not (ROOT / f).parent.is_symlink()
    }


@pytest.mark.skipif(not (ROOT / ".git").exists(), reason="needs the git checkout")
def test_ruff_checks_every_tracked_python_file() -> None:
    ruff = shutil.which("ruff") or str(pathlib.Path(sys.executable).parent / "ruff")
    out = subprocess.run(
        [ruff, "check", "--show-files", "."], cwd=ROOT, capture_output=True, text=True, check=True
    ).stdout.split()
    seen = {str(pathlib.Path(f).resolve().relative_to(ROOT)) for f in out if f.endswith(".py")}
    assert seen == tracked_python_files()


@pytest.mark.skipif(not (ROOT / ".git").exists(), reason="needs the git checkout")
def test_mypy_checks_every_tracked_python_file(monkeypatch: pytest.MonkeyPatch) -> None:
    """The files a plain ``mypy`` (as CI calls it) checks: pyproject's [tool.mypy] expanded by mypy's
    own source finder, the one its command line uses, so ``exclude`` and package rules count too."""
    config_parser = pytest.importorskip("mypy.config_parser")
    from mypy import find_sources, options

    monkeypatch.chdir(ROOT)
    opts = options.Options()
    config_parser.parse_config_file(opts, lambda: None, "pyproject.toml", io.StringIO(), io.StringIO())
    assert opts.files, "[tool.mypy] in pyproject.toml should name the files to check"
    sources = find_sources.create_source_list(opts.files, opts)
    seen = {os.path.relpath(s.path, ROOT) for s in sources if s.path}
    assert seen == tracked_python_files()


def test_every_imported_third_party_package_is_declared() -> None:
    """Each top-level module the package imports (lazily or not) belongs to a distribution that
    pyproject declares, as a dependency or in an extra."""
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    reqs = [
        *project["dependencies"],
        *(r for extra in project["optional-dependencies"].values() for r in extra),
    ]
    declared = {re.split(r"[\s<>=!~\[;]", r, maxsplit=1)[0].lower().replace("_", "-") for r in reqs}
    imported = set()
    for f in (ROOT / "simcrowd").rglob("*.py"):
        for node in ast.walk(ast.parse(f.read_text())):
            if isinstance(node, ast.Import):
                imported |= {a.name.split(".")[0] for a in node.names}
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                imported.add(node.module.split(".")[0])
    dists = importlib.metadata.packages_distributions()
    missing = {
        m: dists.get(m, ["not installed"])
        for m in sorted(imported - set(sys.stdlib_module_names) - {"simcrowd"})
        # An optional dependency not installed here (stable_baselines3) is known by its module's name.
        if not {d.lower().replace("_", "-") for d in dists.get(m, [m])} & declared
    }
    assert not missing, f"imported but not declared in pyproject: {missing}"


def test_top_level_folders_are_links_into_the_package() -> None:
    for name, inside in (
        ("planners", "simulation/planners"),
        ("robots", "simulation/robots"),
        ("scenarios", "scenarios"),
    ):
        link = ROOT / name
        assert link.is_symlink(), f"{name}/ should point into simcrowd/"
        assert link.resolve() == (ROOT / "simcrowd" / inside).resolve()
        assert not (ROOT / "simcrowd" / inside).is_symlink()
