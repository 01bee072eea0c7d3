"""The issue-33 closed-loop target: the MPC with Social-PEC forecasts in structured scenes.

Runs ``mpc`` with ``social-pec`` forecasts on the shipped medium-density structured scenes (hallway
passing and overtaking, doorway, blind corner, intersection, bottleneck, plaza with pillars) and on
layouts the project does not ship, built here from those scenes with other sizes: hallways of other
widths, doorways of other widths, blind corners at other angles between the legs, other bottleneck
and intersection widths, another pillar layout. An episode counts as a success when the robot
reaches the goal in time with no obstacle contact and no contact it caused
(``success_no_robot_caused`` and ``obstacle_contact`` = 0). Per scene and pooled: distinct episodes
(``simcrowd.core.stats.distinct_episodes``: seeds that played out the same episode count once),
that success rate with its Wilson 95 % interval, obstacle contacts, robot-caused contacts,
timeouts, and the MPC's solve time per control step. Target: at least 90 % over the shipped medium
scenes. Episodes run without the robot-free counterfactual crowd, on ``--workers`` processes.

    python bench/structured_closed_loop.py --page docs/results/structured-closed-loop.md
    python bench/structured_closed_loop.py --quick                # one seed each, a smoke run
    python bench/structured_closed_loop.py --only doorway --time-limit-s 3 --seeds 0
"""

from __future__ import annotations

import simcrowd  # noqa: F401  # first: numpy and torch load with its AVX2 kernels (simcrowd/core/kernels.py)

# isort: split
import argparse
import concurrent.futures
import copy
import functools
import math
import os
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch

from simcrowd.core.errors import SimCrowdError
from simcrowd.core.stats import distinct_episodes, wilson_interval
from simcrowd.core.tables import read_toml
from simcrowd.simulation.episode import run_episode
from simcrowd.simulation.factories import episode_planner, episode_predictor
from simcrowd.simulation.planners import option_texts, parse_options
from simcrowd.simulation.scenario import Scenario, scenario_from_dict, shipped_scenarios

KINDS = ("hallway-pass", "hallway-overtake", "doorway", "blind-corner", "intersection", "bottleneck",
         "plaza-pillars")  # fmt: skip
WALL_M = 0.2  # the shipped scenes' wall thickness
TARGET = 0.9


def shipped(kind: str) -> dict[str, Any]:
    """The shipped medium scene of ``kind`` as its parsed table."""
    return read_toml(shipped_scenarios()[f"{kind}-medium"], "scenario")


def walls(*polylines: list[list[float]]) -> list[dict[str, Any]]:
    return [{"kind": "wall", "points": p, "thickness_m": WALL_M} for p in polylines]


def hallway(width_m: float) -> dict[str, Any]:
    """hallway-pass-medium, ``width_m`` between the walls' faces."""
    d = shipped("hallway-pass")
    y = width_m / 2 + WALL_M / 2
    d["bounds"] = {"min": [-10.5, -y - 0.2], "max": [10.5, y + 0.2]}
    d["obstacles"] = walls([[-10.0, y], [10.0, y]], [[-10.0, -y], [10.0, -y]])
    d["pedestrians"]["spawn"]["routes"][0]["spread_m"] = min(1.6, width_m - 0.8)
    return d


def doorway(width_m: float) -> dict[str, Any]:
    """doorway-medium with a door ``width_m`` wide (the wall's ends are rounded by half its thickness)."""
    d = shipped("doorway")
    y = width_m / 2 + WALL_M / 2
    d["obstacles"] = d["obstacles"][:2] + walls([[0.0, 3.8], [0.0, y]], [[0.0, -3.8], [0.0, -y]])
    return d


