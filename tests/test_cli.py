"""The command line: summaries, and one-line errors with nothing written."""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import GRASPER_XACRO, REPO

from lapgrasp.cli import main


def run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_check_prints_joints_masses_and_property_1_bounds(capsys):
    code, out, err = run(capsys, "check", str(GRASPER_XACRO), "--samples", "32")
    assert code == 0 and err == ""
    for needle in ("wrist_pitch", "wrist_yaw", "spring_elongation", "jaw", "total", "alpha1 =", "alpha2 ="):
        assert needle in out
    assert "0.25" in out  # pitch effort limit [N m]


def test_check_reduced_model_and_arguments(capsys):
    code, out, _ = run(capsys, "check", "lapgrasp", "--joints", "wrist_pitch", "wrist_yaw", "--arg", "L1=0.27")
    assert code == 0
    assert "actuated joints (2 of 5 dof" in out
    assert "roll " not in out.split("body masses")[0]


def test_console_script_exits_zero_on_the_grasper():
    exe = Path(sys.executable).with_name("lapgrasp")
    proc = subprocess.run([str(exe), "check", str(GRASPER_XACRO), "--samples", "8"], capture_output=True,
                          text=True, timeout=120, env=os.environ.copy())
    assert proc.returncode == 0, proc.stderr
    assert "alpha1" in proc.stdout


BAD_URDF = {
    "malformed.urdf": "<robot name='x'><link name='a'></robot>",
    "negmass.urdf": "<robot name='x'><link name='a'><inertial><mass value='-1'/>"
                    "<inertia ixx='1' iyy='1' izz='1' ixy='0' ixz='0' iyz='0'/></inertial></link></robot>",
    "notpd.urdf": "<robot name='x'><link name='a'><inertial><mass value='1'/>"
                  "<inertia ixx='1' iyy='-1' izz='1' ixy='0' ixz='0' iyz='0'/></inertial></link></robot>",
    "triangle.urdf": "<robot name='x'><link name='a'><inertial><mass value='1'/>"
                     "<inertia ixx='1' iyy='1' izz='3' ixy='0' ixz='0' iyz='0'/></inertial></link></robot>",
    "limits.urdf": "<robot name='x'><link name='a'/><link name='b'/><joint name='j' type='revolute'>"
                   "<parent link='a'/><child link='b'/><limit lower='2' upper='1' effort='1' velocity='1'/>"
                   "</joint></robot>",
    "lolz.urdf": '<?xml version="1.0"?><!DOCTYPE r [<!ENTITY a "aaaaaaaaaa"><!ENTITY b "&a;&a;&a;&a;">]>'
                 "<robot name='&b;'/>",
}


@pytest.mark.parametrize("argv, needle", [
    (["check", "missing.urdf"], "no such file"),
    (["check", "{tmp}/malformed.urdf"], "malformed XML"),
    (["check", "{tmp}/negmass.urdf"], "non-positive mass"),
    (["check", "{tmp}/notpd.urdf"], "not positive definite"),
    (["check", "{tmp}/triangle.urdf"], "triangle inequality"),
    (["check", "{tmp}/limits.urdf"], "lower limit 2 above its upper limit 1"),
    (["check", "{tmp}/lolz.urdf"], "entity declarations are not allowed"),
    (["check", str(GRASPER_XACRO), "--arg", "nope=1"], "unknown xacro argument 'nope'"),
    (["check", str(GRASPER_XACRO), "--arg", "L1"], "is not NAME=VALUE"),
    (["check", str(GRASPER_XACRO), "--joints", "wrist"], "unknown joint 'wrist'"),
    (["check", "example-robot-data:nope"], "unknown example-robot-data robot"),
    (["urdf", str(GRASPER_XACRO), "--arg", "nope=1", "-o", "{tmp}/out.urdf"], "unknown xacro argument"),
    (["urdf", str(GRASPER_XACRO), "--arg", "steel_density=-8000", "-o", "{tmp}/out.urdf"], "non-positive mass"),
    (["urdf", "{tmp}/limits.urdf", "-o", "{tmp}/out.urdf"], "lower limit"),
    (["urdf", str(REPO / "urdf" / "nope.xacro"), "-o", "{tmp}/out.urdf"], "no such file"),
])
def test_bad_input_is_one_line_nonzero_and_writes_nothing(capsys, tmp_path, argv, needle):
    for name, text in BAD_URDF.items():
        (tmp_path / name).write_text(text)
    previous = "<robot name='kept'/>\n"
    (tmp_path / "out.urdf").write_text(previous)
    before = sorted(p.name for p in tmp_path.iterdir())
    code, out, err = run(capsys, *[a.format(tmp=tmp_path) for a in argv])
    assert code == 2
    assert out == ""
    assert err.count("\n") == 1 and needle in err and "Traceback" not in err
    assert sorted(p.name for p in tmp_path.iterdir()) == before
    assert (tmp_path / "out.urdf").read_text() == previous


