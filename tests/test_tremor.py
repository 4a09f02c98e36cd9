"""Physiological tremor: derivatives, bound, band; attenuation measured against the transfer function."""

from __future__ import annotations

import numpy as np
import pytest

import lapgrasp
from lapgrasp.analysis import ErrorDynamics, band_attenuation_db
from lapgrasp.disturbances import DisturbanceError, PhysiologicalTremor
from lapgrasp.references import ReferenceSpecError, TremorReference, paper_reference
from lapgrasp.tremor import TremorError, TremorSignal


@pytest.fixture
def signal():
    return TremorSignal(amplitude=[0.02, 0.01], slow=[0.004, 0.002], seed=4)


def test_derivatives_equal_finite_differences(signal):
    t = np.linspace(0.1, 9.9, 301)
    h = 1e-6  # [s]
    x, dx, ddx = signal(t)
    xp, dxp, _ = signal(t + h)
    xm, dxm, _ = signal(t - h)
    np.testing.assert_allclose((xp - xm) / (2 * h), dx, rtol=0, atol=1e-6 * np.abs(dx).max())
    np.testing.assert_allclose((dxp - dxm) / (2 * h), ddx, rtol=0, atol=1e-6 * np.abs(ddx).max())


def test_bound_band_and_seed(signal):
    t = np.arange(0, 60, 1e-3)
    x = signal(t)[0]
    assert np.all(np.abs(x) <= signal.bound() * (1 + 1e-12))  # eq. 6
    assert np.all(np.abs(x).max(axis=0) > 0.8 * signal.bound())  # and the bound is not loose
    f = signal.frequency(t)
    assert f.min() >= 8.0 and f.max() <= 12.0  # [Hz]
    spectrum = np.abs(np.fft.rfft(x - x.mean(axis=0), axis=0))
    freqs = np.fft.rfftfreq(t.size, 1e-3)
    assert np.all((freqs[np.argmax(spectrum, axis=0)] >= 8.0) & (freqs[np.argmax(spectrum, axis=0)] <= 12.0))
    np.testing.assert_array_equal(TremorSignal(amplitude=[0.02, 0.01], slow=[0.004, 0.002], seed=4)(t)[0], x)
    assert not np.array_equal(TremorSignal(amplitude=[0.02, 0.01], seed=5)(t)[0], x)


def test_tremor_reference_adds_the_tremor_with_its_derivatives():
    tremor = TremorSignal(amplitude=1e-3, n=2, seed=0)
    ref = TremorReference(paper_reference(), tremor)
    t = np.linspace(0, 5, 11)
    for got, base, extra in zip(ref(t), paper_reference()(t), tremor(t), strict=True):
        np.testing.assert_allclose(got, base + extra, rtol=1e-15, atol=1e-15)
    with pytest.raises(ReferenceSpecError, match="tremor is for 3 joints"):
        TremorReference(paper_reference(), TremorSignal(amplitude=1e-3, n=3))


def test_bad_tremors_are_rejected(section5):
    for kwargs, needle in (({"amplitude": -1.0}, "amplitude must be >= 0"), ({"amplitude": 1.0, "modulation": 1.0},
                           "modulation must be in"), ({"amplitude": 1.0, "band": (12.0, 8.0)}, "band must be"),
                           ({"amplitude": 1.0, "drift_rate": -1.0}, "drift_rate must be >= 0")):
        with pytest.raises(TremorError, match=needle):
            TremorSignal(**kwargs)
    with pytest.raises(DisturbanceError, match="tremor is for 3 joints; the plant has 2"):
        lapgrasp.simulate(section5, lapgrasp.ComputedTorque(section5, lapgrasp.Gains.of(2, 4.2, 2.4)),
                          paper_reference(), PhysiologicalTremor(TremorSignal(amplitude=0.01, n=3)), duration=0.1)


@pytest.mark.parametrize("gains", [(2.4, 4.2, 1.0), (12.0, 21.0, 5.0), (3e4, 300.0, 1e6)])
def test_band_attenuation_measured_equals_predicted(cartesian, gains):
    tremor = PhysiologicalTremor(TremorSignal(amplitude=[0.5, 0.2], seed=1))
    res = lapgrasp.simulate(cartesian, lapgrasp.ComputedTorqueIntegral(cartesian, lapgrasp.Gains.of(2, *gains)),
                            lapgrasp.Constant([0.0, 0.0]), tremor, duration=20.0, dt=1e-3)
    delta = np.linalg.solve(cartesian.mass_matrix(np.zeros(2)), res.disturbance.T).T
    ed = ErrorDynamics(*gains)
    for j in range(2):
        measured = band_attenuation_db(res.error[:, j], delta[:, j], 1e-3, (8.0, 12.0))
        assert measured == pytest.approx(ed.predicted_band_attenuation_db(delta[:, j], 1e-3, (8.0, 12.0)),
                                         abs=0.1)  # [dB]
    # the paper's gains leave 8-12 Hz tremor through; a triple pole at -100 1/s takes 13-17 dB off it
    assert (measured > -1.0) if gains[0] < 100 else (measured < -10.0)


