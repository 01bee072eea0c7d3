"""How often a robot that does nothing is touched by the simulated crowd, per robot awareness.

The stand-still planner in the synthetic scenes (circle-10, circle-20, corridor, crossing-groups)
over 20 seeds, for each crowd model and robot_awareness given: the share of episodes with any
contact (surface distance below zero), the median closest distance, and how far the robot was
pushed (it never should be). ``--at-centre`` stands the robot where the circle's and the
corridor's walkers cross (the spawn's centre) instead of at its start; crossing groups are spawned
relative to the robot's path, so that scene keeps its start.

    python bench/standing_robot.py --seeds 20 --awareness 0 --awareness 0.5 --at-centre
"""

from __future__ import annotations

import simcrowd  # noqa: F401  # first: numpy and torch load with its AVX2 kernels (simcrowd/core/kernels.py)

# isort: split
import argparse
import dataclasses

import numpy as np
import torch
from tqdm import tqdm

from simcrowd.simulation.episode import run_episode
from simcrowd.simulation.factories import episode_planner, episode_predictor
from simcrowd.simulation.scenario import load_scenario

SCENES = ("circle-10", "circle-20", "corridor", "crossing-groups")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--scenario", action="append", help="repeatable (default: the four synthetic scenes)")
    ap.add_argument("--model", action="append", help="crowd models (default: reactive)")
    ap.add_argument("--awareness", type=float, action="append", help="robot_awareness values (default 0.5)")
    ap.add_argument(
        "--at-centre", action="store_true", help="stand where the circle's or corridor's walkers cross"
    )
    args = ap.parse_args()
    torch.set_num_threads(1)
    scenes, models = args.scenario or SCENES, args.model or ["reactive"]
    aware = args.awareness or [0.5]
    rows = []
    total = len(scenes) * len(models) * len(aware) * args.seeds
    with tqdm(total=total, unit="episode", leave=False) as bar:
        for name in scenes:
            for model in models:
                for a in aware:
                    base = load_scenario(name)
                    spawn = base.crowd.spawn
                    if args.at_centre and spawn is not None and spawn.kind in ("circle", "corridor"):
                        base = dataclasses.replace(
                            base, robot=dataclasses.replace(base.robot, start=spawn.center)
                        )
                    crowd = dataclasses.replace(base.crowd, model=model, robot_awareness=a)
                    sc = dataclasses.replace(base, crowd=crowd)
                    touched, closest, pushed = 0, [], 0.0
                    for seed in range(args.seeds):
                        r = run_episode(
                            sc, episode_planner("stand-still", sc), episode_predictor("cv", sc),
                            seed=seed, counterfactual=False,
                        )  # fmt: skip
                        touched += r.metrics["collision"] > 0
                        closest.append(r.metrics["min_distance_m"])
                        xy = r.log.robot_pose[:, :2]
                        pushed = max(pushed, float(np.linalg.norm(xy - xy[0], axis=1).max()))
                        bar.update()
                    rows.append((name, model, a, touched, float(np.median(closest)), min(closest), pushed))
    where = "at the crossing point of circles and corridors" if args.at_centre else "at its start"
    print(f"stand-still robot {where}, {args.seeds} seeds each, CV forecasts (unused)")
    print(f"{'scenario':16s} {'model':10s} {'aware':>5s} {'touched':>9s} {'median closest m':>17s} "
          f"{'min closest m':>14s} {'robot pushed m':>15s}")  # fmt: skip
    for name, model, a, t, med, lo, pushed in rows:
        print(
            f"{name:16s} {model:10s} {a:5.2f} {t:4d}/{args.seeds:<4d} {med:17.2f} {lo:14.2f} {pushed:15.3f}"
        )
    for model in models:
        for a in aware:
            t = sum(r[3] for r in rows if r[1] == model and r[2] == a)
            n = args.seeds * len(scenes)
            print(f"all {len(scenes)}: {model} awareness {a:.2f}: touched in {t}/{n} episodes ({t / n:.1%})")


if __name__ == "__main__":
    main()