def test_urdf_writes_the_rendered_description(capsys, tmp_path):
    target = tmp_path / "deep" / "lapgrasp.urdf"
    code, out, _ = run(capsys, "urdf", str(GRASPER_XACRO), "--arg", "L1=0.3", "-o", str(target))
    assert code == 0 and f"wrote {target}" in out
    text = target.read_text()
    assert "<robot" in text and "xacro:" not in text
    assert [p.name for p in target.parent.iterdir()] == ["lapgrasp.urdf"]  # no temporaries left


def test_demo_prints_the_summary_and_writes_the_paper(capsys, tmp_path):
    code, out, _ = run(capsys, "demo", "--out", str(tmp_path))
    assert code == 0
    assert "robot 'lapgrasp'" in out and "alpha1" in out
    assert "FAILS" not in out and out.count("[holds]") == 6
    for name in ("fig6.png", "fig7.png", "fig8.png", "fig9.png", "fig7.csv", "metrics.md"):
        assert (tmp_path / "paper" / name).is_file()


def test_simulate_writes_figure_csv_and_metrics(capsys, tmp_path):
    code, out, _ = run(capsys, "simulate", "grasper-tremor", "--out", str(tmp_path))
    assert code == 0
    import pandas as pd

    df = pd.read_csv(tmp_path / "grasper-tremor.csv")
    assert {"t", "q_wrist_pitch", "q_ref_wrist_pitch", "e_wrist_pitch", "tau_wrist_yaw", "d_wrist_yaw"} <= set(df)
    # the 8-12 Hz tremor torque of 0.02 N m moves the wrist at its own frequency, attenuated (tests/test_tremor.py)
    e = df["e_wrist_pitch"].to_numpy()
    f = np.fft.rfftfreq(e.size, df["t"].iloc[1] - df["t"].iloc[0])
    assert 8.0 <= f[np.argmax(np.abs(np.fft.rfft(e - e.mean())))] <= 12.0  # [Hz]
    assert 0.01 < df["d_wrist_pitch"].abs().max() <= 0.03 and np.sqrt(np.mean(e**2)) < 0.03  # [N m], [rad]
    assert "| grasper-tremor |" in (tmp_path / "grasper-tremor.md").read_text()
    assert (tmp_path / "grasper-tremor.png").stat().st_size > 10_000


