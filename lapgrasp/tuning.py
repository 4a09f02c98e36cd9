"""Tune a scenario's gains by hand: every change re-simulates the whole run on the compiled loop.

:class:`TuneSession` holds the settings a user moves (the law, ``k_p``,
``k_d``, ``k_i`` per joint, the observer gain, the disturbance scale, the
teleoperation tremor on the reference and the controller's model scale) and
turns them into a scenario mapping, so that what is shown is what
``lapgrasp simulate`` runs: :meth:`TuneSession.run` simulates that scenario
and :meth:`TuneSession.save` writes it as TOML.

:func:`make_document` builds the Bokeh page on a session (sliders, plots of
``q`` against ``q_d``, the error on a linear and a log axis, the torque
against its limits, the metrics, the error-dynamics poles with the
Routh-Hurwitz verdict, a pinned comparison and the 3-D replay), and
:func:`serve` serves it on loopback: ``lapgrasp tune SCENARIO``. In Jupyter,
:func:`tune` shows the same page inline.

The server answers only its own pages (a ``Host`` and ``Origin`` among its own
names, else 403), a page request builds no session until the page's websocket
reports it drawn, and at most :data:`DEFAULT_MAX_SESSIONS` tabs hold one.
"""

from __future__ import annotations

import copy
import html
import math
import secrets
import socket
import sys
import time
import warnings
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ._io import atomic_write_text, builtin, output_file, plain_name, require
from .controllers.registry import CONTROLLERS
from .exceptions import LapgraspError, SimulationDiverged, TuneError, UnstableGainsWarning
from .loop import law_module
from .plots import ERROR_FLOOR
from .results import DEFAULT_HOLD, SimulationResult, rejection_text
from .scenarios import Scenario, from_mapping, load_scenario

if TYPE_CHECKING:  # pragma: no cover
    from collections.abc import Callable

    from bokeh.application import Application
    from bokeh.document import Document
    from bokeh.models.widgets.sliders import Slider
    from bokeh.plotting import figure
    from bokeh.server.server import BaseServer
    from bokeh.server.tornado import BokehTornado
    from tornado.web import RequestHandler

    from ._typing import FloatArray
    from .controllers.base import Controller

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 5006
#: Tuning pages a server holds at once (each is a scenario and its runs, about 22 MB): its ``max_sessions``,
#: ``lapgrasp tune --max-sessions``. A page past it shows one line saying so; a closed page's place is free
#: again once the server drops its session (about 20 s after).
DEFAULT_MAX_SESSIONS = 8
#: Samples per plotted line at most: every k-th sample (k = 16 for a 30 s run at 1 kHz; faster than 30 Hz
#: detail is thinned, the tremor's 8-12 Hz is not).
PLOT_POINTS = 2000
#: Seconds without a change before the 3-D replay is rebuilt (it is megabytes; the plots are not).
REPLAY_IDLE = 0.8
#: Target size [bytes] of the 3-D replay the page embeds.
REPLAY_BUDGET = 3_000_000

#: Slider ranges as log10 of the value, and the unit of each gain.
RANGES = {"kp": (-2.0, 5.0, "1/s^2"), "kd": (-2.0, 3.0, "1/s"), "ki": (-3.0, 6.0, "1/s^3"),
          "ko": (-1.0, 4.0, "1/s"), "disturbance_scale": (-2.0, 2.0, ""), "model_scale": (-0.5, 0.5, "")}
TREMOR_MAX = 0.02  # [rad] teleoperation tremor amplitude slider's top


@dataclass
class Outcome:
    """One run of the session's settings.

    Attributes:
        result: The run (up to where it diverged), or ``None`` if it could not start.
        metrics: ``result.metrics(band)`` (empty without a result).
        poles: Per joint, the error dynamics' poles [1/s].
        stable: Routh-Hurwitz on every joint.
        message: What went wrong, or ``""``.
        seconds: Wall time of the simulation.
    """

    result: SimulationResult | None
    metrics: dict[str, float]
    poles: list[FloatArray]
    stable: bool
    message: str = ""
    seconds: float = 0.0


