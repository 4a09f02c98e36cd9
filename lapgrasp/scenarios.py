"""Scenario files: one closed-loop run described in TOML.

A scenario names the robot, the controller and its gains, the reference,
the disturbance and the simulation settings. Every key is checked before
anything runs: an unknown key, a wrong dimension, a non-finite number, a
non-positive ``dt`` or ``duration``, or a reference that leaves the joint
limits ends with one line naming the problem.

Schema (units in brackets; ``?`` marks optional keys)::

    name = "paper-fig7"             # ? default: the file stem
    description = "..."             # ?
    duration = 30.0                 # [s] > 0
    dt = 0.001                      # [s] > 0, plant step
    integrator = "rk4"              # ? "rk4" (default) or "euler"
    backend = "compiled"            # ? "compiled" (default) or "reference" (lapgrasp.loop)
    control_rate = 1000.0           # ? [Hz]: sampled controller; absent: continuous time
    rejection_band = 0.01           # ? [rad], for the rejection-time metric (default 0.01)
    record_dt = 0.01                # ? [s], a multiple of dt: the saved file's rows (default: at most
                                    # 100,000 values, about 2 MB of CSV; the metrics are over every step)

    [robot]
    source = "section5_two_link"    # path, example-robot-data:NAME, or shipped name
    joints = ["joint1", "joint2"]   # ? the free joints (default: all)
    locked = { roll = 0.0 }         # ? positions of locked joints [rad or m]
    args = { L1 = 0.35 }            # ? xacro arguments
    tip_frame = "tip"               # ?

    [initial]                       # ? default: at rest, q = 0 and v = 0 (as simulate() starts)
    q = [0.0, 0.0]                  # [rad], or "reference" (the reference's at t = 0)
    v = [0.0, 0.0]                  # [rad/s], or "reference"
    solve_ik = false                # ? task-space: start where the inverse kinematics puts the tip at the
                                    # path's start with the shaft through [rcm] point, from q as the guess

    [controller]
    type = "computed-torque-integral"  # computed-torque | computed-torque-integral
                                       # | computed-torque-torque-integral | computed-torque-observer
    kp = 2.4                        # [1/s^2], scalar or one per joint
    kd = 4.2                        # [1/s]
    ki = 1.0                        # [1/s^3] (not for computed-torque)
    saturate = false                # ? clip at the URDF effort limits
    feedforward = false             # ? subtract the measured disturbance
    allow_unstable = false          # ? accept Routh-Hurwitz violations with a warning
    anti_windup = "conditional"     # ? with saturate: "conditional" | "back-calculation"
    tracking_time = 0.05            # ? [s], back-calculation's T_t
    observer_gain = 50.0            # computed-torque-observer only: K_O [1/s], scalar or one per joint
    model_scale = 1.0               # ? > 0: the controller's model has every inertial parameter of the
                                    # robot's times this (a model error; the plant keeps the robot's)
    model = "identified:DIR/identified.json"  # ? the controller's model from `lapgrasp identify`
                                    # (a path relative to the current folder)
    # type = "adaptive-computed-torque" (Slotine-Li, lapgrasp.controllers.adaptive) takes instead:
    # lambda [1/s], kd [N m s/rad], and gamma (scalar or one per base parameter) or gamma_rate [1/s]
    # (Gamma whitened along the reference: every parameter direction adapts at that rate on average,
    # which holds while rate x the reference's period <= 1; past it, AdaptationRateWarning and slower),
    # ? ki [N m/rad], ? bound_scale (the estimate's projection box, default 10)

    [reference]                     # ? for a task-space controller (default: hold the initial posture)
    # every type's keys, units and defaults: docs/schema.md (generated from the classes, lapgrasp.references)
    type = "sinusoid"               # sinusoid | min-jerk | via-points | constant | fourier | chirp
    amplitude = 0.5                 # sinusoid: [rad]; omega [rad/s]; phase [rad]; offset [rad]
    omega = 1.0
    phase = [0.0, 1.5707963267948966]
    # min-jerk: start, goal [rad], duration [s], t0 [s]
    # via-points: times [s], points [[rad, ...], ...]
    # constant: q [rad]
    # fourier: a, b [[rad/s, ...] per joint] (harmonics), period [s], ? offset [rad]
    # chirp: amplitude [rad], f0, f1 [Hz], duration [s], ? offset [rad], ? t0 [s]
    tremor = { amplitude = 0.005, seed = 0 }  # ? teleoperation: tremor [rad] added to any reference,
                                    # keys as the tremor disturbance's (100 um at a 19 mm lever: 5 mrad)

    [disturbance]                   # ? default none
    type = "constant"               # none | constant | step | tremor | tool-force | tool-tremor
    value = [1.0, 0.5]              # constant, step: [N m], scalar or one per joint;
                                    # tool-force: [N], world (x, y, z)
    t0 = 0.0                        # step: switch-on time [s]
    measurable = false              # ? constant, step
    sensor = { noise_std = 0.0, delay = 0.0, seed = 0 }  # ? [N m], [s]
    # tremor (joint torque) and tool-tremor (force at the tool, through J(q)^T):
    # amplitude [N m] per joint, or [N] per axis for tool-tremor; ? slow (same units),
    # seed, band = [8.0, 12.0] [Hz], drift [Hz], modulation; tool-*: ? frame = "tip"

    # type = "task-space-computed-torque" (resolved acceleration, lapgrasp.controllers.task_space) takes:
    # kp, kd, ? ki for the tip (scalar or per world axis [1/s^2, 1/s, 1/s^3]), ? rcm_gains = [kp, kd, ki],
    # ? orientation = "initial" (hold the tip's initial orientation), ? orientation_gains = [kp, kd, ki],
    # ? posture_kp, ? posture_kd (the null-space posture on the joint reference), ? damping (least
    # squares' mu), ? saturate; its [reference] is optional (default: hold the initial posture) and it
    # needs [task]

    [task]                          # the tip's path (task-space controllers only): lapgrasp.plan
    type = "suture"                 # suturing_path: approach, a stitch circle, a grasp, a retract
    entry = [0.0, 0.0, -1.0]        # the entry direction into the body (the abdominal wall's normal)
    depth = [0.15, 0.2]             # ? [m] the insertion depth's range (tip to trocar)
    v_max = 0.03                    # ? [m/s] the tip speed limit; ? a_max [m/s^2]
    radius = 0.01                   # ? [m] the stitch circle; ? tilt [deg] of its plane (default 30)
    site = [0.5, 0.03, 0.075]       # ? [m] the stitch's centre; ? start [m] the tip at t = 0
    tremor = { amplitude = 1.5e-4 } # ? teleoperation: hand tremor [m] on the path, keys as [disturbance]'s

    [rcm]                           # ? the trocar: a remote centre of motion (task-space controllers)
    point = [0.5, 0.0, 0.25]        # [m] in the world; the instrument axis (shaft -> wrist_pitch) stays on it

    [payload]                       # ? a load the plant grasps at t0 (the controller's model keeps none)
    mass = 0.5                      # [kg] > 0
    frame = "tip"                   # ? the frame that holds it
    com = [0.0, 0.0, 0.0]           # ? [m] in the frame
    inertia = [0, 0, 0, 0, 0, 0]    # ? [kg m^2] about the com (Ixx, Ixy, Iyy, Ixz, Iyz, Izz), or 3 x 3;
    box = [0.01, 0.01, 0.02]        # ?   or a solid box of these sides [m] (not both); neither: a point mass
    t0 = 1.0                        # ? [s], default 0

    [tissue]                        # ? tissue between the jaws (lapgrasp.plant.tissue); keys: docs/schema.md
    joint = "jaw"                   # ? the jaw joint; lever, thickness [m], stiffness [N/m^n], exponent,
    stiffness = 4500.0              # alpha [s/m], relaxation [[g_i, tau_i [s]], ...], area [m^2]

    [transmission]                  # ? cables between motors and joints (lapgrasp.plant.transmission)
    joints = ["wrist_pitch", "wrist_yaw"]  # the joints they drive; coupling [[...], ...] or instrument =
    sensing = "motors"              # "prograsp"; inertia, stiffness, damping, friction ... (docs/schema.md)
"""

