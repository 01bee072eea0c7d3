"""Differential-drive robot: parameters, unicycle kinematics and the MuJoCo scene it drives in.

The MJCF model (``diff_drive.xml``, beside this file) moves by wheel contact on the floor: two hinge
wheels with velocity actuators (ctrl = wheel angular speed, rad/s, left then right) and two
frictionless casters. :func:`scene_spec` checks that the MJCF agrees with the parameters here.

Conventions: a pose is ``(x_m, y_m, yaw_rad)`` in the world frame, yaw in ``[-pi, pi)``; a twist
is ``(v_m_s, w_rad_s)``, forward speed along the heading and yaw rate (counter-clockwise positive);
wheel speeds are ``(left, right)`` in rad/s, positive driving forward.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, NamedTuple, overload

import numpy as np

from simcrowd.core.errors import ConfigError, UnknownNameError

# MuJoCo is imported by the functions that build or read a model, not here: the robots' parameters
# (a scenario file's robot.model) are read by the command line without it.
if TYPE_CHECKING:
    import mujoco

ROBOT_BODY = "robot"
ROOT_JOINT = "robot_root"
BASE_GEOM = "robot_base"
WHEEL_ACTUATORS = ("left_wheel", "right_wheel")  # ctrl order: left, right
WHEEL_GEOMS = ("left_wheel_geom", "right_wheel_geom")  # the collision spheres
FLOOR_GEOM = "floor"


class CollisionBits(NamedTuple):
    """MuJoCo ``contype`` / ``conaffinity`` of a geom.

    Two geoms collide when ``a.contype & b.conaffinity or b.contype & a.conaffinity``.
    """

    contype: int
    conaffinity: int


# The collision matrix these give: floor/static world hits robot base, wheels and casters; nothing
# else touches anything. Pedestrians (mocap, so of infinite mass) take no part in contacts: any
# contact stiff enough to matter throws the robot at the walker's speed, and one soft enough to
# keep a standing robot under 0.3 m (time constant >= 1 s) keeps nobody out and still slides it.
# Collisions are measured geometrically by the metrics (robots/README.md has the figures).
STATIC_COLLISION_BITS = CollisionBits(1, 0)  # floor, walls
ROBOT_BASE_COLLISION_BITS = CollisionBits(0, 1)  # the floor and static world only
ROBOT_WHEEL_COLLISION_BITS = CollisionBits(0, 1)  # wheels and casters
PEDESTRIAN_COLLISION_BITS = CollisionBits(0, 0)  # the world's mocap pedestrian geoms: visual only

# Rubber on a hard floor: sliding, torsional, rolling. The caster geoms override this with
# condim=1 (priority 1), so they carry load without friction.
FLOOR_FRICTION = (1.0, 0.005, 0.0001)

_HERE = Path(__file__).resolve().parent


@dataclass(frozen=True)
class DiffDriveParams:
    """A differential-drive robot: geometry, mass, motor limits and the physics step it is tuned for.

    Attributes:
        name: registry name.
        radius_m: radius of the base's footprint disc (the collision disc planners should use).
        wheel_radius_m: driven wheel radius.
        wheel_base_m: distance between the two wheels' contact points.
        mass_kg: total mass (base, wheels, casters), as compiled from the MJCF.
        max_wheel_speed_rad_s: wheel speed limit (also the actuators' ctrlrange).
        max_wheel_accel_rad_s2: wheel acceleration limit, enforced by :func:`wheel_ramp`.
        mjcf_path: the MJCF model; its numbers must agree with the ones above.
        timestep_s: the physics step the model is stable and accurate at.
    """

    name: str
    radius_m: float
    wheel_radius_m: float
    wheel_base_m: float
    mass_kg: float
    max_wheel_speed_rad_s: float
    max_wheel_accel_rad_s2: float
    mjcf_path: Path
    timestep_s: float

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise ConfigError(f"DiffDriveParams.name: expected a non-empty string, found {self.name!r}")
        for f in dataclasses.fields(self):
            if f.name in ("name", "mjcf_path"):
                continue
            value = getattr(self, f.name)
            ok = isinstance(value, int | float) and not isinstance(value, bool)
            if not ok or not math.isfinite(value) or value <= 0:
                raise ConfigError(
                    f"{self.name}: DiffDriveParams.{f.name}: expected a finite positive number, "
                    f"found {value!r}"
                )
        if self.wheel_base_m > 2 * self.radius_m:
            raise ConfigError(
                f"{self.name}: DiffDriveParams.wheel_base_m: expected at most 2 * radius_m "
                f"({2 * self.radius_m:g}) so the wheels sit inside the footprint, found {self.wheel_base_m!r}"
            )
        if self.timestep_s > 0.02:
            raise ConfigError(
                f"{self.name}: DiffDriveParams.timestep_s: expected at most 0.02 s (contacts go soft and "
                f"unstable above that), found {self.timestep_s!r}"
            )
        if not Path(self.mjcf_path).is_file():
            raise ConfigError(f"{self.name}: DiffDriveParams.mjcf_path: no such file {self.mjcf_path}")

    @property
    def max_speed_m_s(self) -> float:
        """Top forward speed, both wheels at the limit."""
        return self.wheel_radius_m * self.max_wheel_speed_rad_s

    @property
    def max_turn_rate_rad_s(self) -> float:
        """Top yaw rate, turning on the spot with both wheels at the limit."""
        return 2.0 * self.wheel_radius_m * self.max_wheel_speed_rad_s / self.wheel_base_m

    @property
    def max_accel_m_s2(self) -> float:
        """Top forward acceleration, both wheels at the acceleration limit."""
        return self.wheel_radius_m * self.max_wheel_accel_rad_s2

    @property
    def max_turn_accel_rad_s2(self) -> float:
        """Top yaw acceleration, turning on the spot."""
        return 2.0 * self.wheel_radius_m * self.max_wheel_accel_rad_s2 / self.wheel_base_m


# Indoor platform in the Kobuki layout, scaled to a 0.3 m radius (service-robot size): 1.2 m/s top
# speed keeps pace with walkers (ETH/UCY mean ~1.2 m/s), 1 m/s^2 is a comfortable indoor limit.
# 5 ms is the largest step inside the contact model's comfort zone (the default contact time
# constant 0.02 s wants >= 2 steps, better 4); see README for the figures.
DIFF_DRIVE = DiffDriveParams(
    name="diff-drive",
    radius_m=0.30,
    wheel_radius_m=0.08,
    wheel_base_m=0.44,
    mass_kg=15.0,
    max_wheel_speed_rad_s=15.0,
    max_wheel_accel_rad_s2=12.5,
    mjcf_path=_HERE / "diff_drive.xml",
    timestep_s=0.005,
)

ROBOTS: dict[str, DiffDriveParams] = {DIFF_DRIVE.name: DIFF_DRIVE}


def make_robot(name: str) -> DiffDriveParams:
    """The registered robot called ``name``; an unknown name raises UnknownNameError with a hint."""
    try:
        return ROBOTS[name]
    except KeyError:
        raise UnknownNameError("robot", name, ROBOTS) from None


# --- kinematics -----------------------------------------------------------------------------------


def wheel_speeds(params: DiffDriveParams, v: float, w: float) -> np.ndarray:
    """Wheel speeds ``(2,)`` [rad/s], left and right, that give forward speed ``v`` [m/s] and yaw rate
    ``w`` [rad/s]. No limits applied (see :func:`clip_command`)."""
    half = 0.5 * params.wheel_base_m * w
    return np.array([v - half, v + half]) / params.wheel_radius_m


def body_twist(params: DiffDriveParams, wheels: np.ndarray) -> tuple[float, float]:
    """Forward speed [m/s] and yaw rate [rad/s] from wheel speeds ``(2,)`` [rad/s] (left, right)."""
    left, right = float(wheels[0]), float(wheels[1])
    r = params.wheel_radius_m
    return 0.5 * r * (left + right), r * (right - left) / params.wheel_base_m


def clip_command(params: DiffDriveParams, v: float, w: float) -> tuple[float, float]:
    """The command ``(v, w)`` scaled down so neither wheel passes ``max_wheel_speed_rad_s``.

    Both wheels are scaled by one factor, so the curvature ``w / v`` (the path's shape) is kept and
    only the speed along it drops. A command within limits comes back unchanged.
    """
    if not (math.isfinite(v) and math.isfinite(w)):
        raise ValueError(f"clip_command: expected finite (v, w), found ({v!r}, {w!r})")
    # Plain floats: planners call this in their inner loops.
    half = 0.5 * w * params.wheel_base_m
    peak = max(abs(v - half), abs(v + half)) / params.wheel_radius_m
    scale = min(1.0, params.max_wheel_speed_rad_s / peak) if peak > 0 else 1.0
    return v * scale, w * scale


def unicycle_step(pose: np.ndarray, v: float | np.ndarray, w: float | np.ndarray, dt: float) -> np.ndarray:
    """Pose after driving ``(v, w)`` for ``dt`` seconds, integrated exactly along the arc.

    ``pose`` is ``(..., 3)`` (x_m, y_m, yaw_rad); ``v`` and ``w`` broadcast against ``pose[..., 0]``.
    Returns ``(..., 3)`` with yaw wrapped to ``[-pi, pi)``. ``w = 0`` is the straight line (the chord
    is written with sinc, so there is no division by ``w``).
    """
    pose = np.asarray(pose, dtype=float)
    yaw = pose[..., 2]
    half = 0.5 * np.asarray(w, dtype=float) * dt
    chord = np.asarray(v, dtype=float) * dt * np.sinc(half / np.pi)  # np.sinc(x) = sin(pi x)/(pi x)
    heading = yaw + half
    out = np.empty(np.broadcast_shapes(pose.shape, (*np.shape(chord), 3)))
    out[..., 0] = pose[..., 0] + chord * np.cos(heading)
    out[..., 1] = pose[..., 1] + chord * np.sin(heading)
    out[..., 2] = wrap_angle(yaw + 2.0 * half)
    return out


@overload
def wrap_angle(a: float) -> float: ...
@overload
def wrap_angle(a: np.ndarray) -> np.ndarray: ...
def wrap_angle(a: float | np.ndarray) -> float | np.ndarray:
    """Angle(s) wrapped to ``[-pi, pi)``: a float for a float (the planners' scalar steering), an
    array for an array. The one wrap of the code base."""
    return (a + np.pi) % (2.0 * np.pi) - np.pi


def wheel_ramp(
    params: DiffDriveParams, current: np.ndarray, target: np.ndarray, n_steps: int, dt: float
) -> np.ndarray:
    """Wheel-speed ctrl ``(n_steps, 2)`` [rad/s] for the next ``n_steps`` physics steps of ``dt`` s.

    Moves each wheel from ``current`` ``(2,)`` toward ``target`` ``(2,)`` by at most
    ``max_wheel_accel_rad_s2 * dt`` per step, then holds it. The target is first clipped to the
    wheel-speed limit. Row ``k`` is the ctrl for step ``k`` (what ``mujoco.rollout`` takes per step).
    """
    if n_steps < 1 or not dt > 0:
        raise ValueError(f"wheel_ramp: expected n_steps >= 1 and dt > 0, found {n_steps!r}, {dt!r}")
    current = np.asarray(current, dtype=float).reshape(2)
    lim = params.max_wheel_speed_rad_s
    delta = np.clip(np.asarray(target, dtype=float).reshape(2), -lim, lim) - current
    reach = params.max_wheel_accel_rad_s2 * dt * np.arange(1, n_steps + 1)[:, None]
    return current + np.clip(delta, -reach, reach)


# --- the MuJoCo scene -----------------------------------------------------------------------------


def scene_spec(params: DiffDriveParams, *, floor_size_m: float = 50.0) -> mujoco.MjSpec:
    """A fresh, uncompiled scene: the robot from ``params.mjcf_path`` on a square floor.

    The floor is a plane of side ``floor_size_m`` (collision treats it as unbounded) with
    :data:`FLOOR_FRICTION` and :data:`STATIC_COLLISION_BITS`; a directional light; option
    ``timestep = params.timestep_s`` with the implicitfast integrator (implicit in the actuators'
    velocity gain, so stiff wheel motors stay stable). Callers may add bodies (mocap pedestrians
    with :data:`PEDESTRIAN_COLLISION_BITS`, which touch nothing) and then ``compile()``. Raises
    ConfigError when the MJCF disagrees with ``params``.
    """
    if not (math.isfinite(floor_size_m) and floor_size_m > 0):
        raise ConfigError(f"scene_spec: floor_size_m: expected a positive number, found {floor_size_m!r}")
    import mujoco

    _check_mjcf(params)
    spec = mujoco.MjSpec.from_file(str(params.mjcf_path))
    spec.modelname = f"simcrowd_{params.name}"
    spec.option.timestep = params.timestep_s
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    half = 0.5 * floor_size_m
    spec.worldbody.add_geom(
        name=FLOOR_GEOM,
        type=mujoco.mjtGeom.mjGEOM_PLANE,
        size=[half, half, 0.1],
        friction=list(FLOOR_FRICTION),
        contype=STATIC_COLLISION_BITS.contype,
        conaffinity=STATIC_COLLISION_BITS.conaffinity,
        rgba=[0.85, 0.85, 0.8, 1.0],
    )
    spec.worldbody.add_light(
        name="sun", type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL, pos=[0, 0, 10], dir=[0, 0, -1]
    )
    return spec


@functools.lru_cache(maxsize=16)
def _check_mjcf(params: DiffDriveParams) -> None:
    """Compile the robot alone once per params and check its numbers agree with them."""
    import mujoco

    where = f"{params.mjcf_path}"
    try:
        model = mujoco.MjSpec.from_file(str(params.mjcf_path)).compile()
    except Exception as e:  # mujoco raises ValueError with its parser message
        raise ConfigError(f"{where}: cannot load the robot model: {e}") from e

    def need(kind: mujoco.mjtObj, name: str) -> int:
        i = mujoco.mj_name2id(model, kind, name)
        if i < 0:
            raise ConfigError(
                f"{where}: expected a {kind.name.removeprefix('mjOBJ_').lower()} named {name!r}"
            )
        return int(i)

    def agree(field: str, found: float, expected: float) -> None:
        if not math.isclose(found, expected, rel_tol=1e-6, abs_tol=1e-9):
            raise ConfigError(
                f"{where}: {field} is {found:g} in the MJCF but {expected:g} in {params.name!r}"
            )

    body = need(mujoco.mjtObj.mjOBJ_BODY, ROBOT_BODY)
    root = need(mujoco.mjtObj.mjOBJ_JOINT, ROOT_JOINT)
    if model.jnt_type[root] != mujoco.mjtJoint.mjJNT_FREE or model.jnt_bodyid[root] != body:
        raise ConfigError(f"{where}: {ROOT_JOINT!r} must be the free joint of body {ROBOT_BODY!r}")
    base = need(mujoco.mjtObj.mjOBJ_GEOM, BASE_GEOM)
    if model.geom_type[base] != mujoco.mjtGeom.mjGEOM_CYLINDER:
        raise ConfigError(f"{where}: {BASE_GEOM!r} must be a cylinder")
    agree("radius_m (robot_base radius)", model.geom_size[base, 0], params.radius_m)
    geoms = {BASE_GEOM: ROBOT_BASE_COLLISION_BITS}
    geoms.update(dict.fromkeys(WHEEL_GEOMS, ROBOT_WHEEL_COLLISION_BITS))
    for name, bits in geoms.items():
        g = need(mujoco.mjtObj.mjOBJ_GEOM, name)
        found = CollisionBits(int(model.geom_contype[g]), int(model.geom_conaffinity[g]))
        if found != bits:
            raise ConfigError(
                f"{where}: {name!r} has (contype, conaffinity) {tuple(found)}, expected {tuple(bits)}"
            )
    agree("mass_kg (robot subtree mass)", model.body_subtreemass[body], params.mass_kg)
    hubs = []
    for act_name, geom_name in zip(WHEEL_ACTUATORS, WHEEL_GEOMS, strict=True):
        act = need(mujoco.mjtObj.mjOBJ_ACTUATOR, act_name)
        geom = need(mujoco.mjtObj.mjOBJ_GEOM, geom_name)
        joint = model.actuator_trnid[act, 0]
        if (
            model.jnt_type[joint] != mujoco.mjtJoint.mjJNT_HINGE
            or model.geom_bodyid[geom] != model.jnt_bodyid[joint]
        ):
            raise ConfigError(f"{where}: actuator {act_name!r} must drive the hinge of {geom_name!r}'s body")
        lo, hi = model.actuator_ctrlrange[act]
        agree(f"max_wheel_speed_rad_s ({act_name} ctrlrange)", hi, params.max_wheel_speed_rad_s)
        agree(f"max_wheel_speed_rad_s ({act_name} ctrlrange)", -lo, params.max_wheel_speed_rad_s)
        agree(f"wheel_radius_m ({geom_name} radius)", model.geom_size[geom, 0], params.wheel_radius_m)
        hubs.append(model.body_pos[model.geom_bodyid[geom]])
    agree("wheel_base_m (wheel hub separation)", abs(hubs[0][1] - hubs[1][1]), params.wheel_base_m)


# --- state access ---------------------------------------------------------------------------------


def root_qpos_adr(model: mujoco.MjModel) -> int:
    """Index of the robot free joint's 7 qpos entries (x, y, z, qw, qx, qy, qz) in ``qpos``."""
    return int(model.jnt_qposadr[model.joint(ROOT_JOINT).id])


def root_qvel_adr(model: mujoco.MjModel) -> int:
    """Index of the robot free joint's 6 qvel entries in ``qvel``: linear velocity of the body origin
    in the world frame, then angular velocity in the body frame (MuJoCo's free-joint convention)."""
    return int(model.jnt_dofadr[model.joint(ROOT_JOINT).id])


def wheel_ctrl_adr(model: mujoco.MjModel) -> np.ndarray:
    """Indices ``(2,)`` of the left and right wheel actuators in ``ctrl``."""
    return np.array([model.actuator(n).id for n in WHEEL_ACTUATORS])


def robot_dofs(model: mujoco.MjModel) -> np.ndarray:
    """Indices of every dof in the robot's kinematic tree (free joint and wheels) in ``qvel``."""
    robot = model.body(ROBOT_BODY).id
    return np.flatnonzero(model.body_rootid[model.dof_bodyid] == robot)


def _yaw(quat: np.ndarray) -> np.ndarray:
    """Yaw (rad) of unit quaternions ``(..., 4)`` (w, x, y, z, MuJoCo's order): the heading of the
    body's x axis projected on the floor."""
    qw, qx, qy, qz = quat[..., 0], quat[..., 1], quat[..., 2], quat[..., 3]
    return np.arctan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))


def poses_from_qpos(model: mujoco.MjModel, qpos: np.ndarray) -> np.ndarray:
    """Robot poses ``(..., 3)`` (x_m, y_m, yaw_rad) from ``qpos`` ``(..., nq)``.

    Yaw is the heading of the body's x axis projected on the floor.
    """
    a = root_qpos_adr(model)
    q = np.asarray(qpos)[..., a : a + 7]
    return np.stack([q[..., 0], q[..., 1], _yaw(q[..., 3:7])], axis=-1)


def twists_from_qpos_qvel(model: mujoco.MjModel, qpos: np.ndarray, qvel: np.ndarray) -> np.ndarray:
    """Robot twists ``(..., 2)`` (v_m_s, w_rad_s) from ``qpos`` ``(..., nq)`` and ``qvel`` ``(..., nv)``.

    ``v`` is the body origin's velocity along the heading (the origin is on the axle midpoint, so this
    is the unicycle speed); ``w`` is the world-z component of the angular velocity.
    """
    a, d = root_qpos_adr(model), root_qvel_adr(model)
    q = np.asarray(qpos)[..., a : a + 7]
    u = np.asarray(qvel)[..., d : d + 6]
    yaw = _yaw(q[..., 3:7])
    qw, qx, qy, qz = q[..., 3], q[..., 4], q[..., 5], q[..., 6]
    v = u[..., 0] * np.cos(yaw) + u[..., 1] * np.sin(yaw)
    # Angular velocity is in the body frame: world z = third row of the body rotation matrix.
    w = (
        2.0 * (qx * qz - qw * qy) * u[..., 3]
        + 2.0 * (qy * qz + qw * qx) * u[..., 4]
        + (1.0 - 2.0 * (qx * qx + qy * qy)) * u[..., 5]
    )
    return np.stack([v, w], axis=-1)


def state_qpos_qvel(
    model: mujoco.MjModel, state: np.ndarray, spec: int | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Views ``(..., nq)`` and ``(..., nv)`` of qpos and qvel inside ``state`` ``(..., nstate)``.

    ``state`` is laid out as ``mj_getState`` / ``mujoco.rollout`` write it for signature ``spec``,
    which must include mjSTATE_QPOS and mjSTATE_QVEL (None: mjSTATE_FULLPHYSICS).
    """
    import mujoco

    spec = int(mujoco.mjtState.mjSTATE_FULLPHYSICS if spec is None else spec)
    qpos_bit, qvel_bit = int(mujoco.mjtState.mjSTATE_QPOS), int(mujoco.mjtState.mjSTATE_QVEL)
    if not (spec & qpos_bit and spec & qvel_bit):
        raise ValueError(f"state signature {spec} lacks mjSTATE_QPOS or mjSTATE_QVEL")
    state = np.asarray(state)
    if state.shape[-1] != mujoco.mj_stateSize(model, spec):
        raise ValueError(
            f"state: expected last axis {mujoco.mj_stateSize(model, spec)} for signature {spec}, "
            f"found shape {state.shape}"
        )
    # Components are stored in bit order, so an offset is the size of the lower bits present.
    qpos0 = mujoco.mj_stateSize(model, spec & (qpos_bit - 1))
    qvel0 = mujoco.mj_stateSize(model, spec & (qvel_bit - 1))
    return state[..., qpos0 : qpos0 + model.nq], state[..., qvel0 : qvel0 + model.nv]


def poses_from_state(model: mujoco.MjModel, state: np.ndarray, spec: int | None = None) -> np.ndarray:
    """Robot poses ``(..., 3)`` from states ``(..., nstate)`` of signature ``spec`` (e.g. rollout's;
    None: mjSTATE_FULLPHYSICS)."""
    return poses_from_qpos(model, state_qpos_qvel(model, state, spec)[0])


def twists_from_state(model: mujoco.MjModel, state: np.ndarray, spec: int | None = None) -> np.ndarray:
    """Robot twists ``(..., 2)`` from states ``(..., nstate)`` of signature ``spec`` (None:
    mjSTATE_FULLPHYSICS)."""
    return twists_from_qpos_qvel(model, *state_qpos_qvel(model, state, spec))


def set_pose(model: mujoco.MjModel, data: mujoco.MjData, pose: np.ndarray) -> None:
    """Put the robot at ``pose`` ``(3,)`` (x_m, y_m, yaw_rad), upright and at rest, then mj_forward.

    The body origin goes to z = 0, where the wheels and casters just touch the floor. The wheel angles
    go to 0 (so a reset is reproducible), every robot dof gets zero velocity and the wheel ctrl is
    zeroed so the robot stays at rest.
    """
    import mujoco

    pose = np.asarray(pose, dtype=float)
    if pose.shape != (3,) or not np.all(np.isfinite(pose)):
        raise ValueError(f"set_pose: expected a finite (x, y, yaw) of shape (3,), found {pose!r}")
    a = root_qpos_adr(model)
    half_yaw = 0.5 * pose[2]
    robot = model.body(ROBOT_BODY).id
    for j in np.flatnonzero(model.body_rootid[model.jnt_bodyid] == robot):
        if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE:
            data.qpos[model.jnt_qposadr[j]] = 0.0
    data.qpos[a : a + 7] = [pose[0], pose[1], 0.0, math.cos(half_yaw), 0.0, 0.0, math.sin(half_yaw)]
    data.qvel[robot_dofs(model)] = 0.0
    data.ctrl[wheel_ctrl_adr(model)] = 0.0
    mujoco.mj_forward(model, data)


def read_pose(model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
    """The robot's pose ``(3,)`` (x_m, y_m, yaw_rad)."""
    return poses_from_qpos(model, data.qpos)


def read_twist(model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
    """The robot's twist ``(2,)``: forward speed [m/s] along the heading and yaw rate [rad/s]."""
    return twists_from_qpos_qvel(model, data.qpos, data.qvel)


def read_wheel_speeds(model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
    """The wheels' measured angular speeds ``(2,)`` [rad/s], left and right."""
    joints = model.actuator_trnid[wheel_ctrl_adr(model), 0]
    return data.qvel[model.jnt_dofadr[joints]].copy()
