"""How much faster than real time one episode runs, and where the time goes.

The case measured: a 60 s episode with 20 simulated pedestrians (the reactive crowd, walking
counter-flows along an 80 m corridor, so all 20 are there throughout) and the go-to-goal planner,
on one core; one row with the Social-PEC crowd alone shows what ORCA adds. Prints the
median over repeats of the wall time, the real-time factor, and the split between physics,
pedestrians (crowd ticks and interpolation), prediction, planning, the robot-free counterfactual
crowd, the metrics and sensing the crowd (``EpisodeResult.timings_s``). Extra rows put a
forecasting planner in the loop for comparison, with Social-PEC forecasts at every control step
and on the data's clock (one per 0.4 s tick, shifted in between: ``forecast_clock="ticks"``).

    python bench/episode_speed.py --repeats 5
"""

from __future__ import annotations

import simcrowd  # noqa: F401  # first: numpy and torch load with its AVX2 kernels (simcrowd/core/kernels.py)

# isort: split
import argparse
import dataclasses
import statistics
import time

import torch

from simcrowd.simulation.episode import run_episode
from simcrowd.simulation.factories import episode_planner, episode_predictor
from simcrowd.simulation.scenario import CrowdSpec, RobotSpec, Scenario, SpawnSpec


def bench_scenario(n_peds: int, seconds: float = 60.0) -> Scenario:
    spawn = SpawnSpec(kind="corridor", count=n_peds, length_m=80.0, width_m=5.0)
    crowd = CrowdSpec(source="social-pec", spawn=spawn, sampling="sample", noise_scale=0.25)
    robot = RobotSpec(start=(-36.0, 0.0), goal=(38.0, 0.0))
    return Scenario(
        "bench-corridor", robot, crowd, time_limit_s=seconds, bounds=((-42.0, -4.0), (42.0, 4.0)), seed=0
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--peds", type=int, default=20)
    ap.add_argument("--seconds", type=float, default=60.0, help="simulated seconds an episode")
    args = ap.parse_args()
    torch.set_num_threads(1)
    sc = bench_scenario(args.peds, args.seconds)
    cases = [
        ("go-to-goal", "cv", True, "reactive", "control"),
        ("go-to-goal", "cv", False, "reactive", "control"),
        ("go-to-goal", "cv", False, "social-pec", "control"),  # the crowd model alone, without ORCA
        ("stop-and-wait", "cv", True, "reactive", "control"),
        ("stop-and-wait", "social-pec", True, "reactive", "control"),
        ("stop-and-wait", "social-pec", True, "reactive", "ticks"),
    ]
    print(
        f"{args.seconds:g} s episode, {args.peds} simulated pedestrians, 1 thread, median of {args.repeats}"
    )
    head = (
        f"{'planner':<14} {'predictor':<11} {'clock':<7} {'cf':<3} {'crowd':<10} {'wall s':>7} {'x real':>7}"
    )
    parts = ("physics", "crowd", "prediction", "planning", "counterfactual", "metrics", "sensing", "other")
    print(head + "".join(f" {p[:11]:>11}" for p in parts))
    base = sc
    for planner, predictor, cf, model, clock in cases:
        sc = dataclasses.replace(base, crowd=dataclasses.replace(base.crowd, model=model))
        runs = []
        for _ in range(args.repeats + 1):  # the first warms caches and loads weights
            pl, pr = episode_planner(planner, sc), episode_predictor(predictor, sc)
            t0 = time.perf_counter()
            res = run_episode(sc, pl, pr, counterfactual=cf, forecast_clock=clock)
            wall = time.perf_counter() - t0
            split = dict(res.timings_s)
            split["other"] = wall - sum(split.values())
            runs.append((wall, split, res.log.time_s[-1]))
        runs = runs[1:]
        wall = statistics.median(r[0] for r in runs)
        sim = runs[0][2]
        split = {p: statistics.median(r[1].get(p, 0.0) for r in runs) for p in parts}
        row = f"{planner:<14} {predictor:<11} {clock:<7} {'yes' if cf else 'no':<3} {model:<10} "
        row += f"{wall:7.3f} {sim / wall:7.1f}"
        print(row + "".join(f" {split[p]:11.3f}" for p in parts), f"(simulated {sim:.1f} s)")


if __name__ == "__main__":
    main()
