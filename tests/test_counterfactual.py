"""The robot-free counterfactual crowd, computed once per (scenario, seed) and reused (issue 35).

Real episodes, no mocks: every metric of an episode that takes its counterfactual from the cache
equals that of the same episode computing it afresh, to the last bit, for several planners on a
reactive Social-PEC crowd and on a hand-over replay; a hit steps no crowd; the key keeps apart what
must not share. Scenarios cut to a few seconds (about 0.1-0.3 s an episode).
"""

from __future__ import annotations

import dataclasses
import json
import sqlite3
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
import torch

from simcrowd.simulation.counterfactual import CounterfactualCache, counterfactual_key
from simcrowd.simulation.episode import Episode, EpisodeResult, run_episode
from simcrowd.simulation.factories import episode_planner, episode_predictor
from simcrowd.simulation.prepare import episode_streams, prepare
from simcrowd.simulation.scenario import Scenario, load_scenario
from simcrowd.tooling.batch import DB_NAME, load_study, run_batch
from simcrowd.tooling.batch import executors as batch_executors
from simcrowd.tooling.batch.axes import load_with

PLANNERS = ("stop-and-wait", "go-to-goal", "orca", "social-force")
# Wall-clock solve times are the only metrics that differ between two runs of one episode.
CLOCKED = ("solve_time_p50_ms", "solve_time_p99_ms", "solve_time_max_ms")


@pytest.fixture(autouse=True)
def one_torch_thread() -> Iterator[None]:
    """As batch workers run: torch's sums depend on the thread count, so a fresh episode here must
    run on one thread to match a stored one (and more threads only contend on two cores)."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def _short(name: str, seconds: float) -> Scenario:
    return dataclasses.replace(load_scenario(name), time_limit_s=seconds)


def _same_bits(a: np.ndarray | None, b: np.ndarray | None) -> bool:
    assert a is not None and b is not None
    return a.shape == b.shape and a.tobytes() == b.tobytes()


def _assert_same(fresh: EpisodeResult, reused: EpisodeResult) -> None:
    assert _same_bits(fresh.log.ped_ticks_without_robot, reused.log.ped_ticks_without_robot)
    assert fresh.metrics.keys() == reused.metrics.keys()
    for k, v in fresh.metrics.items():
        if k not in CLOCKED:  # == on floats: the last digit; NaN is the same NaN
            assert (v == reused.metrics[k]) or (np.isnan(v) and np.isnan(reused.metrics[k])), k


def _episode(
    scenario: Scenario,
    planner: str,
    seed: int,
    steps: int,
    cache: CounterfactualCache | None,
    data_dir: Path | None = None,
) -> EpisodeResult:
    """``planner`` driving ``steps`` control steps (then stopped, as the gym stops on a contact), or
    to the episode's end: episodes of one (scenario, seed) that last different times."""
    pl = episode_planner(planner, scenario)
    pred = episode_predictor("cv", scenario)
    ep = Episode(
        scenario, pred, seed=seed, n_samples=int(pl.n_samples), planner_name=pl.name, data_dir=data_dir
    )
    pl.reset(goal=ep.goal, rng=ep.plan_rng)
    n = 0
    while (obs := ep.next_observation()) is not None:
        if n == steps:
            ep.stop("collision")
            break
        fc = ep.forecast(obs) if pl.uses_forecast else None
        ep.apply(pl.plan(obs, fc), fc)
        n += 1
    return ep.finish(counterfactual_cache=cache)


def test_a_prefix_of_a_longer_counterfactual_is_the_shorter_one_bit_for_bit() -> None:
    """What lets the cache serve a shorter episode from a longer one's crowd."""
    sc = load_scenario("circle-10")

    def robot_free(n: int) -> np.ndarray:
        crowd = prepare(sc, seed=4)[1].reset(episode_streams(sc, 4).crowd)
        for _ in range(n):
            crowd.step(None)
        return crowd.ticks()

    short, long = robot_free(6), robot_free(18)
    assert _same_bits(short, long[:7])
    assert np.isfinite(long[7:]).any()  # the crowd walked on after the prefix


@pytest.mark.parametrize("name", ["circle-10", "zara1-handover-medium"])
def test_the_reused_counterfactual_gives_every_metric_to_the_last_digit(name: str, request) -> None:
    """Several planners, one (scenario, seed): the first computes the counterfactual, the others
    take it from the cache, one lasting longer (the cached crowd walks on) and one shorter (a
    prefix); each against the same episode computed afresh."""
    data = None if name == "circle-10" else request.getfixturevalue("real_data")
    sc = _short(name, 6.0)
    cache = CounterfactualCache()
    runs = [("stop-and-wait", 25), ("go-to-goal", 10**6), ("orca", 10**6), ("social-force", 12)]
    moved = 0.0
    for planner, steps in runs:
        reused = _episode(sc, planner, 3, steps, cache, data)
        _assert_same(_episode(sc, planner, 3, steps, None, data), reused)
        moved = max(moved, reused.metrics["max_displacement_m"])
    assert (cache.misses, cache.hits, len(cache)) == (1, 3, 1)
    # The crowd was stepped once, to the longest episode's end (6 s of 0.4 s ticks).
    assert cache.ticks_stepped == 15
    if name == "circle-10":
        assert moved > 0.05  # the robot did displace people: the counterfactual matters here


