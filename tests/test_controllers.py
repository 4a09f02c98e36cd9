"""Controllers: the laws against M(q) and C(q, v) v + g(q) computed separately,
gain validation, state handling, saturation."""

from __future__ import annotations

import numpy as np
import pytest

from lapgrasp.controllers import (
    ComputedTorque,
    ComputedTorqueIntegral,
    ComputedTorqueTorqueIntegral,
    Gains,
)
from lapgrasp.exceptions import ControllerError, UnstableGainsWarning


def _state(robot, seed=0):
    rng = np.random.default_rng(seed)
    q, v = robot.sample_configurations(1, seed)[0], rng.normal(size=robot.nv)
    qd, vd, ad = rng.normal(size=(3, robot.nv))
    return q, v, qd, vd, ad


@pytest.mark.parametrize("fixture", ["section5", "wrist"])
def test_laws_equal_mass_matrix_times_reference_plus_nonlinear_effects(fixture, request):
    robot = request.getfixturevalue(fixture)
    g = Gains.of(robot.nv, kp=[3.0, 5.0], kd=[4.0, 6.0], ki=[1.0, 2.0])
    q, v, qd, vd, ad = _state(robot)
    M, h = robot.mass_matrix(q), robot.nonlinear_effects(q, v)
    z = np.array([0.3, -0.7])
    e, de = qd - q, vd - v
    a_pd = ad + g.kd * de + g.kp * e
    scale = np.abs(M @ a_pd + h).max()

    u, zdot = ComputedTorque(robot, Gains.of(robot.nv, g.kp, g.kd)).evaluate(q, v, np.zeros(0), qd, vd, ad, None)
    np.testing.assert_allclose(u, M @ a_pd + h, rtol=1e-12, atol=1e-14 * scale)  # eq. 13
    assert zdot.size == 0

    u, zdot = ComputedTorqueIntegral(robot, g).evaluate(q, v, z, qd, vd, ad, None)
    np.testing.assert_allclose(u, M @ (a_pd + g.ki * z) + h, rtol=1e-12, atol=1e-14 * scale)  # eq. 7-8
    np.testing.assert_array_equal(zdot, e)

    u, zdot = ComputedTorqueTorqueIntegral(robot, g).evaluate(q, v, z, qd, vd, ad, None)
    np.testing.assert_allclose(u, M @ a_pd + h + z, rtol=1e-12, atol=1e-14 * scale)
    np.testing.assert_allclose(zdot, M @ (g.ki * e), rtol=1e-12, atol=1e-16)


def test_feedforward_subtracts_the_measured_disturbance_and_saturation_clips(section5):
    g = Gains.of(2, kp=4.2, kd=2.4)
    q, v, qd, vd, ad = _state(section5)
    u0, _ = ComputedTorque(section5, g).evaluate(q, v, np.zeros(0), qd, vd, ad, None)
    d = np.array([1.0, 0.5])
    u1, _ = ComputedTorque(section5, g, feedforward=True).evaluate(q, v, np.zeros(0), qd, vd, ad, d)
    np.testing.assert_allclose(u1, u0 - d, rtol=1e-15)
    limited = section5.with_model(section5.model.copy())
    limited.model.effortLimit[:] = 0.1
    sat = ComputedTorque(limited, g, saturate=True)
    u2, _ = sat.evaluate(q, v, np.zeros(0), qd, vd, ad, None)
    np.testing.assert_allclose(u2, np.clip(u0, -0.1, 0.1))


def test_step_advances_the_integral_and_reset_clears_it(section5):
    ctl = ComputedTorqueIntegral(section5, Gains.of(2, kp=2.4, kd=4.2, ki=1.0))
    q, v, qd, vd, ad = _state(section5)
    ctl.step(q, v, qd, vd, ad, dt=0.01)
    ctl.step(q, v, qd, vd, ad, dt=0.01)
    np.testing.assert_allclose(ctl.z, 0.02 * (qd - q), rtol=1e-15)
    ctl.reset()
    np.testing.assert_array_equal(ctl.z, 0.0)


def test_triple_pole_gains():
    g = Gains.triple_pole(2, 4.0)
    np.testing.assert_array_equal(g.kd, [12.0, 12.0])
    np.testing.assert_array_equal(g.kp, [48.0, 48.0])
    np.testing.assert_array_equal(g.ki, [64.0, 64.0])
    with pytest.raises(ControllerError, match="pole must be > 0"):
        Gains.triple_pole(2, 0.0)


