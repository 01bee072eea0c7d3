"""Forecasts on the data's clock: the closed loop with a forecast at every control step against one
per 0.4 s crowd tick, shifted to the present in between (``run_episode(..., forecast_clock=...)``).

Both clocks run in this one process, episode by episode, on the same seeds, so the speed-up and the
change in the closed-loop metrics come from one run. Prints, per scenario and clock, each seed's
outcome and metrics, then the means and the mean absolute per-seed difference of each metric.

    python bench/forecast_clock.py [--planner mpc] [--seeds 0 1 2] [--scenarios circle-20 corridor-20]
"""

from __future__ import annotations

import simcrowd  # noqa: F401  # first: numpy and torch load with its AVX2 kernels (simcrowd/core/kernels.py)

# isort: split
import argparse
import dataclasses
import statistics
import time
from typing import Any

import numpy as np
import torch
from docs_page import targets_data, targets_md, write

from simcrowd.simulation.episode import run_episode
from simcrowd.simulation.factories import episode_planner, episode_predictor
from simcrowd.simulation.scenario import Scenario, load_scenario

METRICS = (
    "success",
    "collision_count",
    "duration_s",
    "path_length_ratio",
    "min_distance_m",
    "mean_distance_m",
    "discomfort_frac",
    "fallback_count",
    "cc_violation_rate",
    "forecast_ade_m",
)


def scenario(name: str) -> Scenario:
    """A shipped scenario, or ``corridor-20``: the shipped corridor with 20 pedestrians."""
    if name == "corridor-20":
        sc = load_scenario("corridor")
        assert sc.crowd.spawn is not None  # the shipped corridor spawns its pedestrians
        spawn = dataclasses.replace(sc.crowd.spawn, count=20)
        return dataclasses.replace(sc, name="corridor-20", crowd=dataclasses.replace(sc.crowd, spawn=spawn))
    return load_scenario(name)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--planner", default="mpc")
    ap.add_argument("--predictor", default="social-pec")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--scenarios", nargs="+", default=["circle-20", "corridor-20"])
    ap.add_argument("--page", help="write the figures to this results page (markdown)")
    args = ap.parse_args()
    torch.set_num_threads(1)
    clocks = ("control", "ticks")
    print(f"planner {args.planner}, predictor {args.predictor}, 1 thread, seeds {args.seeds}")
    rows: list[dict[str, Any]] = []
    for name in args.scenarios:
        sc = scenario(name)
        episode_predictor(args.predictor, sc)  # weights loaded before any clock starts
        res: dict[str, list[tuple[float, float, dict[str, float]]]] = {c: [] for c in clocks}
        for seed in args.seeds:
            for clock in clocks:  # interleaved, so machine load hits both alike
                pl, pr = episode_planner(args.planner, sc), episode_predictor(args.predictor, sc)
                t0 = time.perf_counter()
                r = run_episode(sc, pl, pr, seed=seed, forecast_clock=clock)
                wall = time.perf_counter() - t0
                res[clock].append((wall, r.timings_s["prediction"], r.metrics))
                m = r.metrics
                print(
                    f"  {name:<12} seed {seed:<3} {clock:<8} wall {wall:6.2f} s  prediction "
                    f"{r.timings_s['prediction']:6.2f} s ({r.predictor_calls} calls)  "
                    f"x real {m['duration_s'] / wall:5.1f}  " + " ".join(f"{k}={m[k]:.3g}" for k in METRICS)
                )
        walls = {c: sum(w for w, _, _ in res[c]) for c in clocks}
        preds = {c: sum(p for _, p, _ in res[c]) for c in clocks}
        sims = {c: sum(m["duration_s"] for _, _, m in res[c]) for c in clocks}
        print(f"{name}: {len(args.seeds)} seeds")
        for c in clocks:
            print(
                f"  {c:<8} wall {walls[c]:7.2f} s  prediction {preds[c]:7.2f} s  "
                f"x real {sims[c] / walls[c]:5.1f}"
            )
        print(
            f"  speed-up ticks/control: wall {walls['control'] / walls['ticks']:.2f}x, "
            f"prediction {preds['control'] / max(preds['ticks'], 1e-9):.2f}x"
        )
        print(f"  {'metric':<20} {'control':>10} {'ticks':>10} {'mean |diff|':>12}")
        means: dict[str, dict[str, float]] = {c: {} for c in clocks}
        for k in METRICS:
            a = np.array([m[k] for _, _, m in res["control"]], dtype=float)
            b = np.array([m[k] for _, _, m in res["ticks"]], dtype=float)
            ok = np.isfinite(a) & np.isfinite(b)
            diff = statistics.fmean(np.abs(a - b)[ok]) if ok.any() else float("nan")
            means["control"][k], means["ticks"][k] = float(np.nanmean(a)), float(np.nanmean(b))
            print(f"  {k:<20} {np.nanmean(a):10.4g} {np.nanmean(b):10.4g} {diff:12.4g}")
        for c in clocks:
            rows.append({"scenario": name, "clock": c, "wall_s": walls[c], "prediction_s": preds[c],
                         "x_real": sims[c] / walls[c], **means[c]})  # fmt: skip
    if args.page:
        page(args, rows)


# Issue 35's full-stack targets, times real time, by clock.
TARGETS_X_REAL = {"control": 15.0, "ticks": 25.0}


def page(args: argparse.Namespace, rows: list[dict[str, Any]]) -> None:
    """The clocks' speed and closed loop, and the real-time targets, as a results page."""
    shown = ("success", "collision_count", "path_length_ratio", "min_distance_m", "forecast_ade_m")
    table = "\n".join(
        f"| {r['scenario']} | {r['clock']} | {r['wall_s']:.1f} | {r['prediction_s']:.1f} | "
        f"{r['x_real']:.1f} | " + " | ".join(f"{r[k]:.3g}" for k in shown) + " |"
        for r in rows
    )
    checks = [
        (f"{r['scenario']}, {r['clock']} clock: at least {TARGETS_X_REAL[r['clock']]:g}x real time",
         r["x_real"] >= TARGETS_X_REAL[r["clock"]], f"{r['x_real']:.1f}x")
        for r in rows
    ]  # fmt: skip
    body = (
        f"The whole stack in one process on one thread: the {args.planner} planner on {args.predictor} "
        "forecasts, in each scenario's own crowd (circle-20's and the corridor's: the reactive one), "
        "with MuJoCo physics; seeds "
        f"{', '.join(map(str, args.seeds))}, both clocks interleaved episode by episode. *control*: a "
        "forecast at every control step from the latest observations (the default); *ticks*: one per "
        "0.4 s crowd tick, shifted to the present in between. *x real*: simulated over wall seconds, "
        "summed over the seeds; the closed-loop columns are means over them.\n\n"
        "| scenario | clock | wall (s) | prediction (s) | x real | " + " | ".join(f"`{k}`" for k in shown)
        + " |\n|---|---|---:|---:|---:|" + "---:|" * len(shown) + "\n" + table + "\n\n## Targets\n\n"
        + targets_md(checks)
    )  # fmt: skip
    data = {"rows": rows, "targets": targets_data(checks)}
    print(write(args.page, "The full stack against real time", body, data))


if __name__ == "__main__":
    main()
