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
    KRETZ_JS,
    SEYFRIED_JS,
    TOLERANCE,
    WIDTHS_M,
    pedestrian_dynamics,
    plot_dynamics,
)


def _pct(x: float) -> str:
    return "–" if not math.isfinite(x) else f"{x:+.0%}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--density", type=float, action="append", help="ped/m^2, repeatable (default 0.25-3)")
    ap.add_argument(
        "--width", type=float, action="append", help="bottleneck width m, repeatable (default 0.8-2)"
    )
    ap.add_argument("--seeds", type=int, default=1, help="seeds per setting (default 1)")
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
        seeds=range(args.seeds),
        corridor_measure_s=args.measure_s,
        corridor_warmup_s=args.warmup_s,
    )
    wall = time.perf_counter() - t0
    corr, neck = res["corridor"], res["bottleneck"]
    fd = ["| density set (ped/m²) | measured (ped/m²) | speed (m/s) | Weidmann (m/s) | error | "
          "preferred (m/s) | wall push (m) |", "|---:|---:|---:|---:|---:|---:|---:|"]  # fmt: skip
    for r in corr:
        fd.append(
            f"| {r['density']:.2f} | {r['measured_density']:.2f} | {r['speed_m_s']:.2f} | "
            f"{r['weidmann_m_s']:.2f} | {_pct(r['rel_error'])} | {r['pref_speed_m_s']:.2f} | "
            f"{r['wall_push_m']:.3f} |"
        )
    bn = ["| width (m) | passed | J (ped/s) | J_s (ped/(m s)) | Seyfried J_s | error | wall push (m) |",
          "|---:|---:|---:|---:|---:|---:|---:|"]  # fmt: skip
    for r in neck:
        covered = bool(r["covered"])
        bn.append(
            f"| {r['width_m']:.2f} | {r['passed']:.0f} | {r['flow_per_s']:.2f} | {r['specific_flow']:.2f} | "
            f"{f'{SEYFRIED_JS:.1f}' if covered else '–'} | {_pct(r['rel_error']) if covered else '–'} | "
            f"{r['wall_push_m']:.3f} |"
        )
    fd_in = [r for r in corr if abs(r["rel_error"]) <= TOLERANCE]
    bn_cov = [r for r in neck if r["covered"]]
    bn_in = [r for r in bn_cov if abs(r["rel_error"]) <= TOLERANCE]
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
            "m/s, at the measured density. Wall push: the harness's mean correction per pedestrian and "
            "tick that keeps people out of the walls while the crowd does not see them.",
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
            f"Within {TOLERANCE:.0%} of Seyfried et al.: {len(bn_in)} of {len(bn_cov)} widths they cover.",
            "## What falls short, and why",
            "The corridor's speed hardly falls with density: ORCA's velocity obstacles depend only on the "
            "relative velocity, so a walker may follow one ahead at its own speed at any spacing. The "
            "crowd slows only where faster walkers are held behind slower ones, so its speed falls by a "
            "fifth or so up to 3 ped/m² instead of toward zero. People need more room per step the "
            "faster they walk (the headway grows with speed, Seyfried et al., J. Stat. Mech. 2005, "
            "P10002), which no part of the crowd models. At the lowest density the gap is the free "
            "speed: the recorded walkers' preferred speeds average below Weidmann's 1.34 m/s. The "
            "bottleneck flows land in the band over the widths it covers (0.8 m at its edge), but grow "
            "less than linearly from 0.8 to 1.2 m, where Seyfried et al. measured linear growth.",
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
