"""MPC solve time per control step, and the IPOPT reference on the same episodes.

N = 20 steps of 0.2 s and 10 pedestrian slots, one core, data building included (the planner's
own ``solve_time_s``). The episodes are replayed ETH/UCY scenes with constant-velocity forecasts
(cheap to predict, so the loop is the planner's), run once per planner; the closed-loop quality of
each is printed beside its solve times, so the speed ratio is read at comparable behaviour.

    python bench/mpc_speed.py --data ../shared/data/eth_ucy
    python bench/mpc_speed.py --planner mpc:candidates=1 --planner mpc --planner mpc:candidates=4
    python bench/mpc_speed.py --baseline OLD_CHECKOUT --planner mpc --repeat 2   # before / after

A planner is ``NAME[:KEY=VALUE,...]``, each value read as the option's declared type
(``mpc:candidates=4``, ``mpc:qp_dualgap=false``, ``mpc:qp_solver=hpipm``); the default runs the
MPC with 1, 2 (its default) and 4 homotopy candidates, with HPIPM instead of OSQP (2 candidates)
and the IPOPT reference (2 candidates), and prints the IPOPT / OSQP ratio of median solve times at
2 candidates.

``--baseline DIR`` times another checkout of the package (say the last commit, ``git archive
HEAD | tar -x -C DIR``) in the same run: every episode runs in its own process, this tree's and
the baseline's alternating (which goes first swaps from one scenario to the next), so a shared
machine's load falls on both alike; a planner ending in ``!new`` runs on this tree only (an option
the baseline lacks). ``--repeat`` runs each episode that many times.
"""

from __future__ import annotations

import simcrowd  # noqa: F401  # first: numpy and torch load with its AVX2 kernels (simcrowd/core/kernels.py)

# isort: split
import argparse
import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import torch
from docs_page import targets_data, targets_md, write

SCENARIOS = (
    "zara1-along-medium",
    "zara2-along-high",
    "univ-across-medium",
    "hotel-along-high",
    "eth-along-high",
)
METRICS = ("success", "collision_count", "path_length_ratio", "slack_frac", "min_distance_m")


def episode(name: str, planner: str, data: str | None) -> dict[str, Any]:
    """One episode: per-step solve times (ms, all but the first step, which builds the solver),
    fallback count, homotopy candidates solved per step and the closed-loop metrics."""
    from simcrowd.simulation.episode import run_episode
    from simcrowd.simulation.factories import episode_planner, episode_predictor
    from simcrowd.simulation.planners import planner_spec
    from simcrowd.simulation.scenario import load_scenario

    torch.set_num_threads(1)
    name_of, opts = planner_spec(planner)
    sc = load_scenario(name)
    planner_obj, predictor = episode_planner(name_of, sc, **opts), episode_predictor("cv", sc)
    res = run_episode(sc, planner_obj, predictor, data_dir=data, counterfactual=False)
    return {
        "times": [p.solve_time_s * 1e3 for p in res.log.plans[1:]],
        "fallbacks": int(sum(p.status.is_fallback for p in res.log.plans)),
        "candidates": [float(p.info.get("candidates", 1.0)) for p in res.log.plans[1:]],
        "metrics": {k: float(res.metrics[k]) for k in METRICS},
    }


