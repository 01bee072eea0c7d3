"""The MPC's two QP solvers on the same QPs: OSQP (the default, warm started from the last plan's
duals) and HPIPM (``mpc:qp_solver=hpipm``: the same QP laid out stage by stage, started from the
guess's primal point).

The MPC drives each episode with OSQP; every QP it solves is handed, at the same linearisation
point and from the same guess, to HPIPM and to a tight OSQP (tolerances 1e-8, polished) whose plan
is the reference. Per solver: the time of each solve (one thread; the linearisation and the
problem's data included, as each solver builds its own), its iterations, and how far its plan is
from the reference: the objective's excess over the reference's (relative, floored at 1) and the
largest difference in planned position. Episodes: the replayed ETH/UCY scenes of
``bench/mpc_speed.py`` and two walled scenes, CV forecasts.

    python bench/qp_solvers.py --data ../shared/data/eth_ucy --page docs/results/qp-solvers.md

The time per control step with each solver driving is ``bench/mpc_speed.py --planner mpc --planner
mpc:qp_solver=hpipm``; closed-loop quality paired on the benchmark suite is ``bench/qp_termination.py
--study simcrowd/scenarios/studies/qp-solvers.toml``.
"""

from __future__ import annotations

import simcrowd  # noqa: F401  # first: numpy and torch load with its AVX2 kernels (simcrowd/core/kernels.py)

# isort: split
import argparse
import time
from typing import Any

import numpy as np
import torch
from docs_page import write
from mpc_speed import SCENARIOS

WALLED = ("hallway-pass-medium", "blind-corner-medium")
TIGHT = {"eps_abs": 1e-6, "eps_rel": 1e-6, "max_iter": 20000, "polishing": True}
SOLVERS = ("osqp", "hpipm")


def episode(name: str, data: str | None) -> list[dict[str, Any]]:
    """Every QP of one MPC episode, solved by the three: per QP the times (ms), iterations,
    objectives and the largest position difference from the reference (m)."""
    from simcrowd.simulation.episode import run_episode
    from simcrowd.simulation.factories import episode_planner, episode_predictor
    from simcrowd.simulation.planners.mpc import qp
    from simcrowd.simulation.planners.mpc.core import plan_cost
    from simcrowd.simulation.planners.mpc.hpipm import HpipmBackend
    from simcrowd.simulation.scenario import load_scenario

    rows: list[dict[str, Any]] = []
    others: dict[int, tuple[HpipmBackend, qp.OsqpBackend]] = {}
    solve = qp.OsqpBackend.solve

    def timed(backend: Any, step: Any, guess: Any, evade: bool) -> tuple[Any, float]:
        t = time.perf_counter()
        sol = solve(backend, step, guess, evade=evade) if isinstance(backend, qp.OsqpBackend) else (
            backend.solve(step, guess, evade=evade))  # fmt: skip
        return sol, (time.perf_counter() - t) * 1e3

    def side_by_side(self: qp.OsqpBackend, step: Any, guess: Any, *, evade: bool = False) -> Any:
        if id(self) not in others:
            others[id(self)] = (HpipmBackend(self.cfg, self.lim), qp.OsqpBackend(self.cfg, self.lim, TIGHT))
        hp, tight = others[id(self)]
        sols = {"osqp": timed(self, step, guess, evade), "hpipm": timed(hp, step, guess, evade)}
        ref, _ = timed(tight, step, guess, evade)
        row: dict[str, Any] = {"evade": evade, "ref": np.nan}
        if ref is not None:
            row["ref"] = plan_cost(self.cfg, step, ref.z, ref.u, ref.slack, evade=evade)
        for s, (sol, ms) in sols.items():
            row[f"{s}_ms"] = ms
            row[f"{s}_iter"] = sol.iterations if sol is not None else np.nan
            row[f"{s}_cost"] = (
                plan_cost(self.cfg, step, sol.z, sol.u, sol.slack, evade=evade) if sol is not None else np.nan
            )
            row[f"{s}_dpos"] = (
                float(np.abs(sol.z[:, :2] - ref.z[:, :2]).max()) if sol is not None and ref is not None
                else np.nan
            )  # fmt: skip
        rows.append(row)
        return sols["osqp"][0]

    sc = load_scenario(name)
    qp.OsqpBackend.solve = side_by_side  # type: ignore[method-assign]
    try:
        run_episode(sc, episode_planner("mpc", sc), episode_predictor("cv", sc), data_dir=data,
                    counterfactual=False)  # fmt: skip
    finally:
        qp.OsqpBackend.solve = solve  # type: ignore[method-assign]
    return rows[2:]  # the first solves of each problem set its solver up