def test_attenuation_of_the_transfer_function():
    assert ErrorDynamics(2.4, 4.2, 1.0).attenuation_db(10.0)[0] == pytest.approx(0.0, abs=0.05)
    p = 100.0  # triple pole: |w^2 G| = w^3 / (w^2 + p^2)^(3/2)
    w = 2 * np.pi * 10.0
    expected = 20 * np.log10(w**3 / (w**2 + p**2) ** 1.5)
    assert ErrorDynamics(3 * p**2, 3 * p, p**3).attenuation_db(10.0)[0] == pytest.approx(expected, abs=1e-9)


def test_tool_force_acts_through_the_jacobian_transpose(wrist):
    # the wrist's tip moves on a sphere: J(q)^T F changes with the pose, and the plant feels it at every stage
    force = lapgrasp.ToolForce(TremorSignal(amplitude=[1.0, 1.0, 0.5], seed=2))  # [N] at the tip
    ctl = lapgrasp.ComputedTorqueIntegral(wrist, lapgrasp.Gains.triple_pole(2, 100.0))
    ref = lapgrasp.Sinusoid(amplitude=[0.3, 0.2], omega=3.0, phase=[0.0, np.pi / 2])
    res = lapgrasp.simulate(wrist, ctl, ref, force, duration=1.0, dt=5e-4)
    expected = np.array([force.torque_at(wrist, q, t) for q, t in zip(res.q, res.t, strict=True)])
    np.testing.assert_allclose(res.disturbance, expected, rtol=0, atol=1e-15)  # [N m]
    assert 0.005 < np.abs(res.disturbance).max() < 0.05  # [N m]: 1 N on 10-20 mm levers
    assert res.info["disturbance_frame"] == "tip" and res.info["disturbance_bound"] <= 1.3 * 3


def test_tool_force_on_a_cartesian_plant_is_the_joint_force(cartesian):
    # two prismatic joints along x and z: J^T F = (F_x, F_z) whatever q is
    ctl = lapgrasp.ComputedTorqueIntegral(cartesian, lapgrasp.Gains.of(2, 12.0, 21.0, 5.0))
    ref = lapgrasp.Sinusoid(amplitude=[0.5, 0.5], omega=1.0)
    tool = lapgrasp.simulate(cartesian, ctl, ref, lapgrasp.ToolForce([1.0, 7.0, 0.5]), duration=3.0)
    joint = lapgrasp.simulate(cartesian, ctl, ref, lapgrasp.ConstantDisturbance([1.0, 0.5]), duration=3.0)
    np.testing.assert_allclose(tool.q, joint.q, rtol=0, atol=1e-14)  # [m]


def test_bad_tool_forces_are_rejected(section5):
    with pytest.raises(DisturbanceError, match="3 components"):
        lapgrasp.ToolForce([1.0, 2.0])
    with pytest.raises(DisturbanceError, match="the tremor has 2"):
        lapgrasp.ToolForce(TremorSignal(amplitude=1.0, n=2))
    with pytest.raises(DisturbanceError, match="depends on q"):
        lapgrasp.ToolForce([1.0, 0.0, 0.0]).torque(0.0, 2)
    with pytest.raises(lapgrasp.FrameNotFound):
        lapgrasp.simulate(section5, lapgrasp.ComputedTorque(section5, lapgrasp.Gains.of(2, 4.2, 2.4)),
                          paper_reference(), lapgrasp.ToolForce([1.0, 0.0, 0.0], frame="nope"), duration=0.1)


def test_the_grasper_tremor_scenario_is_physiological_tremor_at_the_wrist():
    """``grasper-tremor`` applies 8-12 Hz tremor of a torque an 8 mm wrist feels, attenuated as predicted."""
    from lapgrasp.analysis import delta_along

    scenario = lapgrasp.load_scenario("grasper-tremor")
    setup = scenario.build()
    assert isinstance(setup.disturbance, PhysiologicalTremor)
    signal = setup.disturbance.signal
    assert np.all((signal.base_frequency >= 8.0) & (signal.base_frequency <= 12.0))  # [Hz]
    assert np.all((signal.bound() >= 0.01) & (signal.bound() <= 0.05))  # [N m], the domain notes' range
    res = scenario.run()
    assert 0.01 < np.abs(res.disturbance).max() <= signal.bound().max()
    delta = delta_along(res.robot, res.q, res.disturbance)
    g = setup.controller.gains
    for j in range(2):
        measured = band_attenuation_db(res.error[:, j], delta[:, j], scenario.dt, (8.0, 12.0))
        predicted = ErrorDynamics(float(g.kp[j]), float(g.kd[j]), float(g.ki[j])).predicted_band_attenuation_db(
            delta[:, j], scenario.dt, (8.0, 12.0))
        assert measured == pytest.approx(predicted, abs=0.5) and measured < -10.0  # [dB]
    assert res.saturated_fraction() == 0.0 and np.abs(res.error).max() < 0.05  # [rad]
