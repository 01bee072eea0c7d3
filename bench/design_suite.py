"""Design the benchmark suite (scenarios/suite/*.toml, scenarios/studies/suite-quick.toml).

Four groups of distinct episodes, at least 50 each:

- ``suite-replay`` (blind replay), ``suite-hand-over`` and ``suite-window`` (Social-PEC windows):
  recorded moments of the five test scenes. A recorded scene with deterministic forecasts plays
  out the same under every seed, so each (moment, robot path) file is one distinct episode, and
  the three groups share the same (moment, path) pairs (one moment under three crowds: paired).
  The paths are those of ``bench/design_replay_scenarios.py`` (along and across the scene's main
  flow, its module docstring says how), and so are the usable starts
  (:func:`design_replay_scenarios.start_candidates`: the recording lasts, the 8-tick history is
  there, nobody within 1 m of the robot's start for 3 s), with and against the flow in turn.
  Then, per scene and path:

  1. starts within one traversal of a shipped scenario's start on the same path (scenarios/replay:
     ``along``, ``handover`` and ``socialpec-along`` on the along path, ``across`` on the across
     path) are left out: the suite holds other moments;
  2. **the dropping rule**: a start is kept only if at least one recorded pedestrian comes within
     2 m of the robot's straight path (start to goal) during one traversal (the path at 1.2 m/s
     plus 3 s, from the start time), measured on the recording;
  3. density, as the shipped scenarios define it: the mean number of recorded pedestrians within
     2 m of the path over that traversal, ranked among all the path's usable starts: ``low``
     below its 33rd percentile, ``high`` above its 67th, ``medium`` between;
  4. up to ``PER_PATH`` starts spread over the recording: the usable span cut into equal bins, one
     start per bin (fewer dropped frames first, then the density the bin's turn asks for, low /
     medium / high in rotation, then the direction, with and against the flow in turn, then the
     bin's centre), each at least one traversal after the one before.

- ``suite-synthetic``: ``LAYOUTS`` (circle, off-centre circle, corridors, a corridor crossed,
  crossing groups), each at five crowd sizes; none is a shipped layout. A synthetic crowd's spawn
  is random per seed, so each (layout, seed) is a distinct episode; the suite's studies run seed 0
  (the recorded groups' episodes would only repeat under more seeds), so each file is one.
  Density: the same measure on the robot-free crowd of seed 0, ranked among the 50 layouts.

Every file is read back (``read_scenario``), checked by ``design_replay_scenarios.validate``
(``prepare``, the start clear at t = 0, the recording lasts, the crowd stepped through) and by the
feasibility search (``simcrowd scenarios check``: a contact-free way to the goal within the robot's
limits, the reactive crowds estimated with the robot standing at its start); a file that fails
either is removed and listed. The folder is the script's own: other .toml files in it are removed.

    .venv/bin/python bench/design_suite.py --data ../shared/data/eth_ucy [--jobs 2] [--dry-run]
"""

from __future__ import annotations

import simcrowd  # noqa: F401  # first: numpy and torch load with its AVX2 kernels (simcrowd/core/kernels.py)

# isort: split
import argparse
import math
import os
import sys
from collections import Counter
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import design_replay_scenarios as drs
import numpy as np

from simcrowd.core.timebase import DT_S
from simcrowd.prediction.data import at_real_speed, load_scene

REPO = Path(__file__).resolve().parents[1]
SUITE_DIR = REPO / "scenarios" / "suite"
QUICK_STUDY = REPO / "scenarios" / "studies" / "suite-quick.toml"
PER_PATH = 7  # recorded starts per scene and path (fewer where the recording has no more)
DENSITY_QUANTILES = (1 / 3, 2 / 3)  # low below the first, high above the second
RECORDED_GROUPS = {  # group -> (file prefix, crowd source, description of the crowd)
    "suite-replay": ("replay", "replay", "replayed as recorded (blind to the robot)"),
    "suite-hand-over": (
        "handover",
        "hand-over",
        "replayed, each pedestrian handed over to the reactive crowd within 2 m of the robot,",
    ),
    "suite-window": (
        "window",
        "social-pec",
        "a reactive crowd started from the recording (each pedestrian replayed for its first 8 "
        "steps, or until it comes within 2 m of the robot)",
    ),
}
RULE = "kept as someone comes within 2 m of the straight path within one traversal"


