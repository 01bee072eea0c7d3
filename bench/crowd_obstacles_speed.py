"""What static obstacles cost the crowd's step: the same tick stepped with the scene's obstacles and
without them.

Each scene (a hallway with a pillar, a doorway, a block to walk round: the obstacle scenes of the
tests) is walked with its obstacles for ``--seconds`` (at most its time limit), a robot standing at
its start. Before each tick the crowd is forked twice (the same state and the same random draws)
and each fork's step is timed, one with the obstacles (routing, ORCA's lines for the walls, the
last-resort push) and one with them taken away, in alternating order; the walk then goes on from
the first. Prints the median step time of both and their ratio, per scene and crowd model, on one
thread.

    python bench/crowd_obstacles_speed.py --repeats 3
"""

from __future__ import annotations

import simcrowd  # noqa: F401  # first: numpy and torch load with its AVX2 kernels (simcrowd/core/kernels.py)

# isort: split
import argparse
import dataclasses
import statistics
import time
from pathlib import Path

import numpy as np
import torch

from simcrowd.core.obstacles import EMPTY
from simcrowd.core.timebase import DT_S
from simcrowd.simulation.crowd import Crowd
from simcrowd.simulation.prepare import prepare
from simcrowd.simulation.scenario import read_scenario

SCENES = tuple(
    Path(__file__).resolve().parents[1] / "tests" / "data" / f"obstacles-{s}.toml"
    for s in ("hallway", "doorway", "corner")
)


def timed_step(crowd: Crowd, track: np.ndarray) -> float:
    t0 = time.perf_counter()
    crowd.step(track)
    return time.perf_counter() - t0


def measure(path: Path, model: str, seconds: float, seed: int) -> tuple[list[float], list[float]]:
    """Step times (s) with and without the obstacles, on the same states."""
    base = read_scenario(path)
    scenario = dataclasses.replace(base, crowd=dataclasses.replace(base.crowd, model=model))
    _, crowd, _, _ = prepare(scenario, seed=seed)
    track = np.repeat(np.asarray(scenario.robot.start, dtype=float)[None], 8, axis=0)
    crowd.roadmap()  # once per scene, shared by the forks: not a step's cost
    with_s, without_s = [], []
    for k in range(min(round(seconds / DT_S), crowd.n_ticks - 1)):  # within the scene's time limit
        walled, bare = crowd.fork(), crowd.fork()
        bare.obstacles = EMPTY
        if k % 2:
            without_s.append(timed_step(bare, track))
            with_s.append(timed_step(walled, track))
        else:
            with_s.append(timed_step(walled, track))
            without_s.append(timed_step(bare, track))
        crowd = walled
    return with_s, without_s


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenes", nargs="+", type=Path, default=list(SCENES), help="scenario files")
    ap.add_argument("--models", nargs="+", default=["orca", "reactive", "cv"])
    ap.add_argument("--seconds", type=float, default=30.0, help="simulated seconds per scene")
    ap.add_argument("--repeats", type=int, default=1, help="seeds 0.. per scene and model")
    args = ap.parse_args()
    torch.set_num_threads(1)
    print(f"crowd step with and without obstacles, same states, {args.seconds:g} s per scene, 1 thread")
    print(f"{'scene':<24} {'model':<10} {'with ms':>8} {'without ms':>10} {'ratio':>6}")
    for path in args.scenes:
        for model in args.models:
            w: list[float] = []
            wo: list[float] = []
            for seed in range(args.repeats):
                a, b = measure(path, model, args.seconds, seed)
                w += a
                wo += b
            mw, mwo = statistics.median(w) * 1e3, statistics.median(wo) * 1e3
            print(f"{path.stem:<24} {model:<10} {mw:8.2f} {mwo:10.2f} {mw / mwo:6.2f}")


if __name__ == "__main__":
    main()
