"""Generated, compiled dynamics against Pinocchio (the oracle), finite differences and identities.

Every plant is compiled once per session (UR5 and Panda take several seconds
each); compile_dynamics has already run lapgrasp.codegen.verify on it, and the
tests here compare again with their own calls to Pinocchio, tolerances at the
assertions.
"""

from __future__ import annotations

import logging
import os
import re
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from conftest import GRASPER_XACRO, REPO, SECTION5_XACRO, WRIST

import lapgrasp
from lapgrasp.codegen import (
    CacheWarning,
    compile_dynamics,
    generate,
    inertial_parameters,
    operation_counts,
    verify,
)
from lapgrasp.codegen.oracle import base_at_origin, unmimicked
from lapgrasp.exceptions import CodegenMismatch, LapgraspWarning, UnsupportedJoint

EPS = np.finfo(float).eps
RTOL = 1e-13  # generated against Pinocchio: a few hundred roundings of either side
SAMPLES = 12

PLANTS = {  # name -> (loader, frames): one frame per plant at least, and the children of mimic joints
    "section5": (lambda: lapgrasp.load_robot(SECTION5_XACRO), ["tip"]),
    "wrist": (lambda: lapgrasp.load_robot(GRASPER_XACRO, joints=WRIST), ["tip"]),
    "grasper": (lambda: lapgrasp.load_robot(GRASPER_XACRO), ["tip", "jaw_2"]),
    "ur5": (lambda: lapgrasp.load_robot("example-robot-data:ur5"), ["tool0"]),
    "panda": (lambda: lapgrasp.load_robot("example-robot-data:panda"), ["panda_hand_tcp", "panda_rightfinger"]),
}


@pytest.fixture(scope="module")
def compiled_plants():
    """``name -> (robot, compiled)``, compiled on first use and kept for the module."""
    cache: dict[str, tuple[lapgrasp.Robot, object]] = {}

    def get(name):
        if name not in cache:
            loader, frames = PLANTS[name]
            robot = loader()
            t0 = time.perf_counter()
            dyn = compile_dynamics(robot.model, frames=frames)  # verifies against Pinocchio too
            print(f"{name}: compiled in {time.perf_counter() - t0:.1f} s ({dyn.forward}), ops {dyn.operations}")
            cache[name] = robot, dyn
        return cache[name]

    return get


def states(robot, count=SAMPLES, seed=0):
    rng = np.random.default_rng(seed)
    for q in robot.sample_configurations(count, seed):
        yield q, rng.normal(size=robot.nv), rng.normal(size=robot.nv)


def relative_error(actual, expected, floor=0.0) -> float:
    return float(np.linalg.norm(np.asarray(actual) - expected) / max(np.linalg.norm(expected), floor, 1e-300))


def sym(M):
    return np.triu(M) + np.triu(M, 1).T


def call(fn, *args, shape):
    out = np.empty(shape)
    fn(*args, out)
    return out


# -- every function against Pinocchio ----------------------------------------------------


