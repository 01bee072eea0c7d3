"""The MPC's solve time per control step with static obstacles as QP rows, and without them.

Each scene runs twice with the same planner settings and the oracle forecast: as written (walls
and pillars: the QP carries ``obstacle_slots`` half-planes per step, and the reference follows the
roadmap route), and with its obstacles removed (the open-floor QP, the straight line). Solve times
are the planner's own ``solve_time_s`` (data building, the route, every homotopy candidate's
OSQP solve), all steps but the first (which sets the solver up), one thread.

    python bench/mpc_obstacles_speed.py
    python bench/mpc_obstacles_speed.py --scenario my-walled-scene.toml --planner mpc:obstacle_slots=8
"""

from __future__ import annotations

import simcrowd  # noqa: F401  # first: numpy and torch load with its AVX2 kernels (simcrowd/core/kernels.py)

# isort: split
import argparse
import dataclasses
from pathlib import Path
from typing import Any

import numpy as np
import torch

REPO = Path(__file__).resolve().parents[1]
SCENARIOS = (REPO / "tests/data/walled-hallway.toml", REPO / "tests/data/walled-doorway.toml")


def episode(path: str | Path, planner: str, walls: bool, limit_s: float | None = None) -> dict[str, Any]:
    """One episode: solve times (ms, all but the first step) and its outcome."""
    from simcrowd.simulation.crowd.replay import Oracle
    from simcrowd.simulation.episode import run_episode
    from simcrowd.simulation.factories import episode_planner
    from simcrowd.simulation.planners import planner_spec
    from simcrowd.simulation.scenario import read_scenario

    sc = read_scenario(path)
    if not walls:
        sc = dataclasses.replace(sc, obstacles=())
    if limit_s is not None:
        sc = dataclasses.replace(sc, time_limit_s=limit_s)
    name, opts = planner_spec(planner)
    res = run_episode(sc, episode_planner(name, sc, **opts), Oracle(), counterfactual=False)
    m = res.metrics
    return {
        "times": [p.solve_time_s * 1e3 for p in res.log.plans[1:]],
        "fallbacks": int(sum(p.status.is_fallback for p in res.log.plans)),
        "success": float(m["success"]),
        "obstacle_contact": float(m["obstacle_contact"]),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenario", action="append", help="scenario files (default the walled test scenes)")
    ap.add_argument("--planner", default="mpc", help="NAME[:KEY=VALUE,...] (default mpc)")
    ap.add_argument("--repeat", type=int, default=1, help="runs of each episode")
    ap.add_argument("--limit-s", type=float, help="cut each episode to this many seconds")
    args = ap.parse_args()
    torch.set_num_threads(1)
    paths = args.scenario or [str(p) for p in SCENARIOS]
    print(f"{args.planner}, oracle forecasts, 1 thread; {len(paths)} scenes x {args.repeat}\n")
    print(f"{'scene':<28} {'obstacles':<9} {'steps':>6} {'p50 ms':>7} {'p99 ms':>7} {'max':>7} "
          f"{'fallbacks':>9}  success, obstacle contact")  # fmt: skip
    pooled: dict[bool, list[float]] = {True: [], False: []}
    for path in paths:
        for walls in (True, False):
            results = [episode(path, args.planner, walls, args.limit_s) for _ in range(args.repeat)]
            t = np.concatenate([r["times"] for r in results])
            pooled[walls].extend(t.tolist())
            p50, p99 = np.percentile(t, [50, 99])
            print(
                f"{Path(path).stem:<28} {'yes' if walls else 'none':<9} {len(t):>6} {p50:7.2f} {p99:7.2f} "
                f"{t.max():7.1f} {sum(r['fallbacks'] for r in results):>9}  "
                f"{np.mean([r['success'] for r in results]):.2f}, "
                f"{np.mean([r['obstacle_contact'] for r in results]):.2f}"
            )
    print()
    for walls in (True, False):
        p50, p99 = np.percentile(pooled[walls], [50, 99])
        label = "with obstacles" if walls else "without obstacles"
        print(f"all scenes, {label}: median {p50:.2f} ms, p99 {p99:.2f} ms")


if __name__ == "__main__":
    main()
