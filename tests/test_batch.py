"""The batched simulator against the single-simulation path, point by point."""

from __future__ import annotations

import numpy as np
import pytest

import lapgrasp
from lapgrasp.batch import METRICS, simulate_batch
from lapgrasp.controllers import (
    CONTROLLERS,
    ComputedTorque,
    ComputedTorqueIntegral,
    ComputedTorqueObserver,
    ComputedTorqueTorqueIntegral,
    Gains,
)
from lapgrasp.exceptions import ControllerError
from lapgrasp.simulation import SimulationError, simulate

KP = np.array([2.4, 12.0, 5.0, 30.0])
KD = np.array([4.2, 21.0, 6.0, 11.0])
KI = np.array([1.0, 5.0, 2.0, 40.0])
MODEL_SCALE = np.array([1.0, 0.8, 1.3, 1.0])
D_SCALE = np.array([1.0, 2.0, 0.5, 0.0])
AMP = np.array([1.0, 0.5, 1.5, 1.0])
OMEGA = np.array([1.0, 2.0, 0.5, 3.0])
T_F = np.array([0.01, 0.02, 0.005, 0.01])  # [s], the filtered-derivative law's filter per point


def _law(cls, robot, kp, kd, ki=0.0, **options):
    """``cls`` on ``robot`` with these gains (and ``T_f`` for the filtered-derivative law)."""
    if "T_f" in cls.KEYS:
        options.setdefault("filter_time", T_F[0])
    return cls(robot, Gains.of(robot.nv, kp, kd, ki if cls.integral else 0.0), **options)


@pytest.mark.parametrize("law", [name for name, cls in CONTROLLERS.items()  # adaptive: test_adaptive
                                 if not issubclass(cls, ComputedTorqueObserver)
                                 and cls.law_file not in ("adaptive", "task_space")])
@pytest.mark.parametrize("integrator, control_dt", [("euler", None), ("rk4", None), ("rk4", 5e-3)])
def test_batch_equals_single_simulations(section5, law, integrator, control_dt):
    cls = CONTROLLERS[law]
    filtered = "T_f" in cls.KEYS
    base_ref = lapgrasp.paper_reference()
    kwargs = dict(duration=2.0, dt=1e-3, integrator=integrator, control_dt=control_dt, q0=np.zeros(2),
                  v0=np.zeros(2))
    overrides = {"kp": KP, "kd": KD, "model_scale": MODEL_SCALE} | ({"ki": KI} if cls.integral else {}) | \
        ({"T_f": T_F} if filtered else {})
    batch = simulate_batch(section5, _law(cls, section5, KP[0], KD[0], KI[0], allow_unstable=True), overrides,
                           base_ref, lapgrasp.ConstantDisturbance([1.0, 0.5]), disturbance_scale=D_SCALE,
                           amplitude_scale=AMP, omega=OMEGA, band=1e-2, record=True, **kwargs)
    singles = []
    for i in range(KP.size):
        controller = _law(cls, section5.scaled(MODEL_SCALE[i]), KP[i], KD[i], KI[i], allow_unstable=True,
                          **({"filter_time": T_F[i]} if filtered else {}))
        singles.append(controller)
        ref = lapgrasp.Sinusoid(amplitude=0.5 * AMP[i], omega=OMEGA[i], phase=[0.0, np.pi / 2])
        single = simulate(section5, controller, ref, lapgrasp.ConstantDisturbance(np.array([1.0, 0.5]) * D_SCALE[i]),
                          **kwargs)
        np.testing.assert_allclose(batch.q[:, :, i], single.q, rtol=0, atol=1e-12)  # [rad]
        np.testing.assert_allclose(batch.tau[:, :, i], single.tau, rtol=1e-12, atol=1e-12)
        m = single.metrics(band=1e-2)
        for key in METRICS:
            assert batch.metrics[key][i] == pytest.approx(m[key], rel=1e-9, abs=1e-12), key
    assert list(batch.stable) == [c.stable() for c in singles]  # each point's verdict is its own law's
    if filtered:
        return
    assert list(batch.stable) == list(KD * KP > KI) if cls.integral else all(batch.stable)  # Routh-Hurwitz


def test_saturation_and_divergence_per_point(section5):
    limited = section5.with_model(section5.model.copy())
    limited.model.effortLimit[:] = 30.0
    b = simulate_batch(limited, ComputedTorqueIntegral(limited, Gains.of(2, 12.0, 21.0, 5.0), saturate=True),
                       {"kp": np.array([12.0, 1e6]), "kd": np.array([21.0, 0.1]), "ki": np.array([5.0, 1e9])},
                       lapgrasp.paper_reference(), lapgrasp.ConstantDisturbance([1.0, 0.5]),
                       duration=2.0, dt=1e-2, q0=np.zeros(2), v0=np.zeros(2))
    assert b.metrics["peak_torque"][0] <= 30.0 and b.metrics["saturated_fraction"][0] > 0
    unsat = simulate_batch(section5, ComputedTorqueIntegral(section5, Gains.of(2, 12.0, 21.0, 5.0)),
                           {"kp": np.array([1e6]), "kd": 0.1, "ki": 1e9},
                           disturbance=lapgrasp.ConstantDisturbance([1.0, 0.5]), duration=2.0, dt=1e-2,
                           integrator="euler")
    assert unsat.diverged[0] and np.isnan(unsat.metrics["rms_error"][0]) and not unsat.stable[0]


