"""Social-PEC against constant velocity on the simulated crowd, beside the same on the recordings.

Issue 28 asks that the predictor ranking on the simulated crowd match the ranking on the recordings:
Social-PEC forecasts the reactive crowd at least as well as CV does (deterministic ADE and NLL, in the
loop and on simulated windows). Measured for each held-out test scene (``TEST_SCENES``), with
Social-PEC's leave-one-out weights that never saw it, ``cv``, and ``cv-speed`` (heading and speed
sampled, K samples, the moment-matched Gaussian of them):

(a)  recorded windows, the benchmark's protocol: the scene file windowed by ``simcrowd.prediction.data``
     (20 frames, 8 observed + 12 predicted at 0.4 s, pedestrians present in all 20, windows with at
     least 2) and scored by ``simcrowd.prediction.evaluation.evaluate_windows``;
(a') the recording on the simulation's ticks (``run.recorded``: biwi_eth resampled to real time by
     ``at_real_speed``; the other scenes as in (a)), windowed and scored the same way;
(b)  simulated windows: the scene simulated whole by the reactive crowd (``simulate_scene``: each
     pedestrian replayed for its first 8 ticks, then simulated heading for its recorded position
     2 s on, the fold's weights driving it; ``run.simulated``), windowed and scored the same way;
(c)  in the loop: episodes of the reactive-crowd scenarios, once per predictor, paired by
     (scenario, seed), scored by ``forecast_ade_m`` and ``forecast_nll``
     (``simcrowd.simulation.metrics.forecast``). With ``mpc`` the robot acts on the forecasts, so each
     predictor meets a slightly different crowd; with ``go-to-goal`` the robot only asks for the
     forecasts and ignores them, so every predictor forecasts the same crowd.

Deterministic forecasts (no samples) as the MPC gets them by default: Social-PEC's mean rollout and
its calibrated running-sum covariance, cv's last velocity with (0.05 + 0.25 t)^2 I. ADE / FDE of the
mean; NLL of the truth under the Gaussian, nats per pedestrian-step. Fold averages as
``simcrowd predict evaluate`` takes them: Univ's two files pooled, then the mean over the folds.

    python bench/predictor_on_simulated_crowd.py --docs docs/results/predictor-on-simulated-crowd.md
    python bench/predictor_on_simulated_crowd.py --scene crowds_zara01 --scenario circle-10 --seeds 0
"""

from __future__ import annotations

import simcrowd  # noqa: F401  # first: numpy and torch load with its AVX2 kernels (simcrowd/core/kernels.py)

# isort: split
import argparse
import collections
import datetime
import math
import multiprocessing
import os
import platform
import resource
import shlex
import socket
import subprocess
import sys
import time
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm import tqdm

from simcrowd.core.interfaces import Observation, Planner, Predictor
from simcrowd.core.stats import Paired, holm, paired
from simcrowd.core.types import Forecast, History, PlanResult
from simcrowd.prediction.data import (
    DT_S,
    FOLDS,
    OBS_LEN,
    PRED_LEN,
    Scene,
    Windows,
    at_real_speed,
    load_scene,
    resolve_data_dir,
    subset_windows,
    windows_from_scenes,
)
from simcrowd.prediction.evaluation import evaluate_windows
from simcrowd.prediction.predictors.registry import SocialPEC, make_predictor
from simcrowd.simulation.crowd.state import WALKING_M_S, CrowdModel
from simcrowd.simulation.crowd.validation import TEST_SCENES, simulate_scene, validation_fold
from simcrowd.simulation.episode import run_episode
from simcrowd.simulation.factories import episode_planner, episode_predictor
from simcrowd.simulation.scenario import load_scenario

REPO = Path(__file__).resolve().parents[1]
PREDICTORS = ("social-pec", "cv", "cv-speed")
SCENARIOS = (
    "circle-10",
    "corridor",
    "crossing-groups",
    *(f"{f}-socialpec-along" for f in FOLDS),
)
PLANNERS = ("mpc", "go-to-goal")
CV_SPEED_NOTE = (
    "cv-speed is scored by the mean and moment-matched Gaussian of its samples: the mean is shorter "
    "than cv's (a turned heading shortens the mean displacement), and its samples have no spread for "
    "someone standing, so the Gaussian (floored at (1 cm)^2) puts them at NLL of hundreds once they "
    "step off: its mean NLL is set by such outliers."
)
WINDOW_SETS = {
    "recorded": "(a) recorded windows, the benchmark's protocol",
    "recorded-ticks": "(a') recorded windows on the simulation's ticks",
    "simulated": "(b) simulated windows, the reactive crowd",
}


