"""The trocar, drawn: the abdominal wall, the trocar's ring, the remote centre of motion and the shaft's line.

A run through a trocar (:func:`has_rcm`: a result with an RCM error and the trocar's point) gets the wall, a
thin translucent square through the trocar normal to the entry direction (:func:`entry_direction`), the ring
around the shaft, the RCM as a point drawn over everything, and a sleeve around the instrument's axis where it
passes the trocar, coloured by the RCM error's band (:func:`rcm_band`: green, yellow, red).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from ..exceptions import ViewerError
from ..model import Robot
from .page import Swatch
from .scene import align, align_y, pose, translation

if TYPE_CHECKING:  # pragma: no cover
    from .._typing import FloatArray, IntArray
    from ..results import SimulationResult

#: The RCM error bands of the shaft line [m]: green below :data:`RCM_GREEN_BELOW`, yellow up to
#: :data:`RCM_YELLOW_BELOW`, red above (0.05 and 0.1 mm: the trocar's scale, not the tip's).
RCM_GREEN_BELOW = 5e-5
RCM_YELLOW_BELOW = 1e-4
RCM_COLORS = {"green": 0x2F9E44, "yellow": 0xF59F00, "red": 0xE03131}
WALL_SIZE = 0.3  # [m]: the abdominal wall's square, through the trocar, normal to the entry direction
WALL_THICKNESS = 0.002  # [m]
WALL_COLOR, WALL_OPACITY = 0xE599A6, 0.35  # tissue pink, translucent: the instrument shows through it
RING_RADIUS, RING_TUBE = 0.0065, 0.0012  # [m]: the trocar's ring, around the 8.4 mm shaft
RING_COLOR = 0x343A40
RCM_POINT_RADIUS = 0.0025  # [m]: drawn over everything (the shaft passes through it)
RCM_POINT_COLOR = 0xF8F9FA
SHAFT_LINE_LENGTH, SHAFT_LINE_RADIUS = 0.06, 0.0048  # [m]: a sleeve around the shaft, centred at the trocar
#: Where the camera looks from at a run through a trocar whose tip path is not planar (unit, world frame):
#: higher than the side view, so that the wall is seen from above, not edge-on.
TROCAR_VIEW = np.array([0.45, -0.8, 0.55]) / np.linalg.norm([0.45, -0.8, 0.55])


def has_rcm(result: SimulationResult) -> bool:
    """Whether ``result`` is a run through a trocar: it has an RCM error and the trocar's point.

    Args:
        result: The run.
    """
    return result.rcm_error is not None and "rcm" in result.info


def rcm_band(error: float) -> str:
    """The colour band of an RCM error [m].

    ``"green"`` below :data:`RCM_GREEN_BELOW` (0.05 mm), ``"yellow"`` up to :data:`RCM_YELLOW_BELOW` (0.1 mm),
    ``"red"`` above it or when not finite.

    Args:
        error: The RCM error [m].
    """
    if not np.isfinite(error) or error > RCM_YELLOW_BELOW:
        return "red"
    return "green" if error < RCM_GREEN_BELOW else "yellow"


def rcm_color(error: float) -> int:
    """The shaft line's colour (``0xRRGGBB``) for an RCM error [m]: :data:`RCM_COLORS` of :func:`rcm_band`.

    Args:
        error: The RCM error [m].
    """
    return RCM_COLORS[rcm_band(error)]


def band_nodes() -> dict[str, str]:
    """Band -> the shaft line's child node drawn in its colour, named with its range (so the scale is in the tree)."""
    lo, hi = RCM_GREEN_BELOW * 1e6, RCM_YELLOW_BELOW * 1e6
    return {"green": f"green_below_{lo:.0f}um", "yellow": f"yellow_{lo:.0f}_to_{hi:.0f}um",
            "red": f"red_above_{hi:.0f}um"}


def rcm_legend_entry() -> list[str | Swatch]:
    """The legend's line of the shaft line's colour scale, each band with its colour."""
    lo, hi = RCM_GREEN_BELOW * 1e3, RCM_YELLOW_BELOW * 1e3
    return ["shaft line at the trocar, RCM error: ", Swatch("block", RCM_COLORS["green"]), f"green < {lo:g} mm, ",
            Swatch("block", RCM_COLORS["yellow"]), f"yellow {lo:g}-{hi:g} mm, ",
            Swatch("block", RCM_COLORS["red"]), f"red > {hi:g} mm"]


def wall_legend_entry(result: SimulationResult) -> list[str | Swatch]:
    """The legend's line of the abdominal wall: where its plane is, and the trocar's ring and RCM point in it.

    Args:
        result: The run through the trocar.
    """
    point = np.asarray(result.info["rcm"], dtype=float)
    entry = entry_direction(result)
    where = ", ".join(f"{x:.3g}" for x in point)
    normal = ", ".join(f"{x:.2g}" for x in entry + 0.0)  # + 0.0: no "-0"
    return [Swatch("plane", WALL_COLOR), f"abdominal wall: the plane through the trocar at ({where}) m, normal "
            f"({normal}) into the body; ", Swatch("block", RING_COLOR), "trocar ring, ",
            Swatch("block", RCM_POINT_COLOR), "RCM point"]