from __future__ import annotations

from collections.abc import Mapping
from collections.abc import Set as AbstractSet
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from . import loop, schema
from ._io import plain_name, read_toml, show
from .controllers.base import Controller
from .controllers.registry import CONTROLLERS
from .description import close_names, did_you_mean
from .disturbances import Disturbance, disturbances
from .exceptions import LapgraspError, OutputError, ScenarioError
from .model import Robot, load_robot
from .parameters import Payload
from .plant.registry import COMPONENT_TABLES
from .references import Reference, TremorReference, references
from .results import DEFAULT_BAND, SimulationResult, record_every
from .simulation import DEFAULT_START, control_ratio, simulate, step_count
from .tremor import TremorSignal

if TYPE_CHECKING:
    pass

SCENARIO_DIR = Path(__file__).resolve().parent / "scenarios"

#: The tables the laws read beside ``[controller]`` (:data:`lapgrasp.controllers.Controller.SECTIONS`), with
#: their keys, and the ``[initial]`` keys they read: declared in the law files, not here.
_LAW_SECTIONS = {name: keys for law in CONTROLLERS.values() for name, keys in law.SECTIONS.items()}
_TOP = {"name", "description", "duration", "dt", "integrator", "control_rate", "rejection_band", "backend", "record_dt",
        "robot", "initial", "controller", "reference", "disturbance", "payload", *_LAW_SECTIONS,
        *COMPONENT_TABLES}
