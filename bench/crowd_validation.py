"""The simulated crowd against the recordings: the table of ``simcrowd crowd validate`` with the
issue's targets checked, and the histograms as a plot.

Every held-out ETH/UCY test scene is simulated whole by each crowd model (leave-one-out weights),
from each pedestrian's first 8 recorded steps toward its recorded exit; see
``simcrowd/crowd/validation.py`` for the metrics.

    python bench/crowd_validation.py --data ../shared/data/eth_ucy --plot docs/crowd-validation.png
"""

from __future__ import annotations

import simcrowd  # noqa: F401  # first: numpy and torch load with its AVX2 kernels (simcrowd/kernels.py)

# isort: split
import argparse
import json
import time

import torch

from simcrowd.crowd.validation import TEST_SCENES, format_table, plot, validate
from simcrowd.scenario import CROWD_MODELS


def targets(rows: dict[str, dict[str, float]]) -> list[tuple[str, bool, str]]:
    """The issue's targets for the reactive crowd: (what, met, the figures)."""
    rec, r, sp = rows["recorded"], rows["reactive"], rows["social-pec"]
    out = []
    for k in ("pairs_within_0.6m", "encounters_reaching_0.6m"):
        rel = r[k] / rec[k] - 1
        out.append(
            (f"{k} within 30 % of the recording", abs(rel) <= 0.3, f"{r[k]:.3f} vs {rec[k]:.3f} ({rel:+.0%})")
        )
    k = "standing_contact"
    out.append((f"{k} at or below the recording", r[k] <= rec[k], f"{r[k]:.3f} vs {rec[k]:.3f}"))
    out.append(("speed_w1_m_s at most 0.1", r["speed_w1_m_s"] <= 0.1, f"{r['speed_w1_m_s']:.3f}"))
    for k in ("ade_m", "fde_m"):
        out.append((f"{k} at most 10 % above social-pec", r[k] <= 1.1 * sp[k], f"{r[k]:.3f} vs {sp[k]:.3f}"))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", help="ETH/UCY folder (default: $SIMCROWD_DATA)")
    ap.add_argument("--plot", help="write the histograms here (.png)")
    ap.add_argument("--json", help="write the whole result here (.json)")
    args = ap.parse_args()
    torch.set_num_threads(1)
    t0 = time.perf_counter()
    res = validate(data_dir=args.data, scenes=TEST_SCENES, models=CROWD_MODELS, progress=True)
    print(f"held-out scenes: {', '.join(TEST_SCENES)}; {time.perf_counter() - t0:.0f} s, 1 thread")
    print(format_table(res))
    print()
    for what, ok, fig in targets(res["models"]):
        print(f"  {'met   ' if ok else 'MISSED'}  {what}: {fig}")
    print()
    print("per scene (reactive / recorded):")
    for scene, rows in res["scenes"].items():
        cells = [f"{k} {rows['reactive'][k]:.3f}/{rows['recorded'][k]:.3f}" for k in
                 ("pairs_within_0.6m", "encounters_reaching_0.6m", "standing_contact")]  # fmt: skip
        print(f"  {scene:14s} " + "  ".join(cells) + f"  speed_w1 {rows['reactive']['speed_w1_m_s']:.3f}")
    if args.plot:
        plot(res, args.plot)
        print(f"plot: {args.plot}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({k: v for k, v in res.items() if k != "histograms"}, f, indent=2)


if __name__ == "__main__":
    main()
