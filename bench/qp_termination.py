"""Two settings of one MPC option in closed loop, paired on the benchmark suite: OSQP's duality-gap
termination test on and off (``qp_dualgap``, the default study), or OSQP against HPIPM
(``qp_solver``, ``--study simcrowd/scenarios/studies/qp-solvers.toml``). Does the other setting keep
the MPC's plans as good, and how fast is it?

Runs the study (the benchmark suite, 275 distinct episodes: blind replay, hand-over, Social-PEC
windows, synthetic and structured scenes; CV forecasts, seed 0; the option at today's default and
at the study's other value) through ``run_batch`` and reports, per group and over all, paired on the
same episodes:

- the headline success (reached the goal with no contact the robot caused, or for a blind replay
  none it could have avoided) and the robot-caused contact rate: the difference other minus
  today's, its bootstrap interval and Wilcoxon's p (Holm over the table's tests). Issue 35's bar:
  closed-loop quality within the paired intervals of today's MPC, so each interval should hold 0;
- the solve time per control step: the median over episodes of each episode's median and 99th
  percentile (one thread per worker).

    python bench/qp_termination.py --workers 2 --page docs/results/qp-termination.md
    python bench/qp_termination.py --workers 2 --study simcrowd/scenarios/studies/qp-solvers.toml \
        --out runs/bench/qp-solvers --page docs/results/qp-solvers-closed-loop.md
"""

from __future__ import annotations

import simcrowd  # noqa: F401  # first: numpy and torch load with its AVX2 kernels (simcrowd/core/kernels.py)

# isort: split
import argparse
from collections import defaultdict
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from study_bench import add_study_args, group_of, stored_note, study_rows

STUDY = Path(__file__).resolve().parents[1] / "simcrowd" / "scenarios" / "studies" / "qp-termination.toml"
GROUPS = ("replay", "handover", "window", "synthetic", "structured", "all")
GROUP_LABEL = {
    "replay": "blind replay",
    "handover": "hand-over",
    "window": "Social-PEC windows",
    "synthetic": "synthetic",
    "structured": "structured",
    "all": "all",
}
QUALITY = ("headline_success", "collision_robot_caused")
TIMES = ("solve_time_p50_ms", "solve_time_p99_ms")


# Each option a study may vary: its page's title and what its two settings are (today's first).
SETTINGS = {
    "qp_dualgap": (
        "OSQP termination in closed loop",
        "OSQP's duality-gap termination test on (`qp_dualgap = true`, today's default and OSQP 1.x's) "
        "and off (the residual tests alone, as OSQP 0.6 stopped)",
    ),
    "qp_solver": (
        "OSQP and HPIPM in closed loop",
        "OSQP (`qp_solver = \"osqp\"`, today's default, warm started from the last plan's duals) and "
        'HPIPM (`qp_solver = "hpipm"`, the same QP laid out stage by stage, a structure-exploiting '
        "interior-point solver)",
    ),
}


def by_setting(
    rows: Sequence[Mapping[str, Any]],
) -> tuple[str, tuple[Any, Any], dict[Any, dict[tuple[str, int], dict[str, float]]]]:
    """The MPC option the study varies, its two values (today's default first) and the newest
    distinct episodes' values by value and (scenario, seed)."""
    from simcrowd.core.stats import distinct_episodes
    from simcrowd.simulation.planners.mpc.model import MPCConfig
    from simcrowd.tooling.report import episode_values, latest

    newest, _ = latest(rows)
    distinct, _ = distinct_episodes(newest)
    today = MPCConfig()
    seen: dict[str, set[Any]] = defaultdict(set)
    for r in distinct:
        options = dict(r["options"])
        for key in set(options) & set(SETTINGS):
            seen[key].add(options[key])
    varied = [k for k, v in seen.items() if len(v | {getattr(today, k)}) > 1]
    if len(varied) != 1:
        raise SystemExit(f"expected a study varying one of {', '.join(SETTINGS)}, found {varied or 'none'}")
    key = varied[0]
    default = getattr(today, key)
    (other,) = seen[key] - {default}
    out: dict[Any, dict[tuple[str, int], dict[str, float]]] = defaultdict(dict)
    for r in distinct:
        value = dict(r["options"]).get(key, default)
        out[value][(str(r["scenario"]), int(r["seed"]))] = episode_values(r)
    return key, (default, other), out


