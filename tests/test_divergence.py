"""Divergence is never silent: the loop checks every sample, and a step too coarse for the gains is refused.

The step maps of :mod:`lapgrasp.analysis` are checked against closed forms
(the stability limits of semi-implicit Euler and RK4) and against the loop
itself, on a plant where computed torque leaves exactly the linear error loop.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import cartesian_robot

import lapgrasp
from lapgrasp import simulation
from lapgrasp.analysis import ErrorLoop, largest_stable_step, step_matrix
from lapgrasp.controllers import ComputedTorque, ComputedTorqueIntegral, Gains
from lapgrasp.disturbances import ConstantDisturbance, StepDisturbance
from lapgrasp.exceptions import SimulationDiverged, SimulationError
from lapgrasp.references import Constant


@pytest.mark.parametrize(("loop", "integrator", "limit"), [
    (ErrorLoop.pid("", 100.0, 0.0), "euler", 2 / 10),  # an undamped mode: semi-implicit Euler needs h w <= 2
    (ErrorLoop.pid("", 100.0, 0.0), "rk4", 2 * math.sqrt(2) / 10),  # RK4 on the imaginary axis: |z| <= 2 sqrt(2)
    (ErrorLoop.first_order("", 10.0), "euler", 2 / 10),  # a real pole -r: explicit Euler's |1 - h r| <= 1
    (ErrorLoop.first_order("", 10.0), "rk4", 2.785293563 / 10),  # RK4's real-axis limit: R(-2.7853) = 1
])
def test_step_limits_match_the_closed_forms(loop, integrator, limit):
    assert largest_stable_step(loop, integrator) == pytest.approx(limit, rel=2e-3)  # bisection to 0.1 %


def test_the_euler_step_matrix_is_the_loops_recursion():
    kp, kd, ki, h = 12.0, 3.0, 5.0, 0.05
    x = np.array([0.3, -0.1, 0.02])
    e, de, w = x
    a = -kp * e - kd * de - ki * w
    de_new = de + h * a
    expected = np.array([e + h * de_new, de_new, w + h * e])  # v first, then q with the new v, w with the old e
    assert np.allclose(step_matrix(ErrorLoop.pid("", kp, kd, ki), h, "euler") @ x, expected, rtol=0, atol=1e-15)


def test_rk4_step_matrix_is_the_taylor_polynomial_of_the_exponential():
    from scipy.linalg import expm

    kp, kd, ki, h = 12.0, 3.0, 5.0, 1e-3
    A = np.array([[0.0, 1.0, 0.0], [-kp, -kd, -ki], [1.0, 0.0, 0.0]])
    step = step_matrix(ErrorLoop.pid("", kp, kd, ki), h, "rk4")
    assert np.abs(step - expm(h * A)).max() < 1e-14  # O(h^5 |A|^5) ~ 1e-15


def _cartesian_run(tmp_path, dt, steps, integrator, monkeypatch=None):
    robot = cartesian_robot(tmp_path)
    if monkeypatch is not None:  # the loop itself, without the check in front of it
        monkeypatch.setattr(simulation, "check_step", lambda *args, **kwargs: None)
    controller = ComputedTorque(robot, Gains.of(2, kp=100.0, kd=0.5))
    return lapgrasp.simulate(robot, controller, Constant([0.0, 0.0]), duration=steps * dt, dt=dt,
                             integrator=integrator, q0=np.array([0.1, -0.05]), v0=np.zeros(2))


@pytest.mark.parametrize("integrator", ["euler", "rk4"])
def test_the_predicted_limit_is_the_loops_own(integrator, tmp_path, monkeypatch):
    """On a constant-M plant the loop's error obeys the linear recursion: the limit is the loop's own."""
    limit = largest_stable_step(ErrorLoop.pid("", 100.0, 0.5), integrator)
    inside = _cartesian_run(tmp_path, 0.97 * limit, 4000, integrator)
    assert inside.completed and np.abs(inside.q[-1]).max() < 1e-6  # it decays from 0.1 [m], if slowly
    with pytest.raises(SimulationError, match=r"too coarse for the gains.*take dt <= "):
        _cartesian_run(tmp_path, 1.03 * limit, 4000, integrator)
    with pytest.raises(SimulationDiverged):  # and without the refusal the loop does diverge there
        _cartesian_run(tmp_path, 1.03 * limit, 4000, integrator, monkeypatch)


def test_a_coarse_step_is_refused_before_any_work_in_one_line(section5):
    """The paper's Fig. 8 gains at dt = 1 s once "completed" with |q| = 5e22 rad."""
    with pytest.raises(SimulationError, match=r"dt = 1 s \(rk4\) is too coarse.*take dt <= 0\.136 s$") as e:
        lapgrasp.simulate(section5, ComputedTorqueIntegral(section5, Gains.of(2, kp=12.0, kd=21.0, ki=5.0)),
                          lapgrasp.paper_reference(), duration=30.0, dt=1.0)
    assert "\n" not in str(e.value)


def test_a_sampled_controller_is_held_to_its_period(section5):
    controller = ComputedTorque(section5, Gains.of(2, kp=4e4, kd=400.0))
    with pytest.raises(SimulationError, match=r"control_dt = 0\.01 s \(a held command\)"):
        lapgrasp.simulate(section5, controller, Constant([0.1, 0.0]), duration=0.1, dt=1e-4, control_dt=1e-2)


@pytest.mark.parametrize("backend", ["compiled", "reference"])
def test_a_run_shorter_than_fifty_steps_that_diverges_raises(backend, tmp_path):
    robot = cartesian_robot(tmp_path)
    controller = ComputedTorque(robot, Gains.of(2, kp=4.0, kd=4.0))
    with pytest.raises(SimulationDiverged) as e:
        lapgrasp.simulate(robot, controller, Constant([0.0, 0.0]), ConstantDisturbance([1e17, 0.0]),
                          duration=0.01, dt=1e-3, integrator="euler", backend=backend)  # 10 steps
    assert not e.value.result.completed and e.value.result.t.size <= 11


@pytest.mark.parametrize("backend", ["compiled", "reference"])
def test_a_divergence_in_the_last_steps_raises(backend, tmp_path):
    robot = cartesian_robot(tmp_path)
    controller = ComputedTorque(robot, Gains.of(2, kp=4.0, kd=4.0))
    dt, steps = 1e-3, 200
    late = StepDisturbance([1e17, 0.0], t0=(steps - 2) * dt)  # on for the last two steps only
    with pytest.raises(SimulationDiverged, match="became non-finite, or beyond 1e\\+12"):
        lapgrasp.simulate(robot, controller, Constant([0.0, 0.0]), late, duration=steps * dt, dt=dt,
                          integrator="euler", backend=backend)
    calm = lapgrasp.simulate(robot, controller, Constant([0.0, 0.0]), StepDisturbance([1.0, 0.0], t0=0.198),
                             duration=steps * dt, dt=dt, integrator="euler", backend=backend)
    assert calm.completed  # the control: the same run with a small step completes