def test_simulate_rejects_a_bad_scenario_before_writing(capsys, tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('duration = 1.0\ndt = 0.0\n[robot]\nsource = "section5_two_link"\n'
                   '[controller]\ntype = "computed-torque"\nkp = 1\nkd = 1\n[reference]\ntype = "constant"\n')
    out_dir = tmp_path / "out"
    code, out, err = run(capsys, "simulate", str(bad), "--out", str(out_dir))
    assert code == 2 and "dt must be > 0" in err and err.count("\n") == 1
    assert not out_dir.exists()


def test_an_error_raised_while_stopping_for_ctrl_c_still_exits_130(capsys, monkeypatch):
    """A Dask connection that closes while a sweep stops for Ctrl-C raises an OSError: still an interruption."""
    import lapgrasp.cli as cli

    def stopping(ns):
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt:
            raise OSError("Stream is closed") from None

    monkeypatch.setattr(cli, "cmd_check", stopping)
    assert main(["check", "lapgrasp"]) == 130
    assert capsys.readouterr().err == "lapgrasp check: interrupted\n"
    monkeypatch.setattr(cli, "cmd_check", lambda ns: (_ for _ in ()).throw(OSError(28, "No space left on device")))
    assert main(["check", "lapgrasp"]) == 2
    assert "No space left on device" in capsys.readouterr().err


def test_every_subcommand_describes_itself_with_an_example_that_parses(tmp_path, capsys):
    """`lapgrasp CMD --help` has a description and an example; the example is a valid command line, and the
    urdf one renders (its xacro argument exists)."""
    import shlex

    from lapgrasp.cli import EXAMPLES, build_parser

    parser = build_parser()
    action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    assert set(EXAMPLES) == set(action.choices)
    for name, sub in action.choices.items():
        text = sub.format_help()
        assert sub.description and sub.description.endswith("."), name
        assert f"example:\n  {EXAMPLES[name]}" in text, name
        argv = shlex.split(EXAMPLES[name])
        assert argv[:2] == ["lapgrasp", name]
        parser.parse_args(argv[1:])  # argparse accepts it
    assert "``" not in parser.format_help()  # plain text, not RST
    urdf = shlex.split(EXAMPLES["urdf"])[1:]
    urdf[urdf.index("-o") + 1] = str(tmp_path / "g.urdf")
    urdf[1] = str(Path(__file__).resolve().parents[1] / urdf[1])
    assert main(urdf) == 0 and (tmp_path / "g.urdf").is_file()


def test_simulate_prints_the_metrics_table(tmp_path, capsys):
    assert main(["simulate", "paper-fig6", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "| run | controller | RMS error [rad]" in out and "| paper-fig6 |" in out
    assert out.count("wrote ") == 4


def test_simulate_saves_at_a_record_rate_and_refuses_one_off_the_step(tmp_path, capsys):
    """paper-fig6 (1 ms, 2 joints) is saved at the default record rate, every step with --full-rate."""
    import json

    from lapgrasp.results import record_every
    from lapgrasp.scenarios import load_scenario

    scenario = load_scenario("paper-fig6")
    samples = round(scenario.duration / scenario.dt) + 1
    every = record_every(samples, 2, scenario.dt)
    assert every > 1  # the default does decimate this run: the check below is not of a full-rate file

    assert main(["simulate", "paper-fig6", "--out", str(tmp_path / "a"), "--record-dt", "0.0015"]) == 2
    assert "record_dt = 0.0015 s must be a whole multiple of the run's dt = 0.001 s" in capsys.readouterr().err
    assert not (tmp_path / "a").exists() or not any((tmp_path / "a").iterdir())  # refused before the run
    assert main(["simulate", "paper-fig6", "--out", str(tmp_path / "b")]) == 0
    assert main(["simulate", "paper-fig6", "--out", str(tmp_path / "c"), "--full-rate"]) == 0
    sidecar = json.loads((tmp_path / "b" / "paper-fig6.json").read_text())
    assert sidecar["dt"] == pytest.approx(every * 1e-3, rel=1e-12) and sidecar["simulation_dt"] == 0.001
    rows = [len((tmp_path / d / "paper-fig6.csv").read_text().splitlines()) - 1 for d in "bc"]
    assert rows == [-(-samples // every), samples]
    assert (tmp_path / "b" / "paper-fig6.csv").stat().st_size < 2.5e6
    assert "simulation_dt" not in json.loads((tmp_path / "c" / "paper-fig6.json").read_text())


def test_view_names_the_file_it_was_given(tmp_path, capsys):
    missing = tmp_path / "nothere.csv"
    assert main(["view", str(missing), "--html", str(tmp_path / "x.html")]) == 2
    assert capsys.readouterr().err.startswith(f"lapgrasp view: error: {missing}: no such file;")
    lonely = tmp_path / "lonely.csv"
    lonely.write_text("t\n0\n")
    assert main(["view", str(lonely), "--html", str(tmp_path / "x.html")]) == 2
    assert f"{lonely}: its sidecar lonely.json is missing;" in capsys.readouterr().err
