"""The Meshcat bridge: a robot, its tracking and the tremor, in the browser.

:class:`Viewer` draws a robot from its visual geometry (Pinocchio's
MeshcatVisualizer) and a :class:`~lapgrasp.results.SimulationResult` over it:
the actual and desired tip paths as polylines, a translucent ghost at the
desired configuration, the disturbance torque as an arrow along each joint's
axis whose length follows its magnitude, and optionally a second result
beside the first. For a run through a trocar (a result with an RCM error) it
also draws the abdominal wall, the trocar's ring, the remote centre of motion
and the shaft line at the trocar, coloured by the RCM error (:func:`rcm_color`).
It records the run as a Meshcat animation (the browser's animation controls
scrub it), plays it live in real time or at a chosen speed, and exports a
self-contained HTML replay that opens offline; a robot whose visual meshes
would take the replay past its budget is drawn from its collision meshes
(``geometry="auto"``).

The replay page says what it shows: a heading with the scenario and the
controller, the run's metrics (:func:`metrics_line`), a legend of the colours
and of the arrows' scale, and a play button, a time slider and the replay's
time under the scene. ``FILE.html#bare`` shows the scene alone (for a figure).

Every scene command is kept in a scene tree on the client, the way meshcat's
own server keeps it, so HTML export needs no server; a live viewer also sends
each command to a server (:mod:`lapgrasp.viewer.server`, loopback only).
"""

from __future__ import annotations

import html
import os
import re
import time
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, NamedTuple, cast

import numpy as np
import pinocchio as pin

from .._io import atomic_write_text, require
from .._moved import keywords_were_positional
from ..exceptions import ViewerError
from ..model import Robot
from .server import DEFAULT_HOST, ViewerServer, check_zmq_url

if TYPE_CHECKING:  # pragma: no cover
    from collections.abc import Callable

    import zmq
    from IPython.display import HTML

    from .._typing import ArrayLike, FloatArray, IntArray
    from ..results import SimulationResult

#: Largest self-contained replay written by default [bytes].
HTML_BUDGET = 4_500_000
#: Fewest animation frames per simulated second a replay is given.
MIN_FPS = 10.0
#: Seconds to wait for a viewer server before giving up.
CONNECT_TIMEOUT = 5.0

ACTUAL_COLOR = 0xE8590C  # orange: the tip's actual path
DESIRED_COLOR = 0x1C7ED6  # blue: the desired path
GHOST_RGBA = [0.11, 0.49, 0.84, 0.3]  # the desired configuration, translucent
ARROW_COLOR = 0xC92A2A  # the disturbance torque
#: three.js material properties of the ghost's parts: it writes no depth (its own parts and the robot behind
#: it show through), and its depth is pushed back by 1024 steps of a 24-bit depth buffer, 0.3 % of the
#: camera's distance with the near plane at :data:`NEAR_PLANE` of it (about a pixel of a 600-pixel-high view
#: of the framed scene), so that where it is within that of the robot (a run that tracks) the robot is drawn,
#: not a flicker or a band of both surfaces (z-fighting): the ghost shows where the run is off its path.
GHOST_MATERIAL = {"depthWrite": False, "polygonOffset": True, "polygonOffsetFactor": 1.0,
                  "polygonOffsetUnits": 1024.0}
#: Parts drawn in a colour of their own, by link: the grasper's second jaw in a darker gold than the first
#: (the URDF gives both one colour), so that the closed pair reads as two jaws, not one block.
PART_COLORS = {"jaw_2": [0.55, 0.36, 0.06, 1.0]}
#: The camera's distance from the centre of what moves, per metre of its size (:meth:`Viewer._region`):
#: the size then spans about 60 % of the view's height (meshcat's camera sees 75 degrees vertically).
FRAME_DISTANCE = 1.1
#: The camera's near clipping plane, per metre of its distance from its target: small scenes (the 20 mm
#: wrist) are framed as closely as large ones, and the depth buffer's resolution follows the scene's scale.
NEAR_PLANE = 0.02

#: How the robot's meshes are drawn: ``"visual"`` (its visual meshes), ``"collision"`` (each visual mesh
#: replaced by the collision meshes of its link, where it has some) or ``"auto"`` (the visual meshes,
#: unless :meth:`Viewer.record` finds the replay would exceed its budget: then the large ones are replaced).
GEOMETRIES = ("auto", "visual", "collision")
#: A visual mesh file larger than this [bytes] is replaced under ``geometry="auto"`` when the page is too big.
LARGE_MESH = 100_000
#: The page's style: the heading and metrics (top left, clear of meshcat's "Open Controls" at the top right),
#: the legend (bottom left) and the replay's controls (along the bottom), over the scene; ``#bare`` hides them
#: and meshcat's own controls.
PAGE_STYLE = """body {margin: 0;} #meshcat-pane {width: 100vw; height: 100vh; overflow: hidden;}
.lg-box {position: absolute; box-sizing: border-box; padding: 4px 8px; font: 12px/1.45 sans-serif; color: #f1f3f5;
  background: rgba(33, 37, 41, 0.78); border-radius: 4px;}
#lapgrasp-header {left: 8px; top: 8px; max-width: calc(100vw - 270px);}
#lapgrasp-header .lg-run {font-size: 13px; font-weight: bold;}
#lapgrasp-legend {left: 8px; bottom: 44px; max-width: min(560px, calc(100vw - 16px));}
#lapgrasp-controls {left: 8px; right: 8px; bottom: 8px; display: flex; align-items: center; gap: 10px;}
#lapgrasp-controls button {font: bold 12px sans-serif; min-width: 64px; padding: 2px 8px; cursor: pointer;}
#lapgrasp-slider {flex: 1; min-width: 80px; margin: 0;}
#lapgrasp-time {font: 13px monospace; white-space: pre;}
.lg-sw {display: inline-block; vertical-align: middle; margin: 0 6px 0 0; background: var(--c);}
.lg-line {width: 20px; height: 3px;}
.lg-block {width: 11px; height: 11px; border-radius: 2px;}
.lg-ghost {width: 11px; height: 11px; border-radius: 2px; opacity: 0.55; outline: 1px solid var(--c);}
.lg-arrow {width: 13px; height: 3px; margin-right: 13px; position: relative;}
.lg-arrow::after {content: ""; position: absolute; left: 13px; top: -4px; border-left: 8px solid var(--c);
  border-top: 5.5px solid transparent; border-bottom: 5.5px solid transparent;}
body.lapgrasp-bare .lg-box, body.lapgrasp-bare .dg.main {display: none !important;}"""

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
#: Where the camera looks from at a run through a trocar (unit, world frame): higher than the side view,
#: so that the wall is seen from above, not edge-on.
TROCAR_VIEW = np.array([0.45, -0.8, 0.55]) / np.linalg.norm([0.45, -0.8, 0.55])


