from pathlib import Path

import numpy as np
import pytest

from simcrowd.core.errors import ConfigError, UnknownNameError
from simcrowd.simulation.scenario import (
    DEFAULT_SCENARIO,
    list_scenarios,
    load_scenario,
    read_scenario,
    scenario_names,
)

GOOD = """
description = "test"
tags = ["t"]
time_limit_s = 20.0

[robot]
start = [-5.0, 0.0]
goal = [5.0, 0.0]

[pedestrians]
source = "social-pec"

[pedestrians.spawn]
kind = "circle"
count = 4
"""


def write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "s.toml"
    p.write_text(text)
    return p


def test_every_shipped_scenario_loads_and_the_default_is_synthetic() -> None:
    names = scenario_names()
    assert DEFAULT_SCENARIO in names
    for s in list_scenarios():  # the examples and the benchmark suite
        assert (s.name in names) != ("suite" in s.tags) and s.tags and s.description
    default = load_scenario(DEFAULT_SCENARIO)
    assert not default.uses_data and default.crowd.source == "social-pec"
    assert {"circle-5", "circle-10", "circle-20", "corridor"} <= set(names)
    assert all("circle" in s.tags for s in list_scenarios("circle"))


def test_a_good_file_round_trips(tmp_path: Path) -> None:
    s = read_scenario(write(tmp_path, GOOD))
    assert s.name == "s" and s.robot.goal == (5.0, 0.0) and s.crowd.spawn is not None
    assert s.crowd.spawn.count == 4 and s.control_rate_hz == 10.0
    assert s.crowd.model == "reactive" and s.crowd.robot_awareness == 0.5  # the defaults
    s = read_scenario(
        write(tmp_path, GOOD.replace("[pedestrians]", '[pedestrians]\nmodel = "orca"\nrobot_awareness = 1'))
    )
    assert s.crowd.model == "orca" and s.crowd.robot_awareness == 1.0


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (("count = 4", "count = -1"), r"'pedestrians.spawn.count': expected an integer from 1 to 500"),
        (("count = 4", "count = 2000"), r"'pedestrians.spawn.count': expected an integer from 1 to 500"),
        (
            ("count = 4", "count = 4\nspeed_m_s = 100"),
            r"'pedestrians.spawn.speed_m_s': expected a number in \[0.3, 2\]",
        ),
        (("count = 4", "count = 4.5"), r"'pedestrians.spawn.count': expected an integer"),
        (('kind = "circle"', 'kind = "circel"'), r"did you mean 'circle'"),
        (('source = "social-pec"', 'source = "socialpec"'), r"did you mean 'social-pec'"),
        (  # a key the chosen spawn kind never reads: refused, not ignored
            ("count = 4", "count = 4\nlength_m = 12.0"),
            r"'pedestrians.spawn.length_m': a circle spawn does not use it \(its own keys: center, radius_m",
        ),
        (
            ('kind = "circle"', 'kind = "groups"\ncenter = [1.0, 1.0]'),
            r"'pedestrians.spawn.center': a groups spawn does not use it",
        ),
        (
            ('source = "social-pec"', 'source = "social-pec"\nsampling = "mean"\nnoise_scale = 2.0'),
            r"'pedestrians.noise_scale': only for sampling = 'sample'",
        ),
        (
            ('source = "social-pec"', 'source = "replay"\nscene = "biwi_eth"\nweights = "hotel"'),
            r"'pedestrians.weights': replayed pedestrians follow their recording",
        ),
        (("time_limit_s = 20.0", "time_limt_s = 20.0"), r"did you mean 'time_limit_s'"),
        (("goal = [5.0, 0.0]", 'goal = "far"'), r"'robot.goal': expected a point"),
        (("goal = [5.0, 0.0]", ""), r"missing key 'robot.goal'"),
        (("time_limit_s = 20.0", "time_limit_s = -3"), r"'time_limit_s': expected a number in \(0, 3600\]"),
        (("time_limit_s = 20.0", "time_limit_s = 1e9"), r"'time_limit_s': expected a number in \(0, 3600\]"),
        (  # an integer no float holds: refused as a number, its 401 digits cut short
            ("time_limit_s = 20.0", "time_limit_s = 1" + "0" * 400),
            r"'time_limit_s': expected a finite number, found 1000000000\d*\.\.\. \(401 characters\)$",
        ),
        (
            ("goal = [5.0, 0.0]", "goal = [1e12, 0.0]"),
            r"'robot.goal': expected a point \[x, y\] in metres, each within \+-10000, found \[1000",
        ),
        (
            ("time_limit_s = 20.0", "physics_dt_s = 0.1"),
            r"'physics_dt_s': expected a number in \[0.0001, 0.02\]",
        ),
        (
            ("time_limit_s = 20.0", "control_rate_hz = 7.0"),
            r"'control_rate_hz': the control period .* \(the diff-drive robot's 0.005 s step\)$",
        ),
        (
            ("time_limit_s = 20.0", "physics_dt_s = 0.017857142857142856\ncontrol_rate_hz = 8.0"),
            r"key 'physics_dt_s': the pedestrian tick \(0.4 s\) must be a whole number",
        ),
        (  # the step the file set is the key to change, though the control period is what misses it
            ("time_limit_s = 20.0", "physics_dt_s = 0.003"),
            r"key 'physics_dt_s': the control period \(0.1 s\) .* \(physics_dt_s = 0.003 s\)$",
        ),
        (
            ("goal = [5.0, 0.0]", "goal = [-5.0, 0.2]"),
            r"'robot.goal': 0.20 m from the start, within goal_tolerance_m",
        ),
        (
            ('source = "social-pec"', 'source = "social-pec"\nscene = "biwi_eth"'),
            r"synthetic spawn uses no recorded scene",
        ),
        (
            ('source = "social-pec"', 'source = "social-pec"\nhandover_distance_m = 1.0'),
            r"only for source = 'hand-over'",
        ),
        (("[pedestrians.spawn]", "[pedestrians.spawn\n"), r"not valid TOML"),
        (('source = "social-pec"', 'source = "replay"'), r"needs a recorded scene"),
        (
            ('source = "social-pec"', 'source = "social-pec"\nrobot_awareness = 1.5'),
            r"'pedestrians.robot_awareness': expected a number in \[0, 1\], found 1.5",
        ),
        (
            ('source = "social-pec"', 'source = "social-pec"\nrobot_awareness = "high"'),
            r"'pedestrians.robot_awareness': expected a finite number",
        ),
        (('source = "social-pec"', 'source = "social-pec"\nmodel = "reactiv"'), r"did you mean 'reactive'"),
        (
            ('source = "social-pec"', 'source = "replay"\nscene = "biwi_eth"\nmodel = "orca"'),
            r"'pedestrians.model': replayed pedestrians follow their recording",
        ),
    ],
)
def test_bad_files_name_the_file_and_key(tmp_path: Path, edit: tuple[str, str], message: str) -> None:
    p = write(tmp_path, GOOD.replace(*edit))
    with pytest.raises(ConfigError, match=message) as e:
        read_scenario(p)
    assert str(p) in str(e.value) and "\n" not in str(e.value)


