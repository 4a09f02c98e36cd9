"""Hostile input: descriptions are code, values are data, outputs stay where they belong.

The xacro escape below is real: rendered by plain xacro it runs a shell
command (the control test shows the marker appears). Through every route
lapgrasp takes untrusted text to xacro, the marker must not appear.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import warnings
from pathlib import Path

import pytest
from conftest import GRASPER_XACRO, REPO

import lapgrasp
from lapgrasp import limits
from lapgrasp._io import atomic_write_text, output_file, output_folder, plain_name
from lapgrasp.cli import main
from lapgrasp.description import check_expression, check_xacro_args, render_xacro, rendered_urdf
from lapgrasp.exceptions import LimitExceeded, OutputError, UntrustedDescriptionWarning

#: Reaches os.system without a name that starts with "__": xacro's own check lets it through.
ESCAPE = ("python.vars(python.vars([c for c in python.vars(python.type)['__subclasses__']"
          "(python.vars(python.type)['mro'](python.type(0))[1]) if python.repr(c) == "
          "\"<class 'warnings.catch_warnings'>\"][0]())['_module'])['__builtins__']['__import__']('os')"
          ".system('touch {marker}')")

EVIL_XACRO = """<?xml version="1.0"?>
<robot name="evil" xmlns:xacro="http://www.ros.org/wiki/xacro">
  <xacro:property name="p" value="${{{escape}}}"/>
  <link name="base${{p}}"/>