class Swatch(NamedTuple):
    """A colour mark in the page's legend.

    Attributes:
        kind: ``"line"`` (a path), ``"block"``, ``"ghost"`` (translucent) or ``"arrow"``.
        color: Its colour, ``0xRRGGBB``.
    """

    kind: str
    color: int


def _css(color: int) -> str:
    return f"#{int(color):06x}"


#: The replay's controls: a play/pause button, a time slider and the replay's time, driving meshcat's
#: animator (``viewer.animator``: ``play``, ``pause``, ``seek``, ``time``, ``duration``); %T0% is the run's start.
CONTROLS_SCRIPT = """(function () {
  var a = viewer.animator, t0 = %T0%, shown = "", label = "";
  var slider = document.getElementById("lapgrasp-slider");
  var button = document.getElementById("lapgrasp-play");
  var readout = document.getElementById("lapgrasp-time");
  function s(t) { return (t0 + t).toFixed(2) + " s"; }
  button.addEventListener("click", function () {
    if (a.playing) { a.pause(); return; }
    if (a.time >= a.duration - 1e-6) { a.seek(0); a.display_progress(0); }  // from the end: again from the start
    a.play();
  });
  slider.addEventListener("input", function () {  // scrubbing pauses, and shows that time
    var t = Math.min(parseFloat(slider.value), a.duration);
    if (a.playing) { a.pause(); }
    a.seek(t);
    a.display_progress(t);
  });
  function tick() {
    if (String(a.duration) !== slider.max) { slider.max = String(a.duration); }
    if (parseFloat(slider.value) !== a.time) { slider.value = String(a.time); }
    var text = a.duration > 0 ? "t = " + s(a.time) + " / " + s(a.duration) : "t = (loading)";
    if (text !== shown) { readout.textContent = shown = text; }
    var now = a.playing ? "\u275a\u275a pause" : "\u25b6 play";
    if (now !== label) { button.textContent = label = now; }
    requestAnimationFrame(tick);
  }
  tick();
})();
"""

#: Shows the scene alone (no heading, legend or controls) when the page's address ends in ``#bare``.
BARE_SCRIPT = """(function () {
  function bare() { document.body.classList.toggle("lapgrasp-bare", location.hash === "#bare"); }
  bare();
  window.addEventListener("hashchange", bare);
})();
"""


class SceneWindow:
    """A meshcat window that keeps the scene tree, and sends to a server if given one.

    Args:
        zmq_url: A running viewer server's ZeroMQ address, ``tcp://HOST:PORT``, or ``None`` (offline).
        timeout: Seconds to wait for the server's answer to any command.

    Raises:
        ViewerError: ``zmq_url`` is not of that form, the server does not answer within
            ``timeout``, or it answers with something other than its web address.
    """

    def __init__(self, zmq_url: str | None = None, timeout: float = CONNECT_TIMEOUT) -> None:
        from meshcat.servers.tree import SceneTree

        self.tree = SceneTree()
        self.title = "lapgrasp replay"  # the HTML page's title
        #: Lines of the page's heading, over the scene at the top left: (text, kind) pairs, kind ``"run"``
        #: (the scenario, in bold), ``"controller"`` or ``"metrics"`` (each line's class is ``lg-KIND``).
        self.heading: list[tuple[str, str]] = []
        #: Lines of the legend, at the bottom left: each a text, or a list of texts and :class:`Swatch` marks.
        self.legend: list[str | list[str | Swatch]] = []
        #: The start [s] of the animation the page replays (the time its controls show is this plus meshcat's
        #: animation time), or ``None`` for a page without an animation (no controls).
        self.t0: float | None = None
        #: Applied to each command's data before it is kept and sent (the ghost's material), or ``None``.
        self.rewrite: Callable[[dict[str, Any]], dict[str, Any]] | None = None
        self.zmq_url = None if zmq_url is None else check_zmq_url(zmq_url)
        self.web_url: str | None = None
        self.timeout = timeout
        self._socket: zmq.Socket[bytes] | None = None
        if zmq_url is not None:
            self._connect()
            reply = self._request([b"url"])
            try:
                url = reply.decode("utf-8")
            except UnicodeDecodeError:
                url = ""
            if not re.fullmatch(r"https?://[!-~]+", url):  # printable, no spaces: it goes into HTML and terminals
                self.close()
                raise ViewerError(f"the server at {zmq_url} answered the URL request with {reply[:60]!r}, not a "
                                  "web address: is it a `lapgrasp viewer`?")
            self.web_url = url
            self._connect()  # meshcat reconnects after asking for the URL, so do we

    def _connect(self) -> None:
        import zmq

        if self.zmq_url is None:  # an offline window: no server to connect to
            raise ViewerError("this scene window is offline: give it a zmq_url to connect to a viewer server")
        if self._socket is not None:
            self._socket.close(linger=0)
        socket: zmq.Socket[bytes] = zmq.Context.instance().socket(zmq.REQ)
        socket.setsockopt(zmq.LINGER, 0)
        socket.setsockopt(zmq.RCVTIMEO, int(self.timeout * 1000))
        socket.setsockopt(zmq.SNDTIMEO, int(self.timeout * 1000))
        socket.setsockopt(zmq.IPV6, 1)  # tcp://[::1]:PORT; IPv4 addresses connect as before
        socket.connect(self.zmq_url)
        self._socket = socket

    def _request(self, frames: list[bytes]) -> bytes:
        import zmq

        if self._socket is None:  # closed: by close(), or after a request timed out
            raise ViewerError(f"the connection to the viewer server at {self.zmq_url} is closed")
        try:
            self._socket.send_multipart(frames)
            return self._socket.recv()
        except zmq.Again as e:
            self._socket.close(linger=0)
            self._socket = None
            raise ViewerError(f"no viewer server answered at {self.zmq_url} within {self.timeout:g} s; "
                              "start one with `lapgrasp viewer` or let the viewer start its own") from e

    def send(self, command: Any) -> None:
        """Record ``command`` in the scene tree and forward it to the server, if any.

        Args:
            command: A meshcat command (``meshcat.commands.SetObject``, ...): what it ``lower()``-s to is kept.

        Raises:
            ViewerError: The server refused the command, or did not answer in time.
        """
        import umsgpack
        from meshcat.servers.tree import find_node

        data = command.lower()
        if self.rewrite is not None:
            data = self.rewrite(data)
        kind, path = data["type"], [p for p in data["path"].split("/") if p]
        packed = umsgpack.packb(data)
        if kind == "set_transform":
            find_node(self.tree, path).transform = packed
        elif kind == "set_object":
            node = find_node(self.tree, path)
            node.object, node.properties = packed, []
        elif kind == "set_property":
            find_node(self.tree, path).properties.append(packed)
        elif kind == "set_animation":
            find_node(self.tree, path).animation = packed
        elif kind == "delete":
            if path:
                parent = find_node(self.tree, path[:-1])
                parent.pop(path[-1], None)
            else:
                self.tree.clear()
        if self._socket is not None:
            reply = self._request([kind.encode(), data["path"].encode(), packed])
            if reply != b"ok":
                raise ViewerError(f"the viewer server at {self.zmq_url} refused {kind} {data['path']!r}: "
                                  f"{reply[:200].decode('utf-8', 'replace')}")

    def html(self) -> str:
        """The scene as one self-contained HTML page (meshcat's viewer inlined), with its title and legend."""
        from meshcat.servers.tree import walk
        from meshcat.servers.zmqserver import VIEWER_ROOT, create_command

        commands = []
        for node in walk(self.tree):
            for packed in ([node.object] if node.object else []) + node.properties + \
                          ([node.transform] if node.transform else []) + ([node.animation] if node.animation else []):
                commands.append(create_command(packed))
        script = (Path(VIEWER_ROOT) / "main.min.js").read_text(encoding="utf-8")
        t0 = float(self.t0) if self.t0 is not None and np.isfinite(self.t0) else 0.0  # a number, into the script
        controls = "" if self.t0 is None else CONTROLS_SCRIPT.replace("%T0%", repr(t0))
        return (
            f"<!DOCTYPE html>\n<html>\n<head><meta charset=utf-8><title>{html.escape(self.title)}</title>\n"
            f"<style>\n{PAGE_STYLE}\n</style>\n</head>\n<body>\n<div id=\"meshcat-pane\"></div>\n"
            + self._overlays() + "<script>\n" + BARE_SCRIPT + "</script>\n"
            + "<script>\n" + script + "\n</script>\n<script>\n"
            "var viewer = new MeshCat.Viewer(document.getElementById(\"meshcat-pane\"));\n"
            + "".join(commands) + "\n</script>\n"
            + (f"<script>\n{controls}</script>\n" if controls else "") + "</body>\n</html>\n"
        )

    def _overlays(self) -> str:
        """The heading, the legend and the replay's controls, as HTML over the scene."""
        out = ""
        if self.heading:
            lines = "".join(f'<div class="lg-{kind}">{html.escape(text)}</div>' for text, kind in self.heading)
            out += f'<div id="lapgrasp-header" class="lg-box">{lines}</div>\n'
        if self.legend:
            rows = []
            for line in self.legend:
                parts = [line] if isinstance(line, str) else line
                rows.append("<div>" + "".join(
                    f'<span class="lg-sw lg-{p.kind}" style="--c: {_css(p.color)}"></span>' if isinstance(p, Swatch)
                    else html.escape(p) for p in parts) + "</div>")
            out += f'<div id="lapgrasp-legend" class="lg-box">{"".join(rows)}</div>\n'
        if self.t0 is not None:
            out += ('<div id="lapgrasp-controls" class="lg-box"><button id="lapgrasp-play" type="button">'
                    '\u25b6 play</button><input id="lapgrasp-slider" type="range" min="0" max="0" step="any" '
                    'value="0" aria-label="replay time"><span id="lapgrasp-time">t = (loading)</span></div>\n')
        return out

    def close(self) -> None:
        """Close the connection to the server."""
        if self._socket is not None:
            self._socket.close(linger=0)
            self._socket = None


