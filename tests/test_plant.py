"""The plant made of components (lapgrasp.plant): the rigid body's losses and a tissue between the jaws.

The tissue's arithmetic is checked against closed forms (its relaxation, its torque as the gradient of its
elastic energy), the closed loop with it against its static equilibrium, RK4's order with its state, the two
back-ends against each other, and a batch point against its own run.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import lapgrasp
from lapgrasp.batch import simulate_batch
from lapgrasp.controllers import ComputedTorqueIntegral
from lapgrasp.controllers.base import Gains
from lapgrasp.exceptions import ControllerError, LoopError, SimulationError
from lapgrasp.plant import COMPONENT_FILES, RigidBody, Tissue, tissue
from lapgrasp.references import Constant

#: A tissue on the Section 5 plant's second joint, scaled to its links (0.1 m lever, 50 mm of tissue).
JAW = {"joint": "joint2", "lever": 0.1, "thickness": 0.05, "stiffness": 500.0}


def _pressed(jaw: Tissue, ramp_rate: float, t_ramp: float, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(q, v)`` of a jaw that compresses ``jaw`` at ``ramp_rate`` [m/s] for ``t_ramp`` s, then holds."""
    delta = ramp_rate * np.minimum(t, t_ramp)
    ddelta = np.where(t < t_ramp, ramp_rate, 0.0)
    q = np.arcsin((jaw.thickness - delta) / (2 * jaw.lever))
    return q, -ddelta / (2 * jaw.lever * np.cos(q))


def test_relaxation_matches_the_closed_form_of_a_ramp_and_hold():
    """Fung's QLV with two Prony terms: F(t) under a compression ramp then hold, in closed form, to 1e-9."""
    jaw = Tissue(joint="j", lever=0.01, thickness=0.004, stiffness=800.0, alpha=0.0,
                 relaxation=((0.3, 0.05), (0.2, 0.5))).resolve(["j"])
    pp = jaw.parameters()
    rho, t_r = 0.01, 0.1  # 1 mm in 0.1 s, then held

    def rhs(t: float, h: np.ndarray) -> np.ndarray:
        q, v = _pressed(jaw, rho, t_r, np.array([t]))
        out = np.zeros(2)
        tissue.rate(q, v, h, pp, np.zeros(1), out)
        return out

    t = np.linspace(0, 1.0, 41)
    ramp = solve_ivp(rhs, (0, t_r), np.zeros(2), rtol=1e-12, atol=1e-15, dense_output=True)
    hold = solve_ivp(rhs, (t_r, 1.0), ramp.y[:, -1], rtol=1e-12, atol=1e-15, dense_output=True)
    h = np.array([ramp.sol(tk) if tk <= t_r else hold.sol(tk) for tk in t])
    q, v = _pressed(jaw, rho, t_r, t)
    got = jaw.grip_force(q[:, None], v[:, None], h)

    k, terms = jaw.stiffness, jaw.relaxation
    g_inf = 1 - sum(g for g, _ in terms)
    expected = g_inf * k * rho * np.minimum(t, t_r)
    for g, tau in terms:
        at_end = k * rho * tau * (1 - math.exp(-t_r / tau))
        expected += g * np.where(t <= t_r, k * rho * tau * (1 - np.exp(-t / tau)), at_end * np.exp(-(t - t_r) / tau))
    np.testing.assert_allclose(got, expected, rtol=1e-9, atol=1e-12)
    held = t > t_r  # under the held compression the force relaxes toward g_inf of it, from above
    assert np.all(np.diff(got[held]) < 0) and got[-1] > g_inf * k * rho * t_r


@pytest.mark.parametrize("exponent", [1.0, 1.5, 2.0])
def test_the_joint_torque_is_the_gradient_of_the_elastic_energy(exponent):
    """Without damping or relaxation, tau(q) = -dU/dq with U = k delta^(n+1) / (n+1), by central differences."""
    jaw = Tissue(**JAW, exponent=exponent, alpha=0.0, relaxation=()).resolve(["joint1", "joint2"])
    pp = jaw.parameters()

    def energy(q2: float) -> float:
        delta = max(jaw.thickness - 2 * jaw.lever * math.sin(q2), 0.0)
        return jaw.stiffness * delta ** (exponent + 1) / (exponent + 1)

    for q2 in (-0.1, 0.05, 0.2):
        tau = np.zeros(2)
        tissue.force(np.array([0.3, q2]), np.zeros(2), np.zeros(0), pp, np.zeros(2), tau)
        h = 1e-6
        assert tau[1] == pytest.approx(-(energy(q2 + h) - energy(q2 - h)) / (2 * h), rel=1e-8)
        assert tau[0] == 0.0
    tau = np.zeros(2)  # open past the contact angle: no force
    tissue.force(np.array([0.0, jaw.contact_angle + 1e-3]), np.zeros(2), np.zeros(0), pp, np.zeros(2), tau)
    assert not tau.any()


