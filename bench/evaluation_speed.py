"""Speed of the leave-one-out evaluation (``simcrowd predict evaluate``) with Social-PEC's eager and
compiled kernels, in one run, and whether the compiled ones stay within issue 35's tolerance.

Each run is ``evaluation.evaluate`` as the CLI calls it (every column, 20 samples, the shipped
weights of each fold), timed whole: loading, compiling, forecasting and scoring. *eager* runs once at
seed 0 (the baseline); *compiled* at seeds 0 .. S-1; compiled with ``bf16-samples`` (bf16 in the
sampled forecasts) and compiled in worker processes at seed 0. The tolerance:

- deterministic forecasts: the largest difference from eager's at any step of any test window of
  the folds, at most 1e-4 m (a pass over every window with both kernels, after the timed runs),
  beside eager's own rounding floor (the same pass with each window translated by 10 um);
- sampled forecasts, in distribution: every score that depends on the samples (best-of-K ADE/FDE,
  the sampled form's NLL, COL, and the sampled form's coverage at every step, level and law)
  differs from eager's at the same seed by no more than its spread over the compiled seeds.

    python bench/evaluation_speed.py [--folds all] [--seeds 3] [--samples 20] [--threads 2] [--workers 2]
        [--page PAGE.md]
"""

from __future__ import annotations

import simcrowd  # noqa: F401  # first: numpy and torch load with its AVX2 kernels (simcrowd/core/kernels.py)

# isort: split
import argparse
import os
import time
from collections.abc import Iterator
from typing import Any

import numpy as np
import torch
from docs_page import write

from simcrowd.core.types import History
from simcrowd.prediction.data import FOLDS, load_split
from simcrowd.prediction.evaluation import DT_S, OBS_LEN, PRED_LEN, evaluate, window_batches
from simcrowd.prediction.predictors.registry import SocialPEC

TOLERANCE_M = 1e-4
SHIFT_M = 1e-5  # a translation that changes only rounding: eager's own floor
# The scores of one fold that depend on the samples; the deterministic form's do not.
SAMPLED_KEYS = ("ade_ped", "fde_ped", "ade_scene", "fde_scene", "nll", "col_pct", "col_scene_pct")


def leaves(x: Any, path: str = "") -> Iterator[tuple[str, float]]:
    """Every number in a nested result, keyed by its path."""
    if isinstance(x, dict):
        for k, v in x.items():
            yield from leaves(v, f"{path}/{k}")
    elif isinstance(x, list | tuple):
        for i, v in enumerate(x):
            yield from leaves(v, f"{path}[{i}]")
    elif isinstance(x, int | float) and not isinstance(x, bool):
        yield path, float(x)


def sampled_scores(result: dict[str, Any]) -> dict[str, float]:
    """The sample-dependent scores of every fold of one ``evaluate`` result, by path."""
    out: dict[str, float] = {}
    for fold, r in result["results"]["social-pec"].items():
        if fold == "average":
            continue
        for k in SAMPLED_KEYS:
            out[f"{fold}/{k}"] = float(r[k])
        for part in ("calibration", "regions"):
            for path, v in leaves(r[part]["sampled"], f"{fold}/{part}/sampled"):
                if "/nominal" not in path and "levels" not in path:
                    out[path] = v
    return out


def family(path: str) -> str:
    key = path.split("/")[1]
    if key in ("calibration", "regions"):
        return "coverage (%), NLL per step" if key == "regions" else "1/2-sigma coverage (%)"
    return {"nll": "NLL (nats)", "col_pct": "COL (%)", "col_scene_pct": "COL (%)"}.get(key, "ADE/FDE (m)")


def deterministic_mean(p: SocialPEC, obs: np.ndarray, groups: np.ndarray, shift: float = 0.0) -> np.ndarray:
    """The deterministic forecast of ``obs`` translated by ``shift`` metres, translated back."""
    fc = p.forecast(
        History.full(obs + shift, DT_S),
        horizon=PRED_LEN,
        n_samples=0,
        rng=np.random.default_rng(0),
        groups=groups,
    )
    return fc.mean - shift


