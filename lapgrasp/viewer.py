"""The Meshcat bridge: a robot, its tracking and the tremor, in the browser.

:class:`Viewer` draws a robot from its visual geometry (Pinocchio's
MeshcatVisualizer) and a :class:`~lapgrasp.results.SimulationResult` over it:
the actual and desired tip paths as polylines, a translucent ghost at the
desired configuration, the disturbance torque as an arrow along each joint's
axis whose length follows its magnitude, and optionally a second result
beside the first. It records the run as a Meshcat animation (the browser's
animation controls scrub it), plays it live in real time or at a chosen
speed, and exports a self-contained HTML replay that opens offline.

Every scene command is kept in a scene tree on the client, the way meshcat's
own server keeps it, so HTML export needs no server; a live viewer also sends
each command to a server (:mod:`lapgrasp.viewer_server`, loopback only).
"""

from __future__ import annotations

import html
import re
import time
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pinocchio as pin

from ._io import require
from .description import atomic_write_text
from .model import Robot
from .viewer_server import DEFAULT_HOST, ViewerError, ViewerServer, check_zmq_url

if TYPE_CHECKING:  # pragma: no cover
    from .results import SimulationResult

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


class SceneWindow:
    """A meshcat window that keeps the scene tree, and sends to a server if given one.

    Args:
        zmq_url: A running viewer server's ZeroMQ address, ``tcp://HOST:PORT``, or ``None`` (offline).
        timeout: Seconds to wait for the server's answer to any command.

    Raises:
        ViewerError: ``zmq_url`` is not of that form, the server does not answer within
            ``timeout``, or it answers with something other than its web address.
    """

    def __init__(self, zmq_url: str | None = None, timeout: float = CONNECT_TIMEOUT):
        from meshcat.servers.tree import SceneTree

        self.tree = SceneTree()
        self.zmq_url = None if zmq_url is None else check_zmq_url(zmq_url)
        self.web_url: str | None = None
        self.timeout = timeout
        self._socket = None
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

        if self._socket is not None:
            self._socket.close(linger=0)
        socket = zmq.Context.instance().socket(zmq.REQ)
        socket.setsockopt(zmq.LINGER, 0)
        socket.setsockopt(zmq.RCVTIMEO, int(self.timeout * 1000))
        socket.setsockopt(zmq.SNDTIMEO, int(self.timeout * 1000))
        socket.setsockopt(zmq.IPV6, 1)  # tcp://[::1]:PORT; IPv4 addresses connect as before
        socket.connect(self.zmq_url)
        self._socket = socket

    def _request(self, frames: list[bytes]) -> bytes:
        import zmq

        try:
            self._socket.send_multipart(frames)
            return self._socket.recv()
        except zmq.Again as e:
            self._socket.close(linger=0)
            self._socket = None
            raise ViewerError(f"no viewer server answered at {self.zmq_url} within {self.timeout:g} s; "
                              "start one with `lapgrasp viewer` or let the viewer start its own") from e

    def send(self, command) -> None:
        """Record ``command`` in the scene tree and forward it to the server, if any."""
        import umsgpack
        from meshcat.servers.tree import find_node

        data = command.lower()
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
        """The scene as one self-contained HTML page (meshcat's viewer inlined)."""
        from meshcat.servers.tree import walk
        from meshcat.servers.zmqserver import VIEWER_ROOT, create_command

        commands = []
        for node in walk(self.tree):
            for packed in ([node.object] if node.object else []) + node.properties + \
                          ([node.transform] if node.transform else []) + ([node.animation] if node.animation else []):
                commands.append(create_command(packed))
        script = (Path(VIEWER_ROOT) / "main.min.js").read_text(encoding="utf-8")
        return (
            "<!DOCTYPE html>\n<html>\n<head><meta charset=utf-8><title>lapgrasp replay</title>\n"
            "<style>body {margin: 0;} #meshcat-pane {width: 100vw; height: 100vh; overflow: hidden;}</style>\n"
            "</head>\n<body>\n<div id=\"meshcat-pane\"></div>\n<script>\n" + script + "\n</script>\n<script>\n"
            "var viewer = new MeshCat.Viewer(document.getElementById(\"meshcat-pane\"));\n"
            + "".join(commands) + "\n</script>\n</body>\n</html>\n"
        )

    def close(self) -> None:
        """Close the connection to the server."""
        if self._socket is not None:
            self._socket.close(linger=0)
            self._socket = None