def blind_corner(angle_deg: float, width_m: float = 2.4, leg_m: float = 10.0) -> dict[str, Any]:
    """blind-corner-medium with ``angle_deg`` between the legs (90: the shipped L): the robot comes
    along +x to the corner at the origin and turns left into the second leg; the people come the
    other way. Each wall is the two legs' offset lines, meeting where they cross."""
    d = shipped("blind-corner")
    turn = math.radians(180.0 - angle_deg)
    e1, e2 = np.array([1.0, 0.0]), np.array([math.cos(turn), math.sin(turn)])
    h = width_m / 2 + WALL_M / 2

    def side(s: float) -> list[list[float]]:
        # The corner: on both offset lines, n1 . c = s h and n2 . c = s h (n the legs' left normals).
        n1, n2 = np.array([-e1[1], e1[0]]), np.array([-e2[1], e2[0]])
        c = np.linalg.solve(np.vstack([n1, n2]), [s * h, s * h])
        return [list(-leg_m * e1 + s * h * n1), list(c), list(leg_m * e2 + s * h * n2)]

    d["obstacles"] = walls(side(1.0), side(-1.0))
    pts = np.array([p for w in d["obstacles"] for p in w["points"]])
    d["bounds"] = {"min": list(pts.min(axis=0) - 0.3), "max": list(pts.max(axis=0) + 0.3)}
    d["robot"] = {**d["robot"], "start": list(-8.0 * e1), "goal": list(8.0 * e2)}
    route = d["pedestrians"]["spawn"]["routes"][0]
    route["from"], route["to"] = list(9.5 * e2), list(-9.5 * e1)
    return d


def bottleneck(width_m: float) -> dict[str, Any]:
    """bottleneck-medium with a passage ``width_m`` wide (the boxes reach from it to the walls)."""
    d = shipped("bottleneck")
    half, outer = width_m / 2, 3.8
    size = [2.0, outer - half]
    d["obstacles"] = d["obstacles"][:2] + [
        {"kind": "box", "center": [0.0, s * (half + outer) / 2], "size": size} for s in (1.0, -1.0)
    ]
    return d


def intersection(width_m: float) -> dict[str, Any]:
    """intersection-medium with both hallways ``width_m`` wide."""
    d = shipped("intersection")
    c = width_m / 2 + WALL_M / 2
    d["obstacles"] = walls(*([[sx * 10.0, sy * c], [sx * c, sy * c], [sx * c, sy * 10.0]]
                             for sx in (1.0, -1.0) for sy in (1.0, -1.0)))  # fmt: skip
    for r in d["pedestrians"]["spawn"]["routes"]:
        r["spread_m"] = min(r["spread_m"], width_m - 0.8)
    return d


def pillars_staggered() -> dict[str, Any]:
    """plaza-pillars-medium with its pillars staggered on three rows and larger, one a square box."""
    d = shipped("plaza-pillars")
    circles = [(x, y) for y, xs in ((-2.0, (-4.0, 0.0, 4.0)), (0.0, (-2.0, 2.0)), (2.0, (-4.0, 0.0, 4.0)))
               for x in xs]  # fmt: skip
    d["obstacles"] = [{"kind": "circle", "center": [x, y], "radius_m": 0.5} for x, y in circles] + [
        {"kind": "box", "center": [0.0, 4.0], "size": [1.0, 1.0], "yaw_deg": 45.0}
    ]
    # Walkers rounding the box near the top edge step past the plaza's 6 m at some seeds.
    d["bounds"] = {"min": [-9.0, -6.5], "max": [9.0, 6.5]}
    return d


VARIANTS: dict[str, Callable[[], dict[str, Any]]] = {
    "hallway-pass-2.0m": lambda: hallway(2.0),
    "hallway-pass-3.0m": lambda: hallway(3.0),
    "doorway-0.9m": lambda: doorway(0.9),
    "doorway-1.4m": lambda: doorway(1.4),
    "blind-corner-60deg": lambda: blind_corner(60.0),
    "blind-corner-120deg": lambda: blind_corner(120.0),
    "bottleneck-1.0m": lambda: bottleneck(1.0),
    "bottleneck-2.0m": lambda: bottleneck(2.0),
    "intersection-2.4m": lambda: intersection(2.4),
    "plaza-pillars-staggered": pillars_staggered,
}


