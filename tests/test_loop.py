"""The one closed loop (lapgrasp.loop): its two back-ends against each other.

The reference back-end runs lapgrasp/loop/core.py as Python on Pinocchio's own
algorithms (it reproduced the generated Python kernel it replaced bit for bit
on every shipped scenario, the same arithmetic in the same order, before that
kernel was deleted). The compiled back-end runs the same file under numba on
the generated dynamics; it must agree with the reference to 1e-12 over whole
runs, on every shipped scenario and for every law and every loop option.
"""

from __future__ import annotations

import dataclasses
import logging
import re

import numpy as np
import pytest
from conftest import GRASPER_XACRO, WRIST

import lapgrasp
from lapgrasp import loop
from lapgrasp.loop import LoopError, LoopOptions
from lapgrasp.parameters import Payload
from lapgrasp.scenarios import load_scenario, shipped_scenarios
from lapgrasp.simulation import default_tip_frame


def _state_gap(a: lapgrasp.SimulationResult, b: lapgrasp.SimulationResult) -> float:
    """The largest difference of the states q [rad], v [rad/s], and, relative to their size, of the
    torques and the law's state (which may be a torque: hundreds of N m on an arm)."""
    assert a.q.shape == b.q.shape

    def relative(x, y):
        return float(np.max(np.abs(x - y), initial=0.0) / max(1.0, float(np.max(np.abs(x), initial=0.0))))

    gaps = [float(np.max(np.abs(a.q - b.q))), float(np.max(np.abs(a.v - b.v))), relative(a.tau, b.tau)]
    if a.z.size:
        gaps.append(relative(a.z, b.z))
    return max(gaps)


@pytest.mark.parametrize("name", sorted(shipped_scenarios()))
def test_compiled_equals_reference_on_every_shipped_scenario(name):
    robot, controller, reference, disturbance, kwargs = load_scenario(name).build()
    kwargs["duration"] = min(kwargs["duration"], 0.3)
    kwargs.pop("backend")
    if kwargs.get("payload") is not None:  # grasped within the shortened run
        kwargs["payload"] = dataclasses.replace(kwargs["payload"], t0=kwargs["duration"] / 2)
    runs = {b: lapgrasp.simulate(robot, controller, reference, disturbance, backend=b, **kwargs)
            for b in ("reference", "compiled")}
    if controller.task_frames:  # its RCM gain K_P = 6.75e4 1/s^2 turns a 1e-15 m difference into 1e-11 of
        # the arm's 30 N m: the states are held to 1e-12, the torque to 1e-10 (tests/test_task_space.py)
        a, b = runs["reference"], runs["compiled"]
        # the wrist's joints reach 7 rad/s: velocities relative to their size, as the torques are
        assert max(np.abs(a.q - b.q).max(), np.abs(a.v - b.v).max() / max(1.0, np.abs(a.v).max()),
                   np.abs(a.z - b.z).max()) < 1e-12
        assert np.abs(a.tau - b.tau).max() / np.abs(a.tau).max() < 1e-10
        # the tip force through J(q)^T at those states: to 1e-13 of its largest joint torque
        np.testing.assert_allclose(b.disturbance, a.disturbance, rtol=0, atol=1e-13 * np.abs(a.disturbance).max())
    else:
        assert _state_gap(runs["reference"], runs["compiled"]) < 1e-12  # [rad, rad/s, N m]
        np.testing.assert_allclose(runs["compiled"].disturbance, runs["reference"].disturbance, rtol=1e-13,
                                   atol=1e-15)


#: The plants of the differential test: (pole [1/s], dt [s], duration [s], effort limit when saturating [N m],
#: a constant torque that saturates it [N m], a tool force [N], the adaptive law's Gamma).
PLANTS = {
    "section5": (5.0, 1e-3, 0.5, 30.0, 40.0, [3.0, -2.0, 1.0], 1.0),
    "grasper": (100.0, 1e-4, 0.02, 1e-4, 2e-4, [0.5, -0.3, 0.2], 1.0),  # 5 dof, mimic jaw (no adaptive law)
    # the wrist: no mimic joint, so the adaptive law runs, with its damping columns in the regressor
    "wrist": (100.0, 1e-4, 0.02, 1e-4, 2e-4, [0.5, -0.3, 0.2], 1e-9),
    # a 1.3 rad step with Lambda = 20 1/s asks 2 kN m at first: a Gamma of 1 adapts the UR5 into divergence
    "ur5": (20.0, 1e-3, 0.2, 5.0, 10.0, [20.0, -10.0, 5.0], 1e-4),
}


