"""Design the shipped replayed scenarios (scenarios/replay/*.toml) from the ETH/UCY recordings.

For each of the five test scenes (ETH, Hotel, Univ = students003, Zara1, Zara2):

1. Main flow: the principal axis of the pedestrians' velocity vectors (second moment, so sign-
   agnostic; steps slower than 0.3 m/s are ignored), its sign fixed so its larger component is
   positive. ``u`` is the flow direction, ``n`` the normal; ``a = p.u``, ``c = p.n``.
2. Where people walk: a 0.5 m occupancy grid counting the *distinct* pedestrians whose (densified)
   track enters each cell; a cell is walkable when at least ``max(3, 2 % of the scene's
   pedestrians)`` went through it. The 5th-95th percentiles of positions along and across the flow
   are printed as the scene's extent; start and goal are also kept within the 1st-99th.
3. Paths: straight lines sampled every 0.1 m; a line's walkable run is its longest stretch over
   walkable cells (gaps of up to 1 m bridged), trimmed 0.5 m at both ends.
   - along: lines parallel to the flow, offset within the 5th-95th percentiles across it, ends
     within the 5th-95th along it, 10-14 m long where the scene allows; among the lines within 90 %
     of the longest (at least 10 m), the one with the most distinct pedestrians passing within 1 m
     of it, i.e. the flow's corridor; a run over 14 m is cut to its busiest 14 m.
   - across: lines at right angles to the flow, kept 1 m inside the 5th-95th percentiles along it
     (not at the image edges, where people pop in); if none gives 6 m, lines tilted 80, 70, 60,
     50, 45 degrees from the flow: the most perpendicular angle that reaches 6 m, else the longest
     overall; at that angle the longest run (up to 14 m), near-ties (within 85 %) by traffic.
4. Start times, at real walking speed (``simcrowd.prediction.data.at_real_speed``: ETH's frames are 0.667 s
   apart): the starts whose recording lasts through ``start_s + time_limit_s + 5 s`` (and the
   crowd's 12 forecast ticks + 2), that have the full 8-tick history, and at which nobody comes
   within 1.0 m of the robot's start during the first 3 s. Their traffic (mean pedestrians within
   2 m of the segment while a 1.2 m/s robot would cross it) is ranked, and one start is taken
   nearest each of its 15th, 50th and 85th percentiles: densities ``low``, ``medium``, ``high``,
   fewer dropped frames first (across a gap some pedestrians vanish and others appear), at least
   one traversal apart, with and against the flow in turn.
5. Time limit ``max(30, ceil(3 * distance / 1.0 m/s))`` s.
6. Hand-over variants, one per scene and density: the along path, Social-PEC (its mean, "all"
   weights, the reactive crowd model) taking over each pedestrian that comes within 2 m of the
   robot.

Every file written is read back with ``read_scenario`` and checked with ``prepare`` (which also
checks the robot does not start inside a pedestrian), the start is checked clear by 1.0 m at t = 0
and the crowd is stepped through the time limit plus the forecast horizon. ``--check`` also runs
one go-to-goal episode per file twice: in the empty scene (every pedestrian hidden: a check of the
geometry and the time limit, which must reach the goal) and with the crowd (success / collision /
timeout counts per scene).

    .venv/bin/python bench/design_replay_scenarios.py --data ../shared/data/eth_ucy [--check]
"""

from __future__ import annotations

import simcrowd  # noqa: F401  # first: numpy and torch load with its AVX2 kernels (simcrowd/core/kernels.py)

# isort: split
import argparse
import math
import os
import sys
from collections import defaultdict
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from simcrowd.core.timebase import DT_S, OBS_LEN, PRED_LEN
from simcrowd.prediction.data import Scene, at_real_speed, load_scene

REPO = Path(__file__).resolve().parents[1]
SCENES = {  # short name (the fold) -> scene file
    "eth": "biwi_eth",
    "hotel": "biwi_hotel",
    "univ": "students003",
    "zara1": "crowds_zara01",
    "zara2": "crowds_zara02",
}
TITLES = {"eth": "ETH", "hotel": "Hotel", "univ": "Univ (students003)", "zara1": "Zara1", "zara2": "Zara2"}