def test_a_file_that_is_not_text_is_refused(tmp_path: Path) -> None:
    p = tmp_path / "s.toml"
    p.write_bytes(b"\xff\xfe" + GOOD.encode())
    with pytest.raises(ConfigError, match="not UTF-8"):
        read_scenario(p)


def test_goal_outside_explicit_bounds_is_refused(tmp_path: Path) -> None:
    p = write(tmp_path, GOOD + "\n[bounds]\nmin = [-6.0, -6.0]\nmax = [4.0, 6.0]\n")
    with pytest.raises(ConfigError, match=r"'robot.goal'.*outside the bounds"):
        read_scenario(p)


def test_unknown_scenario_suggests_the_closest_name() -> None:
    with pytest.raises(UnknownNameError, match="did you mean 'circle-10'"):
        load_scenario("circle-1O")
    with pytest.raises(ConfigError, match="scenario file not found"):
        load_scenario("nowhere/x.toml")


def test_every_shipped_synthetic_scenario_holds_its_people_at_any_seed() -> None:
    """The bounds check looks at where people walk from tick 0 on: a fast walker placed near the
    far end of the corridor has a straight history reaching past the entrance, which refused the
    corridor at 7 of 300 seeds (the Gymnasium env's random seeds found one)."""
    from simcrowd.simulation.prepare import prepare

    synthetic = [sc for sc in map(load_scenario, scenario_names()) if sc.crowd.scene is None]
    assert synthetic
    for sc in synthetic:
        for seed in range(300):
            prepare(sc, seed=seed)


def test_corridor_goals_stay_inside_the_corridor_at_any_seed() -> None:
    """A goal's jitter across the corridor once sent someone 0.12 m past its bounds (1 seed in 500,
    again found by the Gymnasium env's random seeds): goals are held to the walkable width."""
    from simcrowd.simulation.crowd.spawns import spawn_pedestrians

    sc = load_scenario("corridor")
    spec = sc.crowd.spawn
    assert spec is not None and spec.kind == "corridor" and spec.jitter_m > 0
    half_w = spec.width_m / 2 - 0.3
    robot = np.array(sc.robot.start), np.array(sc.robot.goal)
    ys = []
    for seed in range(3000):
        start, goal, _, _ = spawn_pedestrians(
            spec, robot_start=robot[0], robot_goal=robot[1], clearance_m=0.9, rng=np.random.default_rng(seed)
        )
        ys.append(np.abs(np.concatenate([start[:, 1], goal[:, 1]])))
    assert np.max(ys) <= half_w + 1e-12
    assert np.mean(np.concatenate(ys) > half_w - 0.05) > 0.01  # the jitter still reaches the edges


