"""Uncertainty in the loop: do the MPC's forecast regions hold what their level says, and does the
risk level order clearance and efficiency as it should?

Runs ``scenarios/studies/uncertainty-in-the-loop.toml`` (Social-PEC's Gaussian, Student-t and
conformal error laws; delta 0.01, 0.05, 0.1 and 0.2; adaptive conformal regions off and on; 8 suite
episodes per group) through ``run_batch`` and reports, per configuration and group:

- the in-loop region coverage (``forecast_region_cover``), pooled over the group's episodes by
  their forecast points, with the regions' mean adapted scale (``forecast_region_scale``); target:
  within 2 points of 1 - delta;
- the risk sweep, paired on the same episodes: a larger delta should give a smaller clearance
  (``min_distance_m``) and a shorter path (``path_length_ratio``, over successes), in order over the
  swept deltas (Page's L test over three or more), with the in-loop chance-constraint violation
  rate (``cc_violation_rate``) at or below delta.

    python bench/uncertainty_in_the_loop.py --workers 2 --page docs/results/uncertainty-in-the-loop.md \\
        --plot docs/results/uncertainty-in-the-loop.png
"""

from __future__ import annotations

import simcrowd  # noqa: F401  # first: numpy and torch load with its AVX2 kernels (simcrowd/core/kernels.py)

# isort: split
import argparse
import math
import tomllib
from collections import defaultdict
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from study_bench import add_study_args, group_of, stored_note, study_rows

STUDY = (
    Path(__file__).resolve().parents[1]
    / "simcrowd"
    / "scenarios"
    / "studies"
    / "uncertainty-in-the-loop.toml"
)
GROUPS = ("replay", "window", "handover", "synthetic")
GROUP_LABEL = {
    "replay": "blind replay",
    "window": "Social-PEC windows",
    "handover": "hand-over",
    "synthetic": "synthetic",
    "reactive": "reactive (windows, hand-over, synthetic)",
    "all": "all",
}
LAWS = ("social-pec", "social-pec-t", "social-pec-conformal")
TOLERANCE_PT = 2.0
# The risk sweep's paired metrics and the sign of delta 0.1 minus delta 0.05 the ordering expects.
SWEEP_METRICS = (("min_distance_m", -1), ("path_length_ratio", -1))
LAW_LABEL = {"social-pec": "Gaussian", "social-pec-t": "Student-t", "social-pec-conformal": "conformal"}


def rows_by_config(
    rows: Sequence[Mapping[str, Any]],
) -> dict[tuple[str, float, float], list[Mapping[str, Any]]]:
    """The store's newest distinct episodes by (predictor, delta, adaptive_step)."""
    from simcrowd.core.stats import distinct_episodes
    from simcrowd.tooling.report import latest

    newest, _ = latest(rows)
    distinct, _ = distinct_episodes(newest)
    out: dict[tuple[str, float, float], list[Mapping[str, Any]]] = defaultdict(list)
    for r in distinct:
        o = dict(r["options"])
        out[(r["predictor"], float(o["delta"]), float(o.get("adaptive_step", 0.0)))].append(r)
    return out


def pooled_cover(rows: Sequence[Mapping[str, Any]]) -> tuple[float, float, int, int]:
    """(coverage, mean region scale, episodes, points) pooled by forecast points."""
    c = scale_sum = n = 0.0
    eps = 0
    for r in rows:
        m = r["metrics"]
        pts, cov, scale = (
            m.get("forecast_points", 0.0),
            m.get("forecast_region_cover"),
            m.get("forecast_region_scale"),
        )
        if not (pts and cov is not None and math.isfinite(cov) and math.isfinite(scale)):
            continue
        c += cov * pts
        scale_sum += scale * pts
        n += pts
        eps += 1
    return (c / n, scale_sum / n, eps, int(n)) if n else (math.nan, math.nan, 0, 0)


def in_group(rows: Sequence[Mapping[str, Any]], group: str) -> list[Mapping[str, Any]]:
    if group == "all":
        return list(rows)
    if group == "reactive":
        return [r for r in rows if group_of(r["scenario"]) != "replay"]
    return [r for r in rows if group_of(r["scenario"]) == group]