@pytest.mark.parametrize("plant", list(PLANTS))
def test_every_function_equals_pinocchio(plant, compiled_plants):
    robot, dyn = compiled_plants(plant)
    model, data, nv = robot.model, robot.model.createData(), robot.nv
    theta = inertial_parameters(model)
    origin = base_at_origin(model)
    origin_data = origin.createData()
    assert (dyn.nq, dyn.nv) == (robot.nq, robot.nv)
    assert dyn.frame_ids == tuple(robot.frame_id(f) for f in PLANTS[plant][1])
    worst: dict[str, float] = {}

    def check(name, actual, expected, rtol=RTOL, floor=0.0):
        err = relative_error(actual, expected, floor)
        worst[name] = max(worst.get(name, 0.0), err)
        assert err <= rtol, f"{plant} {name}: relative error {err:.2e} > {rtol:.0e}"

    for q, v, a in states(robot):
        check("rnea", call(dyn.rnea, theta, q, v, a, shape=nv), pin.rnea(model, data, q, v, a))
        M = call(dyn.crba, theta, q, shape=(nv, nv))
        Mp = sym(pin.crba(model, data, q))
        check("crba", M, Mp)
        assert np.array_equal(M, M.T)  # both triangles, the same numbers
        g = pin.computeGeneralizedGravity(model, data, q).copy()
        check("gravity", call(dyn.gravity, theta, q, shape=nv), g)
        h = pin.nonLinearEffects(model, data, q, v).copy()
        check("nle", call(dyn.nle, theta, q, v, shape=nv), h)
        tau = pin.rnea(model, data, q, v, a).copy()
        acc = call(dyn.aba, theta, q, v, tau, shape=nv)
        # two solves of M a = b each err by up to ~ nv cond(M) eps; Panda's cond(M) reaches ~1e3
        check("aba", acc, robot.aba(q, v, tau), rtol=max(RTOL, nv * np.linalg.cond(Mp) * EPS))
        check("aba", acc, a, rtol=max(RTOL, nv * np.linalg.cond(Mp) * EPS))  # it inverts rnea
        check("mass_times", call(dyn.mass_times, theta, q, v, shape=nv), Mp @ v)
        p, ctv, g2 = np.empty(nv), np.empty(nv), np.empty(nv)
        dyn.momentum_terms(theta, q, v, p, ctv, g2)
        np.testing.assert_array_equal(ctv, call(dyn.coriolis_transpose_times, theta, q, v, shape=nv))
        np.testing.assert_array_equal(p, call(dyn.mass_times, theta, q, v, shape=nv))
        np.testing.assert_array_equal(g2, call(dyn.gravity, theta, q, shape=nv))
        if not robot.has_mimic_joints:  # Pinocchio 4.1's C is wrong there: see the identity tests below
            C = pin.computeCoriolisMatrix(origin, origin_data, q, v)  # C does not depend on where the base is
            # relative to |C| |v|: C^T v sums products of that size, and Pinocchio's own result is right to
            # ~2e-14 of it (it cancels to 1e-12 of |C^T v| on the wrist, 46 cm from the origin)
            check("coriolis_transpose_times", ctv, C.T @ v, floor=np.linalg.norm(C) * np.linalg.norm(v))
        pin.forwardKinematics(model, data, q, v, a)
        pin.updateFramePlacements(model, data)
        pin.computeJointJacobians(model, data, q)
        for f in dyn.frames:
            check("frame_position", call(f.position, theta, q, shape=3), data.oMf[f.id].translation)
            Jp = pin.getFrameJacobian(model, data, f.id, pin.LOCAL_WORLD_ALIGNED)[:3]
            check("frame_jacobian", call(f.jacobian, theta, q, shape=(3, nv)), Jp)
            cp = pin.getFrameClassicalAcceleration(model, data, f.id, pin.LOCAL_WORLD_ALIGNED).linear
            check("frame_classical_acceleration", call(f.classical_acceleration, theta, q, v, a, shape=3), cp)
    print(plant, {k: f"{e:.1e}" for k, e in worst.items()})


@pytest.mark.parametrize("plant", ["wrist", "grasper"])
def test_armature_follows_pinocchios_convention(plant, compiled_plants):
    """rnea adds armature * a and crba has it on the diagonal, so rnea = M a + nle with that M."""
    robot, dyn = compiled_plants(plant)
    arm = np.asarray(robot.model.armature)
    assert arm.max() > 0
    theta = inertial_parameters(robot.model)
    bare = robot.model.copy()
    bare.armature = np.zeros(robot.nv)
    assert generate(bare) == generate(robot.model)  # the armature is an input, not in the source
    theta0 = inertial_parameters(bare)
    for q, v, a in states(robot, 4):
        M, M0 = call(dyn.crba, theta, q, shape=(robot.nv,) * 2), call(dyn.crba, theta0, q, shape=(robot.nv,) * 2)
        np.testing.assert_allclose(M - M0, np.diag(arm), rtol=0, atol=4 * EPS * np.abs(M).max())
        tau, h = call(dyn.rnea, theta, q, v, a, shape=robot.nv), call(dyn.nle, theta, q, v, shape=robot.nv)
        assert relative_error(tau, M @ a + h) <= RTOL
        np.testing.assert_allclose(tau - call(dyn.rnea, theta0, q, v, a, shape=robot.nv), arm * a,
                                   rtol=0, atol=4 * EPS * np.abs(tau).max())


