"""The repository's layout: every Python file is seen once by the linters CI runs."""

from __future__ import annotations

import pathlib
import shutil
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]


def tracked_python_files() -> set[str]:
    """Python files git tracks, the top-level symbolic links into the package left out."""
    out = subprocess.run(
        ["git", "ls-files", "--cached", "--others", "--exclude-standard", "*.py"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=True,
    ).stdout.split()
    return {f for f in out if not (ROOT / f).is_symlink() and not (ROOT / f).parent.is_symlink()}


@pytest.mark.skipif(not (ROOT / ".git").exists(), reason="needs the git checkout")
def test_ruff_checks_every_tracked_python_file() -> None:
    ruff = shutil.which("ruff") or str(pathlib.Path(sys.executable).parent / "ruff")
    out = subprocess.run(
        [ruff, "check", "--show-files", "."], cwd=ROOT, capture_output=True, text=True, check=True
    ).stdout.split()
    seen = {str(pathlib.Path(f).resolve().relative_to(ROOT)) for f in out if f.endswith(".py")}
    assert seen == tracked_python_files()


def test_top_level_folders_are_links_into_the_package() -> None:
    for name in ("planners", "robots", "scenarios"):
        link = ROOT / name
        assert link.is_symlink(), f"{name}/ should point into simcrowd/"
        assert link.resolve() == (ROOT / "simcrowd" / name).resolve()
        assert not (ROOT / "simcrowd" / name).is_symlink()