# ---------------------------------------------------------------- recorded moments


def shipped_starts(short: str) -> dict[str, list[float]]:
    """The start times (s) of the shipped scenarios of scene ``short`` by path kind."""
    from simcrowd.simulation.scenario import read_scenario

    out: dict[str, list[float]] = {"along": [], "across": []}
    for p in sorted((REPO / "scenarios" / "replay").glob(f"{short}-*.toml")):
        sc = read_scenario(p)
        out["across" if "-across-" in p.stem else "along"].append(sc.crowd.start_s)
    return out


@dataclass
class Moment:
    short: str
    kind: str  # along | across
    path: drs.Path2
    choice: drs.Choice
    density: str

    @property
    def stem(self) -> str:
        return f"{self.short}-{self.kind}-{round(self.choice.start_s)}s"


def density_cuts(traffic: np.ndarray) -> tuple[float, float]:
    """The traffic below which a start is ``low`` and above which it is ``high``."""
    lo, hi = np.quantile(traffic, DENSITY_QUANTILES)
    return float(lo), float(hi)


def density_of(near: float, cuts: tuple[float, float]) -> str:
    return "low" if near < cuts[0] else "high" if near > cuts[1] else "medium"


def select_moments(
    g: drs.Geometry, path: drs.Path2, short: str, kind: str, shipped_s: list[float], rotation: int
) -> tuple[list[Moment], dict[str, int]]:
    """Up to ``PER_PATH`` starts on ``path`` (module docstring, steps 1-4) and the counts of what
    each step left out."""
    cands = drs.start_candidates(g, path, alternate=True)
    if not cands:
        return [], {}
    traverse = drs.traversal_ticks(float(np.linalg.norm(cands[0].goal - cands[0].start)))
    traffic = np.array([c.near_mean for c in cands])
    cuts = density_cuts(traffic)
    shipped_k = [round(s / DT_S) for s in shipped_s]
    other = [c for c in cands if all(abs(c.k0 - k) >= traverse for k in shipped_k)]
    kept = [c for c in other if c.near_distinct >= 1]
    counts = {"usable": len(cands), "shipped": len(cands) - len(other), "nobody near": len(other) - len(kept)}
    if not kept:
        return [], counts
    k_lo, k_hi = min(c.k0 for c in kept), max(c.k0 for c in kept)
    width = (k_hi - k_lo + 1) / PER_PATH
    order = ("low", "medium", "high")
    chosen: list[Moment] = []
    for i in range(PER_PATH):
        lo, hi = k_lo + i * width, k_lo + (i + 1) * width
        centre = 0.5 * (lo + hi)
        last = chosen[-1].choice.k0 if chosen else -(10**9)
        pool = [c for c in kept if lo <= c.k0 < hi and c.k0 - last >= traverse]
        if not pool:
            continue
        want = order[(i + rotation) % 3]
        want_reverse = i % 2 == 1
        best = min(
            pool,
            key=lambda c: (
                c.gaps > 0,
                density_of(c.near_mean, cuts) != want,
                c.reverse != want_reverse,
                abs(c.k0 - centre),
            ),
        )
        chosen.append(Moment(short, kind, path, best, density_of(best.near_mean, cuts)))
    return chosen, counts