@dataclass
class TuneSession:
    """The settings of one tuning page over a base scenario (each browser tab has its own).

    Args:
        scenario: The base scenario (its robot, reference, disturbance and settings).
        disturbance_scale: The factor on the disturbance's ``value``, ``amplitude`` and ``slow``, default 1.

    Attributes:
        law: The controller law, the scenario's at first.
        gains: ``kp``, ``kd``, ``ki``, ``ko`` per joint, the scenario's at first.
        tremor_amplitude: The amplitude [rad] of the tremor added to the reference (0: none); at first the
            scenario's ``[reference.tremor]`` amplitude (its largest entry; 0 without).
        model_scale: The factor on the controller model's inertial parameters (1: the exact model); at first
            the scenario's ``[controller] model_scale`` (1 without).

    The settings that start from the scenario change through :meth:`set`, as the page's sliders do.
    """

    scenario: Scenario
    law: str = field(init=False)
    gains: dict[str, FloatArray] = field(init=False)
    disturbance_scale: float = 1.0
    tremor_amplitude: float = field(init=False)
    model_scale: float = field(init=False)

    def __post_init__(self) -> None:
        robot, controller, *_ = self.scenario.build()
        self.robot = robot
        self._robots: dict[str, Any] = {}  # the robot, loaded once for every run of this page
        self._saved: set[Path] = set()  # files this session wrote: saving again may replace them
        self.n = robot.nv
        self.joint_names = list(robot.joint_names)
        cs = self.scenario.spec["controller"]
        self.law = cs["type"]
        ko = controller.ko if np.any(controller.ko) else np.full(self.n, 50.0)
        ki = controller.gains.ki if np.any(controller.gains.ki) else np.minimum(
            controller.gains.kp * controller.gains.kd / 4, np.full(self.n, 1.0))
        self.gains = {"kp": controller.gains.kp.copy(), "kd": controller.gains.kd.copy(), "ki": ki.copy(),
                      "ko": np.asarray(ko, float).copy()}
        self.model_scale = float(cs.get("model_scale", 1.0))
        tremor = self.scenario.spec.get("reference", {}).get("tremor", {})  # a task-space scenario may have none
        amplitude = tremor.get("amplitude", 0.0) if isinstance(tremor, dict) else 0.0
        self.tremor_amplitude = float(np.max(np.atleast_1d(np.asarray(amplitude, dtype=float))))  # one slider
        self.band = self.scenario.rejection_band  # the scenario's, or the package default
        self._drivable: set[str] = set()
        for name, cls in CONTROLLERS.items():
            if not all(k in cls.KEYS and cls.KEYS[k].kind == "joints" for k in ("kp", "kd")):
                continue
            try:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", UnstableGainsWarning)
                    self._controller(name)
            except LapgraspError:
                continue
            self._drivable.add(name)
        if self.law not in self._drivable:
            raise TuneError(f"the tuner's sliders drive the computed-torque laws ({', '.join(self.laws)}); "
                            f"scenario {self.scenario.name!r} runs {self.law!r}: tune a copy with one of them")

    # -- settings ----------------------------------------------------------------

    @property
    def laws(self) -> list[str]:
        """The computed-torque laws the tuner's gain sliders drive on this plant.

        Those whose ``kp`` and ``kd`` are per joint (the sliders' gains; not the adaptive law's Lambda, nor the
        task-space law's per-axis gains) and that this plant's scenario builds with (the observer refuses mimic
        joints): each law is tried once, with the session's settings.
        """
        return [name for name in CONTROLLERS if name in self._drivable]

    def set(self, name: str, value: Any, joint: int | None = None) -> None:
        """Set one setting; a value that cannot be taken raises :class:`TuneError` and changes nothing.

        Args:
            name: ``law``, ``kp``, ``kd``, ``ki``, ``ko``, ``disturbance_scale``, ``tremor_amplitude`` or
                ``model_scale``.
            value: The new value (a gain for one joint, or for all when ``joint`` is ``None``).
            joint: The joint a gain is set for, or ``None`` for all of them.

        Raises:
            TuneError: An unknown setting or joint, or a value out of range.
        """
        if name == "law":
            if value not in self.laws:
                raise TuneError(f"controller {value!r} is not one this plant runs: {', '.join(self.laws)}")
            self.law = value
            return
        x = _finite(name, value)
        if name == "tremor_amplitude":
            if not 0.0 <= x <= 1.0:
                raise TuneError(f"tremor_amplitude must be between 0 and 1 rad, got {x:g}")
            self.tremor_amplitude = x
            return
        if name not in RANGES:
            raise TuneError(f"no setting {name!r}; settings: law, {', '.join(RANGES)}, tremor_amplitude")
        lo, hi, unit = RANGES[name]
        if not 10.0 ** (lo - 3) <= x <= 10.0 ** (hi + 3):
            raise TuneError(f"{name} = {x:g} {unit} is outside [{10.0 ** (lo - 3):g}, {10.0 ** (hi + 3):g}]")
        if name in self.gains:
            if joint is None:
                self.gains[name][:] = x
            elif 0 <= joint < self.n:
                self.gains[name][joint] = x
            else:
                raise TuneError(f"no joint {joint}; the plant has {self.n}")
        else:
            setattr(self, name, x)

    def spec(self) -> dict[str, Any]:
        """The scenario mapping of the current settings: what :meth:`run` simulates and :meth:`save` writes."""
        return self._spec(self.law)

    def _spec(self, law: str) -> dict[str, Any]:
        """The scenario mapping of the current settings with the law ``law``: the keys it takes, the sliders'."""
        spec = copy.deepcopy(dict(self.scenario.spec))
        keys = CONTROLLERS[law].KEYS
        sliders = {"kp": self.gains["kp"], "kd": self.gains["kd"], "ki": self.gains["ki"],
                   "observer_gain": self.gains["ko"]}
        cs = {k: v for k, v in spec["controller"].items() if k in keys and k not in sliders}
        if not hasattr(law_module(CONTROLLERS[law].law_file), "torque_per_state"):  # nothing for anti-windup
            cs.pop("anti_windup", None)
            cs.pop("tracking_time", None)
        cs.update({k: v.tolist() for k, v in sliders.items() if k in keys}, type=law)
        if "allow_unstable" in keys:
            cs["allow_unstable"] = True  # shown in red, and still simulated
        if self.model_scale != 1.0:
            cs["model_scale"] = self.model_scale
        else:
            cs.pop("model_scale", None)
        spec["controller"] = cs
        if "disturbance" in spec and self.disturbance_scale != 1.0:
            ds = dict(spec["disturbance"])
            for key in ("value", "amplitude", "slow"):
                if key in ds:
                    ds[key] = (np.asarray(ds[key], float) * self.disturbance_scale).tolist()
            spec["disturbance"] = ds
        if "reference" in spec:
            ref = dict(spec["reference"])
            if self.tremor_amplitude > 0:
                ref["tremor"] = {**(ref.get("tremor") or {}), "amplitude": self.tremor_amplitude}
            else:
                ref.pop("tremor", None)
            spec["reference"] = ref
        spec["name"] = f"{self.scenario.name}-tuned"
        spec["description"] = f"{self.scenario.name} with gains tuned by lapgrasp tune"
        return spec

    def _controller(self, law: str) -> Controller:
        """The controller of the current settings with the law ``law`` (it raises what the law refuses)."""
        return from_mapping(self._spec(law), f"{self.scenario.name}-tuned", self.scenario.path,
                            robots=self._robots).build().controller

    def poles(self) -> tuple[list[np.ndarray], bool]:
        """Per joint, the poles [1/s] of the error loops the law closes on it, and whether every loop decays.

        The loops are the law's own (:meth:`lapgrasp.controllers.Controller.error_loops`): a joint's PID
        cubic, its observer's pole, a filtered derivative's quartic.
        """
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UnstableGainsWarning)
            controller = self._controller(self.law)
        loops = controller.error_loops()
        out = [np.sort_complex(np.concatenate([loop.poles() for loop in loops if repr(name) in loop.label]))
               for name in self.joint_names]
        return out, controller.stable()

    def run(self) -> Outcome:
        """Simulate the current settings; never raises for a bad setting (the message says what happened)."""
        poles, stable = self.poles()
        start = time.perf_counter()
        try:
            with warnings.catch_warnings():  # the page shows the verdict in red; no warning line per run
                warnings.simplefilter("ignore", UnstableGainsWarning)
                scenario = from_mapping(self.spec(), f"{self.scenario.name}-tuned", self.scenario.path,
                                        robots=self._robots)
                result = scenario.run()
            message = "" if stable else "unstable gains: an error loop of the law does not decay (Routh-Hurwitz)"
        except SimulationDiverged as e:
            assert isinstance(e.result, SimulationResult)  # the scenario's partial run
            result = e.result
            message = f"diverged: {result.message}"
        except (LapgraspError, FloatingPointError) as e:
            return Outcome(None, {}, poles, stable, str(e), time.perf_counter() - start)
        seconds = time.perf_counter() - start
        metrics = result.metrics(self.band) if result.t.size > 1 else {}
        return Outcome(result, metrics, poles, stable, message, seconds)

    def save(self, folder: str | Path, name: str) -> Path:
        """Write the current settings as the scenario file ``folder/name.toml``; return its path.

        ``name`` is a plain file name (no folders, no leading ``.``), so a page can only write into
        ``folder``; an existing file is refused unless this session wrote it, and never the scenario being
        tuned. What is written is validated as a scenario first.

        Args:
            folder: The folder to write into.
            name: The file's name, with or without ``.toml``.
        """
        require("tomli_w", "tune", "saving a tuned scenario")
        import tomli_w

        stem = plain_name(name[:-5] if name.endswith(".toml") else name, "scenario file name")
        inputs = [self.scenario.path] if self.scenario.path is not None else []  # never over the base scenario
        path = output_file(Path(folder) / f"{stem}.toml", inputs=inputs, suffixes=(".toml",), what="scenario file")
        if path.exists() and path.resolve() not in self._saved:
            raise TuneError(f"{path} exists and this page did not write it; choose another name")
        spec = builtin(self.spec())
        from_mapping(spec, stem)  # a scenario lapgrasp runs, checked before anything is written
        atomic_write_text(path, tomli_w.dumps(spec))
        self._saved.add(path.resolve())
        return path