ROUTES = """
description = "routes"
tags = ["t"]
time_limit_s = 20.0

[robot]
start = [-8.0, 0.0]
goal = [8.0, 0.0]

[bounds]
min = [-10.5, -1.5]
max = [10.5, 1.5]

[pedestrians]
source = "social-pec"

[pedestrians.spawn]
kind = "routes"
count = 7
enter_over_s = 10.0

[[pedestrians.spawn.routes]]
from = [9.5, 0.0]
to = [-9.5, 0.0]
share = 2
spread_m = 1.6

[[pedestrians.spawn.routes]]
from = [-5.0, 0.5]
to = [9.5, 0.5]
share = 1

[[obstacles]]
kind = "wall"
points = [[-10.0, 1.3], [10.0, 1.3]]

[[obstacles]]
kind = "wall"
points = [[-10.0, -1.3], [10.0, -1.3]]
"""


def test_a_routes_spawn_splits_its_count_and_enters_at_each_start(tmp_path: Path) -> None:
    from simcrowd.simulation.crowd import PRE
    from simcrowd.simulation.prepare import prepare
    from simcrowd.simulation.scenario import route_counts

    sc = read_scenario(write(tmp_path, ROUTES))
    spawn = sc.crowd.spawn
    assert spawn is not None and spawn.kind == "routes" and spawn.count == 7
    assert route_counts(spawn) == (5, 2)  # 7 * 2/3 = 4.67 and 2.33: the larger remainder first
    assert (spawn.routes[0].start, spawn.routes[0].goal, spawn.routes[1].spread_m) == (
        (9.5, 0.0),
        (-9.5, 0.0),
        0.0,
    )
    for seed in range(5):
        _, crowd, _, _ = prepare(sc, seed=seed)
        first = crowd.known.argmax(axis=0)
        start = crowd.pos[first + PRE, np.arange(7)]
        np.testing.assert_allclose(start[:5, 0], 9.5)  # a route's spread lies across it
        assert np.abs(start[:5, 1]).max() <= 0.8 and np.ptp(start[:5, 1]) > 0
        np.testing.assert_allclose(start[5:], [[-5.0, 0.5]] * 2)
        np.testing.assert_allclose(crowd.goal[5:], [[9.5, 0.5]] * 2)
        assert (first <= round(10.0 / 0.4)).all()  # entering within enter_over_s
    by_count = (
        ROUTES.replace("count = 7\n", "").replace("share = 2", "count = 3").replace("share = 1", "count = 1")
    )
    counted = read_scenario(write(tmp_path, by_count)).crowd.spawn
    assert counted is not None and counted.count == 4 and route_counts(counted) == (3, 1)


def test_meeting_groups_walk_one_line_from_opposite_sides_and_meet_head_on(tmp_path: Path) -> None:
    from simcrowd.prediction.predictors.registry import SocialPEC
    from simcrowd.simulation.crowd.spawns import spawn_pedestrians
    from simcrowd.simulation.crowd.validation import robot_walk
    from simcrowd.simulation.encounters import head_on_closest
    from simcrowd.simulation.scenario import shipped_scenarios

    sc = load_scenario("meeting-groups")
    spawn = sc.crowd.spawn
    assert spawn is not None and spawn.meet and spawn.n_groups == 2
    robot_start, robot_goal = np.array(sc.robot.start), np.array(sc.robot.goal)
    start, goal, _, _ = spawn_pedestrians(
        spawn, robot_start=robot_start, robot_goal=robot_goal, clearance_m=0.9, rng=np.random.default_rng(0)
    )
    group = np.arange(spawn.count) % 2
    # Both groups on the line across the path's middle, from either side: they meet on it.
    x0, x1 = start[group == 0, 0].mean(), start[group == 1, 0].mean()
    assert abs(x0 - x1) < 0.2 and abs(x0) < 1.0
    assert (np.sign(start[group == 0, 1]) == -np.sign(start[group == 1, 1])).all()
    np.testing.assert_allclose(goal[:, 1], -start[:, 1], atol=0.3)
    # Walked out (the robot-free crowd of the validation's robot walk), they do meet head-on; on
    # lines of their own (crossing-groups) nobody does.
    net = SocialPEC.load(fold="all").net
    met = [len(head_on_closest(robot_walk(sc, seed=s, scene=None, net=net)[2])) for s in range(2)]
    assert min(met) >= 4
    crossing = load_scenario("crossing-groups")
    assert len(head_on_closest(robot_walk(crossing, seed=0, scene=None, net=net)[2])) == 0
    bad = shipped_scenarios()["meeting-groups"].read_text().replace("meet = true", 'meet = "yes"')
    with pytest.raises(ConfigError, match=r"'pedestrians\.spawn\.meet': expected true or false, found 'yes'"):
        read_scenario(write(tmp_path, bad))