def recorded_text(m: Moment, group: str) -> str:
    _, source, crowd = RECORDED_GROUPS[group]
    c = m.choice
    dist = float(np.linalg.norm(c.goal - c.start))
    limit = drs.time_limit_s(dist)
    if m.kind == "along":
        how = "along the main flow" + (" (against it)" if c.reverse else "")
    elif m.path.tilt_deg == 90:
        how = "across the main flow"
    else:
        how = f"across the main flow (at {m.path.tilt_deg:g} deg to it)"
    desc = (
        f"Suite, {drs.TITLES[m.short]}: {crowd} from {c.start_s:g} s; the robot goes {dist:.1f} m {how}; "
        f"{m.density} density for this path ({c.near_mean:.1f} people on average and {c.near_distinct} in "
        f"all within 2 m of the path over one traversal, measured on the recording; {RULE})"
    )
    tags = ["suite", group, m.short, m.kind, m.density]
    lines = drs.recorded_lines(desc, tags, limit, c, m.short, source)
    if source == "social-pec":
        lines += ['sampling = "mean"', "", "[pedestrians.spawn]", 'kind = "window"']
    return "\n".join(lines) + "\n"


# ---------------------------------------------------------------- synthetic layouts


@dataclass(frozen=True)
class Layout:
    """A synthetic layout at several crowd sizes. ``spawn``: the spawn table's keys besides
    ``kind`` and ``count``; ``bounds`` ((xmin, ymin), (xmax, ymax)) or None for the default (a
    corridor's reach 4 m past its ends: those already inside at the start have an 8-step history
    behind them, up to 3.4 m beyond the entrance)."""

    name: str
    kind: str
    counts: tuple[int, ...]
    start: tuple[float, float]
    goal: tuple[float, float]
    spawn: tuple[tuple[str, object], ...]
    what: str
    bounds: tuple[tuple[float, float], tuple[float, float]] | None = None


LAYOUTS = (
    Layout(
        "circle-r4", "circle", (4, 6, 8, 10, 12), (-5.5, 0.0), (5.5, 0.0), (("radius_m", 4.0),),
        "{n} pedestrians cross a 4 m circle to the opposite side while the robot crosses it",
    ),
    Layout(
        "circle-r7", "circle", (8, 12, 16, 22, 28), (-8.5, 0.0), (8.5, 0.0), (("radius_m", 7.0),),
        "{n} pedestrians cross a 7 m circle to the opposite side while the robot crosses it",
    ),
    Layout(
        "circle-offset", "circle", (6, 10, 14, 18, 24), (-8.0, 0.0), (8.0, 0.0),
        (("radius_m", 6.0), ("center", [0.0, 2.0])),
        "{n} pedestrians cross a 6 m circle centred 2 m beside the robot's path, which crosses it on a chord",
    ),
    Layout(
        "corridor-20x4", "corridor", (8, 12, 20, 24, 30), (-7.0, 0.0), (9.0, 0.0),
        (("length_m", 20.0), ("width_m", 4.0), ("enter_over_s", 20.0)),
        "{n} pedestrians in counter-flows along a 20 m x 4 m corridor, entering over 20 s; the robot "
        "walks 16 m along it from 3 m inside",
        ((-14.0, -3.0), (14.0, 3.0)),
    ),
    Layout(
        "corridor-24x6", "corridor", (10, 16, 24, 32, 40), (-9.0, 0.0), (10.0, 0.0),
        (("length_m", 24.0), ("width_m", 6.0), ("enter_over_s", 24.0)),
        "{n} pedestrians in counter-flows along a 24 m x 6 m corridor, entering over 24 s; the robot "
        "walks 19 m along it from 3 m inside",
        ((-16.0, -4.0), (16.0, 4.0)),
    ),
    Layout(
        "corridor-16x3", "corridor", (4, 6, 8, 10, 12), (-5.0, 0.0), (7.0, 0.0),
        (("length_m", 16.0), ("width_m", 3.0), ("enter_over_s", 16.0)),
        "{n} pedestrians in counter-flows along a narrow 16 m x 3 m corridor, entering over 16 s; the "
        "robot walks 12 m along it from 3 m inside",
        ((-12.0, -2.5), (12.0, 2.5)),
    ),
    Layout(
        "corridor-cross", "corridor", (8, 12, 18, 24, 30), (0.0, -4.5), (0.0, 4.5),
        (("length_m", 20.0), ("width_m", 6.0)),
        "{n} pedestrians in counter-flows along a 20 m x 6 m corridor, spread along it from the start; "
        "the robot crosses the corridor at right angles",
        ((-14.0, -5.5), (14.0, 5.5)),
    ),
    Layout(
        "groups-2-r4", "groups", (4, 6, 8, 10, 12), (-8.0, 0.0), (8.0, 0.0),
        (("n_groups", 2), ("radius_m", 4.0)),
        "two groups ({n} pedestrians) cross the robot's path at right angles, starting 4 m to its sides",
    ),
    Layout(
        "groups-3", "groups", (6, 9, 12, 15, 18), (-9.0, 0.0), (9.0, 0.0),
        (("n_groups", 3), ("radius_m", 6.0)),
        "three groups ({n} pedestrians) cross the robot's path at right angles, starting 6 m to its sides",
    ),
    Layout(
        "groups-4", "groups", (8, 12, 16, 20, 24), (-10.0, 0.0), (10.0, 0.0),
        (("n_groups", 4), ("radius_m", 5.0)),
        "four groups ({n} pedestrians) cross the robot's path at right angles, starting 5 m to its sides",
    ),
)  # fmt: skip


