"""Anti-windup of the integral under torque saturation."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import cartesian_robot

import lapgrasp
from lapgrasp.controllers import ComputedTorqueIntegral, ComputedTorqueTorqueIntegral, Gains
from lapgrasp.exceptions import ControllerError
from lapgrasp.studies import from_mapping


@pytest.mark.parametrize("cls", [ComputedTorqueIntegral, ComputedTorqueTorqueIntegral])
def test_windup_overshoot_and_its_absence(tmp_path, cls):
    # a 1 m step against an 8 N limit: the plain integral winds up while saturated
    robot = cartesian_robot(tmp_path, effort=8.0)
    overshoot = {}
    for mode in (None, "conditional", "back-calculation"):
        controller = cls(robot, Gains.triple_pole(2, 3.0), saturate=True, anti_windup=mode)
        res = lapgrasp.simulate(robot, controller, lapgrasp.Constant([1.0, 0.0]), duration=10.0, dt=1e-3,
                                q0=np.zeros(2), v0=np.zeros(2))
        assert res.saturated_fraction() > 0.01
        assert res.error_after(8.0) < 1e-5  # [m]: every variant still rejects, ends on target
        overshoot[mode] = float(np.max(res.q[:, 0]) - 1.0)
    assert overshoot[None] > 0.4  # [m]: windup
    assert overshoot["conditional"] < 0.25 * overshoot[None]
    assert overshoot["back-calculation"] < 0.01  # [m]


@pytest.mark.parametrize("mode", ["conditional", "back-calculation"])
def test_anti_windup_changes_nothing_when_no_joint_saturates(section5, mode):
    scenario = lapgrasp.load_scenario("paper-fig7").with_changes(top={"duration": 5.0},
                                                                 controller={"saturate": True})
    plain = scenario.run()
    guarded = scenario.with_changes(controller={"anti_windup": mode}).run()
    assert plain.saturated_fraction() == 0.0
    np.testing.assert_array_equal(guarded.q, plain.q)


def test_evaluate_applies_the_same_rules(section5):
    limited = section5.with_model(section5.model.copy())
    limited.model.effortLimit[:] = 1.0
    gains = Gains.of(2, 2.4, 4.2, 1.0)
    q, v = np.zeros(2), np.zeros(2)
    qd, vd, ad = np.array([0.5, -0.5]), np.zeros(2), np.zeros(2)
    z = np.zeros(2)
    plain = ComputedTorqueIntegral(limited, gains, saturate=True)
    u, zdot = plain.evaluate(q, v, z, qd, vd, ad, None)
    np.testing.assert_array_equal(np.abs(u), [1.0, 1.0])  # saturated (gravity and the error)
    cond = ComputedTorqueIntegral(limited, gains, saturate=True, anti_windup="conditional")
    _, zc = cond.evaluate(q, v, z, qd, vd, ad, None)
    u_raw = limited.rnea(q, v, ad + gains.kd * (vd - v) + gains.kp * (qd - q))
    np.testing.assert_array_equal(zc, np.where((u_raw - u) * zdot > 0, 0.0, zdot))
    back = ComputedTorqueIntegral(limited, gains, saturate=True, anti_windup="back-calculation", tracking_time=0.1)
    _, zb = back.evaluate(q, v, z, qd, vd, ad, None)
    kb = 1.0 / (0.1 * gains.ki * np.diag(limited.mass_matrix(limited.neutral())))
    np.testing.assert_allclose(zb, zdot + kb * (u - u_raw), rtol=1e-12)


def test_bad_anti_windup_options(section5):
    g = Gains.of(2, 2.4, 4.2, 1.0)
    with pytest.raises(lapgrasp.LoopError, match="anti_windup needs saturate=True and an integral law"):
        ComputedTorqueIntegral(section5, g, anti_windup="conditional")
    with pytest.raises(lapgrasp.LoopError, match="anti_windup 'clamp' is unknown"):
        ComputedTorqueIntegral(section5, g, saturate=True, anti_windup="clamp")
    with pytest.raises(ControllerError, match="tracking_time must be > 0"):
        ComputedTorqueIntegral(section5, g, saturate=True, anti_windup="back-calculation", tracking_time=0.0)
    with pytest.raises(lapgrasp.LoopError, match="an integral law .*; got saturate=True and law 'pd'"):
        lapgrasp.ComputedTorque(section5, Gains.of(2, 4.2, 2.4), saturate=True, anti_windup="conditional")


def test_a_study_of_a_base_with_anti_windup_runs_it(tmp_path):
    """Studies run anti-windup now (the one loop): each point equals its simulate()."""
    from lapgrasp.studies import run_study

    text = (lapgrasp.scenarios.SCENARIO_DIR / "paper-fig7.toml").read_text()
    path = tmp_path / "guarded.toml"
    path.write_text(text.replace('ki = 1.0', 'ki = 1.0\nsaturate = true\nanti_windup = "conditional"')
                    .replace("duration = 30.0", "duration = 1.0"))
    study = from_mapping({"base": str(path), "parameters": {"kp": {"values": [1.0, 2.0]}}})
    table = run_study(study, tmp_path / "s.parquet")
    robot, controller, reference, disturbance, kwargs = study.base.build()
    assert controller.anti_windup == "conditional"
    for row in table.to_dict("records"):
        single = lapgrasp.ComputedTorqueIntegral(robot, Gains.of(2, row["kp_joint1"], row["kd_joint1"],
                                                                 row["ki_joint1"]), saturate=True,
                                                 anti_windup="conditional")
        m = lapgrasp.simulate(robot, single, reference, disturbance, **kwargs).metrics(band=study.band)
        assert row["rms_error"] == pytest.approx(m["rms_error"], rel=1e-9)  # [rad]
        assert row["control_energy"] == pytest.approx(m["control_energy"], rel=1e-9)
