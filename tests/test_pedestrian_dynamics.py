"""The simulated crowd in the two laboratory settings of simcrowd.simulation.crowd.dynamics, at the
smallest sizes that still show the relations: the reactive crowd with the shipped weights."""

from __future__ import annotations

import numpy as np
import pytest

from simcrowd.core.errors import ConfigError
from simcrowd.prediction.predictors.registry import SocialPEC
from simcrowd.prediction.predictors.social_pec import SocialPECNet
from simcrowd.simulation.crowd.dynamics import (
    CorridorResult,
    bottleneck_run,
    bottleneck_scenario,
    corridor_run,
    corridor_scenario,
    weidmann_speed,
)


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


def test_speed_falls_with_density_in_the_corridor(net: SocialPECNet) -> None:
    def run(rho: float) -> CorridorResult:
        return corridor_run(
            rho, net=net, length_m=8.0, width_m=2.5, measure_m=4.0, warmup_s=2.4, measure_s=3.2
        )

    sparse, dense = run(0.3), run(2.5)
    assert dense.measured_density > 4 * sparse.measured_density
    # Against each crowd's own preferred pace: a handful of walkers draws far from the mean speed.
    assert dense.speed_m_s / dense.pref_speed_m_s < sparse.speed_m_s / sparse.pref_speed_m_s - 0.1
    assert dense.wall_push_m < 0.05  # the walls keep them in without dragging them back far


def test_flow_rises_with_bottleneck_width(net: SocialPECNet) -> None:
    narrow = bottleneck_run(0.8, net=net, n_peds=24, room_m=(4.0, 4.0))
    wide = bottleneck_run(2.0, net=net, n_peds=24, room_m=(4.0, 4.0))
    assert narrow.passed == wide.passed == 24
    assert wide.flow_per_s > 1.3 * narrow.flow_per_s
    assert 0.5 < narrow.specific_flow < 4.0
