"""Identification from a run: least squares on the base regressor, exciting trajectories, identified models."""

from __future__ import annotations

import json

import numpy as np
import pytest

import lapgrasp
from lapgrasp.cli import main
from lapgrasp.exceptions import IdentificationError
from lapgrasp.identification import Identification, exciting_trajectory, identified_model, identify_result, noise_curve
from lapgrasp.parameters import BaseParameters, stacked_regressor
from lapgrasp.references import Fourier
from lapgrasp.results import SimulationResult
from lapgrasp.scenarios import load_scenario


@pytest.fixture(scope="module")
def excite_csv(tmp_path_factory):
    """The shipped exciting run of the Section 5 plant, written and read back as a user would."""
    out = tmp_path_factory.mktemp("excite")
    assert main(["simulate", "section5-excite", "--out", str(out)]) == 0
    return out / "section5-excite.csv"


def test_fourier_reference_is_analytic():
    ref = Fourier([[0.3, -0.2], [0.1, 0.4]], [[0.05, 0.1], [-0.2, 0.0]], period=4.0, offset=[0.1, -0.1])
    t = np.linspace(0.0, 8.0, 4001)
    q, v, a = ref(t)
    h = t[1] - t[0]
    np.testing.assert_allclose(np.gradient(q, h, axis=0)[1:-1], v[1:-1], rtol=0, atol=1e-5)  # [rad/s], O(h^2)
    np.testing.assert_allclose(np.gradient(v, h, axis=0)[1:-1], a[1:-1], rtol=0, atol=1e-5)
    np.testing.assert_allclose(q[0], q[2000], rtol=0, atol=1e-14)  # periodic
    np.testing.assert_allclose(q.mean(axis=0), [0.1, -0.1], atol=2e-4)  # the offset is the mean