def test_bad_batches_are_rejected(section5):
    pd = ComputedTorque(section5, Gains.of(2, 1.0, 1.0))
    with pytest.raises(ControllerError, match=r"kp must be > 0 for every joint, got \[-1. -1.\]"):
        simulate_batch(section5, pd, {"kp": np.array([1.0, -1.0]), "kd": 1.0})
    with pytest.raises(SimulationError, match="kp has shape \\(2,\\); give a scalar, \\(3,\\) per point"):
        simulate_batch(section5, pd, {"kp": np.ones(2), "kd": np.ones(3)})
    # a key the law does not take (PD's ki, the adaptive law's gamma) is refused, naming the ones it varies
    with pytest.raises(ControllerError) as refused:
        simulate_batch(section5, pd, {"kp": 1.0, "kd": 1.0, "ki": 1.0})
    assert str(refused.value) == "'ki' is not a key ComputedTorque or the plant varies per point; they vary: kp, " \
        "kd, tracking_time, model_scale, rigid.damping, rigid.friction"
    assert "\n" not in str(refused.value)
    with pytest.raises(ControllerError, match="'gamma' is not a key ComputedTorque or the plant varies"):
        simulate_batch(section5, pd, {"gamma": 1.0})
    # the template is a configured controller: a law's name or class says nothing of its observer gain
    for law in ("computed-torque-observer", ComputedTorqueObserver):
        with pytest.raises(ControllerError, match="simulate_batch takes a configured controller as its template"):
            simulate_batch(section5, law, {"kp": 1.0, "kd": 1.0})
    observer = ComputedTorqueObserver(section5, Gains.of(2, 1.0, 1.0), observer_gain=1.0)
    with pytest.raises(ControllerError, match="observer_gain must be > 0"):
        simulate_batch(section5, observer, {"observer_gain": np.array([1.0, -1.0])})
    with pytest.raises(lapgrasp.LoopError, match="anti_windup needs saturate=True and an integral law"):
        ComputedTorqueIntegral(section5, Gains.of(2, 1.0, 1.0, 0.1), anti_windup="conditional")
    with pytest.raises(SimulationError, match="effort_limit is the limit a saturating controller clips at"):
        simulate_batch(section5, pd, effort_limit=np.array([1.0, 2.0]))
    with pytest.raises(SimulationError, match="model_scale must be > 0 at every point"):
        simulate_batch(section5, pd, {"model_scale": np.array([1.0, 0.0])})
    with pytest.raises(SimulationError, match="amplitude_scale and omega vary a Sinusoid reference only"):
        simulate_batch(section5, pd, reference=lapgrasp.Constant([0.1, 0.2]), omega=np.array([1.0, 2.0]))


def test_every_law_and_option_runs_in_a_batch_and_equals_its_single_simulation(section5):
    """What studies refused before: the observer, a tool force, anti-windup, feed-forward, per-point limits."""
    limited = section5.with_model(section5.model.copy())
    limited.model.effortLimit[:] = 30.0
    kp, kd = np.array([25.0, 9.0]), np.array([10.0, 6.0])
    ko = np.array([20.0, 80.0])
    ki = np.array([40.0, 10.0])
    lim = np.array([30.0, 20.0])
    cases = [  # the law, its options (the template's), its per-point keys, the disturbance, the batch's extra
        (ComputedTorqueObserver, dict(observer_gain=ko[0]), {"observer_gain": ko},
         lapgrasp.ToolForce([3.0, -2.0, 1.0], "tip"), {}),
        (ComputedTorqueTorqueIntegral, dict(anti_windup="back-calculation", saturate=True), {"ki": ki},
         lapgrasp.ConstantDisturbance([10.0, -5.0]), dict(effort_limit=lim)),
        (ComputedTorqueIntegral, dict(anti_windup="conditional", saturate=True), {"ki": ki},
         lapgrasp.ConstantDisturbance([10.0, -5.0]), dict(effort_limit=lim)),
        (ComputedTorque, dict(feedforward=True), {}, lapgrasp.ConstantDisturbance([1.0, 0.5], measurable=True), {}),
    ]
    sim = dict(duration=1.0, dt=1e-3, integrator="rk4", q0=np.zeros(2), v0=np.zeros(2))
    for cls, options, keys, disturbance, extra in cases:
        law = cls.TOML_TYPE
        template = cls(limited, Gains.of(2, kp[0], kd[0], ki[0] if cls.integral else 0.0), **options)
        batch = simulate_batch(limited, template, {"kp": kp, "kd": kd} | keys, lapgrasp.paper_reference(),
                               disturbance, record=True, **extra, **sim)
        for i in range(2):
            plant = limited
            if "effort_limit" in extra:
                plant = limited.with_model(limited.model.copy())
                plant.model.effortLimit[:] = lim[i]
            ctor = dict(options)
            if "observer_gain" in keys:
                ctor["observer_gain"] = ko[i]
            controller = cls(plant, Gains.of(2, kp[i], kd[i], ki[i] if cls.integral else 0.0), **ctor)
            single = simulate(plant, controller, lapgrasp.paper_reference(), disturbance, **sim)
            np.testing.assert_allclose(batch.q[:, :, i], single.q, rtol=0, atol=1e-12, err_msg=law)  # [rad]
            np.testing.assert_allclose(batch.tau[:, :, i], single.tau, rtol=1e-12, atol=1e-11, err_msg=law)
            m = single.metrics()
            for key in METRICS:
                assert batch.metrics[key][i] == pytest.approx(m[key], rel=1e-9, abs=1e-12), (law, key)
            if options.get("saturate"):
                assert m["saturated_fraction"] > 0, f"{law}: the case does not saturate, so it tests nothing"
