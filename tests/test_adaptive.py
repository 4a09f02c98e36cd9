"""Adaptive computed torque (Slotine-Li) and the grasped payload, on the one loop."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest

import lapgrasp
from lapgrasp import AdaptationRateWarning
from lapgrasp.batch import METRICS, simulate_batch
from lapgrasp.controllers import AdaptiveComputedTorque, ComputedTorque, Gains
from lapgrasp.exceptions import ControllerError
from lapgrasp.parameters import BaseParameters, Payload, modified_regressor, physical_parameters
from lapgrasp.scenarios import ScenarioError, from_mapping, load_scenario
from lapgrasp.simulation import SimulationError

# a shipped scenario does not warn about its own settings; the warnings expected are caught by pytest.warns
pytestmark = pytest.mark.filterwarnings("error::lapgrasp.AdaptationRateWarning")


@pytest.fixture(scope="module")
def adaptive_run():
    with warnings.catch_warnings():
        warnings.simplefilter("error", AdaptationRateWarning)  # 0.1 1/s x 10 s = 1, at the limit: quiet
        scenario = load_scenario("section5-payload-adaptive")  # a scenario is built as it loads
    return scenario, scenario.build()[1], scenario.run()


def whitened_rate(scenario, controller, result, t0, t1):
    """The decay rate [1/s] of sqrt(theta~^T Gamma^-1 theta~), a least-squares line through its log over [t0, t1]."""
    robot, payload = result.robot, scenario.build()[4]["payload"]
    truth = controller.base.base(physical_parameters(robot.model, payload.theta_with(robot.model)))
    error = controller.estimate(result.z) - truth
    whitened = np.sqrt(np.einsum("ti,ij,tj->t", error, np.linalg.inv(controller.gamma), error))
    window = (result.t >= t0) & (result.t <= t1)
    return -np.polyfit(result.t[window], np.log(whitened[window]), 1)[0]


def test_the_shipped_gamma_rate_is_at_the_limit_and_the_whitened_error_decays_at_it(adaptive_run):
    """gamma_rate = 0.1 1/s x 10 s = 1, the averaging's limit: the run's whitened error decays at 0.10 1/s."""
    scenario, controller, result = adaptive_run
    product = scenario.spec["controller"]["gamma_rate"] * scenario.build()[2].period
    assert product == pytest.approx(AdaptiveComputedTorque.AVERAGING_LIMIT)
    rate = whitened_rate(scenario, controller, result, 10.0, 120.0)
    # documented (README, the scenario): 0.10 1/s over 10-120 s (measured 0.0997); 0.098 over 10-60 s
    assert rate == pytest.approx(0.1, rel=0.05), rate


def test_past_the_limit_the_whitened_error_decays_at_the_documented_0_21():
    """gamma_rate = 0.5 1/s x 10 s = 5 warns, and its whitened error decays at 0.21 1/s (README), not 0.5."""
    shipped = load_scenario("section5-payload-adaptive")
    with pytest.warns(AdaptationRateWarning, match="is 5 > 1"):
        scenario = shipped.with_changes(controller={"gamma_rate": 0.5}, top={"duration": 60.0})
    rate = whitened_rate(scenario, scenario.build()[1], scenario.run(), 10.0, 60.0)
    # documented 0.21 1/s over 10-60 s (measured 0.206); 10 %: the README's rounding and the fit's window
    assert rate == pytest.approx(0.21, rel=0.1), rate
    assert rate < 0.5 * 0.5  # less than half of what gamma_rate asks: the averaging does not hold here


def test_whitened_gain_warns_past_rate_x_period_1(section5):
    """AdaptationRateWarning when rate x the averaged span > AVERAGING_LIMIT = 1, with the numbers and the fix."""
    ref = load_scenario("section5-excite").build()[2]  # period 10 s
    assert AdaptiveComputedTorque.AVERAGING_LIMIT == 1.0
    with warnings.catch_warnings():
        warnings.simplefilter("error", AdaptationRateWarning)
        AdaptiveComputedTorque.whitened_gain(section5, ref, 0.1, 20.0)  # 0.1 x 10 s = 1: at the limit
        AdaptiveComputedTorque.whitened_gain(section5, ref, 0.5, 20.0, duration=2.0)  # 0.5 x 2 s = 1
    with pytest.warns(AdaptationRateWarning) as caught:
        AdaptiveComputedTorque.whitened_gain(section5, ref, 0.11, 20.0)  # 1.1 > 1
    message = str(caught[0].message)
    assert "gamma_rate 0.11 1/s x the reference's period 10 s is 1.1 > 1" in message, message
    assert "use gamma_rate <= 0.1 1/s" in message and "\n" not in message, message
    with pytest.warns(AdaptationRateWarning, match="period 2 s is 1.2 > 1.*gamma_rate <= 0.5 1/s"):
        AdaptiveComputedTorque.whitened_gain(section5, ref, 0.6, 20.0, duration=2.0)
    # and from a scenario's gamma_rate: the shipped 0.1 1/s is quiet, 0.5 1/s warns
    spec = load_scenario("section5-payload-adaptive").spec
    with warnings.catch_warnings():
        warnings.simplefilter("error", AdaptationRateWarning)
        from_mapping(spec)
    with pytest.warns(AdaptationRateWarning, match="gamma_rate 0.5 1/s x the reference's period 10 s is 5 > 1"):
        from_mapping(spec | {"controller": spec["controller"] | {"gamma_rate": 0.5}})


def test_the_law_commands_y_theta_plus_kd_s(section5):
    """One evaluation against the formula, with Pinocchio's regressor: u = Y_b theta_b + K_D s + tau_I."""
    c = AdaptiveComputedTorque(section5, lam=[3.0, 4.0], kd=[7.0, 9.0], gamma=[1.0] * 7, ki=[0.5, 0.25])
    rng = np.random.default_rng(4)
    q, v, qd, vd, ad = (rng.standard_normal(2) for _ in range(5))
    z = np.concatenate([c.theta_b0 * 1.1, [0.2, -0.1]])
    u, zdot = c.evaluate(q, v, z, qd, vd, ad, None)
    lam, kd = np.array([3.0, 4.0]), np.array([7.0, 9.0])
    s = (vd - v) + lam * (qd - q)
    Y = modified_regressor(section5.model, section5.model.createData(), q, v, vd + lam * (qd - q),
                           ad + lam * (vd - v))[:, c.base.index]
    np.testing.assert_allclose(u, Y @ z[:7] + kd * s + z[7:], rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(zdot[:7], Y.T @ s, rtol=1e-13, atol=1e-13)  # Gamma = I
    np.testing.assert_allclose(zdot[7:], [0.5, 0.25] * s, rtol=1e-13)


def test_adaptive_control_converges_on_the_section5_plant_with_a_payload(adaptive_run):
    """The issue's numbers: error below 1e-4 rad by the run's end (120 s at 0.1 1/s), and the base parameters
    within 1 % of the truth (the plant's, with its payload), from the URDF's parameters and an exciting reference."""
    scenario, controller, result = adaptive_run
    payload = scenario.build()[4]["payload"]
    assert result.duration == pytest.approx(120.0)
    e = np.abs(result.error).max(axis=1)
    assert e[result.t >= 110.0].max() < 1e-4  # [rad], the last 10 s (measured 4.5e-6)
    truth = controller.base.base(physical_parameters(result.robot.model, payload.theta_with(result.robot.model)))
    estimate = controller.estimate(result.z)
    relative = np.linalg.norm(estimate - truth, axis=1) / np.linalg.norm(truth)
    assert relative[-1] < 0.01
    grasp = int(np.searchsorted(result.t, payload.t0))
    assert relative[grasp] > 0.2, "the payload must move the truth away from the start, or this tests nothing"
    # the large parameters one by one, within 1 %
    big = np.abs(truth) > 0.1
    np.testing.assert_allclose(estimate[-1, big], truth[big], rtol=0.01)


def test_pd_keeps_the_payload_error_that_the_adaptive_law_removes(adaptive_run):
    scenario, _, adaptive = adaptive_run
    robot, _, reference, disturbance, kwargs = scenario.build()
    pd = ComputedTorque(robot, Gains.of(2, kp=25.0, kd=10.0))
    result = lapgrasp.simulate(robot, pd, reference, disturbance, **kwargs)
    late = result.t >= 110.0
    assert np.abs(result.error[late]).max() > 0.05  # [rad]: PD on the URDF's model leaves the payload's error
    assert np.abs(adaptive.error[late]).max() < 1e-4
    early = result.t < scenario.build()[4]["payload"].t0
    assert np.abs(result.error[early]).max() < 1e-9  # before the grasp, the model is exact


def test_the_payload_changes_the_plant_at_t0_only(section5):
    """Before t0 the run equals one without payload, bit for bit; after it, the plant has the payload."""
    c = ComputedTorque(section5, Gains.of(2, kp=25.0, kd=10.0))
    ref = lapgrasp.paper_reference()
    plain = lapgrasp.simulate(section5, c, ref, duration=2.0, dt=1e-3)
    held = lapgrasp.simulate(section5, c, ref, duration=2.0, dt=1e-3, payload=Payload(0.5, t0=1.0))
    k0 = 1000
    np.testing.assert_array_equal(held.q[:k0 + 1], plain.q[:k0 + 1])
    assert np.abs(held.q[-1] - plain.q[-1]).max() > 1e-3
    # after t0 the recorded acceleration is the payload plant's forward dynamics
    model = lapgrasp.parameters.model_with_parameters(section5.model, Payload(0.5).theta_with(section5.model))
    import pinocchio as pin

    k = 1500
    a = pin.aba(model, model.createData(), held.q[k], held.v[k], held.tau[k])
    np.testing.assert_allclose(held.a[k], a, rtol=1e-12, atol=1e-12)
    with pytest.raises(SimulationError, match="after the run ends"):
        lapgrasp.simulate(section5, c, ref, duration=2.0, dt=1e-3, payload=Payload(0.5, t0=3.0))


@pytest.mark.parametrize("backend", ["compiled", "reference"])
def test_batch_points_equal_single_runs_with_payload_mass_per_point(section5, backend):
    """The adaptive law in a batch: per-point Lambda, K_D and payload mass, each point its single run."""
    ref = load_scenario("section5-excite").build()[2]
    with pytest.warns(AdaptationRateWarning):  # past the limit on purpose: a strong adaptation within 1 s
        gamma = AdaptiveComputedTorque.whitened_gain(section5, ref, 0.5, 20.0)
    lam, kd, masses = np.array([5.0, 3.0, 8.0]), np.array([20.0, 15.0, 30.0]), np.array([0.0, 0.5, 2.0])
    payload = Payload(1.0, t0=0.5)
    q0, v0, _ = ref(0.0)
    kwargs = dict(duration=1.0, dt=1e-3, q0=q0, v0=v0)
    template = AdaptiveComputedTorque(section5, lam=lam[0], kd=kd[0], gamma=gamma)
    batch = simulate_batch(section5, template, {"lambda": lam, "kd": kd}, ref, payload=payload,
                           payload_mass=masses, record=True, backend=backend, **kwargs)
    for i in range(3):
        c = AdaptiveComputedTorque(section5, lam=lam[i], kd=kd[i], gamma=gamma)
        single = lapgrasp.simulate(section5, c, ref, payload=Payload(masses[i], t0=0.5) if masses[i] else None,
                                   backend=backend, **kwargs)
        np.testing.assert_allclose(batch.q[:, :, i], single.q, rtol=0, atol=1e-12)  # [rad]
        np.testing.assert_allclose(batch.tau[:, :, i], single.tau, rtol=1e-12, atol=1e-12)
        m = single.metrics()
        for key in METRICS:
            assert batch.metrics[key][i] == pytest.approx(m[key], rel=1e-9, abs=1e-12), key


def test_whitened_gain_makes_the_averaged_rate_the_same_in_every_direction(section5):
    ref = load_scenario("section5-excite").build()[2]
    base = BaseParameters.of(section5.model)
    t = np.linspace(0, 10, 500, endpoint=False)
    W = lapgrasp.parameters.stacked_regressor(section5.model, *ref(t), base.index)
    G = W.T @ W / t.size
    gamma = AdaptiveComputedTorque.whitened_gain(section5, ref, 0.1, 20.0, base=base)
    # Gamma G / K_D is 0.1 I: the *averaged* linearised parameter error decays at 0.1 1/s in every direction
    # (and so does the run's, 0.1 x 10 s being at the averaging's limit: test_the_shipped_gamma_rate_is_at_...)
    np.testing.assert_allclose(gamma @ G / 20.0, 0.1 * np.eye(base.size), rtol=0, atol=1e-9)
    with pytest.raises(ControllerError, match="does not excite"):
        AdaptiveComputedTorque.whitened_gain(section5, lapgrasp.Constant([0.1, 0.2]), 0.5, 20.0)


def test_bad_adaptive_laws_are_refused(section5, grasper):
    with pytest.raises(ControllerError, match="positive definite"):
        AdaptiveComputedTorque(section5, 1.0, 1.0, -np.eye(7))
    with pytest.raises(ControllerError, match="lam must be > 0"):
        AdaptiveComputedTorque(section5, 0.0, 1.0, 1.0)
    with pytest.raises(lapgrasp.exceptions.ModelError, match="mimic"):
        AdaptiveComputedTorque(grasper, 1.0, 1.0, 1.0)
    spec = load_scenario("section5-payload-adaptive").spec
    for change, message in [({"controller": spec["controller"] | {"gamma": 1.0}}, "gamma or gamma_rate"),
                            ({"controller": spec["controller"] | {"kp": 1.0}},
                             r"\[controller\] kp is given, but type 'adaptive-computed-torque' does not take it "
                             r"\(computed-torque, .*\); drop kp or change the type"),
                            ({"payload": {"mass": 0.5, "frame": "nowhere"}}, "nowhere"),
                            ({"payload": {"mass": -0.5}}, "mass must be > 0"),
                            ({"payload": {"mass": 0.5, "inertia": [1, 0, -1, 0, 0, 1]}}, "positive semi-definite"),
                            ({"payload": {"mass": 0.5, "t0": 200.0}}, "after the run ends")]:
        with pytest.raises(ScenarioError, match=message):
            from_mapping(spec | change)


def test_a_study_varies_the_payload_mass_of_an_adaptive_base():
    """payload_mass is a study parameter: each point equals the scenario run with that payload."""
    from lapgrasp.studies import from_mapping as study_from_mapping
    from lapgrasp.studies import run_rows

    study = study_from_mapping({"name": "payload", "base": "section5-payload-adaptive", "duration": 8.0,
                                "parameters": {"payload_mass": {"values": [0.25, 1.0]}, "kd": {"values": [20.0]}}})
    assert list(study.points["payload_mass"]) == [0.25, 1.0]
    rows = run_rows(study, study.points, threads=1)
    scenario = load_scenario("section5-payload-adaptive").with_changes(top={"duration": 8.0})
    for row in rows:
        single = scenario.with_changes(payload={"mass": row["payload_mass"]}).run()
        assert row["rms_error"] == pytest.approx(single.metrics(band=study.band)["rms_error"], rel=1e-9)
    assert rows[1]["rms_error"] > 2 * rows[0]["rms_error"]  # four times the payload: a larger transient
    with pytest.raises(lapgrasp.StudyError, match="has no \\[payload\\]"):
        study_from_mapping({"base": "paper-fig7", "parameters": {"payload_mass": {"values": [1.0]}}})


def test_with_an_integral_the_estimates_separate_the_disturbance_from_the_payload_slowly():
    """ki > 0 under a constant torque d: tau_I heads to -d and theta_b to the truth, as V' = -s^T K_D s
    says, but slowly on this reference, whose gravity columns are nearly a constant (README)."""
    d = np.array([1.0, 0.5])
    scenario = load_scenario("section5-payload-adaptive").with_changes(
        controller={"ki": 20.0}, disturbance={"type": "constant", "value": d.tolist()}, top={"duration": 200.0})
    robot, controller, reference, disturbance, kwargs = scenario.build()
    result = lapgrasp.simulate(robot, controller, reference, disturbance, **kwargs)
    truth = controller.base.base(physical_parameters(robot.model, kwargs["payload"].theta_with(robot.model)))
    at = {t: int(round(t / 1e-3)) for t in (60.0, 200.0)}
    gap = {t: np.linalg.norm(result.z[k, 7:] + d) for t, k in at.items()}
    param = {t: np.linalg.norm(controller.estimate(result.z[k])[0] - truth) for t, k in at.items()}
    # measured at gamma_rate 0.1 1/s: 0.87, 0.89 (|tau_I + d| 8.6 -> 7.5 N m, ||theta~|| 0.93 -> 0.82)
    assert gap[200.0] < 0.92 * gap[60.0] and param[200.0] < 0.92 * param[60.0], (gap, param)


@pytest.mark.parametrize("payload, message", [
    ('mass = 0.5\nframe = "nowhere"', "nowhere"),
    ("mass = -0.5", "mass must be > 0"),
    ("mass = 0.5\ninertia = [1e-4, 0.0, -1e-4, 0.0, 0.0, 1e-4]", "not positive semi-definite"),
])
def test_a_bad_payload_is_one_line_and_writes_nothing(tmp_path, capsys, payload, message):
    from lapgrasp.cli import main

    text = (lapgrasp.scenarios.SCENARIO_DIR / "section5-payload-adaptive.toml").read_text()
    bad = tmp_path / "bad.toml"
    bad.write_text(text.split("[payload]")[0] + "[payload]\n" + payload + "\n")
    out = tmp_path / "out"
    assert main(["simulate", str(bad), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1, err
    assert not out.exists() or not any(out.iterdir())


def test_compare_payload_ranks_the_laws_on_the_section5_plant(tmp_path):
    from lapgrasp.cli import main

    assert main(["compare", "--payload", "--short", "--plant", "section5", "--quiet", "--out", str(tmp_path)]) == 0
    rows = json.loads((tmp_path / "payload.json").read_text())
    assert {r["payload"] for r in rows} == {0.5, 2.0}  # 0.5 and 2 x the last link's 1 kg
    steady = {mass: {r["controller"]: r["steady"] for r in rows if r["payload"] == mass} for mass in (0.5, 2.0)}
    adaptive = {r["payload"]: r for r in rows if r["controller"].startswith("adaptive")}
    assert all(r["before"] < 1e-10 for r in rows)  # the exact model, before t0
    # 0.5 kg: the adaptive law, at 0.1 1/s (the averaging's limit), is best by the short run's end (70 s)
    s = steady[0.5]
    assert s["adaptive (Slotine-Li)"] < s["momentum observer, K_O = 10 p"] < s["PD (eq. 13)"]
    assert adaptive[0.5]["param_end"] < 0.2 * adaptive[0.5]["param_t0"]  # measured 0.332 -> 0.034
    # 2 kg: with K_D = p M_avg the loaded arm's s loop lags the reference; 60 s of adapting is not enough
    s = steady[2.0]
    assert s["momentum observer, K_O = 10 p"] < s["adaptive (Slotine-Li)"] < s["PD (eq. 13)"]  # 0.062, 0.20, 1.7
    assert (tmp_path / "payload-section5.png").is_file()
    assert "| section5 | 0.5 |" in (tmp_path / "payload.md").read_text()


def test_batch_model_error_on_a_lossy_plant_equals_the_scaled_single_run(wrist):
    """model_scale = s scales the inertial parameters and keeps the joint losses, as Robot.scaled does."""
    ref = lapgrasp.Sinusoid(amplitude=[0.3, 0.2], omega=np.pi, phase=[0.0, np.pi / 2])
    base = BaseParameters.of(wrist.model)
    assert any(name.endswith(".damping") for name in base.names)
    s = np.array([1.0, 1.5, 0.7])
    kwargs = dict(duration=0.05, dt=5e-4, q0=np.zeros(2), v0=np.zeros(2))
    kd = 100.0 * np.diag(wrist.mass_matrix(wrist.neutral()))
    batch = simulate_batch(wrist, AdaptiveComputedTorque(wrist, 100.0, kd, 1e-9),
                           {"lambda": 100.0, "kd": kd[:, None], "model_scale": s}, ref, record=True, **kwargs)
    for i in range(s.size):
        single = lapgrasp.simulate(wrist, AdaptiveComputedTorque(wrist.scaled(s[i]), 100.0, kd, 1e-9), ref,
                                   **kwargs)
        np.testing.assert_allclose(batch.q[:, :, i], single.q, rtol=0, atol=1e-12)  # [rad]
        np.testing.assert_allclose(batch.tau[:, :, i], single.tau, rtol=1e-12, atol=1e-15)


def test_an_off_centre_payload_in_a_rotated_frame_is_pinocchios_appended_body(section5):
    """Payload.parameters_in against Pinocchio's appendBodyToJoint, in a frame rotated and offset."""
    import pinocchio as pin

    model = section5.model.copy()
    tip = model.frames[model.getFrameId("tip")]
    joint = tip.parentJoint
    placement = pin.SE3(pin.utils.rpyToMatrix(0.3, -0.7, 1.1), np.array([0.05, -0.02, 0.01]))
    model.addFrame(pin.Frame("held", joint, model.getFrameId("tip"), tip.placement * placement, pin.OP_FRAME))
    payload = Payload(0.3, com=(0.01, 0.02, -0.03), inertia=(2e-4, 1e-5, 3e-4, -2e-5, 0.0, 4e-4), frame="held")
    appended = model.copy()
    appended.appendBodyToJoint(joint, pin.Inertia(0.3, np.array(payload.com), np.array(payload.inertia)),
                               tip.placement * placement)
    expected = lapgrasp.codegen.inertial_parameters(appended) - lapgrasp.codegen.inertial_parameters(model)
    np.testing.assert_allclose(payload.parameters_in(model), expected, rtol=0, atol=1e-15)
