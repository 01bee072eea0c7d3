"""Closed-loop quality of the MPC beside the baselines people compare against, with its targets.

Runs each planner on every scenario x seed and prints, per scenario group and planner: success,
collision and robot-caused collision rates (``collision_robot_caused``: the robot approached at the
contact's onset), on blind replay the rate of episodes with a robot-caused contact that some motion
within the robot's limits could have avoided (``feasibility.contact_avoidable``; "-" where the
crowd reacts, so its logged future says nothing of what it would have done), the mean path-length
ratio over successes, the smallest distance, solve time per control step (p50 / p99 over every
step but each episode's first, which builds the solver), and the
fractions of steps with a fallback status, with the QP reporting no feasible point
(``info["infeasible"]``), evading (``info["evade"]``) and taking another homotopy class than the
previous plan's (``info["homotopy"]``), and the in-loop chance-constraint violation rate beside
the nominal delta (``cc_violation_rate``: planned positions that the pedestrian's actual position
came within the combined radius of, over every constrained row).

Groups: ``synthetic`` (the reactive synthetic crowds), ``hand-over`` (replayed, handed over to the
reactive crowd near the robot), ``social-pec`` (Social-PEC windows) and ``blind replay`` (replayed
people who do not see the robot: there, only robot-caused contacts are the planner's).

A planner is ``NAME[:KEY=VALUE,...][@PREDICTOR]``; without ``@`` the forecasts are the ``oracle``
(the recorded future) where pedestrians are replayed blind and ``social-pec`` elsewhere.
``--held-out`` runs the replayed and hand-over scenarios at other moments of the same recordings
(start times moved by ``--offsets`` seconds), scenes the project does not ship and was not tuned on.
Episodes run without the robot-free counterfactual crowd, on ``--workers`` processes.

    python bench/mpc_closed_loop.py                                   # every shipped scenario, seeds 0-2
    python bench/mpc_closed_loop.py --tag hand-over --seeds 0 --planner mpc --planner orca
    python bench/mpc_closed_loop.py --held-out --planner mpc --planner mpc@oracle
"""

from __future__ import annotations

import simcrowd  # noqa: F401  # first: numpy and torch load with its AVX2 kernels (simcrowd/core/kernels.py)

# isort: split
import argparse
import collections
import concurrent.futures
import dataclasses
import math
import os
import time

import numpy as np
import torch
from tqdm import tqdm

from simcrowd.core.errors import ScenarioError
from simcrowd.core.types import EpisodeLog
from simcrowd.simulation.episode import run_episode
from simcrowd.simulation.factories import episode_planner, episode_predictor
from simcrowd.simulation.feasibility import contact_avoidable
from simcrowd.simulation.metrics import CAUSES, contact_onsets
from simcrowd.simulation.planners import option_texts, planner_spec
from simcrowd.simulation.robots.diff_drive import make_robot
from simcrowd.simulation.scenario import Scenario, list_scenarios, load_scenario

PLANNERS = ("mpc", "mpc-mean", "orca", "dwa", "social-force", "stop-and-wait", "go-to-goal")
GROUPS = ("synthetic", "hand-over", "social-pec", "blind replay")


def spec_and_predictor(text: str, shared: dict[str, str]) -> tuple[str, dict[str, object], str | None]:
    """``NAME[:KEY=VALUE,...][@PREDICTOR]``: a registered planner, its options with the ``shared``
    ones (``--option``) beneath them, each read as its declared type (``planners.planner_spec``),
    and its predictor."""
    text, _, predictor = text.partition("@")
    name, options = planner_spec(text, shared)
    return name, options, predictor or None


def group(s: Scenario) -> str:
    if s.crowd.source == "replay":
        return "blind replay"
    if s.crowd.source == "hand-over":
        return "hand-over"
    return "social-pec" if s.crowd.scene is not None else "synthetic"


def held_out(scenarios: list[Scenario], offsets: list[float]) -> list[Scenario]:
    """The recorded scenarios at other moments: ``start_s`` moved by each offset (kept >= 0)."""
    out = []
    for s in scenarios:
        if s.crowd.scene is None:
            continue
        for off in offsets:
            start = round(s.crowd.start_s + off, 1)
            if start >= 0:
                crowd = dataclasses.replace(s.crowd, start_s=start)
                out.append(dataclasses.replace(s, name=f"{s.name}@{start:g}s", crowd=crowd))
    return out


def episode(
    task: tuple[str, Scenario, int, str | None, dict[str, str]],
) -> tuple[dict[str, float], np.ndarray] | str:
    """One episode: its metrics and per-step (solve ms, fallback, infeasible, evade, homotopy);
    the reason, for a held-out moment that cannot start (the robot inside someone)."""
    torch.set_num_threads(1)
    spec, sc, seed, data, shared = task
    name, options, pred = spec_and_predictor(spec, shared)
    pred = pred or ("oracle" if sc.crowd.source == "replay" else "social-pec")
    pl, pr = episode_planner(name, sc, **options), episode_predictor(pred, sc)
    try:
        res = run_episode(sc, pl, pr, seed=seed, data_dir=data, counterfactual=False)
    except ScenarioError as e:
        if "@" not in sc.name:  # a shipped scenario must run
            raise
        return str(e)
    steps = np.array(
        [
            (
                p.solve_time_s * 1e3,
                float(p.status.is_fallback),
                float(p.info.get("infeasible", 0.0)),
                float(p.info.get("evade", 0.0)),
                float(p.info.get("homotopy", 0.0)),
            )
            for p in res.log.plans[1:]
        ]
    ).reshape(-1, 5)
    metrics = dict(res.metrics)
    if group(sc) == "blind replay":
        metrics["avoidable_robot_caused"] = avoidable_robot_caused(sc, res.log)
    return metrics, steps