# -- the page -------------------------------------------------------------------

_COLORS = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b", "#e377c2", "#17becf")
_SHOWN = (("rms_error", "RMS error", "rad"), ("max_error", "max |e|", "rad"),
          ("error_after_settling", "max |e| after settling", "rad"), ("rejection_time", "rejection time", "s"),
          ("peak_torque", "peak torque", "N m"), ("control_energy", "control energy", "N^2 m^2 s"),
          ("feedback_energy", "feedback energy", "N^2 m^2 s"), ("saturated_fraction", "saturated", "fraction"))


def _finite(name: str, value: Any) -> float:
    """``value`` as a finite float, or a :class:`TuneError` naming ``name``."""
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise TuneError(f"{name} must be a number, got {value!r}") from None
    if not math.isfinite(x):
        raise TuneError(f"{name} must be a finite number, got {value!r}")
    return x


def _slider_value(name: str, value: Any) -> float:
    """The setting a slider's ``value`` stands for (10^value on a log slider), or :class:`TuneError`."""
    x = _finite(name, value)
    if name == "tremor_amplitude":
        return x
    lo, hi, _ = RANGES[name]
    if not lo - 3 <= x <= hi + 3:  # log10 of the setting: beyond it, 10**x overflows or is meaningless
        raise TuneError(f"{name}: 10^{x:g} is outside [10^{lo - 3:g}, 10^{hi + 3:g}]")
    return float(10.0 ** x)


def _run_columns(session: TuneSession, result: SimulationResult | None) -> dict[str, Any]:
    """The plotted columns of a run, every ``stride``-th sample (empty columns without a run)."""
    cols: dict[str, Any] = {"t": np.zeros(0)}
    names = [f"{kind}{j}" for j in range(session.n) for kind in ("q", "qd", "e", "ae", "u")]
    if result is None or result.t.size == 0:
        return cols | {name: np.zeros(0) for name in names}
    stride = max(1, int(math.ceil(result.t.size / PLOT_POINTS)))
    rows = slice(0, None, stride)
    cols["t"] = result.t[rows]
    for j in range(session.n):
        e = result.error[rows, j]
        cols[f"q{j}"], cols[f"qd{j}"], cols[f"e{j}"] = result.q[rows, j], result.q_ref[rows, j], e
        cols[f"ae{j}"] = np.maximum(np.abs(e), ERROR_FLOOR)
        cols[f"u{j}"] = result.tau[rows, j]
    return cols