def _value(v: object) -> str:
    if isinstance(v, list):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    return f"{v:.1f}" if isinstance(v, float) else str(v)


def synthetic_text(lay: Layout, n: int, near: float, distinct: int, density: str) -> str:
    dist = math.dist(lay.start, lay.goal)
    limit = max(40.0, float(math.ceil(3.0 * dist)))
    desc = (
        f"Suite, synthetic ({lay.name}): {lay.what.format(n=n)}; {density} density among the suite's "
        f"synthetic layouts ({near:.1f} people on average and {distinct} in all within 2 m of the path "
        "over one traversal, in the robot-free crowd of seed 0)"
    )
    tags = ["suite", "suite-synthetic", lay.kind, lay.name, density]
    lines = [
        f'description = "{desc}"',
        "tags = [" + ", ".join(f'"{t}"' for t in tags) + "]",
        f"time_limit_s = {limit:.1f}",
        "seed = 0",
        "",
        "[robot]",
        f"start = {_value(list(lay.start))}",
        f"goal = {_value(list(lay.goal))}",
    ]
    if lay.bounds is not None:
        lines += [
            "",
            "[bounds]",
            f"min = {_value(list(lay.bounds[0]))}",
            f"max = {_value(list(lay.bounds[1]))}",
        ]
    lines += [
        "",
        "[pedestrians]",
        'source = "social-pec"',
        'sampling = "mean"',
        "",
        "[pedestrians.spawn]",
        f'kind = "{lay.kind}"',
        f"count = {n}",
        *(f"{k} = {_value(v)}" for k, v in lay.spawn),
    ]
    return "\n".join(lines) + "\n"


def robot_free_traffic(path: str) -> tuple[float, int]:
    """Mean and distinct pedestrians within 2 m of the robot's straight path over one traversal
    of the robot-free crowd (seed 0)."""
    import torch

    torch.set_num_threads(1)
    from simcrowd.simulation.prepare import prepare
    from simcrowd.simulation.scenario import read_scenario

    sc = read_scenario(path)
    _robot, crowd, _bounds, _ = prepare(sc, seed=0)
    a, b = np.asarray(sc.robot.start, float), np.asarray(sc.robot.goal, float)
    traverse = drs.traversal_ticks(float(np.linalg.norm(b - a)))
    for _ in range(traverse):
        crowd.step(None)
    pos = crowd.ticks()  # (traverse + 1, P, 2), NaN where absent
    d = drs.point_segment_distance(np.nan_to_num(pos, nan=1e9), a, b)
    near = (d <= drs.NEAR_PATH_M) & np.isfinite(pos[..., 0])
    return float(near.sum(1).mean()), int(near.any(0).sum())


# ---------------------------------------------------------------- checking


