"""The Panda carrying the grasper (urdf/panda_lapgrasp.urdf.xacro), and lapgrasp's remove_subtree."""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from conftest import GRASPER_XACRO, REPO

import lapgrasp
from lapgrasp.cli import main
from lapgrasp.description import (
    LAPGRASP_NS,
    find_description,
    remove_subtrees,
    render_xacro,
    rendered_urdf,
    resolve_example_robot,
    xacro_arguments,
)
from lapgrasp.exceptions import DescriptionError

PANDA_XACRO = REPO / "urdf" / "panda_lapgrasp.urdf.xacro"
ARM = [f"panda_joint{i}" for i in range(1, 8)]
GRASPER = ["roll", "wrist_pitch", "wrist_yaw", "jaw"]
HAND = {"panda_hand", "panda_hand_tcp", "panda_leftfinger", "panda_rightfinger"}


@pytest.fixture(scope="module")
def arm() -> lapgrasp.Robot:
    """Every joint free (spring_elongation too, as for the grasper alone)."""
    return lapgrasp.load_robot(PANDA_XACRO)


@pytest.fixture(scope="module")
def tool() -> lapgrasp.Robot:
    return lapgrasp.load_robot(GRASPER_XACRO)


def _configuration(robot: lapgrasp.Robot, values: dict[str, float]) -> np.ndarray:
    q = robot.neutral()
    for name, value in values.items():
        q[robot.joint(name).idx_q] = value
    return q


def _random_within_limits(robot: lapgrasp.Robot, names: list[str], rng: np.random.Generator) -> dict[str, float]:
    return {n: float(rng.uniform(robot.joint(n).lower, robot.joint(n).upper)) for n in names}


def test_the_hand_and_fingers_are_gone_and_the_grasper_is_mounted():
    root = ET.fromstring(rendered_urdf(PANDA_XACRO).read_text(encoding="utf-8"))
    links = {el.get("name") for el in root.iter("link")}
    joints = {el.get("name"): el for el in root.iter("joint")}
    assert not links & HAND
    assert not [n for n in links | set(joints) if "finger" in n or "hand" in n]
    assert {"panda_link8", "base_link", "housing", "shaft", "tip", "jaw_1", "jaw_2"} <= links
    assert {"roll", "wrist_pitch", "wrist_yaw", "spring_elongation", "jaw", "jaw_mimic"} <= set(joints)
    mount = joints["flange_to_grasper"]
    assert (mount.get("type"), mount.find("parent").get("link"), mount.find("child").get("link")) == \
        ("fixed", "panda_link8", "base_link")
    assert not [el for el in root.iter() if el.tag.startswith(f"{{{LAPGRASP_NS}}}")]  # the request went too
    assert [tr.get("name") for tr in root.iter("transmission")] == [f"{j}_transmission" for j in GRASPER]


def test_the_model_has_the_arm_and_the_grasper_joints_in_order(arm):
    assert arm.joint_names == ARM + ["roll", "wrist_pitch", "wrist_yaw", "spring_elongation", "jaw"]
    assert arm.nv == 12 and arm.has_mimic_joints  # jaw_mimic follows jaw
    assert arm.full_model.existJointName("jaw_mimic")
    for frame in ("tip", "shaft", "wrist_pitch", "panda_link8", "base_link"):
        assert arm.model.existFrame(frame), frame
    eleven = lapgrasp.load_robot(PANDA_XACRO, joints=ARM + GRASPER)  # spring_elongation locked
    assert eleven.nv == 11 and eleven.joint_names == ARM + GRASPER
    assert eleven.has_mimic_joints