# -- identities and finite differences ----------------------------------------------------


@pytest.mark.parametrize("plant", list(PLANTS))
def test_frame_jacobian_is_the_derivative_of_frame_position(plant, compiled_plants):
    robot, dyn = compiled_plants(plant)
    theta = inertial_parameters(robot.model)
    model, nv = robot.model, robot.nv
    h = 1e-5  # central differences: truncation h^2 |p'''| / 6 ~ 2e-11 m/rad, rounding eps |p| / h ~ 2e-11 m/rad
    for q, _, _ in states(robot, 4):
        for f in dyn.frames:
            J = call(f.jacobian, theta, q, shape=(3, nv))
            fd = np.empty((3, nv))
            for k in range(nv):
                dq = np.zeros(nv)
                dq[k] = h
                fd[:, k] = (call(f.position, theta, pin.integrate(model, q, dq), shape=3)
                            - call(f.position, theta, pin.integrate(model, q, -dq), shape=3)) / (2 * h)
            np.testing.assert_allclose(fd, J, rtol=0, atol=1e-9)  # [m/rad]: both bounds, 25x over


@pytest.mark.parametrize("plant", list(PLANTS))
def test_coriolis_transpose_satisfies_its_identities(plant, compiled_plants):
    """C + C^T = dM/dt and C v = nle - g give C^T v = dM/dt v - (nle - g), on mimic models too."""
    robot, dyn = compiled_plants(plant)
    theta = inertial_parameters(robot.model)
    model, nv = robot.model, robot.nv
    for q, v, _ in states(robot, 6):
        h = 1e-5 / np.linalg.norm(v)
        M_plus = call(dyn.crba, theta, pin.integrate(model, q, h * v), shape=(nv, nv))
        M_minus = call(dyn.crba, theta, pin.integrate(model, q, -h * v), shape=(nv, nv))
        Mdot = (M_plus - M_minus) / (2 * h)
        Cv = call(dyn.nle, theta, q, v, shape=nv) - call(dyn.gravity, theta, q, shape=nv)
        ctv = call(dyn.coriolis_transpose_times, theta, q, v, shape=nv)
        M = call(dyn.crba, theta, q, shape=(nv, nv)) - np.diag(model.armature)  # constant: it cancels exactly
        # central differences of M along v: rounding eps |M| / h, truncation (h |v|)^2 |M'''|; both below
        # 1e-9 of |M| |v|^2 for these plants
        scale = np.linalg.norm(M) * np.linalg.norm(v) ** 2
        assert np.linalg.norm(ctv - (Mdot @ v - Cv)) <= 1e-9 * scale
        if robot.has_mimic_joints:  # and exactly, against Pinocchio on the model without the mimic constraint
            um = unmimicked(model)
            ext = base_at_origin(um.model)
            v_ext = um.G @ v
            C_ext = pin.computeCoriolisMatrix(ext, ext.createData(), um.expand_q(q), v_ext)
            expected = um.G.T @ C_ext.T @ v_ext
            assert relative_error(ctv, expected, floor=np.linalg.norm(C_ext) * np.linalg.norm(v_ext)) <= RTOL
            # that model's M, reduced, is Pinocchio's M of the mimic model: the construction is sound
            M_ext = sym(pin.crba(um.model, um.model.createData(), um.expand_q(q)))
            arm = np.asarray(model.armature)
            assert relative_error(um.G.T @ M_ext @ um.G + np.diag(arm), sym(pin.crba(model, model.createData(), q))) \
                <= RTOL


