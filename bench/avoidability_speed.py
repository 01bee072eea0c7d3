"""What the avoidability check costs per contact, so batch metrics on blind replay stay practical.

Runs each planner on the blind-replay scenarios (seed 0, no robot-free counterfactual: a replay has
none) and times :func:`simcrowd.simulation.feasibility.contact_avoidable` on every contact onset, as
:func:`~simcrowd.simulation.feasibility.measure_avoidability` calls it (sensing radius of the scenario, 2 s
before the onset to 1 s after). Prints the median, p90 and largest time per contact, the contacts
per episode, and the episode's own wall time beside its search time.

    python bench/avoidability_speed.py                              # every blind replay, 3 planners
    python bench/avoidability_speed.py --scenario univ-across-high --planner go-to-goal
"""

from __future__ import annotations

import simcrowd  # noqa: F401  # first: numpy and torch load with its AVX2 kernels (simcrowd/core/kernels.py)

# isort: split
import argparse
import time

import numpy as np
import torch

from simcrowd.simulation.episode import run_episode
from simcrowd.simulation.factories import episode_planner, episode_predictor
from simcrowd.simulation.feasibility import AVOIDABLE_MAX_ONSETS, contact_avoidable
from simcrowd.simulation.metrics import contact_onsets
from simcrowd.simulation.robots.diff_drive import make_robot
from simcrowd.simulation.scenario import list_scenarios, load_scenario


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", help="ETH/UCY folder (default $SIMCROWD_DATA)")
    ap.add_argument("--scenario", action="append", help="these scenarios (default: every blind replay)")
    ap.add_argument("--planner", action="append", help="default go-to-goal, stop-and-wait, stand-still")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    torch.set_num_threads(1)
    if args.scenario:
        scenarios = [load_scenario(n) for n in args.scenario]
    else:
        scenarios = [s for s in list_scenarios() if s.crowd.source == "replay"]
    planners = args.planner or ["go-to-goal", "stop-and-wait", "stand-still"]
    per_contact: list[float] = []
    episodes: list[tuple[float, float, int]] = []  # episode wall s, search s, contacts
    for sc in scenarios:
        robot = make_robot(sc.robot.model)
        for name in planners:
            pl, pr = episode_planner(name, sc), episode_predictor("cv", sc)
            t0 = time.perf_counter()
            log = run_episode(sc, pl, pr, seed=args.seed, data_dir=args.data, counterfactual=False).log
            wall = time.perf_counter() - t0
            on = contact_onsets(log)
            spent = 0.0
            for i in range(len(on)):
                onset_s = float(on.time_s[i] - log.time_s[0])
                t0 = time.perf_counter()
                contact_avoidable(
                    log, robot, onset_s, ped=int(on.ped[i]), sensing_radius_m=sc.sensing_radius_m
                )
                per_contact.append(time.perf_counter() - t0)
                spent += per_contact[-1]
            episodes.append((wall, spent, len(on)))
    ms = 1e3 * np.array(per_contact)
    ep = np.array(episodes).reshape(-1, 3)
    print(f"{len(ep)} episodes ({len(scenarios)} scenarios x {', '.join(planners)}), {len(ms)} contacts")
    if len(ms):
        p50, p90 = np.percentile(ms, [50, 90])
        print(f"per contact: median {p50:.0f} ms, p90 {p90:.0f} ms, max {ms.max():.0f} ms")
    with_contacts = ep[ep[:, 2] > 0]
    if len(with_contacts):
        print(
            f"episodes with contacts: {len(with_contacts)}, contacts each median "
            f"{np.median(with_contacts[:, 2]):.0f}, max {with_contacts[:, 2].max():.0f} "
            f"(searched at most {AVOIDABLE_MAX_ONSETS}); search per episode median "
            f"{np.median(with_contacts[:, 1]):.2f} s, max {with_contacts[:, 1].max():.2f} s, "
            f"against the episode's own {np.median(with_contacts[:, 0]):.2f} s (median)"
        )


if __name__ == "__main__":
    main()