def readout_rows(outcome: Outcome, runs: int, law: str, band: float, notice: str = "") -> dict[str, list[Any]]:
    """The rows of the page's readout table: the run, what went wrong, Routh-Hurwitz, then the metrics.

    Columns: ``quantity``, ``text`` (as shown), ``unit``, ``value`` (the exact number, ``nan`` where none),
    ``key`` (the metric's name in :meth:`SimulationResult.metrics`) and ``color``.

    Args:
        outcome: The run shown.
        runs: How many runs the page has made (this one's number).
        law: The controller's name.
        band: The rejection band [rad].
        notice: A setting that was not applied, and why; ``""`` when none.
    """
    red, green, black = "#c00000", "#007000", "#000000"
    simulated = outcome.result.t[-1] if outcome.result is not None and outcome.result.t.size else 0.0
    problems = "; ".join(text for text in (notice, outcome.message) if text)
    rows = [("run", f"{runs}: {law}, {simulated:.3g} s simulated in {outcome.seconds * 1e3:.0f} ms", "", runs,
             "run", black),
            ("problem", problems or "none", "", math.nan, "problem", red if problems else black),
            ("Routh-Hurwitz", "stable on every joint" if outcome.stable else
             "UNSTABLE (k_d k_p <= k_i on some joint): simulated anyway", "", math.nan, "routh_hurwitz",
             green if outcome.stable else red),
            ("rejection band", f"{band:g}", "rad", band, "band", black)]
    info = outcome.result.info if outcome.result is not None else None
    for key, label, unit in _SHOWN:
        value = outcome.metrics.get(key, math.nan)
        text = "n/a" if math.isnan(value) else f"{value:.6g}"
        if key == "rejection_time":  # settled: within the band to the end, through the hold at least
            label = f"{label} (held the last {100 * DEFAULT_HOLD:g} % of the run)"
            text = "n/a" if math.isnan(value) else rejection_text(value, info, digits=6)
            if value == math.inf:
                text += f" (out of {band:g} rad in the last {100 * DEFAULT_HOLD:g} %: see max |e| after settling)"
        rows.append((label, text, unit, value, key, black))
    names = ("quantity", "text", "unit", "value", "key", "color")
    return {name: [r[i] for r in rows] for i, name in enumerate(names)}


class ReplayStore:
    """The latest replay page of each tuning page, served at ``/replay/<token>`` by :func:`serve`.

    Bounded: one page per browser tab, the oldest tabs' dropped beyond ``size``.

    Args:
        size: The most pages kept, default 16.
    """

    PATH = "/replay/"

    def __init__(self, size: int = 16) -> None:
        self.size = size
        self.pages: dict[str, str] = {}

    def put(self, tab: str, run: int, page: str) -> str:
        """Keep ``page`` as tab ``tab``'s replay of run ``run``; return its URL path.

        Args:
            tab: The browser tab's token.
            run: The run's number on that page.
            page: The replay's HTML.
        """
        for key in [k for k in self.pages if k.startswith(f"{tab}-")]:
            del self.pages[key]
        while len(self.pages) >= self.size:
            del self.pages[next(iter(self.pages))]
        key = f"{tab}-{run}"
        self.pages[key] = page
        return f"{self.PATH}{key}"


def _replay_handler(store: ReplayStore) -> type[RequestHandler]:
    from tornado.web import HTTPError, RequestHandler

    class ReplayHandler(RequestHandler):
        def get(self, key: str) -> None:
            page = store.pages.get(key)
            if page is None:
                raise HTTPError(404)
            self.set_header("Content-Type", "text/html; charset=utf-8")
            self.write(page)

    return ReplayHandler


#: One thread records the replays of every page of this process, off the server's event loop.
_REPLAYS = ThreadPoolExecutor(max_workers=1, thread_name_prefix="lapgrasp-replay")


def replay_page(result: SimulationResult) -> str:
    """The self-contained Meshcat replay of ``result`` (about :data:`REPLAY_BUDGET` bytes).

    Args:
        result: A run that carries its robot.

    Raises:
        TuneError: A run without its robot, or a scene too large to embed.
    """
    from .viewer import Viewer

    if result.robot is None:
        raise TuneError("a run without its robot has no replay: simulate it, or load it with its robot")
    # its own Pinocchio data: the page's next run may use the cached robot's while this thread draws
    robot = result.robot.with_model(result.robot.model)
    result = replace(result, robot=robot)
    viewer = Viewer(robot)
    try:
        scene = len(viewer.to_html())
        if scene > REPLAY_BUDGET:  # an arm's visual meshes: draw it from its collision meshes, as `view` may
            viewer.close()
            viewer = Viewer(robot, geometry="collision")
            scene = len(viewer.to_html())
        if scene > REPLAY_BUDGET:  # the meshes alone: a page that size stalls the browser on every run
            raise TuneError(f"the scene's meshes alone take {scene / 1e6:.1f} MB, over the "
                            f"{REPLAY_BUDGET / 1e6:.0f} MB a tuning page embeds: lapgrasp view SCENARIO --html "
                            "FILE replays a saved scenario")
        viewer.record(result, budget=REPLAY_BUDGET)
        return viewer.to_html()
    finally:
        viewer.close()


def make_document(doc: Document, scenario: Scenario | str, save_dir: str | Path = ".",
                  replays: ReplayStore | None = None) -> TuneSession:
    """Build the tuning page of ``scenario`` into the Bokeh document ``doc``; return its session.

    Each document (a browser tab) gets its own :class:`TuneSession`.

    Args:
        doc: The Bokeh document of one browser tab.
        scenario: The base scenario, or its name or file.
        save_dir: The folder the page's "Save scenario" writes into.
        replays: Where the page's 3-D replay is served from (:func:`serve` gives one); without it the page
            has no replay.
    """
    require("bokeh", "tune", "tuning")
    base = load_scenario(scenario) if isinstance(scenario, (str, Path)) else scenario
    return _TunePage(doc, TuneSession(base), save_dir, replays).session


