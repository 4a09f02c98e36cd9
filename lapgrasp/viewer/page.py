"""The page a colleague reads: its title, heading, legend and time readout, over meshcat's scene.

What the page says travels in the scene itself, as the user data of an empty group at :data:`PAGE_NODE`
(:class:`PageData`; during a live play the time at :data:`CLOCK_NODE`), and one script
(:data:`OVERLAY_SCRIPT`, :data:`CONTROLS_SCRIPT`) writes it into the page. So the self-contained replay
(:func:`replay_html`, the commands inlined) and the live page (:func:`live_html`, the commands from a
viewer server's websocket) show the same title, legend and readout. ``FILE.html#bare`` shows the scene alone.
"""

from __future__ import annotations

import html
import re
import uuid
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

if TYPE_CHECKING:  # pragma: no cover
    from ..results import SimulationResult

#: The scene node whose user data is the page's title, heading, legend and start time (:func:`page_data`).
PAGE_NODE = "/lapgrasp/page"
#: The scene node whose user data is the live play's time, ``{"t": ..., "end": ...}`` [s].
CLOCK_NODE = "/lapgrasp/clock"

#: The page's style: the heading and metrics (top left, clear of meshcat's "Open Controls" at the top right),
#: the legend (bottom left) and the replay's controls (along the bottom), over the scene; ``#bare`` hides them
#: and meshcat's own controls.
PAGE_STYLE = """body {margin: 0;} #meshcat-pane {width: 100vw; height: 100vh; overflow: hidden;}
.lg-box {position: absolute; box-sizing: border-box; padding: 4px 8px; font: 12px/1.45 sans-serif; color: #f1f3f5;
  background: rgba(33, 37, 41, 0.78); border-radius: 4px;}
.lg-box[hidden] {display: none !important;}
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
.lg-plane {width: 16px; height: 8px; border-radius: 1px; opacity: 0.55; outline: 1px solid var(--c);}
.lg-ghost {width: 11px; height: 11px; border-radius: 2px; opacity: 0.55; outline: 1px solid var(--c);}
.lg-arrow {width: 13px; height: 3px; margin-right: 13px; position: relative;}
.lg-arrow::after {content: ""; position: absolute; left: 13px; top: -4px; border-left: 8px solid var(--c);
  border-top: 5.5px solid transparent; border-bottom: 5.5px solid transparent;}
body.lapgrasp-bare .lg-box, body.lapgrasp-bare .dg.main {display: none !important;}"""

#: The overlays' elements, empty and hidden until the page's data fills them (:data:`OVERLAY_SCRIPT`).
OVERLAYS = ('<div id="lapgrasp-header" class="lg-box" hidden></div>\n'
            '<div id="lapgrasp-legend" class="lg-box" hidden></div>\n'
            '<div id="lapgrasp-controls" class="lg-box" hidden><button id="lapgrasp-play" type="button">'
            '\u25b6 play</button><input id="lapgrasp-slider" type="range" min="0" max="0" step="any" value="0" '
            'aria-label="replay time"><span id="lapgrasp-time">t = (loading)</span></div>\n')

#: Writes the page's data (the user data at :data:`PAGE_NODE`) into the title, the heading and the legend
#: whenever it changes; as text, never as markup. ``lapgraspData(name)`` reads ``/lapgrasp/NAME``.
OVERLAY_SCRIPT = """function lapgraspData(name) {
  var node = viewer.scene_tree.children["lapgrasp"];
  node = node && node.children[name];
  node = node && node.children["<object>"];
  var data = node && node.object.userData;
  return data && Object.keys(data).length ? data : null;
}
(function () {
  var shown = null;
  var header = document.getElementById("lapgrasp-header"), legend = document.getElementById("lapgrasp-legend");
  function word(s) { return /^[a-z]+$/.test(s) ? s : "text"; }
  function render(data) {
    if (typeof data.title === "string") { document.title = data.title; }
    header.replaceChildren();
    (data.heading || []).forEach(function (line) {
      var div = document.createElement("div");
      div.className = "lg-" + word(line[1]);
      div.textContent = line[0];
      header.appendChild(div);
    });
    header.hidden = !header.childElementCount;
    legend.replaceChildren();
    (data.legend || []).forEach(function (line) {
      var div = document.createElement("div");
      (typeof line === "string" ? [line] : line).forEach(function (part) {
        if (typeof part === "string") { div.appendChild(document.createTextNode(part)); return; }
        var mark = document.createElement("span");
        mark.className = "lg-sw lg-" + word(part.kind);
        if (/^#[0-9a-f]{6}$/.test(part.color)) { mark.style.setProperty("--c", part.color); }
        div.appendChild(mark);
      });
      legend.appendChild(div);
    });
    legend.hidden = !legend.childElementCount;
  }
  function tick() {
    var data = lapgraspData("page");
    if (data !== null && data !== shown) { shown = data; render(data); }
    requestAnimationFrame(tick);
  }
  tick();
})();
"""