R = r"'pedestrians\.spawn\.routes"  # the start of each route key in the messages


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (("share = 1\n", "share = 1\ncount = 2\n"), R + r"\[1\]\.share': give a route either share or count"),
        (("share = 1\n", ""), R + r"\[1\]\.share': give a route either share or count"),
        (("share = 1\n", "count = 2\n"), R + r"\[1\]': every route gives a share, or every route a count"),
        (("count = 7\n", ""), r"missing key 'pedestrians.spawn.count': routes with shares split it"),
        (("share = 2", "share = -1"), R + r"\[0\]\.share': expected a positive number"),
        (("spread_m = 1.6", "spread_m = -1"), R + r"\[0\]\.spread_m': expected a non-negative"),
        (("to = [9.5, 0.5]", "to = [-5.0, 0.9]"), R + r"\[1\]\.to': expected a point at least 1 m"),
        (("from = [9.5, 0.0]", "form = [9.5, 0.0]"), r"missing key " + R + r"\[0\]\.from' \(point\)"),
        (
            ("count = 7\n", "count = 7\njitter_m = 0.2\n"),
            r"'pedestrians.spawn.jitter_m': a routes spawn does not",
        ),
        (('kind = "routes"', 'kind = "corridor"'), R + r"': a corridor spawn does not use it"),
    ],
)
def test_bad_routes_name_the_route_and_key(tmp_path: Path, edit: tuple[str, str], message: str) -> None:
    text = ROUTES.replace(*edit)
    assert text != ROUTES  # the edit applies
    p = write(tmp_path, text)
    with pytest.raises(ConfigError, match=message) as e:
        read_scenario(p)
    assert str(p) in str(e.value) and "\n" not in str(e.value)


PILLAR = '[[obstacles]]\nkind = "circle"\ncenter = [-9.5, 0.0]\nradius_m = 0.3\n'  # on route 0's goal


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (  # a spread reaching into the wall: the face is 1.2 m off the axis, the radius 0.3 m
            ("spread_m = 1.6", "spread_m = 2.2"),
            r"key "
            + R
            + r"\[0\]': pedestrian \d+ (starts at|walks to) .* m from obstacles\[[01]\] \(wall\), "
            r"closer than the pedestrian radius \(0.3 m\)$",
        ),
        (  # goals around a pillar
            ("[[obstacles]]", PILLAR + "\n[[obstacles]]"),
            r"key "
            + R
            + r"\[0\]': pedestrian [0-4] walks to \[-9.5, .*\], -?0.\d\d m from obstacles\[0\] \(circle\)",
        ),
    ],
)
def test_a_spawn_into_an_obstacle_is_refused_before_the_episode(
    tmp_path: Path, edit: tuple[str, str], message: str
) -> None:
    from simcrowd.core.errors import ScenarioError
    from simcrowd.simulation.prepare import prepare

    p = write(tmp_path, ROUTES.replace(*edit))
    sc = read_scenario(p)  # the file is valid; where a seed puts its people is not
    with pytest.raises(ScenarioError, match=message) as e:
        for seed in range(20):
            prepare(sc, seed=seed)
    assert str(p) in str(e.value) and "\n" not in str(e.value)


def test_any_synthetic_spawn_is_checked_against_the_obstacles(tmp_path: Path) -> None:
    from simcrowd.core.errors import ScenarioError
    from simcrowd.simulation.prepare import prepare

    # A corridor spawn's walkers head for its ends, x = +-8: one end walled off.
    boxed = GOOD + '\n[[obstacles]]\nkind = "box"\ncenter = [8.0, 0.0]\nsize = [0.4, 6.0]\n'
    sc = read_scenario(write(tmp_path, boxed.replace('kind = "circle"', 'kind = "corridor"')))
    with pytest.raises(
        ScenarioError,
        match=r"key 'pedestrians.spawn': pedestrian \d walks to \[8.0, .*obstacles\[0\] \(box\)",
    ):
        prepare(sc, seed=0)
