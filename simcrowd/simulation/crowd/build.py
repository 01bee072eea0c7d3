"""Building the crowd a scenario describes."""

from __future__ import annotations

import math

import numpy as np

from simcrowd.core.errors import ScenarioError
from simcrowd.core.timebase import DT_S, PRED_LEN
from simcrowd.prediction.data import Scene
from simcrowd.prediction.predictors.social_pec import SocialPECNet
from simcrowd.simulation.crowd.replay import recorded_crowd, standing, walking_speed
from simcrowd.simulation.crowd.spawns import synthetic_crowd
from simcrowd.simulation.crowd.state import NEVER, PRE, Crowd, CrowdModel
from simcrowd.simulation.scenario import CrowdSpec, Scenario


def build_crowd(
    scenario: Scenario,
    *,
    scene: Scene | None,
    net: SocialPECNet | None,
    rng: np.random.Generator,
    bounds: np.ndarray,
    robot_radius_m: float,
) -> Crowd:
    """The crowd of ``scenario`` (ticks enough for its time limit plus a forecast horizon)."""
    spec: CrowdSpec = scenario.crowd
    n_ticks = math.ceil(scenario.time_limit_s / DT_S) + PRED_LEN + 2
    clearance = robot_radius_m + spec.radius_m + 0.3
    # A window's newcomers are replayed for their first 8 ticks (the model's history), blind to the
    # robot: one who comes near it is handed over early, or people entering 2-3 m behind or beside
    # a robot walk straight into it (every Social-PEC-window contact of the MPC was one of them).
    window = spec.spawn is not None and spec.spawn.kind == "window"
    handover = spec.handover_distance_m if spec.source == "hand-over" or window else None
    stands = recorded = None
    if spec.spawn is not None and not window:
        pos, visible, known, goal, speed = synthetic_crowd(
            spec.spawn, scenario=scenario, clearance_m=clearance, rng=rng, n_ticks=n_ticks
        )
        n = pos.shape[1]
        ids = np.arange(n, dtype=np.int64)
        model_from = np.full(n, -PRE, np.int64)
        end = np.full(n, NEVER // 2, np.int64)
    else:
        assert scene is not None  # validation makes recorded sources name a scene
        try:
            ids, pos, visible, goal, end = recorded_crowd(scene, start_s=spec.start_s, n_ticks=n_ticks)
            speed = walking_speed(pos, visible)
        except ScenarioError as e:  # name the scenario and the keys to change
            raise ScenarioError(f"{scenario.name}: {e} (pedestrians.start_s, time_limit_s)") from None
        known = visible.copy()
        if spec.source != "replay":  # simulated, they follow the recording and stand when it does
            recorded = np.where(visible[..., None], pos, np.nan)
            stands = standing(recorded)
        if spec.source == "social-pec":  # replay each pedestrian's first 8 ticks, then the model
            first = visible.argmax(axis=0) - PRE
            model_from = np.maximum(first + PRE, 0)
        else:
            model_from = np.full(len(ids), NEVER, np.int64)
    model = CrowdModel(
        spec.model, robot_awareness=spec.robot_awareness, inattentive_share=spec.inattentive_share
    )
    if spec.source != "replay" and model.uses_net and net is None:
        raise ScenarioError(f"{scenario.name}: {spec.source!r} pedestrians need the Social-PEC model")
    return Crowd(
        ids,
        pos,
        visible,
        known,
        goal,
        model_from,
        end,
        bounds,
        spec.radius_m,
        net,
        spec.noise_scale if spec.sampling == "sample" else 0.0,
        handover,
        handed_over_at=np.full(len(ids), np.nan),
        model=model,
        pref_speed=speed,
        robot_radius_m=robot_radius_m,
        stands=stands,
        recorded=recorded,
        obstacles=scenario.obstacle_map,
    )