_ROBOT = {"source", "joints", "locked", "args", "tip_frame"}
_INITIAL = {"q", "v"}.union(*(law.INITIAL_KEYS for law in CONTROLLERS.values()))
_PAYLOAD = set(Payload.KEYS)
#: The prefix of ``[controller] model``: the controller computes with the parameters ``lapgrasp identify`` wrote.
IDENTIFIED_PREFIX = "identified:"
#: The reference types, by name: every :class:`~lapgrasp.references.Reference` that declares its ``TOML_TYPE``
#: and ``KEYS`` (:mod:`lapgrasp.schema`); a new one is a class there, not an edit here.
_REFERENCE = {name: {"type", *cls.KEYS} for name, cls in references().items()}
#: The disturbance types, by name: every :class:`~lapgrasp.disturbances.Disturbance` that declares its
#: ``TOML_TYPE`` and ``KEYS``; a new one is a class there, not an edit here.
_DISTURBANCE = {name: {"type", *cls.KEYS} for name, cls in disturbances().items()}


def shipped_scenarios() -> dict[str, Path]:
    """The scenarios shipped with lapgrasp, by name."""
    return {p.stem: p for p in sorted(SCENARIO_DIR.glob("*.toml"))}


#: The parse helpers every table shares (:mod:`lapgrasp.schema`).
_number = schema.number
_vector = schema.vector
_choice = schema.choice
_bool = schema.boolean
_table = schema.subtable


def _text(where: str, value: Any) -> str:
    if not isinstance(value, str) or "\0" in value:
        raise ScenarioError(f"{where} must be a string without NUL characters, got {show(value)}")
    return value


class Setup(NamedTuple):
    """What a scenario builds: the objects of one run and the keyword arguments of its simulation.

    A tuple too: ``robot, controller, *_ = scenario.build()``.

    Attributes:
        robot: The plant, from ``[robot]``.
        controller: The controller, from ``[controller]``.
        reference: The joint reference it tracks, from ``[reference]`` (or, for the task-space law, ``[task]``
            resolved into joint space).
        disturbance: The disturbance, from ``[disturbance]`` (:class:`~lapgrasp.disturbances.NoDisturbance`
            when absent).
        settings: The keyword arguments of :func:`lapgrasp.simulation.simulate` (``duration``, ``dt``,
            ``integrator``, ``control_dt``, ``backend``, ``q0``, ``v0``, ``start``, ``tip_frame``,
            ``payload``, ``components``, ``info``).
    """

    robot: Robot
    controller: Controller
    reference: Reference
    disturbance: Disturbance
    settings: dict[str, Any]