@pytest.mark.parametrize("plant", ["section5", "wrist", "ur5"])
def test_pinocchios_coriolis_matrix_is_the_convention(plant, compiled_plants):
    """On models without mimic joints Pinocchio's C has dM/dt = C + C^T: the C whose C^T v is generated."""
    robot, _ = compiled_plants(plant)
    model, data = robot.model, robot.model.createData()
    for q, v, _ in states(robot, 4):
        C = pin.computeCoriolisMatrix(model, data, q, v).copy()
        h = 1e-6
        Mdot = (sym(pin.crba(model, data, pin.integrate(model, q, h * v)))
                - sym(pin.crba(model, data, pin.integrate(model, q, -h * v)))) / (2 * h)
        # central differences: rounding eps |M| / h ~ 2e-10 |M|, truncation h^2 |v|^3 |M'''| ~ 1e-11 |M|
        np.testing.assert_allclose(C + C.T, Mdot, rtol=0, atol=1e-8 * np.abs(sym(pin.crba(model, data, q))).max())


@pytest.mark.parametrize("plant", ["section5", "ur5"])
def test_frame_acceleration_is_jacobian_times_a_plus_drift(plant, compiled_plants):
    robot, dyn = compiled_plants(plant)
    theta = inertial_parameters(robot.model)
    model, data, nv = robot.model, robot.model.createData(), robot.nv
    for q, v, a in states(robot, 4):
        for f in dyn.frames:
            drift = call(f.classical_acceleration, theta, q, v, np.zeros(nv), shape=3)
            pin.forwardKinematics(model, data, q, v, np.zeros(nv))
            expected = pin.getFrameClassicalAcceleration(model, data, f.id, pin.LOCAL_WORLD_ALIGNED).linear
            assert relative_error(drift, expected) <= RTOL
            full = call(f.classical_acceleration, theta, q, v, a, shape=3)
            J = call(f.jacobian, theta, q, shape=(3, nv))
            assert relative_error(full, J @ a + drift, floor=np.linalg.norm(J) * np.linalg.norm(a)) <= RTOL


# -- joint types ------------------------------------------------------------------------------

CONTINUOUS_URDF = """<?xml version="1.0"?>
<robot name="wheels">
  <link name="base"/>
  <link name="l1"><inertial><origin xyz="0.1 0.02 0.3" rpy="0.1 0.2 0.3"/><mass value="1.5"/>
    <inertia ixx="0.025" ixy="0.001" ixz="0.002" iyy="0.03" iyz="0.003" izz="0.015"/></inertial></link>
  <link name="l2"><inertial><origin xyz="0.2 0 0.05"/><mass value="0.8"/>
    <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.012" iyz="0" izz="0.009"/></inertial></link>
  <link name="l3"><inertial><origin xyz="0 0.1 0"/><mass value="0.5"/>
    <inertia ixx="0.004" ixy="0" ixz="0" iyy="0.005" iyz="0" izz="0.006"/></inertial></link>
  <link name="l3b"><inertial><origin xyz="0.03 0 0.02"/><mass value="0.2"/>
    <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.001" iyz="0" izz="0.001"/></inertial></link>
  <link name="l4"><inertial><origin xyz="0 0 0.1"/><mass value="0.3"/>
    <inertia ixx="0.002" ixy="0" ixz="0" iyy="0.002" iyz="0" izz="0.001"/></inertial></link>
  <link name="l5"><inertial><origin xyz="0.05 0.05 0"/><mass value="0.25"/>
    <inertia ixx="0.0015" ixy="0" ixz="0" iyy="0.002" iyz="0" izz="0.001"/></inertial></link>
  <link name="l6"><inertial><origin xyz="0.01 0 0.03"/><mass value="0.1"/>
    <inertia ixx="0.0005" ixy="0" ixz="0" iyy="0.0005" iyz="0" izz="0.0005"/></inertial></link>
  <link name="l6m"><inertial><origin xyz="-0.01 0 0.03"/><mass value="0.1"/>
    <inertia ixx="0.0005" ixy="0" ixz="0" iyy="0.0005" iyz="0" izz="0.0005"/></inertial></link>
  <link name="tip"/>
  <joint name="spin" type="continuous"><parent link="base"/><child link="l1"/>
    <origin xyz="0 0 0.4" rpy="0 0 0.3"/><axis xyz="0 0 1"/></joint>
  <joint name="tilt" type="revolute"><parent link="l1"/><child link="l2"/>
    <origin xyz="0.1 0 0.3" rpy="1.5707963267948966 0 0"/><axis xyz="0.6 0 0.8"/>
    <limit lower="-2" upper="2" effort="10" velocity="3"/></joint>
  <joint name="slide" type="prismatic"><parent link="l2"/><child link="l3"/><origin xyz="0.3 0 0"/>
    <axis xyz="0 0.6 -0.8"/><limit lower="-0.1" upper="0.2" effort="10" velocity="1"/></joint>
  <joint name="side" type="revolute"><parent link="l2"/><child link="l3b"/><origin xyz="0.1 0.1 0"/>
    <axis xyz="0 -1 0"/><limit lower="-1" upper="1" effort="10" velocity="3"/></joint>
  <joint name="wheel" type="continuous"><parent link="l3"/><child link="l4"/>
    <origin xyz="0 0.2 0" rpy="0.3 -0.2 0.1"/><axis xyz="0.48 0.6 0.64"/></joint>
  <joint name="px" type="prismatic"><parent link="l4"/><child link="l5"/><origin xyz="0 0 0.2"/>
    <axis xyz="1 0 0"/><limit lower="-0.05" upper="0.05" effort="10" velocity="1"/></joint>
  <joint name="finger" type="revolute"><parent link="l5"/><child link="l6"/><origin xyz="0.02 0 0.05"/>
    <axis xyz="0 0.6 0.8"/><limit lower="-0.5" upper="0.5" effort="1" velocity="1"/></joint>
  <joint name="finger_m" type="revolute"><parent link="l5"/><child link="l6m"/><origin xyz="-0.02 0 0.05"/>
    <axis xyz="0 0.6 0.8"/><limit lower="-0.5" upper="0.5" effort="1" velocity="1"/>
    <mimic joint="finger" multiplier="-0.5" offset="0.1"/></joint>
  <joint name="to_tip" type="fixed"><parent link="l6m"/><child link="tip"/><origin xyz="0 0 0.06"/></joint>
</robot>
"""