def check_file(args: tuple[str, str]) -> tuple[str, str]:
    """``validate`` + the feasibility search; '' when both pass, else why not."""
    path, data_dir = args
    import torch

    torch.set_num_threads(1)
    from simcrowd.simulation.feasibility import check_scenario
    from simcrowd.simulation.scenario import read_scenario

    try:
        sc = read_scenario(path)
        if sc.uses_data:
            drs.validate(Path(path), Path(data_dir))
        else:
            from simcrowd.simulation.prepare import prepare

            prepare(sc, seed=0)
        r = check_scenario(sc, data_dir=data_dir if sc.uses_data else None)
    except Exception as e:  # every file reported, then the bad ones removed
        return path, f"{type(e).__name__}: {e}"
    return path, "" if r.feasible else f"infeasible: {r.explain()}"


QUICK_RECORDED = (("eth", "along", "low"), ("zara1", "along", "medium"), ("hotel", "across", "high"))
QUICK_SYNTHETIC = (("groups-3", "low"), ("circle-r4", "medium"), ("corridor-24x6", "high"))
QUICK_PLANNERS = ("stand-still", "go-to-goal", "stop-and-wait", "orca", "social-force", "mpc")
# The structured scenes (scenarios/structured, tag "structured", written by hand) in the quick
# study: one per density, each a different layout.
QUICK_STRUCTURED = ("hallway-pass-low", "doorway-medium", "bottleneck-high")


def density_tag(path: Path) -> str:
    from simcrowd.simulation.scenario import read_scenario

    return next(t for t in read_scenario(path).tags if t in ("low", "medium", "high"))


def quick_names(written: dict[str, list[Path]]) -> list[str]:
    """Three episodes per group for CI, one per density: the same recorded moments in the three
    recorded groups (``QUICK_RECORDED``: scene, path, density wanted), three synthetic layouts."""
    names = []
    replay = written["suite-replay"]
    moments = []
    for scene, kind, density in QUICK_RECORDED:
        pool = [p for p in replay if p.stem.startswith(f"suite-replay-{scene}-{kind}-")]
        moments.append(next((p for p in pool if density_tag(p) == density), pool[0]).stem.split("-", 2)[2])
    for group, (prefix, _, _) in RECORDED_GROUPS.items():
        stems = {p.stem for p in written[group]}
        names += [f"suite-{prefix}-{m}" for m in moments if f"suite-{prefix}-{m}" in stems]
    for family, density in QUICK_SYNTHETIC:
        pool = [p for p in written["suite-synthetic"] if p.stem.startswith(f"suite-synthetic-{family}-")]
        names.append(next((p for p in pool if density_tag(p) == density), pool[0]).stem)
    return names + list(QUICK_STRUCTURED)


