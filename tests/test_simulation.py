"""The simulator against analytic solutions of the closed loop."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest
from conftest import cartesian_robot

import lapgrasp
from lapgrasp.analysis import ErrorDynamics
from lapgrasp.controllers import ComputedTorque, ComputedTorqueIntegral, ComputedTorqueTorqueIntegral, Gains
from lapgrasp.disturbances import ConstantDisturbance, FunctionDisturbance, Sensor, StepDisturbance
from lapgrasp.references import Constant, Sinusoid, paper_reference
from lapgrasp.simulation import SimulationDiverged, SimulationError, simulate

D = np.array([1.0, 0.5])  # [N m]


@pytest.mark.parametrize("cls", [ComputedTorque, ComputedTorqueIntegral, ComputedTorqueTorqueIntegral])
def test_constant_mass_matrix_error_equals_the_analytic_response(cartesian, cls):
    # M = diag(2.5, 0.5) is constant, so delta = M^-1 d is constant and the
    # error obeys the linear dynamics of eq. 9-11 exactly.
    ki = 0.0 if cls is ComputedTorque else 1.0
    gains = Gains.of(2, kp=2.4, kd=4.2, ki=ki)
    ref = Sinusoid(amplitude=0.5, omega=1.0, phase=[0.0, np.pi / 2])
    res = simulate(cartesian, cls(cartesian, gains), ref, ConstantDisturbance(D), duration=10.0, dt=1e-3,
                   integrator="rk4", q0=np.zeros(2), v0=np.zeros(2))
    delta = np.linalg.solve(cartesian.mass_matrix(np.zeros(2)), D)
    for j in range(2):
        ed = ErrorDynamics(2.4, 4.2, ki)
        expected = ed.response(res.t, delta[j], e0=res.error[0, j], de0=res.v_ref[0, j])
        np.testing.assert_allclose(res.error[:, j], expected, rtol=0, atol=1e-9)  # [rad]: RK4 at 1 ms gives ~1e-13
    assert np.abs(res.error).max() > 0.1  # the test is not trivially satisfied


def test_euler_converges_at_first_order(cartesian):
    gains = Gains.of(2, kp=2.4, kd=4.2, ki=1.0)
    delta = np.linalg.solve(cartesian.mass_matrix(np.zeros(2)), D)
    errs = []
    for dt in (2e-3, 1e-3):
        res = simulate(cartesian, ComputedTorqueIntegral(cartesian, gains), Constant([0.0, 0.0]),
                       ConstantDisturbance(D), duration=5.0, dt=dt, integrator="euler")
        exact = ErrorDynamics(2.4, 4.2, 1.0).response(res.t, delta[0])
        errs.append(np.abs(res.error[:, 0] - exact).max())
    assert errs[0] / errs[1] == pytest.approx(2.0, rel=0.1)  # halving dt halves the error


def test_joint_damping_enters_the_plant(tmp_path):
    # the controller does not cancel damping: e'' + (kd + b/m) e' + kp e = 0 for joint x
    robot = cartesian_robot(tmp_path, m1=2.0, m2=0.5, b=0.25)
    ctl = ComputedTorque(robot, Gains.of(2, kp=4.0, kd=1.0))
    res = simulate(robot, ctl, Constant([0.3, 0.0]), duration=6.0, dt=1e-3, q0=np.zeros(2), v0=np.zeros(2))
    expected = ErrorDynamics(4.0, 1.0 + 0.25 / 2.5).response(res.t, 0.0, e0=0.3)
    np.testing.assert_allclose(res.error[:, 0], expected, atol=1e-7)


def test_acceleration_integral_leaves_a_residual_where_m_varies_and_torque_integral_does_not(section5):
    gains = Gains.triple_pole(2, 2.0)  # slowest mode e^(-2 t)
    ref, dist = paper_reference(), ConstantDisturbance(D)
    acc = simulate(section5, ComputedTorqueIntegral(section5, gains), ref, dist, duration=15.0, dt=2e-3)
    tor = simulate(section5, ComputedTorqueTorqueIntegral(section5, gains), ref, dist, duration=15.0, dt=2e-3)
    assert acc.error_after(10.0) > 1e-3  # [rad]: M(q)^-1 d varies along q_d
    assert tor.error_after(10.0) < 1e-6  # [rad]: the integral settles at -d


def test_pd_under_constant_disturbance_keeps_the_predicted_steady_error(cartesian):
    res = simulate(cartesian, ComputedTorque(cartesian, Gains.of(2, kp=4.2, kd=2.4)), Constant([0.0, 0.0]),
                   ConstantDisturbance(D), duration=20.0, dt=1e-3)
    steady = -np.linalg.solve(cartesian.mass_matrix(np.zeros(2)), D) / 4.2
    np.testing.assert_allclose(res.error[-1], steady, rtol=1e-8)


def test_sampled_controller_holds_its_command_between_samples(section5):
    ctl = ComputedTorqueIntegral(section5, Gains.of(2, kp=2.4, kd=4.2, ki=1.0))
    res = simulate(section5, ctl, paper_reference(), ConstantDisturbance(D), duration=1.0, dt=1e-3,
                   control_dt=1e-2, integrator="rk4")
    blocks = res.tau[:1000].reshape(100, 10, 2)
    np.testing.assert_array_equal(blocks, np.repeat(blocks[:, :1], 10, axis=1))  # zero-order hold
    assert not np.allclose(blocks[0, 0], blocks[1, 0])
    # the integral is the forward-Euler sum of the sampled errors
    sampled_e = res.error[:1000:10]
    np.testing.assert_allclose(res.z[10:1000:10], np.cumsum(sampled_e, axis=0)[:-1] * 1e-2, rtol=1e-12,
                               atol=1e-15)


def test_saturation_is_applied_and_reported(tmp_path):
    robot = cartesian_robot(tmp_path, effort=8.0)  # [N]: above gravity (4.9 N), below the first command
    res = simulate(robot, ComputedTorqueIntegral(robot, Gains.of(2, 12.0, 21.0, 5.0), saturate=True),
                   Constant([1.0, -1.0]), duration=3.0, dt=1e-3, q0=np.zeros(2), v0=np.zeros(2))
    assert np.abs(res.tau).max() <= 8.0
    assert 0.0 < res.saturated_fraction() < 1.0
    assert res.metrics()["saturated_fraction"] == res.saturated_fraction()


def test_measured_disturbance_fed_forward_is_cancelled(section5):
    g = Gains.of(2, kp=4.2, kd=2.4)
    ref = paper_reference()
    clean = simulate(section5, ComputedTorque(section5, g), ref, duration=3.0, dt=1e-3)
    measured = ConstantDisturbance(D, measurable=True)
    fed = simulate(section5, ComputedTorque(section5, g, feedforward=True), ref, measured, duration=3.0, dt=1e-3)
    np.testing.assert_allclose(fed.error, clean.error, atol=1e-12)
    unfed = simulate(section5, ComputedTorque(section5, g), ref, measured, duration=3.0, dt=1e-3)
    assert np.abs(unfed.error).max() > 0.1


def test_sensor_delay_and_noise_are_repeatable(section5):
    g = Gains.of(2, kp=4.2, kd=2.4)
    dist = StepDisturbance(D, measurable=True, sensor=Sensor(noise_std=0.05, delay=0.1, seed=3), t0=1.0)
    runs = [simulate(section5, ComputedTorque(section5, g, feedforward=True), paper_reference(), dist,
                     duration=2.0, dt=1e-3) for _ in range(2)]
    np.testing.assert_array_equal(runs[0].q, runs[1].q)
    during_delay = (runs[0].t >= 1.0) & (runs[0].t < 1.1)
    assert np.abs(runs[0].error[during_delay]).max() > 1e-3  # the disturbance acts before it is seen


def test_function_disturbance(section5):
    dist = FunctionDisturbance(lambda t: [np.sin(t), 0.0], bound_value=1.0)
    res = simulate(section5, ComputedTorque(section5, Gains.of(2, 4.2, 2.4)), paper_reference(), dist,
                   duration=1.0, dt=1e-3)
    np.testing.assert_allclose(res.disturbance[:, 0], np.sin(res.t), atol=1e-15)
    assert res.info["disturbance_bound"] == 1.0


def test_divergence_stops_with_the_partial_result(section5):
    ctl = ComputedTorque(section5, Gains.of(2, kp=4.2, kd=2.4))  # a step the gains take (dt is checked first)
    with pytest.raises(SimulationDiverged, match="diverged") as info:  # a torque no plant survives
        simulate(section5, ctl, paper_reference(), ConstantDisturbance([1e15, 0.0]), duration=10.0, dt=1e-2,
                 integrator="euler")
    partial = info.value.result
    assert not partial.completed and 0 < partial.t.size < 1001
    assert np.all(np.isfinite(partial.q))


def test_runs_are_deterministic(section5):
    args = (section5, ComputedTorqueIntegral(section5, Gains.of(2, 2.4, 4.2, 1.0)), paper_reference(),
            ConstantDisturbance(D))
    a, b = simulate(*args, duration=2.0), simulate(*args, duration=2.0)
    np.testing.assert_array_equal(a.q, b.q)
    np.testing.assert_array_equal(a.tau, b.tau)


def test_result_columns_and_tip(section5, tmp_path):
    res = simulate(section5, ComputedTorque(section5, Gains.of(2, 4.2, 2.4)), paper_reference(), duration=0.5)
    df = res.to_pandas()
    for name in ("joint1", "joint2"):
        for col in ("q_", "q_ref_", "e_", "tau_", "d_"):
            assert f"{col}{name}" in df.columns
    np.testing.assert_array_equal(df["e_joint1"], df["q_ref_joint1"] - df["q_joint1"])
    np.testing.assert_allclose(res.tip[-1], section5.frame_position(res.q[-1], "tip"), atol=1e-15)
    path = res.to_csv(tmp_path / "run.csv")
    import pandas as pd

    back = pd.read_csv(path)
    np.testing.assert_array_equal(back.to_numpy(), df.to_numpy())  # the shortest repr reads back exactly
    first = path.read_text().splitlines()[1].split(",")
    assert first[0] == "0.0" and all(len(x) <= 24 for x in first)  # not padded to 17 digits
    t, q = res
    assert t is res.t and q is res.q


def test_a_run_saved_as_parquet_reads_back_exactly_with_what_ran_inside(section5, tmp_path):
    res = simulate(section5, ComputedTorque(section5, Gains.of(2, 4.2, 2.4)), paper_reference(), duration=0.5)
    written = res.save(tmp_path, "run", format="parquet")
    assert [p.name for p in written] == ["run.parquet", "run.png"]  # no sidecar: the metadata is inside
    back = lapgrasp.SimulationResult.load(tmp_path / "run.parquet")
    for name in ("t", "q", "v", "a", "tau", "q_ref", "disturbance"):
        np.testing.assert_array_equal(getattr(back, name), getattr(res, name), err_msg=name)
    assert back.info["controller"] == res.info["controller"] and back.dt == res.dt
    # what ran is typed (RunInfo), reads as the mapping it was, and comes back from the file the same
    assert isinstance(back.info, lapgrasp.RunInfo) and back.info.integrator == res.info.integrator == "rk4"
    assert {k: v for k, v in back.info.items() if k != "disturbance_bound"} == \
        {k: v for k, v in res.info.items() if k != "disturbance_bound"}  # the bound: inf, stored as null
    assert "rcm" not in res.info and res.info.get("rcm") is None and dict(res.info)["joints"] == ["joint1", "joint2"]
    assert res.info == dict(res.info) and res.info["control_dt"] is None  # a given None stays: continuous control
    assert json.loads(lapgrasp._io.strict_json(res.info))["controller"] == res.info["controller"]
    csv = res.save(tmp_path, "same")[0]
    np.testing.assert_array_equal(lapgrasp.SimulationResult.load(csv).q, back.q)
    with pytest.raises(lapgrasp.LapgraspError, match="a .csv .* or a .parquet"):
        lapgrasp.SimulationResult.load(tmp_path / "run.png")
    (tmp_path / "fake.parquet").write_bytes(b"not parquet at all")
    with pytest.raises(lapgrasp.LapgraspError, match="not a Parquet file|not a lapgrasp result"):
        lapgrasp.SimulationResult.load(tmp_path / "fake.parquet")
    with pytest.raises(lapgrasp.LapgraspError, match="format 'xml' is unknown"):
        res.save(tmp_path, "bad", format="xml")


def test_metrics_of_a_known_trajectory(section5):
    res = simulate(section5, ComputedTorque(section5, Gains.of(2, 4.2, 2.4)), paper_reference(), duration=1.0)
    with pytest.raises(dataclasses.FrozenInstanceError):
        res.error = np.zeros_like(res.error)  # a result is frozen: with_changes() makes a changed copy
    error = np.zeros_like(res.error)
    error[:500] = 0.1
    kept = res.with_changes(message="a note")  # keeps the loop's tau_ff; an error change leaves it too
    assert kept.tau_ff is res.tau_ff and kept.message == "a note" and res.message == ""
    res = res.with_changes(error=error)
    assert res.rejection_time(0.05) == pytest.approx(0.5, abs=1e-12)
    assert res.rms_error() == pytest.approx([np.sqrt(0.01 * 500 / 1001)] * 2, rel=1e-12)
    res = res.with_changes(tau=np.ones_like(res.tau))
    assert res.control_energy() == pytest.approx(2.0, rel=1e-12)  # |u|^2 = 2 over 1 s
    error[-1] = 1.0
    assert res.rejection_time(0.05) == np.inf


@pytest.mark.parametrize("kwargs, needle", [
    ({"dt": 0.0}, "dt must be a positive"),
    ({"duration": -1.0}, "duration must be a positive"),
    ({"duration": 1.0005}, "not a whole number of steps"),
    ({"integrator": "euler2"}, "integrator 'euler2' is unknown; choose one of euler, rk4"),
    ({"control_dt": 0.0015}, "whole multiple of dt"),
    ({"q0": np.zeros(3)}, "q0 has shape"),
    ({"v0": np.array([np.nan, 0.0])}, "v0 must be 2 finite numbers"),
    ({"tip_frame": "nope"}, "unknown frame"),
])
def test_bad_arguments_are_rejected_before_running(section5, kwargs, needle):
    ctl = ComputedTorque(section5, Gains.of(2, 4.2, 2.4))
    with pytest.raises(Exception, match=needle):
        simulate(section5, ctl, paper_reference(), **({"duration": 1.0} | kwargs))


def test_mismatched_objects_are_rejected(section5, wrist):
    with pytest.raises(SimulationError, match="reference has 3 joints"):
        simulate(section5, ComputedTorque(section5, Gains.of(2, 4.2, 2.4)), Constant([0, 0, 0]))
    with pytest.raises(SimulationError, match="controller is for"):
        simulate(section5, ComputedTorque(wrist.with_model(wrist.model.copy()), Gains.of(2, 4.2, 2.4)),
                 paper_reference())
    with pytest.raises(SimulationError, match="not measurable"):
        simulate(section5, ComputedTorque(section5, Gains.of(2, 4.2, 2.4), feedforward=True),
                 paper_reference(), ConstantDisturbance(D))
    with pytest.raises(SimulationError, match=r"takes a Robot, got Scenario \(a scenario runs with its run\(\)\)"):
        simulate(lapgrasp.load_scenario("paper-fig8"), ComputedTorque(section5, Gains.of(2, 4.2, 2.4)),
                 paper_reference())


def test_strict_json_writes_non_finite_numbers_as_null():
    import json

    from lapgrasp._io import strict_json

    text = strict_json({"rejection_time": math.inf, "x": np.float64(-np.inf), "y": np.array([1.0, np.nan]),
                        "n": np.int64(3), "ok": 0.25, "path": Path("a/b")})
    assert json.loads(text, parse_constant=lambda c: pytest.fail(f"non-strict token {c}")) == {
        "rejection_time": None, "x": None, "y": [1.0, None], "n": 3, "ok": 0.25, "path": "a/b"}


def test_plot_is_a_pyplot_figure_or_draws_into_given_axes(section5, tmp_path):
    """result.plot() can be shown from a script (pyplot manages it); plot(ax=...) draws into the caller's axes;
    save() keeps no pyplot figure per run."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from lapgrasp.exceptions import LapgraspError

    result = simulate(section5, ComputedTorque(section5, Gains.of(2, 4.2, 2.4)), paper_reference(), duration=0.2)
    plt.close("all")
    fig = result.plot()
    assert plt.fignum_exists(fig.number)  # fig.show() and plt.show() reach it
    plt.close("all")
    own, axes = plt.subplots(4, 1, sharex=True)
    assert result.plot(ax=axes) is own
    np.testing.assert_array_equal(axes[2].lines[0].get_ydata(), result.error[:, 0])  # the error panel
    with pytest.raises(LapgraspError, match="plot needs 4 axes .* got 2"):
        result.plot(ax=axes[:2])
    plt.close("all")
    result.save(tmp_path, "run")
    assert plt.get_fignums() == []