def summary(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per solver: the solve-time percentiles, iterations and the distance from the reference."""
    ref = np.array([r["ref"] for r in rows])
    out = []
    for s in SOLVERS:
        ms = np.array([r[f"{s}_ms"] for r in rows])
        cost = np.array([r[f"{s}_cost"] for r in rows])
        dpos = np.array([r[f"{s}_dpos"] for r in rows])
        gap = (cost - ref) / np.maximum(1.0, np.abs(ref))
        ok = np.isfinite(gap)
        p50, p90, p99 = np.percentile(ms, [50, 90, 99])
        out.append({
            "solver": s, "qps": len(rows), "p50_ms": p50, "p90_ms": p90, "p99_ms": p99,
            "max_ms": float(ms.max()),
            "iterations_p50": float(np.nanmedian([r[f"{s}_iter"] for r in rows])),
            "failed": int((~np.isfinite(cost)).sum()),
            "gap_p50": float(np.median(gap[ok])), "gap_p90": float(np.percentile(gap[ok], 90)),
            "gap_below_ref_share": float((gap[ok] < -1e-3).mean()),
            "dpos_p50_m": float(np.nanmedian(dpos)), "dpos_p90_m": float(np.nanpercentile(dpos, 90)),
            "dpos_max_m": float(np.nanmax(dpos)),
        })  # fmt: skip
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", help="ETH/UCY folder (default $SIMCROWD_DATA)")
    ap.add_argument("--scenario", action="append", help="scenarios (default: mpc_speed's and two walled)")
    ap.add_argument("--page", help="write the figures to this results page (markdown)")
    args = ap.parse_args()
    torch.set_num_threads(1)
    names = args.scenario or [*SCENARIOS, *WALLED]
    per: dict[str, list[dict[str, Any]]] = {n: episode(n, args.data) for n in names}
    every = [r for rows in per.values() for r in rows]
    table = summary(every)
    walled = summary([r for n in names if n in WALLED for r in per[n]]) if set(names) & set(WALLED) else []
    head = (
        "| solver | QPs | p50 (ms) | p90 (ms) | p99 (ms) | max (ms) | iterations p50 | failed | "
        "objective excess p50 / p90 | below the reference | position difference p50 / p90 / max (m) |\n"
        "|---|---:|---:|---:|---:|---:|---:|---:|---|---:|---|\n"
    )

    def md(rows: list[dict[str, Any]]) -> str:
        return head + "\n".join(
            f"| {r['solver']} | {r['qps']} | {r['p50_ms']:.2f} | {r['p90_ms']:.2f} | {r['p99_ms']:.2f} | "
            f"{r['max_ms']:.1f} | {r['iterations_p50']:.0f} | {r['failed']} | {r['gap_p50']:+.4f} / "
            f"{r['gap_p90']:+.4f} | {r['gap_below_ref_share']:.2f} | {r['dpos_p50_m']:.3f} / "
            f"{r['dpos_p90_m']:.3f} / {r['dpos_max_m']:.3f} |"
            for r in rows
        )

    ratio = {k: table[1][k] / table[0][k] for k in ("p50_ms", "p99_ms")}
    text = md(table) + f"\n\nHPIPM / OSQP: p50 {ratio['p50_ms']:.2f}x, p99 {ratio['p99_ms']:.2f}x."
    print(text)
    if walled:
        print("\nwalled scenes only:\n" + md(walled))
    if args.page:
        body = (
            f"Every QP of one MPC episode (OSQP driving, CV forecasts) in each of {', '.join(names)}, "
            "solved at the same linearisation point from the same guess by OSQP (today's default, "
            "warm started from the last plan's duals), by HPIPM (`qp_solver = \"hpipm\"`, the same QP "
            "laid out stage by stage, from the guess's primal point) and by a tight OSQP (tolerances "
            "1e-8, polished), the reference. Times per solve on one thread, the linearisation and the "
            "problem's data included. The objective excess is (objective - reference's) / max(1, "
            "|reference's|); an excess below zero is a plan that breaks the rows by up to the "
            "solver's tolerance (OSQP's is 1e-2); 'below the reference' counts those under -1e-3. "
            "'failed': no usable plan (out of iterations and not within 5 cm of feasible), where the "
            "MPC falls back.\n\n"
            "## Every scene\n\n" + text + "\n"
            + (f"\n## The walled scenes ({', '.join(WALLED)})\n\n" + md(walled) + "\n" if walled else "")
        )  # fmt: skip
        print(write(args.page, "QP solvers on the same QPs", body, {"rows": table, "walled": walled}))


if __name__ == "__main__":
    main()