class _TunePage:
    """One tuning page: its widgets and plots, and the callbacks that drive its session."""

    def __init__(self, doc: Document, session: TuneSession, save_dir: str | Path,
                 replays: ReplayStore | None) -> None:
        self.doc, self.session, self.save_dir, self.replays = doc, session, save_dir, replays
        self.base = session.scenario
        self.n, self.names = session.n, session.joint_names
        self.runs = 0
        self.changed = time.monotonic()
        self.replay_dirty = True
        self.outcome: Outcome | None = None
        self.notice = ""
        self.building = False
        self._widgets()
        self._plots()
        self._connect()
        self.tab = secrets.token_urlsafe(8)
        self.show_gains()
        self.update()
        self._layout()

    # -- building ----------------------------------------------------------------

    def _widgets(self) -> None:
        """The controls, the readout and the data sources."""
        from bokeh.models import ColumnDataSource, CustomJSTickFormatter
        from bokeh.models.widgets.buttons import Button
        from bokeh.models.widgets.inputs import Checkbox, Select, TextInput
        from bokeh.models.widgets.markups import Div
        from bokeh.models.widgets.sliders import Slider
        from bokeh.models.widgets.tables import DataTable, HTMLTemplateFormatter, TableColumn

        session, base = self.session, self.base
        self.log_format = CustomJSTickFormatter(code="return Number(Math.pow(10, tick).toPrecision(3)).toString()")
        self.title = Div(text=f"<h2>lapgrasp tune: {html.escape(base.name)}</h2>"
                              f"<p>{html.escape(base.description)}</p>", name="title")
        # a table, not a Div, for what changes on every run: a Div whose text changes re-lays the whole page out
        # (100 ms and more a run in a browser without a GPU)
        self.readout_source = ColumnDataSource(readout_rows(Outcome(None, {}, [], stable=True), 0, session.law,
                                                            session.band), name="readout")
        cell = HTMLTemplateFormatter(template='<span style="color:<%= color %>"><%- value %></span>')
        self.readout = DataTable(source=self.readout_source, index_position=None, width=530, height=330,
                                 name="readout_table",
                                 columns=[TableColumn(field="quantity", title="", width=130),
                                          TableColumn(field="text", title="this run", width=320, formatter=cell),
                                          TableColumn(field="unit", title="unit", width=80)])
        self.saved = Div(text="", name="saved", width=330, height=60)
        laws: list[str | tuple[Any, str]] = list(session.laws)  # bokeh's options may be (value, label) too
        self.law = Select(title="controller", value=session.law, options=laws, name="law")
        self.per_joint = Checkbox(label="gains per joint", active=False, name="per_joint")
        self.labels = {"kp": "k_p", "kd": "k_d", "ki": "k_i", "ko": "observer gain K_O"}
        self.shared = {g: self._log_slider(g, self.labels[g], float(session.gains[g][0])) for g in self.labels}
        self.joint_sliders = {g: [self._log_slider(f"{g}_{j}", f"{self.labels[g]} {self.names[j]}",
                                                   float(session.gains[g][j]), visible=False)
                                  for j in range(self.n)] for g in self.labels}
        self.scale = self._log_slider("disturbance_scale", "disturbance scale", session.disturbance_scale)
        self.mismatch = self._log_slider("model_scale", "controller model scale (mismatch)", session.model_scale)
        self.tremor = Slider(title="teleoperation tremor on the reference [rad]", start=0.0, end=TREMOR_MAX,
                             step=1e-4, value=min(session.tremor_amplitude, TREMOR_MAX), name="tremor_amplitude",
                             format="0.0000")
        self.pin_button = Button(label="Compare with this run", name="pin")
        self.pin_note = Div(text="a pinned run is drawn thick, dashed and pale under the next runs", width=330)
        self.unpin_button = Button(label="Clear comparison", name="unpin")
        self.save_name = TextInput(title=f"save as (in {Path(self.save_dir).resolve()})", value=f"{base.name}-tuned",
                                   name="save_name")
        self.save_button = Button(label="Save scenario", button_type="success", name="save")
        self.replay = Div(text="", name="replay", width=520, height=420)
        self.run_source = ColumnDataSource(_run_columns(session, None), name="run")
        self.pinned = ColumnDataSource(_run_columns(session, None), name="pinned")
        self.poles_source = ColumnDataSource({"re": [], "im": [], "joint": []}, name="poles")

    def _log_slider(self, name: str, label: str, value: float, *, visible: bool = True) -> Slider:
        """A slider of log10 of the setting ``name``, over its :data:`RANGES`."""
        from bokeh.models.widgets.sliders import Slider

        lo, hi, unit = RANGES[name.split("_")[0] if name[:2] in ("kp", "kd", "ki", "ko") else name]
        return Slider(title=f"{label} [{unit}]" if unit else label, start=lo, end=hi, step=0.01,
                      value=float(np.clip(math.log10(value), lo, hi)), format=self.log_format, name=name,
                      visible=visible)

    def _plots(self) -> None:
        """The plots of ``q``, the error (linear and log), the torque against its limits, and the poles."""
        from bokeh.models.annotations.geometry import Span
        from bokeh.plotting import figure

        session, run_source, pinned = self.session, self.run_source, self.pinned
        self.fig_q = fig_q = _time_plot("q and q_d", "[rad]")
        self.fig_e = fig_e = _time_plot("error e = q_d - q", "[rad]")
        self.fig_log = fig_log = _time_plot(f"|e| on a log axis, floored at {ERROR_FLOOR:g} rad", "|e| [rad]",
                                            y_axis_type="log")
        limits = np.asarray(session.robot.effort_limit, float)
        bounded = bool(np.any(np.isfinite(limits) & (limits > 0)))
        self.fig_u = fig_u = _time_plot("torque u" + (", dashed: effort limits" if bounded else " (no effort limits)"),
                                        "[N m]")
        fig_e.x_range = fig_log.x_range = fig_u.x_range = fig_q.x_range
        for j in range(self.n):
            c = _COLORS[j % len(_COLORS)]
            label = self.names[j]
            fig_q.line("t", f"q{j}", source=run_source, color=c, legend_label=f"q {label}")
            fig_q.line("t", f"qd{j}", source=run_source, color=c, line_dash="dotted", legend_label=f"q_d {label}")
            fig_e.line("t", f"e{j}", source=run_source, color=c, legend_label=label)
            fig_log.line("t", f"ae{j}", source=run_source, color=c, legend_label=label)
            fig_u.line("t", f"u{j}", source=run_source, color=c, legend_label=label)
            for f, col in ((fig_q, f"q{j}"), (fig_e, f"e{j}"), (fig_log, f"ae{j}"), (fig_u, f"u{j}")):
                f.line("t", col, source=pinned, color=c, alpha=0.45, line_width=3, line_dash="dashed")
            limit = float(session.robot.effort_limit[j])
            if math.isfinite(limit) and limit > 0:
                for sign in (1.0, -1.0):
                    fig_u.add_layout(Span(location=sign * limit, dimension="width", line_color=c,
                                          line_dash="dashed", line_alpha=0.6))
        # bokeh's stubs leave figure's own options (tools, axis labels, axis types) out of its __init__
        self.fig_poles = figure(title="error-dynamics poles [1/s]", height=300, width=360,  # type: ignore[call-arg]
                                x_axis_label="Re", y_axis_label="Im", tools="pan,box_zoom,wheel_zoom,reset")
        self.fig_poles.scatter("re", "im", source=self.poles_source, size=9, marker="x", line_width=2,
                               color="#333333")
        self.fig_poles.add_layout(Span(location=0.0, dimension="height", line_color="#c00000", line_dash="dashed"))

    def _connect(self) -> None:
        """Wire the controls to the session."""
        for g in self.labels:
            self.shared[g].on_change("value_throttled", self.slider_changed(g))
            for j, s in enumerate(self.joint_sliders[g]):
                s.on_change("value_throttled", self.slider_changed(g, j))
        for name, s in (("disturbance_scale", self.scale), ("model_scale", self.mismatch),
                        ("tremor_amplitude", self.tremor)):
            s.on_change("value_throttled", self.slider_changed(name))
        self.law.on_change("value", self.law_changed)
        self.per_joint.on_change("active", lambda attr, old, new: self.show_gains())
        self.pin_button.on_click(self.pin)
        self.unpin_button.on_click(self.unpin)
        self.save_button.on_click(self.save)

    def _layout(self) -> None:
        """Lay the page out into the document, with the replay's periodic check if it has a replay."""
        from bokeh.layouts import column, row

        labels, joint_sliders = self.labels, self.joint_sliders
        controls = column(self.law, self.per_joint, *self.shared.values(),
                          *(s for g in labels for s in joint_sliders[g]), self.scale, self.mismatch, self.tremor,
                          row(self.pin_button, self.unpin_button), self.pin_note, self.save_name, self.save_button,
                          self.saved, width=340)
        plots = column(self.fig_q, self.fig_e, self.fig_log, self.fig_u)
        side = column(self.readout, self.fig_poles, self.replay)
        self.doc.add_root(column(self.title, row(controls, plots, side)))
        self.doc.title = f"lapgrasp tune: {self.base.name}"
        if self.replays is not None:
            self.doc.add_periodic_callback(self.refresh_replay, 250)
        else:
            self.replay.text = ("<p>3-D replay: in the page of <code>lapgrasp tune</code>, or "
                                "<code>lapgrasp.viewer.Viewer(robot).record(result)</code> here</p>")

    # -- callbacks ---------------------------------------------------------------

    def show_gains(self) -> None:
        """Show the sliders of the law's gains: shared, or per joint."""
        keys = CONTROLLERS[self.session.law].KEYS
        split = bool(self.per_joint.active)
        for g in self.labels:
            wanted = {"ko": "observer_gain"}.get(g, g) in keys
            self.shared[g].visible = wanted and not split
            for s in self.joint_sliders[g]:
                s.visible = wanted and split

    def show_readout(self) -> None:
        """Show the last run's readout, with the notice of a setting not applied."""
        if self.outcome is None:  # before the first run (the page makes one at once): nothing to show
            return
        self.readout_source.data = readout_rows(self.outcome, self.runs, self.session.law, self.session.band,
                                                self.notice)

    def update(self) -> None:
        """Run the session's settings and show the run."""
        outcome = self.session.run()
        self.outcome = outcome
        self.runs += 1
        self.run_source.data = _run_columns(self.session, outcome.result)
        re: list[float] = []
        im: list[float] = []
        joint: list[str] = []
        for j, p in enumerate(outcome.poles):
            re += p.real.tolist()
            im += p.imag.tolist()
            joint += [self.names[j]] * p.size
        self.poles_source.data = {"re": re, "im": im, "joint": joint}
        self.notice = ""
        self.show_readout()
        self.changed = time.monotonic()
        self.replay_dirty = True
        if self.replays is not None and 'class="replay"' in self.replay.text:
            # the replay is of the settings before this change: taken down until the sliders rest, so the
            # page never shows an old run's motion beside the new plots (nor draws its 3-D scene meanwhile)
            self.replay.text = (f'<p class="replay-pending">3-D replay of this run after {REPLAY_IDLE:g} s '
                                'without a change</p>')

    def slider_changed(self, name: str, joint: int | None = None) -> Callable[[str, Any, Any], None]:
        """The callback of the slider of setting ``name`` (of one ``joint``, or of all when ``None``)."""
        def callback(attr: str, old: Any, new: Any) -> None:
            try:
                self.session.set(name, _slider_value(name, new), joint)
            except TuneError as e:
                self.notice = f"{e} (not applied)"
                self.show_readout()
                return
            if name in self.joint_sliders:  # the other view of the same gains follows (value only: no callback)
                if joint is None:
                    for s in self.joint_sliders[name]:
                        s.value = new
                else:
                    shared = self.shared[name]
                    shared.value = float(np.clip(math.log10(float(np.mean(self.session.gains[name]))),
                                                 shared.start, shared.end))
            self.update()
        return callback

    def law_changed(self, attr: str, old: Any, new: Any) -> None:
        """Take the law chosen, and run it."""
        try:
            self.session.set("law", new)
        except TuneError as e:
            self.notice = f"{e} (not applied)"
            self.show_readout()
            return
        self.show_gains()
        self.update()

    def pin(self) -> None:
        """Pin the current run: it is drawn under the next ones."""
        self.pinned.data = dict(self.run_source.data)

    def unpin(self) -> None:
        """Clear the pinned run."""
        self.pinned.data = _run_columns(self.session, None)

    def save(self) -> None:
        """Save the settings as a scenario file, and say where (or why not)."""
        try:
            path = self.session.save(self.save_dir, self.save_name.value)
        except (LapgraspError, OSError) as e:
            self.saved.text = f'<p style="color:#c00000">not saved: {html.escape(str(e))}</p>'
            return
        self.saved.text = (f'<p class="saved" data-path="{html.escape(str(path))}">saved '
                           f'{html.escape(str(path))}: <code>lapgrasp simulate {html.escape(str(path))}</code> '
                           "runs it</p>")

    def refresh_replay(self) -> None:
        """Rebuild the 3-D replay once the settings have rested :data:`REPLAY_IDLE` seconds."""
        outcome, replays = self.outcome, self.replays
        if replays is None:  # no store to serve it from (the page then never calls this)
            return
        if self.building or not self.replay_dirty or time.monotonic() - self.changed < REPLAY_IDLE:
            return
        self.replay_dirty = False
        if outcome is None or outcome.result is None or outcome.result.t.size < 2:
            self.replay.text = "<p>no run to replay</p>"
            return
        self.building = True
        run, result = self.runs, outcome.result

        def build() -> None:  # off the server's loop: a replay takes most of a second to record
            try:
                url = replays.put(self.tab, run, replay_page(result))
                text = (f'<iframe class="replay" data-run="{run}" src="{url}" '
                        'style="width:500px;height:400px;border:1px solid #ccc"></iframe>')
            except Exception as e:  # noqa: BLE001 - shown on the page; the server lives on
                text = f'<p style="color:#c00000">no replay: {html.escape(str(e))}</p>'

            def show() -> None:
                self.replay.text = text
                self.building = False

            self.doc.add_next_tick_callback(show)

        _REPLAYS.submit(build)


