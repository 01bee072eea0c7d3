"""Robot models: each is an MJCF file beside the Python module holding its parameters and kinematics.

Imports only numpy, the standard library and ``simcrowd.core.errors``; MuJoCo inside the functions that
build or read a model, so the parameters (``ROBOTS``) load without it.
"""

from __future__ import annotations

from simcrowd.simulation.robots.diff_drive import (
    DIFF_DRIVE,
    PEDESTRIAN_COLLISION_BITS,
    ROBOT_BASE_COLLISION_BITS,
    ROBOT_WHEEL_COLLISION_BITS,
    ROBOTS,
    STATIC_COLLISION_BITS,
    CollisionBits,
    DiffDriveParams,
    body_twist,
    clip_command,
    make_robot,
    read_pose,
    read_twist,
    scene_spec,
    set_pose,
    unicycle_step,
    wheel_ramp,
    wheel_speeds,
)

__all__ = [
    "DIFF_DRIVE",
    "PEDESTRIAN_COLLISION_BITS",
    "ROBOTS",
    "ROBOT_BASE_COLLISION_BITS",
    "ROBOT_WHEEL_COLLISION_BITS",
    "STATIC_COLLISION_BITS",
    "CollisionBits",
    "DiffDriveParams",
    "body_twist",
    "clip_command",
    "make_robot",
    "read_pose",
    "read_twist",
    "scene_spec",
    "set_pose",
    "unicycle_step",
    "wheel_ramp",
    "wheel_speeds",
]