CELL_M = 0.5
MIN_SPEED_M_S = 0.3
SAMPLE_M = 0.1
GAP_BRIDGE_M = 1.0
END_TRIM_M = 0.5
ALONG_MIN_M, MAX_LEN_M = 10.0, 14.0
ACROSS_MIN_M = 6.0
ACROSS_END_MARGIN_M = 1.0  # across paths stay this far inside the flow's 5th-95th percentiles
ACROSS_TILTS_DEG = (90.0, 80.0, 70.0, 60.0, 50.0, 45.0)
TRAFFIC_RADIUS_M = 1.0
NEAR_PATH_M = 2.0
CLEAR_START_M = 1.0
CLEAR_FOR_S = 3.0  # nobody within CLEAR_START_M of the robot's start for this long
ROBOT_SPEED_M_S = 1.2
PRE = OBS_LEN - 1
TIMES = 3
HANDOVER_DISTANCE_M = 2.0


def r1(x: float) -> float:
    v = round(float(x), 1)
    return 0.0 if v == 0 else v


# ---------------------------------------------------------------- geometry from the data


def flow_axis(sc: Scene) -> tuple[np.ndarray, float]:
    """Unit main-flow direction and the anisotropy (largest / smallest eigenvalue)."""
    step = np.median(np.diff(sc.frames))
    contiguous = np.diff(sc.frames) == step
    v = (sc.pos[1:] - sc.pos[:-1]) / DT_S
    ok = sc.present[1:] & sc.present[:-1] & contiguous[:, None]
    vel = v[ok]
    vel = vel[np.linalg.norm(vel, axis=1) > MIN_SPEED_M_S]
    w, e = np.linalg.eigh(vel.T @ vel / len(vel))
    u = e[:, -1]
    if u[np.argmax(np.abs(u))] < 0:
        u = -u
    return u, float(w[-1] / w[0])


def dense_tracks(sc: Scene) -> list[np.ndarray]:
    """Each pedestrian's track as points at most ~0.1 m apart."""
    out = []
    for j in range(len(sc.ped_ids)):
        p = sc.pos[sc.present[:, j], j]
        if len(p) > 1:
            seg = np.linalg.norm(np.diff(p, axis=0), axis=1)
            s = np.r_[0, np.cumsum(seg)]
            t = np.linspace(0, s[-1], max(2, math.ceil(s[-1] / SAMPLE_M) + 1))
            p = np.stack([np.interp(t, s, p[:, d]) for d in range(2)], 1) if s[-1] > 0 else p[:1]
        out.append(p)
    return out


@dataclass
class Geometry:
    scene: Scene
    u: np.ndarray
    n: np.ndarray
    anisotropy: float
    lo: np.ndarray  # grid origin
    walk: np.ndarray  # (nx, ny) bool
    threshold: int
    tracks: list[np.ndarray]
    pts: np.ndarray  # (N, 2) densified points of everyone
    owner: np.ndarray  # (N,) pedestrian index of each point
    box_lo: np.ndarray  # 1st percentile of every position
    box_hi: np.ndarray  # 99th
    pct: dict[str, tuple[float, float]]  # 5th-95th along / across the flow

    def walkable(self, p: np.ndarray) -> np.ndarray:
        ij = np.floor((p - self.lo) / CELL_M).astype(int)
        inside = (ij >= 0).all(1) & (ij[:, 0] < self.walk.shape[0]) & (ij[:, 1] < self.walk.shape[1])
        ok = np.zeros(len(p), bool)
        ok[inside] = self.walk[ij[inside, 0], ij[inside, 1]]
        return ok

    def traffic(self, a: np.ndarray, b: np.ndarray, radius: float = TRAFFIC_RADIUS_M) -> int:
        """Distinct pedestrians whose track passes within ``radius`` of segment a-b."""
        d = point_segment_distance(self.pts, a, b)
        return len(np.unique(self.owner[d <= radius]))