def rcm_legend(max_error: float | None = None) -> str:
    """The legend's line that states the shaft line's colour scale (as text).

    Args:
        max_error: The run's largest RCM error [m], stated after the scale; none when ``None`` (the page's
            metrics line states it).
    """
    text = "".join(p for p in rcm_legend_entry() if isinstance(p, str))
    return text if max_error is None else f"{text} (max {max_error * 1e3:.3f} mm)"


def entry_direction(result: SimulationResult) -> FloatArray:
    """The entry direction (the abdominal wall's normal, into the body), unit.

    It is ``info["entry"]``, or else from the trocar towards the tip's mean position, or else straight down.

    Args:
        result: The run through the trocar.
    """
    entry = result.info.get("entry")
    if entry is None:
        entry = np.mean(result.tip, axis=0) - np.asarray(result.info["rcm"], dtype=float)
    entry = np.asarray(entry, dtype=float)
    norm = float(np.linalg.norm(entry))
    return entry / norm if norm > 1e-9 else np.array([0.0, 0.0, -1.0])


def torus(radius: float, tube: float) -> Any:
    """A three.js torus of ``radius`` and ``tube`` radius [m], in its xy plane (meshcat has none of its own).

    Args:
        radius: From the torus's centre to its tube's centre [m].
        tube: The tube's radius [m].
    """
    import meshcat.geometry as mg

    class Torus(mg.Geometry):  # type: ignore[misc]  # meshcat ships no types: its Geometry is Any to mypy
        def lower(self, object_data: Any) -> dict[str, Any]:
            return {"uuid": self.uuid, "type": "TorusGeometry", "radius": radius, "tube": tube,
                    "radialSegments": 16, "tubularSegments": 48}

    return Torus()


def shaft_lines(robot: Robot, result: SimulationResult, ks: IntArray,
                offset: FloatArray) -> tuple[FloatArray, list[str]]:
    """The shaft line's transform at samples ``ks``, and its colour band (:func:`rcm_band` of the RCM error).

    The line is centred where the instrument axis passes the trocar, along it.

    Args:
        robot: The robot (its instrument's axis: :func:`lapgrasp.trocar.axis_points`).
        result: The run through the trocar.
        ks: The samples.
        offset: The robot's shift [m].

    Raises:
        ViewerError: The run has no RCM error.
    """
    from ..trocar import axis_points

    if result.rcm_error is None:
        raise ViewerError("a shaft line needs a run through a trocar: this one has no RCM error")
    ps, pw = axis_points(robot, result.q[ks])
    u = (pw - ps) / np.linalg.norm(pw - ps, axis=1, keepdims=True)
    trocar = np.asarray(result.info["rcm"], dtype=float)
    nearest = ps + np.sum((trocar - ps) * u, axis=1, keepdims=True) * u + offset
    transforms = np.array([pose(align_y(uk), ck) for uk, ck in zip(u, nearest, strict=True)])
    return transforms, [rcm_band(float(e)) for e in result.rcm_error[ks]]


def draw_trocar(vis: Any, name: str, robot: Robot, result: SimulationResult, offset: FloatArray) -> None:
    """The abdominal wall, the trocar's ring and the RCM of run ``name``; its shaft line at the first sample.

    Nodes ``trocar/NAME/wall``, ``.../ring``, ``.../rcm_point`` and ``.../shaft_line``, whose children
    (one per colour band, named with its range) are shown one at a time.

    Args:
        vis: The meshcat visualizer the scene is drawn in.
        name: The run's robot node.
        robot: The robot.
        result: The run through the trocar.
        offset: The robot's shift [m].
    """
    import meshcat.geometry as mg

    base = f"trocar/{name}"
    point = np.asarray(result.info["rcm"], dtype=float) + offset
    normal = align(np.array([0.0, 0.0, 1.0]), entry_direction(result))  # the wall's and ring's z along the entry
    vis[f"{base}/wall"].set_object(
        mg.Box([WALL_SIZE, WALL_SIZE, WALL_THICKNESS]),
        mg.MeshLambertMaterial(color=WALL_COLOR, opacity=WALL_OPACITY, depthWrite=False))
    vis[f"{base}/wall"].set_transform(pose(normal, point))
    vis[f"{base}/ring"].set_object(torus(RING_RADIUS, RING_TUBE), mg.MeshLambertMaterial(color=RING_COLOR))
    vis[f"{base}/ring"].set_transform(pose(normal, point))
    vis[f"{base}/rcm_point"].set_object(  # over everything: the shaft passes through it
        mg.Sphere(RCM_POINT_RADIUS), mg.MeshBasicMaterial(color=RCM_POINT_COLOR, opacity=0.95, depthTest=False))
    vis[f"{base}/rcm_point"].set_transform(translation(point))
    for band, node in band_nodes().items():
        vis[f"{base}/shaft_line/{node}"].set_object(mg.Cylinder(SHAFT_LINE_LENGTH, SHAFT_LINE_RADIUS),
                                                    mg.MeshLambertMaterial(color=RCM_COLORS[band]))
    (T,), (band,) = shaft_lines(robot, result, np.array([0]), offset)
    vis[f"{base}/shaft_line"].set_transform(T)
    for b, node in band_nodes().items():
        vis[f"{base}/shaft_line/{node}"].set_property("visible", b == band)