def _plant(name: str, section5, grasper) -> lapgrasp.Robot:
    if name == "section5":
        return section5
    if name == "grasper":
        return grasper
    if name == "wrist":
        return lapgrasp.load_robot(GRASPER_XACRO, joints=WRIST)
    return lapgrasp.load_robot("example-robot-data:ur5")


def _variants(robot, pole, dt, duration, lim, gamma=1.0, only=None):
    """Every law (or the law ``only``) under every option on ``robot`` (the compiled back-end builds one loop
    per law and options: one compile each)."""
    n = robot.nv
    plant = robot.with_effort_limit(lim)
    base = dict(duration=duration, dt=dt)
    pd = lapgrasp.Gains.of(n, kp=pole**2, kd=2 * pole)
    laws = {
        "pd": (lapgrasp.ComputedTorque, dict(gains=pd)),
        "integral": (lapgrasp.ComputedTorqueIntegral, dict(gains=lapgrasp.Gains.triple_pole(n, pole))),
        "torque-integral": (lapgrasp.ComputedTorqueTorqueIntegral, dict(gains=lapgrasp.Gains.triple_pole(n, pole))),
        "observer": (lapgrasp.ComputedTorqueObserver, dict(gains=pd, observer_gain=4 * pole)),
        "pid-filtered": (lapgrasp.ComputedTorqueFilteredPID,
                         dict(gains=lapgrasp.Gains.triple_pole(n, pole), filter_time=0.2 / pole)),
        # Slotine-Li: K_D = p M_jj(0), so that the sliding variable's pole is near -p; the regressor is
        # Pinocchio's (reference) or the generated rnea's, column by column (compiled)
        "adaptive": (lapgrasp.AdaptiveComputedTorque,
                     dict(lam=pole, kd=pole * np.diag(robot.mass_matrix(robot.neutral())), gamma=gamma)),
    }
    if robot.has_mimic_joints:  # Pinocchio's C(q, v) and regressor are wrong, or refused, on mimic models
        del laws["observer"], laws["adaptive"]
    options = _options(dt)
    for law, (cls, ctor) in laws.items():
        if only is not None and law != only:
            continue
        for option, spec in options.items():
            spec = dict(spec)
            if "anti_windup" in spec and not cls.integral:
                continue
            ctor_kwargs = dict(ctor)
            for key in ("saturate", "anti_windup", "feedforward"):
                if key in spec:
                    ctor_kwargs[key] = spec.pop(key)
            tool = spec.pop("tool", False)
            if spec.pop("payload", False):  # a tenth of the robot's mass at the tip, half-way through
                spec["payload"] = Payload(0.1 * robot.total_mass, frame=default_tip_frame(robot), t0=duration / 2)
            yield f"{law}-{option}", plant, cls, ctor_kwargs, base | spec, tool


def _options(dt):
    return {
        "rk4": dict(integrator="rk4"),
        "euler": dict(integrator="euler"),
        "sampled": dict(integrator="rk4", control_dt=2 * dt),
        "saturated": dict(integrator="rk4", saturate=True),
        "conditional": dict(integrator="rk4", saturate=True, anti_windup="conditional"),
        "back-calculation": dict(integrator="euler", saturate=True, anti_windup="back-calculation"),
        "feedforward": dict(integrator="rk4", feedforward=True),
        "tool-force": dict(integrator="rk4", tool=True),
        "payload": dict(integrator="rk4", payload=True),  # the plant's parameters change mid-run
    }


def _target(robot: lapgrasp.Robot) -> lapgrasp.references.Reference:
    if robot.nv == 2 and robot.name == "section5_two_link":
        return lapgrasp.paper_reference()
    upper = np.where(np.isfinite(robot.upper), robot.upper, 1.0)
    return lapgrasp.Constant(0.2 * upper)


def _run(robot, cls, ctor, sim, tool, backend, d_sat=40.0, force=(3.0, -2.0, 1.0)):
    controller = cls(robot, **ctor)
    n = robot.nv
    if tool:
        disturbance = lapgrasp.ToolForce(list(force), default_tip_frame(robot))
    else:
        d = np.resize([d_sat, -0.5 * d_sat] if ctor.get("saturate") else [1.0, 0.5], n)
        disturbance = lapgrasp.ConstantDisturbance(d * (1.0 if ctor.get("saturate") else d_sat / 40.0),
                                                   measurable=ctor.get("feedforward", False))
    return lapgrasp.simulate(robot, controller, _target(robot), disturbance, backend=backend,
                             q0=np.zeros(robot.nq), v0=np.zeros(n), **sim)


