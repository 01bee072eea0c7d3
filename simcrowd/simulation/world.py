"""The MuJoCo world: the robot on its wheels among kinematic pedestrian cylinders.

Pedestrians are mocap bodies that take no part in contacts (``PEDESTRIAN_COLLISION_BITS`` is
(0, 0)), so physics moves the robot only, by wheel contact on the floor: a pedestrian walks through
the robot without pushing it (with infinite mass, any contact would throw it). Collisions are
measured geometrically by the metrics, from the logged positions. The world advances many physics
steps per call through ``mujoco.rollout`` (one C loop), with the wheel commands and pedestrian
positions of every step given up front.
"""

from __future__ import annotations

import mujoco
import numpy as np
from mujoco import rollout

from simcrowd.core.errors import ConfigError
from simcrowd.core.obstacles import EMPTY, ObstacleMap
from simcrowd.simulation.robots import diff_drive as dd

PED_HEIGHT_M = 1.7
OBSTACLE_HEIGHT_M = 1.2
PARK_Z_M = -100.0  # absent pedestrians wait under the floor, out of every scene's reach
# The lidar's beams: level, just above the base's top (0.37 m with the nose), so they leave the robot
# at once and meet every obstacle (1.2 m) and person (1.7 m) they pass.
LIDAR_HEIGHT_M = 0.4


