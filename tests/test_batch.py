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


@pytest.mark.parametrize("law", [name for name, cls in CONTROLLERS.items()  # adaptive: test_adaptive
                                 if not cls.momentum and cls.law_file not in ("adaptive", "task_space")])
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
                           disturbance=lapgrasp.ConstantDisturbance([1.0, 0.5]), duration=2.0, dt=1e-2,
                           integrator="euler")
    assert unsat.diverged[0] and np.isnan(unsat.metrics["rms_error"][0]) and not unsat.stable[0]


def test_bad_batches_are_rejected(section5):
    with pytest.raises(ControllerError, match="kp and kd must be > 0"):
        simulate_batch(section5, "computed-torque", np.array([1.0, -1.0]), 1.0)
    with pytest.raises(SimulationError, match="kp has shape \\(2,\\); give a scalar, \\(3,\\) per point"):
        simulate_batch(section5, "computed-torque", np.ones(2), np.ones(3))
    with pytest.raises(ControllerError, match="no integral action"):
        simulate_batch(section5, "computed-torque", 1.0, 1.0, 1.0)
    with pytest.raises(ControllerError, match="needs observer_gain"):
        simulate_batch(section5, "computed-torque-observer", 1.0, 1.0)
    with pytest.raises(ControllerError, match="observer_gain must be > 0"):
        simulate_batch(section5, "computed-torque-observer", 1.0, 1.0, observer_gain=np.array([1.0, -1.0]))
    with pytest.raises(lapgrasp.LoopError, match="anti_windup needs saturate=True and an integral law"):
        simulate_batch(section5, "computed-torque-integral", 1.0, 1.0, 0.1, anti_windup="conditional")
    with pytest.raises(SimulationError, match="amplitude_scale and omega vary a Sinusoid reference only"):
        simulate_batch(section5, "computed-torque", 1.0, 1.0, reference=lapgrasp.Constant([0.1, 0.2]),
                       omega=np.array([1.0, 2.0]))


def test_every_law_and_option_runs_in_a_batch_and_equals_its_single_simulation(section5):
    """What studies refused before: the observer, a tool force, anti-windup, feed-forward, per-point limits."""
    limited = section5.with_model(section5.model.copy())
    limited.model.effortLimit[:] = 30.0
    kp, kd = np.array([25.0, 9.0]), np.array([10.0, 6.0])
    ko = np.array([20.0, 80.0])
    lim = np.array([30.0, 20.0])
    cases = [
        ("computed-torque-observer", dict(observer_gain=ko), lapgrasp.ToolForce([3.0, -2.0, 1.0], "tip"), {}),
        ("computed-torque-torque-integral", dict(ki=np.array([40.0, 10.0]), anti_windup="back-calculation",
                                                 saturate=True, effort_limit=lim),
         lapgrasp.ConstantDisturbance([10.0, -5.0]), {}),
        ("computed-torque-integral", dict(ki=np.array([40.0, 10.0]), anti_windup="conditional", saturate=True,
                                          effort_limit=lim), lapgrasp.ConstantDisturbance([10.0, -5.0]), {}),
        ("computed-torque", {}, lapgrasp.ConstantDisturbance([1.0, 0.5], measurable=True), dict(feedforward=True)),
    ]
    sim = dict(duration=1.0, dt=1e-3, integrator="rk4", q0=np.zeros(2), v0=np.zeros(2))
    for law, extra, disturbance, options in cases:
        extra = dict(extra)
        ki = extra.pop("ki", 0.0)
        batch = simulate_batch(limited, law, kp, kd, ki, lapgrasp.paper_reference(), disturbance, record=True,
                               **extra, **options, **sim)
        for i in range(2):
            cls = CONTROLLERS[law]
            plant = limited
            if "effort_limit" in extra:
                plant = limited.with_model(limited.model.copy())
                plant.model.effortLimit[:] = lim[i]
            ctor = {k: v for k, v in extra.items() if k in ("saturate", "anti_windup")} | options
            if "observer_gain" in extra:
                ctor["observer_gain"] = ko[i]
            controller = cls(plant, Gains.of(2, kp[i], kd[i], ki[i] if np.ndim(ki) else ki), **ctor)
            single = simulate(plant, controller, lapgrasp.paper_reference(), disturbance, **sim)
            np.testing.assert_allclose(batch.q[:, :, i], single.q, rtol=0, atol=1e-12, err_msg=law)  # [rad]
            np.testing.assert_allclose(batch.tau[:, :, i], single.tau, rtol=1e-12, atol=1e-11, err_msg=law)
            m = single.metrics()
            for key in METRICS:
                assert batch.metrics[key][i] == pytest.approx(m[key], rel=1e-9, abs=1e-12), (law, key)
            if extra.get("saturate"):
                assert m["saturated_fraction"] > 0, f"{law}: the case does not saturate, so it tests nothing"
