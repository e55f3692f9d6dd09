"""The Panda model against Franka's published data: kinematics, limits, and the velocity servo."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from ula.envs import robot

N_CONFIGS = 25


@pytest.fixture(scope="module")
def model() -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_path(str(robot.PANDA_XML))


@pytest.fixture(scope="module")
def qpos_adr(model) -> np.ndarray:
    return np.array([model.joint(n).qposadr[0] for n in robot.JOINT_NAMES])


def random_configs(n: int, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).uniform(robot.Q_MIN, robot.Q_MAX, (n, robot.N_JOINTS))


def kinematics_at(model, qpos_adr, q: np.ndarray) -> mujoco.MjData:
    data = mujoco.MjData(model)
    data.qpos[qpos_adr] = q
    mujoco.mj_kinematics(model, data)
    return data


def rot_z(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


@pytest.mark.parametrize("q", list(random_configs(N_CONFIGS)), ids=[f"q{i}" for i in range(N_CONFIGS)])
def test_flange_and_link7_match_modified_dh(model, qpos_adr, q):
    data = kinematics_at(model, qpos_adr, q)
    t = robot.dh_forward_kinematics(q)
    np.testing.assert_allclose(data.site("flange").xpos, t[:3, 3], atol=1e-6)
    np.testing.assert_allclose(data.body("link7").xmat.reshape(3, 3), t[:3, :3], atol=1e-6)
    # The flange site carries link7's orientation.
    np.testing.assert_allclose(data.site("flange").xmat.reshape(3, 3), t[:3, :3], atol=1e-6)


def test_dh_table_at_zero_configuration():
    # Hand-computed from the DH table: at q = 0 the arm is stretched up, the flange points down (z7 = -z0).
    t = robot.dh_forward_kinematics(np.zeros(7))
    np.testing.assert_allclose(t[:3, 3], [0.088, 0.0, 0.333 + 0.316 + 0.384 - 0.107], atol=1e-12)
    np.testing.assert_allclose(t[:3, 2], [0.0, 0.0, -1.0], atol=1e-12)


def test_fingertip_site_is_beyond_the_flange_along_z7(model, qpos_adr):
    for q in random_configs(N_CONFIGS, seed=1):
        data = kinematics_at(model, qpos_adr, q)
        z7 = data.body("link7").xmat.reshape(3, 3)[:, 2]
        np.testing.assert_allclose(data.site("ee").xpos, data.site("flange").xpos + robot.FINGERTIP_OFFSET * z7,
                                   atol=1e-6)
        t = robot.dh_forward_kinematics(q, tool_offset=robot.FLANGE_D + robot.FINGERTIP_OFFSET)
        np.testing.assert_allclose(data.site("ee").xpos, t[:3, 3], atol=1e-6)


def test_fingertip_positions_of_many_poses_are_the_sites(model, qpos_adr):
    configs = random_configs(N_CONFIGS, seed=3)
    sites = np.array([kinematics_at(model, qpos_adr, q).site("ee").xpos for q in configs])
    np.testing.assert_allclose(robot.fingertip_positions(np.array(configs)), sites, atol=1e-6)


def test_fingertip_jacobians_of_many_poses_are_mujocos(model, qpos_adr):
    configs = random_configs(N_CONFIGS, seed=4)
    dofs = [model.joint(n).dofadr[0] for n in robot.JOINT_NAMES]
    site = model.site("ee").id
    _, jacs = robot.fingertip_kinematics(np.array(configs))
    for q, jac in zip(configs, jacs, strict=True):
        data = kinematics_at(model, qpos_adr, q)
        mujoco.mj_comPos(model, data)
        jp = np.zeros((3, model.nv))
        mujoco.mj_jacSite(model, data, jp, None, site)
        np.testing.assert_allclose(jac, jp[:, dofs], atol=1e-6)


def test_hand_is_yawed_minus_45_degrees_about_z7(model, qpos_adr):
    for q in random_configs(5, seed=2):
        data = kinematics_at(model, qpos_adr, q)
        link7 = data.body("link7").xmat.reshape(3, 3)
        # The model's quaternion has 7 significant digits.
        np.testing.assert_allclose(data.body("hand").xmat.reshape(3, 3), link7 @ rot_z(-np.pi / 4), atol=1e-6)


def test_home_pose_puts_fingertips_above_the_table_pointing_down(model, qpos_adr):
    data = kinematics_at(model, qpos_adr, robot.HOME_Q)
    np.testing.assert_allclose(data.site("ee").xpos, [0.42, 0.0, 0.20], atol=1e-3)
    hand = data.body("hand").xmat.reshape(3, 3)
    np.testing.assert_allclose(hand[:, 2], [0.0, 0.0, -1.0], atol=1e-6)  # approach axis down
    np.testing.assert_allclose(np.abs(hand[:, 1]), [0.0, 1.0, 0.0], atol=1e-6)  # fingers spread along base y


def test_joint_ranges_are_the_published_limits(model):
    for i, name in enumerate(robot.JOINT_NAMES):
        joint = model.joint(name)
        assert joint.type[0] == mujoco.mjtJoint.mjJNT_HINGE
        assert model.jnt_limited[joint.id]
        np.testing.assert_array_equal(joint.range, [robot.Q_MIN[i], robot.Q_MAX[i]])


def test_actuators_carry_velocity_and_torque_limits(model):
    for i, name in enumerate(robot.JOINT_NAMES):
        act = model.actuator(name)
        assert model.actuator_trnid[act.id, 0] == model.joint(name).id
        np.testing.assert_array_equal(act.ctrlrange, [-robot.QD_MAX[i], robot.QD_MAX[i]])
        np.testing.assert_array_equal(act.forcerange, [-robot.TAU_MAX[i], robot.TAU_MAX[i]])
        # The integrated set-point may never leave the joint range.
        np.testing.assert_array_equal(act.actrange, [robot.Q_MIN[i], robot.Q_MAX[i]])
        assert model.actuator_ctrllimited[act.id] and model.actuator_forcelimited[act.id]


def test_published_constants_are_consistent():
    assert np.all(robot.Q_MIN < robot.Q_MAX)
    assert np.all((robot.HOME_Q > robot.Q_MIN) & (robot.HOME_Q < robot.Q_MAX))
    assert robot.QD_MAX.shape == robot.QDD_MAX.shape == robot.TAU_MAX.shape == (7,)
    assert robot.FINGERTIP_OFFSET == pytest.approx(0.1034)
    assert robot.FLANGE_D == pytest.approx(0.107)


def _servo_data(model, qpos_adr, q0):
    data = mujoco.MjData(model)
    data.qpos[qpos_adr] = q0
    data.act[:7] = q0
    mujoco.mj_forward(model, data)
    return data


def test_velocity_servo_tracks_a_commanded_velocity(model, qpos_adr):
    qd = np.array([0.3, -0.2, 0.25, 0.3, -0.4, 0.3, 0.5])  # rad/s, well inside the limits
    data = _servo_data(model, qpos_adr, robot.HOME_Q)
    arm = np.array([model.actuator(n).id for n in robot.JOINT_NAMES])
    data.ctrl[arm] = qd
    n_steps = round(1.0 / model.opt.timestep)  # 1 s
    for _ in range(n_steps):
        mujoco.mj_step(model, data)
    q_mid = data.qpos[qpos_adr].copy()
    for _ in range(n_steps // 2):  # another 0.5 s at steady state
        mujoco.mj_step(model, data)
    np.testing.assert_allclose(data.qvel[:7], qd, rtol=1e-2)
    np.testing.assert_allclose((data.qpos[qpos_adr] - q_mid) / 0.5, qd, rtol=1e-2)
    assert data.warning.number.sum() == 0


def test_zero_command_holds_the_pose_against_gravity(model, qpos_adr):
    data = _servo_data(model, qpos_adr, robot.HOME_Q)
    for _ in range(500):  # 1 s
        mujoco.mj_step(model, data)
    np.testing.assert_allclose(data.qpos[qpos_adr], robot.HOME_Q, atol=1e-4)