def test_continuous_unaligned_prismatic_branching_and_affine_mimic_joints(tmp_path):
    """Continuous joints (q = cos, sin) about z and an unaligned axis, unaligned revolute and prismatic
    joints, a branch, a fixed joint, and a mimic of multiplier -0.5 and offset 0.1, with armature."""
    path = tmp_path / "wheels.urdf"
    path.write_text(CONTINUOUS_URDF)
    robot = lapgrasp.load_robot(path, armature={"spin": 0.01, "tilt": 0.02, "wheel": 0.005})
    model, data, nv = robot.model, robot.model.createData(), robot.nv
    kinds = {model.names[j]: model.joints[j].shortname() for j in range(1, model.njoints)}
    assert kinds["spin"] == "JointModelRUBZ" and kinds["wheel"] == "JointModelRevoluteUnboundedUnaligned"
    assert kinds["slide"] == "JointModelPrismaticUnaligned" and kinds["finger_m"] == "JointModelMimic"
    assert (robot.nq, nv) == (9, 7)
    dyn = compile_dynamics(model, frames=["tip", "l3b"])  # the session's cache: a module named by its source
    theta = inertial_parameters(model)
    for q, v, a in states(robot, 8, seed=3):
        assert np.isclose(q[0] ** 2 + q[1] ** 2, 1.0)  # the (cos, sin) of "spin"
        assert relative_error(call(dyn.rnea, theta, q, v, a, shape=nv), pin.rnea(model, data, q, v, a)) <= RTOL
        assert relative_error(call(dyn.crba, theta, q, shape=(nv, nv)), sym(pin.crba(model, data, q))) <= RTOL
        assert relative_error(call(dyn.nle, theta, q, v, shape=nv), pin.nonLinearEffects(model, data, q, v)) <= RTOL
        tau = pin.rnea(model, data, q, v, a)
        assert relative_error(call(dyn.aba, theta, q, v, tau, shape=nv), a) <= 1e-12  # cond(M) ~ 1e2 here
        pin.computeJointJacobians(model, data, q)
        pin.updateFramePlacements(model, data)
        for f in dyn.frames:
            Jp = pin.getFrameJacobian(model, data, f.id, pin.LOCAL_WORLD_ALIGNED)[:3]
            assert relative_error(call(f.jacobian, theta, q, shape=(3, nv)), Jp) <= RTOL
    worst = verify(model, dyn, samples=20, seed=1)  # every function, once more, on other states
    assert max(worst.values()) <= 1e-12


