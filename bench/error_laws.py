"""Error laws on the ETH/UCY test folds: do Social-PEC's regions hold what their level says?

Runs ``simcrowd.prediction.evaluation.evaluate`` (Social-PEC with each fold's shipped weights, 20
samples, the leave-one-out test splits) and reports, per forecast form (deterministic, sampled) and
error law (Gaussian, Student-t, conformal; the K-sample mixture for the sampled form), the coverage
of the regions at 50, 80, 90, 95 and 99 % per fold, the worst deviation from nominal over steps,
levels and folds, and the NLL. Targets (issue "uncertainty in the loop"): within 3 points of nominal
at every level, step and fold; NLL no worse than the calibrated Gaussian's; best-of-20 ADE/FDE
unchanged (0.29/0.51).

    python bench/error_laws.py --page docs/results/error-laws.md --plot docs/results/error-laws.png
"""

from __future__ import annotations

import simcrowd  # noqa: F401  # first: numpy and torch load with its AVX2 kernels (simcrowd/core/kernels.py)

# isort: split
import argparse
import os

import numpy as np
import torch

TOLERANCE_PT = 3.0


def validation_picks(folds: tuple[str, ...]) -> str:
    """A table of each fold's validation NLL per law and form, and the law of least NLL."""
    from simcrowd.prediction.predictors.checkpoint import read_checkpoint
    from simcrowd.prediction.predictors.weights import shipped_weights

    lines = ["| fold | form | Gaussian | Student-t | mixture | picked |", "|---|---|---|---|---|---|"]
    for fold in folds:
        laws = read_checkpoint(shipped_weights(fold))[1]["cov_calibration"]["laws"]
        for form in ("deterministic", "sampled"):
            nll = laws[form]["validation_nll"]
            cells = " | ".join(
                f"{nll[k]:.2f}" if k in nll else "n/a" for k in ("gaussian", "student_t", "mixture")
            )
            lines.append(f"| {fold} | {form} | {cells} | {laws[form]['best_by_likelihood']} |")
    return "\n".join(lines)


def step_choice(per: dict, folds: tuple[str, ...], default: float) -> tuple[str, list[dict]]:
    """The adaptive regions' worst deviation per fold (over forms and laws) at each step of the sweep,
    and for each fold the step picked on the other four (least worst deviation over them)."""
    worst: dict[str, dict[str, float]] = {}
    for fold in folds:
        rows = [
            r["worst_dev_pt_at_step"]
            for form in per[fold]["regions"].values()
            if form is not None
            for r in form.values()
            if "worst_dev_pt_at_step" in r
        ]
        worst[fold] = {s: max(r[s] for r in rows) for s in rows[0]}
    steps = list(worst[folds[0]])
    lines = [
        "| step | " + " | ".join(folds) + " | worst |",
        "|---:|" + "---:|" * (len(folds) + 1),
    ]
    for s in steps:
        mark = " (default)" if float(s) == default else ""
        cells = " | ".join(f"{worst[f][s]:.1f}" for f in folds)
        lines.append(f"| {s}{mark} | {cells} | {max(worst[f][s] for f in folds):.1f} |")
    picks = []
    for fold in folds:
        others = [f for f in folds if f != fold]
        best = min(steps, key=lambda s: max(worst[f][s] for f in others))
        picks.append(
            {
                "held_out": fold,
                "picked": float(best),
                "others_worst_pt": max(worst[f][best] for f in others),
                "held_out_worst_pt": worst[fold][best],
            }
        )
    lines += [
        "",
        "| held-out fold | step picked on the other four | their worst (pt) | held-out worst (pt) |",
        "|---|---:|---:|---:|",
    ]
    lines += [
        f"| {p['held_out']} | {p['picked']:g} | {p['others_worst_pt']:.1f} | {p['held_out_worst_pt']:.1f} |"
        for p in picks
    ]
    return "\n".join(lines), picks


