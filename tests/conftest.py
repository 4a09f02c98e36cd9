"""Shared fixtures: a private xacro cache, and the robots most tests use."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import pytest

# Rendered xacro goes to a cache of the test session's own, never the user's.
os.environ.setdefault("LAPGRASP_CACHE", tempfile.mkdtemp(prefix="lapgrasp-test-cache-"))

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
