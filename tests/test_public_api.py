"""The public surface: what a user needs, each name importing on first use, the CLI without torch."""

import pathlib
import re
import subprocess
import sys

import pytest

import simcrowd

ROOT = pathlib.Path(__file__).resolve().parents[1]
HEAVY = ("torch", "mujoco", "casadi", "osqp", "rerun", "scipy", "matplotlib")


def test_every_public_name_resolves() -> None:
    for name in simcrowd.__all__:
        assert getattr(simcrowd, name) is not None, name
    assert len(set(simcrowd.__all__)) == len(simcrowd.__all__)
    assert set(simcrowd.__all__) == {"__version__", *simcrowd._LAZY}
    assert set(simcrowd.__all__) <= set(dir(simcrowd))


def test_internals_are_not_public() -> None:
    for name in ("Crowd", "Oracle", "World", "SocialPECNet", "rollout", "train", "write_recording"):
        assert name not in simcrowd.__all__
        with pytest.raises(AttributeError, match=name):
            getattr(simcrowd, name)


def test_the_readme_imports_only_public_names() -> None:
    text = (ROOT / "README.md").read_text()
    imported = {
        n.strip() for line in re.findall(r"^from simcrowd import (.+)$", text, re.M) for n in line.split(",")
    }
    assert imported and imported <= set(simcrowd.__all__)


@pytest.mark.parametrize(
    "code",
    [
        "import simcrowd",
        "import simcrowd.tooling.cli, contextlib, io\n"
        "with contextlib.redirect_stdout(io.StringIO()):\n"
        "    try:\n"
        "        simcrowd.tooling.cli.main(['--help'])\n"
        "    except SystemExit:\n"
        "        pass",
        "import simcrowd.tooling.cli, contextlib, io\n"
        "with contextlib.redirect_stdout(io.StringIO()):\n"
        "    simcrowd.tooling.cli.main(['scenarios', 'list'])",
    ],
    ids=["import", "help", "scenarios-list"],
)
def test_the_command_line_starts_without_the_heavy_libraries(code: str) -> None:
    probe = f"{code}\nimport sys\nprint(sorted(m for m in {HEAVY!r} if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True, cwd=ROOT)
    assert out.stdout.strip().splitlines()[-1] == "[]", out.stdout


def test_a_public_name_imports_what_it_needs() -> None:
    probe = "from simcrowd import SocialPEC\nimport sys\nprint('torch' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True, cwd=ROOT)
    assert out.stdout.strip() == "True"