def test_unsupported_joint_is_named(tmp_path):
    path = tmp_path / "wheels.urdf"
    path.write_text(CONTINUOUS_URDF)
    model = pin.buildModelFromUrdf(str(path), pin.JointModelFreeFlyer())
    with pytest.raises(UnsupportedJoint, match="joint 'root_joint' is a JointModelFreeFlyer") as info:
        generate(model)
    assert (info.value.joint, info.value.kind) == ("root_joint", "JointModelFreeFlyer")
    assert isinstance(info.value, lapgrasp.ModelError)
    spherical = pin.Model()
    spherical.addJoint(0, pin.JointModelSpherical(), pin.SE3.Identity(), "ball")
    with pytest.raises(UnsupportedJoint, match="'ball' is a JointModelSpherical"):
        compile_dynamics(spherical, cache_dir=tmp_path / "cache")


# -- the inertial parameters are inputs -------------------------------------------------------


def perturbed(model: pin.Model) -> pin.Model:
    """``model`` with each body's inertia scaled by 0.5 or 1.7 (alternately), its centre of mass moved, and the
    armature changed: the same geometry, other dynamics."""
    other = model.copy()
    for i in range(1, other.njoints):
        inertia = other.inertias[i]
        factor = 0.5 if i % 2 else 1.7
        lever = np.asarray(inertia.lever) + 0.01 * np.array([1.0, -2.0, 0.5]) * i
        other.inertias[i] = pin.Inertia(inertia.mass * factor, lever, np.asarray(inertia.inertia) * factor)
    other.armature = np.asarray(model.armature) * 1.5 + 0.02
    return other


def test_inertial_parameters_are_pinocchios_dynamic_parameters(section5, grasper):
    for model in (section5.model, grasper.model):
        theta = inertial_parameters(model)
        assert theta.dtype == np.float64 and theta.flags.c_contiguous
        assert theta.shape == (10 * (model.njoints - 1) + model.nv,)
        for i in range(1, model.njoints):
            np.testing.assert_array_equal(theta[10 * (i - 1):10 * i], model.inertias[i].toDynamicParameters())
            # m, m c, then the rotational inertia about the joint frame's origin: Ixx, Ixy, Iyy, Ixz, Iyz, Izz
            inertia = model.inertias[i]
            c = np.asarray(inertia.lever)
            io = np.asarray(inertia.inertia) - inertia.mass * pin.skew(c) @ pin.skew(c)
            np.testing.assert_allclose(theta[10 * (i - 1):10 * i],
                                       [inertia.mass, *(inertia.mass * c), io[0, 0], io[0, 1], io[1, 1], io[0, 2],
                                        io[1, 2], io[2, 2]], rtol=1e-15, atol=1e-17)
        np.testing.assert_array_equal(theta[10 * (model.njoints - 1):], model.armature)


@pytest.mark.parametrize("plant", list(PLANTS))
def test_another_models_parameters_on_the_same_compiled_functions(plant, compiled_plants):
    """Inertias scaled by 0.5 and 1.7, centres of mass moved, armature changed: the SAME compiled functions,
    given that model's theta, match Pinocchio on that model, every function, to the same tolerances."""
    robot, dyn = compiled_plants(plant)
    other = perturbed(robot.model)
    frames = PLANTS[plant][1]
    assert generate(other, frames=frames) == generate(robot.model, frames=frames)  # the geometry only
    assert compile_dynamics(other, frames=frames) is dyn  # no compile, no load: this process has it
    theta = inertial_parameters(other)
    assert not np.allclose(theta, inertial_parameters(robot.model))
    worst = verify(other, dyn, samples=SAMPLES, seed=2, theta=theta)  # raises at the first mismatch
    print(plant, {k: f"{e:.1e}" for k, e in worst.items()})
    with pytest.raises(CodegenMismatch):  # and the parameters do matter
        verify(other, dyn, samples=2, theta=inertial_parameters(robot.model))


