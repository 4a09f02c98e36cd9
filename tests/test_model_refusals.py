"""Models and settings that used to fail late, or not at all: refused in one line, or now run.

Each test reproduces the input of the report first: a 1-dof robot (every one was refused by the
oracle's shape comparison), degenerate numbers `lapgrasp check` printed figures of, a URDF urdfdom
complains about, a control rate below 1/duration, an ASCII terminal, and a xacro argument of ``.``.
"""

from __future__ import annotations

import io
import os
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

import lapgrasp
from lapgrasp import cli
from lapgrasp.batch import simulate_batch
from lapgrasp.codegen import compile_dynamics, verify
from lapgrasp.codegen.oracle import _Comparisons
from lapgrasp.controllers import CONTROLLERS, Gains
from lapgrasp.description import check_xacro_args
from lapgrasp.exceptions import CodegenMismatch, ReferenceFallbackWarning
from lapgrasp.model import check_model
from lapgrasp.scenarios import load_scenario
from lapgrasp.simulation import control_ratio, simulate
from lapgrasp.studies import load_study, run_study

REPO = Path(__file__).resolve().parents[1]

#: One revolute joint (a pendulum under gravity) and a ``tip`` frame: what every 1-dof robot was refused as.
PENDULUM = """<?xml version="1.0"?>
<robot name="pendulum">
  <link name="base"/>
  <link name="arm">
    <inertial>
      <origin xyz="0 0 -0.1"/>
      <mass value="{mass}"/>
      <inertia ixx="1e-3" {ixy}ixz="0" iyy="1e-3" iyz="0" izz="1e-4"/>
    </inertial>
  </link>
  <link name="tip"/>
  <joint name="swing" type="revolute">
    <parent link="base"/>
    <child link="arm"/>
    <axis xyz="{axis}"/>
    <limit lower="-1.5" upper="1.5" effort="5" velocity="10"/>
  </joint>
  <joint name="to_tip" type="fixed">
    <parent link="arm"/>
    <child link="tip"/>
    <origin xyz="{tip}"/>
  </joint>{extra}
</robot>
"""

#: A jaw that mimics the pendulum's joint: ``{multiplier}`` and ``{offset}`` are the factors under test.
MIMIC = """
  <link name="jaw"><inertial><mass value="0.01"/>
    <inertia ixx="1e-5" ixy="0" ixz="0" iyy="1e-5" iyz="0" izz="1e-5"/></inertial></link>
  <joint name="jaw_joint" type="revolute"><parent link="arm"/><child link="jaw"/><axis xyz="0 1 0"/>
    <limit lower="-1" upper="1" effort="1" velocity="1"/>
    <mimic joint="swing" multiplier="{multiplier}" offset="{offset}"/></joint>"""

SCENARIO = """name = "{name}"
description = "a 1-dof pendulum"
duration = {duration}
dt = 0.001
integrator = "rk4"{rate}

[robot]
source = "{source}"

[controller]
type = "computed-torque-integral"
kp = 4.0
kd = 4.0
ki = 1.0

[reference]
type = "sinusoid"
amplitude = 0.5
omega = 1.0

[disturbance]
type = "constant"
value = [0.01]
"""

STUDY = """name = "pendulum-gains"
base = "{base}"
method = "grid"
chunk_size = 2
duration = 0.2
integrator = "euler"

[parameters]
kp = {{ values = [2.0, 4.0, 8.0] }}
"""


def pendulum(folder: Path, name: str = "pendulum", mass: str = "0.2", axis: str = "0 1 0", tip: str = "0 0 -0.2",
             ixy: str = 'ixy="0" ', extra: str = "") -> Path:
    """The 1-dof pendulum's URDF in ``folder``, with one thing changed."""
    path = folder / f"{name}.urdf"
    path.write_text(PENDULUM.format(mass=mass, axis=axis, tip=tip, ixy=ixy, extra=extra))
    return path