#: The replay's controls: a play/pause button, a time slider and the time, driving meshcat's animator
#: (``viewer.animator``: ``play``, ``pause``, ``seek``, ``time``, ``duration``). The time is the run's: the
#: page data's ``t0`` plus the animation's; during a live play (no animation yet) the clock's.
CONTROLS_SCRIPT = """(function () {
  var a = viewer.animator, shown = "", label = "";
  var box = document.getElementById("lapgrasp-controls");
  var slider = document.getElementById("lapgrasp-slider");
  var button = document.getElementById("lapgrasp-play");
  var readout = document.getElementById("lapgrasp-time");
  function s(t) { return t.toFixed(2) + " s"; }
  function start() { var data = lapgraspData("page"); return data && typeof data.t0 === "number" ? data.t0 : null; }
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
    var t0 = start(), clock = lapgraspData("clock");
    box.hidden = t0 === null;
    if (String(a.duration) !== slider.max) { slider.max = String(a.duration); }
    if (parseFloat(slider.value) !== a.time) { slider.value = String(a.time); }
    slider.disabled = button.disabled = !(a.duration > 0);
    var text = "t = (loading)";
    if (t0 !== null && a.duration > 0) { text = "t = " + s(t0 + a.time) + " / " + s(t0 + a.duration); }
    else if (clock !== null && typeof clock.t === "number") { text = "t = " + s(clock.t) + " / " + s(clock.end); }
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


class Swatch(NamedTuple):
    """A colour mark in the page's legend.

    Attributes:
        kind: ``"line"`` (a path), ``"block"``, ``"plane"`` (a translucent surface), ``"ghost"`` (translucent)
            or ``"arrow"``.
        color: Its colour, ``0xRRGGBB``.
    """

    kind: str
    color: int


def css_color(color: int) -> str:
    """``#rrggbb`` of ``0xRRGGBB``.

    Args:
        color: The colour.
    """
    return f"#{int(color) & 0xFFFFFF:06x}"


def page_data(title: str, heading: Sequence[tuple[str, str]], legend: Sequence[str | Sequence[str | Swatch]],
              t0: float | None) -> dict[str, Any]:
    """What the page shows, as the plain data (MessagePack, JSON) the page's script reads.

    Args:
        title: The page's title.
        heading: Lines of the heading, ``(text, kind)``: kind ``"run"`` (bold), ``"controller"`` or ``"metrics"``.
        legend: Lines of the legend: each a text, or a list of texts and :class:`Swatch` marks.
        t0: The run's start [s] (the controls show it plus the animation's time), or ``None``: no controls.
    """
    lines: list[str | list[str | dict[str, str]]] = []
    for line in legend:
        parts = [line] if isinstance(line, str) else line
        lines.append([{"kind": p.kind, "color": css_color(p.color)} if isinstance(p, Swatch) else str(p)
                      for p in parts])
    start = float(t0) if t0 is not None and np.isfinite(t0) else None
    return {"title": str(title), "heading": [[str(text), str(kind)] for text, kind in heading],
            "legend": lines, "t0": start}


class PageData:
    """A meshcat command that sets node ``path`` to an empty group carrying ``data`` (three.js ``userData``).

    A new object replaces the last one in the scene tree (a property would be appended to it every time).

    Args:
        path: The node, e.g. :data:`PAGE_NODE`.
        data: Plain data: maps, lists, strings, numbers, ``None``.
    """

    def __init__(self, path: str, data: dict[str, Any]) -> None:
        self.path = path
        self.data = data

    def lower(self) -> dict[str, Any]:
        """The command, as meshcat's own commands lower to what is sent."""
        group = {"uuid": str(uuid.uuid4()), "type": "Group", "userData": self.data}
        return {"type": "set_object", "path": self.path,
                "object": {"metadata": {"version": 4.5, "type": "Object"}, "geometries": [], "materials": [],
                           "object": group}}


def _page(title: str, meshcat: str) -> str:
    """The page around meshcat's viewer (``meshcat``: the scripts that load it and give it its scene)."""
    return (f"<!DOCTYPE html>\n<html>\n<head><meta charset=utf-8><title>{html.escape(title)}</title>\n"
            f"<style>\n{PAGE_STYLE}\n</style>\n</head>\n<body>\n<div id=\"meshcat-pane\"></div>\n{OVERLAYS}"
            f"<script>\n{BARE_SCRIPT}</script>\n{meshcat}"
            f"<script>\n{OVERLAY_SCRIPT}{CONTROLS_SCRIPT}</script>\n</body>\n</html>\n")


