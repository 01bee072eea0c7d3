"""Encounter measures on hand-made tracks: head-on passes, crossings of a robot's path, herding."""

import numpy as np

from simcrowd.core.timebase import DT_S
from simcrowd.simulation.encounters import crossings, head_on_closest, herded

K = 30


def _line(start: tuple[float, float], vel: tuple[float, float], n: int = K) -> np.ndarray:
    return np.asarray(start) + np.arange(n)[:, None] * DT_S * np.asarray(vel)


def test_head_on_walkers_are_measured_at_their_closest() -> None:
    a = _line((-6.0, 0.0), (1.2, 0.0))
    b = _line((6.0, 0.2), (-1.2, 0.0))
    b[6:, 1] += np.minimum(np.arange(1, K - 5), 4) * 0.2  # b steps aside, to 1.0 m
    closest = head_on_closest(np.stack([a, b], axis=1))
    # On the ticks: 1.0 m aside, at most half a tick's 0.96 m closing apart along the way.
    assert len(closest) == 1 and 1.0 - 1e-9 <= closest[0] <= np.hypot(1.0, 0.48) + 1e-9
    # Walking the same way is no head-on encounter, nor is a pass already 1 m wide.
    assert len(head_on_closest(np.stack([a, a + np.array([0.0, 0.3])], axis=1))) == 0
    assert len(head_on_closest(np.stack([a, _line((6.0, 1.0), (-1.2, 0.0))], axis=1))) == 0


def test_a_head_on_encounter_whose_end_is_not_seen_is_left_out() -> None:
    a = _line((-6.0, 0.0), (1.2, 0.0))
    b = _line((6.0, 0.2), (-1.2, 0.0))
    # The data ends (b's track, or the whole simulation) 2.4 m before they meet: their last seen
    # distance is no closest distance.
    cut = np.stack([a, b], axis=1)
    cut[10:, 1] = np.nan
    assert len(head_on_closest(cut)) == 0
    assert len(head_on_closest(np.stack([a, b], axis=1)[:10])) == 0
    # Leaving right after passing each other still shows how close they came.
    passed = np.stack([a, b], axis=1)
    passed[14:, 1] = np.nan  # they pass between ticks 12 and 13
    closest = head_on_closest(passed)
    assert len(closest) == 1 and closest[0] < 0.6


def test_herded_counts_forward_travel_beyond_the_robot_free_path_in_front() -> None:
    robot = _line((0.0, 0.0), (1.0, 0.0))
    free = _line((2.0, 0.0), (0.0, 0.0))  # someone standing 2 m ahead, robot-free
    pushed = _line((2.0, 0.0), (1.0, 0.0))  # walked 1 m/s ahead of the robot instead
    aside = free + np.minimum(np.arange(K), 5)[:, None] * [0.0, 0.3]  # stepped 1.5 m aside
    ped = np.stack([pushed, aside], axis=1)
    np.testing.assert_array_equal(herded(ped, np.stack([free, free], axis=1), robot, 0.6), [True, False])
    # Walking toward the robot and slowing down is giving way, not being herded.
    toward = _line((6.0, 0.0), (-1.2, 0.0))
    slowed = _line((6.0, 0.0), (-0.3, 0.0))
    assert not herded(slowed[:, None], toward[:, None], robot, 0.6).any()
    # Walking away ahead of the robot faster than it goes is one's own pace, even where the
    # robot-free copy was slowed in a jam (1.4 m/s against 1.8, still faster than the robot's 1):
    # the robot carries no one farther than it goes itself. (Crediting the whole 0.16 m a tick
    # over the five ticks in front counted 0.8 m.)
    away = _line((1.0, 0.0), (1.8, 0.0))
    jammed = _line((1.0, 0.0), (1.4, 0.0))
    assert not herded(away[:, None], jammed[:, None], robot, 0.6).any()
    # A robot standing still herds no one, whatever happens ahead of it.
    still = np.zeros((K, 2))
    assert not herded(pushed[:, None], free[:, None], still, 0.6).any()


def test_crossings_say_who_passed_behind_the_robot() -> None:
    robot = _line((-5.0, 0.0), (1.0, 0.0))
    # On a collision course across its path: one waits for it and passes behind, one hurries ahead.
    late = np.concatenate([_line((0.0, -4.0), (0.0, 1.0), 8), _line((0.0, -0.8), (0.0, 0.0), 10)])
    late = np.concatenate([late, _line((0.0, -0.8), (0.0, 1.0), K - len(late))])
    early = np.concatenate([_line((0.0, -4.0), (0.0, 0.8), 4), _line((0.0, -2.72), (0.0, 2.0), K - 4)])
    n, behind = crossings(np.stack([late, early], axis=1), robot, 0.6)
    assert (n, behind) == (2, 1)
    # Walking alongside is no crossing.
    assert crossings(_line((-5.0, 2.0), (1.0, 0.0))[:, None], robot, 0.6) == (0, 0)


def test_a_robot_parked_at_its_goal_keeps_its_line_of_travel() -> None:
    # The robot drives 4 m and parks; a walker on a collision course stops short of its line.
    robot = np.concatenate([_line((-4.0, 0.0), (1.0, 0.0), 11), np.zeros((K - 11, 2))])
    stops = np.concatenate([_line((0.0, -4.0), (0.0, 1.0), 7), _line((0.0, -1.6), (0.0, 0.0), K - 7)])
    assert crossings(stops[:, None], robot, 0.6) == (0, 0)  # it never crossed: not counted