def avoidable_robot_caused(sc: Scenario, log: EpisodeLog) -> float:
    """1.0 if a robot-caused contact (as ``collision_robot_caused`` counts them) could have been
    avoided: some motion within the robot's limits, from 2 s before its onset (or from when the
    pedestrian came into view), keeps clear of everyone to 1 s after it."""
    on = contact_onsets(log)
    robot = make_robot(sc.robot.model)
    for i in np.flatnonzero(~on.appeared_near & (on.cause != CAUSES.index("pedestrian"))):
        onset_s = float(on.time_s[i] - log.time_s[0])
        ped, seen_within = int(on.ped[i]), sc.sensing_radius_m
        if contact_avoidable(log, robot, onset_s, ped=ped, sensing_radius_m=seen_within).avoidable:
            return 1.0
    return 0.0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", help="ETH/UCY folder (default $SIMCROWD_DATA)")
    ap.add_argument("--tag", help="every shipped scenario with this tag (default: every shipped scenario)")
    ap.add_argument("--scenario", action="append", help="these scenarios, by name or path (repeatable)")
    ap.add_argument(
        "--planner", action="append", help=f"NAME[:KEY=VALUE,...][@PREDICTOR] (default {', '.join(PLANNERS)})"
    )
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--option", action="append", default=[], help="KEY=VALUE for every planner run")
    ap.add_argument("--held-out", action="store_true", help="the recorded scenarios at other moments")
    ap.add_argument("--offsets", type=float, nargs="+", default=[-30.0, 30.0], help="held-out shifts, s")
    ap.add_argument("--workers", type=int, default=min(2, os.cpu_count() or 1))
    args = ap.parse_args()
    planners = args.planner or list(PLANNERS)
    if args.scenario:
        scenarios = [load_scenario(n) for n in args.scenario]
    else:
        scenarios = list_scenarios(args.tag)
    if args.held_out:
        scenarios = held_out(scenarios, args.offsets)
    options = option_texts(args.option)
    for p in planners:  # a bad option is refused before any episode runs
        spec_and_predictor(p, options)
    tasks = [(p, sc, seed, args.data, options) for p in planners for sc in scenarios for seed in args.seeds]
    t_start = time.perf_counter()
    with concurrent.futures.ProcessPoolExecutor(args.workers) as pool:
        results = list(tqdm(pool.map(episode, tasks, chunksize=1), total=len(tasks), desc="episodes"))
    rows: dict[tuple[str, str], list[dict[str, float]]] = collections.defaultdict(list)
    steps: dict[tuple[str, str], list[np.ndarray]] = collections.defaultdict(list)
    skipped = [r for r in results if isinstance(r, str)]
    for (planner, sc, _, _, _), result in zip(tasks, results, strict=True):
        if isinstance(result, str):
            continue
        metrics, st = result
        reactive = "reactive" if group(sc) != "blind replay" else "blind replay"
        for key in ((group(sc), planner), (f"all {reactive}", planner)):
            rows[key].append(metrics)
            steps[key].append(st)

    def mean(ms: list[dict[str, float]], key: str) -> float:
        if key == "path_length_ratio":  # over successes: a timed-out robot drove a short path
            ms = [m for m in ms if m["success"] == 1.0]
        v = np.array([m[key] for m in ms], dtype=np.float64)
        v = v[np.isfinite(v)]
        return float(v.mean()) if len(v) else math.nan

    print(
        f"{len(scenarios)} scenarios{' (held out)' if args.held_out else ''}; seeds {args.seeds}; "
        f"options {options or 'none'}; {time.perf_counter() - t_start:.0f} s on {args.workers} workers"
    )
    for reason in skipped:
        print(f"skipped (cannot start): {reason}")
    print()
    print(
        "| group | planner | episodes | success | collision | robot-caused | avoidable | path ratio "
        "| min dist m | solve p50 / p99 ms | fallback | infeasible | evade | homotopy switch "
        "| cc violation (delta) |"
    )
    print("|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    order = [*GROUPS, "all reactive", "all blind replay"]
    for key in sorted(rows, key=lambda k: (order.index(k[0]), planners.index(k[1]))):
        ms, st = rows[key], np.concatenate(steps[key])
        p50, p99 = np.percentile(st[:, 0], [50, 99]) if len(st) else (math.nan, math.nan)
        frac = st[:, 1:].mean(0) if len(st) else np.full(4, math.nan)
        blind = [m["avoidable_robot_caused"] for m in ms if "avoidable_robot_caused" in m]
        avoidable = f"{np.mean(blind):.2f}" if len(blind) == len(ms) else "-"
        print(
            f"| {key[0]} | {key[1]} | {len(ms)} | {mean(ms, 'success'):.2f} | {mean(ms, 'collision'):.2f} "
            f"| {mean(ms, 'collision_robot_caused'):.2f} | {avoidable} | {mean(ms, 'path_length_ratio'):.2f} "
            f"| {np.min([m['min_distance_m'] for m in ms]):.2f} | {p50:.2f} / {p99:.2f} "
            f"| {frac[0]:.3f} | {frac[1]:.3f} | {frac[2]:.3f} | {frac[3]:.3f} "
            f"| {mean(ms, 'cc_violation_rate'):.4f} ({mean(ms, 'cc_nominal_delta'):.2f}) |"
        )


if __name__ == "__main__":
    main()