def scenes(set_: str, only: str | None, limit_s: float | None) -> list[Scenario]:
    """The shipped medium scenes or the generated variants, those whose name contains ``only``."""
    out = []
    tables: dict[str, Callable[[], dict[str, Any]]] = VARIANTS
    if set_ == "shipped":
        tables = {f"{k}-medium": functools.partial(shipped, k) for k in KINDS}
    for name, make in tables.items():
        if only and only not in name:
            continue
        d = copy.deepcopy(make())
        if limit_s is not None:
            d["time_limit_s"] = limit_s
        d["tags"] = ["structured", set_]
        out.append(scenario_from_dict(d, name=name, where=f"bench variant {name}"))
    return out


def episode(task: tuple[str, Scenario, int, str | None, dict[str, object]]) -> dict[str, Any]:
    """One episode's outcome and the planner's solve times (ms, every step but the first)."""
    torch.set_num_threads(1)
    set_, sc, seed, data, options = task
    res = run_episode(sc, episode_planner("mpc", sc, **options), episode_predictor("social-pec", sc),
                      seed=seed, data_dir=data, counterfactual=False)  # fmt: skip
    m = res.metrics
    ok = m["success_no_robot_caused"] == 1.0 and m["obstacle_contact"] == 0.0
    return {
        "set": set_,
        "scenario": sc.name,
        "seed": seed,
        "metrics": {
            k: float(m[k])
            for k in (
                "success_no_robot_caused",
                "obstacle_contact",
                "collision_robot_caused",
                "collision",
                "timeout",
                "min_obstacle_clearance_m",
            )
        },
        "success": float(ok),
        "solve_ms": [p.solve_time_s * 1e3 for p in res.log.plans[1:]],
    }


def row(label: str, eps: list[dict[str, Any]]) -> tuple[str, dict[str, Any]]:
    n = len(eps)
    k = sum(e["success"] for e in eps)
    lo, hi = wilson_interval(k, n)
    times = np.concatenate([e["solve_ms"] for e in eps]) if n else np.zeros(0)
    p50, p99 = np.percentile(times, [50, 99]) if len(times) else (math.nan, math.nan)

    def count(key: str) -> int:
        return int(sum(e["metrics"][key] > 0 for e in eps))

    stats = {"episodes": n, "success": k / n if n else math.nan, "ci95": [lo, hi],
             "obstacle_contact": count("obstacle_contact"), "robot_caused": count("collision_robot_caused"),
             "timeout": count("timeout"), "solve_p50_ms": float(p50), "solve_p99_ms": float(p99)}  # fmt: skip
    text = (
        f"| {label} | {n} | {k:g} | {stats['success']:.2f} [{lo:.2f}, {hi:.2f}] | "
        f"{stats['obstacle_contact']} | {stats['robot_caused']} | {stats['timeout']} "
        f"| {p50:.1f} / {p99:.1f} |"
    )
    return text, stats


HEAD = (
    "| scene | episodes | successes | success [95 % CI] | obstacle contact | robot-caused contact "
    "| timeout | solve p50 / p99 ms |\n|---|---:|---:|---:|---:|---:|---:|---:|"
)


