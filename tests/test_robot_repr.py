"""``repr(robot)``: a few lines that say which robot it is, not every Pinocchio object it holds."""

from __future__ import annotations

import pytest
from conftest import REPO

import lapgrasp
from lapgrasp.description import builtin_descriptions


@pytest.mark.parametrize("name", sorted(builtin_descriptions()))
def test_the_repr_of_a_shipped_robot_is_at_most_ten_lines(name):
    robot = lapgrasp.load_robot(name)
    text = repr(robot)
    assert len(text.splitlines()) <= 10, text
    assert text.startswith(f"Robot({robot.name!r}, source={name!r}, dof={robot.nv} of {robot.nv}")
    assert f"{robot.total_mass:.4g} kg" in text


def test_many_joints_are_abbreviated_and_locked_ones_named(wrist):
    panda = lapgrasp.load_robot(REPO / "urdf" / "panda_lapgrasp.urdf.xacro")
    assert panda.nv >= 11
    text = repr(panda)
    assert len(text.splitlines()) <= 10 and len(text) < 600, text
    assert "panda_joint1" in text and "jaw" in text and f"({panda.nv - 7} more)" in text
    assert "panda_joint6" not in text  # between the first five and the last two
    text = repr(wrist)
    assert "dof=2 of 5" in text and "joints: wrist_pitch, wrist_yaw" in text
    assert "locked: roll, spring_elongation, jaw" in text
