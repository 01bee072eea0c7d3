"""Sanity orderings on the benchmark suite, measured through the real batch.

Orderings any credible evaluator must reproduce (DESIGN.md, "Evaluation protocol"), each a paired
comparison on common distinct episodes (``simcrowd.core.stats.paired``: mean of b - a, seeded bootstrap
interval, Wilcoxon signed-rank), Holm-corrected over every row of the table:

1. go-to-goal is worse than ORCA, social force and the MPC (Social-PEC forecasts, ``simcrowd run``'s
   default) on safety or social cost in the reactive crowds (hand-over, Social-PEC windows,
   synthetic, pooled) at the default settings: collision, collision_robot_caused,
   ttc_below_2s_frac, proxemics_intimate_frac;
2. for the MPC, oracle forecasts are at least as safe as Social-PEC's, and Social-PEC's at least as
   safe as CV's, in the reactive crowds (collision, collision_robot_caused, min_distance_m) and in
   blind replay (collision, contacts_avoidable, min_distance_m);
3. a smaller chance-constraint risk (mpc ``delta`` 0.01 against 0.2) gives a larger clearance
   (min_distance_m) and a longer path (path_length_ratio, over successes);
4. collisions and social cost (ttc_below_2s_frac, proxemics_intimate_frac) grow with density and
   with the inattentive share (0 against 0.6), for go-to-goal, ORCA, social force and the MPC.

The scenarios: ``--episodes-per-group`` suite files of each group, chosen deterministically. A
group's files fall into blocks (a recorded scene and robot path; a synthetic layout family), the
blocks are taken round-robin over scenes (layout kinds), and each block gives its low- and
high-density file first (the suite's tags for a recorded moment, the smallest and largest crowd
of a synthetic family), then its medium ones. Density is compared within a block (low against
high, same scene and path, or same layout), so it is paired too. The three recorded groups pick
the same moments (the suite made them alike), so blind replay, hand-over and window share them.

The script writes its studies into ``--out/studies`` (the inattentive shares other than the
default as scenario files of their own in ``--out/scenarios``) and runs them with ``run_batch``
into ``--out/results.sqlite``: rerunning continues where it stopped and runs nothing twice.
``--no-run`` analyses what the store holds. A row whose comparison cannot be made (an arm not yet
run) shows n = 0 and "untested".

A verdict per row: "held" where the difference has the expected sign and the Holm-corrected p is
below 0.05; "not held (reversed)" where it is significant the other way; otherwise "not held
(n.s.)", or for the "at least as safe" rows of ordering 2 "no worse (n.s.)" where the mean
difference is zero or in the expected direction (the absence of a significant reverse, not a proof
of safety) and "not shown (n.s., b worse)" where it points the other way.

    SIMCROWD_DATA=../shared/data/eth_ucy python bench/sanity_orderings.py            # about an hour
    SIMCROWD_DATA=../shared/data/eth_ucy python bench/sanity_orderings.py --quick    # a smoke run
"""

from __future__ import annotations

import simcrowd  # noqa: F401  # first: numpy and torch load with its AVX2 kernels (simcrowd/core/kernels.py)

# isort: split
import argparse
import functools
import json
import math
import re
import sys
import time
import tomllib
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
PAGE = REPO / "docs" / "results" / "sanity-orderings.md"
ALPHA = 0.05
DEFAULT_SHARE = 0.3  # simcrowd.simulation.scenario.INATTENTIVE_SHARE (checked in main)
SHARES = (0.0, 0.6)  # beside the default, as scenario files of their own
DELTAS = (0.01, 0.2)  # the MPC's risk, smaller and larger than its default 0.05
DEFAULT_PREDICTOR = "social-pec"  # simcrowd run's default forecaster
MOVING = ("go-to-goal", "orca", "social-force", "mpc")

HAND_OVER, WINDOW, SYNTHETIC, REPLAY = "hand-over", "Social-PEC window", "synthetic", "blind replay"
REACTIVE = (HAND_OVER, WINDOW, SYNTHETIC)
GROUP_PREFIX = {
    HAND_OVER: "suite-handover-",
    WINDOW: "suite-window-",
    SYNTHETIC: "suite-synthetic-",
    REPLAY: "suite-replay-",
}
LEVELS = ("low", "medium", "high")
# Where a hand-written section of the page starts: kept as it is when the script rewrites the page.
HAND_MARKER = "<!-- hand-written below: kept when bench/sanity_orderings.py rewrites this page -->"

_NAN = float("nan")


# ---------------------------------------------------------------- choosing the suite's files


@dataclass(frozen=True)
class SuiteFile:
    """A suite scenario: ``block`` (a recorded scene and path, e.g. "eth-along", or a synthetic
    layout family, e.g. "corridor-24x6"), ``kind`` (the scene, or the family's layout kind),
    ``level`` (low / medium / high) and ``order`` (the start time in s, or the crowd size)."""

    name: str
    group: str
    block: str
    kind: str
    level: str
    order: float


def describe(name: str, tags: Sequence[str]) -> SuiteFile | None:
    """A recorded moment's :class:`SuiteFile` from its name and tags (its density tag as the
    level); a synthetic layout's with level "" (:func:`synthetic_levels` ranks a family's sizes).
    None for a name outside the suite's four groups."""
    for group, prefix in GROUP_PREFIX.items():
        if not name.startswith(prefix):
            continue
        rest = name[len(prefix) :]
        if group == SYNTHETIC:
            family, _, count = rest.rpartition("-")
            return SuiteFile(name, group, family, family.split("-")[0], "", float(count))
        m = re.fullmatch(r"([a-z0-9]+)-([a-z]+)-([0-9.]+)s", rest)
        if m is None:
            return None
        level = next((t for t in tags if t in LEVELS), "medium")
        return SuiteFile(name, group, f"{m[1]}-{m[2]}", m[1], level, float(m[3]))
    return None


