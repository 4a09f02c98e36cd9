"""Where the camera looks from and at: a view that shows the tip paths' shape, not their edge.

The camera looks along the normal of the tip paths' best-fit plane (:func:`path_normal`: the SVD of the
centred tip positions), from the side away from the robot (the grasper's wrist is seen from beyond its jaws,
not through its shaft), tipped :data:`VIEW_TILT` towards the default view
(:func:`tipped`). A path that is not planar (its smallest singular value over :data:`PLANAR_BELOW` of its
largest) is seen from the default 3-D view (:data:`SIDE_VIEW`, or :data:`~lapgrasp.viewer.trocar.TROCAR_VIEW`
through a trocar). The camera frames what moves (:func:`region`); through a trocar, the tip path: the suturing
region, a few centimetres of a metre-long arm.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from ..model import Robot
from .scene import joint_positions
from .trocar import TROCAR_VIEW, has_rcm

if TYPE_CHECKING:  # pragma: no cover
    from .._typing import FloatArray
    from ..results import SimulationResult

#: The camera's distance from the centre of what it frames, per metre of its size (:func:`framing`): the size
#: then spans about 60 % of the view's height (meshcat's camera sees 75 degrees vertically).
FRAME_DISTANCE = 1.1
#: The camera's near clipping plane, per metre of its distance from its target: small scenes (the 20 mm
#: wrist) are framed as closely as large ones, and the depth buffer's resolution follows the scene's scale.
NEAR_PLANE = 0.02
#: The default view (the camera's offset from its target per metre of distance, world frame, z up): from the
#: side, a little above.
SIDE_VIEW = np.array([0.35, -0.92, 0.15])
#: The least size [m] framed through a trocar: the instrument's distal end (an 8.4 mm shaft) then reads as an
#: instrument beside a short path, not as a wall in front of it.
TROCAR_MIN_SIZE = 0.04
#: A tip path is planar when its smallest singular value is below this fraction of its largest.
PLANAR_BELOW = 0.1
#: How far [rad] the view along a path's normal is tipped towards the default view: what lies along the
#: normal (the joint axes of a planar arm, and the torque arrows on them) then shows its length, and the path
#: keeps cos 20 degrees = 94 % of its area.
VIEW_TILT = np.radians(20.0)
#: Planar points are near a line when their smallest singular value is over this fraction of the middle one.
LINE_ABOVE = 0.5
#: The least angle [rad] between the view and the vertical: meshcat's orbit controls keep z up, and a camera
#: straight above or below its target has no up on the screen.
MIN_TILT = np.radians(5.0)


class Framing(NamedTuple):
    """What the camera looks at, from how far and from where.

    Attributes:
        target: The point looked at [m], world frame.
        distance: The camera's distance from it [m].
        direction: The camera's offset from the target per metre of ``distance``, unit, world frame.
        size: The size [m] of what is framed.
    """

    target: FloatArray
    distance: float
    direction: FloatArray
    size: float


def tip_points(result: SimulationResult) -> FloatArray:
    """The actual and the desired tip positions of ``result``, stacked [m], ``(2 T, 3)``.

    Args:
        result: The run.
    """
    return np.vstack([result.tip, result.tip_ref])


def _box(points: FloatArray) -> tuple[FloatArray, float]:
    """Centre and diagonal [m] of the points' bounding box (at least 1 mm)."""
    lo, hi = points.min(axis=0), points.max(axis=0)
    return 0.5 * (lo + hi), max(float(np.linalg.norm(hi - lo)), 1e-3)


def region(robot: Robot, result: SimulationResult) -> tuple[FloatArray, float]:
    """Centre and size [m] of what moves: the free joints and both tip paths (and the trocar).

    Args:
        robot: The robot.
        result: The run (the joints are taken at its first sample).
    """
    parts = [joint_positions(robot, result.q[0]), tip_points(result)]
    if has_rcm(result):
        parts.append(np.asarray(result.info["rcm"], dtype=float)[None])
    return _box(np.vstack(parts))


