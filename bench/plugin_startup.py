"""What plugins cost at start-up: looking a plugin up by name, and `simcrowd --help`, with three plugin
packages installed (examples/plugin and two generated ones, by pip into a folder of this run's own).

    .venv/bin/python bench/plugin_startup.py --repeats 7 --page docs/results/plugin-startup.md

Every figure is the median over ``--repeats`` fresh processes, beside its baseline measured in the
same run: the first lookup of a plugin's name (which reads the installed entry points and imports the
plugin's module) against the first lookup of a shipped name, in a process that has imported
``simcrowd.simulation.planners`` already; and ``simcrowd --help`` with the three packages on the import path
against without. Targets: a lookup under 50 ms on top of the shipped name's, ``--help``
under 1.5 s with the plugins installed.
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

import docs_page

ROOT = Path(__file__).resolve().parents[1]
LOOKUP = textwrap.dedent("""\
    import time
    import simcrowd.simulation.planners as p
    import simcrowd.prediction.predictors.registry as r
    t0 = time.perf_counter()
    {lookup}
    print((time.perf_counter() - t0) * 1000)
    """)

TARGET = "simcrowd_example.planner:YieldRight"
LOOKUPS = (  # what is looked up, and the code that looks it up
    ("an installed plugin's name (`yield-right`)", 'p.planner_plugin("yield-right")'),
    ("an installed predictor's name (`damped-cv`)", 'r.predictor_plugin("damped-cv")'),
    (f"`{TARGET}`", f'p.planner_plugin("{TARGET}")'),
)


def make_plugin(root: Path, i: int) -> Path:
    """A package ``simcrowd_bench_plugin_I`` holding one planner, registered by an entry point."""
    src = root / f"plugin{i}"
    (src / f"simcrowd_bench_plugin_{i}").mkdir(parents=True)
    (src / f"simcrowd_bench_plugin_{i}" / "__init__.py").write_text(
        "from simcrowd.simulation.planners.baselines import GoToGoal as Planner\n\n__all__ = ['Planner']\n"
    )
    (src / "pyproject.toml").write_text(
        textwrap.dedent(f"""\
        [project]
        name = "simcrowd-bench-plugin-{i}"
        version = "0.1.0"
        [project.entry-points."simcrowd.planners"]
        bench-{i} = "simcrowd_bench_plugin_{i}:Planner"
        [tool.setuptools]
        packages = ["simcrowd_bench_plugin_{i}"]
        """)
    )
    return src


def install(root: Path) -> Path:
    example = root / "example"
    skip = shutil.ignore_patterns("build", "*.egg-info")
    shutil.copytree(ROOT / "examples" / "plugin", example, ignore=skip)
    site = root / "site"
    sources = [str(example), *(str(make_plugin(root, i)) for i in (1, 2))]
    cmd = [sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--no-build-isolation", "--no-index"]
    subprocess.run([*cmd, "--target", str(site), *sources], check=True, capture_output=True)
    return site


def env(site: Path | None) -> dict[str, str]:
    out = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    if site is not None:
        out["PYTHONPATH"] = str(site)
    return out


def lookup_ms(lookup: str, site: Path, repeats: int) -> float:
    """Median milliseconds of ``lookup`` as the first lookup in a fresh process."""
    cmd = [sys.executable, "-c", LOOKUP.format(lookup=lookup)]
    runs = []
    for _ in range(repeats):
        out = subprocess.run(cmd, env=env(site), capture_output=True, text=True, check=True).stdout
        runs.append(float(out))
    return statistics.median(runs)


def help_s(site: Path | None, repeats: int) -> float:
    cmd = [str(Path(sys.executable).parent / "simcrowd"), "--help"]
    runs = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        subprocess.run(cmd, env=env(site), capture_output=True, check=True)
        runs.append(time.perf_counter() - t0)
    return statistics.median(runs)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeats", type=int, default=7)
    p.add_argument("--page", help="write the table as a docs page (markdown)")
    args = p.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        site = install(Path(tmp))
        n = args.repeats
        shipped = lookup_ms('p.planner_plugin("go-to-goal")', site, n)
        rows = [("a shipped planner's name (`go-to-goal`): the baseline", shipped)]
        for what, lookup in LOOKUPS:
            rows.append((what, lookup_ms(lookup, site, n)))
        bare, with_plugins = help_s(None, n), help_s(site, n)
    text = tables(n, rows, bare, with_plugins)
    print(text)
    if args.page:
        data = {
            "repeats": n,
            "first_lookup_ms": dict(rows),
            "help_s": {"without plugins": bare, "with three plugin packages": with_plugins},
        }
        print(f"page: {docs_page.write(args.page, 'Plugin start-up', text, data)}")


def tables(n: int, rows: list[tuple[str, float]], bare: float, with_plugins: float) -> str:
    """The page's two tables: first lookups (``rows``, the shipped name's first) and ``--help``."""
    shipped = rows[0][1]
    lines = [
        f"Medians over {n} fresh processes; three plugin packages installed (examples/plugin and two "
        "generated ones). The first lookup of a plugin reads the installed entry points and imports "
        "its module; a shipped name reads neither. The host's load average was "
        f"{os.getloadavg()[0]:.1f} on {os.cpu_count()} cores (a shared machine: absolute times vary).",
        "",
        "| first lookup of | ms | on top of the shipped name's (target < 50 ms) |",
        "|---|---:|---:|",
    ]
    lines += [f"| {what} | {ms:.1f} | {ms - shipped:+.1f} |" for what, ms in rows]
    lines += [
        "",
        "| `simcrowd --help` | s |",
        "|---|---:|",
        f"| without plugins | {bare:.3f} |",
        f"| with the three plugin packages on the import path (target < 1.5 s) | {with_plugins:.3f} |",
    ]
    return "\n".join(lines)


if __name__ == "__main__":
    main()
