"""The differential-drive robot: kinematics, parameter checks and real MuJoCo physics (no mocks).

Tolerances (also in robots/README.md):
- steady-state tracking of a commanded (v, w): within 5% (+0.005 m/s, +0.01 rad/s absolute);
- unicycle agreement: final position within 2% of the distance travelled and yaw within 0.05 rad
  when integrating the commanded (ramped) twist, within 1% when integrating the measured twist;
- 10 simulated minutes of random commands: no NaN, no MuJoCo warning, |z| < 5 mm, tilt < 1 degree.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
import pytest
from mujoco import rollout

from simcrowd.core.errors import ConfigError, UnknownNameError
from simcrowd.simulation.robots.diff_drive import (
    BASE_GEOM,
    DIFF_DRIVE,
    FLOOR_GEOM,
    PEDESTRIAN_COLLISION_BITS,
    ROBOT_BASE_COLLISION_BITS,
    ROBOT_BODY,
    ROBOT_WHEEL_COLLISION_BITS,
    ROBOTS,
    ROOT_JOINT,
    STATIC_COLLISION_BITS,
    WHEEL_ACTUATORS,
    body_twist,
    clip_command,
    make_robot,
    poses_from_qpos,
    poses_from_state,
    read_pose,
    read_twist,
    read_wheel_speeds,
    root_qpos_adr,
    root_qvel_adr,
    scene_spec,
    set_pose,
    state_qpos_qvel,
    twists_from_state,
    unicycle_step,
    wheel_ctrl_adr,
    wheel_ramp,
    wheel_speeds,
    wrap_angle,
)

P = DIFF_DRIVE
CONTROL_PERIOD_S = 0.1  # 10 Hz, as the planner runs
FULL = mujoco.mjtState.mjSTATE_FULLPHYSICS


@pytest.fixture(scope="module")
def model() -> mujoco.MjModel:
    return scene_spec(P).compile()


def steps_per_period(model: mujoco.MjModel) -> int:
    n = round(CONTROL_PERIOD_S / model.opt.timestep)
    assert math.isclose(n * model.opt.timestep, CONTROL_PERIOD_S), (
        "control period not a whole number of steps"
    )
    return n


def drive(model: mujoco.MjModel, data: mujoco.MjData, v: float, w: float, duration_s: float) -> np.ndarray:
    """Command (v, w) at 10 Hz through wheel_ramp for duration_s; per physics step
    (measured v, measured w, ctrl-implied v, ctrl-implied w), shape (n, 4)."""
    n = steps_per_period(model)
    target = wheel_speeds(P, v, w)
    out = []
    for _ in range(round(duration_s / CONTROL_PERIOD_S)):
        for ctrl in wheel_ramp(P, data.ctrl[wheel_ctrl_adr(model)], target, n, model.opt.timestep):
            data.ctrl[wheel_ctrl_adr(model)] = ctrl
            mujoco.mj_step(model, data)
            out.append([*read_twist(model, data), *body_twist(P, ctrl)])
    return np.array(out)


def warnings(data: mujoco.MjData) -> dict[str, int]:
    return {
        mujoco.mjtWarning(i).name: data.warning[i].number
        for i in range(int(mujoco.mjtWarning.mjNWARNING))
        if data.warning[i].number
    }


# --- parameters and registry ----------------------------------------------------------------------


def test_shipped_params_are_a_realistic_indoor_robot() -> None:
    assert make_robot("diff-drive") is P and ROBOTS == {"diff-drive": P}
    assert 0.25 <= P.radius_m <= 0.4 and 10 <= P.mass_kg <= 20
    assert 0.8 <= P.max_speed_m_s <= 1.5 and 0.5 <= P.max_accel_m_s2 <= 2.0
    assert P.max_turn_rate_rad_s == pytest.approx(2 * P.max_speed_m_s / P.wheel_base_m)
    assert 0.002 <= P.timestep_s <= 0.005
    assert P.mjcf_path.is_file() and P.mjcf_path.suffix == ".xml"


def test_unknown_robot_suggests_the_closest_name() -> None:
    with pytest.raises(UnknownNameError, match="did you mean 'diff-drive'"):
        make_robot("difdrive")


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("radius_m", -0.3),
        ("wheel_radius_m", 0.0),
        ("wheel_base_m", 0.7),  # wider than the footprint
        ("mass_kg", float("nan")),
        ("max_wheel_speed_rad_s", float("inf")),
        ("max_wheel_accel_rad_s2", "fast"),
        ("timestep_s", 0.0),
        ("timestep_s", 0.05),
        ("mjcf_path", P.mjcf_path.with_name("missing.xml")),
        ("name", ""),
    ],
)
def test_bad_params_raise_config_error_naming_the_field(field: str, value: Any) -> None:
    with pytest.raises(ConfigError, match=field):
        dataclasses.replace(P, **{field: value})


@pytest.mark.parametrize(
    ("field", "value"),
    [("radius_m", 0.35), ("wheel_radius_m", 0.1), ("wheel_base_m", 0.4), ("mass_kg", 12.0)],
)
def test_scene_refuses_params_that_disagree_with_the_mjcf(field: str, value: Any) -> None:
    with pytest.raises(ConfigError, match=field):
        scene_spec(dataclasses.replace(P, **{field: value}))


def test_model_matches_the_named_contract(model: mujoco.MjModel) -> None:
    root = model.joint(ROOT_JOINT)
    assert root.type[0] == mujoco.mjtJoint.mjJNT_FREE and model.body(root.bodyid[0]).name == ROBOT_BODY
    base = model.geom(BASE_GEOM)
    assert base.type[0] == mujoco.mjtGeom.mjGEOM_CYLINDER and base.size[0] == pytest.approx(P.radius_m)
    assert model.body_subtreemass[model.body(ROBOT_BODY).id] == pytest.approx(P.mass_kg)
    assert model.opt.timestep == P.timestep_s
    assert model.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    for name in WHEEL_ACTUATORS:
        act = model.actuator(name)
        # A velocity actuator: force = kv * (ctrl - qvel).
        assert act.biastype[0] == mujoco.mjtBias.mjBIAS_AFFINE and act.biasprm[2] == -act.gainprm[0] < 0
        np.testing.assert_allclose(act.ctrlrange, [-P.max_wheel_speed_rad_s, P.max_wheel_speed_rad_s])
    assert list(wheel_ctrl_adr(model)) == [0, 1]


# --- kinematics -----------------------------------------------------------------------------------


def test_wheel_speeds_and_body_twist_round_trip() -> None:
    rng = np.random.default_rng(0)
    for v, w in rng.uniform(-2, 2, (100, 2)):
        assert body_twist(P, wheel_speeds(P, v, w)) == pytest.approx((v, w), abs=1e-12)
    # Forward is both wheels forward; counter-clockwise is the right wheel faster.
    left, right = wheel_speeds(P, 0.0, 1.0)
    assert right > 0 > left and wheel_speeds(P, 1.0, 0.0) == pytest.approx([12.5, 12.5])


def test_clip_command_respects_limits_and_keeps_curvature() -> None:
    rng = np.random.default_rng(1)
    for v, w in rng.uniform(-3, 3, (200, 2)) * [P.max_speed_m_s, P.max_turn_rate_rad_s]:
        cv, cw = clip_command(P, v, w)
        assert np.max(np.abs(wheel_speeds(P, cv, cw))) <= P.max_wheel_speed_rad_s * (1 + 1e-12)
        assert cv * w == pytest.approx(cw * v, abs=1e-12)  # same curvature
        assert abs(cv) <= abs(v) and abs(cw) <= abs(w)
    assert clip_command(P, 0.5, 0.3) == (0.5, 0.3)  # within limits: untouched
    assert clip_command(P, 0.0, 0.0) == (0.0, 0.0)
    assert clip_command(P, 10.0, 0.0) == pytest.approx((P.max_speed_m_s, 0.0))
    assert clip_command(P, 0.0, -100.0) == pytest.approx((0.0, -P.max_turn_rate_rad_s))


def test_wheel_ramp_respects_the_acceleration_limit() -> None:
    dt = P.timestep_s
    ramp = wheel_ramp(P, np.array([0.0, 5.0]), np.array([14.0, -30.0]), 400, dt)
    assert ramp.shape == (400, 2)
    steps = np.diff(np.vstack([[0.0, 5.0], ramp]), axis=0)
    assert np.max(np.abs(steps)) <= P.max_wheel_accel_rad_s2 * dt * (1 + 1e-12)
    np.testing.assert_allclose(ramp[-1], [14.0, -P.max_wheel_speed_rad_s])  # target clipped, reached
    np.testing.assert_allclose(ramp[0], [P.max_wheel_accel_rad_s2 * dt, 5.0 - P.max_wheel_accel_rad_s2 * dt])
    # Already there: constant.
    np.testing.assert_array_equal(wheel_ramp(P, np.array([3.0, 3.0]), np.array([3.0, 3.0]), 5, dt), 3.0)
    with pytest.raises(ValueError):
        wheel_ramp(P, np.zeros(2), np.ones(2), 0, dt)


def test_unicycle_step_is_exact_on_arcs_and_lines() -> None:
    start = np.array([1.0, -2.0, 0.3])
    # Straight line (w = 0).
    np.testing.assert_allclose(
        unicycle_step(start, 2.0, 0.0, 1.5), [1 + 3 * math.cos(0.3), -2 + 3 * math.sin(0.3), 0.3]
    )
    # A full circle comes back; half a circle is a diameter away, left of the heading.
    radius, period = 2.0, 4.0
    v, w = 2 * math.pi * radius / period, 2 * math.pi / period
    np.testing.assert_allclose(unicycle_step(start, v, w, period), start, atol=1e-12)
    half = unicycle_step(start, v, w, period / 2)
    left = np.array([-math.sin(0.3), math.cos(0.3)])
    np.testing.assert_allclose(half[:2], start[:2] + 2 * radius * left, atol=1e-12)
    assert half[2] == pytest.approx(wrap_angle(0.3 + math.pi))
    # Against fine Euler integration, and one long step equals many short ones.
    pose = start.copy()
    for _ in range(100_000):
        pose = pose + 1e-5 * np.array([0.7 * math.cos(pose[2]), 0.7 * math.sin(pose[2]), -1.3])
    np.testing.assert_allclose(unicycle_step(start, 0.7, -1.3, 1.0)[:2], pose[:2], atol=1e-5)
    many = start
    for _ in range(10):
        many = unicycle_step(many, 0.7, -1.3, 0.1)
    np.testing.assert_allclose(many, unicycle_step(start, 0.7, -1.3, 1.0), atol=1e-12)
    # Vectorised over poses and commands; tiny w is continuous with w = 0.
    batch = unicycle_step(np.tile(start, (3, 1)), np.array([1.0, 1.0, 1.0]), np.array([0.0, 1e-9, 1.0]), 0.5)
    assert batch.shape == (3, 3)
    np.testing.assert_allclose(batch[0], batch[1], atol=1e-9)
    np.testing.assert_allclose(batch[2], unicycle_step(start, 1.0, 1.0, 0.5))


# --- the scene ------------------------------------------------------------------------------------


def add_pedestrian(spec: mujoco.MjSpec, name: str, xy: tuple[float, float]) -> None:
    """What the world does: a mocap body holding a person-sized cylinder."""
    body = spec.worldbody.add_body(name=name, mocap=True, pos=[xy[0], xy[1], 0.0])
    body.add_geom(
        name=f"{name}_geom",
        type=mujoco.mjtGeom.mjGEOM_CYLINDER,
        size=[0.25, 0.85, 0.0],
        pos=[0.0, 0.0, 0.85],
        contype=PEDESTRIAN_COLLISION_BITS.contype,
        conaffinity=PEDESTRIAN_COLLISION_BITS.conaffinity,
    )


def contact_pairs(model: mujoco.MjModel, data: mujoco.MjData) -> set[tuple[str, str]]:
    pairs = (sorted((model.geom(c.geom1).name, model.geom(c.geom2).name)) for c in data.contact[: data.ncon])
    return {(a, b) for a, b in pairs}


def test_spec_with_mocap_pedestrians_compiles_and_they_touch_nothing() -> None:
    spec = scene_spec(P)
    add_pedestrian(spec, "touching", (0.5, 0.0))  # overlaps the robot base (0.30 + 0.25 > 0.5)
    add_pedestrian(spec, "beside", (0.35, 0.35))  # overlaps "touching" and the base
    add_pedestrian(spec, "alone", (3.0, 0.0))
    model = spec.compile()
    assert model.nmocap == 3
    data = mujoco.MjData(model)
    set_pose(model, data, np.zeros(3))
    pairs = contact_pairs(model, data)
    # Overlapping pedestrians touch neither the base nor each other nor the floor: the only contacts
    # are the wheels and casters on the floor.
    assert pairs == {
        ("caster_front", FLOOR_GEOM),
        ("caster_rear", FLOOR_GEOM),
        (FLOOR_GEOM, "left_wheel_geom"),
        (FLOOR_GEOM, "right_wheel_geom"),
    }

    # The bits in the compiled model are the documented ones.
    def bits(name: str) -> tuple[int, int]:
        g = model.geom(name)
        return int(g.contype[0]), int(g.conaffinity[0])

    assert bits(BASE_GEOM) == ROBOT_BASE_COLLISION_BITS and bits(FLOOR_GEOM) == STATIC_COLLISION_BITS
    for name in ("left_wheel_geom", "right_wheel_geom", "caster_front", "caster_rear"):
        assert bits(name) == ROBOT_WHEEL_COLLISION_BITS
    for name in ("touching_geom", "beside_geom", "alone_geom"):
        assert bits(name) == PEDESTRIAN_COLLISION_BITS == (0, 0)

    # A pedestrian walking straight through the robot at 1.5 m/s leaves it where it stood (mocap
    # bodies have infinite mass: any contact would throw it), and the physics stays sane.
    walker = model.body("alone").mocapid[0]
    data.mocap_pos[model.body("touching").mocapid[0]] = [50.0, 50.0, 0.0]
    data.mocap_pos[model.body("beside").mocapid[0]] = [-50.0, 50.0, 0.0]
    start = read_pose(model, data)
    for k in range(round(4.0 / model.opt.timestep)):
        data.mocap_pos[walker] = [3.0 - 1.5 * k * model.opt.timestep, 0.05, 0.0]
        mujoco.mj_step(model, data)
        assert not any("alone_geom" in pair for pair in contact_pairs(model, data))
        assert np.abs(read_twist(model, data)).max() < 1e-3
    assert data.mocap_pos[walker][0] < -2.5  # it walked all the way through
    np.testing.assert_allclose(read_pose(model, data), start, atol=1e-3)
    assert np.all(np.isfinite(data.qpos)) and not warnings(data)
    assert abs(data.qpos[root_qpos_adr(model) + 2]) < 0.005  # still on its wheels


def test_the_mjcf_collision_bits_must_be_the_documented_ones(tmp_path: Path) -> None:
    xml = P.mjcf_path.read_text().replace(
        'contype="0" conaffinity="1" rgba="0.2', 'contype="2" conaffinity="1" rgba="0.2'
    )
    assert xml != P.mjcf_path.read_text()
    (tmp_path / "robot.xml").write_text(xml)
    bad = dataclasses.replace(P, mjcf_path=tmp_path / "robot.xml")
    with pytest.raises(
        ConfigError, match=r"'robot_base' has \(contype, conaffinity\) \(2, 1\), expected \(0, 1\)"
    ):
        scene_spec(bad)


def test_set_pose_rests_on_the_floor_and_reads_back(model: mujoco.MjModel) -> None:
    data = mujoco.MjData(model)
    data.qvel[:] = 1.0
    data.ctrl[:] = 5.0
    set_pose(model, data, np.array([2.0, -1.0, 3.0]))
    np.testing.assert_allclose(read_pose(model, data), [2.0, -1.0, 3.0])
    np.testing.assert_array_equal(read_twist(model, data), [0.0, 0.0])
    assert not data.ctrl.any()
    mujoco.mj_step(model, data, 400)  # 2 s: it settles without drifting or bouncing
    np.testing.assert_allclose(read_pose(model, data), [2.0, -1.0, 3.0], atol=1e-4)
    assert abs(data.qpos[root_qpos_adr(model) + 2]) < 1e-3
    with pytest.raises(ValueError):
        set_pose(model, data, np.array([0.0, float("nan"), 0.0]))


def test_read_twist_follows_the_free_joint_conventions(model: mujoco.MjModel) -> None:
    """Free-joint qvel: linear in the world frame, angular in the body frame; check on a tilted body."""
    data = mujoco.MjData(model)
    a, d = root_qpos_adr(model), root_qvel_adr(model)
    quat = np.array([0.9, 0.2, 0.3, 0.1]) / np.linalg.norm([0.9, 0.2, 0.3, 0.1])
    data.qpos[a : a + 7] = [0.0, 0.0, 1.0, *quat]
    data.qvel[d : d + 6] = [0.1, 0.2, 0.3, 0.4, 0.5, 0.6]
    mujoco.mj_forward(model, data)
    rot = data.xmat[model.body(ROBOT_BODY).id].reshape(3, 3)
    yaw = math.atan2(rot[1, 0], rot[0, 0])
    np.testing.assert_allclose(read_pose(model, data)[2], yaw)
    v_expected = 0.1 * math.cos(yaw) + 0.2 * math.sin(yaw)
    w_expected = (rot @ [0.4, 0.5, 0.6])[2]
    np.testing.assert_allclose(read_twist(model, data), [v_expected, w_expected])
    # The position does move with the world-frame linear velocity.
    qpos = data.qpos.copy()
    mujoco.mj_integratePos(model, qpos, data.qvel, 1e-6)
    np.testing.assert_allclose((qpos[a : a + 3] - data.qpos[a : a + 3]) / 1e-6, [0.1, 0.2, 0.3])


# --- physics ----------------------------------------------------------------------------------------

TRACK_SEGMENTS = [  # (v m/s, w rad/s), driven one after the other
    (0.8, 0.0),
    (-0.5, 0.0),
    (0.0, 1.5),
    (0.6, 0.8),
    (0.5, -1.0),
    (1.1, 0.3),
    (0.0, -5.0),
    (-0.4, -0.6),
]


def test_commanded_twist_is_tracked_in_steady_state(model: mujoco.MjModel) -> None:
    data = mujoco.MjData(model)
    set_pose(model, data, np.zeros(3))
    for v, w in TRACK_SEGMENTS:
        assert clip_command(P, v, w) == (v, w), "test command outside the limits"
        # Ramp time at the wheel acceleration limit, then 1 s to settle and 1 s to measure over.
        ramp_s = np.max(np.abs(wheel_speeds(P, v, w) - data.ctrl)) / P.max_wheel_accel_rad_s2
        log = drive(model, data, v, w, math.ceil(ramp_s / CONTROL_PERIOD_S) * CONTROL_PERIOD_S + 2.0)
        settled = log[-round(1.0 / model.opt.timestep) :, :2].mean(axis=0)
        assert abs(settled[0] - v) <= 0.05 * abs(v) + 0.005, (v, w, settled)
        assert abs(settled[1] - w) <= 0.05 * abs(w) + 0.01, (v, w, settled)
        np.testing.assert_allclose(
            read_wheel_speeds(model, data), wheel_speeds(P, v, w), rtol=0.05, atol=0.05
        )


@pytest.mark.parametrize(
    ("v", "w", "duration_s"), [(0.8, 0.0, 5.0), (0.6, 0.5, 6.0), (1.0, -1.2, 5.0), (-0.4, 0.3, 5.0)]
)
def test_runs_agree_with_the_unicycle_model(
    model: mujoco.MjModel, v: float, w: float, duration_s: float
) -> None:
    data = mujoco.MjData(model)
    start = np.array([1.0, -2.0, 0.3])
    set_pose(model, data, start)
    log = drive(model, data, v, w, duration_s)
    dt = model.opt.timestep
    by_measured, by_command = start.copy(), start.copy()
    for mv, mw, cv, cw in log:
        by_measured = unicycle_step(by_measured, mv, mw, dt)
        by_command = unicycle_step(by_command, cv, cw, dt)
    distance = np.sum(np.abs(log[:, 0])) * dt
    final = read_pose(model, data)
    assert distance > 1.5
    assert np.linalg.norm(final[:2] - by_command[:2]) < 0.02 * distance
    assert abs(wrap_angle(final[2] - by_command[2])) < 0.05
    assert np.linalg.norm(final[:2] - by_measured[:2]) < 0.01 * distance
    assert abs(wrap_angle(final[2] - by_measured[2])) < 1e-3


def random_command_ctrl(model: mujoco.MjModel, minutes: float, seed: int) -> np.ndarray:
    """Wheel ctrl (n_steps, 2) for random in-limit (v, w) commands at 10 Hz, ramped by wheel_ramp.

    The ramp depends only on the previous ctrl, not on the simulated state, so it can be built ahead.
    """
    rng = np.random.default_rng(seed)
    n = steps_per_period(model)
    periods = round(minutes * 60 / CONTROL_PERIOD_S)
    out = np.empty((periods * n, 2))
    current = np.zeros(2)
    for k in range(periods):
        v = rng.uniform(-P.max_speed_m_s, P.max_speed_m_s)
        w = rng.uniform(-P.max_turn_rate_rad_s, P.max_turn_rate_rad_s)
        out[k * n : (k + 1) * n] = ramp = wheel_ramp(
            P, current, wheel_speeds(P, *clip_command(P, v, w)), n, model.opt.timestep
        )
        current = ramp[-1]
    return out


def test_ten_minutes_of_random_commands_stay_stable(model: mujoco.MjModel) -> None:
    data = mujoco.MjData(model)
    set_pose(model, data, np.zeros(3))
    state0 = np.empty(mujoco.mj_stateSize(model, FULL))
    mujoco.mj_getState(model, data, state0, FULL)
    ctrl = random_command_ctrl(model, 10.0, seed=3)
    assert len(ctrl) * model.opt.timestep == pytest.approx(600.0)
    states, _ = rollout.rollout(model, data, state0, ctrl[None])  # (1, n_steps, nstate)
    assert np.all(np.isfinite(states))
    assert not warnings(data)
    qpos, _ = state_qpos_qvel(model, states[0])
    a = root_qpos_adr(model)
    assert np.max(np.abs(qpos[:, a + 2])) < 0.005  # base height [m]
    qx, qy = qpos[:, a + 4], qpos[:, a + 5]
    tilt = np.degrees(np.arccos(np.clip(1 - 2 * (qx**2 + qy**2), -1, 1)))
    assert np.max(tilt) < 1.0
    twists = twists_from_state(model, states[0])
    assert np.max(np.abs(twists[:, 0])) <= P.max_speed_m_s * 1.05
    assert np.max(np.abs(twists[:, 1])) <= P.max_turn_rate_rad_s * 1.05


def test_warning_check_can_fail(
    model: mujoco.MjModel, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The stability test's warning check sees warnings raised inside rollout."""
    monkeypatch.chdir(tmp_path)  # MuJoCo appends warnings to MUJOCO_LOG.TXT in the working directory
    data = mujoco.MjData(model)
    set_pose(model, data, np.zeros(3))
    state0 = np.empty(mujoco.mj_stateSize(model, FULL))
    mujoco.mj_getState(model, data, state0, FULL)
    rollout.rollout(model, data, state0, np.full((1, 3, 2), np.nan))
    assert "mjWARN_BADCTRL" in warnings(data)