def path_normal(points: FloatArray, toward: FloatArray, away: FloatArray | None = None) -> FloatArray | None:
    """The unit normal of the points' best-fit plane, or ``None`` if they are not planar.

    The plane's normal is the last right singular vector of the centred points. Points that are not planar
    (smallest singular value over :data:`PLANAR_BELOW` of the largest), or that do not move, have none. Points
    near a line (the smallest singular value over :data:`LINE_ABOVE` of the middle one: no direction across
    the line is the plane's) lie in about every plane through it: the normal is then the one nearest ``toward``.

    The normal points away from ``away`` (the robot: the camera then sees the path, not the robot's back),
    or, when ``away`` is in the plane or not given, towards ``toward``.

    Args:
        points: The points [m], ``(N, 3)``.
        toward: The side the normal is taken on, unless ``away`` decides (the default view).
        away: A point [m] the normal is to point away from, or ``None``.
    """
    centre = points.mean(axis=0)
    _, s, vt = np.linalg.svd(points - centre, full_matrices=False)
    s = np.concatenate([s, np.zeros(3 - s.size)])
    if s[0] <= 1e-12 or s[2] > PLANAR_BELOW * s[0]:
        return None
    toward = toward / np.linalg.norm(toward)
    line = s[2] > LINE_ABOVE * s[1]
    normal = toward - (toward @ vt[0]) * vt[0] if line else vt[2]  # a line: the normal nearest the default view
    norm = float(np.linalg.norm(normal))
    if norm < 1e-9:
        return None
    unit: FloatArray = normal / norm
    side = 0.0
    if away is not None and not line:
        offset = centre - np.asarray(away, dtype=float)
        if abs(offset @ unit) > 0.2 * np.linalg.norm(offset):  # out of the plane by more than 12 degrees
            side = float(offset @ unit)
    if side == 0.0:
        side = float(unit @ toward)
    return unit if side >= 0 else -unit


def tipped(normal: FloatArray, toward: FloatArray, angle: float = VIEW_TILT) -> FloatArray:
    """``normal`` turned by ``angle`` towards ``toward`` (both unit), and kept :data:`MIN_TILT` off the vertical.

    Args:
        normal: The direction to turn, unit.
        toward: The direction it turns towards, unit (a horizontal one when they are parallel).
        angle: How far it turns [rad].
    """
    z = np.array([0.0, 0.0, 1.0])
    side = toward - (toward @ normal) * normal
    if np.linalg.norm(side) < 1e-9:  # parallel: turn towards the horizontal instead
        side = np.cross(normal, z) if np.linalg.norm(np.cross(normal, z)) > 1e-9 else np.array([0.0, -1.0, 0.0])
    side = side / np.linalg.norm(side)
    out: FloatArray = np.cos(angle) * normal + np.sin(angle) * side
    if abs(out[2]) > np.cos(MIN_TILT):  # straight above or below: no up on the screen
        flat = out - out[2] * z
        flat = flat / np.linalg.norm(flat) if np.linalg.norm(flat) > 1e-9 else np.array([0.0, -1.0, 0.0])
        out = np.sign(out[2]) * np.cos(MIN_TILT) * z + np.sin(MIN_TILT) * flat
    return out


def framing(robot: Robot, result: SimulationResult) -> Framing:
    """Where the camera looks at ``result`` from: along its tip path's normal if planar, at what moves.

    Through a trocar it frames the tip path (the suturing region) instead of the whole arm.

    Args:
        robot: The robot.
        result: The run.
    """
    trocar = has_rcm(result)
    default = TROCAR_VIEW if trocar else SIDE_VIEW / np.linalg.norm(SIDE_VIEW)
    points = tip_points(result)
    target, size = _box(points) if trocar else region(robot, result)
    if trocar:
        size = max(size, TROCAR_MIN_SIZE)
    # away from the robot: the path is seen beyond the instrument's end, not through its shaft (a trocar's
    # wall, ring and RCM then show behind the path, through the translucent wall)
    normal = path_normal(points, default, away=joint_positions(robot, result.q[0]).mean(axis=0))
    direction = default if normal is None else tipped(normal, default)
    return Framing(target, FRAME_DISTANCE * size, direction, size)


def screen_right(direction: FloatArray) -> FloatArray:
    """The unit vector to the right on the screen of a camera offset along ``direction`` from its target, z up.

    Args:
        direction: The camera's offset from its target, world frame.
    """
    right = np.cross(-np.asarray(direction, dtype=float), [0.0, 0.0, 1.0])
    norm = float(np.linalg.norm(right))
    return right / norm if norm > 1e-9 else np.array([1.0, 0.0, 0.0])
