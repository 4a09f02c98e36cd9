"""The one closed loop (lapgrasp.loop): its two back-ends against each other.

The reference back-end runs lapgrasp/loop/core.py as Python on Pinocchio's own
algorithms (it reproduced the generated Python kernel it replaced bit for bit
on every shipped scenario, the same arithmetic in the same order, before that
kernel was deleted). The compiled back-end runs the same file under numba on
the generated dynamics; it must agree with the reference to 1e-12 over whole
runs, on every shipped scenario and for every law and every loop option.
"""

from __future__ import annotations

import numpy as np
import pytest

import lapgrasp
from lapgrasp.compare import _with_effort_limit
from lapgrasp.loop import LoopError, LoopOptions
from lapgrasp.scenarios import load_scenario, shipped_scenarios


def _state_gap(a: lapgrasp.SimulationResult, b: lapgrasp.SimulationResult) -> float:
    assert a.q.shape == b.q.shape
    gaps = [np.max(np.abs(a.q - b.q)), np.max(np.abs(a.v - b.v)), np.max(np.abs(a.tau - b.tau), initial=0.0)]
    if a.z.size:
        gaps.append(np.max(np.abs(a.z - b.z)))
    return float(max(gaps))


@pytest.mark.parametrize("name", sorted(shipped_scenarios()))
def test_compiled_equals_reference_on_every_shipped_scenario(name):
    robot, controller, reference, disturbance, kwargs = load_scenario(name).build()
    kwargs["duration"] = min(kwargs["duration"], 0.3)
    kwargs.pop("backend")
    runs = {b: lapgrasp.simulate(robot, controller, reference, disturbance, backend=b, **kwargs)
            for b in ("reference", "compiled")}
    assert _state_gap(runs["reference"], runs["compiled"]) < 1e-12  # [rad, rad/s, N m]
    np.testing.assert_allclose(runs["compiled"].disturbance, runs["reference"].disturbance, rtol=1e-13, atol=1e-15)


def _variants(section5):
    """Every law under every option, on the Section 5 plant (one compile per law)."""
    lim = 30.0
    plant = _with_effort_limit(section5, lim)
    base = dict(duration=0.5, dt=1e-3)
    laws = {
        "pd": (lapgrasp.ComputedTorque, dict(gains=lapgrasp.Gains.of(2, kp=25.0, kd=10.0))),
        "integral": (lapgrasp.ComputedTorqueIntegral, dict(gains=lapgrasp.Gains.triple_pole(2, 5.0))),
        "torque-integral": (lapgrasp.ComputedTorqueTorqueIntegral, dict(gains=lapgrasp.Gains.triple_pole(2, 5.0))),
        "observer": (lapgrasp.ComputedTorqueObserver, dict(gains=lapgrasp.Gains.of(2, kp=25.0, kd=10.0),
                                                           observer_gain=20.0)),
    }
    options = {
        "rk4": dict(integrator="rk4"),
        "euler": dict(integrator="euler"),
        "sampled": dict(integrator="rk4", control_dt=2e-3),
        "saturated": dict(integrator="rk4", saturate=True),
        "conditional": dict(integrator="rk4", saturate=True, anti_windup="conditional"),
        "back-calculation": dict(integrator="euler", saturate=True, anti_windup="back-calculation"),
        "feedforward": dict(integrator="rk4", feedforward=True),
        "tool-force": dict(integrator="rk4", tool=True),
    }
    for law, (cls, ctor) in laws.items():
        for option, spec in options.items():
            spec = dict(spec)
            integral = cls.integral
            if "anti_windup" in spec and not integral:
                continue
            ctor_kwargs = dict(ctor)
            for key in ("saturate", "anti_windup", "feedforward"):
                if key in spec:
                    ctor_kwargs[key] = spec.pop(key)
            tool = spec.pop("tool", False)
            yield f"{law}-{option}", plant, cls, ctor_kwargs, base | spec, tool, lim


def _run(robot, cls, ctor, sim, tool, backend):
    controller = cls(robot, **ctor)
    if tool:
        disturbance = lapgrasp.ToolForce([3.0, -2.0, 1.0], "tip")
    else:
        disturbance = lapgrasp.ConstantDisturbance([40.0, -20.0] if ctor.get("saturate") else [1.0, 0.5],
                                                   measurable=ctor.get("feedforward", False))
    return lapgrasp.simulate(robot, controller, lapgrasp.paper_reference(), disturbance, backend=backend,
                             q0=np.zeros(2), v0=np.zeros(2), **sim)


def test_compiled_equals_reference_for_every_law_and_option(section5):
    """The differential test: 4 laws x 8 options on the Section 5 plant, whole runs."""
    worst = {}
    for label, robot, cls, ctor, sim, tool, _ in _variants(section5):
        ref = _run(robot, cls, ctor, sim, tool, "reference")
        compiled = _run(robot, cls, ctor, sim, tool, "compiled")
        worst[label] = _state_gap(ref, compiled)
        if ctor.get("saturate"):
            assert ref.saturated.any(), f"{label}: the variant does not saturate, so it tests nothing"
    assert max(worst.values()) < 1e-12, {k: f"{v:.1e}" for k, v in worst.items() if v >= 1e-12}
    assert len(worst) == 28  # 4 laws x 8 options, less anti-windup for the two laws without an integral