def test_hunt_crossley_damping_opposes_compression_and_never_pulls():
    """lambda delta^n delta': it adds force while closing, takes it away while opening, and F stays >= 0."""
    jaw = Tissue(**JAW, alpha=5.0, relaxation=()).resolve(["joint1", "joint2"])
    pp, q = jaw.parameters(), np.array([0.0, 0.1])
    forces = {}
    for label, v2 in (("closing", -1.0), ("still", 0.0), ("opening", 1.0), ("snapping open", 1e3)):
        forces[label] = jaw.grip_force(q[None], np.array([[0.0, v2]]), np.zeros((1, 0)))[0]
    delta = jaw.thickness - 2 * jaw.lever * math.sin(0.1)
    lam = 1.5 * 5.0 * jaw.stiffness
    assert forces["still"] == pytest.approx(jaw.stiffness * delta, rel=1e-12)
    assert forces["closing"] == pytest.approx(jaw.stiffness * delta + lam * delta * 2 * jaw.lever * math.cos(0.1),
                                              rel=1e-12)
    assert forces["opening"] < forces["still"] < forces["closing"]
    assert forces["snapping open"] == 0.0
    tau = np.zeros(2)
    tissue.force(q, np.array([0.0, 1e3]), np.zeros(0), pp, np.zeros(2), tau)
    assert not tau.any()


def _integral(section5):
    return ComputedTorqueIntegral(section5, Gains.of(2, 100.0, 20.0, 200.0))


def test_the_integral_law_holds_the_jaw_against_the_relaxed_tissue(section5):
    """At rest at q_d, the command is g(q_d) minus the relaxed tissue's torque 2 l cos q g_inf k delta^n."""
    jaw = Tissue(**JAW, relaxation=((0.5, 0.2),))
    q_d = np.array([0.0, 0.1])
    result = lapgrasp.simulate(section5, _integral(section5), Constant(q_d), duration=20.0, dt=1e-3,
                               components=[jaw])
    delta = jaw.thickness - 2 * jaw.lever * math.sin(q_d[1])
    relaxed = 0.5 * jaw.stiffness * delta  # g_inf k delta
    expected = section5.rnea(q_d, np.zeros(2), np.zeros(2))
    expected[1] -= 2 * jaw.lever * math.cos(q_d[1]) * relaxed
    np.testing.assert_allclose(result.q[-1], q_d, atol=1e-10)
    np.testing.assert_allclose(result.tau[-1], expected, rtol=1e-9)
    assert result.plant_state_names == ("tissue.h1",)
    assert abs(result.plant_state[-1, 0]) < 1e-8  # the Prony term has relaxed (tau_1 = 0.2 s, 20 s run), of 7.5 N
    assert result.plant_state[0, 0] == 0.0 and result.plant_state[50, 0] < 0  # opening from rest unloads it
    assert result.info["plant"] == [jaw.resolve(section5.joint_names).describe()]


def test_rk4_is_fourth_order_with_a_component_state(section5):
    """The tissue's Prony state rides RK4's stages: q and h converge at order 4 (a stage bug drops it to 1)."""
    jaw = Tissue(**JAW, alpha=0.5, relaxation=((0.4, 0.05),))
    runs = {dt: lapgrasp.simulate(section5, _integral(section5), Constant([0.2, 0.1]), duration=0.32, dt=dt,
                                  components=[jaw]) for dt in (0.004, 0.002, 0.00025)}
    fine = runs[0.00025]
    errors = [max(np.abs(runs[dt].q[-1] - fine.q[-1]).max(), abs(runs[dt].plant_state[-1, 0] - fine.plant_state[-1, 0])
                  / jaw.stiffness) for dt in (0.004, 0.002)]
    order = math.log2(errors[0] / errors[1])
    assert 3.6 < order < 4.4, (errors, order)