def deterministic_gaps(data: str | None, folds: list[str]) -> tuple[float, float]:
    """Largest |compiled - eager| of the deterministic forecast over every test window, and eager's
    own rounding floor: the largest move of eager's forecasts when each window is translated by
    ``SHIFT_M`` (the model is translation-invariant, so only the floats' rounding changes). Metres."""
    gap = floor = 0.0
    for fold in folds:
        w = load_split(data, fold, "test")
        eager = SocialPEC.load(None, fold=fold, inference="eager")
        compiled = SocialPEC.load(None, fold=fold, inference="compiled")
        groups = w.window_index()
        for a, b in window_batches(w, 1):
            lo, hi = w.offsets[a], w.offsets[b]
            obs, g = w.traj[lo:hi, :OBS_LEN], groups[lo:hi]
            ref = deterministic_mean(eager, obs, g)
            gap = max(gap, float(np.abs(deterministic_mean(compiled, obs, g) - ref).max(initial=0.0)))
            floor = max(
                floor, float(np.abs(deterministic_mean(eager, obs, g, SHIFT_M) - ref).max(initial=0.0))
            )
    return gap, floor


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", default=os.environ.get("SIMCROWD_DATA"), help="the ETH/UCY folder")
    ap.add_argument("--folds", nargs="+", default=["all"], choices=["all", *FOLDS])
    ap.add_argument("--seeds", type=int, default=3, help="compiled runs, seeds 0 .. S-1 (at least 2)")
    ap.add_argument("--samples", type=int, default=20)
    ap.add_argument("--threads", type=int, default=2, help="torch threads (this machine's 2 cores)")
    ap.add_argument(
        "--workers", type=int, default=2, help="processes of the compiled run with workers (one thread each)"
    )
    ap.add_argument("--page", help="write the figures to this results page (markdown)")
    args = ap.parse_args()
    if args.seeds < 2:
        ap.error("--seeds: a spread needs at least 2")
    torch.set_num_threads(args.threads)
    folds = list(FOLDS) if args.folds == ["all"] else args.folds

    def run(inference: str, seed: int, precision: str, workers: int = 1) -> tuple[float, dict[str, Any]]:
        t0 = time.perf_counter()
        r = evaluate(
            args.data,
            folds=folds,
            n_samples=args.samples,
            seed=seed,
            precision=precision,
            inference=inference,
            workers=workers,
            progress=False,
        )
        wall = time.perf_counter() - t0
        print(f"{inference:8s} {precision:12s} seed {seed}, {workers} worker(s): {wall:7.1f} s", flush=True)
        return wall, r

    # The evaluation's default (compiled, fp32) at every seed: its seeds give the spread; bf16 in the
    # sampled forecasts once, the candidate held to the same spread.
    eager_s, eager = run("eager", 0, "fp32")
    compiled = [run("compiled", s, "fp32") for s in range(args.seeds)]
    bf16_s, bf16 = run("compiled", 0, "bf16-samples")
    workers_s, in_workers = run("compiled", 0, "fp32", args.workers)

    # The workers' numbers against the one process's: equal to the last digit where that process runs
    # one thread too (tests/test_evaluation.py); its threads here move the last digits.
    def numbers(result: dict[str, Any]) -> dict[str, float]:
        return {k: v for k, v in leaves(result) if not k.endswith(("/seconds", "/workers"))}

    one, many = numbers(compiled[0][1]), numbers(in_workers)
    workers_gap = max(abs(many[k] - v) / max(abs(v), 1e-12) for k, v in one.items())
    walls = [w for w, _ in compiled]
    ref, seeds = sampled_scores(eager), [sampled_scores(r) for _, r in compiled]
    spread = {path: float(np.ptp([s[path] for s in seeds])) for path in ref}

    def within_spread(candidate: dict[str, float]) -> tuple[dict[str, dict[str, float]], list[str]]:
        """Per family of scores: how many of ``candidate``'s are within the seed spread of eager's at
        seed 0, the largest gap and spread; and the paths outside it, farthest first."""
        rows: dict[str, dict[str, float]] = {}
        outside = []
        for path, v in ref.items():
            row = rows.setdefault(family(path), {"n": 0, "within": 0, "gap": 0.0, "spread": 0.0})
            gap = abs(candidate[path] - v)
            row["n"] += 1
            row["within"] += int(gap <= spread[path])
            row["gap"] = max(row["gap"], gap)
            row["spread"] = max(row["spread"], spread[path])
            if gap > spread[path]:
                outside.append((gap - spread[path], f"{path}: gap {gap:.4g}, spread {spread[path]:.4g}"))
        return rows, [t for _, t in sorted(outside, reverse=True)]

    rows, _ = within_spread(seeds[0])
    bf16_rows, bf16_outside = within_spread(sampled_scores(bf16))
    bf16_ok = all(r["within"] == r["n"] for r in bf16_rows.values())
    det_gap, floor = deterministic_gaps(args.data, folds)
    within = all(r["within"] == r["n"] for r in rows.values())
    ok = det_gap <= TOLERANCE_M and within
    per_fold = {
        f: (
            eager["results"]["social-pec"][f]["seconds"],
            compiled[0][1]["results"]["social-pec"][f]["seconds"],
        )
        for f in folds
    }
    ratio = eager_s / float(np.median(walls))
    print(f"folds {' '.join(folds)}, K = {args.samples}, {torch.get_num_threads()} torch threads")
    med = float(np.median(walls))
    print(f"eager {eager_s:.1f} s, compiled median {med:.1f} s over {args.seeds} seeds: {ratio:.2f}x")
    print(
        f"compiled in {args.workers} workers {workers_s:.1f} s; largest relative difference from the "
        f"one-process run: {workers_gap:.1e}"
    )
    print(
        f"deterministic forecasts: largest |compiled - eager| {det_gap:.2e} m (tolerance {TOLERANCE_M:g} m)"
    )
    print(f"eager's own rounding (each window translated by {SHIFT_M:g} m): largest move {floor:.2e} m")
    for name, r in rows.items():
        gaps = f"largest gap {r['gap']:.4g}, spread {r['spread']:.4g}"
        print(f"{name:28s} {r['within']}/{r['n']} within the seed spread; {gaps}")
    print("within tolerance:", ok)
    print(
        f"compiled bf16-samples, seed 0: {bf16_s:.1f} s ({walls[0] / bf16_s:.2f}x compiled fp32's at seed 0)"
    )
    for name, r in bf16_rows.items():
        gaps = f"largest gap {r['gap']:.4g}, spread {r['spread']:.4g}"
        print(f"  {name:26s} {r['within']}/{r['n']} within the seed spread; {gaps}")
    for line in bf16_outside[:8]:
        print(f"  outside: {line}")
    print("bf16-samples within tolerance:", bf16_ok)
    if args.page:
        fold_rows = "\n".join(f"| {f} | {e:.1f} | {c:.1f} | {e / c:.2f} |" for f, (e, c) in per_fold.items())
        score_rows = "\n".join(
            f"| {k} | {r['within']} / {r['n']} | {r['gap']:.4g} | {b['within']} / {b['n']} | {b['gap']:.4g} "
            f"| {r['spread']:.4g} |"
            for (k, r), b in zip(rows.items(), bf16_rows.values(), strict=True)
        )
        outside = "".join(f"- {line}\n" for line in bf16_outside[:8])
        body = (
            f"`simcrowd predict evaluate` as the CLI runs it (`evaluation.evaluate`, every column, "
            f"K = {args.samples}, folds {', '.join(folds)}), timed whole, {torch.get_num_threads()} "
            f"torch threads. *eager*: torch's kernels op by op (seed 0); *compiled*: the encoders as "
            f"`torch.compile` kernels (`SocialPECNet.set_inference`), the evaluation's default, seeds 0 "
            f"to {args.seeds - 1}; *bf16-samples*: the same with the sampled forecasts' convolutions in "
            "bf16 (`SocialPECNet.set_precision`), seed 0. All fp32 but that one; the compiled runs "
            "include compiling (once per process).\n\n"
            "| | wall time (s) |\n|---|---|\n"
            f"| eager, seed 0 | {eager_s:.1f} |\n"
            + "".join(f"| compiled, seed {s} | {w:.1f} |\n" for s, w in enumerate(walls))
            + f"| compiled, bf16-samples, seed 0 | {bf16_s:.1f} |\n"
            + f"| compiled, seed 0, `--workers {args.workers}` (one thread each) | {workers_s:.1f} |\n"
            + f"\nSpeed-up (eager over the compiled median): **{ratio:.2f}x**; bf16-samples against "
            f"compiled fp32 at seed 0: **{walls[0] / bf16_s:.2f}x**; the compiled run in {args.workers} "
            f"worker processes against the same run in one: **{walls[0] / workers_s:.2f}x**. Every score "
            f"of the workers' run is within a relative **{workers_gap:.1e}** of the one-process run's: "
            "each batch draws the same samples in any process, and only the one process's "
            f"{torch.get_num_threads()} torch threads move the last digits (against one process of one "
            "thread they are equal to the last digit, tests/test_evaluation.py).\n\n"
            "Per fold, forecasting and scoring (seed 0):\n\n"
            "| fold | eager (s) | compiled (s) | ratio |\n|---|---|---|---|\n" + fold_rows + "\n\n"
            f"**Deterministic forecasts**: the largest |compiled - eager| over every step of every test "
            f"window is **{det_gap:.2e} m** (tolerance {TOLERANCE_M:g} m; bf16-samples leaves them "
            f"compiled fp32's to the bit, tests/test_social_pec.py). Eager's own rounding floor: its "
            f"forecasts of each window translated by {SHIFT_M:g} m (which changes only how the floats "
            f"round) move by up to **{floor:.2e} m**; a pedestrian standing still, whose forecast steps "
            "straddle the ego frame's 1 cm still threshold, doubles any such difference at each step.\n\n"
            "**Sampled forecasts, in distribution**: each score that depends on the samples, at seed 0, "
            "compiled (and bf16-samples) against eager, beside that score's spread (max - min) over the "
            "compiled seeds:\n\n"
            "| scores | compiled: within the spread | largest gap | bf16-samples: within the spread "
            "| largest gap | largest spread |\n|---|---|---|---|---|---|\n"
            + score_rows
            + f"\n\nWithin tolerance: **{ok}**; bf16-samples: **{bf16_ok}**.\n"
            + (f"\nbf16-samples' scores farthest outside their spread:\n\n{outside}" if outside else "")
        )
        data = {
            "eager_s": eager_s,
            "compiled_s": walls,
            "bf16_samples_s": bf16_s,
            "workers": args.workers,
            "workers_s": workers_s,
            "workers_gap_rel": workers_gap,
            "ratio": ratio,
            "per_fold_s": per_fold,
            "deterministic_gap_m": det_gap,
            "eager_rounding_floor_m": floor,
            "scores": rows,
            "bf16_samples_scores": bf16_rows,
            "bf16_samples_outside": bf16_outside,
            "within_tolerance": ok,
            "bf16_samples_within_tolerance": bf16_ok,
        }
        print(write(args.page, "Evaluation speed", body, data))
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
