"""Shared fixtures: a private xacro cache, and the robots most tests use."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import pytest

# Rendered xacro goes to a cache of the test session's own, never the user's. Compiled loops are
# shared across sessions (a cold compile of every robot costs minutes): their cache is keyed by every
# source that goes into them, so a stale one is never loaded. Tests of the cache itself use their own.
if "LAPGRASP_CACHE" not in os.environ:
    _cache = Path(tempfile.mkdtemp(prefix="lapgrasp-test-cache-"))
    _compiled = Path.home() / ".cache" / "lapgrasp" / "test-codegen"
    try:
        _compiled.mkdir(parents=True, exist_ok=True)
        (_cache / "codegen").symlink_to(_compiled, target_is_directory=True)
    except OSError:  # no writable home: compile into the session's cache
        pass
    os.environ["LAPGRASP_CACHE"] = str(_cache)

import lapgrasp  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
GRASPER_XACRO = REPO / "urdf" / "lapgrasp.urdf.xacro"
SECTION5_XACRO = REPO / "urdf" / "section5_two_link.urdf.xacro"
WRIST = ["wrist_pitch", "wrist_yaw"]


@pytest.fixture(scope="session")
def grasper() -> lapgrasp.Robot:
    """The full 8 mm grasper (every joint free)."""
    return lapgrasp.load_robot(GRASPER_XACRO)


@pytest.fixture(scope="session")
def wrist() -> lapgrasp.Robot:
    """The paper's 2-DOF case: the grasper with only the bending joints free."""
    return lapgrasp.load_robot(GRASPER_XACRO, joints=WRIST)


@pytest.fixture(scope="session")
def section5() -> lapgrasp.Robot:
    """The unit two-link plant of the paper's Section 5."""
    return lapgrasp.load_robot(SECTION5_XACRO)


CARTESIAN_URDF = """<?xml version="1.0"?>
<robot name="cartesian">
  <link name="base_link"/>
  <link name="carriage"><inertial><origin xyz="0 0 0"/><mass value="{m1}"/>
    <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>
  <link name="slider"><inertial><origin xyz="0 0 0"/><mass value="{m2}"/>
    <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>
  <link name="tip"/>
  <joint name="x" type="prismatic"><parent link="base_link"/><child link="carriage"/><axis xyz="1 0 0"/>
    <limit lower="-2" upper="2" effort="{effort}" velocity="10"/><dynamics damping="{b}"/></joint>
  <joint name="z" type="prismatic"><parent link="carriage"/><child link="slider"/><axis xyz="0 0 1"/>
    <limit lower="-2" upper="2" effort="{effort}" velocity="10"/><dynamics damping="{b}"/></joint>
  <joint name="to_tip" type="fixed"><parent link="slider"/><child link="tip"/><origin xyz="0 0 0.1"/></joint>
</robot>
"""


def cartesian_robot(tmp_path, m1=2.0, m2=0.5, b=0.0, effort=100.0) -> lapgrasp.Robot:
    """A two-prismatic-joint plant: M = diag(m1 + m2, m2) is constant, g = [0, m2 g0]."""
    path = tmp_path / f"cartesian-{m1}-{m2}-{b}-{effort}.urdf"
    path.write_text(CARTESIAN_URDF.format(m1=m1, m2=m2, b=b, effort=effort))
    return lapgrasp.load_robot(path)


@pytest.fixture
def cartesian(tmp_path) -> lapgrasp.Robot:
    """The constant-M plant."""
    return cartesian_robot(tmp_path)


@pytest.fixture(scope="session")
def chromium() -> str:
    """Debian's headless Chromium: a failure under CI, a skip elsewhere, when missing."""
    import shutil

    exe = shutil.which("chromium") or shutil.which("chromium-browser")
    if exe is None:
        if os.environ.get("CI"):
            pytest.fail("chromium is missing under CI=true; .ci/run installs Debian's chromium with apt-get")
        pytest.skip("chromium is not installed (apt-get install chromium)")
    return exe


#: Debian's chromium headless with WebGL in software (SwiftShader): what Meshcat's pages need.
CHROMIUM_ARGS = ["--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader"]


@pytest.fixture(scope="module")
def browser(chromium):
    """Playwright's Chromium driving Debian's chromium, for one test module."""
    from playwright.sync_api import sync_playwright  # a test dependency: installed wherever the tests are

    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=chromium, args=CHROMIUM_ARGS)
        yield b
        b.close()


def screenshot(chromium: str, url: str, path: Path, virtual_ms: int = 3000, size=(640, 480)):
    """Render ``url`` headless after ``virtual_ms`` of virtual time; the PNG as an RGB int array."""
    import subprocess

    import numpy as np
    from PIL import Image

    with tempfile.TemporaryDirectory() as profile:
        cmd = [chromium, "--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
               "--disable-component-update", "--disable-sync", "--no-first-run", f"--user-data-dir={profile}",
               "--use-angle=swiftshader", "--enable-unsafe-swiftshader", f"--window-size={size[0]},{size[1]}",
               f"--virtual-time-budget={virtual_ms}", f"--screenshot={path}", url]
        subprocess.run(cmd, timeout=120, capture_output=True, check=False)
    assert path.is_file(), f"chromium wrote no screenshot of {url}"
    with Image.open(path) as img:
        return np.asarray(img.convert("RGB")).astype(int)


def warm_pixels(img):
    """Mask of orange/gold pixels (r > g > b, r - b > 100): the arm's orange link, the jaws;
    never the blue background."""
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    return (r - b > 100) & (r > g) & (g > b)


@pytest.fixture
def saved_figures(monkeypatch):
    """Every Figure lapgrasp saves during the test, by file name."""
    figures = {}
    from matplotlib.figure import Figure

    original = Figure.savefig

    def spy(self, fname, *args, **kwargs):
        name = str(fname).rsplit("/", 1)[-1]
        if name.startswith("."):  # an atomic write's temporary, ".NAME.PID-...": the file it becomes
            name = name[1:].split(f".{os.getpid()}-")[0]
        figures[name] = self
        return original(self, fname, *args, **kwargs)

    monkeypatch.setattr(Figure, "savefig", spy)
    return figures