@pytest.mark.parametrize("integrator", ["rk4", "euler"])
def test_the_back_ends_agree_with_a_tissue(section5, integrator):
    """The reference back-end (Pinocchio, the component's Python) and the compiled one agree to 1e-12."""
    jaw = Tissue(**JAW, exponent=1.5, relaxation=((0.3, 0.05), (0.2, 0.3)))
    runs = [lapgrasp.simulate(section5, _integral(section5), Constant([0.2, 0.1]), duration=0.15, dt=1e-3,
                              integrator=integrator, components=[jaw], backend=backend)
            for backend in ("reference", "compiled")]
    assert runs[0].plant_state.shape == (151, 2)
    for name in ("q", "v", "tau", "plant_state"):
        np.testing.assert_allclose(getattr(runs[1], name), getattr(runs[0], name), rtol=0, atol=1e-12)
    assert np.abs(runs[0].plant_state).max() > 1.0  # the states moved: the comparison is not of zeros


def test_a_batch_varies_the_tissue_and_each_point_equals_its_own_run(section5):
    """``tissue.stiffness`` per point: each point's metrics equal its single run's, to 1e-12."""
    jaw = Tissue(**JAW)
    stiffness = np.array([250.0, 500.0, 2000.0])
    batch = simulate_batch(section5, _integral(section5), {"tissue.stiffness": stiffness},
                                    Constant([0.2, 0.1]), duration=0.5, dt=1e-3, components=[jaw], record=True)
    for j, k in enumerate(stiffness):
        single = lapgrasp.simulate(section5, _integral(section5), Constant([0.2, 0.1]), duration=0.5, dt=1e-3,
                                   components=[Tissue(**{**JAW, "stiffness": float(k)})])
        np.testing.assert_allclose(batch.q[:, :, j], single.q, rtol=0, atol=1e-12)
        assert batch.metrics["rms_error"][j] == pytest.approx(single.metrics()["rms_error"], rel=1e-12)
    assert len(set(np.round(batch.metrics["rms_error"], 12))) == 3  # the stiffness changed the runs
    with pytest.raises(SimulationError, match="stiffness must be a number > 0"):
        simulate_batch(section5, _integral(section5), {"tissue.stiffness": [500.0, -1.0]},
                                Constant([0.2, 0.1]), duration=0.01, dt=1e-3, components=[jaw])
    with pytest.raises(ControllerError, match="tissue.stiffness"):
        simulate_batch(section5, _integral(section5), {"tissue.nope": [1.0, 2.0]}, Constant([0.2, 0.1]),
                                duration=0.01, dt=1e-3, components=[jaw])


def test_the_rigid_body_carries_the_urdf_losses(wrist):
    """RigidBody.of(robot) is the URDF's damping and friction; its torque is Robot.passive_torque, exactly."""
    rigid = RigidBody.of(wrist).resolve(wrist.joint_names)
    assert np.any(rigid.damping)  # the wrist has losses: the check is not of zeros
    v = np.linspace(-0.3, 0.4, wrist.nv)
    tau = np.zeros(wrist.nv)
    COMPONENT_FILES["rigid"].force(np.zeros(wrist.nv), v, np.zeros(0), rigid.parameters(), np.zeros(wrist.nv), tau)
    np.testing.assert_allclose(tau, wrist.passive_torque(v), rtol=1e-15, atol=1e-18)


def test_bad_components_are_refused_before_any_work(section5):
    """A missing jaw joint, a tissue too thick for the jaws, a foreign object, three extra components."""
    with pytest.raises(SimulationError, match="joint 'jaw'.*joint1, joint2"):
        lapgrasp.simulate(section5, _integral(section5), Constant([0.0, 0.1]), duration=0.01, components=[Tissue()])
    with pytest.raises(SimulationError, match="thicker than the jaws open"):
        Tissue(lever=0.001, thickness=0.003)
    with pytest.raises(SimulationError, match="relaxation terms"):
        Tissue(relaxation=((0.7, 1.0), (0.4, 0.1)))
    with pytest.raises(SimulationError, match="plant components"):
        lapgrasp.simulate(section5, _integral(section5), Constant([0.0, 0.1]), duration=0.01,
                          components=["tissue"])  # type: ignore[list-item]
    with pytest.raises(LoopError, match="1 to 3 components"):
        lapgrasp.simulate(section5, _integral(section5), Constant([0.0, 0.1]), duration=0.01,
                          components=[Tissue(**JAW)] * 3)