def test_the_tip_is_the_flange_times_the_mount_times_the_grasper_chain(arm, tool):
    rng = np.random.default_rng(12)
    mount = pin.SE3(pin.rpy.rpyToMatrix(np.pi, 0.0, -np.pi / 4), np.zeros(3))
    for _ in range(3):
        tool_values = _random_within_limits(tool, tool.joint_names, rng)
        q = _configuration(arm, {**_random_within_limits(arm, ARM, rng), **tool_values})
        qt = _configuration(tool, tool_values)
        pin.framesForwardKinematics(arm.model, arm.data, q)
        pin.framesForwardKinematics(tool.model, tool.data, qt)
        flange = arm.data.oMf[arm.frame_id("panda_link8")]
        base = arm.data.oMf[arm.frame_id("base_link")]
        chain = tool.data.oMf[tool.frame_id("base_link")].actInv(tool.data.oMf[tool.frame_id("tip")])
        tip = arm.data.oMf[arm.frame_id("tip")]
        np.testing.assert_allclose((flange * mount).homogeneous, base.homogeneous, atol=1e-12)
        np.testing.assert_allclose(base.actInv(tip).homogeneous, chain.homogeneous, atol=1e-12)
        np.testing.assert_allclose((flange * mount * chain).homogeneous, tip.homogeneous, atol=1e-12)


def test_the_shaft_points_out_of_the_flange_as_the_hand_was_turned(arm):
    pin.framesForwardKinematics(arm.model, arm.data, arm.neutral())
    flange = arm.data.oMf[arm.frame_id("panda_link8")]
    housing = flange.actInv(arm.data.oMf[arm.frame_id("housing")])
    shaft = flange.actInv(arm.data.oMf[arm.frame_id("shaft")])
    tip = flange.actInv(arm.data.oMf[arm.frame_id("tip")])
    np.testing.assert_allclose(housing.rotation, pin.rpy.rpyToMatrix(0.0, 0.0, -np.pi / 4), atol=1e-15)
    np.testing.assert_allclose(shaft.translation, [0.0, 0.0, 0.100], atol=1e-15)  # housing_length
    assert tip.translation[2] > 0.45 and np.linalg.norm(tip.translation[:2]) < 1e-12  # along +z of the flange


def test_grasper_arguments_are_set_through_the_including_file():
    declared = xacro_arguments(PANDA_XACRO)
    assert set(xacro_arguments(GRASPER_XACRO)) <= set(declared)
    root = ET.fromstring(render_xacro(PANDA_XACRO, {"L1": 0.3}))
    shaft = next(el for el in root.iter("link") if el.get("name") == "shaft")
    assert float(shaft.find("collision/geometry/cylinder").get("length")) == pytest.approx(0.3, abs=1e-15)
    with pytest.raises(DescriptionError, match="unknown xacro argument 'L9'"):
        render_xacro(PANDA_XACRO, {"L9": 0.3})


def test_the_cache_manifest_lists_the_installed_panda_urdf():
    urdf = rendered_urdf(PANDA_XACRO)
    files = json.loads(urdf.with_suffix(".deps.json").read_text(encoding="utf-8"))["files"]
    assert str(resolve_example_robot("panda").resolve()) in files
    assert {str(PANDA_XACRO.resolve()), str(GRASPER_XACRO.resolve())} <= set(files)


def test_the_arm_meshes_resolve_to_files(arm):
    desc = find_description(PANDA_XACRO)
    meshes = [el.get("filename") for el in ET.fromstring(desc.urdf_path.read_text(encoding="utf-8")).iter("mesh")]
    assert len(meshes) == 16 and all(m.startswith("file://") for m in meshes)  # links 0..7, visual + collision
    paths = {g.meshPath for g in arm.visual_model.geometryObjects if g.meshPath.endswith(".dae")}
    assert len(paths) == 8
    assert all(Path(p).is_file() for p in paths)


def test_check_names_the_builtin_and_lists_every_joint(capsys):
    assert main(["check", "panda_lapgrasp", "--samples", "4"]) == 0
    out = capsys.readouterr().out
    assert "actuated joints (12 of 12 dof" in out
    for name in ARM + GRASPER + ["jaw_mimic"]:
        assert f"  {name} " in out, name
    # the arm's 7 and the grasper's 4 servos; the spring's constant length; the jaw's mimic
    assert "11 moving joints = 7 + 4 with a transmission (roll, wrist_pitch, wrist_yaw, jaw)" in out
    assert "lock it by listing the others as joints): spring_elongation" in out
    assert "mimic: jaw_mimic = -1 x jaw + 0" in out


