"""Leave-one-out evaluation of predictors on the ETH/UCY test windows.

Best-of-K ADE/FDE in both conventions (per pedestrian, per scene), and the Gaussian NLL of the truth
under the forecast's moment-matched Gaussians, per fold and averaged over the five folds.
"""

from __future__ import annotations

import dataclasses
import os
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from simcrowd.data import DT_S, FOLDS, OBS_LEN, PRED_LEN, Windows, check_fold, load_split
from simcrowd.errors import ConfigError
from simcrowd.forecast_metrics import best_of_k, displacement_errors, gaussian_nll
from simcrowd.interfaces import Predictor
from simcrowd.predictors.registry import PREDICTORS, SocialPEC, make_predictor
from simcrowd.predictors.social_pec import SocialPECNet
from simcrowd.types import History

METRICS = ("ade_ped", "fde_ped", "ade_scene", "fde_scene", "nll")
# Bound on (pair count x samples) per forecast call, so memory stays near a few hundred MB on the
# densest Univ windows.
PAIR_BUDGET = 40_000


def window_batches(w: Windows, n_samples: int) -> list[tuple[int, int]]:
    """Consecutive window ranges ``[a, b)`` whose pairs x samples stay within ``PAIR_BUDGET``."""
    sizes = np.diff(w.offsets)
    cost = sizes * (sizes - 1) * max(n_samples, 1) + sizes
    out, a, acc = [], 0, 0
    for i, c in enumerate(cost):
        if acc and acc + c > PAIR_BUDGET:
            out.append((a, i))
            a, acc = i, 0
        acc += int(c)
    if a < len(cost):
        out.append((a, len(cost)))
    return out


def evaluate_windows(
    predictor: Predictor, w: Windows, *, n_samples: int, rng: np.random.Generator, bar: tqdm | None = None
) -> dict[str, float]:
    """Metrics of ``predictor`` over every window of ``w`` (K = ``n_samples``, >= 1)."""
    groups = w.window_index()
    ade, fde, nll = [], [], []
    for a, b in window_batches(w, n_samples):
        lo, hi = w.offsets[a], w.offsets[b]
        obs, truth = w.traj[lo:hi, :OBS_LEN], w.traj[lo:hi, OBS_LEN:].astype(np.float64)
        fc = predictor.forecast(
            History.full(obs, DT_S), horizon=PRED_LEN, n_samples=n_samples, rng=rng, groups=groups[lo:hi]
        )
        samples = fc.samples if fc.samples is not None else fc.mean[:, None]
        e_ade, e_fde = displacement_errors(samples, truth)
        ade.append(e_ade)
        fde.append(e_fde)
        nll.append(gaussian_nll(fc.mean, fc.cov, truth).mean(-1))
        if bar is not None:
            bar.update(b - a)
    out = best_of_k(np.concatenate(ade), np.concatenate(fde), w.offsets)
    out["nll"] = float(np.concatenate(nll).mean())
    return out


def calibrate_sample_scale(
    net: SocialPECNet,
    windows: Windows,
    *,
    scales: Sequence[float],
    n_samples: int = 20,
    seed: int = 0,
    progress: bool = False,
) -> tuple[float, list[dict[str, float]]]:
    """The sampling scale with the lowest best-of-K ADE + FDE (per pedestrian) on ``windows``.

    Meant for validation windows only. Returns the scale and one row of metrics per candidate.
    """
    table = []
    base = net.config
    for s in tqdm(scales, desc="sample scale", disable=not progress):
        net.config = dataclasses.replace(base, sample_scale=float(s))
        r = evaluate_windows(SocialPEC(net), windows, n_samples=n_samples, rng=np.random.default_rng(seed))
        table.append({"sample_scale": float(s), **r})
    net.config = base
    best = min(table, key=lambda r: r["ade_ped"] + r["fde_ped"])
    return best["sample_scale"], table


def fold_weights(weights: str | os.PathLike[str] | None, fold: str) -> Path | None:
    """The checkpoint for ``fold``: ``weights`` itself, or its ``social_pec_<fold>.safetensors``
    when it is a folder (None: the shipped one)."""
    if weights is None:
        return None
    p = Path(weights)
    return p / f"social_pec_{fold}.safetensors" if p.is_dir() else p


