"""The input check every metric relies on: shapes, lengths and float64 arrays of an EpisodeLog."""

from __future__ import annotations

import dataclasses
from collections.abc import Sized

import numpy as np

from simcrowd.core.errors import ConfigError
from simcrowd.core.types import EpisodeLog


def check_log(log: EpisodeLog) -> EpisodeLog:
    """Return ``log`` with float64 arrays, after checking the shapes the metrics rely on.

    Raises ConfigError on an empty log (no physics sample), on arrays of one rate whose lengths
    disagree (an errored log is cut to their common length instead) and on malformed shapes.
    """
    where = f"EpisodeLog of scenario {log.scenario!r}"
    errored = log.end_reason.startswith("error")
    f64 = lambda a: np.asarray(a, dtype=np.float64)  # noqa: E731
    time_s, pose, twist, peds = (
        f64(log.time_s),
        f64(log.robot_pose),
        f64(log.robot_twist),
        f64(log.ped_positions),
    )
    ped_ids = np.asarray(log.ped_ids).reshape(-1)
    if min(len(time_s), len(pose), len(twist), len(peds)) == 0:  # before the shapes: [] is not (0, 3)
        raise ConfigError(
            f"{where}: the episode has no physics samples (time_s {len(time_s)}, robot_pose {len(pose)}, "
            f"robot_twist {len(twist)}, ped_positions {len(peds)}); metrics need at least one sample"
        )
    if time_s.ndim != 1:
        raise ConfigError(f"{where}: time_s must have shape (S,), found {time_s.shape}")
    if pose.ndim != 2 or pose.shape[1] != 3:
        raise ConfigError(f"{where}: robot_pose must have shape (S, 3), found {pose.shape}")
    if twist.ndim != 2 or twist.shape[1] != 2:
        raise ConfigError(f"{where}: robot_twist must have shape (S, 2), found {twist.shape}")
    if peds.ndim != 3 or peds.shape[1:] != (len(ped_ids), 2):
        raise ConfigError(
            f"{where}: ped_positions must have shape (S, {len(ped_ids)}, 2), found {peds.shape}"
        )
    s = _common_length(where, errored, time_s=time_s, robot_pose=pose, robot_twist=twist, ped_positions=peds)
    time_s, pose, twist, peds = time_s[:s], pose[:s], twist[:s], peds[:s]
    if s > 1 and not (np.diff(time_s) > 0).all():
        raise ConfigError(f"{where}: time_s must be strictly increasing")
    if not (log.physics_dt_s > 0):
        raise ConfigError(f"{where}: physics_dt_s must be positive, found {log.physics_dt_s}")

    ticks, tick_t = f64(log.ped_ticks), f64(log.tick_time_s).reshape(-1)
    if ticks.ndim != 3 or ticks.shape[1:] != (len(ped_ids), 2):
        raise ConfigError(f"{where}: ped_ticks must have shape (K, {len(ped_ids)}, 2), found {ticks.shape}")
    k = _common_length(where, errored, tick_time_s=tick_t, ped_ticks=ticks)
    without = None if log.ped_ticks_without_robot is None else f64(log.ped_ticks_without_robot)
    if without is not None:
        if without.ndim != 3 or without.shape[1:] != ticks.shape[1:] or len(without) < k:
            raise ConfigError(
                f"{where}: ped_ticks_without_robot must have shape {ticks[:k].shape} like ped_ticks, "
                f"found {without.shape}"
            )
        without = without[:k]

    control_t = f64(log.control_time_s).reshape(-1)
    c = _common_length(
        where, errored, control_time_s=control_t, plans=list(log.plans), forecasts=list(log.forecasts)
    )
    return dataclasses.replace(
        log,
        start=f64(log.start).reshape(-1),
        goal=f64(log.goal).reshape(-1),
        time_s=time_s,
        robot_pose=pose,
        robot_twist=twist,
        ped_ids=ped_ids,
        ped_positions=peds,
        tick_time_s=tick_t[:k],
        ped_ticks=ticks[:k],
        ped_ticks_without_robot=without,
        control_time_s=control_t[:c],
        plans=list(log.plans)[:c],
        forecasts=list(log.forecasts)[:c],
    )


def _common_length(where: str, errored: bool, **arrays: Sized) -> int:
    lengths = {name: len(a) for name, a in arrays.items()}
    n = min(lengths.values())
    if not errored and len(set(lengths.values())) > 1:
        found = ", ".join(f"{name} {m}" for name, m in lengths.items())
        raise ConfigError(f"{where}: arrays of one rate must have the same length, found {found}")
    return n
