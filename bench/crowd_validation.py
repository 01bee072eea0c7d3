"""The simulated crowd against the recordings: the tables of ``simcrowd crowd validate`` with the
targets checked, written as a docs page, and the histograms as a plot.

Every held-out ETH/UCY test scene is simulated whole by each crowd model (leave-one-out weights),
from each pedestrian's first 8 recorded steps on (the reactive crowd heading for its recorded
position 2 s on); then a scripted robot walks straight through the synthetic and Social-PEC-window
scenes (``--robot-seeds`` seeds each) for herding, passing behind, and the synthetic crowds' own
statistics; the herding, passing-behind and synthetic head-on targets are checked again at
``--other-seeds`` further seeds. The synthetic scenes held to the recordings' head-on passes are the
corridor and meeting-groups: crossing-groups' two groups cross the robot's path 5.3 m apart, so
nobody meets anyone head-on there. See ``simcrowd/simulation/crowd/validation.py`` and
``simcrowd/simulation/encounters.py`` for the measures.

    python bench/crowd_validation.py --data ../shared/data/eth_ucy --plot docs/results/crowd-validation.png \\
        --page docs/results/crowd-validation.md
"""

from __future__ import annotations

import simcrowd  # noqa: F401  # first: numpy and torch load with its AVX2 kernels (simcrowd/core/kernels.py)

# isort: split
import argparse
import json
import math
import time
from pathlib import Path

import torch
from docs_page import targets_data, targets_md, write

from simcrowd.simulation.crowd.validation import (
    METRICS,
    ROBOT_METRICS,
    ROBOT_SCENARIOS,
    TEST_SCENES,
    plot,
    validate,
    validate_robot,
)
from simcrowd.simulation.scenario import CROWD_MODELS

HERDING_MAX = 0.01
SYNTHETIC_HELD = ("corridor", "meeting-groups")  # the issue holds these synthetic scenes to the recordings


def _rel(a: float, b: float) -> float:
    return a / b - 1 if b else math.nan


def targets(
    rows: dict[str, dict[str, float]], robot: dict[str, dict[str, float]]
) -> list[tuple[str, bool, str]]:
    """The targets for the reactive crowd: (what, met, the figures)."""
    rec, r, sp = rows["recorded"], rows["reactive"], rows["social-pec"]
    out = []
    for k in ("pairs_within_0.6m", "encounters_reaching_0.6m", "head_on_below_0.6m"):
        rel = _rel(r[k], rec[k])
        out.append(
            (f"{k} within 30 % of the recording", abs(rel) <= 0.3, f"{r[k]:.3f} vs {rec[k]:.3f} ({rel:+.0%})")
        )
    k = "head_on_median_m"
    out.append(
        (f"{k} within 0.15 m of the recording", abs(r[k] - rec[k]) <= 0.15, f"{r[k]:.3f} vs {rec[k]:.3f}")
    )
    k = "standing_contact"
    out.append((f"{k} at or below the recording", r[k] <= rec[k], f"{r[k]:.3f} vs {rec[k]:.3f}"))
    out.append(("speed_w1_m_s at most 0.1", r["speed_w1_m_s"] <= 0.1, f"{r['speed_w1_m_s']:.3f}"))
    for k in ("ade_m", "fde_m"):
        out.append((f"{k} at most 10 % above social-pec", r[k] <= 1.1 * sp[k], f"{r[k]:.3f} vs {sp[k]:.3f}"))
    return out + synthetic_targets(robot, rec, "") + robot_targets(robot, "")


def synthetic_targets(
    robot: dict[str, dict[str, float]], rec: dict[str, float], where: str
) -> list[tuple[str, bool, str]]:
    """The head-on passes of the SYNTHETIC_HELD robot walks against the recordings' ``rec``."""
    out = []
    for name in SYNTHETIC_HELD:
        s = robot.get(name)
        if s is None:
            continue
        if s["head_on_encounters"] == 0:
            what = f"{name}: head-on passes like the recordings{where}"
            out.append((what, False, "no head-on encounter to measure"))
            continue
        share, med = s["head_on_below_0.6m"], s["head_on_median_m"]
        ok = abs(_rel(share, rec["head_on_below_0.6m"])) <= 0.3 and abs(med - rec["head_on_median_m"]) <= 0.15
        out.append((f"{name}: head-on share within 30 %, median within 0.15 m{where}", ok,
                    f"{share:.3f} / {med:.2f} m over {s['head_on_encounters']:.0f} encounters"))  # fmt: skip
    return out


