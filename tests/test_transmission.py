"""The cable transmission (lapgrasp.plant.transmission): motors, coupling, elastic cables, capstan friction.

Checked against mathematics: the energy balance of the motors' work, the rigid plant it tends to as the cables
stiffen (the difference falls as 1/K), Kaneko's capstan ratio exp(-+ mu Theta) in quasi-static pulls, the
hysteresis loop it makes, the two back-ends against each other.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest
from scipy.integrate import simpson, solve_ivp

import lapgrasp
from lapgrasp.controllers import ComputedTorqueIntegral
from lapgrasp.controllers.base import Gains
from lapgrasp.exceptions import SimulationError
from lapgrasp.plant import transmission
from lapgrasp.plant.transmission import Transmission

JOINTS = ("joint1", "joint2")


def _law(robot):
    return ComputedTorqueIntegral(robot, Gains.of(2, 100.0, 20.0, 200.0))


def _energy(robot, q, v):
    """The rigid body's kinetic and potential energy along a run [J] (Pinocchio's own)."""
    model, data = robot.model, robot.model.createData()
    out = []
    for qk, vk in zip(q, v, strict=True):
        pin.computeAllTerms(model, data, qk, vk)
        out.append(pin.computeKineticEnergy(model, data, qk, vk) + pin.computePotentialEnergy(model, data, qk))
    return np.array(out)


def test_the_motors_work_is_the_kinetic_elastic_and_dissipated_energy(section5):
    """E(T) - E(0) = int (P_motors - P_damping - P_cables - P_sheaths) dt, to 1e-8 of the energy that flowed.

    RK4 at 25 us and Simpson's rule on the samples, both of order 4: the balance's error fell 16-fold from
    100 to 50 us (2e-7 to 1.2e-8 of the flow), so a term left out (a wrong sign, a missing C^T) shows at 1e-2.
    """
    cables = Transmission(joints=JOINTS, coupling=[[1.0, 0.0], [0.4, 0.8]], inertia=2e-3, motor_damping=0.05,
                          stiffness=1500.0, damping=2.0, friction=0.3, presliding=1e-2)
    run = lapgrasp.simulate(section5, _law(section5), lapgrasp.Sinusoid(0.4, omega=3.0), duration=0.6, dt=2.5e-5,
                            components=[cables], start="reference")
    x = run.plant_state
    p = cables.resolve(section5.joint_names).powers(run.q, run.v, x, run.tau)
    stored = _energy(section5, run.q, run.v) + p["motor_kinetic"] + p["elastic"]
    net = p["input"] - p["motor_damping"] - p["cable_damping"] - p["friction"]
    flowed = simpson(np.abs(p["input"]), x=run.t)
    assert flowed > 1.0 and simpson(p["friction"], x=run.t) > 1e-3 * flowed  # the sheaths did dissipate
    assert abs((stored[-1] - stored[0]) - simpson(net, x=run.t)) < 1e-8 * flowed


def _rigid_with_armature(robot, inertia):
    """The rigid plant the stiff transmission tends to: the motors' inertia as the joints' armature (C = I)."""
    model = robot.model.copy()
    model.armature = np.asarray(model.armature) + inertia
    return robot.with_model(model)


def test_stiffer_cables_tend_to_the_rigid_plant_as_one_over_k(section5):
    """With C = I and no friction, max |q - q_rigid| falls as 1/K: the slope of log error on log K is -1."""
    rigid_plant = _rigid_with_armature(section5, 2e-3)
    reference = lapgrasp.Sinusoid(0.4, omega=3.0)
    rigid = lapgrasp.simulate(rigid_plant, _law(section5), reference, duration=1.0, dt=1e-4)
    errors = []
    stiffness = np.array([4e3, 1.6e4, 6.4e4])
    for k in stiffness:
        cables = Transmission(joints=JOINTS, inertia=2e-3, motor_damping=0.0, stiffness=float(k), damping=1.0,
                              friction=0.0)
        run = lapgrasp.simulate(section5, _law(section5), reference, duration=1.0, dt=1e-4, components=[cables])
        errors.append(np.abs(run.q - rigid.q).max())
    slopes = np.diff(np.log(errors)) / np.diff(np.log(stiffness))
    assert np.all((-1.25 < slopes) & (slopes < -0.75)), (errors, slopes)


@pytest.mark.parametrize("direction", [1.0, -1.0])
def test_a_quasi_static_pull_transmits_the_capstan_ratio(direction):
    """Sliding one way the joint gets exp(-mu Theta) of the motor side's tension, the other way exp(+mu Theta):
    Kaneko's T_out / T_in, to 1e-6 once the cable has slid 20 pre-sliding travels."""
    cables = Transmission(joints=("j",), inertia=1.0, stiffness=100.0, damping=0.0, friction=0.4,
                          presliding=1e-3).resolve(["j"])
    pp = cables.parameters()
    stretch = 0.01  # [rad]: a motor-side tension of 1 N m, held while the joint slides at 1 rad/s
    speed = direction * 1.0

    def rhs(t, s):
        q, v = np.array([speed * t]), np.array([speed])
        x = np.array([q[0] + stretch, v[0], s[0]])
        out = np.zeros(3)
        transmission.rate(q, v, x, pp, np.zeros(1), out)
        return out[2:]

    slid = solve_ivp(rhs, (0.0, 20 * cables.presliding), [0.0], rtol=1e-12, atol=1e-14).y[0, -1]
    tau = np.zeros(1)
    t_end = 20 * cables.presliding
    transmission.force(np.array([speed * t_end]), np.array([speed]), np.array([speed * t_end + stretch, speed, slid]),
                       pp, np.zeros(1), tau)
    tension = 100.0 * stretch
    # the tension drives the joint forward (q' tau_e > 0): pulling; backward: the joint drives the cable
    assert tau[0] / tension == pytest.approx(math.exp(-0.4 * direction), rel=1e-6)


