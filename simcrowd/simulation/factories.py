"""Planners and predictors for an episode, by name: the registries' objects, made for the
scenario (its robot and control rate; the Social-PEC weights that never saw its scene)."""

from __future__ import annotations

import functools
from pathlib import Path

from simcrowd.core.errors import ConfigError
from simcrowd.core.interfaces import Planner, Predictor
from simcrowd.prediction.data import held_out_fold
from simcrowd.prediction.predictors.registry import (
    SOCIAL_PEC_LAWS,
    SocialPEC,
    make_predictor,
    predictor_plugin,
)
from simcrowd.simulation.checks import check_scenario_arg, kind_of
from simcrowd.simulation.crowd import Oracle
from simcrowd.simulation.planners import make_planner
from simcrowd.simulation.robots.diff_drive import make_robot
from simcrowd.simulation.scenario import Scenario


@functools.lru_cache(maxsize=8)
def shared_social_pec(fold: str, name: str = "social-pec") -> SocialPEC:
    """Social-PEC ``name`` (``SOCIAL_PEC_LAWS``: which error law) with ``fold``'s weights, loaded once
    per process: episodes share it, as its forecasts depend on nothing but their arguments."""
    pred = SocialPEC.load(fold=fold, law=SOCIAL_PEC_LAWS[name])
    pred.name = name
    return pred


def weights_fold(scene: str | None) -> str:
    """The leave-one-out fold whose weights never saw ``scene`` ('all' for synthetic crowds and
    the training-only scenes). A scene file is known by its stem: ``.../biwi_eth.txt`` is ETH's
    recording, named by path, and the weights that never saw it are those of fold eth."""
    if scene is not None and scene.endswith(".txt"):
        scene = Path(scene).stem
    return held_out_fold(scene) or "all"


def episode_predictor(name: str, scenario: Scenario) -> Predictor:
    """The predictor ``name`` for ``scenario``: Social-PEC with the weights that never saw the
    replayed scene; the oracle (the recording, or a look ahead in the crowd that reacts); any other
    registered or installed name, or ``package.module:attr`` (simcrowd/core/plugins.py)."""
    if not isinstance(name, str):
        raise ConfigError(
            f"episode_predictor: name: expected a predictor's name (str), found {kind_of(name)}"
        )
    check_scenario_arg(scenario, "episode_predictor")
    if name == "oracle":
        return Oracle()
    if name in SOCIAL_PEC_LAWS:
        return shared_social_pec(weights_fold(scenario.crowd.scene), name)
    predictor_plugin(name, also=("oracle",))  # an unknown name's hint lists the oracle too
    return make_predictor(name)


def episode_planner(name: str, scenario: Scenario, **overrides: object) -> Planner:
    """The planner ``name`` (registered, installed or ``package.module:attr``) for the scenario's
    robot and control rate; a plugin's passes check_planner first (once per configuration)."""
    if not isinstance(name, str):
        raise ConfigError(f"episode_planner: name: expected a planner's name (str), found {kind_of(name)}")
    check_scenario_arg(scenario, "episode_planner")
    return make_planner(
        name, robot=make_robot(scenario.robot.model), control_dt_s=1.0 / scenario.control_rate_hz, **overrides
    )