def _align_y(axis: np.ndarray) -> np.ndarray:
    """A rotation taking the y axis (meshcat's cylinder axis) to unit ``axis``."""
    y = np.array([0.0, 1.0, 0.0])
    c = float(y @ axis)
    if c < -1 + 1e-12:
        return np.diag([1.0, -1.0, -1.0])
    k = np.cross(y, axis)
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + K + K @ K / (1 + c)


def _joint_axis(robot: Robot, joint: str) -> np.ndarray:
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

    Raises:
        ViewerError: ``zmq_url`` is not ``tcp://HOST:PORT``, the server cannot be started, or it
            does not answer within 5 s.
    """

    def __init__(self, robot: Robot, zmq_url: str | None = None, live: bool = False, host: str = DEFAULT_HOST):
        require("meshcat", "viewer", "the viewer")
        import meshcat

        self.robot = robot
        self.server = ViewerServer(host=host) if live and zmq_url is None else None
        try:
            self.window = SceneWindow(zmq_url if zmq_url is not None else
                                      self.server.zmq_url if self.server else None)
        except ViewerError:
            self.close()
            raise
        self.vis = meshcat.Visualizer(window=self.window)
        for node in ("/Grid", "/Axes"):  # metres-wide grid and axes dwarf a 10 mm wrist
            self.vis[node].set_property("visible", False)
        self._robots: dict[str, tuple[Robot, object]] = {}
        self._offsets: dict[str, np.ndarray] = {}  # each drawn robot's shift [m]
        self.add_robot("robot", robot)

    # -- scene ---------------------------------------------------------------

    @property
    def url(self) -> str | None:
        """The page of the live viewer, or ``None`` offline."""
        return self.window.web_url

    def add_robot(self, name: str, robot: Robot, rgba: Sequence[float] | None = None,
                  offset: Sequence[float] = (0.0, 0.0, 0.0)) -> None:
        """Draw ``robot`` under node ``name``, optionally in one colour and shifted by ``offset`` [m]."""
        from pinocchio.visualize import MeshcatVisualizer

        viz = MeshcatVisualizer(robot.model, robot.collision_model, robot.visual_model)
        viz.initViewer(viewer=self.vis)
        viz.loadViewerModel(rootNodeName=name, visual_color=None if rgba is None else list(rgba))
        self.vis[name].set_transform(_translation(offset))
        self._robots[name] = (robot, viz)
        self._offsets[name] = np.asarray(offset, dtype=float)
        self.display(robot.neutral(), name)

    def _placements(self, name: str, q: np.ndarray) -> list[tuple[str, np.ndarray]]:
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

    def display(self, q: np.ndarray, name: str = "robot") -> None:
        """Place robot ``name`` at configuration ``q``."""
        for node, T in self._placements(name, np.asarray(q, dtype=float)):
            self.vis[node].set_transform(T)

    def look_at(self, target: Sequence[float], distance: float) -> None:
        """Aim the camera at ``target`` [m] from ``distance`` [m] (from the side, a little above).

        meshcat's orbit controls always look at the world origin (moving the
        camera node moves the camera, not what it looks at), so the scene is
        shifted to bring ``target`` to the origin instead.
        """
        self.vis.set_transform(_translation(-np.asarray(target, dtype=float)))
        d = distance * np.array([0.35, -0.92, 0.15])  # world (z up) offset of the camera
        self.vis["/Cameras/default/rotated/<object>"].set_property("position", [d[0], d[2], -d[1]])

    # -- results ---------------------------------------------------------------

    def _check(self, result: SimulationResult, robot: Robot) -> None:
        if list(result.joint_names) != robot.joint_names:
            raise ViewerError(f"the result is for joints {list(result.joint_names)}; the robot has "
                              f"{robot.joint_names}: load the robot the result was simulated on")

    def show_result(self, result: SimulationResult, compare: SimulationResult | None = None, ghost: bool = True,
                    arrows: bool = True) -> None:
        """Draw the static overlays of ``result`` (and ``compare`` beside it): tip paths, ghost, arrows."""
        import meshcat.geometry as mg

        self._check(result, self.robot)
        runs = [("robot", result)]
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
                    self.add_robot(ghost_name, self.robot, rgba=GHOST_RGBA, offset=offset)
                self.display(res.q_ref[0], ghost_name)
            if arrows:
                radius = self._arrow_size([res])[1]
                for joint in self.robot.joint_names:
                    base = f"disturbance/{name}/{joint}"
                    material = mg.MeshLambertMaterial(color=ARROW_COLOR)
                    self.vis[f"{base}/shaft"].set_object(mg.Cylinder(1.0, radius), material)
                    self.vis[f"{base}/head"].set_object(
                        mg.Cylinder(4 * radius, radiusTop=0.0, radiusBottom=2.5 * radius), material)
        self._frame_camera(result)

    def _region(self, result: SimulationResult) -> tuple[np.ndarray, float]:
        """Centre and size [m] of what moves: the free joints and both tip paths.

        The camera frames it and the arrows are scaled to it, so the 10 mm wrist
        of the grasper fills the view as the 2 m arm of Section 5 does.
        """
        robot = self.robot
        pin.forwardKinematics(robot.model, robot.data, result.q[0])
        joints = np.array([robot.data.oMi[robot.joint_id(j)].translation for j in robot.joint_names])
        points = np.vstack([joints, result.tip, result.tip_ref])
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
        self.look_at(center, 1.1 * size if size > 0.5 else 4.0 * size)  # small scenes: stand back from the near plane

    def _arrow_transforms(self, name: str, res: SimulationResult, k: int, scale: float, radius: float):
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
            shaft = np.eye(4)
            shaft[:3, :3], shaft[:3, 3] = R, origin + axis * length / 2
            head = np.eye(4)
            head[:3, :3], head[:3, 3] = R, origin + axis * (length + 2 * radius)
            out.append((f"disturbance/{name}/{joint}", shaft, head, length))
        return out

    def _arrow_size(self, results: Sequence[SimulationResult]) -> tuple[float, float]:
        """Arrow length per unit torque [m/(N m)] and shaft radius [m], from the first run's region."""
        extent = self._extent(results[0])
        peak = max(float(np.max(np.abs(r.disturbance))) for r in results)
        return (0.3 * extent / peak if peak > 0 else 0.0), 0.01 * extent

    def _frames(self, result: SimulationResult, fps: float) -> np.ndarray:
        step = max(1, int(round(1.0 / (fps * result.dt))))
        return np.arange(0, result.t.size, step)

    def record(self, result: SimulationResult, compare: SimulationResult | None = None, fps: float | None = None,
               ghost: bool = True, arrows: bool = True, budget: int = HTML_BUDGET) -> int:
        """Record ``result`` (and ``compare`` beside it) as a Meshcat animation.

        Args:
            fps: Frames per simulated second; default: as many as fit ``budget``, from 10 to 30
                (a robot whose meshes alone exceed the budget gets 10, with a warning).
            budget: Target size [bytes] of the HTML replay, used to subsample frames.

        Returns:
            The number of animation frames.
        """
        import meshcat.animation

        self.show_result(result, compare, ghost, arrows)
        runs = [("robot", result)] + ([("robot_b", compare)] if compare is not None else [])
        nodes = sum(len(self._robots[n][1].visual_model.geometryObjects) * (2 if ghost else 1) +
                    (2 * len(self.robot.joint_names) if arrows else 0) for n, _ in runs)
        if fps is None:
            per_frame = 260 * nodes  # [bytes]: position + quaternion per node, msgpack then base64
            base = len(self.window.html())
            # below 10 fps the per-part interpolation of poses pulls the links apart between frames
            fps = float(np.clip((budget - base) / max(per_frame * result.duration, 1.0), MIN_FPS, 30.0))
            if base + per_frame * fps * result.duration > budget:
                warnings.warn(f"the scene alone takes {base / 1e6:.1f} MB (meshes): the replay will exceed "
                              f"{budget / 1e6:.1f} MB at {MIN_FPS:g} frames per second", UserWarning, stacklevel=2)
        frames = self._frames(result, fps)
        rate = 1.0 / (frames[1] - frames[0]) / result.dt if frames.size > 1 else fps
        anim = meshcat.animation.Animation(default_framerate=rate)
        scale, radius = self._arrow_size([r for _, r in runs])
        for i, k in enumerate(frames):
            with anim.at_frame(self.vis, i) as frame:
                for name, res in runs:
                    for node, T in self._placements(name, res.q[k]):
                        frame[node].set_transform(T)
                    if ghost:
                        for node, T in self._placements(f"ghost_{name}", res.q_ref[k]):
                            frame[node].set_transform(T)
                    if arrows:
                        for base, shaft, head, length in self._arrow_transforms(name, res, k, scale, radius):
                            frame[f"{base}/shaft"].set_transform(shaft)
                            frame[f"{base}/shaft"].set_property("scale", "vector3", [1.0, length, 1.0])
                            frame[f"{base}/head"].set_transform(head)
        self.vis.set_animation(anim, play=True, repetitions=1)
        return int(frames.size)

    def play(self, result: SimulationResult, speed: float = 1.0, fps: float = 30.0, ghost: bool = True,
             arrows: bool = True) -> None:
        """Play ``result`` live, ``speed`` times real time (needs a live viewer)."""
        if self.window.zmq_url is None:
            raise ViewerError("play() needs a live viewer: Viewer(robot, live=True) or zmq_url=...")
        if not speed > 0:
            raise ViewerError(f"speed must be > 0, got {speed}")
        self.show_result(result, None, ghost, arrows)
        scale, radius = self._arrow_size([result])
        start = time.monotonic()
        for k in self._frames(result, fps):
            self.display(result.q[k])
            if ghost:
                self.display(result.q_ref[k], "ghost_robot")
            if arrows:
                for base, shaft, head, length in self._arrow_transforms("robot", result, k, scale, radius):
                    self.vis[f"{base}/shaft"].set_transform(shaft @ np.diag([1.0, length, 1.0, 1.0]))
                    self.vis[f"{base}/head"].set_transform(head)
            wait = start + result.t[k] / speed - time.monotonic()
            if wait > 0:
                time.sleep(wait)

    # -- output ----------------------------------------------------------------

    def to_html(self) -> str:
        """The whole scene, animation included, as a self-contained HTML page."""
        return self.window.html()

    def save_html(self, path: str | Path) -> Path:
        """Write :meth:`to_html` to ``path`` (atomically)."""
        path = Path(path)
        atomic_write_text(path, self.to_html())
        return path

    def jupyter_cell(self, height: int = 420):
        """The viewer inline in a notebook: the live page, or the scene as a self-contained frame."""
        from IPython.display import HTML

        page = self.url if self.url else self.to_html()  # the server's URL is its own text: escaped too
        src = f'{"src" if self.url else "srcdoc"}="{html.escape(page, quote=True)}"'
        return HTML(f'<div style="height: {int(height)}px; width: 100%; resize: both; overflow: hidden">'
                    f'<iframe {src} style="width: 100%; height: 100%; border: none"></iframe></div>')

    def _repr_html_(self) -> str:
        return self.jupyter_cell().data

    def close(self) -> None:
        """Disconnect, and stop the server this viewer started."""
        if getattr(self, "window", None) is not None:
            self.window.close()
        if self.server is not None:
            self.server.stop()

    def __enter__(self) -> Viewer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _translation(offset: Sequence[float]) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = offset
    return T