def coverage_table(by: Mapping[tuple[str, float, float], list[Mapping[str, Any]]]) -> tuple[str, list[dict]]:
    cols = ("replay", "reactive", "all")
    lines = [
        "| forecast law | delta | adaptive | "
        + " | ".join(GROUP_LABEL[g] for g in cols)
        + " | within 2 pt |",
        "|---" * (len(cols) + 4) + "|",
    ]
    data = []
    for (pred, delta, step), rows in sorted(by.items()):
        cells, ok = [], True
        for g in cols:
            cov, scale, eps, pts = pooled_cover(in_group(rows, g))
            target = 1 - delta
            dev = 100 * (cov - target)
            ok &= abs(dev) <= TOLERANCE_PT if g != "all" else True
            cells.append(f"{100 * cov:.1f} ({f'scale {scale:.2f}; ' if step else ''}{eps} ep.)")
            data.append(
                {
                    "predictor": pred,
                    "delta": delta,
                    "adaptive_step": step,
                    "group": g,
                    "cover": cov,
                    "scale": scale,
                    "episodes": eps,
                    "points": pts,
                    "dev_pt": dev,
                }
            )
        lines.append(
            f"| {pred} | {delta:g} | {step:g} | " + " | ".join(cells) + f" | {'yes' if ok else 'no'} |"
        )
    return "\n".join(lines), data


def _key(r: Mapping[str, Any]) -> tuple[str, int]:
    return (str(r["scenario"]), int(r["seed"]))


def _sweep_test(arms: Sequence[Mapping[tuple[str, int], float]]) -> tuple[str, int, tuple[float, ...], float]:
    """(test, n, each arm's mean over the episodes every arm shares, p) that the values rise along
    ``arms`` (the deltas from largest to smallest): Page's L over three or more, the two-sided
    Wilcoxon signed-rank over two."""
    from simcrowd.core.stats import paired, trend

    if len(arms) >= 3:
        t = trend(arms)
        return "Page", t.n, t.means, t.p
    r = paired(arms[0], arms[1])
    return "Wilcoxon", r.n, (r.mean_a, r.mean_b), r.p