def robot_targets(robot: dict[str, dict[str, float]], where: str) -> list[tuple[str, bool, str]]:
    """Herding and passing behind over the robot walks ``robot`` (pooled), ``where`` naming them."""
    a = robot["all"]
    herd = a["herded_share"]
    return [
        (f"herded at most {HERDING_MAX:.0%} of the people near the robot{where}", herd <= HERDING_MAX,
         f"{herd:.3f} of {a['near']:.0f}"),
        (f"most walkers crossing the robot's path pass behind it{where}", a["pass_behind_share"] > 0.5,
         f"{a['pass_behind_share']:.3f} of {a['crossings']:.0f} crossings"),
    ]  # fmt: skip


def _table(rows: dict[str, dict[str, float]], keys: tuple[str, ...], first: str) -> str:
    lines = [f"| {first} | " + " | ".join(keys) + " |", "|---|" + "---:|" * len(keys)]
    for name, r in rows.items():
        cells = ["–" if not math.isfinite(r[k]) else f"{r[k]:.3f}" for k in keys]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", help="ETH/UCY folder (default: $SIMCROWD_DATA)")
    ap.add_argument("--plot", help="write the histograms here (.png)")
    ap.add_argument("--json", help="write the whole result here (.json)")
    ap.add_argument("--page", help="write the tables here (.md)")
    ap.add_argument("--robot-seeds", type=int, default=5, help="seeds per robot-walk scene (default 5)")
    ap.add_argument(
        "--other-seeds",
        type=int,
        default=10,
        help="the robot walks again at this many further seeds, beyond the page's (default 10)",
    )
    ap.add_argument("--scene", action="append", help="held-out scenes (repeatable; default every test scene)")
    ap.add_argument(
        "--robot-scenario",
        action="append",
        help="robot-walk scenarios (repeatable; default the shipped ones)",
    )
    args = ap.parse_args()
    if (
        args.json
        and args.page
        and Path(args.json).resolve() == Path(args.page).with_suffix(".json").resolve()
    ):
        ap.error(f"--json {args.json}: the page's own JSON goes there; name another file")
    torch.set_num_threads(1)
    scenes, walks = args.scene or list(TEST_SCENES), args.robot_scenario or list(ROBOT_SCENARIOS)
    t0 = time.perf_counter()
    res = validate(data_dir=args.data, scenes=scenes, models=CROWD_MODELS, progress=True)
    robot = validate_robot(scenarios=walks, seeds=range(args.robot_seeds), data_dir=args.data, progress=True)
    other_seeds = range(args.robot_seeds, args.robot_seeds + args.other_seeds)
    other = (
        validate_robot(scenarios=walks, seeds=other_seeds, data_dir=args.data, progress=True)
        if args.other_seeds
        else {}
    )
    wall = time.perf_counter() - t0
    a, b = other_seeds.start, other_seeds.stop - 1
    seeds_other = f"seeds {a} to {b}" if b > a else f"seed {a}"
    checks = targets(res["models"], robot)
    if args.other_seeds:
        where = f" ({seeds_other})"
        checks += synthetic_targets(other, res["models"]["recorded"], where) + robot_targets(other, where)
    per_scene = {f"{s} {m}": rows[m] for s, rows in res["scenes"].items() for m in ("recorded", "reactive")}
    body = "\n\n".join(
        [
            f"Held-out scenes: {', '.join(scenes)}, each simulated whole by each crowd model; "
            f"robot walks: {', '.join(walks)}, {args.robot_seeds} seeds each; {wall:.0f} s on "
            "one thread.",
            "## Crowd models against the recordings (pooled over the scenes)",
            _table(res["models"], METRICS, "model"),
            "## Per scene, reactive against recorded",
            _table(per_scene, METRICS, "scene"),
            "## A robot walking straight through the reactive crowd (scripted, 1 m/s, ignoring people)",
            "herded_share: of the people who came within 2 m of it, those carried over 0.5 m along its "
            "way beyond their robot-free path; pass_behind_share: of the walkers who met it on a crossing "
            "course, those who crossed its line behind it; the rest: the same crowd without the robot.",
            _table(robot, ROBOT_METRICS, "scenario"),
            *(
                [f"## The same walks at {seeds_other}", _table(other, ROBOT_METRICS, "scenario")]
                if args.other_seeds
                else []
            ),
            "## Targets",
            targets_md(checks),
        ]
    )
    print(body)
    if args.page:
        data = {
            "models": res["models"],
            "scenes": res["scenes"],
            "robot": robot,
            "robot_other_seeds": other,
            "targets": targets_data(checks),
        }
        print(f"page: {write(args.page, 'The simulated crowd against the recordings', body, data)}")
    if args.plot:
        plot(res, args.plot)
        print(f"plot: {args.plot}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({**{k: v for k, v in res.items() if k != "histograms"}, "robot": robot}, f, indent=2)


if __name__ == "__main__":
    main()
