"""simcrowd: simulation-in-the-loop evaluation of robots navigating among people.

The public surface: scenarios, running an episode, the planners and predictors with their
registries (open to plugins: ``register_planner``, ``register_predictor``, entry points,
``package.module:attr``) and conformance checks, the data types that flow between them, the
metrics' keys and the errors. Everything else is internal and may move; it stays importable from its module
(``simcrowd.crowd``, ``simcrowd.world``, ``simcrowd.predictors.social_pec``, ...).

Names are imported on first use (PEP 562), so ``import simcrowd`` and the command line start without
torch, MuJoCo, casadi or OSQP; ``from simcrowd import run_episode`` pays for what it needs.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

# First, before gymnasium below loads numpy: importing it pins the numeric libraries' kernels to
# AVX2, for the same floats on every host (simcrowd/kernels.py).
from simcrowd import kernels as _kernels  # noqa: F401  # isort: split

__version__ = "0.1.0"

# Gymnasium ids simcrowd/<scenario>-v0 and simcrowd/Scenario-v0: entry-point strings only, so this
# imports neither torch nor MuJoCo; without gymnasium it registers nothing.
from simcrowd.gym import register_envs as _register_envs

_register_envs()

# Public name -> the module that defines it.
_LAZY: dict[str, str] = {
    # scenarios and episodes
    "Scenario": "simcrowd.scenario",
    "list_scenarios": "simcrowd.scenario",
    "load_scenario": "simcrowd.scenario",
    "read_scenario": "simcrowd.scenario",
    "EpisodeResult": "simcrowd.episode",
    "episode_planner": "simcrowd.factories",
    "episode_predictor": "simcrowd.factories",
    "run_episode": "simcrowd.episode",
    "METRICS": "simcrowd.metrics",
    "episode_metrics": "simcrowd.metrics",
    "format_metrics": "simcrowd.metrics",
    # planners
    "PLANNERS": "simcrowd.planners",
    "GoToGoal": "simcrowd.planners",
    "PlannerConformanceError": "simcrowd.planners",
    "StandStill": "simcrowd.planners",
    "StopAndWait": "simcrowd.planners",
    "check_planner": "simcrowd.planners",
    "make_planner": "simcrowd.planners",
    "register_planner": "simcrowd.planners",
    # predictors
    "PREDICTORS": "simcrowd.predictors.registry",
    "SocialPEC": "simcrowd.predictors.registry",
    "make_predictor": "simcrowd.predictors.registry",
    "register_predictor": "simcrowd.predictors.registry",
    "ConstantVelocity": "simcrowd.predictors.baselines",
    "ConformanceError": "simcrowd.predictors.conformance",
    "check_predictor": "simcrowd.predictors.conformance",
    # the robot a planner is made for
    "DIFF_DRIVE": "simcrowd.robots",
    "DiffDriveParams": "simcrowd.robots",
    "make_robot": "simcrowd.robots",
    # the types and protocols
    "EpisodeLog": "simcrowd.types",
    "Forecast": "simcrowd.types",
    "History": "simcrowd.types",
    "Observation": "simcrowd.types",
    "PlanResult": "simcrowd.types",
    "PlanStatus": "simcrowd.types",
    "Planner": "simcrowd.interfaces",
    "Predictor": "simcrowd.interfaces",
    # errors
    "ConfigError": "simcrowd.errors",
    "DataError": "simcrowd.errors",
    "ScenarioError": "simcrowd.errors",
    "SimCrowdError": "simcrowd.errors",
    "UnknownNameError": "simcrowd.errors",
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
    "PlanResult",
    "PlanStatus",
    "Planner",
    "PlannerConformanceError",
    "Predictor",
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
    from simcrowd.episode import EpisodeResult, run_episode
    from simcrowd.errors import ConfigError, DataError, ScenarioError, SimCrowdError, UnknownNameError
    from simcrowd.factories import episode_planner, episode_predictor
    from simcrowd.interfaces import Planner, Predictor
    from simcrowd.metrics import METRICS, episode_metrics, format_metrics
    from simcrowd.planners import (
        PLANNERS,
        GoToGoal,
        PlannerConformanceError,
        StandStill,
        StopAndWait,
        check_planner,
        make_planner,
        register_planner,
    )
    from simcrowd.predictors.baselines import ConstantVelocity
    from simcrowd.predictors.conformance import ConformanceError, check_predictor
    from simcrowd.predictors.registry import PREDICTORS, SocialPEC, make_predictor, register_predictor
    from simcrowd.robots import DIFF_DRIVE, DiffDriveParams, make_robot
    from simcrowd.scenario import Scenario, list_scenarios, load_scenario, read_scenario
    from simcrowd.types import EpisodeLog, Forecast, History, Observation, PlanResult, PlanStatus