def test_the_hysteresis_loop_widens_with_mu_theta_as_the_capstan_predicts():
    """The joint swung back and forth against a held motor: at the same stretch, the torque the joint feels on
    its two strokes differs by tau_e (exp(mu Theta) - exp(-mu Theta)), the loop's width, for each mu Theta."""
    for mu_theta in (0.1, 0.3, 0.6):
        cables = Transmission(joints=("j",), inertia=1.0, stiffness=100.0, damping=0.0, friction=mu_theta,
                              presliding=1e-3).resolve(["j"])
        pp = cables.parameters()

        def state(tk):  # the motor at 0.05 rad; the joint at -0.02 sin t: a stretch of 0.05 + 0.02 sin t
            return np.array([-0.02 * math.sin(tk)]), np.array([-0.02 * math.cos(tk)])

        def rhs(tk, s, pp=pp):
            q, v = state(tk)
            out = np.zeros(3)
            transmission.rate(q, v, np.array([0.05, 0.0, s[0]]), pp, np.zeros(1), out)
            return out[2:]

        mids = [2 * math.pi, 3 * math.pi]  # the stretch at 0.05 rad, on the stroke that closes and the one that opens
        s = solve_ivp(rhs, (0.0, mids[-1]), [0.0], t_eval=mids, rtol=1e-11, atol=1e-13, max_step=0.01).y[0]
        torques = []
        for tk, sk in zip(mids, s, strict=True):
            q, v = state(tk)
            tau = np.zeros(1)
            transmission.force(q, v, np.array([0.05, 0.0, sk]), pp, np.zeros(1), tau)
            torques.append(tau[0])
        assert torques[0] - torques[1] == pytest.approx(5.0 * 2 * math.sinh(mu_theta), rel=1e-6), mu_theta


def test_on_motor_encoders_the_integral_law_zeroes_the_motor_side_and_the_joint_sags_by_the_stretch(section5):
    """Sensing the motors, the integral law drives C theta to q_d; the joint then holds gravity through the cables,
    so it rests where K (q_d - q) = g(q). Sensing the joints, it rests at q_d itself."""
    q_d = np.array([0.3, -0.4])
    K = np.array([2e4, 1.2e4])
    runs = {}
    for sensing in ("motors", "joints"):
        # motors of the arm's size: on its encoders the law's damping acts on the rotors, k_d M(q) / B 1/s
        cables = Transmission(joints=JOINTS, coupling=[[1.0, 0.0], [0.3, 0.9]], inertia=0.05, stiffness=K,
                              damping=5.0, friction=0.0, sensing=sensing)
        runs[sensing] = lapgrasp.simulate(section5, _law(section5), lapgrasp.references.Constant(q_d), duration=20.0,
                                          dt=1e-4, components=[cables], start="reference")
    motors = runs["motors"]
    theta = motors.plant_state[-1, :2]
    np.testing.assert_allclose(np.array([[1.0, 0.0], [0.3, 0.9]]) @ theta, q_d, atol=1e-10)  # what it measured
    q = q_d.copy()
    for _ in range(50):  # the statics K (q_d - q) = g(q), by fixed point (g/K is small: it contracts)
        q = q_d - section5.rnea(q, np.zeros(2), np.zeros(2)) / K
    assert np.abs(q - q_d).max() > 1e-4  # the sag is there to see
    np.testing.assert_allclose(motors.q[-1], q, atol=1e-10)
    np.testing.assert_allclose(runs["joints"].q[-1], q_d, atol=1e-10)