def table(eps: list[dict[str, Any]], pooled: str) -> tuple[str, dict[str, Any]]:
    lines, data = [HEAD], {}
    for name in dict.fromkeys(e["scenario"] for e in eps):
        text, data[name] = row(name, [e for e in eps if e["scenario"] == name])
        lines.append(text)
    text, data[pooled] = row(f"**{pooled}**", eps)
    lines.append(text)
    return "\n".join(lines), data


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", help="ETH/UCY folder (default $SIMCROWD_DATA)")
    ap.add_argument(
        "--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4], help="seeds of the shipped scenes"
    )
    ap.add_argument(
        "--variant-seeds", type=int, nargs="+", default=list(range(6)), help="seeds of the variants"
    )
    ap.add_argument("--quick", action="store_true", help="seed 0 only, everywhere")
    ap.add_argument("--only", help="only the scenes whose name contains this")
    ap.add_argument("--time-limit-s", type=float, help="cut every episode to this (a smoke run)")
    ap.add_argument("--workers", type=int, default=min(2, os.cpu_count() or 1))
    ap.add_argument("--option", action="append", default=[], metavar="KEY=VALUE",
                    help="an MPC option, e.g. qp_solver=hpipm (repeatable)")  # fmt: skip
    ap.add_argument("--page", type=Path, help="write the results page here (and its JSON beside it)")
    args = ap.parse_args()
    try:
        options = parse_options("mpc", option_texts(args.option))
    except SimCrowdError as e:  # one line, as simcrowd run --option refuses it
        raise SystemExit(str(e)) from None
    seeds = {
        "shipped": [0] if args.quick else args.seeds,
        "unshipped": [0] if args.quick else args.variant_seeds,
    }
    tasks = [(s, sc, seed, args.data, options) for s in ("shipped", "unshipped")
             for sc in scenes(s, args.only, args.time_limit_s) for seed in seeds[s]]  # fmt: skip
    t0 = time.perf_counter()
    if args.workers > 1:
        with concurrent.futures.ProcessPoolExecutor(args.workers) as pool:
            results = list(pool.map(episode, tasks, chunksize=1))
    else:
        results = [episode(t) for t in tasks]
    wall_s = time.perf_counter() - t0
    # Seeds that played out the same episode (same scene, same outcome metrics) count once.
    rows = [{"scenario": r["scenario"], "seed": r["seed"], "metrics": r["metrics"], "planner": "mpc",
             "r": r} for r in results]  # fmt: skip
    kept, dropped = distinct_episodes(rows)
    eps = [r["r"] for r in kept]
    body, data = [], {}
    sets = (
        ("shipped", "Shipped medium-density scenes", "all shipped medium"),
        ("unshipped", "Layouts the project does not ship", "all unshipped"),
    )
    for set_, title, pooled in sets:
        part = [e for e in eps if e["set"] == set_]
        if not part:
            continue
        text, data[set_] = table(part, pooled)
        body.append(f"## {title}\n\nseeds {seeds[set_]}\n\n{text}\n")
    summary = (
        f"{len(results)} episodes ({dropped} repeats of another seed's episode dropped), "
        f"{wall_s:.0f} s on {args.workers} workers"
    )
    shipped_stats = data.get("shipped", {}).get("all shipped medium")
    verdict = ""
    if shipped_stats:
        met = shipped_stats["success"] >= TARGET
        verdict = (f"Target (issue 33): at least {TARGET:.0%} of the shipped medium scenes' episodes: "
                   f"{shipped_stats['success']:.0%}, {'met' if met else 'not met'}.")  # fmt: skip
    out = "\n".join([summary, "", verdict, "", *body])
    print(out)
    if args.page:
        from docs_page import write

        intro = (
            "The MPC (`mpc`, "
            + (", ".join(f"`{k} = {v}`" for k, v in options.items()) or "default options")
            + ") with Social-PEC forecasts (`social-pec`) in the structured "
            "scenes: success is the goal reached in time with no obstacle contact and no contact the robot "
            "caused (`success_no_robot_caused` and `obstacle_contact` = 0); episodes are distinct (seeds "
            "that played out the same episode count once); intervals are Wilson 95 %; solve time is the "
            "planner's own per control step, every step but each episode's first. The unshipped layouts "
            "are generated in `bench/structured_closed_loop.py` from the shipped scenes with other widths "
            "and angles.\n\n"
        )
        write(args.page, "Structured scenes in closed loop", intro + out,
              data={"seeds": seeds, "wall_s": wall_s, "tables": data,
                    "episodes": [{k: e[k] for k in ("set", "scenario", "seed", "success", "metrics")}
                                 for e in results]})  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
