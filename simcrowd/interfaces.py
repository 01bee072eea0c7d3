"""The contracts every predictor (and, in later issues, planner and pedestrian model) implements."""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from simcrowd.types import Forecast, History


@runtime_checkable
class Predictor(Protocol):
    """Forecasts every pedestrian of a history ``horizon`` steps of ``history.dt_s`` ahead.

    ``n_samples = 0`` asks for the deterministic forecast (mean and covariance only); K > 0 for K
    joint samples of the scene as well. ``groups (M,)``, sorted labels, marks independent scenes
    stacked in one call (pedestrians of different groups never see each other); None is one scene.
    All randomness comes from ``rng``.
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
