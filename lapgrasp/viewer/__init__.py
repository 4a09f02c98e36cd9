"""The Meshcat bridge: a robot, its tracking and the tremor, in the browser, live or as an HTML replay.

:class:`Viewer` (:mod:`~lapgrasp.viewer.viewer`) draws the robot in greys and a run over it
(:mod:`~lapgrasp.viewer.scene`: the tip paths, the ghost, the disturbance arrows; :mod:`~lapgrasp.viewer.trocar`:
the wall, the ring, the RCM and the shaft line), frames it (:mod:`~lapgrasp.viewer.camera`), records, plays and
exports it. The page says what it shows (:mod:`~lapgrasp.viewer.page`); :class:`SceneWindow`
(:mod:`~lapgrasp.viewer.window`) keeps the scene and sends it to a server (:mod:`~lapgrasp.viewer.server`).
"""

from ..exceptions import ViewerError
from .camera import FRAME_DISTANCE, NEAR_PLANE
from .page import BARE_SCRIPT, CONTROLS_SCRIPT, PAGE_STYLE, Swatch, live_html, metrics_line
from .scene import (
    ACTUAL_COLOR,
    ARROW_COLOR,
    DESIRED_COLOR,
    GEOMETRIES,
    GHOST_MATERIAL,
    GHOST_RGBA,
    LARGE_MESH,
    PART_COLORS,
)
from .server import DEFAULT_HOST, ViewerServer, check_zmq_url
from .trocar import (
    RCM_COLORS,
    RCM_GREEN_BELOW,
    RCM_POINT_COLOR,
    RCM_POINT_RADIUS,
    RCM_YELLOW_BELOW,
    RING_COLOR,
    RING_RADIUS,
    RING_TUBE,
    SHAFT_LINE_LENGTH,
    SHAFT_LINE_RADIUS,
    TROCAR_VIEW,
    WALL_COLOR,
    WALL_OPACITY,
    WALL_SIZE,
    WALL_THICKNESS,
    rcm_band,
    rcm_color,
    rcm_legend,
)
from .viewer import HTML_BUDGET, MIN_FPS, Viewer
from .window import CONNECT_TIMEOUT, SceneWindow

__all__ = [
    "ACTUAL_COLOR", "ARROW_COLOR", "BARE_SCRIPT", "CONNECT_TIMEOUT", "CONTROLS_SCRIPT", "DEFAULT_HOST",
    "DESIRED_COLOR", "FRAME_DISTANCE", "GEOMETRIES", "GHOST_MATERIAL", "GHOST_RGBA", "HTML_BUDGET", "LARGE_MESH",
    "MIN_FPS", "NEAR_PLANE", "PAGE_STYLE", "PART_COLORS", "RCM_COLORS", "RCM_GREEN_BELOW", "RCM_POINT_COLOR",
    "RCM_POINT_RADIUS", "RCM_YELLOW_BELOW", "RING_COLOR", "RING_RADIUS", "RING_TUBE", "SHAFT_LINE_LENGTH",
    "SHAFT_LINE_RADIUS", "TROCAR_VIEW", "WALL_COLOR", "WALL_OPACITY", "WALL_SIZE", "WALL_THICKNESS", "SceneWindow",
    "Swatch", "Viewer", "ViewerError", "ViewerServer", "check_zmq_url", "live_html", "metrics_line", "rcm_band",
    "rcm_color", "rcm_legend",
]
