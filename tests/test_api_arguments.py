"""The Python API refuses wrong arguments in its own words: one ConfigError line naming the entry
point, the argument and what it takes; numpy integers are accepted where an integer is."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from simcrowd import PlanResult, PlanStatus, episode_planner, episode_predictor, load_scenario, run_episode
from simcrowd.core.errors import ConfigError
from simcrowd.simulation.episode import Episode
from simcrowd.simulation.planners import make_planner
from simcrowd.simulation.robots.diff_drive import make_robot

SC = load_scenario("circle-5")
SHORT = SC.__class__(**{**SC.__dict__, "time_limit_s": 1.0})  # a second of simulated time


def one_line(e: pytest.ExceptionInfo[BaseException]) -> str:
    assert isinstance(e.value, ConfigError) and "\n" not in str(e.value)
    return str(e.value)


@pytest.mark.parametrize(
    ("args", "match"),
    [
        (("circle-5", "P", "C"), r"^run_episode: scenario: expected a Scenario .*found str 'circle-5'$"),
        ((SHORT, "orca", "C"), r"^run_episode: planner: expected a planner object, found str 'orca'; "
                               r"for a registered name use episode_planner\('orca', scenario\)$"),
        ((SHORT, "P", "cv"), r"^run_episode: predictor: expected a predictor object .*found str 'cv'; "
                             r"for a registered name use episode_predictor\('cv', scenario\)$"),
        ((SHORT, object(), "C"),
         r"^run_episode: planner: .* without name, uses_forecast, reset\(\), plan\(\)$"),
    ],
)  # fmt: skip
def test_run_episode_refuses_names_where_objects_go(args: tuple[Any, ...], match: str) -> None:
    real = {"P": episode_planner("go-to-goal", SHORT), "C": episode_predictor("cv", SHORT)}
    with pytest.raises(ConfigError, match=match) as e:
        run_episode(*(real.get(a, a) if isinstance(a, str) else a for a in args), seed=0)  # type: ignore[arg-type]
    one_line(e)


@pytest.mark.parametrize("seed", ["3", -1, 1.5, True, 2**63])
def test_bad_seeds_are_refused(seed: object) -> None:
    p, c = episode_planner("go-to-goal", SHORT), episode_predictor("cv", SHORT)
    with pytest.raises(ConfigError, match=r"seed: expected a whole number from 0 to 2\*\*63 - 1, found") as e:
        run_episode(SHORT, p, c, seed=seed)  # type: ignore[arg-type]
    assert one_line(e).startswith("run_episode: seed:")
    with pytest.raises(ConfigError, match=r"^Episode: seed: expected a whole number"):
        Episode(SHORT, c, seed=seed)  # type: ignore[arg-type]


def test_a_numpy_seed_is_an_integer_seed() -> None:
    p, c = episode_planner("go-to-goal", SHORT), episode_predictor("cv", SHORT)
    a = run_episode(SHORT, p, c, seed=np.int64(3))  # type: ignore[arg-type]
    b = run_episode(SHORT, episode_planner("go-to-goal", SHORT), c, seed=3)
    assert type(a.seed) is int and a.seed == 3
    assert a.metrics["path_length_m"] == b.metrics["path_length_m"]


def test_episode_refuses_a_name_for_the_scenario_or_predictor() -> None:
    with pytest.raises(ConfigError, match=r"^Episode: scenario: expected a Scenario"):
        Episode("circle-5", None)  # type: ignore[arg-type]
    with pytest.raises(
        ConfigError, match=r"^Episode: predictor: expected a predictor object .*found str 'cv'"
    ):
        Episode(SHORT, "cv")  # type: ignore[arg-type]


class NoPlan:
    name, uses_forecast, n_samples = "returns-none", False, 0

    def reset(self, *, goal: Any, rng: Any) -> None:
        pass

    def plan(self, obs: Any, forecast: Any) -> Any:
        return None


def test_a_planner_that_returns_no_plan_result_is_named() -> None:
    expected = r"^run_episode: planner 'returns-none': plan\(\) returned NoneType None, expected a PlanResult"
    with pytest.raises(ConfigError, match=expected) as e:
        run_episode(SHORT, NoPlan(), episode_predictor("cv", SHORT), seed=0)
    one_line(e)
    ep = Episode(SHORT, None)
    assert ep.next_observation() is not None
    with pytest.raises(
        ConfigError, match=r"^Episode.apply: plan: expected a PlanResult .*found tuple \(0\.5, 0\.0\)"
    ):
        ep.apply((0.5, 0.0), None)  # type: ignore[arg-type]
    ep.apply(PlanResult(PlanStatus.SOLVED, np.array([0.5, 0.0])), None)  # the episode goes on


def test_make_planner_checks_robot_and_period_and_takes_numpy_integers() -> None:
    robot = make_robot("diff-drive")
    expected = r"^make_planner: robot: expected the robot's parameters .*found str 'diff-drive'$"
    with pytest.raises(ConfigError, match=expected):
        make_planner("go-to-goal", robot="diff-drive", control_dt_s=0.1)  # type: ignore[arg-type]
    for dt in (0, -0.1, "0.1", float("nan"), True):
        with pytest.raises(ConfigError, match=r"^make_planner: control_dt_s: expected a positive number"):
            make_planner("go-to-goal", robot=robot, control_dt_s=dt)  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match=r"^make_planner: name: expected a planner's name \(str\), found"):
        make_planner(None, robot=robot, control_dt_s=0.1)  # type: ignore[arg-type]
    mpc = make_planner("mpc", robot=robot, control_dt_s=np.float64(0.1), horizon=np.int64(30))
    assert mpc.config.horizon == 30 and type(mpc.config.horizon) is int  # type: ignore[attr-defined]
    with pytest.raises(ConfigError, match=r"^mpc: horizon: expected"):
        make_planner("mpc", robot=robot, control_dt_s=0.1, horizon=np.float64(30.5))


def test_episode_planner_and_predictor_check_their_arguments() -> None:
    with pytest.raises(ConfigError, match=r"^episode_planner: scenario: expected a Scenario .*found str"):
        episode_planner("orca", "circle-5")  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match=r"^episode_predictor: name: expected a predictor's name \(str\)"):
        episode_predictor(3, SHORT)  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match=r"^episode_planner: name: expected a planner's name \(str\)"):
        episode_planner(None, SHORT)  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"reward": "crowdnav"},
         r"reward: expected None \(CrowdNav's reward\) or a function .*found str 'crowdnav'"),
        ({"k": "4"}, r"k: expected a positive number of pedestrian slots, found str '4'"),
        ({"k": 0}, r"k: expected a positive number"),
        ({"predictor": 3}, r"predictor: expected None, a predictor's name or a predictor object"),
        ({"terminate_on_collision": "yes"}, r"terminate_on_collision: expected True or False"),
        ({"time_limit_s": "10"}, r"time_limit_s: expected None or a positive number of seconds"),
        ({"render_size_px": 2.5}, r"render_size_px: expected a whole number of pixels"),
    ],
)  # fmt: skip
def test_the_gym_env_refuses_bad_arguments_at_construction(kwargs: dict[str, Any], match: str) -> None:
    pytest.importorskip("gymnasium")
    from simcrowd.tooling.gym.env import SimcrowdEnv

    with pytest.raises(ConfigError, match=rf"^simcrowd env: {match}") as e:
        SimcrowdEnv("circle-5", **kwargs)
    one_line(e)


def test_the_gym_env_takes_numpy_integers() -> None:
    pytest.importorskip("gymnasium")
    from simcrowd.tooling.gym.env import SimcrowdEnv

    env = SimcrowdEnv("circle-5", predictor="cv", k=np.int64(3), time_limit_s=1.0)  # type: ignore[arg-type]
    assert env.observation_space["peds"].shape[0] == 3  # type: ignore[index]
    env.close()
