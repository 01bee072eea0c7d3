"""The shared time base: grid interpolation, whole physics steps, the angle wrap."""

from __future__ import annotations

import math

import numpy as np
import pytest

from simcrowd.core.timebase import interp_uniform, whole_steps
from simcrowd.simulation.robots.diff_drive import wrap_angle


def test_interp_uniform_is_the_formula_the_planners_used() -> None:
    """Bit for bit what the baselines and the MPC wrote inline: clip to the grid, the last point as
    the end of the last interval."""
    rng = np.random.default_rng(0)
    fm = rng.normal(size=(3, 13, 2))  # a forecast with the present prepended: H = 12
    u = np.array([0.0, 0.3, 1.0, 5.5, 11.99, 12.0, 14.0, -1.0])
    c = np.clip(u, 0, 12)
    lo = np.minimum(np.floor(c).astype(np.int64), 11)
    f = (c - lo)[None, :, None]
    assert np.array_equal(interp_uniform(fm, u, axis=1), (1 - f) * fm[:, lo] + f * fm[:, lo + 1])
    cov = rng.normal(size=(3, 13, 2, 2))
    got = interp_uniform(cov, u, axis=1)
    assert got.shape == (3, len(u), 2, 2)
    assert np.array_equal(got[:, 1], 0.7 * cov[:, 0] + 0.3 * cov[:, 1])
    assert np.array_equal(interp_uniform(np.array([[1.0, 2.0]]), np.array([0.5, 3.0]), axis=1), [[1.5, 2.0]])
    assert np.array_equal(interp_uniform(np.array([[4.0]]), np.array([0.0, 2.0]), axis=1), [[4.0, 4.0]])


@pytest.mark.parametrize(
    ("period", "dt", "n"),
    [(0.4, 0.002, 200), (0.1, 0.002, 50), (0.4, 0.4, 1), (0.1, 0.003, None), (0.001, 0.002, None)],
)
def test_whole_steps(period: float, dt: float, n: int | None) -> None:
    assert whole_steps(period, dt) == n


def test_wrap_angle_keeps_floats_floats_and_arrays_arrays() -> None:
    assert type(wrap_angle(3 * math.pi / 2)) is float
    assert wrap_angle(3 * math.pi / 2) == pytest.approx(-math.pi / 2)
    a = wrap_angle(np.array([math.pi, -math.pi, 7.0]))
    assert isinstance(a, np.ndarray) and np.allclose(a, [-math.pi, -math.pi, 7.0 - 2 * math.pi])