def sweep_table(by: Mapping[tuple[str, float, float], list[Mapping[str, Any]]]) -> tuple[str, list[dict]]:
    """Per law and adaptive setting, clearance and path along the swept deltas, paired on the
    episodes every delta shares, then the violation rate at each delta."""
    from simcrowd.core.stats import holm
    from simcrowd.tooling.report import episode_values

    tests: list[dict] = []
    for pred in LAWS:
        for step in sorted({k[2] for k in by}):
            deltas = sorted(d for (p, d, a) in by if p == pred and a == step)
            if len(deltas) < 2:
                continue
            vals = {d: {_key(r): episode_values(r) for r in by[(pred, d, step)]} for d in deltas}
            for metric, expect in SWEEP_METRICS:
                # Values rising as delta falls is the expected order when the metric falls with delta.
                order = deltas[::-1] if expect < 0 else deltas
                arms = [{k: v[metric] for k, v in vals[d].items()} for d in order]
                test, n, arm_means, p = _sweep_test(arms)
                means = dict(sorted(zip(order, arm_means, strict=True))) if n else {}
                steps = np.diff([means[d] for d in deltas]) if means else np.array([])
                tests.append(
                    {"predictor": pred, "adaptive_step": step, "metric": metric, "n": n, "deltas": deltas,
                     "means": means, "monotone": bool(len(steps) and (np.sign(steps) == expect).all()),
                     "test": test, "p": p}
                )  # fmt: skip
            rates = {d: float(np.nanmean([v["cc_violation_rate"] for v in vals[d].values()])) for d in deltas}
            tests.append(
                {"predictor": pred, "adaptive_step": step, "metric": "cc_violation_rate",
                 "n": min(len(vals[d]) for d in deltas), "deltas": deltas, "means": rates,
                 "as_expected": all(rates[d] <= d for d in deltas)}
            )  # fmt: skip
    adjusted = iter(holm([t["p"] for t in tests if "p" in t]))
    lines = [
        "| forecast law | adaptive | metric | n | mean at each delta | in order | test | p | Holm p "
        "| as expected |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for t in tests:
        cell = " / ".join(f"{d:g}: {t['means'][d]:.4g}" for d in t["deltas"] if d in t["means"]) or "–"
        if "p" in t:
            t["holm_p"] = next(adjusted)
            t["as_expected"] = bool(t["monotone"] and t["holm_p"] < 0.05)
            lines.append(
                f"| {t['predictor']} | {t['adaptive_step']:g} | `{t['metric']}` | {t['n']} | {cell} | "
                f"{'yes' if t['monotone'] else 'no'} | {t['test']} | {t['p']:.2g} | {t['holm_p']:.2g} | "
                f"{'yes' if t['as_expected'] else 'no'} |"
            )
        else:
            lines.append(
                f"| {t['predictor']} | {t['adaptive_step']:g} | cc_violation_rate | {t['n']} | {cell} | | "
                f"| | | {'yes' if t['as_expected'] else 'no'} (at or below delta) |"
            )
        t["means"] = {f"{d:g}": m for d, m in t["means"].items()}
    return "\n".join(lines), tests


def closed_loop_table(
    by: Mapping[tuple[str, float, float], list[Mapping[str, Any]]],
) -> tuple[str, list[dict]]:
    """Per configuration: success and contact rates (Wilson 95 % intervals) and how often its rows
    could not be met, the cause to look at when the sweep's order fails."""
    from simcrowd.core.stats import wilson_interval

    lines = [
        "| forecast law | delta | adaptive | n | success | collision | steps with slack | fallback steps "
        "| worst slack (m) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    data = []
    for (pred, delta, step), rows in sorted(by.items()):
        n = len(rows)
        row = {"predictor": pred, "delta": delta, "adaptive_step": step, "n": n}
        cells = []
        for metric in ("success", "collision"):
            k = sum(r["metrics"].get(metric, 0.0) > 0 for r in rows)
            lo, hi = wilson_interval(k, n)
            row[metric] = k / n
            cells.append(f"{k / n:.2f} [{lo:.2f}, {hi:.2f}]")
        for metric in ("slack_frac", "fallback_frac", "max_slack_m"):
            row[metric] = float(np.nanmean([r["metrics"].get(metric, math.nan) for r in rows]))
        cells += [f"{row['slack_frac']:.3f}", f"{row['fallback_frac']:.3f}", f"{row['max_slack_m']:.2f}"]
        lines.append(f"| {pred} | {delta:g} | {step:g} | {n} | " + " | ".join(cells) + " |")
        data.append(row)
    return "\n".join(lines), data


def plot(cover: list[dict], path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2), sharey=True)
    for ax, delta in zip(axes, (0.05, 0.1), strict=True):
        rows = [d for d in cover if d["delta"] == delta and d["group"] in ("replay", "reactive")]
        labels = sorted({(d["predictor"], d["adaptive_step"]) for d in rows})
        x = np.arange(len(labels))
        for j, g in enumerate(("replay", "reactive")):
            vals = [
                next(
                    (
                        100 * d["cover"]
                        for d in rows
                        if (d["predictor"], d["adaptive_step"]) == lab and d["group"] == g
                    ),
                    np.nan,
                )
                for lab in labels
            ]
            ax.bar(x + (j - 0.5) * 0.38, vals, 0.38, label=GROUP_LABEL[g])
        ax.axhspan(
            100 * (1 - delta) - TOLERANCE_PT,
            100 * (1 - delta) + TOLERANCE_PT,
            color="0.5",
            alpha=0.25,
            label=f"1 - delta ± {TOLERANCE_PT:g} pt",
        )
        ax.set_xticks(
            x,
            [f"{LAW_LABEL[p]}\n{'ACI' if s else 'fixed'}" for p, s in labels],
            fontsize=7,
        )
        ax.set(title=f"delta = {delta:g}", ylabel="in-loop region coverage (%)", ylim=(70, 100))
        ax.grid(axis="y", alpha=0.3)
    axes[0].legend(fontsize=8, loc="lower left")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    add_study_args(ap, study=STUDY, out="runs/bench/uncertainty-in-the-loop")
    ap.add_argument("--plot", help="write the coverage plot (PNG)")
    args = ap.parse_args()
    by = rows_by_config(study_rows(args))
    cover_md, cover = coverage_table(by)
    sweep_md, sweep = sweep_table(by)
    loop_md, loop = closed_loop_table(by)
    print(cover_md, "\n", sweep_md, "\n", loop_md, sep="\n")
    if args.plot:
        plot(cover, args.plot)
        print(f"plot: {args.plot}")
    if args.page:
        from docs_page import write

        n_eps = ", ".join(str(n) for n in sorted({len(v) for v in by.values()}))
        study = Path(args.study)
        where = study.resolve()
        name = where.relative_to(STUDY.parents[2]) if where.is_relative_to(STUDY.parents[2]) else study.name
        what = " ".join(tomllib.loads(study.read_text()).get("description", "").split())
        title = "Uncertainty in the loop" + ("" if where == STUDY else f" ({study.stem})")
        body = stored_note(args) + (
            f"The study `{name}`: {len(by)} configurations, {n_eps} distinct episodes each (a blind "
            f"replay plays out the same under any seed, so it is one episode). {what}\n\n"
            "The robot is the chance-constrained MPC with Social-PEC "
            "forecasts carrying the Gaussian (`social-pec`), Student-t (`social-pec-t`) or conformal "
            "(`social-pec-conformal`) error law fitted on each fold's validation split; `adaptive` is the "
            "MPC's `adaptive_step` per pedestrian (0: the regions stay the law's at 1 - delta; above: "
            "adaptive conformal regions, each forecast step's region scaled online from the misses seen "
            "so far in the episode, and the rows back off by the same scale).\n\n"
            "## In-loop region coverage\n\n"
            "Share of the forecast points (every pedestrian the planner was given, every forecast step) "
            "whose realised position lay inside the forecast's region at the planner's level, pooled over "
            "the group's episodes by points; where the regions adapt, their mean scale (a multiple of the "
            "law's own radius at 1 - delta) in brackets. Target: within "
            f"{TOLERANCE_PT:g} points of 1 - delta on blind replay and on the "
            "reactive crowds.\n\n"
            + cover_md
            + "\n\n"
            + (f"![coverage]({Path(args.plot).name})\n\n" if args.plot else "")
            + "## Risk sweep\n\n"
            "The swept deltas on the same episodes: each metric's mean at each delta over the episodes "
            "every delta shares, whether those means move in the expected order, and a paired test of "
            "that order (over three or more deltas Page's L test of the ordered alternative, one-sided; "
            "over two the two-sided Wilcoxon signed-rank), Holm over the table's tests. Expected: a "
            "larger delta gives a smaller clearance (`min_distance_m`) and a shorter path "
            "(`path_length_ratio`, successes only), significantly and in order, and the in-loop "
            "chance-constraint violation rate stays at or below delta.\n\n" + sweep_md + "\n\n"
            "## Closed loop\n\n"
            "Per configuration, over its distinct episodes: the share that reached the goal and the share "
            "with any contact (95 % Wilson intervals), and how often the rows could not be met: the mean "
            "share of control steps whose plan needed slack (`slack_frac`) or fell back to braking "
            "(`fallback_frac`), and the mean of each episode's largest slack (`max_slack_m`). Where the "
            "rows cannot be met the plan follows the slack penalties rather than delta, which is what "
            "to look at when the sweep's order fails.\n\n" + loop_md + "\n"
        )
        data = {"coverage": cover, "sweep": sweep, "closed_loop": loop}
        print(f"page: {write(args.page, title, body, data)}")


if __name__ == "__main__":
    main()
