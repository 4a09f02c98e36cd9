"""The model layer against mathematics: closed forms, identities, finite
differences, and an independent URDF implementation (yourdfpy)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
import yourdfpy
from conftest import GRASPER_XACRO, SECTION5_XACRO, WRIST

import lapgrasp

G0 = 9.81  # [m/s^2], Pinocchio's default gravity


def _random_state(robot, seed):
    rng = np.random.default_rng(seed)
    q = robot.sample_configurations(1, seed)[0]
    return q, rng.normal(size=robot.nv), rng.normal(size=robot.nv)


def test_tip_position_equals_yourdfpy(grasper):
    urdf = yourdfpy.URDF.load(str(grasper.description.urdf_path), build_scene_graph=True, load_meshes=False)
    names = grasper.joint_names
    assert set(names) == set(urdf.actuated_joint_names)
    for q in grasper.sample_configurations(20, seed=1):
        urdf.update_cfg({n: q[grasper.joint(n).idx_q] for n in names})
        expected = urdf.get_transform("tip", "base_link")[:3, 3]
        np.testing.assert_allclose(grasper.frame_position(q, "tip"), expected, rtol=0, atol=1e-9)  # [m]
        # the mimic jaw follows jaw with multiplier -1, in both implementations
        jaw2 = urdf.get_transform("jaw_2", "base_link")
        pin.framesForwardKinematics(grasper.model, grasper.data, q)
        np.testing.assert_allclose(grasper.data.oMf[grasper.frame_id("jaw_2")].homogeneous, jaw2, atol=1e-9)


@pytest.mark.parametrize("fixture", ["grasper", "wrist", "section5"])
def test_mass_matrix_symmetric_positive_definite_within_reported_bounds(fixture, request):
    robot = request.getfixturevalue(fixture)
    alpha1, alpha2 = robot.mass_matrix_bounds(samples=64, seed=3)
    assert 0 < alpha1 <= alpha2
    for q in robot.sample_configurations(64, seed=3):
        M = robot.mass_matrix(q)
        np.testing.assert_array_equal(M, M.T)
        eig = np.linalg.eigvalsh(M)
        assert alpha1 * (1 - 1e-12) <= eig[0] and eig[-1] <= alpha2 * (1 + 1e-12)
        np.linalg.cholesky(M)  # raises if not positive definite


@pytest.fixture(scope="module")
def grasper_no_jaw():
    """Every grasper joint but the jaw, whose mimic twin Pinocchio's C and Y refuse."""
    return lapgrasp.load_robot(GRASPER_XACRO, joints=["roll", "wrist_pitch", "wrist_yaw", "spring_elongation"])


@pytest.mark.parametrize("fixture", ["grasper_no_jaw", "wrist", "section5"])
def test_regressor_times_parameters_equals_rnea(fixture, request):
    # Property 2: the dynamics are linear in the inertial parameters. The
    # armature term J a is added by rnea on top of the rigid-body regressor.
    robot = request.getfixturevalue(fixture)
    theta = robot.dynamic_parameters()
    armature = np.asarray(robot.model.armature)
    for seed in range(5):
        q, v, a = _random_state(robot, seed)
        tau = robot.rnea(q, v, a)
        np.testing.assert_allclose(robot.regressor(q, v, a) @ theta + armature * a, tau,
                                   rtol=1e-10, atol=1e-14 * np.abs(tau).max())


@pytest.mark.parametrize("fixture", ["grasper_no_jaw", "wrist", "section5"])
def test_mdot_minus_two_c_is_skew_symmetric(fixture, request):
    robot = request.getfixturevalue(fixture)
    h = 1e-6  # [s]
    for seed in range(5):
        q, v, _ = _random_state(robot, seed)
        dM = (robot.mass_matrix(pin.integrate(robot.model, q, v * h))
              - robot.mass_matrix(pin.integrate(robot.model, q, -v * h))) / (2 * h)
        N = dM - 2 * robot.coriolis_matrix(q, v)
        scale = max(np.abs(dM).max(), np.abs(robot.coriolis_matrix(q, v)).max())
        rounding = 1e-16 * np.abs(robot.mass_matrix(q)).max() / h
        # central difference: truncation O(h^2), rounding eps |M| / h
        np.testing.assert_allclose(N + N.T, 0.0, atol=1e-7 * scale + 100 * rounding)
        assert np.abs(N).max() > 1e3 * (1e-7 * scale + 100 * rounding)  # N itself is not ~0