LAW_NAMES = ("pd", "integral", "torque-integral", "observer", "adaptive", "pid-filtered")
#: Pinocchio's C(q, v) and regressor are wrong, or refused, on mimic models: the grasper runs neither law.
_MIMIC_REFUSES = {("grasper", "observer"), ("grasper", "adaptive")}


@pytest.mark.parametrize(("plant", "law"), [(p, law) for p in sorted(PLANTS) for law in LAW_NAMES
                                            if (p, law) not in _MIMIC_REFUSES])
def test_compiled_equals_reference_for_every_law_and_option(plant, law, section5, grasper):
    """The differential test: every law x every option x {Section 5, mimic grasper, wrist, UR5}, whole runs.

    One test per (plant, law): the compiled back-end builds one loop per (law, options), a compile each."""
    pole, dt, duration, lim, d_sat, force, gamma = PLANTS[plant]
    robot = _plant(plant, section5, grasper)
    worst = {}
    for label, limited, cls, ctor, sim, tool in _variants(robot, pole, dt, duration, lim, gamma, only=law):
        ref = _run(limited, cls, ctor, sim, tool, "reference", d_sat, force)
        compiled = _run(limited, cls, ctor, sim, tool, "compiled", d_sat, force)
        worst[label] = _state_gap(ref, compiled)
        if ctor.get("saturate"):
            assert ref.saturated.any(), f"{label}: the variant does not saturate, so it tests nothing"
    assert max(worst.values()) < 1e-12, {k: f"{v:.1e}" for k, v in worst.items() if v >= 1e-12}
    # 9 options, less anti-windup for the laws without an integral
    integral = any(cls.integral for _, _, cls, *_ in _variants(robot, pole, dt, duration, lim, gamma, only=law))
    assert len(worst) == (9 if integral else 7)


def test_compiled_runs_the_grasper_with_its_mimic_jaw(grasper):
    """The 5-dof grasper (mimic jaw, joint damping) runs compiled and agrees with the reference."""
    gains = lapgrasp.Gains.triple_pole(grasper.nv, 100.0)
    controller = lapgrasp.ComputedTorqueIntegral(grasper, gains)
    reference = lapgrasp.Constant(np.clip(np.full(grasper.nq, 0.05), grasper.lower, grasper.upper))
    runs = {b: lapgrasp.simulate(grasper, controller, reference, lapgrasp.ConstantDisturbance(
        np.full(grasper.nv, 1e-3)), duration=0.05, dt=1e-4, backend=b) for b in ("reference", "compiled")}
    assert _state_gap(runs["reference"], runs["compiled"]) < 1e-12


def test_loop_options_are_validated_once():
    with pytest.raises(LoopError, match="integrator 'leapfrog' is unknown; choose one of euler, rk4"):
        LoopOptions(integrator="leapfrog").validate()
    with pytest.raises(LoopError, match="integrator \\['euler'\\] is unknown"):  # not a TypeError of hashing
        LoopOptions(integrator=["euler"]).validate()
    integral = ", ".join(name for name in loop.LAWS if hasattr(loop.law_module(name), "torque_per_state"))
    assert {"integral", "torque_integral"} <= set(integral.split(", "))
    with pytest.raises(LoopError, match=re.escape(f"anti_windup needs saturate=True and an integral law ({integral}); "
                                                  "got saturate=False and law 'integral'")):
        LoopOptions(anti_windup="conditional", saturate=False).validate("integral")
    with pytest.raises(LoopError, match="got saturate=True and law 'observer'"):  # a state, but not an integral
        LoopOptions(anti_windup="conditional", saturate=True).validate("observer")
    with pytest.raises(LoopError, match="anti_windup 'clamp' is unknown; choose one of conditional, back-calc"):
        LoopOptions(anti_windup="clamp", saturate=True).validate("integral")
    with pytest.raises(LoopError, match="backend 'gpu' is unknown"):
        LoopOptions(backend="gpu").validate()
    with pytest.raises(LoopError, match="whole number of plant steps"):
        LoopOptions(ratio=-1).validate()
    with pytest.raises(LoopError, match="saturate must be True or False, got 'yes'"):
        LoopOptions(saturate="yes").validate()
    assert LoopOptions(anti_windup="back-calculation", saturate=True).validate("torque_integral").saturate