def test_a_run_saved_at_a_record_rate_keeps_its_rows_exact_and_its_metrics_full_rate(section5, tmp_path):
    """Every third sample of a 10 s run: its rows read back exactly, its metrics are the run's over every step."""
    from lapgrasp.exceptions import LapgraspError
    from lapgrasp.results import SAVED_VALUES, saved_columns

    controller = lapgrasp.ComputedTorqueIntegral(section5, lapgrasp.Gains.of(2, 2.4, 4.2, 1.0))
    res = lapgrasp.simulate(section5, controller, lapgrasp.Sinusoid(0.5, omega=1.0), duration=10.0, dt=1e-3)
    assert len(res.columns()) == saved_columns(2, rcm=False)  # the rule counts the columns the file holds
    every = res.record_every()
    assert every == 3 and res.t.size * saved_columns(2, rcm=False) / every <= SAVED_VALUES
    back = lapgrasp.SimulationResult.load(res.save(tmp_path, "run")[0])
    assert back.dt == pytest.approx(3e-3, rel=1e-12) and back.info["simulation_dt"] == 1e-3
    for name, column in res.columns().items():
        np.testing.assert_array_equal(back.columns()[name], column[::3], err_msg=name)
    full = res.metrics()
    assert back.metrics().keys() == full.keys()
    for key, value in full.items():  # exact: the sidecar's, not recomputed from every third sample
        assert back.metrics()[key] == value or (math.isnan(value) and math.isnan(back.metrics()[key])), key
    assert back.metrics(band=0.02)["rms_error"] != full["rms_error"]  # other arguments: over the rows it holds
    every_step = lapgrasp.SimulationResult.load(res.save(tmp_path, "all", record_dt=1e-3)[0])
    np.testing.assert_array_equal(every_step.q, res.q)
    assert "metrics" not in every_step.info
    with pytest.raises(LapgraspError, match="record_dt = 0.0025 s must be a whole multiple"):
        res.save(tmp_path, "bad", record_dt=0.0025)
    with pytest.raises(LapgraspError, match="record_dt = 20.0 s leaves fewer than two rows of the run's 10 s"):
        res.save(tmp_path, "bad", record_dt=20.0)
    assert not list(tmp_path.glob("bad*"))
    sidecar = tmp_path / "run.json"
    edited = json.loads(sidecar.read_text())
    for hostile in ("__import__('os')", 10 ** 400):  # data, never evaluated; past a float's range: refused by name
        edited["metrics"]["rms_error"] = hostile
        sidecar.write_text(json.dumps(edited), "utf-8")
        with pytest.raises(LapgraspError, match=r"run.json: the run's saved metric 'rms_error' must be a number"):
            lapgrasp.SimulationResult.load(tmp_path / "run.csv")

