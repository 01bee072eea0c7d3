"""The simulated crowd against pedestrian dynamics: speed against density in a periodic walled
corridor beside Weidmann's fundamental diagram, and the specific flow through bottlenecks of
several widths beside laboratory experiments; written as a docs page with a plot. See
``simcrowd/simulation/crowd/dynamics.py`` for the settings and the published figures.

    python bench/pedestrian_dynamics.py --page docs/results/pedestrian-dynamics.md \\
        --plot docs/results/pedestrian-dynamics.png
"""

from __future__ import annotations

import simcrowd  # noqa: F401  # first: numpy and torch load with its AVX2 kernels (simcrowd/core/kernels.py)

# isort: split
import argparse
import math
import time
from pathlib import Path

import torch
from docs_page import write

from simcrowd.prediction.predictors.registry import SocialPEC
from simcrowd.simulation.crowd.dynamics import (
    DENSITIES,
    DOOR_WIDTHS_M,
    JAM_RADIUS_M,
    KRETZ_JS,
    SEYFRIED_JS,
    TOLERANCE,
    WEIDMANN_RHO_MAX,
    WIDTHS_M,
    pedestrian_dynamics,
    plot_dynamics,
    seyfried_covers,
)
from simcrowd.simulation.crowd.people import HEADWAY_A_M, HEADWAY_B_S


def headway(speed_m_s: float) -> float:
    """The single-file headway at a walking speed (Seyfried et al. 2005), as the crowd caps it."""
    return HEADWAY_A_M + HEADWAY_B_S * speed_m_s