def sampling_floor(
    per: dict, folds: tuple[str, ...], levels: list[float], horizon: int, seed: int = 0
) -> dict[str, float]:
    """Per fold, the median worst deviation (points, over the ``horizon`` steps and the levels) of a
    law that is exactly right, from the sampling of as many independent pedestrians per step as the
    fold has: what the 3-point target asks of a fold of that size."""
    rng = np.random.default_rng(seed)
    out = {}
    for fold in folds:
        n, h = int(per[fold]["n_peds"]), horizon
        worst = [
            np.abs(
                100 * (rng.random((n, h))[..., None] <= np.asarray(levels)).mean(0) - 100 * np.asarray(levels)
            ).max()
            for _ in range(200)
        ]
        out[fold] = float(np.median(worst))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", default=os.environ.get("SIMCROWD_DATA"), help="the ETH/UCY folder")
    ap.add_argument("--page", help="write the docs page (markdown, with its JSON beside)")
    ap.add_argument("--plot", help="write the regions' reliability plot (PNG)")
    args = ap.parse_args()
    torch.set_num_threads(1)

    from simcrowd.prediction.data import FOLDS
    from simcrowd.prediction.evaluation import evaluate, plot_regions

    result = evaluate(args.data, predictors=["social-pec"], n_samples=20, progress=True)
    per = result["results"]["social-pec"]
    levels = result["protocol"]["region_levels"]
    head = "| form | law | fold | " + " | ".join(f"{100 * p:g} %" for p in levels) + " | worst (pt) | NLL |"
    lines = [head, "|---" * (len(levels) + 5) + "|"]
    summary = []
    for form in ("deterministic", "sampled"):
        for law in result["regions"]["social-pec"][form]:
            for fold in (*FOLDS, "mean"):
                r = (
                    result["regions"]["social-pec"][form][law]
                    if fold == "mean"
                    else per[fold]["regions"][form][law]
                )
                cover = np.asarray(r["cover_pct"])  # (H, L)
                nll = "n/a" if r["nll"] is None else f"{np.mean(r['nll']):.2f}"
                cells = " | ".join(
                    f"{lo:.0f}-{hi:.0f}" for lo, hi in zip(cover.min(0), cover.max(0), strict=True)
                )
                name = f"**{fold}**" if fold == "mean" else fold
                lines.append(f"| {form} | {law} | {name} | {cells} | {r['worst_dev_pt']:.1f} | {nll} |")
            s = result["regions"]["social-pec"][form][law]
            summary.append(
                {
                    "form": form,
                    "law": law,
                    "worst_dev_pt": s["worst_dev_pt"],
                    "nll": None if s["nll"] is None else float(np.mean(s["nll"])),
                    "met": s["worst_dev_pt"] <= TOLERANCE_PT,
                }
            )
    table = "\n".join(lines)
    picks = validation_picks(FOLDS)
    avg = per["average"]
    verdict = [
        "| form | law | worst deviation (pt) | within 3 pt | NLL | NLL vs Gaussian |",
        "|---|---|---|---|---|---|",
    ]
    for s in summary:
        g = next(x for x in summary if x["form"] == s["form"] and x["law"] == "gaussian")
        rel = "" if s["nll"] is None else f"{s['nll'] - g['nll']:+.2f}"
        nll = "n/a (no density)" if s["nll"] is None else f"{s['nll']:.2f}"
        verdict.append(
            f"| {s['form']} | {s['law']} | {s['worst_dev_pt']:.1f} | {'yes' if s['met'] else 'no'} | "
            f"{nll} | {rel} |"
        )
    from simcrowd.prediction.evaluation import ADAPTIVE_STEP

    steps, step_picks = step_choice(per, FOLDS, ADAPTIVE_STEP)
    floor = sampling_floor(per, FOLDS, levels, result["protocol"]["pred_len"])
    floor_line = ", ".join(f"{f} {floor[f]:.1f} pt ({per[f]['n_peds']} pedestrians)" for f in FOLDS)
    print(table, "", "\n".join(verdict), "", steps, "", "floor: " + floor_line, sep="\n")
    print(f"best-of-20 ADE/FDE per pedestrian, five-fold average: {avg['ade_ped']:.2f}/{avg['fde_ped']:.2f}")
    if args.plot:
        plot_regions(result, args.plot)
        print(f"plot: {args.plot}")
    if args.page:
        from docs_page import write

        body = (
            "Social-PEC with each fold's shipped weights on the leave-one-out test split (the error "
            "laws were fitted on that fold's validation split, never its test scene), 20 samples, seed 0. "
            "For each "
            "forecast form (deterministic: the mean rollout; sampled: the moment-matched Gaussian of 20 "
            "samples) and error law, the share of the truth inside the region at each level: the range over "
            "the 12 prediction steps per fold, and over the folds' means in the **mean** row. The mixture's "
            "regions (highest density, of the 20 samples each with its fitted spread) are estimated on 2000 "
            "evenly spread pedestrians per fold.\n\n"
            "Best-of-20 ADE/FDE per pedestrian, five-fold average: "
            f"**{avg['ade_ped']:.2f}/{avg['fde_ped']:.2f}** "
            "(the means and samples are the model's own; the laws change no position).\n\n"
            "## Picked by validation likelihood\n\nEach fold's laws' NLL (nats per pedestrian-step) on "
            "the validation windows they were fitted on, from the checkpoint's header "
            "(`simcrowd predict calibrate --laws-only`); the conformal law has no density.\n\n"
            + picks
            + "\n\n## Verdict\n\nTarget: within 3 points of nominal at every level, step and fold, with "
            "an NLL "
            "no worse than the calibrated Gaussian's.\n\n" + "\n".join(verdict) + "\n\n"
            "What the target asks of a fold of this size: a law exactly right, scored on as many "
            "independent pedestrians per step as the fold has, deviates by a median of "
            + floor_line
            + " over the 12 steps and 5 levels (200 draws). A fixed law cannot beat that; adaptive "
            "regions can, since each miss corrects the next.\n\n"
            "## Adaptive step\n\n"
            "The `<law> adaptive` rows move each region's log-scale by the step per pedestrian scored "
            "(`simcrowd.prediction.evaluation.ADAPTIVE_STEP`). Worst deviation (pt, over forms, laws, "
            "steps and levels) per fold at each step of the sweep; then, for each fold, the step picked "
            "on the other four and how it holds on the one left out.\n\n" + steps + "\n\n"
            "## Per fold\n\n" + table + "\n\n![regions](error-laws.png)\n"
        )
        data = {
            "summary": summary,
            "ade_fde": [avg["ade_ped"], avg["fde_ped"]],
            "regions": result["regions"],
            "adaptive_step": ADAPTIVE_STEP,
            "step_picks": step_picks,
            "sampling_floor_pt": floor,
        }
        print(f"page: {write(args.page, 'Error laws: regions at any level on the test folds', body, data)}")


if __name__ == "__main__":
    main()