def _time_plot(title: str, y_label: str, **kwargs: Any) -> figure:
    """A plot over time of the page, its legend on the right (a click hides a line)."""
    from bokeh.models.annotations.legends import Legend
    from bokeh.plotting import figure

    # bokeh's stubs leave figure's own options (tools, axis labels, axis types) out of its __init__
    f = figure(title=title, height=230, width=640, x_axis_label="t [s]",  # type: ignore[call-arg]
               y_axis_label=y_label, tools="pan,box_zoom,wheel_zoom,reset,save", **kwargs)
    f.add_layout(Legend(click_policy="hide", label_text_font_size="8pt"), "right")
    return f


def application(scenario: Scenario | str, save_dir: str | Path = ".", replays: ReplayStore | None = None,
                max_sessions: int = DEFAULT_MAX_SESSIONS) -> Application:
    """The Bokeh application of :func:`make_document` on ``scenario`` (one session per browser tab).

    Bokeh runs the page's function for every page request, an HTTP GET that any web page can make: it only
    shows "connecting". The tab's :class:`TuneSession` (a scenario build and a run) is made once BokehJS
    reports the page drawn over its websocket, which opens only from a page of the server itself
    (:func:`serve`), and only while fewer than ``max_sessions`` tabs hold one. A tab past them says so in
    one line, and starts by itself once a place is free (a closed tab's about 20 s after it closed).

    Args:
        scenario: The base scenario, or its name or file.
        save_dir: The folder the pages save scenarios into.
        replays: Where the pages' 3-D replays are served from; none without it.
        max_sessions: The most tabs with a session at once (:data:`DEFAULT_MAX_SESSIONS`).

    Raises:
        TuneError: A scenario the tuner cannot take, before any page asks for it, or ``max_sessions`` < 1.
    """
    require("bokeh", "tune", "tuning")
    from bokeh.application import Application
    from bokeh.application.handlers.function import FunctionHandler

    limit = _check_max_sessions(max_sessions)
    base = load_scenario(scenario) if isinstance(scenario, (str, Path)) else scenario
    TuneSession(base)  # a scenario the tuner cannot take is refused here, before any page asks
    live: set[Document] = set()  # the tabs holding a session, until Bokeh drops it

    def page(doc: Document) -> None:
        from bokeh.events import DocumentReady
        from bokeh.models.widgets.markups import Div

        status = Div(text=f"<p>lapgrasp tune: {html.escape(base.name)}: connecting to the server</p>",
                     name="status")
        doc.add_root(status)
        doc.title = f"lapgrasp tune: {base.name}"
        waiting: list[Any] = []  # the periodic retry of a tab past the limit

        def start() -> None:
            if doc in live or len(live) >= limit:
                return
            for callback in waiting:
                doc.remove_periodic_callback(callback)
            waiting.clear()
            live.add(doc)
            doc.on_session_destroyed(lambda context: live.discard(doc))
            doc.remove_root(status)
            try:
                make_document(doc, base, save_dir, replays)
            except BaseException:
                live.discard(doc)
                raise

        def ready(event: Any) -> None:  # sent by the page over its websocket, once it is drawn
            if doc in live or waiting:
                return
            start()
            if doc not in live:
                status.text = f'<p class="session-limit" style="color:#c00000">{html.escape(_full(limit))}</p>'
                waiting.append(doc.add_periodic_callback(start, 2000))

        doc.on_event(DocumentReady, ready)

    return Application(FunctionHandler(page))