@dataclass
class Scenario:
    """A validated scenario; :meth:`build` makes its objects, :meth:`run` simulates it.

    Attributes:
        name, description: As in the file.
        spec: The validated mapping.
        path: The file it came from, if any.
        robots: Robots already loaded, by their ``[robot]`` section (its ``repr``): a caller that builds
            many variants of one scenario (the tuner) loads the robot once. ``None``: load it.
    """

    name: str
    description: str
    spec: dict[str, Any]
    path: Path | None = None
    robots: dict[str, Robot] | None = field(default=None, repr=False)
    _built: Setup | None = field(default=None, init=False, repr=False)

    @property
    def duration(self) -> float:
        """Simulated time [s]."""
        return float(self.spec["duration"])

    @property
    def dt(self) -> float:
        """Plant step [s]."""
        return float(self.spec["dt"])

    @property
    def record_dt(self) -> float | None:
        """The saved rows' spacing [s] (``None``: :meth:`lapgrasp.results.SimulationResult.record_every`'s default)."""
        value = self.spec.get("record_dt")
        return None if value is None else float(value)

    @property
    def rejection_band(self) -> float:
        """Band [rad] of the rejection-time metric."""
        return float(self.spec.get("rejection_band", DEFAULT_BAND))

    def build(self) -> Setup:
        """The :class:`Setup`, ``(robot, controller, reference, disturbance, settings)``, validated.

        Raises:
            ScenarioError: any inconsistency, before anything runs.
        """
        if self._built is None:
            self._built = Setup(*_build(self))
        return self._built

    def run(self) -> SimulationResult:
        """Simulate the scenario."""
        setup = self.build()
        return simulate(setup.robot, setup.controller, setup.reference, setup.disturbance, **setup.settings)

    def with_changes(self, **sections: Mapping[str, Any]) -> Scenario:
        """A copy with keys of sections replaced: ``with_changes(controller={"ki": 2.0})``.

        Top-level keys are given as ``top={"duration": 5.0}``.

        Args:
            **sections: The changed keys of each section, by its name (``top``: the top level's).

        Raises:
            ScenarioError: the changed scenario is not valid.
        """
        spec = {k: (dict(v) if isinstance(v, dict) else v) for k, v in self.spec.items()}
        for section, changes in sections.items():
            if section == "top":
                spec.update(changes)
            else:
                spec[section] = {**spec.get(section, {}), **changes}
        return from_mapping(spec, self.name, self.path)


def _build(sc: Scenario) -> tuple[Robot, Controller, Reference, Disturbance, dict[str, Any]]:
    """The objects of ``sc`` and :func:`~lapgrasp.simulation.simulate`'s keyword arguments, checked."""
    spec = sc.spec
    duration, dt, integrator, backend, control_dt = _run_settings(spec)
    rs = spec["robot"]
    robot = _load_robot_section(sc)
    n = robot.nv
    controller, reference, q_start, law_info = _controller_and_reference(spec, robot, duration, dt)
    disturbance = _disturbance(spec.get("disturbance", {"type": "none"}), n)
    if controller.feedforward and not disturbance.measurable:
        raise ScenarioError("[controller] feedforward = true needs [disturbance] measurable = true")
    payload = _payload(spec["payload"], duration) if "payload" in spec else None
    if payload is not None:
        payload.parameters_in(robot.model)  # the frame exists and moves
    _check_reference_limits(robot, reference, duration, dt)

    # absent: at rest (the one default start, DEFAULT_START); "reference": on the reference at t = 0
    init = spec.get("initial", {})
    q0 = q_start if q_start is not None else _initial("initial.q", init.get("q", 0.0), n)
    v0 = _initial("initial.v", init.get("v", 0.0), n)
    start = "reference" if "reference" in (init.get("q"), init.get("v")) else DEFAULT_START
    if q0 is not None and np.any((q0 < robot.lower) | (q0 > robot.upper)):
        raise ScenarioError(f"initial.q = {q0.tolist()} is outside the joint limits")
    tip = rs.get("tip_frame")
    if tip is not None:
        robot.frame_id(_text("robot.tip_frame", tip))
    if disturbance.frame is not None:
        robot.frame_id(disturbance.frame)
    # the plant's components beside the rigid body, each from its own table ([tissue]), in the registry's order
    components = [cls.from_table(_table(section, spec[section]), robot.joint_names).resolve(robot.joint_names)
                  for section, cls in COMPONENT_TABLES.items() if section in spec]
    kwargs = {"duration": duration, "dt": dt, "integrator": integrator, "control_dt": control_dt, "backend": backend,
              "q0": q0, "v0": v0, "start": start, "tip_frame": tip, "payload": payload, "components": components,
              "info": {"scenario": sc.name, "description": sc.description, "rejection_band": sc.rejection_band}}
    kwargs["info"] |= law_info  # what the law adds (a task-space law: the wall's normal, for the viewer)
    return robot, controller, reference, disturbance, kwargs


