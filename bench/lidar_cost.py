"""What a lidar costs an episode: wall time with the perfect sensor against a 360-beam lidar cast
by MuJoCo at the control rate, on the same scenario and seed.

The case: episode_speed's (a 60 s episode, 20 simulated pedestrians in counter-flows along an 80 m
corridor, the go-to-goal planner with constant-velocity forecasts, no counterfactual crowd, one
thread), with a row of pillars along the corridor so the beams have walls to meet. Prints, per
sensor, the median over repeats of the episode's wall time and of its sensing part
(``EpisodeResult.timings_s["sensing"]``: the sensor and the tracker; the two sensors' runs
interleaved), then the lidar's extra sensing time (its sensing part less the perfect sensor's) as
a share of the lidar episode's wall time (the issue's target: at most 10 %), the same share by the
difference of the two wall times (noisier), and the ratio of the two medians.

    python bench/lidar_cost.py --repeats 5 [--page docs/results/lidar-cost.md]
"""

from __future__ import annotations

import simcrowd  # noqa: F401  # first: numpy and torch load with its AVX2 kernels (simcrowd/core/kernels.py)

# isort: split
import argparse
import dataclasses
import statistics
import time

import torch
from docs_page import targets_data, targets_md, write
from episode_speed import bench_scenario

from simcrowd.core.obstacles import Obstacle
from simcrowd.simulation.episode import run_episode
from simcrowd.simulation.factories import episode_planner, episode_predictor
from simcrowd.simulation.scenario import Scenario, SensorSpec

TARGET = 0.10  # the issue's: a lidar costs at most 10 % of an episode's wall time


def sensed(sc: Scenario, sensor: SensorSpec) -> Scenario:
    return dataclasses.replace(sc, robot=dataclasses.replace(sc.robot, sensor=sensor))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--peds", type=int, default=20)
    ap.add_argument("--seconds", type=float, default=60.0, help="simulated seconds an episode")
    ap.add_argument("--beams", type=int, default=360)
    ap.add_argument("--page", help="write the figures to this results page (markdown)")
    args = ap.parse_args()
    torch.set_num_threads(1)
    base = bench_scenario(args.peds, args.seconds)
    # Pillars along the corridor's walls, clear of the robot's line and the spawn lanes' middle.
    pillars = tuple(
        Obstacle("circle", center=(x, y), radius_m=0.25) for x in range(-30, 31, 10) for y in (-3.6, 3.6)
    )
    base = dataclasses.replace(base, obstacles=pillars)
    sensors = {
        "perfect": SensorSpec(range_m=base.sensing_radius_m),
        "lidar": SensorSpec(kind="lidar", beams=args.beams, range_m=base.sensing_radius_m, noise_std_m=0.02),
    }
    case = (
        f"{args.seconds:g} s episode, {args.peds} simulated pedestrians, {len(pillars)} pillars, "
        f"{base.control_rate_hz:g} Hz control, 1 thread, median of {args.repeats}"
    )
    print(case)
    print(f"{'sensor':<8} {'wall s':>8} {'sensing s':>10} {'sensing %':>10}")
    # Interleaved, each repeat running both, so a load that changes over time weighs on both alike.
    runs: dict[str, list[tuple[float, float]]] = {name: [] for name in sensors}
    for r in range(args.repeats + 1):  # the first warms caches and loads weights
        for name, sensor in sensors.items():
            sc = sensed(base, sensor)
            pl, pr = episode_planner("go-to-goal", sc), episode_predictor("cv", sc)
            t0 = time.perf_counter()
            res = run_episode(sc, pl, pr, counterfactual=False)
            if r:
                runs[name].append((time.perf_counter() - t0, res.timings_s["sensing"]))
    walls: dict[str, float] = {}
    parts: dict[str, float] = {}
    table = ["| sensor | episode wall time (s) | sensing (s) | sensing share |", "|---|---:|---:|---:|"]
    for name, rows in runs.items():
        wall, part = statistics.median(w for w, _ in rows), statistics.median(p for _, p in rows)
        walls[name], parts[name] = wall, part
        print(f"{name:<8} {wall:8.3f} {part:10.4f} {100 * part / wall:9.2f}%")
        table.append(f"| {name} | {wall:.3f} | {part:.4f} | {100 * part / wall:.2f} % |")
    # The lidar's own clock (its sensing part less the perfect sensor's) is the verdict: the
    # difference of two whole episodes' wall times carries the machine's noise of both.
    extra = (parts["lidar"] - parts["perfect"]) / walls["lidar"]
    by_wall = (walls["lidar"] - walls["perfect"]) / walls["lidar"]
    ratio = walls["lidar"] / walls["perfect"]
    verdict = "within" if extra <= TARGET else "over"
    summary = (
        f"lidar ({args.beams} beams) costs {100 * extra:.1f} % of its episode's wall time by its "
        f"sensing clock ({verdict} the {100 * TARGET:g} % target); by the wall-time difference "
        f"{100 * by_wall:.1f} %, ratio lidar / perfect {ratio:.3f}"
    )
    print(summary)
    if args.page:
        checks = [
            (
                f"a {args.beams}-beam lidar at the control rate costs at most {100 * TARGET:g} % of an "
                "episode's wall time (its sensing clock less the perfect sensor's)",
                extra <= TARGET,
                f"{100 * extra:.1f} %",
            )
        ]
        body = "\n\n".join(
            [
                f"The case of `bench/episode_speed.py` with a row of pillars along the corridor: {case}; "
                "the go-to-goal planner with constant-velocity forecasts, no counterfactual crowd; the "
                "two sensors' runs interleaved. *sensing*: the episode's sensor and tracker time "
                '(`EpisodeResult.timings_s["sensing"]`).',
                "\n".join(table),
                summary[0].upper() + summary[1:] + ".",
                "## Targets",
                targets_md(checks),
            ]
        )
        data = {"walls_s": walls, "sensing_s": parts, "extra_share": extra, "targets": targets_data(checks)}
        print(f"page: {write(args.page, 'What a lidar costs an episode', body, data)}")


if __name__ == "__main__":
    main()
