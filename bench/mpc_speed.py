"""MPC solve time per control step, and the IPOPT reference on the same episodes.

N = 20 steps of 0.2 s and 10 pedestrian slots, one core, data building included (the planner's
own ``solve_time_s``). The episodes are replayed ETH/UCY scenes with constant-velocity forecasts
(cheap to predict, so the loop is the planner's), run once per planner; the closed-loop quality of
each is printed beside its solve times, so the speed ratio is read at comparable behaviour.

    python bench/mpc_speed.py --data ../shared/data/eth_ucy
    python bench/mpc_speed.py --planner mpc:candidates=1 --planner mpc --planner mpc:candidates=4

A planner is ``NAME[:KEY=VALUE,...]``; the default runs the MPC with 1, 2 (its default) and 4
homotopy candidates and the IPOPT reference (2 candidates), and prints the IPOPT / OSQP ratio of
median solve times at 2 candidates.
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from simcrowd.runner import episode_planner, episode_predictor, run_episode
from simcrowd.scenario import load_scenario

SCENARIOS = (
    "zara1-along-medium",
    "zara2-along-high",
    "univ-across-medium",
    "hotel-along-high",
    "eth-along-high",
)


def spec(text: str) -> tuple[str, dict[str, int]]:
    """``NAME[:KEY=VALUE,...]`` with integer values (the options this bench varies)."""
    name, _, rest = text.partition(":")
    return name, {k: int(v) for k, _, v in (kv.partition("=") for kv in rest.split(",") if kv)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", help="ETH/UCY folder (default $SIMCROWD_DATA)")
    ap.add_argument("--scenario", action="append", help=f"scenarios (default {', '.join(SCENARIOS)})")
    ap.add_argument("--planner", action="append", help="planners (default mpc, mpc-ipopt)")
    args = ap.parse_args()
    torch.set_num_threads(1)
    names = args.scenario or list(SCENARIOS)
    planners = args.planner or ["mpc:candidates=1", "mpc", "mpc:candidates=4", "mpc-ipopt"]
    medians = {}
    print(f"N = 20 x 0.2 s, 10 pedestrian slots, 1 thread; episodes: {', '.join(names)}\n")
    head = f"{'planner':<18} {'steps':>6} {'p50 ms':>7} {'p90':>7} {'p99':>7} {'max':>7} {'fallbacks':>9}"
    print(head + "  closed loop: success, collisions, min distance m, path ratio, slack steps")
    for planner in planners:
        times, fallbacks, quality = [], 0, []
        name_of, opts = spec(planner)
        for name in names:
            sc = load_scenario(name)
            res = run_episode(
                sc, episode_planner(name_of, sc, **opts), episode_predictor("cv", sc), data_dir=args.data,
                counterfactual=False,
            )  # fmt: skip
            times += [p.solve_time_s * 1e3 for p in res.log.plans[1:]]  # the first builds the solver
            fallbacks += sum(p.status.is_fallback for p in res.log.plans)
            quality.append(res.metrics)
        t = np.array(times)
        p50, p90, p99 = np.percentile(t, [50, 90, 99])
        medians[planner] = p50
        keys = ("success", "collision_count", "path_length_ratio", "slack_frac")
        m = {k: np.nanmean([q[k] for q in quality]) for k in keys}
        worst = min(q["min_distance_m"] for q in quality)
        print(
            f"{planner:<18} {len(t):>6} {p50:7.2f} {p90:7.2f} {p99:7.2f} {t.max():7.1f} {fallbacks:>9}  "
            f"{m['success']:.2f}, {m['collision_count']:.1f}, {worst:.2f}, {m['path_length_ratio']:.2f}, "
            f"{m['slack_frac']:.2f}"
        )
    if "mpc" in medians and "mpc-ipopt" in medians:
        print(f"\nmedian solve time: IPOPT / OSQP = {medians['mpc-ipopt'] / medians['mpc']:.1f}x")


if __name__ == "__main__":
    main()