@dataclass
class MomentMatched:
    """``inner``'s forecast with ``k`` samples as its moment-matched Gaussian alone (mean and cov, no
    samples), so ``evaluate_windows(n_samples=0)`` scores its mean and its Gaussian."""

    inner: Predictor
    k: int
    name: str

    def forecast(
        self,
        history: History,
        *,
        horizon: int,
        n_samples: int,
        rng: np.random.Generator,
        groups: np.ndarray | None = None,
    ) -> Forecast:
        fc = self.inner.forecast(history, horizon=horizon, n_samples=self.k, rng=rng, groups=groups)
        return Forecast(fc.mean, fc.cov, None, fc.dt_s)


class ForecastsIgnored:
    """A planner that asks for forecasts and ignores them: the crowd plays out the same whichever
    predictor gives them, so the predictors are scored on one crowd."""

    def __init__(self, inner: Planner) -> None:
        self.inner = inner
        self.name = inner.name

    @property
    def uses_forecast(self) -> bool:
        return True

    @property
    def n_samples(self) -> int:
        return 0

    def reset(self, *, goal: np.ndarray, rng: np.random.Generator) -> None:
        self.inner.reset(goal=goal, rng=rng)

    def plan(self, observation: Observation, forecast: Forecast | None) -> PlanResult:
        return self.inner.plan(observation, None)


# ---------------------------------------------------------------- (a), (b): windows


def grid_scene(name: str, pos: np.ndarray) -> Scene:
    """``pos (T, P, 2)`` (NaN absent) on consecutive 0.4 s ticks as a :class:`Scene`."""
    present = np.isfinite(pos[..., 0])
    return Scene(name, np.arange(len(pos), dtype=np.float64), np.arange(pos.shape[1]), pos, present)


def scene_windows(
    root: Path, scene: str, *, max_windows: int | None
) -> tuple[dict[str, Windows], dict[str, float]]:
    """The three window sets of ``scene`` (see ``WINDOW_SETS``) and facts about its simulation."""
    seq = OBS_LEN + PRED_LEN
    raw = load_scene(root / "all_data" / f"{scene}.txt")
    t0 = time.perf_counter()
    net = SocialPEC.load(fold=validation_fold(scene)).net
    run = simulate_scene(at_real_speed(raw), CrowdModel("reactive"), net)
    facts = {"simulate_s": time.perf_counter() - t0}
    sets = {
        "recorded": windows_from_scenes([raw], seq_len=seq, min_peds=2),
        "recorded-ticks": windows_from_scenes([grid_scene(scene, run.recorded)], seq_len=seq, min_peds=2),
        "simulated": windows_from_scenes([grid_scene(scene, run.simulated)], seq_len=seq, min_peds=2),
    }
    if max_windows is not None:
        sets = {k: subset_windows(w, max_windows) for k, w in sets.items()}
    return sets, facts


def window_predictors(fold: str, k: int) -> dict[str, Predictor]:
    return {
        "social-pec": SocialPEC.load(fold=fold),
        "cv": make_predictor("cv"),
        "cv-speed": MomentMatched(make_predictor("cv-speed"), k, "cv-speed"),
    }


