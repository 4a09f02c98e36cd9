"""The filtered-derivative PID law against its mathematics: the closed loop is its linear error loop.

On a plant whose M is constant (two prismatic joints), computed torque on the exact model leaves
``e'' = -(K_P e + K_D (e - w) / T_f + K_I z)``, ``z' = e``, ``w' = (e - w) / T_f`` exactly: the run must
follow ``expm(A t) x0`` of the law's own error loop, whose poles are the roots of the quartic its
docstring states.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import cartesian_robot
from scipy.linalg import expm

import lapgrasp
from lapgrasp.controllers import ComputedTorqueFilteredPID, Gains
from lapgrasp.exceptions import ControllerError

KP, KD, KI, TF = 100.0, 20.0, 50.0, 0.02


def test_the_error_loops_poles_are_the_quartics_roots(cartesian):
    law = ComputedTorqueFilteredPID(cartesian, Gains.of(2, KP, KD, KI), filter_time=TF)
    quartic = np.roots([TF, 1.0, KD + KP * TF, KP + KI * TF, KI])
    for loop in law.error_loops():
        poles = np.sort_complex(loop.poles())
        assert np.abs(poles - np.sort_complex(quartic)).max() < 1e-9 * np.abs(quartic).max()
    assert law.stable()


def test_the_closed_loop_follows_the_exponential_of_its_error_loop(cartesian):
    law = ComputedTorqueFilteredPID(cartesian, Gains.of(2, KP, KD, KI), filter_time=TF)
    q0 = np.array([0.1, -0.05])
    result = lapgrasp.simulate(cartesian, law, lapgrasp.Constant([0.0, 0.0]), duration=0.5, dt=1e-4,
                               integrator="rk4", q0=q0, v0=np.zeros(2))
    A = law.error_loops()[0].A
    n = 2
    for j in range(n):
        x0 = np.array([-q0[j], 0.0, 0.0, 0.0])  # e = q_d - q, e' = 0, z = 0, w = 0 (the filter starts empty)
        expected = np.array([expm(A * t) @ x0 for t in result.t])
        assert np.abs(-result.q[:, j] - expected[:, 0]).max() < 1e-9 * abs(q0[j])  # RK4 at h |p| = 0.005
        assert np.abs(result.z[:, j] - expected[:, 2]).max() < 1e-9 * abs(q0[j])  # the integral
        assert np.abs(result.z[:, n + j] - expected[:, 3]).max() < 1e-9 * abs(q0[j])  # the filter state


def test_it_is_the_integral_law_as_the_filter_vanishes(cartesian):
    """T_f -> 0: the filtered derivative is e' itself, and the run is the integral law's to O(T_f)."""
    ref = lapgrasp.paper_reference()
    d = lapgrasp.ConstantDisturbance([0.5, 0.2])
    plain = lapgrasp.simulate(cartesian, lapgrasp.ComputedTorqueIntegral(cartesian, Gains.of(2, 12.0, 21.0, 5.0)),
                              ref, d, duration=3.0, dt=1e-3, start="reference")
    gaps = []
    for tf in (4e-3, 2e-3):
        filtered = lapgrasp.simulate(cartesian, ComputedTorqueFilteredPID(cartesian, Gains.of(2, 12.0, 21.0, 5.0),
                                                                        filter_time=tf), ref, d, duration=3.0, dt=1e-3,
                                     start="reference")
        gaps.append(np.abs(filtered.q - plain.q).max())
    assert 0.4 < gaps[1] / gaps[0] < 0.6  # first order in T_f: halving it halves the gap
    assert gaps[1] < 0.01 * np.abs(plain.error).max()  # and it is small: 1.6e-3 of the error at T_f = 2 ms


def test_a_filter_too_slow_for_the_gains_is_refused_in_one_line(tmp_path):
    robot = cartesian_robot(tmp_path)
    with pytest.raises(ControllerError, match=r"T_f s\^4.*fails Routh-Hurwitz.*lower T_f = 1 s") as e:
        ComputedTorqueFilteredPID(robot, Gains.of(2, KP, KD, KI), filter_time=1.0)  # a3 a2 = 120 < a4 a1 = 150
    assert "\n" not in str(e.value)
    with pytest.raises(ControllerError, match="T_f must be > 0 s"):
        ComputedTorqueFilteredPID(robot, Gains.of(2, KP, KD, KI), filter_time=0.0)


def test_back_calculation_without_an_integral_feeds_nothing_back(cartesian):
    """k_i = 0 has no integral to wind up: its back-calculation gain is 0, not 1 / 0 (which made the state NaN)."""
    law = ComputedTorqueFilteredPID(cartesian.with_effort_limit(5.0), Gains.of(2, KP, KD, 0.0), filter_time=TF,
                                    saturate=True, anti_windup="back-calculation")
    assert np.array_equal(law.kb, np.zeros(2))
    u, zdot = law.evaluate(np.zeros(2), np.zeros(2), np.zeros(4), np.full(2, 0.1), np.zeros(2), np.zeros(2), None)
    assert np.all(np.isfinite(zdot)) and np.all(np.isfinite(u))