def episode_in(tree: str, name: str, planner: str, data: str | None) -> dict[str, Any]:
    """:func:`episode` in a fresh process importing the package from ``tree``."""
    code = (
        "import json, sys; sys.path.insert(0, sys.argv[1]); import simcrowd; "
        "assert simcrowd.__file__.startswith(sys.argv[1]), simcrowd.__file__; "
        "sys.path.insert(0, sys.argv[2]); import mpc_speed; "
        "print(json.dumps(mpc_speed.episode(sys.argv[3], sys.argv[4], sys.argv[5] or None)))"
    )
    bench = str(Path(__file__).resolve().parent)
    out = subprocess.run(
        [sys.executable, "-c", code, tree, bench, name, planner, data or ""],
        cwd=tree, env={**os.environ, "PYTHONPATH": tree}, capture_output=True, text=True, check=False,
    )  # fmt: skip
    if out.returncode:
        raise SystemExit(f"{planner} on {name} in {tree} failed:\n{out.stderr[-3000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", help="ETH/UCY folder (default $SIMCROWD_DATA)")
    ap.add_argument("--scenario", action="append", help=f"scenarios (default {', '.join(SCENARIOS)})")
    ap.add_argument("--planner", action="append", help="planners (default mpc, mpc-ipopt)")
    ap.add_argument("--baseline", help="another checkout of the package to time alongside, interleaved")
    ap.add_argument("--repeat", type=int, default=1, help="runs of each episode")
    ap.add_argument("--page", help="write the figures to this results page (markdown)")
    args = ap.parse_args()
    torch.set_num_threads(1)
    names = args.scenario or list(SCENARIOS)
    planners = args.planner or [
        "mpc:candidates=1",
        "mpc",
        "mpc:candidates=4",
        "mpc:qp_solver=hpipm",
        "mpc-ipopt",
    ]
    here = str(Path(__file__).resolve().parents[1])
    trees = {"new": here, "old": str(Path(args.baseline).resolve())} if args.baseline else {"": ""}
    runs: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for rep in range(args.repeat):
        for i, name in enumerate(names):
            for planner in planners:
                order = list(trees) if (rep + i) % 2 == 0 else list(trees)[::-1]
                for label in order:
                    if planner.endswith("!new") and label == "old":
                        continue
                    plain = planner.removesuffix("!new")
                    if args.baseline:
                        result = episode_in(trees[label], name, plain, args.data)
                    else:
                        result = episode(name, plain, args.data)
                    runs.setdefault((planner, label), []).append(result)
    print(f"N = 20 x 0.2 s, 10 pedestrian slots, 1 thread; episodes: {', '.join(names)} x {args.repeat}\n")
    head = f"{'planner':<44} {'steps':>6} {'p50 ms':>7} {'p90':>7} {'p99':>7} {'max':>7} {'fallbacks':>9}"
    print(head + "  closed loop: success, collisions, min distance m, path ratio, slack steps; solves/step")
    medians, p99s, rows = {}, {}, []
    for (planner, label), results in runs.items():
        t = np.concatenate([r["times"] for r in results])
        p50, p90, p99 = np.percentile(t, [50, 90, 99])
        medians[(planner.removesuffix("!new"), label)] = p50
        p99s[(planner.removesuffix("!new"), label)] = p99
        m = {k: np.nanmean([r["metrics"][k] for r in results]) for k in METRICS}
        worst = min(r["metrics"]["min_distance_m"] for r in results)
        solves = np.mean(np.concatenate([r["candidates"] for r in results]))
        fallbacks = sum(r["fallbacks"] for r in results)
        shown = f"{planner} ({label})" if label else planner
        rows.append(
            {"planner": shown, "steps": len(t), "p50_ms": p50, "p90_ms": p90, "p99_ms": p99,
             "max_ms": float(t.max()), "fallbacks": fallbacks, "solves_per_step": solves,
             **{k: float(v) for k, v in m.items()}, "worst_min_distance_m": worst}
        )  # fmt: skip
        print(
            f"{shown:<44} {len(t):>6} {p50:7.2f} {p90:7.2f} {p99:7.2f} {t.max():7.1f} {fallbacks:>9}  "
            f"{m['success']:.2f}, {m['collision_count']:.1f}, {worst:.2f}, {m['path_length_ratio']:.2f}, "
            f"{m['slack_frac']:.2f}; {solves:.2f}"
        )
    checks: list[tuple[str, bool, str]] = []
    for label in trees:
        tag = f" ({label})" if label else ""
        if ("mpc", label) in medians and ("mpc-ipopt", label) in medians:
            ratio = medians[("mpc-ipopt", label)] / medians[("mpc", label)]
            print(f"\nmedian solve time{tag}: IPOPT / OSQP = {ratio:.1f}x")
            checks.append((f"IPOPT at least 10x slower{tag}", ratio >= 10, f"{ratio:.1f}x"))
        for planner, solver in (("mpc", ""), ("mpc:qp_solver=hpipm", ", HPIPM")):
            if (planner, label) in medians:
                p50, p99 = medians[(planner, label)], p99s[(planner, label)]
                checks.append(
                    (f"2 candidates{solver}, median at most 2.5 ms{tag}", p50 <= 2.5, f"{p50:.2f} ms")
                )
                checks.append((f"2 candidates{solver}, p99 at most 12 ms{tag}", p99 <= 12, f"{p99:.1f} ms"))
    if args.page:
        page(args.page, names, args.repeat, rows, checks)


def page(
    path: str, names: list[str], repeat: int, rows: list[dict[str, Any]], checks: list[tuple[str, bool, str]]
) -> None:
    """The solve-time table and the targets (issue 35's) as a results page."""
    table = "\n".join(
        f"| {r['planner']} | {r['steps']} | {r['p50_ms']:.2f} | {r['p90_ms']:.2f} | {r['p99_ms']:.2f} | "
        f"{r['max_ms']:.1f} | {r['fallbacks']} | {r['success']:.2f} | {r['collision_count']:.1f} | "
        f"{r['worst_min_distance_m']:.2f} | {r['path_length_ratio']:.2f} | {r['slack_frac']:.2f} | "
        f"{r['solves_per_step']:.2f} |"
        for r in rows
    )
    body = (
        f"Solve time per control step (wall clock, data building included, every step but the first, "
        f"which builds the solver), one thread; N = 20 steps of 0.2 s, 10 pedestrian slots; episodes "
        f"{', '.join(names)} x {repeat}, with constant-velocity forecasts. `mpc` is the default "
        "(OSQP, 2 homotopy candidates), `mpc:qp_solver=hpipm` the same with HPIPM solving its QPs; "
        "`mpc-ipopt` the IPOPT reference on the same problem. The "
        "closed-loop columns are means over the episodes (min distance: the smallest), so each speed "
        "is read at its behaviour.\n\n"
        "| planner | steps | p50 (ms) | p90 (ms) | p99 (ms) | max (ms) | fallbacks | success | "
        "collisions | min distance (m) | path ratio | slack steps | solves / step |\n"
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n"
        + table
        + "\n\n## Targets\n\n"
        + targets_md(checks)
    )
    data = {"rows": rows, "targets": targets_data(checks)}
    print(write(path, "MPC solve time", body, data))


if __name__ == "__main__":
    main()