def _align(source: FloatArray, axis: FloatArray) -> FloatArray:
    """A rotation taking unit vector ``source`` to unit ``axis``."""
    c = float(source @ axis)
    if c < -1 + 1e-12:  # opposite: half a turn about an axis perpendicular to both
        k = np.cross(source, np.eye(3)[int(np.argmin(np.abs(source)))])
        k /= np.linalg.norm(k)
        return 2.0 * np.outer(k, k) - np.eye(3)
    k = np.cross(source, axis)
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return cast("FloatArray", np.eye(3) + K + K @ K / (1 + c))


def _align_y(axis: FloatArray) -> FloatArray:
    """A rotation taking the y axis (meshcat's cylinder axis) to unit ``axis``."""
    return _align(np.array([0.0, 1.0, 0.0]), axis)


def _pose(R: FloatArray, p: ArrayLike) -> FloatArray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, p
    return T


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


def _band_nodes() -> dict[str, str]:
    """Band -> the shaft line's child node drawn in its colour, named with its range (so the scale is in the tree)."""
    lo, hi = RCM_GREEN_BELOW * 1e6, RCM_YELLOW_BELOW * 1e6
    return {"green": f"green_below_{lo:.0f}um", "yellow": f"yellow_{lo:.0f}_to_{hi:.0f}um",
            "red": f"red_above_{hi:.0f}um"}


def _rcm_legend_entry() -> list[str | Swatch]:
    """The legend's line of the shaft line's colour scale, each band with its colour."""
    lo, hi = RCM_GREEN_BELOW * 1e3, RCM_YELLOW_BELOW * 1e3
    return ["shaft line at the trocar, RCM error: ", Swatch("block", RCM_COLORS["green"]), f"green < {lo:g} mm, ",
            Swatch("block", RCM_COLORS["yellow"]), f"yellow {lo:g}-{hi:g} mm, ",
            Swatch("block", RCM_COLORS["red"]), f"red > {hi:g} mm"]


def rcm_legend(max_error: float | None = None) -> str:
    """The legend's line that states the shaft line's colour scale (as text).

    Args:
        max_error: The run's largest RCM error [m], stated after the scale; none when ``None`` (the page's
            metrics line states it).
    """
    text = "".join(p for p in _rcm_legend_entry() if isinstance(p, str))
    return text if max_error is None else f"{text} (max {max_error * 1e3:.3f} mm)"


def _task_space(result: SimulationResult) -> bool:
    """Whether ``result`` is a task-space run (its ``q_ref`` is a posture reference, not a path)."""
    return result.rcm_error is not None or "entry" in result.info


def metrics_line(result: SimulationResult) -> str:
    """The page's line of the run's metrics (:meth:`~lapgrasp.results.SimulationResult.metrics`, 4 digits).

    It gives the RMS and the largest joint error, the peak torque; for a task-space run the tip's largest error
    (its joint error is from the posture reference), and for a run through a trocar its largest RCM error.

    Args:
        result: The run.
    """
    m = result.metrics()
    error = "posture error" if _task_space(result) else "joint error"
    parts = [f"{error} RMS {m['rms_error']:.4g} rad, max {m['max_error']:.4g} rad",
             f"peak torque {m['peak_torque']:.4g} N m"]
    if _task_space(result) and len(result.tip):
        parts.append(f"max tip error {float(np.max(np.linalg.norm(result.tip - result.tip_ref, axis=1))) * 1e3:.4g} mm")
    if result.rcm_error is not None and result.rcm_error.size:
        parts.append(f"max RCM error {float(np.max(result.rcm_error)) * 1e3:.4g} mm")
    return " \u00b7 ".join(parts)


