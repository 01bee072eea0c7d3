"""The simulated crowd in the two laboratory settings of simcrowd.simulation.crowd.dynamics, at the
smallest sizes that still show the relations: the reactive crowd with the shipped weights."""

from __future__ import annotations

import functools

import numpy as np
import pytest

from simcrowd.core.errors import ConfigError
from simcrowd.prediction.predictors.registry import SocialPEC
from simcrowd.prediction.predictors.social_pec import SocialPECNet
from simcrowd.simulation.crowd.avoidance import AvoidanceParams
from simcrowd.simulation.crowd.dynamics import (
    BottleneckResult,
    CorridorResult,
    bottleneck_run,
    bottleneck_scenario,
    corridor_run,
    corridor_scenario,
    doorway_run,
    doorway_scenario,
    weidmann_speed,
)
from simcrowd.simulation.crowd.people import HEADWAY_A_M, HEADWAY_B_S
from simcrowd.simulation.crowd.state import headway_cap
from simcrowd.simulation.crowd.walls import passage_width, yield_at_passages


@pytest.fixture(scope="module")
def net() -> SocialPECNet:
    return SocialPEC.load(fold="all").net


def test_weidmann_matches_its_published_form() -> None:
    # v0 at low density, zero at rho_max, and the textbook 1.2 ped/m^2 point (0.89 m/s).
    assert weidmann_speed(0.01) == pytest.approx(1.34, abs=1e-3)
    assert weidmann_speed(5.4) == 0.0
    assert weidmann_speed(1.2) == pytest.approx(1.34 * (1 - np.exp(-1.913 * (1 / 1.2 - 1 / 5.4))))


def test_the_settings_are_walled_scenarios() -> None:
    c = corridor_scenario(12.0, 3.0).obstacle_map
    # Inside the corridor clear of both walls, the walls' inner faces at y = 0 and y = 3.
    assert c.distance(np.array([[6.0, 1.5]]))[0][0] == pytest.approx(1.5)
    assert c.distance(np.array([[6.0, 2.9]]))[0][0] == pytest.approx(0.1)
    b = bottleneck_scenario(1.0).obstacle_map
    assert b.distance(np.array([[0.2, 0.0]]))[0][0] == pytest.approx(0.5)  # the opening's middle
    assert b.distance(np.array([[0.2, 0.8]]))[0][0] < 0  # inside the wall beside it
    with pytest.raises(ConfigError, match="bottleneck width"):
        bottleneck_scenario(9.0)


def test_the_headway_caps_the_speed_toward_the_one_ahead() -> None:
    # A walker at the origin heading east at 1.3 m/s; others at 1 m, each case on its own.
    p, v = np.zeros((1, 2)), np.array([[1.3, 0.0]])
    cap = (1.0 - HEADWAY_A_M) / HEADWAY_B_S  # Seyfried et al. 2005: d = a + b v

    def capped(other: tuple[float, float], other_v: tuple[float, float], ignore: bool = False) -> np.ndarray:
        return headway_cap(p, v, np.array([other]), np.array([other_v]), np.array([[ignore]]), 0.6)[0]

    assert capped((1.0, 0.0), (1.0, 0.0)) == pytest.approx([cap, 0.0])  # straight ahead, same way
    assert capped((1.0, 0.0), (0.0, 0.0)) == pytest.approx([cap, 0.0])  # standing ahead
    assert capped((1.0, 0.0), (-1.0, 0.0)) == pytest.approx([1.3, 0.0])  # oncoming: the avoidance's
    assert capped((0.2, 0.6), (1.0, 0.0)) == pytest.approx([1.3, 0.0])  # beside, not ahead
    assert capped((1.0, 0.0), (1.0, 0.0), ignore=True) == pytest.approx([1.3, 0.0])  # own group
    # Slightly off the line: only the closing component is capped, the walker drifts aside.
    off = capped((0.95, 0.3), (1.0, 0.0))
    n = np.array([0.95, 0.3]) / np.hypot(0.95, 0.3)
    assert off @ n == pytest.approx((np.hypot(0.95, 0.3) - HEADWAY_A_M) / HEADWAY_B_S)
    assert off[1] < 0