def test_scaled_model_keeps_the_key(section5):
    for s in (0.5, 1.3, 1.7):
        assert generate(section5.scaled(s).model, frames=["tip"]) == generate(section5.model, frames=["tip"])
    moved = section5.model.copy()
    moved.jointPlacements[2] = pin.SE3(np.eye(3), np.array([0.0, 0.0, 0.31]))
    assert generate(moved) != generate(section5.model)  # geometry stays folded
    tilted = section5.model.copy()
    tilted.gravity = pin.Motion(np.array([0.0, -9.81, 0.0, 0.0, 0.0, 0.0]))
    assert generate(tilted) != generate(section5.model)


# -- the source ------------------------------------------------------------------------------


def test_source_is_straight_line_and_deterministic(section5, grasper):
    src = generate(section5.model, frames=["tip"])
    assert src == generate(section5.model, frames=["tip"])
    code = [line for line in src.splitlines() if line.startswith("    ") and not line.strip().startswith('"""')]
    assert code and all(re.match(r"    \w+(\[[\d, ]+\])? = [^=]+$", line) for line in code)  # assignments only
    ops = operation_counts(src)
    assert ops["rnea"] + ops["aba"] < 140  # one closed-loop step of the two-link arm
    assert ops["crba"] < 16  # M(q2) only: cos(q2) and its 4 coefficients from the inertial parameters
    odd = section5.model.copy()
    odd.name = 'a "quoted" \\ name"""'
    compile(generate(odd), "odd", "exec")  # names from URDFs cannot break the generated docstrings
    # the mimic jaw reads the jaw's angle: no q index beyond nq
    gsrc = generate(grasper.model)
    assert f"q[{grasper.nq}]" not in gsrc and "q[4]" in gsrc


def test_verify_catches_a_wrong_model(compiled_plants):
    robot, dyn = compiled_plants("section5")
    heavier = robot.scaled(1.0 + 1e-9).model  # a difference at the 9th digit
    with pytest.raises(CodegenMismatch, match=r"generated rnea differs from Pinocchio's by 1e-09 \(relative") as info:
        verify(heavier, dyn, samples=2, theta=inertial_parameters(robot.model))
    assert info.value.function == "rnea" and set(info.value.state) == {"q", "v", "a"}
    assert info.value.error > 1e-10 and np.shape(info.value.expected) == (2,)


# -- the cache ------------------------------------------------------------------------------

_LOAD = """
import sys, time
import lapgrasp
from lapgrasp.codegen import compile_dynamics
robot = lapgrasp.load_robot(sys.argv[1]).scaled(float(sys.argv[3]))
t0 = time.perf_counter()
dyn = compile_dynamics(robot.model, frames=["tip"], cache_dir=sys.argv[2])  # verified with robot's own theta
print(f"{time.perf_counter() - t0:.3f} {dyn.loaded_from_cache} {dyn.key}")
"""


