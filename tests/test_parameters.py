"""Property 2's regressors, the base parameters, models from parameters and payloads, against Pinocchio."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

import lapgrasp
from lapgrasp.codegen import inertial_parameters
from lapgrasp.exceptions import FrameNotFound, ModelError
from lapgrasp.loop import symmetric_from_upper
from lapgrasp.parameters import (
    BaseParameters,
    Payload,
    full_regressor,
    model_with_parameters,
    modified_regressor,
    physical_parameters,
)


def _states(robot, count, seed):
    rng = np.random.default_rng(seed)
    lo = np.where(np.isfinite(robot.lower), robot.lower, -np.pi)
    hi = np.where(np.isfinite(robot.upper), robot.upper, np.pi)
    for _ in range(count):
        yield (rng.uniform(lo, hi), *(rng.standard_normal(robot.nv) for _ in range(3)))


@pytest.mark.parametrize("name", ["section5", "wrist"])
def test_modified_regressor_is_m_ar_plus_c_vr_plus_g_plus_losses(name, section5, wrist):
    robot = section5 if name == "section5" else wrist
    m, d = robot.model, robot.model.createData()
    theta = physical_parameters(m)
    for q, v, vr, ar in _states(robot, 20, 1):
        M = symmetric_from_upper(pin.crba(m, d, q))
        C = pin.computeCoriolisMatrix(m, d, q, v).copy()
        g = pin.computeGeneralizedGravity(m, d, q)
        losses = m.damping * vr + m.friction * np.tanh(v / lapgrasp.model.FRICTION_VELOCITY_SCALE)
        expected = M @ ar + C @ vr + g + losses
        got = modified_regressor(m, d, q, v, vr, ar) @ theta
        np.testing.assert_allclose(got, expected, rtol=0, atol=1e-12 * max(1.0, np.abs(expected).max()))
        # with v_r = v it is the plant's own torque: rnea plus the joint losses
        np.testing.assert_allclose(modified_regressor(m, d, q, v, v, ar), full_regressor(m, d, q, v, ar),
                                   rtol=0, atol=1e-12)
    assert np.any(wrist.model.damping), "the wrist must have damping, or the loss columns go untested"


def test_polarization_needs_the_symmetric_coriolis_form(section5):
    """C(q, v) w == C(q, w) v for Pinocchio's C: what the polarization in the regressor rests on."""
    m, d = section5.model, section5.model.createData()
    for q, v, w, _ in _states(section5, 10, 2):
        Cv = pin.computeCoriolisMatrix(m, d, q, v).copy()
        Cw = pin.computeCoriolisMatrix(m, d, q, w).copy()
        np.testing.assert_allclose(Cv @ w, Cw @ v, rtol=0, atol=1e-13)


@pytest.mark.parametrize("name", ["section5", "wrist", "ur5"])
def test_base_parameters_reproduce_rnea_on_random_states(name, section5, wrist):
    robot = {"section5": section5, "wrist": wrist}.get(name) or lapgrasp.load_robot("example-robot-data:ur5")
    m, d = robot.model, robot.model.createData()
    base = BaseParameters.of(m)
    theta_b = base.base(physical_parameters(m))
    assert 0 < base.size < physical_parameters(m).size
    for q, v, a, _ in _states(robot, 25, 3):
        tau = pin.rnea(m, d, q, v, a) - robot.passive_torque(v)
        got = full_regressor(m, d, q, v, a)[:, base.index] @ theta_b
        np.testing.assert_allclose(got, tau, rtol=0, atol=1e-10 * max(1.0, np.abs(tau).max()))
    # complete() is a right inverse of base(): any base vector, unidentifiable columns from a model
    like = physical_parameters(m) * 1.7
    tb = theta_b * np.linspace(0.5, 1.5, base.size)
    np.testing.assert_allclose(base.base(base.complete(tb, like)), tb, rtol=1e-12, atol=1e-15)


def test_section5_base_parameters_are_the_classical_set(section5):
    """The planar two-link arm's base parameters, by hand: l1 = 1 folds m2 into m1 c1 and into Izz1."""
    base = BaseParameters.of(section5.model)
    assert base.names == ("joint1.mcx +1 joint2.m", "joint1.mcy", "joint1.Izz +1 joint2.m +1 joint1.armature",
                          "joint2.mcx", "joint2.mcy", "joint2.Izz", "joint2.armature")
    # the URDF: m = 1 kg, com at the middle of 1 m links, I about the com m l^2 / 12 + tiny
    np.testing.assert_allclose(base.base(physical_parameters(section5.model))[[0, 3]], [1.5, 0.5], rtol=1e-12)


def test_model_with_parameters_round_trips_and_scales(section5):
    m = section5.model
    theta = inertial_parameters(m)
    np.testing.assert_allclose(inertial_parameters(model_with_parameters(m, theta)), theta, rtol=0, atol=1e-15)
    twice = model_with_parameters(m, 2 * theta)
    q, v, a = np.array([0.3, -0.2]), np.array([0.1, 0.4]), np.array([-1.0, 0.5])
    np.testing.assert_allclose(pin.rnea(twice, twice.createData(), q, v, a), 2 * pin.rnea(m, m.createData(), q, v, a),
                               rtol=1e-13)
    with pytest.raises(ModelError, match="zero mass and first moment"):
        bad = theta.copy()
        bad[0] = 0.0
        model_with_parameters(m, bad)
    with pytest.raises(ModelError, match="finite numbers"):
        model_with_parameters(m, theta[:-1])


def test_a_point_payload_at_the_tip_adds_its_mass_at_the_tip(section5):
    """0.5 kg at the tip of the unit arm: link 2's m, m c_x, I_yy and I_zz grow by m, m l, m l^2, m l^2 (l = 1 m)."""
    delta = Payload(0.5, frame="tip").parameters_in(section5.model)
    body2 = delta[10:20]
    np.testing.assert_allclose(body2[[0, 1, 6, 9]], [0.5, 0.5, 0.5, 0.5], rtol=0, atol=1e-15)
    assert np.count_nonzero(np.abs(delta) > 1e-15) == 4  # nothing else: not link 1, not the armature
    box = Payload.box(0.2, [0.1, 0.02, 0.02], frame="tip")
    np.testing.assert_allclose(np.diag(np.array(box.inertia)),
                               [0.2 / 12 * (0.02**2 * 2), 0.2 / 12 * (0.1**2 + 0.02**2),
                                0.2 / 12 * (0.1**2 + 0.02**2)], rtol=1e-14)


@pytest.mark.parametrize("kwargs, error, message", [
    ({"mass": -1.0}, ModelError, "mass must be > 0"),
    ({"mass": 0.1, "inertia": [1e-4, 0, -1e-4, 0, 0, 1e-4]}, ModelError, "not positive semi-definite"),
    ({"mass": 0.1, "inertia": [1e-4, 0, 1e-4, 0, 0, 5e-4]}, ModelError, "triangle inequality"),
    ({"mass": 0.1, "com": [0.0, 1.0]}, ModelError, "com must be 3"),
    ({"mass": 0.1, "frame": "flange"}, FrameNotFound, "flange"),
    ({"mass": 0.1, "frame": "base_link"}, ModelError, "fixed to the world"),
])
def test_bad_payloads_are_refused(section5, kwargs, error, message):
    with pytest.raises(error, match=message):
        Payload(**kwargs).parameters_in(section5.model)
