"""Every law the registry finds, with no list kept here: a law is one file, and this test covers it.

For each law (``lapgrasp.controllers.registry.CONTROLLERS``, built from the law files) on the scenario
its file declares (``EXAMPLE``): the two back-ends agree; a 3-point batch equals each point's own
``simulate()``; a 2-point study runs; its scenario survives a round trip through a file; the tuner
drives it or says in one line why not; and a run that cannot go on raises ``SimulationDiverged`` instead
of returning a NaN.
"""

from __future__ import annotations

import numpy as np
import pytest
import tomli_w

import lapgrasp
from lapgrasp.batch import simulate_batch
from lapgrasp.controllers.registry import CONTROLLERS, LAW_FILES
from lapgrasp.exceptions import SimulationDiverged, TuneError
from lapgrasp.scenarios import load_scenario
from lapgrasp.studies import from_mapping, law_columns, run_study
from lapgrasp.tuning import TuneSession

LAWS = sorted(CONTROLLERS)


def _example(law: str):
    cls = CONTROLLERS[law]
    assert cls.EXAMPLE is not None, f"{cls.__name__} declares no EXAMPLE: the scenario the meta-test runs it on"
    name, changes, duration = cls.EXAMPLE
    scenario = load_scenario(name).with_changes(controller=changes, top={"duration": duration})
    assert type(scenario.build().controller) is cls
    return scenario


def _varied_key(controller):
    """The key a test varies per point: the law's ``kp`` where it has one, else its first point key."""
    base = controller.point_values()
    return ("kp" if "kp" in base else next(iter(base))), base


def test_every_law_file_is_a_law_with_its_class_and_its_arithmetic():
    files = {cls.law_file for cls in CONTROLLERS.values()}
    assert files == set(LAW_FILES)  # a file per law, a law per file
    for cls in CONTROLLERS.values():
        module = LAW_FILES[cls.law_file]
        assert all(callable(getattr(module, f)) for f in ("acceleration", "command", "rate"))
        assert cls.__module__ == module.__name__


@pytest.mark.parametrize("law", LAWS)
def test_the_reference_and_compiled_back_ends_agree(law):
    scenario = _example(law)
    setup = scenario.build()
    runs = [lapgrasp.simulate(setup.robot, setup.controller, setup.reference, setup.disturbance,
                              **{**setup.settings, "backend": backend}) for backend in ("reference", "compiled")]
    assert runs[0].completed and runs[1].completed
    a, b = runs
    for x, y in ((a.q, b.q), (a.v, b.v), (a.z, b.z)):  # the states: rounding, not a law
        assert x.shape == y.shape
        if x.size:  # PD has no state z
            assert np.abs(x - y).max() <= 1e-12 * max(1.0, float(np.abs(x).max()))
    # the torque: to 1e-12 of its size, but a task-space law's RCM gain (6.75e4 1/s^2) turns a 1e-15 m difference
    # into 1e-11 of the arm's torque, held to 1e-10 as tests/test_loop.py holds it
    tol = 1e-10 if setup.controller.task_frames else 1e-12
    assert np.abs(a.tau - b.tau).max() <= tol * max(1.0, float(np.abs(a.tau).max()))


@pytest.mark.parametrize("law", LAWS)
def test_a_three_point_batch_equals_each_points_own_simulation(law):
    setup = _example(law).build()
    controller = setup.controller
    key, base = _varied_key(controller)
    values = np.outer(base[key], [0.8, 1.0, 1.25])
    settings = {k: v for k, v in setup.settings.items() if k in ("duration", "dt", "integrator", "control_dt",
                                                                  "q0", "v0", "start", "payload")}
    batch = simulate_batch(setup.robot, controller, {key: values, "model_scale": np.array([1.0, 1.1, 0.9])},
                           setup.reference, setup.disturbance, record=True, **settings)
    for j, s in enumerate((1.0, 1.1, 0.9)):
        point = controller.at_point(setup.robot.scaled(s) if s != 1.0 else setup.robot, {key: values[:, j]})
        single = lapgrasp.simulate(setup.robot, point, setup.reference, setup.disturbance, **setup.settings)
        assert batch.q is not None
        assert np.abs(batch.q[:, :, j] - single.q).max() <= 1e-12 * max(1.0, float(np.abs(single.q).max()))
        assert batch.metrics["rms_error"][j] == pytest.approx(single.metrics()["rms_error"], rel=1e-12, abs=1e-15)
        assert bool(batch.stable[j]) == point.stable()