def scenario(folder: Path, source: Path, name: str = "pendulum", duration: float = 0.5,
             control_rate: str | None = None) -> Path:
    """A scenario of ``source`` under computed torque with integral action."""
    path = folder / f"{name}.toml"
    rate = f"\ncontrol_rate = {control_rate}" if control_rate is not None else ""
    path.write_text(SCENARIO.format(name=name, duration=duration, rate=rate, source=source.as_posix()))
    return path


def run(capsys, *argv: str) -> tuple[int, str, str]:
    code = cli.main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture(scope="module")
def folder(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("refusals")


@pytest.fixture(scope="module")
def one_dof(folder) -> lapgrasp.Robot:
    return lapgrasp.load_robot(pendulum(folder))


# -- 1. a 1-dof robot ------------------------------------------------------------------------------------


def test_the_oracle_takes_pinocchios_vector_for_a_one_column_matrix():
    """Pinocchio returns a 1-dof Jacobian as (3,): compared with the generated (3, 1) it broadcast to 3 x 3."""
    cases = _Comparisons(None)
    column = np.array([[0.1], [0.0], [-0.2]])
    cases.add("frame_jacobian[tip]", {"q": np.zeros(1)}, column.ravel(), column)
    assert cases.worst() == {"frame_jacobian[tip]": 0.0}  # was 2.45: "differs" with two equal vectors
    with pytest.raises(CodegenMismatch, match=r"frame_jacobian\[tip\] \(shape \(3, 1\), Pinocchio's \(6,\)\)"):
        cases.add("frame_jacobian[tip]", {"q": np.zeros(1)}, np.zeros(6), column)


def test_a_one_dof_robot_compiles_and_agrees_with_pinocchio(one_dof):
    compiled = compile_dynamics(one_dof.model, frames=["tip"], task=["tip"])  # refused before, by the oracle
    worst = verify(one_dof.model, compiled, samples=100, seed=1)
    assert worst["frame_jacobian[tip]"] <= 1e-13 and worst["kinematics[tip].jacobian"] <= 1e-13
    # tau and h of a pendulum nearly cancel at some states: a = (tau - h) / M is as exact as their rounding
    assert worst["aba"] < 1e-10 and worst["rnea"] <= 1e-13


def test_a_one_dof_robot_runs_in_simulate_simulate_batch_and_a_study(one_dof, folder):
    kp, kd, ki = np.array([2.0, 4.0]), np.array([4.0, 4.0]), np.array([1.0, 1.0])
    reference = lapgrasp.Sinusoid(amplitude=0.3, omega=2.0)
    disturbance = lapgrasp.ConstantDisturbance([0.01])
    kwargs = dict(duration=0.5, dt=1e-3, integrator="rk4", q0=np.zeros(1), v0=np.zeros(1))
    with warnings.catch_warnings():
        warnings.simplefilter("error", ReferenceFallbackWarning)  # the compiled back-end, not a fallback
        template = CONTROLLERS["computed-torque-integral"](one_dof, Gains.of(1, kp[0], kd[0], ki[0]))
        batch = simulate_batch(one_dof, template, {"kp": kp, "kd": kd, "ki": ki}, reference, disturbance,
                               record=True, backend="compiled", **kwargs)
        for i in range(kp.size):
            controller = CONTROLLERS["computed-torque-integral"](one_dof, Gains.of(1, kp[i], kd[i], ki[i]))
            single = simulate(one_dof, controller, reference, disturbance, backend="compiled", **kwargs)
            assert single.completed and single.q.shape == (501, 1)
            np.testing.assert_allclose(batch.q[:, :, i], single.q, rtol=0, atol=1e-12)
        table = run_study(load_study(_study(folder)), folder / "gains.parquet", threads=1)
    assert table["status"].tolist() == ["ok"] * 3
    assert np.all(np.isfinite(table["rms_error"]))


def _study(folder: Path) -> Path:
    base = scenario(folder, pendulum(folder))
    path = folder / "study.toml"
    path.write_text(STUDY.format(base=base.as_posix()))
    return path


# -- 2. `lapgrasp check` refuses what simulate refuses -----------------------------------------------------

DEGENERATE = {  # name: (what changes, the words of the refusal)
    "mimic-huge": ({"extra": MIMIC.format(multiplier="1e308", offset="0")},
                   "joint 'jaw_joint' mimics 'swing' with multiplier 1e+308; give a multiplier of size"),
    "mimic-zero": ({"extra": MIMIC.format(multiplier="0", offset="0")},
                   "joint 'jaw_joint' mimics 'swing' with multiplier 0; give a multiplier of size"),
    "mimic-inf": ({"extra": MIMIC.format(multiplier="inf", offset="0")},
                  "joint 'jaw_joint' <mimic> multiplier='inf' is not one finite number"),
    "mimic-offset": ({"extra": MIMIC.format(multiplier="1", offset="1e300")},
                     "joint 'jaw_joint' mimics 'swing' with offset 1e+300"),
    "axis-huge": ({"axis": "0 0 1e308"}, "joint 'swing' has axis xyz='0 0 1e308' of length 1e+308"),
    "axis-zero": ({"axis": "0 0 0"}, "joint 'swing' has axis xyz='0 0 0' of length 0"),
    "axis-subnormal": ({"axis": "0 0 1e-320"}, "joint 'swing' has axis xyz='0 0 1e-320' of length 1e-320"),
    "axis-nan": ({"axis": "0 nan 1"}, "joint 'swing' has axis xyz='0 nan 1', not three finite numbers"),
    "heavy": ({"mass": "1e300"}, "link 'arm' has mass 1e+300 kg, beyond the 1e+06 kg"),
    "no-ixy": ({"ixy": ""}, "link 'arm' has an <inertia> without ixy; give all six"),
}


@pytest.mark.parametrize("case", list(DEGENERATE))
def test_check_refuses_degenerate_numbers_in_one_line_as_simulate_does(case, folder, tmp_path, capsys):
    change, needle = DEGENERATE[case]
    path = pendulum(folder, name=case, **change)
    code, out, err = run(capsys, "check", str(path), "--samples", "8")
    assert code == 2 and out == ""  # was exit 0, with "alpha1 = inf", a 301-digit total or a zero inertia
    assert err.count("\n") == 1 and needle in err, err
    assert "give" in err  # the fix
    code, _, sim_err = run(capsys, "simulate", str(scenario(tmp_path, path, name=case)), "--out", str(tmp_path / "o"))
    assert code == 2 and sim_err.count("\n") == 1 and needle in sim_err  # the same refusal, before any compile
    assert not (tmp_path / "o").exists() or not any((tmp_path / "o").iterdir())


def test_a_urdf_urdfdom_reports_errors_on_is_refused_with_its_first_error(folder, monkeypatch, capfd):
    path = pendulum(folder, name="no-ixy-urdfdom", ixy="")
    # past lapgrasp's own XML check, urdfdom prints errors on stderr, drops the inertial, and Pinocchio builds on
    monkeypatch.setattr(lapgrasp.description, "_check_inertial", lambda link, where: None)
    with pytest.raises(lapgrasp.DescriptionError) as info:
        lapgrasp.load_robot(path)
    message = str(info.value)
    assert "the URDF parser (urdfdom) refuses it: Inertial: inertia element missing ixy attribute" in message
    assert "Could not parse inertial element for Link [arm]" in message and "\n" not in message
    assert "Error:" not in capfd.readouterr().err  # captured, not printed


def test_an_error_only_urdfdom_sees_is_its_first_error_and_a_clean_load_prints_nothing(folder, capfd):
    with pytest.raises(lapgrasp.DescriptionError, match=r"urdfdom\) refuses it: Unable to parse component \[inf\]"
                       r".*\(Malformed parent origin element for joint \[to_tip\]\)"):
        lapgrasp.load_robot(pendulum(folder, name="tip-inf", tip="0 0 inf"))
    capfd.readouterr()
    robot = lapgrasp.load_robot(pendulum(folder, name="clean"))
    assert robot.nv == 1 and capfd.readouterr().err == ""


def test_check_model_refuses_an_in_memory_model_as_a_file(one_dof):
    model = one_dof.model.copy()
    model.inertias[1] = pin.Inertia(float("inf"), np.zeros(3), np.eye(3))
    with pytest.raises(lapgrasp.ModelError, match="the body of joint 'swing' has mass inf kg, outside 0 to"):
        lapgrasp.load_robot(model)
    model = one_dof.model.copy()
    model.armature[:] = np.nan
    with pytest.raises(lapgrasp.ModelError, match="joint 'swing' has armature nan"):
        check_model(model, "memory")
    check_model(one_dof.model, "memory")  # the pendulum itself passes


def test_a_mimic_model_that_passes_keeps_its_summary(folder, capsys):
    path = pendulum(folder, name="mimic-ok", extra=MIMIC.format(multiplier="-1", offset="0.1"))
    code, out, _ = run(capsys, "check", str(path), "--samples", "8")
    assert code == 0 and "mimic: jaw_joint = -1 x swing + 0.1" in out and "ratio nan" not in out


# -- 3. a control rate below 1/duration -------------------------------------------------------------------


def test_a_control_rate_below_one_over_duration_is_refused_at_validation(folder, tmp_path, capsys):
    source = pendulum(folder)
    late = "is longer than the run's 0.5 s, so the controller would never sample after t = 0; give a control " \
           "rate of at least 1/duration = 2 Hz"
    for rate, needle in (("1e-300", f"a control rate of 1e-300 Hz) {late}"),
                         ("1.9", f"a control rate of 1.9 Hz) {late}"),
                         ("1e-320", "is not a positive finite period")):
        path = scenario(tmp_path, source, name="rate", control_rate=rate)
        with pytest.raises(lapgrasp.ScenarioError, match="control_rate") as info:
            load_scenario(path)  # validation: no compile, no numba TypingError
        assert needle in str(info.value)
        code, _, err = run(capsys, "simulate", str(path), "--out", str(tmp_path / "out"))
        assert code == 2 and err.count("\n") == 1 and needle in err
    load_scenario(scenario(tmp_path, source, name="rate", control_rate="2.0"))  # 1/duration itself: one sample


def test_control_ratio_bounds(one_dof):
    assert control_ratio(0.5, 1e-3, 0.5) == 500  # a period of the whole run
    with pytest.raises(lapgrasp.SimulationError, match="longer than the run's 0.5 s"):
        control_ratio(0.501, 1e-3, 0.5)
    with pytest.raises(lapgrasp.SimulationError, match="longer than any run of dt = 0.001 s"):
        control_ratio(1e300, 1e-3)  # without the duration: beyond every run the step limit allows
    for bad in (float("nan"), float("inf"), 0.0, -1e-3):
        with pytest.raises(lapgrasp.SimulationError, match="not a positive finite period"):
            control_ratio(bad, 1e-3)
    controller = CONTROLLERS["computed-torque"](one_dof, Gains.of(1, 4.0, 4.0))
    with pytest.raises(lapgrasp.SimulationError, match="longer than the run's 1 s"):
        simulate(one_dof, controller, lapgrasp.Sinusoid(amplitude=0.1), duration=1.0, control_dt=1e300)
    with pytest.raises(lapgrasp.SimulationError, match="longer than the run's 1 s"):
        simulate_batch(one_dof, controller, duration=1.0, control_dt=2.0)


# -- 4. an ASCII terminal ---------------------------------------------------------------------------------


def test_output_the_encoding_cannot_print_is_substituted(monkeypatch):
    out = io.TextIOWrapper(io.BytesIO(), encoding="ascii", errors="strict")
    err = io.TextIOWrapper(io.BytesIO(), encoding="ascii", errors="backslashreplace")
    monkeypatch.setattr(sys, "stdout", out)
    monkeypatch.setattr(sys, "stderr", err)
    cli._encodable_output()
    print("energy [N\u00b2m\u00b2s], 5 \u00b5m, \u2264 1 \u2603")
    out.flush()
    assert out.buffer.getvalue().decode("ascii") == "energy [N^2m^2s], 5 um, <= 1 \\u2603\n"
    print("\u00b2", file=err)
    err.flush()
    assert err.buffer.getvalue() == b"^2\n"
    utf8 = io.TextIOWrapper(io.BytesIO(), encoding="utf-8")
    monkeypatch.setattr(sys, "stdout", utf8)
    cli._encodable_output()
    assert utf8.errors == "strict"  # a terminal that prints them is left alone


def test_simulate_on_an_ascii_terminal_prints_its_table(folder, tmp_path):
    path = scenario(tmp_path, pendulum(folder), name="ascii", duration=0.2)
    env = dict(os.environ, PYTHONIOENCODING="ascii",
               PYTHONPATH=os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")]))
    proc = subprocess.run([sys.executable, "-m", "lapgrasp", "simulate", str(path), "--out", str(tmp_path / "out")],
                          capture_output=True, timeout=600, env=env)
    stdout, stderr = proc.stdout.decode("ascii"), proc.stderr.decode("ascii")  # ASCII, or this raises
    assert proc.returncode == 0, stderr
    assert "energy [N^2m^2s]" in stdout and "Traceback" not in stderr
    assert (tmp_path / "out" / "ascii.md").read_text(encoding="utf-8").count("N\u00b2m\u00b2s") == 2  # files: UTF-8


# -- 5. a xacro argument of "." ----------------------------------------------------------------------------

def argued(folder: Path) -> Path:
    """The pendulum as xacro, declaring a string argument ``dir`` (default ``meshes``)."""
    text = PENDULUM.format(mass="0.2", axis="0 1 0", tip="0 0 -0.2", ixy='ixy="0" ', extra="")
    text = text.replace('<robot name="pendulum">', '<robot name="argued" xmlns:xacro="http://www.ros.org/wiki/xacro">'
                        '\n  <xacro:arg name="dir" default="meshes"/>')
    path = folder / "argued.urdf.xacro"
    path.write_text(text)
    return path


@pytest.mark.parametrize("value, ok", [
    (".", True), ("..", True), ("-x", True), ("+1", True), (".hidden", True), ("a" * 256, True),
    ("ss-316.v2", True), ("", False), ("a" * 257, False), ("./x", False), ("a b", False), ("$(arg x)", False),
    ("x\n", False), ("\u00e9", False),
])
def test_a_plain_string_argument_is_exactly_what_the_message_says(tmp_path, value, ok):
    path = argued(tmp_path)
    if ok:
        assert check_xacro_args(path, {"dir": value}) == {"dir": value}
    else:
        with pytest.raises(lapgrasp.DescriptionError,
                           match=r"'dir'.*give a plain name of letters, digits and \. _ \+ - \(at most 256\)"):
            check_xacro_args(path, {"dir": value})


def test_check_takes_a_dot_argument(tmp_path, capsys):
    path = argued(tmp_path)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", lapgrasp.UntrustedDescriptionWarning)  # a file of the test's own
        code, out, err = run(capsys, "check", str(path), "--arg", "dir=.", "--samples", "4")
        assert code == 0 and "robot 'argued'" in out, err  # was "'dir' = '.' is not a literal string"
        code, _, err = run(capsys, "check", str(path), "--arg", "dir=./x", "--samples", "4")
    assert code == 2 and "give a plain name of letters, digits and . _ + - (at most 256)" in err