def tables(
    values: Mapping[Any, Mapping[tuple[str, int], Mapping[str, float]]], settings: tuple[Any, Any], key: str
) -> tuple[str, str, list[dict]]:
    """The paired quality table, the solve-time table and their rows: ``settings`` (today's, the
    other) of option ``key``."""
    from simcrowd.core.stats import holm, paired

    base, alt = values.get(settings[0], {}), values.get(settings[1], {})
    a, b = (f"{key} = {str(v).lower()}" for v in settings)
    tests = []
    for group in GROUPS:
        keys = [k for k in base if k in alt and (group == "all" or group_of(k[0]) == group)]
        if not keys:
            continue
        for metric in QUALITY:
            res = paired({k: base[k][metric] for k in keys}, {k: alt[k][metric] for k in keys})
            tests.append((group, metric, res))
    adjusted = holm([t[2].p for t in tests])
    quality = [
        f"| group | metric | n | {a} (today) | {b} | difference [95 % CI] | Holm p | interval holds 0 |",
        "|---|---|---:|---:|---:|---|---:|---|",
    ]
    rows = []
    for (group, metric, res), p in zip(tests, adjusted, strict=True):
        holds = bool(res.n >= 2 and res.lo <= 0.0 <= res.hi)
        quality.append(
            f"| {GROUP_LABEL[group]} | `{metric}` | {res.n} | {res.mean_a:.3f} | {res.mean_b:.3f} | "
            f"{res.diff:+.3f} [{res.lo:+.3f}, {res.hi:+.3f}] | {p:.2g} | {'yes' if holds else 'no'} |"
        )
        rows.append(dict(group=group, metric=metric, n=res.n, today=res.mean_a, other=res.mean_b,
                         diff=res.diff, lo=res.lo, hi=res.hi, holm_p=p, holds_0=holds))  # fmt: skip
    times = [
        f"| group | episodes | p50 {a} (ms) | p50 {b} (ms) | ratio (today / other) | p99 {a} (ms) | "
        f"p99 {b} (ms) |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    for group in GROUPS:
        keys = [k for k in base if k in alt and (group == "all" or group_of(k[0]) == group)]
        if not keys:
            continue
        med = {
            (t, s): float(np.nanmedian([v[k][t] for k in keys]))
            for t in TIMES
            for s, v in (("today", base), ("other", alt))
        }
        p50, p99 = ((med[(t, "today")], med[(t, "other")]) for t in TIMES)
        times.append(
            f"| {GROUP_LABEL[group]} | {len(keys)} | {p50[0]:.2f} | {p50[1]:.2f} | {p50[0] / p50[1]:.2f}x | "
            f"{p99[0]:.1f} | {p99[1]:.1f} |"
        )
        rows.append({"group": group, "episodes": len(keys), **{f"{t}_{s}": v for (t, s), v in med.items()}})
    return "\n".join(quality), "\n".join(times), rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    add_study_args(ap, study=STUDY, out="runs/bench/qp-termination")
    args = ap.parse_args()
    key, settings, values = by_setting(study_rows(args))
    quality, times, rows = tables(values, settings, key)
    print(quality, "\n", times, sep="\n")
    if args.page:
        from docs_page import write

        body = stored_note(args) + (
            f"The study `{Path(args.study).name}`: the MPC (2 homotopy candidates, CV forecasts) with "
            f"{SETTINGS[key][1]}, on the same distinct episodes (a blind replay plays out the same under "
            "any seed, so it is one episode).\n\n"
            "## Closed-loop quality, paired\n\n"
            "Headline success (reached the goal without a contact the robot caused; for a blind replay "
            "without one it could have avoided) and the robot-caused contact rate; the difference "
            "(the second setting minus today's) over the same episodes, its bootstrap 95 % interval and "
            "Wilcoxon's p, Holm over the table. The bar (issue 35): within the paired intervals of "
            "today's MPC, so every interval holds 0.\n\n" + quality + "\n\n## Solve time per control step\n\n"
            "The median over episodes of each episode's median and 99th percentile solve time (wall "
            "clock, data building included; one thread per worker, both settings in the same batch).\n\n"
            + times
            + "\n"
        )
        print(f"page: {write(args.page, SETTINGS[key][0], body, {'rows': rows})}")


if __name__ == "__main__":
    main()