@pytest.mark.parametrize("law", LAWS)
def test_a_two_point_study_runs_every_point(law, tmp_path):
    scenario = _example(law)
    base = tmp_path / "base.toml"
    base.write_text(tomli_w.dumps(scenario.spec))
    controller = scenario.build().controller
    key, values = _varied_key(controller)
    column = law_columns(controller)[key][0]
    value = float(values[key][0])
    study = from_mapping({"base": str(base), "parameters": {column: {"values": [value, 1.2 * value]}}}, "meta")
    table = run_study(study, tmp_path / "meta.parquet", threads=1)
    assert list(table["status"]) == ["ok", "ok"]
    assert list(table[column]) == [value, 1.2 * value]
    assert np.all(np.isfinite(table["rms_error"]))


@pytest.mark.parametrize("law", LAWS)
def test_its_scenario_survives_a_round_trip_through_a_file(law, tmp_path):
    scenario = _example(law)
    path = tmp_path / "again.toml"
    path.write_text(tomli_w.dumps(scenario.spec))
    again = load_scenario(path)
    assert again.spec == scenario.spec
    first, second = scenario.run(), again.run()
    assert np.array_equal(first.q, second.q) and np.array_equal(first.tau, second.tau)


@pytest.mark.parametrize("law", LAWS)
def test_the_tuner_drives_it_or_says_why_not_in_one_line(law):
    scenario = _example(law)
    try:
        session = TuneSession(scenario)
    except TuneError as e:  # the sliders are per-joint kp, kd (ki, K_O): the law's keys are others
        cls = CONTROLLERS[law]
        assert not all(cls.KEYS.get(k) is not None and cls.KEYS[k].kind == "joints" for k in ("kp", "kd")) \
            or cls.__name__ == "ComputedTorqueObserver" and scenario.build().robot.has_mimic_joints
        assert "\n" not in str(e) and law in str(e)
        return
    outcome = session.run()
    assert outcome.result is not None and outcome.message == ""
    assert outcome.stable and len(outcome.poles) == session.n


@pytest.mark.parametrize("law", LAWS)
def test_no_nan_leaves_a_run_without_simulation_diverged(law):
    """Gains 10^4 too high at a coarse step: the run blows up, and says so instead of returning NaN."""
    setup = _example(law).build()
    controller = setup.controller
    key, base = _varied_key(controller)
    wild = controller.at_point(controller.robot, {key: 1e4 * base[key]})
    settings = {**setup.settings, "dt": 0.05, "integrator": "euler", "control_dt": None}
    settings["duration"] = 20 * settings["dt"]
    try:
        result = lapgrasp.simulate(setup.robot, wild, setup.reference, setup.disturbance, **settings)
    except SimulationDiverged as e:
        assert np.all(np.isfinite(e.result.q)) and np.all(np.isfinite(e.result.tau))
        return
    except lapgrasp.SimulationError as e:  # refused before any step: the step is too coarse for the gains
        assert "too coarse" in str(e)
        return
    assert np.all(np.isfinite(result.q)) and np.all(np.isfinite(result.tau))  # stable after all: finite


def test_a_point_takes_one_number_for_every_joint_and_its_model_scale(section5):
    import pickle

    template = lapgrasp.ComputedTorqueIntegral(section5, lapgrasp.Gains.triple_pole(2, 5.0))
    point = template.at_point(section5, {"kp": 80.0, "model_scale": 1.2})
    assert np.array_equal(point.gains.kp, [80.0, 80.0])  # one number for every joint, as a scenario reads it
    assert np.allclose(lapgrasp.codegen.inertial_parameters(point.model),
                       1.2 * lapgrasp.codegen.inertial_parameters(section5.model), rtol=1e-15, atol=0)
    template.evaluate(np.zeros(2), np.zeros(2), np.zeros(2), np.zeros(2), np.zeros(2), np.zeros(2), None)
    again = pickle.loads(pickle.dumps(template))  # a study's worker gets it whole, after it has been evaluated
    assert np.array_equal(again.evaluate(np.zeros(2), np.zeros(2), np.zeros(2), np.full(2, 0.1), np.zeros(2),
                                         np.zeros(2), None)[0],
                          template.evaluate(np.zeros(2), np.zeros(2), np.zeros(2), np.full(2, 0.1), np.zeros(2),
                                            np.zeros(2), None)[0])