def path_shape(w: Windows) -> dict[str, float]:
    """How far the windows' futures depart from constant velocity, without any predictor.

    ``standing``: share of pedestrian-windows slower than ``WALKING_M_S`` over the last observed
    step. Of the walkers (at least 0.5 m/s over the last observed step and 0.3 m/s over every
    predicted one): ``heading_change_deg``, the median over walkers of the mean absolute angle
    between each predicted step's displacement and the last observed one; ``speed_change_m_s``, the
    same for the speed."""
    t = w.traj.astype(np.float64)
    v0 = (t[:, OBS_LEN - 1] - t[:, OBS_LEN - 2]) / DT_S  # (S, 2)
    v = np.diff(t[:, OBS_LEN - 1 :], axis=1) / DT_S  # (S, H, 2)
    s0, s = np.linalg.norm(v0, axis=-1), np.linalg.norm(v, axis=-1)
    walkers = (s0 >= 0.5) & (s.min(axis=1) >= 0.3)
    turn = np.arctan2(v[..., 1], v[..., 0]) - np.arctan2(v0[:, 1], v0[:, 0])[:, None]
    turn = np.abs((turn + np.pi) % (2 * np.pi) - np.pi)
    return {
        "standing": float((s0 < WALKING_M_S).mean()),
        "walkers": float(walkers.sum()),
        "heading_change_deg": float(np.degrees(np.median(turn[walkers].mean(axis=1)))),
        "speed_change_m_s": float(np.median(np.abs(s[walkers] - s0[walkers, None]).mean(axis=1))),
    }


def same_windows(a: Windows, b: Windows) -> bool:
    return (
        a.traj.shape == b.traj.shape and np.array_equal(a.offsets, b.offsets) and np.allclose(a.traj, b.traj)
    )


def scene_rows(job: tuple[str, str, int, int | None, int]) -> tuple[str, dict[str, dict[str, Any]]]:
    """One scene's row of each window set: ``{set: {"windows", "peds", predictor: {metric: value}}}``
    (metrics ``ade``, ``fde``, ``nll``)."""
    root, scene, k, max_windows, seed = job
    torch.set_num_threads(1)
    sets, facts = scene_windows(Path(root), scene, max_windows=max_windows)
    preds = window_predictors(validation_fold(scene), k)
    out: dict[str, dict[str, Any]] = {}
    for name, w in sets.items():
        if name == "recorded-ticks" and same_windows(w, sets["recorded"]):
            out[name] = dict(out["recorded"], same_as_recorded=True)
            continue
        row: dict[str, Any] = {"windows": w.n_windows, "peds": w.n_peds, "shape": path_shape(w), **facts}
        for p, pred in preds.items():
            r = evaluate_windows(pred, w, n_samples=0, rng=np.random.default_rng([seed, len(p)]))
            row[p] = {"ade": r["ade_ped"], "fde": r["fde_ped"], "nll": r["nll"]}
        out[name] = row
    return scene, out


def measure_windows(
    root: Path, scenes: Sequence[str], *, k: int, max_windows: int | None, seed: int, jobs: int
) -> dict[str, dict[str, dict[str, Any]]]:
    """``{set: {scene: row}}`` (see :func:`scene_rows`), the scenes in the order given."""
    work = [(str(root), s, k, max_windows, seed) for s in scenes]
    # The densest scenes first, so two processes finish together.
    work.sort(key=lambda j: -(root / "all_data" / f"{j[1]}.txt").stat().st_size)
    done = dict(pool_map(scene_rows, work, jobs=jobs, unit="scene"))
    return {name: {s: done[s][name] for s in scenes} for name in WINDOW_SETS}


def pool_map(fn: Any, work: list[Any], *, jobs: int, unit: str) -> list[Any]:
    """``[fn(w) for w in work]``, in ``jobs`` processes when more than one."""
    if jobs <= 1:
        return [fn(w) for w in tqdm(work, unit=unit, leave=False)]
    with ProcessPoolExecutor(jobs, mp_context=multiprocessing.get_context("spawn")) as ex:
        return list(tqdm(ex.map(fn, work), total=len(work), unit=unit, leave=False))