</robot>
"""


def _xml_attr(text: str) -> str:
    return text.replace("&", "&amp;").replace('"', "&quot;").replace("<", "&lt;").replace(">", "&gt;")


def _evil_file(tmp_path: Path, marker: Path) -> Path:
    path = tmp_path / "evil.urdf.xacro"
    path.write_text(EVIL_XACRO.format(escape=_xml_attr(ESCAPE.format(marker=marker))))
    return path


def test_the_escape_is_real_under_plain_xacro(tmp_path):
    from xacrodoc import XacroDoc

    marker = tmp_path / "MARKER"
    XacroDoc.from_file(_evil_file(tmp_path, marker)).to_urdf_string()
    assert marker.exists()  # the control: without lapgrasp's evaluator the payload runs


def test_route_xacro_file_is_refused_and_warned(tmp_path):
    marker = tmp_path / "MARKER"
    with pytest.warns(UntrustedDescriptionWarning, match="xacro files run Python"), \
            pytest.raises(lapgrasp.DescriptionError, match="lapgrasp refuses"):
        lapgrasp.load_robot(_evil_file(tmp_path, marker))
    assert not marker.exists()


def test_route_cli_arg_on_check_and_urdf(tmp_path, capsys):
    marker = tmp_path / "MARKER"
    payload = f"L1=0.35+{ESCAPE.format(marker=marker)}"
    for argv in (["check", str(GRASPER_XACRO), "--arg", payload],
                 ["urdf", str(GRASPER_XACRO), "--arg", payload, "-o", str(tmp_path / "g.urdf")]):
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "'L1'" in err and "not a literal number" in err
    assert not marker.exists() and not (tmp_path / "g.urdf").exists()


def test_route_scenario_robot_args(tmp_path):
    marker = tmp_path / "MARKER"
    spec = lapgrasp.load_scenario("grasper-tremor").spec
    spec = {**spec, "robot": {**spec["robot"], "args": {"L1": ESCAPE.format(marker=marker)}}}
    from lapgrasp.scenarios import from_mapping

    with pytest.raises(lapgrasp.ScenarioError, match="'L1'.*not a literal number"):
        from_mapping(spec)
    assert not marker.exists()


def test_route_result_sidecar(tmp_path, capsys):
    marker = tmp_path / "MARKER"
    out = tmp_path / "run"
    assert main(["simulate", "paper-fig6", "--out", str(out)]) == 0
    capsys.readouterr()
    sidecar = out / "paper-fig6.json"
    info = json.loads(sidecar.read_text())
    for robot, args, needle in (
            (str(GRASPER_XACRO), {"L1": ESCAPE.format(marker=marker)}, "not a literal number"),
            (str(_evil_file(tmp_path, marker)), {}, "lapgrasp refuses"),
            ("section5_two_link$(eval 1)", {}, "robot must be"),
            (["not", "a", "name"], {}, "robot must be")):
        sidecar.write_text(json.dumps(info | {"robot": robot, "robot_args": args}))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UntrustedDescriptionWarning)
            assert main(["view", str(out / "paper-fig6.csv"), "--html", str(tmp_path / "r.html")]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and needle in err, err
    assert not marker.exists() and not (tmp_path / "r.html").exists()


@pytest.mark.parametrize("expr", [
    "python.sorted([1])",                       # the namespace that holds type() and vars()
    "x.__class__",                              # dunder attribute
    "(i for i in []).gi_frame.f_globals",       # frames without a dunder
    "'{0.__class__}'",                          # a string that names a dunder
    "'{}'.format(1)",                           # format walks attributes
    "exec('1')",                                # a builtin beyond arithmetic
    "getattr(1, 'real')",
    "_private",
])
def test_check_expression_refuses(expr):
    with pytest.raises(lapgrasp.DescriptionError, match="refuses"):
        check_expression(expr)


@pytest.mark.parametrize("expr", ["80*pi/180", "math.sqrt(2.0) * L1", "max(1, 2) if True else 0",
                                  "[1, 2][0]", "radians(45)", "props['a']"])
def test_check_expression_accepts_arithmetic(expr):
    check_expression(expr)  # compiles without refusing


def test_eval_substitution_is_restricted_too(tmp_path):
    ok = tmp_path / "ok.urdf.xacro"
    ok.write_text('<robot name="r" xmlns:xacro="http://www.ros.org/wiki/xacro">'
                  '<xacro:property name="w" value="$(eval 2*3)"/><link name="l${w}"/></robot>')
    assert '<link name="l6"/>' in render_xacro(ok)
    bad = tmp_path / "bad.urdf.xacro"
    bad.write_text('<robot name="r" xmlns:xacro="http://www.ros.org/wiki/xacro">'
                   '<xacro:property name="w" value="$(eval open)"/><link name="l${w}"/></robot>')
    with pytest.raises(lapgrasp.DescriptionError, match="the name 'open'"):
        render_xacro(bad)


def test_arguments_are_literals_of_their_declared_kind(tmp_path):
    path = tmp_path / "kinds.urdf.xacro"
    path.write_text('<robot name="r" xmlns:xacro="http://www.ros.org/wiki/xacro">'
                    '<xacro:arg name="n" default="0.1"/><xacro:arg name="e" default="${pi}"/>'
                    '<xacro:arg name="b" default="false"/><xacro:arg name="s" default="steel"/>'
                    '<link name="l"/></robot>')
    assert check_xacro_args(path, {"n": 2, "e": "1e-3", "b": True, "s": "ss-316.v2"}) == \
        {"n": "2.0", "e": "0.001", "b": "true", "s": "ss-316.v2"}
    for plain in (".", "-x", "+x", "a" * 256):  # what the refusal's message allows, any character first
        assert check_xacro_args(path, {"s": plain}) == {"s": plain}
    for name, value, needle in (("n", "1*2", "literal number"), ("n", float("nan"), "not finite"),
                                ("n", 10**400, "not finite"), ("n", True, "literal number"),
                                ("b", "yes", "true or false"), ("s", "a b", "plain name"),
                                ("s", "$(find x)", "literal string"), ("s", "x'y", "literal string"),
                                ("s", "[1]", "literal string"), ("e", "(1)", "literal number"),
                                ("s", "a" * 257, "at most 256"), ("s", "", "plain name")):
        with pytest.raises(lapgrasp.DescriptionError, match=f"'{name}'.*{needle}"):
            check_xacro_args(path, {name: value})


def test_cache_follows_includes_by_any_route_and_the_environment(tmp_path, monkeypatch):
    part = tmp_path / "part.xacro"
    top = tmp_path / "top.urdf.xacro"
    part.write_text('<robot xmlns:xacro="http://www.ros.org/wiki/xacro"><link name="first"/></robot>')
    top.write_text('<robot name="r" xmlns:xacro="http://www.ros.org/wiki/xacro">'
                   '<xacro:arg name="part" default="part"/>'
                   '<xacro:include filename="$(arg part).xacro"/>'
                   '<link name="$(optenv LAPGRASP_TEST_LINK base)"/></robot>')
    monkeypatch.setenv("LAPGRASP_TEST_LINK", "alpha")
    first = rendered_urdf(top).read_text()
    assert "first" in first and "alpha" in first
    part.write_text('<robot xmlns:xacro="http://www.ros.org/wiki/xacro"><link name="second"/></robot>')
    second = rendered_urdf(top).read_text()
    assert "second" in second and "first" not in second  # an include named through $(arg ...) was edited
    monkeypatch.setenv("LAPGRASP_TEST_LINK", "beta")
    assert "beta" in rendered_urdf(top).read_text()  # an $(optenv ...) value changed


# -- paths -----------------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["../x", "/tmp/abs", "a/b", ".hidden", "", "a\0b", "..", 3])
def test_names_that_become_files_are_plain(name, tmp_path):
    with pytest.raises(OutputError, match="plain file name|must be a string"):
        plain_name(name, "name")
    spec = dict(lapgrasp.load_scenario("paper-fig6").spec, name=name)
    from lapgrasp.scenarios import from_mapping

    with pytest.raises(lapgrasp.ScenarioError, match="name"):
        from_mapping(spec)


def test_outputs_are_checked_before_any_work(tmp_path, capsys):
    a_file = tmp_path / "file"
    a_file.write_text("keep")
    with pytest.raises(OutputError, match="is also an input"):
        output_file(a_file, inputs=[a_file])
    with pytest.raises(OutputError, match="is a folder"):
        output_file(tmp_path)
    with pytest.raises(OutputError, match="is a file, so nothing can be created"):
        output_file(a_file / "below.csv")
    with pytest.raises(OutputError, match="should end in .parquet"):
        output_file(tmp_path / "x.csv", suffixes=(".parquet",))
    with pytest.raises(OutputError, match="is a file; give a folder"):
        output_folder(a_file)
    with pytest.raises(OutputError, match="would overwrite the input"):
        output_folder(tmp_path, inputs=[a_file], files=["file"])
    (tmp_path / "run.csv").mkdir()
    with pytest.raises(OutputError, match="holds a folder run.csv"):
        output_folder(tmp_path, files=["run.csv"])
    assert a_file.read_text() == "keep"


def test_no_command_overwrites_its_input(tmp_path, capsys):
    xacro = tmp_path / "g.urdf.xacro"
    xacro.write_bytes(GRASPER_XACRO.read_bytes())
    assert main(["urdf", str(xacro), "-o", str(xacro)]) == 2
    assert xacro.read_bytes() == GRASPER_XACRO.read_bytes()
    assert main(["simulate", "paper-fig6", "--out", str(tmp_path / "run")]) == 0
    csv = tmp_path / "run" / "paper-fig6.csv"
    before = csv.read_bytes()
    for html in (csv, csv.with_suffix(".json")):
        capsys.readouterr()
        assert main(["view", str(csv), "--html", str(html)]) == 2
        assert "is also an input" in capsys.readouterr().err or html.suffix == ".json"
    assert csv.read_bytes() == before
    scenario = tmp_path / "mine.toml"
    scenario.write_text((REPO / "lapgrasp" / "scenarios" / "paper-fig6.toml").read_text()
                        .replace('name = "paper-fig6"', 'name = "mine"'))
    text = scenario.read_text()
    (tmp_path / "mine.md").write_text("notes")
    assert main(["simulate", str(scenario), "--out", str(tmp_path)]) == 0  # mine.md is output, not input
    assert scenario.read_text() == text


def test_a_killed_writer_leaves_a_temporary_that_the_next_write_removes(tmp_path):
    target = tmp_path / "table.csv"
    code = ("import sys, time; from pathlib import Path; from lapgrasp._io import atomic_write\n"
            "def slow(tmp):\n    Path(tmp).write_text('half'); print('writing', flush=True); time.sleep(60)\n"
            f"atomic_write(Path({str(target)!r}), slow)\n")
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True,
                            env=dict(os.environ, PYTHONPATH=str(REPO)))
    assert proc.stdout.readline().strip() == "writing"
    proc.send_signal(signal.SIGKILL)
    proc.wait(10)
    left = [p for p in tmp_path.iterdir() if p.name.startswith(".table.csv.")]
    assert len(left) == 1 and not target.exists()  # SIGKILL skips every clean-up
    atomic_write_text(target, "whole")
    assert target.read_text() == "whole"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["table.csv"]


# -- limits ----------------------------------------------------------------------------------


def test_steps_beyond_the_limit_are_refused_before_allocating(section5):
    controller = lapgrasp.ComputedTorque(section5, lapgrasp.Gains.of(2, kp=4.0, kd=4.0))
    with limits.raised(max_steps=1000), pytest.raises(LimitExceeded, match="over the limit of 1,000.*GB") as e:
        lapgrasp.simulate(section5, controller, lapgrasp.paper_reference(), duration=2.0, dt=1e-3)
    assert (e.value.limit, e.value.value, e.value.maximum) == ("max_steps", pytest.approx(2000), 1000)
    with pytest.raises(LimitExceeded, match="1e\\+08"):  # the default, without allocating 1e8 rows
        lapgrasp.simulate(section5, controller, lapgrasp.paper_reference(), duration=1e5, dt=1e-3)
    with limits.raised(max_steps=2000):
        assert lapgrasp.simulate(section5, controller, lapgrasp.paper_reference(), duration=2.0, dt=1e-3).completed


def test_joints_beyond_the_limit_are_refused_before_pinocchio_parses(tmp_path, monkeypatch, capsys):
    body = '<inertial><mass value="1"/><inertia ixx="1" iyy="1" izz="1" ixy="0" ixz="0" iyz="0"/></inertial>'
    links = "".join(f'<link name="l{i + 1}">{body}</link><joint name="j{i}" type="revolute"><parent link="l{i}"/>'
                    f'<child link="l{i + 1}"/><axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="1" '
                    'velocity="1"/></joint>' for i in range(20))
    path = tmp_path / "chain.urdf"
    path.write_text(f'<robot name="chain"><link name="l0"/>{links}</robot>')
    monkeypatch.setenv("LAPGRASP_MAX_JOINTS", "10")
    with pytest.raises(LimitExceeded, match="20, over the limit of 10"):
        lapgrasp.load_robot(path)
    assert main(["--max-joints", "30", "check", str(path), "--samples", "2"]) == 0
    assert main(["--max-joints", "0", "check", str(path)]) == 2
    assert "--max-joints must be >= 1" in capsys.readouterr().err


def test_bad_limit_settings_are_refused():
    with pytest.raises(KeyError, match="unknown limit"):
        limits.set_limits(max_apples=3)
    with pytest.raises(ValueError, match=">= 1"):
        limits.set_limits(max_steps=0)


# -- descriptions that lie -------------------------------------------------------------------


@pytest.mark.parametrize("rotor, reduction, needle", [("abc", "2", "not a finite number"),
                                                       ("-1e-6", "2", "must be >= 0"),
                                                       ("1e-6", "0", "mechanicalReduction 0")])
def test_transmissions_with_bad_numbers_are_refused(tmp_path, rotor, reduction, needle):
    path = tmp_path / "r.urdf"
    path.write_text(
        '<robot name="r"><link name="a"/><link name="b"><inertial><mass value="1"/>'
        '<inertia ixx="1" iyy="1" izz="1" ixy="0" ixz="0" iyz="0"/></inertial></link>'
        '<joint name="j" type="revolute"><parent link="a"/><child link="b"/><axis xyz="0 0 1"/>'
        '<limit lower="-1" upper="1" effort="1" velocity="1"/></joint><transmission name="t"><joint name="j"/>'
        f'<actuator name="m"><mechanicalReduction>{reduction}</mechanicalReduction>'
        f'<rotorInertia>{rotor}</rotorInertia></actuator></transmission></robot>')
    with pytest.raises(lapgrasp.DescriptionError, match=needle):
        lapgrasp.load_robot(path)


def _with_nan(text: str) -> str:
    lines = text.splitlines()
    cells = lines[3].split(",")
    cells[1] = "nan"
    lines[3] = ",".join(cells)
    return "\n".join(lines) + "\n"


@pytest.mark.parametrize("edit, needle", [
    (lambda csv, meta: csv.write_text(csv.read_text().splitlines()[0] + "\n"), "holds 0 samples"),
    (lambda csv, meta: csv.write_text(_with_nan(csv.read_text())), "row 4 holds a value that is not finite"),
    (lambda csv, meta: csv.write_text(csv.read_text().replace("tip_x", "tip_?", 1)), "columns .*tip_x.* missing"),
    (lambda csv, meta: meta.write_text("{}"), "robot must be"),
    (lambda csv, meta: meta.write_text(json.dumps(json.loads(meta.read_text()) | {"dt": -1})), "dt must be"),
    (lambda csv, meta: meta.write_text("[" * 100000), "not a lapgrasp result"),
])
def test_view_refuses_results_that_are_not_results(tmp_path, capsys, edit, needle):
    out = tmp_path / "run"
    assert main(["simulate", "paper-fig6", "--out", str(out)]) == 0
    edit(out / "paper-fig6.csv", out / "paper-fig6.json")
    capsys.readouterr()
    assert main(["view", str(out / "paper-fig6.csv"), "--html", str(tmp_path / "r.html")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and __import__("re").search(needle, err), err
    assert not (tmp_path / "r.html").exists()
