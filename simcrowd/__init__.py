"""simcrowd: simulation-in-the-loop evaluation of robots navigating among people.

The public surface: scenarios, running an episode, the planners and predictors with their
registries (open to plugins: ``register_planner``, ``register_predictor``, entry points,
``package.module:attr``) and conformance checks, the data types that flow between them, the
metrics' keys and the errors. Everything else is internal and may move; it stays importable from
its module in the subsystem that holds it (``simcrowd.simulation.crowd``,
``simcrowd.simulation.world``, ``simcrowd.prediction.predictors.social_pec``, ...).

Names are imported on first use (PEP 562), so ``import simcrowd`` and the command line start without
torch, MuJoCo, casadi or OSQP; ``from simcrowd import run_episode`` pays for what it needs.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

# First, before gymnasium below loads numpy: importing it pins the numeric libraries' kernels to
# AVX2, for the same floats on every host (simcrowd/core/kernels.py).
from simcrowd.core import kernels as _kernels  # noqa: F401  # isort: split

__version__ = "0.1.0"

# Gymnasium ids simcrowd/<scenario>-v0 and simcrowd/Scenario-v0: entry-point strings only, so this
# imports neither torch nor MuJoCo; without gymnasium it registers nothing.
from simcrowd.tooling.gym import register_envs as _register_envs

_register_envs()

# Public name -> the module that defines it.
_LAZY: dict[str, str] = {
    # scenarios and episodes
    "Scenario": "simcrowd.simulation.scenario",
    "list_scenarios": "simcrowd.simulation.scenario",
    "load_scenario": "simcrowd.simulation.scenario",
    "read_scenario": "simcrowd.simulation.scenario",
    "EpisodeResult": "simcrowd.simulation.episode",
    "episode_planner": "simcrowd.simulation.factories",
    "episode_predictor": "simcrowd.simulation.factories",
    "run_episode": "simcrowd.simulation.episode",
    "METRICS": "simcrowd.simulation.metrics",
    "episode_metrics": "simcrowd.simulation.metrics",
    "format_metrics": "simcrowd.simulation.metrics",
    # planners
    "PLANNERS": "simcrowd.simulation.planners",
    "GoToGoal": "simcrowd.simulation.planners",
    "PlannerConformanceError": "simcrowd.simulation.planners",
    "StandStill": "simcrowd.simulation.planners",
    "StopAndWait": "simcrowd.simulation.planners",
    "check_planner": "simcrowd.simulation.planners",
    "make_planner": "simcrowd.simulation.planners",
    "register_planner": "simcrowd.simulation.planners",
    # predictors
    "PREDICTORS": "simcrowd.prediction.predictors.registry",
    "SocialPEC": "simcrowd.prediction.predictors.registry",
    "make_predictor": "simcrowd.prediction.predictors.registry",
    "register_predictor": "simcrowd.prediction.predictors.registry",
    "ConstantVelocity": "simcrowd.prediction.predictors.baselines",
    "ConformanceError": "simcrowd.prediction.predictors.conformance",
    "check_predictor": "simcrowd.prediction.predictors.conformance",
    # the robot a planner is made for
    "DIFF_DRIVE": "simcrowd.simulation.robots",
    "DiffDriveParams": "simcrowd.simulation.robots",
    "make_robot": "simcrowd.simulation.robots",
    # the types and protocols
    "EpisodeLog": "simcrowd.core.types",
    "Forecast": "simcrowd.core.types",
    "History": "simcrowd.core.types",
    "Observation": "simcrowd.core.types",
    "Obstacle": "simcrowd.core.obstacles",
    "ObstacleMap": "simcrowd.core.obstacles",
    "Roadmap": "simcrowd.core.roadmap",
    "PlanResult": "simcrowd.core.types",
    "PlanStatus": "simcrowd.core.types",
    "Planner": "simcrowd.core.interfaces",
    "Predictor": "simcrowd.core.interfaces",
    # errors
    "ConfigError": "simcrowd.core.errors",
    "DataError": "simcrowd.core.errors",
    "ScenarioError": "simcrowd.core.errors",
    "SimCrowdError": "simcrowd.core.errors",
    "UnknownNameError": "simcrowd.core.errors",
}

# The same names as _LAZY (tests/test_public_api.py checks it), spelt out for linters.
__all__ = [
    "DIFF_DRIVE",
    "METRICS",
    "PLANNERS",
    "PREDICTORS",
    "ConfigError",
    "ConformanceError",
    "ConstantVelocity",
    "DataError",
    "DiffDriveParams",
    "EpisodeLog",
    "EpisodeResult",
    "Forecast",
    "GoToGoal",
    "History",
    "Observation",
    "Obstacle",
    "ObstacleMap",
    "PlanResult",
    "PlanStatus",
    "Planner",
    "PlannerConformanceError",
    "Predictor",
    "Roadmap",
    "Scenario",
    "ScenarioError",
    "SimCrowdError",
    "SocialPEC",
    "StandStill",
    "StopAndWait",
    "UnknownNameError",
    "__version__",
    "check_planner",
    "check_predictor",
    "episode_metrics",
    "episode_planner",
    "episode_predictor",
    "format_metrics",
    "list_scenarios",
    "load_scenario",
    "make_planner",
    "make_predictor",
    "make_robot",
    "read_scenario",
    "register_planner",
    "register_predictor",
    "run_episode",
]


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'simcrowd' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value  # once: later lookups skip this function
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *__all__})


if TYPE_CHECKING:  # the same names, eagerly, for type checkers and editors
    from simcrowd.core.errors import ConfigError, DataError, ScenarioError, SimCrowdError, UnknownNameError
    from simcrowd.core.interfaces import Planner, Predictor
    from simcrowd.core.obstacles import Obstacle, ObstacleMap
    from simcrowd.core.roadmap import Roadmap
    from simcrowd.core.types import EpisodeLog, Forecast, History, Observation, PlanResult, PlanStatus
    from simcrowd.prediction.predictors.baselines import ConstantVelocity
    from simcrowd.prediction.predictors.conformance import ConformanceError, check_predictor
    from simcrowd.prediction.predictors.registry import (
        PREDICTORS,
        SocialPEC,
        make_predictor,
        register_predictor,
    )
    from simcrowd.simulation.episode import EpisodeResult, run_episode
    from simcrowd.simulation.factories import episode_planner, episode_predictor
    from simcrowd.simulation.metrics import METRICS, episode_metrics, format_metrics
    from simcrowd.simulation.planners import (
        PLANNERS,
        GoToGoal,
        PlannerConformanceError,
        StandStill,
        StopAndWait,
        check_planner,
        make_planner,
        register_planner,
    )
    from simcrowd.simulation.robots import DIFF_DRIVE, DiffDriveParams, make_robot
    from simcrowd.simulation.scenario import Scenario, list_scenarios, load_scenario, read_scenario