# -- remove_subtree ----------------------------------------------------------------

TREE = f"""<?xml version="1.0"?>
<robot name="t" xmlns:lapgrasp="{LAPGRASP_NS}">
  <link name="a"/><link name="b"/><link name="c"/><link name="d"/><link name="e"/>
  <joint name="ab" type="revolute"><parent link="a"/><child link="b"/><axis xyz="0 0 1"/>
    <limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
  <joint name="bc" type="revolute"><parent link="b"/><child link="c"/><axis xyz="0 0 1"/>
    <limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
  <joint name="cd" type="revolute"><parent link="c"/><child link="d"/><axis xyz="0 0 1"/>
    <limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
  <joint name="be" type="fixed"><parent link="b"/><child link="e"/></joint>
  <transmission name="t_ab"><joint name="ab"/></transmission>
  <transmission name="t_cd"><joint name="cd"/></transmission>
  {{requests}}
</robot>
"""


def _names(text: str, tag: str) -> list[str]:
    return [el.get("name") for el in ET.fromstring(text).findall(tag)]


def test_remove_subtree_removes_the_link_below_it_their_joints_and_transmissions():
    out = remove_subtrees(TREE.format(requests='<lapgrasp:remove_subtree link="c"/>'), "tree")
    assert _names(out, "link") == ["a", "b", "e"]
    assert _names(out, "joint") == ["ab", "be"]
    assert _names(out, "transmission") == ["t_ab"]
    assert LAPGRASP_NS not in out
    nested = remove_subtrees(TREE.format(requests='<lapgrasp:remove_subtree link="d"/>'
                                                  '<lapgrasp:remove_subtree link="b"/>'), "tree")
    assert _names(nested, "link") == ["a"] and _names(nested, "joint") == []


@pytest.mark.parametrize(("request_xml", "match"), [
    ('<lapgrasp:remove_subtree link="no_such_link"/>', "no link 'no_such_link'"),
    ('<lapgrasp:remove_subtree link="a"/>', "'a' is the root link"),
    ('<lapgrasp:remove_subtree name="c"/>', 'one attribute, link="LINK"'),
    ('<lapgrasp:remove_branch link="c"/>', "not a lapgrasp element"),
    ('<lapgrasp:remove_subtree link="d"/><joint name="m" type="revolute"><parent link="a"/><child link="f"/>'
     '<axis xyz="0 0 1"/><mimic joint="cd"/></joint><link name="f"/>', "'m' mimics 'cd'"),
])
def test_remove_subtree_refuses_what_it_cannot_do(request_xml, match):
    with pytest.raises(DescriptionError, match=match):
        remove_subtrees(TREE.format(requests=request_xml), "tree")


def test_an_unknown_link_is_refused_when_rendering_a_xacro(tmp_path):
    path = tmp_path / "bad.urdf.xacro"
    path.write_text(f'<robot name="x" xmlns:xacro="http://www.ros.org/wiki/xacro" xmlns:lapgrasp="{LAPGRASP_NS}">'
                    '<link name="a"/><lapgrasp:remove_subtree link="panda_hnad"/></robot>')
    with pytest.raises(DescriptionError, match="panda_hnad") as e:
        render_xacro(path)
    assert "bad.urdf.xacro" in str(e.value)


def test_a_urdf_holding_lapgrasp_elements_is_refused(tmp_path):
    path = tmp_path / "plain.urdf"
    path.write_text(TREE.format(requests='<lapgrasp:remove_subtree link="c"/>'))
    with pytest.raises(DescriptionError, match="only when lapgrasp renders a .xacro"):
        find_description(path)