@pytest.mark.parametrize("option, value, message", [
    ("integrator", "leapfrog", "integrator 'leapfrog' is unknown; choose one of euler, rk4"),
    ("backend", "fast", "backend 'fast' is unknown; choose one of compiled, reference"),
    ("anti_windup", "conditional", "anti_windup needs saturate=True and an integral law"),
])
def test_a_bad_loop_option_gets_one_class_and_message_on_every_path(section5, option, value, message):
    """simulate, simulate_batch, a controller, a scenario and a study all refuse it through LoopOptions."""
    from lapgrasp.batch import simulate_batch
    from lapgrasp.studies import StudyError, from_mapping

    gains = lapgrasp.Gains.of(2, 2.4, 4.2, 1.0)
    paths = {}
    if option == "anti_windup":
        # a batch's options are its template controller's: the controller path is the batch's too
        paths["controller"] = lambda: lapgrasp.ComputedTorqueIntegral(section5, gains, anti_windup=value)
    else:
        controller = lapgrasp.ComputedTorqueIntegral(section5, gains)
        paths["simulate"] = lambda: lapgrasp.simulate(section5, controller, lapgrasp.paper_reference(),
                                                      duration=0.1, **{option: value})
        paths["simulate_batch"] = lambda: simulate_batch(section5, controller, None, duration=0.1,
                                                         **{option: value})
        paths["scenario"] = lambda: load_scenario("paper-fig7").with_changes(top={option: value})
    if option == "integrator":
        paths["study"] = lambda: from_mapping({"base": "paper-fig7", "integrator": value,
                                               "parameters": {"kp": {"values": [1.0, 2.0]}}})
    if option == "anti_windup":  # saturated, but the law has no integral state
        changes = {"controller": {"type": "computed-torque", "saturate": True, "anti_windup": value}}
        paths["scenario"] = lambda: load_scenario("paper-fig6").with_changes(**changes)
    for path, call in paths.items():
        with pytest.raises(lapgrasp.LapgraspError, match=message) as info:
            call()
        # a scenario's and a study's own error wraps the loop's, message and all
        expected = {"scenario": lapgrasp.ScenarioError, "study": StudyError}.get(path, LoopError)
        assert isinstance(info.value, expected), (path, type(info.value))


def test_a_joint_the_generator_does_not_cover_runs_on_the_reference_with_one_warning(section5, monkeypatch):
    from lapgrasp import codegen
    from lapgrasp.exceptions import ReferenceFallbackWarning, UnsupportedJoint

    def refuse(model, **kwargs):
        raise UnsupportedJoint("joint2", "JointModelSpherical")

    monkeypatch.setattr(codegen, "compile_dynamics", refuse)
    monkeypatch.setattr(lapgrasp.loop.compiled, "_BOUND", {})
    controller = lapgrasp.ComputedTorque(section5, lapgrasp.Gains.of(2, kp=4.0, kd=4.0))
    with pytest.warns(ReferenceFallbackWarning, match="joint 'joint2' is a JointModelSpherical.*reference back-end"):
        fallback = lapgrasp.simulate(section5, controller, lapgrasp.paper_reference(), duration=0.1)
    reference = lapgrasp.simulate(section5, controller, lapgrasp.paper_reference(), duration=0.1,
                                  backend="reference")
    assert _state_gap(fallback, reference) == 0.0  # it is the reference back-end


def test_simulate_refuses_an_unknown_backend(section5):
    controller = lapgrasp.ComputedTorque(section5, lapgrasp.Gains.of(2, kp=4.0, kd=4.0))
    with pytest.raises(LoopError, match="backend 'fast' is unknown"):
        lapgrasp.simulate(section5, controller, lapgrasp.paper_reference(), duration=0.1, backend="fast")


def test_controller_on_a_scaled_model_runs_on_the_same_compiled_code(section5, caplog):
    caplog.set_level(logging.INFO, logger="lapgrasp")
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
        caplog.clear()
        loaded = dict(build._LOADED)

        def run(backend, cls=cls, ctor=ctor):
            controller = cls(mismatched, **ctor)
            return lapgrasp.simulate(section5, controller, lapgrasp.paper_reference(),
                                     lapgrasp.ToolForce([3.0, -2.0, 1.0], "tip"), backend=backend,
                                     q0=np.zeros(2), v0=np.zeros(2), **sim)

        ref, compiled = run("reference"), run("compiled")
        assert _state_gap(ref, compiled) < 1e-12, label
        assert _state_gap(matched, compiled) > 1e-6, label  # the mismatch shows: theta reached the controller
        assert "compiling" not in caplog.text, label
        assert build._LOADED == loaded, label  # no new dynamics module
        tip = section5.frame_id("tip")
        assert loop.compiled_loop(mismatched.model, section5.model, tip).key == \
            loop.compiled_loop(section5.model, section5.model, tip).key