def test_a_scenario_adds_a_tissue_from_its_table():
    """``[tissue]`` in a scenario is the component its keys describe; a wrong key or value is one line."""
    from lapgrasp.exceptions import ScenarioError
    from lapgrasp.scenarios import load_scenario

    base = load_scenario("paper-fig7").with_changes(top={"duration": 0.2})
    keys = {"joint": "joint2", "lever": 0.1, "thickness": 0.05, "stiffness": 800.0, "relaxation": [[0.3, 0.1]]}
    scenario = base.with_changes(tissue=keys)
    robot, controller, reference, disturbance, settings = scenario.build()
    assert settings["components"] == [Tissue(**{**keys, "relaxation": ((0.3, 0.1),)}).resolve(robot.joint_names)]
    result = scenario.run()
    direct = lapgrasp.simulate(robot, controller, reference, disturbance,
                               **{**settings, "components": [Tissue(**{**keys, "relaxation": ((0.3, 0.1),)})]})
    np.testing.assert_array_equal(result.plant_state, direct.plant_state)
    assert np.abs(result.plant_state).max() > 0  # the tissue was pressed
    assert base.with_changes(tissue={**keys, "relaxation": []}).build().settings["components"][0].relaxation == ()
    with pytest.raises(ScenarioError, match=r"unknown key 'stifness' in \[tissue\]; allowed: alpha, area"):
        base.with_changes(tissue={"joint": "joint2", "stifness": 1.0})
    with pytest.raises(ScenarioError, match=r"tissue.stiffness must be > 0"):
        base.with_changes(tissue={**keys, "stiffness": -1.0})
    with pytest.raises(ScenarioError, match="joint 'jaw'"):
        base.with_changes(tissue={})
    with pytest.raises(ScenarioError, match=r"^\[tissue\] must be a table, got int$"):
        base.with_changes(top={"tissue": 3})


def test_identification_refuses_a_run_whose_plant_had_a_tissue(section5):
    """Its record holds tau and d, not the tissue's torque: the regression would be wrong, so it is refused."""
    from lapgrasp.exceptions import IdentificationError
    from lapgrasp.identification import identify_result

    run = lapgrasp.simulate(section5, _integral(section5), Constant([0.2, 0.1]), duration=0.05,
                            components=[Tissue(**JAW)])
    with pytest.raises(IdentificationError, match="components beyond the rigid body"):
        identify_result(run)


def test_a_study_over_a_scenario_with_a_tissue_runs_the_tissue(tmp_path):
    """A study's base with ``[tissue]`` runs its points on that plant: each row equals the scenario's own run."""
    from lapgrasp.scenarios import SCENARIO_DIR, load_scenario
    from lapgrasp.studies import from_mapping, run_study

    base = tmp_path / "pressed.toml"
    text = (SCENARIO_DIR / "paper-fig7.toml").read_text().replace('name = "paper-fig7"', 'name = "pressed"')
    base.write_text(text.replace("duration = 30.0", "duration = 1.0")
                    + '\n[tissue]\njoint = "joint2"\nlever = 0.1\nthickness = 0.05\nstiffness = 800.0\n')
    study = from_mapping({"name": "pressed-study", "base": str(base), "method": "grid",
                          "parameters": {"kp": {"values": [2.4, 6.0]}}})
    table = run_study(study, tmp_path / "s.parquet", threads=1)
    assert set(table["status"]) == {"ok"}
    for row in table.to_dict("records"):
        kp = [row["kp_joint1"], row["kp_joint2"]]
        own = load_scenario(base).with_changes(controller={"kp": kp}).run()
        assert np.abs(own.plant_state).max() > 0  # the tissue was pressed in this run
        assert row["rms_error"] == pytest.approx(own.metrics(band=study.band)["rms_error"], rel=1e-12)
    rigid = load_scenario(SCENARIO_DIR / "paper-fig7.toml").with_changes(top={"duration": 1.0}).run()
    assert table["rms_error"].iloc[0] != pytest.approx(rigid.metrics(band=study.band)["rms_error"], rel=1e-6)