def point_segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    ab = b - a
    t = np.clip(((p - a) @ ab) / max(float(ab @ ab), 1e-12), 0.0, 1.0)
    return np.linalg.norm(p - (a + t[..., None] * ab), axis=-1)


def geometry(sc: Scene) -> Geometry:
    u, aniso = flow_axis(sc)
    n = np.array([-u[1], u[0]])
    tracks = dense_tracks(sc)
    allp = sc.pos[sc.present]
    lo = np.floor(allp.min(0)) - CELL_M
    shape = (np.ceil((allp.max(0) + CELL_M - lo) / CELL_M)).astype(int) + 1
    count = np.zeros(shape, int)
    for p in tracks:
        ij = np.unique(np.floor((p - lo) / CELL_M).astype(int), axis=0)
        count[ij[:, 0], ij[:, 1]] += 1
    thr = max(3, round(0.02 * len(sc.ped_ids)))
    a, c = allp @ u, allp @ n
    pct = {
        "along": tuple(np.percentile(a, [5, 95]).tolist()),
        "across": tuple(np.percentile(c, [5, 95]).tolist()),
    }
    return Geometry(
        sc,
        u,
        n,
        aniso,
        lo,
        count >= thr,
        thr,
        tracks,
        np.concatenate(tracks),
        np.concatenate([np.full(len(p), j) for j, p in enumerate(tracks)]),
        np.percentile(allp, 1, axis=0),
        np.percentile(allp, 99, axis=0),
        pct,
    )


def walkable_run(
    g: Geometry, origin: np.ndarray, d: np.ndarray, s_lo: float, s_hi: float, a_range: tuple[float, float]
) -> tuple[float, float]:
    """Longest walkable stretch [s0, s1] of the line origin + s d, s in [s_lo, s_hi] (gaps up to
    1 m bridged) with its along-flow coordinate in ``a_range``, trimmed; (0, 0) if none."""
    s = np.arange(s_lo, s_hi + 1e-9, SAMPLE_M)
    p = origin + s[:, None] * d
    ok = g.walkable(p) & (p >= g.box_lo).all(1) & (p <= g.box_hi).all(1)
    ok &= (p @ g.u >= a_range[0]) & (p @ g.u <= a_range[1])
    idx = np.flatnonzero(ok)
    if len(idx) < 2:
        return 0.0, 0.0
    breaks = np.flatnonzero(np.diff(idx) * SAMPLE_M > GAP_BRIDGE_M)
    starts, ends = np.r_[idx[0], idx[breaks + 1]], np.r_[idx[breaks], idx[-1]]
    k = int(np.argmax(ends - starts))
    s0, s1 = s[starts[k]] + END_TRIM_M, s[ends[k]] - END_TRIM_M
    return (s0, s1) if s1 > s0 else (0.0, 0.0)


@dataclass
class Path2:
    kind: str  # along | across
    a: np.ndarray
    b: np.ndarray
    tilt_deg: float  # angle from the flow
    traffic: int

    @property
    def length(self) -> float:
        return float(np.linalg.norm(self.b - self.a))


def _lines(
    g: Geometry, d: np.ndarray, a_range: tuple[float, float], off_range: tuple[float, float] | None = None
) -> list[tuple[np.ndarray, float, float]]:
    """Candidate lines with direction d: (origin, s0, s1) of their walkable runs, offsets 0.25 m
    apart (within ``off_range`` if given, else the 1st-99th percentiles of everyone's offsets)."""
    m = np.array([-d[1], d[0]])
    allp = g.scene.pos[g.scene.present]
    off, ss = allp @ m, allp @ d
    lo, hi = off_range if off_range is not None else (np.percentile(off, 1), np.percentile(off, 99))
    out = []
    for o in np.arange(lo, hi + 1e-9, 0.25):
        origin = o * m
        s0, s1 = walkable_run(g, origin, d, ss.min() - 1, ss.max() + 1, a_range)
        if s1 > s0:
            out.append((origin, s0, s1))
    return out


