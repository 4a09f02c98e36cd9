"""Error dynamics (eq. 11-12): poles, Routh-Hurwitz, final value, responses."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import signal

from lapgrasp.analysis import ErrorDynamics, summarize, triple_pole_gains


def test_paper_poles_match_the_domain_notes():
    # DOMAIN.md: Fig. 7 gains -0.294 +- 0.436j and -3.61; Fig. 8 gains -0.288 +- 0.402j and -20.4
    p7 = ErrorDynamics(kp=2.4, kd=4.2, ki=1.0).poles()
    p8 = ErrorDynamics(kp=12.0, kd=21.0, ki=5.0).poles()
    np.testing.assert_allclose(sorted(p7.real), [-3.612, -0.294, -0.294], atol=1e-3)
    np.testing.assert_allclose(sorted(abs(p7.imag))[1:], [0.436, 0.436], atol=1e-3)
    np.testing.assert_allclose(sorted(p8.real), [-20.42, -0.288, -0.288], atol=1e-2)
    np.testing.assert_allclose(sorted(abs(p8.imag))[1:], [0.402, 0.402], atol=1e-3)


def test_routh_hurwitz_agrees_with_the_poles():
    rng = np.random.default_rng(0)
    for _ in range(500):
        kp, kd, ki = rng.uniform(0.01, 10, 3)
        ed = ErrorDynamics(kp, kd, ki)
        assert ed.routh_hurwitz() == bool(np.all(ed.poles().real < 0)), (kp, kd, ki)
        assert ed.routh_hurwitz() == bool(np.all(ed.routh_array() > 0))
    assert not ErrorDynamics(1.0, 1.0, 2.0).routh_hurwitz()  # kd kp = 1 < ki = 2


def test_triple_pole_gains_put_every_pole_at_minus_p():
    kp, kd, ki = triple_pole_gains(3.0)
    assert (kp, kd, ki) == (27.0, 9.0, 27.0)
    np.testing.assert_allclose(ErrorDynamics(kp, kd, ki).poles(), -3.0, atol=1e-4)  # triple root: ~eps^(1/3)


def test_final_value_theorem():
    assert ErrorDynamics(2.4, 4.2, 1.0).final_value(3.0) == 0.0  # eq. 12
    assert ErrorDynamics(4.2, 2.4).final_value(1.0) == pytest.approx(-1 / 4.2, rel=1e-15)  # PD: -delta/kp
    assert np.isnan(ErrorDynamics(1.0, 1.0, 2.0).final_value(1.0))


@pytest.mark.parametrize("gains", [(2.4, 4.2, 1.0), (12.0, 21.0, 5.0), (4.2, 2.4, 0.0)])
def test_response_equals_scipy_step_response(gains):
    ed = ErrorDynamics(*gains)
    t = np.linspace(0, 20, 2001)
    _, y = signal.step(ed.transfer_function(), T=t)
    np.testing.assert_allclose(ed.response(t, delta=0.7), 0.7 * y, atol=1e-9)
    # and the time-varying path agrees with the exact one for a constant input
    np.testing.assert_allclose(ed.forced_response(t, np.full(t.size, 0.7), 0.1, -0.2),
                               ed.response(t, 0.7, 0.1, -0.2), atol=1e-9)
    assert ed.response(np.array([50.0, 50.01]), 0.7)[-1] == pytest.approx(ed.final_value(0.7), abs=1e-4)


def test_frequency_response_is_the_polynomial_ratio():
    ed = ErrorDynamics(12.0, 21.0, 5.0)
    f = np.array([0.1, 1.0, 10.0])
    s = 2j * np.pi * f
    np.testing.assert_allclose(ed.frequency_response(f), -s / (s**3 + 21 * s**2 + 12 * s + 5), rtol=1e-12)


def test_summarize():
    out = summarize(2.4, 4.2, 1.0)
    assert out["stable"] and out["final_value_per_unit_delta"] == 0.0
    assert out["decay_rate"] == pytest.approx(0.294, abs=1e-3)
