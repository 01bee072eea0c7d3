"""The one-line refusals of an episode's arguments, shared by the episode, its factories, the
Gymnasium environment and the command line."""

from __future__ import annotations

import numbers

import numpy as np

from simcrowd.core.errors import ConfigError, UnknownNameError
from simcrowd.simulation.scenario import MAX_SEED, Scenario

# When the predictor runs: at every control step ("control"), or once per 0.4 s crowd tick with the
# last forecast shifted to the control step's time in between ("ticks", :func:`shift_forecast`).
FORECAST_CLOCKS = ("control", "ticks")
MAX_SAMPLES = 1000  # forecast samples an episode may ask for (the MPC's n_samples option, the CLI's)


def kind_of(value: object) -> str:
    """How a refused argument is shown: its type and a short repr."""
    text = repr(value)
    return f"{type(value).__name__} {text if len(text) <= 60 else text[:57] + '...'}"


def check_scenario_arg(scenario: object, where: str) -> None:
    """Refuse, in one line, a scenario argument that is not a :class:`Scenario` (a name, a path)."""
    if not isinstance(scenario, Scenario):
        raise ConfigError(
            f"{where}: scenario: expected a Scenario (simcrowd.load_scenario(name) or read_scenario(path)), "
            f"found {kind_of(scenario)}"
        )


def check_seed(seed: object, where: str) -> int | None:
    """``seed`` as a Python int (numpy integers accepted), None kept; refused in one line unless a
    whole number from 0 to 2**63 - 1."""
    if seed is None:
        return None
    if isinstance(seed, numbers.Integral) and not isinstance(seed, bool | np.bool_):
        if 0 <= int(seed) <= MAX_SEED:
            return int(seed)
    raise ConfigError(f"{where}: seed: expected a whole number from 0 to 2**63 - 1, found {kind_of(seed)}")


def check_predictor_arg(predictor: object, where: str, *, optional: bool = False) -> None:
    """Refuse, in one line, what is not a predictor object (``name``, ``forecast()``)."""
    if predictor is None and optional:
        return
    if isinstance(predictor, str) or not (
        isinstance(getattr(predictor, "name", None), str) and callable(getattr(predictor, "forecast", None))
    ):
        hint = ""
        if isinstance(predictor, str):
            hint = f"; for a registered name use episode_predictor({predictor!r}, scenario)"
        raise ConfigError(
            f"{where}: predictor: expected a predictor object (name, forecast()), found "
            f"{kind_of(predictor)}{hint}"
        )


def check_planner_arg(planner: object, where: str) -> None:
    """Refuse, in one line, what is not a planner object (``name``, ``uses_forecast``, ``reset()``,
    ``plan()``), naming what it lacks."""
    if isinstance(planner, str):
        raise ConfigError(
            f"{where}: planner: expected a planner object, found {kind_of(planner)}; for a registered name "
            f"use episode_planner({planner!r}, scenario)"
        )
    lacks = [a for a in ("name", "uses_forecast") if not hasattr(planner, a)]
    lacks += [f"{a}()" for a in ("reset", "plan") if not callable(getattr(planner, a, None))]
    if lacks:
        raise ConfigError(
            f"{where}: planner: expected a planner object (name, uses_forecast, reset(), plan()), found "
            f"{kind_of(planner)} without {', '.join(lacks)}"
        )


def check_forecast_clock(clock: object) -> None:
    """Refuse, in one line with the closest name, a clock not in FORECAST_CLOCKS."""
    if clock not in FORECAST_CLOCKS:
        raise UnknownNameError("forecast clock", clock, FORECAST_CLOCKS)


def check_sample_count(n_samples: object) -> None:
    """Refuse, in one line, a forecast sample count that is not a whole number from 0 to MAX_SAMPLES."""
    whole = isinstance(n_samples, numbers.Integral) and not isinstance(n_samples, bool)
    if not (whole and 0 <= n_samples <= MAX_SAMPLES):  # type: ignore[operator]  # Integral compares
        raise ConfigError(
            f"n_samples: expected a whole number of forecast samples from 0 to {MAX_SAMPLES}, "
            f"found {n_samples!r}"
        )