def synthetic_levels(files: Sequence[SuiteFile]) -> list[SuiteFile]:
    """Synthetic files with their level: within each family, the smallest crowd "low", the largest
    "high", the others "medium"; recorded files as they are."""
    sizes: dict[str, list[float]] = {}
    for f in files:
        if f.group == SYNTHETIC:
            sizes.setdefault(f.block, []).append(f.order)
    out = []
    for f in files:
        if f.group == SYNTHETIC:
            lo, hi = min(sizes[f.block]), max(sizes[f.block])
            level = "low" if f.order == lo else "high" if f.order == hi else "medium"
            f = SuiteFile(f.name, f.group, f.block, f.kind, level, f.order)
        out.append(f)
    return out


def _block_order(files: Sequence[SuiteFile]) -> list[str]:
    """Blocks round-robin over kinds (scenes, layout kinds), rotated so that consecutive kinds
    start on different blocks (eth-across, hotel-along, univ-across, ...)."""
    by_kind: dict[str, list[str]] = {}
    for f in files:
        blocks = by_kind.setdefault(f.kind, [])
        if f.block not in blocks:
            blocks.append(f.block)
    kinds = sorted(by_kind)
    for k in kinds:
        by_kind[k].sort()
    order = []
    for r in range(max((len(b) for b in by_kind.values()), default=0)):
        for i, k in enumerate(kinds):
            blocks = by_kind[k]
            if r < len(blocks):
                order.append(blocks[(r + i) % len(blocks)])
    return order