def test_a_hit_steps_no_crowd() -> None:
    sc = _short("circle-10", 4.0)
    pred = episode_predictor("cv", sc)
    cache = CounterfactualCache()
    first = run_episode(sc, episode_planner("go-to-goal", sc), pred, seed=1, counterfactual_cache=cache)
    stepped = cache.ticks_stepped
    again = run_episode(sc, episode_planner("orca", sc), pred, seed=1, counterfactual_cache=cache)
    assert stepped == 10 and cache.ticks_stepped == stepped and cache.hits == 1
    # The miss ran ten Social-PEC crowd ticks (~50 ms); the hit only slices the cached array.
    assert again.timings_s["counterfactual"] < 0.2 * first.timings_s["counterfactual"]


def test_the_key_keeps_scenarios_seeds_and_axis_settings_apart(tmp_path: Path) -> None:
    """Each of these builds its own entry. A key of the scenario's name and the seed would share the
    copy below (same name and streams, eight pedestrians, not ten) and fail on its shape; a key
    without the axes' values would share the settings (whose robot-free crowds happen to agree
    here, so the entries are counted)."""
    copy = tmp_path / "circle-10.toml"
    original = load_scenario("circle-10").path
    assert original is not None
    copy.write_text(original.read_text().replace("count = 10", "count = 8"))
    short = {"time_limit_s": 2.0}
    variants = [
        (load_with("circle-10", short), 1),
        (load_with("circle-10", short), 2),
        (load_with("circle-5", short), 1),
        (load_with(str(copy), short), 1),
        (load_with("circle-10", {**short, "pedestrians.robot_awareness": 1.0}), 1),
        (load_with("circle-10", {**short, "pedestrians.inattentive_share": 0.9}), 1),
        (load_with("circle-10", {"time_limit_s": 2.4}), 1),
    ]
    assert variants[3][0].name == "circle-10" and variants[3][0] != variants[0][0]
    assert len({counterfactual_key(sc, seed) for sc, seed in variants}) == len(variants)
    assert counterfactual_key(load_with("circle-10", short), 1) == counterfactual_key(*variants[0])
    cache = CounterfactualCache()
    for sc, seed in variants:
        _assert_same(
            _episode(sc, "stop-and-wait", seed, 10, None), _episode(sc, "stop-and-wait", seed, 10, cache)
        )
    assert (cache.misses, cache.hits) == (len(variants), 0)


def test_a_batch_shares_each_counterfactual_and_stores_the_same_metrics(tmp_path: Path) -> None:
    """A study of three planners and two seeds, in this process: each (scenario, seed)'s first
    episode computes the counterfactual, the other two reuse it; every stored metric equals a fresh
    run's. Then the same on two worker processes, which group episodes by (scenario, seed)."""
    study_path = tmp_path / "cf.toml"
    study_path.write_text(
        'scenarios = ["circle-5"]\npredictors = ["cv"]\nseeds = [0, 1]\ntime_limit_s = 2.4\n'
        + "".join(f'\n[[planners]]\nname = "{p}"\n' for p in PLANNERS[:3])
    )
    study = load_study(study_path)
    batch_executors.COUNTERFACTUALS = CounterfactualCache()  # what earlier tests left is not this test's
    sc = load_with("circle-5", {"time_limit_s": 2.4})
    fresh = {
        (p, seed): run_episode(sc, episode_planner(p, sc), episode_predictor("cv", sc), seed=seed).metrics
        for p in PLANNERS[:3]
        for seed in (0, 1)
    }
    for workers in (1, 2):
        out = tmp_path / f"w{workers}"
        assert run_batch(study, out, workers=workers, progress=False)["done"] == 6
        with sqlite3.connect(out / DB_NAME) as db:
            rows = db.execute("SELECT config, metrics, timings FROM episodes ORDER BY rowid").fetchall()
        for config, metrics, _ in rows:
            c, m = json.loads(config), json.loads(metrics)
            # The store writes NaN as null; every other value as the float's shortest repr.
            want = {k: None if np.isnan(v) else v for k, v in fresh[(c["planner"], c["seed"])].items()}
            assert {k: v for k, v in m.items() if k not in CLOCKED} == {
                k: v for k, v in want.items() if k not in CLOCKED
            }
        if workers == 1:
            cache = batch_executors.COUNTERFACTUALS
            assert cache is not None and (cache.misses, cache.hits) == (2, 4)
            # Grouped by seed: a miss, then two hits, twice.
            cf = [json.loads(t)["counterfactual"] for _, _, t in rows]
            for group in (cf[:3], cf[3:]):
                assert max(group[1:]) < 0.2 * group[0], cf
