"""Planners over the shipped scenarios: a markdown table for the README.

Runs each shipped scenario (or those with ``--tag``) x planner x seed and prints, per scenario
group (a replayed scene, the hand-over variants, each synthetic crowd), the success, collision and
timeout rates, the rates of episodes with a robot-caused and with a pedestrian-caused collision
(``collision_robot_caused`` / ``collision_pedestrian_caused``: who approached at the contact's onset,
leaving apart people who appeared from nowhere beside the robot), mean path-length ratio and time
to goal over successes, the minimum surface distance and the discomfort fraction.

    python bench/baselines_table.py --data ../shared/data/eth_ucy --seeds 0
    python bench/baselines_table.py --scenario circle-5 --scenario corridor  # a quick check
"""

from __future__ import annotations

import simcrowd  # noqa: F401  # first: numpy and torch load with its AVX2 kernels (simcrowd/core/kernels.py)

# isort: split
import argparse
import collections
import math

import numpy as np
import torch
from tqdm import tqdm

from simcrowd.simulation.episode import run_episode
from simcrowd.simulation.factories import episode_planner, episode_predictor
from simcrowd.simulation.scenario import Scenario, list_scenarios, load_scenario

DENSITIES = ("low", "medium", "high")


def group(s: Scenario, by: str) -> str:
    """Synthetic scenarios alone; replayed and hand-over ones by density (``by = "density"``:
    all five scenes together) or by scene."""
    kind = {"hand-over": "hand-over", "replay": "replay"}.get(s.crowd.source)
    if kind is None:
        return s.name
    if by == "density":
        density = next((t for t in s.tags if t in DENSITIES), "")
        return f"{kind} {density}".strip()
    return f"{s.name.split('-')[0]} {kind}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", help="ETH/UCY folder (default $SIMCROWD_DATA)")
    ap.add_argument("--tag", help="only scenarios with this tag")
    ap.add_argument("--scenario", action="append", help="only these scenarios, by name or path (repeatable)")
    ap.add_argument("--planner", action="append", help="planners (default go-to-goal, stop-and-wait)")
    ap.add_argument("--predictor", default="cv", help="predictor for planners that use one (default cv)")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0])
    ap.add_argument("--by", choices=("density", "scene"), default="density", help="how replays are grouped")
    args = ap.parse_args()
    torch.set_num_threads(1)
    planners = args.planner or ["go-to-goal", "stop-and-wait"]
    if args.scenario:
        scenarios = [load_scenario(n) for n in args.scenario]
        scenarios = [s for s in scenarios if args.tag is None or args.tag in s.tags]
    else:
        scenarios = list_scenarios(args.tag)
    rows: dict[tuple[str, str], list[dict[str, float]]] = collections.defaultdict(list)
    jobs = [(s, p, seed) for s in scenarios for p in planners for seed in args.seeds]
    for sc, planner, seed in tqdm(jobs, unit="episode"):
        pl, pr = episode_planner(planner, sc), episode_predictor(args.predictor, sc)
        res = run_episode(sc, pl, pr, seed=seed, data_dir=args.data, counterfactual=False)
        rows[(group(sc, args.by), planner)].append(res.metrics)

    def mean(ms: list[dict[str, float]], key: str) -> float:
        v = np.array([m[key] for m in ms], dtype=np.float64)
        v = v[np.isfinite(v)]
        return float(v.mean()) if len(v) else math.nan

    print(f"predictor for forecasting planners: {args.predictor}; seeds {args.seeds}\n")
    print(
        "| scenarios | planner | episodes | success | collision | robot-caused | pedestrian-caused "
        "| timeout | path ratio | time to goal s "
        "| min dist m | discomfort | collisions per episode (at rest) | solve p50 / p99 ms "
        "| cc violations (nominal) |"
    )
    print("|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for planner in planners:  # every scenario of the run together
        rows[("all", planner)] = [m for (g, p), ms in rows.items() if p == planner and g != "all" for m in ms]
    for (g, planner), ms in sorted(rows.items(), key=lambda kv: (kv[0][0] == "all", kv[0])):
        print(
            f"| {g} | {planner} | {len(ms)} | {mean(ms, 'success'):.2f} | {mean(ms, 'collision'):.2f} "
            f"| {mean(ms, 'collision_robot_caused'):.2f} | {mean(ms, 'collision_pedestrian_caused'):.2f} "
            f"| {mean(ms, 'timeout'):.2f} | {mean(ms, 'path_length_ratio'):.2f} "
            f"| {mean(ms, 'time_to_goal_s'):.1f} "
            f"| {np.min([m['min_distance_m'] for m in ms]):.2f} | {mean(ms, 'discomfort_frac'):.3f} "
            f"| {mean(ms, 'collision_count'):.1f} ({mean(ms, 'collision_at_rest_count'):.1f}) "
            f"| {mean(ms, 'solve_time_p50_ms'):.2f} / {mean(ms, 'solve_time_p99_ms'):.2f} "
            f"| {mean(ms, 'cc_violation_rate'):.4f} ({mean(ms, 'cc_nominal_delta'):.2f}) |"
        )


if __name__ == "__main__":
    main()