def _length(metres: float) -> str:
    """A length for the page: in mm below 1 cm, in cm below 1 m, else in m (3 significant digits)."""
    if metres < 0.01:
        return f"{metres * 1e3:.3g} mm"
    return f"{metres * 1e2:.3g} cm" if metres < 1.0 else f"{metres:.3g} m"


def _name_list(names: Sequence[str]) -> str:
    """``panda_link0-7`` for names that differ only in a run of consecutive trailing numbers, else joined."""
    parts = [m for m in (re.fullmatch(r"(.*?)(\d+)", n) for n in names) if m is not None]
    if len(names) > 2 and len(parts) == len(names) and len({m[1] for m in parts}) == 1:
        numbers = [int(m[2]) for m in parts]
        if numbers == list(range(numbers[0], numbers[0] + len(numbers))):
            return f"{parts[0][1]}{numbers[0]}-{numbers[-1]}"
    return ", ".join(names)


def _has_rcm(result: SimulationResult) -> bool:
    return result.rcm_error is not None and "rcm" in result.info


def _entry(result: SimulationResult) -> FloatArray:
    """The entry direction (the abdominal wall's normal, into the body), unit.

    It is ``info["entry"]``, or else from the trocar towards the tip's mean position, or else straight down.
    """
    entry = result.info.get("entry")
    if entry is None:
        entry = np.mean(result.tip, axis=0) - np.asarray(result.info["rcm"], dtype=float)
    entry = np.asarray(entry, dtype=float)
    norm = float(np.linalg.norm(entry))
    return entry / norm if norm > 1e-9 else np.array([0.0, 0.0, -1.0])


def _torus(radius: float, tube: float) -> Any:
    """A three.js torus of ``radius`` and ``tube`` radius [m], in its xy plane (meshcat has none of its own)."""
    import meshcat.geometry as mg

    class Torus(mg.Geometry):  # type: ignore[misc]  # meshcat ships no types: its Geometry is Any to mypy
        def lower(self, object_data: Any) -> dict[str, Any]:
            return {"uuid": self.uuid, "type": "TorusGeometry", "radius": radius, "tube": tube,
                    "radialSegments": 16, "tubularSegments": 48}

    return Torus()


def _mesh_bytes(obj: pin.GeometryObject) -> int:
    """The size [bytes] of a geometry object's mesh file; 0 for a primitive."""
    path = obj.meshPath
    return os.path.getsize(path) if path and os.path.isfile(path) else 0


def _collision_stand_ins(robot: Robot) -> dict[str, list[pin.GeometryObject]]:
    """Visual mesh object name -> the collision mesh objects of its link (the same parent frame)."""
    by_frame: dict[int, list[pin.GeometryObject]] = {}
    for obj in robot.collision_model.geometryObjects:
        if _mesh_bytes(obj):
            by_frame.setdefault(obj.parentFrame, []).append(obj)
    return {obj.name: by_frame[obj.parentFrame] for obj in robot.visual_model.geometryObjects
            if _mesh_bytes(obj) and obj.parentFrame in by_frame}


def _visual_model(robot: Robot, replace: Sequence[str]) -> pin.GeometryModel:
    """The robot's visual model, each object named in ``replace`` drawn from its link's collision meshes.

    The stand-ins take the visual object's name, so that they take the same node, and its colour; each object
    on a link of :data:`PART_COLORS` is drawn in that colour.
    """
    link = {obj.name: robot.model.frames[obj.parentFrame].name for obj in robot.visual_model.geometryObjects}
    recolor = {name for name, frame in link.items() if frame in PART_COLORS}
    if not replace and not recolor:
        return robot.visual_model
    stand_ins = _collision_stand_ins(robot)
    model = pin.GeometryModel()
    for obj in robot.visual_model.geometryObjects:
        if obj.name not in replace or obj.name not in stand_ins:
            new = obj.copy()
            if obj.name in recolor:
                new.meshColor = np.array(PART_COLORS[link[obj.name]], dtype=float)
            model.addGeometryObject(new)
            continue
        for i, c in enumerate(stand_ins[obj.name]):
            new = c.copy()
            new.name = obj.name if i == 0 else f"{obj.name}_collision{i}"
            new.meshColor = obj.meshColor
            model.addGeometryObject(new)
    return model


def _joint_axis(robot: Robot, joint: str) -> FloatArray:
    kind = robot.model.joints[robot.joint_id(joint)].shortname()
    for letter, axis in (("X", [1.0, 0, 0]), ("Y", [0, 1.0, 0]), ("Z", [0, 0, 1.0])):
        if kind.endswith(letter):
            return np.array(axis)
    jm = robot.model.joints[robot.joint_id(joint)].extract()
    return np.asarray(getattr(jm, "axis", [0.0, 0.0, 1.0]), dtype=float)