def test_compiled_runs_the_grasper_with_its_mimic_jaw(grasper):
    """The 5-dof grasper (mimic jaw, joint damping) runs compiled and agrees with the reference."""
    gains = lapgrasp.Gains.triple_pole(grasper.nv, 100.0)
    controller = lapgrasp.ComputedTorqueIntegral(grasper, gains)
    reference = lapgrasp.Constant(np.clip(np.full(grasper.nq, 0.05), grasper.lower, grasper.upper))
    runs = {b: lapgrasp.simulate(grasper, controller, reference, lapgrasp.ConstantDisturbance(
        np.full(grasper.nv, 1e-3)), duration=0.05, dt=1e-4, backend=b) for b in ("reference", "compiled")}
    assert _state_gap(runs["reference"], runs["compiled"]) < 1e-12


def test_loop_options_are_validated_once():
    with pytest.raises(LoopError, match="integrator 'leapfrog' is unknown"):
        LoopOptions(integrator="leapfrog").validate(0)
    with pytest.raises(LoopError, match="anti_windup needs a law with an internal state and saturate=True"):
        LoopOptions(anti_windup="conditional", saturate=False).validate(2)
    with pytest.raises(LoopError, match="backend 'gpu' is unknown"):
        LoopOptions(backend="gpu").validate(0)
    with pytest.raises(LoopError, match="whole number of plant steps"):
        LoopOptions(ratio=-1).validate(0)


def test_a_joint_the_generator_does_not_cover_runs_on_the_reference_with_one_warning(section5, monkeypatch):
    from lapgrasp import codegen
    from lapgrasp.exceptions import ReferenceFallbackWarning, UnsupportedJoint

    def refuse(model, **kwargs):
        raise UnsupportedJoint("joint2", "JointModelSpherical")

    monkeypatch.setattr(codegen, "compile_dynamics", refuse)
    monkeypatch.setattr(lapgrasp.loop, "_LOADED", {})
    controller = lapgrasp.ComputedTorque(section5, lapgrasp.Gains.of(2, kp=4.0, kd=4.0))
    with pytest.warns(ReferenceFallbackWarning, match="joint 'joint2' is a JointModelSpherical.*reference back-end"):
        fallback = lapgrasp.simulate(section5, controller, lapgrasp.paper_reference(), duration=0.1)
    reference = lapgrasp.simulate(section5, controller, lapgrasp.paper_reference(), duration=0.1,
                                  backend="reference")
    assert _state_gap(fallback, reference) == 0.0  # it is the reference back-end


def test_simulate_refuses_an_unknown_backend(section5):
    controller = lapgrasp.ComputedTorque(section5, lapgrasp.Gains.of(2, kp=4.0, kd=4.0))
    with pytest.raises(lapgrasp.SimulationError, match="backend 'fast' is unknown"):
        lapgrasp.simulate(section5, controller, lapgrasp.paper_reference(), duration=0.1, backend="fast")


def test_controller_on_a_scaled_model_runs_on_the_same_compiled_code(section5, capfd):
    """Model mismatch: a controller on section5.scaled(1.3) against the plant section5. The compiled loop
    equals the reference, and reuses the dynamics (and the loop) compiled for the matched pair: the
    inertial parameters are runtime inputs."""
    from lapgrasp import loop
    from lapgrasp.codegen import build

    mismatched = section5.scaled(1.3)
    laws = {"observer": (lapgrasp.ComputedTorqueObserver, dict(gains=lapgrasp.Gains.of(2, kp=25.0, kd=10.0),
                                                                  observer_gain=20.0)),
            "integral": (lapgrasp.ComputedTorqueIntegral, dict(gains=lapgrasp.Gains.triple_pole(2, 5.0)))}
    sim = dict(duration=0.5, dt=1e-3, integrator="rk4")
    for label, (cls, ctor) in laws.items():
        matched = _run(section5, cls, ctor, sim, True, "compiled")  # compiles (or loads) the dynamics and loop
        capfd.readouterr()
        loaded = dict(build._LOADED)

        def run(backend, cls=cls, ctor=ctor):
            controller = cls(mismatched, **ctor)
            return lapgrasp.simulate(section5, controller, lapgrasp.paper_reference(),
                                     lapgrasp.ToolForce([3.0, -2.0, 1.0], "tip"), backend=backend,
                                     q0=np.zeros(2), v0=np.zeros(2), **sim)

        ref, compiled = run("reference"), run("compiled")
        assert _state_gap(ref, compiled) < 1e-12, label
        assert _state_gap(matched, compiled) > 1e-6, label  # the mismatch shows: theta reached the controller
        assert "compiling" not in capfd.readouterr().err, label
        assert build._LOADED == loaded, label  # no new dynamics module
        tip = section5.frame_id("tip")
        assert loop.compiled_loop(mismatched.model, section5.model, tip).key == \
            loop.compiled_loop(section5.model, section5.model, tip).key
