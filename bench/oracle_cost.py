"""What the oracle costs in a reactive crowd, where it steps a fork of the whole crowd per forecast.

The MPC with the oracle, Social-PEC and CV forecasts in the reactive crowds of circle-20 and the
20-person corridor (``episode_speed.bench_scenario``), one thread, the control clock. Per episode:
the forecasts made, the median milliseconds of one (``timings_s["prediction"]`` over the calls),
the prediction's share of the wall time, and one crowd tick's cost, so an oracle forecast reads as
so many crowd ticks. Then the fork alone (``Crowd.fork``, the copy before any step) at tick 0.

    python bench/oracle_cost.py [--seconds 20] [--repeats 3] [--page PAGE.md]
"""

from __future__ import annotations

import simcrowd  # noqa: F401  # first: numpy and torch load with its AVX2 kernels (simcrowd/core/kernels.py)

# isort: split
import argparse
import dataclasses
import statistics
import time

import torch
from docs_page import write
from episode_speed import bench_scenario

from simcrowd.simulation.episode import run_episode
from simcrowd.simulation.factories import episode_planner, episode_predictor
from simcrowd.simulation.prepare import prepare
from simcrowd.simulation.scenario import Scenario, load_scenario

PREDICTORS = ("oracle", "social-pec", "cv")


def scenes(seconds: float) -> list[Scenario]:
    circle = load_scenario("circle-20")
    return [dataclasses.replace(circle, time_limit_s=seconds), bench_scenario(20, seconds)]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=20.0, help="simulated seconds per episode")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--page", help="write the figures to this results page (markdown)")
    args = ap.parse_args()
    torch.set_num_threads(1)
    rows: list[dict[str, object]] = []
    print(f"MPC, {args.seconds:g} s episodes, seed 0, 1 thread, median of {args.repeats}")
    print(f"{'scene':16s} {'predictor':11s} {'forecasts':>9s} {'ms each':>8s} {'share':>6s} {'ticks':>6s}")
    for sc in scenes(args.seconds):
        for name in PREDICTORS:
            runs = []
            for _ in range(args.repeats):
                r = run_episode(sc, episode_planner("mpc", sc), episode_predictor(name, sc), seed=0)
                runs.append(r)
            calls = runs[0].predictor_calls
            each = statistics.median(r.timings_s["prediction"] / max(r.predictor_calls, 1) for r in runs)
            share = statistics.median(r.timings_s["prediction"] / r.wall_s for r in runs)
            n_ticks = round(sc.time_limit_s / 0.4)
            tick = statistics.median(r.timings_s["crowd"] / n_ticks for r in runs)
            row = {
                "scene": sc.name,
                "predictor": name,
                "forecasts": calls,
                "ms_per_forecast": 1e3 * each,
                "share_pct": 100 * share,
                "crowd_tick_ms": 1e3 * tick,
                "forecast_in_ticks": each / tick,
            }
            rows.append(row)
            print(
                f"{sc.name:16s} {name:11s} {calls:9d} {1e3 * each:8.2f} {100 * share:5.1f}% "
                f"{each / tick:6.1f}  (a crowd tick {1e3 * tick:.2f} ms)"
            )
    fork_ms = {}
    for sc in scenes(args.seconds):
        crowd = prepare(sc, seed=0)[1]
        t0 = time.perf_counter()
        for _ in range(200):
            crowd.fork()
        fork_ms[sc.name] = 1e3 * (time.perf_counter() - t0) / 200
        print(f"fork alone, {sc.name}: {fork_ms[sc.name]:.3f} ms")
    if args.page:
        table = "\n".join(
            f"| {r['scene']} | {r['predictor']} | {r['forecasts']} | {r['ms_per_forecast']:.2f} | "
            f"{r['share_pct']:.1f} | {r['crowd_tick_ms']:.2f} | {r['forecast_in_ticks']:.1f} |"
            for r in rows
        )
        forks = ", ".join(f"{k} {v:.3f} ms" for k, v in fork_ms.items())
        body = (
            f"The MPC in the reactive crowds, {args.seconds:g} s episodes, seed 0, one thread, the control "
            f"clock, median of {args.repeats}. *ms each*: prediction time over forecasts made; *share*: of "
            "the episode's wall time; *in crowd ticks*: one forecast's cost in ticks of the episode's own "
            "crowd.\n\n"
            "| scene | predictor | forecasts | ms each | share (%) | crowd tick (ms) | in crowd ticks |\n"
            "|---|---|---|---|---|---|---|\n" + table + f"\n\nThe fork alone (the copy, no step): {forks}.\n"
        )
        data = {"rows": rows, "fork_ms": fork_ms}
        print(write(args.page, "The oracle's cost in a reactive crowd", body, data))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
