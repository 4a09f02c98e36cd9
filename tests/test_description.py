"""Descriptions: the xacro's inertials against the formulas of its shapes,
rendering, caching, and rejection of bad documents."""

from __future__ import annotations

import math
import time
import tracemalloc
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
from conftest import GRASPER_XACRO, SECTION5_XACRO

import lapgrasp
from lapgrasp.description import (
    cache_dir,
    example_robot_data_robots,
    find_description,
    render_xacro,
    rendered_urdf,
    validate_urdf_text,
    xacro_arguments,
)


def _inertials(urdf_text: str) -> dict[str, tuple[float, np.ndarray, np.ndarray]]:
    """link name -> (mass, COM xyz, 3x3 inertia at the COM) from URDF text."""
    out = {}
    for link in ET.fromstring(urdf_text).iter("link"):
        inertial = link.find("inertial")
        if inertial is None:
            continue
        m = float(inertial.find("mass").get("value"))
        xyz = np.array([float(x) for x in inertial.find("origin").get("xyz").split()])
        i = {k: float(v) for k, v in inertial.find("inertia").attrib.items()}
        inertia = np.array([[i["ixx"], i["ixy"], i["ixz"]], [i["ixy"], i["iyy"], i["iyz"]],
                            [i["ixz"], i["iyz"], i["izz"]]])
        out[link.get("name")] = (m, xyz, inertia)
    return out


def _tube(rho, r_out, r_in, length):
    """Mass and (transverse, axial) moments of a hollow cylinder about its COM."""
    m = rho * math.pi * (r_out**2 - r_in**2) * length
    return m, m * (3 * (r_out**2 + r_in**2) + length**2) / 12, m * (r_out**2 + r_in**2) / 2


@pytest.mark.parametrize("args", [{}, {"L1": "0.27", "steel_density": "7900", "shaft_inner_diameter": "0.005",
                                       "jaw_length": "0.012", "spring_fill": "0.3"}])