def replay_html(title: str, commands: Sequence[str], script: str) -> str:
    """The self-contained replay: meshcat's viewer inlined, the scene's commands after it.

    Args:
        title: The page's title (its data sets the same when it loads).
        commands: The scene's commands, each a script that hands one to ``viewer``.
        script: meshcat's ``main.min.js``.
    """
    return _page(title, f"<script>\n{script}\n</script>\n<script>\n"
                 "var viewer = new MeshCat.Viewer(document.getElementById(\"meshcat-pane\"));\n"
                 + "".join(commands) + "\n</script>\n")


def live_html() -> str:
    """The live page: meshcat's viewer from a viewer server (``main.min.js`` beside it), its scene from the server.

    It is the same page as :func:`replay_html`'s, and says the same once its scene has come: the title, the
    heading and the legend of the page data, the time of the animation or of a live play.
    """
    return _page("lapgrasp viewer", '<script src="main.min.js"></script>\n<script>\n'
                 "var viewer = new MeshCat.Viewer(document.getElementById(\"meshcat-pane\"));\n"
                 "try { viewer.connect(); } catch (e) { console.info(\"not connected to a viewer server: \", e); }\n"
                 "</script>\n")


# -- what the page says -----------------------------------------------------------


def is_task_space(result: SimulationResult) -> bool:
    """Whether ``result`` is a task-space run (its ``q_ref`` is a posture reference, not a path).

    Args:
        result: The run.
    """
    return result.rcm_error is not None or "entry" in result.info


def metrics_line(result: SimulationResult) -> str:
    """The page's line of the run's metrics (:meth:`~lapgrasp.results.SimulationResult.metrics`, 4 digits).

    It gives the RMS and the largest joint error, the peak torque; for a task-space run the tip's largest error
    (its joint error is from the posture reference), and for a run through a trocar its largest RCM error.

    Args:
        result: The run.
    """
    m = result.metrics()
    task = is_task_space(result)
    error = "posture error" if task else "joint error"
    parts = [f"{error} RMS {m['rms_error']:.4g} rad, max {m['max_error']:.4g} rad",
             f"peak torque {m['peak_torque']:.4g} N m"]
    # the metrics over every step (a run saved at a record rate holds fewer rows), else the rows held
    if task and len(result.tip):
        tip = m.get("tip_max_error", float(np.max(np.linalg.norm(result.tip - result.tip_ref, axis=1))))
        parts.append(f"max tip error {tip * 1e3:.4g} mm")
    if result.rcm_error is not None and result.rcm_error.size:
        parts.append(f"max RCM error {m.get('rcm_max_error', float(np.max(result.rcm_error))) * 1e3:.4g} mm")
    return " \u00b7 ".join(parts)


def heading(runs: Sequence[tuple[str, SimulationResult]]) -> list[tuple[str, str]]:
    """The page's heading: for each run its scenario, controller and metrics (left and right for two).

    Args:
        runs: ``(robot node, result)`` pairs: ``"robot"``, then ``"robot_b"`` for a comparison.
    """
    lines: list[tuple[str, str]] = []
    for name, res in runs:
        where = {"robot": " (left)", "robot_b": " (right)"}[name] if len(runs) > 1 else ""
        lines += [(f"{res.info.get('scenario') or 'a saved run'}{where}", "run"),
                  (f"controller: {res.info.get('controller') or 'not recorded'}", "controller"),
                  (metrics_line(res), "metrics")]
    return lines


def page_title(scenario: str | None, controller: str | None, simplified: Sequence[str] = ()) -> str:
    """The page's title: the scenario shown, its controller, and the links drawn from collision meshes.

    Args:
        scenario: The scenario's name, or ``None``.
        controller: The controller's description, or ``None``.
        simplified: The links drawn from their collision meshes.
    """
    named = ", ".join(x for x in (scenario, controller) if x)
    title = "lapgrasp replay" + (f": {named}" if named else "")
    return title + (f" (collision meshes for {name_list(simplified)})" if simplified else "")


def length_text(metres: float) -> str:
    """A length for the page: in mm below 1 cm, in cm below 1 m, else in m (3 significant digits).

    Args:
        metres: The length [m].
    """
    if metres < 0.01:
        return f"{metres * 1e3:.3g} mm"
    return f"{metres * 1e2:.3g} cm" if metres < 1.0 else f"{metres:.3g} m"


def name_list(names: Sequence[str]) -> str:
    """``panda_link0-7`` for names that differ only in a run of consecutive trailing numbers, else joined.

    Args:
        names: The names.
    """
    parts = [m for m in (re.fullmatch(r"(.*?)(\d+)", n) for n in names) if m is not None]
    if len(names) > 2 and len(parts) == len(names) and len({m[1] for m in parts}) == 1:
        numbers = [int(m[2]) for m in parts]
        if numbers == list(range(numbers[0], numbers[0] + len(numbers))):
            return f"{parts[0][1]}{numbers[0]}-{numbers[-1]}"
    return ", ".join(names)
