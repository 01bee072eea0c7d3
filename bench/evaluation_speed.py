"""Speed of the leave-one-out evaluation (``simcrowd predict evaluate``) with the context pooling out
of place and in place, on the same windows in one run, and where its time goes.

*before* pools out of place (``scatter_reduce``, which copies the whole pooled tensor for every
chunk of neighbour pairs), as training does; *after* is the shipped inference code (in place). Each run
is ``evaluation.evaluate_windows`` with every column (``extras``), the CLI's seed for the fold; the
two must agree exactly, the scores and every forecast array, or the script fails. The breakdown
splits the after run's time into sampled forecasts, deterministic forecasts and the scores (ADE/FDE,
NLL, COL, calibration forms).

    python bench/evaluation_speed.py [--fold univ] [--windows 40] [--repeats 3] [--page PAGE.md]
"""

from __future__ import annotations

import simcrowd  # noqa: F401  # first: numpy and torch load with its AVX2 kernels (simcrowd/core/kernels.py)

# isort: split
import argparse
import os
import statistics
import time
from typing import Any

import numpy as np
import torch
from docs_page import write
from torch import Tensor

from simcrowd.core.types import Forecast, History
from simcrowd.prediction.data import FOLDS, load_split, subset_windows
from simcrowd.prediction.evaluation import evaluate_windows
from simcrowd.prediction.predictors.registry import SocialPEC
from simcrowd.prediction.predictors.social_pec import SocialPECNet


class Before(SocialPECNet):
    """Social-PEC's inference forward with out-of-place pooling: the baseline the shipped one beats."""

    def _pool(self, pooled: Tensor, idx: Tensor, h_ctx: Tensor) -> Tensor:
        return pooled.scatter_reduce(0, idx, h_ctx, "amax", include_self=True)


class Timed:
    """A predictor that keeps each forecast and the seconds spent in sampled and deterministic ones."""

    def __init__(self, inner: SocialPEC) -> None:
        self.inner = inner
        self.seconds = {"sampled": 0.0, "deterministic": 0.0}
        self.kept: list[Forecast] = []

    @property
    def name(self) -> str:
        return self.inner.name

    def forecast(
        self,
        history: History,
        *,
        horizon: int,
        n_samples: int,
        rng: np.random.Generator,
        groups: np.ndarray | None = None,
    ) -> Forecast:
        t0 = time.perf_counter()
        fc = self.inner.forecast(history, horizon=horizon, n_samples=n_samples, rng=rng, groups=groups)
        self.seconds["sampled" if n_samples else "deterministic"] += time.perf_counter() - t0
        self.kept.append(fc)
        return fc


def same_forecasts(a: list[Forecast], b: list[Forecast]) -> bool:
    def arrays(f: Forecast) -> list[np.ndarray | None]:
        return [f.mean, f.cov, f.samples]

    return len(a) == len(b) and all(
        (x is None and y is None) or (x is not None and y is not None and np.array_equal(x, y))
        for fa, fb in zip(a, b, strict=True)
        for x, y in zip(arrays(fa), arrays(fb), strict=True)
    )


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", default=os.environ.get("SIMCROWD_DATA"), help="the ETH/UCY folder")
    ap.add_argument("--fold", default="univ", choices=FOLDS)
    ap.add_argument("--windows", type=int, default=40, help="test windows, evenly spread over the fold")
    ap.add_argument("--samples", type=int, default=20)
    ap.add_argument("--repeats", type=int, default=3, help="before/after pairs, alternating")
    ap.add_argument("--page", help="write the figures to this results page (markdown)")
    args = ap.parse_args()
    w = subset_windows(load_split(args.data, args.fold, "test"), args.windows)
    after = SocialPEC.load(None, fold=args.fold)
    before = SocialPEC.load(None, fold=args.fold)
    before.net.__class__ = Before  # the same weights and configuration, the old forward
    for warm in (before, after):  # warm-up: torch's first calls pay for allocation and dispatch
        evaluate_windows(warm, subset_windows(w, 1), n_samples=2, rng=np.random.default_rng(0))
    walls: dict[str, list[float]] = {"before": [], "after": []}
    runs: dict[str, Timed] = {}
    scores: dict[str, dict[str, Any]] = {}
    for r in range(args.repeats):
        for label in ("before", "after") if r % 2 == 0 else ("after", "before"):
            timed = Timed(before if label == "before" else after)
            rng = np.random.default_rng([0, FOLDS.index(args.fold)])  # the CLI's, seed 0
            t0 = time.perf_counter()
            scores[label] = evaluate_windows(timed, w, n_samples=args.samples, rng=rng, extras=True)
            walls[label].append(time.perf_counter() - t0)
            runs[label] = timed
    same = scores["before"] == scores["after"] and same_forecasts(runs["before"].kept, runs["after"].kept)
    med = {k: statistics.median(v) for k, v in walls.items()}
    ratio = med["before"] / med["after"]
    where = f"{args.fold}: {w.n_windows} windows, {w.n_peds} pedestrians, K = {args.samples}"
    print(f"{where}, threads {torch.get_num_threads()}, {args.repeats} repeat(s)")
    for k in ("before", "after"):
        print(f"{k:7s} median {med[k]:8.2f} s  ({w.n_windows / med[k]:.2f} windows/s)")
    print(f"ratio   {ratio:.2f}x")
    last = runs["after"]
    parts = {**last.seconds, "scores": walls["after"][-1] - sum(last.seconds.values())}
    for k, v in parts.items():
        print(f"after, {k:13s} {v:8.2f} s  {100 * v / walls['after'][-1]:5.1f} %")
    print("scores and forecasts identical:", same)
    if not same:
        return 1
    if args.page:
        rows = "\n".join(f"| {k} | {v:.2f} | {100 * v / walls['after'][-1]:.1f} |" for k, v in parts.items())
        body = (
            f"`evaluation.evaluate_windows` with every column `simcrowd predict evaluate` reports, on "
            f"{where} (evenly spread test windows), {torch.get_num_threads()} torch threads, median "
            f"of {args.repeats} run(s) each, alternating. *before*: Social-PEC's context pooling out "
            "of place (`scatter_reduce`, a copy of the whole pooled tensor, targets x 480 floats, per "
            "chunk of 512 neighbour pairs); *after*: in place. Scores and every forecast array "
            "(samples, means, covariances) are identical in both runs.\n\n"
            "| | median (s) | windows/s |\n|---|---|---|\n"
            + "\n".join(f"| {k} | {med[k]:.2f} | {w.n_windows / med[k]:.2f} |" for k in med)
            + f"\n\nSpeed-up: {ratio:.2f}x.\n\n"
            "Where the *after* run's time goes (its last repeat); *scores*: ADE/FDE, NLL, COL and "
            "the calibration forms together:\n\n"
            "| part | seconds | share (%) |\n|---|---|---|\n" + rows + "\n"
        )
        data = {"walls_s": walls, "median_s": med, "ratio": ratio, "parts_s": parts, "identical": same}
        print(write(args.page, "Evaluation speed", body, data))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
