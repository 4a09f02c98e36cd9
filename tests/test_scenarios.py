"""Scenario files: the shipped ones, the API, and rejection before running."""

from __future__ import annotations

import math

import numpy as np
import pytest

import lapgrasp
from lapgrasp.controllers import ComputedTorque, ComputedTorqueIntegral, ComputedTorqueTorqueIntegral
from lapgrasp.scenarios import ScenarioError, from_mapping, load_scenario, shipped_scenarios

BASE = {
    "duration": 1.0, "dt": 0.001,
    "robot": {"source": "section5_two_link"},
    "controller": {"type": "computed-torque-integral", "kp": 2.4, "kd": 4.2, "ki": 1.0},
    "reference": {"type": "sinusoid", "amplitude": 0.5, "omega": 1.0, "phase": [0.0, math.pi / 2]},
    "disturbance": {"type": "constant", "value": [1.0, 0.5]},
}


def _with(**changes):
    spec = {k: (dict(v) if isinstance(v, dict) else v) for k, v in BASE.items()}
    for key, value in changes.items():
        section, _, sub = key.partition("__")
        if sub:
            if value is None:
                spec[section].pop(sub)
            else:
                spec[section][sub] = value
        elif value is None:
            spec.pop(section)
        else:
            spec[section] = value
    return spec


def test_every_shipped_scenario_loads():
    names = set(shipped_scenarios())
    assert {"paper-fig6", "paper-fig7", "paper-fig8", "paper-pd-disturbed", "grasper-tremor", "ur5-tremor",
            "panda-tremor", "grasper-observer"} <= names
    for name in names:
        robot, controller, reference, disturbance, kwargs = load_scenario(name).build()
        assert controller.n == robot.nv == reference.n


@pytest.mark.parametrize("name, cls, kp, kd, ki, d", [
    ("paper-fig6", ComputedTorque, 4.2, 2.4, 0.0, None),
    ("paper-fig7", ComputedTorqueIntegral, 2.4, 4.2, 1.0, [1.0, 0.5]),  # K_p/K_d swapped as printed
    ("paper-fig8", ComputedTorqueIntegral, 12.0, 21.0, 5.0, [1.0, 0.5]),
    ("paper-pd-disturbed", ComputedTorque, 4.2, 2.4, 0.0, [1.0, 0.5]),
])
def test_paper_scenarios_use_the_printed_numbers(name, cls, kp, kd, ki, d):
    robot, controller, reference, disturbance, kwargs = load_scenario(name).build()
    assert type(controller) is cls
    np.testing.assert_array_equal(controller.gains.kp, [kp, kp])
    np.testing.assert_array_equal(controller.gains.kd, [kd, kd])
    np.testing.assert_array_equal(controller.gains.ki, [ki, ki])
    t = np.linspace(0, 5, 11)
    np.testing.assert_allclose(reference(t)[0], 0.5 * np.stack([np.sin(t), np.cos(t)], 1), atol=1e-15)
    expected = np.zeros(2) if d is None else np.array(d)
    np.testing.assert_array_equal(disturbance.torque(1.0, 2), expected)


def test_build_gives_a_named_setup_that_unpacks_as_before():
    setup = load_scenario("paper-fig8").build()
    assert isinstance(setup, lapgrasp.Setup)
    robot, controller, reference, disturbance, settings = setup
    assert (robot, controller, reference, disturbance, settings) == (setup.robot, setup.controller, setup.reference,
                                                                     setup.disturbance, setup.settings)
    assert isinstance(setup.controller, lapgrasp.ComputedTorqueIntegral) and setup.settings["start"] == "rest"
    assert isinstance(setup.robot, lapgrasp.Robot) and isinstance(setup.reference, lapgrasp.Sinusoid)
    assert isinstance(setup.disturbance, lapgrasp.ConstantDisturbance) and setup.settings["duration"] == 30.0


def test_load_and_simulate_through_the_public_api():
    scenario = lapgrasp.load_scenario("paper-fig8")
    short = scenario.with_changes(top={"duration": 2.0})
    result = short.run()
    assert result.t[-1] == pytest.approx(2.0)
    assert result.info["scenario"] == "paper-fig8"
    assert list(result.to_pandas().columns[:7]) == ["t", "q_joint1", "q_ref_joint1", "e_joint1", "v_joint1",
                                                    "a_joint1", "tau_joint1"]


def test_scenario_file_round_trip(tmp_path):
    path = tmp_path / "mine.toml"
    path.write_text('duration = 0.5\ndt = 0.001\nintegrator = "euler"\ncontrol_rate = 500.0\n'
                    '[robot]\nsource = "lapgrasp"\njoints = ["wrist_pitch", "wrist_yaw"]\n'
                    '[controller]\ntype = "computed-torque-torque-integral"\nkp = 3e4\nkd = 300\nki = 1e6\n'
                    'saturate = true\n'
                    '[reference]\ntype = "min-jerk"\nstart = [0.0, 0.0]\ngoal = [0.3, -0.2]\nduration = 0.4\n'
                    '[disturbance]\ntype = "step"\nvalue = 0.02\nt0 = 0.1\n')
    sc = load_scenario(path)
    assert sc.name == "mine"
    robot, controller, *_ , kwargs = sc.build()
    assert type(controller) is ComputedTorqueTorqueIntegral and controller.limit is not None
    assert kwargs["control_dt"] == pytest.approx(2e-3)
    result = sc.run()
    assert result.error_after(0.45) < 1e-3


