"""The generalized-momentum disturbance observer and the controller that cancels its estimate."""

from __future__ import annotations

import numpy as np
import pytest

import lapgrasp
from lapgrasp.analysis import ErrorDynamics, band_attenuation_db
from lapgrasp.controllers import (
    ComputedTorque,
    ComputedTorqueIntegral,
    ComputedTorqueObserver,
    Gains,
    observer_estimate,
)
from lapgrasp.disturbances import ConstantDisturbance
from lapgrasp.exceptions import ControllerError, ModelError
from lapgrasp.references import paper_reference

D = np.array([1.0, 0.5])  # [N m]


def test_law_against_mass_matrix_coriolis_and_gravity(section5):
    rng = np.random.default_rng(3)
    q, v, qd, vd, ad, w = rng.normal(size=(6, 2))
    gains = Gains.of(2, kp=[3.0, 5.0], kd=[4.0, 6.0])
    ctl = ComputedTorqueObserver(section5, gains, observer_gain=[7.0, 11.0])
    M, h = section5.mass_matrix(q), section5.nonlinear_effects(q, v)
    C, g = section5.coriolis_matrix(q, v), section5.gravity(q)
    r = ctl.ko * (M @ v - w)
    u, wdot = ctl.evaluate(q, v, w, qd, vd, ad, None)
    scale = np.abs(u).max()
    np.testing.assert_allclose(u, M @ (ad + gains.kd * (vd - v) + gains.kp * (qd - q)) + h - r,
                               rtol=0, atol=1e-13 * scale)
    np.testing.assert_allclose(wdot, u + C.T @ v - g + r, rtol=0, atol=1e-13 * scale)
    # w(0) = M(q0) v0: the estimate starts at zero
    np.testing.assert_allclose(ctl.initial_state(q, v), M @ v, rtol=1e-14, atol=0)
    np.testing.assert_allclose(observer_estimate(ctl, q[None], v[None], ctl.initial_state(q, v)[None]),
                               0.0, atol=1e-15)


@pytest.mark.parametrize("ko", [5.0, 40.0])
def test_estimate_of_a_constant_disturbance_converges_at_the_rate_ko(section5, ko):
    # on an exact model r' = K_O (d - r), r(0) = 0: r = d (1 - e^(-K_O t)), whatever q(t) does
    ctl = ComputedTorqueObserver(section5, Gains.of(2, kp=4.2, kd=2.4), observer_gain=ko)
    res = lapgrasp.simulate(section5, ctl, paper_reference(), ConstantDisturbance(D), duration=3.0, dt=1e-3,
                            q0=np.zeros(2), v0=np.zeros(2))
    r = observer_estimate(ctl, res.q, res.v, res.z)
    expected = D * (1 - np.exp(-ko * res.t))[:, None]
    # [N m]: RK4 at 1 ms errs by ~(K_O dt)^4 / 120 of d: 2e-9 at K_O = 40
    np.testing.assert_allclose(r, expected, rtol=0, atol=2e-8)
    assert np.ptp(np.linalg.eigvalsh(section5.mass_matrix(res.q[-1]))) > 0  # M(q) is not constant here


def test_rejects_a_constant_disturbance_exactly_where_m_varies(section5):
    # the paper's acceleration-level integral leaves a periodic error along q_d on this plant;
    # cancelling the observer's estimate leaves none
    ref, dist = paper_reference(), ConstantDisturbance(D)
    integral = lapgrasp.simulate(section5, ComputedTorqueIntegral(section5, Gains.triple_pole(2, 2.0)), ref, dist,
                                 duration=20.0, dt=2e-3)
    obs = lapgrasp.simulate(section5, ComputedTorqueObserver(section5, Gains.of(2, kp=12.0, kd=7.0),
                                                             observer_gain=10.0), ref, dist, duration=20.0, dt=2e-3)
    m11 = [section5.mass_matrix(q)[0, 0] for q in obs.q_ref[::100]]
    assert np.ptp(m11) > 0.1  # [kg m^2]: M(q) varies along the path
    assert integral.error_after(15.0) > 1e-3  # [rad]
    assert obs.error_after(15.0) < 1e-8  # [rad]: exact up to the decaying transient (e^(-2 t) at 15 s: 1e-13)


def test_observer_cancels_what_a_wrong_model_mispredicts(section5):
    # with the controller's model 1.5x the plant's, PD keeps a tracking error; the observer estimates the
    # mispredicted torque along with d and removes most of it
    model = section5.scaled(1.5)
    gains = Gains.of(2, kp=12.0, kd=7.0)
    ref, dist = paper_reference(), ConstantDisturbance(D)
    pd = lapgrasp.simulate(section5, ComputedTorque(model, gains), ref, dist, duration=20.0, dt=2e-3)
    obs = lapgrasp.simulate(section5, ComputedTorqueObserver(model, gains, observer_gain=50.0), ref, dist,
                            duration=20.0, dt=2e-3)
    assert obs.error_after(10.0) < 0.05 * pd.error_after(10.0)


