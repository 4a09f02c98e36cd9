"""The batched simulator against the single-simulation path, point by point."""

from __future__ import annotations

import numpy as np
import pytest

import lapgrasp
from lapgrasp.batch import METRICS, simulate_batch
from lapgrasp.controllers import CONTROLLERS, ControllerError, Gains
from lapgrasp.simulation import SimulationError, simulate

KP = np.array([2.4, 12.0, 5.0, 30.0])
KD = np.array([4.2, 21.0, 6.0, 11.0])
KI = np.array([1.0, 5.0, 2.0, 40.0])
MISMATCH = np.array([1.0, 0.8, 1.3, 1.0])
D_SCALE = np.array([1.0, 2.0, 0.5, 0.0])
AMP = np.array([1.0, 0.5, 1.5, 1.0])
OMEGA = np.array([1.0, 2.0, 0.5, 3.0])


@pytest.mark.parametrize("law", [name for name, cls in CONTROLLERS.items() if not cls.law.momentum])
@pytest.mark.parametrize("integrator, control_dt", [("euler", None), ("rk4", None), ("rk4", 5e-3)])
def test_batch_equals_single_simulations(section5, law, integrator, control_dt):
    cls = CONTROLLERS[law]
    ki = KI if cls.integral else 0.0
    base_ref = lapgrasp.paper_reference()
    kwargs = dict(duration=2.0, dt=1e-3, integrator=integrator, control_dt=control_dt, q0=np.zeros(2),
                  v0=np.zeros(2))
    batch = simulate_batch(section5, law, KP, KD, ki, base_ref, lapgrasp.ConstantDisturbance([1.0, 0.5]),
                           mismatch=MISMATCH, disturbance_scale=D_SCALE, amplitude_scale=AMP, omega=OMEGA,
                           band=1e-2, record=True, **kwargs)
    for i in range(KP.size):
        controller = cls(section5.scaled(MISMATCH[i]), Gains.of(2, KP[i], KD[i], KI[i] if cls.integral else 0.0),
                         allow_unstable=True)
        ref = lapgrasp.Sinusoid(amplitude=0.5 * AMP[i], omega=OMEGA[i], phase=[0.0, np.pi / 2])
        single = simulate(section5, controller, ref, lapgrasp.ConstantDisturbance(np.array([1.0, 0.5]) * D_SCALE[i]),
                          **kwargs)
        np.testing.assert_allclose(batch.q[:, :, i], single.q, rtol=0, atol=1e-12)  # [rad]
        np.testing.assert_allclose(batch.tau[:, :, i], single.tau, rtol=1e-12, atol=1e-12)
        m = single.metrics(band=1e-2)
        for key in METRICS:
            assert batch.metrics[key][i] == pytest.approx(m[key], rel=1e-9, abs=1e-12), key
    assert list(batch.stable) == list(KD * KP > KI) if cls.integral else all(batch.stable)


def test_saturation_and_divergence_per_point(section5):
    limited = section5.with_model(section5.model.copy())
    limited.model.effortLimit[:] = 30.0
    b = simulate_batch(limited, "computed-torque-integral", np.array([12.0, 1e6]), np.array([21.0, 0.1]),
                       np.array([5.0, 1e9]), lapgrasp.paper_reference(), lapgrasp.ConstantDisturbance([1.0, 0.5]),
                       duration=2.0, dt=1e-2, saturate=True, q0=np.zeros(2), v0=np.zeros(2))
    assert b.metrics["peak_torque"][0] <= 30.0 and b.metrics["saturated_fraction"][0] > 0
    unsat = simulate_batch(section5, "computed-torque-integral", np.array([1e6]), 0.1, 1e9,
                           disturbance=lapgrasp.ConstantDisturbance([1.0, 0.5]), duration=2.0, dt=1e-2)
    assert unsat.diverged[0] and np.isnan(unsat.metrics["rms_error"][0]) and not unsat.stable[0]


def test_bad_batches_are_rejected(section5, grasper):
    with pytest.raises(ControllerError, match="kp and kd must be > 0"):
        simulate_batch(section5, "computed-torque", np.array([1.0, -1.0]), 1.0)
    with pytest.raises(SimulationError, match="kp has shape \\(2,\\); give a scalar, \\(3,\\) per point"):
        simulate_batch(section5, "computed-torque", np.ones(2), np.ones(3))
    with pytest.raises(SimulationError, match="mimic joints"):
        simulate_batch(grasper, "computed-torque", 1.0, 1.0)
    with pytest.raises(ControllerError, match="no integral action"):
        simulate_batch(section5, "computed-torque", 1.0, 1.0, 1.0)
    with pytest.raises(SimulationError, match="no parallel Coriolis matrix"):
        simulate_batch(section5, "computed-torque-observer", 1.0, 1.0)
    with pytest.raises(SimulationError, match="not a tool force"):
        simulate_batch(section5, "computed-torque", 1.0, 1.0, disturbance=lapgrasp.ToolForce([1.0, 0.0, 0.0]))
