"""What the benches that run a study and report its store share: their arguments, the batch (or,
with ``--report-only``, only its stored episodes), the line a page written from stored episodes
opens with, and each scenario's group by a short name."""

from __future__ import annotations

import argparse
import functools
from pathlib import Path
from typing import Any

# The report's groups (``scenario_info``) by the benches' short names.
GROUP_OF_INFO = {
    "blind replay": "replay",
    "hand-over": "handover",
    "Social-PEC window": "window",
    "synthetic": "synthetic",
    "structured": "structured",
}


def add_study_args(ap: argparse.ArgumentParser, *, study: Path, out: str) -> None:
    """``--out``, ``--workers``, ``--study``, ``--report-only`` and ``--page``."""
    ap.add_argument("--out", default=out, help="the batch's folder")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--study", default=str(study), help=f"the study file (default {study.name})")
    ap.add_argument("--report-only", action="store_true", help="read the folder's results, run nothing")
    ap.add_argument("--page", help="write the docs page (markdown, with its JSON beside)")


def study_rows(args: argparse.Namespace) -> list[dict[str, Any]]:
    """The study run into ``args.out`` (resumed where it stopped), unless ``--report-only``; then
    the store's finished episodes."""
    from simcrowd.tooling.report import load_results

    if not args.report_only:
        from simcrowd.tooling.batch import run_batch

        s = run_batch(Path(args.study), Path(args.out), workers=args.workers, progress=True)
        print(
            f"{s['study']}: {s['total']} episodes, {s['done']} run, {s['failed']} failed, {s['wall_s']:.0f} s"
        )
    return load_results(args.out)


def stored_note(args: argparse.Namespace) -> str:
    """The paragraph a page opens with when it was written from stored episodes, else nothing."""
    if not args.report_only:
        return ""
    return (
        "This page was written from the stored episodes (`--report-only`); they ran with the same "
        "command without it.\n\n"
    )


@functools.cache
def group_of(scenario: str) -> str:
    """The scenario's group, from its file (a suite file or a shipped scene alike)."""
    from simcrowd.tooling.report import scenario_info

    info = scenario_info(scenario)
    if info is None:
        raise SystemExit(f"{scenario}: the scenario no longer loads; its group is unknown")
    return GROUP_OF_INFO[info.group]