def test_state_helpers_match_direct_reads(model: mujoco.MjModel) -> None:
    data = mujoco.MjData(model)
    set_pose(model, data, np.array([0.5, 0.5, -1.0]))
    state0 = np.empty(mujoco.mj_stateSize(model, FULL))
    mujoco.mj_getState(model, data, state0, FULL)
    ctrl = random_command_ctrl(model, 0.05, seed=4)
    states, _ = rollout.rollout(model, data, state0, ctrl[None])
    set_pose(model, data, np.array([0.5, 0.5, -1.0]))
    poses, twists = [], []
    for c in ctrl:
        data.ctrl[:] = c
        mujoco.mj_step(model, data)
        poses.append(read_pose(model, data))
        twists.append(read_twist(model, data))
    np.testing.assert_allclose(poses_from_state(model, states[0]), poses, atol=1e-12)
    np.testing.assert_allclose(twists_from_state(model, states[0]), twists, atol=1e-12)
    # A QPOS | QVEL signature, and qpos alone.
    sig = mujoco.mjtState.mjSTATE_QPOS | mujoco.mjtState.mjSTATE_QVEL
    small = np.empty(mujoco.mj_stateSize(model, sig))
    mujoco.mj_getState(model, data, small, sig)
    np.testing.assert_allclose(poses_from_state(model, small[None], sig)[0], poses[-1])
    np.testing.assert_allclose(twists_from_state(model, small, sig), twists[-1])
    np.testing.assert_allclose(poses_from_qpos(model, data.qpos[None, None]), [[poses[-1]]])
    with pytest.raises(ValueError):
        poses_from_state(model, small, FULL)  # wrong length for the signature