@pytest.mark.parametrize("kp, kd, ki, needle", [
    (0.0, 1.0, 0.1, "kp must be > 0"),
    (1.0, -1.0, 0.1, "kd must be > 0"),
    (1.0, 1.0, 0.0, "ki must be > 0"),
    (1.0, 1.0, 2.0, "Routh-Hurwitz at joint 0: kd\\*kp = 1 <= ki = 2"),
    ([2.4, 1.0], [4.2, 1.0], [1.0, 1.0], "Routh-Hurwitz at joint 1"),
])
def test_bad_integral_gains_are_rejected(section5, kp, kd, ki, needle):
    with pytest.raises(ControllerError, match=needle):
        ComputedTorqueIntegral(section5, Gains.of(2, kp, kd, ki))


def test_unstable_gains_only_warn_when_allowed(section5):
    with pytest.warns(UnstableGainsWarning, match="Routh-Hurwitz"):
        ComputedTorqueTorqueIntegral(section5, Gains.of(2, 1.0, 1.0, 2.0), allow_unstable=True)


def test_gain_shape_and_type_errors(section5, wrist):
    with pytest.raises(ControllerError, match="kp has 3 entries; give one scalar or 2"):
        Gains.of(2, kp=[1, 2, 3], kd=1.0)
    with pytest.raises(ControllerError, match="non-finite"):
        Gains.of(2, kp=np.inf, kd=1.0)
    with pytest.raises(ControllerError, match="given to a controller without integral action"):
        ComputedTorque(section5, Gains.of(2, 1.0, 1.0, 1.0))
    with pytest.raises(ControllerError, match="gains are for 3 joints; the robot has 2"):
        ComputedTorque(section5, Gains.of(3, 1.0, 1.0))
    no_limits = section5.with_model(section5.model.copy())
    no_limits.model.effortLimit[:] = np.inf
    with pytest.raises(ControllerError, match="saturate=True needs positive, finite effort limits"):
        ComputedTorque(no_limits, Gains.of(2, 1.0, 1.0), saturate=True)


def test_describe_names_the_gains(section5):
    text = ComputedTorqueIntegral(section5, Gains.of(2, kp=2.4, kd=4.2, ki=1.0)).describe()
    assert "acceleration level" in text and "kp=2.4" in text and "ki=1" in text
    assert "kp=[1, 2]" in ComputedTorque(section5, Gains.of(2, kp=[1.0, 2.0], kd=1.0)).describe()


def test_error_loops_are_each_laws_linear_loops_and_say_if_it_is_stable(section5):
    """error_loops: the PID loop per joint (PD: no integral state), and an observer's first-order loop per joint."""
    from lapgrasp.analysis import ErrorLoop
    from lapgrasp.controllers import ComputedTorqueObserver

    gains = Gains.of(2, kp=[2.4, 12.0], kd=[4.2, 21.0], ki=[1.0, 5.0])
    loops = ComputedTorqueIntegral(section5, gains).error_loops()
    assert [loop.label for loop in loops] == ["joint 'joint1'", "joint 'joint2'"]
    np.testing.assert_array_equal(loops[1].A, ErrorLoop.pid("", 12.0, 21.0, 5.0).A)
    assert all(isinstance(loop, ErrorLoop) and loop.plant == 2 for loop in loops)
    assert ComputedTorque(section5, Gains.of(2, 2.4, 4.2)).error_loops()[0].A.shape == (2, 2)
    observer = ComputedTorqueObserver(section5, Gains.of(2, 2.4, 4.2), observer_gain=[5.0, 7.0])
    estimate = observer.error_loops()[2:]
    assert [loop.label for loop in estimate] == ["the observer of joint 'joint1'", "the observer of joint 'joint2'"]
    assert [loop.plant for loop in estimate] == [0, 0]
    np.testing.assert_array_equal([loop.poles()[0].real for loop in estimate], [-5.0, -7.0])
    assert observer.stable()
    with pytest.warns(UnstableGainsWarning):
        unstable = ComputedTorqueIntegral(section5, Gains.of(2, 1.0, 1.0, 2.0), allow_unstable=True)
    assert not unstable.stable()  # k_d k_p = 1 <= k_i = 2: Routh-Hurwitz, read from its loops