def _busiest_window(
    g: Geometry, origin: np.ndarray, d: np.ndarray, s0: float, s1: float
) -> tuple[np.ndarray, np.ndarray, int]:
    """The busiest MAX_LEN_M stretch of a run longer than that (0.5 m steps)."""
    if s1 - s0 <= MAX_LEN_M:
        a, b = origin + s0 * d, origin + s1 * d
        return a, b, g.traffic(a, b)
    best = None
    for t in np.arange(s0, s1 - MAX_LEN_M + 1e-9, 0.5):
        a, b = origin + t * d, origin + (t + MAX_LEN_M) * d
        tr = g.traffic(a, b)
        if best is None or tr > best[2]:
            best = (a, b, tr)
    assert best is not None
    return best


def along_path(g: Geometry) -> Path2:
    # On the flow axis between the 5th and 95th percentiles along it, offset within the 5th-95th across.
    lines = _lines(g, g.u, g.pct["along"], g.pct["across"])
    longest = max(min(s1 - s0, MAX_LEN_M) for _, s0, s1 in lines)
    need = min(ALONG_MIN_M, 0.9 * longest)
    cands = [_busiest_window(g, o, g.u, s0, s1) for o, s0, s1 in lines if min(s1 - s0, MAX_LEN_M) >= need]
    a, b, tr = max(cands, key=lambda c: c[2])
    return Path2("along", a, b, 0.0, tr)


def across_path(g: Geometry) -> Path2:
    fallback: Path2 | None = None
    for tilt in ACROSS_TILTS_DEG:
        signs = (1.0,) if tilt == 90.0 else (1.0, -1.0)
        cands = []
        for sg in signs:
            th = math.radians(sg * tilt)
            d = np.array(
                [math.cos(th) * g.u[0] - math.sin(th) * g.u[1], math.sin(th) * g.u[0] + math.cos(th) * g.u[1]]
            )
            for o, s0, s1 in _lines(
                g, d, (g.pct["along"][0] + ACROSS_END_MARGIN_M, g.pct["along"][1] - ACROSS_END_MARGIN_M)
            ):
                cands.append((o, d, s0, s1))
        if not cands:
            continue
        longest = max(min(s1 - s0, MAX_LEN_M) for _, _, s0, s1 in cands)
        keep = [c for c in cands if min(c[3] - c[2], MAX_LEN_M) >= 0.85 * longest]
        best = max(
            (_busiest_window(g, o, d, s0, s1) for o, d, s0, s1 in keep),
            key=lambda c: (c[2], np.linalg.norm(c[1] - c[0])),
        )
        p = Path2("across", best[0], best[1], tilt, best[2])
        if longest >= ACROSS_MIN_M:
            return p
        if fallback is None or p.length > fallback.length:
            fallback = p
    assert fallback is not None
    return fallback


# ---------------------------------------------------------------- start times


def time_limit_s(distance_m: float) -> float:
    return float(max(30, math.ceil(3.0 * distance_m / 1.0)))


def frame_gaps(sc: Scene) -> np.ndarray:
    """Indices i where frames i and i + 1 are more than one step apart."""
    d = np.diff(sc.frames)
    return np.flatnonzero(d != np.median(d))


@dataclass
class Choice:
    k0: int
    start: np.ndarray
    goal: np.ndarray
    near_mean: float
    near_distinct: int
    gaps: int
    clearance_m: float
    reverse: bool = False  # against the path's direction

    @property
    def start_s(self) -> float:
        return r1(self.k0 * DT_S)


DENSITIES = {"low": 0.15, "medium": 0.5, "high": 0.85}  # quantiles of the path's traffic


def traversal_ticks(distance_m: float) -> int:
    """Ticks of a nominal crossing at ``ROBOT_SPEED_M_S`` plus 3 s of getting going: the window
    over which a start's traffic near the path is measured, and the spacing between chosen starts."""
    return math.ceil((distance_m / ROBOT_SPEED_M_S + 3.0) / DT_S)