def _run_settings(spec: Mapping[str, Any]) -> tuple[float, float, str, str, float | None]:
    """The top level's ``(duration, dt, integrator, backend, control_dt)``, checked (``rejection_band`` too)."""
    duration = _number("duration", spec.get("duration"), positive=True)
    dt = _number("dt", spec.get("dt"), positive=True)
    step_count(duration, dt)
    # the loop's own check (the same message as simulate's); from_mapping names the scenario
    options = loop.LoopOptions(integrator=spec.get("integrator", "rk4"),
                               backend=spec.get("backend", "compiled")).validate()
    control_dt = None
    if "control_rate" in spec:
        control_dt = 1.0 / _number("control_rate", spec["control_rate"], positive=True)
        try:
            control_ratio(control_dt, dt, duration)
        except LapgraspError as e:
            raise ScenarioError(f"control_rate: {e}") from e
    if "rejection_band" in spec:
        _number("rejection_band", spec["rejection_band"], positive=True)
    if "record_dt" in spec:  # the saved rows' spacing, by the rule a save applies (results.record_every)
        record_dt = _number("record_dt", spec["record_dt"], positive=True)
        try:
            record_every(round(duration / dt) + 1, 1, dt, record_dt)
        except LapgraspError as e:
            raise ScenarioError(str(e)) from e
    return duration, dt, options.integrator, options.backend, control_dt


def _load_robot_section(sc: Scenario) -> Robot:
    """The robot of ``[robot]``, or the one ``sc.robots`` already holds for that section."""
    rs = sc.spec["robot"]
    joints = rs.get("joints")
    if joints is not None and (not isinstance(joints, list) or not all(isinstance(j, str) for j in joints)):
        raise ScenarioError(f"[robot] joints must be a list of names, got {joints!r}")
    locked = rs.get("locked")
    if locked is not None:
        schema.check_keys("robot.locked", locked, set(locked))
        locked = {k: _number(f"robot.locked.{k}", v) for k, v in locked.items()}
    args = rs.get("args", {})
    schema.check_keys("robot.args", args, set(args))
    key = repr(sorted((k, v) for k, v in rs.items() if k != "tip_frame"))  # the section loads the robot
    robot = sc.robots.get(key) if sc.robots is not None else None
    if robot is None:
        robot = load_robot(_text("robot.source", rs["source"]), joints=joints, q_locked=locked, args=args)
        if sc.robots is not None:
            sc.robots[key] = robot
    return robot


def _controller_and_reference(spec: Mapping[str, Any], robot: Robot, duration: float,
                              dt: float) -> tuple[Controller, Reference, np.ndarray | None, dict[str, Any]]:
    """``[controller]`` on its model, by its law (:meth:`~lapgrasp.controllers.Controller.from_scenario`).

    ``(controller, joint reference, q0 or None, run info)``.
    """
    n = robot.nv
    cs = spec["controller"]
    ctype = cs["type"]
    cls = CONTROLLERS[ctype]
    model = robot
    if "model_scale" in cs and "model" in cs:
        raise ScenarioError("[controller] give model_scale or model, not both")
    if "model_scale" in cs:
        model = robot.scaled(_number("controller.model_scale", cs["model_scale"], positive=True))
    if "model" in cs:
        model = _controller_model(robot, _text("controller.model", cs["model"]))
    reference = _reference(spec["reference"], n) if "reference" in spec else None
    return cls.from_scenario(spec, robot, model, reference, duration, dt)