class Viewer:
    """A robot in Meshcat, with results drawn over it.

    Args:
        robot: The robot to draw.
        zmq_url: Attach to a running viewer server, ``tcp://HOST:PORT`` (``lapgrasp viewer`` prints it).
        live: Start a viewer server of our own (on ``host``) when no ``zmq_url`` is given.
            Without either, the viewer works offline: recording and HTML export.
        host: Address for the server this viewer starts (127.0.0.1 unless you mean otherwise:
            its ZeroMQ socket is unauthenticated, so another address warns).
        geometry: ``"auto"`` (the visual meshes, unless :meth:`record` finds the replay would exceed its
            budget: then each visual mesh over :data:`LARGE_MESH` bytes is drawn from its link's collision
            meshes, and the page's title and :attr:`note` say which links), ``"visual"`` or ``"collision"``
            (every visual mesh that has collision meshes on its link). Primitives (the grasper's
            cylinders and boxes) are always the visual ones.

    Raises:
        ViewerError: ``geometry`` is none of those, ``zmq_url`` is not ``tcp://HOST:PORT``, the server
            cannot be started, or it does not answer within 5 s.
    """

    @keywords_were_positional
    def __init__(self, robot: Robot, zmq_url: str | None = None, *, live: bool = False, host: str = DEFAULT_HOST,
                 geometry: str = "auto") -> None:
        if geometry not in GEOMETRIES:
            raise ViewerError(f"geometry must be one of {', '.join(map(repr, GEOMETRIES))}, got {geometry!r}")
        require("meshcat", "viewer", "the viewer")
        import meshcat

        self.robot = robot
        self.geometry = geometry
        #: The links drawn from their collision meshes instead of their visual ones.
        self.simplified: list[str] = []
        #: Why ``geometry="auto"`` drew them so (for the command line to print), or "".
        self.note = ""
        self._replace: list[str] = []  # the visual geometry objects drawn from collision meshes
        self.server = ViewerServer(host=host) if live and zmq_url is None else None
        try:
            self.window = SceneWindow(zmq_url if zmq_url is not None else
                                      self.server.zmq_url if self.server is not None else None)
        except ViewerError:
            self.close()
            raise
        self.vis = meshcat.Visualizer(window=self.window)
        for node in ("/Grid", "/Axes"):  # metres-wide grid and axes dwarf a 10 mm wrist
            self.vis[node].set_property("visible", value=False)
        self._robots: dict[str, tuple[Robot, Any]] = {}  # each drawn robot and its MeshcatVisualizer
        self._offsets: dict[str, FloatArray] = {}  # each drawn robot's shift [m]
        self._rgba: dict[str, list[float] | None] = {}
        self._materials: dict[str, dict[str, Any] | None] = {}
        self._shown: dict[str, FloatArray] = {}  # each drawn robot's last configuration
        self._scenario: str | None = None
        self._controller: str | None = None
        if geometry == "collision":
            self._use_collision_meshes(list(_collision_stand_ins(robot)))
        self.add_robot("robot", robot)

    # -- scene ---------------------------------------------------------------

    @property
    def url(self) -> str | None:
        """The page of the live viewer, or ``None`` offline."""
        return self.window.web_url

    def add_robot(self, name: str, robot: Robot, rgba: Sequence[float] | None = None,
                  offset: ArrayLike = (0.0, 0.0, 0.0), material: dict[str, Any] | None = None) -> None:
        """Draw ``robot`` under node ``name``, optionally in one colour and shifted by ``offset`` [m].

        Drawing a name again redraws it (in the viewer's current geometry), in the pose it was shown in.

        Args:
            name: The robot's node in the scene.
            robot: The robot to draw.
            rgba: One colour for every part, ``[r, g, b, a]`` in [0, 1]; default: the meshes' own.
            offset: Its shift [m] in the world frame.
            material: three.js material properties given to every part (the ghost's :data:`GHOST_MATERIAL`).
        """
        from pinocchio.visualize import MeshcatVisualizer

        viz = MeshcatVisualizer(robot.model, robot.collision_model, _visual_model(robot, self._replace))
        viz.initViewer(viewer=self.vis)
        if material:
            prefix = f"/meshcat/{name}/"

            def rewrite(data: dict[str, Any]) -> dict[str, Any]:
                if data.get("type") == "set_object" and str(data.get("path", "")).startswith(prefix):
                    for m in data["object"].get("materials", []):
                        m.update(material)
                return data

            self.window.rewrite = rewrite
        try:
            viz.loadViewerModel(rootNodeName=name, visual_color=None if rgba is None else list(rgba))
        finally:
            self.window.rewrite = None
        self.vis[name].set_transform(_translation(offset))
        self._robots[name] = (robot, viz)
        self._offsets[name] = np.asarray(offset, dtype=float)
        self._rgba[name] = None if rgba is None else list(rgba)
        self._materials[name] = dict(material) if material else None
        self.display(self._shown.get(name, robot.neutral()), name)

    def _use_collision_meshes(self, names: Sequence[str]) -> None:
        """Draw the visual objects ``names`` from their links' collision meshes, in every robot drawn so far."""
        stand_ins = _collision_stand_ins(self.robot)
        self._replace = [n for n in names if n in stand_ins]
        frames = {obj.name: self.robot.model.frames[obj.parentFrame].name
                  for obj in self.robot.visual_model.geometryObjects}
        self.simplified = [frames[n] for n in self._replace]
        for name, (robot, _) in list(self._robots.items()):
            self.add_robot(name, robot, self._rgba[name], self._offsets[name], self._materials[name])

    def _placements(self, name: str, q: FloatArray) -> list[tuple[str, FloatArray]]:
        """(node, transform) of every visual geometry of robot ``name`` at ``q``."""
        from pinocchio.visualize.meshcat_visualizer import applyScalingOnHomegeneousTransform

        robot, viz = self._robots[name]
        pin.forwardKinematics(viz.model, viz.data, q)
        pin.updateGeometryPlacements(viz.model, viz.data, viz.visual_model, viz.visual_data)
        out = []
        for i, obj in enumerate(viz.visual_model.geometryObjects):
            T = applyScalingOnHomegeneousTransform(viz.visual_data.oMg[i].homogeneous, obj.meshScale)
            out.append((viz.getViewerNodeName(obj, pin.GeometryType.VISUAL), T))
        return out

    def display(self, q: ArrayLike, name: str = "robot") -> None:
        """Place robot ``name`` at configuration ``q``.

        Args:
            q: The configuration, ``(nq,)``.
            name: The robot's node (:meth:`add_robot`).
        """
        q = np.asarray(q, dtype=float)
        for node, T in self._placements(name, q):
            self.vis[node].set_transform(T)
        self._shown[name] = q

    def look_at(self, target: ArrayLike, distance: float, direction: ArrayLike = (0.35, -0.92, 0.15)) -> None:
        """Aim the camera at ``target`` [m] from ``distance`` [m] along ``direction``.

        meshcat's orbit controls always look at the world origin (moving the
        camera node moves the camera, not what it looks at), so the scene is
        shifted to bring ``target`` to the origin instead. The near clipping
        plane is put at :data:`NEAR_PLANE` of ``distance``.

        Args:
            target: What the camera looks at [m], world frame.
            distance: The camera's distance from it [m].
            direction: The camera's offset from the target per metre of ``distance``, world frame, z up;
                default: from the side, a little above.
        """
        self.vis.set_transform(_translation(-np.asarray(target, dtype=float)))
        d = distance * np.asarray(direction, dtype=float)  # world offset of the camera
        camera = self.vis["/Cameras/default/rotated/<object>"]
        camera.set_property("position", [d[0], d[2], -d[1]])
        camera.set_property("near", float(NEAR_PLANE * distance))

    def _update_page(self) -> None:
        """The HTML page's title: the scenario shown, its controller, and the links drawn from collision meshes."""
        named = ", ".join(x for x in (self._scenario, self._controller) if x)
        title = "lapgrasp replay" + (f": {named}" if named else "")
        if self.simplified:
            title += f" (collision meshes for {_name_list(self.simplified)})"
        self.window.title = title

    # -- results ---------------------------------------------------------------

    def _check(self, result: SimulationResult, robot: Robot) -> None:
        if list(result.joint_names) != robot.joint_names:
            raise ViewerError(f"the result is for joints {list(result.joint_names)}; the robot has "
                              f"{robot.joint_names}: load the robot the result was simulated on")

    @staticmethod
    def _ghost_default(result: SimulationResult) -> bool:
        """Whether a ghost is drawn unless asked: for joint-space runs.

        A task-space run's ``q_ref`` is its posture task's reference (the start pose, unless the scenario
        gives one), not a configuration its path asks for.
        """
        return not _task_space(result)

    @keywords_were_positional
    def show_result(self, result: SimulationResult, compare: SimulationResult | None = None, *,
                    ghost: bool | None = None, arrows: bool | None = None) -> None:
        """Draw the static overlays of ``result`` (and ``compare`` beside it).

        They are the tip paths, the ghost, the arrows, and for a run through a trocar the wall, the trocar,
        the RCM and the shaft line.

        Args:
            result: The run.
            compare: A second run, drawn on a second robot beside the first; none when ``None``.
            ghost: Draw the desired configuration, translucent; default: for joint-space runs only.
            arrows: Draw the disturbance torque at each joint; default: unless the run is through a trocar
                (its tremor is a force at the tip, and the wrist's arrows would cover the stitch).
        """
        import meshcat.geometry as mg

        self._check(result, self.robot)
        ghost = self._ghost_default(result) if ghost is None else ghost
        arrows = not _has_rcm(result) if arrows is None else arrows
        runs: list[tuple[str, SimulationResult]] = [("robot", result)]
        if compare is not None:
            self._check(compare, self.robot)
            if "robot_b" not in self._robots:
                self.add_robot("robot_b", self.robot, offset=[0.0, 1.5 * self._extent(result), 0.0])
            runs.append(("robot_b", compare))
        for name, res in runs:
            offset = self._offsets[name]
            for kind, pts, color in (("actual", res.tip, ACTUAL_COLOR), ("desired", res.tip_ref, DESIRED_COLOR)):
                geometry = mg.PointsGeometry((pts + offset).T.astype(np.float32))
                self.vis[f"paths/{name}/{kind}"].set_object(mg.Line(geometry, mg.LineBasicMaterial(color=color)))
            if ghost:
                ghost_name = f"ghost_{name}"
                if ghost_name not in self._robots:
                    self.add_robot(ghost_name, self.robot, rgba=GHOST_RGBA, offset=offset, material=GHOST_MATERIAL)
                self.display(res.q_ref[0], ghost_name)
            if arrows:
                radius = self._arrow_size([res])[1]
                for joint in self.robot.joint_names:
                    base = f"disturbance/{name}/{joint}"
                    material = mg.MeshLambertMaterial(color=ARROW_COLOR)
                    self.vis[f"{base}/shaft"].set_object(mg.Cylinder(1.0, radius), material)
                    self.vis[f"{base}/head"].set_object(
                        mg.Cylinder(4 * radius, radiusTop=0.0, radiusBottom=2.5 * radius), material)
            if _has_rcm(res):
                self._draw_trocar(name, res)
        self.window.legend = self._legend(runs, ghost=ghost, arrows=arrows)
        self.window.heading = []
        for name, res in runs:
            where = {"robot": " (left)", "robot_b": " (right)"}[name] if compare is not None else ""
            self.window.heading += [(f"{res.info.get('scenario') or 'a saved run'}{where}", "run"),
                                    (f"controller: {res.info.get('controller') or 'not recorded'}", "controller"),
                                    (metrics_line(res), "metrics")]
        self._scenario = result.info.get("scenario")
        self._controller = result.info.get("controller")
        self._update_page()
        self._frame_camera(result)

    def _legend(self, runs: Sequence[tuple[str, SimulationResult]], *, ghost: bool,
                arrows: bool) -> list[str | list[str | Swatch]]:
        """The page's legend of what :meth:`show_result` drew for ``runs`` ((name, result) pairs)."""
        legend: list[str | list[str | Swatch]] = [[Swatch("line", ACTUAL_COLOR), "actual tip path"],
                                            [Swatch("line", DESIRED_COLOR), "desired tip path"]]
        if ghost:
            legend.append([Swatch("ghost", DESIRED_COLOR), "ghost: the desired configuration (translucent)"])
        if arrows:
            scale = self._arrow_size([r for _, r in runs])[0]
            peak = max(float(np.max(np.abs(r.disturbance))) for _, r in runs)
            text = (f"disturbance torque, along each joint's axis: {0.01 / scale:.3g} N m per cm of arrow "
                    f"(peak {peak:.3g} N m: {_length(peak * scale)})" if scale > 0 else
                    "disturbance torque, along each joint's axis: none in this run")
            legend.append([Swatch("arrow", ARROW_COLOR), text])
        if any(_has_rcm(r) for _, r in runs):
            legend.append(_rcm_legend_entry())
        return legend

    def _draw_trocar(self, name: str, res: SimulationResult) -> None:
        """The abdominal wall, the trocar's ring and the RCM of run ``name``; its shaft line at the first sample.

        Nodes ``trocar/NAME/wall``, ``.../ring``, ``.../rcm_point`` and ``.../shaft_line``, whose children
        (one per colour band, named with its range) are shown one at a time.
        """
        import meshcat.geometry as mg

        base = f"trocar/{name}"
        point = np.asarray(res.info["rcm"], dtype=float) + self._offsets[name]
        normal = _align(np.array([0.0, 0.0, 1.0]), _entry(res))  # the wall's and the ring's z along the entry
        self.vis[f"{base}/wall"].set_object(
            mg.Box([WALL_SIZE, WALL_SIZE, WALL_THICKNESS]),
            mg.MeshLambertMaterial(color=WALL_COLOR, opacity=WALL_OPACITY, depthWrite=False))
        self.vis[f"{base}/wall"].set_transform(_pose(normal, point))
        self.vis[f"{base}/ring"].set_object(_torus(RING_RADIUS, RING_TUBE), mg.MeshLambertMaterial(color=RING_COLOR))
        self.vis[f"{base}/ring"].set_transform(_pose(normal, point))
        self.vis[f"{base}/rcm_point"].set_object(  # over everything: the shaft passes through it
            mg.Sphere(RCM_POINT_RADIUS), mg.MeshBasicMaterial(color=RCM_POINT_COLOR, opacity=0.95, depthTest=False))
        self.vis[f"{base}/rcm_point"].set_transform(_translation(point))
        for band, node in _band_nodes().items():
            self.vis[f"{base}/shaft_line/{node}"].set_object(mg.Cylinder(SHAFT_LINE_LENGTH, SHAFT_LINE_RADIUS),
                                                             mg.MeshLambertMaterial(color=RCM_COLORS[band]))
        (T,), (band,) = self._shaft_lines(name, res, np.array([0]))
        self.vis[f"{base}/shaft_line"].set_transform(T)
        for b, node in _band_nodes().items():
            self.vis[f"{base}/shaft_line/{node}"].set_property("visible", b == band)

    def _shaft_lines(self, name: str, res: SimulationResult, ks: IntArray) -> tuple[FloatArray, list[str]]:
        """The shaft line's transform at samples ``ks``, and its colour band (:func:`rcm_band` of the RCM error).

        The line is centred where the instrument axis passes the trocar, along it.
        """
        from ..trocar import axis_points

        if res.rcm_error is None:
            raise ViewerError("a shaft line needs a run through a trocar: this one has no RCM error")
        ps, pw = axis_points(self.robot, res.q[ks])
        u = (pw - ps) / np.linalg.norm(pw - ps, axis=1, keepdims=True)
        trocar = np.asarray(res.info["rcm"], dtype=float)
        nearest = ps + np.sum((trocar - ps) * u, axis=1, keepdims=True) * u + self._offsets[name]
        transforms = np.array([_pose(_align_y(uk), ck) for uk, ck in zip(u, nearest, strict=True)])
        return transforms, [rcm_band(float(e)) for e in res.rcm_error[ks]]

    def _region(self, result: SimulationResult) -> tuple[FloatArray, float]:
        """Centre and size [m] of what moves: the free joints and both tip paths (and the trocar).

        The camera frames it and the arrows are scaled to it, so the 10 mm wrist
        of the grasper fills the view as the 2 m arm of Section 5 does.
        """
        robot = self.robot
        pin.forwardKinematics(robot.model, robot.data, result.q[0])
        joints = np.array([robot.data.oMi[robot.joint_id(j)].translation for j in robot.joint_names])
        parts = [joints, result.tip, result.tip_ref]
        if _has_rcm(result):
            parts.append(np.asarray(result.info["rcm"], dtype=float)[None])
        points = np.vstack(parts)
        lo, hi = points.min(axis=0), points.max(axis=0)
        return 0.5 * (lo + hi), max(float(np.linalg.norm(hi - lo)), 1e-3)

    def _extent(self, result: SimulationResult) -> float:
        return self._region(result)[1]

    def _frame_camera(self, result: SimulationResult) -> None:
        center, size = self._region(result)
        if "robot_b" in self._robots:
            shift = self._offsets["robot_b"]
            center = center + 0.5 * shift
            size += float(np.linalg.norm(shift))
        distance = FRAME_DISTANCE * size  # the near plane follows it (look_at): the 20 mm wrist as the 2 m arm
        if _has_rcm(result):  # closer, and from higher up
            self.look_at(center, 0.8 * distance, direction=TROCAR_VIEW)
        else:
            self.look_at(center, distance)

    def _arrow_transforms(self, name: str, res: SimulationResult, k: int, scale: float,
                          radius: float) -> list[tuple[str, FloatArray, FloatArray, float]]:
        """(node, shaft transform, head transform, length) of each joint's disturbance arrow at sample ``k``."""
        robot = self.robot
        pin.forwardKinematics(robot.model, robot.data, res.q[k])
        offset = self._offsets[name]
        out = []
        for j, joint in enumerate(robot.joint_names):
            oMi = robot.data.oMi[robot.joint_id(joint)]
            d = float(res.disturbance[k, j])
            length = max(abs(d) * scale, 1e-6)
            axis = np.sign(d or 1.0) * (oMi.rotation @ _joint_axis(robot, joint))
            R = _align_y(axis)
            origin = oMi.translation + offset
            out.append((f"disturbance/{name}/{joint}", _pose(R, origin + axis * length / 2),
                        _pose(R, origin + axis * (length + 2 * radius)), length))
        return out

    def _arrow_size(self, results: Sequence[SimulationResult]) -> tuple[float, float]:
        """Arrow length per unit torque [m/(N m)] and shaft radius [m], from the first run's region."""
        extent = self._extent(results[0])
        peak = max(float(np.max(np.abs(r.disturbance))) for r in results)
        return (0.3 * extent / peak if peak > 0 else 0.0), 0.01 * extent

    def _frames(self, result: SimulationResult, fps: float) -> IntArray:
        step = max(1, int(round(1.0 / (fps * result.dt))))
        return np.arange(0, result.t.size, step)

    def _animated_nodes(self, runs: Sequence[tuple[str, SimulationResult]], *, ghost: bool, arrows: bool) -> int:
        """How many nodes each animation frame moves."""
        return sum(len(self._robots[n][1].visual_model.geometryObjects) * (2 if ghost else 1) +
                   (2 * len(self.robot.joint_names) if arrows else 0) + (2 if _has_rcm(r) else 0) for n, r in runs)

    @keywords_were_positional
    def record(self, result: SimulationResult, compare: SimulationResult | None = None, fps: float | None = None,
               *, ghost: bool | None = None, arrows: bool | None = None, budget: int = HTML_BUDGET) -> int:
        """Record ``result`` (and ``compare`` beside it) as a Meshcat animation.

        Args:
            result: The run.
            compare: A second run, recorded on a second robot beside the first; none when ``None``.
            fps: Frames per simulated second; default: as many as fit ``budget``, from 10 to 30
                (a robot whose meshes alone exceed the budget gets 10, with a warning).
            ghost: Draw and animate the desired configuration; default: for joint-space runs only.
            arrows: Draw and animate the disturbance torques; default: unless the run is through a trocar.
            budget: Target size [bytes] of the HTML replay, used to subsample frames, and under
                ``geometry="auto"`` to choose between the visual and the collision meshes.

        Returns:
            The number of animation frames.
        """
        import meshcat.animation

        ghost = self._ghost_default(result) if ghost is None else ghost
        arrows = not _has_rcm(result) if arrows is None else arrows
        self.show_result(result, compare, ghost=ghost, arrows=arrows)
        self.window.t0 = float(result.t[0])  # the page's controls show the run's time
        runs: list[tuple[str, SimulationResult]] = [("robot", result)]
        if compare is not None:
            runs.append(("robot_b", compare))
        per_node = 260  # [bytes] per node and frame: position + quaternion, msgpack then base64
        base = len(self.window.html())
        estimate = (base + per_node * self._animated_nodes(runs, ghost=ghost, arrows=arrows) * (fps or MIN_FPS)
                    * result.duration)
        if self.geometry == "auto" and not self._replace and estimate > budget:
            base = self._simplify_large_meshes(base)
        per_frame = per_node * self._animated_nodes(runs, ghost=ghost, arrows=arrows)
        if fps is None:
            # below 10 fps the per-part interpolation of poses pulls the links apart between frames
            fps = float(np.clip((budget - base) / max(per_frame * result.duration, 1.0), MIN_FPS, 30.0))
            if base + per_frame * fps * result.duration > budget:
                hint = ("; Viewer(robot, geometry='collision') draws the collision meshes"
                        if self.geometry == "visual" and _collision_stand_ins(self.robot) else "")
                warnings.warn(f"the scene alone takes {base / 1e6:.1f} MB (meshes): the replay will exceed "
                              f"{budget / 1e6:.1f} MB at {MIN_FPS:g} frames per second{hint}", UserWarning,
                              stacklevel=3)  # the caller of record(), past the keyword shim
        frames = self._frames(result, fps)
        rate = 1.0 / (frames[1] - frames[0]) / result.dt if frames.size > 1 else fps
        anim = meshcat.animation.Animation(default_framerate=rate)
        scale, radius = self._arrow_size([r for _, r in runs])
        lines = {name: self._shaft_lines(name, res, frames) for name, res in runs if _has_rcm(res)}
        bands = _band_nodes()
        for i, k in enumerate(frames):
            with anim.at_frame(self.vis, i) as frame:
                for name, res in runs:
                    for node, T in self._placements(name, res.q[k]):
                        frame[node].set_transform(T)
                    if ghost:
                        for node, T in self._placements(f"ghost_{name}", res.q_ref[k]):
                            frame[node].set_transform(T)
                    if arrows:
                        for base_node, shaft, head, length in self._arrow_transforms(name, res, k, scale, radius):
                            frame[f"{base_node}/shaft"].set_transform(shaft)
                            frame[f"{base_node}/shaft"].set_property("scale", "vector3", [1.0, length, 1.0])
                            frame[f"{base_node}/head"].set_transform(head)
                    if name in lines:
                        transforms, band = lines[name]
                        frame[f"trocar/{name}/shaft_line"].set_transform(transforms[i])
                        if i == 0 or i == frames.size - 1 or band[i] != band[i - 1]:  # discrete: keys at changes
                            for b, node in bands.items():
                                frame[f"trocar/{name}/shaft_line/{node}"].set_property("visible", "boolean",
                                                                                       b == band[i])
        self.vis.set_animation(anim, play=True, repetitions=1)
        return int(frames.size)

    def _simplify_large_meshes(self, base: int) -> int:
        """Draw the visual meshes over :data:`LARGE_MESH` from collision meshes, and say so in :attr:`note`.

        Args:
            base: The size [bytes] of the page without its animation, with the visual meshes.

        Returns:
            That size with the meshes drawn now (``base`` when none was replaced).
        """
        visual = {obj.name: obj for obj in self.robot.visual_model.geometryObjects}
        large = [n for n in _collision_stand_ins(self.robot) if _mesh_bytes(visual[n]) > LARGE_MESH]
        if not large:
            return base
        self._use_collision_meshes(large)
        self.note = (f"{_name_list(self.simplified)} drawn from collision meshes: the visual ones make a "
                     f"{base / 1e6:.0f} MB page (Viewer(robot, geometry='visual') keeps them)")
        self._update_page()
        return len(self.window.html())

    @keywords_were_positional
    def play(self, result: SimulationResult, speed: float = 1.0, fps: float = 30.0, *, ghost: bool | None = None,
             arrows: bool | None = None) -> None:
        """Play ``result`` live, ``speed`` times real time (needs a live viewer).

        Args:
            result: The run.
            speed: How many times real time, > 0.
            fps: Frames per simulated second.
            ghost: Draw and move the desired configuration; default: for joint-space runs only.
            arrows: Draw and move the disturbance torques; default: unless the run is through a trocar.

        Raises:
            ViewerError: An offline viewer, or a ``speed`` that is not > 0.
        """
        if self.window.zmq_url is None:
            raise ViewerError("play() needs a live viewer: Viewer(robot, live=True) or zmq_url=...")
        if not speed > 0:
            raise ViewerError(f"speed must be > 0, got {speed}")
        ghost = self._ghost_default(result) if ghost is None else ghost
        arrows = not _has_rcm(result) if arrows is None else arrows
        self.show_result(result, None, ghost=ghost, arrows=arrows)
        scale, radius = self._arrow_size([result])
        frames = self._frames(result, fps)
        lines = self._shaft_lines("robot", result, frames) if _has_rcm(result) else None
        shown: str | None = None
        start = time.monotonic()
        for i, k in enumerate(frames):
            self.display(result.q[k])
            if ghost:
                self.display(result.q_ref[k], "ghost_robot")
            if arrows:
                for base, shaft, head, length in self._arrow_transforms("robot", result, k, scale, radius):
                    self.vis[f"{base}/shaft"].set_transform(shaft @ np.diag([1.0, length, 1.0, 1.0]))
                    self.vis[f"{base}/head"].set_transform(head)
            if lines is not None:
                self.vis["trocar/robot/shaft_line"].set_transform(lines[0][i])
                if lines[1][i] != shown:
                    shown = lines[1][i]
                    for b, node in _band_nodes().items():
                        self.vis[f"trocar/robot/shaft_line/{node}"].set_property("visible", b == shown)
            wait = start + result.t[k] / speed - time.monotonic()
            if wait > 0:
                time.sleep(wait)

    # -- output ----------------------------------------------------------------

    def to_html(self) -> str:
        """The whole scene, animation included, as a self-contained HTML page."""
        return self.window.html()

    def save_html(self, path: str | Path) -> Path:
        """Write :meth:`to_html` to ``path`` (atomically); return the path.

        Args:
            path: The HTML file to write.
        """
        path = Path(path)
        atomic_write_text(path, self.to_html())
        return path

    def jupyter_cell(self, height: int = 420) -> HTML:
        """The viewer inline in a notebook: the live page, or the scene as a self-contained frame.

        Args:
            height: The frame's height [pixels] (it can be resized).
        """
        from IPython.display import HTML

        page = self.url if self.url else self.to_html()  # the server's URL is its own text: escaped too
        src = f'{"src" if self.url else "srcdoc"}="{html.escape(page, quote=True)}"'
        return HTML(  # type: ignore[no-untyped-call]  # IPython's HTML.__init__ has no annotations
            f'<div style="height: {int(height)}px; width: 100%; resize: both; overflow: hidden">'
            f'<iframe {src} style="width: 100%; height: 100%; border: none"></iframe></div>')

    def _repr_html_(self) -> str:
        return cast(str, self.jupyter_cell().data)

    def close(self) -> None:
        """Disconnect, and stop the server this viewer started."""
        window: SceneWindow | None = getattr(self, "window", None)  # a viewer whose __init__ failed has none
        if window is not None:
            window.close()
        server: ViewerServer | None = getattr(self, "server", None)
        if server is not None:
            server.stop()

    def __enter__(self) -> Viewer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _translation(offset: ArrayLike) -> FloatArray:
    T = np.eye(4)
    T[:3, 3] = offset
    return T