def start_candidates(g: Geometry, path: Path2, *, alternate: bool) -> list[Choice]:
    """Every usable start on ``path`` (both ways when ``alternate``): the recording lasts through
    ``start_s + time_limit_s + 5 s`` and the crowd's ticks, the 8-tick history is there, and nobody
    comes within ``CLEAR_START_M`` of the robot's start in the first ``CLEAR_FOR_S``; each with its
    traffic near the path over one traversal (:func:`traversal_ticks`)."""
    sc = g.scene
    F = len(sc.frames)
    a, b = np.array([r1(x) for x in path.a]), np.array([r1(x) for x in path.b])
    dist = float(np.linalg.norm(b - a))
    limit = time_limit_s(dist)
    n_ticks = math.ceil(limit / DT_S) + PRED_LEN + 2  # what build_crowd asks for
    last_k0 = F - 1 - max(n_ticks, math.ceil((limit + 5.0) / DT_S))
    first_k0 = PRE
    if last_k0 < first_k0:
        raise SystemExit(f"{sc.name}: the recording ({F} frames) is too short for a {limit:g} s episode")
    traverse = traversal_ticks(dist)
    gaps = frame_gaps(sc)
    near = np.zeros((F, len(sc.ped_ids)), bool)
    for f in range(F):
        m = sc.present[f]
        near[f, m] = point_segment_distance(sc.pos[f, m], a, b) <= NEAR_PATH_M
    csum = np.r_[0, np.cumsum(near.sum(1))]
    clear_ticks = math.ceil(CLEAR_FOR_S / DT_S) + 1
    cands = []
    for k0 in range(first_k0, last_k0 + 1):
        for reverse in (False, True) if alternate else (False,):
            start, goal = (b, a) if reverse else (a, b)
            clear = np.inf
            for k in range(k0, k0 + clear_ticks):
                m = sc.present[k]
                if m.any():
                    clear = min(clear, float(np.linalg.norm(sc.pos[k, m] - start, axis=1).min()))
            if clear < CLEAR_START_M:
                continue
            hi = min(k0 + traverse, F - 1)
            n_gaps = int(((gaps >= k0 - PRE) & (gaps < hi)).sum())
            mean_near = (csum[hi + 1] - csum[k0]) / (hi + 1 - k0)
            distinct = int(near[k0 : hi + 1].any(0).sum())
            cands.append(Choice(k0, start, goal, float(mean_near), distinct, n_gaps, clear, reverse))
    return cands


def choose_times(g: Geometry, path: Path2, *, alternate: bool) -> dict[str, Choice]:
    """One start per density: the usable starts (:func:`start_candidates`) whose traffic near the
    path sits nearest the 15th, 50th and 85th percentiles of them all. Fewer dropped frames first;
    chosen starts at least one traversal apart."""
    cands = start_candidates(g, path, alternate=alternate)
    if not cands:
        raise SystemExit(f"{g.scene.name}: no start clear for {CLEAR_FOR_S:g} s on the {path.kind} path")
    traverse = traversal_ticks(float(np.linalg.norm(cands[0].goal - cands[0].start)))
    traffic = np.array([c.near_mean for c in cands])
    chosen: dict[str, Choice] = {}
    for i, (name, q) in enumerate(DENSITIES.items()):
        target = float(np.quantile(traffic, q))
        want_reverse = alternate and i % 2 == 1  # with and against the flow in turn
        ok = [
            c for c in cands
            if all(abs(c.k0 - o.k0) >= traverse for o in chosen.values())
            and (not alternate or c.reverse == want_reverse)
        ]  # fmt: skip
        if not ok:
            ok = [c for c in cands if all(abs(c.k0 - o.k0) >= traverse for o in chosen.values())]
        chosen[name] = min(ok, key=lambda c: (c.gaps, abs(c.near_mean - target)))
    return chosen


# ---------------------------------------------------------------- writing and checking


def fmt_point(p: np.ndarray) -> str:
    return f"[{r1(p[0])}, {r1(p[1])}]"


