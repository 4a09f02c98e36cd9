"""``--package-dir``: the folder a ``package://`` mesh URI resolves in, for every command that loads a robot."""

from __future__ import annotations

import os

import pytest

import lapgrasp
from lapgrasp.cli import PACKAGE_DIR_COMMANDS, build_parser, main

STL = """solid block
facet normal 0 0 -1
 outer loop
  vertex 0 0 0
  vertex 0.01 0 0
  vertex 0 0.01 0
 endloop
endfacet
facet normal 1 1 1
 outer loop
  vertex 0.01 0 0
  vertex 0 0 0.01
  vertex 0 0.01 0
 endloop
endfacet
endsolid block
"""

URDF = """<?xml version="1.0"?>
<robot name="meshed">
  <link name="base_link"/>
  <link name="arm">
    <inertial><origin xyz="0 0 0.1"/><mass value="1.0"/>
      <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>
    <visual><geometry><mesh filename="package://meshpkg/meshes/block.stl"/></geometry></visual>
  </link>
  <link name="tip"/>
  <joint name="j" type="revolute"><parent link="base_link"/><child link="arm"/><axis xyz="0 0 1"/>
    <limit lower="-1" upper="1" effort="10" velocity="10"/></joint>
  <joint name="tip_joint" type="fixed"><parent link="arm"/><child link="tip"/><origin xyz="0 0 0.2"/></joint>
</robot>
"""


@pytest.fixture
def meshed(tmp_path, monkeypatch):
    """A URDF whose mesh is ``package://meshpkg/...``, the package in a folder of its own, and a scenario of it."""
    monkeypatch.delenv("ROS_PACKAGE_PATH", raising=False)
    packages = tmp_path / "packages"
    (packages / "meshpkg" / "meshes").mkdir(parents=True)
    (packages / "meshpkg" / "meshes" / "block.stl").write_text(STL)
    (tmp_path / "robot").mkdir()
    urdf = tmp_path / "robot" / "meshed.urdf"
    urdf.write_text(URDF)
    scenario = tmp_path / "robot" / "meshed.toml"
    scenario.write_text(f'name = "meshed"\nduration = 0.02\ndt = 0.001\nbackend = "reference"\n'
                        f'[robot]\nsource = "{urdf}"\n'
                        '[controller]\ntype = "computed-torque"\nkp = 100.0\nkd = 20.0\n'
                        '[reference]\ntype = "constant"\nq = 0.1\n')
    return urdf, packages, scenario


def _refusal(capsys) -> str:
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    return err


def test_every_command_that_loads_a_robot_of_a_file_takes_it():
    parser = build_parser()
    action = next(a for a in parser._actions if a.dest == "command")
    for name, sub in action.choices.items():
        flags = {s for a in sub._actions for s in a.option_strings}
        assert ("--package-dir" in flags) == (name in PACKAGE_DIR_COMMANDS), name


def test_a_package_mesh_resolves_through_package_dir(meshed, capsys):
    urdf, packages, _ = meshed
    assert main(["check", str(urdf), "--samples", "4"]) == 2
    err = _refusal(capsys)
    assert "package://meshpkg/meshes/block.stl" in err and "--package-dir FOLDER" in err
    assert "package_dirs" not in err and "load_robot(" not in err  # the command line's words, not the library's
    assert main(["check", str(urdf), "--samples", "4", "--package-dir", str(packages)]) == 0
    assert "robot 'meshed'" in capsys.readouterr().out
    robot = lapgrasp.load_robot(urdf, package_dirs=[packages])
    assert robot.visual_model.geometryObjects[0].meshPath == str(packages / "meshpkg" / "meshes" / "block.stl")


def test_a_scenario_and_its_saved_run_find_the_package_too(meshed, tmp_path, capsys):
    _, packages, scenario = meshed
    out = tmp_path / "out"
    assert main(["simulate", str(scenario), "--out", str(out)]) == 2
    assert "--package-dir FOLDER" in _refusal(capsys) and not out.exists()
    assert main(["simulate", str(scenario), "--out", str(out), "--package-dir", str(packages)]) == 0
    assert (out / "meshed.csv").is_file()
    assert "ROS_PACKAGE_PATH" not in os.environ  # the command's search ends with it
    html = tmp_path / "replay.html"
    assert main(["view", str(out / "meshed.csv"), "--html", str(html)]) == 2  # the run's robot needs it again
    assert "--package-dir FOLDER" in _refusal(capsys)
    assert main(["view", str(out / "meshed.csv"), "--html", str(html), "--package-dir", str(packages)]) == 0
    assert html.stat().st_size > 1000


def test_a_package_dir_that_is_no_folder_is_refused_before_anything_runs(meshed, tmp_path, capsys):
    urdf, _, scenario = meshed
    for bad in ("", str(tmp_path / "nowhere"), str(urdf)):
        assert main(["simulate", str(scenario), "--out", str(tmp_path / "out"), "--package-dir", bad]) == 2
        assert "--package-dir" in _refusal(capsys)
        assert not (tmp_path / "out").exists()