def _check_max_sessions(max_sessions: Any) -> int:
    """``max_sessions`` if it is a whole number >= 1, or a :class:`TuneError`."""
    if isinstance(max_sessions, bool) or not isinstance(max_sessions, int) or max_sessions < 1:
        raise TuneError(f"`max_sessions` must be a whole number >= 1, got {max_sessions!r}: the tabs the tuning "
                        f"server holds at once (default {DEFAULT_MAX_SESSIONS})")
    return max_sessions


def _full(limit: int) -> str:
    """The one line a tab past the server's ``limit`` shows."""
    return (f"lapgrasp tune: this server already holds {limit} tuning page{'s' * (limit != 1)}, its limit: this "
            "one starts by itself about 20 s after another closes, or restart the server with a larger "
            "--max-sessions (`max_sessions`)")


def websocket_origins(host: str, port: int) -> list[str]:
    """The origins (``name:port``) whose pages may open the tuning server's websocket on ``host``:``port``.

    The server's own names (:func:`lapgrasp.viewer.server.own_names`): loopback only for a loopback
    ``host``; for ``0.0.0.0`` also this machine's host name, its fully qualified name and their
    addresses. Never a wildcard, so a page of another site, or of a name rebound to this machine,
    gets no session.

    Args:
        host: The address served on (IPv4 or a host name).
        port: The port served on.
    """
    from .viewer.server import own_names

    return [name for name in own_names(host, port) if not name.startswith("[")]  # Bokeh's list takes no IPv6