def test_noise_free_identification_recovers_the_base_parameters(excite_csv, tmp_path):
    """The issue's 1e-6: from the CSV's q, v, a and torque, every base parameter within 1e-6 of the URDF's."""
    run = SimulationResult.from_csv(excite_csv)
    ident = identify_result(run)
    assert ident.condition < 30  # the designed trajectory: 18.3
    assert ident.error_norm < 1e-10
    assert np.max(ident.relative_error) < 1e-6
    every = round(run.dt / run.info["simulation_dt"])  # the file's rows are at its record rate
    assert every > 1 and ident.samples == run.t.size == -(-20001 // every)
    # the written files say the same, as strict JSON
    out = tmp_path / "id"
    assert main(["identify", str(excite_csv), "--out", str(out)]) == 0
    doc = json.loads((out / "identified.json").read_text(), parse_constant=lambda c: pytest.fail(c))
    np.testing.assert_allclose(doc["estimate"], ident.estimate, rtol=1e-15)
    assert "condition number 18.3" in (out / "identified.md").read_text()


def test_identification_degrades_gracefully_with_noise(excite_csv):
    run = SimulationResult.from_csv(excite_csv)
    levels, errors = noise_curve(run, np.array([0.0, 1e-5, 1e-4, 1e-3, 1e-2]))
    assert errors[0] < 1e-10
    assert np.all(np.diff(errors) > 0), errors  # more noise, more error
    assert np.all(errors[1:] < 10 * levels[1:]), errors  # and not out of proportion: under 10x the noise level


def test_the_grasper_wrist_identifies_its_damping_too(tmp_path):
    """The wrist's URDF damping is a base parameter: identified with the rest, to 1e-6."""
    result = load_scenario("grasper-excite").with_changes(top={"duration": 10.0}).run()
    ident = identify_result(result)
    damping = [i for i, name in enumerate(ident.names) if name.endswith(".damping")]
    assert len(damping) == 2
    np.testing.assert_allclose(ident.estimate[damping], result.robot.model.damping, rtol=1e-6)
    assert np.max(ident.relative_error) < 1e-6


def test_a_payload_is_identified_at_its_frame(tmp_path):
    scenario = load_scenario("section5-payload-adaptive").with_changes(top={"duration": 20.0})
    result = scenario.run()
    ident = identify_result(result, frame="tip")  # from the grasp on
    assert ident.start == pytest.approx(5.0)
    assert ident.names[0] == "tip.m"
    assert ident.estimate[0] == pytest.approx(0.5, rel=1e-9)  # [kg]
    np.testing.assert_allclose(ident.estimate[1:], 0.0, atol=1e-9)  # a point mass at the frame's origin
    with pytest.raises(IdentificationError, match="spans the payload's grasp at t0 = 5"):
        identify_result(result, start=0.0, stop=20.0)
    before = identify_result(result, stop=5.0)
    assert np.max(before.relative_error) < 1e-6  # the robot alone, before the grasp


def test_a_run_that_does_not_excite_is_refused_with_its_condition_number(section5):
    c = lapgrasp.ComputedTorque(section5, lapgrasp.Gains.of(2, kp=25.0, kd=10.0))
    still = lapgrasp.simulate(section5, c, lapgrasp.Constant([0.3, -0.2]), duration=2.0, dt=1e-3)
    with pytest.raises(IdentificationError, match=r"condition number is (inf|\d\.\d+e\+\d\d)"):
        identify_result(still)


def test_the_exciting_trajectory_lowers_the_condition_number(section5):
    base = BaseParameters.of(section5.model)
    ref, cond = exciting_trajectory(section5, harmonics=3, period=8.0, iterations=150, seed=3, max_velocity=1.5)
    t = np.linspace(0, 8.0, 200, endpoint=False)
    q, v, a = ref(t)
    assert np.linalg.cond(stacked_regressor(section5.model, q, v, a, base.index)) == pytest.approx(cond, rel=1e-9)
    assert cond < 100
    assert np.all(q <= section5.upper) and np.all(q >= section5.lower)
    paper = lapgrasp.paper_reference()  # a single sinusoid per joint excites far less
    assert np.linalg.cond(stacked_regressor(section5.model, *paper(t), base.index)) > 5 * cond


def test_an_identified_model_runs_as_the_controllers_model(excite_csv, tmp_path):
    out = tmp_path / "id"
    assert main(["identify", str(excite_csv), "--out", str(out)]) == 0
    robot = lapgrasp.load_robot("section5_two_link")
    model = identified_model(robot, out / "identified.json")
    q, v, a = np.array([0.2, -0.4]), np.array([0.3, 0.1]), np.array([-0.5, 1.0])
    np.testing.assert_allclose(model.rnea(q, v, a), robot.rnea(q, v, a), rtol=1e-12, atol=1e-12)
    spec = load_scenario("paper-fig7").spec
    scenario = lapgrasp.scenarios.from_mapping(
        spec | {"controller": spec["controller"] | {"model": f"identified:{out / 'identified.json'}"}})
    nominal = load_scenario("paper-fig7").run()
    np.testing.assert_allclose(scenario.run().q, nominal.q, rtol=0, atol=1e-10)  # [rad]
    with pytest.raises(lapgrasp.scenarios.ScenarioError, match="identified:FILE"):
        lapgrasp.scenarios.from_mapping(spec | {"controller": spec["controller"] | {"model": "urdf"}})


def test_bad_identify_calls_write_nothing(tmp_path, capsys):
    still = tmp_path / "still"
    assert main(["simulate", "paper-fig6", "--out", str(still)]) == 0
    # paper-fig6 with the reference held still: not exciting
    out = tmp_path / "never"
    result = lapgrasp.simulate(lapgrasp.load_robot("section5_two_link"),
                               lapgrasp.ComputedTorque(lapgrasp.load_robot("section5_two_link"),
                                                       lapgrasp.Gains.of(2, 4.2, 2.4)),
                               lapgrasp.Constant([0.1, 0.1]), duration=1.0, dt=1e-3)
    result.save(tmp_path / "flat", "flat")
    for argv, message in [([str(tmp_path / "flat" / "flat.csv")], "does not excite"),
                          ([str(still / "paper-fig6.csv"), "--frame", "nowhere"], "nowhere"),
                          ([str(tmp_path / "missing.csv")], "no such file"),
                          ([str(still / "paper-fig6.csv"), "--start", "5", "--stop", "1"], "is empty")]:
        assert main(["identify", *argv, "--out", str(out)]) == 2
        err = capsys.readouterr().err
        assert message in err and err.count("\n") == 1, err
        assert not out.exists() or not any(out.iterdir())


def test_identification_reads_its_file_back_as_data(tmp_path, excite_csv):
    out = tmp_path / "id"
    assert main(["identify", str(excite_csv), "--out", str(out)]) == 0
    back = Identification.load(out / "identified.json")
    assert back.names[0] == "joint1.mcx +1 joint2.m"
    doc = json.loads((out / "identified.json").read_text())
    doc["estimate"] = "__import__('os')"
    (out / "edited.json").write_text(json.dumps(doc))
    with pytest.raises(IdentificationError, match="estimate must be numbers"):
        Identification.load(out / "edited.json")


def test_an_identified_payload_plant_becomes_an_exact_controller_model(tmp_path):
    """Identify the plant after the grasp; PD on that model tracks the payload plant as on an exact model,
    where PD on the URDF's model does not: the identified parameters are the ones the controller uses."""
    run = load_scenario("section5-payload-adaptive").with_changes(top={"duration": 15.0}).run()
    ident = identify_result(run)  # by default from the grasp on
    assert ident.start == pytest.approx(5.0) and ident.error_norm < 1e-10
    ident.save(tmp_path)
    spec = load_scenario("section5-excite").spec
    base = spec | {"duration": 5.0, "payload": {"mass": 0.5, "t0": 0.0}}
    urdf = lapgrasp.scenarios.from_mapping(base).run()
    exact = lapgrasp.scenarios.from_mapping(
        base | {"controller": spec["controller"] | {"model": f"identified:{tmp_path / 'identified.json'}"}}).run()
    assert np.abs(urdf.error).max() > 1e-2  # [rad]
    assert np.abs(exact.error).max() < 1e-9


def test_a_window_outside_the_run_and_malformed_files_are_refused(excite_csv, tmp_path):
    run = SimulationResult.from_csv(excite_csv)
    with pytest.raises(IdentificationError, match="holds no sample"):
        identify_result(run, start=50.0, stop=60.0)
    good = identify_result(run)
    good.save(tmp_path)
    doc = json.loads((tmp_path / "identified.json").read_text())
    for key, value, message in [("beta", [["x"]], "beta|malformed"), ("index", [-1] + doc["index"][1:], "index"),
                                ("index", [0.5] + doc["index"][1:], "index"), ("condition", "big", "numbers"),
                                ("std", [1.0], "one row"), ("frame", 3, "frame")]:
        (tmp_path / "bad.json").write_text(json.dumps(doc | {key: value}))
        with pytest.raises(IdentificationError, match=message):
            Identification.load(tmp_path / "bad.json")
    (tmp_path / "other.json").write_text(json.dumps(doc | {"robot": doc["robot"] | {"joints": ["a", "b"]}}))
    with pytest.raises(IdentificationError, match="identifies joints"):
        identified_model(lapgrasp.load_robot("section5_two_link"), tmp_path / "other.json")