@pytest.mark.parametrize("changes, needle", [
    ({"bogus": 1}, "unknown key 'bogus' in \\[top level\\]"),
    ({"robot__urdf": "x"}, "unknown key 'urdf' in \\[robot\\]"),
    ({"controller__kq": 1.0}, "unknown key 'kq' in \\[controller\\]"),
    ({"reference__omega2": 1.0}, "unknown key 'omega2' in \\[reference\\]"),
    ({"disturbance__t0": 1.0}, "unknown key 't0' in \\[disturbance\\]"),
    ({"dt": 0.0}, "dt must be > 0"),
    ({"dt": -0.001}, "dt must be > 0"),
    ({"duration": 0.0}, "duration must be > 0"),
    ({"duration": math.nan}, "duration must be a finite number"),
    ({"dt": math.inf}, "dt must be a finite number"),
    ({"duration": "long"}, "duration must be a finite number"),
    ({"controller__kp": [1.0, 2.0, 3.0]}, "controller.kp has 3 entries; the robot has 2"),
    ({"controller__kd": math.nan}, "controller.kd must be a finite number"),
    ({"disturbance__value": [1.0]}, "disturbance.value has 1 entries"),
    ({"disturbance__value": [1.0, math.inf]}, "disturbance.value\\[1\\] must be a finite number"),
    ({"reference__amplitude": 4.0}, "the reference leaves the limits \\[-3.14159, 3.14159\\] of joint 'joint1'"),
    ({"controller__type": "lqr"}, "controller type 'lqr' is unknown"),
    ({"controller__ki": 11.0}, "Routh-Hurwitz"),  # kd kp = 10.08
    ({"controller__ki": None}, "needs 'ki' \\(K_I per joint"),
    ({"controller__type": "computed-torque"}, "ki is given, but type 'computed-torque'"),
    ({"controller__feedforward": True}, "feedforward = true needs \\[disturbance\\] measurable = true"),
    ({"controller__saturate": "yes"}, "controller.saturate must be true or false"),
    ({"control_rate": 300.0}, "control_rate: control_dt"),
    ({"integrator": "verlet"}, "integrator 'verlet' is unknown"),
    ({"reference": {"type": "spline"}}, "reference type 'spline' is unknown"),
    ({"disturbance": {"type": "noise"}}, "disturbance type 'noise' is unknown"),
    ({"disturbance": {"type": "constant"}}, "type 'constant' needs 'value'"),
    ({"robot": {"source": "nope.urdf"}}, "no such file"),
    ({"robot": {"source": "section5_two_link", "joints": ["joint3"]}}, "unknown joint 'joint3'"),
    ({"robot": {"source": "section5_two_link", "tip_frame": "hand"}}, "unknown frame 'hand'"),
    ({"initial": {"q": [0.0]}}, "initial.q has 1 entries"),
    ({"initial": {"q": [9.0, 0.0]}}, "outside the joint limits"),
    ({"robot": None}, "needs 'robot'"),
    ({"controller__observer_gain": 5.0}, "\\[controller\\] observer_gain is given, but type 'computed-torque-integral' "
     "does not take it \\(computed-torque-observer do\\); drop observer_gain or change the type"),
    ({"controller": {"type": "computed-torque-observer", "kp": 1.0, "kd": 1.0}},
     "needs 'observer_gain' \\(K_O per joint"),
    ({"controller": {"type": "computed-torque-observer", "kp": 1.0, "kd": 1.0, "observer_gain": -1.0}},
     "observer_gain must be > 0"),
    ({"disturbance": {"type": "tremor"}}, "type 'tremor' needs 'amplitude'"),
    ({"disturbance": {"type": "tremor", "amplitude": 0.1, "band": [12.0, 8.0]}}, "band must be"),
    ({"disturbance": {"type": "tool-tremor", "amplitude": [1.0, 1.0]}}, "tool-tremor.*amplitude has 2 entries|"
     "amplitude has 2 entries; the robot has 3"),
    ({"disturbance": {"type": "tool-force", "value": [1.0, 0.0, 0.0], "frame": "hand"}}, "unknown frame 'hand'"),
    ({"disturbance": {"type": "tool-force"}}, "tool-force' needs 'value'"),
    ({"reference__tremor": {"seed": 1}}, "\\[reference.tremor\\] needs 'amplitude'"),
    ({"reference__tremor": {"amplitude": 0.01, "hz": 9}}, "unknown key 'hz' in \\[reference.tremor\\]"),
    ({"reference__tremor": {"amplitude": 0.01, "modulation": 2.0}}, "\\[reference.tremor\\] modulation must be"),
])
def test_bad_scenarios_are_rejected_with_one_line(changes, needle):
    with pytest.raises(ScenarioError, match=needle) as info:
        from_mapping(_with(**changes))
    assert "\n" not in str(info.value)