def serve(scenario: Scenario | str, host: str = DEFAULT_HOST, port: int = DEFAULT_PORT,
          save_dir: str | Path = ".", max_sessions: int = DEFAULT_MAX_SESSIONS) -> BaseServer:
    """Start the tuning server on ``host:port`` (not yet serving: call ``server.io_loop.start()``).

    The page is at ``http://host:port/``; each tab's 3-D replay at ``/replay/<tab>-<run>``. Every request
    whose ``Host``, or ``Origin`` when it has one, is not one of the server's own names
    (:func:`websocket_origins`) is refused with 403, before Bokeh sees it: pages of other sites, and
    names rebound to this machine (DNS rebinding), get no session.

    Args:
        scenario: The base scenario, or its name or file.
        host: The address served on (IPv4 or a host name; ``0.0.0.0`` for every interface).
        port: The port served on, 1-65535.
        save_dir: The folder the pages save scenarios into.
        max_sessions: The most tabs with a session at once (:data:`DEFAULT_MAX_SESSIONS`).

    Raises:
        TuneError: An IPv6 ``host``, a ``port`` out of range, ``max_sessions`` < 1, or a scenario the tuner
            cannot take.

    Returns:
        The ``bokeh.server.server.BaseServer``.
    """
    require("bokeh", "tune", "tuning")
    from bokeh.resources import server_url
    from bokeh.server.server import BaseServer
    from bokeh.server.util import bind_sockets
    from tornado.httpserver import HTTPServer
    from tornado.ioloop import IOLoop

    from .viewer.server import own_names

    if ":" in host:  # its origin allowlist splits host:port on the first ':'
        raise TuneError(f"`host` {host}: the tuning server (Bokeh's) takes IPv4 addresses and host names, not "
                        "IPv6; use 127.0.0.1 or localhost")
    if isinstance(port, bool) or not isinstance(port, int) or not 1 <= port <= 65535:
        raise TuneError(f"`port` must be between 1 and 65535, got {port!r}: choose a free port (default "
                        f"{DEFAULT_PORT})")
    replays = ReplayStore()
    app = application(scenario, save_dir, replays, max_sessions)
    sockets, port = bind_sockets(host, port)
    try:
        page = (f"http://{DEFAULT_HOST}:{port}/ here, or http://{socket.gethostname()}:{port}/"
                if host in ("", "0.0.0.0") else f"http://{host}:{port}/")
        tornado_app = _guarded_tornado()(
            {"/": app}, names=frozenset(own_names(host, port)), page=page,
            extra_websocket_origins=websocket_origins(host, port), absolute_url=server_url(host or None, port),
            extra_patterns=[(f"{ReplayStore.PATH}([A-Za-z0-9_-]+)", _replay_handler(replays))],
            check_unused_sessions_milliseconds=5000, unused_session_lifetime_milliseconds=15000)
        http = HTTPServer(tornado_app)
        http.add_sockets(sockets)
    except BaseException:
        for sock in sockets:
            sock.close()
        raise
    server = BaseServer(IOLoop.current(), tornado_app, http)
    server.start()
    return server


def _guarded_tornado() -> type[BokehTornado]:
    """Bokeh's tornado application, answering 403 to a request from no page of the server.

    Bokeh checks a websocket's ``Origin`` against its list, but tornado lets a handshake through unchecked
    when the ``Origin`` names the ``Host`` it was sent to, which is what a page of a name rebound to this
    machine sends: so every request's ``Host`` and ``Origin`` are checked here first.
    """
    from bokeh.server.tornado import BokehTornado
    from tornado.httputil import HTTPServerRequest
    from tornado.web import RequestHandler

    from .viewer.server import foreign_request

    class Refused(RequestHandler):
        def initialize(self, why: str, page: str) -> None:
            self.why, self.page = why, page

        def prepare(self) -> None:
            print(f"lapgrasp tune: refused a request: {self.request.method} {self.request.path[:80]!r}: "
                  f"{self.why}", file=sys.stderr, flush=True)
            self.set_status(403)
            self.set_header("Content-Type", "text/plain; charset=utf-8")
            self.finish(f"lapgrasp tune: refused: {self.why}; open {self.page} (pages of other sites, and names "
                        "rebound to this machine, cannot use the tuner)\n")

    class GuardedTornado(BokehTornado):
        def __init__(self, *args: Any, names: frozenset[str], page: str, **kwargs: Any) -> None:
            super().__init__(*args, **kwargs)
            self.names, self.page = names, page  # its own name:port forms (lower case), and where its page is

        def find_handler(self, request: HTTPServerRequest, **kwargs: Any) -> Any:
            why = foreign_request(request.headers, self.names)
            if why is not None:
                return self.get_handler_delegate(request, Refused, {"why": why, "page": self.page})
            return super().find_handler(request, **kwargs)

    return GuardedTornado


def tune(scenario: Scenario | str, notebook_url: str = "localhost:8888") -> None:
    """Show the tuning page inline in Jupyter (Bokeh's notebook support runs its server in the kernel).

    Args:
        scenario: The base scenario, or its name or file.
        notebook_url: The Jupyter server's ``host:port``, which the page's websocket comes from.
    """
    require("bokeh", "tune", "tuning")
    from bokeh.io import output_notebook, show

    output_notebook(hide_banner=True)
    show(application(scenario), notebook_url=notebook_url)