class World:
    """The robot and ``n_peds`` pedestrian slots of ``ped_radius_m`` in one compiled model, among
    the static ``obstacles`` (boxes and cylinders the robot collides with)."""

    def __init__(
        self,
        robot: dd.DiffDriveParams,
        *,
        n_peds: int,
        ped_radius_m: float,
        physics_dt_s: float,
        obstacles: ObstacleMap = EMPTY,
    ) -> None:
        if physics_dt_s <= 0:
            raise ConfigError(f"physics_dt_s: expected a positive step, found {physics_dt_s}")
        self.robot, self.n_peds, self.dt_s = robot, n_peds, physics_dt_s
        spec = dd.scene_spec(robot)
        spec.option.timestep = physics_dt_s
        bits = dd.STATIC_COLLISION_BITS
        half_h = OBSTACLE_HEIGHT_M / 2
        for i, (c, h, yaw) in enumerate(
            zip(obstacles.rect_center, obstacles.rect_half, obstacles.rect_yaw, strict=True)
        ):
            spec.worldbody.add_geom(
                name=f"obstacle{i}", type=mujoco.mjtGeom.mjGEOM_BOX, size=[h[0], h[1], half_h],
                pos=[c[0], c[1], half_h], quat=[np.cos(yaw / 2), 0, 0, np.sin(yaw / 2)],
                contype=bits.contype, conaffinity=bits.conaffinity, rgba=[0.45, 0.45, 0.5, 1],
            )  # fmt: skip
        for i, (c, r) in enumerate(zip(obstacles.circle_center, obstacles.circle_radius, strict=True)):
            spec.worldbody.add_geom(
                name=f"pillar{i}", type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[r, half_h, 0],
                pos=[c[0], c[1], half_h], contype=bits.contype, conaffinity=bits.conaffinity,
                rgba=[0.45, 0.45, 0.5, 1],
            )  # fmt: skip
        for j in range(n_peds):
            body = spec.worldbody.add_body(name=f"ped{j}", mocap=True, pos=self._park(j))
            body.add_geom(
                name=f"ped{j}",
                type=mujoco.mjtGeom.mjGEOM_CYLINDER,
                size=[ped_radius_m, PED_HEIGHT_M / 2, 0],
                pos=[0, 0, PED_HEIGHT_M / 2],
                contype=dd.PEDESTRIAN_COLLISION_BITS.contype,
                conaffinity=dd.PEDESTRIAN_COLLISION_BITS.conaffinity,
                rgba=[0.9, 0.5, 0.2, 1],
            )
        self.model = spec.compile()
        self.data = mujoco.MjData(self.model)
        self._spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
        self._nstate = mujoco.mj_stateSize(self.model, self._spec)
        self._control_spec = mujoco.mjtState.mjSTATE_CTRL | mujoco.mjtState.mjSTATE_MOCAP_POS
        self._rollout = rollout.Rollout(nthread=0)  # runs on the calling thread: one episode per core
        self._park_xyz = np.array([self._park(j) for j in range(n_peds)]).reshape(n_peds, 3)
        self._ped_of_geom = np.full(self.model.ngeom + 1, -1, dtype=np.int64)  # [-1]: no geom hit
        for j in range(n_peds):
            self._ped_of_geom[self.model.geom(f"ped{j}").id] = j
        self._robot_body = self.model.body(dd.ROBOT_BODY).id

    @staticmethod
    def _park(j: int) -> list[float]:
        return [3.0 * j, 0.0, PARK_Z_M]

    def reset(self, pose: np.ndarray) -> None:
        """Robot at ``pose (3,)`` at rest, time zero, every pedestrian parked."""
        mujoco.mj_resetData(self.model, self.data)
        self.data.mocap_pos[:] = self._park_xyz
        dd.set_pose(self.model, self.data, pose)
        self._state = np.empty(self._nstate)
        mujoco.mj_getState(self.model, self.data, self._state, self._spec)
        self._warmstart = np.zeros(self.model.nv)

    def sync(self) -> mujoco.MjData:
        """``self.data`` brought to the latest state (rollouts leave it as scratch), for reading."""
        mujoco.mj_setState(self.model, self.data, self._state, self._spec)
        mujoco.mj_forward(self.model, self.data)
        return self.data

    @property
    def pose(self) -> np.ndarray:
        return dd.read_pose(self.model, self.sync())

    @property
    def twist(self) -> np.ndarray:
        return dd.read_twist(self.model, self.sync())

    def advance(self, wheel_ctrl: np.ndarray, ped_xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Run ``n`` physics steps with ``wheel_ctrl (n, 2)`` rad/s and pedestrians at ``ped_xy
        (n, P, 2)`` (NaN: absent) during each step. Returns the robot's ``poses (n, 3)`` and
        ``twists (n, 2)`` after each step."""
        n = len(wheel_ctrl)
        absent = np.isnan(ped_xy[..., :1])
        mocap = np.concatenate([np.where(absent, self._park_xyz[None, :, :2], ped_xy), PARK_Z_M * absent], -1)
        mocap = mocap.reshape(n, -1)
        control = np.concatenate([wheel_ctrl, mocap], axis=1)[None]
        states = np.empty((1, n, self._nstate))
        # Checks skipped: every shape here is built by this class (the checks cost 15 % of a call).
        # The solver's warm start carries over, so results do not depend on how steps are chunked.
        self._rollout.rollout(
            [self.model], [self.data], self._state[None], np.ascontiguousarray(control),
            initial_warmstart=self._warmstart[None],
            control_spec=int(self._control_spec), skip_checks=True, nstep=n, state=states,
            sensordata=np.empty((1, n, self.model.nsensordata)), chunk_size=1,
        )  # fmt: skip
        states = states[0]
        self._state = states[-1].copy()  # the next call starts here; self.data is only scratch
        self._warmstart = self.data.qacc_warmstart.copy()
        return dd.poses_from_state(self.model, states, self._spec), dd.twists_from_state(
            self.model, states, self._spec
        )

    # ---------------------------------------------------------------- sensing

    def cast_rays(
        self, pose: np.ndarray, ped_xy: np.ndarray, angles_rad: np.ndarray, range_m: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """Level rays from the robot at ``pose (3,)`` at ``LIDAR_HEIGHT_M``, at ``angles_rad (B,)``
        from its heading, with the pedestrians at ``ped_xy (P, 2)`` (NaN: absent), by MuJoCo's own
        ray casting against the compiled scene (obstacles and pedestrian cylinders; the robot's
        own body is left out). Returns ``dist (B,)`` to the first hit (``inf`` within none of
        ``range_m``) and ``ped (B,)``, the pedestrian slot hit (-1: an obstacle or nothing)."""
        m, d = self.model, self.data
        # self.data is the rollout's scratch: bring the robot to its state and the people to now.
        mujoco.mj_setState(m, d, self._state, self._spec)
        absent = np.isnan(ped_xy[:, :1])
        d.mocap_pos[:] = np.concatenate(
            [np.where(absent, self._park_xyz[:, :2], ped_xy), PARK_Z_M * absent], -1
        )
        mujoco.mj_kinematics(m, d)
        heading = pose[2] + np.asarray(angles_rad, dtype=np.float64)
        n = len(heading)
        vec = np.zeros((n, 3))
        vec[:, 0], vec[:, 1] = np.cos(heading), np.sin(heading)
        geomid = np.empty(n, dtype=np.int32)
        dist = np.empty(n)
        origin = np.array([pose[0], pose[1], LIDAR_HEIGHT_M])
        mujoco.mj_multiRay(
            m, d, origin, vec.reshape(-1), None, 1, self._robot_body, geomid, dist, None, n, range_m
        )
        missed = (geomid < 0) | (dist > range_m)
        return np.where(missed, np.inf, dist), np.where(missed, -1, self._ped_of_geom[geomid])