def test_forward_dynamics_with_mimic_joints_inverts_rnea(grasper):
    # Pinocchio 4.1's aba refuses mimic joints; lapgrasp solves M a = tau - h instead
    for seed in range(5):
        q, v, a = _random_state(grasper, seed)
        tau = grasper.rnea(q, v, a)
        np.testing.assert_allclose(grasper.aba(q, v, tau), a, rtol=1e-9, atol=1e-9 * np.abs(a).max())


def test_mimic_models_refuse_coriolis_matrix_and_regressor(grasper):
    q, v, a = _random_state(grasper, 0)
    with pytest.raises(lapgrasp.ModelError, match="mimic joints.*lock the mimicked joint"):
        grasper.coriolis_matrix(q, v)
    with pytest.raises(lapgrasp.ModelError, match="computeJointTorqueRegressor"):
        grasper.regressor(q, v, a)


@pytest.mark.parametrize("fixture", ["grasper_no_jaw", "section5"])
def test_dynamics_terms_are_consistent(fixture, request):
    robot = request.getfixturevalue(fixture)
    for seed in range(5):
        q, v, a = _random_state(robot, seed)
        M, h, g = robot.mass_matrix(q), robot.nonlinear_effects(q, v), robot.gravity(q)
        tau = robot.rnea(q, v, a)
        np.testing.assert_allclose(M @ a + h, tau, rtol=1e-12, atol=1e-14 * np.abs(tau).max())
        np.testing.assert_allclose(robot.coriolis_matrix(q, v) @ v + g, h, rtol=1e-10, atol=1e-14 * np.abs(h).max())
        np.testing.assert_allclose(robot.aba(q, v, tau), a, rtol=1e-9, atol=1e-9 * np.abs(a).max())
        np.testing.assert_allclose(robot.nonlinear_effects(q, 0 * v), g, rtol=1e-12, atol=1e-16)


def _two_link(q, v, m1, m2, l1, l2, r):
    """Spong's planar two-link arm, uniform cylinders, gravity G0 in the plane."""
    lc1, lc2 = l1 / 2, l2 / 2
    I1, I2 = m1 * (3 * r**2 + l1**2) / 12, m2 * (3 * r**2 + l2**2) / 12
    c2 = np.cos(q[1])
    M = np.array([
        [m1 * lc1**2 + m2 * (l1**2 + lc2**2 + 2 * l1 * lc2 * c2) + I1 + I2, m2 * (lc2**2 + l1 * lc2 * c2) + I2],
        [m2 * (lc2**2 + l1 * lc2 * c2) + I2, m2 * lc2**2 + I2],
    ])
    hh = -m2 * l1 * lc2 * np.sin(q[1])
    C = np.array([[hh * v[1], hh * (v[0] + v[1])], [-hh * v[0], 0.0]])
    g = np.array([(m1 * lc1 + m2 * l1) * G0 * np.cos(q[0]) + m2 * lc2 * G0 * np.cos(q[0] + q[1]),
                  m2 * lc2 * G0 * np.cos(q[0] + q[1])])
    return M, C, g


