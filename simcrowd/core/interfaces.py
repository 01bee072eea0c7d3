"""The contracts every predictor and planner implements."""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from simcrowd.core.types import Forecast, History, Observation, PlanResult


@runtime_checkable
class Predictor(Protocol):
    """Forecasts every pedestrian of a history ``horizon`` steps of ``history.dt_s`` ahead.

    ``n_samples = 0`` asks for the deterministic forecast (mean and covariance only); K > 0 for K
    joint samples of the scene as well. ``groups (M,)``, sorted labels, marks independent scenes
    stacked in one call (pedestrians of different groups never see each other); None is one scene.
    All randomness comes from ``rng``. ``name`` and ``forecast`` are all the runner reads.
    """

    @property
    def name(self) -> str: ...

    def forecast(
        self,
        history: History,
        *,
        horizon: int,
        n_samples: int,
        rng: np.random.Generator,
        groups: np.ndarray | None = None,
    ) -> Forecast: ...


@runtime_checkable
class Planner(Protocol):
    """Turns what the robot observes (and, if it asks, a forecast of those pedestrians) into a
    command for the next control period. Built for one robot and control period; ``reset`` starts
    a new episode. A failed solve comes back as a :class:`PlanResult` status, never an exception.

    ``forecast`` covers ``observation.ped_ids`` in order, at 0.4 s steps from the observation's
    time; it is None when ``uses_forecast`` is False. ``n_samples``: the forecast samples the
    planner reads (``Forecast.samples``; 0 for the deterministic forecast, what every planner that
    does not read samples declares). These four attributes and two methods are all the runner reads.
    """

    @property
    def name(self) -> str: ...

    @property
    def uses_forecast(self) -> bool: ...

    @property
    def n_samples(self) -> int: ...

    def reset(self, *, goal: np.ndarray, rng: np.random.Generator) -> None: ...

    def plan(self, observation: Observation, forecast: Forecast | None) -> PlanResult: ...
