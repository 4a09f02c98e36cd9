"""lapgrasp: computed-torque control of a robotic laparoscopic grasper.

The main flow reads as a sentence::

    robot = lapgrasp.load_robot("lapgrasp", joints=["wrist_pitch", "wrist_yaw"])
    M = robot.mass_matrix(q)                 # CRBA
    h = robot.nonlinear_effects(q, v)        # C(q, v) v + g(q), RNEA
"""

from .description import Description, find_description, render_xacro
from .exceptions import (
    DescriptionError,
    DescriptionNotFound,
    FrameNotFound,
    JointNotFound,
    LapgraspError,
    ModelError,
    NameNotFound,
)
from .model import JointInfo, Robot, load_robot

__version__ = "0.1.0"

__all__ = [
    "Description",
    "DescriptionError",
    "DescriptionNotFound",
    "FrameNotFound",
    "JointInfo",
    "JointNotFound",
    "LapgraspError",
    "ModelError",
    "NameNotFound",
    "Robot",
    "find_description",
    "load_robot",
    "render_xacro",
]
