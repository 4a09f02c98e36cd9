"""Types declared beside their classes: the registry, a reference added as one class, the generated doc."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import lapgrasp
from lapgrasp.references import Chirp, references
from lapgrasp.scenarios import from_mapping, load_scenario
from lapgrasp.schema_docs import reference_document

DOC = Path(__file__).resolve().parents[1] / "docs" / "schema.md"


def test_the_generated_schema_reference_is_current():
    assert DOC.read_text(encoding="utf-8") == reference_document(), "run `make schema` and commit docs/schema.md"


def test_the_json_schema_is_current_and_every_shipped_scenario_passes_it():
    """docs/scenario.schema.json, for editors: generated from the classes, a valid JSON Schema, passed by every
    shipped scenario, and failed by a misspelt key, a wrong type name and a value of the wrong kind."""
    import json

    import jsonschema
    import tomllib

    from lapgrasp.scenarios import json_schema, shipped_scenarios

    schema = json_schema()
    path = DOC.with_name("scenario.schema.json")
    assert path.read_text(encoding="utf-8") == json.dumps(schema, indent=1) + "\n", "run `make schema`"
    jsonschema.Draft202012Validator.check_schema(schema)
    validator = jsonschema.Draft202012Validator(schema)
    for name, scenario in shipped_scenarios().items():
        assert not list(validator.iter_errors(tomllib.loads(scenario.read_text()))), name
    payload = tomllib.loads(shipped_scenarios()["section5-payload-adaptive"].read_text())
    for inertia in ([1e-4, 0.0, 1e-4, 0.0, 0.0, 1e-4], [[1e-4, 0.0, 0.0], [0.0, 1e-4, 0.0], [0.0, 0.0, 1e-4]]):
        payload["payload"] = {"mass": 0.5, "inertia": inertia}  # both forms the reader takes pass the schema
        assert not list(validator.iter_errors(payload)), inertia
        from_mapping(payload)
    base = tomllib.loads(shipped_scenarios()["paper-fig7"].read_text())
    for section, key, value in (("disturbance", "valu", 1.0), ("disturbance", "type", "constnat"),
                                ("disturbance", "measurable", "yes"), ("robot", "sourse", "x"), ("top", "dtt", 1.0)):
        bad = json.loads(json.dumps(base))
        (bad if section == "top" else bad[section])[key] = value
        assert list(validator.iter_errors(bad)), (section, key)


def test_the_study_json_schema_is_current_and_every_shipped_study_passes_it():
    import json

    import jsonschema
    import tomllib

    from lapgrasp.studies.spec import _TOP, json_schema, shipped_studies

    schema = json_schema()
    assert DOC.with_name("study.schema.json").read_text(encoding="utf-8") == json.dumps(schema, indent=1) + "\n"
    assert set(schema["properties"]) == _TOP  # every key the study reader takes, and no other
    jsonschema.Draft202012Validator.check_schema(schema)
    validator = jsonschema.Draft202012Validator(schema)
    for name, study in shipped_studies().items():
        assert not list(validator.iter_errors(tomllib.loads(study.read_text()))), name
    for bad in ({"base": "paper-fig7", "parameters": {"kpp": {"values": [1.0]}}},
                {"base": "paper-fig7", "parameters": {"kp_joint1": {"min": 1.0}}},
                {"base": "paper-fig7", "parameters": {"ki": {"values": [1.0], "step": 2}}},
                {"parameters": {"kp": {"values": [1.0]}}}):
        assert list(validator.iter_errors(bad)), bad


def test_every_reference_type_is_found_by_its_class():
    assert set(references()) == {"chirp", "constant", "fourier", "min-jerk", "sinusoid", "via-points"}
    assert references()["chirp"] is Chirp


def test_chirp_derivatives_are_analytic_and_its_frequency_sweeps_linearly():
    ref = Chirp(amplitude=[0.2, 0.1], f0=0.5, f1=4.0, duration=3.0, offset=[0.0, 0.3], t0=0.5)
    t = np.linspace(0.0, 4.5, 4501)
    q, v, a = ref(t)
    h = 1e-6
    qp, vp, _ = ref(t + h)
    qm, vm, _ = ref(t - h)
    away = np.all(np.abs(t[:, None] - np.array([0.5, 3.5])) > 2 * h, axis=1)  # not across the sweep's ends
    # central differences: O(h^2) truncation, ~1e-10 rounding of the 0.2 rad amplitude
    np.testing.assert_allclose(((qp - qm) / (2 * h))[away], v[away], rtol=0, atol=1e-7)  # [rad/s]
    np.testing.assert_allclose(((vp - vm) / (2 * h))[away], a[away], rtol=0, atol=1e-5)  # [rad/s^2]
    # the instantaneous frequency: 0.5 Hz at t0, rising linearly to 4 Hz at t0 + duration, then held
    for tk in (0.51, 2.0, 3.4, 4.2):
        # q - offset = A sin(phi), v = A cos(phi) phi': |phi'| = |v| / sqrt(A^2 - x^2), read where |cos phi| is not
        # small (a step of 1 ms at a time)
        while abs(ref(np.array([tk]))[0][0, 0]) > 0.9 * 0.2:
            tk += 1e-3
        qk, vk, _ = ref(np.array([tk]))
        omega = abs(vk[0, 0]) / np.sqrt(0.2**2 - qk[0, 0] ** 2)
        expected = 0.5 + (4.0 - 0.5) * min(tk - 0.5, 3.0) / 3.0  # [Hz]: linear over the sweep, then held
        assert abs(omega / (2 * np.pi) - expected) < 1e-9, (tk, omega / (2 * np.pi), expected)  # [Hz]
    np.testing.assert_allclose(q[t < 0.5], np.tile([0.0, 0.3], (int(np.sum(t < 0.5)), 1)), rtol=0, atol=0)


def test_a_scenario_runs_a_chirp_with_no_edit_to_the_scenario_reader():
    spec = dict(load_scenario("paper-fig7").spec)
    spec["reference"] = {"type": "chirp", "amplitude": 0.3, "f0": 0.1, "f1": 2.0, "duration": 4.0}
    spec["duration"] = 5.0
    sc = from_mapping(spec, "chirp-fig7")
    robot, controller, reference, disturbance, kwargs = sc.build()
    assert isinstance(reference, Chirp) and reference.n == 2
    res = lapgrasp.simulate(robot, controller, reference, disturbance, **kwargs)
    np.testing.assert_allclose(res.q_ref, reference(res.t)[0], rtol=0, atol=0)
    bad = dict(spec, reference={"type": "chirp", "amplitude": 0.3, "f0": 0.1, "duration": 4.0})
    with pytest.raises(lapgrasp.ScenarioError, match="type 'chirp' needs 'f1'"):
        from_mapping(bad, "bad")
    bad = dict(spec, reference={"type": "chirp", "amplitude": 0.3, "f0": 0.1, "f1": 2.0, "duration": 4.0, "f2": 1})
    with pytest.raises(lapgrasp.ScenarioError, match="unknown key 'f2' in \\[reference\\]"):
        from_mapping(bad, "bad")
