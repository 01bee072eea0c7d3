"""A study's wall time with the robot-free counterfactual crowd computed once per (scenario, seed)
and reused by every planner, against once per episode as before (issue 35).

The same study (Social-PEC circle crossings of 10 and 20 people, several planners with CV
forecasts, ``--seeds`` seeds, cut to ``--seconds``) run into fresh folders in this one process,
for each worker count: first with the cache off (``before``: every episode steps its own robot-free
crowd) and then on (``after``), the order alternating over ``--repeats``. Every planner runs one
short episode first, so that loading Social-PEC and building the MPC count in neither run. Reported:
both wall times, the share saved, the counterfactual's share of the ``before`` episodes' time
(what reuse can save at most: one episode per (scenario, seed) still computes it), and whether
every stored metric but the wall-clock solve times is the same in both stores.

    python bench/counterfactual_reuse.py --page docs/results/counterfactual-reuse.md
"""

from __future__ import annotations

import simcrowd  # noqa: F401  # first: numpy and torch load with its AVX2 kernels

# isort: split
import argparse
import json
import sqlite3
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

from docs_page import write

from simcrowd.simulation.counterfactual import CounterfactualCache
from simcrowd.tooling.batch import DB_NAME, executors, load_study, run_batch

PLANNERS = ("go-to-goal", "stop-and-wait", "orca", "social-force", "dwa", "mpc")
SCENARIOS = ("circle-10", "circle-20")
CLOCKED = ("solve_time_p50_ms", "solve_time_p99_ms", "solve_time_max_ms")  # wall-clock metrics


def study_text(scenarios: list[str], planners: list[str], seeds: int, seconds: float) -> str:
    head = f'scenarios = {json.dumps(scenarios)}\npredictors = ["cv"]\nseeds = {{count = {seeds}}}\n'
    return head + f"time_limit_s = {seconds}\n" + "".join(f'\n[[planners]]\nname = "{p}"\n' for p in planners)


def rows(out: Path) -> dict[str, tuple[dict[str, Any], dict[str, float]]]:
    with sqlite3.connect(out / DB_NAME) as db:
        found = db.execute("SELECT key, metrics, timings, wall_s FROM episodes WHERE status = 'done'")
        return {k: (json.loads(m), {**json.loads(t), "wall_s": w}) for k, m, t, w in found.fetchall()}


def run(study_path: Path, out: Path, workers: int, reuse: bool) -> tuple[float, dict[str, Any]]:
    # Forked workers take the parent's setting with them.
    executors.COUNTERFACTUALS = CounterfactualCache() if reuse else None
    t0 = time.perf_counter()
    s = run_batch(load_study(study_path), out, workers=workers, progress=False)
    wall = time.perf_counter() - t0
    if s["failed"]:
        raise SystemExit(f"{out}: {s['failed']} episodes failed")
    return wall, rows(out)


def measure(
    args: argparse.Namespace, planners: list[str], scenarios: list[str], counts: list[int]
) -> tuple[list[str] | None, list[dict[str, Any]]]:
    """The table's rows and the figures, for each worker count; no rows where the metrics differ."""
    table: list[str] = []
    data: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory() as tmp:
        warm = Path(tmp) / "warm.toml"
        warm.write_text(study_text(scenarios[:1], planners, 1, 1.0))
        run(warm, Path(tmp) / "warm", 1, False)
        study_path = Path(tmp) / "study.toml"
        study_path.write_text(study_text(scenarios, planners, args.seeds, args.seconds))
        n = len(scenarios) * len(planners) * args.seeds
        for workers in counts:
            walls: dict[bool, list[float]] = {False: [], True: []}
            stored: dict[bool, dict[str, Any]] = {}
            for r in range(args.repeats):
                for reuse in (False, True) if r % 2 == 0 else (True, False):
                    out = Path(tmp) / f"w{workers}-{'after' if reuse else 'before'}-{r}"
                    wall, stored[reuse] = run(study_path, out, workers, reuse)
                    walls[reuse].append(wall)
            before, after = statistics.median(walls[False]), statistics.median(walls[True])
            cf = {r: sum(t["counterfactual"] for _, t in stored[r].values()) for r in (False, True)}
            share = cf[False] / sum(t["wall_s"] for _, t in stored[False].values())
            same = stored[False].keys() == stored[True].keys() and all(
                {k: v for k, v in stored[False][key][0].items() if k not in CLOCKED}
                == {k: v for k, v in stored[True][key][0].items() if k not in CLOCKED}
                for key in stored[False]
            )
            saved = 1 - after / before
            print(
                f"{workers} worker{'s' if workers > 1 else ' '}: {n} episodes, before {before:6.1f} s, after "
                f"{after:6.1f} s: {100 * saved:.1f} % saved; the counterfactual was {100 * share:.1f} % of "
                f"the episodes' time, {cf[False]:.1f} s -> {cf[True]:.1f} s; metrics "
                f"{'identical' if same else 'DIFFER'}"
            )
            table.append(
                f"| {workers} | {n} | {before:.1f} | {after:.1f} | {100 * saved:.1f} % | {100 * share:.1f} % "
                f"| {cf[False]:.1f} | {cf[True]:.1f} | {'yes' if same else 'NO'} |"
            )
            data.append({
                "workers": workers, "episodes": n, "before_s": walls[False], "after_s": walls[True],
                "saved_share": saved, "counterfactual_share": share, "counterfactual_before_s": cf[False],
                "counterfactual_after_s": cf[True], "metrics_identical": same,
            })  # fmt: skip
            if not same:
                return None, data
    return table, data


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--workers", default="1,2", help="worker counts, comma-separated")
    ap.add_argument("--repeats", type=int, default=1, help="before/after pairs per worker count")
    ap.add_argument("--planners", default=",".join(PLANNERS))
    ap.add_argument("--scenarios", default=",".join(SCENARIOS))
    ap.add_argument("--page", help="write the figures to this results page (markdown)")
    args = ap.parse_args()
    planners, scenarios = args.planners.split(","), args.scenarios.split(",")
    counts = [int(w) for w in args.workers.split(",")]
    kept = executors.COUNTERFACTUALS
    try:
        table, data = measure(args, planners, scenarios, counts)
    finally:
        executors.COUNTERFACTUALS = kept  # this process's own cache, as it was
    if table is None:
        return 1
    if args.page:
        body = (
            f"The study: {', '.join(scenarios)} (Social-PEC crowds that react to the robot), planners "
            f"{', '.join(planners)} with CV forecasts, {args.seeds} seeds, {args.seconds:g} s; "
            f"median of {args.repeats} run(s) each. *before*: every episode steps its own robot-free "
            "crowd; *after*: each (scenario, seed)'s first episode does and the others reuse it. "
            "*counterfactual share*: its part of the *before* episodes' time; *counterfactual (s)*: its "
            "seconds summed over the episodes of the last run of each (each (scenario, seed)'s crowd "
            "is still stepped to its longest episode's end, so *after* is not zero). *same metrics*: every "
            "stored metric but the wall-clock solve times equal in both stores. Wall times on a "
            "shared 2-core machine vary by several per cent between runs.\n\n"
            "| workers | episodes | before (s) | after (s) | saved | counterfactual share "
            "| counterfactual before (s) | counterfactual after (s) | same metrics |\n"
            "|---|---|---|---|---|---|---|---|---|\n" + "\n".join(table) + "\n\n"
            "With Social-PEC forecasts (the full stack) an episode spends most of its time forecasting "
            "and the counterfactual's share, and so the saving, is smaller.\n"
        )
        print(write(args.page, "Reusing the counterfactual crowd", body, data))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