def _check_reference_limits(robot: Robot, reference: Reference, duration: float, dt: float) -> None:
    """Refuse a joint reference that leaves the joint limits at a plant step of the run."""
    t = np.arange(int(round(duration / dt)) + 1) * dt
    q_ref = reference(t)[0]
    lo, hi = robot.lower, robot.upper
    bad = np.flatnonzero(np.any((q_ref < lo - 1e-12) | (q_ref > hi + 1e-12), axis=0))
    if bad.size:
        j = int(bad[0])
        raise ScenarioError(
            f"the reference leaves the limits [{lo[j]:g}, {hi[j]:g}] of joint {robot.joint_names[j]!r}: it spans "
            f"[{q_ref[:, j].min():g}, {q_ref[:, j].max():g}] over the run"
        )






def _controller_model(robot: Robot, value: str) -> Robot:
    """``[controller] model``: ``identified:FILE``, the parameters ``lapgrasp identify`` wrote."""
    from .identification import identified_model

    if not value.startswith(IDENTIFIED_PREFIX) or not value[len(IDENTIFIED_PREFIX):]:
        raise ScenarioError(f"[controller] model must be '{IDENTIFIED_PREFIX}FILE' (a file `lapgrasp identify` "
                            f"wrote), got {value!r}")
    return identified_model(robot, Path(value[len(IDENTIFIED_PREFIX):]))


def _payload(ps: Mapping[str, Any], duration: float) -> Payload:
    """``[payload]`` (:meth:`lapgrasp.parameters.Payload.from_table`), grasped before the run ends."""
    payload = Payload.from_table(ps)
    if payload.t0 > duration:
        raise ScenarioError(f"[payload] t0 = {payload.t0:g} s is after the run ends ({duration:g} s)")
    return payload


def _initial(where: str, value: Any, n: int) -> np.ndarray | None:
    if value == "reference":
        return None
    return _vector(where, value if isinstance(value, list) else [value] * n, n)


def _reference(rs: Mapping[str, Any], n: int) -> Reference:
    base = _base_reference(rs, n)
    if "tremor" not in rs:
        return base
    return TremorReference(base, TremorSignal.from_table(_table("reference.tremor", rs["tremor"]), n,
                                                         "reference.tremor"))


def _base_reference(rs: Mapping[str, Any], n: int) -> Reference:
    """``[reference]`` without its tremor: the class of its ``type`` reads its own keys."""
    reference: Reference = references()[rs["type"]].from_table({k: v for k, v in rs.items() if k != "tremor"}, n)
    return reference


def _disturbance(ds: Mapping[str, Any], n: int) -> Disturbance:
    """The disturbance of ``[disturbance]``, built by the class its type names (:func:`disturbances`)."""
    disturbance: Disturbance = disturbances()[ds["type"]].from_table(ds, n)
    return disturbance


def from_mapping(spec: Mapping[str, Any], name: str = "scenario", path: Path | None = None,
                 robots: dict[str, Robot] | None = None) -> Scenario:
    """Validate a scenario mapping (the parsed TOML) and build its objects (``robots``: see :class:`Scenario`).

    Args:
        spec: The parsed TOML.
        name: The scenario's name when ``spec`` gives none.
        path: The file it came from, if any.
        robots: Robots already loaded, by their ``[robot]`` section (see :class:`Scenario`).

    Raises:
        ScenarioError: naming the first problem found.
    """
    schema.check_keys("top level", spec, _TOP, {"duration", "dt", "robot", "controller"})
    spec = dict(spec)
    schema.check_keys("robot", spec["robot"], _ROBOT, {"source"})
    if "initial" in spec:
        schema.check_keys("initial", spec["initial"], _INITIAL)
    schema.check_keys("controller", spec["controller"], set(spec["controller"]), {"type"})
    ctype = _choice("controller type", spec["controller"]["type"], tuple(CONTROLLERS))
    law = CONTROLLERS[ctype]  # its keys are declared beside it (lapgrasp.controllers)
    table = law.refuse_foreign(spec["controller"])
    schema.check_keys("controller", table, {"type", *law.KEYS})
    schema.require_keys("controller", law.KEYS, table)
    if "payload" in spec:
        schema.check_keys("payload", spec["payload"], _PAYLOAD, {"mass"})
    if "reference" in spec:
        schema.check_keys("reference", spec["reference"], set(spec["reference"]), {"type"})
        rt = _choice("reference type", spec["reference"]["type"], tuple(_REFERENCE))
        schema.check_keys("reference", spec["reference"], _REFERENCE[rt] | {"tremor"})
    if "disturbance" in spec:
        schema.check_keys("disturbance", spec["disturbance"], set(spec["disturbance"]), {"type"})
        dtype = _choice("disturbance type", spec["disturbance"]["type"], tuple(_DISTURBANCE))
        schema.check_keys("disturbance", spec["disturbance"], _DISTURBANCE[dtype])
    try:
        scenario_name = plain_name(spec.get("name", name), "name")
    except OutputError as e:
        raise ScenarioError(f"{e}; the name becomes the output files' names") from e
    scenario = Scenario(scenario_name, _text("description", spec.get("description", "")), spec, path, robots)
    try:
        scenario.build()
    except ScenarioError:
        raise
    except LapgraspError as e:
        raise ScenarioError(f"{scenario.name}: {e}") from e
    return scenario


