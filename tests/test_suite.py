"""The benchmark suite (scenarios/suite, bench/design_suite.py) and its studies."""

from __future__ import annotations

import functools
import math
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from simcrowd.core.roadmap import Roadmap
from simcrowd.core.timebase import DT_S
from simcrowd.prediction.data import Scene, at_real_speed, load_scene
from simcrowd.simulation.robots.diff_drive import ROBOTS
from simcrowd.simulation.scenario import Scenario, list_scenarios, read_scenario, shipped_scenarios
from simcrowd.tooling.batch.study import check_study, expand, load_study

REPO = Path(__file__).resolve().parents[1]
STUDIES = REPO / "scenarios" / "studies"
SUITE_DIR = REPO / "scenarios" / "suite"
GROUPS = ("suite-replay", "suite-hand-over", "suite-window", "suite-synthetic", "structured")
RECORDED = GROUPS[:3]
STRUCTURED_DIR = REPO / "scenarios" / "structured"
LAYOUTS = (
    "hallway-pass", "hallway-overtake", "doorway", "blind-corner", "intersection", "bottleneck",
    "plaza-pillars",
)  # fmt: skip
SCENES = {"biwi_eth": "eth", "biwi_hotel": "hotel", "students003": "univ", "crowds_zara01": "zara1"}
SCENES["crowds_zara02"] = "zara2"
DENSITIES = ("low", "medium", "high")
NEAR_PATH_M = 2.0  # the dropping rule: someone within this of the straight path ...
ROBOT_SPEED_M_S = 1.2  # ... during one traversal at this speed, plus 3 s


@functools.cache
def suite() -> dict[str, Scenario]:
    """The suite's scenarios: the files of scenarios/suite and the structured scenes."""
    return {s.name: s for s in list_scenarios() if {"suite", "structured"} & set(s.tags)}


def group_of(sc: Scenario) -> str:
    (group,) = [t for t in sc.tags if t in GROUPS]
    return group


def traversal_ticks(sc: Scenario) -> int:
    return math.ceil((math.dist(sc.robot.start, sc.robot.goal) / ROBOT_SPEED_M_S + 3.0) / DT_S)


def test_every_suite_file_loads_with_its_group_scene_and_density() -> None:
    files = sorted(SUITE_DIR.glob("*.toml"))
    assert len(files) == len(list_scenarios("suite")) > 0
    for p in files:
        sc = read_scenario(p)
        assert sc.name in suite() and shipped_scenarios()[sc.name].resolve() == p.resolve()  # not shadowed
        assert sc.name.startswith("suite-") and sc.description.startswith("Suite, ")
        group = group_of(sc)
        assert sum(t in DENSITIES for t in sc.tags) == 1, sc.tags
        spawn = sc.crowd.spawn
        if group == "suite-synthetic":
            assert sc.crowd.source == "social-pec" and spawn is not None and spawn.kind != "window"
            assert spawn.kind in sc.tags
            continue
        assert SCENES[str(sc.crowd.scene)] in sc.tags and ("along" in sc.tags) != ("across" in sc.tags)
        assert "within 2 m of the straight path" in sc.description  # the dropping rule, said
        if group == "suite-replay":
            assert sc.crowd.source == "replay"
        elif group == "suite-hand-over":
            assert sc.crowd.source == "hand-over"
        else:
            assert sc.crowd.source == "social-pec" and spawn is not None and spawn.kind == "window"
        # The shipped studies select by tag: the suite must not join them.
        assert not {"replay", "hand-over", "window", "synthetic"} & set(sc.tags)


def test_the_structured_group_holds_every_layout_at_three_densities() -> None:
    files = sorted(STRUCTURED_DIR.glob("*.toml"))
    assert len(files) == len(LAYOUTS) * len(DENSITIES) == len(list_scenarios("structured"))
    for p in files:
        sc = read_scenario(p)
        assert sc.obstacles and sc.bounds is not None and "suite" not in sc.tags
        (layout,) = [t for t in sc.tags if t in LAYOUTS]
        (density,) = [t for t in sc.tags if t in DENSITIES]
        assert sc.name == f"{layout}-{density}" and sc.crowd.spawn is not None
        # Passable for the robot: a route past the walls, kept its radius clear of them, in bounds.
        road = Roadmap(sc.obstacle_map, ROBOTS[sc.robot.model].radius_m, np.array(sc.bounds))
        length = road.route_length(np.array(sc.robot.start), np.array(sc.robot.goal))
        assert (
            math.dist(sc.robot.start, sc.robot.goal) <= length < 2 * math.dist(sc.robot.start, sc.robot.goal)
        )
    for layout in LAYOUTS:  # each denser than the one before
        spawns = [read_scenario(STRUCTURED_DIR / f"{layout}-{d}.toml").crowd.spawn for d in DENSITIES]
        counts = [s.count for s in spawns if s is not None]
        assert counts == sorted(set(counts)) and len(counts) == 3, (layout, counts)


def moment(sc: Scenario) -> tuple[object, ...]:
    """What makes a recorded episode distinct: the moment and the robot's path."""
    return (sc.crowd.scene, sc.crowd.start_s, sc.robot.start, sc.robot.goal)