def write_quick(names: list[str]) -> None:
    listed = ",\n".join(f'    "{n}"' for n in names)
    planners = "\n".join(f'\n[[planners]]\nname = "{p}"' for p in QUICK_PLANNERS)
    first, rest = ", ".join(QUICK_PLANNERS[:2]), ", ".join(QUICK_PLANNERS[2:])
    n_planners, n_episodes = len(QUICK_PLANNERS), len(names) * len(QUICK_PLANNERS)
    QUICK_STUDY.write_text(
        f'''description = """The suite, quick (CI): three episodes of each group, one per density (blind
replay, hand-over and Social-PEC windows at the same ETH, Zara1 and Hotel moments; three synthetic
layouts; three structured scenes: a hallway, a doorway, a bottleneck), {n_planners} planners ({first},
{rest}), CV forecasts, seed 0 ({n_episodes} episodes). A subset
of suite.toml (tests/test_suite.py), written by bench/design_suite.py"""
scenarios = [
{listed},
]
predictors = ["cv"]
seeds = [0]
{planners}
'''
    )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--data", default=os.environ.get("SIMCROWD_DATA", str(REPO.parent / "shared/data/eth_ucy"))
    )
    ap.add_argument("--jobs", type=int, default=min(2, os.cpu_count() or 1))
    ap.add_argument("--dry-run", action="store_true", help="print the table, write nothing")
    args = ap.parse_args(argv)
    data_dir = Path(args.data).resolve()

    moments: list[Moment] = []
    print("Recorded moments per scene and path (usable starts; left out: near a shipped start, nobody near)")
    for i, (short, scene_name) in enumerate(drs.SCENES.items()):
        sc = at_real_speed(load_scene(data_dir / "all_data" / f"{scene_name}.txt"))
        g = drs.geometry(sc)
        shipped = shipped_starts(short)
        for j, (kind, path) in enumerate((("along", drs.along_path(g)), ("across", drs.across_path(g)))):
            chosen, counts = select_moments(g, path, short, kind, shipped[kind], rotation=i + j)
            dens = Counter(m.density for m in chosen)
            print(
                f"  {short:6s} {kind:6s} {path.length:5.1f} m  usable {counts.get('usable', 0):5d}  "
                f"near shipped {counts.get('shipped', 0):5d}  nobody near {counts.get('nobody near', 0):4d}  "
                f"chosen {len(chosen)} ({', '.join(f'{d} {dens[d]}' for d in ('low', 'medium', 'high'))})  "
                f"at {[m.choice.start_s for m in chosen]}"
            )
            moments += chosen

    files: dict[str, list[tuple[str, str]]] = {g: [] for g in (*RECORDED_GROUPS, "suite-synthetic")}
    for m in moments:
        for group, (prefix, _, _) in RECORDED_GROUPS.items():
            files[group].append((f"suite-{prefix}-{m.stem}", recorded_text(m, group)))
    if args.dry_run:
        return 0

    SUITE_DIR.mkdir(parents=True, exist_ok=True)
    # Synthetic: write with a placeholder density, measure the robot-free crowd, then rank.
    synth = [(lay, n) for lay in LAYOUTS for n in lay.counts]
    tmp = []
    for lay, n in synth:
        p = SUITE_DIR / f"suite-synthetic-{lay.name}-{n}.toml"
        p.write_text(synthetic_text(lay, n, 0.0, 0, "medium"))
        tmp.append(str(p))
    with ProcessPoolExecutor(args.jobs) as ex:
        traffic = list(ex.map(robot_free_traffic, tmp))
    near = np.array([t[0] for t in traffic])
    cuts = density_cuts(near)
    print(
        f"\nSynthetic layouts (robot-free crowd, seed 0; density cuts {cuts[0]:.2f} / {cuts[1]:.2f} people)"
    )
    for (lay, n), (mean, distinct) in zip(synth, traffic, strict=True):
        d = density_of(mean, cuts)
        files["suite-synthetic"].append(
            (f"suite-synthetic-{lay.name}-{n}", synthetic_text(lay, n, mean, distinct, d))
        )
        print(f"  {lay.name:14s} {n:3d} peds  near {mean:5.2f}  distinct {distinct:3d}  {d}")

    written: dict[str, list[Path]] = {g: [] for g in files}
    for group, items in files.items():
        for stem, text in items:
            p = SUITE_DIR / f"{stem}.toml"
            p.write_text(text)
            written[group].append(p)
    every = {p for ps in written.values() for p in ps}
    for stale in sorted(set(SUITE_DIR.glob("*.toml")) - every):
        stale.unlink()
        print(f"removed {stale.name} (not in this design)")

    print(f"\nchecking {len(every)} files (validate + feasibility search, {args.jobs} jobs)")
    jobs = [(str(p), str(data_dir)) for p in sorted(every)]
    with ProcessPoolExecutor(args.jobs) as ex:
        bad = {file: why for file, why in ex.map(check_file, jobs) if why}
    for file, why in sorted(bad.items()):
        print(f"  REMOVED {Path(file).name}: {why}")
        Path(file).unlink()
    for group in written:
        written[group] = [p for p in written[group] if str(p) not in bad]
    print()
    for group, ps in written.items():
        dens = Counter(density_tag(p) for p in ps)
        scenes = Counter(p.stem.split("-")[2] for p in ps)
        print(
            f"{group:16s} {len(ps):3d} files  density {dict(sorted(dens.items()))}  "
            f"by scene or layout family {dict(sorted(scenes.items()))}"
        )
    names = quick_names(written)
    write_quick(names)
    print(f"\nwrote {QUICK_STUDY.relative_to(REPO)}: {names}")
    few = [g for g, ps in written.items() if len(ps) < 50]
    if few:
        print(f"fewer than 50 distinct episodes in {few}")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