def scenario_text(short: str, kind: str, c: Choice, path: Path2, source: str, density: str) -> str:
    dist = float(np.linalg.norm(c.goal - c.start))
    limit = time_limit_s(dist)
    title = TITLES[short]
    how = (
        "along the main flow"
        if kind == "along"
        else (
            "across the main flow"
            if path.tilt_deg == 90
            else f"across the main flow (at {path.tilt_deg:g} deg to it)"
        )
    )
    crowd = "replayed"
    if source != "replay":
        crowd = "replayed, handed over to the reactive crowd within 2 m of the robot,"
    desc = (
        f"{title}: {crowd} from {c.start_s:g} s ({density} density: {c.near_mean:.1f} people within 2 m "
        f"of the path); the robot goes {dist:.1f} m {how}"
    )
    tags = ["replay" if source == "replay" else "hand-over", short, kind, density]
    return "\n".join(recorded_lines(desc, tags, limit, c, short, source)) + "\n"


def recorded_lines(desc: str, tags: list[str], limit: float, c: Choice, short: str, source: str) -> list[str]:
    """A recorded scenario file's lines, through its ``[pedestrians]`` table (hand-over's keys too)."""
    lines = [
        f'description = "{desc}"',
        "tags = [" + ", ".join(f'"{t}"' for t in tags) + "]",
        f"time_limit_s = {limit:.1f}",
        "seed = 0",
        "",
        "[robot]",
        f"start = {fmt_point(c.start)}",
        f"goal = {fmt_point(c.goal)}",
        "",
        "[pedestrians]",
        f'source = "{source}"',
        f'scene = "{SCENES[short]}"',
        f"start_s = {c.start_s:.1f}",
    ]
    if source == "hand-over":
        lines += ['sampling = "mean"', f"handover_distance_m = {HANDOVER_DISTANCE_M:.1f}"]
    return lines


def validate(path: Path, data_dir: Path) -> tuple[float, int]:
    """read_scenario + prepare; returns the nearest pedestrian to the start at t = 0 and the
    crowd's tick count. Raises on any failure."""
    from simcrowd.simulation.prepare import prepare
    from simcrowd.simulation.scenario import read_scenario

    sc = read_scenario(path)
    _robot, crowd, _bounds, _ = prepare(sc, seed=0, data_dir=data_dir)
    now = crowd.at_times(np.zeros(1))[0]
    d = np.linalg.norm(now - np.asarray(sc.robot.start), axis=1)
    nearest = float(np.nanmin(d)) if np.isfinite(d).any() else math.inf
    if nearest < CLEAR_START_M:
        raise RuntimeError(f"{path.name}: a pedestrian is {nearest:.2f} m from the start at t = 0")
    # The recording must really last through the episode (+5 s): the crowd's last frame in the file.
    scene = at_real_speed(load_scene(data_dir / "all_data" / f"{sc.crowd.scene}.txt"))
    k_end = round(sc.crowd.start_s / DT_S) + math.ceil((sc.time_limit_s + 5.0) / DT_S)
    if k_end >= len(scene.frames):
        raise RuntimeError(f"{path.name}: the recording ends before start_s + time_limit_s + 5 s")
    # Step the crowd through the whole time limit plus the forecast horizon, as an episode would.
    track = np.repeat(np.asarray(sc.robot.start, float)[None], OBS_LEN, 0)
    for _ in range(math.ceil(sc.time_limit_s / DT_S) + PRED_LEN):
        crowd.step(track)  # a robot standing at the start (hand-over: exercises the model too)
    return nearest, crowd.n_ticks