@pytest.mark.parametrize("params", [
    {"m1": 1.0, "m2": 1.0, "l1": 1.0, "l2": 1.0, "radius": 0.02},
    {"m1": 2.0, "m2": 0.7, "l1": 0.8, "l2": 1.3, "radius": 0.05},
])
def test_section5_plant_equals_two_link_closed_form(params):
    robot = lapgrasp.load_robot(SECTION5_XACRO, args=params)
    p = dict(params, r=params["radius"])
    del p["radius"]
    rng = np.random.default_rng(7)
    for _ in range(10):
        q, v = rng.uniform(-np.pi, np.pi, 2), rng.normal(size=2)
        M, C, g = _two_link(q, v, **p)
        np.testing.assert_allclose(robot.mass_matrix(q), M, rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(robot.coriolis_matrix(q, v), C, rtol=1e-12, atol=1e-13)
        np.testing.assert_allclose(robot.gravity(q), g, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(robot.nonlinear_effects(q, v), C @ v + g, rtol=1e-12, atol=1e-12)


def test_reduced_model_is_the_full_model_restricted(grasper):
    q_full = grasper.sample_configurations(1, seed=11)[0]
    locked = {n: q_full[grasper.joint(n).idx_q] for n in grasper.joint_names if n not in WRIST}
    wrist = lapgrasp.load_robot(GRASPER_XACRO, joints=WRIST, q_locked=locked)
    idx = [grasper.joint(n).idx_v for n in WRIST]
    q = q_full[idx]
    np.testing.assert_allclose(wrist.mass_matrix(q), grasper.mass_matrix(q_full)[np.ix_(idx, idx)], rtol=1e-12)
    np.testing.assert_allclose(wrist.gravity(q), grasper.gravity(q_full)[idx], rtol=1e-10, atol=1e-15)
    np.testing.assert_allclose(wrist.frame_position(q), grasper.frame_position(q_full), atol=1e-12)
    assert wrist.visual_model.ngeoms == grasper.visual_model.ngeoms


def test_keeping_jaw_keeps_its_mimic_and_naming_the_mimic_is_an_error():
    robot = lapgrasp.load_robot(GRASPER_XACRO, joints=["jaw"])
    q = np.array([0.3])
    pin.framesForwardKinematics(robot.model, robot.data, q)
    r1 = robot.data.oMf[robot.frame_id("jaw_1")].rotation
    r2 = robot.data.oMf[robot.frame_id("jaw_2")].rotation
    np.testing.assert_allclose(r1.T @ r2, pin.utils.rotate("y", -0.6), atol=1e-12)  # jaws open 2 x 0.3 rad
    with pytest.raises(lapgrasp.ModelError, match="mimics 'jaw'"):
        lapgrasp.load_robot(GRASPER_XACRO, joints=["jaw_mimic"])


def test_armature_comes_from_transmissions_and_can_be_overridden(grasper):
    # rotor inertia 5e-10 kg m^2 x gear ratio 238^2
    assert grasper.joint("wrist_pitch").armature == pytest.approx(5e-10 * 238**2, rel=1e-12)
    assert grasper.joint("spring_elongation").armature == 0.0
    robot = lapgrasp.load_robot(GRASPER_XACRO, joints=WRIST, armature={"wrist_pitch": 0.0, "wrist_yaw": 1e-3})
    bare = lapgrasp.load_robot(GRASPER_XACRO, joints=WRIST, armature={"wrist_pitch": 0.0, "wrist_yaw": 0.0})
    q = np.array([0.2, -0.4])
    np.testing.assert_allclose(robot.mass_matrix(q) - bare.mass_matrix(q), np.diag([0.0, 1e-3]), atol=1e-15)


def test_damping_and_friction_are_parsed_for_the_simulator(wrist):
    np.testing.assert_array_equal(wrist.damping, [1e-4, 1e-4])
    robot = lapgrasp.load_robot(GRASPER_XACRO, joints=WRIST, args={"joint_friction": 0.002})
    v = np.array([0.5, -1e-6])
    expected = -1e-4 * v - 0.002 * np.tanh(v / lapgrasp.model.FRICTION_VELOCITY_SCALE)
    np.testing.assert_allclose(robot.passive_torque(v), expected, rtol=1e-15)
    # Pinocchio's own algorithms ignore both: rnea at rest under zero gravity is zero
    robot.model.gravity.linear[:] = 0.0
    np.testing.assert_allclose(robot.rnea(np.zeros(2), v, np.zeros(2)), 0.0, atol=1e-12)
    robot.model.gravity.linear[:] = [0, 0, -G0]


@pytest.mark.parametrize("name, nv", [("ur5", 6), ("panda", 8), ("double_pendulum", 2)])
def test_example_robot_data_robots_load_with_positive_definite_mass_matrix(name, nv):
    robot = lapgrasp.load_robot(f"example-robot-data:{name}")
    assert robot.nv == nv
    assert robot.visual_model.ngeoms > 0
    for q in robot.sample_configurations(16, seed=0):
        assert np.linalg.eigvalsh(robot.mass_matrix(q))[0] > 0


def test_lookups_name_the_valid_names(wrist):
    with pytest.raises(lapgrasp.FrameNotFound, match="unknown frame 'nope'; valid names: universe"):
        wrist.frame_id("nope")
    with pytest.raises(lapgrasp.JointNotFound, match="unknown joint 'roll'; valid names: wrist_pitch, wrist_yaw"):
        wrist.joint("roll")
    with pytest.raises(lapgrasp.JointNotFound, match="valid names: wrist_pitch, wrist_yaw"):
        wrist.joint_id("nope")
    with pytest.raises(KeyError):  # also a KeyError, for plain except clauses
        wrist.joint("nope")


def test_bad_joint_selection_is_rejected():
    with pytest.raises(lapgrasp.JointNotFound, match="unknown joint 'wrist'; valid names: roll, wrist_pitch"):
        lapgrasp.load_robot(GRASPER_XACRO, joints=["wrist"])
    with pytest.raises(lapgrasp.JointNotFound, match="unknown joint 'nope'"):
        lapgrasp.load_robot(GRASPER_XACRO, joints=WRIST, q_locked={"nope": 0.0})
    with pytest.raises(lapgrasp.ModelError, match="name a joint twice"):
        lapgrasp.load_robot(GRASPER_XACRO, joints=["roll", "roll"])
    with pytest.raises(lapgrasp.ModelError, match=r"q_locked has shape \(2,\); the full model needs \(5,\)"):
        lapgrasp.load_robot(GRASPER_XACRO, joints=WRIST, q_locked=np.zeros(2))
    with pytest.raises(lapgrasp.JointNotFound, match="unknown joint 'nope'"):
        lapgrasp.load_robot(GRASPER_XACRO, armature={"nope": 1.0})


def test_check_configuration(wrist):
    np.testing.assert_array_equal(wrist.check_configuration([0.1, 0.2]), [0.1, 0.2])
    with pytest.raises(lapgrasp.ModelError, match=r"shape \(3,\)"):
        wrist.check_configuration(np.zeros(3))
    with pytest.raises(lapgrasp.ModelError, match="non-finite"):
        wrist.check_configuration([np.nan, 0.0])


def test_with_model_rejects_other_sizes(wrist, section5):
    assert wrist.with_model(wrist.model.copy()).nv == 2
    with pytest.raises(lapgrasp.ModelError, match="nq=5"):
        wrist.with_model(lapgrasp.load_robot(GRASPER_XACRO).model)


def test_package_uris_resolve_through_package_dirs_and_ros_package_path(tmp_path, monkeypatch):
    """A URDF away from its package: refused with the fix named, then found by package_dirs or ROS_PACKAGE_PATH."""
    monkeypatch.delenv("ROS_PACKAGE_PATH", raising=False)
    meshes = tmp_path / "ws" / "mybot" / "meshes"
    meshes.mkdir(parents=True)
    (meshes / "tri.stl").write_text("solid t\nfacet normal 0 0 1\n outer loop\n  vertex 0 0 0\n  vertex 1 0 0\n"
                                    "  vertex 0 1 0\n endloop\nendfacet\nendsolid t\n")
    urdf = tmp_path / "elsewhere" / "bot.urdf"
    urdf.parent.mkdir()
    urdf.write_text(
        '<robot name="bot"><link name="base"/><link name="arm"><inertial><mass value="1"/>'
        '<inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial><visual><geometry>'
        '<mesh filename="package://mybot/meshes/tri.stl"/></geometry></visual></link>'
        '<joint name="j" type="revolute"><parent link="base"/><child link="arm"/><axis xyz="0 0 1"/>'
        '<limit lower="-1" upper="1" effort="1" velocity="1"/></joint></robot>')
    with pytest.raises(lapgrasp.DescriptionError, match="package://mybot/meshes/tri.stl could not be found; give "
                       "load_robot\\(..., package_dirs=\\[FOLDER\\]\\)"):
        lapgrasp.load_robot(str(urdf))
    with pytest.raises(lapgrasp.DescriptionNotFound, match="package_dirs: .* is not a folder"):
        lapgrasp.load_robot(str(urdf), package_dirs=[tmp_path / "nope"])
    found = lapgrasp.load_robot(str(urdf), package_dirs=[tmp_path / "ws"])
    assert Path(found.visual_model.geometryObjects[0].meshPath) == meshes / "tri.stl"
    monkeypatch.setenv("ROS_PACKAGE_PATH", f"{tmp_path / 'stale'}{os.pathsep}{tmp_path / 'ws'}")
    assert Path(lapgrasp.load_robot(str(urdf)).visual_model.geometryObjects[0].meshPath) == meshes / "tri.stl"


def test_load_robot_takes_a_pinocchio_model_or_robot_wrapper(section5, tmp_path):
    """An in-memory model or RobotWrapper is a robot like a URDF's: reduced, simulated, saved, read back."""
    import pinocchio as pin
    from pinocchio.robot_wrapper import RobotWrapper

    from lapgrasp.model import IN_MEMORY_PREFIX

    wrapper = RobotWrapper.BuildFromURDF(str(section5.description.urdf_path))
    robot = lapgrasp.load_robot(wrapper)
    assert robot.description.source == f"{IN_MEMORY_PREFIX}section5_two_link"
    assert robot.description.urdf_path is None
    assert len(robot.visual_model.geometryObjects) == len(section5.visual_model.geometryObjects) > 0
    q, v, a = np.array([0.3, -0.5]), np.array([0.2, 0.1]), np.array([1.0, -2.0])
    np.testing.assert_allclose(robot.rnea(q, v, a), section5.rnea(q, v, a), rtol=0, atol=1e-12)
    sample = pin.buildSampleModelManipulator()
    arm = lapgrasp.load_robot(sample, joints=[sample.names[1], sample.names[2]])
    assert arm.nv == 2 and sample.nv == 6  # the caller's model is not reduced in place
    controller = lapgrasp.ComputedTorque(robot, lapgrasp.Gains.of(2, 4.2, 2.4))
    result = lapgrasp.simulate(robot, controller, lapgrasp.paper_reference(), duration=0.5)
    result.save(tmp_path, "run")
    with pytest.raises(lapgrasp.LapgraspError, match="in-memory Pinocchio model"):
        lapgrasp.SimulationResult.from_csv(tmp_path / "run.csv")
    back = lapgrasp.SimulationResult.from_csv(tmp_path / "run.csv", robot=robot)
    np.testing.assert_array_equal(back.q, result.q)
    with pytest.raises(lapgrasp.ModelError, match="xacro args"):
        lapgrasp.load_robot(sample, args={"L1": "1"})


def test_with_effort_limit_is_a_copy_that_saturates(section5):
    weak = section5.with_effort_limit(30.0)
    np.testing.assert_array_equal(weak.effort_limit, [30.0, 30.0])
    assert section5.effort_limit[0] != 30.0  # the original keeps its URDF limits
    np.testing.assert_array_equal(section5.with_effort_limit([5.0, 7.0]).effort_limit, [5.0, 7.0])
    for bad in (0.0, -1.0, float("nan"), [1.0, 2.0, 3.0]):
        with pytest.raises(lapgrasp.ModelError, match="effort limit"):
            section5.with_effort_limit(bad)
    assert "Property 1" in section5.summary(samples=8) and "joint1" in section5.summary(samples=8)
