"""Task-space control through a trocar: kinematics, the law's error dynamics, the RCM, both back-ends."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

import lapgrasp
from lapgrasp.analysis import ErrorDynamics
from lapgrasp.codegen import compile_dynamics
from lapgrasp.codegen.source import kinematics_layout
from lapgrasp.controllers import TaskSpaceComputedTorque
from lapgrasp.plan import TaskPath
from lapgrasp.scenarios import load_scenario
from lapgrasp.trocar import joint_path, rcm_error, solve_ik

SCENARIO = "panda-trocar-suture"
FRAMES = ["tip", "shaft", "wrist_pitch"]


@pytest.fixture(scope="module")
def suture():
    """The shipped scenario, built once: (robot, controller, posture reference, tremor, simulate kwargs)."""
    return load_scenario(SCENARIO).build()


def _placement(model, data, q, fid):
    pin.framesForwardKinematics(model, data, q)
    return data.oMf[fid].copy()


def test_task_kinematics_match_finite_differences_of_the_frame_placement(suture):
    """The generated K: J (linear and angular) and J'v against central differences of oMf, and the
    position and rotation against oMf itself."""
    robot = suture[0]
    model = robot.model
    data = model.createData()
    dyn = compile_dynamics(model, frames=["tip"], task=FRAMES)
    rng = np.random.default_rng(4)
    nv = model.nv
    lay = kinematics_layout(nv)
    theta = lapgrasp.codegen.inertial_parameters(model)
    q = np.clip(suture[4]["q0"] + 0.1 * rng.normal(size=nv), robot.lower, robot.upper)
    v = rng.normal(size=nv)
    K = np.zeros((3, 6, nv + 5))
    dyn.kinematics(theta, q, v, K)
    h = 1e-6
    for k, name in enumerate(FRAMES):
        fid = robot.frame_id(name)
        M = _placement(model, data, q, fid)
        np.testing.assert_allclose(K[k, :3, lay["position"]], M.translation, rtol=0, atol=1e-14)  # [m]
        np.testing.assert_allclose(K[k, :3, lay["rotation"]:lay["rotation"] + 3], M.rotation, rtol=0, atol=1e-14)
        J = np.zeros((6, nv))
        for j in range(nv):
            dq = np.zeros(nv)
            dq[j] = h
            plus, minus = _placement(model, data, q + dq, fid), _placement(model, data, q - dq, fid)
            J[:3, j] = (plus.translation - minus.translation) / (2 * h)
            J[3:, j] = pin.log3(plus.rotation @ minus.rotation.T) / (2 * h)  # world angular velocity
        # central differences: O(h^2) = 1e-12 truncation, ~1e-10 rounding per unit of J
        np.testing.assert_allclose(K[k, :, :nv], J, rtol=0, atol=1e-8)
        # J'v = d/dt (J(q(t)) v) along q' = v: a central difference of J over +-h v
        Jp, Jm = np.zeros((3, 6, nv + 5)), np.zeros((3, 6, nv + 5))
        dyn.kinematics(theta, q + h * v, v, Jp)
        dyn.kinematics(theta, q - h * v, v, Jm)
        drift = (Jp[k, :, :nv] - Jm[k, :, :nv]) @ v / (2 * h)
        # the classical acceleration of the origin and the angular one, at a = 0, are d/dt (J v) = J' v
        np.testing.assert_allclose(K[k, :, lay["drift"]], drift, rtol=0,
                                   atol=1e-7 * max(1.0, float(np.abs(drift).max())))


def _still_target(robot, q0, offset):
    """A constant task reference ``offset`` [m] from the tip at ``q0``: an initial error, and nothing else."""
    x0 = robot.frame_position(q0, "tip") + np.asarray(offset)

    def path(t):
        t = np.atleast_1d(t)
        return np.tile(x0, (t.size, 1)), np.zeros((t.size, 3)), np.zeros((t.size, 3))
    return path


@pytest.mark.parametrize("rcm", [False, True])
def test_task_error_obeys_the_joint_space_error_dynamics_where_the_task_is_exactly_feasible(suture, rcm):
    """With mu = 0 and a full-rank stack, each axis of e = x_d - x obeys e''' + k_d e'' + k_p e' + k_i e = 0:
    ErrorDynamics' free response from the initial error, to 1e-8 m (RK4 at 0.25 ms; the truncation is
    ~1e-11 m)."""
    robot, _, _, _, kw = suture
    model = robot.model.copy()
    model.damping[:] = 0.0  # the law cancels the rigid body; joint losses would be a disturbance
    model.friction[:] = 0.0
    robot = robot.with_model(model)
    assert not (np.any(robot.damping) or np.any(robot.friction))
    q0 = kw["q0"]
    offset = np.array([0.004, -0.003, 0.002])
    kp, kd, ki = lapgrasp.analysis.triple_pole_gains(30.0)
    trocar = load_scenario(SCENARIO).spec["rcm"]["point"] if rcm else None
    controller = TaskSpaceComputedTorque(robot, _still_target(robot, q0, offset), kp, kd, ki, rcm=trocar, damping=0.0)
    res = lapgrasp.simulate(robot, controller, lapgrasp.Constant(q0), lapgrasp.ToolForce([0.0, 0.0, 0.0], "tip"),
                            duration=0.4, dt=2.5e-4, q0=q0, v0=np.zeros(robot.nv))
    e = res.tip_ref - res.tip
    expected = np.column_stack([ErrorDynamics(kp, kd, ki).response(res.t, 0.0, e0=x) for x in offset])
    assert np.abs(expected).max() > 1e-3  # the response is there to compare
    np.testing.assert_allclose(e, expected, rtol=0, atol=1e-8)  # [m]
    if rcm:  # the RCM stays on the trocar throughout (it starts there to the IK's 1e-10)
        assert res.rcm_error.max() < 1e-9  # [m]


def test_the_shipped_suture_holds_the_rcm_under_the_1_n_tremor_force(suture):
    robot, controller, reference, disturbance, kw = suture
    res = lapgrasp.simulate(robot, controller, reference, disturbance, **kw)
    assert res.completed
    assert 0.9 < float(np.linalg.norm(disturbance.bound(3))) <= 1.0  # [N]: the tremor force is at most 1 N
    # the loop measured the tip and the RCM error on the generated kinematics; Pinocchio's frames agree
    np.testing.assert_allclose(res.tip, robot.frame_positions(res.q, "tip"), rtol=0, atol=1e-15)  # [m]
    np.testing.assert_allclose(res.rcm_error, rcm_error(robot, res.q, controller.rcm), rtol=0, atol=1e-15)  # [m]
    assert res.rcm_error.max() < 1e-4  # [m]: 0.1 mm, over the whole suturing run
    cols = res.columns()
    for name in ("tip_x", "tip_y", "tip_z", "tip_ref_x", "tip_ref_y", "tip_ref_z", "rcm_error"):
        assert name in cols
    np.testing.assert_allclose(res.tip_ref, controller.task_reference(res.t)[:, :3], rtol=0, atol=0)
    assert np.all(np.abs(res.tau) <= controller.limit * (1 + 1e-12))  # the Panda's and the grasper's limits


@pytest.mark.parametrize("ki", [None, "scenario"])
def test_integral_action_rejects_a_constant_1_n_tip_force_to_within_0_1_mm(ki):
    sc = load_scenario(SCENARIO)
    changes = {"disturbance": {"type": "tool-force", "value": [0.6, -0.8, 0.0]}}  # 1 N, lateral
    spec = {k: (dict(v) if isinstance(v, dict) else v) for k, v in sc.spec.items()}
    spec["disturbance"] = changes["disturbance"]
    spec["duration"] = 3.0  # the claim is from the first second on: two seconds of the path show it
    if ki is None:
        del spec["controller"]["ki"]
    res = lapgrasp.scenarios.from_mapping(spec, SCENARIO).run()
    late = np.linalg.norm(res.tip - res.tip_ref, axis=1)[res.t >= 1.0].max()
    if ki is None:
        assert late > 1e-4  # [m]: PD alone leaves the force's offset
    else:
        assert late < 1e-4  # [m]: 0.1 mm after the first second


def test_both_back_ends_agree_on_the_task_space_law(suture):
    """Every task row (tip, RCM, orientation) under sampled and continuous control, saturation and a tool
    force: the reference back-end (Pinocchio's frame Jacobians and classical accelerations) and the
    compiled one (the generated kinematics) to 1e-12."""
    robot, controller, reference, disturbance, kw = suture
    sc = load_scenario(SCENARIO)
    q0 = kw["q0"]
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, q0)
    R0 = data.oMf[robot.frame_id("tip")].rotation.copy()
    variants = {
        "sampled": (controller, dict(kw, duration=0.05)),
        "continuous-euler": (controller, dict(kw, duration=0.05, control_dt=None, integrator="euler")),
        "orientation": (TaskSpaceComputedTorque(robot, controller.path, 7500, 150, 125000,
                                                rcm=sc.spec["rcm"]["point"], orientation=R0 @ pin.rpy.rpyToMatrix(
                                                    0.02, -0.01, 0.03)), dict(kw, duration=0.05, control_dt=None)),
    }
    for label, (ctl, k) in variants.items():
        k = dict(k)
        k.pop("backend")
        runs = {b: lapgrasp.simulate(robot, ctl, reference, disturbance, backend=b, **k)
                for b in ("reference", "compiled")}
        a, b = runs["reference"], runs["compiled"]
        states = max(np.abs(a.q - b.q).max(), np.abs(a.v - b.v).max() / max(1.0, np.abs(a.v).max()),
                     np.abs(a.z - b.z).max(), np.abs(a.tip - b.tip).max(), np.abs(a.rcm_error - b.rcm_error).max())
        # [rad, rad/s relative to the wrist's 7 rad/s, m s, m]: the states and the task
        assert states < 1e-12, (label, states)
        # the torque is the stiff gains times those states: K_P = 6.75e4 1/s^2 of the RCM turns a 1e-15 m
        # difference into 1e-10 m/s^2, some 1e-11 of the arm's 30 N m
        torque = np.abs(a.tau - b.tau).max() / np.abs(a.tau).max()
        assert torque < 1e-10, (label, torque)
        assert np.abs(a.z).max() > 0  # the integrals moved


def test_ik_puts_the_tip_on_target_with_the_shaft_through_the_trocar(suture):
    robot, controller, _, _, kw = suture
    trocar = controller.rcm
    target = controller.path(0.0)[0]
    sol = solve_ik(robot, target, trocar, kw["q0"] + 0.05)
    assert sol.tip_error < 1e-10 and sol.rcm_error < 1e-10  # [m]
    np.testing.assert_allclose(robot.frame_position(sol.q, "tip"), target, rtol=0, atol=1e-10)
    assert rcm_error(robot, sol.q, trocar)[0] < 1e-10  # [m], the independent distance to the axis
    with pytest.raises(lapgrasp.TrocarError, match="no configuration within the joint limits"):
        solve_ik(robot, trocar + np.array([1.5, 0.0, -0.1]), trocar, kw["q0"], max_iterations=50)


def test_a_path_beyond_a_joint_limit_or_out_of_reach_is_refused_with_its_time(suture):
    robot, controller, _, _, kw = suture
    q0 = kw["q0"]
    # a tighter upper limit on panda_joint1 than the path needs: refused at the time it is crossed
    model = robot.model.copy()
    j = robot.joint_names.index("panda_joint1")
    path = controller.path
    resolved = joint_path(controller, q0, 11.0, 1e-3)
    q_path = resolved(np.linspace(0, 11, 1101))[0][:, j]
    model.upperPositionLimit[robot.joint("panda_joint1").idx_q] = q0[j] + 0.5 * (q_path.max() - q0[j])
    tight = robot.with_model(model)
    ctl = TaskSpaceComputedTorque(tight, path, 7500, 150, 125000, rcm=controller.rcm)
    with pytest.raises(lapgrasp.TrocarError, match=r"joint 'panda_joint1' past its upper limit .* at t = "):
        joint_path(ctl, q0, 11.0, 1e-3)
    # a line 2 m down, through the trocar: beyond the arm's reach of 1.4 m with the instrument (on an arm
    # without joint limits, so that no limit is met first)
    start = controller.path(0.0)[0]
    far = TaskPath.start_at(start, v_max=0.5).line_to(start + np.array([0.0, 0.0, -2.0]))
    model = robot.model.copy()
    model.lowerPositionLimit[:] = -10.0
    model.upperPositionLimit[:] = 10.0
    ctl = TaskSpaceComputedTorque(robot.with_model(model), far, 7500, 150, 125000, rcm=controller.rcm)
    with pytest.raises(lapgrasp.TrocarError, match=r"leaves the reachable set through the trocar at t = "):
        joint_path(ctl, q0, far.duration, 1e-3)


def test_a_scenario_path_too_deep_is_refused_before_anything_runs():
    sc = load_scenario(SCENARIO)
    spec = {k: (dict(v) if isinstance(v, dict) else v) for k, v in sc.spec.items()}
    spec["task"] = dict(spec["task"], depth=[0.15, 0.17])
    with pytest.raises(lapgrasp.ScenarioError, match=r"\[task\] .*d_max = 0\.17.* t = "):
        lapgrasp.scenarios.from_mapping(spec, SCENARIO)


def test_sampled_reference_is_exact_at_its_samples_and_smooth_between():
    t = np.linspace(0.0, 2.0, 201)
    q = np.column_stack([np.sin(3 * t), t**3])
    v = np.column_stack([3 * np.cos(3 * t), 3 * t**2])
    a = np.column_stack([-9 * np.sin(3 * t), 6 * t])
    ref = lapgrasp.Sampled(t, q, v, a)
    qs, vs, as_ = ref(t)
    np.testing.assert_allclose(qs, q, rtol=1e-15, atol=1e-15)  # at s = 1 the sum of the coefficients rounds
    np.testing.assert_allclose(vs, v, rtol=0, atol=1e-12)
    np.testing.assert_allclose(as_, a, rtol=0, atol=1e-9)
    tm = t[:-1] + 0.0037
    qm, vm, am = ref(tm)
    # quintic Hermite: exact on the cubic column, O(h^6) = 1e-12 on the sine
    np.testing.assert_allclose(qm[:, 1], tm**3, rtol=0, atol=1e-13)
    np.testing.assert_allclose(qm[:, 0], np.sin(3 * tm), rtol=0, atol=1e-10)
    np.testing.assert_allclose(vm[:, 0], 3 * np.cos(3 * tm), rtol=0, atol=1e-8)
    np.testing.assert_allclose(am[:, 0], -9 * np.sin(3 * tm), rtol=0, atol=1e-5)


def test_a_batch_of_task_space_points_equals_simulate_point_by_point(suture):
    """Two points of different tip and RCM gains (PD+I, and PD) in one parallel batch: every metric, the task
    ones streamed by the loop among them, equals that point's own simulation's, to 1e-12 relative."""
    from lapgrasp.batch import simulate_batch

    robot, controller, reference, disturbance, kw = suture
    kw = dict(kw, duration=0.3)
    kw.pop("backend")
    with pytest.raises(lapgrasp.ControllerError, match="simulate_batch takes a configured controller as its "
                                                       "template, got str"):  # its path and trocar are its own
        simulate_batch(robot, "task-space-computed-torque", {"kp": 1.0, "kd": 1.0})
    assert controller.limit is not None  # the template saturates: every point does
    tip = [(7500.0, 150.0, 125000.0), (5000.0, 120.0, 0.0)]
    rcm = [tuple(controller.rcm_gains), (40000.0, 400.0, 1e6)]
    gains = dict(zip(("kp", "kd", "ki"), (np.array(g) for g in zip(*tip, strict=True)), strict=True))
    batch = simulate_batch(robot, controller, gains | {"rcm_gains": np.array(rcm).T}, reference, disturbance,
                           kw["duration"], kw["dt"], effort_limit=controller.limit[:, None],
                           control_dt=kw["control_dt"], q0=kw["q0"], v0=kw["v0"], integrator=kw["integrator"])
    assert set(lapgrasp.loop.TASK_METRICS) <= set(batch.metrics)
    assert batch.stable.all() and not batch.diverged.any()
    for j, ((kp, kd, ki), rcm_gains) in enumerate(zip(tip, rcm, strict=True)):
        single = TaskSpaceComputedTorque(robot, controller.path, kp, kd, ki, rcm=controller.rcm, rcm_gains=rcm_gains,
                                         posture_kp=controller.gains.kp, posture_kd=controller.gains.kd,
                                         damping=controller.damping, saturate=True)
        m = lapgrasp.simulate(robot, single, reference, disturbance, **kw).metrics()
        assert set(m) == set(batch.metrics)
        for name, value in m.items():
            np.testing.assert_allclose(batch.metrics[name][j], value, rtol=1e-12, atol=0, err_msg=name)
    assert batch.metrics["tip_max_error"][0] != batch.metrics["tip_max_error"][1]  # the points differ
    tip_gains = {"kp": np.array([7500.0, 5000.0]), "kd": 150.0, "ki": 0.0}
    short = dict(duration=0.05, dt=kw["dt"], q0=kw["q0"], v0=kw["v0"])
    shared = simulate_batch(robot, controller, tip_gains | {"rcm_gains": controller.rcm_gains[:, None]}, reference,
                            disturbance, **short)
    per_point = simulate_batch(robot, controller, tip_gains | {"rcm_gains": np.tile(controller.rcm_gains[:, None],
                                                                                    (1, 2))},
                               reference, disturbance, **short)
    template = simulate_batch(robot, controller, tip_gains, reference, disturbance, **short)  # the template's RCM
    for name, value in shared.metrics.items():  # (kp, kd, ki) for every point is the same as one per point
        np.testing.assert_array_equal(value, per_point.metrics[name], err_msg=name)
        np.testing.assert_array_equal(value, template.metrics[name], err_msg=name)
    with pytest.raises(lapgrasp.SimulationError, match="records its task's tip"):
        lapgrasp.simulate(robot, controller, reference, disturbance, **dict(kw, tip_frame="shaft"))
    rcm_max = batch.metrics["rcm_max_error"]
    assert 0 < rcm_max[0] < 1e-4 < rcm_max[1]  # [m]: the scenario's RCM pole at -150 1/s holds the trocar to
    # 0.1 mm; the softer RCM gains of the second point let it drift further


def test_a_study_of_the_trocar_gains_runs_and_reports(tmp_path):
    """The shipped trocar-gains study: its columns are the tip's gains per axis and the RCM's, its table has
    the task metrics, a point equals the batch run of its gains, and the report judges by the tip error."""
    from lapgrasp.experiments.report import write_report
    from lapgrasp.studies import from_mapping, load_study, run_study

    shipped = load_study("trocar-gains")
    assert {"kp_x", "kd_z", "ki_y", "rcm_gains_kp", "rcm_gains_ki"} <= set(shipped.points.columns)
    assert not any(c.startswith(("observer_gain", "rcm_kp", "kp_panda")) for c in shipped.points.columns)
    spec = dict(shipped.spec, duration=0.5, chunk_size=2,
                parameters={"ki": {"values": [0.0, 125000.0]}, "rcm_gains_kd": {"values": [300.0, 450.0]}})
    study = from_mapping(spec, "trocar-small")
    out = tmp_path / "t.parquet"
    df = run_study(study, out)  # in this process
    assert len(df) == 4 and (df["status"] == "ok").all()
    for name in lapgrasp.loop.TASK_METRICS:
        assert df[name].notna().all(), name
    assert (df["rcm_max_error"] < 1e-4).all()  # [m]
    pd_row = df[(df["ki_x"] == 0.0) & (df["rcm_gains_kd"] == 450.0)].iloc[0]
    robot, controller, reference, disturbance, kw = study.base.build()
    single = TaskSpaceComputedTorque(robot, controller.path, controller.task_gains.kp, controller.task_gains.kd, 0.0,
                                     rcm=controller.rcm, rcm_gains=controller.rcm_gains,
                                     posture_kp=controller.gains.kp, posture_kd=controller.gains.kd,
                                     damping=controller.damping, saturate=True)
    kw = dict(kw, duration=0.5)
    m = lapgrasp.simulate(robot, single, reference, disturbance, **kw).metrics(band=study.band)
    for name in ("tip_rms_error", "rcm_max_error", "peak_torque"):
        np.testing.assert_allclose(pd_row[name], m[name], rtol=1e-12, atol=0, err_msg=name)
    written = write_report(out, tmp_path / "report")
    text = (tmp_path / "report" / "report.md").read_text()
    assert "tip RMS error [mm]" in text and "panda-trocar-suture (base)" in text
    assert {p.name for p in written} == {"heatmaps.png", "pareto.png", "disturbance.png", "report.md"}


def test_cli_simulate_writes_the_tip_and_rcm_columns(tmp_path):
    import pandas as pd

    from lapgrasp.cli import main

    assert main(["simulate", SCENARIO, "--out", str(tmp_path)]) == 0
    df = pd.read_csv(tmp_path / f"{SCENARIO}.csv")
    for name in ("tip_x", "tip_y", "tip_z", "tip_ref_x", "tip_ref_y", "tip_ref_z", "rcm_error"):
        assert name in df, name
    assert df["rcm_error"].max() < 1e-4  # [m]
    back = lapgrasp.SimulationResult.load(tmp_path / f"{SCENARIO}.csv")
    np.testing.assert_allclose(back.rcm_error, df["rcm_error"].to_numpy(), rtol=0, atol=0)


def test_cli_compare_panda_trocar_tabulates_joint_space_against_task_space(tmp_path, capsys):
    import json

    from lapgrasp.cli import main

    assert main(["compare", "--plant", "panda-trocar", "--plant", "section5", "--out", str(tmp_path / "no")]) == 2
    assert "--plant panda-trocar is a comparison of its own" in capsys.readouterr().err
    assert not (tmp_path / "no").exists()  # refused before anything was written
    assert main(["compare", "--plant", "panda-trocar", "--short", "--quiet", "--out", str(tmp_path)]) == 0
    rows = {(r["condition"], r["controller"]): r for r in json.loads((tmp_path / "trocar.json").read_text())}
    assert len(rows) == 9 and (tmp_path / "trocar.md").is_file() and (tmp_path / "panda-trocar.png").is_file()
    for condition in ("tremor force", "constant force"):  # the RCM rows hold the trocar tighter than joint space
        assert rows[(condition, "task-space PD+I")]["rcm_max_mm"] < 0.1
        assert rows[(condition, "joint-space baseline")]["rcm_max_mm"] > rows[(condition, "task-space PD+I")][
            "rcm_max_mm"]
    assert rows[("constant force", "task-space PD+I")]["tip_max_mm"] < 0.1  # the integral rejects it
    assert rows[("constant force", "task-space PD")]["tip_max_mm"] > 0.1  # PD keeps its offset
    tremor = rows[("tremor force", "task-space PD+I")]
    assert abs(tremor["band_db"] - tremor["band_db_predicted"]) < 0.5  # [dB]: the transfer function holds
    assert all(r["peak_torque_fraction"] <= 1 + 1e-12 for r in rows.values())