def test_speed_falls_with_density_in_the_corridor(net: SocialPECNet) -> None:
    def run(rho: float) -> CorridorResult:
        return corridor_run(
            rho, net=net, length_m=8.0, width_m=2.5, measure_m=4.0, warmup_s=2.4, measure_s=3.2
        )

    sparse, dense = run(0.3), run(2.5)
    assert dense.measured_density > 4 * sparse.measured_density
    # Against each crowd's own preferred pace: a handful of walkers draws far from the mean speed.
    # ORCA alone lets a walker follow at any spacing (the dense crowd kept about 80 % of its pace);
    # the headway relation allows 0.23 m/s at 0.6 m, so the dense crowd loses far more of it.
    assert dense.speed_m_s / dense.pref_speed_m_s < sparse.speed_m_s / sparse.pref_speed_m_s - 0.3
    assert dense.max_overlap_m < 0.01  # the crowd keeps out of the walls itself


@functools.cache
def _small_room(width_m: float) -> BottleneckResult:
    return bottleneck_run(width_m, net=SocialPEC.load(fold="all").net, n_peds=24, room_m=(4.0, 4.0))


@pytest.mark.xdist_group("small-room-bottleneck")
def test_flow_rises_with_bottleneck_width() -> None:
    narrow, wide = _small_room(0.8), _small_room(2.0)
    assert narrow.passed == wide.passed == 24
    assert max(narrow.max_overlap_m, wide.max_overlap_m) < 0.01
    assert wide.flow_per_s > 1.3 * narrow.flow_per_s
    assert narrow.specific_flow < 4.0
    # Only those inside the opening are timed, walking; one lane through 0.8 m, so successive
    # passers are at least two bodies apart less the squeeze strangers allow.
    assert 0.1 < narrow.opening_speed_m_s < 2.0
    assert narrow.passage_spacing_m >= 2 * 0.3 + AvoidanceParams().gap_m
    assert narrow.passage_spacing_m == pytest.approx(narrow.opening_speed_m_s / narrow.flow_per_s)


@pytest.mark.xdist_group("small-room-bottleneck")
@pytest.mark.xfail(
    strict=True,
    reason="issue 33: 0.18 ped/(m s) at seed 0 (0.22-0.44 at seeds 1-11) against Seyfried et al.'s 1.9; "
    "docs/results/pedestrian-dynamics.md reports the miss",
)
def test_a_narrow_opening_passes_at_least_a_quarter_of_the_published_specific_flow() -> None:
    assert _small_room(0.8).specific_flow > 0.5


def test_a_single_file_door_is_found_from_the_walls() -> None:
    door = doorway_scenario(1.0).obstacle_map
    across = passage_width(door, np.array([[0.0, 0.0], [0.0, 0.3], [-1.5, 0.0], [-3.0, 1.5]]))
    assert across[:2] == pytest.approx([1.0, 1.0])  # in the door: its width
    assert (across[2:] > 1.2).all()  # before it and beside a hallway wall: room for two abreast
    assert passage_width(doorway_scenario(1.6).obstacle_map, np.zeros((1, 2)))[0] == pytest.approx(1.6)


def test_the_farther_walker_waits_outside_a_single_file_door() -> None:
    door = doorway_scenario(1.0).obstacle_map
    # West walker 1.75 m before the door heading east; east walker 0.5 m before it heading west.
    pos = np.array([[-1.75, 0.0], [0.6, 0.0]])
    v = np.array([[1.2, 0.0], [-1.2, 0.0]])
    out = yield_at_passages(door, pos, v, pos, v, np.arange(2), 0.3)
    assert out[1] == pytest.approx(v[1])  # nearer: goes
    assert np.linalg.norm(out[0]) < 0.6  # farther: slows to wait 1.2 m before the door
    # Through a door wide enough for two abreast nobody waits.
    wide = doorway_scenario(1.6).obstacle_map
    assert yield_at_passages(wide, pos, v, pos, v, np.arange(2), 0.3) == pytest.approx(v)


def test_counter_flow_through_a_single_file_door_resolves(net: SocialPECNet) -> None:
    r = doorway_run(1.0, net=net, per_side=4, time_limit_s=40.0)
    assert r.reached >= 0.75 * r.n_peds  # both sides pushing in at once jams the door
    assert r.max_overlap_m < 0.01