def evaluate(
    data_dir: str | os.PathLike[str] | None,
    *,
    folds: Sequence[str] | None = None,
    predictors: Sequence[str] | None = None,
    n_samples: int = 20,
    seed: int = 0,
    weights: str | os.PathLike[str] | None = None,
    precision: str = "fp32",
    progress: bool = True,
) -> dict[str, Any]:
    """Evaluate each predictor on each fold's test split; ``folds`` None or ['all'] is all five.

    Social-PEC uses the shipped weights trained without the fold; ``weights`` a checkpoint for
    every fold, or a folder holding ``social_pec_<fold>.safetensors`` for each.
    Returns ``{"protocol": ..., "results": {predictor: {fold: {metric: value}, "average": ...}}}``.
    """
    fold_list = list(FOLDS) if not folds or list(folds) == ["all"] else [check_fold(f) for f in folds]
    names = list(predictors or ["social-pec"])
    for n in names:  # refuse a bad name before any work
        if n not in PREDICTORS:
            make_predictor(n)  # raises UnknownNameError with a suggestion
    if n_samples < 1:
        raise ConfigError(f"--samples: expected >= 1, found {n_samples}")
    tests = {f: load_split(data_dir, f, "test") for f in fold_list}
    total = sum(t.n_windows for t in tests.values()) * len(names)
    bar = tqdm(total=total, disable=not progress, unit="window", dynamic_ncols=True)
    results: dict[str, Any] = {}
    for name in names:
        per: dict[str, Any] = {}
        for i, fold in enumerate(fold_list):
            if name == "social-pec":
                pred: Predictor = SocialPEC.load(fold_weights(weights, fold), fold=fold, precision=precision)
            else:
                pred = make_predictor(name)
            bar.set_description(f"{name} {fold}")
            t0 = time.perf_counter()
            rng = np.random.default_rng([seed, i])
            per[fold] = evaluate_windows(pred, tests[fold], n_samples=n_samples, rng=rng, bar=bar)
            per[fold].update(
                n_windows=tests[fold].n_windows,
                n_peds=tests[fold].n_peds,
                seconds=time.perf_counter() - t0,
            )
        if len(fold_list) == len(FOLDS):
            per["average"] = {m: float(np.mean([per[f][m] for f in fold_list])) for m in METRICS}
            per["average"]["seconds"] = float(sum(per[f]["seconds"] for f in fold_list))
        results[name] = per
    bar.close()
    protocol = {
        "obs_len": OBS_LEN,
        "pred_len": PRED_LEN,
        "dt_s": DT_S,
        "samples": n_samples,
        "seed": seed,
        "precision": precision,
        "ade_ped/fde_ped": "best-of-K per pedestrian (Social-STGCNN)",
        "ade_scene/fde_scene": "best-of-K per scene (Social-GAN)",
        "nll": "nats per pedestrian-step under the moment-matched Gaussian",
    }
    return {"protocol": protocol, "results": results}


def format_table(result: dict[str, Any]) -> str:
    """Markdown tables: per-pedestrian and per-scene ADE/FDE, and NLL, one row per predictor."""
    res = result["results"]
    cols = list(next(iter(res.values())).keys())
    k = result["protocol"]["samples"]
    lines = []
    for title, a, b in (("per pedestrian", "ade_ped", "fde_ped"), ("per scene", "ade_scene", "fde_scene")):
        lines += [
            f"Best-of-{k} ADE/FDE (m), {title}:",
            "",
            "| predictor | " + " | ".join(cols) + " |",
            "|---" * (len(cols) + 1) + "|",
        ]
        for name, per in res.items():
            lines.append(f"| {name} | " + " | ".join(f"{per[c][a]:.2f}/{per[c][b]:.2f}" for c in cols) + " |")
        lines.append("")
    lines += [
        "Gaussian NLL (nats per pedestrian-step):",
        "",
        "| predictor | " + " | ".join(cols) + " |",
        "|---" * (len(cols) + 1) + "|",
    ]
    for name, per in res.items():
        lines.append(f"| {name} | " + " | ".join(f"{per[c]['nll']:.2f}" for c in cols) + " |")
    seconds = ", ".join(
        f"{n} {sum(per[c]['seconds'] for c in cols if c != 'average'):.0f} s" for n, per in res.items()
    )
    lines += ["", f"Evaluation time: {seconds}."]
    return "\n".join(lines)
