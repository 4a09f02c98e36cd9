"""The :class:`Viewer`: a robot in Meshcat with a run drawn over it, recorded, played live, exported as a page."""

from __future__ import annotations

import html
import time
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

import numpy as np

from .._io import atomic_write_text, require
from ..exceptions import ViewerError
from ..model import Robot
from .camera import NEAR_PLANE, framing, region, screen_right
from .page import Swatch, heading, is_task_space, name_list, page_title
from .scene import (
    GEOMETRIES,
    GHOST_MATERIAL,
    GHOST_RGBA,
    LARGE_MESH,
    arrow_legend,
    arrow_size,
    arrow_transforms,
    collision_stand_ins,
    draw_arrows,
    draw_paths,
    mesh_bytes,
    path_legend,
    placements,
    translation,
    visual_model,
)
from .server import DEFAULT_HOST, ViewerServer
from .trocar import band_nodes, draw_trocar, has_rcm, rcm_legend_entry, shaft_lines, wall_legend_entry
from .window import SceneWindow

if TYPE_CHECKING:  # pragma: no cover
    from IPython.display import HTML

    from .._typing import ArrayLike, FloatArray, IntArray
    from ..results import SimulationResult

#: Largest self-contained replay written by default [bytes].
HTML_BUDGET = 4_500_000
#: Fewest animation frames per simulated second a replay is given.
MIN_FPS = 10.0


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
            budget: then each visual mesh over :data:`~lapgrasp.viewer.scene.LARGE_MESH` bytes is drawn from its
            link's collision meshes, and the page's title and :attr:`note` say which links), ``"visual"`` or
            ``"collision"`` (every visual mesh that has collision meshes on its link). Primitives (the grasper's
            cylinders and boxes) are always the visual ones.

    Raises:
        ViewerError: ``geometry`` is none of those, ``zmq_url`` is not ``tcp://HOST:PORT``, the server
            cannot be started, or it does not answer within 5 s.
    """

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
            self._use_collision_meshes(list(collision_stand_ins(robot)))
        self.add_robot("robot", robot)
        self._update_page()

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
            rgba: One colour for every part, ``[r, g, b, a]`` in [0, 1]; default: the greys of
                :func:`~lapgrasp.viewer.scene.visual_model`.
            offset: Its shift [m] in the world frame.
            material: three.js material properties given to every part (the ghost's
                :data:`~lapgrasp.viewer.scene.GHOST_MATERIAL`).
        """
        from pinocchio.visualize import MeshcatVisualizer

        viz = MeshcatVisualizer(robot.model, robot.collision_model, visual_model(robot, self._replace))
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
        self.vis[name].set_transform(translation(offset))
        self._robots[name] = (robot, viz)
        self._offsets[name] = np.asarray(offset, dtype=float)
        self._rgba[name] = None if rgba is None else list(rgba)
        self._materials[name] = dict(material) if material else None
        self.display(self._shown.get(name, robot.neutral()), name)

    def _use_collision_meshes(self, names: Sequence[str]) -> None:
        """Draw the visual objects ``names`` from their links' collision meshes, in every robot drawn so far."""
        stand_ins = collision_stand_ins(self.robot)
        self._replace = [n for n in names if n in stand_ins]
        frames = {obj.name: self.robot.model.frames[obj.parentFrame].name
                  for obj in self.robot.visual_model.geometryObjects}
        self.simplified = [frames[n] for n in self._replace]
        for name, (robot, _) in list(self._robots.items()):
            self.add_robot(name, robot, self._rgba[name], self._offsets[name], self._materials[name])

    def _placements(self, name: str, q: FloatArray) -> list[tuple[str, FloatArray]]:
        """(node, transform) of every visual geometry of robot ``name`` at ``q``."""
        return placements(self._robots[name][1], q)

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
        plane is put at :data:`~lapgrasp.viewer.camera.NEAR_PLANE` of ``distance``.

        Args:
            target: What the camera looks at [m], world frame.
            distance: The camera's distance from it [m].
            direction: The camera's offset from the target per metre of ``distance``, world frame, z up;
                default: from the side, a little above (:data:`~lapgrasp.viewer.camera.SIDE_VIEW`).
        """
        self.vis.set_transform(translation(-np.asarray(target, dtype=float)))
        d = distance * np.asarray(direction, dtype=float)  # world offset of the camera
        camera = self.vis["/Cameras/default/rotated/<object>"]
        camera.set_property("position", [float(d[0]), float(d[2]), float(-d[1])])
        camera.set_property("near", float(NEAR_PLANE * distance))

    def _update_page(self) -> None:
        """Title the page (the scenario, its controller, the links drawn from collision meshes), and publish it."""
        self.window.title = page_title(self._scenario, self._controller, self.simplified)
        self.window.publish()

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
        return not is_task_space(result)

    def show_result(self, result: SimulationResult, compare: SimulationResult | None = None, *,
                    ghost: bool | None = None, arrows: bool | None = None) -> None:
        """Draw the static overlays of ``result`` (and ``compare`` beside it), and frame the camera on them.

        They are the tip paths, the ghost, the arrows, and for a run through a trocar the wall, the trocar,
        the RCM and the shaft line. The camera looks along the tip path's normal when it is planar
        (:func:`~lapgrasp.viewer.camera.framing`); ``compare`` is drawn to the right on the screen.

        Args:
            result: The run.
            compare: A second run, drawn on a second robot beside the first; none when ``None``.
            ghost: Draw the desired configuration, translucent; default: for joint-space runs only.
            arrows: Draw the disturbance torque at each joint; default: unless the run is through a trocar
                (its tremor is a force at the tip, and the wrist's arrows would cover the stitch).
        """
        self._check(result, self.robot)
        ghost = self._ghost_default(result) if ghost is None else ghost
        arrows = not has_rcm(result) if arrows is None else arrows
        view = framing(self.robot, result)
        runs: list[tuple[str, SimulationResult]] = [("robot", result)]
        if compare is not None:
            self._check(compare, self.robot)
            shift = 1.5 * region(self.robot, result)[1] * screen_right(view.direction)
            if "robot_b" not in self._robots or not np.allclose(self._offsets["robot_b"], shift):
                self.add_robot("robot_b", self.robot, offset=shift)
            runs.append(("robot_b", compare))
        radius = arrow_size(self.robot, [r for _, r in runs])[1]
        for name, res in runs:
            offset = self._offsets[name]
            draw_paths(self.vis, name, res, offset)
            if ghost:
                ghost_name = f"ghost_{name}"
                if ghost_name not in self._robots or not np.allclose(self._offsets[ghost_name], offset):
                    self.add_robot(ghost_name, self.robot, rgba=GHOST_RGBA, offset=offset, material=GHOST_MATERIAL)
                self.display(res.q_ref[0], ghost_name)
            if arrows:
                draw_arrows(self.vis, name, self.robot, radius)
            if has_rcm(res):
                draw_trocar(self.vis, name, self.robot, res, offset)
        self.window.legend = self._legend(runs, ghost=ghost, arrows=arrows)
        self.window.heading = heading(runs)
        self._scenario = result.info.get("scenario")
        self._controller = result.info.get("controller")
        self._update_page()
        target, distance = view.target, view.distance
        if compare is not None:  # both robots: the view widens by the shift
            shift = self._offsets["robot_b"]
            target, distance = target + 0.5 * shift, distance + float(np.linalg.norm(shift))
        self.look_at(target, distance, direction=view.direction)

    def _legend(self, runs: Sequence[tuple[str, SimulationResult]], *, ghost: bool,
                arrows: bool) -> list[str | list[str | Swatch]]:
        """The page's legend of what :meth:`show_result` drew for ``runs`` ((name, result) pairs)."""
        legend = path_legend(ghost=ghost)
        if arrows:
            legend.append(arrow_legend(self.robot, [r for _, r in runs]))
        trocar = [r for _, r in runs if has_rcm(r)]
        if trocar:
            legend += [wall_legend_entry(trocar[0]), rcm_legend_entry()]
        return legend

    def _frames(self, result: SimulationResult, fps: float) -> IntArray:
        step = max(1, int(round(1.0 / (fps * result.dt))))
        return np.arange(0, result.t.size, step)

    def _animated_nodes(self, runs: Sequence[tuple[str, SimulationResult]], *, ghost: bool, arrows: bool) -> int:
        """How many nodes each animation frame moves."""
        return sum(len(self._robots[n][1].visual_model.geometryObjects) * (2 if ghost else 1) +
                   (2 * len(self.robot.joint_names) if arrows else 0) + (2 if has_rcm(r) else 0) for n, r in runs)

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
        arrows = not has_rcm(result) if arrows is None else arrows
        self.window.publish_clock(None)  # the animation's time shows, not a live play's
        self.window.t0 = float(result.t[0])  # the page's controls show the run's time
        self.show_result(result, compare, ghost=ghost, arrows=arrows)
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
                        if self.geometry == "visual" and collision_stand_ins(self.robot) else "")
                warnings.warn(f"the scene alone takes {base / 1e6:.1f} MB (meshes): the replay will exceed "
                              f"{budget / 1e6:.1f} MB at {MIN_FPS:g} frames per second{hint}", UserWarning,
                              stacklevel=2)
        frames = self._frames(result, fps)
        rate = 1.0 / (frames[1] - frames[0]) / result.dt if frames.size > 1 else fps
        anim = meshcat.animation.Animation(default_framerate=rate)
        scale, radius = arrow_size(self.robot, [r for _, r in runs])
        lines = {name: shaft_lines(self.robot, res, frames, self._offsets[name]) for name, res in runs
                 if has_rcm(res)}
        bands = band_nodes()
        for i, k in enumerate(frames):
            with anim.at_frame(self.vis, i) as frame:
                for name, res in runs:
                    for node, T in self._placements(name, res.q[k]):
                        frame[node].set_transform(T)
                    if ghost:
                        for node, T in self._placements(f"ghost_{name}", res.q_ref[k]):
                            frame[node].set_transform(T)
                    if arrows:
                        for base_node, shaft, head, length in arrow_transforms(self.robot, name, res, k, scale,
                                                                               radius, self._offsets[name]):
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
        large = [n for n in collision_stand_ins(self.robot) if mesh_bytes(visual[n]) > LARGE_MESH]
        if not large:
            return base
        self._use_collision_meshes(large)
        self.note = (f"{name_list(self.simplified)} drawn from collision meshes: the visual ones make a "
                     f"{base / 1e6:.0f} MB page (Viewer(robot, geometry='visual') keeps them)")
        self._update_page()
        return len(self.window.html())

    def play(self, result: SimulationResult, speed: float = 1.0, fps: float = 30.0, *, ghost: bool | None = None,
             arrows: bool | None = None) -> None:
        """Play ``result`` live, ``speed`` times real time (needs a live viewer); the page shows its time.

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
        arrows = not has_rcm(result) if arrows is None else arrows
        self.window.t0 = float(result.t[0])
        self.show_result(result, None, ghost=ghost, arrows=arrows)
        scale, radius = arrow_size(self.robot, [result])
        frames = self._frames(result, fps)
        end = float(result.t[frames[-1]])
        lines = shaft_lines(self.robot, result, frames, self._offsets["robot"]) if has_rcm(result) else None
        shown: str | None = None
        start = time.monotonic()
        for i, k in enumerate(frames):
            self.display(result.q[k])
            if ghost:
                self.display(result.q_ref[k], "ghost_robot")
            if arrows:
                for base, shaft, head, length in arrow_transforms(self.robot, "robot", result, k, scale, radius,
                                                                  self._offsets["robot"]):
                    self.vis[f"{base}/shaft"].set_transform(shaft @ np.diag([1.0, length, 1.0, 1.0]))
                    self.vis[f"{base}/head"].set_transform(head)
            if lines is not None:
                self.vis["trocar/robot/shaft_line"].set_transform(lines[0][i])
                if lines[1][i] != shown:
                    shown = lines[1][i]
                    for b, node in band_nodes().items():
                        self.vis[f"trocar/robot/shaft_line/{node}"].set_property("visible", b == shown)
            self.window.publish_clock(float(result.t[k]), end)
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