@pytest.mark.parametrize("integrator", ["rk4", "euler"])
def test_the_back_ends_agree_with_cables(section5, integrator):
    """Pinocchio with the component's Python against the compiled loop, to 1e-12, ProGrasp-like coupling."""
    cables = Transmission(joints=JOINTS, coupling=[[-1.5631, 0.0], [-0.5068, -0.5135]], inertia=0.05,
                          stiffness=1500.0, damping=2.0, friction=0.3, sensing="motors")
    runs = [lapgrasp.simulate(section5, _law(section5), lapgrasp.Sinusoid(0.4, omega=3.0), duration=0.05, dt=1e-4,
                              integrator=integrator, components=[cables], backend=backend)
            for backend in ("reference", "compiled")]
    assert np.abs(runs[0].plant_state[:, 4:]).max() > 0.5  # the friction states moved
    for name in ("q", "v", "tau", "plant_state"):
        np.testing.assert_allclose(getattr(runs[1], name), getattr(runs[0], name), rtol=0, atol=1e-12)


def test_the_covered_joints_armature_comes_off_the_plant(wrist):
    """The URDF's armature is a rotor through a rigid gear; with cables, the rotor is the motor's inertia."""
    from lapgrasp.codegen import inertial_parameters

    theta = inertial_parameters(wrist.model)
    armature = theta[-wrist.nv:]
    assert np.all(armature > 0)  # the wrist's URDF has rotors: the check is not of zeros
    cables = Transmission(joints=(wrist.joint_names[1],)).resolve(wrist.joint_names)
    out = cables.plant_theta(theta, wrist.nv)
    assert out[-wrist.nv] == armature[0] and out[-1] == 0.0
    np.testing.assert_array_equal(out[:-wrist.nv], theta[:-wrist.nv])


def test_a_scenario_adds_cables_and_bad_ones_are_refused(section5):
    """``[transmission]`` is read by its declared keys; a wrong joint, coupling or value is one line."""
    from lapgrasp.exceptions import ScenarioError
    from lapgrasp.scenarios import load_scenario

    base = load_scenario("paper-fig7").with_changes(top={"duration": 0.05, "dt": 1e-4})
    scenario = base.with_changes(transmission={"joints": list(JOINTS), "stiffness": [1500.0, 900.0],
                                               "coupling": [[1.0, 0.0], [0.5, 1.0]]})
    (cables,) = scenario.build().settings["components"]
    assert cables.stiffness == (1500.0, 900.0) and cables.coupling == ((1.0, 0.0), (0.5, 1.0))
    assert scenario.run().plant_state_names[:2] == ("transmission.theta_joint1", "transmission.theta_joint2")
    assert Transmission(joints=("roll", "wrist_pitch", "wrist_yaw", "jaw"), instrument="prograsp").C[2, 3] == -0.5135
    with pytest.raises(ScenarioError, match="needs 'joints'"):
        base.with_changes(transmission={"stiffness": 10.0})
    with pytest.raises(ScenarioError, match="drives joints nope, which the plant does not have"):
        base.with_changes(transmission={"joints": ["nope"]})
    with pytest.raises(ScenarioError, match="invertible 2 x 2"):
        base.with_changes(transmission={"joints": list(JOINTS), "coupling": [[1.0, 2.0], [0.5, 1.0]]})
    with pytest.raises(SimulationError, match="instrument 'raven' is unknown; choose one of prograsp"):
        Transmission(joints=JOINTS, instrument="raven")
    with pytest.raises(SimulationError, match="stiffness must be > 0"):
        Transmission(joints=JOINTS, stiffness=[10.0, -1.0])
    with pytest.raises(SimulationError, match="sensing 'eyes' is unknown; choose one of joints, motors"):
        Transmission(joints=JOINTS, sensing="eyes")
    with pytest.raises(lapgrasp.exceptions.LoopError, match="one component of each file; transmission is given twice"):
        lapgrasp.simulate(section5, _law(section5), lapgrasp.Sinusoid(0.1), duration=0.01,
                          components=[Transmission(joints=("joint1",)), Transmission(joints=("joint2",))])
