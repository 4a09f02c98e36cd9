"""A misspelt robot or scenario name: the refusal suggests the closest names and lists the aliases that work."""

from __future__ import annotations

import pytest

import lapgrasp
from lapgrasp.cli import main
from lapgrasp.description import close_names, did_you_mean, example_robot_aliases, resolve_example_robot
from lapgrasp.exceptions import NameNotFound


def _one_line_error(capsys, argv) -> str:
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    return err


def test_did_you_mean_says_the_closest_names_first():
    assert close_names("ur55", ["ur5_robot", "ur5", "panda", "ur3"]) == ["ur5"]
    assert did_you_mean([]) == ""
    assert did_you_mean(["a"]) == "did you mean 'a'?"
    assert did_you_mean(["a", "b", "c"]) == "did you mean 'a', 'b' or 'c'?"


def test_an_unknown_example_robot_suggests_the_alias_that_works(capsys):
    assert example_robot_aliases()["ur5"] == "ur5_robot"
    assert resolve_example_robot("ur5") == resolve_example_robot("ur5_robot")
    with pytest.raises(NameNotFound) as info:
        resolve_example_robot("ur55")
    assert info.value.name == "ur55" and "ur5_robot" in info.value.valid
    err = _one_line_error(capsys, ["check", "example-robot-data:ur55"])
    assert "unknown example-robot-data robot 'ur55' (did you mean 'ur5'?); valid names: " in err
    assert "ur5_robot (or ur5)" in err and "ur10_robot (or ur10)" in err  # every alias, beside its robot
    err = _one_line_error(capsys, ["check", "example-robot-data:zzzzzz"])
    assert "did you mean" not in err and "valid names: " in err  # nothing close: nothing suggested


def test_an_unknown_shipped_or_bare_robot_name_suggests_what_exists(capsys):
    err = _one_line_error(capsys, ["check", "lapgrasp_x"])
    assert "lapgrasp_x: no such file (did you mean 'lapgrasp' or 'panda_lapgrasp'?); give a .urdf" in err
    err = _one_line_error(capsys, ["check", "ur5"])  # example-robot-data's, without its prefix
    assert "(did you mean 'example-robot-data:ur5'?)" in err
    with pytest.raises(lapgrasp.DescriptionNotFound, match=r"section5_two_lnk: no such file \(did you mean "
                                                           r"'section5_two_link'\?\)"):
        lapgrasp.load_robot("section5_two_lnk")


def test_an_unknown_scenario_name_suggests_the_shipped_ones(capsys, tmp_path):
    err = _one_line_error(capsys, ["simulate", "grasper-tremorr", "--out", str(tmp_path / "out")])
    assert "grasper-tremorr: no such scenario file or shipped scenario (did you mean 'grasper-tremor'" in err
    assert "; shipped: " in err and not (tmp_path / "out").exists()
    with pytest.raises(lapgrasp.ScenarioError, match=r"\(did you mean 'paper-fig7'"):
        lapgrasp.load_scenario("paper_fig7.toml")  # a file that is not there: its stem is the name meant
    with pytest.raises(lapgrasp.ScenarioError) as info:
        lapgrasp.load_scenario("qqqqqq")
    assert "did you mean" not in str(info.value)