def test_sampled_observer_converges_to_the_continuous_one_at_first_order(section5):
    # a sampled controller (zero-order hold, forward-Euler observer) differs by O(control_dt)
    ctl = ComputedTorqueObserver(section5, Gains.of(2, kp=12.0, kd=7.0), observer_gain=20.0)
    ref, dist = paper_reference(), ConstantDisturbance(D)
    # on the reference from t = 0, so the gap is the sampling's alone, not a start-up transient's
    cont = lapgrasp.simulate(section5, ctl, ref, dist, duration=5.0, dt=2.5e-4, start="reference")
    gaps = [np.abs(lapgrasp.simulate(section5, ctl, ref, dist, duration=5.0, dt=2.5e-4, control_dt=h,
                                     start="reference").error - cont.error).max() for h in (2e-3, 1e-3)]
    assert gaps[0] / gaps[1] == pytest.approx(2.0, rel=0.1)
    assert gaps[1] < 1e-4  # [rad]


def test_bad_observers_are_rejected(section5, grasper):
    gains = Gains.of(2, kp=4.2, kd=2.4)
    with pytest.raises(TypeError, match="missing 1 required keyword-only argument: 'observer_gain'"):
        ComputedTorqueObserver(section5, gains)
    with pytest.raises(ControllerError, match="observer_gain must be > 0"):
        ComputedTorqueObserver(section5, gains, observer_gain=[1.0, -1.0])
    with pytest.raises(TypeError, match="unexpected keyword argument 'observer_gain'"):  # the observer's alone
        ComputedTorque(section5, gains, observer_gain=5.0)
    with pytest.raises(ControllerError, match="has no disturbance observer"):
        observer_estimate(ComputedTorque(section5, gains), np.zeros((1, 2)), np.zeros((1, 2)), np.zeros((1, 2)))
    with pytest.raises(ModelError, match="mimic joints"):
        ComputedTorqueObserver(grasper, Gains.of(grasper.nv, kp=1.0, kd=1.0), observer_gain=5.0)


def test_constant_mass_matrix_error_equals_the_observer_transfer_function(cartesian):
    # M constant: e'' + kd e' + kp e = -(delta - rho), rho' = ko (delta - rho), exactly
    kp, kd, ko = 12.0, 7.0, 5.0  # poles -3, -4 and -5
    ctl = ComputedTorqueObserver(cartesian, Gains.of(2, kp, kd), observer_gain=ko)
    res = lapgrasp.simulate(cartesian, ctl, lapgrasp.Constant([0.0, 0.0]), ConstantDisturbance(D), duration=8.0,
                            dt=1e-3, q0=np.array([0.2, 0.0]), v0=np.zeros(2))
    delta = np.linalg.solve(cartesian.mass_matrix(np.zeros(2)), D)
    ed = ErrorDynamics(kp, kd, ko=ko)
    assert ed.final_value(1.0) == 0.0 and ed.routh_hurwitz()
    np.testing.assert_allclose(np.sort(ed.poles().real), np.sort([-ko, *np.roots([1, kd, kp]).real]), rtol=1e-12)
    for j, e0 in enumerate((-0.2, 0.0)):
        np.testing.assert_allclose(res.error[:, j], ed.response(res.t, delta[j], e0=e0), rtol=0, atol=1e-9)  # [m]
    assert np.abs(res.error[:, 1]).max() > 0.01


def test_band_attenuation_measured_equals_predicted_with_the_observer(cartesian):
    tremor = lapgrasp.PhysiologicalTremor(lapgrasp.TremorSignal(amplitude=[0.5, 0.2], seed=1))
    kp, kd, ko = 3e4, 350.0, 200.0
    res = lapgrasp.simulate(cartesian, ComputedTorqueObserver(cartesian, Gains.of(2, kp, kd), observer_gain=ko),
                            lapgrasp.Constant([0.0, 0.0]), tremor, duration=20.0, dt=1e-3)
    delta = np.linalg.solve(cartesian.mass_matrix(np.zeros(2)), res.disturbance.T).T
    ed = ErrorDynamics(kp, kd, ko=ko)
    for j in range(2):
        measured = band_attenuation_db(res.error[:, j], delta[:, j], 1e-3, (8.0, 12.0))
        assert measured == pytest.approx(ed.predicted_band_attenuation_db(delta[:, j], 1e-3, (8.0, 12.0)),
                                         abs=0.1)  # [dB]
        assert measured < ErrorDynamics(kp, kd).predicted_band_attenuation_db(delta[:, j], 1e-3, (8.0, 12.0)) - 6
