"""What the scene is drawn from: the robot's meshes in a neutral palette, the tip paths, the disturbance arrows.

Every colour that carries meaning (a path, the ghost, an arrow, an RCM band) is a hue; the robot is drawn in
greys (:func:`neutral_grey`), so that no link reads as one of them. The transforms the scene's nodes take are
built here too (:func:`pose`, :func:`align_y`, ...).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any, cast

import numpy as np
import pinocchio as pin

from ..model import Robot
from .page import Swatch, length_text

if TYPE_CHECKING:  # pragma: no cover
    from .._typing import ArrayLike, FloatArray
    from ..results import SimulationResult

ACTUAL_COLOR = 0xE8590C  # orange: the tip's actual path
DESIRED_COLOR = 0x1C7ED6  # blue: the desired path
GHOST_RGBA = [0.11, 0.49, 0.84, 0.3]  # the desired configuration, translucent
ARROW_COLOR = 0xC92A2A  # the disturbance torque
#: three.js material properties of the ghost's parts: it writes no depth (its own parts and the robot behind
#: it show through), and its depth is pushed back by 1024 steps of a 24-bit depth buffer, 0.3 % of the
#: camera's distance with the near plane at :data:`~lapgrasp.viewer.camera.NEAR_PLANE` of it (about a pixel of
#: a 600-pixel-high view of the framed scene), so that where it is within that of the robot (a run that
#: tracks) the robot is drawn, not a flicker or a band of both surfaces (z-fighting): the ghost shows where the
#: run is off its path.
GHOST_MATERIAL = {"depthWrite": False, "polygonOffset": True, "polygonOffsetFactor": 1.0,
                  "polygonOffsetUnits": 1024.0}
#: The greys the robot is drawn in: each part's colour becomes its luminance, kept within this range (neither
#: black nor white against meshcat's sky), so that links the description tells apart stay apart.
GREY_RANGE = (0.25, 0.85)
#: Parts drawn in a grey of their own, by link: the grasper's second jaw darker than the first (the URDF gives
#: both one colour), so that the closed pair reads as two jaws, not one block.
PART_COLORS = {"jaw_2": [0.42, 0.42, 0.42, 1.0]}
#: How the robot's meshes are drawn: ``"visual"`` (its visual meshes), ``"collision"`` (each visual mesh
#: replaced by the collision meshes of its link, where it has some) or ``"auto"`` (the visual meshes,
#: unless :meth:`~lapgrasp.viewer.Viewer.record` finds the replay would exceed its budget: then the large ones
#: are replaced).
GEOMETRIES = ("auto", "visual", "collision")
#: A visual mesh file larger than this [bytes] is replaced under ``geometry="auto"`` when the page is too big.
LARGE_MESH = 100_000
#: The peak disturbance arrow's shaft, per metre of the robot's reach (:func:`robot_reach`); its head adds
#: 4 shaft radii, so the whole arrow is 24 % of the reach.
ARROW_PEAK = 0.2
#: The arrows' shaft radius, per metre of the robot's reach.
ARROW_RADIUS = 0.01


# -- transforms --------------------------------------------------------------------


def translation(offset: ArrayLike) -> FloatArray:
    """The homogeneous transform that shifts by ``offset``.

    Args:
        offset: The shift [m], ``(3,)``.
    """
    T = np.eye(4)
    T[:3, 3] = offset
    return T


def pose(R: FloatArray, p: ArrayLike) -> FloatArray:
    """The homogeneous transform of rotation ``R`` and position ``p``.

    Args:
        R: The rotation, ``(3, 3)``.
        p: The position [m], ``(3,)``.
    """
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, p
    return T


def align(source: FloatArray, axis: FloatArray) -> FloatArray:
    """A rotation taking unit vector ``source`` to unit ``axis`` (half a turn when they are opposite).

    Args:
        source: The unit vector to turn.
        axis: The unit vector it turns to.
    """
    c = float(source @ axis)
    if c < -1 + 1e-12:  # opposite: half a turn about an axis perpendicular to both
        k = np.cross(source, np.eye(3)[int(np.argmin(np.abs(source)))])
        k /= np.linalg.norm(k)
        return 2.0 * np.outer(k, k) - np.eye(3)
    k = np.cross(source, axis)
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return cast("FloatArray", np.eye(3) + K + K @ K / (1 + c))


def align_y(axis: FloatArray) -> FloatArray:
    """A rotation taking the y axis (meshcat's cylinder axis) to unit ``axis``.

    Args:
        axis: The unit vector the cylinder is to run along.
    """
    return align(np.array([0.0, 1.0, 0.0]), axis)


# -- the robot's meshes -------------------------------------------------------------


def neutral_grey(rgba: ArrayLike) -> FloatArray:
    """The grey a part of colour ``rgba`` is drawn in: its luminance within :data:`GREY_RANGE`, its opacity kept.

    Args:
        rgba: The part's colour, ``[r, g, b, a]`` in [0, 1].
    """
    r, g, b, a = np.asarray(rgba, dtype=float)
    grey = float(np.clip(0.2126 * r + 0.7152 * g + 0.0722 * b, *GREY_RANGE))
    return np.array([grey, grey, grey, a])


def mesh_bytes(obj: pin.GeometryObject) -> int:
    """The size [bytes] of a geometry object's mesh file; 0 for a primitive.

    Args:
        obj: A Pinocchio geometry object.
    """
    path = obj.meshPath
    return os.path.getsize(path) if path and os.path.isfile(path) else 0


def collision_stand_ins(robot: Robot) -> dict[str, list[pin.GeometryObject]]:
    """Visual mesh object name -> the collision mesh objects of its link (the same parent frame).

    Args:
        robot: The robot.
    """
    by_frame: dict[int, list[pin.GeometryObject]] = {}
    for obj in robot.collision_model.geometryObjects:
        if mesh_bytes(obj):
            by_frame.setdefault(obj.parentFrame, []).append(obj)
    return {obj.name: by_frame[obj.parentFrame] for obj in robot.visual_model.geometryObjects
            if mesh_bytes(obj) and obj.parentFrame in by_frame}


def visual_model(robot: Robot, replace: Sequence[str] = ()) -> pin.GeometryModel:
    """The robot's visual model in greys, each object named in ``replace`` drawn from its link's collision meshes.

    Every part takes :func:`neutral_grey` of its colour, or its link's :data:`PART_COLORS`; a Collada mesh's own
    materials give way to it too. The stand-ins take the visual object's name, so that they take the same node,
    and its grey.

    Args:
        robot: The robot.
        replace: Names of visual objects to draw from their links' collision meshes.
    """
    link = {obj.name: robot.model.frames[obj.parentFrame].name for obj in robot.visual_model.geometryObjects}
    stand_ins = collision_stand_ins(robot) if replace else {}
    model = pin.GeometryModel()
    for obj in robot.visual_model.geometryObjects:
        grey = np.array(PART_COLORS[link[obj.name]], dtype=float) if link[obj.name] in PART_COLORS else \
            neutral_grey(obj.meshColor)
        sources = stand_ins[obj.name] if obj.name in replace and obj.name in stand_ins else [obj]
        for i, source in enumerate(sources):
            new = source.copy()
            new.name = obj.name if i == 0 else f"{obj.name}_collision{i}"
            new.meshColor = grey
            if str(new.meshPath).lower().endswith(".dae"):  # its own materials, unless overridden
                new.overrideMaterial = True
            model.addGeometryObject(new)
    return model


def placements(viz: Any, q: FloatArray) -> list[tuple[str, FloatArray]]:
    """(node, transform) of every visual geometry of a drawn robot at ``q``.

    Args:
        viz: The robot's ``pinocchio.visualize.MeshcatVisualizer``.
        q: The configuration, ``(nq,)``.
    """
    from pinocchio.visualize.meshcat_visualizer import applyScalingOnHomegeneousTransform

    pin.forwardKinematics(viz.model, viz.data, q)
    pin.updateGeometryPlacements(viz.model, viz.data, viz.visual_model, viz.visual_data)
    out = []
    for i, obj in enumerate(viz.visual_model.geometryObjects):
        T = applyScalingOnHomegeneousTransform(viz.visual_data.oMg[i].homogeneous, obj.meshScale)
        out.append((viz.getViewerNodeName(obj, pin.GeometryType.VISUAL), T))
    return out


def joint_axis(robot: Robot, joint: str) -> FloatArray:
    """The axis of ``joint`` in its own frame, unit (z for a joint of no axis).

    Args:
        robot: The robot.
        joint: The joint's name.
    """
    kind = robot.model.joints[robot.joint_id(joint)].shortname()
    for letter, axis in (("X", [1.0, 0, 0]), ("Y", [0, 1.0, 0]), ("Z", [0, 0, 1.0])):
        if kind.endswith(letter):
            return np.array(axis)
    jm = robot.model.joints[robot.joint_id(joint)].extract()
    return np.asarray(getattr(jm, "axis", [0.0, 0.0, 1.0]), dtype=float)


def joint_positions(robot: Robot, q: FloatArray) -> FloatArray:
    """Where the robot's free joints are at ``q`` [m], ``(n, 3)``, in the order of its joint names.

    Args:
        robot: The robot.
        q: The configuration, ``(nq,)``.
    """
    pin.forwardKinematics(robot.model, robot.data, q)
    return np.array([robot.data.oMi[robot.joint_id(j)].translation for j in robot.joint_names])


def robot_reach(robot: Robot, result: SimulationResult) -> float:
    """The robot's size [m]: the length of its chain from its first free joint through the others to the tip.

    It does not change with the pose (revolute joints keep their distances), so the arrows keep one scale.

    Args:
        robot: The robot.
        result: A run of it: the chain is measured at its first sample.
    """
    points = np.vstack([joint_positions(robot, result.q[0]), result.tip[:1]])
    return max(float(np.sum(np.linalg.norm(np.diff(points, axis=0), axis=1))), 1e-3)


# -- paths and arrows -------------------------------------------------------------


def draw_paths(vis: Any, name: str, result: SimulationResult, offset: FloatArray) -> None:
    """Draw the actual and desired tip paths of run ``name`` (nodes ``paths/NAME/actual`` and ``.../desired``).

    Args:
        vis: The meshcat visualizer the scene is drawn in.
        name: The run's robot node.
        result: The run.
        offset: Its robot's shift [m].
    """
    import meshcat.geometry as mg

    for kind, pts, color in (("actual", result.tip, ACTUAL_COLOR), ("desired", result.tip_ref, DESIRED_COLOR)):
        geometry = mg.PointsGeometry((pts + offset).T.astype(np.float32))
        vis[f"paths/{name}/{kind}"].set_object(mg.Line(geometry, mg.LineBasicMaterial(color=color)))


def path_legend(*, ghost: bool) -> list[str | list[str | Swatch]]:
    """The legend's lines of the tip paths (and of the ghost).

    Args:
        ghost: Whether the ghost is drawn.
    """
    legend: list[str | list[str | Swatch]] = [[Swatch("line", ACTUAL_COLOR), "actual tip path"],
                                              [Swatch("line", DESIRED_COLOR), "desired tip path"]]
    if ghost:
        legend.append([Swatch("ghost", DESIRED_COLOR), "ghost: the desired configuration (translucent)"])
    return legend


def arrow_size(robot: Robot, results: Sequence[SimulationResult]) -> tuple[float, float]:
    """Arrow length per unit torque [m/(N m)] and shaft radius [m].

    The largest torque of any run gets :data:`ARROW_PEAK` of the robot's reach (:func:`robot_reach`, from the
    first run), the radius :data:`ARROW_RADIUS` of it.

    Args:
        robot: The robot.
        results: The runs drawn (the first one's robot is measured).
    """
    reach = robot_reach(robot, results[0])
    peak = max(float(np.max(np.abs(r.disturbance))) for r in results)
    return (ARROW_PEAK * reach / peak if peak > 0 else 0.0), ARROW_RADIUS * reach


def arrow_legend(robot: Robot, results: Sequence[SimulationResult]) -> list[str | Swatch]:
    """The legend's line of the arrows: their scale, and the peak arrow's length against the robot's reach.

    Args:
        robot: The robot.
        results: The runs drawn.
    """
    scale = arrow_size(robot, results)[0]
    peak = max(float(np.max(np.abs(r.disturbance))) for r in results)
    reach = robot_reach(robot, results[0])
    text = (f"disturbance torque, along each joint's axis: {0.01 / scale:.3g} N m per cm of arrow "
            f"(peak {peak:.3g} N m: {length_text(peak * scale)}, {ARROW_PEAK:.0%} of the robot's "
            f"{length_text(reach)} reach)" if scale > 0 else
            "disturbance torque, along each joint's axis: none in this run")
    return [Swatch("arrow", ARROW_COLOR), text]


def draw_arrows(vis: Any, name: str, robot: Robot, radius: float) -> None:
    """Draw an arrow at each joint of run ``name`` (nodes ``disturbance/NAME/JOINT/shaft`` and ``.../head``).

    The shaft is a unit cylinder, scaled to its length per frame (:func:`arrow_transforms`).

    Args:
        vis: The meshcat visualizer the scene is drawn in.
        name: The run's robot node.
        robot: The robot.
        radius: The shaft's radius [m] (:func:`arrow_size`).
    """
    import meshcat.geometry as mg

    for joint in robot.joint_names:
        base = f"disturbance/{name}/{joint}"
        material = mg.MeshLambertMaterial(color=ARROW_COLOR)
        vis[f"{base}/shaft"].set_object(mg.Cylinder(1.0, radius), material)
        vis[f"{base}/head"].set_object(mg.Cylinder(4 * radius, radiusTop=0.0, radiusBottom=2.5 * radius), material)


def arrow_transforms(robot: Robot, name: str, result: SimulationResult, k: int, scale: float, radius: float,
                     offset: FloatArray) -> list[tuple[str, FloatArray, FloatArray, float]]:
    """(node, shaft transform, head transform, length) of each joint's disturbance arrow at sample ``k``.

    Args:
        robot: The robot.
        name: The run's robot node.
        result: The run.
        k: The sample.
        scale: Arrow length per unit torque [m/(N m)] (:func:`arrow_size`).
        radius: The shaft's radius [m].
        offset: The robot's shift [m].
    """
    pin.forwardKinematics(robot.model, robot.data, result.q[k])
    out = []
    for j, joint in enumerate(robot.joint_names):
        oMi = robot.data.oMi[robot.joint_id(joint)]
        d = float(result.disturbance[k, j])
        length = max(abs(d) * scale, 1e-6)
        axis = np.sign(d or 1.0) * (oMi.rotation @ joint_axis(robot, joint))
        R = align_y(axis)
        origin = oMi.translation + offset
        out.append((f"disturbance/{name}/{joint}", pose(R, origin + axis * length / 2),
                    pose(R, origin + axis * (length + 2 * radius)), length))
    return out