def go_to_goal(args: tuple[str, str, bool]) -> tuple[str, bool, str, dict[str, float], float, float]:
    """One go-to-goal episode (cv predictor, seed 0). ``empty``: with every pedestrian removed (the
    crowd built as usual, then hidden), which checks the geometry and the time limit alone — with
    people, collisions are counted (pedestrians do not touch the robot in the physics)."""
    path, data_dir, empty = args
    import torch

    torch.set_num_threads(1)
    import simcrowd.simulation.prepare as prepare
    from simcrowd.simulation.episode import run_episode
    from simcrowd.simulation.factories import episode_planner, episode_predictor
    from simcrowd.simulation.scenario import read_scenario

    if empty:
        build = prepare.build_crowd

        def hidden(*a, **k):
            crowd = build(*a, **k)
            crowd.visible[:] = False
            crowd.known[:] = False
            return crowd

        prepare.build_crowd = hidden
    try:
        sc = read_scenario(path)
        r = run_episode(
            sc,
            episode_planner("go-to-goal", sc),
            episode_predictor("cv", sc),
            seed=0,
            data_dir=data_dir,
        )
    finally:
        if empty:
            prepare.build_crowd = build
    left = float(np.linalg.norm(r.log.robot_pose[-1, :2] - np.asarray(sc.robot.goal)))
    return Path(path).stem, empty, r.log.end_reason, r.metrics, float(r.log.time_s[-1]), left


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--data", default=os.environ.get("SIMCROWD_DATA", str(REPO.parent / "shared/data/eth_ucy"))
    )
    ap.add_argument("--out", default=str(REPO / "scenarios/replay"))
    ap.add_argument("--dry-run", action="store_true", help="print the table, write nothing")
    ap.add_argument("--check", action="store_true", help="also run one go-to-goal episode per file")
    ap.add_argument("--jobs", type=int, default=min(8, os.cpu_count() or 1))
    ap.add_argument("--maps", action="store_true", help="print each scene's walkable grid with the paths")
    args = ap.parse_args(argv)
    data_dir, out = Path(args.data).resolve(), Path(args.out)

    rows, files = [], []
    print("Scene geometry (flow axis u; 5th-95th percentiles along a = p.u and across c = p.n, metres)")
    for short, scene_name in SCENES.items():
        sc = at_real_speed(load_scene(data_dir / "all_data" / f"{scene_name}.txt"))
        g = geometry(sc)
        al, ac = along_path(g), across_path(g)
        print(
            f"  {short:6s} u = ({g.u[0]:+.3f}, {g.u[1]:+.3f})  anisotropy {g.anisotropy:5.1f}  "
            f"along [{g.pct['along'][0]:6.1f}, {g.pct['along'][1]:6.1f}]  across [{g.pct['across'][0]:6.1f}, "
            f"{g.pct['across'][1]:6.1f}]  walkable cells >= {g.threshold} peds  "
            f"along {al.length:.1f} m ({al.traffic} peds within 1 m)  across {ac.length:.1f} m at "
            f"{ac.tilt_deg:g} deg ({ac.traffic} peds)"
        )
        if args.maps:
            print_map(g, [al, ac])
        choices = {
            "along": choose_times(g, al, alternate=True),
            "across": choose_times(g, ac, alternate=True),
        }
        for kind, path in (("along", al), ("across", ac)):
            for density, c in choices[kind].items():
                name = f"{short}-{kind}-{density}"
                files.append((name, scenario_text(short, kind, c, path, "replay", density), short))
                rows.append((name, short, kind, c))
        # Hand-over: the along path at each density.
        for density, c in choices["along"].items():
            name = f"{short}-handover-{density}"
            files.append((name, scenario_text(short, "along", c, al, "hand-over", density), short))
            rows.append((name, short, "along", c))

    print()
    hdr = " ".join(
        f"{h:{w}s}"
        for h, w in zip(
            ("scenario", "scene", "dir", "start", "goal", "dist", "start_s", "limit", "near", "peds", "gaps"),
            ("24", "6", "6", ">13", ">13", ">5", ">7", ">5", ">5", ">4", ">4"),
            strict=True,
        )
    )
    hdr += " clear"
    print(hdr)
    print("-" * len(hdr))
    for name, short, kind, c in rows:
        dist = float(np.linalg.norm(c.goal - c.start))
        print(
            f"{name:24s} {short:6s} {kind:6s} {fmt_point(c.start):>13s} {fmt_point(c.goal):>13s} {dist:5.1f} "
            f"{c.start_s:7.1f} {time_limit_s(dist):5.0f} {c.near_mean:5.1f} {c.near_distinct:4d} {c.gaps:4d} "
            f"{c.clearance_m:5.1f}"
        )
    print(
        "near: mean pedestrians within 2 m of the path while a 1.2 m/s robot crosses it (+3 s); peds: "
        "distinct ones;\ngaps: dropped-frame cuts in that window; clear: nearest pedestrian to the start "
        "over the first 3 s (m)"
    )
    if args.dry_run:
        return 0

    out.mkdir(parents=True, exist_ok=True)
    written = []
    for name, text, _ in files:
        p = out / f"{name}.toml"
        p.write_text(text)
        written.append(p)
    stale = sorted(set(out.glob("*.toml")) - set(written))
    if stale:
        print(
            f"note: {len(stale)} other .toml files in {out} were left as they are: {[s.name for s in stale]}"
        )
    bad = 0
    for p in written:
        try:
            validate(p, data_dir)
        except Exception as e:  # report every file, then fail
            bad += 1
            print(f"INVALID {p.name}: {type(e).__name__}: {e}")
    print(
        f"validated {len(written) - bad}/{len(written)} files in {out} "
        "(read_scenario + prepare + crowd stepped through)"
    )
    if bad:
        return 1

    if args.check:
        from simcrowd.simulation.scenario import read_scenario

        print(
            "\ngo-to-goal, cv predictor, seed 0 (ignores people: collisions expected; "
            "no timeout in the empty scene)"
        )
        jobs = [(str(p), str(data_dir), empty) for empty in (True, False) for p in written]
        res: dict[tuple[str, bool], tuple[str, dict[str, float], float, float]] = {}
        with ProcessPoolExecutor(args.jobs) as ex:
            for stem, empty, end, m, t_end, left in ex.map(go_to_goal, jobs):
                res[stem, empty] = (end, m, t_end, left)
        print(
            f"  {'scenario':24s} {'empty: end':>11s} {'t (s)':>6s} {'limit':>5s}   "
            f"{'crowd: end':>10s} {'t (s)':>6s} {'coll':>4s} {'left (m)':>8s}"
        )
        for p in written:
            alone, crowd = res[p.stem, True], res[p.stem, False]
            print(
                f"  {p.stem:24s} {alone[0]:>11s} {alone[2]:6.1f} {read_scenario(p).time_limit_s:5.0f}   "
                f"{crowd[0]:>10s} {crowd[2]:6.1f} {crowd[1]['collision_count']:4.0f} {crowd[3]:8.1f}"
            )
        per: defaultdict[str, list[int]] = defaultdict(lambda: [0, 0, 0, 0, 0, 0])
        for p in written:
            key = p.stem.split("-")[0] + (" hand-over" if "-handover-" in p.stem else "")
            alone, crowd = res[p.stem, True], res[p.stem, False]
            v = per[key]
            v[0] += 1
            v[1] += int(alone[0] == "goal")
            v[2] += int(crowd[0] == "goal")
            v[3] += int(crowd[1]["success"] > 0)
            v[4] += int(crowd[1]["collision"] > 0)
            v[5] += int(crowd[0] == "timeout")
        print(
            f"\n{'scene':16s} {'files':>5s} {'empty: goal':>11s} {'crowd: goal':>11s} {'success':>7s} "
            f"{'collision':>9s} {'timeout':>7s}"
        )
        for key, v in per.items():
            print(f"{key:16s} {v[0]:5d} {v[1]:11d} {v[2]:11d} {v[3]:7d} {v[4]:9d} {v[5]:7d}")
        if any(v[1] < v[0] for v in per.values()):
            print(
                "a go-to-goal robot missed its goal in an empty scene: "
                "the geometry or the time limit is wrong"
            )
            return 1
    return 0


def print_map(g: Geometry, paths: list[Path2]) -> None:
    """ASCII walkable grid (x right, y up) with the paths' samples: A along, X across, # both."""
    marks: dict[tuple[int, int], str] = {}
    for p, ch in zip(paths, "AX", strict=True):
        n = max(2, int(p.length / SAMPLE_M))
        for q in np.linspace(p.a, p.b, n):
            ij = tuple(np.floor((q - g.lo) / CELL_M).astype(int))
            marks[ij] = "#" if ij in marks and marks[ij] != ch else ch
    nx, ny = g.walk.shape
    for y in range(ny - 1, -1, -1):
        row = "".join(marks.get((x, y), "+" if g.walk[x, y] else " ") for x in range(nx))
        print(f"    {g.lo[1] + y * CELL_M:6.1f} |{row}|")


if __name__ == "__main__":
    sys.exit(main())