def json_schema() -> dict[str, Any]:
    """A JSON Schema of scenario files (``docs/scenario.schema.json``, written by ``make schema``).

    For editors that check TOML against one: the declared types' keys with their kinds, units and defaults
    (:mod:`lapgrasp.schema`), and the names of the other tables' keys. :func:`from_mapping` stays the judge:
    it checks what a schema cannot (sizes per joint, limits, Routh-Hurwitz).
    """

    def names(keys: AbstractSet[str], required: AbstractSet[str] = frozenset()) -> dict[str, Any]:
        return {"type": "object", "properties": {k: {} for k in sorted(keys)}, "required": sorted(required),
                "additionalProperties": False}

    reference = schema.json_types(Reference)
    for option in reference["oneOf"]:  # any reference may carry hand tremor (teleoperation)
        option["properties"]["tremor"] = schema.json_table(TremorSignal.KEYS)
    controller = schema.json_types(Controller)
    top = names(_TOP, {"duration", "dt", "robot", "controller"})
    top["properties"] |= {
        "name": {"type": "string"}, "description": {"type": "string"},
        "duration": {"type": "number", "exclusiveMinimum": 0, "description": "simulated time [s]"},
        "dt": {"type": "number", "exclusiveMinimum": 0, "description": "plant step [s]"},
        "integrator": {"enum": sorted(loop.INTEGRATORS)}, "backend": {"enum": list(loop.BACKENDS)},
        "control_rate": {"type": "number", "exclusiveMinimum": 0, "description": "sampled control [Hz]"},
        "rejection_band": {"type": "number", "exclusiveMinimum": 0, "default": DEFAULT_BAND,
                           "description": "band of the rejection time [rad]"},
        "record_dt": {"type": "number", "exclusiveMinimum": 0,
                      "description": "the saved rows' spacing [s], a multiple of dt (default: about 2 MB of CSV)"},
        "robot": names(_ROBOT, {"source"}), "initial": names(_INITIAL), "controller": controller,
        "reference": reference, "disturbance": schema.json_types(Disturbance),
        "payload": schema.json_table(Payload.KEYS),
    } | {name: names(keys) for name, keys in _LAW_SECTIONS.items()} \
        | {name: schema.json_table(cls.KEYS) for name, cls in COMPONENT_TABLES.items()}
    return {"$schema": "https://json-schema.org/draft/2020-12/schema", "title": "lapgrasp scenario",
            "description": "A lapgrasp scenario file (TOML); generated from the classes by `make schema`.", **top}


def load_scenario(name_or_path: str | Path) -> Scenario:
    """Load a scenario by shipped name (``paper-fig7``) or from a TOML file.

    Args:
        name_or_path: A shipped scenario's name, or a TOML file's path.

    Raises:
        ScenarioError: unknown name, unreadable or invalid file.
    """
    text = str(name_or_path)
    path = Path(text)
    if not path.is_file():
        shipped = shipped_scenarios()
        if text not in shipped:
            suggestion = did_you_mean(close_names(path.stem if text.endswith(".toml") else text, shipped))
            raise ScenarioError(f"{text}: no such scenario file or shipped scenario"
                                f"{f' ({suggestion})' if suggestion else ''}; shipped: {', '.join(shipped)}")
        path = shipped[text]
    return from_mapping(read_toml(path, what="scenario file", error=ScenarioError), path.stem, path)