def select(files: Sequence[SuiteFile], n: int) -> list[SuiteFile]:
    """``n`` files of one group, deterministically: each block (in :func:`_block_order`) gives its
    low and its high file (the middle one by start time or size where it has several), then each
    gives a medium one, then the rest round-robin; the first ``n`` of that sequence."""
    by_block: dict[str, list[SuiteFile]] = {}
    for f in sorted(files, key=lambda f: (f.order, f.name)):
        by_block.setdefault(f.block, []).append(f)
    order = _block_order(files)

    def middle(block: str, level: str) -> list[SuiteFile]:
        at = [f for f in by_block[block] if f.level == level]
        return [at[(len(at) - 1) // 2]] if at else []

    seq: list[SuiteFile] = []
    for b in order:
        seq += middle(b, "low") + middle(b, "high")
    for b in order:
        seq += middle(b, "medium")
    rest = {b: [f for f in by_block[b] if f not in seq] for b in order}
    for r in range(max((len(v) for v in rest.values()), default=0)):
        seq += [rest[b][r] for b in order if r < len(rest[b])]
    return seq[:n]


def density_pairs(files: Iterable[SuiteFile]) -> dict[str, tuple[str, str]]:
    """name -> (pair id, "low" or "high"): within each (group, block), the k-th low file (by start
    time or size) paired with the k-th high one; files without a partner are left out."""
    by: dict[tuple[str, str], dict[str, list[SuiteFile]]] = {}
    for f in sorted(files, key=lambda f: (f.order, f.name)):
        if f.level in ("low", "high"):
            by.setdefault((f.group, f.block), {}).setdefault(f.level, []).append(f)
    out: dict[str, tuple[str, str]] = {}
    for (group, block), levels in sorted(by.items()):
        for k, (lo, hi) in enumerate(zip(levels.get("low", []), levels.get("high", []), strict=False)):
            pair = f"{GROUP_PREFIX[group]}{block}#{k}"
            out[lo.name], out[hi.name] = (pair, "low"), (pair, "high")
    return out


@functools.cache
def suite_files() -> tuple[SuiteFile, ...]:
    """Every shipped suite file (scenarios/suite), described, synthetic levels ranked."""
    from simcrowd.simulation.scenario import shipped_scenarios

    files = []
    for name, path in shipped_scenarios().items():
        if path.parent.name != "suite":
            continue
        f = describe(name, tomllib.loads(path.read_text()).get("tags", []))
        if f is not None:
            files.append(f)
    return tuple(synthetic_levels(files))


def choose(n: int) -> dict[str, list[SuiteFile]]:
    """group -> its ``n`` chosen files (:func:`select`)."""
    return {g: select([f for f in suite_files() if f.group == g], n) for g in GROUP_PREFIX}


# ---------------------------------------------------------------- the studies


def variant_text(text: str, share: float) -> str:
    """A scenario file's text with ``pedestrians.inattentive_share`` set to ``share`` (replaced
    where the file sets it, else added first in its ``[pedestrians]`` table)."""
    lines = text.splitlines()
    out, table, done = [], "", False
    for line in lines:
        header = re.fullmatch(r"\s*\[([^\]]+)\]\s*", line)
        if header:
            table = header[1].strip()
        if table == "pedestrians" and re.match(r"\s*inattentive_share\s*=", line):
            continue
        out.append(line)
        if header and table == "pedestrians" and not done:
            out.append(f"inattentive_share = {share!r}")
            done = True
    if not done:
        raise ValueError("the scenario has no [pedestrians] table")
    return "\n".join(out) + "\n"


def _toml_list(xs: Iterable[str]) -> str:
    return "[\n" + "".join(f"    {json.dumps(x)},\n" for x in xs) + "]"


def _study(description: str, scenarios: Sequence[str], predictors: Sequence[str], seeds: Sequence[int],
           planners: Sequence[tuple[str, str]]) -> str:  # fmt: skip
    text = f"description = {json.dumps(description)}\n"
    text += f"scenarios = {_toml_list(scenarios)}\n"
    text += f"predictors = {json.dumps(list(predictors))}\nseeds = {json.dumps(list(seeds))}\n"
    for name, grid in planners:
        text += f'\n[[planners]]\nname = "{name}"\n' + (f"grid = {grid}\n" if grid else "")
    return text


def write_studies(out: Path, chosen: Mapping[str, Sequence[SuiteFile]], seeds: Sequence[int]) -> list[Path]:
    """The four studies (and the inattentive-share scenario files), in the order they run."""
    from simcrowd.simulation.scenario import shipped_scenarios

    reactive = [f.name for g in REACTIVE for f in chosen[g]]
    replay = [f.name for f in chosen[REPLAY]]
    moving = [(p, "") for p in MOVING]
    variants = []
    for share in SHARES:
        folder = out / "scenarios" / f"inattentive-{share:g}"
        folder.mkdir(parents=True, exist_ok=True)
        for name in reactive:
            path = folder / f"{name}.toml"
            text = variant_text(shipped_scenarios()[name].read_text(), share)
            if not path.exists() or path.read_text() != text:  # an unchanged file keeps its episodes' keys
                path.write_text(text)
            variants.append(str(path.resolve()))
    studies = {
        "sanity-default": _study(
            "Sanity orderings 1 and 4 (density): the moving planners in the reactive crowds at the "
            "default settings (Social-PEC forecasts for the MPC)",
            reactive, [DEFAULT_PREDICTOR], seeds, moving,
        ),
        "sanity-forecasts": _study(
            "Sanity ordering 2: the MPC with CV, Social-PEC and oracle forecasts, reactive crowds and "
            "blind replay",
            reactive + replay, ["cv", "social-pec", "oracle"], seeds, [("mpc", "")],
        ),
        "sanity-delta": _study(
            "Sanity ordering 3: the MPC's chance-constraint risk delta, reactive crowds",
            reactive, [DEFAULT_PREDICTOR], seeds, [("mpc", f"{{ delta = {json.dumps(list(DELTAS))} }}")],
        ),
        "sanity-inattentive": _study(
            f"Sanity ordering 4 (inattentive share): the moving planners in the reactive crowds with "
            f"inattentive shares {', '.join(f'{s:g}' for s in SHARES)} (the default {DEFAULT_SHARE:g} "
            "is sanity-default)",
            variants, [DEFAULT_PREDICTOR], seeds, moving,
        ),
    }  # fmt: skip
    (out / "studies").mkdir(parents=True, exist_ok=True)
    paths = []
    for name, text in studies.items():
        path = out / "studies" / f"{name}.toml"
        path.write_text(text)
        paths.append(path)
    return paths


def run_studies(out: Path, studies: Sequence[Path], workers: int, timeout_s: float | None) -> None:
    """Each study through ``run_batch`` into ``out/results.sqlite``; wall times appended to
    ``out/runtimes.jsonl``."""
    from simcrowd.tooling.batch import run_batch
    from simcrowd.tooling.batch.study import code_version

    for path in studies:
        s = run_batch(path, out, workers=workers, episode_timeout_s=timeout_s, progress=True)
        line = {k: s[k] for k in ("study", "total", "skipped", "done", "failed", "wall_s")}
        stamp = {"workers": workers, "code": code_version(), "at": time.strftime("%F %T")}
        with open(out / "runtimes.jsonl", "a") as fh:
            fh.write(json.dumps({**line, **stamp}) + "\n")
        print(
            f"{s['study']}: {s['total']} episodes, {s['skipped']} stored before, {s['done']} run, "
            f"{s['failed']} failed, {s['wall_s']:.0f} s",
            flush=True,
        )


# ---------------------------------------------------------------- episodes and arms


@dataclass(frozen=True)
class Ep:
    """One distinct episode: ``stem`` (the suite file's name, also for a share variant), ``share``
    (the crowd's inattentive share; None for a blind replay), ``variant`` (a share file of this
    script's), ``delta`` (the MPC's option where set, None for its default), ``values`` (the
    report's per-episode numbers: efficiency over successes only)."""

    stem: str
    group: str
    planner: str
    predictor: str
    seed: int
    share: float | None
    variant: bool
    delta: float | None
    values: Mapping[str, float] = field(compare=False)


@functools.cache
def _share(scenario: str) -> float | None:
    from simcrowd.simulation.scenario import load_scenario

    crowd = load_scenario(scenario).crowd
    return None if crowd.source == "replay" else float(crowd.inattentive_share)


def episodes(rows: Sequence[Mapping[str, Any]]) -> tuple[list[Ep], int, int]:
    """The store's rows as :class:`Ep` s: each configuration's newest row, seeds of one episode
    counted once (``report.latest``, ``stats.distinct_episodes``); returns them, the older rows
    and the repeats dropped. Rows with options other than ``delta`` are left out."""
    from simcrowd.core.stats import distinct_episodes
    from simcrowd.tooling.report import episode_values, latest

    newest, older = latest(rows)
    distinct, repeats = distinct_episodes(newest)
    out = []
    for r in distinct:
        options = dict(r["options"])
        if set(options) - {"delta"}:
            continue
        scenario = str(r["scenario"])
        stem = Path(scenario).stem
        f = describe(stem, ())
        if f is None:
            continue
        delta = float(options["delta"]) if "delta" in options else None
        share = _share(scenario)
        out.append(Ep(stem, f.group, r["planner"], r["predictor"], int(r["seed"]), share,
                      scenario.endswith(".toml"), delta, episode_values(r)))  # fmt: skip
    return out, older, repeats


@dataclass(frozen=True)
class Arm:
    """Which episodes one side of a comparison takes: a planner with a predictor, the MPC's delta
    (None: its default), the inattentive share (None: the suite file's own, the default), a
    density level of :func:`density_pairs` (None: any); ``label`` names it in the table."""

    label: str
    planner: str
    predictor: str = DEFAULT_PREDICTOR
    delta: float | None = None
    share: float | None = None
    level: str | None = None

    def takes(self, e: Ep) -> bool:
        if (e.planner, e.delta) != (self.planner, self.delta):
            return False
        if e.planner in ("mpc", "mpc-mean") and e.predictor != self.predictor:
            return False  # the other planners never ask for a forecast
        if self.share is None:
            return not e.variant
        return e.variant and e.share is not None and math.isclose(e.share, self.share)


@dataclass(frozen=True)
class Comparison:
    """b against a (diff = b - a) on ``metric`` over ``groups``; ``expect`` the sign b - a should
    have (+1: b higher); ``kind`` "strict" (b worse, or better, with significance) or "no-worse"
    (b at least as safe as a: "held" needs significance, a miss without it is "no worse (n.s.)")."""

    ordering: int
    subject: str
    a: Arm
    b: Arm
    metric: str
    groups: tuple[str, ...]
    group_label: str
    expect: int
    kind: str = "strict"


SAFETY_REACTIVE = ("collision", "collision_robot_caused", "min_distance_m")
SAFETY_REPLAY = ("collision", "contacts_avoidable", "min_distance_m")
ORDERING1 = ("collision", "collision_robot_caused", "ttc_below_2s_frac", "proxemics_intimate_frac")
GROWING = ("collision", "ttc_below_2s_frac", "proxemics_intimate_frac")
HIGHER_IS_SAFER = frozenset({"min_distance_m"})
LABEL = {"go-to-goal": "go-to-goal", "orca": "ORCA", "social-force": "social force", "mpc": "MPC"}


def comparisons() -> list[Comparison]:
    """Every row of the table, in its order."""
    out: list[Comparison] = []
    gtg = Arm("go-to-goal", "go-to-goal")
    for p in ("orca", "social-force", "mpc"):
        a = Arm(LABEL[p] + (" (Social-PEC)" if p == "mpc" else ""), p)
        for m in ORDERING1:
            out.append(
                Comparison(1, f"go-to-goal worse than {LABEL[p]}", a, gtg, m, REACTIVE, "reactive", +1)
            )
    mpc = {pred: Arm(f"MPC ({label})", "mpc", pred) for pred, label in
           (("cv", "CV"), ("social-pec", "Social-PEC"), ("oracle", "oracle"))}  # fmt: skip
    for groups, label, metrics in (
        ((*REACTIVE,), "reactive", SAFETY_REACTIVE),
        ((REPLAY,), REPLAY, SAFETY_REPLAY),
    ):
        for worse, better in (("social-pec", "oracle"), ("cv", "social-pec")):
            for m in metrics:
                expect = +1 if m in HIGHER_IS_SAFER else -1
                subject = (
                    f"MPC: {mpc[better].label[5:-1]} forecasts at least as safe as {mpc[worse].label[5:-1]}"
                )
                out.append(
                    Comparison(2, subject, mpc[worse], mpc[better], m, groups, label, expect, "no-worse")
                )
    small, large = (Arm(f"MPC delta {d:g}", "mpc", delta=d) for d in DELTAS)
    for m in ("min_distance_m", "path_length_ratio"):
        what = "clears people by more" if m == "min_distance_m" else "takes longer paths"
        subject = f"MPC: delta {DELTAS[0]:g} {what} than {DELTAS[1]:g}"
        out.append(Comparison(3, subject, large, small, m, REACTIVE, "reactive", +1))
    for p in MOVING:
        lo, hi = Arm(f"{LABEL[p]}, low", p, level="low"), Arm(f"{LABEL[p]}, high", p, level="high")
        for m in GROWING:
            out.append(
                Comparison(
                    4, f"{LABEL[p]}: harder with density", lo, hi, m, REACTIVE, "reactive, low vs high", +1
                )
            )
    for p in MOVING:
        lo = Arm(f"{LABEL[p]}, inattentive {SHARES[0]:g}", p, share=SHARES[0])
        hi = Arm(f"{LABEL[p]}, inattentive {SHARES[1]:g}", p, share=SHARES[1])
        for m in GROWING:
            out.append(
                Comparison(4, f"{LABEL[p]}: harder with inattention", lo, hi, m, REACTIVE, "reactive", +1)
            )
    return out


Key = tuple[str, int]


def arm_values(
    eps: Sequence[Ep], arm: Arm, metric: str, groups: Sequence[str], pairs: Mapping[str, tuple[str, str]]
) -> dict[Key, float]:
    """(episode id, seed) -> the metric for the episodes ``arm`` takes in ``groups``. The id is the
    suite file's name, or for a density arm the pair id (:func:`density_pairs`), so that the low
    and high files of one block pair up."""
    out: dict[Key, float] = {}
    for e in eps:
        if e.group not in groups or not arm.takes(e):
            continue
        ident = e.stem
        if arm.level is not None:
            pair = pairs.get(e.stem)
            if pair is None or pair[1] != arm.level:
                continue
            ident = pair[0]
        out[(ident, e.seed)] = e.values.get(metric, _NAN)
    return out


def verdict(diff: float, p_holm: float, expect: int, kind: str = "strict", alpha: float = ALPHA) -> str:
    """A row's verdict (module docstring)."""
    if not math.isfinite(p_holm):
        return "untested"
    if p_holm < alpha and diff * expect > 0:
        return "held"
    if p_holm < alpha and diff * expect < 0:
        return "not held (reversed)"
    if kind == "no-worse":
        return "not shown (n.s., b worse)" if diff * expect < 0 else "no worse (n.s.)"
    return "not held (n.s.)"


def measure(
    eps: Sequence[Ep], comps: Sequence[Comparison], pairs: Mapping[str, tuple[str, str]]
) -> list[dict[str, Any]]:
    """Each comparison paired on its common episodes, Holm over all, with its verdict; each row
    keeps its pairs (``episodes``: id, seed, a, b) for a look at where they differ."""
    from simcrowd.core.stats import holm, paired

    out: list[dict[str, Any]] = []
    for i, c in enumerate(comps):
        va = arm_values(eps, c.a, c.metric, c.groups, pairs)
        vb = arm_values(eps, c.b, c.metric, c.groups, pairs)
        res = paired(va, vb, seed=i)
        common = sorted(k for k in va if k in vb and math.isfinite(va[k]) and math.isfinite(vb[k]))
        out.append(
            {
                "ordering": c.ordering,
                "subject": c.subject,
                "a": c.a.label,
                "b": c.b.label,
                "metric": c.metric,
                "group": c.group_label,
                "expect": c.expect,
                "kind": c.kind,
                "n": res.n,
                "mean_a": res.mean_a,
                "mean_b": res.mean_b,
                "diff": res.diff,
                "lo": res.lo,
                "hi": res.hi,
                "p": res.p,
                "episodes": [(k[0], k[1], va[k], vb[k]) for k in common],
            }
        )
    for row, p in zip(out, holm([r["p"] for r in out]), strict=True):
        row["p_holm"] = p
        row["verdict"] = verdict(row["diff"], p, row["expect"], row["kind"])
    return out


def min_discordant(n: int, threshold: float) -> int | None:
    """The fewest episodes, of ``n`` pairs of a 0/1 metric, that must differ (all the same way, the
    rest tied) for the Wilcoxon test of :func:`simcrowd.core.stats.paired` to give p below ``threshold``;
    None where even all ``n`` cannot."""
    from simcrowd.core.stats import paired

    for k in range(1, n + 1):
        res = paired(dict.fromkeys(range(n), 0.0), {i: float(i < k) for i in range(n)}, resamples=1)
        if res.p < threshold:
            return k
    return None


def power_text(rows: Sequence[Mapping[str, Any]], alpha: float = ALPHA) -> str:
    """What a 0/1 contact row of this table needs to hold: the discordant episodes for the first
    Holm step (alpha / m) and for the last (alpha)."""
    m = sum(math.isfinite(r["p"]) for r in rows)
    ns = sorted({r["n"] for r in rows if r["metric"] in RATES and r["n"] >= 2})
    if not m or not ns:
        return ""
    parts = []
    for n in ns:
        first, last = min_discordant(n, alpha / m), min_discordant(n, alpha)
        parts.append(f"of n = {n} pairs, {first if first else 'more than all'} (at alpha / m) "
                     f"or {last if last else 'more than all'} (at alpha)")  # fmt: skip
    return (
        f"Power: a 0/1 contact metric (a paired Wilcoxon over {m} Holm-corrected tests) holds only where "
        "enough episodes differ, all the same way, the rest tied: " + "; ".join(parts) + ".\n"
    )


# ---------------------------------------------------------------- tables


def _num(v: float, digits: int = 3) -> str:
    return "–" if not math.isfinite(v) else f"{v:.{digits}f}"


def _signed(v: float) -> str:
    return "–" if not math.isfinite(v) else f"{v:+.3f}"


def _p(p: float) -> str:
    if not math.isfinite(p):
        return "–"
    return f"{p:.3f}" if p >= 0.001 else f"{p:.0e}"


def _expect_text(row: Mapping[str, Any]) -> str:
    op = (
        (">" if row["expect"] > 0 else "<")
        if row["kind"] == "strict"
        else ("≥" if row["expect"] > 0 else "≤")
    )
    return f"b {op} a"


def table(rows: Sequence[Mapping[str, Any]]) -> str:
    """The comparisons as one markdown table, in their order."""
    head = ["#", "ordering", "a", "b", "metric", "expected", "group", "n", "mean a", "mean b",
            "b − a [95 % CI]", "p", "p (Holm)", "verdict"]  # fmt: skip
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        ci = f"{_signed(r['diff'])} [{_signed(r['lo'])}, {_signed(r['hi'])}]"
        verdict = f"**{r['verdict']}**" if r["verdict"] == "held" else r["verdict"]
        cells = [str(r["ordering"]), r["subject"], r["a"], r["b"], f"`{r['metric']}`", _expect_text(r),
                 r["group"], str(r["n"]), _num(r["mean_a"]), _num(r["mean_b"]), ci, _p(r["p"]),
                 _p(r["p_holm"]), verdict]  # fmt: skip
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def summaries(rows: Sequence[Mapping[str, Any]]) -> list[str]:
    """One line per ordering and subject: which metrics held, which reversed, which could not tell.
    "Worse on safety or social cost" (ordering 1) holds where any metric held; "at least as safe"
    (ordering 2) where none reversed (held outright where one held); the others per metric."""
    by: dict[tuple[int, str, str], list[Mapping[str, Any]]] = {}
    for r in rows:
        by.setdefault((r["ordering"], r["subject"], r["group"]), []).append(r)
    out = []
    for (ordering, subject, group), rs in by.items():
        held = [r["metric"] for r in rs if r["verdict"] == "held"]
        rev = [r["metric"] for r in rs if r["verdict"] == "not held (reversed)"]
        ns = [r["metric"] for r in rs if r["verdict"] in ("not held (n.s.)", "no worse (n.s.)")]
        untested = [r["metric"] for r in rs if r["verdict"] == "untested"]
        worse = [r["metric"] for r in rs if r["verdict"] == "not shown (n.s., b worse)"]
        if untested and len(untested) == len(rs):
            word = "UNTESTED"
        elif ordering == 2:
            word = (
                "NOT HELD"
                if rev
                else "HELD"
                if held and not worse
                else "NOT SHOWN"
                if worse
                else ("NO WORSE, NOT SHOWN BETTER")
            )
        elif ordering == 1:
            word = "HELD" if held else "NOT HELD"
        else:
            word = "HELD" if held and not rev and not ns else "PARTLY HELD" if held else "NOT HELD"
        parts = [f"held on {', '.join(held)}" if held else "", f"reversed on {', '.join(rev)}" if rev else "",
                 f"worse but not significantly on {', '.join(worse)}" if worse else "",
                 f"not significant on {', '.join(ns)}" if ns else "",
                 f"untested on {', '.join(untested)}" if untested else ""]  # fmt: skip
        out.append(f"{ordering}. {subject} ({group}): {word}: " + "; ".join(p for p in parts if p))
    return out


def rate_target(
    eps: Sequence[Ep], metrics: Sequence[str] = ("collision", "collision_robot_caused"), factor: float = 3.0
) -> list[str]:
    """The target: go-to-goal's reactive-crowd contact rate at least ``factor`` x the MPC's
    (Social-PEC, default settings) with non-overlapping Wilson intervals, on their common episodes."""
    from simcrowd.core.stats import wilson_interval

    out = []
    for m in metrics:
        a = arm_values(eps, Arm("", "go-to-goal"), m, REACTIVE, {})
        b = arm_values(eps, Arm("", "mpc"), m, REACTIVE, {})
        keys = [k for k in a if k in b and math.isfinite(a[k]) and math.isfinite(b[k])]
        n = len(keys)
        if n == 0:
            out.append(f"`{m}`: untested (no common episodes)")
            continue
        ka, kb = sum(a[k] for k in keys), sum(b[k] for k in keys)
        (alo, ahi), (blo, bhi) = wilson_interval(ka, n), wilson_interval(kb, n)
        ratio = ka / kb if kb else math.inf if ka else _NAN
        met = ka >= factor * kb and ka > 0 and alo > bhi
        out.append(
            f"`{m}`: go-to-goal {ka:g}/{n} = {ka / n:.3f} [{alo:.3f}, {ahi:.3f}], MPC {kb:g}/{n} = "
            f"{kb / n:.3f} [{blo:.3f}, {bhi:.3f}]: ratio {ratio:.2f}, intervals "
            f"{'apart' if alo > bhi else 'overlap'}: {'MET' if met else 'NOT MET'}"
        )
    return out


DESCRIBE_METRICS = ("collision", "collision_robot_caused", "contacts_avoidable", "ttc_below_2s_frac",
                    "proxemics_intimate_frac", "min_distance_m", "path_length_ratio", "success")  # fmt: skip
RATES = frozenset({"collision", "collision_robot_caused", "success"})


def describe_arms(eps: Sequence[Ep]) -> str:
    """Per group and arm (default settings), each metric's mean over the arm's distinct episodes
    (not paired: a reading aid; rates with their Wilson interval)."""
    from simcrowd.core.stats import wilson_interval

    arms = [Arm(LABEL[p], p) for p in MOVING[:3]]
    arms += [
        Arm(f"MPC ({lab})", "mpc", pred)
        for pred, lab in (("cv", "CV"), ("social-pec", "Social-PEC"), ("oracle", "oracle"))
    ]
    arms += [Arm(f"MPC delta {d:g}", "mpc", delta=d) for d in DELTAS]
    head = ["group", "arm", "n", *[f"`{m}`" for m in DESCRIBE_METRICS]]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for g in (*REACTIVE, REPLAY):
        for arm in arms:
            vals = {m: arm_values(eps, arm, m, (g,), {}) for m in DESCRIBE_METRICS}
            n = len(vals["collision"])
            if not n:
                continue
            cells = [g, arm.label, str(n)]
            for m in DESCRIBE_METRICS:
                xs = [v for v in vals[m].values() if math.isfinite(v)]
                if not xs:
                    cells.append("–")
                elif m in RATES:
                    lo, hi = wilson_interval(sum(xs), len(xs))
                    cells.append(f"{sum(xs) / len(xs):.2f} [{lo:.2f}, {hi:.2f}]")
                else:
                    cells.append(f"{sum(xs) / len(xs):.3f}")
            lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def share_table(eps: Sequence[Ep]) -> str:
    """Per moving planner and inattentive share (0, the default, 0.6), the means of
    :data:`GROWING` over the reactive episodes every share ran (paired by construction)."""
    head = ["planner", "share", "n", *[f"`{m}`" for m in GROWING]]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for p in MOVING:
        arms = {
            s: Arm("", p, share=None if s == DEFAULT_SHARE else s)
            for s in (SHARES[0], DEFAULT_SHARE, SHARES[1])
        }
        vals = {s: {m: arm_values(eps, a, m, REACTIVE, {}) for m in GROWING} for s, a in arms.items()}
        common = set.intersection(*(set(v["collision"]) for v in vals.values()))
        for s in arms:
            cells = [LABEL[p], f"{s:g}", str(len(common))]
            for m in GROWING:
                xs = [vals[s][m][k] for k in common if math.isfinite(vals[s][m].get(k, _NAN))]
                cells.append(_num(sum(xs) / len(xs)) if xs else "–")
            lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def discordant(rows: Sequence[Mapping[str, Any]], limit: int = 12) -> str:
    """For each contact row not held: the episodes where a and b differ (a reading aid for the
    cause of a miss)."""
    out = []
    for r in rows:
        if r["verdict"] == "held" or r["metric"] not in (
            "collision",
            "collision_robot_caused",
            "contacts_avoidable",
        ):
            continue
        diff = [(i, s, a, b) for i, s, a, b in r["episodes"] if a != b]
        if not diff:
            continue
        where = ", ".join(f"{i} s{s} ({a:g}→{b:g})" for i, s, a, b in diff[:limit])
        more = f", and {len(diff) - limit} more" if len(diff) > limit else ""
        out.append(
            f"- {r['ordering']}. {r['subject']}, `{r['metric']}` ({r['group']}, a = {r['a']}, b = {r['b']}): "
            f"{len(diff)} of {r['n']} episodes differ: {where}{more}"
        )
    return "\n".join(out) + "\n" if out else "None differ.\n"


def _mean(xs: Iterable[float]) -> float:
    ys = [x for x in xs if math.isfinite(x)]
    return sum(ys) / len(ys) if ys else _NAN


CAUSES = ("contacts_robot_caused", "contacts_both", "contacts_pedestrian_caused", "contacts_appeared_near")


def contact_causes(eps: Sequence[Ep]) -> str:
    """Per arm that touched anyone: its contacts summed by cause at onset (``measure_outcome``: the
    robot alone approached, both did, the pedestrian alone, a pedestrian who appeared beside the
    robot), and how many of them the avoidability search found avoidable (blind replay only)."""
    by: dict[tuple[str, str, str], list[Ep]] = {}
    for e in eps:
        pred = f" ({e.predictor})" if e.planner == "mpc" else ""
        arm = f"{LABEL.get(e.planner, e.planner)}{pred}" + (
            f", delta {e.delta:g}" if e.delta is not None else ""
        )
        share = "–" if e.share is None else f"{e.share:g}"
        by.setdefault((e.group, arm, share), []).append(e)
    head = ["group", "arm", "inattentive share", "episodes", "with a contact", "robot alone", "both",
            "pedestrian alone", "appeared beside", "avoidable"]  # fmt: skip
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for (g, arm, share), es in sorted(by.items()):
        hit = sum(e.values.get("collision", 0.0) == 1.0 for e in es)
        if not hit:
            continue
        sums = [sum(e.values.get(k, 0.0) for e in es if math.isfinite(e.values.get(k, _NAN))) for k in CAUSES]
        avoid = [e.values.get("contacts_avoidable", _NAN) for e in es]
        avoid_text = (
            f"{sum(a for a in avoid if math.isfinite(a)):g}" if any(map(math.isfinite, avoid)) else "–"
        )
        lines.append("| " + " | ".join([g, arm, share, str(len(es)), str(hit), *(f"{x:g}" for x in sums),
                                        avoid_text]) + " |")  # fmt: skip
    return "\n".join(lines) + "\n"


FORECAST_METRICS = ("forecast_ade_m", "forecast_nll", "forecast_cov_1sigma", "forecast_cov_2sigma",
                    "min_distance_m", "path_length_ratio", "time_to_goal_s")  # fmt: skip


def forecast_table(eps: Sequence[Ep]) -> str:
    """The MPC's forecasts in the loop per predictor (reactive crowds and blind replay, default
    options): accuracy, the stated spread (NLL, coverage) beside the clearance the MPC kept."""
    head = ["group", "MPC forecasts", "n", *[f"`{m}`" for m in FORECAST_METRICS]]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for label, groups in (("reactive", REACTIVE), (REPLAY, (REPLAY,))):
        for pred in ("cv", "social-pec", "oracle"):
            arm = Arm("", "mpc", pred)
            es = [e for e in eps if e.group in groups and arm.takes(e)]
            if es:
                cells = [_num(_mean(e.values.get(m, _NAN) for e in es)) for m in FORECAST_METRICS]
                lines.append("| " + " | ".join([label, pred, str(len(es)), *cells]) + " |")
    return "\n".join(lines) + "\n"


DENSITY_METRICS = ("peds_near_count", "min_distance_m", "ttc_below_2s_frac", "proxemics_intimate_frac",
                   "path_length_ratio", "time_to_goal_s", "success")  # fmt: skip


def density_table(eps: Sequence[Ep], pairs: Mapping[str, tuple[str, str]]) -> str:
    """Per moving planner (default settings), the low and the high file of each density pair: the
    means of what changes with the crowd, safety and social cost beside efficiency."""
    head = ["planner", "density", "pairs", *[f"`{m}`" for m in DENSITY_METRICS]]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for p in MOVING:
        lo, hi = (
            {m: arm_values(eps, Arm("", p, level=lvl), m, REACTIVE, pairs) for m in DENSITY_METRICS}
            for lvl in ("low", "high")
        )
        common = set(lo["success"]) & set(hi["success"])
        for lvl, vals in (("low", lo), ("high", hi)):
            cells = [_num(_mean(vals[m].get(k, _NAN) for k in common), 2) for m in DENSITY_METRICS]
            lines.append("| " + " | ".join([LABEL[p], lvl, str(len(common)), *cells]) + " |")
    return "\n".join(lines) + "\n"


def runtimes(out: Path, eps: Sequence[Ep], rows: Sequence[Mapping[str, Any]]) -> str:
    """The batches' wall time (``out/runtimes.jsonl``) and the episodes' mean wall time per arm."""
    lines = []
    log = out / "runtimes.jsonl"
    if log.is_file():
        from simcrowd.tooling.batch.study import code_version

        logged = [json.loads(x) for x in log.read_text().splitlines() if x.strip()]
        # Runs of other code ran episodes this page does not show (their keys hold another digest).
        runs = [r for r in logged if r.get("code") == code_version()]
        total = sum(r["wall_s"] for r in runs)
        ran = sum(r["done"] for r in runs)
        workers = f", {runs[-1]['workers']} workers" if runs else ""
        lines.append(
            f"Batch wall time, the logged runs of this code: {total / 60:.1f} min for {ran} episodes run "
            f"({len(runs)} study runs{workers}; {len(logged) - len(runs)} logged runs of other code left "
            "out; a run stopped before it finished logs nothing).\n"
        )
    per: dict[str, list[float]] = {}
    for r in rows:
        opts = "".join(f" {k} {v:g}" for k, v in sorted(r["options"].items()))
        pred = f" ({r['predictor']})" if r["planner"] == "mpc" else ""
        per.setdefault(f"{r['planner']}{pred}{opts}", []).append(float(r["wall_s"]))
    lines.append("| arm | episodes | mean wall s | total wall min |\n|---|---|---|---|")
    for k in sorted(per):
        xs = per[k]
        lines.append(f"| {k} | {len(xs)} | {sum(xs) / len(xs):.1f} | {sum(xs) / 60:.1f} |")
    return "\n".join(lines) + "\n"


# ---------------------------------------------------------------- main


def page_body(args: argparse.Namespace, chosen: Mapping[str, Sequence[SuiteFile]], eps: Sequence[Ep],
              rows: Sequence[Mapping[str, Any]], stored: Sequence[Mapping[str, Any]], older: int,
              repeats: int) -> str:  # fmt: skip
    n_files = {g: len(fs) for g, fs in chosen.items()}
    picked = "; ".join(f"{g}: " + ", ".join(f.name.split("-", 2)[2] for f in fs) for g, fs in chosen.items())
    tests = sum(math.isfinite(r["p"]) for r in rows)
    text = [
        "Issue 28, item 6: orderings any credible evaluator must reproduce, each a paired comparison on "
        "common distinct episodes (`simcrowd.core.stats.paired`: mean of b − a with a seeded 95 % bootstrap "
        f"interval, two-sided Wilcoxon signed-rank), Holm-corrected over the {tests} tests of the table. "
        "The module docstring of `bench/sanity_orderings.py` defines the orderings, the scenario choice "
        "and the verdicts.\n",
        f"Scenarios: {args.episodes_per_group} suite files per group ("
        + ", ".join(f"{g} {n}" for g, n in n_files.items())
        + f"), seeds {list(range(args.seeds))}; reactive = hand-over + Social-PEC windows + synthetic, "
        f"pooled. Files: {picked}. The store holds {len(stored)} finished episodes"
        f" ({older} older code versions and {repeats} seed repeats of one episode left out), run by "
        f"code version {', '.join(sorted({str(r.get('code_version')) for r in stored}))} "
        "(`simcrowd.tooling.batch.code_version`: the package's version and a digest of its code on disk).\n",
        "Default settings: robot awareness 0.5 and inattentive share 0.3 (the suite files' own), "
        "the MPC's own options (delta 0.05) with Social-PEC forecasts (`simcrowd run`'s default); "
        "go-to-goal, ORCA and social force ask for no forecast. Density: the low and the high file of one "
        "block (recorded scene and robot path, or synthetic layout family) paired. "
        "`path_length_ratio` is over successes only (episodes both arms reached the goal).\n",
        "## The orderings\n",
        table(rows),
        power_text(rows),
        "## Verdicts\n",
        "\n".join(f"- {s}" for s in summaries(rows)) + "\n",
        "## Target: go-to-goal's contact rate at least 3x the MPC's\n",
        "Reactive crowds, default settings, common distinct episodes, Wilson 95 % intervals:\n",
        "\n".join(f"- {s}" for s in rate_target(eps)) + "\n",
        "## Where the contact rows that did not hold differ\n",
        "Episode (file or density pair), seed, a → b:\n",
        discordant(rows),
        "## Contacts by cause\n",
        "Every arm with a contact, its contacts by who approached at the onset (`collision_robot_caused` "
        "counts only the robot-alone ones):\n",
        contact_causes(eps),
        "## The MPC's forecasts in the loop\n",
        forecast_table(eps),
        "## Density pairs, means\n",
        density_table(eps, density_pairs(f for fs in chosen.values() for f in fs)),
        "## The arms, unpaired (a reading aid)\n",
        describe_arms(eps),
        "## Inattentive share, paired means\n",
        share_table(eps),
        "## Runtimes\n",
        runtimes(Path(args.out), eps, stored),
    ]
    return "\n".join(text)


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--episodes-per-group", type=int, default=None,
                    help="suite files per group (default 10; --quick 2)")  # fmt: skip
    ap.add_argument("--seeds", type=int, default=None, help="seeds 0..N-1 (default 1)")
    ap.add_argument("--quick", action="store_true", help="a smoke run: 2 files per group, 1 seed")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--episode-timeout", type=float, default=900.0, help="wall s per episode (default 900)")
    ap.add_argument("--out", default=None, help="store and studies (default runs/sanity-orderings[-quick])")
    ap.add_argument("--no-run", action="store_true", help="analyse what the store holds; run nothing")
    page_help = f"the docs page to write (default {PAGE.relative_to(REPO)}; none with --quick)"
    ap.add_argument("--page", default=None, help=page_help)
    ap.add_argument("--json", default=None, help="also write the rows (with their episodes) here")
    args = ap.parse_args(argv)
    if args.episodes_per_group is None:
        args.episodes_per_group = 2 if args.quick else 10
    if args.seeds is None:
        args.seeds = 1
    if args.out is None:
        args.out = str(REPO / "runs" / ("sanity-orderings-quick" if args.quick else "sanity-orderings"))
    if args.page is None and not args.quick:
        args.page = str(PAGE)
    if args.episodes_per_group < 1 or args.seeds < 1 or args.workers < 1:
        ap.error("--episodes-per-group, --seeds and --workers must be at least 1")

    from simcrowd.simulation.scenario import INATTENTIVE_SHARE
    from simcrowd.tooling.report import load_results

    if not math.isclose(INATTENTIVE_SHARE, DEFAULT_SHARE):
        ap.error(
            f"the crowd's default inattentive share is {INATTENTIVE_SHARE}; "
            f"this script assumes {DEFAULT_SHARE}"
        )
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    chosen = choose(args.episodes_per_group)
    seeds = list(range(args.seeds))
    studies = write_studies(out, chosen, seeds)
    t0 = time.perf_counter()
    if not args.no_run:
        run_studies(out, studies, args.workers, args.episode_timeout)
        print(f"all studies: {(time.perf_counter() - t0) / 60:.1f} min", flush=True)

    names = {f.name for fs in chosen.values() for f in fs}
    stored = [
        r for r in load_results(out) if Path(str(r["scenario"])).stem in names and int(r["seed"]) in seeds
    ]
    eps, older, repeats = episodes(stored)
    pairs = density_pairs(f for fs in chosen.values() for f in fs)
    rows = measure(eps, comparisons(), pairs)
    print(table(rows))
    print("\n".join(summaries(rows)))
    print("\nTarget, go-to-goal's reactive contact rate >= 3x the MPC's, Wilson intervals apart:")
    print("\n".join(rate_target(eps)))
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1, default=str))
    if args.page:
        sys.path.insert(0, str(Path(__file__).resolve().parent))
        from docs_page import write

        body = page_body(args, chosen, eps, rows, stored, older, repeats)
        page = Path(args.page)
        if page.is_file() and HAND_MARKER in (old := page.read_text()):
            body += "\n" + old[old.index(HAND_MARKER) :]
        print(f"wrote {write(page, 'Sanity orderings', body, rows)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