def test_unknown_scenario_and_bad_toml(tmp_path):
    with pytest.raises(ScenarioError, match=r"no such scenario file or shipped scenario \(did you mean "
                                            r"'paper-fig8', 'paper-fig7' or 'paper-fig6'\?\); shipped: .*paper-fig6"):
        load_scenario("paper-fig99")
    bad = tmp_path / "bad.toml"
    bad.write_text("duration = = 1")
    with pytest.raises(ScenarioError, match="not valid TOML"):
        load_scenario(bad)


def test_tremor_disturbances_and_a_teleoperated_reference_from_a_file():
    sc = load_scenario("grasper-observer")
    robot, controller, reference, disturbance, _ = sc.build()
    assert isinstance(controller, lapgrasp.ComputedTorqueObserver) and controller.ko.tolist() == [1000.0, 1000.0]
    assert isinstance(disturbance, lapgrasp.ToolForce) and disturbance.frame == "tip"
    spec = dict(sc.spec)
    spec["reference"] = {**spec["reference"], "tremor": {"amplitude": [0.005, 0.003], "seed": 3}}
    spec["disturbance"] = {"type": "tremor", "amplitude": [0.02, 0.01], "seed": 4}
    _, _, reference, disturbance, _ = from_mapping(spec).build()
    t = np.linspace(0.0, 1.0, 101)
    expected = lapgrasp.TremorReference(sc.build()[2], lapgrasp.TremorSignal(amplitude=[0.005, 0.003], seed=3))(t)
    for got, want in zip(reference(t), expected, strict=True):
        np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(disturbance.torques(t, 2),
                                  lapgrasp.TremorSignal(amplitude=[0.02, 0.01], seed=4)(t)[0])


def test_one_number_stands_for_x_y_and_z():
    """A point or a vector in x, y, z takes one number for all three, as the scenario reader always did."""
    spec = dict(load_scenario("section5-payload-adaptive").spec)
    spec["payload"] = {"mass": 0.5, "box": 0.02, "com": 0.01}
    payload = from_mapping(spec).build()[4]["payload"]
    assert payload.com == (0.01, 0.01, 0.01)
    assert payload == lapgrasp.Payload.box(0.5, [0.02, 0.02, 0.02], com=(0.01, 0.01, 0.01))
    spec = dict(load_scenario("grasper-tremor").spec)
    spec["disturbance"] = {"type": "tool-force", "value": 1.0}
    np.testing.assert_array_equal(from_mapping(spec).build()[3].force, [1.0, 1.0, 1.0])
    spec["disturbance"] = {"type": "tool-force", "value": [1.0, 2.0]}
    with pytest.raises(ScenarioError, match=r"disturbance.value must be 3 numbers \(x, y, z\), or one for all"):
        from_mapping(spec)


def test_controller_keys_read_as_they_did_before_they_moved_beside_their_classes():
    # allow_unstable = false says nothing, so every computed-torque law takes it; true needs an integral
    pd = load_scenario("paper-fig6").with_changes(controller={"allow_unstable": False}).build().controller
    assert not pd.integral
    with pytest.raises(ScenarioError, match=r"\[controller\] allow_unstable is given, but type 'computed-torque' does "
                                            r"not take it \(computed-torque-integral, .*\); drop allow_unstable"):
        load_scenario("paper-fig6").with_changes(controller={"allow_unstable": True})
    # the task law's triples take one number for kp, kd and ki; orientation names its one value
    short = {"duration": 0.05}
    controller = load_scenario("panda-trocar-suture").with_changes(
        top=short, controller={"rcm_gains": 400.0}).build().controller
    assert controller.rcm_gains.tolist() == [400.0] * 3
    with pytest.raises(ScenarioError, match=r'orientation must be "initial" \(hold the tip\'s initial orientation\), '
                                            r"got True"):
        load_scenario("panda-trocar-suture").with_changes(top=short, controller={"orientation": True})


def test_a_scenario_record_dt_is_checked_by_the_rule_a_save_applies():
    """``record_dt`` off the step, or leaving fewer than two rows, is refused at load in the save's words."""
    base = load_scenario("paper-fig7")
    assert base.with_changes(top={"record_dt": 0.01}).record_dt == 0.01
    with pytest.raises(ScenarioError, match=r"record_dt = 0.0015 s must be a whole multiple of the run's dt"):
        base.with_changes(top={"record_dt": 0.0015})
    with pytest.raises(ScenarioError, match=r"record_dt = 100.0 s leaves fewer than two rows of the run's 30 s"):
        base.with_changes(top={"record_dt": 100.0})