def _pct(x: float) -> str:
    return "–" if not math.isfinite(x) else f"{x:+.0%}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--density", type=float, action="append", help="ped/m^2, repeatable (default 0.25-3)")
    ap.add_argument(
        "--width", type=float, action="append", help="bottleneck width m, repeatable (default 0.8-2)"
    )
    ap.add_argument("--door", type=float, action="append", help="door width m, repeatable (default 1-1.6)")
    ap.add_argument("--seeds", type=int, default=1, help="seeds per setting (default 1)")
    ap.add_argument(
        "--door-seeds", type=int, default=8, help="seeds per door width (default 8: a door clears or jams)"
    )
    ap.add_argument("--warmup-s", type=float, default=20.0, help="corridor warm-up (default 20 s)")
    ap.add_argument("--measure-s", type=float, default=24.0, help="corridor measuring time (default 24 s)")
    ap.add_argument("--page", help="write the tables here (.md)")
    ap.add_argument("--plot", help="write the plot here (.png)")
    args = ap.parse_args()
    torch.set_num_threads(1)
    net = SocialPEC.load(fold="all").net
    densities, widths = args.density or list(DENSITIES), args.width or list(WIDTHS_M)
    t0 = time.perf_counter()
    res = pedestrian_dynamics(
        net=net,
        densities=densities,
        widths_m=widths,
        door_widths_m=args.door or list(DOOR_WIDTHS_M),
        seeds=range(args.seeds),
        door_seeds=range(args.door_seeds),
        corridor_measure_s=args.measure_s,
        corridor_warmup_s=args.warmup_s,
    )
    # The same crowd with the body Weidmann's jam density implies, where the misses are: a
    # sensitivity of the body size, not a change of the crowd.
    jam = pedestrian_dynamics(
        net=net,
        densities=[d for d in densities if d >= 1.0],
        widths_m=[b for b in widths if seyfried_covers(b)],
        door_widths_m=[],
        seeds=range(args.seeds),
        corridor_measure_s=args.measure_s,
        corridor_warmup_s=args.warmup_s,
        corridor_radius_m=JAM_RADIUS_M,
        bottleneck_radius_m=JAM_RADIUS_M,
    )
    res["jam_radius"] = jam["corridor"] + jam["bottleneck"]
    wall = time.perf_counter() - t0
    corr, neck = res["corridor"], res["bottleneck"]
    fd = ["| density set (ped/m²) | measured (ped/m²) | speed (m/s) | Weidmann (m/s) | error | "
          "preferred (m/s) | max overlap (m) |", "|---:|---:|---:|---:|---:|---:|---:|"]  # fmt: skip
    for r in corr:
        fd.append(
            f"| {r['density']:.2f} | {r['measured_density']:.2f} | {r['speed_m_s']:.2f} | "
            f"{r['weidmann_m_s']:.2f} | {_pct(r['rel_error'])} | {r['pref_speed_m_s']:.2f} | "
            f"{r['max_overlap_m']:.3f} |"
        )
    bn = ["| width (m) | passed | J (ped/s) | J_s (ped/(m s)) | Seyfried J_s | error "
          "| speed in the opening (m/s) | spacing (m) | headway at that speed (m) | max overlap (m) |",
          "|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]  # fmt: skip
    for r in neck:
        covered = bool(r["covered"])
        bn.append(
            f"| {r['width_m']:.2f} | {r['passed']:.0f} | {r['flow_per_s']:.2f} | {r['specific_flow']:.2f} | "
            f"{f'{SEYFRIED_JS:.1f}' if covered else '–'} | {_pct(r['rel_error']) if covered else '–'} | "
            f"{r['opening_speed_m_s']:.2f} | {r['passage_spacing_m']:.2f} | "
            f"{headway(r['opening_speed_m_s']):.2f} | {r['max_overlap_m']:.3f} |"
        )
    sens = ["| setting | default body (0.3 m) | jam-density body | published | error, jam-density body |",
            "|---|---:|---:|---:|---:|"]  # fmt: skip
    by_rho = {r["density"]: r for r in corr}
    by_width = {r["width_m"]: r for r in neck}
    for r in jam["corridor"]:
        sens.append(
            f"| corridor, {r['density']:.2f} ped/m², speed (m/s) | {by_rho[r['density']]['speed_m_s']:.2f} | "
            f"{r['speed_m_s']:.2f} | {r['weidmann_m_s']:.2f} | {_pct(r['rel_error'])} |"
        )
    for r in jam["bottleneck"]:
        sens.append(
            f"| bottleneck, {r['width_m']:.2f} m, J_s (ped/(m s)) | "
            f"{by_width[r['width_m']]['specific_flow']:.2f} | {r['specific_flow']:.2f} | {SEYFRIED_JS:.1f} | "
            f"{_pct(r['rel_error'])} |"
        )
    single = [r for r in neck if r["covered"]]
    jam_in = sum(abs(r["rel_error"]) <= TOLERANCE for r in jam["corridor"] + jam["bottleneck"])
    dw = ["| door width (m) | walkers | runs | reached the far side (mean) | runs all through | "
          "last arrival, runs all through (s) | max overlap (m) |",
          "|---:|---:|---:|---:|---:|---:|---:|"]  # fmt: skip
    for r in res["doorway"]:
        last = "–" if not math.isfinite(r["last_s"]) else f"{r['last_s']:.1f}"
        dw.append(
            f"| {r['width_m']:.2f} | {r['n_peds']:.0f} | {r['runs']:.0f} | {r['reached']:.1f} "
            f"({r['reached_share']:.0%}) | {r['all_through'] * r['runs']:.0f} | {last} | "
            f"{r['max_overlap_m']:.3f} |"
        )
    fd_in = [r for r in corr if abs(r["rel_error"]) <= TOLERANCE]
    bn_in = [r for r in single if abs(r["rel_error"]) <= TOLERANCE]
    body = "\n\n".join(
        [
            f"The reactive crowd (shipped weights, the mean of Social-PEC's forecast, no robot), "
            f"{args.seeds} seed(s) per setting, {wall:.0f} s on one thread. Preferred speeds are drawn "
            "from the ETH/UCY recordings; no crowd parameter is set for these comparisons.",
            "## Fundamental diagram",
            "Uni-directional flow in a periodic corridor 26 m x 4 m between walls (who leaves at one end "
            "enters at the other, and walkers near the seam see those across it); after "
            f"{args.warmup_s:g} s of warm-up, {args.measure_s:g} s measured in the middle 6 m: the mean "
            "speed along the corridor and the "
            "density there. Reference: Weidmann (1993), v(rho) = 1.34 (1 - exp(-1.913 (1/rho - 1/5.4))) "
            "m/s, at the measured density. Max overlap: the deepest any pedestrian was inside a wall (the "
            "crowd keeps clear of them itself).",
            "\n".join(fd),
            f"Within {TOLERANCE:.0%} of Weidmann: {len(fd_in)} of {len(corr)} densities.",
            "## Bottleneck",
            "A waiting crowd of 80 packed against the front wall of a room 8 m x 8 m, the opening in a "
            "0.4 m thick wall; flow counted at its far face between the 10th and the last-but-tenth "
            "passage. References: Seyfried et al., Transportation Science 43(3):395-406, 2009: flow "
            f"linear in the width over 0.8-1.2 m, J_s about {SEYFRIED_JS} ped/(m s) (a reading of their "
            "plot); Kretz, Grünebohm and Schreckenberg, J. Stat. Mech. (2006) P10014: J_s falling with "
            "the width while one person at a time passes, then constant, about "
            f"{KRETZ_JS[0]}-{KRETZ_JS[1]} ped/(m s) (readings of their plots, not checked against their "
            "tables). Widths beyond 1.2 m are outside Seyfried et al.'s range and held to no figure.",
            "\n".join(bn),
            f"Within {TOLERANCE:.0%} of Seyfried et al.: {len(bn_in)} of {len(single)} widths they cover.",
            "## Counter-flow through a door",
            "Six walkers on each side of a door in a wall across a hallway 10 m x 4 m, all heading at "
            f"once for the mirror image of their start on the other side, 40 s allowed, {args.door_seeds} "
            "seeds per width. A door "
            "narrower than two people abreast (1.2 m) is passed in single file: whoever is farther "
            "from it waits outside while someone coming the other way is in it or nearer "
            "(simcrowd/simulation/crowd/walls.py, yield_at_passages).",
            "\n".join(dw),
            "## Body size",
            f"The covered settings again with each pedestrian a disc of {JAM_RADIUS_M:.3f} m, the radius "
            f"whose hexagonal packing is Weidmann's jam density ({WEIDMANN_RHO_MAX:g} ped/m²; about half "
            "an adult's shoulder breadth), against the crowd's 0.3 m; nothing else changed. A "
            "sensitivity, not the crowd the other tables measure.",
            "\n".join(sens),
            "## What falls short, and why",
            "Each walker's speed toward the one ahead in its way is capped by the single-file headway "
            "relation d = 0.36 m + 1.06 s v (Seyfried et al., J. Stat. Mech. 2005, P10002), so the "
            "speed now falls with density. Where it misses Weidmann: at low density the recorded "
            "walkers' preferred speeds average below Weidmann's 1.34 m/s, and a walker held behind a "
            "slower one in its lane overtakes only where the lane beside is free. The bottleneck "
            "flows are a quarter to a half of the published ones, and at the narrow openings the "
            "bodies bound them: a disc of 0.3 m radius in a 0.8 m opening leaves its centre a 0.2 m "
            "band, so people pass in one lane, and the single-file headway bounds one lane's flow "
            "below 1 / 1.06 s = 0.94 ped/s at any speed (J_s 1.18 ped/(m s) at 0.8 m). People pass "
            "openings of 0.8-1.2 m in two staggered lanes (the zipper of Seyfried et al. 2009), which "
            "discs 0.6 m wide cannot. Without the headway cap, without the door rule, with ORCA alone "
            "or with a shorter avoidance horizon (0.5-1 s) the 0.8 m opening still gives 0.4-0.6 "
            "ped/(m s); the wider ones gain most without the cap (2.0 m: 1.5), which holds back anyone "
            "within a body radius of the walker's line while people pass staggered. The bottleneck "
            "is uni-directional, so the door rule does not "
            "act there. Counter-flow through a door one person wide alternates one by "
            "one or in short platoons, slower than a uni-directional flow through the same door.",
            "Through the covered openings successive passers walk "
            + ", ".join(
                f"{r['passage_spacing_m']:.2f} m apart at {r['opening_speed_m_s']:.2f} m/s "
                f"({r['width_m']:.1f} m: {r['passage_spacing_m'] / headway(r['opening_speed_m_s']):.1f} "
                "times the headway at that speed)"
                for r in single
            )
            + "; where that is well above 1, the opening is fed more slowly than the headway would let "
            "people follow each other through it"
            + f". With the body Weidmann's jam density implies {jam_in} of {len(sens) - 2} of the covered "
            "settings are within the tolerance (Body size).",
            "![speed against density; specific flow against width](pedestrian-dynamics.png)",
        ]
    )
    print(body)
    if args.page:
        print(f"page: {write(args.page, 'The simulated crowd against pedestrian dynamics', body, res)}")
    if args.plot:
        plot_dynamics(res, args.plot)
        print(f"plot: {args.plot}")
    elif args.page:
        plot_dynamics(res, Path(args.page).with_suffix(".png"))


if __name__ == "__main__":
    main()