def test_second_process_loads_the_compiled_code(tmp_path, caplog):
    """Compiled once for the Section 5 arm; its scaled and perturbed models load that module (they differ
    in inertias and armature only), in this process and in a fresh one."""
    folder = tmp_path / "cache"
    robot = lapgrasp.load_robot(SECTION5_XACRO)
    t0 = time.perf_counter()
    caplog.set_level(logging.INFO, logger="lapgrasp")
    cold = compile_dynamics(robot.model, frames=["tip"], cache_dir=folder)
    cold_seconds = time.perf_counter() - t0
    err = caplog.text
    caplog.clear()
    assert re.search(r"lapgrasp: compiling dynamics of 'section5_two_link' \(2 dof\) once \(about \d+ s\); later "
                     r"runs load it from .*\n.*lapgrasp: compiled dynamics of 'section5_two_link' \(2 dof\) "
                     r"in \d+\.\d s", err)
    assert not cold.loaded_from_cache and cold.path.parent == folder and cold.path.is_file()
    assert cold.path.stem == f"lapgrasp_dynamics_{cold.key[:24]}"  # a hash: no name of the model's in a file name
    t0 = time.perf_counter()
    same = compile_dynamics(perturbed(robot.model), frames=["tip"], cache_dir=folder)
    memo_seconds = time.perf_counter() - t0
    assert same is cold  # one key: the geometry's
    from lapgrasp.codegen import build

    del build._LOADED[(cold.key, str(folder))]  # as a new process would: numba's cache on disk, no memo
    build._BY_GEOMETRY.clear()
    t0 = time.perf_counter()
    reloaded = compile_dynamics(robot.scaled(0.5).model, frames=["tip"], cache_dir=folder)  # and verified
    reload_seconds = time.perf_counter() - t0
    assert reloaded.key == cold.key and reloaded.path == cold.path and reloaded.loaded_from_cache
    assert "compiling" not in caplog.text
    env = dict(os.environ, PYTHONPATH=str(REPO))
    run = subprocess.run([sys.executable, "-c", _LOAD, str(SECTION5_XACRO), str(folder), "1.3"], env=env,
                         capture_output=True, text=True, timeout=240, check=True)
    seconds, loaded, key = run.stdout.split()
    print(f"cold compile {cold_seconds:.2f} s; another model's: {memo_seconds * 1e3:.2f} ms in this process, "
          f"{reload_seconds:.2f} s from numba's cache (verify included), {seconds} s in a fresh process (scaled 1.3)")
    assert loaded == "True" and key == cold.key
    assert float(seconds) < cold_seconds
    # the module is written once: a rewrite would change its time stamp and void numba's cache
    assert len(list(folder.glob("*.py"))) == 1


def test_unwritable_cache_warns_once_and_still_works(tmp_path, section5, caplog):
    caplog.set_level(logging.INFO, logger="lapgrasp")
    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        dyn = compile_dynamics(section5.model, cache_dir=blocker / "codegen")
    assert ("lapgrasp: compiling dynamics of 'section5_two_link' (2 dof) once (about 3 s); in memory, for this "
            "process only") in caplog.text
    ours = [w for w in caught if issubclass(w.category, LapgraspWarning)]
    assert len(ours) == 1 and issubclass(ours[0].category, CacheWarning)
    assert "compiling them in memory" in str(ours[0].message)
    assert dyn.path is None and not dyn.loaded_from_cache
    q, v, a = next(states(section5))
    theta = inertial_parameters(section5.model)
    assert relative_error(call(dyn.rnea, theta, q, v, a, shape=2), section5.rnea(q, v, a)) <= RTOL


@pytest.mark.skipif(hasattr(os, "geteuid") and os.geteuid() == 0, reason="root writes into read-only folders")
def test_read_only_cache_folder_warns(tmp_path, section5):
    folder = tmp_path / "ro"
    folder.mkdir()
    folder.chmod(0o500)
    try:
        with pytest.warns(CacheWarning):
            compile_dynamics(section5.model, cache_dir=folder)
    finally:
        folder.chmod(0o700)


def test_default_cache_folder_follows_lapgrasp_cache(monkeypatch, tmp_path):
    monkeypatch.setenv("LAPGRASP_CACHE", str(tmp_path))
    assert lapgrasp.codegen.default_cache_dir() == Path(tmp_path) / "codegen"


def test_benchmark_script_runs(capsys):
    import importlib.util

    spec = importlib.util.spec_from_file_location("codegen_benchmark", REPO / "benchmarks" / "codegen.py")
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    assert bench.main(["--plants", "section5", "--steps", "200"]) == 0
    out = capsys.readouterr().out
    for key in ("ops step", "cold compile s", "warm load s", "rnea jit ns", "aba (ldlt) jit ns", "loop us/step",
                "largest relative error against Pinocchio"):
        assert key in out
    assert re.search(r"loaded\s+True", out)