def test_grasper_inertials_equal_shape_formulas(args):
    defaults = {k: v for k, v in xacro_arguments(GRASPER_XACRO).items()}
    p = {k: float(args.get(k, defaults[k])) for k in ("L1", "L2", "steel_density", "shaft_outer_diameter",
                                                     "shaft_inner_diameter", "coating_thickness", "coating_density",
                                                     "housing_radius", "housing_length", "housing_density",
                                                     "spring_fill", "pitch_yaw_spacing", "clevis_thickness",
                                                     "jaw_length", "jaw_width", "jaw_thickness")}
    ro, ri = p["shaft_outer_diameter"] / 2, p["shaft_inner_diameter"] / 2
    rc = ro + p["coating_thickness"]
    rho = p["steel_density"]
    expected = {
        "housing": _tube(p["housing_density"], p["housing_radius"], 0.0, p["housing_length"]),
        "shaft": _tube(rho, ro, ri, p["L1"]),
        "shaft_coating": _tube(p["coating_density"], rc, ro, p["L1"]),
        "spring": _tube(rho * p["spring_fill"], ro, ri, p["L2"]),
        "pitch_link": _tube(rho, ro, ri, p["pitch_yaw_spacing"]),
        "gripper": _tube(rho, ro, 0.0, p["clevis_thickness"]),
    }
    got = _inertials(render_xacro(GRASPER_XACRO, args))
    for name, (m, it, ia) in expected.items():
        gm, _, gi = got[name]
        assert gm == pytest.approx(m, rel=1e-12), name
        np.testing.assert_allclose(np.diag(gi), [it, it, ia], rtol=1e-12, err_msg=name)
        np.testing.assert_allclose(gi - np.diag(np.diag(gi)), 0.0, atol=0.0, err_msg=name)
    lj, wj, hj = p["jaw_length"], p["jaw_width"], p["jaw_thickness"]
    mj = rho * lj * wj * hj
    for jaw, side in (("jaw_1", 1), ("jaw_2", -1)):
        gm, com, gi = got[jaw]
        assert gm == pytest.approx(mj, rel=1e-12)
        np.testing.assert_allclose(com, [side * hj / 2, 0, lj / 2], rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(np.diag(gi), [mj * (wj**2 + lj**2) / 12, mj * (hj**2 + lj**2) / 12,
                                                 mj * (hj**2 + wj**2) / 12], rtol=1e-12)


def test_grasper_defaults_match_domain_estimates():
    # DOMAIN.md's estimates for an 8 mm tool: housing 0.28 kg, shaft 61.6 g,
    # coating 2.4 g, pitch link 1.2-2 g, jaw 0.36 g each.
    got = _inertials(render_xacro(GRASPER_XACRO))
    assert got["housing"][0] == pytest.approx(0.28, rel=0.005)
    assert got["shaft"][0] == pytest.approx(0.0616, rel=0.005)
    assert got["shaft_coating"][0] == pytest.approx(0.0024, rel=0.02)
    assert 0.0012 <= got["pitch_link"][0] <= 0.002
    assert got["jaw_1"][0] == pytest.approx(0.00036, rel=0.01)


def test_rendering_is_cached_and_keyed_on_arguments():
    a = rendered_urdf(GRASPER_XACRO)
    b = rendered_urdf(GRASPER_XACRO)
    c = rendered_urdf(GRASPER_XACRO, {"L1": 0.3})
    assert a == b and a != c
    assert a.parent == cache_dir()
    mtime = a.stat().st_mtime_ns
    assert rendered_urdf(GRASPER_XACRO) == a and a.stat().st_mtime_ns == mtime  # not rendered again
    assert not list(cache_dir().glob(".*.tmp*"))  # no leftover temporaries


def test_atomic_writes_get_the_mode_of_a_plain_write(tmp_path):
    import os

    from lapgrasp.description import atomic_write_text

    plain = tmp_path / "plain.txt"
    plain.write_text("x")
    atomic_write_text(tmp_path / "atomic.txt", "x")
    assert os.stat(tmp_path / "atomic.txt").st_mode & 0o777 == os.stat(plain).st_mode & 0o777


def test_cache_key_follows_file_contents(tmp_path):
    src = tmp_path / "arm.urdf.xacro"
    src.write_text(SECTION5_XACRO.read_text())
    first = rendered_urdf(src)
    src.write_text(SECTION5_XACRO.read_text().replace('name="m1" default="1.0"', 'name="m1" default="2.0"'))
    second = rendered_urdf(src)
    assert first != second
    assert _inertials(second.read_text())["link1"][0] == 2.0


def test_example_robot_data_is_found_through_the_distribution():
    robots = example_robot_data_robots()
    for stem in ("ur5_robot", "panda", "double_pendulum"):
        assert robots[stem].is_file()
    desc = find_description("example-robot-data:ur5")
    assert desc.urdf_path.name == "ur5_robot.urdf"
    assert (desc.package_dirs[0] / "example-robot-data").is_dir()


# -- rejected inputs -----------------------------------------------------------

ROBOT = """<?xml version="1.0"?>
<robot name="r">
  <link name="a"><inertial><mass value="{mass}"/>
    <inertia ixx="{ixx}" ixy="0" ixz="0" iyy="{iyy}" iyz="0" izz="{izz}"/></inertial></link>
  <link name="b"/>
  <joint name="j" type="revolute"><parent link="a"/><child link="b"/><axis xyz="0 0 1"/>
    <limit lower="{lower}" upper="{upper}" effort="1" velocity="1"/></joint>
</robot>
"""


def _robot(tmp_path: Path, **kw) -> Path:
    values = {"mass": 1.0, "ixx": 1.0, "iyy": 1.0, "izz": 1.0, "lower": -1.0, "upper": 1.0} | kw
    path = tmp_path / "r.urdf"
    path.write_text(ROBOT.format(**values))
    return path


def test_a_valid_hand_written_urdf_loads(tmp_path):
    robot = lapgrasp.load_robot(_robot(tmp_path))
    assert robot.joint_names == ["j"]


@pytest.mark.parametrize("kw, needle", [
    ({"mass": 0.0}, "non-positive mass"),
    ({"mass": -1.0}, "non-positive mass"),
    ({"ixx": -1.0}, "not positive definite"),
    ({"ixx": 0.0, "iyy": 0.0, "izz": 0.0, "mass": 2.0}, "not positive definite"),
    ({"ixx": 1.0, "iyy": 1.0, "izz": 2.5}, "triangle inequality"),
    ({"lower": 1.0, "upper": -1.0}, "lower limit 1 above its upper limit -1"),
    ({"mass": 1e300}, r"link 'a' has mass 1e\+300 kg, beyond the 1e\+06 kg of any robot; give its <mass value> in kg"),
    ({"ixx": 1e7, "iyy": 1e7, "izz": 1e7}, r"link 'a' has inertia ixx=1e\+07 kg m\^2, beyond"),
])
def test_physically_invalid_urdf_is_rejected(tmp_path, kw, needle):
    with pytest.raises(lapgrasp.DescriptionError, match=needle):
        lapgrasp.load_robot(_robot(tmp_path, **kw))


def test_an_all_zero_inertial_is_a_massless_frame(tmp_path):
    robot = lapgrasp.load_robot(_robot(tmp_path, mass=0.0, ixx=0.0, iyy=0.0, izz=0.0))
    assert robot.total_mass == 0.0


def test_missing_file_and_unknown_robot_are_rejected(tmp_path):
    with pytest.raises(lapgrasp.DescriptionNotFound, match="no such file"):
        find_description(tmp_path / "nope.urdf")
    with pytest.raises(lapgrasp.DescriptionNotFound, match="unknown example-robot-data robot 'nope'.*ur5_robot"):
        find_description("example-robot-data:nope")


def test_malformed_xml_is_rejected(tmp_path):
    path = tmp_path / "bad.urdf"
    path.write_text("<robot name='x'><link name='a'></robot>")
    with pytest.raises(lapgrasp.DescriptionError, match="malformed XML"):
        find_description(path)
    with pytest.raises(lapgrasp.DescriptionError, match="not <robot>"):
        validate_urdf_text("<sdf/>", "text")


def test_unknown_xacro_argument_is_rejected_with_the_declared_ones():
    with pytest.raises(lapgrasp.DescriptionError, match="unknown xacro argument 'L3'; declared: L1, L2"):
        render_xacro(GRASPER_XACRO, {"L3": 1})


def test_bad_xacro_value_is_a_description_error():
    with pytest.raises(lapgrasp.DescriptionError, match="'L1' .* is not a literal number"):
        render_xacro(GRASPER_XACRO, {"L1": "abc"})


def test_arguments_to_a_plain_urdf_are_rejected(tmp_path):
    with pytest.raises(lapgrasp.DescriptionError, match="only apply to .xacro"):
        find_description(_robot(tmp_path), {"L1": 1})


BILLION_LAUGHS = """<?xml version="1.0"?>
<!DOCTYPE lolz [
 <!ENTITY lol "lol">
 {entities}
]>
<robot name="&lol9;"><link name="a"/></robot>
"""


@pytest.mark.parametrize("suffix", [".urdf", ".urdf.xacro"])
def test_entity_expansion_is_rejected_in_bounded_time_and_memory(tmp_path, suffix):
    entities = "\n ".join(
        f'<!ENTITY lol{i} "{("&lol" + (str(i - 1) if i > 1 else "") + ";") * 10}">' for i in range(1, 10)
    )
    path = tmp_path / f"lolz{suffix}"
    path.write_text(BILLION_LAUGHS.format(entities=entities))
    tracemalloc.start()
    start = time.perf_counter()
    with pytest.raises(lapgrasp.DescriptionError, match="entity declarations are not allowed"):
        lapgrasp.load_robot(path)
    elapsed = time.perf_counter() - start
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert elapsed < 10.0  # [s]: a safety bound, not a speed target; expanded it is 10^9 "lol"s
    assert peak < 20 * 2**20  # [B]


def test_a_failed_atomic_write_keeps_the_old_file_and_leaves_no_temporary(tmp_path):
    from lapgrasp.description import atomic_write

    target = tmp_path / "figure.png"
    target.write_bytes(b"old")
    seen = []

    def failing(tmp):
        seen.append(tmp)
        Path(tmp).write_bytes(b"half")
        raise RuntimeError("disk full")

    with pytest.raises(RuntimeError, match="disk full"):
        atomic_write(target, failing)
    assert target.read_bytes() == b"old"
    assert seen[0].endswith(".png") and not Path(seen[0]).exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["figure.png"]