def test_each_group_holds_at_least_50_distinct_episodes_of_the_suite_study() -> None:
    study = load_study(STUDIES / "suite.toml")
    assert set(study.scenarios) == set(suite())
    by_group: dict[str, list[Scenario]] = {g: [] for g in GROUPS}
    for name in study.scenarios:
        by_group[group_of(suite()[name])].append(suite()[name])
    for group in RECORDED:  # deterministic: one episode per (moment, path), whatever the seeds
        distinct = {moment(sc) for sc in by_group[group]}
        assert len(distinct) == len(by_group[group]) >= 50, group
        scenes = Counter(sc.crowd.scene for sc in by_group[group])
        assert set(scenes) == set(SCENES) and min(scenes.values()) >= 5, scenes
        densities = {next(t for t in sc.tags if t in DENSITIES) for sc in by_group[group]}
        assert densities == set(DENSITIES), group
    synthetic = by_group["suite-synthetic"]
    layouts = {(sc.crowd.spawn, sc.robot.start, sc.robot.goal, sc.bounds) for sc in synthetic}
    assert len(layouts) == len(synthetic)
    assert len(layouts) * len(study.seeds) >= 50  # a synthetic spawn is random per seed
    shipped = {
        (sc.crowd.spawn, sc.robot.start, sc.robot.goal)
        for sc in list_scenarios()
        if "suite" not in sc.tags and sc.crowd.spawn is not None
    }
    assert not shipped & {lay[:3] for lay in layouts}  # other layouts than the shipped ones


def test_recorded_moments_are_not_the_shipped_ones() -> None:
    """Each recorded start lies at least one traversal from every shipped start on the same kind of
    path in the same scene (scenarios/replay: along, hand-over and Social-PEC windows on the along
    path, across on the across path)."""
    shipped: dict[tuple[str, str], list[float]] = {}
    for p in sorted((REPO / "scenarios" / "replay").glob("*.toml")):
        sc = read_scenario(p)
        kind = "across" if "-across-" in p.stem else "along"
        shipped.setdefault((str(sc.crowd.scene), kind), []).append(sc.crowd.start_s)
    for sc in suite().values():
        if group_of(sc) not in RECORDED:
            continue
        kind = "across" if "across" in sc.tags else "along"
        gap = min(abs(sc.crowd.start_s - s) for s in shipped[str(sc.crowd.scene), kind])
        assert gap >= traversal_ticks(sc) * DT_S - 0.2 - 1e-9, (sc.name, gap)


@functools.cache
def recording(scene: str, data: Path) -> Scene:
    return at_real_speed(load_scene(data / "all_data" / f"{scene}.txt"))


def nearest_to_path_m(sc: Scenario, data: Path) -> float:
    """The closest any recorded pedestrian comes to the robot's straight path during one traversal
    from the scenario's start time, on the recording itself."""
    rec = recording(str(sc.crowd.scene), data)
    k0 = round(sc.crowd.start_s / DT_S)
    a, b = np.asarray(sc.robot.start), np.asarray(sc.robot.goal)
    best = math.inf
    for k in range(k0, min(k0 + traversal_ticks(sc), len(rec.frames) - 1) + 1):
        p = rec.pos[k, rec.present[k]]
        if len(p):
            t = np.clip((p - a) @ (b - a) / float((b - a) @ (b - a)), 0.0, 1.0)
            best = min(best, float(np.linalg.norm(p - (a + t[:, None] * (b - a)), axis=1).min()))
    return best


@pytest.mark.slow
def test_every_recorded_suite_path_passes_near_someone_on_the_recording(real_data: Path) -> None:
    far = {sc.name: nearest_to_path_m(sc, real_data) for sc in suite().values() if group_of(sc) in RECORDED}
    assert far and {n: d for n, d in far.items() if not d <= NEAR_PATH_M} == {}


def test_the_quick_study_is_a_subset_of_the_suite() -> None:
    full, quick = load_study(STUDIES / "suite.toml"), load_study(STUDIES / "suite-quick.toml")
    assert set(quick.scenarios) < set(full.scenarios)
    assert set(quick.predictors) <= set(full.predictors) and set(quick.seeds) <= set(full.seeds)
    assert set(quick.planners) <= set(full.planners)
    assert quick.robot_awareness is None and full.robot_awareness is None
    assert (quick.time_limit_s, quick.forecast_clock) == (full.time_limit_s, full.forecast_clock)
    assert set(expand(quick)) <= set(expand(full))  # the very episodes (the same configurations)
    groups = Counter(group_of(suite()[n]) for n in quick.scenarios)
    assert set(groups) == set(GROUPS)
    assert len(expand(quick)) <= 100  # a few minutes on 2 cores (72 episodes took about a minute)


def test_the_awareness_axis_covers_the_reactive_groups() -> None:
    aware, full = load_study(STUDIES / "suite-awareness.toml"), load_study(STUDIES / "suite.toml")
    reactive = {n for n, sc in suite().items() if group_of(sc) != "suite-replay"}
    assert set(aware.scenarios) == reactive
    assert aware.robot_awareness is not None and len(aware.robot_awareness) >= 3
    assert set(aware.planners) == set(full.planners)


@pytest.mark.slow
def test_the_suite_studies_pass_the_batch_check(real_data: Path, tmp_path: Path) -> None:
    """What ``simcrowd batch STUDY --check`` runs: the recordings and the weights are there."""
    for name in ("suite", "suite-quick", "suite-awareness"):
        study = load_study(STUDIES / f"{name}.toml")
        assert check_study(study, tmp_path / name, data_dir=real_data) == len(expand(study))
