"""Planners by name, all behind :class:`simcrowd.interfaces.Planner`."""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable
from typing import Any

from simcrowd.errors import UnknownNameError
from simcrowd.interfaces import Planner
from simcrowd.planners.baselines import GoToGoal, StandStill, StopAndWait
from simcrowd.planners.conformance import PlannerConformanceError, check_planner
from simcrowd.planners.dwa import DWA
from simcrowd.planners.mpc import MPC, MPC_OPTIONS, make_mpc
from simcrowd.planners.mpc_ipopt import IpoptMPC
from simcrowd.planners.orca import ORCA
from simcrowd.robots.diff_drive import DiffDriveParams

PLANNERS: dict[str, Callable[..., Planner]] = {
    "stand-still": StandStill,
    "go-to-goal": GoToGoal,
    "stop-and-wait": StopAndWait,
    "mpc": make_mpc,
    "mpc-mean": functools.partial(make_mpc, mean_only=True),
    "mpc-ipopt": IpoptMPC,
    "orca": ORCA,
    "dwa": DWA,
}
OPTIONS: dict[str, tuple[str, ...]] = {"mpc": MPC_OPTIONS, "mpc-mean": MPC_OPTIONS}


def make_planner(name: str, *, robot: DiffDriveParams, control_dt_s: float, **overrides: Any) -> Planner:
    """A registered planner for ``robot`` at ``control_dt_s``, e.g. ``make_planner('stop-and-wait',
    robot=DIFF_DRIVE, control_dt_s=0.1, stop_distance_m=0.8)``."""
    if name not in PLANNERS:
        raise UnknownNameError("planner", name, PLANNERS)
    factory = PLANNERS[name]
    valid: list[str] = list(OPTIONS.get(name, ()))
    if dataclasses.is_dataclass(factory):
        valid = [
            f.name for f in dataclasses.fields(factory) if f.init and f.name not in ("robot", "control_dt_s")
        ]
    for key in overrides:  # a typo in an option names the closest real one
        if key not in valid:
            raise UnknownNameError(f"option of planner {name!r}", key, valid)
    return factory(robot=robot, control_dt_s=control_dt_s, **overrides)


__all__ = [
    "DWA",
    "MPC",
    "ORCA",
    "PLANNERS",
    "GoToGoal",
    "IpoptMPC",
    "PlannerConformanceError",
    "StandStill",
    "StopAndWait",
    "check_planner",
    "make_mpc",
    "make_planner",
]