def fold_rows(per_scene: dict[str, dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """Scene files pooled by fold (pedestrian-window weighted: every metric is a mean over them)."""
    folds: dict[str, list[dict[str, Any]]] = collections.defaultdict(list)
    for scene, row in per_scene.items():
        folds[validation_fold(scene)].append(row)
    out = {}
    for fold in FOLDS:
        rows = folds.get(fold)
        if not rows:
            continue
        n = np.array([r["peds"] for r in rows], dtype=np.float64)
        agg: dict[str, Any] = {"windows": sum(r["windows"] for r in rows), "peds": int(n.sum())}
        for p in PREDICTORS:
            agg[p] = {m: float(np.dot(n, [r[p][m] for r in rows]) / n.sum()) for m in ("ade", "fde", "nll")}
        out[fold] = agg
    return out


def fold_average(folds: dict[str, dict[str, Any]]) -> dict[str, dict[str, float]]:
    return {p: {m: float(np.mean([f[p][m] for f in folds.values()])) for m in ("ade", "fde", "nll")}
            for p in PREDICTORS}  # fmt: skip


def window_table(title: str, per_scene: dict[str, dict[str, Any]]) -> tuple[list[str], dict[str, Any]]:
    folds = fold_rows(per_scene)
    avg = fold_average(folds)
    cols = " | ".join(f"{p} ADE/FDE" for p in PREDICTORS) + " | " + " | ".join(f"{p} NLL" for p in PREDICTORS)
    lines = [
        f"**{title}**",
        "",
        f"| scene | windows | ped-windows | {cols} |",
        "|---|---:|---:|" + "---:|" * (2 * len(PREDICTORS)),
    ]

    def cells(row: dict[str, Any]) -> str:
        best_ade = min(row[p]["ade"] for p in PREDICTORS)
        best_nll = min(row[p]["nll"] for p in PREDICTORS)

        def mark(v: float, best: float, s: str) -> str:
            return f"**{s}**" if v == best else s

        a = [mark(row[p]["ade"], best_ade, f"{row[p]['ade']:.3f}/{row[p]['fde']:.3f}") for p in PREDICTORS]
        n = [mark(row[p]["nll"], best_nll, f"{row[p]['nll']:.3f}") for p in PREDICTORS]
        return " | ".join(a + n)

    for scene, row in per_scene.items():
        same = " (= (a))" if row.get("same_as_recorded") else ""
        lines.append(f"| {scene}{same} | {row['windows']} | {row['peds']} | {cells(row)} |")
    if "univ" in folds and sum(validation_fold(s) == "univ" for s in per_scene) > 1:
        lines.append(f"| univ (pooled) | {folds['univ']['windows']} | {folds['univ']['peds']} "
                     f"| {cells(folds['univ'])} |")  # fmt: skip
    what = "five folds" if len(folds) == len(FOLDS) else f"folds {', '.join(folds)}"
    lines.append(f"| **mean over the {what}** | | | {cells(avg)} |")
    held = {m: sum(f["social-pec"][m] <= f["cv"][m] for f in folds.values()) for m in ("ade", "nll")}
    return lines, {"average": avg, "folds": folds, "held_folds": held, "n_folds": len(folds)}


def shape_table(res: dict[str, dict[str, dict[str, Any]]]) -> list[str]:
    """The recorded and simulated futures' departure from constant velocity (:func:`path_shape`)."""
    lines = [
        "How far the futures depart from constant velocity, recorded on the simulation's ticks (a') / "
        "simulated (b), measured on the windows without any predictor (walkers: at least 0.5 m/s at "
        "the last observed step and 0.3 m/s at every predicted one; median over them of the mean "
        "absolute change over the 12 predicted steps against the last observed step):",
        "",
        "| scene | walkers | heading change deg | speed change m/s | standing at the last observed step |",
        "|---|---:|---:|---:|---:|",
    ]
    rec, sim = res["recorded-ticks"], res["simulated"]
    for scene in rec:
        a, b = rec[scene]["shape"], sim[scene]["shape"]
        lines.append(
            f"| {scene} | {a['walkers']:.0f} / {b['walkers']:.0f} "
            f"| {a['heading_change_deg']:.1f} / {b['heading_change_deg']:.1f} "
            f"| {a['speed_change_m_s']:.3f} / {b['speed_change_m_s']:.3f} "
            f"| {a['standing']:.1%} / {b['standing']:.1%} |"
        )
    return lines


# ---------------------------------------------------------------- (c): in the loop


def run_one(job: tuple[str, str, str, int, str | None, int]) -> dict[str, Any]:
    scenario, planner, predictor, seed, data_dir, k = job
    torch.set_num_threads(1)
    sc = load_scenario(scenario)
    pl: Planner = episode_planner(planner, sc)
    if not pl.uses_forecast:
        pl = ForecastsIgnored(pl)
    pr = episode_predictor(predictor, sc)
    n = k if predictor == "cv-speed" else 0
    t0 = time.perf_counter()
    m = run_episode(sc, pl, pr, seed=seed, data_dir=data_dir, n_samples=n, counterfactual=False).metrics
    keys = ("forecast_ade_m", "forecast_fde_m", "forecast_nll", "forecast_points", "success", "collision")
    return {"scenario": scenario, "planner": planner, "predictor": predictor, "seed": seed,
            "wall_s": time.perf_counter() - t0, **{key: float(m[key]) for key in keys}}  # fmt: skip


def measure_loop(
    scenarios: Sequence[str], planners: Sequence[str], seeds: Sequence[int], *, data_dir: str | None, k: int,
    jobs: int,
) -> list[dict[str, Any]]:  # fmt: skip
    work = [
        (s, p, q, seed, data_dir, k)
        for p in planners
        for s in scenarios
        for seed in seeds
        for q in PREDICTORS
    ]
    # The slowest (Social-PEC) first, so two processes finish together.
    work.sort(key=lambda j: j[2] != "social-pec")
    return pool_map(run_one, work, jobs=jobs, unit="episode")


def distinct_seeds(rows: list[dict[str, Any]], planner: str, scenario: str) -> list[int]:
    """Seeds of (planner, scenario) whose episodes differ: a seed whose every predictor's forecast
    metrics equal a lower seed's played out the same episode and is counted once."""
    by_seed: dict[int, tuple[float, ...]] = {}
    for r in rows:
        if r["planner"] == planner and r["scenario"] == scenario:
            by_seed.setdefault(r["seed"], ())
    keep, seen = [], set()
    for seed in sorted(by_seed):
        sig = tuple(
            repr(r[m]) for q in PREDICTORS for r in rows
            if (r["planner"], r["scenario"], r["seed"], r["predictor"]) == (planner, scenario, seed, q)
            for m in ("forecast_ade_m", "forecast_nll", "forecast_points")
        )  # fmt: skip
        if sig not in seen:
            seen.add(sig)
            keep.append(seed)
    return keep


def seed_mean(idx: dict[tuple[Any, ...], dict[str, Any]], what: tuple[str, str, str], seeds: list[int],
              metric: str) -> float:  # fmt: skip
    """Mean of ``metric`` over ``seeds`` of (planner, scenario, predictor) ``what``, NaNs left out."""
    planner, scenario, predictor = what
    v = [idx[(planner, scenario, seed, predictor)][metric] for seed in seeds]
    v = [x for x in v if math.isfinite(x)]
    return float(np.mean(v)) if v else math.nan


def loop_tables(
    rows: list[dict[str, Any]], planners: Sequence[str]
) -> tuple[list[str], dict[tuple[str, str, str, str], tuple[Paired, float]]]:
    lines: list[str] = []
    verdict: dict[tuple[str, str, str, str], tuple[Paired, float]] = {}
    scenarios = list(dict.fromkeys(r["scenario"] for r in rows))
    idx = {(r["planner"], r["scenario"], r["seed"], r["predictor"]): r for r in rows}
    for planner in planners:
        how = ("the robot acts on the forecasts" if planner == "mpc"
               else "the robot ignores the forecasts: one crowd for every predictor")  # fmt: skip
        cols = " | ".join(f"{p} ADE" for p in PREDICTORS) + " | " + " | ".join(f"{p} NLL" for p in PREDICTORS)
        lines += [
            f"**(c) in the loop, {planner}** ({how}); means over the distinct seeds",
            "",
            f"| scenario | seeds | points | {cols} |",
            "|---|---|---:|" + "---:|" * (2 * len(PREDICTORS)),
        ]
        keys: dict[str, list[tuple[str, int]]] = {"all": [], "synthetic": [], "windows": []}
        for s in scenarios:
            seeds = distinct_seeds(rows, planner, s)
            if not seeds:
                continue
            group = "windows" if s.endswith("-socialpec-along") else "synthetic"
            for seed in seeds:
                keys["all"].append((s, seed))
                keys[group].append((s, seed))

            cells = []
            for metric in ("forecast_ade_m", "forecast_nll"):
                v = {p: seed_mean(idx, (planner, s, p), seeds, metric) for p in PREDICTORS}
                cells += [f"**{v[p]:.3f}**" if v[p] == min(v.values()) else f"{v[p]:.3f}" for p in PREDICTORS]
            pts = seed_mean(idx, (planner, s, "social-pec"), seeds, "forecast_points")
            lines.append(f"| {s} | {','.join(map(str, seeds))} | {pts:.0f} | {' | '.join(cells)} |")
        lines += [
            "",
            f"Paired by (scenario, seed), {planner}: social-pec minus the baseline (negative: "
            "Social-PEC is better), mean with a 95 % bootstrap interval, Wilcoxon p Holm-corrected "
            "over this table's rows:",
            "",
            "| episodes | baseline | metric | n | social-pec | baseline | difference [95 % CI] | p (Holm) |",
            "|---|---|---|---:|---:|---:|---|---:|",
        ]
        comps = []
        for group, ks in keys.items():
            if not ks or (group != "all" and len(ks) == len(keys["all"])):
                continue
            for base in ("cv", "cv-speed"):
                for metric in ("forecast_ade_m", "forecast_nll"):
                    a = {key: idx[(planner, *key, base)][metric] for key in ks}
                    b = {key: idx[(planner, *key, "social-pec")][metric] for key in ks}
                    comps.append((group, base, metric, paired(a, b)))
        adj = holm([c[3].p for c in comps])
        for (group, base, metric, pr), p in zip(comps, adj, strict=True):
            lines.append(
                f"| {group} | {base} | {metric} | {pr.n} | {pr.mean_b:.3f} | {pr.mean_a:.3f} "
                f"| {pr.diff:+.3f} [{pr.lo:+.3f}, {pr.hi:+.3f}] | {p:.3g} |"
            )
            verdict[(planner, group, base, metric)] = (pr, p)
        lines.append("")
    return lines, verdict


# ---------------------------------------------------------------- the page


def header(argv: Sequence[str]) -> list[str]:
    def git(*a: str) -> str:
        try:
            return subprocess.run(
                ["git", *a], cwd=REPO, capture_output=True, text=True, check=True
            ).stdout.rstrip()
        except (OSError, subprocess.CalledProcessError):
            return "unknown"

    subject = git("log", "-1", "--format=%s", "HEAD")
    dirty = git("status", "--porcelain", "--", "simcrowd", "bench/predictor_on_simulated_crowd.py")
    changed = f"; uncommitted changes: {', '.join(ln[3:] for ln in dirty.splitlines())}" if dirty else ""
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next((ln.split(":", 1)[1].strip() for ln in f if ln.startswith("model name")), cpu)
    except OSError:
        pass
    cmd = shlex.join(
        ["python", os.path.relpath(argv[0], REPO) if os.path.isabs(argv[0]) else argv[0], *argv[1:]]
    )
    return [
        f"Command: `{cmd}`",
        f"Host: {socket.gethostname()} ({cpu}, {os.cpu_count()} CPUs; torch {torch.__version__}, "
        f"{torch.get_num_threads()} thread), {datetime.datetime.now().astimezone():%Y-%m-%d %H:%M %Z}",
        f"Commit: {git('rev-parse', '--short=12', 'HEAD')} ({subject[:80]}){changed}",
    ]


def held(a: float, b: float) -> str:
    return "holds" if a <= b else "DOES NOT HOLD"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", help="ETH/UCY folder (default: $SIMCROWD_DATA)")
    ap.add_argument(
        "--scene", action="append", help=f"test scenes for (a), (b) (repeatable; default {TEST_SCENES})"
    )
    ap.add_argument(
        "--scenario", action="append", help="scenarios for (c) (repeatable; default the 8 reactive ones)"
    )
    ap.add_argument("--planner", action="append", choices=PLANNERS, help="planners for (c) (default both)")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1], help="seeds for (c) (default 0 1)")
    ap.add_argument("--samples", type=int, default=20, help="cv-speed's samples (default 20)")
    ap.add_argument(
        "--max-windows", type=int, help="at most this many windows per scene and set, evenly spread"
    )
    ap.add_argument("--no-windows", action="store_true", help="skip (a) and (b)")
    ap.add_argument("--no-loop", action="store_true", help="skip (c)")
    ap.add_argument("--jobs", type=int, default=2, help="processes (default 2; 1 runs in this one)")
    ap.add_argument("--docs", help="also write the page here (.md)")
    args = ap.parse_args()
    torch.set_num_threads(1)
    root = resolve_data_dir(args.data)
    scenes = args.scene or list(TEST_SCENES)
    for s in scenes:
        validation_fold(s)  # an unknown or training-only scene is refused before any work
    scenarios = args.scenario or list(SCENARIOS)
    for s in scenarios:
        load_scenario(s)
    planners = args.planner or list(PLANNERS)
    t_all = time.perf_counter()
    out = ["# Social-PEC and constant velocity on the simulated crowd", "", *header(sys.argv), ""]
    doc = (__doc__ or "").split("\n\n    python")[0]
    out += [doc, ""]
    verdicts: list[str] = []
    if not args.no_windows:
        t0 = time.perf_counter()
        res = measure_windows(
            root, scenes, k=args.samples, max_windows=args.max_windows, seed=0, jobs=args.jobs
        )
        cap = "" if args.max_windows is None else f", at most {args.max_windows} windows per scene and set"
        out += [f"## (a), (b): windows ({time.perf_counter() - t0:.0f} s{cap})", ""]
        summary = {}
        for name, title in WINDOW_SETS.items():
            lines, summary[name] = window_table(title, res[name])
            out += [*lines, ""]
        out += [
            "Mean over the folds, and in how many folds Social-PEC is at least as good as cv:",
            "",
            "| windows | metric | social-pec | cv | cv-speed | Social-PEC >= CV |",
            "|---|---|---:|---:|---:|---|",
        ]
        for name, sm in summary.items():
            for m in ("ade", "nll"):
                a = {p: sm["average"][p][m] for p in PREDICTORS}
                out.append(
                    f"| {name} | {m.upper()} | {a['social-pec']:.3f} | {a['cv']:.3f} | {a['cv-speed']:.3f} "
                    f"| {held(a['social-pec'], a['cv'])} ({sm['held_folds'][m]}/{sm['n_folds']} folds) |"
                )
                if name != "recorded-ticks":
                    verdicts.append(
                        f"{'(a)' if name == 'recorded' else '(b)'} {name} windows, "
                        f"{'deterministic ADE' if m == 'ade' else 'NLL'}: Social-PEC >= CV "
                        f"{held(a['social-pec'], a['cv'])} (social-pec {a['social-pec']:.3f}, cv "
                        f"{a['cv']:.3f}, cv-speed {a['cv-speed']:.3f}; {sm['held_folds'][m]} of "
                        f"{sm['n_folds']} folds)"
                    )
        out += ["", CV_SPEED_NOTE, "", *shape_table(res), ""]
    if not args.no_loop:
        t0 = time.perf_counter()
        rows = measure_loop(
            scenarios, planners, args.seeds, data_dir=args.data, k=args.samples, jobs=args.jobs
        )
        out += [f"## (c) in the loop ({len(rows)} episodes, {time.perf_counter() - t0:.0f} s)", ""]
        lines, v = loop_tables(rows, planners)
        out += lines
        for (planner, group, base, metric), (pr, p) in v.items():
            if base != "cv" or group != "all":
                continue
            sig = "significant" if p < 0.05 else "not significant"
            verdicts.append(
                f"(c) {planner}, {metric}: Social-PEC >= CV {held(pr.mean_b, pr.mean_a)} "
                f"(social-pec {pr.mean_b:.3f}, cv {pr.mean_a:.3f}, paired difference {pr.diff:+.3f} "
                f"[{pr.lo:+.3f}, {pr.hi:+.3f}], n {pr.n}, p {p:.2g} Holm, {sig})"
            )
    cpu_s = sum(
        r.ru_utime + r.ru_stime
        for r in (resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN))
    )
    out += [
        "## Verdict",
        "",
        *(f"- {v}" for v in verdicts),
        "",
        f"Total {time.perf_counter() - t_all:.0f} s wall, {cpu_s:.0f} s CPU over {args.jobs} process(es).",
    ]
    text = "\n".join(out) + "\n"
    print(text)
    if args.docs:
        sys.path.insert(0, str(Path(__file__).resolve().parent))
        from docs_page import page_provenance, write_json

        Path(args.docs).write_text(text)
        prov = page_provenance(text)
        assert prov is not None, "header() names the command"
        print(f"written: {args.docs}, {write_json(args.docs, prov)}")


if __name__ == "__main__":
    main()
